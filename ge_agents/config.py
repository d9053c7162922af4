"""The one configuration of the generic learner, strict about field names and types."""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

NOISE_KINDS = ("independent", "factorized", "ge")
PER_SEED_FIELDS = ("learning_rate", "epsilon", "sigma", "rho", "entropy_scale")
"""Fields that are data, not shapes: seeds trained in one lockstep batch may differ in them."""
RESAMPLE_KINDS = ("step", "episode")
OPTIMIZERS = ("adam", "sgd")
TARGET_ACTIONS = ("sampled", "mean")


def softplus_inverse(sigma: float) -> float:
    """Return rho such that softplus(rho) = log(1 + exp(rho)) = sigma."""
    return math.log(math.expm1(sigma))


@dataclass(frozen=True)
class LearnerConfig:
    """Hyperparameters of the generic learner (Algorithm 1) and its instances.

    The paper gives no defaults; they come from the first author's earlier code unless a field
    says otherwise. An algorithm's row may set some of them (``Algorithm.defaults``: ``ge``
    holds its noise 10 steps, ``ge-paper`` is the paper's exact GE); ``resolve_config`` applies
    them. Fields an algorithm does not use are ignored by it (``epsilon`` by everything but the
    epsilon-greedy ``dqn`` and ``c51``, ``sigma`` by everything but the Gaussian-return ``ge``,
    ``ge-paper`` and ``ddpg-ge``, the actor's fields by the value learners).
    """

    learning_rate: float = 1e-3
    """Adam step size (first author's code; the paper searches {1e-3, 1e-4, 1e-5})."""
    batch_size: int = 64
    """Transitions per gradient step (first author's code)."""
    gamma: float = 0.99
    """Discount factor (first author's code)."""
    buffer_size: int = 1_000_000
    """Replay capacity per seed (first author's code); storage grows with the run, up to this."""
    learning_starts: int = 500
    """Transitions stored before the first gradient step (first author's code)."""
    target_update_period: int = 100
    """Env steps between hard copies phi- <- phi (Algorithm 2's tau; first author's code)."""
    hidden_sizes: tuple[int, ...] = (100, 100)
    """Hidden layers of the ReLU MLP (first author's code: 2 x 100)."""
    epsilon: float = 0.1
    """Exploration rate of the epsilon-greedy ``dqn`` and ``c51``, constant (the paper,
    Section 6.1)."""
    sigma: float = 0.01
    """GE's fixed return std: Z(s, a) = N(Q(s, a), sigma^2) (Section 4.3). 0.01 is in the paper's
    grid (log10 sigma in [-8, -1]) and was chosen with ``prior_scale`` by this package's
    measurements (docs/ge-widths.md); the first author's code used 0.1."""
    rho: float = field(default_factory=lambda: softplus_inverse(0.017))
    """Every weight's initial std is softplus(rho) = 0.017 (first author's code; Fortunato et al.
    2018's independent noise). GE's layers store and learn rho itself; NoisyNet's ``independent``
    layers learn the std directly, starting at softplus(rho); ``factorized`` ignores it."""
    noise: str = "independent"
    """NoisyNet's q_phi: ``independent``, Fortunato et al. (2018)'s independent Gaussian per
    weight, one theta per forward pass of the minibatch, the std learned directly, means from
    U(+-sqrt(3 / fan_in)); ``factorized``, their factorized noise (sigma_0 = 0.5), which they used
    for DQN; or ``ge``, GE's layer: std softplus(rho), a fresh theta per minibatch element (local
    reparameterization), means from PyTorch's init: GE's q_phi with a point return, which drops
    GE's KL term, the 1 / (2 sigma^2) of its Gaussian likelihood and the targets' sigma eps (the
    paper's Section 5); ``noisynet`` also draws fresh noise every step where ``ge`` holds it."""
    resample: str | int | None = None
    """When acting draws the noise eps of theta = mu + sigma_theta eps: every ``step``
    (Algorithm 2), once per ``episode``, or an integer k: at the start of each episode and after
    every k steps in it (the noise held for k steps; theta still moves with each update). None
    means the algorithm's own (``Algorithm.defaults``), resolved when the agent is built:
    ``ge`` and ``ge-categorical`` hold it ``algorithms.GE_HOLD`` = 10 steps (why there),
    ``noisynet`` and ``ge-paper`` draw it every step."""
    entropy_scale: float | None = None
    """Weight of H(q) (or -KL(q || p) with ``prior_scale``) in GE's loss; None means 1 / |B|,
    the replay size (the minibatch estimate of eq. (7) divided by |B|)."""
    prior_scale: float | None = 3.0
    """GE's prior p(theta) = N(0, c^2 / fan_in) per weight, c = ``prior_scale``; the loss uses
    KL(q || p) / |B| in place of eq. (7)'s -H(q) / |B| (a proper prior as in Blundell et al.
    2015, Bayes by Backprop). It bounds every width by its prior's. ``None`` is the paper's flat
    prior, exactly eq. (7): under Adam the widths of weights the output ignores then grow without
    bound. The default 3 was chosen with ``sigma`` by this package's measurements
    (docs/ge-widths.md). With ``hidden_prior_scale`` set, c is the output layer's alone."""
    hidden_prior_scale: float | None = 0.3
    """c of the hidden layers' prior N(0, c^2 / fan_in) under GE's Gaussian prior, where
    ``prior_scale`` is then the output layer's; None gives every layer ``prior_scale``. Ignored
    with the flat prior. With c = 3 for every layer the second hidden layer's widths sit near
    their prior's, 0.3, where its means start within +-0.1: their noise drowns the features,
    and on Sparse Acrobot runs stalled with one live unit in that layer; with 0.3 the hidden
    layers are nearly deterministic, the output layer's widths explore, and no seed of sixteen
    stalled (docs/ge-widths.md)."""
    optimizer: str = "adam"
    """``adam`` (first author's code), or ``sgd``: phi <- phi - alpha grad, as Algorithm 2 writes
    it."""
    scale_learning_rate: float | None = None
    """Adam step size of the scale entries alone (rho, or sigma where the layer learns it
    directly); None means ``learning_rate``."""
    target_noise: bool = True
    """GE: add the sigma * eps term to targets, x = r + gamma (Q_theta-(s', a') + sigma eps)."""
    target_action: str = "sampled"
    """GE and ge-categorical: the target's a' is greedy w.r.t. the ``sampled`` Q_theta-_j(s'_j, .)
    itself (Algorithm 2), or w.r.t. the ``mean`` of q_phi- and then valued under theta-_j (action
    selection apart from evaluation, as in van Hasselt et al. 2016's Double DQN). The max over
    sampled values is biased upward by about their spread, an optimism that compounds over the
    horizon; on Sparse MountainCar GE found the goal through it: with ``mean`` no seed of 8
    reached it in its last 20 episodes (docs/ge-widths.md). ``ddpg-ge`` takes a' = pi-(s')."""
    num_heads: int = 10
    """Bootstrapped DQN's ensemble size K (Osband et al. 2016)."""
    mask_prob: float = 0.5
    """Bootstrapped DQN: probability that a head trains on a transition (Osband et al. 2016)."""
    head_hidden_layer: bool = True
    """Bootstrapped DQN: each head owns the last hidden layer and an output layer, on a torso of
    the hidden layers before it (Osband et al. 2016); False: each head is one linear layer on a
    torso of every hidden layer. With no hidden layer the heads are linear either way."""
    num_atoms: int = 51
    """``c51``, ``ge-categorical``: atoms of the categorical return (Bellemare et al. 2017)."""
    v_min: float = -10.0
    """Lowest atom of the categorical return's support (Bellemare et al. 2017's Atari value);
    choose the support from the task's reward scale and horizon (the protocols do)."""
    v_max: float = 10.0
    """Highest atom of the categorical return's support (Bellemare et al. 2017's Atari value)."""
    actor_learning_rate: float = 1e-3
    """DDPG: Adam step size of the actor; ``learning_rate`` is the critic's (TD3's DDPG baseline,
    Fujimoto et al. 2018, 1e-3 for both; Lillicrap et al. 2016 used 1e-4 for the actor, which
    learned InvertedPendulum about twice as slowly here: README)."""
    tau: float = 0.005
    """DDPG: soft target updates phi- <- tau phi + (1 - tau) phi- after every gradient step, for
    actor and critic (TD3's DDPG baseline; Lillicrap et al. 2016: 0.001); ``target_update_period``
    is not used."""
    action_noise: float = 0.1
    """``ddpg``: std of its Gaussian action noise, as a fraction of the action space's half
    range (high - low) / 2 (TD3's DDPG baseline, Fujimoto et al. 2018, scale by the largest
    action, the same for a symmetric range); the randomized critics add no action noise."""

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> LearnerConfig:
        """Build a config from a mapping; an unknown field is a ``ValueError`` naming it."""
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise ValueError(f"unknown config field {unknown[0]!r}; allowed fields: {allowed}")
        values = dict(values)
        if isinstance(values.get("hidden_sizes"), list):
            values["hidden_sizes"] = tuple(values["hidden_sizes"])
        return cls(**values)

    def replace(self, **changes: Any) -> LearnerConfig:
        """Return a copy with ``changes`` applied, checked like ``from_dict``."""
        return LearnerConfig.from_dict({**dataclasses.asdict(self), **changes})


def shared_config(configs: typing.Sequence[LearnerConfig]) -> LearnerConfig:
    """The config of seeds trained together: they may differ only in ``PER_SEED_FIELDS``.

    Returns the first; a field outside ``PER_SEED_FIELDS`` that differs is a ``ValueError``.
    """
    first = dataclasses.asdict(configs[0])
    for other in configs[1:]:
        for key, value in dataclasses.asdict(other).items():
            if key not in PER_SEED_FIELDS and value != first[key]:
                raise ValueError(
                    f"config field {key!r} differs between seeds trained together "
                    f"({first[key]!r} and {value!r}); only {list(PER_SEED_FIELDS)} may"
                )
    return configs[0]


def _type_matches(value: Any, annotation: Any) -> bool:
    """Whether ``value`` fits one of the plain annotations used by ``LearnerConfig``."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Union or isinstance(annotation, type(int | None)):
        return any(_type_matches(value, arg) for arg in args)
    if origin is tuple:
        return isinstance(value, tuple) and all(_type_matches(v, args[0]) for v in value)
    if annotation is type(None):
        return value is None
    if annotation is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, annotation)


_RANGES = {
    "learning_rate": (lambda v: v > 0, "> 0"),
    "batch_size": (lambda v: v >= 1, ">= 1"),
    "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "buffer_size": (lambda v: v >= 1, ">= 1"),
    "learning_starts": (lambda v: v >= 0, ">= 0"),
    "target_update_period": (lambda v: v >= 1, ">= 1"),
    "hidden_sizes": (lambda v: all(h >= 1 for h in v), "positive integers"),
    "epsilon": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "sigma": (lambda v: v > 0, "> 0"),
    "noise": (lambda v: v in NOISE_KINDS, f"one of {NOISE_KINDS}"),
    "resample": (
        lambda v: v is None or (v in RESAMPLE_KINDS if isinstance(v, str) else v >= 1),
        f"None, one of {RESAMPLE_KINDS} or an integer >= 1",
    ),
    "entropy_scale": (lambda v: v is None or v >= 0, "None or >= 0"),
    "prior_scale": (lambda v: v is None or v > 0, "None or > 0"),
    "hidden_prior_scale": (lambda v: v is None or v > 0, "None or > 0"),
    "optimizer": (lambda v: v in OPTIMIZERS, f"one of {OPTIMIZERS}"),
    "target_action": (lambda v: v in TARGET_ACTIONS, f"one of {TARGET_ACTIONS}"),
    "scale_learning_rate": (lambda v: v is None or v > 0, "None or > 0"),
    "num_heads": (lambda v: v >= 1, ">= 1"),
    "mask_prob": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "num_atoms": (lambda v: v >= 2, ">= 2"),
    "actor_learning_rate": (lambda v: v > 0, "> 0"),
    "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "action_noise": (lambda v: v >= 0, ">= 0"),
}


def check_fields(config: LearnerConfig) -> None:
    """Raise ``ValueError`` naming the first field of ``config`` with a wrong type or value."""
    hints = typing.get_type_hints(LearnerConfig)
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if not _type_matches(value, hints[f.name]):
            raise ValueError(
                f"config field {f.name!r} must be of type {f.type}, got {value!r} "
                f"of type {type(value).__name__}"
            )
        if f.name in _RANGES and not _RANGES[f.name][0](value):
            raise ValueError(
                f"config field {f.name!r} must be {_RANGES[f.name][1]}, got {value!r}"
            )
        if isinstance(value, int | float) and not math.isfinite(value):
            raise ValueError(f"config field {f.name!r} must be finite, got {value!r}")
    if config.v_min >= config.v_max:
        raise ValueError(
            f"config field 'v_min' must be below 'v_max', got {config.v_min!r} >= {config.v_max!r}"
        )

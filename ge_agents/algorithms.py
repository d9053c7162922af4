"""The named instances of the generic learner: each algorithm is three choices (Section 5).

=========  ====================  ==============================  ==========================
name       Z_theta(s, a)         q_phi(theta)                    acting
=========  ====================  ==============================  ==========================
dqn        point                 Dirac                           epsilon-greedy
noisynet   point                 Gaussian, Fortunato's: sigma    argmax, theta ~ q each step
                                 learned, one theta per pass
ge         Gaussian N(Q, sigma)  Gaussian, sigma = softplus(rho)  argmax, theta ~ q, its
                                 one theta per element           noise held 10 steps
ge-paper   as ge                 as ge, flat prior (eq. (7))     argmax, theta ~ q each step
bdqn       point                 ensemble of K heads, each with  one head per episode
                                 its own last hidden layer
c51        categorical, M atoms  Dirac                           epsilon-greedy on the mean
ge-categ.  categorical, M atoms  Gaussian, as ge                 argmax of the mean, as ge
=========  ====================  ==============================  ==========================

``ge-paper`` and ``ge-categorical-paper`` are presets: rows of ``ge`` and ``ge-categorical``
whose ``defaults`` are the paper's (``PAPER_GE``).

``ge-categorical`` is the paper's open question ("relax the Gaussian assumption on return
distributions"): GE's q and eq. (7), with C51's categorical Z and its cross-entropy likelihood.

The actor-critic instances (Section 4.4, ``ge_agents.actor_critic``) pair one of these critics
with a deterministic actor pi(s): ``ddpg`` (Dirac critic, Gaussian action noise),
``ddpg-noisynet`` and ``ddpg-ge`` (NoisyNet's and GE's critics, acting with pi(s) itself).

What makes GE differ from NoisyNet with ``noise="ge"`` is one line of the table below: its
return model is ``GaussianReturn``, whose loss is the Gaussian NLL, (Q - x)^2 / (2 sigma^2),
plus KL(q_phi || p) / |B| under the default Gaussian prior p (minus H(q_phi) / |B| under the
paper's flat prior, eq. (7)), and whose targets carry the sigma * eps sample of Z (Algorithm 2,
line 10); NoisyNet's point return drops all three (the paper's unification, Section 5); and by
default GE holds the noise of the theta it acts with for ``GE_HOLD`` steps (``defaults``),
where NoisyNet draws it every step. NoisyNet's q_phi is also
the one Fortunato et al. (2018) define, a second line: ``IndependentLinear``, the std learned
directly, one theta per forward pass of the minibatch, their initialisation.

Why GE escapes a bad start on the chain: while an agent is stuck, the weights that unvisited
states use get no data gradient, and the entropy term, which Adam rescales to steps of about the
learning rate, widens them steadily until exploration reaches the reward. Under the
paper's flat prior nothing stops that walk, on any task: the widths of weights the output
ignores grow without bound and the sampled network turns to noise. GE's default prior is
therefore Gaussian (``LearnerConfig.prior_scale``), which bounds every width by its prior's,
and narrower in the hidden layers than in the output layer (``hidden_prior_scale``), so that
the hidden features are nearly deterministic and the output layer's widths explore;
``prior_scale=None`` is the paper's flat prior (docs/ge-widths.md has the evidence).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import torch

from ge_agents.acting import (
    Acting,
    ActionNoise,
    EnsembleHead,
    EpsilonGreedy,
    Policy,
    SampledTheta,
)
from ge_agents.actor_critic import ActorCriticLearner
from ge_agents.config import LearnerConfig
from ge_agents.learner import Learner
from ge_agents.posteriors import DiracLinear, FactorizedLinear, GaussianLinear, IndependentLinear
from ge_agents.returns import CategoricalReturn, GaussianReturn, PointReturn
from ge_agents.saving import space_from_record, with_added_fields

NOISY_LAYERS = {
    "independent": IndependentLinear,
    "factorized": FactorizedLinear,
    "ge": GaussianLinear,
}
"""NoisyNet's q_phi for each ``LearnerConfig.noise``: Fortunato et al.'s two, or GE's."""
GE_HOLD = 10
"""Steps GE acts with one noise draw of theta ~ q (Algorithm 2 draws one every step,
``resample="step"``).
A fresh theta each step dithers, and a sparse reward needs a sampled policy followed long
enough to reach it; on Sparse MountainCar and Sparse Acrobot 10 was the one hold of 5, 8, 10,
12, 15 and 20 that matched DQN on both over eight seeds (with one prior for every layer, the
default then; docs/ge-widths.md)."""


@dataclass(frozen=True)
class Algorithm:
    """One instance of Algorithm 1, with every fact the package keeps about it."""

    name: str
    layer: Callable[[LearnerConfig], type]
    """q_phi(theta): the posterior layer class, given the config."""
    returns: Callable[[LearnerConfig], PointReturn | GaussianReturn]
    """Z_theta(s, a): the return model, given the config."""
    step_cost: float
    """Relative cost of one lockstep env step with its gradient step, ``dqn`` = 1: the runner
    orders jobs by it (measured with ``bench/agents.py``'s rates, 5 seeds on ChainMDP-v0 n=50;
    the ddpg family's on InvertedPendulum-v5)."""
    colour: str
    """Its colour in every figure (a matplotlib colour)."""
    acting: type[Acting]
    """The acting rule (``ge_agents.acting``): ``EpsilonGreedy``, ``SampledTheta``,
    ``EnsembleHead`` (q_phi uniform over ``num_heads`` heads, one per episode), or an actor's
    ``Policy`` or ``ActionNoise``."""
    defaults: Mapping[str, Any] = field(default_factory=lambda: {"resample": "step"})
    """The ``LearnerConfig`` fields this algorithm sets unless a config says otherwise
    (``resolve_config``); every row says when acting draws theta (``resample``)."""
    paper: str = ""

    @property
    def actor_critic(self) -> bool:
        """Continuous actions: the network is the critic Q_theta(s, a) of a deterministic actor."""
        return self.acting.continuous

    @property
    def regularized(self) -> bool:
        """Whether the loss has GE's KL term, and so a prior over theta (the GE family)."""
        return self.returns(LearnerConfig()).regularized

    def preset(self, name: str, paper: str, colour: str, **defaults: Any) -> Algorithm:
        """This algorithm under another name, with ``defaults`` over its own."""
        return dataclasses.replace(
            self, name=name, paper=paper, colour=colour, defaults={**self.defaults, **defaults}
        )

    def __reduce__(self):
        """Pickle by name (the choices are lambdas): an agent can be checkpointed whole."""
        return _named, (self.name,)


def _named(name: str) -> Algorithm:
    return ALGORITHMS[name]


def _rows(*algorithms: Algorithm) -> dict[str, Algorithm]:
    return {a.name: a for a in algorithms}


# Colours: distinct hues of the colorblind-safe Okabe-Ito set (seaborn's "colorblind"), brown
# and black for the categorical learners. Each DDPG variant shares the colour of the value
# learner its critic is: no protocol holds both (DDPG acts in a Box, the value learners in a
# discrete space).
_GE = Algorithm(
    "ge",
    layer=lambda c: GaussianLinear,
    returns=lambda c: GaussianReturn(c.sigma, noisy_targets=c.target_noise),
    step_cost=2.5,
    colour="#0173b2",  # blue
    acting=SampledTheta,
    defaults={"resample": GE_HOLD},
    paper="Tang & Agrawal 2018, Exploration by Distributional RL, Algorithm 2",
)
_GE_CATEGORICAL = Algorithm(
    "ge-categorical",
    layer=lambda c: GaussianLinear,
    returns=lambda c: CategoricalReturn(c.num_atoms, c.v_min, c.v_max, regularized=True),
    step_cost=4.1,
    colour="#000000",  # black
    acting=SampledTheta,
    defaults={"resample": GE_HOLD},
    paper="Tang & Agrawal 2018, conclusion: GE with the Gaussian Z relaxed to a categorical",
)
PAPER_GE = {"prior_scale": None, "sigma": 0.1, "resample": "step"}
"""What makes ``ge`` the paper's Algorithm 2 exactly: eq. (7)'s flat prior, the first author's
sigma 0.1, a fresh theta every step (the ``ge-paper`` preset)."""

ALGORITHMS: dict[str, Algorithm] = _rows(
    Algorithm(
        "dqn",
        layer=lambda c: DiracLinear,
        returns=lambda c: PointReturn(),
        step_cost=1.0,
        colour="#029e73",  # bluish green
        acting=EpsilonGreedy,
        paper="Mnih et al. 2013, Playing Atari with Deep Reinforcement Learning",
    ),
    Algorithm(
        "noisynet",
        layer=lambda c: NOISY_LAYERS[c.noise],
        returns=lambda c: PointReturn(),
        step_cost=2.3,
        colour="#de8f05",  # orange
        acting=SampledTheta,
        paper="Fortunato et al. 2018, Noisy Networks for Exploration",
    ),
    _GE,
    _GE.preset(
        "ge-paper",
        paper="Tang & Agrawal 2018, Algorithm 2 exactly: flat prior, sigma 0.1, theta each step",
        colour="#56b4e9",  # sky blue
        **PAPER_GE,
    ),
    Algorithm(
        "bdqn",
        layer=lambda c: DiracLinear,
        returns=lambda c: PointReturn(),
        step_cost=5.0,  # each head owns a hidden layer: ~6x dqn's weights
        colour="#cc78bc",  # reddish purple
        acting=EnsembleHead,
        paper="Osband et al. 2016, Deep Exploration via Bootstrapped DQN",
    ),
    Algorithm(
        "c51",
        layer=lambda c: DiracLinear,
        returns=lambda c: CategoricalReturn(c.num_atoms, c.v_min, c.v_max),
        step_cost=1.5,
        colour="#8c564b",  # brown
        acting=EpsilonGreedy,
        paper="Bellemare et al. 2017, A Distributional Perspective on Reinforcement Learning",
    ),
    _GE_CATEGORICAL,
    _GE_CATEGORICAL.preset(
        "ge-categorical-paper",
        paper="ge-categorical with the paper's flat prior and a fresh theta every step",
        colour="#949494",  # grey
        prior_scale=None,
        resample="step",
    ),
    Algorithm(
        "ddpg",
        layer=lambda c: DiracLinear,
        returns=lambda c: PointReturn(),
        step_cost=2.1,
        colour="#029e73",
        acting=ActionNoise,
        paper="Lillicrap et al. 2016, Continuous Control with Deep Reinforcement Learning",
    ),
    Algorithm(
        "ddpg-noisynet",
        layer=lambda c: NOISY_LAYERS[c.noise],
        returns=lambda c: PointReturn(),
        step_cost=3.7,
        colour="#de8f05",
        acting=Policy,
        paper="Tang & Agrawal 2018, Section 4.4, with NoisyNet's critic",
    ),
    Algorithm(
        "ddpg-ge",
        layer=lambda c: GaussianLinear,
        returns=lambda c: GaussianReturn(c.sigma, noisy_targets=c.target_noise),
        step_cost=3.9,
        colour="#0173b2",
        acting=Policy,
        paper="Tang & Agrawal 2018, Section 4.4, DDPG with a randomized (GE) critic",
    ),
)


def resolve_config(
    algorithm: str, config: LearnerConfig | Mapping[str, Any] | None = None
) -> LearnerConfig:
    """The config an agent of ``algorithm`` runs with: its row's defaults under ``config``.

    A mapping names the fields it sets, over the row's ``defaults``, over the dataclass's. A
    ``LearnerConfig`` is a whole config, taken as it is (start one from an algorithm's with
    ``resolve_config(algorithm).replace(...)``). Either way ``resample`` None means the row's.
    The learner, saved files, ``ge-train``'s ``run.json`` and ``ge-eval``'s ``resolved_config``
    all hold this result, so each says what ran.

    >>> resolve_config("ge-paper", {"learning_rate": 1e-4}).prior_scale is None
    True
    >>> resolve_config("ge").resample, resolve_config("noisynet").resample
    (10, 'step')
    """
    _check_name(algorithm)
    defaults = ALGORITHMS[algorithm].defaults
    if isinstance(config, LearnerConfig):
        config, defaults = dataclasses.asdict(config), {"resample": defaults["resample"]}
    values = {k: v for k, v in (config or {}).items() if not (k == "resample" and v is None)}
    return LearnerConfig.from_dict({**defaults, **values})


def _check_name(algorithm: str) -> None:
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {sorted(ALGORITHMS)}, got {algorithm!r}")


def action_mismatch(algorithm: str, action_space: gym.Space) -> tuple[str, list[str]] | None:
    """Why ``algorithm`` cannot act in ``action_space``: (its kind, the algorithms that can).

    The value learners need discrete actions, the ``ddpg`` family a ``Box``; None if it fits.
    """
    continuous = isinstance(action_space, gym.spaces.Box)
    if ALGORITHMS[algorithm].actor_critic == continuous:
        return None
    allowed = [name for name, a in ALGORITHMS.items() if a.actor_critic == continuous]
    return ("continuous" if continuous else "discrete"), allowed


def make_agent(
    algorithm: str,
    observation_space: gym.Space,
    action_space: gym.Space,
    config: LearnerConfig | Mapping[str, Any] | None = None,
    seed: int | Sequence[int] = 0,
    num_seeds: int = 1,
) -> Learner:
    """Build an agent of ``algorithm`` (one of ``ALGORITHMS``) for the given spaces.

    Args:
        algorithm: one of ``ALGORITHMS``: ``dqn``, ``noisynet``, ``ge``, ``ge-paper``, ``bdqn``,
            ``c51``, ``ge-categorical``, ``ge-categorical-paper``, ``ddpg``, ``ddpg-noisynet``,
            ``ddpg-ge``.
        observation_space: a ``Box`` (flattened).
        action_space: a ``Discrete`` for the value learners, a bounded one-dimensional ``Box``
            for the ``ddpg`` family.
        config: a mapping of ``LearnerConfig`` fields, applied over the algorithm's defaults
            (unknown fields are an error), or a whole ``LearnerConfig`` (``resolve_config``);
            or a list of them, one per seed, differing only in ``config.PER_SEED_FIELDS``.
        seed: one seed, or a list of seeds to train in lockstep.
        num_seeds: with an int ``seed``, train seeds ``seed .. seed + num_seeds - 1`` in lockstep.

    Returns:
        A ``Learner`` (an ``ActorCriticLearner`` for the ``ddpg`` family). With one int seed
        and ``num_seeds=1`` it is unbatched (``act`` takes one observation); otherwise every
        argument and result has a leading axis of S seeds.
    """
    _check_name(algorithm)
    if isinstance(config, list | tuple):
        config = [resolve_config(algorithm, c) for c in config]
    else:
        config = resolve_config(algorithm, config)
    batched = not isinstance(seed, int) or num_seeds != 1
    if isinstance(seed, int):
        if isinstance(num_seeds, bool) or not isinstance(num_seeds, int) or num_seeds < 1:
            raise ValueError(f"num_seeds must be an integer >= 1, got {num_seeds!r}")
        seeds = list(range(seed, seed + num_seeds))
    else:
        seeds = list(seed)
        if not seeds:
            raise ValueError("seed must be an int or a non-empty list of ints")
    learner = ActorCriticLearner if ALGORITHMS[algorithm].actor_critic else Learner
    return learner(ALGORITHMS[algorithm], observation_space, action_space, config, seeds, batched)


def load_agent(path) -> Learner:
    """Rebuild an agent from a file its ``save`` wrote, with no other argument.

    The file holds the algorithm, the config, the seeds and the spaces, so this is
    ``make_agent`` with what the file says, then ``load``: the same agent, random streams
    included (not the replay buffer). ``ge-train`` and ``ge-eval run --save-agents`` write
    such files (one seed each).
    """
    state = torch.load(path, weights_only=True)
    if "observation_space" not in state:
        raise ValueError(
            f"{path} does not record its spaces (saved by an older version): build the agent "
            "with make_agent and call its load()"
        )
    seeds = state["seeds"]
    agent = make_agent(
        state["algorithm"],
        space_from_record(state["observation_space"]),
        space_from_record(state["action_space"]),
        with_added_fields(state["config"], ALGORITHMS[state["algorithm"]].regularized),
        seed=seeds if state["batched"] else seeds[0],
    )
    agent.load(path)
    return agent

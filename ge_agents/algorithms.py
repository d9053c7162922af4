"""The named instances of the generic learner: each algorithm is three choices (Section 5).

=========  ====================  ==============================  ==========================
name       Z_theta(s, a)         q_phi(theta)                    acting
=========  ====================  ==============================  ==========================
dqn        point                 Dirac                           epsilon-greedy
noisynet   point                 Gaussian, Fortunato's: sigma    argmax, theta ~ q each step
                                 learned, one theta per pass
ge         Gaussian N(Q, sigma)  Gaussian, sigma = softplus(rho)  argmax, theta ~ q held
                                 one theta per element           10 steps (paper: each step)
bdqn       point                 ensemble of K heads, each with  one head per episode
                                 its own last hidden layer
c51        categorical, M atoms  Dirac                           epsilon-greedy on the mean
ge-categ.  categorical, M atoms  Gaussian, as ge                 argmax of the mean, as ge
=========  ====================  ==============================  ==========================

``ge-categorical`` is the paper's open question ("relax the Gaussian assumption on return
distributions"): GE's q and eq. (7), with C51's categorical Z and its cross-entropy likelihood.

The actor-critic instances (Section 4.4, ``ge_agents.actor_critic``) pair one of these critics
with a deterministic actor pi(s): ``ddpg`` (Dirac critic, Gaussian action noise),
``ddpg-noisynet`` and ``ddpg-ge`` (NoisyNet's and GE's critics, acting with pi(s) itself).

What makes GE differ from NoisyNet with ``noise="ge"`` is one line of the table below: its
return model is ``GaussianReturn``, whose loss is the Gaussian NLL minus H(q_phi) / |B| (eq. (7))
and whose targets carry the sigma * eps sample of Z (Algorithm 2, line 10); NoisyNet's point
return drops both (the paper's unification, Section 5); and by default GE holds each theta it
acts with for ``GE_HOLD`` steps, where NoisyNet draws one every step. NoisyNet's q_phi is also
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

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import torch

from ge_agents.actor_critic import ActorCriticLearner
from ge_agents.config import LearnerConfig
from ge_agents.learner import Learner, space_from_record, with_added_fields
from ge_agents.posteriors import DiracLinear, FactorizedLinear, GaussianLinear, IndependentLinear
from ge_agents.returns import CategoricalReturn, GaussianReturn, PointReturn

NOISY_LAYERS = {
    "independent": IndependentLinear,
    "factorized": FactorizedLinear,
    "ge": GaussianLinear,
}
"""NoisyNet's q_phi for each ``LearnerConfig.noise``: Fortunato et al.'s two, or GE's."""
GE_HOLD = 10
"""Steps GE acts with one theta ~ q (Algorithm 2 draws one every step, ``resample="step"``).
A fresh theta each step dithers, and a sparse reward needs a sampled policy followed long
enough to reach it; on Sparse MountainCar and Sparse Acrobot 10 was the one hold of 5, 8, 10,
12, 15 and 20 that matched DQN on both over eight seeds (with one prior for every layer, the
default then; docs/ge-widths.md)."""


@dataclass(frozen=True)
class Algorithm:
    """One instance of Algorithm 1."""

    name: str
    layer: Callable[[LearnerConfig], type]
    """q_phi(theta): the posterior layer class, given the config."""
    returns: Callable[[LearnerConfig], PointReturn | GaussianReturn]
    """Z_theta(s, a): the return model, given the config."""
    epsilon_greedy: bool = False
    """Acting: take a uniformly random action with probability ``epsilon``."""
    ensemble: bool = False
    """q_phi is uniform over ``num_heads`` heads; act with one head per episode."""
    actor_critic: bool = False
    """Continuous actions: the network is the critic Q_theta(s, a) of a deterministic actor."""
    action_noise: bool = False
    """Actor-critic acting: add Gaussian noise to pi(s) (else act with pi(s) itself)."""
    resample: str | int = "step"
    """When acting draws theta ~ q unless ``LearnerConfig.resample`` says: ``step``, or an
    integer k (held for k steps of an episode)."""
    paper: str = ""

    @property
    def regularized(self) -> bool:
        """Whether the loss has GE's KL term, and so a prior over theta (the GE family)."""
        return self.returns(LearnerConfig()).regularized

    def __reduce__(self):
        """Pickle by name (the choices are lambdas): an agent can be checkpointed whole."""
        return _named, (self.name,)


def _named(name: str) -> Algorithm:
    return ALGORITHMS[name]


ALGORITHMS: dict[str, Algorithm] = {
    "dqn": Algorithm(
        "dqn",
        layer=lambda c: DiracLinear,
        returns=lambda c: PointReturn(),
        epsilon_greedy=True,
        paper="Mnih et al. 2013, Playing Atari with Deep Reinforcement Learning",
    ),
    "noisynet": Algorithm(
        "noisynet",
        layer=lambda c: NOISY_LAYERS[c.noise],
        returns=lambda c: PointReturn(),
        paper="Fortunato et al. 2018, Noisy Networks for Exploration",
    ),
    "ge": Algorithm(
        "ge",
        layer=lambda c: GaussianLinear,
        returns=lambda c: GaussianReturn(c.sigma, noisy_targets=c.target_noise),
        resample=GE_HOLD,
        paper="Tang & Agrawal 2018, Exploration by Distributional RL, Algorithm 2",
    ),
    "bdqn": Algorithm(
        "bdqn",
        layer=lambda c: DiracLinear,
        returns=lambda c: PointReturn(),
        ensemble=True,
        paper="Osband et al. 2016, Deep Exploration via Bootstrapped DQN",
    ),
    "c51": Algorithm(
        "c51",
        layer=lambda c: DiracLinear,
        returns=lambda c: CategoricalReturn(c.num_atoms, c.v_min, c.v_max),
        epsilon_greedy=True,
        paper="Bellemare et al. 2017, A Distributional Perspective on Reinforcement Learning",
    ),
    "ge-categorical": Algorithm(
        "ge-categorical",
        layer=lambda c: GaussianLinear,
        returns=lambda c: CategoricalReturn(c.num_atoms, c.v_min, c.v_max, regularized=True),
        resample=GE_HOLD,
        paper="Tang & Agrawal 2018, conclusion: GE with the Gaussian Z relaxed to a categorical",
    ),
    "ddpg": Algorithm(
        "ddpg",
        layer=lambda c: DiracLinear,
        returns=lambda c: PointReturn(),
        actor_critic=True,
        action_noise=True,
        paper="Lillicrap et al. 2016, Continuous Control with Deep Reinforcement Learning",
    ),
    "ddpg-noisynet": Algorithm(
        "ddpg-noisynet",
        layer=lambda c: NOISY_LAYERS[c.noise],
        returns=lambda c: PointReturn(),
        actor_critic=True,
        paper="Tang & Agrawal 2018, Section 4.4, with NoisyNet's critic",
    ),
    "ddpg-ge": Algorithm(
        "ddpg-ge",
        layer=lambda c: GaussianLinear,
        returns=lambda c: GaussianReturn(c.sigma, noisy_targets=c.target_noise),
        actor_critic=True,
        paper="Tang & Agrawal 2018, Section 4.4, DDPG with a randomized (GE) critic",
    ),
}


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
        algorithm: one of ``ALGORITHMS``: ``dqn``, ``noisynet``, ``ge``, ``bdqn``, ``c51``,
            ``ge-categorical``, ``ddpg``, ``ddpg-noisynet``, ``ddpg-ge``.
        observation_space: a ``Box`` (flattened).
        action_space: a ``Discrete`` for the value learners, a bounded one-dimensional ``Box``
            for the ``ddpg`` family.
        config: a ``LearnerConfig`` or a mapping of its fields (unknown fields are an error);
            or a list of them, one per seed, differing only in ``config.PER_SEED_FIELDS``.
        seed: one seed, or a list of seeds to train in lockstep.
        num_seeds: with an int ``seed``, train seeds ``seed .. seed + num_seeds - 1`` in lockstep.

    Returns:
        A ``Learner`` (an ``ActorCriticLearner`` for the ``ddpg`` family). With one int seed
        and ``num_seeds=1`` it is unbatched (``act`` takes one observation); otherwise every
        argument and result has a leading axis of S seeds.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {sorted(ALGORITHMS)}, got {algorithm!r}")
    if isinstance(config, list | tuple):
        config = [
            c if isinstance(c, LearnerConfig) else LearnerConfig.from_dict(c) for c in config
        ]
    elif config is None:
        config = LearnerConfig()
    elif not isinstance(config, LearnerConfig):
        config = LearnerConfig.from_dict(config)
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

"""Acting rules: how an agent picks its actions, one small object per kind.

An algorithm's row names its rule; the learner builds one per agent, with the agent's per-seed
configs and random streams, and calls its hooks. The rule keeps its own per-seed state (held
noise counts, heads) and writes it into saved files (``state``, ``load``).

===================  ==========================================  ============================
rule                 acting (``explore=True``)                   evaluation (``explore=False``)
===================  ==========================================  ============================
``EpsilonGreedy``    argmax, a uniform action with prob. epsilon argmax
``SampledTheta``     argmax under theta ~ q, its noise drawn     argmax under the mean of q
                     each step or held (``resample``)
``EnsembleHead``     argmax of the episode's head                argmax of the heads' mean
``Policy``           pi(s)                                       pi(s)
``ActionNoise``      pi(s) + Gaussian noise, clipped             pi(s)
===================  ==========================================  ============================

The hooks, in the order a step calls them: ``noise`` and ``values`` (which theta and which head
the action values come from) and ``explore`` (the action taken instead of the greedy one) when
acting; ``masks`` (which heads train on the transition) and ``observed`` (episodes that begin,
held noise that is due) when observing. Every draw comes from the seed's own stream, so the
order of the hooks is the order of the draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

from ge_agents.config import LearnerConfig
from ge_agents.posteriors import Noise

if TYPE_CHECKING:
    from ge_agents.networks import QNetwork


class Acting:
    """Greedy in the action values of the mean of q, one head: the hooks every rule has."""

    num_heads = 1
    """The heads K of the network (an ensemble's), whose values ``values`` reduces to one."""
    continuous = False
    """Whether the rule acts in a ``Box`` with an actor pi(s) (the ``ddpg`` family)."""

    def __init__(
        self,
        configs: Sequence[LearnerConfig],
        action_space: gym.Space,
        rngs: Sequence[np.random.Generator],
        generators: Sequence[torch.Generator],
    ):
        self.num_seeds, self.rngs, self.generators = len(configs), rngs, generators

    def start_episodes(self, seeds: np.ndarray, network: QNetwork) -> None:
        """The listed seeds begin an episode (all of them when the agent is built)."""

    def observed(self, done: np.ndarray, network: QNetwork) -> None:
        """After each step, ``done`` (S,) where a seed's episode ended: those begin anew."""
        if done.any():
            self.start_episodes(np.flatnonzero(done), network)

    def noise(self, explore: bool) -> Noise:
        """Which theta the action values come from: the mean of q (for a Dirac q, phi)."""
        return Noise.MEAN

    def values(self, q: torch.Tensor, explore: bool) -> torch.Tensor:
        """The action values (S, A) the rule acts on, from the network's (S, K, A)."""
        return q[:, 0]

    def explore(self, actions: np.ndarray) -> np.ndarray:
        """The actions (S, ...) taken when exploring, given the greedy ones: those."""
        return actions

    def masks(self) -> np.ndarray:
        """Which of the K heads train on a new transition, (S, K): all."""
        return np.ones((self.num_seeds, self.num_heads))

    def state(self) -> dict[str, Any]:
        """The rule's per-seed state for a saved file (tensors with a leading seed axis)."""
        return {}

    def load(self, state: dict[str, Any]) -> None:
        """Restore what ``state`` wrote, from a saved file's mapping."""


class EpsilonGreedy(Acting):
    """``dqn``, ``c51``: greedy, but a uniformly random action with probability ``epsilon``.

    One uniform u per seed from its stream: it explores if u < epsilon, and then takes action
    floor(A u / epsilon), uniform given u < epsilon (one draw where two would do).
    """

    def __init__(self, configs, action_space, rngs, generators):
        super().__init__(configs, action_space, rngs, generators)
        self.epsilons, self.num_actions = [c.epsilon for c in configs], int(action_space.n)

    def explore(self, actions: np.ndarray) -> np.ndarray:
        """Each seed's action, replaced by a uniform one with probability epsilon."""
        num_actions = self.num_actions
        for s, (rng, epsilon) in enumerate(zip(self.rngs, self.epsilons, strict=True)):
            u = rng.random()
            if u < epsilon:
                actions[s] = min(int(num_actions * u / epsilon), num_actions - 1)
        return actions


class SampledTheta(Acting):
    """NoisyNet, GE: greedy under a sampled theta = mu + sigma_theta eps ~ q (Thompson sampling).

    ``resample`` says when the noise eps is drawn: every ``step`` (Algorithm 2), once per
    ``episode``, or an integer k, at the start of each episode and after every k steps of it
    (``episode_steps`` counts them per seed). A held eps still gives a new theta after every
    update, as mu and sigma_theta move. Evaluation acts under the mean of q.
    """

    def __init__(self, configs, action_space, rngs, generators):
        super().__init__(configs, action_space, rngs, generators)
        self.resample = configs[0].resample
        self.episode_steps = np.zeros(self.num_seeds, dtype=np.int64)

    def start_episodes(self, seeds: np.ndarray, network: QNetwork) -> None:
        """Draw the listed seeds' held noise (unless it is drawn every step)."""
        if self.resample != "step":
            network.resample(torch.as_tensor(seeds), self.generators)

    def observed(self, done: np.ndarray, network: QNetwork) -> None:
        """New episodes draw their noise; ``resample=k``: so do seeds that held it k steps.

        An episode just begun counts 0 steps (it drew anew).
        """
        super().observed(done, network)
        if not isinstance(self.resample, int):
            return
        self.episode_steps = np.where(done, 0, self.episode_steps + 1)
        due = np.flatnonzero(~done & (self.episode_steps % self.resample == 0))
        if due.size:
            network.resample(torch.as_tensor(due), self.generators)

    def noise(self, explore: bool) -> Noise:
        """The mean in evaluation, else fresh noise or the held noise (``resample``)."""
        if not explore:
            return Noise.MEAN
        return Noise.SAMPLE if self.resample == "step" else Noise.HELD

    def state(self) -> dict[str, Any]:
        """``episode_steps``: each seed's steps of its hold."""
        return {"episode_steps": torch.from_numpy(self.episode_steps.copy())}

    def load(self, state: dict[str, Any]) -> None:
        """Files of earlier versions have no ``episode_steps``: only held noise needs them."""
        if "episode_steps" in state:
            self.episode_steps = state["episode_steps"].numpy().copy()


class EnsembleHead(Acting):
    """Bootstrapped DQN: q is uniform over K heads; act with one head per episode.

    Each seed draws its episode's head from its stream, and each head trains on a transition
    with probability ``mask_prob`` (Osband et al. 2016). Evaluation acts on the heads' mean.
    """

    def __init__(self, configs, action_space, rngs, generators):
        super().__init__(configs, action_space, rngs, generators)
        self.num_heads, self.mask_prob = configs[0].num_heads, configs[0].mask_prob
        self.heads = np.zeros(self.num_seeds, dtype=np.int64)

    def start_episodes(self, seeds: np.ndarray, network: QNetwork) -> None:
        """Draw the listed seeds' heads, uniformly."""
        for s in seeds:
            self.heads[s] = self.rngs[s].integers(self.num_heads)

    def values(self, q: torch.Tensor, explore: bool) -> torch.Tensor:
        """The episode's head's values when exploring, else the mean of the heads'."""
        if explore:
            return q[torch.arange(self.num_seeds), torch.from_numpy(self.heads)]
        return q.mean(dim=1)

    def masks(self) -> np.ndarray:
        """A Bernoulli(``mask_prob``) mask over the heads per seed."""
        return np.stack([rng.random(self.num_heads) < self.mask_prob for rng in self.rngs])

    def state(self) -> dict[str, Any]:
        """``heads``: each seed's head of its episode."""
        return {"heads": torch.from_numpy(self.heads.copy())}

    def load(self, state: dict[str, Any]) -> None:
        """Restore each seed's head."""
        self.heads = state["heads"].numpy().copy()


class Policy(Acting):
    """``ddpg-noisynet``, ``ddpg-ge``: act with the actor's pi(s) itself.

    The exploration comes from the sampled critics the actor follows, not from acting.
    """

    continuous = True


class ActionNoise(Policy):
    """``ddpg``: pi(s) plus Gaussian noise N(0, (``action_noise`` h)^2), clipped to the bounds.

    h = (high - low) / 2 is the action space's half range; seed s's noise comes from its stream.
    """

    def __init__(self, configs, action_space, rngs, generators):
        super().__init__(configs, action_space, rngs, generators)
        low, high = action_space.low.astype(np.float32), action_space.high.astype(np.float32)
        self.low, self.high = low, high
        self.noise_std = (configs[0].action_noise * (high - low) / 2).astype(np.float64)

    def explore(self, actions: np.ndarray) -> np.ndarray:
        """pi(s) + noise, clipped to [low, high]."""
        noise = np.stack([rng.normal(0.0, self.noise_std) for rng in self.rngs])
        return np.clip(actions + noise, self.low, self.high).astype(np.float32)

"""DDPG with randomized critics (Section 4.4): the value learner's critic, plus an actor.

The critic is the value learner's network, loss and gradient step, reading (s, a) side by side
and giving one value: ``ActorCriticLearner`` is a ``Learner`` whose greedy action a' of the
target is the target actor's pi-(s'), so ``ddpg``, ``ddpg-noisynet`` and ``ddpg-ge`` differ
exactly as ``dqn``, ``noisynet`` and ``ge`` do, in q_phi(theta) and Z_theta(s, a). The GE critic
is trained by eq. (7) as in Algorithm 2 with a' = pi-(s').

The actor pi(s) = c + h tanh(f(s)) is a deterministic ReLU MLP of Dirac layers (the same
``QNetwork`` class), its output scaled to the action bounds [c - h, c + h]. After every critic
step it takes one Adam step on -mean_j Q_theta(s_j, pi(s_j)) with one theta ~ q_phi drawn for the
whole update (a fresh one each update, so the actor follows one sampled critic: the paper's "at
each update we sample a parameter"); then both targets move softly, phi- <- tau phi +
(1 - tau) phi- (Lillicrap et al. 2016). ``ddpg`` explores with Gaussian action noise; the
randomized critics add none and act with pi(s) itself: their exploration comes only from the
sampled critics the actor follows.

Choices the paper leaves open, with their sources: TD3's DDPG baseline (Fujimoto et al. 2018)
for the step sizes (1e-3 for actor and critic), tau = 0.005 and the Gaussian action noise
N(0, (0.1 h)^2), clipped to the bounds; Lillicrap et al. (2016) for gamma 0.99 and batch 64
(their actor step 1e-4 and tau 0.001 learned InvertedPendulum about twice as slowly here); this
package's 2 x 100 MLPs (Lillicrap used 400 x 300) with the action entering the critic's first
layer (Lillicrap: the second) and PyTorch's default initialisation.

Both gradients are derived by hand, as the value learner's: the critic's is the value
learner's, the actor's goes back through the sampled critic (``QNetwork.held_input_gradient``);
``actor_loss`` keeps autograd's as the reference.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

from ge_agents.config import LearnerConfig
from ge_agents.learner import Learner, StepNoise
from ge_agents.networks import QNetwork
from ge_agents.optimizers import make_optimizer, network_step
from ge_agents.posteriors import DiracLinear, Noise

if TYPE_CHECKING:
    from ge_agents.algorithms import Algorithm


class ActorCriticLearner(Learner):
    """S seeds of DDPG with a critic q_phi(theta), trained in lockstep; see the module doc.

    ``act`` returns float actions of shape (S, action_dim) (or (action_dim,) unbatched).
    """

    def __init__(
        self,
        algorithm: Algorithm,
        observation_space: gym.Space,
        action_space: gym.Space,
        config: LearnerConfig | Sequence[LearnerConfig],
        seeds: Sequence[int],
        batched: bool,
    ):
        super().__init__(algorithm, observation_space, action_space, config, seeds, batched)
        config = self.config  # the fields seeds share
        self.actor = QNetwork(
            DiracLinear,
            self.obs_dim,
            self.action_dim,
            config.hidden_sizes,
            self.generators,
            rho=0.0,
        )
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.actor_optimizer = make_optimizer(self.actor.phi, config.actor_learning_rate)
        low, high = action_space.low.astype(np.float32), action_space.high.astype(np.float32)
        self.center = torch.from_numpy((high + low) / 2)
        self.half_range = torch.from_numpy((high - low) / 2)
        self._actor_noise = [None] * len(self.actor.layers)  # Dirac layers draw nothing
        gradient = torch.zeros_like(self.actor.phi)
        self._actor_gradient = gradient, self.actor.split(gradient)

    def _check_spaces(self, observation_space: gym.Space, action_space: gym.Space):
        """Set ``action_dim`` and return (obs_dim, 1): the critic gives one value per (s, a)."""
        if not isinstance(action_space, gym.spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(
                f"action_space must be a one-dimensional gymnasium.spaces.Box, got {action_space}"
            )
        if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
            raise ValueError(f"action_space must have finite bounds, got {action_space}")
        if not isinstance(observation_space, gym.spaces.Box):
            raise ValueError(
                f"observation_space must be gymnasium.spaces.Box, got {observation_space}"
            )
        self.action_dim = int(action_space.shape[0])
        return int(np.prod(observation_space.shape)), 1

    # ---- acting -------------------------------------------------------------------------------

    def policy(self, actor: QNetwork, params, obs: torch.Tensor) -> torch.Tensor:
        """pi(s) = c + h tanh(f(s)) of observations (S, B, obs_dim), shape (S, B, action_dim)."""
        out = actor.q(params, obs, Noise.MEAN, None)[:, :, 0]
        return torch.addcmul(self.center, self.half_range, torch.tanh(out))

    @torch.no_grad()
    def act(self, obs, explore: bool = True):
        """pi(s), which the acting rule explores from when ``explore`` (``ddpg``: adds noise)."""
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(self.num_seeds, 1, -1)
        actions = self.policy(self.actor, self.actor.cached_params(), obs)[:, 0].numpy()
        if explore:
            actions = self.acting.explore(actions)
        return actions if self.batched else actions[0]

    def q_values(self, obs, explore: bool = True) -> np.ndarray:
        """Not defined for continuous actions: use ``act``."""
        raise TypeError("an actor-critic agent has no table of action values; use act()")

    # ---- learning -----------------------------------------------------------------------------

    def _inputs(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The critic reads the observation and the action side by side."""
        return torch.cat([batch["obs"], batch["action"]], dim=-1)

    def _action_index(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The critic's one output is the value of the taken action."""
        return batch["obs"].new_zeros(batch["obs"].shape[:2] + (1, 1), dtype=torch.int64)

    def _next_outputs(self, batch: dict[str, torch.Tensor], noise: StepNoise) -> torch.Tensor:
        """Q_theta-_j(s'_j, pi-(s'_j)), theta-_j ~ q_phi- per element, shape (S, B, 1, 1)."""
        next_obs = batch["next_obs"]
        next_action = self.policy(self.actor_target, self.actor_target.cached_params(), next_obs)
        params = self.target.cached_params()
        inputs = torch.cat([next_obs, next_action], dim=-1)
        return self.target.q(params, inputs, Noise.SAMPLE, None, noise.target)

    def actor_loss(self, obs: torch.Tensor) -> torch.Tensor:
        """-mean_j Q_theta(s_j, pi(s_j)) per seed (S,) under the critic's held theta.

        Plain autograd: the reference for ``actor_gradient``, which the update uses.
        """
        critic_params = self.online.cached_params()
        action = self.policy(self.actor, self.actor.params(), obs)
        inputs = torch.cat([obs, action], dim=-1)
        return -self.online.q(critic_params, inputs, Noise.HELD, None).mean(dim=(1, 2, 3))

    @torch.no_grad()
    def actor_gradient(self, obs: torch.Tensor) -> torch.Tensor:
        """The gradient of ``actor_loss(obs).sum()`` in the actor's phi (S, P), by hand.

        Back from the critic's held theta to its action input, through a = c + h tanh(y), then
        the actor's own layers; the result is a buffer that the next call overwrites.
        """
        S, B = obs.shape[:2]
        out, tape = self.actor.sample_forward(obs, self._actor_noise)
        squashed = torch.tanh(out[:, :, 0])
        action = torch.addcmul(self.center, self.half_range, squashed)
        dq = obs.new_full((S, B, 1, 1), -1.0 / B)
        _, d_inputs = self.online.held_input_gradient(torch.cat([obs, action], dim=-1), dq)
        d_action = d_inputs[..., self.obs_dim :]
        d_out = d_action.mul_(self.half_range).mul_(1 - squashed.square())
        self.actor.sample_backward(tape, d_out.unsqueeze(2), None, self._actor_gradient[1])
        return self._actor_gradient[0]

    def _actor_step(self, obs: torch.Tensor) -> None:
        """Draw one theta ~ q_phi per seed, then one Adam step of the actor through it."""
        self.online.resample(torch.arange(self.num_seeds), self.generators)
        self.actor.phi.grad = self.actor_gradient(obs)
        network_step(self.actor_optimizer, self.actor)

    def update(self) -> dict[str, float]:
        """A critic step, an actor step and soft target updates (once ``learning_starts``).

        Returns ``{"loss": the critic's loss, mean over seeds}`` after a step, else ``{}``.
        """
        if not self._learning():
            return {}
        batch = self._sample()
        loss = self._gradient_step(batch)
        self._actor_step(batch["obs"])
        self.soft_update()
        return {"loss": loss}

    @torch.no_grad()
    def soft_update(self) -> None:
        """phi- <- tau phi + (1 - tau) phi-, for critic and actor."""
        for online, target in ((self.online, self.target), (self.actor, self.actor_target)):
            target.phi.lerp_(online.phi, self.config.tau)

    def sync_target(self) -> None:
        """Hard copies of both networks into their targets."""
        super().sync_target()
        self.actor_target.load_state_dict(self.actor.state_dict())

    # ---- saving -------------------------------------------------------------------------------

    def _parts(self) -> dict[str, Any]:
        """The value learner's parts (the critic's) plus the actor's."""
        return {
            **super()._parts(),
            "action_dim": self.action_dim,
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
        }

    def _restore(self, state: dict[str, Any]) -> None:
        """Set the critic's parts, then the actor's."""
        super()._restore(state)
        self.actor.load_state_dict(state["actor"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])

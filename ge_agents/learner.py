"""Algorithm 1 of the paper, written once, for S seeds trained in lockstep.

An agent is three choices (Section 5): a return distribution Z_theta(s, a) (``ge_agents.returns``),
a parameter distribution q_phi(theta) (``ge_agents.posteriors``) and an acting rule
(``ge_agents.acting``). The ``Learner`` composes them with a replay buffer and a target copy;
``ge_agents.algorithms`` names the choices; the optimizer step is ``ge_agents.optimizers``'s
and the saved file's format ``ge_agents.saving``'s. Every tensor carries a leading seed axis S,
every seed owns a ``np.random.Generator`` and a ``torch.Generator`` derived from its seed
alone, and the per-seed losses are summed, so seed s follows the same run whichever seeds
share its batch: bit for bit with one torch thread (``ge_agents.networks`` says how), as the
package runs. Adam is elementwise, so summing the losses keeps the seeds' updates apart.

Deviations from the paper, each with its reason:

1. The target network is synced every ``target_update_period`` env steps after that step's
   gradient step (Algorithm 2, lines 13-14); before ``learning_starts`` no gradient step is taken.
2. Bootstrapped DQN acts greedily on the mean of its heads when ``explore=False``; the paper
   does not say how to evaluate an ensemble, and the mean is deterministic.
3. GE's KL(q || p) term (-H(q) under eq. (7)'s flat prior) is divided by the replay size |B|:
   eq. (7) sums the NLL over B and the minibatch estimate of it is a mean, so both terms are
   scaled alike. GE's default loss is thus the Gaussian NLL + KL(q || p) / |B| (deviation 4),
   and NLL - H(q) / |B| with the paper's flat prior.
4. GE's default prior over theta is N(0, c^2 / fan_in), c = 3 in the output layer
   (``prior_scale``) and 0.3 in the hidden layers (``hidden_prior_scale``), not eq. (7)'s flat
   prior, and its default sigma is 0.01: under Adam the flat prior lets the widths of weights
   the output ignores grow without bound, and GE then loses to DQN on the sparse tasks; with
   c = 3 in every layer the hidden units' inputs are mostly noise and Sparse Acrobot runs
   stalled (docs/ge-widths.md). ``prior_scale=None, sigma=0.1, resample="step"`` is the paper's
   algorithm.
5. Bootstrapped DQN's loss is the mean squared TD error over the minibatch's (transition, head)
   pairs whose mask is 1, so the shared torso's gradient is the mean over those pairs of each
   pair's gradient: the sum of what the heads pass back, where Osband et al. (2016) scale that
   sum by 1 / K. Adam's per-entry normalisation cancels a constant factor, so under Adam both
   take the same steps (up to Adam's epsilon); under ``optimizer="sgd"`` the torso would move K
   times as far here.
6. GE holds the noise eps of the theta = mu + softplus(rho) eps it acts with for 10 steps of an
   episode, where Algorithm 2 draws it every step (``resample``; theta still moves with every
   update inside the hold): with fresh noise each step it dithers, and on Sparse MountainCar 1
   of 16 seeds reached the goal in its last 20 episodes (the noise held 10 steps: 11; DQN: 9;
   docs/ge-widths.md).

The gradient step does not use autograd: the loss's gradient is derived by hand, layer by layer
(``QNetwork.sample_backward``), which spares autograd's bookkeeping; ``loss`` keeps the
plain autograd version of the same loss as the reference the tests compare it with. All the
normals of one step (online theta_j, target theta-_j, the sigma eps of the targets) are drawn in
one call per seed, into a buffer reused from step to step.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from ge_agents import saving
from ge_agents.buffers import ReplayBuffer
from ge_agents.config import LearnerConfig, shared_config
from ge_agents.diagnostics import Diagnostics
from ge_agents.networks import ROW_ALIGNMENT, QNetwork
from ge_agents.optimizers import make_optimizer, network_step
from ge_agents.posteriors import Noise

if TYPE_CHECKING:
    from ge_agents.algorithms import Algorithm


def seed_streams(seed: int) -> tuple[np.random.Generator, torch.Generator]:
    """Return the numpy and torch random streams of one seed, derived from it alone."""
    numpy_seq, torch_seq = np.random.SeedSequence(seed).spawn(2)
    generator = torch.Generator().manual_seed(int(torch_seq.generate_state(1, np.uint64)[0]))
    return np.random.default_rng(numpy_seq), generator


def _check_spaces(observation_space: gym.Space, action_space: gym.Space) -> tuple[int, int]:
    """Return (obs_dim, num_actions), or raise ``ValueError`` for spaces the learner cannot use."""
    if not isinstance(action_space, gym.spaces.Discrete):
        raise ValueError(f"action_space must be gymnasium.spaces.Discrete, got {action_space}")
    if not isinstance(observation_space, gym.spaces.Box):
        raise ValueError(
            f"observation_space must be gymnasium.spaces.Box, got {observation_space}"
        )
    return int(np.prod(observation_space.shape)), int(action_space.n)


class StepNoise(NamedTuple):
    """The standard normals of one gradient step."""

    online: list[torch.Tensor | None]
    """Per layer of the online network, for theta_j ~ q_phi."""
    target: list[torch.Tensor | None]
    """Per layer of the target network, for theta-_j ~ q_phi-."""
    returns: torch.Tensor | None
    """(S, B, K), for the targets' sigma eps (None for a return model without target noise)."""


class Learner:
    """S independent agents of one algorithm, trained in lockstep as one batched network.

    With ``batched=False`` (one seed) ``act`` takes one observation and returns an int, and
    ``observe`` takes scalars; with ``batched=True`` every argument has a leading axis of S.
    ``config`` may be one config per seed, differing only in ``config.PER_SEED_FIELDS`` (grid
    points of a sweep trained in one batch); each seed then trains exactly as it would alone.
    """

    action_dim: int | None = None
    """The size of a continuous action, an input of the network (None: discrete actions)."""

    def __init__(
        self,
        algorithm: Algorithm,
        observation_space: gym.Space,
        action_space: gym.Space,
        config: LearnerConfig | Sequence[LearnerConfig],
        seeds: Sequence[int],
        batched: bool,
    ):
        self.seeds = [int(s) for s in seeds]
        configs = list(config) if isinstance(config, Sequence) else [config] * len(seeds)
        self.seed_configs = configs  # resolved for the algorithm (``resolve_config``)
        if any(c.resample is None for c in configs):
            raise ValueError("resample is None: resolve the config with resolve_config first")
        if len(self.seed_configs) != len(self.seeds):
            raise ValueError(f"{len(self.seed_configs)} configs for {len(self.seeds)} seeds")
        self.algorithm, self.config = algorithm, shared_config(self.seed_configs)
        self.batched, self.num_seeds = batched, len(self.seeds)
        self.learning_rates = [c.learning_rate for c in self.seed_configs]
        self.obs_dim, self.num_actions = self._check_spaces(observation_space, action_space)
        self.observation_space, self.action_space = observation_space, action_space
        self.rngs, self.generators = map(list, zip(*map(seed_streams, self.seeds), strict=True))
        self.acting = algorithm.acting(self.seed_configs, action_space, self.rngs, self.generators)
        self.num_heads = self.acting.num_heads
        self.returns = algorithm.returns(self.config)
        if hasattr(self.returns, "sigma"):  # one sigma per seed
            sigmas = tuple(c.sigma for c in self.seed_configs)
            self.returns = dataclasses.replace(self.returns, sigma=sigmas)
        self.online = QNetwork(
            algorithm.layer(self.config),
            self.obs_dim + (self.action_dim or 0),
            self.num_actions * self.returns.outputs_per_action,
            self.config.hidden_sizes,
            self.generators,
            [c.rho for c in self.seed_configs],
            self.num_heads,
            prior_scale=self.config.prior_scale if self.returns.regularized else None,
            head_hidden_layer=self.config.head_hidden_layer,
            hidden_prior_scale=self.config.hidden_prior_scale,
        )
        self.target = copy.deepcopy(self.online).requires_grad_(False)
        self._noise_buffer = self._gradient = None
        self.optimizer = make_optimizer(
            self.online.phi, self.config.learning_rate, self.config.optimizer
        )
        self.buffer = ReplayBuffer(
            self.num_seeds, self.config.buffer_size, self.obs_dim, self.num_heads, self.action_dim
        )
        self.env_steps, self.updates = 0, 0
        self.log = Diagnostics(self.num_seeds)
        self.acting.start_episodes(np.arange(self.num_seeds), self.online)

    _check_spaces = staticmethod(_check_spaces)

    @property
    def _mean_target_action(self) -> bool:
        """Whether the target's a' is greedy on the mean of q_phi- (GE's ``target_action``)."""
        return self.config.target_action == "mean" and self.returns.regularized

    # ---- acting -------------------------------------------------------------------------------

    @torch.no_grad()
    def q_values(self, obs, explore: bool = True) -> np.ndarray:
        """Action values the acting rule reads, shape (S, A) (or (A,) unbatched).

        From the theta and head the rule says (``Acting.noise``, ``Acting.values``): with
        ``explore=False`` the mean of q (and of the heads). Draws noise only when exploring.
        """
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(self.num_seeds, 1, -1)
        params, noise = self.online.cached_params(), self.acting.noise(explore)
        out = self.online.q(params, obs, noise, self.generators)[:, 0]
        q = self.acting.values(self.returns.values(out), explore).numpy()  # (S, A)
        return q if self.batched else q[0]

    def act(self, obs, explore: bool = True):
        """Greedy actions in ``q_values``, which the acting rule explores from when ``explore``."""
        actions = np.atleast_2d(self.q_values(obs, explore)).argmax(axis=-1)
        if explore:
            actions = self.acting.explore(actions)
        return actions if self.batched else int(actions[0])

    # ---- observe ------------------------------------------------------------------------------

    def observe(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Store one transition per seed, then tell the acting rule which episodes ended."""
        S = self.num_seeds
        self.buffer.add(
            obs=np.asarray(obs, dtype=np.float32).reshape(S, -1),
            action=np.asarray(action, dtype=np.float32).reshape(S, -1),
            reward=np.asarray(reward, dtype=np.float32).reshape(S),
            next_obs=np.asarray(next_obs, dtype=np.float32).reshape(S, -1),
            terminated=np.asarray(terminated, dtype=np.float32).reshape(S),
            mask=self.acting.masks(),
        )
        self.env_steps += 1
        self.acting.observed(np.logical_or(terminated, truncated).reshape(S), self.online)

    # ---- update -------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        """Take one gradient step (once ``learning_starts`` transitions are stored).

        Returns ``{"loss": mean over seeds}`` after a step, else ``{}``; syncs the target every
        ``target_update_period`` env steps.
        """
        stats: dict[str, float] = {}
        if self._learning():
            stats["loss"] = self._gradient_step(self._sample())
        if self.env_steps % self.config.target_update_period == 0:
            self.sync_target()
        return stats

    def _learning(self) -> bool:
        """Whether enough transitions are stored for gradient steps (``learning_starts``)."""
        return len(self.buffer) >= max(self.config.learning_starts, 1)

    def _sample(self) -> dict[str, torch.Tensor]:
        """A minibatch of ``batch_size`` transitions per seed, as tensors (S, B, ...)."""
        sample = self.buffer.sample(self.config.batch_size, self.rngs)
        return {k: torch.from_numpy(v) for k, v in sample.items()}

    def _gradient_step(self, batch: dict[str, torch.Tensor]) -> float:
        """One optimizer step of the network on ``batch``; returns the loss, mean over seeds."""
        noise = self._step_noise(self.config.batch_size)
        loss, self.online.phi.grad = self.loss_and_gradient(batch, noise)
        network_step(
            self.optimizer, self.online, self.learning_rates, self.config.scale_learning_rate
        )
        self.updates += 1
        losses = loss.double().numpy()
        self.log.add(losses)
        return float(losses.mean())

    def sync_target(self) -> None:
        """Hard copy phi- <- phi."""
        self.target.load_state_dict(self.online.state_dict())

    # ---- the loss -----------------------------------------------------------------------------

    @torch.no_grad()
    def loss_and_gradient(
        self, batch: dict[str, torch.Tensor], noise: StepNoise
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``loss`` per seed (S,) and the gradient of its sum in phi (S, P), derived by hand.

        The same loss as ``loss`` on the same ``noise``, computed without autograd; the gradient
        is a buffer that the next call overwrites.
        """
        q_all, tape = self.online.sample_forward(self._inputs(batch), noise.online)
        index = self._action_index(batch)
        q = self._taken(q_all, index)
        target, mask = self._td_target(batch, noise), batch["mask"]
        neg_kl = scale = None
        if self.returns.regularized:
            neg_kl, scale = self.online.neg_kl(self.online.cached_params()), self._entropy_scale()
        loss, dq, d_neg_kl = self.returns.loss_and_gradient(q, target, mask, neg_kl, scale)
        dq = dq.unsqueeze(-1) if self.returns.outputs_per_action == 1 else dq
        dq_all = torch.zeros_like(q_all).scatter_(-1, index, dq)
        phi = self.online.phi
        if self._gradient is None or self._gradient[0].dtype != phi.dtype:
            gradient = torch.zeros_like(phi)
            self._gradient = gradient, self.online.split(gradient)
        self.online.sample_backward(tape, dq_all, d_neg_kl, self._gradient[1])
        return loss, self._gradient[0]

    def loss(self, batch: dict[str, torch.Tensor], noise: StepNoise | None = None) -> torch.Tensor:
        """The algorithm's loss per seed, shape (S,), on a minibatch of shape (S, B, ...).

        Plain autograd: the reference for the hand-derived gradient of the training step, on
        the same ``noise`` (drawn if not given). theta_j ~ q_phi for each element (local
        reparameterization), and the targets of ``_td_target``.
        """
        if noise is None:
            noise = self._step_noise(batch["obs"].shape[1])
        params = self.online.params()
        q_all = self.online.q(params, self._inputs(batch), Noise.SAMPLE, None, noise.online)
        q = self._taken(q_all, self._action_index(batch))
        target = self._td_target(batch, noise)
        neg_kl = self.online.neg_kl(params)
        return self.returns.loss(q, target, batch["mask"], neg_kl, self._entropy_scale())

    def _step_noise(self, batch_size: int) -> StepNoise:
        """Draw the normals of one gradient step, one call per seed into a reused buffer."""
        S, heads = self.num_seeds, self.num_heads
        sizes = [
            self.online.noise_size(batch_size),
            self.target.noise_size(batch_size),
            batch_size * heads if self.returns.noisy else 0,
        ]
        total = sum(sizes)
        if total == 0:
            return StepNoise(
                [None] * len(self.online.layers), [None] * len(self.target.layers), None
            )
        row = -(-total // ROW_ALIGNMENT) * ROW_ALIGNMENT  # every seed's draw at the same alignment
        buffer = self._noise_buffer
        if buffer is None or buffer.shape[1] != row or buffer.dtype != self.online.phi.dtype:
            buffer = self._noise_buffer = self.online.phi.new_empty(S, row)
        for values, generator in zip(buffer, self.generators, strict=True):
            values[:total].normal_(generator=generator)
        online, target, returns, _ = buffer.split([*sizes, row - total], dim=1)
        return StepNoise(
            self.online.split_noise(online, batch_size),
            self.target.split_noise(target, batch_size),
            returns.view(S, batch_size, heads) if sizes[2] else None,
        )

    @torch.no_grad()
    def _td_target(self, batch: dict[str, torch.Tensor], noise: StepNoise) -> torch.Tensor:
        """x_j = r_j + gamma (1 - terminated_j) (Q_theta-_j(s'_j, a') + noise), shape (S, B, K).

        theta-_j ~ q_phi- for each element, a' greedy w.r.t. Q_theta-_j(s'_j, .); a categorical
        return's target is the projected distribution, (S, B, K, M).
        """
        next_out = self._next_outputs(batch, noise)
        reward, terminated = batch["reward"], batch["terminated"]
        return self.returns.td_target(
            reward, terminated, self.config.gamma, next_out, noise.returns
        )

    def _next_outputs(self, batch: dict[str, torch.Tensor], noise: StepNoise) -> torch.Tensor:
        """The target network's outputs at s'_j under theta-_j ~ q_phi-, shape (S, B, K, A M).

        With ``target_action="mean"`` only a' 's outputs are kept, (S, B, K, M), a' greedy under
        the mean of q_phi-, so the return model's choice among actions is a' itself.
        """
        params = self.target.cached_params()
        next_out = self.target.q(params, batch["next_obs"], Noise.SAMPLE, None, noise.target)
        if self._mean_target_action:
            mean_out = self.target.q(params, batch["next_obs"], Noise.MEAN, None)
            best = self.returns.values(mean_out).argmax(dim=-1, keepdim=True)  # (S, B, K, 1)
            per_action = self.returns.outputs_per_action
            next_out = next_out.gather(-1, best * per_action + torch.arange(per_action))
        return next_out

    def _inputs(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """What the network reads for a minibatch: the observations."""
        return batch["obs"]

    def _action_index(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The taken actions' outputs as a gather index into all outputs, (S, B, K, M).

        M = ``outputs_per_action``: 1 for a value, the logits of a categorical return.
        """
        per_action = self.returns.outputs_per_action
        index = batch["action"][:, :, None, None]
        if per_action > 1:
            index = index * per_action + torch.arange(per_action)
        return index.expand(-1, -1, self.num_heads, per_action)

    def _taken(self, q_all: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """The taken actions' outputs: (S, B, K) values, or (S, B, K, M) logits."""
        q = q_all.gather(-1, index)
        return q.squeeze(-1) if self.returns.outputs_per_action == 1 else q

    def _entropy_scale(self) -> torch.Tensor:
        """Per seed (S,), the weight of -KL(q || p) in GE's loss: ``entropy_scale``, or 1 / |B|."""
        size = len(self.buffer)
        return torch.tensor(
            [
                1.0 / size if c.entropy_scale is None else c.entropy_scale
                for c in self.seed_configs
            ],
            dtype=torch.float32,
        )

    # ---- diagnostics and saving ---------------------------------------------------------------

    def diagnostics(self, seed_index: int = 0) -> dict[str, float]:
        """One seed's training log entry (``Diagnostics.entry``), and a fresh loss average."""
        return self.log.entry(self, seed_index)

    def _recent_inputs(self, count: int) -> torch.Tensor:
        """The network's inputs for every seed's last ``count`` stored transitions."""
        batch = {
            key: torch.from_numpy(self.buffer.latest(key, count)) for key in ("obs", "action")
        }
        if self.action_dim is None:
            batch["action"] = batch["action"].long()
        return self._inputs(batch)

    def mean_abs_q(self, count: int) -> torch.Tensor:
        """Every seed's mean |Q| (S,) under the mean theta over its last ``count`` transitions."""
        inputs = self._recent_inputs(count)
        out = self.online.q(self.online.cached_params(), inputs, Noise.MEAN, None)
        return self.returns.values(out).abs().flatten(1).mean(dim=1)

    def dead_units(self, count: int) -> torch.Tensor:
        """Per seed, each hidden layer's share of units its last ``count`` transitions leave off.

        Under the mean theta; shape (S, hidden layers).
        """
        outputs = self.online.hidden_outputs(self._recent_inputs(count))
        return torch.stack([(h <= 0).all(dim=1).double().mean(dim=1) for h in outputs], dim=1)

    def state(self, seed_index: int | None = None) -> dict[str, Any]:
        """Everything ``load`` restores, random streams included (not the replay buffer).

        With ``seed_index``, the state of that seed alone, loadable into a one-seed agent.
        """
        return saving.state_record(self, self._parts(), seed_index)

    def _parts(self) -> dict[str, Any]:
        """What learning and acting change: counters, the rule's state, streams, networks."""
        return {
            "counters": [self.env_steps, self.updates],
            **self.acting.state(),
            "numpy_streams": [rng.bit_generator.state for rng in self.rngs],
            "torch_streams": [g.get_state() for g in self.generators],
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def save(self, path, seed_index: int | None = None) -> None:
        """Write ``state(seed_index)`` to ``path`` with ``torch.save``."""
        torch.save(self.state(seed_index), path)

    def load(self, path) -> None:
        """Restore a saved state of the same algorithm and shape (``weights_only=True``)."""
        self._restore(saving.read_state(path, self))

    def _restore(self, state: dict[str, Any]) -> None:
        """Set what ``_parts`` wrote."""
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.env_steps, self.updates = state["counters"]
        self.log.forget_values()
        self.acting.load(state)
        for rng, saved in zip(self.rngs, state["numpy_streams"], strict=True):
            rng.bit_generator.state = saved
        for generator, saved in zip(self.generators, state["torch_streams"], strict=True):
            generator.set_state(saved)

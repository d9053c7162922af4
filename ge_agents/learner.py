"""Algorithm 1 of the paper, written once, for S seeds trained in lockstep.

An agent is three choices (Section 5): a return distribution Z_theta(s, a) (``ge_agents.returns``),
a parameter distribution q_phi(theta) (``ge_agents.posteriors``) and an acting rule. The
``Learner`` composes them with a replay buffer and a target copy; ``ge_agents.algorithms`` names
the choices. Every tensor carries a leading seed axis S, every seed owns a ``np.random.Generator``
and a ``torch.Generator`` derived from its seed alone, and the per-seed losses are summed, so
seed s follows the same run whichever seeds share its batch: bit for bit with one torch thread
(``ge_agents.networks`` says how), as the package runs. Adam is elementwise, so summing the
losses keeps the seeds' updates apart.

Deviations from the paper, each with its reason:

1. The target network is synced every ``target_update_period`` env steps after that step's
   gradient step (Algorithm 2, lines 13-14); before ``learning_starts`` no gradient step is taken.
2. Bootstrapped DQN acts greedily on the mean of its heads when ``explore=False``; the paper
   does not say how to evaluate an ensemble, and the mean is deterministic.
3. GE's entropy is divided by the replay size |B|: eq. (7) sums the NLL over B and
   the minibatch estimate of it is a mean, so both terms are scaled alike.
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
6. GE acts with each sampled theta for 10 steps of an episode where Algorithm 2 draws one every
   step (``resample``): with a fresh theta each step it dithers, and on Sparse MountainCar 1 of
   16 seeds reached the goal in its last 20 episodes (held 10 steps: 11; DQN: 9;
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
from torch.autograd.graph import increment_version

from ge_agents.buffers import ReplayBuffer
from ge_agents.config import LearnerConfig, shared_config
from ge_agents.networks import ROW_ALIGNMENT, QNetwork
from ge_agents.posteriors import Noise

if TYPE_CHECKING:
    from ge_agents.algorithms import Algorithm

STATE_FORMAT = 2
RECENT_STATES = 256
"""Stored transitions the training log's mean |Q| is measured on."""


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


def _select_seeds(value: Any, index: int, num_seeds: int) -> Any:
    """Slice every tensor with a leading seed axis to seed ``index`` (kept as an axis of 1)."""
    if isinstance(value, dict):
        return {k: _select_seeds(v, index, num_seeds) for k, v in value.items()}
    if isinstance(value, list):
        return [_select_seeds(v, index, num_seeds) for v in value]
    if isinstance(value, torch.Tensor) and value.ndim > 0 and value.shape[0] == num_seeds:
        return value[index : index + 1].clone()
    return value


class StepNoise(NamedTuple):
    """The standard normals of one gradient step."""

    online: list[torch.Tensor | None]
    """Per layer of the online network, for theta_j ~ q_phi."""
    target: list[torch.Tensor | None]
    """Per layer of the target network, for theta-_j ~ q_phi-."""
    returns: torch.Tensor | None
    """(S, B, K), for the targets' sigma eps (None for a return model without target noise)."""


def make_optimizer(phi: torch.nn.Parameter, config: LearnerConfig) -> torch.optim.Optimizer:
    """Adam (fused: one kernel over phi), or plain SGD as Algorithm 2 writes it."""
    if config.optimizer == "sgd":
        return torch.optim.SGD([phi], lr=config.learning_rate)
    return torch.optim.Adam([phi], lr=config.learning_rate, fused=True)


def optimizer_step(
    optimizer: torch.optim.Optimizer,
    phi: torch.nn.Parameter,
    learning_rates: Sequence[float] | None = None,
) -> None:
    """``optimizer.step()`` for the one parameter phi, calling fused Adam's kernel directly.

    The same kernel on the same state as ``torch.optim.Adam.step`` (so the same bits, and
    ``state_dict`` is untouched), without the optimizer's Python wrapper, which costs more than
    the kernel on one seed. The first step (state not yet made) and any other optimizer or
    option go through ``step()``. With ``learning_rates`` (one per row of phi, not all equal)
    the rows of each step size take their step apart (``_per_row_step``). SGD is always
    phi <- phi - lr grad in place, row group by row group, the same bits either way.
    """
    rates = learning_rates or [optimizer.param_groups[0]["lr"]] * phi.shape[0]
    if isinstance(optimizer, torch.optim.SGD) or len(set(rates)) > 1:
        _per_row_step(optimizer, phi, rates)
        return
    state, group = optimizer.state.get(phi), optimizer.param_groups[0]
    plain_fused_adam = (
        isinstance(optimizer, torch.optim.Adam)
        and group["fused"]
        and not (group["amsgrad"] or group["capturable"] or group["differentiable"])
        and not group.get("decoupled_weight_decay", False)
        and not isinstance(group["lr"], torch.Tensor)
    )
    if not state or not plain_fused_adam:
        optimizer.step()
        return
    state["step"].add_(1)
    _fused_adam(group, state, group["lr"])


def _fused_adam(group: dict, state: dict, lr: float, rows: list[int] | None = None) -> None:
    """Fused Adam's kernel at step size ``lr`` on phi, or on its rows ``rows`` (views of each)."""
    phi = group["params"][0]
    tensors = (phi.data, phi.grad, state["exp_avg"], state["exp_avg_sq"])
    lists = [[t] for t in tensors] if rows is None else [[t[r] for r in rows] for t in tensors]
    beta1, beta2 = group["betas"]
    torch._fused_adam_(
        *lists,
        [],
        [state["step"]] * len(lists[0]),
        amsgrad=False,
        lr=lr,
        beta1=beta1,
        beta2=beta2,
        weight_decay=group["weight_decay"],
        eps=group["eps"],
        maximize=group["maximize"],
        grad_scale=None,
        found_inf=None,
    )


def _per_row_step(optimizer: torch.optim.Optimizer, phi: torch.nn.Parameter, rates) -> None:
    """One step in which row s of phi (a seed) moves with step size ``rates[s]``.

    Adam and SGD are elementwise, so each group of rows with one step size takes the kernel's
    step on views of its rows: the bits of a row are those of its seed stepped alone (rows are
    padded to whole SIMD blocks). Adam's state is made as ``Adam.step`` makes it on first use.
    """
    groups: dict[float, list[int]] = {}
    for row, rate in enumerate(rates):
        groups.setdefault(rate, []).append(row)
    if isinstance(optimizer, torch.optim.SGD):
        for rate, rows in groups.items():
            for row in rows:
                phi.data[row].add_(phi.grad[row], alpha=-rate)
        return
    group, state = optimizer.param_groups[0], optimizer.state[phi]
    if not state:
        state["step"] = torch.tensor(0.0, dtype=torch.float32)
        state["exp_avg"] = torch.zeros_like(phi, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(phi, memory_format=torch.preserve_format)
    state["step"].add_(1)
    for rate, rows in groups.items():
        _fused_adam(group, state, rate, rows)


ADDED_FIELDS = {"target_action": "sampled"}
"""Config fields added since the state format, each with the value that runs as before it."""


def with_added_fields(record: dict | list[dict], regularized: bool) -> dict | list[dict]:
    """A saved config record, with the fields added since it was saved at their old values.

    ``hidden_prior_scale`` is None (one prior for every layer, as such files ran) where a file's
    agent had GE's Gaussian prior (``regularized``, a ``prior_scale``); elsewhere it did nothing
    and is the default, so that those files load into agents built with the defaults.
    """
    if isinstance(record, list):
        return [with_added_fields(r, regularized) for r in record]
    added = {k: v for k, v in ADDED_FIELDS.items() if k not in record}
    if "hidden_prior_scale" not in record:
        had_prior = regularized and record.get("prior_scale") is not None
        added["hidden_prior_scale"] = None if had_prior else LearnerConfig.hidden_prior_scale
    return {**record, **added}


def _differing_fields(saved: dict | list[dict], own: dict | list[dict]) -> str:
    """Each config field whose saved value is not this agent's, as "field: saved != own"."""
    saved, own = (r if isinstance(r, list) else [r] for r in (saved, own))
    if len(saved) != len(own):
        return f"configs for {len(saved)} seeds != {len(own)}"
    pairs = {}
    for a, b in zip(saved, own, strict=True):
        for k in sorted(a.keys() | b.keys()):
            values = a.get(k, "missing"), b.get(k, "missing")
            if values[0] != values[1]:
                pairs[k] = values
    return ", ".join(f"{k}: {x!r} != {y!r}" for k, (x, y) in pairs.items())


def space_record(space: gym.Space) -> dict[str, Any]:
    """A ``Discrete`` or ``Box`` as plain values and tensors, loadable with ``weights_only``."""
    if isinstance(space, gym.spaces.Discrete):
        return {"n": int(space.n)}
    return {
        "low": torch.from_numpy(np.asarray(space.low, dtype=np.float64)),
        "high": torch.from_numpy(np.asarray(space.high, dtype=np.float64)),
        "dtype": str(space.dtype),
    }


def space_from_record(record: dict[str, Any]) -> gym.Space:
    """The space ``space_record`` describes."""
    if "n" in record:
        return gym.spaces.Discrete(record["n"])
    dtype = np.dtype(record["dtype"])
    low, high = (record[key].numpy().astype(dtype) for key in ("low", "high"))
    return gym.spaces.Box(low, high, dtype=dtype)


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
        self.epsilons = [c.epsilon for c in self.seed_configs]
        self.obs_dim, self.num_actions = self._check_spaces(observation_space, action_space)
        self.observation_space, self.action_space = observation_space, action_space
        self.rngs, self.generators = map(list, zip(*map(seed_streams, self.seeds), strict=True))
        self.num_heads = self.config.num_heads if algorithm.ensemble else 1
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
        self.optimizer = make_optimizer(self.online.phi, self.config)
        self.buffer = ReplayBuffer(
            self.num_seeds, self.config.buffer_size, self.obs_dim, self.num_heads, self.action_dim
        )
        self.env_steps, self.updates = 0, 0
        self._loss_sums, self._loss_counts = np.zeros(self.num_seeds), np.zeros(self.num_seeds)
        self.heads = np.zeros(self.num_seeds, dtype=np.int64)
        self.episode_steps = np.zeros(self.num_seeds, dtype=np.int64)
        self._start_episodes(np.arange(self.num_seeds))

    _check_spaces = staticmethod(_check_spaces)
    _mean_abs_q_cache: tuple = (None, None)
    """((env_steps, updates), every seed's mean |Q|) of the last training log entry."""

    @property
    def _mean_target_action(self) -> bool:
        """Whether the target's a' is greedy on the mean of q_phi- (GE's ``target_action``)."""
        return self.config.target_action == "mean" and self.returns.regularized

    # ---- acting -------------------------------------------------------------------------------

    def _acting_noise(self, explore: bool) -> Noise:
        """Theta for acting: the mean in evaluation, else a fresh or a held draw (``resample``)."""
        if not explore:
            return Noise.MEAN
        return Noise.SAMPLE if self.config.resample == "step" else Noise.HELD

    @torch.no_grad()
    def q_values(self, obs, explore: bool = True) -> np.ndarray:
        """Action values the acting rule reads, shape (S, A) (or (A,) unbatched).

        With ``explore=True`` they come from theta ~ q (held for the episode, or k steps, unless
        ``resample="step"``) and, for an ensemble, the episode's head; with ``explore=False``
        from the mean of q (and the mean of the heads). Draws noise only when exploring.
        """
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(self.num_seeds, 1, -1)
        params = self.online.cached_params()
        out = self.online.q(params, obs, self._acting_noise(explore), self.generators)[:, 0]
        q = self.returns.values(out)  # (S, K, A): the outputs, or a categorical's means
        if self.num_heads == 1:
            q = q[:, 0]
        elif explore:
            q = q[torch.arange(self.num_seeds), torch.from_numpy(self.heads)]
        else:
            q = q.mean(dim=1)
        q = q.numpy()
        return q if self.batched else q[0]

    def act(self, obs, explore: bool = True):
        """Pick actions by the algorithm's acting rule; greedy on the mean if not ``explore``.

        Epsilon-greedy draws one uniform u per seed: it explores if u < epsilon, and then takes
        action floor(A u / epsilon), uniform given u < epsilon (one draw where two would do).
        """
        actions = np.atleast_2d(self.q_values(obs, explore)).argmax(axis=-1)
        if explore and self.algorithm.epsilon_greedy:
            num_actions = self.num_actions
            for s, (rng, epsilon) in enumerate(zip(self.rngs, self.epsilons, strict=True)):
                u = rng.random()
                if u < epsilon:
                    actions[s] = min(int(num_actions * u / epsilon), num_actions - 1)
        return actions if self.batched else int(actions[0])

    def _start_episodes(self, seeds: np.ndarray) -> None:
        """Draw each listed seed's head (ensemble) and held theta (``resample`` not "step")."""
        if self.algorithm.ensemble:
            for s in seeds:
                self.heads[s] = self.rngs[s].integers(self.num_heads)
        if self.config.resample != "step":
            self.online.resample(torch.as_tensor(seeds), self.generators)

    def _end_holds(self, done: np.ndarray) -> None:
        """``resample=k``: redraw the theta of the seeds that have held it k steps of an episode.

        Counts each seed's steps of its episode; an episode just begun counts 0 (it drew anew).
        """
        hold = self.config.resample
        if not isinstance(hold, int):
            return
        self.episode_steps = np.where(done, 0, self.episode_steps + 1)
        due = np.flatnonzero(~done & (self.episode_steps % hold == 0))
        if due.size:
            self.online.resample(torch.as_tensor(due), self.generators)

    # ---- learning -----------------------------------------------------------------------------

    def observe(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Store one transition per seed; a finished episode redraws that seed's head or theta."""
        S = self.num_seeds
        if self.algorithm.ensemble:
            mask = np.stack(
                [rng.random(self.num_heads) < self.config.mask_prob for rng in self.rngs]
            )
        else:
            mask = np.ones((S, 1))
        self.buffer.add(
            obs=np.asarray(obs, dtype=np.float32).reshape(S, -1),
            action=np.asarray(action, dtype=np.float32).reshape(S, -1),
            reward=np.asarray(reward, dtype=np.float32).reshape(S),
            next_obs=np.asarray(next_obs, dtype=np.float32).reshape(S, -1),
            terminated=np.asarray(terminated, dtype=np.float32).reshape(S),
            mask=mask,
        )
        self.env_steps += 1
        done = np.logical_or(terminated, truncated).reshape(S)
        if done.any():
            self._start_episodes(np.flatnonzero(done))
        self._end_holds(done)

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
        self._step()
        self.updates += 1
        losses = loss.double().numpy()
        self._loss_sums += losses
        self._loss_counts += 1
        return float(losses.mean())

    @torch.no_grad()
    def _step(self) -> None:
        """One optimizer step; the scale entries' step is scaled by scale_learning_rate / lr.

        Fused Adam writes phi without bumping its version counter, which keys the network's
        cached sigmas (``QNetwork.cached_params``), so the step bumps it.
        """
        rates, scale_lr = self.learning_rates, self.config.scale_learning_rate
        if scale_lr is None or set(rates) == {scale_lr} or not self.online.scale_sizes:
            optimizer_step(self.optimizer, self.online.phi, rates)
        else:
            start = sum(self.online.loc_sizes)
            scales = self.online.phi[:, start : start + sum(self.online.scale_sizes)]
            before = scales.clone()
            optimizer_step(self.optimizer, self.online.phi, rates)
            ratios = torch.tensor([[scale_lr / rate] for rate in rates], dtype=scales.dtype)
            scales.sub_(before).mul_(ratios).add_(before)
        increment_version(self.online.phi)

    def sync_target(self) -> None:
        """Hard copy phi- <- phi."""
        self.target.load_state_dict(self.online.state_dict())

    # ---- diagnostics --------------------------------------------------------------------------

    @torch.no_grad()
    def diagnostics(self, seed_index: int = 0) -> dict[str, float]:
        """One seed's training log entry, and a fresh start of its loss average.

        ``loss``: the mean loss over the updates since the last call (NaN if none);
        ``sigma_theta_<l>``: the mean weight std |sigma| of layer l (for posteriors with
        scales), so the widths of every GE run can be watched; ``sigma_theta_max``: the largest
        of them all. (NoisyNet learns sigma directly, and a sigma below 0 is the std |sigma|.)
        """
        i = seed_index
        count = self._loss_counts[i]
        entry = {"loss": self._loss_sums[i] / count if count else float("nan")}
        self._loss_sums[i], self._loss_counts[i] = 0.0, 0
        entry["mean_abs_q"] = self._mean_abs_q(i)
        _, scales, all_scales, _ = self.online.cached_params()
        if all_scales.numel() == 0:
            return entry
        for layer, layer_scales in enumerate(scales):
            sigmas = [v[i].flatten() for k, v in layer_scales.items() if k.endswith("_sigma")]
            values = torch.cat(sigmas)  # the cache also holds the variances sigma^2
            entry[f"sigma_theta_{layer}"] = float(values.abs().mean())
        entry["sigma_theta_max"] = float(all_scales[i].abs().max())
        return entry

    def _mean_abs_q(self, i: int) -> float:
        """Seed i's mean |Q| under the mean theta over its last ``RECENT_STATES`` transitions.

        Every action's value (a critic's: the stored action's); NaN before any transition. It
        reads the buffer in order and draws no random numbers: logging leaves the run unchanged.
        """
        count = min(len(self.buffer), RECENT_STATES)
        if count == 0:
            return float("nan")
        key = (self.env_steps, self.updates)  # one pass serves every seed's entry
        if self._mean_abs_q_cache[0] != key:
            self._mean_abs_q_cache = key, self._mean_abs_q_per_seed(count)
        return float(self._mean_abs_q_cache[1][i])

    def _mean_abs_q_per_seed(self, count: int) -> torch.Tensor:
        """Every seed's mean |Q| under the mean theta over its last ``count`` transitions."""
        batch = {
            key: torch.from_numpy(self.buffer.latest(key, count)) for key in ("obs", "action")
        }
        if self.action_dim is None:
            batch["action"] = batch["action"].long()
        out = self.online.q(self.online.cached_params(), self._inputs(batch), Noise.MEAN, None)
        return self.returns.values(out).abs().flatten(1).mean(dim=1)

    # ---- saving -------------------------------------------------------------------------------

    def state(self, seed_index: int | None = None) -> dict[str, Any]:
        """Everything ``load`` restores, random streams included (not the replay buffer).

        With ``seed_index``, the state of that seed alone, loadable into a one-seed agent.
        """
        state = {
            "format": STATE_FORMAT,
            "algorithm": self.algorithm.name,
            "config": self._config_record(),
            "seeds": self.seeds,
            "spaces": [self.obs_dim, self.num_actions],
            "observation_space": space_record(self.observation_space),
            "action_space": space_record(self.action_space),
            "batched": self.batched,
            "counters": [self.env_steps, self.updates],
            "heads": torch.from_numpy(self.heads.copy()),
            "episode_steps": torch.from_numpy(self.episode_steps.copy()),
            "numpy_streams": [rng.bit_generator.state for rng in self.rngs],
            "torch_streams": [g.get_state() for g in self.generators],
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }
        if seed_index is None:
            return copy.deepcopy(state)
        state = _select_seeds(state, seed_index, self.num_seeds)
        for key in ("seeds", "numpy_streams", "torch_streams"):
            state[key] = state[key][seed_index : seed_index + 1]
        state["batched"] = False
        state["config"] = dataclasses.asdict(self.seed_configs[seed_index])
        return state

    def _config_record(self) -> dict | list[dict]:
        """The config as saved: one mapping, or one per seed where seeds' configs differ."""
        records = [dataclasses.asdict(c) for c in self.seed_configs]
        return records[0] if all(r == records[0] for r in records) else records

    def save(self, path, seed_index: int | None = None) -> None:
        """Write ``state(seed_index)`` to ``path`` with ``torch.save``."""
        torch.save(self.state(seed_index), path)

    def load(self, path) -> None:
        """Restore a saved state of the same algorithm and shape (``weights_only=True``)."""
        state = torch.load(path, weights_only=True)
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"{path} has state format {state.get('format')}, not {STATE_FORMAT}")
        expected = {
            "algorithm": self.algorithm.name,
            "spaces": [self.obs_dim, self.num_actions],
            "num_seeds": self.num_seeds,
        }
        found = {
            "algorithm": state["algorithm"],
            "spaces": state["spaces"],
            "num_seeds": len(state["seeds"]),
        }
        if found != expected:
            raise ValueError(f"{path} holds {found}, this agent is {expected}")
        saved = with_added_fields(state["config"], self.returns.regularized)
        own = self._config_record()
        if saved != own:
            differ = _differing_fields(saved, own)
            raise ValueError(f"{path} was saved with other config values: {differ}")
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.env_steps, self.updates = state["counters"]
        self._mean_abs_q_cache = (None, None)
        self.heads = state["heads"].numpy().copy()
        if "episode_steps" in state:  # files of earlier versions: only held-theta steps need it
            self.episode_steps = state["episode_steps"].numpy().copy()
        for rng, saved in zip(self.rngs, state["numpy_streams"], strict=True):
            rng.bit_generator.state = saved
        for generator, saved in zip(self.generators, state["torch_streams"], strict=True):
            generator.set_state(saved)

"""The Chain MDP of Osband et al. (2016), as Section 6.1 of Tang & Agrawal (2018) uses it.

Two classes: :class:`ChainMDPEnv` (one chain) and :class:`ChainMDPVectorEnv` (K chains stepped as
numpy array operations, registered as the ``vector_entry_point`` of ``ChainMDP-v0``). Both read
their dynamics from one place, the arrays built by :func:`chain_tables`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from ge_envs._checks import PlainSpec, check_choice, check_int

ENCODINGS = ("thermometer", "onehot")
LEFT, RIGHT = 0, 1
START_STATE = 1  # s2, stored 0-based
LEFT_END_REWARD = 1e-3  # paid for each step taken while in s1
RIGHT_END_REWARD = 1.0  # paid for each step taken while in sN
STEPS_IN_GOAL = 11  # an optimal episode spends 11 steps in sN, so it lasts n - 2 + 11 steps


def episode_length(n: int) -> int:
    """Return the number of steps of every episode of a chain with ``n`` states (n + 9)."""
    return n - 2 + STEPS_IN_GOAL


def check_chain_args(n: Any, obs_encoding: Any) -> int:
    """Return ``n`` as an int; raise ``ValueError`` naming a bad ``n`` or ``obs_encoding``."""
    check_choice("obs_encoding", obs_encoding, ENCODINGS)
    return check_int("n", n, minimum=3)


def chain_tables(n: int, obs_encoding: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Build the chain's dynamics as arrays.

    Returns:
        ``next_state`` of shape (n, 2) (int64), ``reward`` of shape (n,) (float64, the reward of a
        step taken in each state, whatever the action) and ``observation`` of shape (n, n)
        (float32, row i is the observation of state i).
    """
    states = np.arange(n)
    next_state = np.stack([np.maximum(states - 1, 0), np.minimum(states + 1, n - 1)], axis=1)
    absorbing = [0, n - 1]
    next_state[absorbing] = np.array(absorbing)[:, None]
    reward = np.zeros(n)
    reward[0], reward[n - 1] = LEFT_END_REWARD, RIGHT_END_REWARD
    if obs_encoding == "thermometer":
        observation = (states[None, :] <= states[:, None]).astype(np.float32)
    else:
        observation = np.eye(n, dtype=np.float32)
    return next_state, reward, observation


def optimal_values(P: dict, horizon: int) -> np.ndarray:
    """Return the optimal undiscounted value of each state with ``horizon`` steps left.

    Finite-horizon value iteration over a toy-text table ``P[s][a] = [(p, s', r, done)]``.
    """
    values = np.zeros(len(P))
    for _ in range(horizon):
        values = np.array([max(_q_value(P[s][a], values) for a in P[s]) for s in range(len(P))])
    return values


def _q_value(outcomes: list[tuple], values: np.ndarray) -> float:
    """Expected reward plus next value of one (state, action) of a toy-text table."""
    return sum(p * (r + (0.0 if done else values[s_next])) for p, s_next, r, done in outcomes)


def _render_ansi(state: int, n: int) -> str:
    """Draw one chain as a line of text, the agent as ``A``."""
    return "s1 [" + " ".join("A" if i == state else "o" for i in range(n)) + f"] s{n}"


def _render_rgb(state: int, n: int, cell: int = 16) -> np.ndarray:
    """Draw one chain as an RGB image of n cells: ends blue (s1) and green (sN), agent red."""
    colours = np.full((n, 3), 230, dtype=np.uint8)
    colours[0], colours[n - 1] = (120, 160, 230), (120, 200, 120)
    colours[state] = (220, 50, 50)
    image = np.repeat(np.repeat(colours[None, :, :], cell, axis=0), cell, axis=1)
    image[:, ::cell] = 60  # cell borders
    return image


class ChainMDPEnv(PlainSpec, gym.Env):
    """A chain of ``n`` states where exploration, not credit assignment, is the hard part.

    ## Description
    The chain of Osband et al. (2016) as used in Section 6.1 of Tang & Agrawal (2018): states
    s1..sN, the agent starts in s2, s1 pays a little and sN pays a lot, and both ends are
    absorbing. A greedy agent learns to walk left to the small reward; reaching sN needs n - 2
    consecutive right moves.

    ## Observation Space
    ``Box(0, 1, (n,), float32)``. With ``obs_encoding="thermometer"`` (default) the first i + 1
    entries are 1 in state index i (0-based); with ``"onehot"`` only entry i is 1.

    ## Action Space
    ``Discrete(2)``: 0 moves left, 1 moves right. Any other action raises ``ValueError``.

    ## Transition Dynamics
    Deterministic. s1 and sN are absorbing: any action keeps the agent there. The table ``P``
    (``P[s][a] == [(1.0, next_state, reward, False)]``, as in Gymnasium's toy-text tasks) lets a
    caller compute the optimal return by value iteration.

    ## Reward
    Each step taken while in s1 pays 1/1000 and each step taken while in sN pays 1, whatever the
    action; the step that enters them pays 0. The optimal undiscounted return is 11 (n - 2 moves
    right, then 11 steps in sN); always moving left returns (n + 8) / 1000.

    ## Starting State
    s2 (index 1).

    ## Episode End
    Every episode lasts exactly n + 9 steps and ends with ``truncated=True``; ``terminated`` is
    always False (a time limit, not a terminal state: agents must bootstrap through it). The
    environment enforces this limit itself, since it depends on ``n``.

    ## Arguments
    - ``n``: number of states, an integer >= 3 (default 10).
    - ``obs_encoding``: ``"thermometer"`` (default) or ``"onehot"``.
    - ``render_mode``: ``"ansi"`` (a one-line picture) or ``"rgb_array"``.

    ``info["state"]`` is the 0-based state index after the step (and after ``reset``).

    ## Version History
    - v0: initial version.

    Example:
        >>> import gymnasium as gym
        >>> import ge_envs
        >>> gym.register_envs(ge_envs)
        >>> env = gym.make("ChainMDP-v0", n=5)
        >>> obs, info = env.reset(seed=0)
        >>> obs, info["state"]
        (array([1., 1., 0., 0., 0.], dtype=float32), 1)
        >>> obs, reward, terminated, truncated, info = env.step(1)
        >>> info["state"], reward, terminated, truncated
        (2, 0.0, False, False)
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self, n: int = 10, obs_encoding: str = "thermometer", render_mode: str | None = None
    ):
        self.n = check_chain_args(n, obs_encoding)
        check_choice("render_mode", render_mode, (*self.metadata["render_modes"], None))
        self.obs_encoding, self.render_mode = obs_encoding, render_mode
        self.max_steps = episode_length(self.n)
        self._next_state, self._reward, self._observation = chain_tables(self.n, obs_encoding)
        self.observation_space = spaces.Box(0.0, 1.0, (self.n,), np.float32)
        self.action_space = spaces.Discrete(2)
        self.P = {
            s: {
                a: [(1.0, int(self._next_state[s, a]), float(self._reward[s]), False)]
                for a in (LEFT, RIGHT)
            }
            for s in range(self.n)
        }
        self.state, self.steps = START_STATE, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Put the agent in s2; the chain has no randomness, ``seed`` only seeds ``np_random``."""
        super().reset(seed=seed)
        self.state, self.steps = START_STATE, 0
        return self._observation[self.state].copy(), {"state": self.state}

    def step(self, action):
        """Move left (0) or right (1); raise ``ValueError`` for any other action."""
        if not self.action_space.contains(action):
            raise ValueError(f"action must be 0 (left) or 1 (right), got {action!r}")
        reward = float(self._reward[self.state])
        self.state = int(self._next_state[self.state, int(action)])
        self.steps += 1
        truncated = self.steps >= self.max_steps
        obs = self._observation[self.state].copy()
        return obs, reward, False, truncated, {"state": self.state}

    def render(self):
        """Return the chain as a string (``ansi``) or an RGB array (``rgb_array``)."""
        if self.render_mode == "ansi":
            return _render_ansi(self.state, self.n)
        if self.render_mode == "rgb_array":
            return _render_rgb(self.state, self.n)
        return None


def make_chain_env(
    n: int = 10, obs_encoding: str = "thermometer", render_mode: str | None = None
) -> gym.Env:
    """``ChainMDP-v0``'s entry point: the chain inside a ``TimeLimit`` of its own n + 9 steps.

    The chain ends its episodes itself; the wrapper only makes that limit visible to Gymnasium
    (``env.spec.max_episode_steps``), which ``TimeAwareObservation`` and ``make_vec``'s wrappers
    read, since a registration cannot state a limit that depends on ``n``.
    """
    env = ChainMDPEnv(n=n, obs_encoding=obs_encoding, render_mode=render_mode)
    return gym.wrappers.TimeLimit(env, env.max_steps)


class ChainMDPVectorEnv(PlainSpec, VectorEnv):
    """``num_envs`` chains stepped together as numpy array operations (no loop over envs).

    Same dynamics, observations, rewards and ``info["state"]`` as :class:`ChainMDPEnv`, and the
    vector conventions of Gymnasium's ``SyncVectorEnv`` over it, so one may be swapped for the
    other: every info key ``k`` comes with its boolean mask ``_k``; autoreset mode is
    ``SAME_STEP``: the step that ends an episode returns the first observation of the next one,
    the finished episode's last observation in ``info["final_obs"]`` (an object array, None where
    no episode ended, mask ``_final_obs``) and its info in ``info["final_info"]``;
    ``reset(options={"reset_mask": mask})`` resets the chains where ``mask`` is True only.

    Example:
        >>> import gymnasium as gym
        >>> import ge_envs
        >>> envs = gym.make_vec("ChainMDP-v0", num_envs=3, n=5)
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape, info["state"]
        ((3, 5), array([1, 1, 1]))
    """

    metadata = {
        "render_modes": ["ansi", "rgb_array"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        n: int = 10,
        obs_encoding: str = "thermometer",
        render_mode: str | None = None,
    ):
        self.n = check_chain_args(n, obs_encoding)
        self.num_envs = check_int("num_envs", num_envs, minimum=1)
        check_choice("render_mode", render_mode, (*self.metadata["render_modes"], None))
        self.obs_encoding, self.render_mode = obs_encoding, render_mode
        self.max_steps = episode_length(self.n)
        self._next_state, self._reward, self._observation = chain_tables(self.n, obs_encoding)
        self.single_observation_space = spaces.Box(0.0, 1.0, (self.n,), np.float32)
        self.single_action_space = spaces.Discrete(2)
        self.observation_space = spaces.Box(0.0, 1.0, (self.num_envs, self.n), np.float32)
        self.action_space = spaces.MultiDiscrete(np.full(self.num_envs, 2))
        self.state = np.full(self.num_envs, START_STATE, dtype=np.int64)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Put the chains in s2 (all, or those of ``options["reset_mask"]``).

        The chain has no randomness: ``seed`` (an int, or a list of ``num_envs`` ints as for
        Gymnasium's vector envs) only seeds ``np_random``.
        """
        if isinstance(seed, list | tuple):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of {self.num_envs} ints")
            seed = seed[0]
        mask = self._reset_mask(options)
        super().reset(seed=seed)
        self.state[mask], self.steps[mask] = START_STATE, 0
        return self._observation[self.state], self._info(self.state, mask)

    def _reset_mask(self, options: dict | None) -> np.ndarray:
        """``options["reset_mask"]``, checked as ``SyncVectorEnv`` checks it (all True if none)."""
        if not options or "reset_mask" not in options:
            return np.ones(self.num_envs, dtype=bool)
        mask = options["reset_mask"]
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
            raise TypeError(f"options['reset_mask'] must be a numpy bool array, got {mask!r}")
        if mask.shape != (self.num_envs,) or not mask.any():
            raise ValueError(
                f"options['reset_mask'] must have shape ({self.num_envs},) and a True value, "
                f"got {mask!r}"
            )
        return mask

    @staticmethod
    def _info(state: np.ndarray, mask: np.ndarray) -> dict:
        """``{"state": ..., "_state": mask}``, 0 where the mask is False, as Gymnasium's."""
        return {"state": np.where(mask, state, 0), "_state": mask.copy()}

    def step(self, actions):
        """Step every chain with its action: an integer array of shape (num_envs,), 0s and 1s."""
        actions = np.asarray(actions)
        if (
            actions.shape != (self.num_envs,)
            or actions.dtype.kind not in "iu"
            or actions.min() < 0
            or actions.max() > 1
        ):
            raise ValueError(
                f"actions must be an integer array of shape ({self.num_envs},) with values in "
                f"{{0, 1}}, got {actions!r}"
            )
        reward = self._reward[self.state]
        self.state = self._next_state[self.state, actions]
        self.steps += 1
        obs = self._observation[self.state]
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = self.steps >= self.max_steps
        everyone = np.ones(self.num_envs, dtype=bool)
        if not truncated.any():
            return obs, reward, terminated, truncated, self._info(self.state, everyone)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(truncated):
            final_obs[i] = obs[i].copy()
        info = {"final_obs": final_obs, "_final_obs": truncated.copy()}
        info.update(final_info=self._info(self.state, truncated), _final_info=truncated.copy())
        self.state[truncated], self.steps[truncated] = START_STATE, 0
        info.update(self._info(self.state, everyone))
        return self._observation[self.state], reward, terminated, truncated, info

    def render(self):
        """Return one line per chain (``ansi``) or the chains stacked as an RGB image."""
        if self.render_mode == "ansi":
            return "\n".join(_render_ansi(s, self.n) for s in self.state)
        if self.render_mode == "rgb_array":
            return np.concatenate([_render_rgb(s, self.n) for s in self.state])
        return None

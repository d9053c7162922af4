"""Sparse-reward versions of classic control and MuJoCo tasks (Section 6.1 of the paper).

Each sparse task is its Gymnasium base task, unchanged (dynamics, observation, action space,
time limit, kwargs), with the :class:`SparseReward` wrapper on top. ``SPARSE_TASKS`` is the table
the registration reads.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym


class SparseTask(NamedTuple):
    """A sparse task: base Gymnasium ID, reward of its termination step, best possible return."""

    base_id: str
    terminal_reward: float
    optimal_return: float  # avoid the failure (0) or reach the goal (+1)
    description: str


SPARSE_TASKS: dict[str, SparseTask] = {
    "SparseCartPole-v0": SparseTask("CartPole-v1", -1.0, 0.0, "-1 when the pole falls"),
    "SparseMountainCar-v0": SparseTask(
        "MountainCar-v0", 1.0, 1.0, "+1 when the car reaches the goal"
    ),
    "SparseAcrobot-v0": SparseTask("Acrobot-v1", 1.0, 1.0, "+1 when the tip reaches the line"),
    "SparseInvertedPendulum-v0": SparseTask(
        "InvertedPendulum-v5", -1.0, 0.0, "-1 when the pendulum falls"
    ),
    "SparseInvertedDoublePendulum-v0": SparseTask(
        "InvertedDoublePendulum-v5", -1.0, 0.0, "-1 when the pendulum falls"
    ),
}


class SparseReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Pay ``terminal_reward`` on the step with ``terminated=True`` and 0 on every other step.

    Truncation (the time limit) never pays. The base task's reward stays available as
    ``info["dense_reward"]``, so a protocol can still plot the paper's metrics. The kwargs are
    plain data, so ``env.spec.to_json()`` round-trips.

    Example:
        >>> import gymnasium as gym
        >>> import ge_envs
        >>> env = gym.make("SparseCartPole-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(0)
        >>> reward, info["dense_reward"]
        (0.0, 1.0)
    """

    def __init__(self, env: gym.Env, terminal_reward: float):
        gym.utils.RecordConstructorArgs.__init__(self, terminal_reward=terminal_reward)
        gym.Wrapper.__init__(self, env)
        self.terminal_reward = float(terminal_reward)

    def step(self, action):
        """Step the base task and replace its reward by the sparse one."""
        obs, dense_reward, terminated, truncated, info = self.env.step(action)
        info["dense_reward"] = dense_reward  # in place, as Gymnasium's own wrappers do
        reward = self.terminal_reward if terminated else 0.0
        return obs, reward, terminated, truncated, info

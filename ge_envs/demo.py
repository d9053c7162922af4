"""Make every registered ID and print a table of its spaces and reference returns.

Run as ``python -m ge_envs.demo``. The random-policy return is the mean over a few episodes
(seeded once, so the bandit keeps one problem); the optimal return is printed where it is known
(value iteration for the chain).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ge_envs.chain_mdp import START_STATE, optimal_values
from ge_envs.registration import ENV_IDS
from ge_envs.sparse import SPARSE_TASKS

EPISODES = 20


def random_return(env: gym.Env, episodes: int = EPISODES, seed: int = 0) -> float:
    """Return the mean undiscounted return of uniformly random actions over ``episodes``."""
    env.action_space.seed(seed)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed if episode == 0 else None)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def optimal_return(env_id: str, env: gym.Env) -> float | None:
    """Return the best achievable return where it is known, else None."""
    base = env.unwrapped
    if env_id == "ChainMDP-v0":
        return float(optimal_values(base.P, base.max_steps)[START_STATE])
    if env_id in SPARSE_TASKS:
        return SPARSE_TASKS[env_id].optimal_return
    if env_id == "GaussianBandit-v0":
        return float(base.means.max())  # expected reward of the best arm
    return None


def describe(space: gym.Space) -> str:
    """Return a short description of a space: Box shapes and bounds are summarised."""
    if isinstance(space, gym.spaces.Box):
        bounded = "bounded" if space.is_bounded() else "unbounded"
        return f"Box{space.shape} {space.dtype} {bounded}"
    return str(space)


def main() -> None:
    """Print one row per registered ID."""
    header = f"{'ID':34} {'observation space':28} {'action space':28} {'random':>8} {'optimal':>8}"
    print(header)
    print("-" * len(header))
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        random = random_return(env)
        best = optimal_return(env_id, env)
        best_text = "?" if best is None else f"{best:.3f}"
        obs_text, action_text = describe(env.observation_space), describe(env.action_space)
        print(f"{env_id:34} {obs_text:28} {action_text:28} {random:8.3f} {best_text:>8}")
        env.close()


if __name__ == "__main__":
    main()

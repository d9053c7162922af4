"""DDPG learns InvertedPendulum; DDPG with a GE critic makes progress on its sparse version."""

import multiprocessing

import gymnasium as gym
import numpy as np
import pytest
import torch

import ge_envs
from ge_agents import make_agent
from ge_agents.training import train_lockstep

SEEDS, STEPS = [0, 1], 50_000


def lengths_and_returns(algorithm: str, env_id: str) -> dict[int, list[tuple[int, float]]]:
    """Each seed's (length, return) per training episode within STEPS env steps."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    envs = [gym.make(env_id) for _ in SEEDS]
    agent = make_agent(algorithm, envs[0].observation_space, envs[0].action_space, seed=SEEDS)
    episodes = {seed: [] for seed in SEEDS}

    def record(episode):
        episodes[episode.seed].append((episode.length, episode.episode_return))

    train_lockstep(
        agent, envs, SEEDS, 10**6, record, progress=False, stop=lambda: agent.env_steps >= STEPS
    )
    return episodes


@pytest.fixture(scope="module")
def runs():
    jobs = [("ddpg", "InvertedPendulum-v5"), ("ddpg-ge", "SparseInvertedPendulum-v0")]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        return dict(zip(jobs, pool.starmap(lengths_and_returns, jobs), strict=True))


@pytest.mark.slow
def test_ddpg_balances_inverted_pendulum_within_50k_steps_for_both_seeds(runs):
    # Measured when written: a 10-episode mean of 500 first after 20,665 and 16,727 steps, and
    # a best 10-episode mean of 1,000 on both seeds.
    for seed, episodes in runs[("ddpg", "InvertedPendulum-v5")].items():
        returns = np.array([r for _, r in episodes])
        best = max(returns[i : i + 10].mean() for i in range(len(returns) - 9))
        assert best >= 500, (seed, best)


@pytest.mark.slow
def test_ddpg_ge_makes_progress_on_sparse_inverted_pendulum_within_50k_steps(runs):
    # Measured when written: mean length of the first 20 episodes 9.5 and 20.7, of the last 20
    # 916.6 and 698.0.
    for seed, episodes in runs[("ddpg-ge", "SparseInvertedPendulum-v0")].items():
        lengths = np.array([n for n, _ in episodes])
        first, last = lengths[:20].mean(), lengths[-20:].mean()
        assert last >= 3 * first, (seed, first, last)

"""GE at its defaults against DQN on the paper's sparse tasks (2 seeds, 200 episodes)."""

import multiprocessing

import gymnasium as gym
import numpy as np
import pytest
import torch

import ge_envs
from ge_agents import make_agent
from ge_agents.training import train_lockstep

SEEDS, EPISODES, WINDOW = [0, 1], 200, 20


def train(algorithm: str, env_id: str) -> list[list[float]]:
    """Each seed's paper metric per training episode, GE and DQN at their defaults."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    envs = [gym.make(env_id) for _ in SEEDS]
    agent = make_agent(algorithm, envs[0].observation_space, envs[0].action_space, seed=SEEDS)
    metrics = {seed: [] for seed in SEEDS}

    def record(episode):
        metric = ge_envs.paper_metric(
            env_id, episode.episode_return, episode.length, episode.terminated
        )
        metrics[episode.seed].append(metric)

    train_lockstep(agent, envs, SEEDS, EPISODES, record, progress=False)
    return [metrics[seed] for seed in SEEDS]


@pytest.fixture(scope="module")
def runs():
    """(algorithm, env_id) -> per-seed metrics; the four trainings share two processes."""
    keys = [(a, e) for e in ("SparseAcrobot-v0", "SparseMountainCar-v0") for a in ("ge", "dqn")]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        return dict(zip(keys, pool.starmap(train, keys), strict=True))


@pytest.mark.slow
def test_ge_final_windowed_metric_on_sparse_acrobot_is_at_least_dqns(runs):
    # the metric is minus the episode length: higher is better
    ge, dqn = (
        np.mean([m[-WINDOW:] for m in runs[(a, "SparseAcrobot-v0")]]) for a in ("ge", "dqn")
    )
    assert ge >= dqn, (ge, dqn)


@pytest.mark.slow
def test_ge_goal_rate_on_sparse_mountaincar_is_at_least_dqns(runs):
    ge, dqn = (np.mean(runs[(a, "SparseMountainCar-v0")]) for a in ("ge", "dqn"))
    assert ge >= dqn, (ge, dqn)

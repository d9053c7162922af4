"""GE at its defaults against DQN on Sparse Acrobot (2 seeds, 200 episodes)."""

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
def acrobot():
    """algorithm -> per-seed metrics on Sparse Acrobot; the two trainings run side by side."""
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        runs = pool.starmap(train, [(a, "SparseAcrobot-v0") for a in ("ge", "dqn")])
    return dict(zip(("ge", "dqn"), runs, strict=True))


@pytest.mark.slow
def test_ge_final_windowed_metric_on_sparse_acrobot_is_within_5_percent_of_dqns(acrobot):
    # The metric is minus the episode length (higher is better). Measured when this was
    # written: GE -115.4, DQN -111.2. The paper's GE (flat prior, sigma 0.1) scored -498 on these
    # seeds: its widths had grown to a mean sigma_theta of 32.
    ge, dqn = (np.mean([m[-WINDOW:] for m in acrobot[a]]) for a in ("ge", "dqn"))
    assert ge >= 1.05 * dqn, (ge, dqn)

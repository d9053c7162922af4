"""GE against DQN at their defaults on Sparse MountainCar and Sparse Acrobot (2 seeds, 200
episodes)."""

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
    """Each seed's paper metric per training episode, at the algorithm's defaults."""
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


JOBS = {  # the two longest first, so that the pool of two ends soonest
    "ge acrobot": ("ge", "SparseAcrobot-v0"),
    "dqn acrobot": ("dqn", "SparseAcrobot-v0"),
    "ge mountaincar": ("ge", "SparseMountainCar-v0"),
    "dqn mountaincar": ("dqn", "SparseMountainCar-v0"),
}


@pytest.fixture(scope="module")
def runs():
    """Job name -> per-seed metrics; the trainings run two at a time."""
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        results = pool.starmap(train, JOBS.values(), chunksize=1)
    return dict(zip(JOBS, results, strict=True))


def final(metrics) -> list[float]:
    """Each seed's mean of its last WINDOW training episodes' metric."""
    return [float(np.mean(m[-WINDOW:])) for m in metrics]


@pytest.mark.slow
def test_ge_goal_rate_on_sparse_mountaincar_is_at_least_dqns(runs):
    # Goal rate of the last 20 episodes, mean over the seeds. Measured when this was written:
    # GE 0.825 (0.95, 0.7), DQN 0.55 (1.0, 0.1). With a fresh theta every step (Algorithm 2) GE
    # scored 0.0 on these seeds: dithering never builds the car's momentum, ten steps of one
    # sampled policy can. Over seeds 0-15 (docs/ge-widths.md): GE 0.49, DQN 0.37.
    ge, dqn = (np.mean(final(runs[f"{a} mountaincar"])) for a in ("ge", "dqn"))
    assert ge >= dqn and ge > 0, (ge, dqn)


@pytest.mark.slow
def test_ge_final_windowed_metric_on_sparse_acrobot_is_at_least_dqns(runs):
    # The metric is minus the episode length (higher is better). Measured when this was
    # written: GE -98.4 (-93.6, -103.15), DQN -111.2 (-115.45, -106.9); over seeds 0-15 GE
    # -96.2, ahead of DQN (-111.4) on every seed. With every layer's prior as wide as the
    # output layer's (hidden_prior_scale=None) GE scored -111.9 here, and a seed of sixteen
    # stalled near the 500-step limit; the paper's GE (flat prior, sigma 0.1) scored -498.
    ge, dqn = (np.mean(final(runs[f"{a} acrobot"])) for a in ("ge", "dqn"))
    assert ge >= dqn, (ge, dqn)

"""GE against DQN on Sparse Acrobot, and GE's acting rules on Sparse MountainCar (2 seeds, 200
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


def train(algorithm: str, env_id: str, config: dict | None = None) -> list[list[float]]:
    """Each seed's paper metric per training episode (the defaults, but for ``config``)."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    envs = [gym.make(env_id) for _ in SEEDS]
    agent = make_agent(
        algorithm, envs[0].observation_space, envs[0].action_space, config, seed=SEEDS
    )
    metrics = {seed: [] for seed in SEEDS}

    def record(episode):
        metric = ge_envs.paper_metric(
            env_id, episode.episode_return, episode.length, episode.terminated
        )
        metrics[episode.seed].append(metric)

    train_lockstep(agent, envs, SEEDS, EPISODES, record, progress=False)
    return [metrics[seed] for seed in SEEDS]


JOBS = {  # the two longest first, so that the pool of two ends soonest
    "ge acrobot": ("ge", "SparseAcrobot-v0", None),
    "ge held 20 mountaincar": ("ge", "SparseMountainCar-v0", {"resample": 20}),
    "dqn acrobot": ("dqn", "SparseAcrobot-v0", None),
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
def test_ge_final_windowed_metric_on_sparse_acrobot_is_within_5_percent_of_dqns(runs):
    # The metric is minus the episode length (higher is better). Measured when this was
    # written: GE -115.4, DQN -111.2. The paper's GE (flat prior, sigma 0.1) scored -498 on these
    # seeds: its widths had grown to a mean sigma_theta of 32.
    ge, dqn = (np.mean(final(runs[f"{a} acrobot"])) for a in ("ge", "dqn"))
    assert ge >= 1.05 * dqn, (ge, dqn)


@pytest.mark.slow
def test_holding_theta_20_steps_reaches_the_goal_of_sparse_mountaincar_on_both_seeds(runs):
    # Goal rate of the last 20 episodes, per seed. Measured when this was written: 1.0 and 0.15;
    # with a fresh theta every step (the default) 0.0 and 0.0 on these seeds, and 0.059 over
    # seeds 0-15 (bench/ge_widths.py), where holding theta gives 0.653 and DQN 0.369. Dithering
    # never builds the car's momentum; twenty steps of one sampled policy can.
    held = final(runs["ge held 20 mountaincar"])
    assert min(held) > 0 and np.mean(held) >= 0.5, held

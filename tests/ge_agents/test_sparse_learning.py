"""GE against DQN at their defaults on Sparse MountainCar and Sparse Acrobot (2 seeds, 200
episodes)."""

import numpy as np
import pytest

import ge_envs
from tests.ge_agents.helpers import train_seeds

SEEDS, EPISODES, WINDOW = [0, 1], 200, 20


def train(algorithm: str, env_id: str) -> list[list[float]]:
    """Each seed's paper metric per training episode, at the algorithm's defaults."""
    runs = train_seeds(algorithm, env_id, SEEDS, EPISODES, flush_denormals=True)
    return [
        [ge_envs.paper_metric(env_id, e.episode_return, e.length, e.terminated) for e in run.train]
        for run in runs.values()
    ]


JOBS = {
    "ge acrobot": ("ge", "SparseAcrobot-v0"),
    "dqn acrobot": ("dqn", "SparseAcrobot-v0"),
    "ge mountaincar": ("ge", "SparseMountainCar-v0"),
    "dqn mountaincar": ("dqn", "SparseMountainCar-v0"),
}


@pytest.fixture(scope="module")
def runs():
    """Job name -> per-seed metrics; each job's seeds train in lockstep, one job after another."""
    return {name: train(*job) for name, job in JOBS.items()}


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


ACROBOT_LEVEL = 15.0
"""Steps of episode length by which GE's mean final metric may trail DQN's on Sparse Acrobot:
on two seeds the sign of the gap is noise (it flipped with the CPU's kernels)."""


@pytest.mark.slow
def test_ge_on_sparse_acrobot_is_level_with_dqn_and_no_seed_stalls(runs):
    # The metric is minus the episode length (higher is better; 500 steps is the limit).
    # Measured: GE -98.4 (-93.6, -103.15), DQN -111.2 (-115.45, -106.9) on the machine this was
    # written on (over seeds 0-15 there GE -96.2, ahead of DQN's -111.4 on every seed); on an
    # AVX2 AMD EPYC, the same code: GE -108.45, DQN -98.175. With every layer's prior as wide
    # as the output layer's (hidden_prior_scale=None) a seed of sixteen stalled near the limit
    # (-432.7); the paper's GE (flat prior, sigma 0.1) scored -498 here.
    ge, dqn = (final(runs[f"{a} acrobot"]) for a in ("ge", "dqn"))
    assert np.mean(ge) >= np.mean(dqn) - ACROBOT_LEVEL, (ge, dqn)
    assert min(ge) > -200, ge  # no seed stalled

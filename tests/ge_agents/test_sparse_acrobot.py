"""GE against DQN at their defaults on Sparse Acrobot (2 seeds, 200 episodes)."""

import numpy as np
import pytest

from tests.ge_agents.helpers import final_sparse_metrics

ENV_ID = "SparseAcrobot-v0"

ACROBOT_LEVEL = 15.0
"""Steps of episode length by which GE's mean final metric may trail DQN's on Sparse Acrobot:
on two seeds the sign of the gap is noise (it flipped with the CPU's kernels)."""


@pytest.fixture(scope="module")
def finals():
    """Algorithm -> each seed's final metric; each algorithm's seeds train in lockstep."""
    return {algorithm: final_sparse_metrics(algorithm, ENV_ID) for algorithm in ("ge", "dqn")}


@pytest.mark.slow
def test_ge_on_sparse_acrobot_is_level_with_dqn_and_no_seed_stalls(finals):
    # The metric is minus the episode length (higher is better; 500 steps is the limit).
    # Measured: GE -98.4 (-93.6, -103.15), DQN -111.2 (-115.45, -106.9) on the machine this was
    # written on (over seeds 0-15 there GE -96.2, ahead of DQN's -111.4 on every seed); on an
    # AVX2 AMD EPYC, the same code: GE -108.45, DQN -98.175. With every layer's prior as wide
    # as the output layer's (hidden_prior_scale=None) a seed of sixteen stalled near the limit
    # (-432.7); the paper's GE (flat prior, sigma 0.1) scored -498 here.
    ge, dqn = finals["ge"], finals["dqn"]
    assert np.mean(ge) >= np.mean(dqn) - ACROBOT_LEVEL, (ge, dqn)
    assert min(ge) > -200, ge  # no seed stalled

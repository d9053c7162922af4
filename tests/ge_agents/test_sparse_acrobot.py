"""GE at its defaults learns Sparse Acrobot (2 seeds, 100 episodes)."""

import pytest

from tests.ge_agents.helpers import final_sparse_metrics

ENV_ID, EPISODES = "SparseAcrobot-v0", 100
STALLED = -200.0
"""A final metric at or below it (a 200-step mean episode; the limit is 500) is a stalled seed."""


@pytest.fixture(scope="module")
def finals():
    """Each seed's final metric over its last 20 of 100 episodes; the seeds train in lockstep."""
    return final_sparse_metrics(ENV_ID, EPISODES)


@pytest.mark.slow
def test_no_seed_of_ge_stalls_on_sparse_acrobot_within_100_episodes(finals):
    # The metric is minus the episode length (higher is better). Measured on an AVX2 AMD EPYC:
    # -88.3 and -109.55 (DQN on these seeds: -103.3, -100.35). The paper's GE (flat prior,
    # sigma 0.1) scored -498 over 200 episodes here, and with every layer's prior as wide as
    # the output layer's (hidden_prior_scale=None) a seed of sixteen stalled near the limit.
    assert min(finals) > STALLED, finals

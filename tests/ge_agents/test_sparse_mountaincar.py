"""GE at its defaults learns Sparse MountainCar (2 seeds, 90 episodes).

Where a learning check of two seeds can fail a broken agent, it cannot rank two working ones:
GE against DQN on these tasks is measured over sixteen seeds in docs/ge-widths.md. Sparse
Acrobot's check is its own file (test_sparse_acrobot.py), so the two run on both of make test's
workers.
"""

import numpy as np
import pytest

from tests.ge_agents.helpers import final_sparse_metrics

ENV_ID, EPISODES = "SparseMountainCar-v0", 90


@pytest.fixture(scope="module")
def finals():
    """Each seed's goal rate over its last 20 of 90 episodes; the seeds train in lockstep."""
    return final_sparse_metrics(ENV_ID, EPISODES)


@pytest.mark.slow
def test_ge_reaches_the_sparse_mountaincar_goal_in_its_last_20_of_90_episodes(finals):
    # Measured on an AVX2 AMD EPYC: 0.65 and 0.6 (0.9 and 0.65 after 120 episodes; DQN on these
    # seeds 0.0 and 0.0 after 120). The car reaches the goal only with momentum built over many
    # steps: an untrained or dithering policy scores 0.0, as the paper's GE (a fresh theta every
    # step) does on these seeds over 200 episodes; ten steps of one sampled policy can build it.
    assert np.mean(finals) >= 0.25 and min(finals) > 0, finals

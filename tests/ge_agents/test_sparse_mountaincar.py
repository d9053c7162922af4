"""GE against DQN at their defaults on Sparse MountainCar (2 seeds, 200 episodes).

Sparse Acrobot's check is its own file (test_sparse_acrobot.py), so the two trainings run on
both of make test's workers.
"""

import numpy as np
import pytest

from tests.ge_agents.helpers import final_sparse_metrics

ENV_ID = "SparseMountainCar-v0"


@pytest.fixture(scope="module")
def finals():
    """Algorithm -> each seed's final metric; each algorithm's seeds train in lockstep."""
    return {algorithm: final_sparse_metrics(algorithm, ENV_ID) for algorithm in ("ge", "dqn")}


@pytest.mark.slow
def test_ge_goal_rate_on_sparse_mountaincar_is_at_least_dqns(finals):
    # Goal rate of the last 20 episodes, mean over the seeds. Measured when this was written:
    # GE 0.825 (0.95, 0.7), DQN 0.55 (1.0, 0.1). With a fresh theta every step (Algorithm 2) GE
    # scored 0.0 on these seeds: dithering never builds the car's momentum, ten steps of one
    # sampled policy can. Over seeds 0-15 (docs/ge-widths.md): GE 0.49, DQN 0.37.
    ge, dqn = np.mean(finals["ge"]), np.mean(finals["dqn"])
    assert ge >= dqn and ge > 0, (ge, dqn)

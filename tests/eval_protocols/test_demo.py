"""The demo protocol shows what the README says it shows."""

import numpy as np
import pytest

from eval_protocols import spec
from eval_protocols.metrics import final_scores
from eval_protocols.results import load_results
from eval_protocols.runner import run_protocol


@pytest.mark.slow
def test_the_demo_shows_ge_solving_the_100_state_chain_where_dqn_does_not(tmp_path):
    protocol = spec.load("demo-chain-n100")
    statuses = run_protocol(protocol, tmp_path, progress=False)
    assert set(statuses.values()) == {"done"} and len(statuses) == 8
    results = load_results(tmp_path / protocol.name)
    train = results[results["phase"] == "train"]
    final = {}
    for agent, rows in train.groupby("agent"):
        per_seed = [
            run.sort_values("episode")["metric"].to_numpy() for _, run in rows.groupby("seed")
        ]
        final[agent] = final_scores(np.stack(per_seed), protocol.metrics.window)
    # Measured when this was written: GE 10.25, 10.25, 11.0, 10.9; DQN 0.108 on every seed.
    assert (final["ge"] >= 10).all(), final
    assert (final["dqn"] < 10).all(), final

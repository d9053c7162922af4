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
    # Measured: GE 10.25, 10.25, 11.0, 10.9 on the machine this was written on, 10.25, 9.95,
    # 10.15, 10.9 on an AVX2 AMD EPYC (its kernels' bits differ); DQN 0.108 on every seed of
    # both. Optimal is 11; the far end pays 1 a step, and epsilon-greedy DQN never finds it.
    assert (final["ge"] > 9).all() and (final["dqn"] < 1).all(), final
    evals = results[results["phase"] == "eval"]
    last = evals[evals["iteration"] == evals["iteration"].max()]
    greedy = last.groupby("agent")["metric"].apply(list).to_dict()
    assert greedy["ge"] == [11.0] * 4, greedy  # every seed's greedy policy is optimal
    assert max(greedy["dqn"]) < 1, greedy

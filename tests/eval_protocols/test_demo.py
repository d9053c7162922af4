"""The demo protocol shows what the README says it shows."""

import json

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
    summaries = (tmp_path / protocol.name).glob("runs/*/seed-*.json")
    assert not any(json.loads(p.read_text())["initial_greedy_reaches"] for p in summaries)
    train = results[results["phase"] == "train"]
    final = {}
    for agent, rows in train.groupby("agent"):
        per_seed = [
            run.sort_values("episode")["metric"].to_numpy() for _, run in rows.groupby("seed")
        ]
        final[agent] = final_scores(np.stack(per_seed), protocol.metrics.window)
    # Measured on seeds 0, 1, 3, 4 (seed 2 starts lucky) on an AVX2 AMD EPYC: GE 11.0, 9.7,
    # 10.35, 11.0; DQN 0.027, 0.108, 0.108, 0.108. Optimal is 11; the far end pays 1 a step,
    # and epsilon-greedy DQN never finds it.
    assert (final["ge"] > 9).all() and (final["dqn"] < 1).all(), final
    evals = results[results["phase"] == "eval"]
    last = evals[evals["iteration"] == evals["iteration"].max()]
    greedy = last.groupby("agent")["metric"].apply(list).to_dict()
    assert greedy["ge"] == [11.0] * 4, greedy  # every seed's greedy policy is optimal
    assert max(greedy["dqn"]) < 1, greedy

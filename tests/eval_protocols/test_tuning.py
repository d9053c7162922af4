"""Tune, then evaluate: the point chosen from the tuning files alone, evaluated on fresh seeds."""

import json

import numpy as np
import pandas as pd
import pytest

from eval_protocols import reproduction, spec, tuning
from eval_protocols.cli import main
from eval_protocols.reference import load_reference, write_reference
from tests.eval_protocols.protocol_helpers import ONE_PROCESS, tiny_protocol

TUNED = tiny_protocol(
    name="tuned-chain",
    description="a tuned chain protocol for tests",
    seeds=2,
    budget={"iterations": 2, "episodes_per_iteration": 3},
    metrics={"window": 3},
    scales=None,
    tune={
        "seeds": [10, 11],
        "grid": {
            "ge": {"rho": [-7.0, -1.0], "sigma": [0.1, 0.01]},
            "dqn": {"epsilon": [0.05, 0.5]},
        },
    },
)


def hand_choice(folder, label, points, window=3):
    """The point with the highest mean final windowed training metric, ties to the first."""
    best, best_score = None, -np.inf
    for point in points:
        finals = []
        for seed in (10, 11):
            rows = pd.read_csv(
                folder / "tuning" / "runs" / f"{label}__{point}" / f"seed-{seed}.csv"
            )
            train = rows[rows["phase"] == "train"].sort_values("episode")
            finals.append(train["metric"].to_numpy()[-window:].mean())
        if np.mean(finals) > best_score:
            best, best_score = point, np.mean(finals)
    return best


def test_tuning_chooses_the_hand_computed_point_and_evaluates_only_it(
    write_protocol, tmp_path, capsys
):
    path = write_protocol(TUNED)
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), *ONE_PROCESS, "--no-progress"]
    assert main(argv) == 0
    folder = out / "tuned-chain"
    protocol = spec.load(str(path))
    points = {
        label: [run.grid_point for run in protocol.tuning().runs() if run.agent == label]
        for label in ("ge", "dqn")
    }
    assert len(points["ge"]) == 4 and len(points["dqn"]) == 2
    selection = json.loads((folder / "tuning" / "selection.json").read_text())
    for label in ("ge", "dqn"):
        chosen = hand_choice(folder, label, points[label])
        assert selection[label]["chosen"] == chosen
        for seed in (0, 1):  # the evaluation seeds trained at the chosen point only
            summary = json.loads((folder / "runs" / label / f"seed-{seed}.json").read_text())
            for key, value in selection[label]["point"].items():
                assert summary["config"][key] == value
    assert sorted(p.name for p in (folder / "runs").iterdir()) == ["dqn", "ge"]
    scores = pd.read_csv(folder / "tuning" / "scores.csv")
    assert len(scores) == 12 and set(scores["seed"]) == {10, 11}

    before = {p: p.stat().st_mtime_ns for p in folder.rglob("seed-*")}
    assert main(argv) == 0  # both phases skip
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("seed-*")} == before

    budget = "Tuning budget (grid points x tuning seeds): ge 4 x 2, dqn 2 x 2; NOT equal."
    assert main(["report", str(folder)]) == 0
    assert budget in capsys.readouterr().out
    write_reference(folder, protocol, tmp_path / "reference")
    line = reproduction.tuning_line(
        load_reference(str(tmp_path / "reference" / "tuned-chain")), protocol
    )
    point = {label: selection[label]["point"] for label in ("ge", "dqn")}
    assert line == (
        f"{budget} Chosen: `ge` rho={point['ge']['rho']}, sigma={point['ge']['sigma']}; "
        f"`dqn` epsilon={point['dqn']['epsilon']}.\n"
    )


@pytest.mark.parametrize("name", [n for n in spec.builtin_names() if spec.load(n).tune])
def test_every_agent_of_a_built_in_tuned_protocol_has_the_same_tuning_budget(name):
    for scale in (None, "quick"):
        protocol = spec.load(name, scale=scale)
        assert len(set(tuning.budget(protocol).values())) == 1, (name, scale)
        assert tuning.budget_line(protocol).endswith("; the same for every agent.")

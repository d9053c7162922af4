"""Tune, then evaluate: the point chosen from the tuning files alone, evaluated on fresh seeds."""

import dataclasses
import json
import shutil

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


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """TUNED run once, tuning then evaluation: (its results folder, protocol, ge-eval argv)."""
    root = tmp_path_factory.mktemp("tuned")
    path = root / "protocol.yaml"
    path.write_text(TUNED)
    argv = ["run", str(path), "--out", str(root / "out"), *ONE_PROCESS, "--no-progress"]
    assert main(argv) == 0
    return root / "out" / "tuned-chain", spec.load(str(path)), argv


def test_tuning_chooses_the_hand_computed_point_and_evaluates_only_it(tuned, tmp_path, capsys):
    folder, protocol, argv = tuned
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
    score = {label: selection[label]["scores"][selection[label]["chosen"]] for label in point}
    assert line == (
        f"{budget} Chosen: `ge` rho={point['ge']['rho']}, sigma={point['ge']['sigma']} "
        f"(best of 4 tuning points: {score['ge']:.2f}); `dqn` epsilon={point['dqn']['epsilon']} "
        f"(best of 2 tuning points: {score['dqn']:.2f}).\n"
    )


def test_a_tuned_protocols_reference_holds_its_tuning_runs_their_scores_and_cost(tuned, tmp_path):
    folder, protocol, _ = tuned
    written = write_reference(folder, protocol, tmp_path)
    sweep = [run.label for run in protocol.tuning().runs()]
    assert sorted(p.name for p in (tmp_path / "tuned-chain" / "tuning").iterdir()) == sorted(
        f"{label}.json.gz" for label in sweep
    )
    assert len(written) == 2 + len(sweep)
    reference = load_reference(str(tmp_path / "tuned-chain"))
    assert reference.labels == ["dqn", "ge"] and reference.tuning.labels == sorted(sweep)
    selection = json.loads((folder / "tuning" / "selection.json").read_text())
    lines = reproduction.grid_table(reference, protocol, "ge").splitlines()  # chain returns < 10
    assert lines[:2] == ["| rho \\ sigma | sigma = 0.1 | sigma = 0.01 |", "|---|---|---|"]
    assert (
        lines[2]
        .split(" | ")[1]
        .startswith(f"{selection['ge']['scores']['rho=-7.0,sigma=0.1']:.2f} [")
    )
    assert lines[-1] == "2 seeds per grid point."
    lines = reproduction.grid_table(reference, protocol, "dqn").splitlines()
    assert lines[0] == "| epsilon | final metric |"
    assert (
        lines[3].split(" | ")[1].startswith(f"{selection['dqn']['scores']['epsilon=0.5']:.2f} [")
    )
    walls = {
        tuple(s["lockstep_batch"]): s["wall_s"]
        for s in [*reference.summaries.values(), *reference.tuning.summaries.values()]
    }
    cost = reproduction.cost_line(reference)
    assert (
        cost.startswith(f"tuning: 12 runs in {len(walls) - 2} lockstep batches, ")
        and "evaluation: 4 runs in 2 lockstep batches, " in cost
    ), cost
    assert f"; {sum(walls.values()) / 3600:.2f} h of wall time in all" in cost, cost


def test_runs_of_another_point_than_their_tuning_runs_choose_are_refused(tuned, tmp_path):
    folder, protocol, _ = tuned
    write_reference(folder, protocol, tmp_path)
    reference = load_reference(str(tmp_path / "tuned-chain"))
    selection = json.loads((folder / "tuning" / "selection.json").read_text())
    other = next(p for p in ("epsilon=0.05", "epsilon=0.5") if p != selection["dqn"]["chosen"])
    for key, summary in reference.summaries.items():
        if key[0] == "dqn":
            summary["resolved_config"]["epsilon"] = float(other.split("=")[1])
    with pytest.raises(ValueError) as refused:
        reproduction.tuning_line(reference, protocol)
    assert str(refused.value) == (
        f"tuned-chain: dqn's runs ran {other}, but its tuning runs choose "
        f"{selection['dqn']['chosen']}"
    )


def test_a_tuned_agent_without_its_whole_tuning_sweep_is_refused_by_reference(tuned, tmp_path):
    folder, protocol, _ = tuned
    shutil.copytree(folder, tmp_path / "tuned-chain")
    for path in (tmp_path / "tuned-chain" / "tuning" / "runs").glob("dqn__epsilon=0.5/*"):
        path.unlink()
    with pytest.raises(ValueError, match=r"no finished tuning runs of dqn__epsilon=0\.5; "):
        write_reference(tmp_path / "tuned-chain", protocol, tmp_path / "reference")


def test_a_report_block_over_a_tuned_protocol_needs_its_tuning_runs(tuned, tmp_path):
    folder, protocol, _ = tuned
    write_reference(folder, protocol, tmp_path)
    shipped = load_reference(str(tmp_path / "tuned-chain"))
    (block,) = reproduction.blocks("<!-- reproduce: cost tuned-chain -->\n<!-- /reproduce -->")
    frame = shipped.tuning.frame
    ge_only = dataclasses.replace(shipped.tuning, frame=frame[frame["agent"].str.startswith("ge")])
    for tuning_runs, lacking in ((None, "dqn, ge"), (ge_only, "dqn")):
        part = dataclasses.replace(shipped, tuning=tuning_runs)
        with pytest.raises(ValueError) as refused:
            reproduction.render(block, tmp_path, False, lambda name, part=part: (part, protocol))
        assert str(refused.value) == (
            f"line 1: the shipped reference files of tuned-chain lack the tuning runs of {lacking}: "
            "write its reference files again from a results folder that has them (ge-eval reference)"
        )
    assert reproduction.render(block, tmp_path, False, lambda name: (shipped, protocol))[0] == (
        reproduction.cost_line(shipped)
    )


@pytest.mark.parametrize("name", [n for n in spec.builtin_names() if spec.load(n).tune])
def test_every_agent_of_a_built_in_tuned_protocol_has_the_same_tuning_budget(name):
    for scale in (None, "quick"):
        protocol = spec.load(name, scale=scale)
        assert len(set(tuning.budget(protocol).values())) == 1, (name, scale)
        assert tuning.budget_line(protocol).endswith("; the same for every agent.")

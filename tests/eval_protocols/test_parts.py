"""A sweep in parts (``ge-eval run --agents``): the folder ends as one whole sweep's would."""

import dataclasses
import gzip
import json

import pytest

from eval_protocols import spec
from eval_protocols.cli import main as ge_eval
from eval_protocols.jobs import plan
from eval_protocols.reference import write_reference
from tests.eval_protocols.protocol_helpers import ONE_PROCESS, csv_bytes, tiny_protocol
from tests.eval_protocols.test_tuning import TUNED

TUNED_AND_GRID = tiny_protocol(
    name="tuned-chain",
    seeds=2,
    scales=None,
    grid={"dqn": {"epsilon": [0.05, 0.5]}},  # dqn: a grid, not tuned
    tune={"seeds": [10], "grid": {"ge": {"rho": [-7.0, -1.0]}}},
)


def run(path, out, *extra):
    """``ge-eval run`` of ``path`` into ``out`` in this process; its exit status."""
    return ge_eval(["run", str(path), "--out", str(out), *ONE_PROCESS, "--no-progress", *extra])


def folder_files(out):
    """{path: bytes} of a sweep's files: runs, the tuning choice and the protocol file."""
    folder = out / "tuned-chain"
    names = ("protocol.yaml", "tuning/selection.json", "tuning/scores.csv")
    return {**csv_bytes(out), **{name: (folder / name).read_bytes() for name in names}}


def test_a_tuned_protocol_swept_agent_by_agent_writes_the_whole_sweeps_files(
    write_protocol, tmp_path
):
    path = write_protocol(TUNED)
    assert run(path, tmp_path / "whole") == 0
    assert run(path, tmp_path / "parts", "--agents", "dqn") == 0
    assert sorted(p.name for p in (tmp_path / "parts/tuned-chain/runs").iterdir()) == ["dqn"]
    assert run(path, tmp_path / "parts", "--agents", "ge") == 0
    # ge's point is chosen with dqn's tuning runs in the folder: the choice covers both
    assert folder_files(tmp_path / "parts") == folder_files(tmp_path / "whole")


def test_a_part_without_tuned_agents_leaves_the_tuning_choice_to_the_part_with_them(
    write_protocol, tmp_path
):
    path = write_protocol(TUNED_AND_GRID)
    assert run(path, tmp_path / "whole") == 0
    assert run(path, tmp_path / "parts", "--agents", "dqn") == 0
    assert not (tmp_path / "parts" / "tuned-chain" / "tuning").exists()
    assert run(path, tmp_path / "parts", "--agents", "ge") == 0
    assert folder_files(tmp_path / "parts") == folder_files(tmp_path / "whole")


def result_times(folder, runs):
    """{result CSV: its mtime} of the run folders ``folder/<runs>`` (a glob)."""
    csvs = folder.glob(f"{runs}/seed-*.csv")
    return {p: p.stat().st_mtime_ns for p in csvs if p.stem.removeprefix("seed-").isdigit()}


def test_force_on_a_part_removes_its_runs_and_checkpoints_and_keeps_the_others(
    write_protocol, tmp_path
):
    path, out = write_protocol(TUNED_AND_GRID), tmp_path / "out"
    assert run(path, out) == 0
    folder = out / "tuned-chain"
    others, ours = (result_times(folder, pattern) for pattern in ("runs/dqn__*", "**/runs/ge*"))
    assert len(others) == 4 and len(ours) == 4  # dqn: 2 points x 2 seeds; ge: 2 tuning, 2 runs
    ge = spec.load(str(path)).only(["ge"])
    for phase in (ge.tuning(), ge):  # checkpoints a kill left; resuming one would fail its run
        for job in plan(phase, tmp_path / "nothing-finished"):
            dataclasses.replace(job, out=out).checkpoint_path.write_text("not a checkpoint")
    assert run(path, out, "--agents", "ge", "--force") == 0
    assert not list(folder.glob("**/.checkpoint-*"))
    assert result_times(folder, "runs/dqn__*") == others
    assert all(p.stat().st_mtime_ns != ours[p] for p in ours)


def test_a_part_skips_and_force_reruns_only_its_own_agents(write_protocol, tmp_path, capsys):
    path, out = write_protocol(), tmp_path / "out"
    assert run(path, out) == 0
    ge_csv, dqn_csv = (
        out / "tiny-chain" / "runs" / label / "seed-0.csv" for label in ("ge", "dqn")
    )
    before = {csv: (csv.stat().st_mtime_ns, csv.read_bytes()) for csv in (ge_csv, dqn_csv)}
    capsys.readouterr()
    assert run(path, out, "--agents", "dqn") == 0
    assert capsys.readouterr().out.startswith("0 runs done, 3 skipped")
    assert run(path, out, "--agents", "dqn", "--force") == 0
    assert capsys.readouterr().out.startswith("3 runs done, 0 failed")
    assert (ge_csv.stat().st_mtime_ns, ge_csv.read_bytes()) == before[ge_csv]
    assert dqn_csv.stat().st_mtime_ns != before[dqn_csv][0]
    assert dqn_csv.read_bytes() == before[dqn_csv][1]


def test_agents_that_a_protocol_lacks_are_refused_in_one_line_before_any_work(
    write_protocol, tmp_path, capsys
):
    path, out = write_protocol(), tmp_path / "out"
    assert run(path, out, "--agents", "ge,noisy") == 2
    assert run(path, out, "--agents", "ge,") == 2
    assert capsys.readouterr().err.splitlines() == [
        "ge-eval: error: --agents: 'noisy' is not an agent of tiny-chain (its agents: ge, dqn)",
        "ge-eval: error: --agents must be labels separated by commas, got 'ge,'",
    ]
    assert not out.exists()


def reference_runs(path):
    """A reference file's record with each run's batch wall time (``wall_s``) left out."""
    record = json.loads(gzip.decompress(path.read_bytes()))
    for run in record["runs"]:
        run["summary"].pop("wall_s")
    return record


def test_each_finished_part_ships_its_own_reference_files(write_protocol, tmp_path):
    path = write_protocol()
    protocol = spec.load(str(path))
    assert run(path, tmp_path / "whole") == 0
    assert run(path, tmp_path / "part", "--agents", "dqn") == 0
    whole = write_reference(tmp_path / "whole" / "tiny-chain", protocol, tmp_path / "ref-whole")
    part = write_reference(tmp_path / "part" / "tiny-chain", protocol, tmp_path / "ref-part")
    assert [p.name for p in part] == ["dqn.json.gz"]
    assert [p.name for p in whole] == ["dqn.json.gz", "ge.json.gz"]
    assert reference_runs(part[0]) == reference_runs(whole[0])
    (tmp_path / "part" / "tiny-chain" / "runs" / "dqn" / "seed-1.csv").unlink()
    with pytest.raises(ValueError, match=r"agent 'dqn' has no finished run of seeds \[1\]"):
        write_reference(tmp_path / "part" / "tiny-chain", protocol, tmp_path / "ref-part")

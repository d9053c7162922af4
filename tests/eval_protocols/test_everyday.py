"""Everyday use of the two commands: reruns, --force, --out checks, file modes."""

import os
import stat

from eval_protocols.cli import main as ge_eval
from ge_agents.cli import main as ge_train


def test_a_rerun_says_how_many_runs_it_skipped_and_force_reruns_them(
    write_protocol, tmp_path, capsys
):
    path, out = write_protocol(), tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--no-progress"]
    assert ge_eval(argv) == 0
    capsys.readouterr()
    assert ge_eval(argv) == 0
    assert (
        "0 runs done, 6 skipped (finished earlier; --force reruns them)" in capsys.readouterr().out
    )
    csv = out / "tiny-chain" / "runs" / "ge" / "seed-0.csv"
    before = (csv.stat().st_mtime_ns, csv.read_bytes())
    assert ge_eval([*argv, "--force"]) == 0
    assert capsys.readouterr().out.startswith("6 runs done, 0 failed")
    assert csv.stat().st_mtime_ns != before[0] and csv.read_bytes() == before[1]


def test_ge_train_refuses_to_overwrite_an_earlier_run_unless_forced(tmp_path, capsys):
    argv = ["dqn", "ChainMDP-v0", "--episodes", "2", "--out", str(tmp_path), "--no-progress"]
    assert ge_train(argv) == 0
    assert ge_train(argv) == 2
    err = capsys.readouterr().err
    assert "holds an earlier run's results; --force overwrites them" in err
    assert err.count("\n") == 1
    assert ge_train([*argv, "--force"]) == 0


def test_an_out_that_is_a_file_is_refused_before_any_work(write_protocol, tmp_path, capsys):
    file = tmp_path / "a-file"
    file.write_text("mine")
    assert ge_train(["dqn", "ChainMDP-v0", "--out", str(file), "--no-progress"]) == 2
    assert ge_eval(["run", str(write_protocol()), "--out", str(file), "--no-progress"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"ge-train: error: --out: {file} is a file, not a folder",
        f"ge-eval: error: --out: {file} is a file, not a folder",
    ]
    assert file.read_text() == "mine"


def test_result_files_get_the_mode_the_umask_allows(write_protocol, tmp_path):
    old = os.umask(0o022)
    try:
        assert (
            ge_eval(["run", str(write_protocol()), "--out", str(tmp_path), "--no-progress"]) == 0
        )
    finally:
        os.umask(old)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert files and {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o644}

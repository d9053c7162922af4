"""Everyday use of the two commands: reruns, --force, --out checks, file modes."""

import os
import stat

import pytest

from eval_protocols.cli import main as ge_eval
from eval_protocols.runner import sole_sweep
from ge_agents.cli import main as ge_train
from tests.eval_protocols.protocol_helpers import ONE_PROCESS, agent_entry, chain, tiny_protocol

GENEROUS_STOP_BOUND_S = 30
"""How soon after Ctrl-C ge-eval must have stopped: a hang guard, not a speed claim. It catches a
sweep that goes on training or waits on its workers; the margin is for a busy 2-core CI runner."""


def test_a_rerun_says_how_many_runs_it_skipped_and_force_reruns_them(
    write_protocol, tmp_path, capsys
):
    path, out = write_protocol(), tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), *ONE_PROCESS, "--no-progress"]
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
        path = write_protocol()  # under this umask too: it is one of the files checked
        assert (
            ge_eval(["run", str(path), "--out", str(tmp_path), *ONE_PROCESS, "--no-progress"]) == 0
        )
    finally:
        os.umask(old)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert files and {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o644}


TWO_JOBS = tiny_protocol(
    name="two-jobs",
    description=None,
    env=chain(30),
    agents={
        "ge": agent_entry("ge", hidden_sizes=[32], learning_starts=50),
        "dqn": agent_entry("dqn", hidden_sizes=[32], learning_starts=50),
    },
    seeds=2,
    # Long enough that no job ends before Ctrl-C, 2 s after the workers start: at 8 iterations
    # dqn's job took 4.8 s and ge's 7.6 s on a busy 2-core machine, so 12 leave room on a fast one.
    budget={"iterations": 12, "episodes_per_iteration": 10},
    metrics=None,
    scales=None,
)


def _children(pid: int) -> set[int]:
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        found.add(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.pool
def test_ctrl_c_stops_a_pool_sweep_without_hanging_with_one_line_and_a_rerun_finishes_it(
    write_protocol, tmp_path
):
    import contextlib
    import signal
    import subprocess
    import sys
    import time

    from eval_protocols import spec
    from eval_protocols.runner import run_protocol

    path, out = write_protocol(TWO_JOBS), tmp_path / "out"
    command = [sys.executable, "-m", "eval_protocols.cli", "run", str(path), "--out", str(out)]
    process = subprocess.Popen(
        [*command, "--jobs", "2", "--no-progress"], stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 60
    while len(_children(process.pid)) < 3 and time.monotonic() < deadline:  # 2 workers, 1 manager
        time.sleep(0.1)
    time.sleep(2.0)  # the workers are training
    workers = _children(process.pid)
    process.send_signal(signal.SIGINT)
    start = time.monotonic()
    try:
        _, err = process.communicate(timeout=GENEROUS_STOP_BOUND_S)
    except subprocess.TimeoutExpired:
        for pid in [process.pid, *workers]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        process.communicate()
        pytest.fail(f"ge-eval still ran {GENEROUS_STOP_BOUND_S} s after Ctrl-C")
    assert time.monotonic() - start < GENEROUS_STOP_BOUND_S
    assert process.returncode == 130
    assert err.splitlines() == ["ge-eval: interrupted: 0 runs finished, rerun to resume"], err
    time.sleep(0.5)
    assert not [pid for pid in workers if _alive(pid)]
    assert subprocess.run([*command, "--jobs", "2", "--no-progress"]).returncode == 0
    run_protocol(spec.load(str(path)), tmp_path / "whole", jobs=2, progress=False)
    files = sorted(p.relative_to(out) for p in out.rglob("seed-*.csv"))
    assert files == sorted(
        p.relative_to(tmp_path / "whole") for p in (tmp_path / "whole").rglob("seed-*.csv")
    )
    for name in files:
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()
    assert not [p for p in out.rglob(".*")]


@pytest.mark.slow
@pytest.mark.pool
def test_ctrl_c_while_the_workers_still_start_prints_the_one_line_and_no_traceback(
    write_protocol, tmp_path
):
    import signal
    import subprocess
    import sys
    import time

    path = write_protocol(TWO_JOBS)
    command = [sys.executable, "-m", "eval_protocols.cli", "run", str(path)]
    process = subprocess.Popen(
        [*command, "--out", str(tmp_path), "--jobs", "2", "--no-progress"],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    deadline = time.monotonic() + 60
    while len(_children(process.pid)) < 3 and time.monotonic() < deadline:  # 2 workers, 1 manager
        time.sleep(0.01)
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches every process of the group
    _, err = process.communicate(timeout=GENEROUS_STOP_BOUND_S)
    assert process.returncode == 130
    assert err.splitlines() == ["ge-eval: interrupted: 0 runs finished, rerun to resume"], err


@pytest.mark.slow
@pytest.mark.pool
def test_the_workers_of_a_killed_sweep_end_with_it(write_protocol, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    path = write_protocol(TWO_JOBS)
    command = [sys.executable, "-m", "eval_protocols.cli", "run", str(path)]
    process = subprocess.Popen([*command, "--out", str(tmp_path), "--jobs", "2", "--no-progress"])
    deadline = time.monotonic() + 60
    while len(_children(process.pid)) < 3 and time.monotonic() < deadline:  # 2 workers, 1 manager
        time.sleep(0.1)
    time.sleep(2.0)  # the workers are training
    children = _children(process.pid)
    assert len(children) >= 3, children
    process.send_signal(signal.SIGKILL)  # no handler runs: the driver cannot stop its workers
    process.wait()
    deadline = time.monotonic() + GENEROUS_STOP_BOUND_S
    while [pid for pid in children if _alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [pid for pid in children if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"{len(left)} of the sweep's processes outlived it"
    assert not list(tmp_path.rglob("seed-*.csv"))  # no job had finished, none went on to


def test_a_sweep_into_a_folder_that_another_sweep_holds_is_refused_in_one_line(
    write_protocol, tmp_path, capsys
):
    import fcntl

    path, folder = write_protocol(TWO_JOBS), tmp_path / "two-jobs"
    written = folder / "runs" / "ge" / "seed-0.csv"  # a run the other sweep has finished
    written.parent.mkdir(parents=True)
    written.write_text("the other sweep's\n")
    held = os.open(folder, os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
    try:
        for force in ([], ["--force"]):  # --force would delete the other sweep's results
            out = ["--out", str(tmp_path), *ONE_PROCESS, "--no-progress", *force]
            assert ge_eval(["run", str(path), *out]) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1, err
            assert f"{folder}: another ge-eval run is writing there; let it finish" in err
    finally:
        os.close(held)
    assert [p for p in folder.rglob("*") if p.is_file()] == [written]  # nothing written, or lost


def test_a_sweep_locks_its_folders_in_one_order_whatever_order_they_come_in(tmp_path, monkeypatch):
    opened, real_open = [], os.open
    monkeypatch.setattr(
        os, "open", lambda path, *args: opened.append(path) or real_open(path, *args)
    )
    for order in (["b", "a", "c"], ["c", "b", "a"]):
        opened.clear()
        with sole_sweep([tmp_path / name for name in order]):
            assert [path.name for path in opened] == ["a", "b", "c"]


def test_a_refused_sweep_leaves_no_empty_folder_behind(write_protocol, tmp_path, capsys):
    path, out = write_protocol(TWO_JOBS), tmp_path / "new" / "out"
    other = write_protocol(TWO_JOBS.replace("name: two-jobs", "name: other"), "other.yaml")
    (out / "other").mkdir(parents=True)
    (out / "other" / "protocol.yaml").write_text("name: other\n")  # another version of it
    assert ge_eval(["run", str(path), str(other), "--out", str(out), *ONE_PROCESS]) == 2
    assert "holds a different protocol" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["other"]  # two-jobs' folder is gone again


def test_ge_eval_help_and_argument_errors_import_neither_torch_nor_matplotlib():
    import subprocess
    import sys

    code = (
        "import sys; from eval_protocols.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "main(['run', 'fig2a-chain-n10', '--jobs', '0'])\n"
        "print(sorted({'torch', 'matplotlib', 'pandas'} & set(sys.modules)))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip().splitlines()[-1] == "[]", result.stdout + result.stderr


def test_progress_in_a_log_file_is_plain_lines_not_carriage_returns(write_protocol, tmp_path):
    import subprocess
    import sys

    command = [sys.executable, "-m", "eval_protocols.cli", "run", str(write_protocol())]
    result = subprocess.run(
        [*command, "--out", str(tmp_path), *ONE_PROCESS], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert "\r" not in result.stderr
    lines = result.stderr.splitlines()
    assert lines[-1] == "tiny-chain runs: 6/6 finished" and len(lines) == 2  # 2 batches


def test_a_sweep_records_its_commands_configs_agents_and_tensorboard_scalars(
    write_protocol, tmp_path, capsys
):
    import csv
    import json
    from functools import partial

    import gymnasium as gym
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from ge_agents import load_agent
    from ge_agents.training import run_episode

    path, out, board = write_protocol(), tmp_path / "out", tmp_path / "board"
    argv = ["run", str(path), "--out", str(out), *ONE_PROCESS, "--no-progress", "--save-agents"]
    assert ge_eval([*argv, "--tensorboard", str(board), "--record-wall-time"]) == 0
    assert ge_eval(argv) == 0  # a rerun adds its line
    folder = out / "tiny-chain"
    commands = (folder / "commands.txt").read_text().splitlines()
    assert commands == [
        "ge-eval " + " ".join([*argv, "--tensorboard", str(board), "--record-wall-time"]),
        "ge-eval " + " ".join(argv),
    ]
    run = folder / "runs" / "ge"
    summary = json.loads((run / "seed-1.json").read_text())
    assert summary["config"] == {"hidden_sizes": [16], "learning_starts": 20}
    assert summary["resolved_config"]["hidden_sizes"] == [16]
    assert summary["resolved_config"]["batch_size"] == 64  # the defaults filled in
    with open(run / "seed-1.training.csv", newline="") as f:
        log = list(csv.DictReader(f))
    assert all(float(row["env_steps_per_s"]) > 0 for row in log)
    assert float(log[-1]["mean_abs_q"]) > 0
    agent = load_agent(run / "seed-1.pt")
    with open(run / "seed-1.csv", newline="") as f:
        last_greedy = [row for row in csv.DictReader(f) if row["phase"] == "eval"][-1]
    env = gym.make("ChainMDP-v0", n=5)
    greedy, _, _ = run_episode(partial(agent.act, explore=False), env, 0)
    assert greedy == pytest.approx(float(last_greedy["return"]))  # the chain is deterministic
    events = EventAccumulator(str(board / "tiny-chain" / "ge" / "seed-1")).Reload()
    assert {"episode/metric", "greedy/return", "train/loss", "train/mean_abs_q"} <= set(
        events.Tags()["scalars"]
    )

import csv
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from eval_protocols import spec
from eval_protocols.cli import main
from eval_protocols.results import RESULT_COLUMNS
from eval_protocols.runner import RunOptions, plan, run_protocol
from tests.eval_protocols.protocol_helpers import (
    ONE_PROCESS,
    agent_entry,
    chain,
    csv_bytes,
    tiny_fields,
    tiny_protocol,
)


def run(path, out, jobs=1, scale=None):
    return run_protocol(spec.load(str(path), scale), out, jobs=jobs, progress=False)


@pytest.fixture
def tiny(write_protocol):
    return write_protocol()


def test_result_files_have_exactly_the_schema_columns_and_the_chain_metric(tiny, tmp_path):
    statuses = run(tiny, tmp_path)
    assert set(statuses.values()) == {"done"} and len(statuses) == 6
    folder = tmp_path / "tiny-chain" / "runs" / "ge"
    with open(folder / "seed-1.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == RESULT_COLUMNS
    train = [r for r in rows if r["phase"] == "train"]
    evals = [r for r in rows if r["phase"] == "eval"]
    assert [int(r["episode"]) for r in train] == list(range(6))
    assert [int(r["iteration"]) for r in train] == [0, 0, 0, 1, 1, 1]
    assert [(int(r["episode"]), int(r["iteration"])) for r in evals] == [(2, 0), (5, 1)]
    assert all(r["metric"] == r["return"] and int(r["length"]) == 14 for r in rows)
    assert int(train[-1]["env_steps"]) == 6 * 14  # eval episodes do not count
    assert all(r["wall_s"] == "" for r in rows)
    summary = json.loads((folder / "seed-1.json").read_text())
    assert summary["seed"] == 1 and {"env_seed", "agent_seed", "versions", "wall_s"} <= set(
        summary
    )
    assert isinstance(summary["initial_greedy_reaches"], bool)
    with open(folder / "seed-1.visits.csv", newline="") as f:
        visits = list(csv.reader(f))
    assert visits[0] == ["episode", "s1", "s2", "s3", "s4", "s5"] and len(visits) == 7
    assert all(row[2] == "1" for row in visits[1:])  # every episode starts in s2
    assert (tmp_path / "tiny-chain" / "protocol.yaml").exists()


def test_the_training_log_has_a_row_per_iteration_with_the_loss_and_the_widths_of_ge(
    tiny, tmp_path
):
    run(tiny, tmp_path)
    for agent, columns in (("dqn", []), ("ge", ["sigma_theta_0", "sigma_theta_1"])):
        path = tmp_path / "tiny-chain" / "runs" / agent / "seed-1.training.csv"
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        assert [int(r["iteration"]) for r in rows] == [0, 1]
        assert [int(r["episode"]) for r in rows] == [2, 5]  # each iteration's last
        assert [int(r["env_steps"]) for r in rows] == [3 * 14, 6 * 14]
        header = ["iteration", "episode", "env_steps", "env_steps_per_s", "loss", "mean_abs_q"]
        assert list(rows[0])[:6] == header  # the columns of ge-train's training logs
        assert set(columns) <= set(rows[0]) and ("sigma_theta_max" in rows[0]) == bool(columns)
        for column in columns:  # Gaussian weights start at sigma_theta = 0.017
            assert float(rows[0][column]) == pytest.approx(0.017, rel=0.05)
        assert all(np.isfinite(float(r["loss"])) for r in rows)


@pytest.mark.pool
def test_same_protocol_twice_and_with_1_or_2_jobs_gives_byte_identical_csvs(tiny, tmp_path):
    run(tiny, tmp_path / "a", jobs=1)
    run(tiny, tmp_path / "b", jobs=1)
    run(tiny, tmp_path / "c", jobs=2)
    a, b, c = (csv_bytes(tmp_path / x) for x in "abc")
    assert len(a) == 18  # 2 agents x 3 seeds: results, visits and training logs
    assert a == b == c


def test_a_deleted_run_is_recreated_alone_and_identical(tiny, tmp_path):
    run(tiny, tmp_path)
    target = tmp_path / "tiny-chain" / "runs" / "dqn" / "seed-2.csv"
    before = csv_bytes(tmp_path)
    others = [
        p for p in tmp_path.rglob("seed-*") if p.parent != target.parent or p.name[:7] != "seed-2."
    ]
    mtimes = {p: p.stat().st_mtime_ns for p in others}
    target.unlink()
    assert run(tiny, tmp_path) == {"dqn/seed-2": "done"}
    assert csv_bytes(tmp_path) == before
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes  # no other run's file rewritten


def test_a_sweep_removes_the_temp_files_and_checkpoints_a_killed_one_left(tiny, tmp_path):
    from eval_protocols.jobs import clean_stale_files

    protocol = spec.load(str(tiny))
    runs = tmp_path / protocol.name / "runs"
    wanted = plan(protocol, tmp_path)[0].checkpoint_path  # a batch still to train resumes there
    left = [
        runs / "dqn" / ".seed-0.csv.k3x9.tmp",  # a run's file, half written
        runs / f".{wanted.name}.u7q2.tmp",  # a checkpoint, half written
        runs / ".checkpoint-0123456789abcdef.pt",  # a checkpoint of no batch still to train
    ]
    for path in [*left, wanted]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
    clean_stale_files(protocol, tmp_path)
    assert [p for p in runs.rglob("*") if p.is_file()] == [wanted]


def test_a_finished_sweep_rerun_does_no_training(tiny, tmp_path, monkeypatch):
    run(tiny, tmp_path)
    protocol = spec.load(str(tiny))
    assert plan(protocol, tmp_path) == []
    import eval_protocols.lockstep as lockstep

    monkeypatch.setattr(lockstep, "train_lockstep", lambda *a, **k: pytest.fail("trained"))
    assert run(tiny, tmp_path) == {}


def test_a_failing_run_leaves_its_reason_the_others_finish_and_the_exit_is_non_zero(
    write_protocol, tmp_path, capsys
):
    agents = tiny_fields()["agents"]
    agents["dqn"]["config"]["learning_rate"] = 1.0e12
    path = write_protocol(tiny_protocol(agents=agents))
    assert main(["run", str(path), "--out", str(tmp_path), *ONE_PROCESS, "--no-progress"]) == 1
    out = capsys.readouterr().out
    runs = tmp_path / "tiny-chain" / "runs"
    for seed in range(3):
        reason = (runs / "dqn" / f"seed-{seed}.failed.txt").read_text()
        assert "non-finite parameters" in reason
        assert not (runs / "dqn" / f"seed-{seed}.csv").exists()
        assert (runs / "ge" / f"seed-{seed}.csv").exists()
    assert "3 runs done, 3 failed" in out and "failed: dqn/seed-0" in out


def test_an_exception_in_a_run_is_recorded_and_the_sweep_goes_on(
    write_protocol, tmp_path, monkeypatch
):
    import eval_protocols.lockstep as lockstep

    original = lockstep._make_agent

    def broken(job, env, seeds):
        if job.members[0][0].agent == "dqn":
            raise RuntimeError("boom")
        return original(job, env, seeds)

    monkeypatch.setattr(lockstep, "_make_agent", broken)
    statuses = run(write_protocol(), tmp_path)
    assert statuses["dqn/seed-0"] == "RuntimeError: boom" and statuses["ge/seed-0"] == "done"
    reason = (tmp_path / "tiny-chain" / "runs" / "dqn" / "seed-0.failed.txt").read_text()
    assert "Traceback" in reason and "boom" in reason


def one_small_dqn(**changes):
    """A tiny protocol of one small DQN on one seed, without TINY's metrics unless given."""
    small = {"dqn": agent_entry("dqn", hidden_sizes=[8], learning_starts=10)}
    fields = {"description": None, "agents": small, "seeds": 1, "metrics": None, "scales": None}
    return tiny_protocol(**(fields | changes))


def test_sparse_task_metric_is_the_papers(write_protocol, tmp_path):
    text = one_small_dqn(
        name="tiny-acrobot",
        env={"id": "SparseAcrobot-v0", "kwargs": {"max_episode_steps": 30}},
        budget={"iterations": 1, "episodes_per_iteration": 2},
    )
    run(write_protocol(text), tmp_path)
    with open(tmp_path / "tiny-acrobot" / "runs" / "dqn" / "seed-0.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert (
        [float(r["metric"]) for r in rows] == [-float(r["length"]) for r in rows] == [-30.0, -30.0]
    )


def test_trajectories_are_recorded_at_the_chosen_iterations(write_protocol, tmp_path):
    text = one_small_dqn(
        name="tiny-mountaincar",
        env={"id": "SparseMountainCar-v0", "kwargs": {"max_episode_steps": 15}},
        budget={"iterations": 3, "episodes_per_iteration": 2},
        metrics={"trajectories": {"iterations": [0, 2]}},
    )
    run(write_protocol(text), tmp_path)
    path = tmp_path / "tiny-mountaincar" / "runs" / "dqn" / "seed-0.trajectories.csv"
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    assert sorted(set(rows[:, 0])) == [0, 2]
    assert len(rows) == 4 * 16  # 4 episodes of 15 steps plus their reset observation
    assert np.all((rows[:, 3] >= -1.2) & (rows[:, 3] <= 0.6))  # positions


@pytest.mark.slow
@pytest.mark.pool
def test_the_ray_executor_writes_the_same_bytes_as_the_local_one(tiny, tmp_path, monkeypatch):
    # Ray's file of the cluster started last names a head that has gone: without --address the
    # sweep must start a local Ray, not retry that head for ever (a short folder: Ray's sockets)
    ray_tmp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    (ray_tmp / "ray").mkdir()
    (ray_tmp / "ray" / "ray_current_cluster").write_text(f"127.0.0.1:{_free_port()}")
    monkeypatch.setenv("RAY_TMPDIR", str(ray_tmp))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    run(tiny, tmp_path / "local", jobs=1)
    statuses = run_protocol(spec.load(str(tiny)), tmp_path / "ray", executor="ray", progress=False)
    assert set(statuses.values()) == {"done"}
    assert csv_bytes(tmp_path / "ray") == csv_bytes(tmp_path / "local")


def test_a_dead_ray_address_fails_at_once_with_one_line(tiny, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    dead = f"127.0.0.1:{_free_port()}"
    start = time.perf_counter()
    out = ["--out", str(tmp_path), "--no-progress"]
    assert main(["run", str(tiny), "--executor", "ray", "--address", dead, *out]) == 2
    assert time.perf_counter() - start < 30  # a hang guard: Ray would retry for ever
    err = capsys.readouterr().err.strip()
    assert err == (
        f"ge-eval: error: --address {dead}: no Ray head answers there (start one with `ray "
        "start --head`, or leave --address out to run on a new local Ray)"
    )
    assert not list(tmp_path.glob("*/runs/*/seed-*.csv"))


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def all_files(out):
    return {
        p.relative_to(out).as_posix(): p.read_bytes()
        for p in sorted(out.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
@pytest.mark.pool
def test_a_ray_cluster_started_elsewhere_sends_every_file_home(tiny, tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    import ray

    from ge_agents import load_agent

    ray.shutdown()  # an earlier test's in-process cluster; `ray stop` below ends all of them
    elsewhere, driver = tmp_path / "elsewhere", tmp_path / "driver"
    elsewhere.mkdir()
    driver.mkdir()
    ray_cli = Path(sys.executable).with_name("ray")
    port = _free_port()
    head = [str(ray_cli), "start", "--head", f"--port={port}", "--num-cpus=2"]
    subprocess.run(
        [*head, "--include-dashboard=false"], cwd=elsewhere, check=True, capture_output=True
    )
    try:
        command = [sys.executable, "-m", "eval_protocols.cli", "run", str(tiny), "--out", "relout"]
        command += ["--executor", "ray", "--address", f"127.0.0.1:{port}", "--no-progress"]
        command += ["--save-agents"]
        env = {**os.environ, "RAY_ADDRESS": ""}
        first = subprocess.run(command, cwd=driver, capture_output=True, text=True, env=env)
        assert first.returncode == 0, first.stderr
        run(tiny, tmp_path / "local", jobs=1)
        home = all_files(driver / "relout")
        local = all_files(tmp_path / "local")
        assert home.pop("tiny-chain/commands.txt").decode().count("\n") == 1
        agents = {k.removesuffix(".pt") for k in home if k.endswith(".pt")}  # bytes, sent home
        assert agents == {k.removesuffix(".json") for k in home if k.endswith(".json")}
        assert all(load_agent(driver / "relout" / f"{k}.pt").seeds for k in agents)
        home = {k: v for k, v in home.items() if not k.endswith(".pt")}
        assert home.keys() == local.keys()
        assert {k: v for k, v in home.items() if k.endswith(".csv")} == {
            k: v for k, v in local.items() if k.endswith(".csv")
        }
        assert not list(elsewhere.rglob("seed-*"))  # nothing left in the workers' folder
        again = subprocess.run(command, cwd=driver, capture_output=True, text=True, env=env)
        assert again.returncode == 0 and again.stdout.startswith("0 runs done"), again.stdout
        after = all_files(driver / "relout")
        assert after.pop("tiny-chain/commands.txt").decode().count("\n") == 2  # one per command
        assert {k: v for k, v in after.items() if not k.endswith(".pt")} == home
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True)


ITERATIONS = 8  # a checkpoint after each: the sweep is killed after the second
LONG = tiny_protocol(
    name="long-chain",
    description=None,
    env=chain(30),
    agents={"ge": agent_entry("ge", hidden_sizes=[32], learning_starts=50)},
    seeds=2,
    budget={"iterations": ITERATIONS, "episodes_per_iteration": 10, "eval_episodes": 1},
    metrics={"window": 10, "state_visits": True},
    scales=None,
)


@pytest.mark.slow
def test_a_sweep_killed_after_two_checkpoints_resumes_to_the_uninterrupted_files(
    write_protocol, tmp_path
):
    import os
    import signal
    import subprocess
    import sys
    import time

    path = write_protocol(LONG)
    run(path, tmp_path / "whole")
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "eval_protocols.cli", "run", str(path), "--out", str(out)]
    command += [*ONE_PROCESS, "--checkpoint-every", "1", "--no-progress"]
    process = subprocess.Popen(command, start_new_session=True, stderr=subprocess.DEVNULL)
    (job,) = plan(spec.load(str(path)), out, RunOptions(checkpoint_every=1))
    seen, deadline = set(), time.monotonic() + 120
    while len(seen) < 2 and time.monotonic() < deadline and process.poll() is None:
        try:
            seen.add(job.checkpoint_path.stat().st_mtime_ns)
        except FileNotFoundError:
            pass
        time.sleep(0.01)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert len(seen) >= 2, "the run ended before its second checkpoint"
    assert not (out / "long-chain" / "runs" / "ge" / "seed-0.csv").exists()
    resume = ["run", str(path), "--out", str(out), *ONE_PROCESS, "--checkpoint-every", "1"]
    assert main([*resume, "--no-progress"]) == 0
    assert csv_bytes(out) == csv_bytes(tmp_path / "whole")
    summary = json.loads((out / "long-chain" / "runs" / "ge" / "seed-0.json").read_text())
    whole = json.loads(
        (tmp_path / "whole" / "long-chain" / "runs" / "ge" / "seed-0.json").read_text()
    )
    assert whole["resumed_at_env_step"] is None
    resumed_at = summary["resumed_at_env_step"]
    assert 0 < resumed_at < ITERATIONS * 10 * 39  # from the checkpoint, not from 0
    left = [p.name for p in out.rglob(".*")]
    assert left == [], left  # no temporary file, no checkpoint of the finished runs


@pytest.mark.parametrize(
    "flags, minutes",
    [
        ([], 10.0),
        (["--checkpoint-minutes", "2.5"], 2.5),
        (["--checkpoint-minutes", "0"], 0.0),
        (["--executor", "ray"], 0.0),  # a Ray task's checkpoints would stay on its node
    ],
)
def test_ge_eval_run_saves_each_local_job_every_10_minutes_unless_told_otherwise(
    tiny, tmp_path, monkeypatch, flags, minutes
):
    import eval_protocols.runner as runner

    given = []

    def record(protocols, out, jobs, executor, address, progress, options, command, agents):
        given.append(options)
        return {p.name: {} for p in protocols}

    monkeypatch.setattr(runner, "run_protocols", record)
    assert main(["run", str(tiny), "--out", str(tmp_path), "--no-progress", *flags]) == 0
    assert given[0].checkpoint_minutes == minutes and given[0].checkpoint_every == 0


def test_a_batch_stopped_after_a_timed_checkpoint_resumes_with_checkpoints_off(
    tiny, tmp_path, monkeypatch
):
    import torch

    import eval_protocols.lockstep as lockstep

    run(tiny, tmp_path / "whole")
    write = lockstep.write_atomic

    def write_then_stop(path, *args, **kwargs):  # the first checkpoint written, then a crash
        write(path, *args, **kwargs)
        if path.name.startswith(".checkpoint-"):
            raise RuntimeError("stopped after a checkpoint")

    protocol, out = spec.load(str(tiny)), tmp_path / "stopped"
    monkeypatch.setattr(lockstep, "write_atomic", write_then_stop)
    every_step = RunOptions(checkpoint_minutes=1e-9)
    stopped = run_protocol(protocol, out, progress=False, options=every_step)
    assert "done" not in stopped.values()
    for path in out.rglob(".checkpoint-*"):  # as if each batch had trained 1000 s before it
        saved = torch.load(path, weights_only=False)
        saved["loop"].elapsed = 1000.0
        torch.save(saved, path)
    monkeypatch.setattr(lockstep, "write_atomic", write)
    assert set(run_protocol(protocol, out, progress=False).values()) == {"done"}  # no checkpoints
    assert csv_bytes(out) == csv_bytes(tmp_path / "whole")
    summaries = [json.loads(p.read_text()) for p in out.glob("*/runs/*/seed-*.json")]
    assert all(s["resumed_at_env_step"] for s in summaries), summaries  # from where each stopped
    assert all(1000 < s["wall_s"] < 1100 for s in summaries)  # the time before the stop counts
    assert not list(out.rglob(".checkpoint-*"))


def test_negative_checkpoint_minutes_are_one_line_naming_the_flag(tiny, tmp_path, capsys):
    assert main(["run", str(tiny), "--out", str(tmp_path), "--checkpoint-minutes", "-1"]) == 2
    err = capsys.readouterr().err
    assert err == "ge-eval: error: --checkpoint-minutes must be >= 0, got -1.0\n"


GE_GRID = {
    "learning_rate": [1.0e-3, 3.0e-4],
    "sigma": [0.1, 0.01],
    "rho": [-4.0, -2.0],
    "entropy_scale": [None, 1.0e-3],
}
DQN_GRID = {"epsilon": [0.1, 0.5], "learning_rate": [1.0e-3, 3.0e-4]}


def grid_protocol(ge_grid=GE_GRID):
    """TINY on 2 seeds, without visits, with GE (``ge_grid``) and DQN gridded."""
    return tiny_protocol(
        name="grid-chain",
        description=None,
        seeds=2,
        metrics={"window": 3},
        scales=None,
        grid={"ge": ge_grid, "dqn": DQN_GRID},
    )


def test_grid_points_sharing_lockstep_batches_write_the_bytes_of_each_run_alone(
    write_protocol, tmp_path, monkeypatch
):
    import eval_protocols.jobs as jobs

    protocol = spec.load(str(write_protocol(grid_protocol())))
    shared = plan(protocol, tmp_path / "shared")
    assert [len(job.members) for job in shared] == [8, 8, 8, 8, 8]  # 32 ge + 8 dqn runs
    assert len({run.label for job in shared[:4] for run, _ in job.members}) == 16
    assert set(run_protocol(protocol, tmp_path / "shared", progress=False).values()) == {"done"}
    monkeypatch.setattr(jobs, "MAX_LOCKSTEP", 1)  # every run in a batch of its own
    assert len(plan(protocol, tmp_path / "alone")) == 40
    run_protocol(protocol, tmp_path / "alone", progress=False)
    assert csv_bytes(tmp_path / "shared") == csv_bytes(tmp_path / "alone")
    results = [n for n in csv_bytes(tmp_path / "alone") if n.rsplit("/", 1)[1].count(".") == 1]
    assert len(results) == 40  # and a training log beside each


def test_a_grid_over_a_shape_field_trains_each_point_in_batches_of_its_own(
    write_protocol, tmp_path
):
    shapes = {k: v for k, v in GE_GRID.items() if k != "entropy_scale"} | {"batch_size": [16, 32]}
    jobs = plan(spec.load(str(write_protocol(grid_protocol(shapes)))), tmp_path)
    ge = [job for job in jobs if job.algorithm == "ge"]
    assert len(ge) == 16 and all(len({r.label for r, _ in j.members}) == 1 for j in ge)

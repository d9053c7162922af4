import csv
import subprocess
import sys

import pytest

from ge_agents.cli import main
from ge_agents.training import RESULT_COLUMNS


def test_ge_train_on_the_chain_writes_csvs_agents_and_a_summary_per_seed(tmp_path, capsys):
    argv = ["ge", "ChainMDP-v0", "--env-kwargs", "n=5", "--seeds", "0", "2", "--episodes", "6"]
    argv += [
        "--set",
        "learning_starts=20",
        "hidden_sizes=(16,)",
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[:2]] == ["seed 0", "seed 2"]
    assert "6 episodes" in lines[0] and "greedy return" in lines[0]
    for seed in (0, 2):
        with open(tmp_path / f"seed-{seed}.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert tuple(rows[0]) == RESULT_COLUMNS
        assert [int(r["episode"]) for r in rows] == list(range(6))
        assert {r["seed"] for r in rows} == {str(seed)}
        assert all(int(r["length"]) == 14 for r in rows)  # n + 9
        assert all(r["metric"] == r["return"] for r in rows)  # the chain's metric is the return
        assert int(rows[-1]["env_steps"]) == 6 * 14
        assert (tmp_path / f"seed-{seed}.pt").stat().st_size > 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["c52", "ChainMDP-v0"], "unknown algorithm 'c52'"),
        (["ge", "Chain-v9"], "unknown env ID 'Chain-v9'"),
        (["ge", "ChainMDP-v0", "--set", "lr=0.1"], "unknown config field 'lr'"),
        (
            ["ge", "ChainMDP-v0", "--set", "learning_rate"],
            "--set expects key=value, got 'learning_rate'",
        ),
        (["ge", "ChainMDP-v0", "--set", "batch_size=big"], "batch_size' must be of type int"),
        (["ge", "ChainMDP-v0", "--env-kwargs", "n=2"], "n must be an integer >= 3"),
        (["ge", "ChainMDP-v0", "--episodes", "0"], "--episodes must be >= 1"),
        (["ge", "ChainMDP-v0", "--seeds", "x"], "argument --seeds: invalid int value"),
        (["ge"], "the following arguments are required: env_id"),
        (["ddpg", "CartPole-v1"], "ddpg cannot act in CartPole-v1, whose actions are discrete"),
        (
            ["ge", "ChainMDP-v0", "--env-kwargs", "m=50"],
            "ChainMDP-v0 takes n, obs_encoding, render_mode, max_episode_steps",
        ),
        (["ge", "ChainMDP-v0", "--seeds", "-1"], "--seeds must be integers >= 0, got [-1]"),
        (["ge", "InvertedPendulum-v5"], "allowed: ddpg, ddpg-noisynet, ddpg-ge"),
    ],
)
def test_bad_arguments_exit_non_zero_with_one_line_and_no_traceback(
    argv, message, tmp_path, capsys
):
    try:  # argparse's own errors exit; the others are main's return value
        status = main([*argv, "--out", str(tmp_path)])
    except SystemExit as exit_:
        status = exit_.code
    out, err = capsys.readouterr()
    assert status == 2
    assert out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert message in err


@pytest.mark.parametrize("argv", [["c52", "ChainMDP-v0"], ["ge", "ChainMDP-v0", "--seeds", "x"]])
def test_a_bad_argument_exits_2_with_one_line_in_a_fresh_process(argv, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "ge_agents.cli", *argv, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert result.stdout == ""
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


@pytest.mark.parametrize(
    "env_id, metric",
    [
        ("SparseCartPole-v0", lambda row: float(row["length"])),
        ("SparseMountainCar-v0", lambda row: 0.0),  # random play never reaches the goal
        ("SparseAcrobot-v0", lambda row: -float(row["length"])),
        ("CartPole-v1", lambda row: float(row["return"])),
    ],
)
def test_ge_train_runs_discrete_tasks_and_writes_their_paper_metric(env_id, metric, tmp_path):
    argv = [
        "dqn",
        env_id,
        "--episodes",
        "2",
        "--set",
        "learning_starts=50",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--env-kwargs",
        "max_episode_steps=60",
    ]
    assert main(argv) == 0
    with open(tmp_path / "seed-0.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    for row in rows:
        assert float(row["metric"]) == metric(row)


@pytest.mark.parametrize("algorithm", ["ddpg", "ddpg-noisynet", "ddpg-ge"])
def test_ge_train_runs_the_ddpg_family_on_a_continuous_task(algorithm, tmp_path, capsys):
    argv = [algorithm, "SparseInvertedPendulum-v0", "--seeds", "0", "1", "--episodes", "3"]
    argv += ["--set", "learning_starts=10", "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    for seed in (0, 1):
        with open(tmp_path / f"seed-{seed}.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert [float(r["metric"]) for r in rows] == [float(r["length"]) for r in rows]
        assert (tmp_path / f"seed-{seed}.pt").exists()
    assert capsys.readouterr().out.count("seed ") == 2


def test_ge_train_in_a_log_file_prints_a_plain_line_per_tenth_instead_of_a_bar(tmp_path):
    argv = [
        "dqn",
        "ChainMDP-v0",
        "--env-kwargs",
        "n=5",
        "--episodes",
        "20",
        "--out",
        str(tmp_path),
    ]
    result = subprocess.run(
        [sys.executable, "-m", "ge_agents.cli", *argv], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert "\r" not in result.stderr
    assert result.stderr.splitlines() == [f"ge-train: {k}/20 episodes" for k in range(2, 21, 2)]


def test_ge_train_records_its_command_config_training_log_and_tensorboard_scalars(
    tmp_path, capsys
):
    import json
    from functools import partial

    import gymnasium as gym
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from ge_agents import load_agent
    from ge_agents.training import run_episode

    out, board = tmp_path / "out", tmp_path / "board"
    argv = ["ge", "ChainMDP-v0", "--env-kwargs", "n=5", "--seeds", "0", "1", "--episodes", "40"]
    argv += ["--set", "learning_starts=20", "sigma=0.2", "--out", str(out), "--no-progress"]
    assert main([*argv, "--tensorboard", str(board)]) == 0
    record = json.loads((out / "run.json").read_text())
    assert record["command"] == "ge-train " + " ".join([*argv, "--tensorboard", str(board)])
    assert record["config"]["sigma"] == 0.2 and record["config"]["batch_size"] == 64  # resolved
    assert record["env_kwargs"] == {"n": 5} and record["versions"]["torch"].startswith("2.")
    with open(out / "seed-1.training.csv", newline="") as f:
        log = list(csv.DictReader(f))
    assert [int(row["iteration"]) for row in log] == [0, 1]  # an iteration is 20 episodes
    assert [int(row["episode"]) for row in log] == [19, 39]  # its last, as the results number it
    header = ["iteration", "episode", "env_steps", "env_steps_per_s", "loss", "mean_abs_q"]
    assert list(log[0])[:6] == header  # the columns of ge-eval's training logs
    assert float(log[1]["env_steps_per_s"]) > 0 and float(log[1]["mean_abs_q"]) > 0
    assert float(log[1]["loss"]) > 0 and 0 < float(log[1]["sigma_theta_0"]) < 1
    events = EventAccumulator(str(board / "seed-1")).Reload()
    tags = events.Tags()["scalars"]
    assert {"episode/return", "episode/metric", "train/loss", "train/sigma_theta_0"} <= set(tags)
    assert len(events.Scalars("episode/return")) == 40
    agent = load_agent(out / "seed-1.pt")  # from its file alone
    assert (agent.seeds, agent.config.sigma) == ([1], 0.2)
    greedy, _, _ = run_episode(partial(agent.act, explore=False), gym.make("ChainMDP-v0", n=5), 1)
    summary = capsys.readouterr().out.splitlines()[1]
    assert summary.endswith(f"greedy return {greedy:.3f}")

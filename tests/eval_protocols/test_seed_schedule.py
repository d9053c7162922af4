"""The seed schedule: a run's seeds are the task's and the seed index's, nothing else's."""

import hashlib
import json

import numpy as np
import pandas as pd
import pytest
import yaml

from eval_protocols import spec
from eval_protocols.cli import main
from eval_protocols.seeds import SCHEDULE_VERSION, run_seeds, task_key
from tests.eval_protocols.protocol_helpers import ONE_PROCESS, tiny_protocol


def test_the_schedule_is_the_documented_derivation():
    def h(text):
        return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big")

    task = '{"id":"ChainMDP-v0","kwargs":{"max_episode_steps":40,"n":50}}'
    expected = np.random.SeedSequence([3, h(task)]).generate_state(2, np.uint32)
    seeds = run_seeds("ChainMDP-v0", {"n": 50, "max_episode_steps": 40}, 3)
    assert seeds == (int(expected[0]), int(expected[1]), 3)
    assert run_seeds("ChainMDP-v0", {"n": 50}, 3) != run_seeds("ChainMDP-v0", {"n": 10}, 3)
    assert run_seeds("ChainMDP-v0", {"n": 50}, 3) != run_seeds("ChainMDP-v0", {"n": 50}, 4)


def test_the_task_is_canonical_and_a_module_prefix_only_says_where_the_env_is():
    assert task_key("ge_envs:ChainMDP-v0", {"n": 5, "a": 1}) == task_key(
        "ChainMDP-v0", {"a": 1, "n": 5}
    )


def summaries(folder):
    return {
        (p.parent.name, p.stem): json.loads(p.read_text()) for p in folder.glob("runs/*/*.json")
    }


def episode_columns(folder, label, seed):
    frame = pd.read_csv(folder / "runs" / label / f"seed-{seed}.csv")
    return frame[["episode", "phase", "return", "metric", "length", "env_steps"]]


@pytest.mark.slow
def test_a_renamed_copy_with_relabelled_agents_gives_the_built_in_runs(tmp_path):
    builtin = spec.load("fig2a-chain-n10", "quick")
    copy = yaml.safe_load(spec.protocol_path("fig2a-chain-n10").read_text())
    copy["name"] = "my-study"
    relabel = {label: f"{label}-ours" for label in builtin.agents}
    copy["agents"] = {relabel[label]: entry for label, entry in copy["agents"].items()}
    path = tmp_path / "my-study.yaml"
    path.write_text(yaml.safe_dump(copy, sort_keys=False))
    for name in ("fig2a-chain-n10", str(path)):
        out = ["--out", str(tmp_path), *ONE_PROCESS, "--no-progress"]
        assert main(["run", name, "--scale", "quick", *out]) == 0
    ours, theirs = tmp_path / "my-study", tmp_path / "fig2a-chain-n10"
    for label in builtin.agents:
        for seed in builtin.seeds:
            pd.testing.assert_frame_equal(
                episode_columns(ours, relabel[label], seed), episode_columns(theirs, label, seed)
            )
    # every agent met the same environments at each seed index, and the summary says how
    runs = summaries(theirs).values()
    for seed in builtin.seeds:
        env_seeds = {(r["env_seed"], r["eval_env_seed"]) for r in runs if r["seed"] == seed}
        assert len(env_seeds) == 1
    assert {r["seed_schedule"] for r in runs} == {SCHEDULE_VERSION}
    assert {r["agent_seed"] for r in runs} == set(builtin.seeds)


def test_a_folder_of_another_schedule_is_refused_by_run_plot_and_report(tmp_path, capsys):
    path = tmp_path / "tiny.yaml"
    path.write_text(tiny_protocol(seeds=1, budget={"iterations": 1, "episodes_per_iteration": 1}))
    out = ["--out", str(tmp_path / "out"), *ONE_PROCESS, "--no-progress"]
    assert main(["run", str(path), *out]) == 0
    folder = tmp_path / "out" / "tiny-chain"
    summary = folder / "runs" / "ge" / "seed-0.json"
    old = json.loads(summary.read_text())
    del old["seed_schedule"]  # what a version-1 summary looks like
    summary.write_text(json.dumps(old))
    (folder / "runs" / "dqn" / "seed-0.csv").unlink()  # a run left to do
    capsys.readouterr()
    assert main(["run", str(path), *out]) == 2
    err = capsys.readouterr().err.strip()
    assert "mixes seed schedules 1 (ge/seed-0) and 2" in err and len(err.splitlines()) == 1
    assert not (folder / "runs" / "dqn" / "seed-0.csv").exists()
    for command in ("plot", "report"):
        assert main([command, str(folder)]) == 2
        assert "mixes seed schedules 1 (ge/seed-0) and 2" in capsys.readouterr().err

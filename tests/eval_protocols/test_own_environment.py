"""A user's own environment, named ``module:ID``, runs through ge-eval and ge-train."""

import csv
import json
import sys
import textwrap

import gymnasium as gym
import pytest

from eval_protocols.cli import main as ge_eval
from ge_agents.cli import main as ge_train
from tests.eval_protocols.protocol_helpers import ONE_PROCESS

# The user's module: an env class and its registration, run when the module is imported.
OWN_ENVS = '''
import gymnasium as gym
import numpy as np


class CorridorEnv(gym.Env):
    """Walk right along a corridor of 4 cells; reaching the end pays 1 and terminates."""

    observation_space = gym.spaces.Box(0.0, 1.0, (4,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = 0
        return self._obs(), {}

    def step(self, action):
        self.cell = min(max(self.cell + (1 if action == 1 else -1), 0), 3)
        done = self.cell == 3
        return self._obs(), float(done), done, False, {}

    def _obs(self):
        return np.eye(4, dtype=np.float32)[self.cell]


gym.register("Corridor-v0", entry_point=CorridorEnv, max_episode_steps=12)
'''

PROTOCOL = """
name: own-env
description: a user's own environment
env: {id: "own_envs:Corridor-v0"}
agents:
  dqn: {algorithm: dqn, config: {hidden_sizes: [8], learning_starts: 10}}
seeds: 1
budget: {iterations: 2, episodes_per_iteration: 2}
metrics: {window: 2}
"""


@pytest.fixture
def own_module(tmp_path, monkeypatch):
    """``own_envs`` on the import path, not yet imported (so its ID is not yet registered)."""
    folder = tmp_path / "user_code"
    folder.mkdir()
    (folder / "own_envs.py").write_text(OWN_ENVS)
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.delitem(sys.modules, "own_envs", raising=False)
    monkeypatch.delitem(gym.registry, "Corridor-v0", raising=False)
    return folder


def test_ge_eval_runs_a_protocol_whose_env_is_registered_on_import_of_its_module(
    own_module, tmp_path
):
    path = tmp_path / "own-env.yaml"
    path.write_text(textwrap.dedent(PROTOCOL))
    out = tmp_path / "out"
    assert ge_eval(["run", str(path), "--out", str(out), *ONE_PROCESS, "--no-progress"]) == 0
    assert "own_envs" in sys.modules
    with open(out / "own-env" / "runs" / "dqn" / "seed-0.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    assert {row["env_id"] for row in rows} == {"own_envs:Corridor-v0"}
    assert all(int(row["length"]) <= 12 for row in rows)  # the registered time limit holds


def test_ge_train_trains_on_a_module_id_env(own_module, tmp_path):
    out = tmp_path / "train"
    argv = ["dqn", "own_envs:Corridor-v0", "--episodes", "2", "--out", str(out), "--no-progress"]
    assert ge_train([*argv, "--set", "learning_starts=10"]) == 0
    assert json.loads((out / "run.json").read_text())["env_id"] == "own_envs:Corridor-v0"
    assert (out / "seed-0.csv").exists()


def test_an_unimportable_module_id_is_refused_naming_the_module(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(textwrap.dedent(PROTOCOL).replace("own_envs:", "no_such_user_module:"))
    assert (
        ge_eval(["run", str(path), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-progress"])
        != 0
    )
    err = capsys.readouterr().err
    assert "env.id" in err and "cannot import 'no_such_user_module'" in err
    assert "PYTHONPATH" in err

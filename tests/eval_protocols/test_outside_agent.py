"""An outside agent runs through the documented interface (README: Use the protocol in your paper)."""

import csv
import subprocess
import sys

import numpy as np
import pandas as pd

from eval_protocols import spec
from eval_protocols.runner import run_protocol
from tests.eval_protocols.protocol_helpers import agent_entry, chain, tiny_protocol


class RandomAgent:
    """The whole interface: a factory taking (observation_space, action_space, config, seed)
    and act / observe / update."""

    def __init__(self, observation_space, action_space, config, seed):
        self.rng = np.random.default_rng(seed)
        self.n = action_space.n
        self.bias = config.get("right_bias", 0.5)
        self.observed = 0

    def act(self, obs, explore=True):
        return (
            int(self.rng.random() < self.bias) if self.n == 2 else int(self.rng.integers(self.n))
        )

    def observe(self, obs, action, reward, next_obs, terminated, truncated):
        self.observed += 1

    def update(self):
        return {}


OUTSIDE = "tests.eval_protocols.test_outside_agent:RandomAgent"  # as a protocol names it


def test_a_random_outside_agent_runs_through_the_protocol(write_protocol, tmp_path):
    text = tiny_protocol(
        name="outside",
        description=None,
        env=chain(4),
        agents={
            "random": agent_entry(OUTSIDE, right_bias=1.0),
            "dqn": agent_entry("dqn", hidden_sizes=[8], learning_starts=10),
        },
        seeds=2,
        budget={"iterations": 2, "episodes_per_iteration": 2, "eval_episodes": 1},
        metrics=None,
        scales=None,
    )
    path = write_protocol(text)
    statuses = run_protocol(spec.load(str(path)), tmp_path, progress=False)
    assert set(statuses.values()) == {"done"} and len(statuses) == 4
    with open(tmp_path / "outside" / "runs" / "random" / "seed-1.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and {r["algorithm"] for r in rows} == {OUTSIDE}
    assert all(float(r["return"]) == 11.0 for r in rows)  # always right is optimal


def test_an_outside_agent_that_cannot_be_imported_is_a_protocol_error(write_protocol):
    import pytest

    path = write_protocol(
        """
        name: outside
        env: {id: ChainMDP-v0}
        agents: {x: {algorithm: "no_such_module:Agent"}}
        seeds: 1
        budget: {iterations: 1}
        """
    )
    with pytest.raises(spec.ProtocolError) as error:
        spec.load(str(path))
    message = str(error.value)
    assert "agents.x.algorithm: cannot import outside agent 'no_such_module:Agent'" in message
    assert "pip install -e" in message and "PYTHONPATH" in message


AGENT_MODULE = """
import threading


class RightAgent:
    \"\"\"Always right: the chain's optimal policy, untrained (a lucky start).\"\"\"

    def __init__(self, observation_space, action_space, config, seed):
        self.updates = 0
        if config.get("uncopyable"):
            self.lock = threading.Lock()  # cannot be deep-copied, so not checked for luck

    def act(self, obs, explore=True):
        return 1

    def observe(self, obs, action, reward, next_obs, terminated, truncated):
        pass

    def update(self):
        self.updates += 1
        return {"loss": 1.0 / self.updates, "stage": "learning", "warm": True}
"""


LAUNCH = "import sys; from eval_protocols.cli import main; sys.exit(main())"


def test_an_outside_agents_results_plot_and_report_where_its_module_is_not_importable(
    write_protocol, tmp_path, monkeypatch
):
    code = tmp_path / "agent_code"
    code.mkdir()
    (code / "my_right_agent.py").write_text(AGENT_MODULE)
    monkeypatch.syspath_prepend(str(code))  # importable here, while the runs train
    text = tiny_protocol(
        name="outside",
        env=chain(4),
        agents={
            "right": agent_entry("my_right_agent:RightAgent"),
            "uncopyable": agent_entry("my_right_agent:RightAgent", uncopyable=True),
            "dqn": agent_entry("dqn", hidden_sizes=[8], learning_starts=10),
        },
        seeds=2,
        budget={"iterations": 2, "episodes_per_iteration": 2, "eval_episodes": 1},
        metrics={"window": 2},
        scales=None,
    )
    statuses = run_protocol(spec.load(str(write_protocol(text))), tmp_path, progress=False)
    assert set(statuses.values()) == {"done"}
    folder = tmp_path / "outside"
    # update()'s numbers are the training log's columns, averaged per iteration; text is dropped
    log = pd.read_csv(folder / "runs" / "right" / "seed-0.training.csv")
    assert list(log.columns) == ["iteration", "episode", "env_steps", "env_steps_per_s", "loss"]
    assert len(log) == 2 and (log["loss"] > 0).all() and log["loss"].is_monotonic_decreasing

    def ge_eval(command):  # a fresh process, in which my_right_agent cannot be imported
        result = subprocess.run(
            [sys.executable, "-c", LAUNCH, command, folder],
            capture_output=True,
            text=True,
        )
        assert result.returncode == 0, result.stderr
        return result.stdout

    assert "curves.png" in ge_eval("plot")
    report = ge_eval("report")
    assert "2 of 2 finished, 2 lucky" in report  # right: its greedy policy reaches sN untrained
    assert "2 of 2 finished, 0 lucky, 2 not checked" in report
    assert "Not checked, so left out: the runs of uncopyable" in report

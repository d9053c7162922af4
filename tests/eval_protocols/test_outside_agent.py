"""An outside agent runs through the documented interface (README: Use the protocol in your paper)."""

import csv

import numpy as np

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
    with pytest.raises(
        spec.ProtocolError, match="agents.x.algorithm: cannot import outside agent"
    ):
        spec.load(str(path))

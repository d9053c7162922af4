import textwrap

import pytest

TINY = """
name: tiny-chain
description: a tiny chain protocol for tests
env: {id: ChainMDP-v0, kwargs: {n: 5}}
agents:
  ge: {algorithm: ge, config: {hidden_sizes: [16], learning_starts: 20}}
  dqn: {algorithm: dqn, config: {hidden_sizes: [16], learning_starts: 20}}
seeds: 3
budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
metrics: {window: 3, state_visits: true}
scales:
  quick: {seeds: 2}
"""


@pytest.fixture
def write_protocol(tmp_path):
    def write(text=TINY, name="protocol.yaml"):
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return path

    return write

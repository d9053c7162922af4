"""Shared pieces of the protocol tests: the tiny protocol, its variants and the files' bytes.

(Not helpers.py: --doctest-modules imports each file under tests/ by its base name, and
tests/ge_agents has a helpers.py.)
"""

import yaml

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
"""The tiny protocol as text, for the tests whose point is a text (a malformed one, say)."""

ONE_PROCESS = ("--jobs", "1")
"""ge-eval's default ``--jobs`` is the number of cores: a test that trains passes this, so that it
trains in its own pytest worker, not in a pool of its own beside the other worker's (four
trainings on two cores). Only the tests marked ``pool`` start one."""


def agent_entry(algorithm, **config):
    """One ``agents`` entry: ``algorithm`` with ``config``."""
    return {"algorithm": algorithm, "config": config}


def chain(n):
    """The ``env`` entry of the n-state chain."""
    return {"id": "ChainMDP-v0", "kwargs": {"n": n}}


def tiny_fields():
    """``TINY`` parsed: a fresh dict each call, to change a nested value in."""
    return yaml.safe_load(TINY)


def tiny_protocol(**changes):
    """``TINY``'s YAML text with its top-level keys set to ``changes``; None removes a key.

    Keys keep ``TINY``'s order and new keys come last, in the order given. For example
    ``tiny_protocol(seeds=2, grid={"ge": {"rho": [-1.0, -4.0]}})`` grids GE's rho on 2 seeds.
    """
    protocol = tiny_fields()
    for key, value in changes.items():
        if value is None:
            del protocol[key]
        else:
            protocol[key] = value
    return yaml.safe_dump(protocol, sort_keys=False)


def csv_bytes(out):
    """{path under ``out``: bytes} of every run's CSV files (results, visits, training logs)."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("seed-*.csv"))}

"""The seed schedule: one documented derivation from a run's identity to its random seeds.

A run is identified by (protocol name, agent label, grid point, seed). Its entropy is::

    words = [seed, h(protocol), h(agent label), h(grid point)]
    h(text) = first 8 bytes of sha256(text.encode()), as a big-endian unsigned integer
    state = numpy.random.SeedSequence(words).generate_state(3, numpy.uint32)
    env_seed, eval_env_seed, agent_seed = state

``env_seed`` seeds the first ``reset`` of the training env, ``eval_env_seed`` that of the env
the greedy evaluation episodes run on, and ``agent_seed`` is the agent's seed: ``ge_agents``
derives the agent's numpy and torch streams from it alone (``ge_agents.learner.seed_streams``).
The grid point is ``""`` outside a grid. Nothing depends on the executor, the job count or the
order the runs are done in.
"""

from __future__ import annotations

import hashlib
from typing import NamedTuple

import numpy as np


class RunSeeds(NamedTuple):
    """The seeds of one run."""

    env_seed: int
    eval_env_seed: int
    agent_seed: int


def _word(text: str) -> int:
    """h(text): the first 8 bytes of sha256(text) as an unsigned integer."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big")


def run_seeds(protocol: str, agent: str, grid_point: str, seed: int) -> RunSeeds:
    """Derive the env, eval-env and agent seeds of one run (see the module docstring)."""
    words = [seed, _word(protocol), _word(agent), _word(grid_point)]
    state = np.random.SeedSequence(words).generate_state(3, np.uint32)
    return RunSeeds(*(int(x) for x in state))

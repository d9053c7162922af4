"""The seed schedule: a run's random seeds, a function of its task and its seed index alone.

The task is the env ID (without a ``module:`` prefix, which only says where it is registered)
and its kwargs, written as canonical JSON::

    task = json.dumps({"id": env_id, "kwargs": kwargs}, sort_keys=True, separators=(",", ":"))
    h(text) = first 8 bytes of sha256(text.encode()), as a big-endian unsigned integer
    env_seed, eval_env_seed = numpy.random.SeedSequence([seed, h(task)]).generate_state(2, uint32)
    agent_seed = seed

``env_seed`` seeds the first ``reset`` of the training env, ``eval_env_seed`` that of the env
the greedy evaluation episodes run on, and ``agent_seed`` is the agent's seed: ``ge_agents``
derives the agent's numpy and torch streams from it alone (``ge_agents.learner.seed_streams``),
so seed ``k`` of a protocol is ``make_agent(..., seed=k)`` and ``ge-train --seeds k``'s agent.

Nothing else enters: not the protocol's name, the agent's label, its algorithm or grid point,
the executor, the job count or the order the runs are done in. Every agent of every study
meets the same environments at seed ``k`` (common random numbers, so two agents' runs pair up),
and a copy of a protocol under another name reproduces its runs bit for bit. The points of a
grid share their agent seed too, so a tuning sweep compares its points on the same draws.

``SCHEDULE_VERSION`` names this derivation and every run's summary records it as
``seed_schedule``. Version 1 (summaries without the field) derived all three seeds from
(protocol name, agent label, grid point, seed); one results folder never mixes versions.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

SCHEDULE_VERSION = 2


def schedule_versions(folder: Path) -> dict[int, str]:
    """Seed schedule version -> one run of results folder ``folder`` that used it."""
    versions: dict[int, str] = {}
    for path in sorted(Path(folder).glob("runs/*/seed-*[0-9].json")):
        version = json.loads(path.read_text()).get("seed_schedule", 1)
        versions.setdefault(version, f"{path.parent.name}/{path.stem}")
    return versions


def check_one_schedule(*folders: Path, version: int | None = None) -> None:
    """Refuse (``ValueError``) results folders whose runs mix seed schedules.

    With ``version`` (a sweep about to add runs), runs of any other schedule are refused too.
    """
    versions: dict[int, str] = {}
    for folder in folders:
        for found, run in schedule_versions(folder).items():
            versions.setdefault(found, run if len(folders) == 1 else f"{Path(folder).name}/{run}")
    if version is not None:
        versions.setdefault(version, "this version of ge-eval")
    if len(versions) > 1:
        where = folders[0] if len(folders) == 1 else "these results folders"
        (a, run_a), (b, run_b) = sorted(versions.items())[:2]
        raise ValueError(
            f"{where} mixes seed schedules {a} ({run_a}) and {b} ({run_b}); "
            "runs of different schedules do not compare: use another --out"
        )


class RunSeeds(NamedTuple):
    """The seeds of one run."""

    env_seed: int
    eval_env_seed: int
    agent_seed: int


def _word(text: str) -> int:
    """h(text): the first 8 bytes of sha256(text) as an unsigned integer."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big")


def task_key(env_id: str, env_kwargs: dict[str, Any]) -> str:
    """The task as canonical JSON: the env ID without its ``module:`` prefix, and its kwargs."""
    task = {"id": env_id.rpartition(":")[2], "kwargs": env_kwargs}
    return json.dumps(task, sort_keys=True, separators=(",", ":"))


def run_seeds(env_id: str, env_kwargs: dict[str, Any], seed: int) -> RunSeeds:
    """The env, eval-env and agent seeds of seed index ``seed`` on a task (see above)."""
    words = [seed, _word(task_key(env_id, env_kwargs))]
    env_seed, eval_env_seed = np.random.SeedSequence(words).generate_state(2, np.uint32)
    return RunSeeds(int(env_seed), int(eval_env_seed), seed)

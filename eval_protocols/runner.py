"""Execute a protocol: every (agent x grid point x seed) run, resumable, on any executor.

The work is split by job: ``eval_protocols.jobs`` cuts the runs into lockstep batches and orders
them, ``eval_protocols.lockstep`` trains one batch, ``eval_protocols.recording`` writes each
run's files (listed there), and ``eval_protocols.executors`` runs the jobs here, on a process
pool or on Ray. This module ties them together for one protocol or several: several protocols
(a whole figure) run as one pool, longest expected job first, so the workers finish together
instead of idling at the end of each protocol. The order changes no file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import yaml

from eval_protocols.executors import Interrupted, _run_jobs
from eval_protocols.jobs import (
    MAX_LOCKSTEP,
    Job,
    RunOptions,
    clean_stale_files,
    expected_cost,
    phases,
    plan,
    schedule,
)
from eval_protocols.lockstep import execute, record_failure
from eval_protocols.results import write_text_atomic
from eval_protocols.seeds import SCHEDULE_VERSION, check_one_schedule
from eval_protocols.spec import Protocol
from eval_protocols.tuning import select

__all__ = [
    "MAX_LOCKSTEP",
    "Interrupted",
    "Job",
    "RunOptions",
    "check_agents",
    "execute",
    "expected_cost",
    "part",
    "plan",
    "record_failure",
    "run_protocol",
    "run_protocols",
    "schedule",
    "sole_sweep",
    "write_protocol",
]


def write_protocol(protocol: Protocol, out: Path) -> Path:
    """Write the resolved protocol once; refuse a folder that holds a different one."""
    path, text = _protocol_file(protocol, out)
    write_text_atomic(path, text)
    return path


def _protocol_file(protocol: Protocol, out: Path) -> tuple[Path, str]:
    """Where the resolved protocol goes and its text; ``ValueError`` if another one is there."""
    path = out / protocol.name / "protocol.yaml"
    text = yaml.safe_dump(protocol.source, sort_keys=False)
    if path.exists() and path.read_text() != text:
        raise ValueError(f"{path} holds a different protocol (another scale?); use another --out")
    return path, text


_HELD: set[Path] = set()
"""The results folders that this process's sweeps hold (a sweep inside one holds them already)."""


@contextlib.contextmanager
def sole_sweep(folders: Sequence[Path]) -> Iterator[None]:
    """Hold each results folder for this sweep alone; ``ValueError`` if another sweep holds one.

    Two sweeps into one folder would train the same runs twice and write the same files. The
    lock is the system's (``flock`` on the folder), dropped when the process ends, however it
    ends; where the system has none (Windows, some NFS mounts) the sweep runs unguarded. The
    folders are locked in one order, whatever order they come in, so two sweeps of the same
    protocols cannot each take one folder and both be refused the other's.
    """
    try:
        import fcntl
    except ImportError:  # Windows: no advisory locks on folders
        yield
        return
    with contextlib.ExitStack() as held:
        for folder in sorted(folders, key=lambda f: str(f.resolve())):
            created = list(
                itertools.takewhile(lambda p: not p.exists(), (folder, *folder.parents))
            )
            held.callback(_remove_if_empty, created)  # a sweep refused leaves no empty folder
            folder.mkdir(parents=True, exist_ok=True)
            key = folder.resolve()
            if key in _HELD:
                continue
            descriptor = os.open(folder, os.O_RDONLY)
            held.callback(os.close, descriptor)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise ValueError(
                    f"{folder}: another ge-eval run is writing there; let it finish (or stop it) "
                    "and rerun, which resumes where it stopped"
                ) from None
            except OSError:  # a file system without such locks (some NFS): run unguarded
                continue
            _HELD.add(key)
            held.callback(_HELD.discard, key)
        yield


def _remove_if_empty(folders: Sequence[Path]) -> None:
    """Remove each of ``folders`` (deepest first) that holds nothing."""
    for folder in folders:
        with contextlib.suppress(OSError):  # not empty: the sweep wrote there
            folder.rmdir()


def run_protocol(
    protocol: Protocol,
    out: Path,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    options: RunOptions = RunOptions(),
) -> dict[str, str]:
    """Run every unfinished job of ``protocol``; return {"<label>/seed-<s>": status}."""
    results = run_protocols([protocol], out, jobs, executor, address, progress, options)
    return results[protocol.name]


def run_protocols(
    protocols: Sequence[Protocol],
    out: Path,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    options: RunOptions = RunOptions(),
    command: str | None = None,
    agents: Sequence[str] | None = None,
) -> dict[str, dict[str, str]]:
    """Run every unfinished job of several protocols on one pool, longest expected job first.

    Each protocol writes its files exactly as it would alone. Nothing runs if two protocols share
    a name, an ``out`` folder holds a different version of one or runs of another seed schedule,
    another sweep is writing into one of their folders, or ``agents`` names a label that a
    protocol lacks (``ValueError``). Protocols
    with a ``tune`` section first run their tuning sweeps (all on one pool), then each tuned
    agent is evaluated at its chosen point (``eval_protocols.tuning``).

    ``command`` (the command line) is appended to each protocol's ``commands.txt``. ``agents``
    (labels; None: all) trains only those agents' runs: a sweep in parts (in sittings shorter
    than the whole) into one folder, whose run files and tuning choice end as one whole sweep's.
    Each tuned agent's point is chosen from every tuning run in the folder; a part without
    tuned agents chooses nothing.

    Returns:
        {protocol name: {"<label>/seed-<s>": status}} (tuning runs as ``tuning/<label>/...``),
        in the order of ``protocols``.
    """
    names = [p.name for p in protocols]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"protocol {repeated[0]!r} is given twice; names must differ")
    if options.checkpoints and executor == "ray":
        raise ValueError(
            "checkpoints (--checkpoint-every, --checkpoint-minutes) need the local executor: a "
            "Ray task's checkpoints would stay on its node"
        )
    for protocol in protocols:
        check_agents(protocol, agents)
    out = Path(out)
    with sole_sweep([out / name for name in names]):
        files = []
        for protocol in protocols:  # every refusal before any file is written
            for folder in (out / protocol.name, out / protocol.name / "tuning"):
                check_one_schedule(folder, version=SCHEDULE_VERSION)
            files.append(_protocol_file(protocol, out))
        for path, text in files:
            write_text_atomic(path, text)
        if command is not None:  # what ran here, one line per invocation
            for protocol in protocols:
                with open(out / protocol.name / "commands.txt", "a") as f:
                    f.write(command + "\n")
        for phase in (phase for protocol in protocols for phase in phases(protocol)):
            clean_stale_files(phase, out)
        how = (out, jobs, executor, address, progress, options)
        results: dict[str, dict[str, str]] = {name: {} for name in names}
        tuning = [part(p.tuning(), agents) for p in protocols if p.tune]
        tuning = [t for t in tuning if t.agents]
        if tuning:
            for name, statuses in _run_jobs(tuning, *how).items():
                results[name].update({f"tuning/{key}": status for key, status in statuses.items()})
        evaluation = []
        for protocol in protocols:
            if part(protocol, agents).tune:  # the choice is made from every agent's tuning runs
                protocol = _chosen_evaluation(protocol, out, results[protocol.name], agents)
            protocol = part(protocol, agents)
            if protocol.agents:
                evaluation.append(protocol)
        for name, statuses in _run_jobs(evaluation, *how).items():
            results[name].update(statuses)
        return results


def part(protocol: Protocol, agents: Sequence[str] | None) -> Protocol:
    """The part of ``protocol`` that trains ``agents`` (None: all of it)."""
    return protocol if agents is None else protocol.only(agents)


def check_agents(protocol: Protocol, agents: Sequence[str] | None) -> None:
    """``ValueError`` naming the first of ``agents`` that is not an agent of ``protocol``."""
    unknown = [label for label in agents or () if label not in protocol.agents]
    if unknown:
        raise ValueError(
            f"--agents: {unknown[0]!r} is not an agent of {protocol.name} "
            f"(its agents: {', '.join(protocol.agents)})"
        )


def _chosen_evaluation(
    protocol: Protocol, out: Path, statuses: dict[str, str], agents: Sequence[str] | None
) -> Protocol:
    """The protocol at its tuned agents' chosen points, less those whose tuning all failed.

    Only the failures among ``agents`` (None: all) are reported in ``statuses``.
    """
    chosen = select(protocol, out)
    evaluation = protocol.evaluation(chosen)
    failed = set(protocol.tune.grid) - set(chosen)
    for label in failed if agents is None else failed & set(agents):
        statuses[f"{label}/*"] = "not run: none of its tuning runs finished"
    kept = {
        k: v for k, v in evaluation.agents.items() if k not in protocol.tune.grid or k in chosen
    }
    return dataclasses.replace(evaluation, agents=kept)

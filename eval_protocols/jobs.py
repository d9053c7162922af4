"""The jobs of a protocol: lockstep batches of its runs, what each costs, the order they run in.

The seeds of one (agent, grid point) train in lockstep batches of at most ``MAX_LOCKSTEP``, cut
in the protocol's seed order, never by ``--jobs`` or the executor; a resumed sweep trains only
the missing seeds of a batch. Since a seed's results do not depend on its batch-mates
(``ge_agents``), the files are the same bytes either way. Each batch is one job; jobs run
longest expected first (``schedule``, ``expected_cost``), which changes no file.
"""

from __future__ import annotations

import hashlib
import math
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from eval_protocols.horizons import horizon
from eval_protocols.results import run_dir
from eval_protocols.spec import Protocol, Run, is_outside_agent
from ge_agents import ALGORITHMS
from ge_agents.config import PER_SEED_FIELDS

MAX_LOCKSTEP = 8


@dataclass(frozen=True)
class RunOptions:
    """What every job of a sweep does besides training (``ge-eval run``'s flags)."""

    record_wall_time: bool = False
    """Write wall-clock columns (``wall_s``, ``env_steps_per_s``); else they stay blank, so a
    rerun writes the same bytes."""
    checkpoint_every: int = 0
    """Save the job every this many iterations (0: never), to resume it after a kill."""
    checkpoint_minutes: float = 0.0
    """Also save the job once this many minutes have passed since its last save (0: never)."""
    save_agents: bool = False
    """Write each run's trained agent, ``seed-<s>.pt`` (``ge_agents.load_agent`` reads it)."""
    tensorboard: Path | None = None
    """Where the driver writes TensorBoard scalars of each run as it finishes."""

    @property
    def checkpoints(self) -> bool:
        """Whether jobs save checkpoints (every N iterations, every M minutes, or both)."""
        return bool(self.checkpoint_every or self.checkpoint_minutes)


@dataclass(frozen=True)
class Job:
    """One lockstep batch: a run of a protocol and the seeds it trains together."""

    protocol: Protocol
    members: tuple[tuple[Run, int], ...]
    """(run, seed) per row of the lockstep batch: one agent's seeds, of one or more grid points."""
    out: Path
    options: RunOptions = RunOptions()

    @property
    def algorithm(self) -> str:
        """The algorithm all members share."""
        return self.members[0][0].algorithm

    @property
    def keys(self) -> list[str]:
        """``<label>/seed-<s>`` of each member, as the sweep's statuses name runs."""
        return [f"{run.label}/seed-{seed}" for run, seed in self.members]

    def path(self, index: int, suffix: str) -> Path:
        """Member ``index``'s file ``runs/<label>/seed-<s><suffix>``."""
        run, seed = self.members[index]
        return run_dir(self.out, self.protocol, run) / f"seed-{seed}{suffix}"

    @property
    def checkpoint_path(self) -> Path:
        """``runs/.checkpoint-<hash of the members>.pt``: this batch's last checkpoint."""
        digest = hashlib.sha1("|".join(self.keys).encode()).hexdigest()[:16]
        return Path(self.out) / self.protocol.folder / "runs" / f".checkpoint-{digest}.pt"


def plan(protocol: Protocol, out: Path, options: RunOptions = RunOptions()) -> list[Job]:
    """Every job of ``protocol`` whose runs are not all finished under ``out``.

    An agent's (grid point, seed) runs are cut into lockstep batches of at most ``MAX_LOCKSTEP``
    in grid order, then seed order. Grid points that differ only in data fields
    (``PER_SEED_FIELDS``: learning rate, epsilon, sigma, rho, entropy scale) share batches, since
    each seed trains as it would alone; a grid over any other field batches each point apart.
    The cut does not depend on what is finished; a resumed sweep trains the missing members.
    """
    jobs = []
    for label in protocol.agents:
        runs = [run for run in protocol.runs() if run.agent == label]
        groups = [runs] if _shares_batches(protocol, label) else [[run] for run in runs]
        for group in groups:
            members = [(run, seed) for run in group for seed in protocol.seeds]
            size = 1 if is_outside_agent(group[0].algorithm) else MAX_LOCKSTEP
            for start in range(0, len(members), size):
                todo = tuple(
                    (run, seed)
                    for run, seed in members[start : start + size]
                    if not (run_dir(out, protocol, run) / f"seed-{seed}.csv").exists()
                )
                if todo:
                    jobs.append(Job(protocol, todo, out, options))
    return jobs


def _shares_batches(protocol: Protocol, label: str) -> bool:
    """Whether the grid points of agent ``label`` may train in one lockstep batch."""
    axes = protocol.grid.get(label, {})
    return not is_outside_agent(protocol.agents[label].algorithm) and all(
        axis in PER_SEED_FIELDS for axis in axes
    )


def expected_cost(job: Job) -> float:
    """The expected compute of ``job`` in arbitrary units, to order jobs (not to predict time).

    Training steps per seed (episodes x horizon) times the algorithm's ``step_cost`` (an outside
    agent counts 1) times
    sqrt(seeds): a lockstep step batches the seeds' networks, so S seeds cost far less than S
    single-seed steps (bench/agents.py: 5 seeds cost 1.5x to 2.1x one seed, 8 seeds 1.9x to 3x).
    Eval episodes are left out: they are greedy forward passes, no gradient steps.
    """
    protocol = job.protocol
    steps = protocol.budget.episodes * horizon(protocol.env_id, protocol.env_kwargs)
    cost = 1.0 if is_outside_agent(job.algorithm) else ALGORITHMS[job.algorithm].step_cost
    return steps * cost * math.sqrt(len(job.members))


def schedule(jobs: Iterable[Job]) -> list[Job]:
    """``jobs`` longest expected first (so workers finish together); ties by name and seeds."""
    return sorted(jobs, key=lambda j: (-expected_cost(j), j.protocol.name, j.keys))


def phases(protocol: Protocol) -> list[Protocol]:
    """The sweeps a protocol's runs belong to: its tuning sweep (if it tunes), then itself."""
    return [protocol.tuning(), protocol] if protocol.tune else [protocol]


def finished_runs(protocol: Protocol, out: Path) -> int:
    """How many of ``protocol``'s runs, tuning runs included, are finished under ``out``."""
    return sum(
        (run_dir(out, phase, run) / f"seed-{seed}.csv").exists()
        for phase in phases(protocol)
        for run in phase.runs()
        for seed in phase.seeds
    )


def remove_runs(protocol: Protocol, out: Path) -> None:
    """Remove ``protocol``'s runs and tuning runs under ``out``, and its batches' checkpoints.

    For a part (``Protocol.only``), the other agents' runs stay. A checkpoint left would be
    resumed, not rerun.
    """
    for phase in phases(protocol):
        for run in phase.runs():
            shutil.rmtree(run_dir(out, phase, run), ignore_errors=True)
        for job in plan(phase, out):  # every batch of the runs just removed
            job.checkpoint_path.unlink(missing_ok=True)


def clean_stale_files(protocol: Protocol, out: Path) -> None:
    """Remove what a killed sweep left: half-written temp files, checkpoints no job will read.

    A checkpoint is kept only if it belongs to a batch that is still to train (``plan``).
    """
    folder = Path(out) / protocol.folder / "runs"
    for path in [*folder.glob("*/.*.tmp"), *folder.glob(".*.tmp")]:  # runs' files, checkpoints
        path.unlink(missing_ok=True)
    wanted = {job.checkpoint_path for job in plan(protocol, out)}
    for path in folder.glob(".checkpoint-*.pt"):
        if path not in wanted:
            path.unlink(missing_ok=True)

"""The whole of Figure 2 as one ``ge-eval run`` on all cores; prints the wall time and balance.

    python bench/figure2.py [--jobs K] [--out DIR] [--scale quick]

Runs fig2a-chain-n10, fig2b-chain-n50, fig2c-chain-n100 and fig2d-visits-n128 (full scale: about
20 minutes on 2 cores) on one pool of ``--jobs`` workers (default: the cores), longest expected
job first, into an empty ``--out`` folder (default: a temporary one). It then reads each run's
summary JSON and sums the job times (one per lockstep batch, whose seeds share a ``wall_s``).

Balance = sum of job times / (workers x wall): 1.0 when no worker ever waits. For comparison it
replays the measured job times, longest first, through two schedules: one protocol after another
(what four ``ge-eval run`` calls would do) and all jobs on one pool.
``--scale quick`` checks the script in seconds; its jobs are too short to say much.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import tempfile
import time
from pathlib import Path

from eval_protocols.cli import main as ge_eval

FIGURE2 = ("fig2a-chain-n10", "fig2b-chain-n50", "fig2c-chain-n100", "fig2d-visits-n128")


def job_times(out: Path, names: tuple[str, ...]) -> dict[tuple[str, tuple[str, ...]], float]:
    """{(protocol, the lockstep batch's "<label>/seed-<s>" members): the batch's wall_s}.

    Batch-mates (one job, perhaps of several grid points) write the same ``wall_s`` and
    ``lockstep_batch``, so each batch counts once.
    """
    times = {}
    for name in names:
        for path in sorted((out / name / "runs").glob("*/seed-*.json")):
            summary = json.loads(path.read_text())
            times[(name, tuple(summary["lockstep_batch"]))] = summary["wall_s"]
    return times


def makespan(times: list[float], workers: int) -> float:
    """Wall time of ``times`` started in order, each on the first free of ``workers``."""
    free = [0.0] * workers
    for t in times:
        heapq.heappush(free, heapq.heappop(free) + t)
    return max(free)


def report(out: Path, wall: float, jobs: int) -> None:
    """Print the measured wall time, the job times and the replayed schedules."""
    times = job_times(out, FIGURE2)
    workers = min(jobs, len(times))
    total = sum(times.values())
    print(
        f"wall {wall:.0f} s, sum of job times {total:.0f} s on {workers} workers, "
        f"balance {total / (workers * wall):.2f} ({len(times)} jobs, "
        f"longest {max(times.values()):.0f} s)"
    )
    one_by_one = sum(
        makespan(sorted((t for (n, *_), t in times.items() if n == name), reverse=True), jobs)
        for name in FIGURE2
    )
    pooled = makespan(sorted(times.values(), reverse=True), jobs)
    print(
        f"the same job times replayed: one protocol after another {one_by_one:.0f} s, "
        f"one pool {pooled:.0f} s, ratio {one_by_one / pooled:.2f}"
    )


def main() -> None:
    """Run Figure 2 as one ``ge-eval run`` and print the wall time and the load balance."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument("--out", type=Path, default=None, help="an empty results folder")
    parser.add_argument("--scale", default=None, help="a named scale, e.g. quick")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="figure2-") as scratch:
        out = args.out or Path(scratch)
        if out.exists() and any(out.iterdir()):
            parser.error(f"{out} is not empty: finished runs would be skipped, not timed")
        command = ["run", *FIGURE2, "--out", str(out), "--jobs", str(args.jobs), "--no-progress"]
        start = time.perf_counter()
        status = ge_eval(command + (["--scale", args.scale] if args.scale else []))
        wall = time.perf_counter() - start
        if status != 0:
            raise SystemExit(f"ge-eval run exited with status {status}")
        report(out, wall, args.jobs)


if __name__ == "__main__":
    main()

"""The full Figure 5 grid (GE's rho x sigma on Sparse CartPole) as one ``ge-eval run``.

    python -m bench.fig5 [--jobs K] [--out DIR] [--scale quick]

Runs fig5-ge-hparams-sparse-cartpole (16 grid points x 5 seeds, 10 iterations of 20 episodes)
on ``--jobs`` workers (default: the cores) into an empty ``--out`` folder (default: a temporary
one), then prints the wall time, the number of lockstep batches (jobs) and the sum of their
times. Goal: <= 60 minutes on this project's 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from bench.figure2 import job_times
from eval_protocols.cli import main as ge_eval

FIGURE5 = ("fig5-ge-hparams-sparse-cartpole",)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--scale", default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="fig5-"))
    scale = ["--scale", args.scale] if args.scale else []
    start = time.perf_counter()
    status = ge_eval(["run", *FIGURE5, "--out", str(out), "--jobs", str(args.jobs), *scale])
    wall = time.perf_counter() - start
    times = job_times(out, FIGURE5)
    print(
        f"wall {wall:.0f} s ({wall / 60:.1f} min), {len(times)} lockstep batches, "
        f"sum of their times {sum(times.values()):.0f} s on {args.jobs} workers; results in {out}"
    )
    raise SystemExit(status)


if __name__ == "__main__":
    main()

"""How long ``ge-eval list``, ``plot`` and ``report`` make a user wait, each in a fresh process.

    python bench/cli.py [--seeds 5] [--repeats 3]

Runs fig2b-chain-n50 (its 5 agents) at the quick scale's budget with ``--seeds`` seeds into a
temporary folder, then times each command ``--repeats`` times as a user runs it (a new Python
process: imports included) and prints the best and the median. The goals: ``list`` under 1 s,
``plot`` under 5 s and ``report`` under 3 s for a 5-seed folder. Time it on a quiet machine.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from eval_protocols import spec

LAUNCH = "import sys; from eval_protocols.cli import main; sys.exit(main())"


def timed(args: list[str], repeats: int) -> list[float]:
    """Wall seconds of ``ge-eval ARGS`` in a fresh process, ``repeats`` times."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", LAUNCH, *args], check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    """Build the folder, then print each command's times."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as out:
        raw = yaml.safe_load(spec.protocol_path("fig2b-chain-n50").read_text())
        raw["scales"]["quick"]["seeds"] = args.seeds
        path = Path(out) / "protocol.yaml"
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        run = ["run", str(path), "--scale", "quick", "--out", out, "--no-progress"]
        subprocess.run([sys.executable, "-c", LAUNCH, *run], check=True, capture_output=True)
        folder = str(Path(out) / "fig2b-chain-n50")
        print(f"fig2b-chain-n50, quick budget, {args.seeds} seeds x 5 agents; seconds:")
        for name, command, goal in (
            ("list", ["list"], 1.0),
            ("plot", ["plot", folder], 5.0),
            ("report", ["report", folder], 3.0),
        ):
            times = timed(command, args.repeats)
            print(
                f"  ge-eval {name:7} best {min(times):6.2f}"
                f"  median {statistics.median(times):6.2f}"
                f"  (goal < {goal:g})"
            )


if __name__ == "__main__":
    main()

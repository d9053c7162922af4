"""How long ``ge-eval list``, ``plot`` and ``report`` make a user wait, each in a fresh process.

    python bench/cli.py [--seeds 5] [--repeats 3]

Runs fig2b-chain-n50 (its 5 agents) at the quick scale's budget with ``--seeds`` seeds into a
temporary folder, then times each command ``--repeats`` times as a user runs it (a new Python
process: imports included) and prints the best and the median. The goals: ``list`` under 1 s,
``plot`` under 5 s and ``report`` under 3 s for a 5-seed folder. Then, in this process, the
bootstrap of ``metrics.aggregate_scores`` and ``probability_of_improvement`` against rliable's
own ``get_interval_estimates`` on the same matrices (5 agents x 5 runs, 2000 resamples; the
same numbers, as the tests check), as a ratio. Time it on a quiet machine.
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


def bootstrap_ratios() -> None:
    """Print rliable's time over ours for the aggregates of 5 agents and for one P(X > Y)."""
    import warnings

    import numpy as np
    from rliable import library as rly
    from rliable import metrics as rm

    from eval_protocols.metrics import aggregate_scores, probability_of_improvement

    warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
    rng = np.random.default_rng(0)
    matrices = {agent: rng.uniform(size=(5, 1)) for agent in "abcde"}

    def aggregates(x):
        return np.array(
            [
                rm.aggregate_iqm(x),
                rm.aggregate_mean(x),
                rm.aggregate_median(x),
                rm.aggregate_optimality_gap(x, 1.0),
            ]
        )

    def seconds(call) -> float:
        start = time.perf_counter()
        call()
        return time.perf_counter() - start

    pair = {"pair": (matrices["a"], matrices["b"])}
    cases = (
        (
            "aggregate_scores, 5 agents",
            lambda: rly.get_interval_estimates(matrices, aggregates, reps=2000),
            lambda: aggregate_scores(matrices, reps=2000),
        ),
        (
            "probability_of_improvement, 1 pair",
            lambda: rly.get_interval_estimates(pair, rm.probability_of_improvement, reps=2000),
            lambda: probability_of_improvement(matrices["a"], matrices["b"], reps=2000),
        ),
    )
    print("bootstrap, 2000 resamples; seconds:")
    for name, theirs, ours in cases:
        slow, fast = seconds(theirs), seconds(ours)
        print(f"  {name:36} rliable {slow:6.2f}  ours {fast:6.3f}  ({slow / fast:.0f}x)")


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
    bootstrap_ratios()


if __name__ == "__main__":
    main()

"""``ge-eval aggregate``: aggregate scores over several tasks (results folders), as rliable.

Each run's score is its final windowed metric, min-max normalised by its task's bounds
(``metrics.NORMALIZATION_BOUNDS``: 0 is the metric's floor, 1 its ceiling), so that tasks
compare; an agent needs the same number of runs on every task. The table gives IQM, mean,
median and optimality gap with 95% stratified bootstrap CIs over runs, then P(X > Y) for each
pair of agents; the figure is rliable's interval estimates.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import permutations
from pathlib import Path

from eval_protocols.metrics import (
    aggregate_scores,
    probability_of_improvement,
    results_folders,
    score_matrices,
)
from eval_protocols.seeds import check_one_schedule

METRICS = (
    ("iqm", "IQM"),
    ("mean", "mean"),
    ("median", "median"),
    ("optimality_gap", "optimality gap"),
)


def _interval(value: tuple[float, float, float]) -> str:
    return f"{value[0]:.3f} [{value[1]:.3f}, {value[2]:.3f}]"


def tasks_of(paths: Sequence[Path]) -> list[Path]:
    """The results folders behind ``paths`` (each a results folder or an ``--out`` folder).

    They must share one seed schedule (``ValueError``), as the runs of one folder do.
    """
    folders = [folder for path in paths for folder in results_folders(Path(path))]
    if not folders:
        raise FileNotFoundError("no results folders given")
    check_one_schedule(*folders)
    return folders


def aggregate(paths: Sequence[Path], figure: Path | None = None, reps: int = 2000):
    """The aggregate scores over the tasks of ``paths``: (markdown text, figure files).

    The interval-estimate figure is written at ``figure`` (PNG and PDF), if given.
    """
    folders = tasks_of(paths)
    matrices = score_matrices(folders, normalize=True)
    aggregates = aggregate_scores(matrices, reps=reps)
    names = ", ".join(f"`{folder.name}`" for folder in folders)
    lines = [
        f"# Aggregate over {len(folders)} tasks: {names}",
        "",
        "Score: each run's final windowed metric, min-max normalised by its task's bounds "
        "(0: the metric's floor, 1: its ceiling); 95% stratified bootstrap CIs over runs.",
        "",
        "| agent | runs per task | " + " | ".join(f"{t} [95% CI]" for _, t in METRICS) + " |",
        "|---|---|" + "---|" * len(METRICS),
    ]
    for agent, matrix in matrices.items():
        cells = " | ".join(_interval(aggregates[agent][key]) for key, _ in METRICS)
        lines.append(f"| {agent} | {len(matrix)} | {cells} |")
    lines.append("")
    for x, y in permutations(matrices, 2):
        point, low, high = probability_of_improvement(matrices[x], matrices[y], reps=reps)
        lines.append(f"P({x} > {y}): {point:.3f} [{low:.3f}, {high:.3f}] (95% CI)")
    written = []
    if figure is not None:
        from eval_protocols import plots

        fig = plots.interval_estimates(matrices, True, "normalised final windowed metric", reps)
        fig.suptitle(f"Aggregate over {len(folders)} tasks", y=1.05)
        written = plots.save(fig, Path(figure))
    return "\n".join(lines) + "\n", written

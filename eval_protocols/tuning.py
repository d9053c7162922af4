"""Tune, then evaluate: choose each tuned agent's grid point from its tuning runs alone.

A protocol's ``tune`` section (``spec.Tune``) names tuning seeds disjoint from the reported
ones. ``ge-eval run`` trains the tuning grid on them into ``OUT/<protocol>/tuning/runs/``, then
``select`` reads those files back and writes what it chose:

- ``OUT/<protocol>/tuning/scores.csv``: agent, grid point, seed, final windowed training metric;
- ``OUT/<protocol>/tuning/selection.json``: per agent the rule, the chosen point and every
  point's score (mean or median over its finished tuning runs).

The choice depends on nothing but those files, so a rerun chooses the same point.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from eval_protocols.metrics import final_by_run
from eval_protocols.results import run_dir, write_csv_atomic, write_text_atomic
from eval_protocols.spec import Protocol

RULES = {"highest-final-mean": np.mean, "highest-final-median": np.median}


def final_metric(path: Path, window: int) -> float:
    """The final windowed training metric of the run whose CSV is ``path`` (``final_by_run``)."""
    (finals,) = final_by_run(pd.read_csv(path), window).values()
    return float(finals[0])


def select(protocol: Protocol, out: Path) -> dict[str, dict[str, Any]]:
    """Each tuned agent's chosen grid point ({field: value}), from its tuning runs under ``out``.

    Points with no finished tuning run are not candidates; an agent with none at all is left
    out of the result (its evaluation cannot run). Ties go to the first point in grid order.
    """
    tuning = protocol.tuning()
    window = protocol.metrics.window
    scores_rows, selection, chosen = [], {}, {}
    for label in tuning.agents:
        finals, points = {}, {}
        for run in tuning.runs():
            if run.agent != label:
                continue
            points[run.grid_point] = {k: run.config[k] for k in tuning.grid[label]}
            for seed in tuning.seeds:
                path = run_dir(out, tuning, run) / f"seed-{seed}.csv"
                if path.exists():
                    finals.setdefault(run.label, []).append(final_metric(path, window))
                    scores_rows.append([label, run.grid_point, seed, finals[run.label][-1]])
        scores = point_scores(protocol, label, finals)
        if not scores:
            continue
        best = choose(scores)
        chosen[label] = points[best]
        selection[label] = {
            "rule": protocol.tune.select,
            "chosen": best,
            "point": points[best],
            "scores": scores,
        }
    folder = Path(out) / tuning.folder
    write_csv_atomic(folder / "scores.csv", ["agent", "grid_point", "seed", "final"], scores_rows)
    write_text_atomic(folder / "selection.json", json.dumps(selection, indent=2) + "\n")
    return chosen


def point_scores(protocol: Protocol, label: str, finals) -> dict[str, float]:
    """Each grid point of tuned agent ``label`` that has finished tuning runs, its score.

    ``finals`` maps a tuning run's label to its runs' final windowed metrics; the score is the
    protocol's rule over them (``RULES``). Keys are grid points (``rho=-1.0,sigma=0.1``), in
    grid order.
    """
    rule = RULES[protocol.tune.select]
    return {
        run.grid_point: float(rule(finals[run.label]))
        for run in protocol.tuning().runs()
        if run.agent == label and len(finals.get(run.label, ())) > 0
    }


def choose(scores: dict[str, float]) -> str:
    """The point of the highest score; of equal scores, the first (``scores`` in grid order)."""
    return max(scores, key=scores.get)


def budget(protocol: Protocol) -> dict[str, tuple[int, int]]:
    """Each tuned agent's tuning budget: (its grid points, the tuning seeds)."""
    tuning = protocol.tuning()
    points = Counter(run.agent for run in tuning.runs())  # the runs the sweep trains
    return {label: (points[label], len(tuning.seeds)) for label in tuning.agents}


def budget_line(protocol: Protocol) -> str:
    """The tuning budget of every tuned agent in one line, and whether the agents share one."""
    budgets = budget(protocol)
    each = ", ".join(f"{label} {points} x {seeds}" for label, (points, seeds) in budgets.items())
    same = "the same for every agent" if len(set(budgets.values())) == 1 else "NOT equal"
    return f"Tuning budget (grid points x tuning seeds): {each}; {same}."

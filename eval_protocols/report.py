"""``ge-eval report``: markdown tables of a results folder's runs.

The first table covers every run; a second one leaves out the runs whose untrained greedy policy
already solves the chain (lucky starts).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from eval_protocols import tuning
from eval_protocols.metrics import (
    aggregate_scores,
    episodes_to_solve,
    final_by_run,
    mean_with_ci,
    probability_of_improvement,
    score_matrices,
    solve_threshold,
)
from eval_protocols.reference import Reference, beside, check_comparable
from eval_protocols.results import load_results, load_summaries


def _final_greedy(evals: pd.DataFrame) -> str:
    """Mean and 95% CI over runs of each run's greedy eval metric in its last iteration."""
    if evals.empty:
        return "n/a"
    last = evals[evals["iteration"] == evals.groupby("seed")["iteration"].transform("max")]
    per_run = last.groupby("seed")["metric"].mean().to_numpy()
    mean, low, high = mean_with_ci(per_run[:, None])
    return f"{mean[0]:.3f} [{low[0]:.3f}, {high[0]:.3f}]"


def _table(frame: pd.DataFrame, protocol, counts: dict[str, str]) -> list[str]:
    train, evals = frame[frame["phase"] == "train"], frame[frame["phase"] == "eval"]
    window = protocol.metrics.window
    threshold = solve_threshold(protocol)
    matrices = score_matrices([train], window)
    aggregates = aggregate_scores(matrices) if matrices else {}
    lines = [
        "| agent | runs | final windowed metric, mean [95% CI] | IQM [95% CI] "
        "| episodes to solve, median (solved/runs) | final greedy eval metric, mean [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    finals = final_by_run(train, window)
    for agent, rows in train.groupby("agent", sort=True):
        runs = [run.sort_values("episode")["metric"].to_numpy() for _, run in rows.groupby("seed")]
        mean, low, high = mean_with_ci(finals[agent][:, None])
        iqm = aggregates[agent]["iqm"]
        if threshold is None:
            solve = "n/a"
        else:
            solved = [episodes_to_solve(r, threshold, window) for r in runs]
            hits = [s for s in solved if not np.isnan(s)]
            median = f"{np.median(hits):.0f}" if hits else "-"
            solve = f"{median} ({len(hits)}/{len(runs)})"
        lines.append(
            f"| {agent} | {counts.get(agent, len(runs))} "
            f"| {mean[0]:.3f} [{low[0]:.3f}, {high[0]:.3f}] "
            f"| {iqm[0]:.3f} [{iqm[1]:.3f}, {iqm[2]:.3f}] | {solve} "
            f"| {_final_greedy(evals[evals['agent'] == agent])} |"
        )
    return lines


def _improvement_lines(train: pd.DataFrame, protocol, shipped: Sequence[str] = ()) -> list[str]:
    """P(X > Y) with a 95% CI on the final windowed metric, for each pair of interest.

    Each agent X over the agent whose label is X's less ``-categorical`` (the categorical
    question of the paper's conclusion: does relaxing GE's Gaussian return to a categorical one
    help?), and each of the folder's own agents over each ``shipped`` reference agent.
    """
    matrices = score_matrices([train], protocol.metrics.window)
    pairs = [
        (label, label.removesuffix("-categorical"))
        for label in sorted(matrices)
        if label.endswith("-categorical") and label.removesuffix("-categorical") in matrices
    ]
    pairs += [(own, ref) for own in sorted(set(matrices) - set(shipped)) for ref in shipped]
    lines = []
    for label, base in pairs:
        x, y = matrices[label], matrices[base]
        point, low, high = probability_of_improvement(x, y)  # every pair of runs, any counts
        runs = f"{len(x)} runs each" if len(x) == len(y) else f"{len(x)} and {len(y)} runs"
        lines.append(
            f"P({label} > {base}) on the final windowed metric: {point:.3f} "
            f"[{low:.3f}, {high:.3f}] (95% CI, {runs})"
        )
    return ["", *lines] if lines else []


def _tuning_lines(folder: Path, protocol) -> list[str]:
    """What tuning chose for each tuned agent, and on which seeds, if the protocol tunes."""
    path = Path(folder) / "tuning" / "selection.json"
    if protocol.tune is None or not path.exists():
        return []
    selection = json.loads(path.read_text())
    chosen = "; ".join(f"{agent} at {entry['chosen']}" for agent, entry in selection.items())
    seeds = ", ".join(map(str, protocol.tune.seeds))
    return [
        f"Tuned on seeds {seeds} (never reported; rule {protocol.tune.select}, scores in "
        f"tuning/selection.json): {chosen}.",
        "",
        tuning.budget_line(protocol),
        "",
    ]


def report(folder: Path, protocol, reference: Reference | None = None) -> str:
    """The markdown report of a results folder, with ``reference``'s agents beside its own."""
    frame, summaries, shipped = load_results(folder), load_summaries(folder), []
    if reference is not None:
        check_comparable(folder, protocol, reference)
        frame, summaries, shipped = beside(frame, summaries, reference)
    train = frame[frame["phase"] == "train"]
    lucky = {key for key, s in summaries.items() if s.get("initial_greedy_reaches")}
    on_chain = protocol.env_id.endswith("ChainMDP-v0")  # the only task with a lucky-start check
    unchecked = {
        key for key, s in summaries.items() if on_chain and s.get("initial_greedy_reaches") is None
    }
    failed: dict[str, int] = {}
    for path in Path(folder).glob("runs/*/seed-*.failed.txt"):
        failed[path.parent.name] = failed.get(path.parent.name, 0) + 1
    runs = list(zip(frame["agent"], frame["seed"], strict=True))
    is_lucky = np.array([run in lucky for run in runs], dtype=bool)
    is_unchecked = np.array([run in unchecked for run in runs], dtype=bool)
    threshold = solve_threshold(protocol)
    lines = [
        f"# {protocol.name}: {protocol.description}",
        "",
        f"env `{protocol.env_id}` {protocol.env_kwargs or ''}; metric: the paper's; final = mean "
        f"of the last {protocol.metrics.window} training episodes; "
        + (
            "no solve threshold for this task"
            if threshold is None
            else f"solved = windowed metric >= {threshold:g}"
        ),
        "",
    ]
    if shipped:
        lines += [
            f"Beside this folder's runs: the reference runs of `{reference.name}` "
            f"({', '.join(shipped)}), the same task, budget, window, seeds and seed schedule.",
            "",
        ]
    lines += _tuning_lines(folder, protocol)
    counts = {}
    for agent, rows in train.groupby("agent"):
        finished = rows["seed"].nunique()
        seeds = rows["seed"].unique()
        lucky_runs = sum((agent, s) in lucky for s in seeds)
        unchecked_runs = sum((agent, s) in unchecked for s in seeds)
        started = finished + failed.get(agent, 0)
        counts[agent] = f"{finished} of {started} finished, " + (
            f"{lucky_runs} lucky"
            if not unchecked_runs
            else f"{lucky_runs} lucky, {unchecked_runs} not checked"
        )
    lines += [
        f"All finished runs ({train.groupby(['agent', 'seed']).ngroups}), as the curves show "
        "them; `runs`: the runs each row's numbers cover.",
        "",
        *_table(frame, protocol, counts),
    ]
    if is_lucky.any() or is_unchecked.any():
        plain = frame[~is_lucky & ~is_unchecked]
        covered = plain[plain["phase"] == "train"].groupby(["agent", "seed"]).ngroups
        left_out = sorted({agent for agent, _ in unchecked})
        not_checked = (
            f" Not checked, so left out: the runs of {', '.join(left_out)} (the agent could not "
            "be copied, or its greedy acting raised)."
            if left_out
            else ""
        )
        lines += [
            "",
            f"Without the lucky starts ({covered} runs): runs whose untrained greedy policy was "
            f"checked and does not already reach sN.{not_checked}",
            "",
            *(_table(plain, protocol, {}) if covered else ["(none)"]),
        ]
    lines += _improvement_lines(train, protocol, shipped)
    if failed:
        lines += [
            "",
            "Failed runs (see their seed-<s>.failed.txt): "
            + ", ".join(f"{a}: {n}" for a, n in sorted(failed.items())),
        ]
    return "\n".join(lines) + "\n"

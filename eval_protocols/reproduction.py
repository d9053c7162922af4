"""A reproduction report whose numbers and figures are recomputed from reference files.

A report (the repository's REPRODUCTION.md) is markdown written by hand around generated blocks.
Each block opens with a comment saying what it shows and closes with ``<!-- /reproduce -->``::

    <!-- reproduce: chain fig2b-chain-n50 ours=ge-paper -->
    | agent | runs | lucky | ...
    <!-- /reproduce -->

``check`` recomputes every block from the shipped reference files of its built-in protocol
and returns those whose text differs, so a number edited by hand, or a reference file changed
without its report, fails; ``write`` rewrites the blocks and their figures. The kinds of block:

- ``chain PROTOCOL ours=LABEL``: per agent, its runs, the lucky starts among them (the untrained
  greedy policy already reaches the far end), how many of the others solved the chain, their
  median episodes to solve, final windowed metric and IQM, all over the runs that were not
  lucky starts; and P(LABEL > agent) over the seeds on which neither was a lucky start.
- ``visits PROTOCOL ours=LABEL``: per agent, how many states its first iteration's episodes
  visited, over the runs that were not lucky starts, and P(LABEL > agent) on that number over
  the seeds on which neither was (Figure 2d).
- ``scores PROTOCOL ours=LABEL[,LABEL]``: per agent, its runs, their final windowed metric and
  IQM, and P(LABEL > agent) over the seeds both ran, a column per LABEL (the sparse tasks, which
  have no lucky starts).
- ``grid PROTOCOL AGENT``: a grid agent's final windowed metric per grid point, a column per
  value of the last axis and a row per combination of the others' (Figure 5); of a tuned
  protocol, the agent's tuning grid, from its tuning runs.
- ``coverage PROTOCOL ours=LABEL``: per agent, how many cells of a grid over the observation
  space each recorded iteration's training episodes visited, and P(LABEL > agent) on that
  number over the seeds both ran (Figure 3d).
- ``widths PROTOCOL``: per agent whose q has widths, the mean weight std sigma_theta of each
  layer and the largest one at the end of training, mean [95% CI] over its runs (from the
  training log's last row).
- ``dead-units PROTOCOL``: per agent, each hidden layer's share of units that no recent stored
  state activates under the mean theta at the end of training, mean [95% CI] over its runs.
- ``cost PROTOCOL``: the runs' lockstep batches and their summed wall time, and the versions;
  of a tuned protocol, its tuning runs' first, then the reported runs', then both together.
- ``tuning PROTOCOL``: a tuned protocol's tuning budget per agent (grid points x tuning seeds,
  and whether every agent has the same) and the point tuning chose for each, with its tuning
  score; a point other than the one its shipped tuning runs choose is refused.
- ``bandit``: GE's cumulative regret on Gaussian bandits against exact Thompson sampling's, from
  the shipped record of ``eval_protocols.bandit``'s study.
- ``verdicts``: each ``## `` section's verdict (the bold words opening one of its paragraphs),
  linked to its section, and the paper's figures (the built-in ``fig*`` protocols) whose
  protocols no block of the report reads yet, each with the agents whose reference files
  already ship (a protocol run in parts, ``ge-eval run --agents``).
- ``figure PROTOCOL PATH``: the protocol's curves (with visits, its visit frequencies over the
  runs that were not lucky starts; with trajectories, the share of runs visiting each cell of
  the observation grid; with a grid, its first grid agent's sensitivity)
  drawn to PATH (a PNG, relative to the report). The PNG carries a digest of what it plots (each
  line's coordinates and label, each image's values, the titles and axis labels; the bands
  derive from the same runs), which the check recomputes: a figure is checked without
  comparing pixels, so another matplotlib draws the same digest.

A tuned protocol's blocks need the tuning runs of every agent its reference files hold.

Intervals are 95% bootstrap CIs with a fixed seed (``eval_protocols.metrics``), so the same
files always give the same text.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eval_protocols import bandit, spec, tuning
from eval_protocols.bandit import THOMPSON
from eval_protocols.builtins import builtin_names
from eval_protocols.metrics import (
    aggregate_scores,
    episodes_to_solve,
    final_by_run,
    mean_with_ci,
    probability_of_improvement,
    solve_threshold,
)
from eval_protocols.reference import (
    DEAD_UNITS_PREFIX,
    WIDTH_PREFIX,
    Reference,
    experiment,
    load_reference,
    shipped_labels,
)
from eval_protocols.results import state_columns

BLOCK = re.compile(
    r"(?P<open><!-- reproduce: (?P<spec>[^>]*?) -->\n)(?P<body>.*?)(?P<close><!-- /reproduce -->)",
    re.DOTALL,
)
DIGEST_KEY = "Description"
"""The PNG text chunk holding a figure's digest."""
HEADING = re.compile(r"^(?P<level>#{1,6}) (?P<title>.+)$", re.M)
FENCE = re.compile(
    r"^(?P<b>`{3,}).*?\n(?P=b)`*[ \t]*$|^(?P<t>~{3,}).*?\n(?P=t)~*[ \t]*$",
    re.M | re.S,
)
"""A fenced code block, closed by a line of at least its opening's backticks (or tildes); its
lines are code, not headings (a shell comment starts with #)."""
VERDICT = re.compile(r"\n\n\*\*(?P<verdict>[^*]+?)\.?\*\*")
"""A verdict: the bold words that open a paragraph of a section (a trailing full stop dropped)."""


@dataclass(frozen=True)
class Block:
    """One generated block of a report: what it shows, its text, where it sits."""

    spec: str
    body: str
    line: int
    start: int
    end: int

    @property
    def kind(self) -> str:
        """What the block shows: its first word (one of ``KINDS``)."""
        return self.spec.split()[0]


def blocks(text: str) -> list[Block]:
    """The generated blocks of a report's text, in order."""
    found = []
    for match in BLOCK.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        start, end = match.start("body"), match.end("body")
        found.append(Block(match["spec"].strip(), match["body"], line, start, end))
    return found


def _arguments(block: Block) -> tuple[list[str], dict[str, str]]:
    """A block's positional words after its kind, and its ``key=value`` words."""
    words = block.spec.split()[1:]
    return [w for w in words if "=" not in w], dict(w.split("=", 1) for w in words if "=" in w)


def _interval(point: float, low: float, high: float, digits: int = 2) -> str:
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def lucky_runs(reference: Reference) -> set[tuple[str, int]]:
    """The (agent, seed) runs whose untrained greedy policy already solved the task."""
    return {key for key, s in reference.summaries.items() if s.get("initial_greedy_reaches")}


def _agents(reference: Reference, protocol, ours: str | None = None) -> list[str]:
    """The reference's labels in the protocol's order; ``ours`` must be one of them."""
    ordered = [label for label in protocol.agents if label in reference.labels]
    ordered += [label for label in reference.labels if label not in ordered]
    if ours is not None and ours not in ordered:
        raise ValueError(f"ours={ours}: not an agent of {protocol.name} ({', '.join(ordered)})")
    return ordered


def _mean_cell(values: np.ndarray, digits: int = 2) -> str:
    """Mean [95% CI] over runs, or '-' without runs."""
    if len(values) == 0:
        return "-"
    mean, low, high = (v[0] for v in mean_with_ci(np.asarray(values, dtype=float)[:, None]))
    return _interval(mean, low, high, digits)


def _probability_cell(ours: dict[int, float], theirs: dict[int, float], excluded: set) -> str:
    """P(ours > theirs) [95% CI] over the seeds both ran and neither started lucky on."""
    seeds = sorted(set(ours) & set(theirs) - excluded)
    if not seeds:
        return "-"
    x = np.array([ours[s] for s in seeds])[:, None]
    y = np.array([theirs[s] for s in seeds])[:, None]
    return f"{_interval(*probability_of_improvement(x, y))}, {len(seeds)} seeds"


def _by_seed(values: np.ndarray, seeds) -> dict[int, float]:
    return dict(zip(map(int, seeds), values.tolist(), strict=True))


def finals_by_seed(reference: Reference, protocol) -> dict[str, dict[int, float]]:
    """Per agent, each run's final windowed training metric: ``{agent: {seed: final}}``."""
    train = reference.frame[reference.frame["phase"] == "train"]
    finals = final_by_run(train, protocol.metrics.window)
    seeds = {str(a): sorted(rows["seed"].unique()) for a, rows in train.groupby("agent")}
    return {agent: _by_seed(values, seeds[agent]) for agent, values in finals.items()}


def training_means(reference: Reference) -> dict[str, list[float]]:
    """Per agent, each run's mean training metric over all its episodes.

    That is the area under its curve per episode: how fast it progressed, where the final
    windowed metric says where it ended.
    """
    train = reference.frame[reference.frame["phase"] == "train"]
    means = train.groupby(["agent", "seed"])["metric"].mean()
    return {str(a): rows.tolist() for a, rows in means.groupby(level="agent")}


def scores_table(reference: Reference, protocol, ours: str) -> str:
    """The ``scores`` block: final windowed metric, IQM, mean over training, P(ours > agent).

    Per agent: its runs' final windowed metric and its IQM, their mean metric over all training
    episodes (how fast they progressed), and P(ours > agent) on the final metric.

    ``ours`` is one label or several joined by commas (the package's GE and the paper's, say),
    each with a column of its own; a P cell compares the seeds both agents ran.
    """
    mine = ours.split(",")
    agents = _agents(reference, protocol)
    for label in mine:
        _agents(reference, protocol, label)
    finals, means = finals_by_seed(reference, protocol), training_means(reference)
    scores = aggregate_scores({a: np.array(list(finals[a].values()))[:, None] for a in agents})
    versus = "".join(f" | P({label} > agent) [95% CI], seeds" for label in mine)
    lines = [
        "| agent | runs | final windowed metric, mean [95% CI] | IQM [95% CI] "
        f"| mean over all training episodes, mean [95% CI]{versus} |",
        "|---|---|---|---|---" + "|---" * len(mine) + "|",
    ]
    for agent in agents:
        cells = [
            "-" if agent == label else _probability_cell(finals[label], finals[agent], set())
            for label in mine
        ]
        lines.append(
            f"| `{agent}` | {len(finals[agent])} | {_mean_cell(list(finals[agent].values()))} "
            f"| {_interval(*scores[agent]['iqm'])} | {_mean_cell(means[agent])} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


def chain_table(reference: Reference, protocol, ours: str) -> str:
    """The ``chain`` block: per agent, lucky starts apart, the others' solves and scores."""
    train = reference.frame[reference.frame["phase"] == "train"]
    window, threshold = protocol.metrics.window, solve_threshold(protocol)
    agents, lucky = _agents(reference, protocol, ours), lucky_runs(reference)
    finals, solves = finals_by_seed(reference, protocol), {}
    for agent in agents:
        rows = train[train["agent"] == agent]
        seeds = sorted(rows["seed"].unique())
        runs = [rows[rows["seed"] == s].sort_values("episode")["metric"].to_numpy() for s in seeds]
        solves[agent] = _by_seed(
            np.array([episodes_to_solve(r, threshold, window) for r in runs]), seeds
        )
    plain = {a: {s: v for s, v in finals[a].items() if (a, s) not in lucky} for a in agents}
    scores = aggregate_scores(
        {a: np.array(list(v.values()))[:, None] for a, v in plain.items() if v}
    )
    lines = [
        f"| agent | runs | lucky | solved, of the others | median episodes to solve "
        f"| final windowed return, mean [95% CI] | IQM [95% CI] "
        f"| P({ours} > agent) [95% CI], seeds neither started lucky on |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for agent in agents:
        solved = [e for s, e in solves[agent].items() if s in plain[agent] and not np.isnan(e)]
        median = f"{np.median(solved):.0f}" if solved else "-"
        iqm = _interval(*scores[agent]["iqm"]) if agent in scores else "-"
        versus = _versus(finals, ours, agent, lucky)
        lines.append(
            f"| `{agent}` | {len(finals[agent])} | {len(finals[agent]) - len(plain[agent])} "
            f"| {len(solved)}/{len(plain[agent])} | {median} "
            f"| {_mean_cell(list(plain[agent].values()))} | {iqm} | {versus} |"
        )
    return "\n".join(lines) + "\n"


def _versus(values: dict[str, dict[int, float]], ours: str, agent: str, lucky: set) -> str:
    """The P(ours > agent) cell, over the seeds on which neither started lucky ('-' for ours)."""
    if agent == ours:
        return "-"
    excluded = {seed for label, seed in lucky if label in (ours, agent)}
    return _probability_cell(values[ours], values[agent], excluded)


def visited_states(reference: Reference, episodes: int) -> dict[str, dict[int, int]]:
    """Per agent, each run's count of the states its first ``episodes`` episodes visited.

    Returns ``{agent: {seed: states}}``.
    """
    visits = reference.visits
    columns = state_columns(visits)
    found: dict[str, dict[int, int]] = {}
    for (agent, seed), rows in visits.groupby(["agent", "seed"], sort=True):
        first = rows.sort_values("episode").head(episodes)
        found.setdefault(str(agent), {})[int(seed)] = int(first[columns].to_numpy().any(0).sum())
    return found


def visits_table(reference: Reference, protocol, ours: str) -> str:
    """The ``visits`` block: states visited in the first iteration, per agent (Figure 2d).

    Over the runs that were not lucky starts (those walk to the far end at once).
    """
    episodes = protocol.budget.episodes_per_iteration
    counts, lucky = visited_states(reference, episodes), lucky_runs(reference)
    lines = [
        f"| agent | runs | lucky | states visited in the first {episodes} episodes by the "
        f"others, mean [95% CI] | median | P({ours} > agent) on states visited [95% CI], seeds "
        "neither started lucky on |",
        "|---|---|---|---|---|---|",
    ]
    for agent in _agents(reference, protocol, ours):
        others = [n for seed, n in counts[agent].items() if (agent, seed) not in lucky]
        median = f"{np.median(others):.0f}" if others else "-"
        versus = _versus(counts, ours, agent, lucky)
        lines.append(
            f"| `{agent}` | {len(counts[agent])} | {len(counts[agent]) - len(others)} "
            f"| {_mean_cell(others, digits=1)} | {median} | {versus} |"
        )
    return "\n".join(lines) + "\n"


def covered_cells(reference: Reference, protocol) -> dict[int, dict[str, dict[int, int]]]:
    """Per recorded iteration and agent, each run's count of visited grid cells.

    Returns ``{iteration: {agent: {seed: cells}}}``, every run of the reference in each of the
    protocol's recorded iterations (0 where a run has no cell there).
    """
    counts = reference.coverage.groupby(["iteration", "agent", "seed"]).size().to_dict()
    runs = sorted(reference.summaries)
    return {
        iteration: {
            agent: {
                seed: counts.get((iteration, agent, seed), 0) for a, seed in runs if a == agent
            }
            for agent in _agents(reference, protocol)
        }
        for iteration in protocol.metrics.trajectory_iterations
    }


def coverage_table(reference: Reference, protocol, ours: str) -> str:
    """The ``coverage`` block: the grid cells each recorded iteration visited, per agent."""
    if reference.coverage_grid is None:
        raise ValueError(f"{protocol.name}: its reference files hold no trajectories' cells")
    grid = reference.coverage_grid
    total = grid["cells"] ** len(grid["low"])
    counts = covered_cells(reference, protocol)
    header = "| agent | runs"
    for iteration in counts:
        header += (
            f" | cells visited in iteration {iteration} (of {total}), mean [95% CI]"
            f" | P({ours} > agent) there [95% CI], seeds"
        )
    lines = [header + " |", "|---|---" + "|---|---" * len(counts) + "|"]
    for agent in _agents(reference, protocol, ours):
        cells = [f"`{agent}`", str(sum(a == agent for a, _ in reference.summaries))]
        for by_agent in counts.values():
            cells.append(_mean_cell(list(by_agent[agent].values()), digits=1))
            cells.append(_versus(by_agent, ours, agent, set()))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def widths_table(reference: Reference, protocol) -> str:
    """The ``widths`` block: each layer's mean sigma_theta and the largest at the end of training.

    A row per agent whose runs logged widths; the last layer is the output layer.
    """
    widths = _final_columns(reference, protocol, WIDTH_PREFIX, "widths")
    layers = [c for c in widths.columns if c != f"{WIDTH_PREFIX}max"]
    names = [f"hidden layer {k + 1}" for k in range(len(layers) - 1)] + ["output layer"]
    columns = [*layers, f"{WIDTH_PREFIX}max"]
    lines = [
        "| agent | runs | "
        + " | ".join(f"{name}: mean sigma_theta [95% CI]" for name in names)
        + " | largest sigma_theta, mean [95% CI] |",
        "|---|---" + "|---" * len(columns) + "|",
    ]
    lines += _final_rows(reference, protocol, widths, columns)
    return "\n".join(lines) + "\n"


def dead_units_table(reference: Reference, protocol) -> str:
    """The ``dead-units`` block: each hidden layer's share of dead units at the end of training.

    A row per agent whose runs logged them.
    """
    dead = _final_columns(reference, protocol, DEAD_UNITS_PREFIX, "dead units")
    lines = [
        "| agent | runs | "
        + " | ".join(
            f"hidden layer {k + 1}: share of dead units [95% CI]" for k in range(dead.shape[1])
        )
        + " |",
        "|---|---" + "|---" * dead.shape[1] + "|",
    ]
    lines += _final_rows(reference, protocol, dead, list(dead.columns))
    return "\n".join(lines) + "\n"


def _final_columns(reference: Reference, protocol, prefix: str, what: str):
    """The ``final_log`` columns of ``prefix`` in layer order, indexed by agent and seed.

    ``ValueError`` when no run logged them.
    """
    final = reference.final_log
    columns = [c for c in final.columns if c.startswith(prefix)]
    if not columns or final[columns].isna().all().all():
        raise ValueError(f"{protocol.name}: no run of its reference files logged {what}")
    layers = sorted((c for c in columns if c[-1].isdigit()), key=lambda c: int(c.split("_")[-1]))
    ordered = layers + [c for c in columns if c not in layers]
    table = final.set_index(["agent", "seed"])[ordered]
    depths = {  # agent -> how many layers its runs logged (0: none, say DQN's widths)
        agent: int(rows[layers].notna().any().sum())
        for agent, rows in table.groupby(level="agent")
    }
    if len({depth for depth in depths.values() if depth}) > 1:
        found = "; ".join(f"{agent}: {depth}" for agent, depth in depths.items() if depth)
        raise ValueError(
            f"{protocol.name}: its agents logged {what} of different numbers of layers "
            f"({found}); a table's columns are the layers of one architecture"
        )
    return table


def _final_rows(reference: Reference, protocol, values, columns: list[str]) -> list[str]:
    """A table row per agent with values: its runs, and per column mean [95% CI] over them."""
    lines = []
    for agent in _agents(reference, protocol):
        if agent not in values.index.unique("agent"):
            continue
        rows = values.loc[agent].dropna(how="all")
        if rows.empty:
            continue
        cells = [_mean_cell(rows[c].dropna().to_numpy(), digits=3) for c in columns]
        lines.append(f"| `{agent}` | {len(rows)} | " + " | ".join(cells) + " |")
    return lines


def _spent(runs: Reference) -> tuple[str, float]:
    """'N runs in B lockstep batches', and the batches' summed wall time in hours."""
    walls = {  # a run's batch (a run alone: itself) -> the batch's wall time
        tuple(summary.get("lockstep_batch") or [f"{agent}/seed-{seed}"]): summary.get("wall_s")
        or 0.0
        for (agent, seed), summary in runs.summaries.items()
    }
    hours = sum(walls.values()) / 3600
    return f"{len(runs.summaries)} runs in {len(walls)} lockstep batches", hours


def _versions(runs: Reference) -> set[str]:
    return {
        ", ".join(f"{k} {v}" for k, v in sorted((summary.get("versions") or {}).items()))
        for summary in runs.summaries.values()
    }


def cost_line(reference: Reference) -> str:
    """The ``cost`` block: runs, lockstep batches, their summed wall time, and the versions.

    With tuning runs, their cost first, then the reported runs', then the two together.
    """
    sweep = reference.tuning
    versions = _versions(reference) | (_versions(sweep) if sweep is not None else set())
    named = (
        "; ".join(sorted(versions))
        if len(versions) == 1
        else f"versions differ between runs: {' | '.join(sorted(versions))}"
    )
    runs, hours = _spent(reference)
    if sweep is None:
        spent = f"{runs}, {hours:.2f} h of wall time summed over the batches"
    else:
        tuning_runs, tuning_hours = _spent(sweep)
        spent = (
            f"tuning: {tuning_runs}, {tuning_hours:.2f} h; evaluation: {runs}, {hours:.2f} h; "
            f"{tuning_hours + hours:.2f} h of wall time in all, summed over the batches"
        )
    return f"{spent} (one core each); {named}.\n"


def grid_table(reference: Reference, protocol, agent: str) -> str:
    """The ``grid`` block: a grid agent's final windowed metric per point, mean [95% CI].

    A column per value of the grid's last axis, a row per combination of the others' values
    (one column for a grid of one axis). For a tuned protocol, the agent's tuning grid, from
    its tuning runs.
    """
    if protocol.tune is not None:
        reference, protocol = reference.tuning, protocol.tuning()
    axes = list(protocol.grid[agent])
    values = [protocol.grid[agent][axis] for axis in axes]
    finals = final_by_run(reference.frame, protocol.metrics.window)
    points = [run for run in protocol.runs() if run.agent == agent and run.label in finals]
    digits = _grid_digits([finals[run.label] for run in points])
    cells = {
        tuple(run.config[axis] for axis in axes): _mean_cell(finals[run.label], digits)
        for run in points
    }
    *rows, last = values if len(axes) > 1 else [*values, None]
    columns = last if len(axes) > 1 else [None]
    header = [f"{', '.join(axes[:-1])} \\ {axes[-1]}" if len(axes) > 1 else axes[0]]
    header += [f"{axes[-1]} = {c:g}" for c in columns] if len(axes) > 1 else ["final metric"]
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    for row in itertools.product(*rows):
        keys = [(*row, c) if len(axes) > 1 else row for c in columns]
        cell_texts = " | ".join(cells.get(k, "-") for k in keys)
        lines.append(f"| {', '.join(f'{v:g}' for v in row)} | {cell_texts} |")
    runs = sorted({len(v) for k, v in finals.items() if k.startswith(f"{agent}__")}) or [0]
    seeds = f"{runs[0]}" if len(runs) == 1 else f"{runs[0]}-{runs[-1]}"
    return "\n".join(lines) + f"\n\n{seeds} seeds per grid point.\n"


def _grid_digits(finals: list[np.ndarray]) -> int:
    """Decimals of a grid's cells: one for lengths and returns, two for a smaller metric.

    A goal rate's points (0.69 and 0.67) would all read 0.7 at one decimal.
    """
    largest = max((np.abs(values).max() for values in finals if len(values)), default=0.0)
    return 1 if largest >= 10 else 2


def tuning_line(reference: Reference, protocol) -> str:
    """The ``tuning`` block: each tuned agent's tuning budget and the point tuning chose.

    The chosen point is read from the reference's runs of the agent (their resolved config);
    with the tuning runs shipped, it comes with its tuning score, and a point that is not the
    one the tuning runs choose is refused.
    """
    sweep = reference.tuning  # its finals read once, not once per agent
    finals = None if sweep is None else final_by_run(sweep.frame, protocol.metrics.window)
    chosen = []
    for label, axes in protocol.tune.grid.items():
        runs = [s["resolved_config"] for (a, _), s in reference.summaries.items() if a == label]
        points = {tuple((axis, config.get(axis)) for axis in axes) for config in runs}
        if len(points) != 1:
            chosen.append(f"`{label}` -")
            continue
        point = points.pop()
        text = ", ".join(f"{k}={v}" for k, v in point)
        if finals is not None:
            text += f" ({_tuning_score(finals, protocol, label, dict(point))})"
        chosen.append(f"`{label}` {text}")
    return f"{tuning.budget_line(protocol)} Chosen: {'; '.join(chosen)}.\n"


def _tuning_score(finals: dict, protocol, label: str, point: dict) -> str:
    """The tuning score of ``label``'s chosen ``point``; ValueError if tuning chose another.

    ``finals``: the tuning runs' final windowed metrics by run label (``final_by_run``).
    """
    scores = tuning.point_scores(protocol, label, finals)
    best = tuning.choose(scores)
    ran = next(
        run.grid_point
        for run in protocol.tuning().runs()
        if run.agent == label and all(run.config[axis] == v for axis, v in point.items())
    )
    if ran != best:
        raise ValueError(
            f"{protocol.name}: {label}'s runs ran {ran}, but its tuning runs choose {best}"
        )
    return f"best of {len(scores)} tuning points: {scores[best]:.2f}"


def reported_protocols(text: str) -> set[str]:
    """The protocols that a report's blocks read."""
    return {
        _arguments(b)[0][0]
        for b in blocks(text)
        if KINDS.get(b.kind, ("",))[0].startswith("PROTOCOL")
    }


def _without_code(text: str) -> str:
    """``text`` with its fenced code blocks blanked (newlines kept, so offsets stay)."""
    return FENCE.sub(lambda block: re.sub(r"[^\n]", " ", block[0]), text)


def anchors(text: str) -> dict[int, str]:
    """Each heading's link target as GitHub makes it, by the heading's offset in ``text``.

    Lower case, punctuation dropped, spaces as ``-``; a repeated one gets ``-1``, ``-2``, ...
    """
    seen: dict[str, int] = {}
    found = {}
    for heading in HEADING.finditer(_without_code(text)):
        slug = re.sub(r"[^\w\- ]", "", heading["title"].strip().lower()).replace(" ", "-")
        repeats = seen.get(slug, 0)
        found[heading.start()] = f"#{slug}-{repeats}" if repeats else f"#{slug}"
        seen[slug] = repeats + 1
    return found


def section_verdicts(text: str) -> list[tuple[str, str, str]]:
    """Each ``## `` section's (title, link target, verdict), in order, where it has a verdict."""
    targets, text = anchors(text), _without_code(text)
    heads = [h for h in HEADING.finditer(text) if h["level"] == "##"]
    ends = [h.start() for h in heads[1:]] + [len(text)]
    found = []
    for head, end in zip(heads, ends, strict=True):
        verdict = VERDICT.search(text, head.end(), end)
        if verdict:
            words = " ".join(verdict["verdict"].split())  # a wrapped verdict, on one line
            found.append((head["title"].strip(), targets[head.start()], words))
    return found


def verdicts_table(text: str) -> str:
    """The ``verdicts`` block: each section's verdict, and the figures not reported yet."""
    lines = ["| section | verdict |", "|---|---|"]
    lines += [
        f"| [{title}]({target}) | {verdict} |" for title, target, verdict in section_verdicts(text)
    ]
    reported = reported_protocols(text)
    pending = sorted(n for n in builtin_names() if n.startswith("fig") and n not in reported)
    if pending:
        names = ", ".join(_pending(n) for n in pending)
        lines += [
            "",
            f"Protocols of the paper's figures that this report does not cover yet: {names}.",
        ]
    return "\n".join(lines) + "\n"


def agents_to_run(protocol, shipped: list[str]) -> list[str]:
    """The protocol's agents, in its order, with a run whose label ``shipped`` lacks.

    A grid agent ships a file per grid point, so it is to run until every point ships.
    """
    missing = {r.agent for r in protocol.runs() if r.label not in shipped}
    return [agent for agent in protocol.agents if agent in missing]


def _untuned(reference: Reference, protocol) -> list[str]:
    """The tuned agents of the reference whose tuning runs it lacks (some or all)."""
    shipped = reference.tuning.labels if reference.tuning is not None else []
    tuned = set(reference.labels) & set(protocol.tune.grid)
    return sorted(agents_to_run(protocol.tuning().only(tuned), shipped)) if tuned else []


def _pending(name: str) -> str:
    """A protocol not reported yet, with the agents whose reference files already ship."""
    protocol = spec.load(name)
    to_run = agents_to_run(protocol, shipped_labels(name))
    if len(to_run) == len(protocol.agents):
        return f"`{name}`"
    if not to_run:
        return f"`{name}` (every agent's reference files ship)"
    ship = [f"`{agent}`" for agent in protocol.agents if agent not in to_run]
    left = [f"`{agent}`" for agent in protocol.agents if agent in to_run]
    return f"`{name}` (the reference files of {', '.join(ship)} ship; {', '.join(left)} to run)"


def bandit_table(record: dict) -> str:
    """The ``bandit`` block: the study's setting, and each agent's cumulative regret.

    From a bandit study's record (``eval_protocols.bandit``). Exact Thompson sampling's several
    runs on one bandit are averaged first, so its CI, like GE's, is over bandits; each mean is
    also given over exact Thompson sampling's on the same bandits.
    """
    horizon, per_bandit = record["horizon"], record["thompson_runs_per_bandit"]
    lines = [
        f"Reward noise {record['sigma']:g} (known), the prior N(0, {record['prior_scale']:g}^2) "
        f"per arm, {horizon} pulls; GE: seed i on bandit i; exact Thompson sampling: "
        f"{per_bandit} runs on each bandit, averaged.",
        "",
        f"| bandits | agent | bandits run | cumulative regret over {horizon} pulls, mean "
        "[95% CI] | over exact Thompson sampling's mean | q's std over the posterior's, median |",
        "|---|---|---|---|---|---|",
    ]
    for bandits, agents in record["bandits"].items():
        regrets = {agent: np.asarray(e["regret"], dtype=float) for agent, e in agents.items()}
        regrets[THOMPSON] = regrets[THOMPSON].reshape(-1, per_bandit).mean(axis=1)
        for agent, regret in regrets.items():
            width = agents[agent].get("width_ratio_median")
            lines.append(
                f"| {bandits} | {agent} | {len(regret)} | {_mean_cell(regret, digits=1)} "
                f"| {regret.mean() / regrets[THOMPSON].mean():.2f} "
                f"| {'-' if width is None else f'{width:.2f}'} |"
            )
    return "\n".join(lines) + "\n"


def _figure(reference: Reference, protocol):
    """The protocol's figure: visit frequencies, a grid agent's sensitivity, or the curves."""
    from eval_protocols import plots

    plots.sns.set_theme(style="whitegrid")
    if not reference.coverage.empty:
        return plots.coverage_figure(reference.coverage, reference.coverage_grid, protocol)
    if not reference.visits.empty:  # over the runs that were not lucky starts, as its table
        visits, lucky = reference.visits, lucky_runs(reference)
        kept = [run not in lucky for run in zip(visits["agent"], visits["seed"], strict=True)]
        left_out = f"The {len(lucky)} lucky starts are left out." if lucky else None
        return plots.visits_figure(visits[kept], protocol, left_out=left_out)
    if protocol.grid:
        agent, axes = next(iter(protocol.grid.items()))
        fig = plots.sensitivity_figure(reference.frame, protocol, agent, list(axes))
        if fig is None:
            raise ValueError(f"{protocol.name}: no figure for a grid of {len(axes)} axes")
        return fig
    return plots.curves_figure(reference.frame, protocol)


def figure_digest(fig) -> str:
    """sha256 of what a figure plots: each line's coordinates and label, images, its texts.

    Coordinates are rounded to 9 decimals (and -0.0 made 0.0); the bands (filled areas) are
    left out, as matplotlib's polygons for them may change between its versions, and they
    derive from the same runs as the lines.
    """
    digest = hashlib.sha256()
    for ax in fig.axes:
        texts = [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        digest.update("\n".join(texts).encode())
        for line in ax.lines:
            digest.update(str(line.get_label()).encode())
            xy = np.round(np.asarray(line.get_xydata(), dtype=float), 9) + 0.0
            digest.update(xy.tobytes())
        for image in ax.images:
            digest.update(
                (np.round(np.asarray(image.get_array(), dtype=float), 9) + 0.0).tobytes()
            )
    digest.update("\n".join(t.get_text() for t in fig.texts).encode())
    return digest.hexdigest()


def _figure_text(path: str) -> str:
    return f"![the figure of this section]({path})\n"


def _stored_digest(path: Path) -> str | None:
    from PIL import Image

    if not path.exists():
        return None
    with Image.open(path) as image:
        return image.text.get(DIGEST_KEY, "").removeprefix("data sha256 ") or None


def _render_figure(reference: Reference, protocol, root: Path, name: str, draw: bool):
    """A figure block: its text, and the PNG drawn (``draw``) or its digest checked."""
    import matplotlib.pyplot as plt

    fig, path = _figure(reference, protocol), root / name
    digest, problem = figure_digest(fig), None
    if draw:
        path.parent.mkdir(parents=True, exist_ok=True)
        metadata = {DIGEST_KEY: f"data sha256 {digest}", "Software": None}
        fig.savefig(path, dpi=72, bbox_inches="tight", metadata=metadata)
    elif _stored_digest(path) != digest:
        problem = f"{name} is missing or plots other numbers than {protocol.name}'s files"
    plt.close(fig)
    return _figure_text(name), problem


KINDS = {  # kind -> (its words after the kind, its options)
    "chain": ("PROTOCOL", "ours=LABEL"),
    "visits": ("PROTOCOL", "ours=LABEL"),
    "scores": ("PROTOCOL", "ours=LABEL[,LABEL]"),
    "grid": ("PROTOCOL AGENT", ""),
    "coverage": ("PROTOCOL", "ours=LABEL"),
    "widths": ("PROTOCOL", ""),
    "dead-units": ("PROTOCOL", ""),
    "cost": ("PROTOCOL", ""),
    "tuning": ("PROTOCOL", ""),
    "figure": ("PROTOCOL PATH", ""),
    "bandit": ("", ""),
    "verdicts": ("", ""),
}


def _parsed(block: Block) -> tuple[list[str], dict[str, str]]:
    """A block's words and options, checked against its kind's form (``ValueError`` if not)."""
    words, options = _arguments(block)
    form = KINDS.get(block.kind)
    if (
        form is None
        or len(words) != len(form[0].split())
        or set(options) != {o.split("=")[0] for o in form[1].split()}
    ):
        allowed = "; ".join(" ".join(filter(None, (k, *f))) for k, f in KINDS.items())
        raise ValueError(f"line {block.line}: unknown block '{block.spec}'; the kinds: {allowed}")
    return words, options


def _sources(name: str) -> tuple[Reference, spec.Protocol]:
    """A protocol's shipped reference runs and its protocol file."""
    return load_reference(name), spec.load(name)


def render(
    block: Block,
    root: Path,
    draw: bool,
    sources: Callable[[str], tuple[Reference, spec.Protocol]] = _sources,
    report: str = "",
) -> tuple[str, str | None]:
    """A block's text recomputed, and for a figure whether its PNG's digest still holds.

    Returns (text, problem): ``problem`` names a figure whose PNG is missing or plots other
    numbers (None otherwise). With ``draw`` the figure is written instead of checked.
    ``sources(name)`` gives a protocol's (reference, protocol); a report's blocks share one
    cached loader, since several blocks read each protocol. ``report`` is the whole report's
    text, which a ``verdicts`` block reads.
    """
    words, options = _parsed(block)
    if block.kind == "bandit":
        return bandit_table(bandit.read()), None
    if block.kind == "verdicts":
        return verdicts_table(report), None
    reference, protocol = sources(words[0])
    if reference.experiment != experiment(protocol, reference.experiment["seed_schedule"]):
        raise ValueError(
            f"line {block.line}: the shipped reference files of {protocol.name} ran another "
            "experiment than its protocol file (task, budget, window or seeds): rerun it "
            "(make reproduce) before reporting it"
        )
    missing = sorted(agents_to_run(protocol, reference.labels))
    if missing:
        raise ValueError(
            f"line {block.line}: the shipped reference files of {protocol.name} lack agent "
            f"{', '.join(missing)}: run them (ge-eval run {protocol.name} --agents "
            f"{','.join(missing)}) and write their reference files before reporting it"
        )
    if protocol.tune is not None and (missing := _untuned(reference, protocol)):
        raise ValueError(
            f"line {block.line}: the shipped reference files of {protocol.name} lack the tuning "
            f"runs of {', '.join(missing)}: write its reference files again from a results "
            "folder that has them (ge-eval reference)"
        )
    if block.kind == "figure":
        return _render_figure(reference, protocol, root, words[1], draw)
    if block.kind == "grid":
        grid = protocol.tune.grid if protocol.tune is not None else protocol.grid
        if words[1] not in grid:
            raise ValueError(
                f"line {block.line}: {words[1]!r} is not a grid agent of {protocol.name} "
                f"(its grid agents: {', '.join(grid) or 'none'})"
            )
        return grid_table(reference, protocol, words[1]), None
    if block.kind == "tuning":
        if protocol.tune is None:
            raise ValueError(f"line {block.line}: {protocol.name} has no tune section")
        return tuning_line(reference, protocol), None
    tables = {
        "chain": chain_table,
        "visits": visits_table,
        "coverage": coverage_table,
        "scores": scores_table,
    }
    if block.kind in tables:
        return tables[block.kind](reference, protocol, options["ours"]), None
    final_log_tables = {"widths": widths_table, "dead-units": dead_units_table}
    if block.kind in final_log_tables:
        return final_log_tables[block.kind](reference, protocol), None
    return cost_line(reference), None


def check(path: Path) -> list[str]:
    """The report's blocks whose text or figure differs from their reference files.

    One line each; an empty list: every number and figure holds.
    """
    path = Path(path)
    problems, text = [], path.read_text()
    sources = functools.cache(_sources)
    for block in blocks(text):
        body, problem = render(block, path.parent, draw=False, sources=sources, report=text)
        if body != block.body:
            problems.append(
                f"{path.name} line {block.line}: '{block.spec}' differs from its files"
            )
        if problem:
            problems.append(f"{path.name} line {block.line}: {problem}")
    return problems


def write(path: Path) -> int:
    """Recompute every block of the report and draw its figures; the number of blocks."""
    path = Path(path)
    text = path.read_text()
    found = blocks(text)
    sources = functools.cache(_sources)
    for block in reversed(found):  # from the end, so earlier offsets stay valid
        body, _ = render(block, path.parent, draw=True, sources=sources, report=text)
        text = text[: block.start] + body + text[block.end :]
    path.write_text(text)
    return len(found)

"""A reproduction report whose numbers and figures are recomputed from reference files.

A report (the repository's REPRODUCTION.md) is markdown written by hand around generated blocks.
Each block opens with a comment saying what it shows and closes with ``<!-- /reproduce -->``::

    <!-- reproduce: chain fig2b-chain-n50 ours=ge-paper -->
    | agent | runs | lucky | ...
    <!-- /reproduce -->

``check`` recomputes every block from the reference files (the shipped ones of a built-in
protocol, or a folder of them) and returns those whose text differs, so a number edited by hand,
or a reference file changed without its report, fails; ``write`` rewrites the blocks and their
figures. The kinds of block:

- ``chain PROTOCOL ours=LABEL``: per agent, its runs, the lucky starts among them (the untrained
  greedy policy already reaches the far end), how many of the others solved the chain, their
  median episodes to solve, final windowed metric, IQM and P(LABEL > agent), all over the runs
  that were not lucky starts.
- ``visits PROTOCOL ours=LABEL``: per agent, how many states its first iteration's episodes
  visited, with P(LABEL > agent) on that number, over the runs that were not lucky starts
  (Figure 2d).
- ``grid PROTOCOL AGENT``: a grid agent's final windowed metric per grid point, a row per value
  of the first axis and a column per value of the second (Figure 5).
- ``cost PROTOCOL``: the runs' lockstep batches and their summed wall time, and the versions.
- ``bandit``: GE's cumulative regret on Gaussian bandits against exact Thompson sampling's, from
  the shipped record of ``eval_protocols.bandit``'s study.
- ``figure PROTOCOL PATH``: the protocol's curves (with visits, its visit frequencies; with a
  grid, its first grid agent's sensitivity)
  drawn to PATH (a PNG, relative to the report); the PNG carries a digest of the numbers it
  plots, which the check recomputes, so a figure is checked without comparing pixels.

Intervals are 95% bootstrap CIs with a fixed seed (``eval_protocols.metrics``), so the same
files always give the same text.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eval_protocols import spec
from eval_protocols.metrics import (
    aggregate_scores,
    episodes_to_solve,
    final_by_run,
    mean_with_ci,
    probability_of_improvement,
    solve_threshold,
)
from eval_protocols.reference import Reference, load_reference

BLOCK = re.compile(
    r"(?P<open><!-- reproduce: (?P<spec>[^>]*?) -->\n)(?P<body>.*?)(?P<close><!-- /reproduce -->)",
    re.DOTALL,
)
DIGEST_KEY = "Description"
"""The PNG text chunk holding a figure's digest."""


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
        """What the block shows: its first word (``chain``, ``visits``, ``cost``, ``figure``)."""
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


def _lucky(reference: Reference, label: str, seed: int) -> bool:
    return bool(reference.summaries[(label, seed)].get("initial_greedy_reaches"))


def _agents(reference: Reference, protocol) -> list[str]:
    """The reference's labels in the protocol's order (its own order where it has no protocol)."""
    ordered = [label for label in protocol.agents if label in reference.labels]
    return ordered + [label for label in reference.labels if label not in ordered]


def _improvement(ours: np.ndarray, theirs: np.ndarray) -> str:
    if len(ours) == 0 or len(theirs) == 0:
        return "-"
    return _interval(*probability_of_improvement(ours[:, None], theirs[:, None]))


def chain_table(reference: Reference, protocol, ours: str) -> str:
    """The ``chain`` block: per agent, lucky starts apart, the others' solves and scores."""
    train = reference.frame[reference.frame["phase"] == "train"]
    window, threshold = protocol.metrics.window, solve_threshold(protocol)
    members = zip(train["agent"], train["seed"], strict=True)
    plain = train[[not _lucky(reference, agent, seed) for agent, seed in members]]
    finals = final_by_run(plain, window)
    agents = _agents(reference, protocol)
    scores = aggregate_scores({a: finals[a][:, None] for a in agents if a in finals})
    lines = [
        f"| agent | runs | lucky | solved, of the others | median episodes to solve "
        f"| final windowed return, mean [95% CI] | IQM [95% CI] | P({ours} > agent) [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for agent in agents:
        seeds = sorted(train.loc[train["agent"] == agent, "seed"].unique())
        lucky = sum(_lucky(reference, agent, s) for s in seeds)
        rows = plain[plain["agent"] == agent]
        runs = [r.sort_values("episode")["metric"].to_numpy() for _, r in rows.groupby("seed")]
        solves = [episodes_to_solve(r, threshold, window) for r in runs]
        solved = [e for e in solves if not np.isnan(e)]
        median = f"{np.median(solved):.0f}" if solved else "-"
        if agent in finals:
            mean, low, high = mean_with_ci(finals[agent][:, None])
            final, iqm = _interval(mean[0], low[0], high[0]), _interval(*scores[agent]["iqm"])
        else:
            final = iqm = "-"
        none = np.array([])
        versus = (
            "-" if agent == ours else _improvement(finals.get(ours, none), finals.get(agent, none))
        )
        lines.append(
            f"| `{agent}` | {len(seeds)} | {lucky} | {len(solved)}/{len(runs)} | {median} "
            f"| {final} | {iqm} | {versus} |"
        )
    return "\n".join(lines) + "\n"


def visited_states(reference: Reference, episodes: int) -> dict[str, dict[int, int]]:
    """Per agent, each run's count of the states its first ``episodes`` episodes visited.

    Returns ``{agent: {seed: states}}``.
    """
    visits = reference.visits
    columns = [c for c in visits.columns if c.startswith("s") and c[1:].isdigit()]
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
    counts = visited_states(reference, episodes)
    others = {
        agent: np.array([n for seed, n in runs.items() if not _lucky(reference, agent, seed)])
        for agent, runs in counts.items()
    }
    lines = [
        f"| agent | runs | lucky | states visited in the first {episodes} episodes by the "
        f"others, mean [95% CI] | median | P({ours} > agent) on states visited [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    for agent in _agents(reference, protocol):
        states = others[agent].astype(float)
        visited = _interval(*(v[0] for v in mean_with_ci(states[:, None])), digits=1)
        versus = "-" if agent == ours else _improvement(others[ours].astype(float), states)
        lucky = len(counts[agent]) - len(states)
        lines.append(
            f"| `{agent}` | {len(counts[agent])} | {lucky} | {visited} "
            f"| {np.median(states):.0f} | {versus} |"
        )
    return "\n".join(lines) + "\n"


def cost_line(reference: Reference) -> str:
    """The ``cost`` block: runs, lockstep batches, their summed wall time, and the versions."""
    batches = {}
    for (agent, seed), summary in reference.summaries.items():
        key = tuple(summary.get("lockstep_batch") or [f"{agent}/seed-{seed}"])
        batches[key] = summary.get("wall_s") or 0.0
    versions = next(iter(reference.summaries.values())).get("versions") or {}
    hours = sum(batches.values()) / 3600
    runs = len(reference.summaries)
    named = ", ".join(f"{k} {v}" for k, v in sorted(versions.items()))
    return (
        f"{runs} runs in {len(batches)} lockstep batches, {hours:.2f} h of wall time summed "
        f"over the batches (one core each); {named}.\n"
    )


def grid_table(reference: Reference, protocol, agent: str) -> str:
    """The ``grid`` block: a grid agent's final windowed metric per point, mean [95% CI].

    Rows are the values of the grid's first axis, columns those of its second (one column for
    a grid of one axis).
    """
    axes = list(protocol.grid[agent])
    values = [protocol.grid[agent][axis] for axis in axes]
    finals = final_by_run(reference.frame, protocol.metrics.window)
    cells = {}
    for run in protocol.runs():
        if run.agent == agent and run.label in finals:
            mean, low, high = (v[0] for v in mean_with_ci(finals[run.label][:, None]))
            cells[tuple(run.config[axis] for axis in axes)] = _interval(mean, low, high, 1)
    columns = values[1] if len(axes) == 2 else [None]
    header = [f"{axes[0]} \\ {axes[1]}" if len(axes) == 2 else axes[0]]
    header += [f"{axes[1]} = {c:g}" for c in columns] if len(axes) == 2 else ["final metric"]
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    for row in values[0]:
        keys = [(row, c) if len(axes) == 2 else (row,) for c in columns]
        lines.append(f"| {row:g} | " + " | ".join(cells.get(k, "-") for k in keys) + " |")
    runs = sorted({len(v) for k, v in finals.items() if k.startswith(f"{agent}__")}) or [0]
    seeds = f"{runs[0]}" if len(runs) == 1 else f"{runs[0]}-{runs[-1]}"
    return "\n".join(lines) + f"\n\n{seeds} seeds per grid point.\n"


def _figure(reference: Reference, protocol):
    from eval_protocols import plots

    plots.sns.set_theme(style="whitegrid")
    if not reference.visits.empty:
        return plots.visits_figure(reference.visits, protocol)
    for agent, axes in protocol.grid.items():  # a grid protocol: its first agent's sensitivity
        return plots.sensitivity_figure(reference.frame, protocol, agent, list(axes))
    return plots.curves_figure(reference.frame, protocol)


def figure_digest(fig) -> str:
    """sha256 of the numbers a figure plots: its lines' and filled areas' coordinates."""
    digest = hashlib.sha256()
    for ax in fig.axes:
        for line in ax.lines:
            digest.update(np.round(np.asarray(line.get_xydata(), dtype=float), 9).tobytes())
        for collection in ax.collections:
            for path in collection.get_paths():
                digest.update(np.round(np.asarray(path.vertices, dtype=float), 9).tobytes())
    return digest.hexdigest()


def _figure_text(path: str) -> str:
    return f"![the figure of this section]({path})\n"


def _stored_digest(path: Path) -> str | None:
    from PIL import Image

    if not path.exists():
        return None
    with Image.open(path) as image:
        return image.text.get(DIGEST_KEY, "").removeprefix("data sha256 ") or None


def render(block: Block, root: Path, draw: bool) -> tuple[str, str | None]:
    """A block's text recomputed, and for a figure whether its PNG's digest still holds.

    Returns (text, problem): ``problem`` names a figure whose PNG is missing or plots other
    numbers (None otherwise). With ``draw`` the figure is written instead of checked.
    """
    words, options = _arguments(block)
    if block.kind == "bandit":
        from eval_protocols import bandit

        return bandit_table(bandit.read()), None
    if block.kind not in KINDS or not words:
        raise ValueError(
            f"line {block.line}: unknown block '{block.spec}'; allowed kinds: {', '.join(KINDS)} "
            "followed by a protocol name, or bandit"
        )
    reference, protocol = load_reference(words[0]), spec.load(words[0])
    if block.kind == "cost":
        return cost_line(reference), None
    if block.kind == "figure":
        if len(words) != 2:
            raise ValueError(f"line {block.line}: a figure block names a protocol and a PNG path")
        return _render_figure(reference, protocol, root, words[1], draw)
    if block.kind == "grid":
        if len(words) != 2 or words[1] not in protocol.grid:
            raise ValueError(
                f"line {block.line}: a grid block names a protocol and its grid agent"
            )
        return grid_table(reference, protocol, words[1]), None
    if "ours" not in options:
        raise ValueError(f"line {block.line}: a {block.kind} block needs ours=LABEL")
    table = chain_table if block.kind == "chain" else visits_table
    return table(reference, protocol, options["ours"]), None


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


KINDS = ("chain", "visits", "grid", "cost", "figure", "bandit")


def bandit_table(record: dict) -> str:
    """The ``bandit`` block: each agent's cumulative regret on each set of bandits.

    From a bandit study's record (``eval_protocols.bandit``), with each mean over exact
    Thompson sampling's on the same bandits.
    """
    horizon = record["horizon"]
    lines = [
        f"| bandits | agent | runs | cumulative regret over {horizon} pulls, mean [95% CI] "
        "| over exact Thompson sampling's mean | q's std over the posterior's, median |",
        "|---|---|---|---|---|---|",
    ]
    for bandits, agents in record["bandits"].items():
        exact = np.mean(agents["exact Thompson sampling"]["regret"])
        for agent, entry in agents.items():
            regret = np.asarray(entry["regret"], dtype=float)
            mean, low, high = (v[0] for v in mean_with_ci(regret[:, None]))
            width = entry.get("width_ratio_median")
            lines.append(
                f"| {bandits} | {agent} | {len(regret)} | {_interval(mean, low, high, 1)} "
                f"| {mean / exact:.2f} | {'-' if width is None else f'{width:.2f}'} |"
            )
    return "\n".join(lines) + "\n"


def check(path: Path) -> list[str]:
    """The report's blocks whose text or figure differs from their reference files.

    One line each; an empty list: every number and figure holds.
    """
    path = Path(path)
    text = path.read_text()
    problems = []
    for block in blocks(text):
        body, problem = render(block, path.parent, draw=False)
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
    for block in reversed(found):  # from the end, so earlier offsets stay valid
        body, _ = render(block, path.parent, draw=True)
        text = text[: block.start] + body + text[block.end :]
    path.write_text(text)
    return len(found)

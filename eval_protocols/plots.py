"""The paper's figures from result DataFrames (seaborn style, Agg backend, PNG + PDF).

Every panel function takes a DataFrame (rliable's figures: score matrices), ``ax=None`` and
``colours=None`` ({agent: colour}; ``sensitivity``, whose lines are grid values, a colour map)
and returns the Axes (``interval_estimates``, whose panels rliable lays out, returns the
Figure); it draws no legend. The figure functions (``curves_figure``, ..., ``folder_figures``)
lay the panels out and add the figure's one legend, right of the axes, and its caption line,
below them, saying what the bands are and over how many seeds. Colours come from one palette
keyed by agent label, so every figure agrees. Iterations are numbered as the CSVs'
``iteration`` column: from 0.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402

from eval_protocols.metrics import (  # noqa: E402
    aggregate_scores,
    final_by_run,
    mean_with_ci,
    normalization_bounds,
    performance_profiles,
    score_matrices,
    state_visit_frequency,
    windowed_return,
)
from eval_protocols.results import state_columns  # noqa: E402
from ge_agents.algorithms import ALGORITHMS  # noqa: E402
from ge_envs.metrics import PAPER_METRICS  # noqa: E402

# Each built-in algorithm's colour in every figure, as its row says.
ALGORITHM_COLOURS = {name: algorithm.colour for name, algorithm in ALGORITHMS.items()}
# Other labels take, in sorted order, the first of these at least MIN_COLOUR_DISTANCE (CIELAB
# delta E) from the white background and from every colour already taken: the rest of the
# colorblind set, then tab10's.
SPARE_COLOURS = (
    "#56b4e9",
    "#d55e00",
    "#949494",
    "#ece133",
    "#ca9161",
    "#fbafe4",
    *(matplotlib.colors.to_hex(c) for c in plt.get_cmap("tab10").colors),
)
MIN_COLOUR_DISTANCE = 40.0
# The lightness of a grid agent's points (HLS), darkest first.
SHADE_LIGHTNESS = (0.18, 0.72)
# Bootstrap resamples of rliable's figures (rliable's own default is 50000 for interval
# estimates): 2000 keep `ge-eval plot` within seconds per figure.
BOOTSTRAP_REPS = 2000
# rliable's interval-estimate panels, in its order: (aggregate_scores key, title).
INTERVAL_METRICS = (
    ("median", "Median"),
    ("iqm", "IQM"),
    ("mean", "Mean"),
    ("optimality_gap", "Optimality Gap"),
)
METRIC_KIND_LABELS = {
    "length": "episode length",
    "goal_reached": "goal reached",
    "minus_length": "minus episode length",
}
# The colour maps of a sensitivity figure's panels: one per panel, so its one legend is plain.
SENSITIVITY_CMAPS = ("crest", "flare")


def colour_distance(first, second) -> float:
    """CIELAB delta E (CIE76) between two matplotlib colours: 0 alike, about 2.3 just noticeable.

    >>> round(colour_distance("white", "black"))
    100
    """
    return float(np.linalg.norm(_lab(first) - _lab(second)))


def _lab(colour) -> np.ndarray:
    rgb = np.array(matplotlib.colors.to_rgb(colour))
    linear = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    to_xyz = np.array(
        [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]
    )
    xyz = to_xyz @ linear / np.array([0.95047, 1.0, 1.08883])  # D65 white
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def palette(labels) -> dict[str, tuple]:
    """One RGB colour per agent label.

    A built-in algorithm's label has its colour of ``ALGORITHM_COLOURS`` in every figure; other
    labels take, in sorted order, the first spare colour clearly apart from those already taken
    (so pass every label of a results folder to keep an outside label's colour in all its
    figures). The grid points of one label (``ge__rho=-1.0``, ...) are shades of its colour,
    darkest first (a lone point, or the label itself, has the colour).

    >>> colours = palette(["noisynet", "bdqn", "ge"])
    >>> [matplotlib.colors.to_hex(colours[a]) for a in ("ge", "noisynet", "bdqn")]
    ['#0173b2', '#de8f05', '#cc78bc']
    """
    points: dict[str, list[str]] = {}
    for label in sorted(labels):
        points.setdefault(label.split("__")[0], []).append(label)
    bases = {b: ALGORITHM_COLOURS[b] for b in points if b in ALGORITHM_COLOURS}
    for base in points:
        bases.setdefault(base, _spare_colour(list(bases.values())))
    mapping = {}
    for base, members in points.items():
        colour = matplotlib.colors.to_rgb(bases[base])
        grid = [m for m in members if m != base]
        if base in members:
            mapping[base] = colour
        elif len(grid) == 1:
            mapping[grid[0]] = colour
            grid = []
        if grid:
            hue, _, saturation = colorsys.rgb_to_hls(*colour)
            for member, lightness in zip(
                grid, np.linspace(*SHADE_LIGHTNESS, len(grid)), strict=True
            ):
                shade = colorsys.hls_to_rgb(hue, float(lightness), saturation)
                mapping[member] = tuple(float(c) for c in shade)
    return mapping


def _spare_colour(taken: list[str]) -> str:
    """The first spare colour clearly apart from ``taken`` and white, else the farthest."""
    free = [c for c in SPARE_COLOURS if c not in taken] or list(SPARE_COLOURS)

    def gap(colour: str) -> float:
        return min(colour_distance(colour, t) for t in [*taken, "#ffffff"])

    clear = [c for c in free if gap(c) >= MIN_COLOUR_DISTANCE]
    return clear[0] if clear else max(free, key=gap)


def seed_note(counts: dict[str, int], unit: str = "seed") -> str:
    """How many seeds (``unit``) each agent's band or bar rests on, for a caption.

    >>> seed_note({"ge": 5, "dqn": 5})
    '5 seeds'
    >>> seed_note({"ge": 5, "dqn": 3})
    '3-5 seeds per agent (dqn 3, ge 5)'
    """
    values = sorted(set(counts.values()))
    if len(values) == 1:
        return f"{values[0]} {unit}{'' if values[0] == 1 else 's'}"
    each = ", ".join(f"{agent} {n}" for agent, n in sorted(counts.items()))
    return f"{values[0]}-{values[-1]} {unit}s per agent ({each})"


def figure_legend(fig, **kwargs):
    """The figure's one legend, right of its axes: every labelled artist, once per label.

    A column per 12 entries; None where nothing is labelled.
    """
    entries: dict[str, object] = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label and not label.startswith("_"):
                entries.setdefault(label, handle)
    if not entries:
        return None
    return fig.legend(
        list(entries.values()),
        list(entries),
        loc="outside right center",
        ncol=-(-len(entries) // 12),
        frameon=False,
        **kwargs,
    )


def caption(fig, text: str, y: float | None = None):
    """A caption line (``gid`` "caption") centred below the figure's axes and legend.

    With ``y`` (figure coordinates; for figures without a layout engine, such as rliable's),
    a plain text hanging from there; without, the figure's ``supxlabel``, which constrained
    layout makes room for.
    """
    if y is None:
        text = fig.supxlabel(text, fontsize="small")
    else:
        text = fig.text(0.5, y, text, ha="center", va="top", fontsize="small")
    text.set_gid("caption")
    return text


def figure_caption(fig) -> str | None:
    """The text of the caption line of ``fig``, None without one."""
    texts = [t.get_text() for t in fig.texts if t.get_gid() == "caption"]
    return texts[0] if texts else None


def metric_name(env_id: str) -> str:
    """The paper's metric of the task, in words ("return", "episode length", ...)."""
    return METRIC_KIND_LABELS.get(PAPER_METRICS.get(env_id.split(":")[-1]), "return")


def metric_label(env_id: str, window: int) -> str:
    """The y label of training curves: the paper's metric of the task, windowed."""
    return f"{metric_name(env_id)} (window {window})"


def eval_label(env_id: str, episodes: int | None) -> str:
    """The y label of greedy-evaluation curves: the metric, mean over each iteration's episodes.

    >>> print(eval_label("ChainMDP-v0", 1))
    greedy eval return
    (mean over eval episodes, 1 per iteration)
    """
    each = "" if episodes is None else f", {episodes} per iteration"
    return f"greedy eval {metric_name(env_id)}\n(mean over eval episodes{each})"


def _per_seed_table(rows: pd.DataFrame, window: int) -> pd.DataFrame:
    """One agent's rows of one phase: the metric per CSV ``iteration`` (index), a column a seed.

    Training rows are windowed over ``window`` episodes, then averaged per iteration; eval rows
    are averaged per iteration. Iterations some seed lacks are dropped.
    """
    per_seed = {}
    for seed, run in rows.sort_values("episode").groupby("seed"):
        values = run["metric"].to_numpy()
        if run["phase"].iloc[0] == "train":
            values = windowed_return(values, window)
        per_seed[seed] = pd.Series(values).groupby(run["iteration"].to_numpy()).mean()
    return pd.DataFrame(per_seed).dropna()


def curves(frame: pd.DataFrame, window: int, episodes_per_iteration: int, ax=None, colours=None):
    """Windowed metric per iteration, mean across seeds with a 95% bootstrap CI band per agent.

    ``frame`` holds the rows of one phase; training rows are windowed over ``window`` episodes,
    eval rows are averaged per iteration. x is the CSVs' ``iteration`` (from 0), on integer
    ticks. Figures 2a-c, 3a-c.
    """
    ax = ax or plt.gca()
    colours = colours or palette(frame["agent"].unique())
    for agent, rows in frame.groupby("agent", sort=True):
        table = _per_seed_table(rows, window)
        mean, low, high = mean_with_ci(table.to_numpy().T)
        x = table.index.to_numpy()
        ax.plot(x, mean, color=colours[agent], label=agent)
        ax.fill_between(x, low, high, color=colours[agent], alpha=0.2, linewidth=0)
    ax.set_xlabel(f"iteration ({episodes_per_iteration} episodes)")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    env_id = frame["env_id"].iloc[0]
    if (frame["phase"] == "eval").all():
        per_iteration = frame.groupby(["agent", "seed", "iteration"]).size().unique()
        ax.set_ylabel(eval_label(env_id, per_iteration[0] if len(per_iteration) == 1 else None))
    else:
        ax.set_ylabel(metric_label(env_id, window))
    return ax


def visit_frequency(visits: pd.DataFrame, episodes: int, ax=None, colours=None):
    """Fraction of the first ``episodes`` training episodes that visited each state (Figure 2d).

    ``visits`` has columns agent, seed, episode, s1..sN (0/1); x is the state's column number.
    One line per agent, mean over seeds, with a 95% bootstrap CI band.
    """
    ax = ax or plt.gca()
    states = state_columns(visits)
    colours = colours or palette(visits["agent"].unique())
    for agent, rows in visits.groupby("agent", sort=True):
        per_seed = [
            state_visit_frequency(
                run.sort_values("episode")[states].to_numpy()[:episodes], episodes
            )[-1]
            for _, run in rows.groupby("seed")
        ]
        mean, low, high = mean_with_ci(np.stack(per_seed))
        x = np.array([int(c[1:]) for c in states])
        ax.plot(x, mean, color=colours[agent], label=agent)
        ax.fill_between(x, low, high, color=colours[agent], alpha=0.2, linewidth=0)
    ax.set_xlabel("state index")
    ax.set_ylabel(f"visit frequency (first {episodes} episodes)")
    ax.set_ylim(-0.02, 1.02)
    return ax


def trajectories(frame: pd.DataFrame, iteration: int, ax=None, colours=None):
    """Observations visited during one iteration, one colour per agent (Figure 3d).

    ``frame`` has columns agent, seed, iteration, obs_0 (MountainCar: position), obs_1
    (velocity); ``iteration`` is the CSVs' (from 0), as is the title.
    """
    ax = ax or plt.gca()
    colours = colours or palette(frame["agent"].unique())
    rows = frame[frame["iteration"] == iteration]
    for agent, points in rows.groupby("agent", sort=True):
        ax.scatter(
            points["obs_0"], points["obs_1"], s=2, color=colours[agent], label=agent, alpha=0.5
        )
    ax.set_xlabel("position")
    ax.set_ylabel("velocity")
    ax.set_title(f"iteration {iteration}")
    return ax


def sensitivity(
    finals: dict[str, np.ndarray],
    points: dict[str, dict],
    x: str,
    line=None,
    ax=None,
    cmap: str = SENSITIVITY_CMAPS[0],
):
    """Final windowed metric against grid axis ``x``, one line per value of axis ``line``.

    ``points`` maps each run label to its grid point ({axis: value}); ``finals`` gives each
    label's per-seed final metrics. Mean over seeds with a 95% bootstrap CI band (Figure 5),
    the lines in shades of ``cmap``, labelled "axis = value".
    A positive axis spanning more than a factor of 100 (sigma) is drawn on a log scale.
    """
    ax = ax or plt.gca()
    xs = sorted({p[x] for p in points.values()})
    lines = sorted({p[line] for p in points.values()}) if line else [None]
    colours = sns.color_palette(cmap, len(lines))
    for colour, value in zip(colours, lines, strict=True):
        labels = {p[x]: label for label, p in points.items() if line is None or p[line] == value}
        present = [v for v in xs if v in labels and labels[v] in finals]
        if not present:
            continue
        stats = [_mean_ci(finals[labels[v]]) for v in present]
        mean, low, high = (np.array(column) for column in zip(*stats, strict=True))
        name = "" if line is None else f"{line} = {value:g}"
        ax.plot(present, mean, marker="o", color=colour, label=name)
        ax.fill_between(present, low, high, color=colour, alpha=0.2, linewidth=0)
    if min(xs) > 0 and max(xs) / min(xs) > 100:
        ax.set_xscale("log")
    ax.set_xlabel(x)
    return ax


def _mean_ci(values: np.ndarray) -> tuple[float, float, float]:
    mean, low, high = mean_with_ci(np.asarray(values, dtype=np.float64)[:, None])
    return float(mean[0]), float(low[0]), float(high[0])


def interval_estimates(
    matrices: dict[str, np.ndarray],
    normalized: bool,
    xlabel: str,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
    colours=None,
):
    """Rliable's interval-estimate figure: median, IQM, mean and optimality gap of each agent.

    ``matrices`` is {agent: (num_runs x num_tasks)}, as ``score_matrices`` gives it; each bar is
    a stratified bootstrap 95% CI, each tick the point estimate; the rows are named by the y
    tick labels (no legend). Without ``normalized`` scores the optimality gap (the shortfall
    from 1) means nothing and is left out. Returns the Figure.
    """
    from rliable import plot_utils

    agents = sorted(matrices)
    row_height = max(0.6, 2.4 / len(agents))
    height = row_height * len(agents)
    aggregates = aggregate_scores(matrices, reps=reps, seed=seed)
    shown = [m for m in INTERVAL_METRICS if normalized or m[0] != "optimality_gap"]
    points = {a: np.array([aggregates[a][key][0] for key, _ in shown]) for a in agents}
    intervals = {
        a: np.array([[aggregates[a][key][k] for key, _ in shown] for k in (1, 2)]) for a in agents
    }
    fig, _ = plot_utils.plot_interval_estimates(
        points,
        intervals,
        metric_names=[title for _, title in shown],
        algorithms=agents,
        colors=colours or palette(agents),
        xlabel=xlabel,
        row_height=row_height,
        subfigure_width=3.4,
        xlabel_y_coordinate=-0.7 / height,  # inches below the axes, past the tick labels
    )
    for ax in fig.axes:
        ax.grid(False, axis="y")
    return fig


def performance_profile(
    matrices: dict[str, np.ndarray],
    taus: np.ndarray,
    xlabel: str,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
    ax=None,
    colours=None,
):
    """Rliable's performance profile: the fraction of runs scoring above each tau, per agent.

    ``matrices`` is {agent: (num_runs x num_tasks)}; one line per agent with its stratified
    bootstrap 95% CI band.
    """
    from rliable import plot_utils

    ax = ax or plt.gca()
    agents = sorted(matrices)
    profiles, cis = performance_profiles({a: matrices[a] for a in agents}, taus, reps, seed)
    plot_utils.plot_performance_profiles(
        profiles,
        taus,
        performance_profile_cis=cis,
        colors=colours or palette(agents),
        xlabel=xlabel,
        ylabel=r"fraction of runs with score $> \tau$",
        labelsize="large",
        ticklabelsize="large",
        ax=ax,
    )
    return ax


def save(fig, path: Path) -> list[Path]:
    """Write ``fig`` as PNG and PDF next to each other; return both paths."""
    paths = [path.with_suffix(".png"), path.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, bbox_inches="tight", dpi=150)
    plt.close(fig)
    return paths


def plot_folder(folder: Path, protocol, reference=None) -> list[Path]:
    """Write every figure of a results folder beside it; return the files written.

    With ``reference`` (``eval_protocols.reference.Reference``) its agents are drawn beside
    the folder's own, and the figures are named ``<figure>-vs-<reference name>``.
    """
    suffix = "" if reference is None else f"-vs-{Path(reference.name).name}"
    written = []
    for name, fig in folder_figures(folder, protocol, reference).items():
        written += save(fig, Path(folder) / f"{name}{suffix}")
    return written


def folder_figures(folder: Path, protocol, reference=None) -> dict[str, plt.Figure]:
    """Every figure of a results folder, by file name (without suffix), one palette for all.

    With ``reference``, its agents join the curves, the visit frequencies and the aggregate
    figures, and a reference's visited cells (Figure 3d) add a ``coverage`` figure of both.
    """
    from eval_protocols.reference import beside, beside_coverage, beside_visits, check_comparable
    from eval_protocols.results import load_results, load_sidecars

    sns.set_theme(style="whitegrid")
    frame = load_results(folder)
    if reference is not None:
        check_comparable(folder, protocol, reference)
        frame, _, _ = beside(frame, {}, reference)
    colours = palette(frame["agent"].unique())
    figures = {"curves": curves_figure(frame, protocol, colours)}
    visits = load_sidecars(folder, "visits")
    if reference is not None:
        visits = beside_visits(visits, reference)
    if not visits.empty:
        figures["visits"] = visits_figure(visits, protocol, colours)
    paths = load_sidecars(folder, "trajectories")
    if not paths.empty and protocol.metrics.trajectory_iterations:
        figures["trajectories"] = trajectories_figure(paths, protocol, colours)
        if reference is not None and not reference.coverage.empty:
            coverage = beside_coverage(paths, reference)
            figures["coverage"] = coverage_figure(coverage, reference.coverage_grid, protocol)
    for label, axes_values in protocol.grid.items():
        fig = sensitivity_figure(frame, protocol, label, list(axes_values))
        if fig is not None:
            figures[f"sensitivity-{label}"] = fig
    figures.update(rliable_figures(protocol, frame, colours))
    return figures


def _seeds(frame: pd.DataFrame) -> dict[str, int]:
    return frame.groupby("agent")["seed"].nunique().to_dict()


def _bands_caption(counts: dict[str, int]) -> str:
    return f"Bands: 95% bootstrap CI over {seed_note(counts)} (lines: the mean over seeds)."


def curves_figure(frame: pd.DataFrame, protocol, colours=None) -> plt.Figure:
    """``curves``: a training panel, a greedy-evaluation panel when there are eval rows."""
    colours = colours or palette(frame["agent"].unique())
    window, per_iteration = protocol.metrics.window, protocol.budget.episodes_per_iteration
    phases = [p for p in ("train", "eval") if (frame["phase"] == p).any()]
    fig, axes = plt.subplots(
        1, len(phases), figsize=(5.5 * len(phases) + 1.5, 4.5), squeeze=False, layout="constrained"
    )
    for ax, phase in zip(axes[0], phases, strict=True):
        curves(frame[frame["phase"] == phase], window, per_iteration, ax=ax, colours=colours)
        ax.set_title({"train": "training episodes", "eval": "greedy evaluation"}[phase])
    fig.suptitle(protocol.description or protocol.name)
    figure_legend(fig)
    caption(fig, _bands_caption(_seeds(frame[frame["phase"].isin(phases)])))
    return fig


def visits_figure(
    visits: pd.DataFrame, protocol, colours=None, left_out: str | None = None
) -> plt.Figure:
    """``visits``: the states the first iteration's episodes visited (Figure 2d).

    ``left_out``: a sentence for the caption saying which runs ``visits`` leaves out.
    """
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    visit_frequency(visits, protocol.budget.episodes_per_iteration, ax=ax, colours=colours)
    fig.suptitle(protocol.description or protocol.name)
    figure_legend(fig)
    caption(fig, " ".join(filter(None, [_bands_caption(_seeds(visits)), left_out])))
    return fig


def trajectories_figure(paths: pd.DataFrame, protocol, colours=None) -> plt.Figure:
    """``trajectories``: a panel per recorded iteration of the observations visited (Fig. 3d)."""
    chosen = protocol.metrics.trajectory_iterations
    fig, axes = plt.subplots(
        1, len(chosen), figsize=(5 * len(chosen) + 1, 4.5), squeeze=False, layout="constrained"
    )
    for ax, iteration in zip(axes[0], chosen, strict=True):
        trajectories(paths, iteration, ax=ax, colours=colours)
    fig.suptitle(protocol.description or protocol.name)
    figure_legend(fig, markerscale=5)
    caption(
        fig,
        f"Points: every step of the iteration's training episodes, {seed_note(_seeds(paths))} "
        "pooled (no bands).",
    )
    return fig


def coverage_figure(coverage: pd.DataFrame, grid: dict, protocol) -> plt.Figure:
    """``coverage``: per agent and recorded iteration, the share of runs visiting each cell.

    ``coverage`` has a row per (agent, seed, iteration, cell) a run visited, ``grid`` the
    observation grid's bounds and cells per dimension (``reference.observation_grid``; two
    dimensions: MountainCar's position and velocity). A row of panels per agent, a column per
    recorded iteration (Figure 3d, from reference files).
    """
    low, high, cells = grid["low"], grid["high"], grid["cells"]
    if len(low) != 2:
        raise ValueError(f"coverage_figure draws 2-D observations; this grid has {len(low)}")
    agents = [a for a in protocol.agents if a in set(coverage["agent"])]
    agents += sorted(set(coverage["agent"]) - set(agents))
    iterations = protocol.metrics.trajectory_iterations
    fig, axes = plt.subplots(
        len(agents),
        len(iterations),
        figsize=(4.5 * len(iterations) + 1.5, 3.2 * len(agents) + 0.8),
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
    )
    for row, agent in enumerate(agents):
        runs = coverage[coverage["agent"] == agent]
        for ax, iteration in zip(axes[row], iterations, strict=True):
            share = np.zeros(cells * cells)
            np.add.at(share, runs.loc[runs["iteration"] == iteration, "cell"].to_numpy(), 1.0)
            image = ax.imshow(
                share.reshape(cells, cells).T / runs["seed"].nunique(),
                origin="lower",
                extent=(low[0], high[0], low[1], high[1]),
                aspect="auto",
                cmap="Blues",
                vmin=0,
                vmax=1,
            )
            ax.set_title(f"{agent}, iteration {iteration}")
            ax.grid(False)
        axes[row, 0].set_ylabel("velocity")
    for ax in axes[-1]:
        ax.set_xlabel("position")
    fig.colorbar(image, ax=axes, label="share of runs that visited the cell", shrink=0.8)
    fig.suptitle(protocol.description or protocol.name)
    caption(
        fig,
        f"Cells: a {cells} x {cells} grid over the observation space; "
        f"{seed_note(_seeds(coverage))} per agent.",
    )
    return fig


def rliable_figures(protocol, frame: pd.DataFrame, colours=None) -> dict[str, plt.Figure]:
    """Rliable's interval estimates and performance profile of the final windowed metric.

    Normalised with the task's default bounds where it has them (else raw, without the
    optimality gap); agents with fewer than 2 runs are left out, and nothing is drawn if no
    agent has 2.
    """
    bounds = normalization_bounds(protocol.env_id, protocol.env_kwargs)
    normalize = {protocol.name: bounds, protocol.env_id: bounds} if bounds is not None else False
    train = frame[frame["phase"] == "train"]
    window = protocol.metrics.window
    matrices = score_matrices([train], window, normalize=normalize)
    matrices = {agent: m for agent, m in matrices.items() if len(m) >= 2}
    if not matrices:
        return {}
    colours = colours or palette(matrices)
    final = f"final {metric_label(protocol.env_id, window)}"
    if bounds is not None:
        final = f"normalised {final}, [{bounds[0]:g}, {bounds[1]:g}] -> [0, 1]"
    title = f"{protocol.description or protocol.name}: final metric per agent"
    counts = seed_note({agent: len(m) for agent, m in matrices.items()})
    fig = interval_estimates(matrices, bounds is not None, final, colours=colours)
    height = fig.get_figheight()
    fig.suptitle(title, y=1 + 0.6 / height, fontsize="x-large")
    caption(
        fig,
        f"Bars: 95% stratified bootstrap CI over {counts} (ticks: the point estimates).",
        y=-1.1 / height,  # below rliable's x label
    ).set_fontsize("large")
    figures = {"interval-estimates": fig}
    scores = np.concatenate([m.ravel() for m in matrices.values()])
    low, high = scores.min(), scores.max()
    if bounds is not None:
        low, high = min(low, 0.0), max(high, 1.0)
    if low == high:
        low, high = low - 0.5, high + 0.5
    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    taus = np.linspace(low, high, 101)
    performance_profile(matrices, taus, f"{final} " + r"($\tau$)", ax=ax, colours=colours)
    fig.suptitle(title)
    figure_legend(fig)
    caption(fig, f"Bands: 95% stratified bootstrap CI over {counts} (lines: the fraction).")
    figures["performance-profile"] = fig
    return figures


def sensitivity_figure(frame: pd.DataFrame, protocol, label: str, axes) -> plt.Figure | None:
    """Figure 5 for one grid agent: each axis against the final metric, a line per other value.

    None for three or more axes (a figure of them would need a choice of slices).
    """
    if len(axes) not in (1, 2):
        return None
    points = {run.label: _point(run.config, axes) for run in protocol.runs() if run.agent == label}
    finals = final_by_run(frame, protocol.metrics.window)
    pairs = [(axes[0], None)] if len(axes) == 1 else [(axes[0], axes[1]), (axes[1], axes[0])]
    legend_width = 1.5 if len(axes) == 2 else 0.0  # one axis: a single, unlabelled line
    fig, panels = plt.subplots(
        1,
        len(pairs),
        figsize=(5.5 * len(pairs) + legend_width, 4.5),
        squeeze=False,
        layout="constrained",
    )
    for ax, (x, line), cmap in zip(panels[0], pairs, SENSITIVITY_CMAPS, strict=False):
        sensitivity(finals, points, x, line, ax=ax, cmap=cmap)
        ax.set_ylabel(f"final {metric_label(protocol.env_id, protocol.metrics.window)}")
    fig.suptitle(f"{protocol.description or protocol.name}: {label}, final metric per grid point")
    figure_legend(fig)
    counts = sorted({len(finals[run]) for run in points if run in finals}) or [0]
    n = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    caption(
        fig,
        f"Bands: 95% bootstrap CI over {n} seed{'' if counts == [1] else 's'} per grid point "
        "(points: the mean over seeds).",
    )
    return fig


def _point(config: dict, axes) -> dict:
    return {axis: config[axis] for axis in axes}

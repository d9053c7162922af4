"""The paper's figures from result DataFrames (seaborn style, Agg backend, PNG + PDF).

Every plot function takes a DataFrame (rliable's figures: score matrices) and ``ax=None`` and
returns the Axes (``interval_estimates``, whose panels rliable lays out, returns the Figure);
colours come from one palette keyed by agent label, so every figure agrees.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402

from eval_protocols.metrics import (  # noqa: E402
    aggregate_scores,
    final_scores,
    mean_with_ci,
    normalization_bounds,
    performance_profiles,
    score_matrices,
    state_visit_frequency,
    windowed_return,
)
from ge_envs.metrics import PAPER_METRICS  # noqa: E402

# Each DDPG variant shares the colour of the value learner its critic is.
ALGORITHM_COLOURS = {
    "ge": 0,
    "noisynet": 1,
    "dqn": 2,
    "bdqn": 3,
    "ge-categorical": 4,
    "c51": 5,
    "ddpg-ge": 0,
    "ddpg-noisynet": 1,
    "ddpg": 2,
}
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


def palette(labels) -> dict[str, tuple]:
    """One colour per agent label.

    A built-in algorithm's label keeps its colour in every figure; other labels take the next
    colours in sorted order. The grid points of one label (``ge__rho=-1.0``, ...) are shades of
    its colour, darkest first.
    """
    colours = sns.color_palette("colorblind", 10)
    points: dict[str, list[str]] = {}
    for label in sorted(labels):
        points.setdefault(label.split("__")[0], []).append(label)
    mapping, spare = {}, iter(range(len(ALGORITHM_COLOURS), 1000))
    for base, members in points.items():
        index = ALGORITHM_COLOURS.get(base)
        colour = colours[(next(spare) if index is None else index) % len(colours)]
        shades = sns.dark_palette(colour, len(members) + 1, reverse=True)[: len(members)]
        mapping.update(zip(members, [colour] if len(members) == 1 else shades, strict=True))
    return mapping


def metric_label(env_id: str, window: int) -> str:
    """The y label: the paper's metric of the task, windowed."""
    kind = PAPER_METRICS.get(env_id.split(":")[-1])
    return f"{METRIC_KIND_LABELS.get(kind, 'return')} (window {window})"


def curves(frame: pd.DataFrame, window: int, episodes_per_iteration: int, ax=None):
    """Windowed metric per iteration, mean across seeds with a 95% bootstrap CI band per agent.

    ``frame`` holds the rows of one phase; training rows are windowed over ``window`` episodes,
    eval rows are averaged per iteration. Figures 2a-c, 3a-c.
    """
    ax = ax or plt.gca()
    colours = palette(frame["agent"].unique())
    for agent, rows in frame.groupby("agent", sort=True):
        per_seed = []
        for _, run in rows.sort_values("episode").groupby("seed"):
            values = run["metric"].to_numpy()
            if run["phase"].iloc[0] == "train":
                values = windowed_return(values, window)
            per_seed.append(pd.Series(values).groupby(run["iteration"].to_numpy()).mean())
        table = pd.concat(per_seed, axis=1).dropna()
        mean, low, high = mean_with_ci(table.to_numpy().T)
        x = table.index.to_numpy() + 1
        ax.plot(x, mean, color=colours[agent], label=agent)
        ax.fill_between(x, low, high, color=colours[agent], alpha=0.2, linewidth=0)
    ax.set_xlabel(f"iteration ({episodes_per_iteration} episodes)")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    env_id = frame["env_id"].iloc[0]
    ax.set_ylabel(metric_label(env_id, window))
    ax.legend(frameon=False)
    return ax


def visit_frequency(visits: pd.DataFrame, episodes: int, ax=None):
    """Fraction of the first ``episodes`` training episodes that visited each state (Figure 2d).

    ``visits`` has columns agent, seed, episode, s1..sN (0/1). One line per agent, mean over
    seeds, with a 95% bootstrap CI band.
    """
    ax = ax or plt.gca()
    states = [c for c in visits.columns if c.startswith("s") and c[1:].isdigit()]
    colours = palette(visits["agent"].unique())
    for agent, rows in visits.groupby("agent", sort=True):
        per_seed = [
            state_visit_frequency(
                run.sort_values("episode")[states].to_numpy()[:episodes], episodes
            )[-1]
            for _, run in rows.groupby("seed")
        ]
        mean, low, high = mean_with_ci(np.stack(per_seed))
        x = np.arange(1, len(states) + 1)
        ax.plot(x, mean, color=colours[agent], label=agent)
        ax.fill_between(x, low, high, color=colours[agent], alpha=0.2, linewidth=0)
    ax.set_xlabel("state index")
    ax.set_ylabel(f"visit frequency (first {episodes} episodes)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(frameon=False)
    return ax


def trajectories(frame: pd.DataFrame, iteration: int, ax=None):
    """Observations visited during one iteration, one colour per agent (Figure 3d).

    ``frame`` has columns agent, seed, iteration, obs_0 (MountainCar: position), obs_1 (velocity).
    """
    ax = ax or plt.gca()
    colours = palette(frame["agent"].unique())
    rows = frame[frame["iteration"] == iteration]
    for agent, points in rows.groupby("agent", sort=True):
        ax.scatter(
            points["obs_0"], points["obs_1"], s=2, color=colours[agent], label=agent, alpha=0.5
        )
    ax.set_xlabel("position")
    ax.set_ylabel("velocity")
    ax.set_title(f"iteration {iteration + 1}")
    ax.legend(frameon=False, markerscale=5)
    return ax


def final_by_run(frame: pd.DataFrame, window: int) -> dict[str, np.ndarray]:
    """Each run label's final windowed training metric, one value per seed (Figure 5's points)."""
    train = frame[frame["phase"] == "train"]
    finals = {}
    for label, rows in train.groupby("agent", sort=True):
        per_seed = [r.sort_values("episode")["metric"].to_numpy() for _, r in rows.groupby("seed")]
        finals[label] = final_scores(np.stack(per_seed), window)
    return finals


def sensitivity(
    finals: dict[str, np.ndarray], points: dict[str, dict], x: str, line=None, ax=None
):
    """Final windowed metric against grid axis ``x``, one line per value of axis ``line``.

    ``points`` maps each run label to its grid point ({axis: value}); ``finals`` gives each
    label's per-seed final metrics. Mean over seeds with a 95% bootstrap CI band (Figure 5).
    A positive axis spanning more than a factor of 100 (sigma) is drawn on a log scale.
    """
    ax = ax or plt.gca()
    xs = sorted({p[x] for p in points.values()})
    lines = sorted({p[line] for p in points.values()}) if line else [None]
    colours = sns.color_palette("viridis", len(lines))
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
    if line is not None:
        ax.legend(frameon=False)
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
):
    """Rliable's interval-estimate figure: median, IQM, mean and optimality gap of each agent.

    ``matrices`` is {agent: (num_runs x num_tasks)}, as ``score_matrices`` gives it; each bar is
    a stratified bootstrap 95% CI, each tick the point estimate. Without ``normalized`` scores
    the optimality gap (the shortfall from 1) means nothing and is left out. Returns the Figure.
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
        colors=palette(agents),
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
        colors=palette(agents),
        xlabel=xlabel,
        ylabel=r"fraction of runs with score $> \tau$",
        labelsize="large",
        ticklabelsize="large",
        ax=ax,
    )
    ax.legend(frameon=False)
    return ax


def save(fig, path: Path) -> list[Path]:
    """Write ``fig`` as PNG and PDF next to each other; return both paths."""
    paths = [path.with_suffix(".png"), path.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, bbox_inches="tight", dpi=150)
    plt.close(fig)
    return paths


def plot_folder(folder: Path, protocol) -> list[Path]:
    """Write every figure of a results folder beside it; return the files written."""
    from eval_protocols.results import load_results, load_sidecars

    sns.set_theme(style="whitegrid")
    frame = load_results(folder)
    window, per_iteration = protocol.metrics.window, protocol.budget.episodes_per_iteration
    phases = [p for p in ("train", "eval") if (frame["phase"] == p).any()]
    fig, axes = plt.subplots(
        1, len(phases), figsize=(5.5 * len(phases), 4), squeeze=False, layout="constrained"
    )
    for ax, phase in zip(axes[0], phases, strict=True):
        curves(frame[frame["phase"] == phase], window, per_iteration, ax=ax)
        ax.set_title({"train": "training episodes", "eval": "greedy evaluation"}[phase])
    fig.suptitle(protocol.description or protocol.name)
    written = save(fig, folder / "curves")
    visits = load_sidecars(folder, "visits")
    if not visits.empty:
        fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
        visit_frequency(visits, per_iteration, ax=ax)
        written += save(fig, folder / "visits")
    paths = load_sidecars(folder, "trajectories")
    if not paths.empty:
        chosen = protocol.metrics.trajectory_iterations
        fig, axes = plt.subplots(
            1, len(chosen), figsize=(5 * len(chosen), 4), squeeze=False, layout="constrained"
        )
        for ax, iteration in zip(axes[0], chosen, strict=True):
            trajectories(paths, iteration, ax=ax)
        written += save(fig, folder / "trajectories")
    for label, axes_values in protocol.grid.items():
        written += _sensitivity_figure(folder, protocol, frame, label, list(axes_values))
    written += _rliable_figures(folder, protocol, frame)
    return written


def _rliable_figures(folder: Path, protocol, frame: pd.DataFrame) -> list[Path]:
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
        return []
    final = f"final {metric_label(protocol.env_id, window)}"
    if bounds is not None:
        final = f"normalised {final}, [{bounds[0]:g}, {bounds[1]:g}] -> [0, 1]"
    runs = sorted({len(m) for m in matrices.values()})
    counts = f"{runs[0]}" if len(runs) == 1 else f"{runs[0]}-{runs[-1]}"
    title = (
        f"{protocol.description or protocol.name}: {counts} runs per agent, "
        "stratified bootstrap 95% CIs"
    )
    fig = interval_estimates(matrices, bounds is not None, final)
    fig.suptitle(title, y=1 + 0.6 / fig.get_figheight(), fontsize="x-large")
    written = save(fig, folder / "interval-estimates")
    scores = np.concatenate([m.ravel() for m in matrices.values()])
    low, high = scores.min(), scores.max()
    if bounds is not None:
        low, high = min(low, 0.0), max(high, 1.0)
    if low == high:
        low, high = low - 0.5, high + 0.5
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    performance_profile(matrices, np.linspace(low, high, 101), f"{final} " + r"($\tau$)", ax=ax)
    ax.set_title(title, fontsize="medium")
    return written + save(fig, folder / "performance-profile")


def _sensitivity_figure(folder: Path, protocol, frame: pd.DataFrame, label: str, axes) -> list:
    """Figure 5 for one grid agent: each axis against the final metric, a line per other value."""
    if len(axes) not in (1, 2):
        return []  # a figure of three or more axes would need a choice of slices
    points = {run.label: _point(run.config, axes) for run in protocol.runs() if run.agent == label}
    finals = final_by_run(frame, protocol.metrics.window)
    pairs = [(axes[0], None)] if len(axes) == 1 else [(axes[0], axes[1]), (axes[1], axes[0])]
    fig, panels = plt.subplots(
        1, len(pairs), figsize=(5.5 * len(pairs), 4), squeeze=False, layout="constrained"
    )
    for ax, (x, line) in zip(panels[0], pairs, strict=True):
        sensitivity(finals, points, x, line, ax=ax)
        ax.set_ylabel(f"final {metric_label(protocol.env_id, protocol.metrics.window)}")
    seeds = len(protocol.seeds)
    fig.suptitle(
        f"{protocol.description or protocol.name}: {label}, final metric per grid point "
        f"(mean of {seeds} seeds, 95% bootstrap CI)"
    )
    return save(fig, folder / f"sensitivity-{label}")


def _point(config: dict, axes) -> dict:
    return {axis: config[axis] for axis in axes}

"""Metrics of the protocol: pure numpy functions of arrays, shapes in each docstring.

Aggregates across runs follow rliable (Agarwal et al. 2021): scores are arranged as a matrix of
size (num_runs x num_tasks) per agent, and interval estimates are stratified bootstrap CIs.
``score_matrices`` builds those matrices from results folders (or their DataFrames), the one
function here that reads files.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# A run "solves" a task when its windowed metric reaches this (10 for the chain; Gymnasium's
# reward thresholds, in the paper's metric, for the sparse tasks). CartPole's 475 is 95% of its
# 500-step limit, so a protocol's own max_episode_steps scales it (``solve_threshold``).
SOLVE_THRESHOLDS = {
    "ChainMDP-v0": 10.0,
    "SparseCartPole-v0": 475.0,
    "SparseMountainCar-v0": 0.9,
    "SparseAcrobot-v0": -100.0,
}
_THRESHOLD_PER_LIMIT = {"SparseCartPole-v0": 475.0 / 500}


def solve_threshold(protocol) -> float | None:
    """The windowed metric at which a run of ``protocol`` counts as solved (None: no threshold).

    The protocol's ``metrics.solve_threshold`` if it sets one; else the task's
    ``SOLVE_THRESHOLDS`` entry, which for Sparse CartPole is 95% of the episode limit (475 of
    500, or 190 with ``max_episode_steps: 200``).
    """
    if protocol.metrics.solve_threshold is not None:
        return protocol.metrics.solve_threshold
    from eval_protocols.horizons import horizon

    env_id = protocol.env_id.rpartition(":")[2]
    if env_id in _THRESHOLD_PER_LIMIT:
        return _THRESHOLD_PER_LIMIT[env_id] * horizon(protocol.env_id, protocol.env_kwargs)
    return SOLVE_THRESHOLDS.get(env_id)


def windowed_return(values: np.ndarray, window: int) -> np.ndarray:
    """Moving mean over the last ``window`` episodes (fewer at the start).

    Args:
        values: shape (E,), one value per episode (a return or the paper's metric).
        window: episodes per window, >= 1.

    Returns:
        Shape (E,): entry e is the mean of ``values[max(0, e - window + 1) : e + 1]``.
    """
    values = np.asarray(values, dtype=np.float64)
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(0, ends - window)
    return (cumulative[ends] - cumulative[starts]) / (ends - starts)


def per_iteration_mean(values: np.ndarray, episodes_per_iteration: int) -> np.ndarray:
    """Mean of each iteration's episodes: shape (E,) -> (E // episodes_per_iteration,)."""
    values = np.asarray(values, dtype=np.float64)
    iterations = len(values) // episodes_per_iteration
    return values[: iterations * episodes_per_iteration].reshape(iterations, -1).mean(axis=1)


def mean_with_ci(
    values: np.ndarray, confidence: float = 0.95, reps: int = 2000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean across runs with a percentile bootstrap CI (resampling runs).

    Args:
        values: shape (R, T): R runs (seeds), T points (iterations or episodes).
        confidence: coverage of the interval.
        reps: bootstrap resamples.
        seed: seed of the resampling, so reports are reproducible.

    Returns:
        (mean, low, high), each of shape (T,).
    """
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    samples = values[rng.integers(0, len(values), size=(reps, len(values)))].mean(axis=1)
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(samples, [tail, 100 - tail], axis=0)
    return values.mean(axis=0), low, high


def episodes_to_solve(values: np.ndarray, threshold: float, window: int) -> float:
    """First episode (from 0) whose full window's mean reaches ``threshold``; NaN if none.

    Only full windows count (episodes ``window - 1`` on), as "solved" is defined here: the mean
    of the last ``window`` episodes, so one lucky early episode does not solve a task.

    Args:
        values: shape (E,), one run's per-episode metric.
        threshold: the windowed value that counts as solved.
        window: episodes per window.
    """
    windowed = windowed_return(values, window)
    reached = np.flatnonzero(windowed >= threshold)
    reached = reached[reached >= min(window, len(windowed)) - 1]
    return float(reached[0]) if len(reached) else float("nan")


def state_visit_frequency(visits: np.ndarray, window: int) -> np.ndarray:
    """Moving average over episodes of c_i = 1 if state i was visited (Figure 2d).

    Args:
        visits: shape (E, N) of 0/1, episodes x states.
        window: episodes per window.

    Returns:
        Shape (E, N): the windowed frequency with which each state was visited.
    """
    visits = np.asarray(visits, dtype=np.float64)
    return np.stack([windowed_return(column, window) for column in visits.T], axis=1)


def visit_trajectories(
    iterations: np.ndarray, observations: np.ndarray, chosen: tuple[int, ...]
) -> dict[int, np.ndarray]:
    """The observations visited in each chosen iteration (Figure 3d).

    Args:
        iterations: shape (K,), the iteration of each recorded step.
        observations: shape (K, D), each step's observation (MountainCar: position, velocity).
        chosen: the iterations to return.

    Returns:
        {iteration: array of shape (K_i, D)} for every chosen iteration.
    """
    iterations, observations = np.asarray(iterations), np.asarray(observations)
    return {it: observations[iterations == it] for it in chosen}


COVERAGE_CELLS = 30
"""Cells per observation dimension of the grid on which visited observations are counted."""


def visited_cells(
    observations: np.ndarray, low: np.ndarray, high: np.ndarray, cells: int = COVERAGE_CELLS
) -> np.ndarray:
    """The cells of a grid over the box [low, high] that observations fall in (Figure 3d).

    The box is cut into ``cells`` equal intervals per dimension; a point on or beyond an edge
    counts in the edge's cell. How many cells a run's observations fall in measures how much
    of the state space it covered.

    Args:
        observations: shape (K, D).
        low: shape (D,), the box's lower bounds (an observation space's).
        high: shape (D,), its upper bounds.
        cells: intervals per dimension.

    Returns:
        The visited cells' flat indices (C-order over the D dimensions), sorted, each once.
    """
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    points = np.asarray(observations, dtype=np.float64).reshape(-1, len(low))
    index = np.floor((points - low) / (high - low) * cells).astype(np.int64).clip(0, cells - 1)
    return np.unique(np.ravel_multi_index(tuple(index.T), (cells,) * len(low)))


def final_scores(values: np.ndarray, window: int) -> np.ndarray:
    """Each run's mean over its last ``window`` episodes: shape (R, E) -> (R,)."""
    return np.asarray(values, dtype=np.float64)[:, -window:].mean(axis=1)


@contextlib.contextmanager
def _seeded_global_rng(seed: int) -> Iterator[None]:
    """Seed numpy's global RNG for the block and restore its state after it.

    rliable 1.2 draws its resampling indices from numpy's global RNG
    (``StratifiedBootstrap.update_indices``), whatever ``random_state`` says.
    """
    saved = np.random.get_state()
    try:
        np.random.seed(seed)
        yield
    finally:
        np.random.set_state(saved)


def _resampled(matrices: Sequence[np.ndarray], reps: int) -> list[np.ndarray]:
    """Stratified bootstrap resamples of (runs x tasks) matrices, (reps, runs, tasks), as rliable.

    Drawn as rliable draws them: for each resample in turn, each matrix's run indices per task
    from numpy's global RNG (``StratifiedBootstrap.update_indices``). Its
    ``np.random.choice(runs, shape)`` draws what ``np.random.randint(0, runs, shape)`` draws, at
    a fraction of the call's cost.
    """
    indices = [[] for _ in matrices]
    for _ in range(reps):
        for drawn, matrix in zip(indices, matrices, strict=True):
            drawn.append(np.random.randint(0, matrix.shape[0], size=matrix.shape))
    return [
        matrix[np.stack(drawn), np.arange(matrix.shape[1])]
        for drawn, matrix in zip(indices, matrices, strict=True)
    ]


def _percentile_interval(values: np.ndarray) -> np.ndarray:
    """The 95% percentile interval of bootstrap ``values`` (reps, k): shape (2, k), as arch's."""
    return np.percentile(values, [2.5, 97.5], axis=0)


def _interquartile_mean(x: np.ndarray) -> np.ndarray:
    """The mean of the middle half of the last axis: rliable's IQM.

    Computed as ``scipy.stats.trim_mean(x, 0.25)`` computes it, without importing scipy (its
    import alone cost ``ge-eval report`` a second).
    """
    count = x.shape[-1]
    low = int(0.25 * count)
    middle = np.partition(x, (low, count - low - 1), axis=-1)[..., low : count - low]
    return middle.mean(axis=-1)


def _aggregates(x: np.ndarray) -> np.ndarray:
    """IQM, mean, median and optimality gap (gamma 1), as rliable: (..., runs, tasks) -> (..., 4).

    Computed as rliable's ``aggregate_*`` functions compute them, for a stack of matrices.
    """
    flat = x.reshape(*x.shape[:-2], -1)
    task_means = x.mean(axis=-2)
    return np.stack(
        [
            _interquartile_mean(flat),
            task_means.mean(axis=-1),
            np.median(task_means, axis=-1),
            1.0 - np.minimum(flat, 1.0).mean(axis=-1),
        ],
        axis=-1,
    )


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y), as rliable: (..., runs_x, tasks) and (..., runs_y, tasks) -> (...).

    Per task the Mann-Whitney U over the runs (ties count a half), averaged over the tasks.
    """
    pairs = x[..., :, None, :] - y[..., None, :, :]
    per_task = (pairs > 0).mean(axis=(-3, -2)) + 0.5 * (pairs == 0).mean(axis=(-3, -2))
    return per_task.mean(axis=-1)


def aggregate_scores(
    score_matrices: Mapping[str, np.ndarray], reps: int = 2000, seed: int = 0
) -> dict[str, dict[str, tuple[float, float, float]]]:
    """IQM, mean, median and optimality gap with stratified bootstrap 95% CIs, as rliable.

    The statistics, resamples and percentile intervals of rliable's ``get_interval_estimates``
    (the same numbers for the same seed), computed over all resamples at once.

    Args:
        score_matrices: {agent: matrix of size (num_runs x num_tasks)}. Normalize scores
            across tasks yourself before aggregating several tasks (1 = optimal): the
            optimality gap is the shortfall from 1, and is meaningless for raw scores.
        reps: bootstrap resamples.
        seed: seed of the resampling.

    Returns:
        {agent: {"iqm" | "mean" | "median" | "optimality_gap": (point, low, high)}}.
    """
    names = ("iqm", "mean", "median", "optimality_gap")
    results = {}
    with _seeded_global_rng(seed):
        for agent, matrix in score_matrices.items():
            matrix = np.asarray(matrix, dtype=np.float64)
            point = _aggregates(matrix)
            (resamples,) = _resampled([matrix], reps)
            interval = _percentile_interval(_aggregates(resamples))
            results[agent] = {
                name: (float(point[k]), float(interval[0, k]), float(interval[1, k]))
                for k, name in enumerate(names)
            }
    return results


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """P(X > Y) of agent X over agent Y with a stratified bootstrap 95% CI, as rliable.

    X and Y are resampled independently (rliable's ``StratifiedIndependentBootstrap``), with
    its statistic, resamples and percentile interval for the same seed.

    Args:
        x: agent X's score matrix of size (num_runs x num_tasks).
        y: agent Y's, on the same tasks.
        reps: bootstrap resamples.
        seed: seed of the resampling.

    Returns:
        (point, low, high).
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    with _seeded_global_rng(seed):
        resampled_x, resampled_y = _resampled([x, y], reps)
    values = _improvement(resampled_x, resampled_y)[:, None]
    low, high = _percentile_interval(values)[:, 0]
    return float(_improvement(x, y)), float(low), float(high)


def performance_profiles(
    score_matrices: Mapping[str, np.ndarray], taus: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Score distributions with stratified bootstrap 95% CIs, as rliable's performance profiles.

    rliable's ``create_performance_profile`` (run score distributions, percentile intervals),
    the same numbers for the same seed, computed over all resamples at once.

    Args:
        score_matrices: {agent: matrix of size (num_runs x num_tasks)}.
        taus: shape (K,), the thresholds.
        reps: bootstrap resamples.
        seed: seed of the resampling.

    Returns:
        ({agent: shape (K,), the fraction of runs (of all tasks) scoring above each tau},
        {agent: shape (2, K), the lower and upper bounds of its 95% CI}).
    """
    taus = np.asarray(taus, dtype=np.float64)
    profiles, intervals = {}, {}
    with _seeded_global_rng(seed):
        for agent, matrix in score_matrices.items():
            matrix = np.asarray(matrix, dtype=np.float64)
            (resamples,) = _resampled([matrix], reps)
            profiles[agent] = _score_distribution(matrix, taus)
            intervals[agent] = _percentile_interval(_score_distribution(resamples, taus))
    return profiles, intervals


def _score_distribution(x: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The score distribution, as rliable: (..., runs, tasks) -> (..., K).

    The fraction of the runs (of all tasks) scoring above each of the K taus.
    """
    flat = x.reshape(*x.shape[:-2], -1)
    return (flat[..., None, :] > taus[:, None]).mean(axis=-1)


# Min-max bounds of the paper's metric per task for ``score_matrices(..., normalize=True)``:
# the metric's floor maps to 0, its ceiling to 1. ``T`` is the task's time limit (its
# registration's, or ``max_episode_steps`` in the protocol's env kwargs).
# - ChainMDP-v0, the return: [0, 11]; 0 reaches neither end, 11 is the optimal return (n - 2
#   moves right, then 11 steps in sN, whatever n); always moving left returns (n + 8) / 1000.
# - SparseCartPole-v0 and the sparse pendulums, the episode length: [0, T]; T keeps the pole up
#   for the whole time limit (500 on CartPole, 1000 on the pendulums).
# - SparseMountainCar-v0, goal reached: [0, 1].
# - SparseAcrobot-v0, minus the length: [-T, 0] (-500, the time limit without reaching the line,
#   maps to 0; the normalised score is 1 - length / T, so no episode reaches 1).
# Other tasks (the dense pendulums' return, the bandit) have no default: pass bounds.
NORMALIZATION_BOUNDS: dict[str, Callable[[int], tuple[float, float]]] = {
    "ChainMDP-v0": lambda limit: (0.0, 11.0),
    "SparseCartPole-v0": lambda limit: (0.0, float(limit)),
    "SparseInvertedPendulum-v0": lambda limit: (0.0, float(limit)),
    "SparseInvertedDoublePendulum-v0": lambda limit: (0.0, float(limit)),
    "SparseMountainCar-v0": lambda limit: (0.0, 1.0),
    "SparseAcrobot-v0": lambda limit: (-float(limit), 0.0),
}
_TIME_LIMITED = {
    "SparseCartPole-v0",
    "SparseInvertedPendulum-v0",
    "SparseInvertedDoublePendulum-v0",
    "SparseAcrobot-v0",
}


def normalization_bounds(
    env_id: str, env_kwargs: Mapping[str, Any] | None = None
) -> tuple[float, float] | None:
    """The default (low, high) of a task's paper metric (``NORMALIZATION_BOUNDS``), or None.

    Args:
        env_id: the registered ID, e.g. ``"SparseAcrobot-v0"``.
        env_kwargs: the protocol's env kwargs; ``max_episode_steps`` there sets the time limit.

    Example:
        >>> normalization_bounds("SparseAcrobot-v0", {"max_episode_steps": 60})
        (-60.0, 0.0)
    """
    name = env_id.split(":")[-1]
    if name not in NORMALIZATION_BOUNDS:
        return None
    limit = 0
    if name in _TIME_LIMITED:
        from eval_protocols.horizons import horizon  # gymnasium, only where needed

        limit = horizon(env_id, dict(env_kwargs or {}))
    return NORMALIZATION_BOUNDS[name](limit)


def min_max_normalize(scores: np.ndarray, low: float, high: float) -> np.ndarray:
    """``(scores - low) / (high - low)``, any shape; ``high`` must exceed ``low``."""
    if not high > low:
        raise ValueError(f"normalisation bounds must have high > low, got ({low}, {high})")
    return (np.asarray(scores, dtype=np.float64) - low) / (high - low)


@dataclass
class _Task:
    """One task's final scores: {agent: shape (runs,)}, in seed order."""

    name: str
    env_id: str | None
    env_kwargs: dict[str, Any]
    scores: dict[str, np.ndarray]


def results_folders(path: Path) -> list[Path]:
    """A protocol's results folder, or the protocol folders of an ``--out`` folder, sorted."""
    if (path / "protocol.yaml").is_file() or (path / "runs").is_dir():
        return [path]
    folders = sorted(p.parent for p in path.glob("*/protocol.yaml"))
    if not folders:
        raise FileNotFoundError(
            f"{path}: not a results folder (no protocol.yaml or runs/) and no "
            "<protocol>/protocol.yaml under it"
        )
    return folders


def final_by_run(frame, window: int) -> dict[str, np.ndarray]:
    """Each agent label's final windowed training metric, shape (runs,), runs in seed order.

    A run's final metric is the mean of its last ``window`` training episodes' ``metric``
    (``final_scores``); this is the one computation behind the report, the plots, the score
    matrices and tuning's choice. ``frame`` holds results rows (eval rows are left out).
    """
    train = frame[frame["phase"] == "train"] if "phase" in frame.columns else frame
    return {
        str(agent): np.array(
            [
                final_scores(run.sort_values("episode")["metric"].to_numpy()[None, :], window)[0]
                for _, run in rows.groupby("seed", sort=True)
            ]
        )
        for agent, rows in train.groupby("agent", sort=True)
    }


def _frame_task(frame, window: int | None, index: int, name: str | None = None) -> _Task:
    if window is None:
        raise ValueError(f"task {index}: a DataFrame has no protocol, so pass window=")
    if name is None:
        names = frame["protocol"].unique() if "protocol" in frame.columns else []
        name = str(names[0]) if len(names) == 1 else f"task {index}"
    env_ids = frame["env_id"].unique() if "env_id" in frame.columns else []
    env_id = str(env_ids[0]) if len(env_ids) == 1 else None
    return _Task(name, env_id, {}, final_by_run(frame, window))


def _folder_task(folder: Path, window: int | None, index: int) -> _Task:
    from eval_protocols.results import load_results

    frame = load_results(folder)
    if not (folder / "protocol.yaml").is_file():
        if window is None:
            raise ValueError(f"{folder}: no protocol.yaml, so pass window=")
        return _frame_task(frame, window, index, name=folder.name)
    from eval_protocols import spec

    protocol = spec.load_results_protocol(folder)
    scores = final_by_run(frame, protocol.metrics.window if window is None else window)
    return _Task(protocol.name, protocol.env_id, dict(protocol.env_kwargs), scores)


def _tasks(results, window: int | None) -> list[_Task]:
    import pandas as pd

    if isinstance(results, (str, os.PathLike, pd.DataFrame)):
        results = [results]
    items: list = []
    for item in results:
        items += results_folders(Path(item)) if isinstance(item, (str, os.PathLike)) else [item]
    return [
        _folder_task(item, window, i) if isinstance(item, Path) else _frame_task(item, window, i)
        for i, item in enumerate(items)
    ]


def _check_runs(tasks: list[_Task], same_runs: bool) -> list[str]:
    """The agents, sorted; one line naming the agent and task when a matrix would be ragged."""
    agents = sorted({agent for task in tasks for agent in task.scores})
    for agent in agents:
        present = [task for task in tasks if agent in task.scores]
        for task in tasks:
            if agent not in task.scores:
                others = ", ".join(repr(t.name) for t in present)
                raise ValueError(
                    f"agent {agent!r} has no runs on task {task.name!r} (it has runs on "
                    f"{others}); every agent needs runs on every task"
                )
        first = present[0]
        for task in present[1:]:
            n, m = len(first.scores[agent]), len(task.scores[agent])
            if n != m:
                raise ValueError(
                    f"agent {agent!r} has {n} runs on task {first.name!r} but {m} on task "
                    f"{task.name!r}; an agent needs the same number of runs on every task"
                )
    if same_runs:
        for task in tasks:
            counts = {agent: len(scores) for agent, scores in task.scores.items()}
            low, high = min(counts, key=counts.get), max(counts, key=counts.get)
            if counts[low] != counts[high]:
                raise ValueError(
                    f"task {task.name!r}: agent {high!r} has {counts[high]} runs but agent "
                    f"{low!r} has {counts[low]}; same_runs=True needs equal counts"
                )
    return agents


def _task_bounds(task: _Task, normalize) -> tuple[float, float]:
    if isinstance(normalize, Mapping):
        for key in (task.name, task.env_id):
            if key is not None and key in normalize:
                low, high = normalize[key]
                return float(low), float(high)
    bounds = None if task.env_id is None else normalization_bounds(task.env_id, task.env_kwargs)
    if bounds is None:
        raise ValueError(
            f"task {task.name!r} (env {task.env_id}): no default normalisation bounds; pass "
            f"normalize={{{task.name!r}: (low, high)}}"
        )
    return bounds


def score_matrices(
    results,
    window: int | None = None,
    *,
    normalize: bool | Mapping[str, tuple[float, float]] = False,
    same_runs: bool = False,
) -> dict[str, np.ndarray]:
    """The (num_runs x num_tasks) matrices rliable expects: final windowed training metric.

    Args:
        results: the tasks, one column each, in order: a results folder ``OUT/<protocol>``
            (str or Path), an ``OUT`` folder (each ``OUT/<protocol>`` in it, sorted by name),
            a results DataFrame (one task's rows, as ``load_results`` gives them), or a
            sequence of these.
        window: episodes in the final window; by default each folder's ``metrics.window``
            (required for a DataFrame).
        normalize: False for the raw metric; True to min-max normalise each task with
            ``NORMALIZATION_BOUNDS`` (``(x - low) / (high - low)``); or {task: (low, high)},
            a task named by its protocol name or env ID, the others taking the defaults. A
            DataFrame has no env kwargs, so a time-limited task takes its registered limit.
        same_runs: also require every agent to have as many runs as every other on each task
            (to pair runs by seed order).

    Returns:
        {agent: matrix of size (num_runs x num_tasks)}, agents sorted, runs in seed order.

    Raises:
        ValueError: one line naming the agent and task when an agent has no runs on a task or
            a different number of runs on two tasks (or, with ``same_runs``, than another agent).
        FileNotFoundError: a folder without results.
    """
    tasks = _tasks(results, window)
    agents = _check_runs(tasks, same_runs)
    if normalize is True or isinstance(normalize, Mapping):
        for task in tasks:
            low, high = _task_bounds(task, normalize)
            if not high > low:
                raise ValueError(
                    f"task {task.name!r}: normalisation bounds must have high > low, "
                    f"got ({low}, {high})"
                )
            task.scores = {a: min_max_normalize(s, low, high) for a, s in task.scores.items()}
    return {agent: np.stack([task.scores[agent] for task in tasks], axis=1) for agent in agents}

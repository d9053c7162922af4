"""Metrics of the protocol: pure numpy functions of arrays, shapes in each docstring.

Aggregates across runs follow rliable (Agarwal et al. 2021): scores are arranged as a matrix of
size (num_runs x num_tasks) per agent, and interval estimates are stratified bootstrap CIs.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np

# A run "solves" a task when its windowed metric reaches this (10 for the chain; Gymnasium's
# reward thresholds, in the paper's metric, for the sparse tasks).
SOLVE_THRESHOLDS = {
    "ChainMDP-v0": 10.0,
    "SparseCartPole-v0": 475.0,
    "SparseMountainCar-v0": 0.9,
    "SparseAcrobot-v0": -100.0,
}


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


def final_scores(values: np.ndarray, window: int) -> np.ndarray:
    """Each run's mean over its last ``window`` episodes: shape (R, E) -> (R,)."""
    return np.asarray(values, dtype=np.float64)[:, -window:].mean(axis=1)


def _rliable_estimates(scores, func, reps: int, seed: int):
    """Rliable's stratified bootstrap, reproducible.

    rliable 1.2 draws its resampling indices from numpy's global RNG
    (``StratifiedBootstrap.update_indices``), whatever ``random_state`` says, so the global
    state is seeded for the call and restored after it.
    """
    from rliable import library as rly

    saved = np.random.get_state()
    try:
        np.random.seed(seed)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
            state = np.random.RandomState(seed)
            return rly.get_interval_estimates(scores, func, reps=reps, random_state=state)
    finally:
        np.random.set_state(saved)


def aggregate_scores(
    score_matrices: Mapping[str, np.ndarray], reps: int = 2000, seed: int = 0
) -> dict[str, dict[str, tuple[float, float, float]]]:
    """IQM, mean, median and optimality gap with stratified bootstrap 95% CIs (rliable).

    Args:
        score_matrices: {agent: matrix of size (num_runs x num_tasks)}. Normalize scores
            across tasks yourself before aggregating several tasks (1 = optimal): the
            optimality gap is the shortfall from 1, and is meaningless for raw scores.
        reps: bootstrap resamples.
        seed: seed of the resampling.

    Returns:
        {agent: {"iqm" | "mean" | "median" | "optimality_gap": (point, low, high)}}.
    """
    from rliable import metrics

    def aggregates(x: np.ndarray) -> np.ndarray:
        return np.array(
            [
                metrics.aggregate_iqm(x),
                metrics.aggregate_mean(x),
                metrics.aggregate_median(x),
                metrics.aggregate_optimality_gap(x, 1.0),
            ]
        )

    points, intervals = _rliable_estimates(dict(score_matrices), aggregates, reps, seed)
    names = ("iqm", "mean", "median", "optimality_gap")
    return {
        agent: {
            name: (
                float(points[agent][k]),
                float(intervals[agent][0, k]),
                float(intervals[agent][1, k]),
            )
            for k, name in enumerate(names)
        }
        for agent in score_matrices
    }


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """P(X > Y) of agent X over agent Y with a stratified bootstrap 95% CI (rliable).

    Args:
        x: agent X's score matrix of size (num_runs x num_tasks).
        y: agent Y's, on the same tasks.
        reps: bootstrap resamples.
        seed: seed of the resampling.

    Returns:
        (point, low, high).
    """
    from rliable import metrics

    points, intervals = _rliable_estimates(
        {"pair": (x, y)}, metrics.probability_of_improvement, reps, seed
    )
    low, high = np.ravel(intervals["pair"])
    return float(np.ravel(points["pair"])[0]), float(low), float(high)

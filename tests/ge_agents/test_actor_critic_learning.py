"""DDPG learns InvertedPendulum; DDPG with a GE critic makes progress on its sparse version."""

import numpy as np
import pytest

from tests.ge_agents.helpers import train_seeds

SEEDS = [0, 1]
BALANCED, MAX_STEPS = 500, 50_000  # ddpg: a 10-episode mean return of 500 within 50k steps
SPARSE_STEPS = 6_000  # ddpg-ge's budget on the sparse task


def best_mean(returns: list[float], width: int = 10) -> float:
    """The best mean of ``width`` consecutive episodes (-inf before there are that many)."""
    if len(returns) < width:
        return -np.inf
    sums = np.convolve(np.asarray(returns, dtype=float), np.ones(width), mode="valid")
    return float(sums.max() / width)


def lengths_and_returns(algorithm: str, env_id: str) -> dict[int, list[tuple[int, float]]]:
    """Each seed's (length, return) per training episode.

    ``ddpg`` trains until both seeds balanced (a 10-episode mean of ``BALANCED``) or
    ``MAX_STEPS``; ``ddpg-ge`` for ``SPARSE_STEPS``.
    """

    checked = {"episodes": 0, "balanced": False}

    def balanced(runs) -> bool:
        episodes = sum(len(r.train) for r in runs.values())
        if episodes != checked["episodes"]:  # the answer changes only when an episode ends
            returns = [[e.episode_return for e in r.train] for r in runs.values()]
            checked["episodes"] = episodes
            checked["balanced"] = all(best_mean(r) >= BALANCED for r in returns)
        return checked["balanced"]

    def stop(agent, runs) -> bool:
        if algorithm == "ddpg":
            return agent.env_steps >= MAX_STEPS or balanced(runs)
        return agent.env_steps >= SPARSE_STEPS

    runs = train_seeds(algorithm, env_id, SEEDS, 10**6, stop=stop, flush_denormals=True)
    return {seed: [(e.length, e.episode_return) for e in r.train] for seed, r in runs.items()}


@pytest.fixture(scope="module")
def runs():
    """(algorithm, env ID) -> each seed's episodes; one training after the other."""
    jobs = [("ddpg", "InvertedPendulum-v5"), ("ddpg-ge", "SparseInvertedPendulum-v0")]
    return {job: lengths_and_returns(*job) for job in jobs}


@pytest.mark.slow
def test_ddpg_balances_inverted_pendulum_within_50k_steps_for_both_seeds(runs):
    # Measured when written: a 10-episode mean of 500 first after 20,665 and 16,727 steps.
    for seed, episodes in runs[("ddpg", "InvertedPendulum-v5")].items():
        best = best_mean([r for _, r in episodes])
        assert best >= BALANCED, (seed, best)


@pytest.mark.slow
def test_ddpg_ge_makes_progress_on_sparse_inverted_pendulum_within_6k_steps(runs):
    # Measured on an AVX2 AMD EPYC: mean length of the first 20 episodes 9.45 and 20.65, of the
    # last 20 within 6k steps 82.8 and 99.85 (within 8k: 75.3 and 106.65; 15k: 153.25 and 347.95).
    for seed, episodes in runs[("ddpg-ge", "SparseInvertedPendulum-v0")].items():
        lengths = np.array([n for n, _ in episodes])
        first, last = lengths[:20].mean(), lengths[-20:].mean()
        assert last >= 3 * first, (seed, first, last)

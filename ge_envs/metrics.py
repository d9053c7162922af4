"""The quantity the paper plots for each task (the ``metric`` column of results)."""

from __future__ import annotations

# Figures 3a-c: episode length on CartPole, goal reached on MountainCar, minus the length on
# Acrobot; Figure 4c-d: episode length on the sparse pendulums; the return everywhere else (the
# chain's Figure 2 and the dense pendulums' Figure 4a-b plot the return).
PAPER_METRICS = {
    "SparseCartPole-v0": "length",
    "SparseMountainCar-v0": "goal_reached",
    "SparseAcrobot-v0": "minus_length",
    "SparseInvertedPendulum-v0": "length",
    "SparseInvertedDoublePendulum-v0": "length",
}


def paper_metric(env_id: str, episode_return: float, length: int, terminated: bool) -> float:
    """Return the paper's plotted metric of one finished episode of ``env_id``.

    Args:
        env_id: the registered ID, e.g. ``"SparseMountainCar-v0"``.
        episode_return: the undiscounted sum of the episode's rewards.
        length: the number of steps of the episode.
        terminated: whether its last step had ``terminated=True`` (MountainCar: goal reached).
    """
    kind = PAPER_METRICS.get(env_id.split(":")[-1], "return")
    if kind == "length":
        return float(length)
    if kind == "goal_reached":
        return float(terminated)
    if kind == "minus_length":
        return -float(length)
    return float(episode_return)

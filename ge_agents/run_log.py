"""What a run records about itself: its training log, TensorBoard scalars, package versions.

The training log is one row per iteration (or per ``LOG_EVERY`` episodes in ``ge-train``): the
mean loss and mean |Q| since the last row, the mean weight std per layer for Gaussian q, and
env steps per second. TensorBoard is optional (``pip install tensorboard``); its scalars are
the same numbers, for users who watch runs that way.
"""

from __future__ import annotations

import csv
import io
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

VERSIONED_PACKAGES = ("ge-exploration", "gymnasium", "numpy", "torch", "mujoco")


def package_versions() -> dict[str, str]:
    """Python's and the main packages' versions, for a run's records."""
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def steps_per_second(env_steps: int, wall_s: float, last: tuple[int, float]) -> float | str:
    """Env steps per second since ``last`` = (env steps, wall_s) of the previous log row.

    Each seed's steps (a lockstep batch runs S times as many); "" if no time has passed.
    """
    last_steps, last_wall = last
    elapsed = wall_s - last_wall
    return round((env_steps - last_steps) / elapsed, 1) if elapsed > 0 else ""


def check_tensorboard(flag: str = "--tensorboard") -> None:
    """Raise ``ValueError`` naming ``flag`` unless TensorBoard's writer can be imported."""
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError as error:
        raise ValueError(
            f"{flag} needs the tensorboard package: pip install tensorboard"
        ) from error


class ScalarWriter:
    """TensorBoard scalars of one run, in ``folder``: ``add(tag_prefix, values, step)``."""

    def __init__(self, folder: Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(folder))

    def add(self, prefix: str, values: dict[str, Any], step: int) -> None:
        """Write every finite number of ``values`` as ``prefix/key`` at ``step``."""
        for key, value in values.items():
            if isinstance(value, int | float) and value == value:  # skip NaN and text
                self.writer.add_scalar(f"{prefix}/{key}", float(value), step)

    def close(self) -> None:
        """Flush the events to disk."""
        self.writer.close()


class IterationLog:
    """The training log of S seeds trained together, as ``ge-train`` and ``ge-eval`` write it.

    A row per seed at the end of every iteration of ``episodes_per_iteration`` training
    episodes, and after its last of ``episodes``: ``iteration`` and ``episode`` (the iteration's
    last training episode, both numbered as in the results rows), ``env_steps``,
    ``env_steps_per_s`` (the seed's own steps since the last row; a lockstep batch runs S times
    as many), then the learner's ``diagnostics`` since the last row: the mean loss, the mean
    |Q| and the mean weight std of each layer of a Gaussian q. Without ``record_speed`` the
    speed is blank, so that a rerun writes the same bytes.
    """

    def __init__(
        self,
        agent,
        count: int,
        episodes: int,
        episodes_per_iteration: int,
        record_speed: bool = True,
    ):
        self.agent, self.episodes, self.per_iteration = agent, episodes, episodes_per_iteration
        self.record_speed = record_speed
        self.entries: dict[int, list[dict[str, Any]]] = {i: [] for i in range(count)}
        self.last = {i: (0, 0.0) for i in range(count)}  # (env steps, wall_s) of the last row

    def record(self, index: int, episode) -> dict[str, Any] | None:
        """Log seed ``index``'s finished training episode; the row it adds, if it ends one."""
        done = episode.episode + 1
        if done % self.per_iteration and done != self.episodes:
            return None
        steps = episode.env_steps
        speed = steps_per_second(steps, episode.wall_s, self.last[index])
        entry = {
            "iteration": episode.episode // self.per_iteration,
            "episode": episode.episode,
            "env_steps": steps,
            "env_steps_per_s": speed if self.record_speed else "",
            **self.agent.diagnostics(index),
        }
        self.entries[index].append(entry)
        self.last[index] = steps, episode.wall_s
        return entry

    def csv(self, index: int) -> str | None:
        """Seed ``index``'s rows as CSV text (None before its first row)."""
        rows = self.entries[index]
        if not rows:
            return None
        text = io.StringIO()
        columns = list(dict.fromkeys(key for row in rows for key in row))  # an outside
        # agent's update() may return a key first in a later row: its column is blank before
        writer = csv.DictWriter(text, fieldnames=columns, restval="", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return text.getvalue()

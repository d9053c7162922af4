"""What a run records about itself: its training log, TensorBoard scalars, package versions.

The training log is one row per iteration (or per ``LOG_EVERY`` episodes in ``ge-train``): the
mean loss and mean |Q| since the last row, the mean weight std per layer for Gaussian q, and
env steps per second. TensorBoard is optional (``pip install tensorboard``); its scalars are
the same numbers, for users who watch runs that way.
"""

from __future__ import annotations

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


def write_training_log(path: Path, entries: list[dict[str, Any]]) -> None:
    """Write training log entries (dicts with the same keys) as a CSV, atomically."""
    import csv

    from ge_agents.training import write_atomic

    def write(f) -> None:
        writer = csv.DictWriter(f, fieldnames=list(entries[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(entries)

    write_atomic(path, write)

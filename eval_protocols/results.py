"""The fixed result schema and the files of a results folder.

``OUT/<protocol>/protocol.yaml`` is the resolved protocol; ``OUT/<protocol>/runs/<label>/`` holds
one ``seed-<seed>.csv`` per run, one row per episode, with exactly ``RESULT_COLUMNS``:

- ``protocol, env_id, agent, algorithm, seed``: which run (``agent`` is the label, with
  ``__<grid point>`` for a grid run);
- ``episode``: the training episode, from 0; ``iteration``: ``episode // episodes_per_iteration``;
- ``return``: the undiscounted return; ``metric``: the paper's plotted quantity
  (``ge_envs.paper_metric``: the return for the chain, the length for Sparse CartPole, 1/0 goal
  reached for Sparse MountainCar, minus the length for Sparse Acrobot, else the return);
- ``length``: steps; ``env_steps``: training steps of the run so far;
- ``wall_s``: seconds since the run started, empty unless ``--record-wall-time`` (wall time
  would make result files differ between identical runs; the summary JSON has the total);
- ``phase``: ``train``, or ``eval`` for the greedy episodes after an iteration, which carry the
  iteration's last training episode number and do not count toward the budget.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from ge_agents.training import RESULT_COLUMNS, write_atomic, write_results_csv

__all__ = [
    "RESULT_COLUMNS",
    "csv_text",
    "load_results",
    "load_summaries",
    "results_text",
    "run_dir",
    "write_results",
]

write_results = write_results_csv


def run_dir(out: Path, protocol, run) -> Path:
    """``OUT/<protocol>/runs/<label>`` (``OUT/<protocol>/tuning/runs/<label>`` when tuning)."""
    return Path(out) / protocol.folder / "runs" / run.label


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    write_atomic(path, lambda f: f.write(text))


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A header and rows as CSV text, the bytes ``write_csv_atomic`` writes."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue()


def results_text(rows: Sequence[dict[str, Any]]) -> str:
    """Result rows as the CSV text ``write_results`` writes (exactly ``RESULT_COLUMNS``)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=RESULT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_csv_atomic(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Write a header and rows as CSV, atomically."""
    write_text_atomic(path, csv_text(header, rows))


def load_results(folder: Path) -> pd.DataFrame:
    """Every run's rows of a results folder ``OUT/<protocol>`` as one DataFrame."""
    paths = sorted(Path(folder).glob("runs/*/seed-*[0-9].csv"))
    if not paths:
        raise FileNotFoundError(f"{folder}: no result files under runs/*/seed-*.csv")
    frame = pd.concat([pd.read_csv(p) for p in paths], ignore_index=True)
    return frame[list(RESULT_COLUMNS)]


def load_summaries(folder: Path) -> dict[tuple[str, int], dict]:
    """(label, seed) -> the run's summary ``seed-<s>.json``, for every run of a results folder."""
    return {
        (path.parent.name, int(path.stem.removeprefix("seed-"))): json.loads(path.read_text())
        for path in Path(folder).glob("runs/*/seed-*[0-9].json")
    }


def state_columns(visits: pd.DataFrame) -> list[str]:
    """The state columns ``s1``..``sN`` of a visits frame (``load_sidecars(folder, "visits")``)."""
    return [c for c in visits.columns if c.startswith("s") and c[1:].isdigit()]


def load_sidecars(folder: Path, kind: str) -> pd.DataFrame:
    """Each run's ``seed-<s>.<kind>.csv`` (visits, trajectories, training), with agent and seed."""
    frames = []
    for path in sorted(Path(folder).glob(f"runs/*/seed-*.{kind}.csv")):
        frame = pd.read_csv(path)
        frame.insert(0, "agent", path.parent.name)
        frame.insert(1, "seed", int(path.name.split(".")[0].removeprefix("seed-")))
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

"""Reference results: one compact file per agent of a results folder, shipped for built-ins.

``ge-eval reference DIR/<protocol>`` writes ``<out>/<protocol>/<label>.json.gz`` per agent label:
what the report, the plots and the aggregate scores read of that agent's runs, and no more; for a
tuned protocol, the same of its tuning sweep's runs in ``<out>/<protocol>/tuning/``, one file per
grid point (``<label>__<point>.json.gz``).

- ``task``, ``budget``, ``window``, ``seeds``, ``seed_schedule``: what the runs ran under, which
  a comparison must match;
- ``runs``: per seed, its summary (algorithm, the config as it ran, the derived seeds,
  ``initial_greedy_reaches``, the lockstep batch it trained in and that batch's wall time,
  library versions) and its episodes as columns: each training episode's metric and env steps
  (episode ``e`` of iteration ``e // episodes_per_iteration``), and each greedy episode's
  training-episode number, metric and env steps; for a protocol that records state visits,
  ``visits`` too: per training episode of the visits file, the states it visited (1 to N);
  ``final_log``: the last row of its training log's ``dead_units_<l>`` (hidden layer l's share
  of units no recent state activates) and, for a q with widths (GE, NoisyNet),
  ``sigma_theta_<l>`` (the mean std of layer l's weights and biases) and ``sigma_theta_max``;
  for a protocol that records trajectories, ``coverage``: per recorded iteration, the cells of
  a grid over the observation space (``coverage_grid``: its bounds and cells per dimension)
  that the iteration's observations fell in.

Return and length are left out: every figure and table reads the paper's metric. A file of a
600-episode Figure 2 agent, 20 seeds, is 5-12 kB.

``ge-eval report DIR --reference NAME`` and ``ge-eval plot DIR --reference NAME`` put the agents
of ``NAME`` (a built-in protocol whose reference files ship with the package, or a folder of
such files) beside the folder's own, after checking that both ran the same experiment.
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from eval_protocols.metrics import COVERAGE_CELLS, visited_cells
from eval_protocols.results import (
    RESULT_COLUMNS,
    load_results,
    load_sidecars,
    load_summaries,
    state_columns,
)
from eval_protocols.seeds import SCHEDULE_VERSION, schedule_versions, task_key
from ge_agents.training import write_atomic

REFERENCE_FORMAT = 1
SUFFIX = ".json.gz"
EXPERIMENT_KEYS = ("task", "budget", "window", "seeds", "seed_schedule")
"""What two sets of runs must share to be compared (``experiment``)."""
WIDTH_PREFIX, DEAD_UNITS_PREFIX = "sigma_theta_", "dead_units_"
"""The training log's columns whose last row a reference keeps (``final_log``)."""
SUMMARY_FIELDS = (
    "algorithm",
    "resolved_config",
    "env_seed",
    "eval_env_seed",
    "agent_seed",
    "initial_greedy_reaches",
    "lockstep_batch",
    "wall_s",
    "versions",
)


def experiment(protocol, seed_schedule: Any = SCHEDULE_VERSION) -> dict[str, Any]:
    """What two sets of runs must share to be compared: task, budget, window, seeds, schedule."""
    budget = protocol.budget
    return {
        "task": json.loads(task_key(protocol.env_id, protocol.env_kwargs)),
        "budget": {
            "iterations": budget.iterations,
            "episodes_per_iteration": budget.episodes_per_iteration,
            "eval_episodes": budget.eval_episodes,
        },
        "window": protocol.metrics.window,
        "seeds": list(protocol.seeds),
        "seed_schedule": seed_schedule,
    }


def _visited(visits: pd.DataFrame) -> dict[str, list]:
    """A run's visits rows (episode, s1..sN of 0/1) as episodes and their visited states."""
    states = state_columns(visits)
    visits = visits.sort_values("episode")
    return {
        "episode": visits["episode"].astype(int).tolist(),
        "states": [[int(c[1:]) for c in states if row[c]] for _, row in visits.iterrows()],
        "num_states": len(states),
    }


def _final_log(training: pd.DataFrame) -> dict[str, float]:
    """A run's widths and dead units (``sigma_theta_*``, ``dead_units_*``) at its last log row."""
    prefixes = (WIDTH_PREFIX, DEAD_UNITS_PREFIX)
    columns = [c for c in training.columns if c.startswith(prefixes)]
    if training.empty or not columns:
        return {}
    last = training.sort_values("iteration").iloc[-1]
    return {c: float(last[c]) for c in columns if not pd.isna(last[c])}


def observation_grid(protocol) -> dict[str, Any] | None:
    """The grid whose visited cells measure coverage: the env's observation bounds, cells.

    None for an observation space without finite bounds, which no grid covers.
    """
    env = gym.make(protocol.env_id, **protocol.env_kwargs)
    space = env.observation_space
    env.close()
    # each bound as its shortest decimal (a float32 -1.2 as -1.2, not -1.2000000476837158)
    low, high = (np.array([float(str(v)) for v in b.ravel()]) for b in (space.low, space.high))
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        return None
    return {"low": low.tolist(), "high": high.tolist(), "cells": COVERAGE_CELLS}


def _coverage(trajectories: pd.DataFrame, grid: dict[str, Any]) -> dict[str, list]:
    """A run's trajectories as the grid cells each recorded iteration visited."""
    observations = [c for c in trajectories.columns if c.startswith("obs_")]
    iterations = sorted(int(i) for i in trajectories["iteration"].unique())
    cells = [
        visited_cells(
            trajectories.loc[trajectories["iteration"] == it, observations].to_numpy(),
            grid["low"],
            grid["high"],
            grid["cells"],
        ).tolist()
        for it in iterations
    ]
    return {"iteration": iterations, "cells": cells}


def _run_record(
    rows: pd.DataFrame, summary: dict, visits: pd.DataFrame, training: pd.DataFrame
) -> dict[str, Any]:
    train = rows[rows["phase"] == "train"].sort_values("episode")
    evals = rows[rows["phase"] == "eval"]
    record = {
        "seed": int(rows["seed"].iloc[0]),
        "summary": {key: summary.get(key) for key in SUMMARY_FIELDS},
        "train": {
            "metric": train["metric"].tolist(),
            "env_steps": train["env_steps"].astype(int).tolist(),
        },
        "eval": {
            "episode": evals["episode"].astype(int).tolist(),
            "metric": evals["metric"].tolist(),
            "env_steps": evals["env_steps"].astype(int).tolist(),
        },
    }
    if not visits.empty:
        record["visits"] = _visited(visits)
    if final := _final_log(training):
        record["final_log"] = final
    return record


def write_reference(folder: Path, protocol, out: Path) -> list[Path]:
    """Write a reference file per agent label of results folder ``folder``; the paths.

    Every run must be finished (a result CSV and a summary per seed), so that a reference
    never stands for fewer runs than it says. A tuned protocol's tuned agents also need every
    run of their tuning sweep, whose files go to ``<out>/<protocol>/tuning/``: a reference of
    a tuned protocol shows what its choice was made on and what the tuning cost.
    """
    written = _write_agents(folder, protocol, out)
    if protocol.tune is not None:
        tuned = {path.name.removesuffix(SUFFIX) for path in written} & set(protocol.tune.grid)
        sweep = protocol.tuning()
        needed = {run.label for run in sweep.runs() if run.agent in tuned}
        finished = {p.parent.name for p in Path(folder, "tuning").glob("runs/*/seed-*[0-9].csv")}
        if missing := sorted(needed - finished):
            raise ValueError(
                f"{folder}: no finished tuning runs of {', '.join(missing)}; a tuned agent's "
                "reference needs its whole tuning sweep (ge-eval run resumes it)"
            )
        if needed:
            written += _write_agents(Path(folder, "tuning"), sweep, out, needed)
    return written


def _write_agents(folder: Path, protocol, out: Path, labels=None) -> list[Path]:
    """Write the reference file of each agent label (of ``labels``, if given) of ``folder``."""
    frame, summaries = load_results(folder), load_summaries(folder)
    if labels is not None:
        frame = frame[frame["agent"].isin(labels)]
    visits, training = load_sidecars(folder, "visits"), load_sidecars(folder, "training")
    trajectories = load_sidecars(folder, "trajectories")
    grid = observation_grid(protocol) if not trajectories.empty else None
    if {s.get("seed_schedule", 1) for s in summaries.values()} != {SCHEDULE_VERSION}:
        raise ValueError(f"{folder}: its runs are not of seed schedule {SCHEDULE_VERSION}")
    written = []
    for label, rows in frame.groupby("agent", sort=True):
        missing = sorted(set(protocol.seeds) - set(rows["seed"]))
        if missing:
            raise ValueError(f"{folder}: agent {label!r} has no finished run of seeds {missing}")
        runs = []
        for seed, run in rows.groupby("seed", sort=True):
            run_record = _run_record(
                run,
                summaries.get((label, int(seed)), {}),
                _of_run(visits, label, seed),
                _of_run(training, label, seed),
            )
            if grid is not None:
                run_record["coverage"] = _coverage(_of_run(trajectories, label, seed), grid)
            runs.append(run_record)
        record = {
            "format": REFERENCE_FORMAT,
            "protocol": protocol.name,
            "description": protocol.description,
            "agent": label,
            "algorithm": rows["algorithm"].iloc[0],
            **experiment(protocol),
            **({"coverage_grid": grid} if grid is not None else {}),
            "runs": runs,
        }
        path = Path(out) / protocol.folder / f"{label}{SUFFIX}"
        data = gzip.compress(json.dumps(record, separators=(",", ":")).encode(), mtime=0)
        write_atomic(path, lambda f, data=data: f.write(data), mode="wb")
        written.append(path)
    return written


def _of_run(sidecar: pd.DataFrame, label: str, seed) -> pd.DataFrame:
    """One run's rows of a sidecar frame (``load_sidecars``), without agent and seed."""
    if sidecar.empty:
        return sidecar
    rows = sidecar[(sidecar["agent"] == label) & (sidecar["seed"] == int(seed))]
    return rows.drop(columns=["agent", "seed"])


@dataclass(frozen=True)
class Reference:
    """The reference runs of one protocol: their rows as a results frame, and their summaries.

    ``visits`` holds their state visits as ``load_sidecars(folder, "visits")`` gives a results
    folder's (agent, seed, episode, s1..sN of 0/1); empty when the protocol records none.
    ``final_log`` holds, per run, its training log's last widths and dead units (agent, seed,
    sigma_theta_0, ..., sigma_theta_max, dead_units_0, ...; NaN where a run logged none);
    empty when no run has them. ``coverage`` holds, for
    a protocol that records trajectories, a row per cell each recorded iteration of each run
    visited (agent, seed, iteration, cell) on the grid ``coverage_grid`` (bounds and cells per
    dimension, ``observation_grid``); empty and None otherwise.
    """

    name: str
    experiment: dict[str, Any]
    frame: pd.DataFrame
    summaries: dict[tuple[str, int], dict]
    visits: pd.DataFrame
    final_log: pd.DataFrame = field(default_factory=pd.DataFrame)
    coverage: pd.DataFrame = field(default_factory=pd.DataFrame)
    coverage_grid: dict[str, Any] | None = None
    tuning: Reference | None = None
    """A tuned protocol's tuning runs (its ``tuning/`` files), None where none ship."""

    @property
    def labels(self) -> list[str]:
        """The agent labels, sorted."""
        return sorted(self.frame["agent"].unique())


def shipped_names() -> list[str]:
    """The built-in protocols whose reference files ship with the package."""
    folder = resources.files("eval_protocols") / "reference"
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and any(p.iterdir()))


def shipped_labels(name: str) -> list[str]:
    """The agent labels whose reference files ship for built-in protocol ``name`` (sorted)."""
    if name not in shipped_names():
        return []
    return sorted(p.name.removesuffix(SUFFIX) for p in _reference_folder(name).glob(f"*{SUFFIX}"))


def _reference_folder(name_or_path: str) -> Path:
    if name_or_path in shipped_names():
        return Path(str(resources.files("eval_protocols") / "reference" / name_or_path))
    path = Path(name_or_path)
    if path.is_dir() and any(path.glob(f"*{SUFFIX}")):
        return path
    shipped = ", ".join(shipped_names()) or "none"
    raise FileNotFoundError(
        f"--reference {name_or_path}: neither a shipped reference (shipped: {shipped}) "
        f"nor a folder of reference files (*{SUFFIX}, from ge-eval reference)"
    )


def _rows(record: dict, run: dict) -> pd.DataFrame:
    """One reference run as results rows (``RESULT_COLUMNS``; return, length, wall_s empty)."""
    per_iteration = record["budget"]["episodes_per_iteration"]
    train, evals = run["train"], run["eval"]
    episodes = np.array(list(range(len(train["metric"]))) + evals["episode"])
    columns = {
        "protocol": record["protocol"],
        "env_id": record["task"]["id"],
        "agent": record["agent"],
        "algorithm": record["algorithm"],
        "seed": run["seed"],
        "episode": episodes,
        "iteration": episodes // per_iteration,
        "metric": train["metric"] + evals["metric"],
        "env_steps": train["env_steps"] + evals["env_steps"],
        "phase": ["train"] * len(train["metric"]) + ["eval"] * len(evals["metric"]),
    }
    return pd.DataFrame({c: columns.get(c, float("nan")) for c in RESULT_COLUMNS})


def load_reference(name_or_path: str) -> Reference:
    """The reference runs of a shipped protocol (by name) or of a folder of reference files."""
    folder = _reference_folder(name_or_path)
    frames, visits, finals, cells, summaries, experiments = [], [], [], [], {}, {}
    grid = None
    for path in sorted(folder.glob(f"*{SUFFIX}")):
        record = json.loads(gzip.decompress(path.read_bytes()))
        if record.get("format") != REFERENCE_FORMAT:
            found = record.get("format")
            raise ValueError(
                f"{path}: reference format {found}, this version reads {REFERENCE_FORMAT}"
            )
        experiments[path.name] = {key: record[key] for key in EXPERIMENT_KEYS}
        for run in record["runs"]:
            frames.append(_rows(record, run))
            summaries[(record["agent"], run["seed"])] = run["summary"]
            if "visits" in run:
                visits.append(_visit_rows(record["agent"], run))
            if "final_log" in run:
                finals.append({"agent": record["agent"], "seed": run["seed"]} | run["final_log"])
            if "coverage" in run:
                cells += _coverage_rows(record["agent"], run)
        if (theirs := record.get("coverage_grid")) is not None:
            if grid not in (None, theirs):
                raise ValueError(
                    f"{folder}: its reference files count coverage on different grids"
                )
            grid = theirs
    first, *others = experiments.values()
    if any(other != first for other in others):
        raise ValueError(f"{folder}: its reference files ran different experiments")
    frame = pd.concat(frames, ignore_index=True)
    visited = pd.concat(visits, ignore_index=True) if visits else pd.DataFrame()
    coverage = pd.DataFrame(cells, columns=["agent", "seed", "iteration", "cell"])
    sweep = folder / "tuning"
    tuning = load_reference(str(sweep)) if any(sweep.glob(f"*{SUFFIX}")) else None
    return Reference(
        name_or_path,
        first,
        frame,
        summaries,
        visited,
        pd.DataFrame(finals),
        coverage,
        grid,
        tuning,
    )


def _coverage_rows(label: str, run: dict) -> list[tuple[str, int, int, int]]:
    """One reference run's visited cells as (agent, seed, iteration, cell) rows."""
    coverage = run["coverage"]
    return [
        (label, run["seed"], iteration, cell)
        for iteration, cells in zip(coverage["iteration"], coverage["cells"], strict=True)
        for cell in cells
    ]


def _visit_rows(label: str, run: dict) -> pd.DataFrame:
    """One reference run's visits as a visits file's rows, with agent and seed in front."""
    visits = run["visits"]
    columns = [f"s{k}" for k in range(1, visits["num_states"] + 1)]
    flags = np.zeros((len(visits["episode"]), len(columns)), dtype=int)
    for row, states in enumerate(visits["states"]):
        flags[row, np.asarray(states, dtype=int) - 1] = 1
    frame = pd.DataFrame(flags, columns=columns)
    frame.insert(0, "episode", visits["episode"])
    frame.insert(0, "seed", run["seed"])
    frame.insert(0, "agent", label)
    return frame


def check_comparable(folder: Path, protocol, reference: Reference) -> None:
    """Refuse (``ValueError``, one line) a reference whose experiment differs from ours.

    Ours is results folder ``folder`` of ``protocol``: its task, budget, window and seeds, and
    the seed schedule its runs' summaries record.
    """
    versions = sorted(schedule_versions(folder))
    ours = experiment(protocol, versions[0] if len(versions) == 1 else versions)
    for key in EXPERIMENT_KEYS:
        if ours[key] != reference.experiment[key]:
            raise ValueError(
                f"--reference {reference.name}: its {key.replace('_', ' ')} is "
                f"{_text(reference.experiment[key])}, this folder's {_text(ours[key])}; "
                "only the same experiment compares"
            )


def _text(value: Any) -> str:
    return json.dumps(value, separators=(", ", ": "))


def reference_labels(reference: Reference, ours) -> dict[str, str]:
    """The reference's labels as they stand beside ours: ``-ref`` added to a label both have."""
    ours = set(ours)
    return {label: f"{label}-ref" if label in ours else label for label in reference.labels}


def beside_visits(visits: pd.DataFrame, reference: Reference) -> pd.DataFrame:
    """A folder's visits rows (``load_sidecars``) with the reference's added.

    The reference's agents are relabelled as ``beside`` relabels its rows.
    """
    if reference.visits.empty:
        return visits
    rename = reference_labels(reference, visits["agent"] if not visits.empty else ())
    theirs = reference.visits.assign(agent=reference.visits["agent"].map(rename))
    return pd.concat([visits, theirs], ignore_index=True)


def beside_coverage(trajectories: pd.DataFrame, reference: Reference) -> pd.DataFrame:
    """A folder's trajectories (``load_sidecars``) as coverage rows, the reference's added.

    Both on the reference's grid, the reference's agents relabelled as ``beside`` relabels its
    rows; the rows are (agent, seed, iteration, cell), as ``Reference.coverage``.
    """
    rows = []
    for (label, seed), run in trajectories.groupby(["agent", "seed"], sort=True):
        coverage = {"seed": int(seed), "coverage": _coverage(run, reference.coverage_grid)}
        rows += _coverage_rows(str(label), coverage)
    ours = pd.DataFrame(rows, columns=list(reference.coverage.columns))
    rename = reference_labels(reference, ours["agent"])
    theirs = reference.coverage.assign(agent=reference.coverage["agent"].map(rename))
    return pd.concat([ours, theirs], ignore_index=True)


def beside(frame: pd.DataFrame, summaries: dict, reference: Reference):
    """A folder's rows and summaries with the reference's added: (frame, summaries, labels).

    A label both have gets ``-ref`` on the reference's side; ``labels`` are the reference's.
    """
    rename = reference_labels(reference, frame["agent"])
    theirs = reference.frame.assign(agent=reference.frame["agent"].map(rename))
    combined = pd.concat([frame, theirs], ignore_index=True)
    added = {(rename[label], seed): s for (label, seed), s in reference.summaries.items()}
    return combined, {**summaries, **added}, sorted(rename.values())

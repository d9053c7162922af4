"""What a job records, and where its files go.

Per run ``OUT/<protocol>/runs/<label>/seed-<seed>``:

- ``.csv``: one row per episode, the results schema (``eval_protocols.results``);
- ``.json``: the summary: seeds, the config as it ran, wall time, library versions,
  ``initial_greedy_reaches``;
- ``.visits.csv`` (``metrics.state_visits``): per training episode, 1 for each visited state;
- ``.trajectories.csv`` (``metrics.trajectories``): every observation of the training episodes
  of the listed iterations (MountainCar: position and velocity, Figure 3d);
- ``.training.csv``: the training log (``ge_agents.run_log.IterationLog``, as ``ge-train``'s);
- ``.failed.txt``: why the run failed (an exception, or non-finite parameters), instead.

Every file is written atomically when its run ends; a run whose CSV exists is skipped.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from eval_protocols.jobs import Job
from eval_protocols.results import csv_text, results_text, write_text_atomic
from ge_agents.run_log import IterationLog
from ge_agents.training import Episode, result_row, write_atomic


class Files:
    """Where a job's files go: written in place, atomically, or kept to be sent home.

    A Ray task keeps them (``keep=True``) and returns them with its statuses, so the driver
    writes every file under its own ``--out``: nothing depends on the workers' folders or disks.
    A kept file is (path relative to ``out``, text or bytes), or (path, None) for a removal.
    """

    def __init__(self, out: Path, keep: bool = False):
        self.out, self.keep = Path(out), keep
        self.kept: list[tuple[str, str | bytes | None]] = []
        self.written: set[Path] = set()

    def write(self, path: Path, content: str | bytes) -> None:
        """Write ``content`` (text, or bytes) to ``path`` (under ``out``), or keep it."""
        self.written.add(path)
        if self.keep:
            self.kept.append((str(path.relative_to(self.out)), content))
        else:
            _write_content(path, content)

    def remove(self, path: Path) -> None:
        """Remove ``path`` if it exists (a stale failure note), or keep the removal."""
        if self.keep:
            self.kept.append((str(path.relative_to(self.out)), None))
        else:
            path.unlink(missing_ok=True)

    def exists(self, path: Path) -> bool:
        """Whether ``path`` was written by this job or is on disk here."""
        return path in self.written or (not self.keep and path.exists())


def _write_content(path: Path, content: str | bytes) -> None:
    if isinstance(content, bytes):
        write_atomic(path, lambda f: f.write(content), mode="wb")
    else:
        write_text_atomic(path, content)


def write_kept(out: Path, kept: list[tuple[str, str | bytes | None]]) -> None:
    """Write (or remove) the files a remote job kept, under the driver's ``out``, in order."""
    for relative, content in kept:
        path = Path(out) / relative
        if content is None:
            path.unlink(missing_ok=True)
        else:
            _write_content(path, content)


class VisitRecorder(gym.Wrapper):
    """Records the set of ``info["state"]`` values seen in the current episode."""

    def reset(self, **kwargs):
        """Start a new record with the start state."""
        obs, info = self.env.reset(**kwargs)
        self.visited = {int(info["state"])}
        return obs, info

    def step(self, action):
        """Add the state the step reached."""
        result = self.env.step(action)
        self.visited.add(int(result[4]["state"]))
        return result


class TrajectoryRecorder(gym.Wrapper):
    """Records every observation of the current episode (the reset one included)."""

    def reset(self, **kwargs):
        """Start a new record."""
        obs, info = self.env.reset(**kwargs)
        self.observations = [np.asarray(obs, dtype=np.float64).ravel()]
        return obs, info

    def step(self, action):
        """Add the step's observation."""
        result = self.env.step(action)
        self.observations.append(np.asarray(result[0], dtype=np.float64).ravel())
        return result


def _is_finite(agent, i: int) -> bool:
    """Whether seed i's parameters are all finite (a NaN loss poisons them)."""
    online = getattr(agent, "online", None)
    return online is None or bool(torch.isfinite(online.phi[i]).all())


RECORDED = ("rows", "visits", "trajectories", "failed")
"""What a ``RunRecorder`` keeps per member besides the training log, for checkpoints."""


class RunRecorder:
    """Collects the rows and sidecar records of one lockstep batch, then writes each run's files.

    A seed whose parameters turn non-finite (a NaN loss) is marked failed and recorded no more;
    its batch-mates go on, since seeds never read each other's parameters.
    """

    def __init__(self, job: Job, agent, envs: list[gym.Env], files: Files, episodes_done=None):
        self.job, self.agent, self.envs, self.episodes_done = job, agent, envs, episodes_done
        self.files = files
        members = range(len(job.members))  # episodes carry the member's index as their seed
        self.rows = {i: [] for i in members}
        self.visits = {i: [] for i in members}
        self.trajectories = {i: [] for i in members}
        self.failed: dict[int, str] = {}
        budget, record_speed = job.protocol.budget, job.options.record_wall_time
        count, per_iteration = len(job.members), budget.episodes_per_iteration
        self.log = IterationLog(agent, count, budget.episodes, per_iteration, record_speed)

    def record(self, episode: Episode) -> None:
        """``train_lockstep``'s ``on_episode``: one result row, and visits and trajectories."""
        i, protocol = episode.seed, self.job.protocol
        run, seed = self.job.members[i]
        if i in self.failed:
            return
        if not _is_finite(self.agent, i):
            self.failed[i] = f"non-finite parameters (NaN loss) by env step {episode.env_steps}"
            return
        episode = dataclasses.replace(episode, seed=seed)
        metric = ge_envs.paper_metric(
            protocol.env_id, episode.episode_return, episode.length, episode.terminated
        )
        per_iteration = protocol.budget.episodes_per_iteration
        row = result_row(
            episode,
            protocol.name,
            protocol.env_id,
            run.label,
            run.algorithm,
            metric,
            per_iteration,
        )
        if not self.job.options.record_wall_time:
            row["wall_s"] = ""  # wall time is in the summary; the CSV stays byte-identical
        self.rows[i].append(row)
        if episode.phase == "train":
            self._record_states(i, episode, row["iteration"])
            self.log.record(i, episode)

    def state(self) -> dict:
        """What has been recorded so far, for a checkpoint."""
        state = {key: copy.deepcopy(getattr(self, key)) for key in RECORDED}
        state["log"] = copy.deepcopy((self.log.entries, self.log.last))
        return state

    def restore(self, state: dict) -> None:
        """Go on from a checkpoint's ``state()``."""
        for key in RECORDED:
            setattr(self, key, state[key])
        self.log.entries, self.log.last = state["log"]

    def _record_states(self, i: int, episode: Episode, iteration: int) -> None:
        env = self.envs[i]
        if self.episodes_done is not None:
            self.episodes_done.put(1)
        if self.job.protocol.metrics.state_visits:
            visited = env.get_wrapper_attr("visited")
            states = (int(s in visited) for s in range(env.unwrapped.n))
            self.visits[i].append([episode.episode, *states])
        if iteration in self.job.protocol.metrics.trajectory_iterations:
            for step, obs in enumerate(env.get_wrapper_attr("observations")):
                self.trajectories[i].append([iteration, episode.episode, step, *obs])

    def write(self, i: int, summary: dict) -> str:
        """Write member i's files (its CSV last: its presence marks the run done)."""
        job, files = self.job, self.files
        if i in self.failed:
            files.write(job.path(i, ".failed.txt"), self.failed[i] + "\n")
            return self.failed[i]
        env = self.envs[0]
        if job.protocol.metrics.state_visits:
            header = ["episode", *(f"s{k + 1}" for k in range(env.unwrapped.n))]
            files.write(job.path(i, ".visits.csv"), csv_text(header, self.visits[i]))
        if job.protocol.metrics.trajectory_iterations:
            dim = int(np.prod(env.observation_space.shape))
            header = ["iteration", "episode", "step", *(f"obs_{k}" for k in range(dim))]
            files.write(job.path(i, ".trajectories.csv"), csv_text(header, self.trajectories[i]))
        log = self.log.csv(i)
        if log is not None:
            files.write(job.path(i, ".training.csv"), log)
        if job.options.save_agents and hasattr(self.agent, "state"):  # built-in agents
            buffer = io.BytesIO()
            torch.save(self.agent.state(i), buffer)
            files.write(job.path(i, ".pt"), buffer.getvalue())
        files.write(job.path(i, ".json"), json.dumps(summary, indent=2) + "\n")
        files.write(job.path(i, ".csv"), results_text(self.rows[i]))
        files.remove(job.path(i, ".failed.txt"))
        return "done"


def write_tensorboard(job: Job, statuses: dict[str, str], folder: Path) -> None:
    """TensorBoard scalars of the job's finished runs, read from their files.

    Each run gets ``folder/<protocol>/<label>/seed-<s>``: every training episode's return,
    metric and length (``episode/``), the greedy episodes' (``greedy/``) and the training log
    (``train/``), against env steps.
    """
    from ge_agents.run_log import ScalarWriter

    for i, key in enumerate(job.keys):
        if statuses.get(key) != "done":
            continue
        writer = ScalarWriter(Path(folder) / job.protocol.folder / key)
        for row in _csv_rows(job.path(i, ".csv")):
            values = {name: float(row[name]) for name in ("return", "metric", "length")}
            prefix = "episode" if row["phase"] == "train" else "greedy"
            writer.add(prefix, values, int(row["env_steps"]))
        log = job.path(i, ".training.csv")
        for row in _csv_rows(log) if log.exists() else []:
            values = {name: float(value) for name, value in row.items() if value != ""}
            writer.add("train", values, int(row["env_steps"]))
        writer.close()


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))

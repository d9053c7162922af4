"""Execute a protocol: every (agent x grid point x seed) run, resumable, on any executor.

The seeds of one (agent, grid point) train in lockstep batches of at most ``MAX_LOCKSTEP``, cut
in the protocol's seed order, never by ``--jobs`` or the executor; a resumed sweep trains only
the missing seeds of a batch. Since a seed's results do not depend on its batch-mates
(``ge_agents``), the files are the same bytes either way. Each batch is one job.

Per run ``OUT/<protocol>/runs/<label>/seed-<seed>``:

- ``.csv``: one row per episode, the results schema (``eval_protocols.results``);
- ``.json``: the summary: seeds, wall time, library versions, ``initial_greedy_reaches``;
- ``.visits.csv`` (``metrics.state_visits``): per training episode, 1 for each visited state;
- ``.trajectories.csv`` (``metrics.trajectories``): every observation of the training episodes
  of the listed iterations (MountainCar: position and velocity, Figure 3d);
- ``.training.csv``: per iteration, the agent's mean loss and, for agents with Gaussian
  weights, the mean sigma_theta of each layer and the largest (``Learner.diagnostics``);
- ``.failed.txt``: why the run failed (an exception, or non-finite parameters), instead.

Every file is written atomically when its run ends; a run whose CSV exists is skipped.

Several protocols (a whole figure) run as one pool (``run_protocols``): their jobs are ordered
longest expected job first (``schedule``, ``expected_cost``), so the workers finish together
instead of idling at the end of each protocol. The order changes no file.
"""

from __future__ import annotations

import concurrent.futures
import copy
import csv
import dataclasses
import hashlib
import io
import json
import math
import multiprocessing
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from tqdm.auto import tqdm

import ge_envs
from eval_protocols.horizons import horizon
from eval_protocols.results import csv_text, results_text, run_dir, write_text_atomic
from eval_protocols.seeds import run_seeds
from eval_protocols.spec import Protocol, Run, is_outside_agent, load_outside_agent
from eval_protocols.tuning import select
from ge_agents import ALGORITHMS, make_agent, resolve_config
from ge_agents.config import PER_SEED_FIELDS
from ge_agents.run_log import package_versions, steps_per_second
from ge_agents.training import Episode, result_row, train_lockstep, write_atomic

MAX_LOCKSTEP = 8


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


@dataclass(frozen=True)
class RunOptions:
    """What every job of a sweep does besides training (``ge-eval run``'s flags)."""

    record_wall_time: bool = False
    """Write wall-clock columns (``wall_s``, ``env_steps_per_s``); else they stay blank, so a
    rerun writes the same bytes."""
    checkpoint_every: int = 0
    """Save the job every this many iterations (0: never), to resume it after a kill."""
    save_agents: bool = False
    """Write each run's trained agent, ``seed-<s>.pt`` (``ge_agents.load_agent`` reads it)."""
    tensorboard: Path | None = None
    """Where the driver writes TensorBoard scalars of each run as it finishes."""


@dataclass(frozen=True)
class Job:
    """One lockstep batch: a run of a protocol and the seeds it trains together."""

    protocol: Protocol
    members: tuple[tuple[Run, int], ...]
    """(run, seed) per row of the lockstep batch: one agent's seeds, of one or more grid points."""
    out: Path
    options: RunOptions = RunOptions()

    @property
    def algorithm(self) -> str:
        """The algorithm all members share."""
        return self.members[0][0].algorithm

    @property
    def keys(self) -> list[str]:
        """``<label>/seed-<s>`` of each member, as the sweep's statuses name runs."""
        return [f"{run.label}/seed-{seed}" for run, seed in self.members]

    def path(self, index: int, suffix: str) -> Path:
        """Member ``index``'s file ``runs/<label>/seed-<s><suffix>``."""
        run, seed = self.members[index]
        return run_dir(self.out, self.protocol, run) / f"seed-{seed}{suffix}"

    @property
    def checkpoint_path(self) -> Path:
        """``runs/.checkpoint-<hash of the members>.pt``: this batch's last checkpoint."""
        digest = hashlib.sha1("|".join(self.keys).encode()).hexdigest()[:16]
        return Path(self.out) / self.protocol.folder / "runs" / f".checkpoint-{digest}.pt"


class OutsideAgent:
    """Adapts a single-seed outside agent to the batched interface of ``train_lockstep``.

    The outside agent implements ``act(obs, explore=True)``, ``observe(obs, action, reward,
    next_obs, terminated, truncated)`` and ``update()``; its factory is called as
    ``Factory(observation_space, action_space, config, seed)``.
    """

    def __init__(self, agent: Any):
        self.agent = agent

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Act on the one seed's observation."""
        return np.array([self.agent.act(obs[0], explore=explore)])

    def observe(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Pass the one seed's transition on."""
        self.agent.observe(obs[0], action[0], reward[0], next_obs[0], terminated[0], truncated[0])

    def update(self) -> dict:
        """Let the agent learn."""
        return self.agent.update() or {}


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


def plan(protocol: Protocol, out: Path, options: RunOptions = RunOptions()) -> list[Job]:
    """Every job of ``protocol`` whose runs are not all finished under ``out``.

    An agent's (grid point, seed) runs are cut into lockstep batches of at most ``MAX_LOCKSTEP``
    in grid order, then seed order. Grid points that differ only in data fields
    (``PER_SEED_FIELDS``: learning rate, epsilon, sigma, rho, entropy scale) share batches, since
    each seed trains as it would alone; a grid over any other field batches each point apart.
    The cut does not depend on what is finished; a resumed sweep trains the missing members.
    """
    jobs = []
    for label in protocol.agents:
        runs = [run for run in protocol.runs() if run.agent == label]
        groups = [runs] if _shares_batches(protocol, label) else [[run] for run in runs]
        for group in groups:
            members = [(run, seed) for run in group for seed in protocol.seeds]
            size = 1 if is_outside_agent(group[0].algorithm) else MAX_LOCKSTEP
            for start in range(0, len(members), size):
                todo = tuple(
                    (run, seed)
                    for run, seed in members[start : start + size]
                    if not (run_dir(out, protocol, run) / f"seed-{seed}.csv").exists()
                )
                if todo:
                    jobs.append(Job(protocol, todo, out, options))
    return jobs


def _shares_batches(protocol: Protocol, label: str) -> bool:
    """Whether the grid points of agent ``label`` may train in one lockstep batch."""
    axes = protocol.grid.get(label, {})
    return not is_outside_agent(protocol.agents[label].algorithm) and all(
        axis in PER_SEED_FIELDS for axis in axes
    )


def expected_cost(job: Job) -> float:
    """The expected compute of ``job`` in arbitrary units, to order jobs (not to predict time).

    Training steps per seed (episodes x horizon) times the algorithm's ``step_cost`` (an outside
    agent counts 1) times
    sqrt(seeds): a lockstep step batches the seeds' networks, so S seeds cost far less than S
    single-seed steps (bench/agents.py: 5 seeds cost 1.5x to 2.1x one seed, 8 seeds 1.9x to 3x).
    Eval episodes are left out: they are greedy forward passes, no gradient steps.
    """
    protocol = job.protocol
    steps = protocol.budget.episodes * horizon(protocol.env_id, protocol.env_kwargs)
    cost = 1.0 if is_outside_agent(job.algorithm) else ALGORITHMS[job.algorithm].step_cost
    return steps * cost * math.sqrt(len(job.members))


def schedule(jobs: Iterable[Job]) -> list[Job]:
    """``jobs`` longest expected first (so workers finish together); ties by name and seeds."""
    return sorted(jobs, key=lambda j: (-expected_cost(j), j.protocol.name, j.keys))


def _make_agent(job: Job, env: gym.Env, agent_seeds: list[int]):
    """Our ``make_agent`` for a built-in algorithm (a config per member), or an outside agent."""
    configs = [dict(run.config) for run, _ in job.members]
    if is_outside_agent(job.algorithm):
        factory = load_outside_agent(job.algorithm)
        return OutsideAgent(
            factory(env.observation_space, env.action_space, configs[0], agent_seeds[0])
        )
    return make_agent(
        job.algorithm, env.observation_space, env.action_space, configs, seed=agent_seeds
    )


def _initial_greedy_reaches(
    protocol: Protocol, algorithm: str, agent, env: gym.Env, count: int
) -> list[bool | None]:
    """Chain only: whether each seed's untrained greedy policy reaches sN (a "lucky" start).

    Not asked of outside agents: their greedy acting might draw from their random streams.
    """
    if not protocol.env_id.endswith("ChainMDP-v0") or is_outside_agent(algorithm):
        return [None] * count
    reaches = []
    for i in range(count):
        obs, _ = env.reset(seed=0)
        batch = np.repeat(obs[None], count, axis=0)
        done, goal = False, env.unwrapped.n - 1
        reached = False
        while not done:
            batch[i] = obs
            obs, _, terminated, truncated, info = env.step(agent.act(batch, explore=False)[i])
            reached |= info["state"] == goal
            done = terminated or truncated
        reaches.append(bool(reached))
    return reaches


def _is_finite(agent, i: int) -> bool:
    """Whether seed i's parameters are all finite (a NaN loss poisons them)."""
    online = getattr(agent, "online", None)
    return online is None or bool(torch.isfinite(online.phi[i]).all())


def execute(job: Job, episodes_done=None, files: Files | None = None) -> dict[str, str]:
    """Train one lockstep batch and write its files; {"<label>/seed-<s>": "done" | reason}.

    ``episodes_done.put(1)``, if given (a queue), is called after every training episode. The
    files go through ``files`` (default: written under ``job.out`` here).
    """
    protocol = job.protocol
    files = files or Files(job.out)
    seeds = [run_seeds(protocol.name, run.agent, run.grid_point, s) for run, s in job.members]
    try:
        return _train_and_write(job, seeds, episodes_done, files)
    except Exception:  # noqa: BLE001 - any failure of a run is recorded and the sweep goes on
        return record_failure(job, traceback.format_exc(), files)


def record_failure(job: Job, reason: str, files: Files | None = None) -> dict[str, str]:
    """Write the reason beside every run of ``job`` that did not finish; return the statuses."""
    files = files or Files(job.out)
    statuses = {}
    for i, key in enumerate(job.keys):
        if files.exists(job.path(i, ".csv")):
            statuses[key] = "done"
            continue
        files.write(job.path(i, ".failed.txt"), reason)
        statuses[key] = reason.strip().splitlines()[-1]
    return statuses


def _make_envs(protocol: Protocol, count: int, record: bool) -> list[gym.Env]:
    """``count`` envs of the protocol, with the recorders its metrics ask for if ``record``."""
    gym.register_envs(ge_envs)
    envs = [gym.make(protocol.env_id, **protocol.env_kwargs) for _ in range(count)]
    if record and protocol.metrics.state_visits:
        envs = [VisitRecorder(env) for env in envs]
    if record and protocol.metrics.trajectory_iterations:
        envs = [TrajectoryRecorder(env) for env in envs]
    return envs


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
        self.training_log = {i: [] for i in members}
        self.last_logged = {i: (0, 0.0) for i in members}  # (env steps, wall_s) of the last row
        self.failed: dict[int, str] = {}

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
            if (episode.episode + 1) % per_iteration == 0 and hasattr(self.agent, "diagnostics"):
                self._log_iteration(i, episode, row["iteration"])

    def _log_iteration(self, i: int, episode: Episode, iteration: int) -> None:
        """A training log row: the learner's diagnostics, and env steps per second.

        The speed counts each seed's steps (the batch runs S times as many); it is blank unless
        wall time is recorded, so reruns write the same bytes.
        """
        steps = episode.env_steps
        speed = steps_per_second(steps, episode.wall_s, self.last_logged[i])
        log = {
            "iteration": iteration,
            "env_steps": steps,
            "env_steps_per_s": speed if self.job.options.record_wall_time else "",
            **self.agent.diagnostics(i),
        }
        self.training_log[i].append(log)
        self.last_logged[i] = steps, episode.wall_s

    def state(self) -> dict:
        """What has been recorded so far, for a checkpoint."""
        kept = ("rows", "visits", "trajectories", "training_log", "last_logged", "failed")
        return {key: copy.deepcopy(getattr(self, key)) for key in kept}

    def restore(self, state: dict) -> None:
        """Go on from a checkpoint's ``state()``."""
        for key, value in state.items():
            setattr(self, key, value)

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
        if self.training_log[i]:
            log = self.training_log[i]
            rows = [list(entry.values()) for entry in log]
            files.write(job.path(i, ".training.csv"), csv_text(list(log[0]), rows))
        if job.options.save_agents and hasattr(self.agent, "state"):  # built-in agents
            buffer = io.BytesIO()
            torch.save(self.agent.state(i), buffer)
            files.write(job.path(i, ".pt"), buffer.getvalue())
        files.write(job.path(i, ".json"), json.dumps(summary, indent=2) + "\n")
        files.write(job.path(i, ".csv"), results_text(self.rows[i]))
        files.remove(job.path(i, ".failed.txt"))
        return "done"


def _train_and_write(job: Job, seeds, episodes_done, files: Files) -> dict[str, str]:
    protocol, budget, count = job.protocol, job.protocol.budget, len(job.members)
    envs = _make_envs(protocol, count, record=True)
    eval_envs = _make_envs(protocol, count, record=False)
    saved = _load_checkpoint(job)
    if saved is None:
        agent = _make_agent(job, envs[0], [s.agent_seed for s in seeds])
        initial = _initial_greedy_reaches(protocol, job.algorithm, agent, eval_envs[0], count)
    else:
        agent, initial = saved["agent"], saved["initial"]
    recorder = RunRecorder(job, agent, envs, files, episodes_done)
    if saved is not None:
        recorder.restore(saved["recorder"])

    def checkpoint(state) -> None:
        content = {"members": job.keys, "agent": agent, "initial": initial}
        content.update(loop=state, recorder=recorder.state())
        write_atomic(job.checkpoint_path, lambda f: torch.save(content, f), mode="wb")

    resumed_at = None if saved is None else saved["loop"].env_steps  # training moves it on
    start = time.perf_counter()
    train_lockstep(
        agent,
        envs,
        [s.env_seed for s in seeds],
        budget.episodes,
        recorder.record,
        eval_envs=eval_envs,
        eval_episodes=budget.eval_episodes,
        episodes_per_iteration=budget.episodes_per_iteration,
        progress=False,
        seeds=list(range(count)),  # episodes name their member; the recorder maps it back
        eval_env_seeds=[s.eval_env_seed for s in seeds],
        checkpoint=checkpoint if job.options.checkpoint_every else None,
        checkpoint_every=job.options.checkpoint_every,
        resume=None if saved is None else saved["loop"],
    )
    common = {
        "lockstep_batch": job.keys,
        "episodes": budget.episodes,
        "wall_s": round(time.perf_counter() - start, 3),
        "resumed_at_env_step": resumed_at,
        "versions": package_versions(),
    }
    statuses = {}
    for i, ((run, seed), derived, reached) in enumerate(
        zip(job.members, seeds, initial, strict=True)
    ):
        summary = {
            "protocol": protocol.name,
            "run": run.label,
            "agent": run.agent,
            "grid_point": run.grid_point,
            "algorithm": run.algorithm,
            "config": run.config,
            "resolved_config": _resolved_config(job.algorithm, run.config),
            **common,
            "seed": seed,
            **derived._asdict(),
            "initial_greedy_reaches": reached,
        }
        statuses[job.keys[i]] = recorder.write(i, summary)
    job.checkpoint_path.unlink(missing_ok=True)
    return statuses


def _resolved_config(algorithm: str, config: dict) -> dict | None:
    """Every field of a built-in algorithm's config as it ran (None: an outside agent)."""
    if is_outside_agent(algorithm):
        return None
    return dataclasses.asdict(resolve_config(algorithm, config))


def _load_checkpoint(job: Job) -> dict | None:
    """The job's last checkpoint, if checkpoints are on and it saved one for these members.

    It holds pickled objects (the agent whole), so ``weights_only=False``: it is this package's
    own file in the results folder, as trusted as the code that wrote it.
    """
    path = job.checkpoint_path
    if not job.options.checkpoint_every or not path.exists():
        return None
    saved = torch.load(path, weights_only=False)
    return saved if saved.get("members") == job.keys else None


def clean_stale_files(protocol: Protocol, out: Path) -> None:
    """Remove what a killed sweep left: half-written temp files, checkpoints no job will read.

    A checkpoint is kept only if it belongs to a batch that is still to train (``plan``).
    """
    folder = Path(out) / protocol.folder / "runs"
    for path in folder.glob("*/.*.tmp"):
        path.unlink(missing_ok=True)
    wanted = {job.checkpoint_path for job in plan(protocol, out)}
    for path in folder.glob(".checkpoint-*.pt"):
        if path not in wanted:
            path.unlink(missing_ok=True)


class Interrupted(Exception):
    """Ctrl-C stopped the sweep; ``finished`` runs were written whole, the rest not at all."""

    def __init__(self, finished: int):
        super().__init__(f"interrupted: {finished} runs finished, rerun to resume")
        self.finished = finished


def _one_thread() -> None:
    torch.set_num_threads(1)  # measured faster for these tiny networks
    torch.set_flush_denormal(True)


def _worker_init() -> None:
    _one_thread()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver stops its workers itself
    # A worker's bars are off, but tqdm's default lock is a named semaphore that a worker
    # stopped by Ctrl-C would leak (Python then warns about it at exit): use a thread lock.
    tqdm.set_lock(threading.RLock())


def write_protocol(protocol: Protocol, out: Path) -> Path:
    """Write the resolved protocol once; refuse a folder that holds a different one."""
    path = out / protocol.name / "protocol.yaml"
    text = yaml.safe_dump(protocol.source, sort_keys=False)
    if path.exists() and path.read_text() != text:
        raise ValueError(f"{path} holds a different protocol (another scale?); use another --out")
    write_text_atomic(path, text)
    return path


def run_protocol(
    protocol: Protocol,
    out: Path,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    options: RunOptions = RunOptions(),
) -> dict[str, str]:
    """Run every unfinished job of ``protocol``; return {"<label>/seed-<s>": status}."""
    results = run_protocols([protocol], out, jobs, executor, address, progress, options)
    return results[protocol.name]


def run_protocols(
    protocols: Sequence[Protocol],
    out: Path,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    options: RunOptions = RunOptions(),
    command: str | None = None,
) -> dict[str, dict[str, str]]:
    """Run every unfinished job of several protocols on one pool, longest expected job first.

    Each protocol writes its files exactly as it would alone. Nothing runs if two protocols share
    a name or an ``out`` folder holds a different version of one (``ValueError``). Protocols
    with a ``tune`` section first run their tuning sweeps (all on one pool), then each tuned
    agent is evaluated at its chosen point (``eval_protocols.tuning``).

    ``command`` (the command line) is appended to each protocol's ``commands.txt``.

    Returns:
        {protocol name: {"<label>/seed-<s>": status}} (tuning runs as ``tuning/<label>/...``),
        in the order of ``protocols``.
    """
    names = [p.name for p in protocols]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"protocol {repeated[0]!r} is given twice; names must differ")
    for protocol in protocols:
        write_protocol(protocol, out)
    if command is not None:  # what ran here, one line per invocation
        for protocol in protocols:
            with open(Path(out) / protocol.name / "commands.txt", "a") as f:
                f.write(command + "\n")
    if options.checkpoint_every and executor == "ray":
        raise ValueError(
            "--checkpoint-every needs the local executor: a Ray task's checkpoints would stay "
            "on its node"
        )
    for protocol in protocols:
        clean_stale_files(protocol, out)
        if protocol.tune:
            clean_stale_files(protocol.tuning(), out)
    how = (out, jobs, executor, address, progress, options)
    results: dict[str, dict[str, str]] = {name: {} for name in names}
    tuning = [p.tuning() for p in protocols if p.tune]
    if tuning:
        for name, statuses in _run_jobs(tuning, *how).items():
            results[name].update({f"tuning/{key}": status for key, status in statuses.items()})
    evaluation = []
    for protocol in protocols:
        if protocol.tune:
            protocol = _chosen_evaluation(protocol, out, results[protocol.name])
        if protocol.agents:
            evaluation.append(protocol)
    for name, statuses in _run_jobs(evaluation, *how).items():
        results[name].update(statuses)
    return results


def _chosen_evaluation(protocol: Protocol, out: Path, statuses: dict[str, str]) -> Protocol:
    """The protocol at its tuned agents' chosen points, less those whose tuning all failed."""
    chosen = select(protocol, out)
    evaluation = protocol.evaluation(chosen)
    for label in set(protocol.tune.grid) - set(chosen):
        statuses[f"{label}/*"] = "not run: none of its tuning runs finished"
    agents = {
        k: v for k, v in evaluation.agents.items() if k not in protocol.tune.grid or k in chosen
    }
    return dataclasses.replace(evaluation, agents=agents)


def _run_jobs(
    protocols: Sequence[Protocol],
    out: Path,
    jobs: int,
    executor: str,
    address: str | None,
    progress: bool,
    options: RunOptions,
) -> dict[str, dict[str, str]]:
    """Run every unfinished job of ``protocols`` on one pool, longest first; their statuses."""
    todo = schedule(j for p in protocols for j in plan(p, out, options))
    phase = " tuning" if protocols and protocols[0].phase else ""
    names = [p.name for p in protocols]
    desc = (
        f"{names[0]}{phase} runs" if len(names) == 1 else f"{phase} runs of {len(names)} protocols"
    )
    # bars on a terminal; in a log file (not a terminal) a plain line per finished batch, since
    # a bar there is one long run of carriage returns
    plain = progress and not sys.stderr.isatty()
    total = sum(len(j.members) for j in todo)
    bars = progress and not plain
    bar = tqdm(total=total, desc=desc.strip(), unit="run", disable=not bars)
    total_episodes = sum(len(j.members) * j.protocol.budget.episodes for j in todo)
    episodes = tqdm(total=total_episodes, desc="episodes", unit="ep", disable=not bars)
    results: dict[str, dict[str, str]] = {name: {} for name in names}
    finished = [0]

    def collect(job: Job, statuses: dict[str, str]) -> None:
        if options.tensorboard is not None:
            write_tensorboard(job, statuses, options.tensorboard)
        results[job.protocol.name].update(statuses)
        bar.update(len(statuses))
        finished[0] += len(statuses)
        if plain:
            print(f"{desc.strip()}: {finished[0]}/{total} finished", file=sys.stderr, flush=True)

    try:
        if todo and executor == "ray":
            _run_ray(todo, collect, address)
        elif todo and jobs <= 1:
            _one_thread()
            for job in todo:
                collect(job, execute(job, _BarQueue(episodes)))
        elif todo:
            _run_pool(todo, collect, jobs, episodes)
    except KeyboardInterrupt:
        done = sum(status == "done" for r in results.values() for status in r.values())
        raise Interrupted(done) from None
    finally:
        bar.close()
        episodes.close()
    return results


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


class _BarQueue:
    """A queue-like ``put`` that advances a progress bar (for in-process runs)."""

    def __init__(self, bar: tqdm):
        self.bar = bar

    def put(self, count: int) -> None:
        self.bar.update(count)


def _run_pool(todo: Iterable[Job], collect: Callable, jobs: int, episodes: tqdm) -> None:
    context = multiprocessing.get_context("spawn")
    with (
        context.Manager() as manager,
        concurrent.futures.ProcessPoolExecutor(
            jobs, mp_context=context, initializer=_worker_init
        ) as pool,
    ):
        queue = manager.Queue()  # workers report finished episodes for the progress bar
        # the pool starts jobs in submission order: the longest first, as ``schedule`` put them
        futures = {pool.submit(execute, job, queue): job for job in todo}
        try:
            _collect_pool(futures, queue, collect, episodes)
        except KeyboardInterrupt:  # stop now: unfinished runs have written nothing yet
            for process in list(pool._processes.values()):  # no public way to stop a busy pool
                process.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _collect_pool(futures: dict, queue, collect: Callable, episodes: tqdm) -> None:
    """Collect the pool's jobs as they finish, advancing the episode bar from the queue."""
    while futures:
        done, _ = concurrent.futures.wait(futures, timeout=0.2, return_when="FIRST_COMPLETED")
        while not queue.empty():
            episodes.update(queue.get())
        for future in done:
            job = futures.pop(future)
            try:
                statuses = future.result()
            except Exception as error:  # noqa: BLE001 - a worker died (killed, out of memory)
                statuses = record_failure(job, f"worker failed: {error!r}\n")
            collect(job, statuses)


def _run_ray(todo: list[Job], collect: Callable, address: str | None) -> None:
    try:
        import ray
    except ImportError as error:
        raise ValueError("--executor ray needs Ray: pip install 'ge-exploration[ray]'") from error
    ray.init(
        address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False
    )

    @ray.remote(num_cpus=1)
    def remote(job: Job) -> tuple[dict[int, str], list]:
        _worker_init()
        files = Files(job.out, keep=True)  # sent home: the driver writes them under its --out
        return execute(job, files=files), files.kept

    pending = {remote.remote(job): job for job in todo}  # Ray starts queued tasks in order
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        job = pending.pop(ready[0])
        try:
            statuses, kept = ray.get(ready[0])
            write_kept(job.out, kept)
        except Exception as error:  # noqa: BLE001 - a Ray worker or node died
            statuses = record_failure(job, f"Ray task failed: {error!r}\n")
        collect(job, statuses)

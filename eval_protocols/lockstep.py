"""One job: train a lockstep batch of a protocol's runs and write their files."""

from __future__ import annotations

import copy
import dataclasses
import numbers
import time
import traceback
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from eval_protocols.jobs import Job
from eval_protocols.recording import Files, RunRecorder, TrajectoryRecorder, VisitRecorder
from eval_protocols.seeds import SCHEDULE_VERSION, run_seeds
from eval_protocols.spec import Protocol, is_outside_agent, load_outside_agent
from ge_agents import make_agent, resolve_config
from ge_agents.run_log import package_versions
from ge_agents.training import train_lockstep, write_atomic


class OutsideAgent:
    """Adapts a single-seed outside agent to the batched interface of ``train_lockstep``.

    The outside agent implements ``act(obs, explore=True)``, ``observe(obs, action, reward,
    next_obs, terminated, truncated)`` and ``update()``; its factory is called as
    ``Factory(observation_space, action_space, config, seed)``. The numbers of the dicts that
    ``update()`` returns go into the run's training log, averaged over each iteration.
    """

    def __init__(self, agent: Any):
        self.agent = agent
        self.sums: dict[str, tuple[float, int]] = {}  # key -> (sum, count) since the last row

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Act on the one seed's observation."""
        return np.array([self.agent.act(obs[0], explore=explore)])

    def observe(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Pass the one seed's transition on."""
        self.agent.observe(obs[0], action[0], reward[0], next_obs[0], terminated[0], truncated[0])

    def update(self) -> dict:
        """Let the agent learn; keep the numbers of what it returns for the training log."""
        info = self.agent.update() or {}
        for key, value in info.items():
            if isinstance(value, numbers.Real) and not isinstance(value, bool):
                total, count = self.sums.get(key, (0.0, 0))
                self.sums[key] = (total + float(value), count + 1)
        return info

    def diagnostics(self, seed_index: int = 0) -> dict[str, float]:
        """The mean of each number ``update()`` returned since the last call, then reset."""
        means = {key: total / count for key, (total, count) in self.sums.items()}
        self.sums = {}
        return means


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

    An outside agent is asked through a deep copy, since its greedy acting might draw from
    its random streams; one that cannot be copied or cannot act is "not checked" (None).
    """
    if not protocol.env_id.endswith("ChainMDP-v0"):
        return [None] * count
    if not is_outside_agent(algorithm):
        return _greedy_reaches(agent, env, count)
    try:
        return _greedy_reaches(copy.deepcopy(agent), env, count)
    except Exception:  # noqa: BLE001 - whatever the agent raises, the check is skipped
        return [None] * count


def _greedy_reaches(agent, env: gym.Env, count: int) -> list[bool]:
    """Whether each of the ``count`` seeds' greedy policy reaches the chain's sN."""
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


def execute(job: Job, episodes_done=None, files: Files | None = None) -> dict[str, str]:
    """Train one lockstep batch and write its files; {"<label>/seed-<s>": "done" | reason}.

    ``episodes_done.put(1)``, if given (a queue), is called after every training episode. The
    files go through ``files`` (default: written under ``job.out`` here).
    """
    protocol = job.protocol
    files = files or Files(job.out)
    seeds = [run_seeds(protocol.env_id, protocol.env_kwargs, s) for _, s in job.members]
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
    # a resumed batch's wall time: its training up to the checkpoint, then this process's
    start = time.perf_counter() - (0.0 if saved is None else saved["loop"].elapsed)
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
        checkpoint=checkpoint if job.options.checkpoints else None,
        checkpoint_every=job.options.checkpoint_every,
        checkpoint_seconds=60 * job.options.checkpoint_minutes,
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
            "seed_schedule": SCHEDULE_VERSION,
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
    """The job's last checkpoint, if it saved one for these members.

    It is read whether checkpoints are on or off: resuming gives the uninterrupted run's files.

    It holds pickled objects (the agent whole), so ``weights_only=False``: it is this package's
    own file in the results folder, as trusted as the code that wrote it.
    """
    path = job.checkpoint_path
    if not path.exists():
        return None
    saved = torch.load(path, weights_only=False)
    return saved if saved.get("members") == job.keys else None

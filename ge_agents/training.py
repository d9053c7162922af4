"""Train S seeds of one agent in lockstep, each on its own env, and write tidy result rows.

The loop steps every seed's env once per lockstep step, feeds the batched agent, and reports each
finished episode. A seed that has finished its episodes keeps stepping (its batch-mates still
need the network) but is no longer reported, and its final state is the snapshot taken when it
finished, so no seed's results depend on which seeds share its batch.
"""

from __future__ import annotations

import csv
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from ge_agents.learner import Learner

EPISODES_PER_ITERATION = 20  # the paper's x axis: one iteration = 20 episodes
RESULT_COLUMNS = (
    "protocol",
    "env_id",
    "agent",
    "algorithm",
    "seed",
    "episode",
    "iteration",
    "return",
    "metric",
    "length",
    "env_steps",
    "wall_s",
    "phase",
)


@dataclass(frozen=True)
class Episode:
    """One finished episode of one seed; ``episode`` counts training episodes from 0."""

    seed: int
    episode: int
    phase: str  # "train", or "eval" for greedy episodes after an iteration
    episode_return: float
    length: int
    terminated: bool
    env_steps: int
    wall_s: float


def run_episode(act: Callable[[np.ndarray], Any], env: gym.Env, seed: int | None) -> tuple:
    """Play one episode with ``act(obs)``; return (return, length, terminated)."""
    obs, _ = env.reset(seed=seed)
    total, length, done, terminated = 0.0, 0, False, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(act(obs))
        total, length, done = total + float(reward), length + 1, terminated or truncated
    return total, length, bool(terminated)


def train_lockstep(
    agent: Learner,
    envs: Sequence[gym.Env],
    env_seeds: Sequence[int],
    episodes: int,
    on_episode: Callable[[Episode], None],
    eval_envs: Sequence[gym.Env] | None = None,
    eval_episodes: int = 0,
    episodes_per_iteration: int = EPISODES_PER_ITERATION,
    progress: bool = True,
    stop: Callable[[], bool] | None = None,
) -> list[dict[str, Any]]:
    """Train ``agent`` (batched, S seeds) for ``episodes`` episodes per seed.

    Env i is reset with ``env_seeds[i]`` once, then unseeded. After every
    ``episodes_per_iteration`` training episodes of a seed, ``eval_episodes`` greedy episodes
    (``explore=False``) run on ``eval_envs[i]`` (seeded with ``env_seeds[i]`` on first use);
    they draw no randomness from the agent and change nothing in it. ``stop()``, checked after
    every lockstep step, ends training early.

    Returns:
        Each seed's final agent state (``Learner.state(i)``), taken when it finished (or stopped).
    """
    if not agent.batched:
        raise ValueError("train_lockstep needs a batched agent: make_agent(..., seed=[...])")
    S = agent.num_seeds
    finals: list[dict[str, Any] | None] = [None] * S
    done_episodes, returns, lengths = np.zeros(S, int), np.zeros(S), np.zeros(S, int)
    obs = np.stack([env.reset(seed=int(s))[0] for env, s in zip(envs, env_seeds, strict=True)])
    eval_seeded = [False] * S
    start = time.perf_counter()
    bar = tqdm(total=S * episodes, desc=agent.algorithm.name, unit="ep", disable=not progress)

    def evaluate(i: int) -> None:
        def act(o):  # seed i's greedy action; the other seeds' rows are placeholders
            batch = obs.copy()
            batch[i] = o
            return agent.act(batch, explore=False)[i]

        for _ in range(eval_episodes):
            seed = None if eval_seeded[i] else int(env_seeds[i])
            eval_seeded[i] = True
            total, length, terminated = run_episode(act, eval_envs[i], seed)
            wall = time.perf_counter() - start
            episode = done_episodes[i] - 1
            record = Episode(
                agent.seeds[i], episode, "eval", total, length, terminated, agent.env_steps, wall
            )
            on_episode(record)

    while any(final is None for final in finals) and not (stop and stop()):
        actions = agent.act(obs)
        steps = [env.step(a) for env, a in zip(envs, actions, strict=True)]
        next_obs = np.stack([step[0] for step in steps])
        rewards = np.array([step[1] for step in steps], dtype=np.float64)
        terminated = np.array([step[2] for step in steps])
        truncated = np.array([step[3] for step in steps])
        agent.observe(obs, actions, rewards, next_obs, terminated, truncated)
        agent.update()
        returns += rewards
        lengths += 1
        for i in np.flatnonzero(terminated | truncated):
            if finals[i] is None:
                wall = time.perf_counter() - start
                on_episode(
                    Episode(
                        agent.seeds[i],
                        int(done_episodes[i]),
                        "train",
                        float(returns[i]),
                        int(lengths[i]),
                        bool(terminated[i]),
                        agent.env_steps,
                        wall,
                    )
                )
                done_episodes[i] += 1
                bar.update(1)
                if eval_episodes and done_episodes[i] % episodes_per_iteration == 0:
                    evaluate(i)
                if done_episodes[i] == episodes:
                    finals[i] = agent.state(int(i))
            next_obs[i], _ = envs[i].reset()
            returns[i], lengths[i] = 0.0, 0
        obs = next_obs
    bar.close()
    return [agent.state(i) if final is None else final for i, final in enumerate(finals)]


def result_row(
    episode: Episode,
    protocol: str,
    env_id: str,
    agent: str,
    algorithm: str,
    metric: float,
    episodes_per_iteration: int = EPISODES_PER_ITERATION,
) -> dict[str, Any]:
    """One row of the results schema (SPEC 4) for ``episode``."""
    return {
        "protocol": protocol,
        "env_id": env_id,
        "agent": agent,
        "algorithm": algorithm,
        "seed": episode.seed,
        "episode": episode.episode,
        "iteration": episode.episode // episodes_per_iteration,
        "return": episode.episode_return,
        "metric": metric,
        "length": episode.length,
        "env_steps": episode.env_steps,
        "wall_s": round(episode.wall_s, 3),
        "phase": episode.phase,
    }


def write_atomic(path: Path, write: Callable[[Any], None], mode: str = "w") -> None:
    """Write a file through ``write(handle)`` to a temp file, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, mode, newline="" if "b" not in mode else None) as f:
            write(f)
        os.replace(temp, path)
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise


def write_results_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write result rows with exactly ``RESULT_COLUMNS``, atomically."""

    def write(f) -> None:
        writer = csv.DictWriter(f, fieldnames=RESULT_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)

    write_atomic(path, write)

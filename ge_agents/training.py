"""Train S seeds of one agent in lockstep, each on its own env, and write tidy result rows.

The loop steps every seed's env once per lockstep step, feeds the batched agent, and reports each
finished episode. A seed that has finished its episodes keeps stepping (its batch-mates still
need the network) but is no longer reported, and its final state is the snapshot taken when it
finished, so no seed's results depend on which seeds share its batch.
"""

from __future__ import annotations

import copy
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


class ReplayableEnv(gym.Wrapper):
    """Keeps what rebuilds its env's state exactly: the reset's random state and the actions since.

    Gymnasium's MuJoCo envs do not pickle their simulation state (they are rebuilt from their
    constructor arguments), so a checkpoint stores, per env, the random state its current
    episode's reset drew from and the actions taken since; ``replay`` on a fresh env of the same
    ID redoes them, which reproduces the state exactly (the dynamics are deterministic).
    """

    def reset(self, **kwargs):
        """Reset, remembering the random state this reset draws from (None if seeded)."""
        seeded = kwargs.get("seed") is not None
        self.reset_kwargs = kwargs
        self.reset_rng = (
            None if seeded else copy.deepcopy(self.unwrapped.np_random.bit_generator.state)
        )
        self.actions = []
        return self.env.reset(**kwargs)

    def step(self, action):
        """Step, remembering the action."""
        self.actions.append(np.copy(action))
        return self.env.step(action)

    def replay_state(self) -> tuple:
        """(reset kwargs, random state before the reset, actions since): ``replay``'s input."""
        return self.reset_kwargs, self.reset_rng, list(self.actions)

    def replay(self, state: tuple) -> None:
        """Rebuild the state of the env whose ``replay_state()`` this was, on this fresh env."""
        kwargs, rng, actions = state
        if rng is not None:
            self.unwrapped.np_random.bit_generator.state = rng
        self.reset(**kwargs)
        for action in actions:
            self.step(action)


def _rng_state(env: gym.Env):
    """An env's numpy random state (None before its first seeded reset)."""
    generator = getattr(env.unwrapped, "_np_random", None)
    return None if generator is None else copy.deepcopy(generator.bit_generator.state)


@dataclass
class LockstepState:
    """Everything ``train_lockstep`` needs to go on from a step as if it had never stopped."""

    obs: np.ndarray
    finished: np.ndarray
    done_episodes: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    env_steps: int
    elapsed: float
    finals: list
    iterations_saved: int
    envs: list
    """Each training env's ``ReplayableEnv.replay_state()``."""
    eval_rngs: list
    """Each eval env's numpy random state (eval episodes run whole, between steps)."""


def train_lockstep(
    agent: Any,
    envs: Sequence[gym.Env],
    env_seeds: Sequence[int],
    episodes: int,
    on_episode: Callable[[Episode], None],
    eval_envs: Sequence[gym.Env] | None = None,
    eval_episodes: int = 0,
    episodes_per_iteration: int = EPISODES_PER_ITERATION,
    progress: bool = True,
    stop: Callable[[], bool] | None = None,
    seeds: Sequence[int] | None = None,
    eval_env_seeds: Sequence[int] | None = None,
    checkpoint: Callable[[LockstepState], None] | None = None,
    checkpoint_every: int = 0,
    checkpoint_seconds: float = 0.0,
    resume: LockstepState | None = None,
) -> list[dict[str, Any] | None]:
    """Train a batched ``agent`` (S seeds, one env each) for ``episodes`` episodes per seed.

    ``agent`` needs only ``act(obs, explore)``, ``observe(...)`` and ``update()`` over arrays with
    a leading axis of S (a batched ``Learner`` has them); ``state(i)``, if it has one, is taken
    when seed i finishes. Env i is reset with ``env_seeds[i]`` once, then unseeded. After every
    ``episodes_per_iteration`` training episodes of a seed, ``eval_episodes`` greedy episodes
    (``explore=False``) run on ``eval_envs[i]``, first reset with ``eval_env_seeds[i]`` (default
    ``env_seeds[i]``); they draw no randomness from a ``Learner`` and change nothing in it.
    ``stop()``, checked after every lockstep step, ends training early. ``seeds`` labels the
    reported episodes (default ``agent.seeds``).

    Checkpoints: with ``checkpoint_every`` = N, ``checkpoint(state)`` is called after the step at
    which every seed has finished another N iterations, and with ``checkpoint_seconds`` = T after
    the first step T seconds or more after the last call (or the start); the caller saves the
    state with the agent (and whatever ``on_episode`` keeps). ``resume=state``, with that agent
    restored and fresh envs (and eval envs) made as before, goes on from there exactly, from
    whichever step the state was taken at.

    Returns:
        Each seed's final ``agent.state(i)`` (None without ``state``), taken when it finished.
    """
    S = len(envs)
    if eval_episodes and (eval_envs is None or len(eval_envs) != S):
        raise ValueError(f"eval_episodes={eval_episodes} needs eval_envs, one per env ({S})")
    seeds = list(agent.seeds if seeds is None else seeds)
    eval_env_seeds = list(env_seeds if eval_env_seeds is None else eval_env_seeds)
    snapshot = getattr(agent, "state", None)
    if checkpoint or resume:  # only a checkpoint needs what rebuilds each env's state
        envs = [ReplayableEnv(env) for env in envs]
    if resume is None:
        obs = np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, env_seeds, strict=True)])
        state = LockstepState(
            obs,
            np.zeros(S, bool),
            np.zeros(S, int),
            np.zeros(S),
            np.zeros(S, int),
            0,
            0.0,
            [None] * S,
            0,
            [],
            [],
        )
    else:
        state = resume
        for env, replay in zip(envs, state.envs, strict=True):
            env.replay(replay)
        for env, rng in zip(eval_envs or [], state.eval_rngs, strict=False):
            if rng is not None:
                env.unwrapped.np_random.bit_generator.state = rng
    finals, finished, done_episodes = state.finals, state.finished, state.done_episodes
    returns, lengths, obs = state.returns, state.lengths, state.obs
    start = time.perf_counter() - state.elapsed
    saved_at = time.perf_counter()  # when checkpoint_seconds started counting
    bar = tqdm(total=S * episodes, unit="ep", disable=not progress, leave=False)
    bar.update(int(np.minimum(done_episodes, episodes).sum()))

    def report(i: int, phase: str, total: float, length: int, terminated: bool) -> None:
        episode = int(done_episodes[i]) - 1  # an eval row carries its iteration's last episode
        wall = time.perf_counter() - start
        on_episode(
            Episode(seeds[i], episode, phase, total, length, terminated, state.env_steps, wall)
        )

    def evaluate(i: int) -> None:
        def act(o):  # seed i's greedy action; the other seeds' rows are placeholders
            batch = obs.copy()
            batch[i] = o
            return agent.act(batch, explore=False)[i]

        for k in range(eval_episodes):
            first = done_episodes[i] == episodes_per_iteration and k == 0
            result = run_episode(act, eval_envs[i], int(eval_env_seeds[i]) if first else None)
            report(i, "eval", *result)

    def save() -> None:
        state.obs, state.elapsed = obs, time.perf_counter() - start
        state.envs = [env.replay_state() for env in envs]
        state.eval_rngs = [_rng_state(env) for env in eval_envs or []]
        checkpoint(state)

    while not finished.all() and not (stop and stop()):
        actions = agent.act(obs)
        steps = [env.step(a) for env, a in zip(envs, actions, strict=True)]
        next_obs = np.stack([step[0] for step in steps])
        rewards = np.array([step[1] for step in steps], dtype=np.float64)
        terminated = np.array([step[2] for step in steps])
        truncated = np.array([step[3] for step in steps])
        agent.observe(obs, actions, rewards, next_obs, terminated, truncated)
        agent.update()
        state.env_steps += 1
        returns += rewards
        lengths += 1
        for i in np.flatnonzero(terminated | truncated):
            if not finished[i]:
                done_episodes[i] += 1
                report(i, "train", float(returns[i]), int(lengths[i]), bool(terminated[i]))
                bar.update(1)
                if eval_episodes and done_episodes[i] % episodes_per_iteration == 0:
                    evaluate(i)
                if done_episodes[i] == episodes:
                    finished[i] = True
                    finals[i] = snapshot(int(i)) if snapshot else None
            next_obs[i], _ = envs[i].reset()
            returns[i], lengths[i] = 0.0, 0
        obs = next_obs
        iterations = int(done_episodes.min()) // episodes_per_iteration
        if checkpoint and not finished.all():
            every = checkpoint_every and iterations >= state.iterations_saved + checkpoint_every
            timed = checkpoint_seconds and time.perf_counter() - saved_at >= checkpoint_seconds
            if every or timed:
                state.iterations_saved = iterations
                save()
                saved_at = time.perf_counter()
    bar.close()
    if snapshot:
        finals = [snapshot(i) if final is None else final for i, final in enumerate(finals)]
    return finals


def result_row(
    episode: Episode,
    protocol: str,
    env_id: str,
    agent: str,
    algorithm: str,
    metric: float,
    episodes_per_iteration: int = EPISODES_PER_ITERATION,
) -> dict[str, Any]:
    """One row of the results schema for ``episode``."""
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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, write: Callable[[Any], None], mode: str = "w") -> None:
    """Write a file through ``write(handle)`` to a temp file, then rename it into place.

    The file gets the mode ``open`` would give it (0666 less the umask), not the temp file's
    0600, so collaborators on a shared disk can read results.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.chmod(temp, 0o666 & ~_umask())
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

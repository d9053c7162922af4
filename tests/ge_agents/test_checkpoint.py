"""A lockstep run checkpointed, then resumed on fresh envs, goes on exactly as if never stopped."""

import io

import gymnasium as gym
import numpy as np
import pytest
import torch

import ge_envs  # noqa: F401
from ge_agents import make_agent, training
from ge_agents.training import train_lockstep


def setup(algorithm, env_id, seeds):
    envs = [gym.make(env_id) for _ in seeds]
    eval_envs = [gym.make(env_id) for _ in seeds]
    config = {"learning_starts": 50, "hidden_sizes": (16, 16)}
    agent = make_agent(algorithm, envs[0].observation_space, envs[0].action_space, config, seeds)
    return agent, envs, eval_envs


class Clock:
    """A ``time`` whose ``perf_counter`` moves 10 ms a call: a timed checkpoint every ~200 steps."""

    def __init__(self):
        self.now = 0.0

    def perf_counter(self) -> float:
        self.now += 0.01
        return self.now


EVERY_ITERATION, TIMED = {"checkpoint_every": 1}, {"checkpoint_seconds": 2.0}


@pytest.mark.parametrize(
    "algorithm, env_id, trigger",
    [
        ("ge", "SparseCartPole-v0", EVERY_ITERATION),
        ("dqn", "ChainMDP-v0", EVERY_ITERATION),
        ("ddpg-ge", "InvertedPendulum-v5", EVERY_ITERATION),
        ("ge", "SparseCartPole-v0", TIMED),
    ],
    ids=["ge", "dqn", "ddpg-ge", "ge-timed"],
)
def test_resuming_from_a_checkpoint_gives_the_uninterrupted_run(
    algorithm, env_id, trigger, monkeypatch
):
    if trigger is TIMED:
        monkeypatch.setattr(training, "time", Clock())
    seeds, episodes, per_iteration = [3, 4], 12, 3
    options = dict(eval_episodes=1, episodes_per_iteration=per_iteration, progress=False)
    agent, envs, eval_envs = setup(algorithm, env_id, seeds)
    rows, saved = [], []

    def checkpoint(state):
        if not saved:  # the first one, taken mid-run
            buffer = io.BytesIO()
            torch.save({"agent": agent, "loop": state, "rows": list(rows)}, buffer)
            saved.append(buffer.getvalue())

    train_lockstep(
        agent,
        envs,
        seeds,
        episodes,
        rows.append,
        eval_envs=eval_envs,
        checkpoint=checkpoint,
        **trigger,
        **options,
    )
    assert saved and len(rows) > 0
    restored = torch.load(io.BytesIO(saved[0]), weights_only=False)
    _, fresh_envs, fresh_eval_envs = setup(algorithm, env_id, seeds)
    resumed_rows = restored["rows"]
    assert 0 < len(resumed_rows) < len(rows)
    if trigger is TIMED:  # taken within an episode, not where an iteration ends
        assert restored["loop"].lengths.any()
    train_lockstep(
        restored["agent"],
        fresh_envs,
        seeds,
        episodes,
        resumed_rows.append,
        eval_envs=fresh_eval_envs,
        resume=restored["loop"],
        **options,
    )

    def strip(episodes):  # wall time differs between the two runs, nothing else may
        return [
            (e.seed, e.episode, e.phase, e.episode_return, e.length, e.env_steps) for e in episodes
        ]

    assert strip(resumed_rows) == strip(rows)
    assert torch.equal(restored["agent"].online.phi, agent.online.phi)
    resumed, whole = restored["agent"].diagnostics(0), agent.diagnostics(0)  # the training log
    assert resumed["mean_abs_q"] == whole["mean_abs_q"]  # reads the replay buffer's latest rows
    np.testing.assert_array_equal(restored["agent"].rngs[0].random(3), agent.rngs[0].random(3))

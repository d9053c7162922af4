"""Agent throughput against Stable-Baselines3's DQN, in one process; prints ratios.

    pip install -c constraints.txt -e '.[bench]'
    python bench/agents.py [--steps N]

Every agent uses the same 2 x 100 ReLU MLP, batch 64, one gradient step per env step, Adam at
1e-3, target copy every 100 steps, and trains on ChainMDP-v0 (n=50) and CartPole-v1. Ours run
with 1 seed and with 8 seeds in lockstep. Timing starts after ``learning_starts`` = 500 steps, so
every measured step includes a gradient step. One torch thread, denormals flushed.

Goals (issue 3): ours >= 2x SB3 DQN with one seed; >= 10x SB3's env-steps/s per core with 8
lockstep seeds; ``ge`` costs <= 1.5x our ``dqn``.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch

import ge_envs
from ge_agents import make_agent
from ge_agents.training import train_lockstep

WARMUP = 500
TASKS = {"ChainMDP-v0": {"n": 50}, "CartPole-v1": {}}


def sb3_dqn_rate(env_id: str, kwargs: dict, steps: int) -> float:
    """Env-steps/s of SB3's DQN with the shared settings, after its warm-up."""
    from stable_baselines3 import DQN

    model = DQN(
        "MlpPolicy",
        gym.make(env_id, **kwargs),
        learning_rate=1e-3,
        buffer_size=100_000,
        learning_starts=WARMUP,
        batch_size=64,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=100,
        policy_kwargs={"net_arch": [100, 100]},
        device="cpu",
        seed=0,
    )
    model.learn(WARMUP + 100)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def our_rate(algorithm: str, env_id: str, kwargs: dict, seeds: int, steps: int) -> float:
    """Env-steps/s (summed over seeds) of our ``algorithm`` with ``seeds`` in lockstep."""
    envs = [gym.make(env_id, **kwargs) for _ in range(seeds)]
    config = {"learning_starts": WARMUP, "buffer_size": 100_000}
    space = envs[0]
    agent = make_agent(
        algorithm, space.observation_space, space.action_space, config, seed=list(range(seeds))
    )
    marks = {}

    def stop() -> bool:
        if agent.env_steps == WARMUP + 100:
            marks["start"] = time.perf_counter()
        return agent.env_steps >= WARMUP + 100 + steps // seeds

    train_lockstep(
        agent, envs, list(range(seeds)), 10**9, lambda e: None, progress=False, stop=stop
    )
    return (agent.env_steps - WARMUP - 100) * seeds / (time.perf_counter() - marks["start"])


def main() -> None:
    """Measure every agent on every task and print the rates and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="measured env steps per run")
    steps = parser.parse_args().steps
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    for env_id, kwargs in TASKS.items():
        sb3 = sb3_dqn_rate(env_id, kwargs, steps)
        ours = {
            (algorithm, seeds): our_rate(algorithm, env_id, kwargs, seeds, steps)
            for algorithm in ("dqn", "ge")
            for seeds in (1, 8)
        }
        print(f"\n{env_id} {kwargs or ''}: SB3 DQN {sb3:,.0f} env-steps/s")
        for (algorithm, seeds), rate in ours.items():
            print(
                f"  ours {algorithm:4} x{seeds}: {rate:8,.0f} env-steps/s = {rate / sb3:5.2f}x SB3"
            )
        for seeds in (1, 8):
            cost = ours["dqn", seeds] / ours["ge", seeds]
            print(f"  ge costs {cost:.2f}x our dqn with {seeds} seed(s) (goal <= 1.5)")
        print("  goals: dqn x1 >= 2x SB3; x8 >= 10x SB3 (one core)")


if __name__ == "__main__":
    main()

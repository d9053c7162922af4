"""Environment throughput against peers run in the same process; prints ratios.

    python bench/envs.py [--seconds S]

1. ChainMDP-v0 (n=100) single env beside Gymnasium's CartPole-v1, both through ``gym.make``.
2. ``gym.make_vec("ChainMDP-v0", num_envs=1024, n=100)`` beside a plain numpy loop over the 1024
   chains doing the same dynamics one env at a time.
3. Each sparse task beside its base task (the SparseReward wrapper's overhead).

Goals (issue 2): chain single >= CartPole-v1; vector >= 1.5x the loop and >= 10M env-steps/s;
sparse overhead <= 3%.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ge_envs
from ge_envs.chain_mdp import START_STATE, chain_tables, episode_length

N, NUM_ENVS = 100, 1024


ROUNDS = 5


def rate(step, seconds: float) -> float:
    """Call ``step()`` (which returns the env-steps it took) for ``seconds``; env-steps/s."""
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        count += step()
    return count / elapsed


def compare(ours, peer, seconds: float) -> tuple[float, float]:
    """Best rate of each of two steppers over interleaved rounds, so drift hits both alike."""
    rates = [(rate(ours, seconds / ROUNDS), rate(peer, seconds / ROUNDS)) for _ in range(ROUNDS)]
    return max(r[0] for r in rates), max(r[1] for r in rates)


def single_env_stepper(env: gym.Env, seed: int = 0):
    """Return a step function for one env with pre-drawn random actions and autoreset."""
    env.reset(seed=seed)
    actions = [env.action_space.sample() for _ in range(4096)]
    index = 0

    def step() -> int:
        nonlocal index
        _, _, terminated, truncated, _ = env.step(actions[index % 4096])
        index += 1
        if terminated or truncated:
            env.reset()
        return 1

    return step


def vector_chain_stepper(seed: int = 0):
    """Return a step function for the native vector chain."""
    envs = gym.make_vec("ChainMDP-v0", num_envs=NUM_ENVS, n=N)
    envs.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 2, size=(64, NUM_ENVS))
    index = 0

    def step() -> int:
        nonlocal index
        envs.step(actions[index % 64])
        index += 1
        return NUM_ENVS

    return step


def numpy_loop_stepper(seed: int = 0):
    """Return a step function that steps the same 1024 chains one env at a time with numpy."""
    next_state, reward, observation = chain_tables(N, "thermometer")
    states, steps, max_steps = [START_STATE] * NUM_ENVS, 0, episode_length(N)
    actions = np.random.default_rng(seed).integers(0, 2, size=(64, NUM_ENVS))
    index = 0

    def step() -> int:
        nonlocal index, steps
        row = actions[index % 64]
        obs, rewards = np.empty((NUM_ENVS, N), np.float32), np.empty(NUM_ENVS)
        for i in range(NUM_ENVS):
            rewards[i] = reward[states[i]]
            states[i] = next_state[states[i], row[i]]
            obs[i] = observation[states[i]]
        steps, index = steps + 1, index + 1
        if steps == max_steps:
            states[:], steps = [START_STATE] * NUM_ENVS, 0
        return NUM_ENVS

    return step


def report(name: str, ours: float, peer_name: str, peer: float, goal: str) -> None:
    """Print one comparison line."""
    rates = f"{ours:14,.0f}/s  {peer_name:24} {peer:14,.0f}/s"
    print(f"{name:34} {rates}  ratio {ours / peer:6.3f}  {goal}")


def main() -> None:
    """Run the three comparisons."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="time per comparison")
    seconds = parser.parse_args().seconds
    gym.register_envs(ge_envs)

    chain, cartpole = compare(
        single_env_stepper(gym.make("ChainMDP-v0", n=N)),
        single_env_stepper(gym.make("CartPole-v1")),
        seconds,
    )
    report("ChainMDP-v0 n=100 (single)", chain, "CartPole-v1", cartpole, "goal >= 1")

    vector, loop = compare(vector_chain_stepper(), numpy_loop_stepper(), seconds)
    report(f"ChainMDP-v0 n=100 vec x{NUM_ENVS}", vector, "numpy loop", loop, "goal >= 1.5")
    print(f"{'':34} vector chain: {vector / 1e6:.1f}M env-steps/s (goal >= 10M)")

    for env_id, task in ge_envs.SPARSE_TASKS.items():
        sparse, base = compare(
            single_env_stepper(gym.make(env_id)),
            single_env_stepper(gym.make(task.base_id)),
            seconds,
        )
        report(env_id, sparse, task.base_id, base, "goal >= 0.97")


if __name__ == "__main__":
    main()

"""DDPG throughput: Stable-Baselines3's DDPG against our three variants, in one process.

    pip install -c constraints.txt -e '.[bench]'
    python -m bench.ddpg [--steps N] [--seeds 1 8]

Every agent trains on InvertedPendulum-v5 with 2 x 100 ReLU MLPs for actor and critic, batch
64, one gradient step per env step, Adam at 1e-3 for actor and critic, tau 0.005 and Gaussian
action noise of std 0.1 for ``ddpg``. Ours run with 1 and 8 seeds in lockstep. Timing starts
after the ``learning_starts`` = 500 warm-up steps, so every measured step includes a gradient
step. One torch thread, denormals flushed.

Goals: ``ddpg`` >= 2x SB3's DDPG with one seed and >= 8x with 8 seeds (one core); ``ddpg-ge``
<= 2.5x the cost of our ``ddpg`` at 8 seeds.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from bench.agents import BATCH, WARMUP, our_rate
from ge_agents import make_agent

ENV_ID = "InvertedPendulum-v5"
VARIANTS = ("ddpg", "ddpg-noisynet", "ddpg-ge")


def sb3_ddpg_rate(steps: int) -> float:
    """Env-steps/s of SB3's DDPG with the shared settings, after its warm-up."""
    import time

    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make(ENV_ID)
    noise = NormalActionNoise(np.zeros(1), 0.1 * env.action_space.high)
    model = DDPG(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=100_000,
        learning_starts=WARMUP,
        batch_size=BATCH,
        tau=0.005,
        train_freq=1,
        gradient_steps=1,
        action_noise=noise,
        policy_kwargs={"net_arch": [100, 100]},
        device="cpu",
        seed=0,
    )
    model.learn(WARMUP + 100)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def our_ddpg_rate(algorithm: str, seeds: int, steps: int) -> float:
    """Env-steps/s (summed over seeds) of our ``algorithm`` with ``seeds`` in lockstep."""
    envs = [gym.make(ENV_ID) for _ in range(seeds)]
    config = {"learning_starts": WARMUP, "buffer_size": 100_000, "batch_size": BATCH}
    agent = make_agent(
        algorithm, envs[0].observation_space, envs[0].action_space, config, list(range(seeds))
    )
    return our_rate(agent, envs, steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed env steps per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 8])
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    sb3 = sb3_ddpg_rate(args.steps)
    print(f"{ENV_ID}: SB3 DDPG {sb3:,.0f} env-steps/s")
    print(f"  {'agent':15} {'seeds':>5} {'env-steps/s':>12} {'x SB3':>7} {'cost / ddpg':>12}")
    for seeds in args.seeds:
        rates = {name: our_ddpg_rate(name, seeds, args.steps) for name in VARIANTS}
        for name, rate in rates.items():
            print(
                f"  {name:15} {seeds:>5} {rate:12,.0f} {rate / sb3:7.2f} "
                f"{rates['ddpg'] / rate:12.2f}"
            )


if __name__ == "__main__":
    main()

"""GE's step with ``ge_agents.fused`` and with torch's ops alone, in one process.

    python -m bench.fused [--algorithms ge ge-categorical ddpg-ge] [--seeds 1 8] [--rounds 3]

Each round trains every configuration twice, with the library and without (the torch fallback),
on ``bench/agents.py``'s tasks and settings (the 50-state chain; InvertedPendulum-v5 for the
``ddpg`` family); the best rate of the rounds is kept. Prints env-steps/s both ways and their
ratio. The two ways give the same numbers bit for bit (``tests/ge_agents/test_fused.py``), so
the ratio is the library's whole effect.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import torch

import ge_envs
from bench.agents import ACTOR_CRITIC_TASK, TASKS, make_our_agent, our_rate
from ge_agents import ALGORITHMS, fused


def task(name: str) -> tuple[str, dict]:
    """The env id and kwargs ``bench/agents.py`` trains ``name`` on (the first value task)."""
    if ALGORITHMS[name].actor_critic:
        return ACTOR_CRITIC_TASK, {}
    env_id = next(iter(TASKS))
    return env_id, TASKS[env_id]


def main() -> None:
    """Print env-steps/s with the library and without, and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithms", nargs="+", default=["ge", "ge-categorical", "ddpg-ge"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--steps", type=int, default=2000, help="measured env steps per run")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    if fused.status() != "on":
        raise SystemExit(f"ge_agents.fused is {fused.status()}: nothing to compare")
    print("  agent               seeds  fused env-steps/s  torch ops  ratio")
    for name in args.algorithms:
        env_id, kwargs = task(name)
        for seeds in args.seeds:
            best = {True: 0.0, False: 0.0}
            for _ in range(args.rounds):
                for on in (True, False):
                    fused.enable(on)
                    agent, envs = make_our_agent(name, env_id, kwargs, seeds)
                    rate = our_rate(agent, envs, max(args.steps, 100 * seeds))
                    best[on] = max(best[on], rate)
            fused.enable(True)
            print(
                f"  {name:19} {seeds:5}  {best[True]:17,.0f}  {best[False]:9,.0f}  "
                f"{best[True] / best[False]:5.2f}"
            )


if __name__ == "__main__":
    main()

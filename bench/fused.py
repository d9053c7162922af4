"""GE's step with ``ge_agents.fused`` and with torch's ops alone, in one process.

    python -m bench.fused [--algorithms ge ge-categorical ddpg-ge] [--seeds 1 8] [--rounds 9]

Each round trains a configuration twice, with the library and without (the torch fallback),
back to back and in alternating order, on ``bench/agents.py``'s tasks and settings (the 50-state
chain; InvertedPendulum-v5 for the ``ddpg`` family). Prints the best env-steps/s each way and the
median, lowest and highest of the rounds' ratios: a pair's two runs share the machine's state of
the moment, so the median ratio holds where the machine's speed drifts between rounds. The two
ways give the same numbers bit for bit (``tests/ge_agents/test_fused.py``), so the ratio is the
library's whole effect.
"""

from __future__ import annotations

import argparse
import statistics

import gymnasium as gym
import torch

import ge_envs
from bench.agents import first_task, make_our_agent, our_rate
from ge_agents import fused


def main() -> None:
    """Print env-steps/s with the library and without, and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithms", nargs="+", default=["ge", "ge-categorical", "ddpg-ge"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--steps", type=int, default=1000, help="measured env steps per run")
    parser.add_argument("--rounds", type=int, default=9)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    if fused.status() != "on":
        raise SystemExit(f"ge_agents.fused is {fused.status()}: nothing to compare")
    print("  agent               seeds  fused env-steps/s  torch ops  ratio (median, range)")
    for name in args.algorithms:
        env_id, kwargs = first_task(name)
        for seeds in args.seeds:
            best, ratios = {True: 0.0, False: 0.0}, []
            for round_ in range(args.rounds):
                rates = {}
                for on in (True, False) if round_ % 2 == 0 else (False, True):
                    fused.enable(on)
                    agent, envs = make_our_agent(name, env_id, kwargs, seeds)
                    rates[on] = our_rate(agent, envs, max(args.steps, 100 * seeds))
                    best[on] = max(best[on], rates[on])
                ratios.append(rates[True] / rates[False])
            fused.enable(True)
            print(
                f"  {name:19} {seeds:5}  {best[True]:17,.0f}  {best[False]:9,.0f}  "
                f"{statistics.median(ratios):5.2f} ({min(ratios):.2f}-{max(ratios):.2f})"
            )


if __name__ == "__main__":
    main()

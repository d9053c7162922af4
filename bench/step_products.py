"""Each batched product of a training step, timed inside the step and alone, in one process.

    python -m bench.step_products [--algorithm ge] [--seeds 8]

Trains ``--algorithm`` on ``bench/agents.py``'s first task (the 50-state chain; the ``ddpg``
family on InvertedPendulum-v5) with its settings, and times every ``torch.baddbmm`` and
``torch.bmm`` call once updates have begun (acting included). It then calls each distinct product
(the same shapes and strides) alone, 50 times in a row, best of 5. Prints, per product, its calls
per env step, its median time inside the step and its time alone, and both summed over a step:
the gap is what the rest of the step's data costs the products (they find their operands in a
slower cache than when they run back to back), since the calls are the same.
"""

from __future__ import annotations

import argparse
import collections
import time

import gymnasium as gym
import torch

import ge_envs
from bench.agents import WARMUP, best_time, first_task, make_our_agent, our_rate

PRODUCTS = ("baddbmm", "bmm")
STEPS = 600
"""Lockstep steps after ``bench/agents.py``'s timed start (100 after updates begin)."""


def layout(args) -> tuple:
    """The shapes and strides of a product's tensors (``out=`` last where given)."""
    return tuple((tuple(a.shape), a.stride()) for a in args)


def record_products(agent, envs) -> tuple[dict, dict]:
    """Train ``agent`` with every product timed, from when its updates begin.

    Returns the seconds of each call and one copy of the arguments, keyed by (product, layout).
    """
    times, arguments, originals = collections.defaultdict(list), {}, {}

    def timed(name):
        product = originals[name]

        def call(*args, out=None):
            start = time.perf_counter()
            result = product(*args, out=out)
            seconds = time.perf_counter() - start
            if agent.env_steps > WARMUP:
                tensors = (*args, result) if out is not None else args  # out= as the last
                key = (name, layout(tensors), out is not None)
                times[key].append(seconds)
                if key not in arguments:  # copies with the same layout, for the solo calls
                    copies = zip(tensors, key[1], strict=True)
                    arguments[key] = [torch.empty_strided(*k).copy_(a) for a, k in copies]
            return result

        return call

    for name in PRODUCTS:
        originals[name] = getattr(torch, name)
        setattr(torch, name, timed(name))
    try:
        our_rate(agent, envs, STEPS * len(envs))  # to WARMUP + 100 + STEPS env steps
    finally:
        for name, product in originals.items():
            setattr(torch, name, product)
    return times, arguments


def main() -> None:
    """Print each product's time inside the step and alone."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", default="ge")
    parser.add_argument("--seeds", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    env_id, kwargs = first_task(args.algorithm)
    agent, envs = make_our_agent(args.algorithm, env_id, kwargs, args.seeds)
    times, arguments = record_products(agent, envs)
    steps = agent.env_steps - WARMUP
    print("product  calls/step  in step us  alone us  layout ((shape, strides) per argument)")
    inside = alone = 0.0
    for key, seconds in sorted(times.items(), key=lambda item: -sum(item[1])):
        name, shapes, into_out = key
        operands, out = arguments[key], None
        if into_out:
            *operands, out = operands
        product = getattr(torch, name)
        solo = best_time(lambda p=product, operands=operands, out=out: p(*operands, out=out))
        median = sorted(seconds)[len(seconds) // 2]
        per_step = len(seconds) / steps
        inside, alone = inside + median * per_step, alone + solo * per_step
        print(f"{name:8} {per_step:10.2f}  {median * 1e6:10.1f}  {solo * 1e6:8.1f}  {shapes}")
    print(f"a step's products: {inside * 1e3:.2f} ms inside the step, {alone * 1e3:.2f} ms alone")


if __name__ == "__main__":
    main()

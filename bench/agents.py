"""Agent throughput against Stable-Baselines3 and against each step's floor, in one process.

    pip install -c constraints.txt -e '.[bench]'
    python bench/agents.py [--steps N] [--algorithms dqn ge ddpg] [--seeds 1 8] [--tasks ...]

Every agent uses 2 x 100 ReLU MLPs, batch 64, one gradient step per env step, Adam at 1e-3 and
a buffer of 100k transitions. The value learners train on ChainMDP-v0 (n=50) and CartPole-v1
against SB3's DQN (target copy every 100 steps); the ``ddpg`` family trains on
InvertedPendulum-v5 against SB3's DDPG (tau 0.005, Gaussian action noise of std 0.1 for
``ddpg``). Ours run with 1, 8 and 16 seeds in lockstep. Timing starts 100 steps after
``learning_starts`` = 500, so every measured step includes a gradient step. One torch thread,
denormals flushed.

The floor of a configuration is what one of its lockstep steps cannot avoid, timed here on its
own shapes: its bare batched matrix products (online and target forward, dW and dx per layer;
twice as many for GE's and the factorized layers, whose variance or noise path is a second
product; once for NoisyNet's independent layer, which draws its weights and multiplies once;
only the blocks of Bootstrapped DQN's block-diagonal output layer; for the ``ddpg`` family also
the actor's and the actor's pass back through one sampled critic) plus its standard normals
(one per-seed draw into a reused buffer). Efficiency = floor / step time.

Goals: with 8 seeds, ``ge`` >= 5x SB3 DQN's env-steps/s at efficiency >= 0.6, ``dqn`` >= 12x,
``bdqn`` at efficiency >= 0.5; with one seed, ``dqn`` >= 3x SB3 and ``ge`` >= 2x.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch

import ge_envs
from ge_agents import ALGORITHMS, fused, make_agent
from ge_agents.posteriors import GroupedLinear, IndependentLinear
from ge_agents.training import train_lockstep

WARMUP = 500
BATCH = 64
TASKS = {"ChainMDP-v0": {"n": 50}, "CartPole-v1": {}}
"""The value learners' tasks; the ``ddpg`` family's is ``ACTOR_CRITIC_TASK``."""
ACTOR_CRITIC_TASK = "InvertedPendulum-v5"
VARIANTS = {"noisynet-factorized": ("noisynet", {"noise": "factorized"})}
"""Benchmarked configurations besides the value learners of ``ge_agents.ALGORITHMS``."""
DEFAULT_ALGORITHMS = [
    *("dqn", "noisynet", "ge", "bdqn", "c51", "ge-categorical"),
    *("ddpg", "ddpg-noisynet", "ddpg-ge"),
]


def sb3_rate(name: str, env: gym.Env, steps: int, **settings) -> float:
    """Env-steps/s of SB3's ``name`` (DQN, DDPG): the shared settings, then ``settings``."""
    import stable_baselines3

    model = getattr(stable_baselines3, name)(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=100_000,
        learning_starts=WARMUP,
        batch_size=BATCH,
        train_freq=1,
        gradient_steps=1,
        policy_kwargs={"net_arch": [100, 100]},
        device="cpu",
        seed=0,
        **settings,
    )
    model.learn(WARMUP + 100)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def sb3_dqn_rate(env_id: str, kwargs: dict, steps: int) -> float:
    """SB3's DQN, its target copied every 100 steps."""
    return sb3_rate("DQN", gym.make(env_id, **kwargs), steps, target_update_interval=100)


def sb3_ddpg_rate(env_id: str, steps: int) -> float:
    """SB3's DDPG, tau 0.005, Gaussian action noise of std 0.1 of the action bound."""
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make(env_id)
    noise = NormalActionNoise(np.zeros(env.action_space.shape), 0.1 * env.action_space.high)
    return sb3_rate("DDPG", env, steps, tau=0.005, action_noise=noise)


def algorithm_and_config(name: str) -> tuple[str, dict]:
    """The algorithm and config of ``name``: an algorithm at its defaults or a ``VARIANTS`` key."""
    return VARIANTS.get(name, (name, {}))


def first_task(name: str) -> tuple[str, dict]:
    """The env id and kwargs of the first task ``name`` is benchmarked on here."""
    if ALGORITHMS[algorithm_and_config(name)[0]].actor_critic:
        return ACTOR_CRITIC_TASK, {}
    env_id = next(iter(TASKS))
    return env_id, TASKS[env_id]


def make_our_agent(name: str, env_id: str, kwargs: dict, seeds: int):
    """Our agent ``name`` (an algorithm, or a key of ``VARIANTS``) and one env per seed."""
    algorithm, config = algorithm_and_config(name)
    envs = [gym.make(env_id, **kwargs) for _ in range(seeds)]
    config = {**config, "learning_starts": WARMUP, "buffer_size": 100_000, "batch_size": BATCH}
    agent = make_agent(
        algorithm, envs[0].observation_space, envs[0].action_space, config, list(range(seeds))
    )
    return agent, envs


def our_rate(agent, envs, steps: int, warmup: int = WARMUP) -> float:
    """Env-steps/s (summed over seeds) of ``agent`` training on ``envs`` in lockstep.

    Timed from 100 lockstep steps after ``warmup`` (the agent's ``learning_starts``) on.
    """
    seeds, marks = len(envs), {}

    def stop() -> bool:
        if agent.env_steps == warmup + 100:
            marks["start"] = time.perf_counter()
        return agent.env_steps >= warmup + 100 + steps // seeds

    train_lockstep(
        agent, envs, list(range(seeds)), 10**9, lambda e: None, progress=False, stop=stop
    )
    return (agent.env_steps - warmup - 100) * seeds / (time.perf_counter() - marks["start"])


def best_time(fn, calls: int = 50, rounds: int = 5) -> float:
    """Best over ``rounds`` of the mean seconds per call of ``fn``, after a warm-up."""
    for _ in range(5):
        fn()
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def layer_products(seeds: int, n_in: int, n_out: int, first: bool) -> float:
    """Seconds of one layer's products in a step: online and target forward, dW, dx."""
    x, w = torch.randn(seeds, BATCH, n_in), torch.randn(seeds, n_in, n_out)
    g = torch.randn(seeds, BATCH, n_out)
    total = 2 * best_time(lambda: torch.bmm(x, w))
    total += best_time(lambda: torch.bmm(x.transpose(1, 2), g))
    if not first:  # no dx for the observations
        total += best_time(lambda: torch.bmm(g, w.transpose(1, 2)))
    return total


def layer_floor(seeds: int, layer, first: bool) -> float:
    """Seconds of one layer's unavoidable products, as the layer computes them.

    A block-diagonal ``GroupedLinear`` is its blocks' products; GE's and the factorized layer
    carry a second product path (the variances, the noise); the independent layer draws its
    weights and multiplies once.
    """
    if isinstance(layer, GroupedLinear):
        return layer_products(seeds * layer.groups, layer.group_in, layer.group_out, first)
    paths = 2 if layer.scale_shapes() and not isinstance(layer, IndependentLinear) else 1
    return paths * layer_products(seeds, layer.in_features, layer.out_features, first)


def product_floor(agent) -> float:
    """Seconds of one step's bare batched products on the agent's layer shapes.

    An actor-critic step adds its actor's products and, for the actor's gradient, one pass
    forward and back through a sampled critic (plain weights: one product path each way).
    """
    seeds, critic = agent.num_seeds, agent.online.layers
    total = sum(layer_floor(seeds, layer, i == 0) for i, layer in enumerate(critic))
    if agent.acting.continuous:
        actor = agent.actor.layers
        total += sum(layer_floor(seeds, layer, i == 0) for i, layer in enumerate(actor))
        total += sum(held_pass(seeds, layer.in_features, layer.out_features) for layer in critic)
    return total


def held_pass(seeds: int, n_in: int, n_out: int) -> float:
    """Seconds of one plain layer's products forward and back to its input (x W, dout W^T)."""
    x, w = torch.randn(seeds, BATCH, n_in), torch.randn(seeds, n_in, n_out)
    g = torch.randn(seeds, BATCH, n_out)
    return best_time(lambda: torch.bmm(x, w)) + best_time(lambda: torch.bmm(g, w.transpose(1, 2)))


def normal_floor(agent) -> float:
    """Seconds of one step's standard normals: the gradient step's and acting's, per seed."""
    per_seed = agent.online.noise_size(BATCH) + agent.target.noise_size(BATCH)
    per_seed += BATCH * agent.num_heads if agent.returns.noisy else 0
    widths = agent.online.params()[2].shape[-1]  # the critic's or network's Gaussian weights
    hold = agent.config.resample
    if agent.acting.continuous:  # acts with pi(s); one sampled critic per actor step
        per_seed += widths
    elif hold == "step":
        per_seed += agent.online.noise_size(1)
    elif isinstance(hold, int):  # a held theta: one normal per Gaussian weight, once per hold
        per_seed += widths // hold
    if per_seed == 0:
        return 0.0
    buffer = torch.empty(agent.num_seeds, per_seed)
    generators = [torch.Generator().manual_seed(s) for s in range(agent.num_seeds)]

    def draw() -> None:
        for row, generator in zip(buffer, generators, strict=True):
            row.normal_(generator=generator)

    return best_time(draw)


def print_rows(names, env_id: str, kwargs: dict, peer: float, args) -> None:
    """One row per agent and seed count: env-steps/s, x ``peer``, step and floor, efficiency."""
    print("  ours                    env-steps/s  x SB3   step ms  floor ms  efficiency")
    for name in names:
        for seeds in args.seeds:
            agent, envs = make_our_agent(name, env_id, kwargs, seeds)
            rate = our_rate(agent, envs, max(args.steps, 100 * seeds))
            floor = product_floor(agent) + normal_floor(agent)
            step = seeds / rate
            print(
                f"  {name:19} x{seeds:<3} {rate:10,.0f}  {rate / peer:6.2f}  "
                f"{step * 1e3:7.3f}  {floor * 1e3:8.3f}  {floor / step:10.2f}"
            )


def main() -> None:
    """Measure every agent on its tasks and print rates, ratios to SB3 and efficiencies."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="measured env steps per run")
    choices = list(ALGORITHMS) + list(VARIANTS)
    parser.add_argument("--algorithms", nargs="+", default=DEFAULT_ALGORITHMS, choices=choices)
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 8, 16])
    parser.add_argument(
        "--tasks", nargs="+", default=list(TASKS), help="the value learners' tasks"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    print(f"ge_agents.fused (the Gaussian networks' passes over phi): {fused.status()}")
    actor_critic = [
        n for n in args.algorithms if ALGORITHMS[algorithm_and_config(n)[0]].actor_critic
    ]
    value = [n for n in args.algorithms if n not in actor_critic]
    if value:
        for env_id in args.tasks:
            kwargs = TASKS.get(env_id, {})
            sb3 = sb3_dqn_rate(env_id, kwargs, args.steps)
            print(f"\n{env_id} {kwargs or ''}: SB3 DQN {sb3:,.0f} env-steps/s")
            print_rows(value, env_id, kwargs, sb3, args)
    if actor_critic:
        sb3 = sb3_ddpg_rate(ACTOR_CRITIC_TASK, args.steps)
        print(f"\n{ACTOR_CRITIC_TASK}: SB3 DDPG {sb3:,.0f} env-steps/s")
        print_rows(actor_critic, ACTOR_CRITIC_TASK, {}, sb3, args)
    print(
        "\ngoals: 8 seeds: ge >= 5x SB3 at efficiency >= 0.6, dqn >= 12x, "
        "bdqn efficiency >= 0.5; 1 seed: dqn >= 3x, ge >= 2x"
    )


if __name__ == "__main__":
    main()

r"""How GE acts on a sparse task: agreement with its mean network, Q spread, Q's size, per episode.

Trains one seed of an agent on a task, step by step, and records per training episode whether it
reached the goal (terminated), the share of steps whose action is also the mean network's greedy
action, the median action gap of the mean network (best minus second best), the median mean
|Q_theta - Q_mean| over actions (the spread of the acting Q around the mean; 0 for DQN), and the
mean |Q_mean| of the last state. Every ``--every`` episodes it also plays one greedy episode of
the mean network on a separate env. Reading the mean network costs no random number, so the
agent trains exactly as it would without this script. Writes one JSON per run; ``--summary``
prints the table of docs/ge-widths.md (blocks of 20 episodes) from such files. The files in
docs/ge-widths/acting/ were recorded when GE drew theta every step and had one prior for every
layer by default: ``--set resample=step hidden_prior_scale=None`` reproduces them.

    .venv/bin/python bench/ge_acting_diagnostics.py ge 1 --set resample=step --out ge-seed-1.json
    .venv/bin/python bench/ge_acting_diagnostics.py ge 1 --set resample=episode --out ...
    .venv/bin/python bench/ge_acting_diagnostics.py --summary docs/ge-widths/acting/*.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from ge_agents import make_agent
from ge_agents.cli import parse_assignments


def greedy_reaches_goal(agent, env: gym.Env, seed: int) -> bool:
    obs, _ = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, _ = env.step(agent.act(obs, explore=False))
        if terminated or truncated:
            return bool(terminated)


def run(algorithm: str, seed: int, task: str, episodes: int, every: int, config: dict) -> list:
    torch.set_num_threads(1)
    gym.register_envs(ge_envs)
    env, greedy_env = gym.make(task), gym.make(task)
    agent = make_agent(algorithm, env.observation_space, env.action_space, config, seed=seed)
    rows = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed * 100_000 + episode)
        agree, gaps, spreads, goal, done = [], [], [], False, False
        while not done:
            acting, mean = agent.q_values(obs), agent.q_values(obs, explore=False)
            # the rule's action from these values (a sampled theta is drawn once, not twice)
            action = int(agent.acting.explore(np.array([acting.argmax()]))[0])
            agree.append(action == mean.argmax())
            top_two = np.sort(mean)[-2:]
            gaps.append(top_two[1] - top_two[0])
            spreads.append(np.abs(acting - mean).mean())
            next_obs, reward, terminated, truncated, _ = env.step(action)
            agent.observe(obs, action, reward, next_obs, terminated, truncated)
            agent.update()
            obs, done, goal = next_obs, terminated or truncated, goal or terminated
        row = {
            "episode": episode,
            "goal": bool(goal),
            "agreement": float(np.mean(agree)),
            "median_gap": float(np.median(gaps)),
            "median_spread": float(np.median(spreads)),
            "mean_abs_q": float(np.abs(mean).mean()),
        }
        if (episode + 1) % every == 0:
            row["greedy_goal"] = greedy_reaches_goal(agent, greedy_env, 10**6 + episode)
            print(row, flush=True)
        rows.append(row)
    return rows


def summary(path: Path, block: int = 20) -> str:
    """One markdown row per block of episodes of a run's file."""
    run = json.loads(path.read_text())
    lines = []
    for start in range(0, len(run["rows"]), block):
        rows = run["rows"][start : start + block]
        lines.append(
            f"| {path.stem} | {start}-{start + len(rows) - 1} "
            f"| {np.mean([r['agreement'] for r in rows]):.2f} "
            f"| {np.median([r['median_spread'] for r in rows]):.1e} "
            f"| {np.median([r['median_gap'] for r in rows]):.1e} "
            f"| {max(r['mean_abs_q'] for r in rows):.2f} | {sum(r['goal'] for r in rows)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--summary", nargs="+", type=Path, help="print the tables of these files")
    parser.add_argument("algorithm", nargs="?")
    parser.add_argument("seed", type=int, nargs="?")
    parser.add_argument("--task", default="SparseMountainCar-v0")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--set", nargs="*", default=[], help="config fields, key=value")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.summary:
        head = "| run | episodes | agreement | spread | gap | max mean abs Q | goals |"
        print("\n".join([head, "|---" * 7 + "|", *map(summary, args.summary)]))
        return
    if args.algorithm is None or args.seed is None or args.out is None:
        parser.error("give an algorithm, a seed and --out (or --summary FILES)")
    config = parse_assignments(args.set, "--set")
    rows = run(args.algorithm, args.seed, args.task, args.episodes, args.every, config)
    record = {"algorithm": args.algorithm, "seed": args.seed, "task": args.task}
    rows = [{k: round(v, 6) if isinstance(v, float) else v for k, v in r.items()} for r in rows]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**record, "config": config, "rows": rows}))
    goals = [r["goal"] for r in rows]
    print(f"goals {sum(goals)}, goal rate of the last 20 episodes {np.mean(goals[-20:]):.2f}")


if __name__ == "__main__":
    main()

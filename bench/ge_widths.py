"""GE's width options, measured: the chain (n = 10, 50, 100) and the three sparse tasks.

Every configuration trains the same 3 seeds in lockstep for 10 iterations of 20 episodes and
reports the task's final metric (the mean over the last 20 training episodes of the paper's
metric), the mean sigma_theta at the end, and, on the chain, how many seeds' greedy policy earns
the optimal return 11 after the last iteration. Results are appended to a JSON-lines file as
each run ends, so an interrupted sweep loses nothing; ``--table`` prints the markdown table.

    .venv/bin/python bench/ge_widths.py --out docs/ge-widths.jsonl     # about 40 min, 2 cores
    .venv/bin/python bench/ge_widths.py --out docs/ge-widths.jsonl --table
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from ge_agents import make_agent
from ge_agents.training import train_lockstep

EPISODES, WINDOW = 200, 20
SPARSE_TASKS = ("SparseCartPole-v0", "SparseMountainCar-v0", "SparseAcrobot-v0")
CHAINS = (10, 50, 100)
PAPER_GE = {"prior_scale": None, "sigma": 0.1}  # flat prior and the first author's sigma
# label -> (algorithm, config); the GE rows vary the paper's GE one option at a time. Every GE row
# acts with a fresh theta each step (Algorithm 2) and gives every layer the prior of prior_scale
# unless its label says otherwise, so that each label keeps measuring what it measured when its
# rows were written: "ge default" is the prior and sigma of today's default with per-step acting
# and one prior for all layers; "ge hidden prior 0.3, theta held 10 steps" is today's default.
CANDIDATES = {
    "ge paper (Adam, flat prior)": ("ge", PAPER_GE),
    "ge Adam lr 1e-4": ("ge", {**PAPER_GE, "learning_rate": 1e-4}),
    "ge SGD (Algorithm 2)": ("ge", {**PAPER_GE, "optimizer": "sgd"}),
    "ge rho lr 1e-4": ("ge", {**PAPER_GE, "scale_learning_rate": 1e-4}),
    "ge prior 1": ("ge", {**PAPER_GE, "prior_scale": 1.0}),
    "ge prior 3": ("ge", {**PAPER_GE, "prior_scale": 3.0}),
    "ge no entropy": ("ge", {**PAPER_GE, "entropy_scale": 0.0}),
    "ge paper, theta per episode": ("ge", {**PAPER_GE, "resample": "episode"}),
    "ge prior 1, theta per episode": (
        "ge",
        {**PAPER_GE, "prior_scale": 1.0, "resample": "episode"},
    ),
    "ge prior 3, theta per episode": (
        "ge",
        {**PAPER_GE, "prior_scale": 3.0, "resample": "episode"},
    ),
    "ge prior 3, sigma 0.01": ("ge", {**PAPER_GE, "prior_scale": 3.0, "sigma": 0.01}),
    "ge prior 3, sigma 0.001": ("ge", {**PAPER_GE, "prior_scale": 3.0, "sigma": 0.001}),
    "ge prior 3, no target noise": (
        "ge",
        {**PAPER_GE, "prior_scale": 3.0, "target_noise": False},
    ),
    "ge default": ("ge", {}),
    "ge default, theta per episode": ("ge", {"resample": "episode"}),
    "ge prior 1, sigma 0.01, theta per episode": (
        "ge",
        {"prior_scale": 1.0, "resample": "episode"},
    ),
    "ge prior 3, sigma 0.001, theta per episode": (
        "ge",
        {"sigma": 0.001, "resample": "episode"},
    ),
    "ge sigma 0.03": ("ge", {"sigma": 0.03}),
    "ge sigma 0.03, theta per episode": ("ge", {"sigma": 0.03, "resample": "episode"}),
    "ge default, no target noise": ("ge", {"target_noise": False}),
    "ge prior 10, theta per episode": ("ge", {"prior_scale": 10.0, "resample": "episode"}),
    "ge prior 10": ("ge", {"prior_scale": 10.0}),
    "ge entropy 1e-3, theta per episode": ("ge", {"entropy_scale": 1e-3, "resample": "episode"}),
    "ge prior 3, sigma 0.1, theta per episode, no target noise": (
        "ge",
        {"sigma": 0.1, "resample": "episode", "target_noise": False},
    ),
    "ge default, mean target action": ("ge", {"target_action": "mean"}),
    "ge default, theta per episode, mean target action": (
        "ge",
        {"resample": "episode", "target_action": "mean"},
    ),
    "ge default, theta held 20 steps": ("ge", {"resample": 20}),
    "ge default, theta held 10 steps": ("ge", {"resample": 10}),
    "ge default, theta held 5 steps": ("ge", {"resample": 5}),
    "ge default, theta held 15 steps": ("ge", {"resample": 15}),
    "ge default, theta held 8 steps": ("ge", {"resample": 8}),
    "ge default, theta held 12 steps": ("ge", {"resample": 12}),
    "ge default, theta held 10 steps, mean target action": (
        "ge",
        {"resample": 10, "target_action": "mean"},
    ),
    **{
        f"ge hidden prior {c:g}, theta held 10 steps": (
            "ge",
            {"resample": 10, "hidden_prior_scale": c},
        )
        for c in (0.3, 1.0, 0.1)
    },
    "ge entropy 1e-6, theta held 10 steps": ("ge", {"resample": 10, "entropy_scale": 1e-6}),
    "noisynet": ("noisynet", {}),
    "dqn": ("dqn", {}),
}


def _initial_greedy_reaches(algorithm: str, n: int, seed: int) -> bool:
    env = gym.make("ChainMDP-v0", n=n)
    agent = make_agent(algorithm, env.observation_space, env.action_space, seed=seed)
    obs, _ = env.reset(seed=0)
    for _ in range(n + 9):
        obs, _, _, _, info = env.step(agent.act(obs, explore=False))
    return info["state"] == n - 1


def chain_seeds(n: int, count: int = 3) -> list[int]:
    """The first seeds whose untrained GE greedy policy does not already reach sN."""
    return [s for s in range(100) if not _initial_greedy_reaches("ge", n, s)][:count]


def mean_sigma(agent) -> float | None:
    """Mean sigma_theta over all weights and seeds (None without Gaussian weights)."""
    with torch.no_grad():
        _, _, scale, _ = agent.online.params()
    return float(scale.mean()) if scale.numel() and agent.algorithm.name == "ge" else None


def run(task: str, label: str, num_seeds: int = 3, rescale: bool = False) -> dict:
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    algorithm, config = CANDIDATES[label]
    if algorithm == "ge":
        config = {"resample": "step", "hidden_prior_scale": None, **config}
    if task.startswith("ChainMDP"):
        n = int(task.split("n=")[1])
        seeds, make = chain_seeds(n, num_seeds), lambda: gym.make("ChainMDP-v0", n=n)
    elif rescale:  # observations mapped from their Box bounds to [-1, 1]
        seeds = list(range(num_seeds))

        def make():
            return gym.wrappers.RescaleObservation(gym.make(task), -1.0, 1.0)

    else:
        seeds, make = list(range(num_seeds)), lambda: gym.make(task)
    envs, eval_envs = [make() for _ in seeds], [make() for _ in seeds]
    agent = make_agent(algorithm, envs[0].observation_space, envs[0].action_space, config, seeds)
    metrics = {s: [] for s in seeds}
    final_greedy = {}

    def record(episode):
        if episode.phase == "eval":
            final_greedy[episode.seed] = episode.episode_return
            return
        metrics[episode.seed].append(
            ge_envs.paper_metric(
                task.split(" ")[0], episode.episode_return, episode.length, episode.terminated
            )
        )

    train_lockstep(
        agent,
        envs,
        seeds,
        EPISODES,
        record,
        eval_envs=eval_envs,
        eval_episodes=1 if task.startswith("ChainMDP") else 0,
        progress=False,
    )
    finals = [float(np.mean(m[-WINDOW:])) for m in metrics.values()]
    result = {
        "task": task + (" rescaled" if rescale else ""),
        "label": label,
        "seeds": seeds,
        "final_metric": finals,
        "mean_sigma": mean_sigma(agent),
        "env_steps": agent.env_steps,
    }
    if task.startswith("ChainMDP"):
        result["greedy_optimal"] = sum(v >= 11 - 1e-9 for v in final_greedy.values())
    return result


def _run(args):
    return run(*args)


def table(path: Path) -> str:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line]
    results = {(r["task"], r["label"]): r for r in rows}
    tasks = [f"ChainMDP-v0 n={n}" for n in CHAINS] + list(SPARSE_TASKS)
    head = "| configuration | " + " | ".join(t.replace("-v0", "") for t in tasks) + " |"
    lines = [head, "|---" * (len(tasks) + 1) + "|"]
    for label in CANDIDATES:
        cells = []
        for task in tasks:
            r = results.get((task, label))
            if r is None:
                cells.append("-")
                continue
            cell = f"{np.mean(r['final_metric']):.3g}"
            if "greedy_optimal" in r:
                cell = f"{r['greedy_optimal']}/{len(r['seeds'])} ({cell})"
            if r["mean_sigma"] is not None:
                cell += f" σ {r['mean_sigma']:.2g}"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("ge-widths.jsonl"))
    parser.add_argument("--table", action="store_true", help="print the table of --out and stop")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--only", nargs="*", default=None, help="labels to run (default: all)")
    parser.add_argument("--tasks", nargs="*", default=None, help="tasks to run (default: all)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per row, in lockstep")
    parser.add_argument(
        "--rescale-observations",
        action="store_true",
        help="map the sparse tasks' observations to [-1, 1] (RescaleObservation)",
    )
    args = parser.parse_args()
    if args.table:
        print(table(args.out))
        return
    done = set()
    if args.out.exists():
        done = {
            (r["task"], r["label"]) for r in map(json.loads, args.out.read_text().split("\n")[:-1])
        }
    tasks = args.tasks or list(SPARSE_TASKS) + [f"ChainMDP-v0 n={n}" for n in CHAINS]
    labels = args.only or list(CANDIDATES)
    todo = [
        (t, lab, args.seeds, args.rescale_observations)
        for t in tasks
        for lab in labels
        if (t + (" rescaled" if args.rescale_observations else ""), lab) not in done
        and not (t.startswith("Chain") and CANDIDATES[lab][0] != "ge")
    ]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        for result in pool.imap_unordered(_run, todo):
            with args.out.open("a") as f:
                f.write(json.dumps(result) + "\n")
            print(
                result["task"],
                result["label"],
                np.round(result["final_metric"], 3),
                result.get("greedy_optimal"),
                result["mean_sigma"],
                flush=True,
            )


if __name__ == "__main__":
    main()

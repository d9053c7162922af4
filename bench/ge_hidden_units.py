r"""How many hidden units GE keeps alive on a sparse task, and what its widths are, through a run.

Trains seeds of an agent in lockstep (the runs of ``bench/ge_widths.py`` and the slow tests) and,
every 20 episodes of a seed, records its mean metric over those episodes, the share of each
hidden layer's units that no one of its last 2,000 stored states activates under the mean theta
("dead"), the mean action gap of the mean network there, and the mean sigma_theta per layer.
Reading the mean network draws no random number, so the runs are those of the other benches.
Writes one JSON file; ``--summary`` prints the table of docs/ge-widths.md from such files.

    .venv/bin/python bench/ge_hidden_units.py ge --seeds 0 1 14 --out ge.json
    .venv/bin/python bench/ge_hidden_units.py ge --seeds 0 1 14 --set hidden_prior_scale=None \\
        --out ge-one-prior.json
    .venv/bin/python bench/ge_hidden_units.py --summary docs/ge-widths/hidden-units/*.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from ge_agents import make_agent
from ge_agents.cli import parse_assignments
from ge_agents.posteriors import Noise
from ge_agents.training import train_lockstep

EPISODES, BLOCK, STATES = 200, 20, 2_000


@torch.no_grad()
def hidden_units(agent) -> dict[str, np.ndarray]:
    """Per seed: each hidden layer's share of dead units and the mean action gap, on its states."""
    count = min(len(agent.buffer), STATES)
    x = torch.from_numpy(agent.buffer.latest("obs", count))  # (S, count, obs_dim)
    locs, scales = agent.online.cached_params()[:2]
    dead = []
    for i, layer in enumerate(agent.online.layers):
        x = layer.forward(locs[i], scales[i], x, Noise.MEAN, None)
        if i < len(agent.online.layers) - 1:
            x = torch.relu(x)
            dead.append((x.amax(dim=1) <= 0).float().mean(dim=-1).numpy())
    q = agent.online._outputs(x)[:, :, 0, :].sort(dim=-1).values  # (S, count, A), one head
    return {"dead": np.stack(dead, axis=1), "gap": (q[..., -1] - q[..., -2]).mean(dim=1).numpy()}


def run(algorithm: str, task: str, seeds: list[int], config: dict) -> dict:
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    envs = [gym.make(task) for _ in seeds]
    agent = make_agent(algorithm, envs[0].observation_space, envs[0].action_space, config, seeds)
    metrics = {seed: [] for seed in seeds}
    rows = {seed: [] for seed in seeds}

    def record(episode):
        metric = ge_envs.paper_metric(
            task, episode.episode_return, episode.length, episode.terminated
        )
        metrics[episode.seed].append(metric)
        if (episode.episode + 1) % BLOCK:
            return
        i = seeds.index(episode.seed)
        units, widths = hidden_units(agent), agent.diagnostics(i)
        rows[episode.seed].append(
            {
                "episodes": episode.episode + 1,
                "metric": float(np.mean(metrics[episode.seed][-BLOCK:])),
                "dead": units["dead"][i].tolist(),
                "mean_gap": float(units["gap"][i]),
                "sigma_theta": [v for k, v in widths.items() if k[-1].isdigit()],
            }
        )

    train_lockstep(agent, envs, seeds, EPISODES, record, progress=False)
    config = dataclasses.asdict(agent.config)  # as resolved, defaults included
    return {"algorithm": algorithm, "task": task, "config": config, "rows": rows}


def summary(path: Path) -> str:
    """One markdown row per seed: final metric, and the second hidden layer's dead share."""
    result = json.loads(path.read_text())
    lines = []
    for seed, rows in result["rows"].items():
        dead = [r["dead"][-1] for r in rows]
        lines.append(
            f"| {path.stem} | {seed} | {rows[-1]['metric']:.1f} | {min(dead):.2f}-{max(dead):.2f} "
            f"| {rows[-1]['mean_gap']:.1e} | "
            + ", ".join(f"{s:.3f}" for s in rows[-1]["sigma_theta"])
            + " |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--summary", nargs="+", type=Path, help="print the table of these files")
    parser.add_argument("algorithm", nargs="?")
    parser.add_argument("--task", default="SparseAcrobot-v0")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--set", nargs="*", default=[], help="config fields, key=value")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.summary:
        print(
            "| run | seed | last 20 episodes | dead units, last hidden layer | action gap "
            "| mean sigma_theta per layer |"
        )
        print("|---|---|---|---|---|---|")
        print("\n".join(summary(path) for path in args.summary))
        return
    result = run(args.algorithm, args.task, args.seeds, parse_assignments(args.set, "--set"))
    args.out.write_text(json.dumps(result, indent=1))
    print(summary(args.out))


if __name__ == "__main__":
    main()

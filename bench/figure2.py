"""The whole of Figure 2 as one ``ge-eval run`` on all cores; prints the wall time and balance.

    python -m bench.figure2 [--jobs K] [--out DIR] [--scale quick]

Runs fig2a-chain-n10, fig2b-chain-n50, fig2c-chain-n100 and fig2d-visits-n128 (full scale, 20
seeds each: about 3 hours on 2 cores, as their shipped cost lines sum to 6 core-hours) on one
pool of ``--jobs`` workers (default: the cores), longest expected job first, into an empty
``--out`` folder (default: a temporary one). It then reads each run's summary JSON and sums
the job times (one per lockstep batch, whose seeds share a ``wall_s``).

Balance = sum of job times / (workers x wall): 1.0 when no worker ever waits. For comparison it
replays the measured job times, longest first, through two schedules: one protocol after another
(what four ``ge-eval run`` calls would do) and all jobs on one pool.

Then, per job, its env-steps/s (seeds x lockstep steps / wall time, greedy episodes, recording
and all) beside the bench's figure for the same agent and shape: the job's algorithm and config
on the protocol's env with as many seeds, timed by ``bench/agents.py``'s loop in this process
(training only). A ratio well below 1 is time a run spends beyond the training step.
``--scale quick`` checks the script in seconds; its jobs are too short to say much.
"""

from __future__ import annotations

import argparse
import heapq
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import pandas as pd

import ge_envs
from bench.agents import our_rate
from eval_protocols import spec
from eval_protocols.cli import main as ge_eval
from eval_protocols.results import load_summaries
from ge_agents import make_agent

FIGURE2 = ("fig2a-chain-n10", "fig2b-chain-n50", "fig2c-chain-n100", "fig2d-visits-n128")


def job_times(out: Path, names: tuple[str, ...]) -> dict[tuple[str, tuple[str, ...]], float]:
    """{(protocol, the lockstep batch's "<label>/seed-<s>" members): the batch's wall_s}.

    Batch-mates (one job, perhaps of several grid points) write the same ``wall_s`` and
    ``lockstep_batch``, so each batch counts once.
    """
    return {
        (name, tuple(summary["lockstep_batch"])): summary["wall_s"]
        for name in names
        for summary in load_summaries(out / name).values()
    }


def job_rates(out: Path, names: tuple[str, ...]) -> list[dict]:
    """Per lockstep batch: protocol, agent, algorithm, config, seeds and env-steps/s.

    A batch's seeds step together until its last finishes, so its work is seeds x the lockstep
    steps of its longest run (its runs' last ``env_steps``).
    """
    jobs = {}
    for name in names:
        for (label, seed), summary in load_summaries(out / name).items():
            rows = pd.read_csv(out / name / "runs" / label / f"seed-{seed}.csv")
            job = jobs.setdefault(
                (name, tuple(summary["lockstep_batch"])), {"protocol": name, "steps": 0, **summary}
            )
            job["steps"] = max(job["steps"], int(rows["env_steps"].max()))
    for job in jobs.values():
        job["rate"] = len(job["lockstep_batch"]) * job["steps"] / job["wall_s"]
    return list(jobs.values())


def bench_rate(job: dict, steps: int) -> float:
    """The bench's env-steps/s for the job's algorithm, config, env and number of seeds."""
    protocol, seeds = spec.load(job["protocol"]), len(job["lockstep_batch"])
    gym.register_envs(ge_envs)
    envs = [gym.make(protocol.env_id, **protocol.env_kwargs) for _ in range(seeds)]
    env, seed_list = envs[0], list(range(seeds))
    agent = make_agent(
        job["algorithm"], env.observation_space, env.action_space, job["config"], seed_list
    )
    warmup = job["resolved_config"]["learning_starts"]
    return our_rate(agent, envs, steps * seeds, warmup)


def compare_with_bench(out: Path, names: tuple[str, ...], steps: int) -> None:
    """Print each job's env-steps/s beside the bench's for the same agent and shape."""
    print("\n  job                                   seeds  run env-steps/s  bench  run/bench")
    for job in sorted(job_rates(out, names), key=lambda j: -j["wall_s"]):
        bench = bench_rate(job, steps)
        label = f"{job['protocol']} {job['agent']}"
        print(
            f"  {label:37} {len(job['lockstep_batch']):5}  {job['rate']:14,.0f}  "
            f"{bench:5,.0f}  {job['rate'] / bench:9.2f}"
        )


def makespan(times: list[float], workers: int) -> float:
    """Wall time of ``times`` started in order, each on the first free of ``workers``."""
    free = [0.0] * workers
    for t in times:
        heapq.heappush(free, heapq.heappop(free) + t)
    return max(free)


def report(out: Path, wall: float, jobs: int) -> None:
    """Print the measured wall time, the job times and the replayed schedules."""
    times = job_times(out, FIGURE2)
    workers = min(jobs, len(times))
    total = sum(times.values())
    print(
        f"wall {wall:.0f} s, sum of job times {total:.0f} s on {workers} workers, "
        f"balance {total / (workers * wall):.2f} ({len(times)} jobs, "
        f"longest {max(times.values()):.0f} s)"
    )
    one_by_one = sum(
        makespan(sorted((t for (n, *_), t in times.items() if n == name), reverse=True), jobs)
        for name in FIGURE2
    )
    pooled = makespan(sorted(times.values(), reverse=True), jobs)
    print(
        f"the same job times replayed: one protocol after another {one_by_one:.0f} s, "
        f"one pool {pooled:.0f} s, ratio {one_by_one / pooled:.2f}"
    )


def main() -> None:
    """Run Figure 2 as one ``ge-eval run`` and print the wall time and the load balance."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument("--out", type=Path, default=None, help="an empty results folder")
    parser.add_argument("--scale", default=None, help="a named scale, e.g. quick")
    parser.add_argument(
        "--bench-steps", type=int, default=2000, help="lockstep steps the bench times per job"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="figure2-") as scratch:
        out = args.out or Path(scratch)
        if out.exists() and any(out.iterdir()):
            parser.error(f"{out} is not empty: finished runs would be skipped, not timed")
        command = ["run", *FIGURE2, "--out", str(out), "--jobs", str(args.jobs), "--no-progress"]
        start = time.perf_counter()
        status = ge_eval(command + (["--scale", args.scale] if args.scale else []))
        wall = time.perf_counter() - start
        if status != 0:
            raise SystemExit(f"ge-eval run exited with status {status}")
        report(out, wall, args.jobs)
        compare_with_bench(out, FIGURE2, args.bench_steps)


if __name__ == "__main__":
    main()

"""``ge-train``: train one algorithm on one env ID, several seeds in lockstep.

    ge-train ALGORITHM ENV_ID [--env-kwargs k=v ...] [--seeds 0 1 2] [--episodes E]
             [--set key=value ...] [--out DIR] [--tensorboard DIR] [--force]

Writes ``DIR/run.json`` (the command, the resolved config, the versions) before training, and
per seed ``DIR/seed-<s>.csv`` (the results schema, ``ge_agents.training.RESULT_COLUMNS``),
``DIR/seed-<s>.training.csv`` (the training log, a row per 20 episodes and one at the end)
and ``DIR/seed-<s>.pt`` (the agent when it finished; ``ge_agents.load_agent`` rebuilds it).
Prints one summary line per seed. Bad arguments exit with status 2 and one line naming the problem.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import shlex
import sys
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from ge_agents.algorithms import ALGORITHMS, action_mismatch, make_agent, resolve_config
from ge_agents.config import LearnerConfig
from ge_agents.run_log import (
    IterationLog,
    ScalarWriter,
    check_tensorboard,
    package_versions,
)
from ge_agents.training import (
    Episode,
    result_row,
    run_episode,
    train_lockstep,
    write_atomic,
    write_results_csv,
)

SUMMARY_WINDOW = 20
LOG_EVERY = 20  # episodes per training log row, the paper's iteration
WORDS = {"true": True, "false": False, "none": None, "null": None}


class UsageError(Exception):
    """A bad command line: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, without the usage text."""

    def error(self, message: str):
        """Raise instead of printing usage."""
        raise UsageError(message)


def parse_value(text: str) -> Any:
    """Read a command-line value as a Python literal (``64``, ``1e-3``, ``(64, 64)``, ``true``)."""
    if text.lower() in WORDS:
        return WORDS[text.lower()]
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_assignments(pairs: Sequence[str], flag: str) -> dict[str, Any]:
    """Turn ``["k=v", ...]`` into a dict; a pair without ``=`` is a ``UsageError``."""
    values = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"{flag} expects key=value, got {pair!r}")
        values[key] = parse_value(text)
    return values


def build_parser() -> Parser:
    """The ``ge-train`` argument parser."""
    parser = Parser(
        prog="ge-train",
        description="Train one algorithm on one env ID, several seeds in lockstep.",
    )
    parser.add_argument("algorithm", help=f"one of {', '.join(ALGORITHMS)}")
    parser.add_argument(
        "env_id", help="a registered ID, e.g. ChainMDP-v0 (or InvertedPendulum-v5 for ddpg*)"
    )
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="K=V", help="env kwargs")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds, in lockstep")
    parser.add_argument("--episodes", type=int, default=300, help="training episodes per seed")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config fields")
    parser.add_argument("--out", type=Path, default=None, help="results folder")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument(
        "--force", action="store_true", help="overwrite the results of an earlier run in --out"
    )
    parser.add_argument(
        "--tensorboard", type=Path, default=None, metavar="DIR", help="TensorBoard scalars here"
    )
    return parser


def make_envs(env_id: str, env_kwargs: dict[str, Any], count: int) -> list[gym.Env]:
    """Make ``count`` envs of ``env_id``; an unknown ID or bad kwarg is a ``UsageError``."""
    try:
        ge_envs.find_spec(env_id)
    except ValueError as error:
        raise UsageError(str(error)) from error
    try:
        return [gym.make(env_id, **env_kwargs) for _ in range(count)]
    except (TypeError, ValueError) as error:
        allowed = _env_kwargs(env_id)
        hint = f"; {env_id} takes {', '.join(allowed)}" if allowed else ""
        raise UsageError(f"--env-kwargs: {str(error).splitlines()[0]}{hint}") from error


def _env_kwargs(env_id: str) -> list[str]:
    """The keyword arguments ``env_id``'s entry point names (and ``max_episode_steps``)."""
    import inspect

    from gymnasium.envs.registration import load_env_creator

    creator = load_env_creator(gym.spec(env_id).entry_point)
    target = creator.__init__ if isinstance(creator, type) else creator
    names = [
        p.name
        for p in inspect.signature(target).parameters.values()
        if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    ]
    return [*names, "max_episode_steps"]


def summary_line(seed: int, rows: list[dict[str, Any]], greedy_return: float) -> str:
    """One line per seed: episodes, final windowed return, env steps, greedy return."""
    train = [row for row in rows if row["phase"] == "train"]
    window = np.mean([row["return"] for row in train[-SUMMARY_WINDOW:]])
    return (
        f"seed {seed}: {len(train)} episodes, {train[-1]['env_steps']} env steps, "
        f"mean return of the last {SUMMARY_WINDOW} episodes {window:.3f}, "
        f"greedy return {greedy_return:.3f}"
    )


def tensorboard_writers(folder: Path | None, seeds: list[int]) -> dict[int, ScalarWriter]:
    """One TensorBoard writer per seed under ``folder`` (none without a folder)."""
    if folder is None:
        return {}
    try:
        check_tensorboard()
    except ValueError as error:
        raise UsageError(str(error)) from error
    return {seed: ScalarWriter(folder / f"seed-{seed}") for seed in seeds}


def write_run_record(out: Path, args, argv, config: LearnerConfig, env_kwargs) -> None:
    """``run.json``: the command, the resolved config and the versions, before training."""
    record = {
        "command": shlex.join(["ge-train", *(sys.argv[1:] if argv is None else argv)]),
        "algorithm": args.algorithm,
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "seeds": args.seeds,
        "episodes": args.episodes,
        "config": dataclasses.asdict(config),
        "versions": package_versions(),
    }
    text = json.dumps(record, indent=2, default=list) + "\n"
    write_atomic(out / "run.json", lambda f: f.write(text))


def train(args: argparse.Namespace, argv: Sequence[str] | None = None) -> None:
    """Run ``ge-train`` for parsed arguments (``argv``: the command line, for ``run.json``)."""
    if args.algorithm not in ALGORITHMS:
        raise UsageError(f"unknown algorithm {args.algorithm!r}; allowed: {', '.join(ALGORITHMS)}")
    if any(seed < 0 for seed in args.seeds):
        raise UsageError(f"--seeds must be integers >= 0, got {args.seeds}")
    if len(set(args.seeds)) != len(args.seeds):
        raise UsageError(f"--seeds repeats a seed: {args.seeds}")
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    try:
        config = resolve_config(args.algorithm, parse_assignments(args.set, "--set"))
    except (TypeError, ValueError) as error:
        raise UsageError(f"--set: {error}") from error
    env_kwargs = parse_assignments(args.env_kwargs, "--env-kwargs")
    envs = make_envs(args.env_id, env_kwargs, len(args.seeds))
    mismatch = action_mismatch(args.algorithm, envs[0].action_space)
    if mismatch:
        kind, allowed = mismatch
        raise UsageError(
            f"{args.algorithm} cannot act in {args.env_id}, whose actions are {kind}; "
            f"allowed: {', '.join(allowed)}"
        )
    out = args.out or Path("results") / "ge-train" / f"{args.algorithm}-{args.env_id}"
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} is a file, not a folder")
    if not args.force and any(out.glob("seed-*.csv")):
        raise UsageError(f"--out: {out} holds an earlier run's results; --force overwrites them")
    try:
        agent = make_agent(
            args.algorithm,
            envs[0].observation_space,
            envs[0].action_space,
            config,
            seed=args.seeds,
        )
    except ValueError as error:
        raise UsageError(str(error)) from error
    writers = tensorboard_writers(args.tensorboard, args.seeds)
    write_run_record(out, args, argv, config, env_kwargs)
    rows: dict[int, list[dict[str, Any]]] = {seed: [] for seed in args.seeds}
    index = {seed: i for i, seed in enumerate(args.seeds)}
    log = IterationLog(agent, len(args.seeds), args.episodes, LOG_EVERY)
    # a bar on a terminal; in a log file, where a bar is one long run of carriage returns, a
    # plain line per tenth of the run
    bar = not args.no_progress and sys.stderr.isatty()
    plain_lines = not args.no_progress and not bar
    total = len(args.seeds) * args.episodes

    def record(episode: Episode) -> None:
        metric = ge_envs.paper_metric(
            args.env_id, episode.episode_return, episode.length, episode.terminated
        )
        rows[episode.seed].append(
            result_row(episode, "ge-train", args.env_id, args.algorithm, args.algorithm, metric)
        )
        entry = log.record(index[episode.seed], episode)
        writer = writers.get(episode.seed)
        if writer is not None:
            values = {"return": episode.episode_return, "metric": metric, "length": episode.length}
            writer.add("episode", values, episode.env_steps)
            if entry is not None:
                writer.add("train", entry, episode.env_steps)
        done = sum(len(r) for r in rows.values())  # ge-train runs no greedy episodes
        if plain_lines and done * 10 // total > (done - 1) * 10 // total:
            print(f"ge-train: {done}/{total} episodes", file=sys.stderr, flush=True)

    torch.set_num_threads(1)  # measured faster for these tiny networks
    torch.set_flush_denormal(True)  # Adam's moments of unused weights decay into denormals
    finals = train_lockstep(agent, envs, args.seeds, args.episodes, record, progress=bar)
    for writer in writers.values():
        writer.close()
    for i, seed in enumerate(args.seeds):
        write_results_csv(out / f"seed-{seed}.csv", rows[seed])
        text = log.csv(i)
        write_atomic(out / f"seed-{seed}.training.csv", lambda f, text=text: f.write(text))
        torch.save(finals[i], out / f"seed-{seed}.pt")
        single = make_agent(
            args.algorithm, envs[i].observation_space, envs[i].action_space, config, seed=seed
        )
        single.load(out / f"seed-{seed}.pt")
        greedy, _, _ = run_episode(partial(single.act, explore=False), envs[i], seed)
        print(summary_line(seed, rows[seed], greedy))
    print(f"results in {out}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ge-train``; returns the exit status."""
    try:
        train(build_parser().parse_args(argv), argv)
    except UsageError as error:
        print(f"ge-train: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

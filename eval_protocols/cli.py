"""``ge-eval``: list, run, plot and report the standard evaluation protocols.

    ge-eval list
    ge-eval run PROTOCOL [PROTOCOL ...] [--scale quick] [--out DIR] [--jobs K]
                [--executor local|ray] [--address ADDR]
    ge-eval plot DIR/<protocol> [--reference NAME]
    ge-eval report DIR/<protocol> [--reference NAME]
    ge-eval reference DIR/<protocol> [--out OUT]
    ge-eval aggregate DIR [DIR ...] [--figure PATH]
    ge-eval reproduction [REPORT] [--write]

A bad protocol or argument exits with status 2 and one line naming the problem; a sweep in
which some run failed exits with status 1 after finishing the others. Several protocols in one
``run`` (a whole figure) share one pool of workers, longest job first; each protocol's files are
the same as when it runs alone.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

# The commands import what they need when they run (torch, matplotlib, pandas take seconds),
# so that --help and argument errors answer at once.

CHECKPOINT_MINUTES = 10.0
"""How often ``ge-eval run`` saves each local job by default (``--checkpoint-minutes``)."""


class UsageError(Exception):
    """A bad command line or protocol: one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, without the usage text."""

    def error(self, message: str):
        """Raise instead of printing usage."""
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> Parser:
    """The ``ge-eval`` argument parser and its commands."""
    parser = Parser(
        prog="ge-eval", description="The standard evaluation protocol of ge-exploration."
    )
    commands = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    commands.add_parser("list", help="the built-in protocols, one line each")
    run = commands.add_parser("run", help="run protocols (resumes an interrupted sweep)")
    run.add_argument(
        "protocols",
        nargs="+",
        metavar="PROTOCOL",
        help="built-in protocol names or protocol YAML files, run on one pool",
    )
    run.add_argument("--scale", default=None, help="a named scale of each protocol, e.g. quick")
    run.add_argument(
        "--agents",
        default=None,
        metavar="LABEL[,LABEL...]",
        help="train only these agents of each protocol (a sweep in parts: each writes the "
        "files the whole sweep would)",
    )
    run.add_argument(
        "--out", type=Path, default=Path("results"), help="results folder (default results)"
    )
    run.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="local worker processes (default: cores; not used with --executor ray)",
    )
    run.add_argument(
        "--executor", choices=["local", "ray"], default="local", help="where runs execute"
    )
    run.add_argument(
        "--address", default=None, help="Ray cluster address (default: start a local Ray)"
    )
    run.add_argument(
        "--record-wall-time",
        action="store_true",
        help="fill the wall_s column (files then differ between runs)",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="rerun every run, finished or not (deletes the protocols' earlier results)",
    )
    run.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        metavar="N",
        help="save each job every N iterations; a killed sweep's rerun resumes from there",
    )
    run.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=None,
        metavar="M",
        help=f"save each job every M minutes as well (default {CHECKPOINT_MINUTES:g} with the "
        "local executor, off with ray; 0: off)",
    )
    run.add_argument(
        "--save-agents",
        action="store_true",
        help="write each run's trained agent, runs/<agent>/seed-<s>.pt (ge_agents.load_agent)",
    )
    run.add_argument(
        "--tensorboard",
        type=Path,
        default=None,
        metavar="DIR",
        help="write TensorBoard scalars of each run here as it finishes",
    )
    run.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    for name, text in (
        ("plot", "write the protocol's figures beside the results"),
        ("report", "print a markdown table per agent"),
    ):
        command = commands.add_parser(name, help=text)
        command.add_argument("folder", type=Path, help="a results folder DIR/<protocol>")
        command.add_argument(
            "--reference",
            metavar="NAME",
            default=None,
            help="put the reference runs of NAME beside the folder's: a built-in protocol "
            "whose reference results ship with the package, or a folder from ge-eval reference",
        )
    aggregate = commands.add_parser(
        "aggregate", help="IQM, mean, median, optimality gap and P(X > Y) over several tasks"
    )
    aggregate.add_argument(
        "folders",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="results folders DIR/<protocol>, or --out folders (each protocol in them a task)",
    )
    aggregate.add_argument(
        "--figure",
        type=Path,
        default=Path("aggregate"),
        help="writes FIGURE.png and FIGURE.pdf (default aggregate)",
    )
    reference = commands.add_parser(
        "reference", help="write a compact reference file per agent of a results folder"
    )
    reference.add_argument("folder", type=Path, help="a results folder DIR/<protocol>")
    reference.add_argument(
        "--out",
        type=Path,
        default=Path("reference"),
        help="writes OUT/<protocol>/<agent>.json.gz (default reference)",
    )
    reproduction = commands.add_parser(
        "reproduction",
        help="check (or rewrite) a reproduction report's generated tables and figures against "
        "the reference files they come from",
    )
    reproduction.add_argument(
        "report",
        type=Path,
        nargs="?",
        default=Path("REPRODUCTION.md"),
        help="the markdown report (default REPRODUCTION.md)",
    )
    reproduction.add_argument(
        "--write", action="store_true", help="rewrite its blocks and figures instead of checking"
    )
    return parser


def _reproduction(args: argparse.Namespace) -> int:
    from eval_protocols import reproduction

    if args.write:
        print(f"{args.report}: {reproduction.write(args.report)} blocks written")
        return 0
    problems = reproduction.check(args.report)
    for problem in problems:
        print(f"ge-eval: {problem}", file=sys.stderr)
    if problems:
        print(
            f"ge-eval: ge-eval reproduction {args.report} --write recomputes them", file=sys.stderr
        )
        return 1
    print(f"{args.report}: every generated table and figure matches its reference files")
    return 0


def _check_out_folder(out: Path, protocols) -> None:
    """``--out`` and each ``--out/<protocol>`` must be folders (or not exist yet)."""
    for path in (out, *(out / p.name for p in protocols)):
        if path.exists() and not path.is_dir():
            raise UsageError(f"--out: {path} is a file, not a folder")


def _remove_results(protocol, out: Path, agents: Sequence[str] | None) -> None:
    """``--force``: remove a protocol's earlier results; with ``agents``, only their runs."""
    import shutil

    from eval_protocols.jobs import remove_runs

    if agents is not None:
        remove_runs(protocol.only(agents), out)
        return
    for name in ("runs", "tuning"):
        shutil.rmtree(out / protocol.name / name, ignore_errors=True)
    (out / protocol.name / "protocol.yaml").unlink(missing_ok=True)


def _agents(given: str | None) -> list[str] | None:
    """``--agents`` as a list of labels (None: every agent)."""
    if given is None:
        return None
    labels = [label.strip() for label in given.split(",")]
    if not all(labels):
        raise UsageError(f"--agents must be labels separated by commas, got {given!r}")
    return labels


def _checkpoint_minutes(given: float | None, executor: str) -> float:
    """``--checkpoint-minutes`` as given, else its default for the executor.

    Locally a kill then loses at most that much of a job (a save takes seconds); a Ray task's
    checkpoints would stay on its node, so Ray's default is off.
    """
    if given is not None:
        return given
    return CHECKPOINT_MINUTES if executor == "local" else 0.0


def _run(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """``ge-eval run``: every protocol is loaded and checked before any run starts."""
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.checkpoint_every < 0:
        raise UsageError(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    if args.checkpoint_minutes is not None and not args.checkpoint_minutes >= 0:
        raise UsageError(f"--checkpoint-minutes must be >= 0, got {args.checkpoint_minutes}")
    from eval_protocols import spec
    from eval_protocols.jobs import finished_runs
    from eval_protocols.runner import (
        Interrupted,
        RunOptions,
        check_agents,
        part,
        run_protocols,
        sole_sweep,
    )

    # Ctrl-C (SIGINT) stops a sweep even where the shell started us with SIGINT ignored (a
    # background job), where Python would not turn it into KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    protocols = [spec.load(name, args.scale) for name in args.protocols]
    agents = _agents(args.agents)
    for protocol in protocols:  # here too: before --force deletes anything
        check_agents(protocol, agents)
    _check_out_folder(args.out, protocols)
    if args.tensorboard is not None:
        from ge_agents.run_log import check_tensorboard

        check_tensorboard()
    options = RunOptions(
        args.record_wall_time,
        args.checkpoint_every,
        _checkpoint_minutes(args.checkpoint_minutes, args.executor),
        args.save_agents,
        args.tensorboard,
    )
    command = shlex.join(["ge-eval", *(sys.argv[1:] if argv is None else argv)])
    try:
        with sole_sweep([args.out / p.name for p in protocols]):  # --force deletes under it
            if args.force:
                for protocol in protocols:
                    _remove_results(protocol, args.out, agents)
            skipped = {p.name: finished_runs(part(p, agents), args.out) for p in protocols}
            results = run_protocols(
                protocols,
                args.out,
                args.jobs,
                args.executor,
                args.address,
                not args.no_progress,
                options,
                command=command,
                agents=agents,
            )
    except Interrupted as interrupted:
        print(f"ge-eval: {interrupted}", file=sys.stderr)
        return 130
    failed = False
    for name, statuses in results.items():
        failures = {run: status for run, status in statuses.items() if status != "done"}
        done = len(statuses) - len(failures)
        tuning = sum(run.startswith("tuning/") for run in statuses)
        of_them = f" ({tuning} of them tuning runs)" if tuning else ""
        skip = (
            f", {skipped[name]} skipped (finished earlier; --force reruns them)"
            if skipped[name]
            else ""
        )
        print(
            f"{done} runs done{of_them}{skip}, {len(failures)} failed, "
            f"results in {args.out / name}"
        )
        for run, status in sorted(failures.items()):
            print(f"failed: {run}: {status}")
        failed |= bool(failures)
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ge-eval``; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        if args.command == "list":
            from eval_protocols.builtins import builtin_descriptions

            for name, description in builtin_descriptions().items():
                print(f"{name:28} {description}")
            return 0
        if args.command == "run":
            return _run(args, argv)
        if args.command == "reproduction":
            return _reproduction(args)
        if args.command == "aggregate":
            from eval_protocols.aggregate import aggregate

            text, written = aggregate(args.folders, args.figure)
            print(text, end="")
            for path in written:
                print(path)
            return 0
        from eval_protocols.seeds import check_one_schedule
        from eval_protocols.spec import load_results_protocol

        protocol = load_results_protocol(args.folder)
        check_one_schedule(args.folder)
        if args.command == "reference":
            from eval_protocols.reference import write_reference

            for path in write_reference(args.folder, protocol, args.out):
                print(path)
            return 0
        reference = None
        if args.reference is not None:
            from eval_protocols.reference import load_reference

            reference = load_reference(args.reference)
        if args.command == "plot":
            from eval_protocols.plots import plot_folder

            for path in plot_folder(args.folder, protocol, reference):
                print(path)
            return 0
        from eval_protocols.report import report

        print(report(args.folder, protocol, reference), end="")
        return 0
    except KeyboardInterrupt:  # before any run started
        print("ge-eval: interrupted", file=sys.stderr)
        return 130
    except (UsageError, ValueError, FileNotFoundError) as error:  # ProtocolError is a ValueError
        print(
            f"ge-eval: error: {error}" if not str(error).startswith("ge-eval") else f"{error}",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    sys.exit(main())

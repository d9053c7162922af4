"""Where jobs run: in this process, on a local process pool, or on Ray; with progress bars.

Every executor writes the same files: a job's results do not depend on where it ran, and a Ray
task sends its files home for the driver to write under its own ``--out``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from multiprocessing import resource_tracker
from multiprocessing.managers import SyncManager
from pathlib import Path

import torch
from tqdm.auto import tqdm

from eval_protocols.jobs import Job, RunOptions, plan, schedule
from eval_protocols.lockstep import execute, record_failure
from eval_protocols.recording import Files, write_kept, write_tensorboard
from eval_protocols.spec import Protocol


class Interrupted(Exception):
    """Ctrl-C stopped the sweep; ``finished`` runs were written whole, the rest not at all."""

    def __init__(self, finished: int):
        super().__init__(f"interrupted: {finished} runs finished, rerun to resume")
        self.finished = finished


def _one_thread() -> None:
    torch.set_num_threads(1)  # measured faster for these tiny networks
    torch.set_flush_denormal(True)


def _end_with_parent() -> None:
    """End this process as soon as its parent, the sweep's process, has ended, however it ended.

    A sweep killed (``kill``, out of memory) cannot stop its workers: they would train on
    unseen, and a rerun would train their jobs again beside them, on the same cores and files.
    A thread waits on the parent's sentinel, which the system closes when the parent ends (each
    file a worker writes is written atomically, so ending mid-job leaves no half file).
    """
    parent = multiprocessing.parent_process()
    if parent is None:  # not started by multiprocessing
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()


def _worker_init() -> None:
    _one_thread()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver stops its workers itself
    # A worker's bars are off, but tqdm's default lock is a named semaphore that a worker
    # stopped by Ctrl-C would leak (Python then warns about it at exit): use a thread lock.
    tqdm.set_lock(threading.RLock())


def _pool_worker_init() -> None:
    _end_with_parent()  # Ray ends its own workers
    _worker_init()


def _run_jobs(
    protocols: Sequence[Protocol],
    out: Path,
    jobs: int,
    executor: str,
    address: str | None,
    progress: bool,
    options: RunOptions,
) -> dict[str, dict[str, str]]:
    """Run every unfinished job of ``protocols`` on one pool, longest first; their statuses."""
    todo = schedule(j for p in protocols for j in plan(p, out, options))
    phase = " tuning" if protocols and protocols[0].phase else ""
    names = [p.name for p in protocols]
    desc = (
        f"{names[0]}{phase} runs" if len(names) == 1 else f"{phase} runs of {len(names)} protocols"
    )
    # bars on a terminal; in a log file (not a terminal) a plain line per finished batch, since
    # a bar there is one long run of carriage returns
    plain = progress and not sys.stderr.isatty()
    total = sum(len(j.members) for j in todo)
    bars = progress and not plain
    bar = tqdm(total=total, desc=desc.strip(), unit="run", disable=not bars)
    total_episodes = sum(len(j.members) * j.protocol.budget.episodes for j in todo)
    episodes = tqdm(total=total_episodes, desc="episodes", unit="ep", disable=not bars)
    results: dict[str, dict[str, str]] = {name: {} for name in names}
    finished = [0]

    def collect(job: Job, statuses: dict[str, str]) -> None:
        if options.tensorboard is not None:
            write_tensorboard(job, statuses, options.tensorboard)
        results[job.protocol.name].update(statuses)
        bar.update(len(statuses))
        finished[0] += len(statuses)
        if plain:
            print(f"{desc.strip()}: {finished[0]}/{total} finished", file=sys.stderr, flush=True)

    try:
        if todo and executor == "ray":
            _run_ray(todo, collect, address)
        elif todo and jobs <= 1:
            _one_thread()
            for job in todo:
                collect(job, execute(job, _BarQueue(episodes)))
        elif todo:
            _run_pool(todo, collect, jobs, episodes)
    except KeyboardInterrupt:
        done = sum(status == "done" for r in results.values() for status in r.values())
        raise Interrupted(done) from None
    finally:
        bar.close()
        episodes.close()
    return results


class _BarQueue:
    """A queue-like ``put`` that advances a progress bar (for in-process runs)."""

    def __init__(self, bar: tqdm):
        self.bar = bar

    def put(self, count: int) -> None:
        self.bar.update(count)


@contextlib.contextmanager
def _ctrl_c_held():
    """Hold Ctrl-C while the block starts processes (milliseconds), then raise it.

    A process started inside inherits SIGINT blocked for life, so Ctrl-C pressed while the
    workers still import torch prints none of their tracebacks (the driver stops them itself).
    The driver's own Ctrl-C inside only sets a flag, even when another of its threads takes
    the signal (Python runs handlers in the main thread), so that no process is left half
    started; ``KeyboardInterrupt`` is raised as the block ends.
    """
    # multiprocessing's resource tracker unblocks SIGINT once it has started its process: start
    # it first, so that it cannot unblock the signal inside the block
    resource_tracker.ensure_running()
    pressed = []
    previous = signal.signal(signal.SIGINT, lambda *_: pressed.append(True))
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        signal.signal(signal.SIGINT, previous)
    if pressed:
        raise KeyboardInterrupt


def _run_pool(todo: Iterable[Job], collect: Callable, jobs: int, episodes: tqdm) -> None:
    context = multiprocessing.get_context("spawn")
    pool = None
    with contextlib.ExitStack() as stack:
        try:
            with _ctrl_c_held():
                manager = SyncManager(ctx=context)
                manager.start(_end_with_parent)
                stack.enter_context(manager)
                pool = stack.enter_context(
                    concurrent.futures.ProcessPoolExecutor(
                        jobs, mp_context=context, initializer=_pool_worker_init
                    )
                )
                queue = manager.Queue()  # workers report finished episodes for the bar
                # the pool starts its workers in submit, and jobs in submission order: the
                # longest first, as ``schedule`` put them
                futures = {pool.submit(execute, job, queue): job for job in todo}
            _collect_pool(futures, queue, collect, episodes)
        except KeyboardInterrupt:  # stop now: unfinished runs have written nothing yet
            if pool is not None:
                for process in list(pool._processes.values()):  # no public way to stop it
                    process.terminate()
                pool.shutdown(wait=False, cancel_futures=True)
            raise


def _collect_pool(futures: dict, queue, collect: Callable, episodes: tqdm) -> None:
    """Collect the pool's jobs as they finish, advancing the episode bar from the queue."""
    while futures:
        done, _ = concurrent.futures.wait(futures, timeout=0.2, return_when="FIRST_COMPLETED")
        while not queue.empty():
            episodes.update(queue.get())
        for future in done:
            job = futures.pop(future)
            try:
                statuses = future.result()
            except Exception as error:  # noqa: BLE001 - a worker died (killed, out of memory)
                statuses = record_failure(job, f"worker failed: {error!r}\n")
            collect(job, statuses)


RAY_CONNECT_TIMEOUT_S = 10


def ray_address(address: str | None) -> str:
    """What ``ray.init`` joins: a new local Ray without ``--address`` (nor ``RAY_ADDRESS``).

    ``ray.init(address=None)`` would join the cluster this machine started last (the address
    in Ray's ``ray_current_cluster`` file) and, once that head has stopped, retry it for ever.
    A ``host:port`` must answer within ``RAY_CONNECT_TIMEOUT_S`` (else ``ValueError``, one
    line naming it); ``auto`` and ``ray://`` addresses are Ray's to resolve.
    """
    address = address or os.environ.get("RAY_ADDRESS")
    if not address:
        return "local"
    if address == "auto" or "://" in address:
        return address
    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except (OSError, ValueError):
        raise ValueError(
            f"--address {address}: no Ray head answers there (start one with `ray start "
            "--head`, or leave --address out to run on a new local Ray)"
        ) from None
    return address


def _run_ray(todo: list[Job], collect: Callable, address: str | None) -> None:
    try:
        import ray
    except ImportError as error:
        raise ValueError("--executor ray needs Ray: pip install 'ge-exploration[ray]'") from error
    ray.init(
        address=ray_address(address),
        ignore_reinit_error=True,
        include_dashboard=False,
        log_to_driver=False,
    )

    @ray.remote(num_cpus=1)
    def remote(job: Job) -> tuple[dict[int, str], list]:
        _worker_init()
        files = Files(job.out, keep=True)  # sent home: the driver writes them under its --out
        return execute(job, files=files), files.kept

    pending = {remote.remote(job): job for job in todo}  # Ray starts queued tasks in order
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        job = pending.pop(ready[0])
        try:
            statuses, kept = ray.get(ready[0])
            write_kept(job.out, kept)
        except Exception as error:  # noqa: BLE001 - a Ray worker or node died
            statuses = record_failure(job, f"Ray task failed: {error!r}\n")
        collect(job, statuses)

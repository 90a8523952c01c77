"""Run shard jobs in spawned worker processes with one live progress bar (generate and collect)."""

from __future__ import annotations

import multiprocessing as mp
import queue
import signal
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from tqdm import tqdm


def run_shards(jobs: list[Any], run: Callable[[Any], Any], workers: int, initializer: Callable[..., None],
               initargs: tuple, bar: tqdm) -> list[Any]:
    """Run ``run(job)`` for every job in ``min(workers, len(jobs))`` spawned processes.

    Each process first calls ``initializer(*initargs, progress)``, where ``progress`` is a queue on which
    workers put a number of finished samples; the bar advances by them while the shards run.

    A SIGTERM to this process stops the workers too (they would otherwise finish their current shard, a
    minute or more of CPU, after the parent is gone); shards already written stay, so the same call resumes.

    Returns:
        The jobs' results, in completion order. A worker's exception is raised here.
    """
    if not jobs:
        return []
    ctx = mp.get_context("spawn")  # MuJoCo's GL contexts and torch threads do not survive a fork
    progress = ctx.Queue()
    results = []
    pool_size = min(workers, len(jobs))
    with _sigterm_as_exit(), ctx.Pool(pool_size, initializer=initializer, initargs=(*initargs, progress)) as pool:
        pending = pool.imap_unordered(run, jobs)
        while len(results) < len(jobs):
            try:
                while True:
                    bar.update(progress.get(timeout=0.2))
            except queue.Empty:
                pass
            try:
                results.append(pending.next(timeout=0.01))
            except mp.TimeoutError:
                continue
    while not progress.empty():
        bar.update(progress.get())
    return results


@contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """Turn SIGTERM into `SystemExit` while the block runs, so that ``Pool.__exit__`` terminates the workers."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def _exit(signum: int, _frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, _exit)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)

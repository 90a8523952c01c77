"""Run shard jobs in spawned worker processes with one live progress bar (generate and collect)."""

from __future__ import annotations

import multiprocessing as mp
import queue
from typing import Any, Callable

from tqdm import tqdm


def run_shards(jobs: list[Any], run: Callable[[Any], Any], workers: int, initializer: Callable[..., None],
               initargs: tuple, bar: tqdm) -> list[Any]:
    """Run ``run(job)`` for every job in ``min(workers, len(jobs))`` spawned processes.

    Each process first calls ``initializer(*initargs, progress)``, where ``progress`` is a queue on which
    workers put a number of finished samples; the bar advances by them while the shards run.

    Returns:
        The jobs' results, in completion order. A worker's exception is raised here.
    """
    if not jobs:
        return []
    ctx = mp.get_context("spawn")  # MuJoCo's GL contexts and torch threads do not survive a fork
    progress = ctx.Queue()
    results = []
    with ctx.Pool(min(workers, len(jobs)), initializer=initializer, initargs=(*initargs, progress)) as pool:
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

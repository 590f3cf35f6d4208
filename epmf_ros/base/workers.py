"""Jobs in worker processes, with one progress callback in the parent: each worker's ticks travel over a
queue and the parent passes them on while it waits. A worker's exception (an InputError) surfaces in the
parent, and the jobs not yet started are cancelled."""

from __future__ import annotations

import multiprocessing
import queue
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

_progress_queue = None


def _init_worker(progress_queue) -> None:
    global _progress_queue
    _progress_queue = progress_queue


def _call(function: Callable[..., Any], args: tuple) -> Any:
    return function(*args, _progress_queue.put)


def run_in_processes(function: Callable[..., Any], jobs: Sequence[tuple], workers: int,
                     progress: Callable[[int], None] | None) -> list:
    """`function(*job, progress)` for each job, in `workers` spawned processes; the results in job order.

    Args:
        function: a module-level function (it is pickled by name); its last argument takes a callback
            of the number of items done.
        jobs: each job's other arguments.
        progress: called in this process with the workers' ticks.
    """
    # spawn: a fresh interpreter per worker, no inherited ONNX Runtime or tqdm threads
    context = multiprocessing.get_context("spawn")
    ticks = context.Queue()
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                             initargs=(ticks,)) as pool:
        futures = [pool.submit(_call, function, job) for job in jobs]
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(ticks, progress)
                for future in done:
                    future.result()  # a worker's InputError surfaces here
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        _drain(ticks, progress)
        return [future.result() for future in futures]


def _drain(ticks, progress) -> None:
    while True:
        try:
            n = ticks.get_nowait()
        except queue.Empty:
            return
        if progress is not None:
            progress(n)

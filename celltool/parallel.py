"""Executors: run independent jobs on a local process pool, results in job order.

:class:`LocalExecutor` maps a picklable function over a list of picklable jobs. With ``workers=1`` it
runs every job in the calling process (no pool, easy to debug and profile); with more workers it uses a
:class:`concurrent.futures.ProcessPoolExecutor` with the ``forkserver`` start method (``spawn`` where
forkserver is not available), so workers never inherit the parent's threads, open files or BLAS state.

Determinism: an executor never hands out random numbers. Each job carries its own seed (celltool jobs
derive their generator with :func:`celltool.hashing.derive_rng` from the user's seed and the job's
content key), and :meth:`LocalExecutor.map` returns results in job order, so the same jobs and seed give
the same numbers whatever the worker count, chunk size or completion order.

Example (in a script, behind ``if __name__ == "__main__":``, since worker processes import the main
module)::

    with LocalExecutor(2) as executor:
        costs = executor.map(plan_one, jobs)
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from celltool.errors import UsageError

J = TypeVar("J")
R = TypeVar("R")

#: Largest accepted worker count.
MAX_WORKERS = 256


def _run_chunk(fn: Callable[[Any], Any], chunk: Sequence[Any]) -> list[Any]:
    """Run ``fn`` on every job of one chunk (inside a worker process)."""
    return [fn(job) for job in chunk]


def _start_method() -> str:
    methods = multiprocessing.get_all_start_methods()
    return "forkserver" if "forkserver" in methods else "spawn"


class LocalExecutor:
    """A local pool of worker processes (or the calling process alone).

    Args:
        workers: number of worker processes, >= 1; 1 runs every job in the calling process.
        chunksize: jobs sent to a worker at once; None picks ``ceil(n_jobs / (4 * workers))`` (at least
            1), which keeps all workers busy on uneven jobs while bounding the number of submissions.
        start_method: ``"forkserver"`` or ``"spawn"`` (default: forkserver where available).

    Raises:
        UsageError: a worker count or chunk size out of range, or an unknown start method.

    The pool starts on the first :meth:`map` with more than one worker and is reused until
    :meth:`close` (or the end of a ``with`` block).
    """

    def __init__(
        self, workers: int = 1, *, chunksize: int | None = None, start_method: str | None = None
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
            raise UsageError(
                f"the number of workers must be an integer between 1 and {MAX_WORKERS}, not {workers!r}"
            )
        if chunksize is not None and (
            isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1
        ):
            raise UsageError(f"the chunk size must be a positive integer, not {chunksize!r}")
        method = start_method or _start_method()
        if method not in ("forkserver", "spawn"):
            raise UsageError(f"unknown start method {method!r} (known: forkserver, spawn)")
        self.workers = workers
        self.chunksize = chunksize
        self.start_method = method
        self._pool: Any = None

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Shut the worker processes down (pending jobs are cancelled)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _chunks(self, jobs: Sequence[Any]) -> list[list[Any]]:
        size = self.chunksize or max(1, math.ceil(len(jobs) / (4 * self.workers)))
        return [list(jobs[i : i + size]) for i in range(0, len(jobs), size)]

    def map(
        self,
        fn: Callable[[J], R],
        jobs: Sequence[J],
        *,
        on_result: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        """Run ``fn(job)`` for every job; return the results in job order.

        Args:
            fn: a module-level (picklable) function of one job.
            jobs: the picklable jobs.
            on_result: called in the calling process as ``on_result(index, result)`` for each job as its
                chunk finishes (completion order; for progress display and incremental writing).

        Returns:
            ``[fn(jobs[0]), fn(jobs[1]), ...]``.

        An exception raised by ``fn`` propagates to the caller (the remaining jobs are cancelled).
        """
        jobs = list(jobs)
        results: list[Any] = [None] * len(jobs)
        if self.workers == 1 or len(jobs) <= 1:
            for i, job in enumerate(jobs):
                results[i] = fn(job)
                if on_result is not None:
                    on_result(i, results[i])
            return results
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context(self.start_method)
            )
        chunks = self._chunks(jobs)
        starts = [0]
        for chunk in chunks[:-1]:
            starts.append(starts[-1] + len(chunk))
        futures = {
            self._pool.submit(_run_chunk, fn, chunk): start
            for chunk, start in zip(chunks, starts, strict=True)
        }
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=futures.__getitem__):
                    start = futures[future]
                    for offset, value in enumerate(future.result()):
                        results[start + offset] = value
                        if on_result is not None:
                            on_result(start + offset, value)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        return results

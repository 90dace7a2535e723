"""The local executor: a pool of worker processes on this machine (or the calling process alone).

:class:`LocalExecutor` implements the streaming :class:`celltool.parallel.base.Executor` protocol. With
``workers=1`` it runs every job in the calling process (no pool: easy to debug and profile); with more it
uses a :class:`concurrent.futures.ProcessPoolExecutor` with the ``forkserver`` start method (``spawn`` where
forkserver is not available), so workers never inherit the parent's threads, open files or BLAS state.

Workers never outlive the run: each worker watches the process that started the pool and exits within
about a second when it is gone (killed with ``kill -9``, out of memory), and on Linux the kernel also
signals a worker whose parent process dies (``PR_SET_PDEATHSIG``). Worker state (robot models, checkers,
the plugin manager) is built once per process, by an ``initializer`` or lazily by the job function.

Example (in a script, behind ``if __name__ == "__main__":``, since worker processes import the main
module)::

    with LocalExecutor(2) as executor:
        for index, outcome in executor.imap(evaluate, jobs):
            ...
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

from celltool.errors import UsageError
from celltool.parallel.base import check_window

J = TypeVar("J")
R = TypeVar("R")

#: Largest accepted worker count of the local pool.
MAX_WORKERS = 256
#: How often a worker checks that the process that started the pool is still alive [s].
WATCHDOG_PERIOD_S = 0.5
#: The exit status of a worker that ended because the pool's owner died.
ORPHAN_EXIT_STATUS = 70


def _run_chunk(fn: Callable[[Any], Any], chunk: Sequence[Any]) -> list[Any]:
    """Run ``fn`` on every job of one chunk (inside a worker process)."""
    return [fn(job) for job in chunk]


def _start_method() -> str:
    methods = multiprocessing.get_all_start_methods()
    return "forkserver" if "forkserver" in methods else "spawn"


def _set_parent_death_signal() -> None:
    """Ask Linux to send SIGKILL to this process when its parent dies (a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no libc with prctl
        pass


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie, killed but not yet reaped by its parent, counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - a pid reused by another user's process
        return False
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            state = f.read().rpartition(")")[2].split()[0]
    except (OSError, IndexError):  # no procfs (not Linux): the signal test alone
        return True
    return state not in ("Z", "X")


def _watch_owner(owner: int) -> None:
    """Exit this worker process as soon as ``owner`` (the process that made the pool) is gone."""
    while True:
        time.sleep(WATCHDOG_PERIOD_S)
        if not _alive(owner) or os.getppid() == 1:
            os._exit(ORPHAN_EXIT_STATUS)


def _worker_init(owner: int, initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    """Set up one worker process: die with the owner, ignore Ctrl-C (the owner handles it), then init."""
    _set_parent_death_signal()
    threading.Thread(target=_watch_owner, args=(owner,), name="celltool-watchdog", daemon=True).start()
    # Ctrl-C reaches the whole process group; the owner decides what happens to the run.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


class LocalExecutor:
    """A local pool of worker processes (or the calling process alone).

    Args:
        workers: number of worker processes, >= 1; 1 runs every job in the calling process.
        chunksize: jobs sent to a worker in one task. For :meth:`imap` the default is 1 (jobs are
            expensive plans; batch cheap work into block jobs instead); for :meth:`map` of a sized list
            the default is ``ceil(n_jobs / (4 * workers))``.
        start_method: ``"forkserver"`` or ``"spawn"`` (default: forkserver where available).
        initializer: called once in every worker process (and once in the calling process when
            ``workers == 1``) with ``initargs``, to build per-process state.
        initargs: the initializer's arguments (picklable).

    Raises:
        UsageError: a worker count or chunk size out of range, or an unknown start method.

    The pool starts with the first call that needs it and is reused until :meth:`close` (or the end of a
    ``with`` block).
    """

    def __init__(
        self,
        workers: int = 1,
        *,
        chunksize: int | None = None,
        start_method: str | None = None,
        initializer: Callable[..., None] | None = None,
        initargs: tuple[Any, ...] = (),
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
        self.initializer = initializer
        self.initargs = tuple(initargs)
        self._pool: Any = None
        self._initialized_here = False

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        """``{"engine": "local", "workers": n, "start_method": ...}``."""
        return {"engine": "local", "workers": self.workers, "start_method": self.start_method}

    def close(self) -> None:
        """Shut the worker processes down (jobs not yet started are cancelled)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def terminate(self) -> None:
        """Stop the worker processes at once (after an interrupt): running jobs are abandoned."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=5)

    def _ensure_pool(self) -> Any:
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context(self.start_method),
                initializer=_worker_init,
                initargs=(os.getpid(), self.initializer, self.initargs),
            )
        return self._pool

    def _in_process(self, fn: Callable[[J], R], jobs: Iterable[J]) -> Iterator[tuple[int, R]]:
        if self.initializer is not None and not self._initialized_here:
            self.initializer(*self.initargs)
            self._initialized_here = True
        for index, job in enumerate(jobs):
            yield index, fn(job)

    def imap(
        self,
        fn: Callable[[J], R],
        jobs: Iterable[J],
        *,
        window: int | None = None,
        chunksize: int | None = None,
    ) -> Iterator[tuple[int, R]]:
        """Yield ``(index, fn(job))`` in completion order, with at most ``window`` jobs in flight.

        Jobs are drawn from ``jobs`` only as slots free up, so memory is bounded by the window, not by
        the number of jobs. Results finishing together are yielded in job order. An exception raised by
        ``fn`` propagates (jobs not started are cancelled); so does an interrupt, after which the worker
        processes are stopped.
        """
        if self.workers == 1:
            yield from self._in_process(fn, jobs)
            return
        from concurrent.futures import FIRST_COMPLETED, wait

        size = chunksize or self.chunksize or 1
        limit = max(1, math.ceil(check_window(window, self.workers) / size))
        pool = self._ensure_pool()
        source = iter(enumerate(jobs))
        pending: dict[Any, int] = {}
        exhausted = False

        def submit() -> None:
            nonlocal exhausted
            while not exhausted and len(pending) < limit:
                chunk = list(itertools.islice(source, size))
                if chunk:
                    pending[pool.submit(_run_chunk, fn, [job for _, job in chunk])] = chunk[0][0]
                exhausted = len(chunk) < size

        try:
            submit()
            while pending:
                done, _ = wait(set(pending), return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.__getitem__):
                    start = pending.pop(future)
                    values = future.result()
                    for offset, value in enumerate(values):
                        yield start + offset, value
                submit()
        except KeyboardInterrupt:
            self.terminate()
            raise
        except BaseException:
            for future in pending:
                future.cancel()
            raise

    def map(
        self,
        fn: Callable[[J], R],
        jobs: Iterable[J],
        *,
        on_result: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        """Run ``fn(job)`` for every job; return the results in job order.

        Args:
            fn: a module-level (picklable) function of one job.
            jobs: the picklable jobs.
            on_result: called in the calling process as ``on_result(index, result)`` as each job finishes
                (completion order; for progress display and incremental writing).

        Returns:
            ``[fn(jobs[0]), fn(jobs[1]), ...]``.

        An exception raised by ``fn`` propagates to the caller (the remaining jobs are cancelled).
        """
        items = list(jobs)
        if self.workers == 1 or len(items) <= 1:
            serial: list[R] = []
            for index, value in self._in_process(fn, items):
                serial.append(value)
                if on_result is not None:
                    on_result(index, value)
            return serial
        size = self.chunksize or max(1, math.ceil(len(items) / (4 * self.workers)))
        results: list[Any] = [None] * len(items)
        for index, value in self.imap(fn, items, chunksize=size, window=len(items)):
            results[index] = value
            if on_result is not None:
                on_result(index, value)
        return results

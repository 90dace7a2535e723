"""The executor protocol: how celltool runs many independent jobs.

Every command and optimizer that runs more than one job (``metrics``, ``eliminate``, any optimizer plugin)
talks to an :class:`Executor`. Two engines implement it: the local process pool
(:class:`celltool.parallel.local.LocalExecutor`) and a Dask cluster
(:class:`celltool.parallel.dask.DaskExecutor`). :func:`celltool.parallel.make_executor` picks one from the
command line options.

The protocol is streaming: :meth:`Executor.imap` draws jobs lazily from any iterable and keeps at most a
bounded *window* of them in flight, so memory does not grow with the number of jobs (a design space of
millions of compositions streams through it). Results come back in completion order, each with the index
of its job; :meth:`Executor.map` builds the job-order list on top for small job lists.

Feedback: the next job is drawn from the iterable only when a slot of the window frees, after the results
before it have been yielded to the caller. A job source may therefore decide what to run next from the
results seen so far (the elimination's speculative branch and bound draws plans this way, with a window
of the worker count); closing the iterator early cancels the jobs not yet finished.

Determinism: an executor never hands out random numbers. Each job carries its own seed, so results do not
depend on the engine, the worker count or the completion order.

Failures: a job function reports a job-level failure in its return value (the evaluation service returns
an outcome with status ``"error"``); an exception that escapes the job function is a bug and propagates to
the caller, cancelling the jobs not yet started.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol, TypeVar, runtime_checkable

J = TypeVar("J")
R = TypeVar("R")


@runtime_checkable
class Executor(Protocol):
    """Runs picklable module-level functions over picklable jobs, on one machine or many.

    Attributes:
        workers: the number of jobs that run at the same time.
    """

    workers: int

    def imap(
        self, fn: Callable[[J], R], jobs: Iterable[J], *, window: int | None = None
    ) -> Iterator[tuple[int, R]]:
        """Yield ``(index, fn(job))`` for every job, in completion order.

        Args:
            fn: a module-level (picklable) function of one job.
            jobs: the jobs; drawn lazily, so a generator over millions of items is fine.
            window: the most jobs in flight at once (default: 4 per worker).
        """
        ...

    def map(
        self,
        fn: Callable[[J], R],
        jobs: Iterable[J],
        *,
        on_result: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        """Run ``fn`` on every job and return the results in job order (``on_result`` as they finish)."""
        ...

    def close(self) -> None:
        """Release the workers (idempotent)."""
        ...

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for result files: ``{"engine": ..., "workers": ...}``."""
        ...

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...


def default_window(workers: int) -> int:
    """The default number of jobs in flight: four per worker keeps every worker busy on uneven jobs."""
    return max(1, 4 * int(workers))


def check_window(window: int | None, workers: int) -> int:
    """Validate a window argument (None: :func:`default_window`)."""
    if window is None:
        return default_window(workers)
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise ValueError(f"the window must be a positive integer, not {window!r}")
    return window


def ordered_map(
    executor: Executor,
    fn: Callable[[J], R],
    jobs: Iterable[J],
    *,
    on_result: Callable[[int, R], None] | None = None,
) -> list[R]:
    """:meth:`Executor.map` on top of :meth:`Executor.imap`: results in job order."""
    results: dict[int, R] = {}
    for index, value in executor.imap(fn, jobs):
        results[index] = value
        if on_result is not None:
            on_result(index, value)
    return [results[i] for i in range(len(results))]

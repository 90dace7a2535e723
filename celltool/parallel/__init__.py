"""Executors: run many independent jobs on this machine or on a cluster.

- :class:`Executor` (:mod:`celltool.parallel.base`): the streaming protocol every engine implements.
- :class:`LocalExecutor` (:mod:`celltool.parallel.local`): a local process pool, or the calling process.
- :class:`celltool.parallel.dask.DaskExecutor`: a Dask distributed cluster (an existing scheduler, or a
  ``LocalCluster`` on this machine), imported only when asked for.

:func:`make_executor` is the one selection rule of every command (``--workers``, ``--scheduler`` /
``CELLTOOL_SCHEDULER``, ``--dask-local``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from celltool.errors import UsageError
from celltool.parallel.base import Executor, default_window, ordered_map
from celltool.parallel.local import MAX_WORKERS, LocalExecutor

#: The environment variable naming a Dask scheduler address (as ``--scheduler``).
ENV_SCHEDULER = "CELLTOOL_SCHEDULER"


def scheduler_from_env() -> str | None:
    """``CELLTOOL_SCHEDULER`` when set and not empty, else None."""
    value = os.environ.get(ENV_SCHEDULER, "").strip()
    return value or None


def make_executor(
    workers: int = 1,
    scheduler: str | None = None,
    dask_local: int | None = None,
    *,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
) -> Executor:
    """The executor a command asked for.

    Args:
        workers: local worker processes (``--workers``); 1 runs in the calling process.
        scheduler: a Dask scheduler address such as ``tcp://host:8786`` (``--scheduler``; default
            ``CELLTOOL_SCHEDULER``).
        dask_local: start a Dask ``LocalCluster`` of this many worker processes (``--dask-local``).
        initializer: per-worker set-up, with ``initargs``.

    Raises:
        UsageError: more than one engine asked for, or a bad count.
    """
    if scheduler is None and dask_local is None:
        scheduler = scheduler_from_env()
        if scheduler is not None and workers != 1:
            raise UsageError(
                f"--workers {workers} asks for a local pool but {ENV_SCHEDULER} names a Dask scheduler; "
                f"unset {ENV_SCHEDULER} or drop --workers"
            )
    if scheduler is not None and dask_local is not None:
        raise UsageError("give either --scheduler or --dask-local, not both")
    if (scheduler is not None or dask_local is not None) and workers != 1:
        raise UsageError(
            "--workers sets the local pool; with a Dask cluster give only --scheduler or --dask-local"
        )
    if scheduler is None and dask_local is None:
        return LocalExecutor(workers, initializer=initializer, initargs=initargs)
    if dask_local is not None and (
        isinstance(dask_local, bool) or not isinstance(dask_local, int) or dask_local < 1
    ):
        raise UsageError(f"--dask-local needs a positive number of worker processes, not {dask_local!r}")
    from celltool.parallel.dask import DaskExecutor

    return DaskExecutor(scheduler, local_workers=dask_local, initializer=initializer, initargs=initargs)


def worker_cache_directory(executor: Executor, directory: str | None) -> str | None:
    """The cache directory to put in jobs (``CacheSpec.directory``) for ``executor``.

    On this machine (the local pool, a Dask LocalCluster) the jobs use the client's directory. On a Dask
    cluster they carry None: each worker uses its own machine's cache (``CELLTOOL_CACHE_DIR`` there),
    since SQLite-backed caches must not be shared over a network file system (docs/cluster.md).
    """
    info = executor.describe()
    return directory if info.get("engine") != "dask" or info.get("local_cluster") else None


__all__ = [
    "ENV_SCHEDULER",
    "MAX_WORKERS",
    "Executor",
    "LocalExecutor",
    "default_window",
    "make_executor",
    "ordered_map",
    "scheduler_from_env",
    "worker_cache_directory",
]

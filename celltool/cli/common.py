"""Shared helpers of the command modules: global state, cache, plugin manager, output, sessions.

Every command reads the global options through :func:`get_state`, opens the cache with
:func:`open_cache_for`, looks components up in :func:`get_pm` and prints machine-readable output
with :func:`echo_json` (stdout). Progress and logs go to stderr. Commands that run jobs wrap them in
:func:`session`, which calls the event hooks that drive the progress reporter.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from celltool.plugins import PluginManager, get_plugin_manager

if TYPE_CHECKING:  # pragma: no cover
    from celltool.cache import Cache

ENV_PROGRESS = "CELLTOOL_PROGRESS"


@dataclass
class AppState:
    """The global options of one ``celltool`` invocation.

    Attributes:
        cache_dir: ``--cache-dir`` / ``CELLTOOL_CACHE_DIR``, or None for the default location.
        no_cache: ``--no-cache``: compute everything, read and store nothing.
        refresh: ``--refresh``: recompute everything and overwrite the cached values.
        quiet: ``--quiet``: no progress display and no informational messages on stderr.
        progress: ``--progress`` / ``CELLTOOL_PROGRESS=1``: show progress even when stderr is not
            a terminal.
        extra: free room for a command group's own shared options (set in its callback).
        pm: the plugin manager of this invocation (built on first use by :func:`get_pm`).
    """

    cache_dir: Path | None = None
    no_cache: bool = False
    refresh: bool = False
    quiet: bool = False
    progress: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
    pm: PluginManager | None = field(default=None, repr=False, compare=False)

    @property
    def show_progress(self) -> bool:
        """Whether a progress display is wanted: never with ``--quiet``; on a terminal, or when asked."""
        if self.quiet:
            return False
        if self.progress or os.environ.get(ENV_PROGRESS, "").strip() in ("1", "true", "yes"):
            return True
        return bool(getattr(sys.stderr, "isatty", lambda: False)())


def get_state(ctx: typer.Context) -> AppState:
    """The :class:`AppState` of this invocation (defaults when the root callback did not run)."""
    root = ctx.find_root()
    if not isinstance(root.obj, AppState):
        root.obj = AppState()
    return root.obj


def open_cache_for(state: AppState, *, force_enabled: bool = False) -> Cache:
    """Open the cache the global options ask for.

    Args:
        state: the global options.
        force_enabled: open the cache directory even with ``--no-cache`` (``cache info|clear``).
    """
    from celltool.cache import open_cache

    return open_cache(state.cache_dir, enabled=force_enabled or not state.no_cache, refresh=state.refresh)


def get_pm(state: AppState | None = None) -> PluginManager:
    """The plugin manager of this invocation.

    Args:
        state: the global options; the manager is built on first use and kept in ``state.pm`` (one
            per ``celltool`` run, read from the plugin environment variables when it is built).
            Without a state, a new manager is built.
    """
    if state is None:
        return get_plugin_manager()
    if state.pm is None:
        state.pm = get_plugin_manager()
    return state.pm


def check_scheduler(scheduler: str | None, dask_local: int | None) -> None:
    """Check the scheduler address a command will connect to (``--scheduler``, else
    ``CELLTOOL_SCHEDULER`` unless ``--dask-local`` is given) before any work: a malformed address is a
    usage error at once, not a connection attempt that times out after the scene and space are built.

    Raises:
        UsageError: see :func:`celltool.parallel.dask.check_address`.
    """
    from celltool.parallel import scheduler_from_env

    address = scheduler if scheduler is not None or dask_local is not None else scheduler_from_env()
    if address is not None:
        from celltool.parallel.dask import check_address

        check_address(address)


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "as_dict"):
        return obj.as_dict()
    if hasattr(obj, "model_dump"):
        return obj.model_dump(mode="json")
    raise TypeError(f"cannot print a {type(obj).__name__} as JSON")


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def echo_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout (numpy values converted; inf and nan as null)."""
    text = json.dumps(_finite(json.loads(json.dumps(obj, default=_json_default))), indent=2, allow_nan=False)
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def info(state: AppState, message: str) -> None:
    """An informational line on stderr (suppressed by ``--quiet``)."""
    if not state.quiet:
        sys.stderr.write(message + "\n")
        sys.stderr.flush()


class SessionEvents:
    """Reports the jobs of one session to the event hooks (see :func:`session`)."""

    def __init__(self, pm: PluginManager, command: str) -> None:
        self._pm = pm
        self.command = command
        self.jobs = 0
        self.ok = 0
        self.extra: dict[str, Any] = {}

    def job_start(self, name: str, index: int) -> None:
        """Job ``index`` (0-based) named ``name`` starts."""
        self._pm.hook.celltool_job_start(job={"name": name, "index": index})

    def job_finish(
        self, name: str, index: int, *, status: str, cost: float, wall_time_s: float, **more: Any
    ) -> None:
        """Job ``index`` finished with ``status`` (a Status value), ``cost`` [s], ``wall_time_s`` [s]."""
        status = str(getattr(status, "value", status))
        self.jobs += 1
        self.ok += status == "ok"
        job = {
            "name": name,
            "index": index,
            "status": status,
            "cost": float(cost),
            "wall_time_s": float(wall_time_s),
        }
        job.update(more)
        self._pm.hook.celltool_job_finish(job=job)


@contextmanager
def session(state: AppState, command: str, total: int | None = None) -> Iterator[SessionEvents]:
    """Run jobs inside a session: calls ``celltool_session_start`` now and ``celltool_session_finish``
    at the end (also on errors and Ctrl-C).

    Args:
        state: the global options (``progress`` in the session dict follows ``show_progress``).
        command: the command name, e.g. ``"plan"``.
        total: number of jobs, or None when unknown.

    Yields:
        A :class:`SessionEvents`; call ``job_start`` and ``job_finish`` for each job. Entries put in
        its ``extra`` dict are added to the summary.
    """
    pm = get_pm(state)
    events = SessionEvents(pm, command)
    pm.hook.celltool_session_start(
        session={"command": command, "total": total, "progress": state.show_progress, "quiet": state.quiet}
    )
    start = time.perf_counter()
    interrupted = False
    error: str | None = None
    try:
        yield events
    except KeyboardInterrupt:
        interrupted = True
        raise
    except Exception as exc:
        error = str(exc) or type(exc).__name__
        raise
    finally:
        summary = {
            "command": command,
            "jobs": events.jobs,
            "ok": events.ok,
            "wall_time_s": time.perf_counter() - start,
            "interrupted": interrupted,
            "error": error,
        }
        summary.update(events.extra)
        pm.hook.celltool_session_finish(summary=summary)

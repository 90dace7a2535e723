"""Built-in plugin: a progress display on stderr driven by the event hooks.

On a terminal it shows a rich progress bar (jobs done of total, elapsed time, the last job's status
and cost). When stderr is not a terminal but progress was asked for (``--progress`` or
``CELLTOOL_PROGRESS=1``), it prints one plain line per finished job instead, so logs stay readable.
It is silent when the session's ``progress`` flag is False (``--quiet``, or stderr not a terminal
and nothing asked). Disable it entirely with ``CELLTOOL_DISABLE_PLUGINS=reporter_rich``.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from celltool import hookimpl


def _cost_text(cost: Any) -> str:
    try:
        value = float(cost)
    except (TypeError, ValueError):
        return "?"
    return f"{value:.3f} s" if math.isfinite(value) else "no motion"


class _Reporter:
    """The display of one session (created at session start, dropped at session finish)."""

    def __init__(self, session: dict[str, Any]) -> None:
        from rich.console import Console

        self.command = str(session.get("command", "celltool"))
        self.total = session.get("total")
        self.console = Console(file=sys.stderr, stderr=True, highlight=False)
        self.done = 0
        self.progress: Any = None
        self.task: Any = None
        if self.console.is_terminal:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.fields[last]}"),
                console=self.console,
                transient=False,
            )
            self.task = self.progress.add_task(self.command, total=self.total, last="")
            self.progress.start()

    def job_start(self, job: dict[str, Any]) -> None:
        if self.progress is not None:
            self.progress.update(self.task, last=f"running {job.get('name', '')}")

    def job_finish(self, job: dict[str, Any]) -> None:
        self.done += 1
        name = job.get("name", "")
        status = job.get("status", "?")
        cost = _cost_text(job.get("cost"))
        wall = job.get("wall_time_s")
        wall_text = f" in {float(wall):.2f} s" if isinstance(wall, int | float) else ""
        if self.progress is not None:
            self.progress.update(self.task, advance=1, last=f"{name}: {status}, {cost}")
        else:
            of = f"/{self.total}" if self.total is not None else ""
            self.console.print(f"[{self.done}{of}] {name}: {status}, {cost}{wall_text}", markup=False)

    def finish(self, summary: dict[str, Any]) -> None:
        if self.progress is not None:
            self.progress.stop()
        jobs = summary.get("jobs", self.done)
        ok = summary.get("ok", 0)
        wall = float(summary.get("wall_time_s", 0.0))
        if summary.get("interrupted"):
            ending = " (interrupted)"
        elif summary.get("error"):
            ending = " (stopped by an error)"
        else:
            ending = ""
        self.console.print(f"{self.command}: {jobs} jobs, {ok} ok, in {wall:.2f} s{ending}", markup=False)


class _State:
    reporter: _Reporter | None = None


_STATE = _State()


@hookimpl
def celltool_session_start(session: dict[str, Any]) -> None:
    """Start a display when the session asks for progress."""
    _STATE.reporter = _Reporter(session) if session.get("progress") and not session.get("quiet") else None


@hookimpl
def celltool_job_start(job: dict[str, Any]) -> None:
    """Show which job runs."""
    if _STATE.reporter is not None:
        _STATE.reporter.job_start(job)


@hookimpl
def celltool_job_finish(job: dict[str, Any]) -> None:
    """Advance the display by one job."""
    if _STATE.reporter is not None:
        _STATE.reporter.job_finish(job)


@hookimpl
def celltool_session_finish(summary: dict[str, Any]) -> None:
    """Stop the display and print a one-line summary."""
    reporter, _STATE.reporter = _STATE.reporter, None
    if reporter is not None:
        reporter.finish(summary)

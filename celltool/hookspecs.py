"""Hook specifications of celltool: the contract between the host and every plugin.

A plugin is a Python module (or any object) with functions named after these hooks, marked with
``@celltool.hookimpl`` (functions whose name starts with ``celltool_`` are taken as hook
implementations even without the marker, so a misspelled name is caught by
``PluginManager.check_pending`` instead of being ignored silently).

There are two kinds of hooks:

Registration hooks
    One per component kind of :data:`celltool.components.KINDS` (``celltool_register_planners``,
    ``celltool_register_optimizers``, ``celltool_register_scenarios``), generated from that table.
    Called through pluggy once per plugin while the registries are built (the first time a
    component is looked up). Each receives a ``register`` callable; the plugin calls
    ``register(SomeClass)`` once per component. The class must satisfy
    :func:`celltool.components.check_component` for that kind. Two components of one kind with one
    name are an error naming both plugins.

Event hooks
    Observers called by commands while they run (return values are ignored). The built-in
    ``reporter_rich`` plugin draws its progress display from them; a plugin may log, collect
    metrics or notify. They are called in the main process only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import pluggy

from celltool.components import KINDS, ComponentKind

if TYPE_CHECKING:  # pragma: no cover
    import typer

hookspec = pluggy.HookspecMarker("celltool")

#: The callable passed to registration hooks: ``register(component_class)``.
Register = Callable[[type], None]


# --- registration hooks -----------------------------------------------------------------------


def _registration_spec(entry: ComponentKind) -> Callable[[Register], None]:
    """The specification of ``celltool_register_<plural>(register)`` for one component kind."""

    def spec(register: Register) -> None:
        pass

    spec.__name__ = spec.__qualname__ = entry.hook
    spec.__module__ = __name__
    spec.__doc__ = (
        f"Register {entry.summary}.\n\n"
        "    Args:\n"
        f"        register: call ``register({entry.protocol}Class)`` once per {entry.kind}. The class has\n"
        "            ``name`` (kebab-case), ``version`` (a string, bumped whenever its results change: it is\n"
        "            part of every cache key), ``Options`` (a :class:`celltool.Options` model) and\n"
        f"            ``{entry.method}(...)`` (see :class:`celltool.api.{entry.protocol}`).\n"
    )
    return hookspec(spec)


# One registration hook per component kind of the table (celltool_register_planners,
# celltool_register_optimizers, celltool_register_scenarios, ...).
for _entry in KINDS.values():
    globals()[_entry.hook] = _registration_spec(_entry)
del _entry


@hookspec
def celltool_register_commands(app: typer.Typer) -> None:
    """Add commands to the ``celltool`` command line.

    Called once when the command line application is built, after the built-in commands.

    Args:
        app: the root ``typer.Typer`` application; add a command with ``app.command()(function)``
            or a group with ``app.add_typer(sub_app, name=...)``. Raise
            :class:`celltool.errors.CelltoolError` subclasses for user mistakes.
    """


# --- event hooks ------------------------------------------------------------------------------


@hookspec
def celltool_session_start(session: dict[str, Any]) -> None:
    """A command starts a run of jobs (plans, evaluations).

    Args:
        session: ``command`` (str, e.g. ``"plan"``), ``total`` (int number of jobs, or None when
            unknown), ``progress`` (bool: True when a progress display is wanted: not ``--quiet``,
            and stderr is a terminal or ``--progress`` / ``CELLTOOL_PROGRESS=1`` was given),
            ``quiet`` (bool: ``--quiet`` was given). More keys may be added.
    """


@hookspec
def celltool_job_start(job: dict[str, Any]) -> None:
    """One job starts.

    Args:
        job: ``name`` (str, a short label such as the planner and scene), ``index`` (int, 0-based).
    """


@hookspec
def celltool_job_finish(job: dict[str, Any]) -> None:
    """One job finished (successfully or not).

    Args:
        job: ``name`` (str), ``index`` (int, 0-based), ``status`` (str: a
            :class:`celltool.api.Status` value such as ``"ok"`` or ``"no solution"``, or
            ``"error"``), ``cost`` (float [s], inf without a motion), ``wall_time_s`` (float [s]).
            More keys may be present (e.g. ``cache_hits``).
    """


@hookspec
def celltool_session_finish(summary: dict[str, Any]) -> None:
    """The run of jobs ended (also after an error or Ctrl-C).

    Args:
        summary: ``command`` (str), ``jobs`` (int: jobs finished), ``ok`` (int: jobs with status
            ``"ok"``), ``wall_time_s`` (float [s]), ``interrupted`` (bool), ``error`` (str or
            None: the one-line reason when the run ended with an error). More keys may be present
            (e.g. ``cache`` with hit/miss counters).
    """

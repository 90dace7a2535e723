"""Hook specifications of celltool: the contract between the host and every plugin.

A plugin is a Python module (or any object) with functions named after these hooks, marked with
``@celltool.hookimpl`` (functions whose name starts with ``celltool_`` are taken as hook
implementations even without the marker, so a misspelled name is caught by
``PluginManager.check_pending`` instead of being ignored silently).

There are two kinds of hooks:

Registration hooks
    Called once per plugin while the registries are built (the first time a component is looked up).
    Each receives a ``register`` callable; the plugin calls ``register(SomeClass)`` once per
    component. The class must satisfy :func:`celltool.api.check_component` for that kind. Two
    components of one kind with one name are an error naming both plugins.

Event hooks
    Observers called by commands while they run (return values are ignored). The built-in
    ``reporter_rich`` plugin draws its progress display from them; a plugin may log, collect
    metrics or notify. They are called in the main process only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pluggy

hookspec = pluggy.HookspecMarker("celltool")

#: The callable passed to registration hooks: ``register(component_class)``.
Register = Callable[[type], None]


# --- registration hooks -----------------------------------------------------------------------


@hookspec
def celltool_register_planners(register: Register) -> None:
    """Register motion-level planners.

    Args:
        register: call ``register(PlannerClass)`` for each planner. The class has ``name``
            (kebab-case), ``version`` (a string, bumped whenever its results change: it is part of
            every cache key), ``Options`` (a :class:`celltool.Options` model) and
            ``plan(problem, options, *, rng, context) -> MotionResult``
            (see :class:`celltool.api.Planner`).
    """


@hookspec
def celltool_register_optimizers(register: Register) -> None:
    """Register high-level design optimizers.

    Args:
        register: call ``register(OptimizerClass)`` for each optimizer
            (see :class:`celltool.api.Optimizer`).
    """


@hookspec
def celltool_register_criteria(register: Register) -> None:
    """Register elimination criteria (for ``hierarchical-elimination`` and ``celltool eliminate``).

    Args:
        register: call ``register(CriterionClass)`` for each criterion
            (see :class:`celltool.elimination.criteria.Criterion`).
    """


@hookspec
def celltool_register_scenarios(register: Register) -> None:
    """Register scenario generators (fixed parameters theta: scenes with task poses).

    Args:
        register: call ``register(ScenarioClass)`` for each scenario; ``generate(options, seed)``
            must be pure and deterministic (see :class:`celltool.api.Scenario`).
    """


@hookspec
def celltool_register_commands(app: Any) -> None:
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

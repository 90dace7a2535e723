"""The ``celltool`` command line: the root application and the one error boundary.

:func:`main` is the console script. It builds the application (the global options, the commands of
:data:`COMMAND_MODULES`, then commands added by plugins through ``celltool_register_commands``),
runs it, and turns every failure into one line on stderr and an exit code
(:class:`celltool.errors.ExitCode`):

- a :class:`~celltool.errors.CelltoolError`: ``celltool: error: <message>`` and its exit code;
- a bad command line (unknown option, missing argument): one line, ``ExitCode.USAGE``;
- Ctrl-C or SIGTERM: ``celltool: interrupted`` (with where the finished results are, when a command
  wrote any) and ``ExitCode.INTERRUPTED``;
- anything else (a bug): ``celltool: internal error: <type>: <message>``, ``ExitCode.FAILURE``.

``CELLTOOL_DEBUG=1`` prints the traceback too. Warnings are printed as
``celltool: warning: <message>`` lines on stderr.

Each run builds its own plugin manager and application (:func:`build_app`), so nothing is kept
between runs in one process. ``app`` (a new ``typer.Typer`` application on every access) is
importable for tests: ``from celltool.cli.main import app``.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
import typer.main

from celltool import __version__
from celltool.cli.common import AppState, get_pm
from celltool.errors import CelltoolError, ExitCode, RunInterrupted, UsageError
from celltool.plugins import PluginManager


def _base(cls: type, name: str) -> Any:
    """The base class called ``name`` of ``cls`` (click's exception classes, reached through typer's
    public ``BadParameter`` so that no private typer module is imported)."""
    for base in cls.__mro__:
        if base.__name__ == name:
            return base
    raise ImportError(f"{cls.__name__} has no base class {name!r}")  # pragma: no cover


#: click's exception classes as typer uses them: ``BadParameter`` < ``UsageError`` < ``ClickException``.
ClickUsageError = _base(typer.BadParameter, "UsageError")
ClickException = _base(typer.BadParameter, "ClickException")

#: Command modules under ``celltool.cli``; each defines ``register(app: typer.Typer) -> None``.
COMMAND_MODULES: tuple[str, ...] = (
    "plugins",
    "cache",
    "modules",
    "compositions",
    "export",
    "scenario",
    "plan",
    "show",
    "render",
    "metrics",
    "eliminate",
    "optimize",
    "report",
)

ENV_DEBUG = "CELLTOOL_DEBUG"

HELP = (
    "Design robot work cells by bilevel optimization.\n\n"
    "A high-level optimizer proposes module compositions of a modular robot with endlessly rotating joints; "
    "a motion-level planner computes the time-optimal motion of each design through a task "
    "(a palletization: boxes from a conveyor to a pallet) and returns its duration."
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"celltool {__version__}")
        raise typer.Exit()


def _root(
    ctx: typer.Context,
    cache_dir: Annotated[
        Path | None,
        typer.Option(
            "--cache-dir",
            envvar="CELLTOOL_CACHE_DIR",
            help="Cache directory (default: the user cache directory, e.g. ~/.cache/celltool; "
            "an empty CELLTOOL_CACHE_DIR counts as unset).",
        ),
    ] = None,
    no_cache: Annotated[
        bool, typer.Option("--no-cache", help="Compute everything; read and store nothing.")
    ] = False,
    refresh: Annotated[
        bool, typer.Option("--refresh", help="Recompute everything and overwrite the cached values.")
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress display or messages on stderr.")
    ] = False,
    progress: Annotated[
        bool,
        typer.Option(
            "--progress",
            envvar="CELLTOOL_PROGRESS",
            help="Show progress on stderr even when it is not a terminal.",
        ),
    ] = False,
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    if no_cache and refresh:
        raise UsageError("--no-cache and --refresh exclude each other (--refresh recomputes and stores)")
    pm = ctx.obj.pm if isinstance(ctx.obj, AppState) else None
    ctx.obj = AppState(
        cache_dir=cache_dir, no_cache=no_cache, refresh=refresh, quiet=quiet, progress=progress, pm=pm
    )


def _plain_flags() -> None:
    """Show boolean flags as plain flags in ``--help`` (``--force``, not ``--force <bool>``).

    typer's help labels every option with its type; a flag takes no value, so its label is dropped
    (options that take a value keep theirs).
    """
    from typer.core import TyperOption

    if getattr(TyperOption, "_celltool_plain_flags", False):
        return
    shown = TyperOption.display_type_rich

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) and self.metavar is None:
            return None
        return shown(self, ctx)

    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]
    TyperOption._celltool_plain_flags = True  # type: ignore[attr-defined]


def build_app(pm: PluginManager | None = None) -> typer.Typer:
    """A new application with the global options, the command modules and the plugins' commands.

    Args:
        pm: the plugin manager whose plugins add commands (default: a new one).

    Raises:
        PluginError: a plugin fails to load or to add its commands.
    """
    application = typer.Typer(
        name="celltool",
        help=HELP,
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        rich_markup_mode=None,  # plain help text: the help needs no rich (and starts faster)
        context_settings={"help_option_names": ["-h", "--help"]},
    )
    _plain_flags()
    application.callback()(_root)
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"celltool.cli.{name}")
        module.register(application)
    (pm if pm is not None else get_pm()).register_commands(application)
    return application


def __getattr__(name: str) -> Any:
    if name == "app":
        return build_app()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _error(message: str) -> None:
    sys.stderr.write(f"celltool: error: {_one_line(message)}\n")
    sys.stderr.flush()


def _show_warning(
    message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None
) -> None:
    sys.stderr.write(f"celltool: warning: {_one_line(str(message))}\n")


def _debug() -> bool:
    return os.environ.get(ENV_DEBUG, "").strip() not in ("", "0", "false", "no")


class _Interrupts:
    """Ctrl-C and SIGTERM for one run: both raise KeyboardInterrupt (finished results are kept, workers
    stopped) and are remembered, since typer turns a KeyboardInterrupt into a silent exit code 130."""

    def __init__(self) -> None:
        self.seen = False

    def __call__(self, signum: int, frame: Any) -> None:
        self.seen = True
        raise KeyboardInterrupt


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``) and return the exit code."""
    if threading.current_thread() is not threading.main_thread():
        return _run(argv, _Interrupts())
    interrupts = _Interrupts()
    previous_term = signal.signal(signal.SIGTERM, interrupts)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:  # an ignored SIGINT (a background job) stays ignored
        signal.signal(signal.SIGINT, interrupts)
    try:
        return _run(argv, interrupts)
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        if previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)


def _run(argv: Sequence[str] | None, interrupts: _Interrupts) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    debug = _debug()
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            state = AppState(pm=get_pm())
            command = typer.main.get_command(build_app(state.pm))
            rv = command.main(args=args, prog_name="celltool", standalone_mode=False, obj=state)
            if interrupts.seen and rv == int(ExitCode.INTERRUPTED):
                raise KeyboardInterrupt  # typer's silent exit 130 for an interrupt: say it
            return int(rv) if isinstance(rv, int) and not isinstance(rv, bool) else int(ExitCode.OK)
        except RunInterrupted as exc:
            if debug:
                traceback.print_exc()
            sys.stderr.write(f"celltool: interrupted; {_one_line(exc.message)}\n")
            return int(ExitCode.INTERRUPTED)
        except CelltoolError as exc:
            if debug:
                traceback.print_exc()
            _error(exc.message)
            return int(exc.exit_code)
        except ClickUsageError as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":
                text = exc.format_message().strip()  # typer has printed the help already when empty
                if text:
                    sys.stderr.write(text + "\n")
                return int(ExitCode.USAGE)
            if debug:
                traceback.print_exc()
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            _error(exc.format_message() + hint)
            return int(ExitCode.USAGE)
        except ClickException as exc:
            if debug:
                traceback.print_exc()
            _error(exc.format_message())
            return int(exc.exit_code) or int(ExitCode.FAILURE)
        except (KeyboardInterrupt, typer.Abort):
            if debug:
                traceback.print_exc()
            sys.stderr.write("celltool: interrupted\n")
            return int(ExitCode.INTERRUPTED)
        except BrokenPipeError:
            # stdout closed early (e.g. piped into head): nothing more to say
            try:
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115
            except OSError:
                pass
            return int(ExitCode.FAILURE)
        except Exception as exc:
            if debug:
                traceback.print_exc()
            text = _one_line(str(exc))
            sys.stderr.write(
                f"celltool: internal error: {type(exc).__name__}{': ' + text if text else ''}"
                f"{'' if debug else ' (set CELLTOOL_DEBUG=1 for the traceback)'}\n"
            )
            return int(ExitCode.FAILURE)


def main(argv: Sequence[str] | None = None) -> int:
    """The console script (its wrapper exits with the returned code); see :func:`run`."""
    return run(argv)

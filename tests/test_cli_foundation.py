"""The command line frame: help, version, plugins --json, global options and the one error boundary."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

import celltool
from celltool.api import COMPONENT_KINDS
from celltool.errors import ExitCode

PROBE_PLUGIN = """
    import json
    import typer
    from celltool import hookimpl
    from celltool.errors import InputError
    from celltool.cli.common import get_state, open_cache_for

    @hookimpl
    def celltool_register_commands(app):
        @app.command("probe-state")
        def probe_state(ctx: typer.Context) -> None:
            '''Print the global options.'''
            s = get_state(ctx)
            cache = open_cache_for(s)
            typer.echo(json.dumps({
                "cache_dir": None if s.cache_dir is None else str(s.cache_dir),
                "no_cache": s.no_cache, "refresh": s.refresh, "quiet": s.quiet, "progress": s.progress,
                "show_progress": s.show_progress, "cache_enabled": cache.enabled,
            }))

        @app.command("probe-input-error")
        def probe_input_error() -> None:
            raise InputError("scene file cell.json: 'poses' must be a list\\n(second line is folded)")

        @app.command("probe-bug")
        def probe_bug() -> None:
            raise RuntimeError("an unexpected failure")

        @app.command("probe-interrupt")
        def probe_interrupt() -> None:
            raise KeyboardInterrupt
"""


@pytest.fixture
def probe(tmp_path, monkeypatch):
    (tmp_path / "probe_plugin.py").write_text(textwrap.dedent(PROBE_PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "probe_plugin")


def test_help_lists_commands_and_global_options(run_cli):
    result = run_cli(["--help"])
    assert result.code == 0
    for word in (
        "plugins",
        "cache",
        "--cache-dir",
        "--no-cache",
        "--refresh",
        "--quiet",
        "--progress",
        "--version",
    ):
        assert word in result.out
    assert run_cli(["cache", "--help"]).code == 0


def test_no_arguments_shows_help_with_usage_code(run_cli):
    result = run_cli([])
    assert result.code == ExitCode.USAGE and "Usage" in result.out + result.err
    assert "error" not in result.err


def test_version(run_cli):
    result = run_cli(["--version"])
    assert (result.code, result.out) == (0, f"celltool {celltool.__version__}\n")


def test_plugins_json_is_a_list_of_components(run_cli):
    result = run_cli(["plugins", "--json"])
    assert result.code == 0, result.err
    rows = json.loads(result.out)
    assert isinstance(rows, list)
    for row in rows:
        assert {"kind", "name", "version", "origin"} <= set(row)
        assert row["kind"] in COMPONENT_KINDS and row["origin"] == "builtin"
    text = run_cli(["plugins"])
    assert text.code == 0 and text.out.splitlines()[0].split() == [
        "KIND",
        "NAME",
        "VERSION",
        "ORIGIN",
        "PLUGIN",
    ]
    assert len(text.out.splitlines()) == 1 + max(len(rows), 1)


def test_global_options_reach_the_state(probe, run_cli, tmp_path):
    result = run_cli(["--cache-dir", str(tmp_path / "c"), "--quiet", "--progress", "probe-state"])
    assert result.code == 0, result.err
    state = json.loads(result.out)
    assert state == {
        "cache_dir": str(tmp_path / "c"),
        "no_cache": False,
        "refresh": False,
        "quiet": True,
        "progress": True,
        "show_progress": False,  # --quiet wins
        "cache_enabled": True,
    }
    state = json.loads(run_cli(["--no-cache", "probe-state"]).out)
    assert state["no_cache"] and not state["cache_enabled"]
    assert state["cache_dir"] == os.environ["CELLTOOL_CACHE_DIR"]  # the environment variable


def test_progress_from_environment(probe, run_cli, monkeypatch):
    monkeypatch.setenv("CELLTOOL_PROGRESS", "1")
    state = json.loads(run_cli(["probe-state"]).out)
    assert state["progress"] and state["show_progress"]


def test_celltool_error_is_one_line_with_its_exit_code(probe, run_cli):
    result = run_cli(["probe-input-error"])
    assert result.code == ExitCode.INPUT
    assert result.err_lines == [
        "celltool: error: scene file cell.json: 'poses' must be a list (second line is folded)"
    ]
    assert result.out == ""


def test_unexpected_exception_is_an_internal_error_line(probe, run_cli):
    result = run_cli(["probe-bug"])
    assert result.code == ExitCode.FAILURE
    assert len(result.err_lines) == 1
    assert result.err_lines[0].startswith("celltool: internal error: RuntimeError: an unexpected failure")
    assert "Traceback" not in result.err


def test_debug_shows_the_traceback(probe, run_cli, monkeypatch):
    monkeypatch.setenv("CELLTOOL_DEBUG", "1")
    result = run_cli(["probe-input-error"])
    assert result.code == ExitCode.INPUT
    assert "Traceback (most recent call last)" in result.err and "InputError" in result.err


def test_interrupt_exit_code(probe, run_cli):
    assert run_cli(["probe-interrupt"]).code == ExitCode.INTERRUPTED


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--bogus"], "No such option: --bogus"),
        (["no-such-command"], "No such command 'no-such-command'"),
        (["cache", "info", "--namespace"], "requires an argument"),
        (["--no-cache", "--refresh", "plugins"], "--no-cache and --refresh exclude each other"),
    ],
)
def test_usage_errors_are_one_line(run_cli, args, fragment):
    result = run_cli(args)
    assert result.code == ExitCode.USAGE
    assert len(result.err_lines) == 1 and result.err_lines[0].startswith("celltool: error: ")
    assert fragment in result.err_lines[0]


def _console_script() -> Path:
    return Path(sysconfig.get_path("scripts")) / "celltool"


def test_console_script_end_to_end(tmp_path):
    """The installed ``celltool`` script: JSON on stdout, one error line, exit codes, no traceback."""
    script = _console_script()
    if not script.exists():
        script = Path(sys.executable).parent / "celltool"
    env = dict(os.environ, CELLTOOL_CACHE_DIR=str(tmp_path / "cache"))
    ok = subprocess.run([str(script), "plugins", "--json"], capture_output=True, text=True, env=env)
    assert ok.returncode == 0, ok.stderr
    assert all({"kind", "name", "version", "origin"} <= set(row) for row in json.loads(ok.stdout))
    bad = subprocess.run(
        [str(script), "cache", "info", "--frobnicate"], capture_output=True, text=True, env=env
    )
    assert bad.returncode == ExitCode.USAGE
    errors = [line for line in bad.stderr.splitlines() if line.startswith("celltool: error:")]
    assert len(errors) == 1 and "Traceback" not in bad.stderr

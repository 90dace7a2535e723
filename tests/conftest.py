"""Shared fixtures: an isolated environment for every test, plugin managers, and an in-process CLI.

Every test runs with ``CELLTOOL_DISABLE_PLUGIN_AUTOLOAD=1`` (installed third-party plugins are never
loaded, except by the one test that installs the example plugin package on purpose), a fresh cache
directory under ``tmp_path`` and no plugin selection variables from the caller's shell.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import celltool  # noqa: F401  # first, before numpy: its OpenBLAS kernel default (celltool.BLAS_KERNEL)


def pytest_configure(config: pytest.Config) -> None:
    """Make SIGINT deliverable to the commands the tests start.

    A test run started as a background job of a shell without job control (``cmd &`` in a script, a
    detached CI runner) inherits an ignored SIGINT. Every process it starts keeps that ignored SIGINT,
    and celltool leaves an ignored SIGINT ignored, as a background job should. Then the tests of Ctrl-C
    (exit code 130, a stopped Dask client) could not send one. With a handler installed in the test
    process, the processes it starts get the default disposition again, as they do under a terminal.
    """
    import signal

    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


_ENV_CLEARED = (
    "CELLTOOL_LOAD_PLUGINS",
    "CELLTOOL_DISABLE_PLUGINS",
    "CELLTOOL_PROGRESS",
    "CELLTOOL_DEBUG",
    "CELLTOOL_CACHE_DIR",
    "CELLTOOL_SCHEDULER",
    "CELLTOOL_CONNECT_TIMEOUT",
)


@pytest.fixture(autouse=True)
def isolated_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[None]:
    """No installed entry point plugins, a private cache directory, no plugin selection variables."""
    for name in _ENV_CLEARED:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD", "1")
    monkeypatch.setenv("CELLTOOL_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    yield


@pytest.fixture
def cache_dir(tmp_path: Path) -> Path:
    """An empty cache directory."""
    path = tmp_path / "cache"
    path.mkdir()
    return path


@pytest.fixture
def make_pm() -> Callable[..., Any]:
    """Build a plugin manager from the given plugin objects only (no built-ins, no entry points).

    Usage: ``pm = make_pm(("name", plugin_module_or_object), ...)``; ``builtins=True`` adds the
    built-in plugins first.
    """
    from celltool.plugins import get_plugin_manager

    def build(*plugins: tuple[str, Any], builtins: bool = False) -> Any:
        from celltool.plugins import DEFAULT_PLUGINS

        pm = get_plugin_manager(
            entry_points=False, load=[], disable=[], builtins=DEFAULT_PLUGINS if builtins else ()
        )
        for name, plugin in plugins:
            pm.add_plugin(plugin, name)
        pm.check_pending()
        return pm

    return build


@dataclass
class CliResult:
    """Exit code and captured output of one in-process ``celltool`` run."""

    code: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        """The stderr lines, without warnings about plugins that failed to load."""
        return [line for line in self.err.splitlines() if not line.startswith("celltool: warning: plugin ")]


@pytest.fixture
def run_cli(capsys: pytest.CaptureFixture[str]) -> Callable[[Sequence[str]], CliResult]:
    """Run ``celltool ARGS`` in this process through the real error boundary (``main``)."""
    from celltool.cli.main import main

    def run(args: Sequence[str]) -> CliResult:
        capsys.readouterr()
        code = main(list(args))
        captured = capsys.readouterr()
        return CliResult(code=code, out=captured.out, err=captured.err)

    return run

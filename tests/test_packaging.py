"""Packaging: the wheel holds every module and data file; a real third-party plugin installs and runs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from celltool.plugins import DEFAULT_PLUGINS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "tests" / "example_plugin"
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")


def _copy_tree(src: Path, dst: Path) -> None:
    shutil.copytree(src, dst, ignore=IGNORED)


def _files(folder: Path, pattern: str = "*") -> list[Path]:
    return sorted(
        p
        for p in folder.rglob(pattern)
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    )


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    """A wheel built from a clean copy of the source tree (the working tree stays untouched)."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for folder in ("celltool", "plugins", "data"):
        _copy_tree(ROOT / folder, src / folder)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(src),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (path,) = out.glob("celltool-*.whl")
    with zipfile.ZipFile(path) as zf:
        yield zf


def test_wheel_contains_every_builtin_plugin(wheel):
    names = set(wheel.namelist())
    existing = [m for m in DEFAULT_PLUGINS if (ROOT / "plugins" / f"{m.rsplit('.', 1)[-1]}.py").exists()]
    assert existing, "no built-in plugin module exists"
    for module in existing:
        assert f"{module.replace('.', '/')}.py" in names
    assert "celltool_plugins/__init__.py" in names


def test_wheel_contains_every_data_file_and_module(wheel):
    names = set(wheel.namelist())
    data_files = _files(ROOT / "data")
    assert [p for p in data_files if p.parent.name == "modules" and p.suffix == ".json"]
    for path in data_files:
        assert f"celltool_data/{path.relative_to(ROOT / 'data').as_posix()}" in names, path
    for path in _files(ROOT / "celltool", "*.py") + _files(ROOT / "plugins", "*.py"):
        rel = path.relative_to(ROOT).as_posix().replace("plugins/", "celltool_plugins/", 1)
        assert rel in names, f"{rel} missing: list its package in pyproject.toml"


def test_wheel_declares_console_script_and_dependencies(wheel):
    (entry_points,) = [n for n in wheel.namelist() if n.endswith(".dist-info/entry_points.txt")]
    text = wheel.read(entry_points).decode()
    assert "[console_scripts]" in text and "celltool = celltool.cli.main:main" in text
    (metadata,) = [n for n in wheel.namelist() if n.endswith(".dist-info/METADATA")]
    requires = [
        line.split(":", 1)[1].strip()
        for line in wheel.read(metadata).decode().splitlines()
        if line.startswith("Requires-Dist:")
    ]
    declared = {
        r.split(";")[0].split("[")[0].split("<")[0].split(">")[0].split("=")[0].split("!")[0].strip().lower()
        for r in requires
    }
    for dep in (
        "typer",
        "pluggy",
        "diskcache",
        "h5py",
        "rich",
        "numpy",
        "scipy",
        "pin",
        "coal",
        "mujoco",
        "toppra",
        "ompl",
        "platformdirs",
        "distributed",
    ):
        assert dep in declared, dep
    for extra in ("dask-jobqueue", "bokeh"):
        assert any(r.startswith(extra) and 'extra == "cluster"' in r for r in requires), extra
    assert any(r.startswith("ompl") and "1.7" in r for r in requires)
    for dev in ("pytest", "hypothesis", "ruff", "mypy"):
        assert any(r.startswith(dev) and 'extra == "dev"' in r for r in requires), dev


def _celltool_script() -> str:
    script = Path(sysconfig.get_path("scripts")) / "celltool"
    return str(script if script.exists() else Path(sys.executable).parent / "celltool")


@pytest.fixture
def installed_example(tmp_path) -> Path:
    """The example plugin package pip-installed into a private site directory (returned).

    A real ``pip install`` (no dependencies, no build isolation), but into its own directory put on
    ``PYTHONPATH`` of the commands below rather than into the shared environment: concurrent test runs
    cannot race on installing and uninstalling it, and a killed run leaves nothing installed.
    """
    src = tmp_path / "example_plugin"
    _copy_tree(EXAMPLE, src)
    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "--target",
            str(site),
            str(src),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    assert (site / "celltool_example_plugin" / "__init__.py").exists()
    return site


def _env(tmp_path: Path, site: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "CELLTOOL_DISABLE_PLUGIN_AUTOLOAD"}
    env["CELLTOOL_CACHE_DIR"] = str(tmp_path / "cache")
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [os.environ.get("PYTHONPATH")])])
    return env


def test_installed_example_plugin_is_found_and_usable(installed_example, tmp_path):
    env = _env(tmp_path, installed_example)
    listed = subprocess.run(
        [_celltool_script(), "plugins", "--json"], capture_output=True, text=True, env=env
    )
    assert listed.returncode == 0, listed.stderr
    rows = {(r["kind"], r["name"]): r for r in json.loads(listed.stdout)}
    row = rows[("planner", "straight-line")]
    assert (row["version"], row["origin"], row["plugin"]) == (
        "0.1.0",
        "celltool-example-plugin 0.1.0",
        "example_straight_line",
    )

    # entry point plugins can be switched off by name
    blocked = subprocess.run(
        [_celltool_script(), "plugins", "--json"],
        capture_output=True,
        text=True,
        env=dict(env, CELLTOOL_DISABLE_PLUGINS="example_straight_line"),
    )
    assert ("planner", "straight-line") not in {(r["kind"], r["name"]) for r in json.loads(blocked.stdout)}

    out = tmp_path / "run.h5"
    planned = subprocess.run(
        [
            _celltool_script(),
            "plan",
            "--scenario",
            "palletization:simple",
            "--seed",
            "1",
            "--planner",
            "straight-line",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert planned.returncode in (0, 3), planned.stderr
    from celltool.results import read_results

    plans = read_results(out).plans
    assert plans and plans[0].planner == "straight-line" and plans[0].planner_version == "0.1.0"

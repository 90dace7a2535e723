"""What the elimination tests share: cheap planner settings, the subspace around the default arm, an
in-process ``celltool`` run, and the part of an ``eliminate --json`` result that must not vary."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from celltool.robot import DEFAULT_COMPOSITION, DesignSpace

#: Reduced spline settings (the planning logic, not the arm, is under test).
CHEAP = [
    "max_nodes=3",
    "stage1.n_eval=30",
    "stage1.pop_size=12",
    "stage1.max_iter=15",
    "stage2.n_eval=30",
    "stage2.pop_size=12",
    "stage2.max_iter=20",
]


def cheap_flags() -> list[str]:
    """``-o KEY=VALUE`` for every cheap setting."""
    return [arg for o in CHEAP for arg in ("-o", o)]


def subspace(half: int) -> str:
    """``A:B``: the ranks of the ``half`` compositions on each side of the default arm (>= 4 motors)."""
    c = DesignSpace(min_motors=4).rank(DEFAULT_COMPOSITION)
    return f"{c - half}:{c + half}"


def eliminate_args(half: int, *extra: str) -> list[str]:
    """``eliminate`` on the one-box simple scene of seed 0 over :func:`subspace`, cheap settings."""
    out = ["eliminate", "--scenario", "palletization:simple", "--seed", "0", "--boxes", "1"]
    return [*out, "--range", subspace(half), *cheap_flags(), *extra]


def run_in_process(args: list[str], cache: Path) -> tuple[int, str, str]:
    """Run ``celltool --cache-dir CACHE ARGS`` in this process: (exit code, stdout, stderr)."""
    from celltool.cli.main import run

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run(["--cache-dir", str(cache), *args])
    return code, out.getvalue(), err.getvalue()


def comparable(obj: dict) -> dict:
    """An ``eliminate --json`` result without CPU times and resume counters (which legitimately differ)."""
    return {
        "status": obj["status"],
        "top": obj["top"],
        "funnel": [{k: v for k, v in s.items() if k != "cpu_s"} for s in obj["funnel"]],
        "evaluated": obj["evaluated"],
        "planned": obj["planned"],
        "pruned_by_bound": obj["pruned_by_bound"],
    }

"""Summaries of elimination result files (``celltool show``) and the robot of a stored plan."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np


def is_elimination_file(path: str | Path) -> bool:
    """Whether ``path`` is an HDF5 result file with root attribute ``kind = "elimination"``."""
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return f.attrs.get("kind") == "elimination"
    except OSError:
        return False


def summarize_elimination(path: str | Path) -> dict[str, Any]:
    """The JSON-able summary of an elimination result file.

    Raises:
        ResultFileError: the file is not a readable elimination result file.
    """
    from celltool.elimination.store import read_elimination

    ef = read_elimination(path)
    ev = ef.evaluated
    el = ef.elimination
    chain = el.get("chain") or []
    names = [c.get("name", "?") for c in chain]
    per_stage = []
    stage = ev["stage"]
    for s, name in enumerate(names):
        per_stage.append(
            {
                "stage": name,
                "rows": int(np.count_nonzero(stage == s)),
                "cpu_s": float(ev["cpu_s"][stage == s].sum()),
            }
        )
    top = []
    for rec in ef.plans:
        meta = (rec.stats or {}).get("elimination", {})
        top.append(
            {
                "top_rank": meta.get("top_rank"),
                "rank": meta.get("rank"),
                "composition": meta.get("composition"),
                "cost": float(rec.cost),
                "lower_bound": meta.get("lower_bound"),
                "seed": rec.seed,
                "samples": 0 if rec.t is None else int(len(rec.t)),
            }
        )
    return {
        "path": str(path),
        "kind": "elimination",
        "celltool_version": ef.attrs.get("celltool_version"),
        "created": ef.attrs.get("created"),
        "command": ef.attrs.get("command"),
        "status": el.get("status"),
        "complete": bool(el.get("complete", False)),
        "planner": el.get("planner"),
        "planner_overrides": el.get("planner_overrides"),
        "seed": el.get("seed"),
        "space": ef.space,
        "scene": {
            "name": ef.scene.get("name"),
            "boxes": len(ef.scene.get("boxes", [])),
            "poses": len(ef.scene.get("poses", [])),
            "obstacles": len(ef.scene.get("obstacles", [])),
        },
        "evaluated": int(len(ev["rank"])),
        "planned": int(np.count_nonzero(stage == len(names) - 1)) if names else 0,
        "pruned_by_bound": int(np.count_nonzero(ev["pruned"])),
        "passed": int(np.count_nonzero(ev["passed"])),
        "funnel": ef.funnel,
        "rows_per_stage": per_stage,
        "top": top,
        "consistency": ef.consistency,
    }


def print_elimination(summary: dict[str, Any]) -> None:
    """Print :func:`summarize_elimination`'s summary as tables on stdout."""
    from rich.console import Console
    from rich.table import Table

    tty = bool(getattr(sys.stdout, "isatty", lambda: False)())
    console = Console(file=sys.stdout, highlight=False, width=None if tty else 140)
    sp = summary["space"]
    sc = summary["scene"]
    console.print(f"file        {summary['path']} (elimination, celltool {summary['celltool_version']})")
    console.print(f"created     {summary['created']}")
    console.print(f"command     {summary['command']}")
    console.print(
        f"status      {summary['status']}" + ("" if summary["complete"] else " (incomplete: --resume it)")
    )
    console.print(
        f"scene       {sc['name']}: {sc['boxes']} boxes, {sc['poses']} task poses, {sc['obstacles']} obstacles"
    )
    rng = sp.get("range")
    part = f"sample of {sp['sample']}" if sp.get("sample") else f"ranks {rng[0]}:{rng[1]}" if rng else "all"
    console.print(
        f"space       {sp.get('count')} compositions ({part}), max {sp.get('max_modules')} modules, "
        f"{sp.get('min_motors')}-{sp.get('max_motors')} motors"
    )
    console.print(f"planner     {summary['planner']} {summary['planner_overrides'] or ''}".rstrip())
    console.print(
        f"evaluated   {summary['evaluated']}, planned {summary['planned']}, pruned by the bound "
        f"{summary['pruned_by_bound']}, passed {summary['passed']}"
    )
    if summary["funnel"]:
        t = Table(title="funnel")
        for col in ("stage", "in", "out", "CPU [s]"):
            t.add_column(col, justify="left" if col == "stage" else "right")
        for st in summary["funnel"]:
            t.add_row(st["stage"], str(st["in"]), str(st["out"]), f"{st['cpu_s']:.2f}")
        console.print(t)
    if summary["top"]:
        t = Table(title="top compositions (with plans)")
        for col in ("#", "cost [s]", "LB_seq [s]", "rank", "modules", "seed"):
            t.add_column(col, justify="left" if col == "modules" else "right", no_wrap=True)
        for e in summary["top"]:
            lb = e["lower_bound"]
            t.add_row(
                str(e["top_rank"]),
                f"{e['cost']:.4f}" if math.isfinite(e["cost"]) else "inf",
                "-" if lb is None or not math.isfinite(float(lb)) else f"{float(lb):.4f}",
                str(e["rank"]),
                str(e["composition"]),
                str(e["seed"]),
            )
        console.print(t)


def plan_robot(path: str | Path, record: Any) -> Any:
    """The robot of a plan stored in an elimination file (its composition, the file's module library).

    Raises:
        ResultFileError: the plan does not name its composition.
    """
    from celltool.elimination.store import read_elimination
    from celltool.errors import ResultFileError
    from celltool.robot import resolve_robot

    meta = (record.stats or {}).get("elimination", {})
    comp = meta.get("composition")
    if not comp:
        raise ResultFileError(f"plan {record.name} of {path} does not name its composition")
    space = read_elimination(path).space
    return resolve_robot(composition=str(comp), modules=space.get("library"))

"""``celltool show``: a summary of a result file (inputs, planner, status, cost, segments, stats)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import typer

from celltool.cli.common import echo_json

#: Planner figures shown in the summary table, in this order, when present.
SHOWN_STATS = (
    "visited_nodes",
    "evaluated_edges",
    "ways_evaluated",
    "pruned_ways",
    "vpsto_runs",
    "connections",
    "ik_solutions",
    "tried",
    "cache_hits",
    "cache_misses",
)


def summarize(path: Path) -> dict[str, Any]:
    """The JSON-able summary of a result file.

    Raises:
        ResultFileError: the file is missing, corrupt or not a celltool result file.
    """
    from celltool.results import read_results

    rf = read_results(path)
    scene = rf.inputs.get("scene") or {}
    robot = rf.inputs.get("robot") or {}
    plans = []
    for rec in rf.plans:
        plans.append(
            {
                "name": rec.name,
                "planner": rec.planner,
                "planner_version": rec.planner_version,
                "options": rec.options,
                "seed": rec.seed,
                "status": rec.status,
                "cost": float(rec.cost),
                "segments": [float(s) for s in rec.segments],
                "wall_time_s": float(rec.wall_time_s),
                "message": rec.message,
                "samples": 0 if rec.t is None else int(len(rec.t)),
                "stats": rec.stats,
            }
        )
    return {
        "path": str(path),
        "celltool_version": rf.attrs.get("celltool_version"),
        "schema_version": rf.schema_version,
        "created": rf.attrs.get("created"),
        "command": rf.attrs.get("command"),
        "request": rf.attrs.get("request"),
        "scene": {
            "boxes": len(scene.get("boxes", [])),
            "poses": len(scene.get("poses", [])),
            "obstacles": len(scene.get("obstacles", [])),
        },
        "robot": _robot_label(robot, rf.attrs.get("request") or {}),
        "plans": plans,
        "incomplete": list(rf.incomplete),
    }


def _robot_label(robot: dict[str, Any], request: dict[str, Any]) -> str:
    """The robot(s) of a file: the stored robot (plan files), else the request's compositions (study
    files plan several), else the URDF name."""
    if robot.get("composition"):
        return str(robot["composition"])
    if robot.get("kind") == "urdf":
        return f"URDF robot ({robot.get('tcp_frame', '?')} as TCP)"
    comps = request.get("compositions")
    if isinstance(comps, list) and comps:
        return f"{len(comps)} compositions: " + ", ".join(str(c) for c in comps)
    for key in ("composition", "robot"):
        if request.get(key):
            return str(request[key])
    return "(not stored)"


def _print(summary: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(file=sys.stdout, highlight=False)
    sc = summary["scene"]
    console.print(
        f"file        {summary['path']} (schema {summary['schema_version']}, celltool {summary['celltool_version']})"
    )
    console.print(f"created     {summary['created']}")
    console.print(f"command     {summary['command']}")
    console.print(f"scene       {sc['boxes']} boxes, {sc['poses']} task poses, {sc['obstacles']} obstacles")
    console.print(f"robot       {summary['robot']}")
    for plan in summary["plans"]:
        cost = "inf" if not math.isfinite(plan["cost"]) else f"{plan['cost']:.4f} s"
        table = Table(
            title=f"plan {plan['name']}: {plan['planner']} v{plan['planner_version']}, seed {plan['seed']}"
        )
        table.add_column("segment", justify="right")
        table.add_column("duration [s]", justify="right")
        for k, d in enumerate(plan["segments"]):
            table.add_row(str(k), f"{d:.4f}")
        console.print(table)
        console.print(f"status      {plan['status']}" + (f" ({plan['message']})" if plan["message"] else ""))
        console.print(f"cost        {cost}")
        console.print(f"wall time   {plan['wall_time_s']:.2f} s")
        console.print(f"trajectory  {plan['samples']} samples")
        for key in SHOWN_STATS:
            if key in plan["stats"]:
                console.print(f"{key:<11} {plan['stats'][key]}")
    if summary["incomplete"]:
        console.print(f"incomplete  {', '.join(summary['incomplete'])} (interrupted while written; skipped)")


def show_command(
    path: Path = typer.Argument(..., help="A result file written by 'celltool plan --out'."),
    json_output: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
) -> None:
    """Summarize a result file: inputs, planner, status, cost, segment durations and planner figures."""
    from celltool.cli.eliminate import print_elimination
    from celltool.elimination.summary import is_elimination_file, summarize_elimination

    if is_elimination_file(path):
        summary = summarize_elimination(path)
        echo_json(summary) if json_output else print_elimination(summary)
        return
    from celltool.optimize import is_search_file

    if is_search_file(path):
        from celltool.cli.optimize import print_search, summarize_search

        summary = summarize_search(path)
        echo_json(summary) if json_output else print_search(summary)
        return
    summary = summarize(path)
    if json_output:
        echo_json(summary)
    else:
        _print(summary)


def register(app: typer.Typer) -> None:
    """Add ``celltool show`` to the application."""
    app.command("show")(show_command)

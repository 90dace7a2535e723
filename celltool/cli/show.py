"""``celltool show``: a summary of a result file (inputs, planner, status, cost, segments, stats)."""

from __future__ import annotations

import math
import statistics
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
    out = {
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
    study = _study_summary(rf)
    if study is not None:
        study["metrics"] = _study_metrics(rf)
        out["study"] = study
    return out


def _study_metrics(rf: Any) -> dict[str, Any]:
    """O, T, R, C (with their 95 % bootstrap intervals) and g/LB-1 of every variant over the samples
    whose every plan is stored, as ``celltool report`` computes them (:func:`celltool.report.study.study_data`,
    the study's own estimators and seeded intervals). For a finished study they are the figures
    ``celltool metrics`` printed; for a running or interrupted one, the figures so far."""
    import numpy as np

    from celltool.report.source import Source
    from celltool.report.study import study_data

    data = study_data(Source(Path(rf.path), rf, "metrics"))
    complete = [int(i) for i in np.flatnonzero(data.used)]
    # each variant's report as `celltool metrics --json` gives it (metrics with their intervals)
    variants = [data.reports[name].as_dict() for name in data.variants if name in data.reports]
    gap = data.reference_gap
    return {
        "samples": int(data.n_samples),
        "complete_samples": len(complete),
        "complete": complete,
        "reference_gap": None if gap is None else gap.as_dict(),
        "variants": variants,
        "notes": list(data.notes),
    }


def _study_summary(rf: Any) -> dict[str, Any] | None:
    """For a study file (``celltool metrics --out``): its population and, per variant (the reference
    first), the plans stored so far, those with a motion, and their median cost and CPU time; None for
    other files. A study's plans are many (one per sample, variant and repeat), so this is what
    ``celltool show`` prints for it instead of every plan."""
    request = rf.attrs.get("request") or {}
    if request.get("command") != "metrics":
        return None
    rows: dict[str, dict[str, Any]] = {}
    samples: set[Any] = set()
    for rec in rf.plans:
        study = (rec.stats or {}).get("study") or {}
        variant = str(study.get("variant") or rec.planner)
        samples.add(study.get("sample_key", study.get("sample")))
        row = rows.setdefault(
            variant, {"variant": variant, "planner": rec.planner, "plans": 0, "costs": [], "cpu": []}
        )
        row["plans"] += 1
        if math.isfinite(float(rec.cost)):
            row["costs"].append(float(rec.cost))
        if study.get("cpu_time_s") is not None:
            row["cpu"].append(float(study["cpu_time_s"]))
    wanted = [str(request.get("reference") or ""), *[str(v) for v in request.get("variants") or []]]
    order = [v for v in wanted if v in rows] + [v for v in rows if v not in wanted]

    def median(values: list[float]) -> float | None:
        return float(statistics.median(values)) if values else None

    return {
        "samples": request.get("n_samples"),
        "samples_planned": len(samples),
        "population": request.get("population"),
        "environments": request.get("environments"),
        "reference": request.get("reference"),
        "variants": request.get("variants"),
        "repeats": request.get("repeats"),
        "by_variant": [
            {
                "variant": v,
                "planner": rows[v]["planner"],
                "plans": rows[v]["plans"],
                "motions": len(rows[v]["costs"]),
                "median_cost": median(rows[v]["costs"]),
                "median_cpu_s": median(rows[v]["cpu"]),
            }
            for v in order
        ],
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


def _print_study(console: Any, study: dict[str, Any]) -> None:
    from rich.table import Table

    where = (
        f"population {study['population']}"
        if study.get("population")
        else f"{study.get('environments')} generated environments"
    )
    console.print(
        f"samples     {study['samples']} ({where}); {study['samples_planned']} of them with plans stored"
    )
    variants = ", ".join(str(v) for v in study.get("variants") or [])
    console.print(
        f"study       reference {study['reference']}, variants {variants}, repeats {study['repeats']}"
    )
    table = Table(title="plans stored, per variant")
    table.add_column("variant", no_wrap=True)
    for name in ("plans", "motions", "median cost [s]", "median CPU [s]"):
        table.add_column(name, justify="right")

    def fmt(x: float | None, digits: int) -> str:
        return "-" if x is None else f"{x:.{digits}f}"

    for row in study["by_variant"]:
        table.add_row(
            row["variant"],
            str(row["plans"]),
            str(row["motions"]),
            fmt(row["median_cost"], 4),
            fmt(row["median_cpu_s"], 1),
        )
    console.print(table)
    metrics = study.get("metrics") or {}
    if metrics.get("variants"):
        _print_study_metrics(study, metrics)
    elif metrics:
        console.print("metrics     none yet: no sample has every plan of the study stored")


def _print_study_metrics(study: dict[str, Any], metrics: dict[str, Any]) -> None:
    from rich.table import Table

    from celltool.cli.metrics import _cell, _fmt, wide_console
    from celltool.metrics import Interval

    def cell(entry: dict[str, Any] | None, digits: int = 3) -> str:
        if entry is None:
            return "-"
        ci = entry.get("interval")
        interval = None if ci is None else Interval(ci["low"], ci["high"], ci["level"], ci["n_resamples"])
        return _cell(entry["value"], interval, digits)

    console = wide_console()  # the metrics table is wide, as in ``celltool metrics``
    k, n = metrics["complete_samples"], metrics["samples"]
    so_far = "" if k == n else " so far"
    table = Table(
        title=f"metrics against {study['reference']} over the {k} of {n} samples with every plan stored{so_far}",
        caption="below each metric: its 95 % bootstrap interval over those samples",
    )
    table.add_column("variant", no_wrap=True)
    for col in ("O", "T", "R", "C=V/E [s]", "g/LB-1", "n(O)", "n(C)"):
        table.add_column(col, justify="right", no_wrap=True)
    for row in metrics["variants"]:
        c = row["consistency"]
        o = row["optimality"]
        table.add_row(
            row["variant"],
            cell(o),
            cell(row["time_gain"]),
            cell(row["robustness"]),
            cell(c, 5),
            _fmt(row["summary"]["physical_gap"]["value"]),
            f"{o['n']}/{o['n_total']}",
            "-" if c is None else f"{c['n_samples']}/{c['n_samples'] + c['n_skipped']}",
        )
    console.print(table)
    gap = metrics.get("reference_gap")
    if gap is not None:
        console.print(
            f"reference   {study['reference']}: g/LB-1 {_fmt(gap['value'])} over {gap['n']} samples"
        )


def _print(summary: dict[str, Any], every_plan: bool = False) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(file=sys.stdout, highlight=False)
    sc = summary["scene"]
    console.print(
        f"file        {summary['path']} (schema {summary['schema_version']}, celltool {summary['celltool_version']})"
    )
    console.print(f"created     {summary['created']}")
    console.print(f"command     {summary['command']}")
    study = summary.get("study")
    if study is None:
        console.print(
            f"scene       {sc['boxes']} boxes, {sc['poses']} task poses, {sc['obstacles']} obstacles"
        )
    console.print(f"robot       {summary['robot']}")
    plans = summary["plans"]
    if study is not None:
        _print_study(console, study)
        if not every_plan:  # a study's plans are many: listed on request
            if plans:
                console.print("(--plans lists every plan)")
            plans = []
    for plan in plans:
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
    every_plan: bool = typer.Option(
        False, "--plans", help="For a study file, list every plan (the default: a table per variant)."
    ),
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
        _print(summary, every_plan)


def register(app: typer.Typer) -> None:
    """Add ``celltool show`` to the application."""
    app.command("show")(show_command)

"""``celltool plan``: the motion-level problem for one robot design and one scene.

Resolves the scene (a scenario ``SCENARIO:KIND`` with a seed, or a scene file), the robot (a
composition of modules, or a URDF file) and the planner (a registered planner plugin with its options
from ``-o KEY=VALUE``), runs the planner with the disk cache, prints a table (or one JSON object with
``--json``) and optionally writes the HDF5 result file (``--out``).

With no arguments it plans the embedded default: the complex palletization scene of seed
:data:`DEFAULT_SEED` with the 6-axis default composition and the ``spline`` planner.

Exit codes: 0 when a motion was found; 3 (``ExitCode.NO_SOLUTION``) when the planner ran but found no
motion (cost inf; the result file is still written); 2 for bad command lines or options, 4 for bad input
files.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import typer

from celltool.cli.common import echo_json, get_pm, get_state, info, open_cache_for, session
from celltool.errors import ExitCode, UsageError

#: The embedded default scene, its seed and the default planner.
DEFAULT_SCENARIO = "palletization:complex"
DEFAULT_SEED = 5
DEFAULT_PLANNER = "spline"
#: The seed of the planners when neither ``--seed`` nor a generated scene gives one.
DEFAULT_PLAN_SEED = 0


def _table(result: Any, scene: Any, summary: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(file=sys.stdout, highlight=False)
    table = Table(title=f"{summary['planner']} on {summary['scene']} ({summary['robot']})")
    table.add_column("segment", justify="right")
    table.add_column("from")
    table.add_column("to")
    table.add_column("duration [s]", justify="right")
    for k, d in enumerate(result.segments):
        table.add_row(str(k), scene.poses[k].name, scene.poses[k + 1].name, f"{d:.4f}")
    console.print(table)
    cost = "inf" if not math.isfinite(result.cost) else f"{result.cost:.4f} s"
    console.print(f"status      {summary['status']}" + (f" ({result.message})" if result.message else ""))
    console.print(f"total cost  {cost}")
    lower = summary.get("lower_bound", math.nan)
    if math.isfinite(lower):
        console.print(f"lower bound {lower:.4f} s (exact minimum time through the IK graph)")
    console.print(f"wall time   {summary['wall_time_s']:.2f} s ({summary['cpu_time_s']:.2f} s CPU)")
    console.print(f"cache       {summary['cache']['hits']} hits, {summary['cache']['misses']} misses")
    stats = result.stats
    figures = [
        f"{k} {stats[k]}"
        for k in ("visited_nodes", "evaluated_edges", "vpsto_runs", "connections")
        if k in stats
    ]
    if figures:
        console.print("planner     " + ", ".join(figures))
    if summary.get("out"):
        console.print(f"results     {summary['out']}")


def plan_command(
    ctx: typer.Context,
    scenario: str | None = typer.Option(
        None, "--scenario", help="Generated scene SCENARIO:KIND, e.g. palletization:complex (needs --seed)."
    ),
    scene_file: Path | None = typer.Option(None, "--scene", help="A scene JSON file."),
    seed: int | None = typer.Option(
        None,
        "--seed",
        help="Seed of a generated scene and of the planner (needed with --scenario; default 5 for the "
        "embedded scene, 0 with --scene).",
    ),
    boxes: int | None = typer.Option(None, "--boxes", help="Number of boxes of a generated scene."),
    composition: str | None = typer.Option(
        None,
        "--composition",
        "-c",
        help="Module ids joined by '-' (default: the 6-axis default composition).",
    ),
    robot_file: Path | None = typer.Option(None, "--robot", help="A URDF robot instead of a composition."),
    modules: Path | None = typer.Option(None, "--modules", help="An alternative module library."),
    endless: bool = typer.Option(
        False, "--endless", help="Treat the revolute joints of a URDF/Timor robot as endless."
    ),
    planner: str = typer.Option(
        DEFAULT_PLANNER, "--planner", "-p", help="Planner name (see 'celltool plugins')."
    ),
    option: list[str] | None = typer.Option(
        None, "--option", "-o", help="Planner option KEY=VALUE (JSON values; dotted keys for nested options)."
    ),
    out: Path | None = typer.Option(None, "--out", help="Write the HDF5 result file here."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing result file."),
    json_output: bool = typer.Option(False, "--json", help="Print one JSON object instead of the table."),
) -> None:
    """Plan the motion of one robot design through the task poses of one scene."""
    from celltool.evaluate import EvalJob, RobotSpec, evaluate
    from celltool.overrides import planner_options
    from celltool.robot import resolve_robot
    from celltool.scenarios import resolve_scene

    state = get_state(ctx)
    pm = get_pm(state)
    if scenario is not None and scene_file is not None:
        raise UsageError("give either --scenario or --scene, not both")
    if scene_file is not None:
        spec = str(scene_file)
        plan_seed = DEFAULT_PLAN_SEED if seed is None else int(seed)
        scene = resolve_scene(spec, boxes=boxes, pm=pm)
    else:
        spec = scenario or DEFAULT_SCENARIO
        if scenario is None and seed is None:
            seed = DEFAULT_SEED
        if seed is None:
            raise UsageError(f"the generated scene '{spec}' needs a seed (--seed)")
        plan_seed = int(seed)
        scene = resolve_scene(spec, seed=plan_seed, boxes=boxes, pm=pm)
    robot = resolve_robot(
        composition=composition,
        robot=None if robot_file is None else str(robot_file),
        modules=None if modules is None else str(modules),
        endless=endless,
    )
    planner_cls: Any = pm.get_planner(planner)
    options = planner_options(planner_cls, option)
    writer = None
    if out is not None:  # created (and locked) now: an output that cannot be written fails before planning
        from celltool.results import ResultWriter  # h5py: only when a result file is written

        request = {
            "command": "plan",
            "scene": spec,
            "seed": plan_seed,
            "boxes": boxes,
            "composition": composition,
            "robot": None if robot_file is None else str(robot_file),
            "modules": None if modules is None else str(modules),
            "planner": planner_cls.name,
            "options": options,
        }
        provenance = pm.provenance() if hasattr(pm, "provenance") else None
        writer = ResultWriter(
            out, command=["celltool", *sys.argv[1:]], request=request, plugins=provenance, overwrite=force
        )
        writer.create()

    job_name = f"{planner_cls.name} {Path(spec).name if scene_file is not None else spec}"
    job = EvalJob(
        robot=RobotSpec(
            composition=composition,
            urdf=None if robot_file is None else str(robot_file),
            modules=None if modules is None else str(modules),
            endless=endless,
        ),
        scene=scene.to_dict(),
        planner=planner_cls.name,
        options=options,
        seed=plan_seed,
        keep_trajectory=out is not None,
    )
    try:
        cache = open_cache_for(state)
    except BaseException:
        if writer is not None:
            writer.abandon()
        raise
    try:
        with session(state, "plan", total=1) as events:
            events.job_start(job_name, 0)
            outcome = evaluate(job, pm=pm, cache=cache, robot=robot, catch=False)
            hits, misses = outcome.cache["hits"], outcome.cache["misses"]
            events.job_finish(
                job_name,
                0,
                status=outcome.status,
                cost=outcome.cost,
                wall_time_s=outcome.wall_s,
                cache_hits=hits,
                cache_misses=misses,
            )
            events.extra["cache"] = {"hits": hits, "misses": misses}
    except BaseException:
        if writer is not None:
            writer.abandon()  # a result file this run created and never wrote a plan to goes again
        raise
    finally:
        cache.close()

    if writer is not None:
        if outcome.record is None:
            writer.abandon()
        else:
            with writer:
                writer.write_inputs(scene=scene.to_dict(), robot=robot.description)
                writer.add_plan(outcome.record)

    summary = {
        "status": outcome.status,
        "cost": float(outcome.cost),
        "segments": [float(s) for s in outcome.segments],
        "lower_bound": float(outcome.lower_bound),
        "wall_time_s": float(outcome.wall_s),
        "cpu_time_s": float(outcome.cpu_s),
        "cache": {"hits": hits, "misses": misses},
        "out": None if out is None else str(out),
        "planner": planner_cls.name,
        "planner_version": planner_cls.version,
        "scene": spec,
        "seed": plan_seed,
        "robot": robot.name,
        "message": outcome.message,
        "stats": outcome.stats,
    }
    if json_output:
        echo_json(summary)
    else:
        _table(outcome, scene, summary)
    if not outcome.ok:
        info(state, f"celltool: no solution: {outcome.message}")
        raise typer.Exit(code=int(ExitCode.NO_SOLUTION))


def register(app: typer.Typer) -> None:
    """Add ``celltool plan`` to the application."""
    app.command("plan")(plan_command)

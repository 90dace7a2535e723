"""``celltool metrics``: the trade-off metrics of planner variants against the near-optimal reference.

Builds a population of samples (x = composition, θ = scene): the scenes of a population file
(``celltool scenario population``) or ``--environments N`` generated ones, crossed with the
compositions. Every sample is planned once by the reference and ``max(1, M)`` times by every variant
(``--repeats M``) on a local process pool (``--workers``), without a shared result cache. Prints per
variant optimality O, time gain T, robustness R and consistency C with their sample counts (the
paper's Table 1), or one JSON object with ``--json``; ``--out`` writes every plan to an HDF5 result
file. See docs/metrics.md.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import typer

from celltool.cli.common import check_scheduler, echo_json, get_pm, get_state, info, session
from celltool.errors import RunInterrupted, UsageError

DEFAULT_REFERENCE = "near-optimal"
DEFAULT_VARIANTS = "astar,spline,ompl10"
DEFAULT_SCENARIO = "palletization"


def split_list(text: str, what: str) -> list[str]:
    """Comma-separated names, stripped; an empty entry is an error naming ``what``."""
    items = [t.strip() for t in text.split(",")]
    if not items or any(not t for t in items):
        raise UsageError(f"{what} must be names separated by commas, not {text!r}")
    return items


def _samples(
    population: Path | None,
    environments: int | None,
    seed: int | None,
    boxes: int | None,
    scenario: str,
    compositions: list[str],
    pm: Any,
) -> tuple[list[Any], dict[str, Any]]:
    from celltool.scenarios import build_population, load_population
    from celltool.scene import Scene
    from celltool.study import Sample

    if population is not None and environments is not None:
        raise UsageError("give either --population or --environments, not both")
    if population is not None:
        if boxes is not None:
            raise UsageError("--boxes applies to --environments only (a population file fixes its scenes)")
        scenes = load_population(population, pm=pm)
        names = [f"scene {i}" for i in range(len(scenes))]
        source: dict[str, Any] = {"population": str(population)}
    elif environments is not None:
        if seed is None:
            raise UsageError("--environments needs a seed (--seed)")
        data = build_population(int(environments), int(seed), boxes=boxes, scenario=scenario, pm=pm)
        scenes = [Scene.from_dict(e["scene"], source=f"scene {e['index']}") for e in data["scenes"]]
        names = [f"{e['spec']} seed {e['seed']}" for e in data["scenes"]]
        source = {"environments": int(environments), "scenario": scenario, "boxes": boxes}
    else:
        raise UsageError("give the scenes: --population FILE or --environments N --seed S")
    samples = [
        Sample(scene, comp, name=f"{name} / {comp}")
        for scene, name in zip(scenes, names, strict=True)
        for comp in compositions
    ]
    return samples, source


def _fmt(x: float, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _table(result: Any) -> None:
    from rich.console import Console
    from rich.table import Table

    tty = bool(getattr(sys.stdout, "isatty", lambda: False)())
    console = Console(file=sys.stdout, highlight=False, width=None if tty else 120)
    n = len(result.samples)
    table = Table(title=f"planner variants against {result.reference} ({n} samples, seed {result.seed})")
    table.add_column("variant", no_wrap=True)
    for col in ("O", "T", "R", "C=V/E [s]", "std/E", "g/LB-1", "n(O)", "n(R)", "n(C)", "failed runs"):
        table.add_column(col, justify="right", no_wrap=True)
    for name, r in result.reports.items():
        c = r.consistency
        table.add_row(
            name,
            _fmt(r.optimality.value),
            _fmt(r.time_gain.value),
            _fmt(r.robustness.value),
            "-" if c is None else _fmt(c.value, 5),
            "-" if c is None else _fmt(c.std_over_mean),
            _fmt(r.summary.physical_gap.value),
            f"{r.optimality.n}/{r.optimality.n_total}",
            f"{r.robustness.n}/{r.robustness.n_total}",
            "-" if c is None else f"{c.n_samples}/{c.n_samples + c.n_skipped}",
            "-" if c is None else f"{c.n_failed}/{c.n_runs}",
        )
    console.print(table)
    ref = result.reference_summary
    console.print(
        f"reference   {ref.planner}: {ref.n_solved}/{ref.n_plans} solved, mean cost {_fmt(ref.mean_cost)} s, "
        f"mean time {_fmt(ref.mean_wall_time_s, 2)} s, g/LB-1 {_fmt(ref.physical_gap.value)}"
    )
    for name, r in result.reports.items():
        s = r.summary
        console.print(
            f"variant     {name}: {s.n_solved}/{s.n_plans} solved, mean cost {_fmt(s.mean_cost)} s, "
            f"mean time {_fmt(s.mean_wall_time_s, 2)} s"
        )


def metrics_command(
    ctx: typer.Context,
    population: Path | None = typer.Option(
        None, "--population", help="A population file of scenes (from 'celltool scenario population')."
    ),
    environments: int | None = typer.Option(
        None, "--environments", help="Generate N scenes (first half simple, rest complex; needs --seed)."
    ),
    seed: int | None = typer.Option(
        None, "--seed", help="Seed of the generated scenes and of every plan (default 0 with --population)."
    ),
    boxes: int | None = typer.Option(None, "--boxes", help="Boxes per generated scene."),
    scenario: str = typer.Option(DEFAULT_SCENARIO, "--scenario", help="Scenario plugin of generated scenes."),
    compositions: str | None = typer.Option(
        None,
        "--compositions",
        help="Compositions C1,C2,... (default: the 6-axis and the 5-axis default compositions).",
    ),
    modules: Path | None = typer.Option(None, "--modules", help="An alternative module library."),
    reference: str = typer.Option(DEFAULT_REFERENCE, "--reference", help="The reference planner."),
    variants: str = typer.Option(DEFAULT_VARIANTS, "--variants", help="Variant planners V1,V2,..."),
    repeats: int = typer.Option(
        0, "--repeats", help="Runs per sample of each variant for consistency (0 skips it; else >= 2)."
    ),
    option: list[str] | None = typer.Option(
        None, "--option", "-o", help="Planner option PLANNER.KEY=VALUE, e.g. near-optimal.max_nodes=2."
    ),
    workers: int = typer.Option(
        1, "--workers", help="Local worker processes (the numbers do not depend on it)."
    ),
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        help="Run on the Dask cluster of this scheduler, e.g. tcp://host:8786 (default: $CELLTOOL_SCHEDULER).",
    ),
    dask_local: int | None = typer.Option(
        None, "--dask-local", help="Run on a Dask LocalCluster of N worker processes on this machine."
    ),
    out: Path | None = typer.Option(None, "--out", help="Write every plan to this HDF5 result file."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing result file."),
    json_output: bool = typer.Option(False, "--json", help="Print one JSON object instead of the table."),
) -> None:
    """Compare planner variants with the near-optimal reference: optimality, time gain, robustness, consistency."""
    from celltool.evaluate import init_worker
    from celltool.overrides import planner_options, split_planner_options
    from celltool.parallel import make_executor
    from celltool.results import ResultWriter
    from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS, resolve_robot
    from celltool.study import check_study, run_study

    state = get_state(ctx)
    pm = get_pm(state)
    check_scheduler(scheduler, dask_local)
    comps = (
        [DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS]
        if compositions is None
        else split_list(compositions, "--compositions")
    )
    mod = None if modules is None else str(modules)
    for comp in dict.fromkeys(comps):
        resolve_robot(composition=comp, modules=mod)  # a bad composition fails here, with its name
    variant_names = split_list(variants, "--variants")
    check_study(reference, variant_names, repeats)
    planners = [reference, *variant_names]
    classes = {name: pm.get_planner(name) for name in dict.fromkeys(planners)}
    grouped = split_planner_options(option, list(classes))
    options = {name: planner_options(cls, grouped[name]) for name, cls in classes.items()}
    if out is not None:
        from celltool.fileio import check_output

        check_output(out, force=force, what="result file", inputs=(population, modules))
    samples, source = _samples(population, environments, seed, boxes, scenario, comps, pm)
    plan_seed = 0 if seed is None else int(seed)
    n_jobs = len(samples) * (1 + len(variant_names) * max(1, repeats))
    request = {
        "command": "metrics",
        **source,
        "seed": plan_seed,
        "compositions": comps,
        "modules": mod,
        "reference": reference,
        "variants": variant_names,
        "repeats": repeats,
        "options": options,
        "n_samples": len(samples),
    }
    # the executor first: a cluster that cannot be reached leaves an existing --out untouched (--force)
    # and no new file behind
    executor = make_executor(workers, scheduler, dask_local, initializer=init_worker)
    writer = None
    if out is not None:
        provenance = pm.provenance() if hasattr(pm, "provenance") else None
        writer = ResultWriter(
            out, command=["celltool", *sys.argv[1:]], request=request, plugins=provenance, overwrite=force
        )
        try:
            writer.create()
        except BaseException:
            executor.close()
            raise
    engine = executor.describe()
    where = f"{engine['workers']} worker(s)"
    if engine["engine"] == "dask":
        where += f" on Dask at {engine.get('address')}"
        if engine.get("dashboard"):
            where += f", dashboard {engine['dashboard']}"
    info(state, f"celltool: metrics: {len(samples)} samples, {n_jobs} plans, {where}")
    written = [0]
    try:
        with session(state, "metrics", total=n_jobs) as events:

            def on_result(index: int, outcome: Any) -> None:
                name = f"{outcome.planner} {samples[outcome.sample].label} #{outcome.repeat}"
                events.job_start(name, index)
                events.job_finish(
                    name, index, status=outcome.status, cost=outcome.cost, wall_time_s=outcome.wall_time_s
                )
                if writer is not None and outcome.record is not None:
                    writer.add_plan(outcome.record)
                    written[0] += 1

            result = run_study(
                samples,
                reference,
                variant_names,
                planner_options=options,
                seed=plan_seed,
                repeats=repeats,
                executor=executor,
                pm=pm,
                modules=mod,
                keep_records=writer is not None,
                on_result=on_result,
            )
            events.extra["reports"] = {k: r.as_dict() for k, r in result.reports.items()}
    except KeyboardInterrupt:
        if writer is None:
            raise
        if written[0] == 0:
            writer.abandon()
            raise
        raise RunInterrupted(f"the {written[0]} plans finished so far are in {out}") from None
    except BaseException:
        if writer is not None and written[0] == 0:
            writer.abandon()  # a study that failed before its first plan leaves no empty file
        raise
    finally:
        executor.close()
        if writer is not None:
            writer.close()
    if json_output:
        echo_json({**result.as_dict(), **source, "out": None if out is None else str(out)})
    else:
        _table(result)
        if out is not None:
            info(state, f"celltool: metrics: plans written to {out}")
    if out is not None:
        info(state, f"celltool: report: celltool report {out} -o {out.with_suffix('.html')}")


def register(app: typer.Typer) -> None:
    """Add ``celltool metrics`` to the application."""
    app.command("metrics")(metrics_command)

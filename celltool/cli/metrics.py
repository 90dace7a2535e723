"""``celltool metrics``: the trade-off metrics of planner variants against the near-optimal reference.

Builds a population of samples (x = composition, θ = scene): the scenes of a population file
(``celltool scenario population``) or ``--environments N`` generated ones, crossed with the
compositions. Every sample is planned once by the reference and ``max(1, M)`` times by every variant
(``--repeats M``; a variant is ``PLANNER[@KEY=VALUE]...``) on a local process pool (``--workers``) or
Dask, without a shared result cache. Prints per variant optimality O, time gain T, robustness R and
consistency C with their sample counts and 95 % bootstrap intervals and the plans that raised (the
paper's Table 1), or one JSON object with ``--json``; ``--out`` writes every plan to an HDF5 result
file as it finishes, and ``--resume`` continues a stopped study from it. A study in which a planner
raised ends with exit code 9 after writing every result. See docs/metrics.md.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import typer

from celltool.cli.common import check_scheduler, echo_json, get_pm, get_state, info, session
from celltool.errors import CelltoolError, ExitCode, RunInterrupted, UsageError

DEFAULT_REFERENCE = "near-optimal"
DEFAULT_VARIANTS = "astar,spline,ompl10"
DEFAULT_SCENARIO = "palletization"


def split_list(text: str, what: str) -> list[str]:
    """Comma-separated names, stripped; an empty entry is an error naming ``what``."""
    items = [t.strip() for t in text.split(",")]
    if not items or any(not t for t in items):
        raise UsageError(f"{what} must be names separated by commas, not {text!r}")
    return items


def split_variants(text: str) -> list[str]:
    """The comma-separated variants of ``--variants``; commas inside brackets or quotes (a JSON list or
    object as an option value, ``ompl10@ait.range=[1,2]``) do not split."""
    items: list[str] = []
    depth = 0
    quote = ""
    current: list[str] = []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append("".join(current))
            current = []
            continue
        current.append(ch)
    items.append("".join(current))
    if any(not t.strip() for t in items):
        raise UsageError(f"--variants must be variants separated by commas, not {text!r}")
    return [t.strip() for t in items]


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


def _cell(value: float, interval: Any, digits: int = 3) -> str:
    """A metric and, on a second line, its 95 % interval ``[low, high]``."""
    text = _fmt(value, digits)
    if interval is None or not math.isfinite(interval.low):
        return text
    return f"{text}\n[{_fmt(interval.low, digits)}, {_fmt(interval.high, digits)}]"


def wide_console() -> Any:
    """A rich console on stdout for wide tables: the terminal's width, 200 columns when not a terminal."""
    from rich.console import Console

    tty = bool(getattr(sys.stdout, "isatty", lambda: False)())
    return Console(file=sys.stdout, highlight=False, width=None if tty else 200)


def _table(result: Any) -> None:
    from rich.table import Table

    console = wide_console()
    n = len(result.samples)
    table = Table(
        title=f"planner variants against {result.reference} ({n} samples, seed {result.seed})",
        caption="below each metric: its 95 % bootstrap interval over the samples",
    )
    table.add_column("variant", no_wrap=True)
    columns = ("O", "T", "R", "C=V/E [s]", "std/E", "g/LB-1", "n(O)", "n(R)", "n(C)", "failed runs", "errors")
    for col in columns:
        table.add_column(col, justify="right", no_wrap=True)
    for name, r in result.reports.items():
        c = r.consistency
        ci = r.intervals
        table.add_row(
            name,
            _cell(r.optimality.value, ci.get("O")),
            _cell(r.time_gain.value, ci.get("T")),
            _cell(r.robustness.value, ci.get("R")),
            "-" if c is None else _cell(c.value, ci.get("C"), 5),
            "-" if c is None else _fmt(c.std_over_mean),
            _fmt(r.summary.physical_gap.value),
            f"{r.optimality.n}/{r.optimality.n_total}",
            f"{r.robustness.n}/{r.robustness.n_total}",
            "-" if c is None else f"{c.n_samples}/{c.n_samples + c.n_skipped}",
            "-" if c is None else f"{c.n_failed}/{c.n_runs}",
            f"{r.summary.n_errors}/{r.summary.n_runs}",
        )
    console.print(table)
    ref = result.reference_summary
    console.print(
        f"reference   {ref.planner}: {ref.n_solved}/{ref.n_plans} solved, mean cost {_fmt(ref.mean_cost)} s, "
        f"mean time {_fmt(ref.mean_wall_time_s, 2)} s, g/LB-1 {_fmt(ref.physical_gap.value)}"
        + (f", {ref.n_errors} raised" if ref.n_errors else "")
    )
    for name, r in result.reports.items():
        s = r.summary
        console.print(
            f"variant     {name}: {s.n_solved}/{s.n_plans} solved, mean cost {_fmt(s.mean_cost)} s, "
            f"mean time {_fmt(s.mean_wall_time_s, 2)} s" + (f", {s.n_errors} raised" if s.n_errors else "")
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
    reference: str = typer.Option(
        DEFAULT_REFERENCE, "--reference", help="The reference: PLANNER[@KEY=VALUE]... like a variant."
    ),
    variants: str = typer.Option(
        DEFAULT_VARIANTS,
        "--variants",
        help="Variants V1,V2,..., each PLANNER[@KEY=VALUE]..., e.g. spline,spline@sort=min-time.",
    ),
    repeats: int = typer.Option(
        0, "--repeats", help="Runs per sample of each variant for consistency (0 skips it; else >= 2)."
    ),
    consistency_samples: str | None = typer.Option(
        None,
        "--consistency-samples",
        help="Repeat only N samples (a seeded subset) or the samples A:B for C; the others run once "
        "(the paper: 100 of 250).",
    ),
    consistency_variants: str | None = typer.Option(
        None,
        "--consistency-variants",
        help="Repeat only these variants V1,V2 for C; the others run once and have no C (the paper: not A*).",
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
    resume: bool = typer.Option(
        False, "--resume", help="Continue the study of --out from where it stopped (the same command)."
    ),
    json_output: bool = typer.Option(False, "--json", help="Print one JSON object instead of the table."),
) -> None:
    """Compare planner variants with the near-optimal reference: optimality, time gain, robustness, consistency."""
    from celltool.evaluate import init_worker
    from celltool.overrides import planner_options, split_planner_options
    from celltool.parallel import make_executor
    from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS, resolve_robot
    from celltool.study import check_study, consistency_scope, parse_variant, prepare_study, resolve_options

    state = get_state(ctx)
    pm = get_pm(state)
    check_scheduler(scheduler, dask_local)
    if resume and out is None:
        raise UsageError("--resume needs the result file to continue (--out FILE)")
    if resume and force:
        raise UsageError("give either --resume or --force, not both")
    comps = (
        [DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS]
        if compositions is None
        else split_list(compositions, "--compositions")
    )
    mod = None if modules is None else str(modules)
    for comp in dict.fromkeys(comps):
        resolve_robot(composition=comp, modules=mod)  # a bad composition fails here, with its name
    ref = parse_variant(reference)
    variant_list = [parse_variant(v) for v in split_variants(variants)]
    check_study(ref, variant_list, repeats)
    if (consistency_samples is not None or consistency_variants is not None) and repeats < 2:
        raise UsageError("--consistency-samples and --consistency-variants need --repeats (at least 2)")
    chosen_variants = None if consistency_variants is None else split_variants(consistency_variants)
    if chosen_variants is not None:
        consistency_scope(1, [v.name for v in variant_list], consistency_variants=chosen_variants)
    classes = {v.planner: pm.get_planner(v.planner) for v in [ref, *variant_list]}
    grouped = split_planner_options(option, list(classes))
    base_options = {name: planner_options(cls, grouped[name]) for name, cls in classes.items()}
    resolve_options([ref, *variant_list], base_options, pm)  # bad variant options fail before any work
    if out is not None:
        from celltool.fileio import check_output

        if resume:
            if not out.is_file():
                raise UsageError(f"--resume: result file {out} does not exist")
        else:
            if out.exists() and not force:
                raise UsageError(
                    f"result file {out} exists; continue it with --resume or overwrite it with --force"
                )
            check_output(out, force=force, what="result file", inputs=(population, modules))
    samples, source = _samples(population, environments, seed, boxes, scenario, comps, pm)
    plan_seed = 0 if seed is None else int(seed)
    scope = consistency_scope(
        len(samples),
        [v.name for v in variant_list],
        n_consistency=consistency_samples,
        consistency_variants=chosen_variants,
        seed=plan_seed,
    )
    setup = prepare_study(
        samples,
        ref,
        variant_list,
        planner_options=base_options,
        seed=plan_seed,
        repeats=repeats,
        pm=pm,
        modules=mod,
        keep_records=out is not None,
        scope=scope,
    )
    request = study_request(setup, source, comps, mod, classes)
    # a resumed study is read (under the writer lock) first, to know what is left to run; a new result
    # file is created only once the executor runs: a cluster that cannot be reached leaves an existing
    # --out untouched (--force) and no new file behind
    writer, study_state = _open_results(out if resume else None, resume, force, request, setup, pm)
    pending = study_state.pending(setup)
    n_jobs = len(setup.jobs)
    executor = None
    try:
        if pending:
            executor = make_executor(workers, scheduler, dask_local, initializer=init_worker)
        if not resume and out is not None:
            writer, study_state = _open_results(out, resume, force, request, setup, pm)
    except BaseException:
        if executor is not None:
            executor.close()
        if writer is not None:
            writer.abandon()
        raise
    where = "nothing to run" if executor is None else _where(executor.describe())
    done_text = f", {n_jobs - len(pending)} already in {out}" if resume else ""
    info(state, f"celltool: metrics: {len(samples)} samples, {n_jobs} plans{done_text}, {where}")
    written = [0]
    try:
        with session(state, "metrics", total=len(pending)) as events:

            def on_result(index: int, outcome: Any) -> None:
                name = f"{outcome.variant} {samples[outcome.sample].label} #{outcome.repeat}"
                events.job_start(name, index)
                events.job_finish(
                    name, index, status=outcome.status, cost=outcome.cost, wall_time_s=outcome.wall_time_s
                )
                if writer is not None and outcome.record is not None:
                    writer.add_plan(outcome.record)
                    written[0] += 1

            result = run_phases(setup, study_state, executor, on_result)
            events.extra["reports"] = {k: r.as_dict() for k, r in result.reports.items()}
    except KeyboardInterrupt:
        stored = written[0] + n_jobs - len(pending)
        if writer is None:
            raise
        if stored == 0:
            writer.abandon()
            raise
        raise RunInterrupted(
            f"the {stored} plans finished so far are in {out}; continue with the same command and --resume"
        ) from None
    except BaseException:
        if writer is not None and written[0] == 0:
            writer.abandon()  # a study that failed before its first plan leaves no empty file
        raise
    finally:
        if executor is not None:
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
    if result.errors:
        raise CelltoolError(error_summary(result), exit_code=ExitCode.PLAN_ERROR)


def run_phases(setup: Any, study_state: Any, executor: Any, on_result: Any) -> Any:
    """Phases 2 and 3 of a study (:mod:`celltool.study`): the pending jobs, then the metrics."""
    from celltool.study import finish_study, run_pending

    run_pending(setup, study_state, executor=executor, on_result=on_result)
    return finish_study(setup, study_state)


def _where(engine: dict[str, Any]) -> str:
    where = f"{engine['workers']} worker(s)"
    if engine["engine"] == "dask":
        where += f" on Dask at {engine.get('address')}"
        if engine.get("dashboard"):
            where += f", dashboard {engine['dashboard']}"
    return where


def study_request(
    setup: Any, source: dict[str, Any], comps: list[str], modules: str | None, classes: dict[str, Any]
) -> dict[str, Any]:
    """The ``request`` stored with a study's result file: what ``--resume`` must find unchanged.

    Besides the command line's settings it holds the variants' planners, the planner versions (a
    planner whose results changed must not continue an old study) and the content key of the samples;
    ``consistency_scope`` only when the study repeats a subset (a file of a full-scope study reads the
    same as before the scope existed).
    """
    from celltool.hashing import content_hash

    scope = {} if setup.scope.is_full else {"consistency_scope": setup.scope.as_dict()}
    return {
        "command": "metrics",
        **source,
        "seed": setup.seed,
        "compositions": comps,
        "modules": modules,
        "reference": setup.reference.name,
        "variants": [v.name for v in setup.variants],
        "planners": setup.planners,
        "planner_versions": {name: str(cls.version) for name, cls in classes.items()},
        "repeats": setup.repeats,
        "options": setup.options,
        "n_samples": len(setup.samples),
        "samples_key": content_hash([s.key for s in setup.samples]),
        **scope,
    }


#: Request entries that may differ on --resume: the population file's path (its scenes are compared by
#: content, through ``samples_key``).
RESUME_FREE = ("population",)


def _open_results(
    out: Path | None, resume: bool, force: bool, request: dict[str, Any], setup: Any, pm: Any
) -> tuple[Any, Any]:
    """The result writer (created, or with ``--resume`` reopened under its lock) and the study state."""
    from celltool.hashing import canonical_json
    from celltool.results import ResultWriter, read_results
    from celltool.study import StudyState, resume_state

    if out is None:
        return None, StudyState()
    provenance = pm.provenance() if hasattr(pm, "provenance") else None
    writer = ResultWriter(
        out, command=["celltool", *sys.argv[1:]], request=request, plugins=provenance, overwrite=force
    )
    if not resume:
        writer.create()
        return writer, StudyState()
    try:
        writer.reopen()
        stored = read_results(out)
        before = stored.attrs.get("request") or {}
        if before.get("command") != "metrics":
            raise UsageError(f"--resume: {out} is not a result file of 'celltool metrics'")
        now = json.loads(canonical_json(request))
        diff = [
            k for k in sorted(set(before) | set(now)) if k not in RESUME_FREE and before.get(k) != now.get(k)
        ]
        if diff:
            raise UsageError(f"--resume: {out} holds another study (differs in {', '.join(diff)})")
        return writer, resume_state(setup, stored.plans)
    except BaseException:
        writer.close()
        raise


def error_summary(result: Any) -> str:
    """The one line that ends a study in which plans raised: counts per variant and the first messages."""
    names = [result.reference, *result.variants]
    counts = {name: sum(1 for o in result.errors if o.variant == name) for name in names}
    per = ", ".join(f"{name} {n}" for name, n in counts.items() if n)
    first = " | ".join(result.errors_first())
    return (
        f"{len(result.errors)} of {len(result.outcomes)} plans raised ({per}); they are counted as errors, "
        f"not as 'no solution'; first: {first}"
    )


def register(app: typer.Typer) -> None:
    """Add ``celltool metrics`` to the application."""
    app.command("metrics")(metrics_command)

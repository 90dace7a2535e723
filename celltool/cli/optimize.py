"""``celltool optimize``: a sampling optimizer over the design space, within a budget of plans.

Runs a sampling optimizer plugin (``--optimizer``: the built-in ``evolution`` and ``tpe``, or any
registered one built on :func:`celltool.optimize.run_search`; docs/optimize.md): batches of proposals
screened by the elimination's criteria and lower bound, the promising ones planned, until ``--budget``
plans are made. The scene, space, planner, executor and result-file options are ``eliminate``'s (shared
declarations and helpers in :mod:`celltool.cli.eliminate`). Prints the funnel, the top K and the best
cost against the plans made (or one JSON object with ``--json``) and writes the HDF5 result file
(``--out``, ``kind = "optimization"``), which ``--resume`` continues after any stop.

Exit codes: 0 a best composition was found; 2 bad options (unknown optimizer, ``--budget 0``, an option
of another optimizer, ...); 3 no proposal passed; 4 a bad scene or module file; 7 a result file
problem; 9 a planner raised on some plan (every result still written); 130 interrupted.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import typer

from celltool.cli.common import check_scheduler, echo_json, get_pm, get_state, info
from celltool.cli.eliminate import (
    OPT,
    _final_table,
    check_out,
    closing_on_error,
    describe_chain,
    open_out,
    print_file_header,
    print_top,
    resolve_run,
    space_record,
    start_executor,
    summary_console,
)
from celltool.errors import CelltoolError, ExitCode, RunInterrupted, UsageError

DEFAULT_OPTIMIZER = "evolution"


def _optimum(text: str | None) -> float | None:
    """``--optimum``: seconds, or an elimination result file whose best cost is the exact optimum."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        from celltool.elimination.summary import is_elimination_file, summarize_elimination

        if not is_elimination_file(text):
            raise UsageError(
                f"--optimum must be seconds or an elimination result file, not {text!r}"
            ) from None
        top = summarize_elimination(text)["top"]
        if not top:
            raise UsageError(f"--optimum: {text} holds no best composition") from None
        value = float(top[0]["cost"])
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"--optimum must be a positive number of seconds, not {text!r}")
    return value


class Progress:
    """One plain line on stderr every 2 s (and at the end): batch, proposals, plans of the budget, best."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._t = -math.inf

    def __call__(self, e: dict[str, Any]) -> None:
        now = time.perf_counter()
        if self.enabled and (now - self._t > 2.0 or e.get("final")):
            self._t = now
            best = e.get("best", math.inf)
            sys.stderr.write(
                f"celltool: optimize: {e.get('optimizer')}: batch {e.get('batch')}, {e.get('proposals')} "
                f"proposals, planned {e.get('planned')}/{e.get('budget')}, best "
                f"{'-' if not math.isfinite(best) else f'{best:.4f} s'}\n"
            )
            sys.stderr.flush()


def optimize_command(
    ctx: typer.Context,
    optimizer: str = typer.Option(DEFAULT_OPTIMIZER, "--optimizer", help="The sampling optimizer."),
    budget: int = typer.Option(20, "--budget", help="PLANS: stop after this many motion plans."),
    batch: int | None = typer.Option(None, "--batch", help="Proposals per batch (default: the optimizer's)."),
    optimizer_option: list[str] | None = typer.Option(
        None, "--optimizer-option", "-O", help="Optimizer option KEY=VALUE."
    ),
    optimum: str | None = typer.Option(
        None, "--optimum", help="The exact optimum [s] or an elimination file holding it (for the report)."
    ),
    scene_file: Path | None = OPT["scene_file"],
    scenario: str | None = OPT["scenario"],
    seed: int | None = OPT["seed"],
    boxes: int | None = OPT["boxes"],
    modules: Path | None = OPT["modules"],
    max_modules: int = OPT["max_modules"],
    max_motors: int = OPT["max_motors"],
    min_motors: int = OPT["min_motors"],
    range_: str | None = OPT["range_"],
    planner: str = OPT["planner"],
    option: list[str] | None = OPT["option"],
    criteria: str | None = OPT["criteria"],
    top: int = typer.Option(5, "--top", help="K: keep the K best compositions with their plans."),
    workers: int = OPT["workers"],
    scheduler: str | None = OPT["scheduler"],
    dask_local: int | None = OPT["dask_local"],
    out: Path | None = OPT["out"],
    resume: bool = OPT["resume"],
    force: bool = OPT["force"],
    json_output: bool = OPT["json_output"],
) -> None:
    """Search the design space for a fast composition with a sampling optimizer, within a budget of plans."""
    from celltool.api import parse_options
    from celltool.elimination.store import ERROR_PREFIX
    from celltool.evaluate import evaluate
    from celltool.hashing import derive_rng
    from celltool.optimize import OptimizerContext, SearchStore, best_so_far, search_fields
    from celltool.overrides import parse_overrides

    state = get_state(ctx)
    pm = get_pm(state)
    argv = ["celltool", *sys.argv[1:]]
    if budget < 1:
        raise UsageError(f"--budget must be at least 1 plan, not {budget}")
    check_out(out, resume, force, (scene_file, modules))
    check_scheduler(scheduler, dask_local)
    opt_cls: Any = pm.get_optimizer(optimizer)
    if not set(search_fields()) <= set(opt_cls.Options.model_fields):
        raise UsageError(
            f"optimizer {optimizer!r} is not a sampling optimizer (it has no budget of plans): "
            "run it with its own command (celltool eliminate for hierarchical-elimination)"
        )
    overrides = parse_overrides(optimizer_option, opt_cls.Options, f"optimizer {optimizer!r}")
    shared = set(search_fields()) & set(overrides)
    if shared:
        raise UsageError(f"give {', '.join(sorted(shared))} by its own option, not with -O")
    optimum_s = _optimum(optimum)
    run = resolve_run(
        state,
        pm,
        command="optimize",
        scene_file=scene_file,
        scenario=scenario,
        seed=seed,
        boxes=boxes,
        modules=modules,
        max_modules=max_modules,
        max_motors=max_motors,
        min_motors=min_motors,
        range_=range_,
        sample=None,
        planner=planner,
        option=option,
        criteria=criteria,
        default_range=False,
    )
    crit_opts: dict[str, dict[str, Any]] = (
        {"motors": {"min_motors": min_motors}} if "motors" in run.chain else {}
    )
    values: dict[str, Any] = {
        **overrides,
        "budget": budget,
        "criteria": run.chain,
        "criterion_options": crit_opts,
        "range": run.range,
        "top": top,
    }
    if batch is not None:
        values["batch"] = batch
    opts: Any = parse_options(opt_cls.Options, values, component=f"optimizer {optimizer!r}")
    request = {
        "command": "optimize",
        "optimizer": optimizer,
        "optimizer_version": opt_cls.version,
        "optimizer_options": opts.model_dump(mode="json"),
        "scene": run.scene_spec,
        "scene_key": run.scene.key,
        "seed": run.seed,
        "boxes": run.boxes,
        "modules": run.lib_path,
        "max_modules": max_modules,
        "max_motors": max_motors,
        "min_motors": min_motors,
        "planner": planner,
        "planner_overrides": run.overrides,
    }
    store = open_out(SearchStore, out, resume, request)
    done = None
    lo, hi = run.range if run.range else (0, run.total)
    # the executor first: a cluster that cannot be reached leaves an existing --out untouched (--force
    # or --resume) and no new file behind
    executor, cache = start_executor(
        state,
        "optimize",
        run,
        workers,
        scheduler,
        dask_local,
        f"{optimizer}, {budget} plans over {hi - lo} compositions",
        store,
    )
    with closing_on_error(executor, store):
        if store is not None and resume:
            done = store.committed()  # cuts what came after the last commit: only once connected
            if done.complete:
                info(state, f"celltool: optimize: {out} is complete; nothing to resume (it is not changed)")
        elif store is not None:
            store.create(
                command=argv,
                request=request,
                plugins=pm.provenance() if hasattr(pm, "provenance") else [],
                scene=run.scene.to_dict(),
                space=space_record(run),
                attrs={
                    "optimizer": optimizer,
                    "optimizer_version": opt_cls.version,
                    "options": opts.model_dump(mode="json"),
                    "planner": planner,
                    "planner_version": run.planner_cls.version,
                    "planner_overrides": run.overrides,
                    "chain": describe_chain(pm, run, crit_opts, {"prune": "LB_seq >= the best cost so far"}),
                    "budget": budget,
                    "top_k": top,
                    "seed": run.seed,
                    "optimum": math.nan if optimum_s is None else optimum_s,
                },
                n_stages=len(run.chain) + 2,
                text_width=run.space.text_width(),
                overwrite=force,
            )
    context = OptimizerContext(
        seed=run.seed,
        planner=planner,
        planner_version=run.planner_cls.version,
        planner_options=run.planner_options,
        planner_overrides=run.overrides,
        cache=cache if cache.enabled else None,
        library=run.lib_path,
        pm=pm,
        progress=Progress(state.show_progress),  # stderr: it shows with --json too
        resume=done,
        sink=None if done is not None and done.complete else store,
    )
    t0 = time.process_time()
    try:
        result = opt_cls().optimize(
            run.space,
            run.scene,
            evaluate,
            opts,
            executor=executor,
            rng=derive_rng(run.seed, "optimize", optimizer),
            context=context,
        )
    except KeyboardInterrupt:
        if out is None:
            raise
        raise RunInterrupted(
            f"what finished is in {out}; continue with the same command and --resume"
        ) from None
    finally:
        executor.close()
    if store is not None and context.sink is None:
        store.close()  # a complete file, only read
    elif store is not None:
        store.finish(
            funnel=[s.as_dict() for s in result.funnel],
            best=result.best.as_dict() if result.best else None,
            records=[e.record for e in result.top if e.record is not None],
            status=result.status,
        )
    curve = best_so_far(result.history)
    errors = list(
        dict.fromkeys(
            t.reason[len(ERROR_PREFIX) :] for t in result.history if t.reason.startswith(ERROR_PREFIX)
        )
    )
    total_cpu = sum(s.cpu_s for s in result.funnel) or (time.process_time() - t0)
    if json_output:
        obj = result.as_dict()
        obj.update(
            optimizer=optimizer,
            planner=planner,
            planner_overrides=run.overrides,
            budget=budget,
            optimum=optimum_s,
            out=None if out is None else str(out),
            space={"count": run.total, "range": [lo, hi]},
            best_so_far=[[n, b if math.isfinite(b) else None] for n, b in curve],
            errors_first=errors[:5],
        )
        echo_json(obj)
    else:
        _final_table(result, planner, total_cpu)
        if result.best is not None and optimum_s is not None:
            gap = result.best.cost / optimum_s - 1.0
            print(f"optimum {optimum_s:.4f} s: the best is {100 * gap:+.2f} % from it")
    if out is not None:
        info(state, f"celltool: report: celltool report {out} -o report.html")
    if result.status != "ok":
        raise CelltoolError(result.message, exit_code=ExitCode.NO_SOLUTION)
    if result.counts.get("errors"):
        raise CelltoolError(
            f"a planner raised on {result.counts['errors']} plan(s); every result is written"
            + (f"; first: {errors[0]}" if errors else ""),
            exit_code=ExitCode.PLAN_ERROR,
        )


def register(app: typer.Typer) -> None:
    """Add ``celltool optimize`` to the application."""
    app.command("optimize")(optimize_command)


def summarize_search(path: Path) -> dict[str, Any]:
    """The JSON-able summary of an optimization result file (``celltool show``).

    Raises:
        ResultFileError: not a readable optimization result file.
    """
    from celltool.elimination.store import ERROR_PREFIX
    from celltool.elimination.summary import top_entry
    from celltool.optimize import best_so_far, read_search, trials_from_rows

    sf = read_search(path)
    a = sf.optimization
    chain = a.get("chain") or []
    trials = trials_from_rows(sf.evaluated, len(chain) - 1)
    curve = best_so_far(trials)
    top = [top_entry(rec, "optimization") for rec in sf.plans]
    optimum = a.get("optimum")
    return {
        "path": str(path),
        "kind": "optimization",
        "celltool_version": sf.attrs.get("celltool_version"),
        "created": sf.attrs.get("created"),
        "command": sf.attrs.get("command"),
        "status": a.get("status"),
        "complete": bool(a.get("complete", False)),
        "optimizer": a.get("optimizer"),
        "optimizer_options": a.get("options"),
        "planner": a.get("planner"),
        "planner_overrides": a.get("planner_overrides"),
        "seed": a.get("seed"),
        "budget": a.get("budget"),
        "optimum": None if optimum is None or not math.isfinite(float(optimum)) else float(optimum),
        "space": sf.space,
        "scene": {
            "name": sf.scene.get("name"),
            "boxes": len(sf.scene.get("boxes", [])),
            "poses": len(sf.scene.get("poses", [])),
        },
        "evaluated": len({t.rank for t in trials}),  # a deferred survivor planned later has two rows
        "batches": len({t.batch for t in trials}),
        "planned": sum(1 for t in trials if t.planned),
        "passed": sum(1 for t in trials if t.passed),
        "errors": sum(1 for t in trials if t.reason.startswith(ERROR_PREFIX)),
        "best": sf.best,
        "best_so_far": [[n, b if math.isfinite(b) else None] for n, b in curve],
        "funnel": sf.funnel,
        "top": top,
    }


def print_search(summary: dict[str, Any]) -> None:
    """Print :func:`summarize_search`'s summary on stdout."""
    console = summary_console()
    sp, sc = summary["space"], summary["scene"]
    print_file_header(console, summary)
    console.print(f"optimizer   {summary['optimizer']} {summary['optimizer_options'] or ''}")
    console.print(f"scene       {sc['name']}: {sc['boxes']} boxes, {sc['poses']} task poses")
    console.print(
        f"space       {sp.get('count')} compositions (ranks {sp.get('range')}), max {sp.get('max_modules')} "
        f"modules, {sp.get('min_motors')}-{sp.get('max_motors')} motors"
    )
    console.print(f"planner     {summary['planner']} {summary['planner_overrides'] or ''}".rstrip())
    console.print(
        f"proposals   {summary['evaluated']} in {summary['batches']} batches, planned {summary['planned']} of "
        f"the budget {summary['budget']}, passed {summary['passed']}, errors {summary['errors']}"
    )
    best = summary["best"]
    if best:
        line = f"best        {best['composition']} {best['cost']:.4f} s (seed {best['seed']})"
        if summary["optimum"]:
            line += f", {100 * (best['cost'] / summary['optimum'] - 1):+.2f} % from the optimum"
        console.print(line)
    print_top(console, summary["top"])

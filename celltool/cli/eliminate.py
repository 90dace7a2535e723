"""``celltool eliminate``: the time-optimal composition of a design space for one cell.

Runs the ``hierarchical-elimination`` optimizer (docs/elimination.md): the design space (or a rank range
or a uniform sample of it) through the elimination criteria, the survivors planned by the motion-level
planner in ascending order of their exact lower bound with branch and bound, the top K kept with their
plans. Shows a live funnel on stderr, prints the funnel and the top K (or one JSON object with
``--json``), and writes the HDF5 result file (``--out``), which ``--resume`` continues after any stop.

Exit codes: 0 a best composition was found; 2 bad options (unknown criterion, ``--range`` outside the
space, a design space larger than 2^63 - 1, ...); 3 no composition passed (the funnel and the file are
still written; the line names the stage that emptied the funnel); 4 a bad scene or module file; 7 a
result file problem (also: another run writes the file); 9 a planner raised on some survivors (every
result is written, the errors counted apart and the first messages printed). ``--resume`` of a complete
file changes nothing and ends with the exit code of the run that finished it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer

from celltool.cli.common import check_scheduler, echo_json, get_pm, get_state, info
from celltool.errors import CelltoolError, ExitCode, RunInterrupted, UsageError

OPTIMIZER = "hierarchical-elimination"
DEFAULT_PLANNER = "spline"
#: The run without arguments: a generated scene and a subspace known to hold feasible designs
#: (see docs/elimination.md, "The default run", for how they were chosen by measurement).
DEFAULT_SCENARIO = "palletization:simple"
DEFAULT_SEED = 0
DEFAULT_BOXES = 1
DEFAULT_RANGE_CENTRE = "base-ml-mla-l45-mma-r45-ms-msa-ms-vac"
DEFAULT_RANGE_HALF_WIDTH = 600


def parse_range(text: str) -> tuple[int, int]:
    """``A:B`` -> (A, B) with integers A < B."""
    a, sep, b = text.partition(":")
    try:
        if not sep:
            raise ValueError
        lo, hi = int(a), int(b)
    except ValueError:
        raise UsageError(f"--range must be A:B with integer ranks, not {text!r}") from None
    if lo < 0 or hi <= lo:
        raise UsageError(f"--range {text}: need 0 <= A < B")
    return lo, hi


def _fmt(x: float, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


class LiveFunnel:
    """The live funnel on stderr (rich): compositions seen, reaching and leaving each stage, rate, ETA."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.live: Any = None
        self.last: dict[str, Any] = {}
        self.plan: dict[str, Any] = {}
        self._t = 0.0

    def __enter__(self) -> LiveFunnel:
        self.tty = bool(getattr(sys.stderr, "isatty", lambda: False)())
        if self.enabled and self.tty:
            from rich.console import Console
            from rich.live import Live

            self.live = Live(console=Console(file=sys.stderr), refresh_per_second=4, transient=True)
            self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.live is not None:
            self.live.__exit__(None, None, None)
            self.live = None

    def __call__(self, event: dict[str, Any]) -> None:
        if event.get("phase") == "screen":
            self.last = event
        else:
            self.plan = event
        now = time.perf_counter()
        if self.live is not None and now - self._t > 0.2:
            self._t = now
            self.live.update(self._render())
        elif self.enabled and self.live is None and (now - self._t > 2.0 or event.get("final")):
            self._t = now
            sys.stderr.write(self._line() + "\n")
            sys.stderr.flush()

    def _line(self) -> str:
        """One plain progress line (stderr is not a terminal)."""
        e = self.last
        seen, total, elapsed = e.get("seen", 0), max(e.get("total", 1), 1), max(e.get("elapsed", 0.0), 1e-9)
        rate = seen / elapsed
        eta = (total - seen) / rate if rate > 0 else math.inf
        reached = e.get("reached", [])
        stages = e.get("stages", [])
        funnel = ", ".join(f"{stages[k]} {reached[k + 1]}" for k in range(min(len(reached) - 1, len(stages))))
        line = f"celltool: eliminate: screened {seen}/{total}, {rate:.0f}/s, ETA {_fmt(eta, 0)} s; passed: {funnel}"
        if self.plan:
            line += "; " + self._plan_text()
        return line

    def _plan_text(self) -> str:
        p = self.plan
        return (
            f"planned {p.get('planned', 0)}/{p.get('survivors', 0)} ({p.get('in_flight', 0)} in flight), "
            f"best {_fmt(p.get('best', math.inf))} s"
        )

    def _render(self) -> Any:
        from rich.table import Table

        e = self.last
        seen, total, elapsed = e.get("seen", 0), max(e.get("total", 1), 1), max(e.get("elapsed", 0.0), 1e-9)
        rate = seen / elapsed
        eta = (total - seen) / rate if rate > 0 else math.inf
        title = f"screening {seen}/{total} ({100 * seen / total:.1f} %), {rate:.0f}/s, ETA {_fmt(eta, 0)} s"
        if self.plan:
            title += " | " + self._plan_text()
        t = Table(title=title)
        for col in ("stage", "in", "passed", "failed"):
            t.add_column(col, justify="right" if col != "stage" else "left")
        reached = e.get("reached", [])
        stages = e.get("stages", [])
        for s in range(min(len(reached) - 1, len(stages))):
            n_in = seen if s == 0 else reached[s]
            n_out = reached[s + 1]
            t.add_row(stages[s], str(n_in), str(n_out), str(n_in - n_out))
        return t


def _final_table(result: Any, planner: str, total_cpu: float) -> None:
    from rich.console import Console
    from rich.table import Table

    tty = bool(getattr(sys.stdout, "isatty", lambda: False)())
    console = Console(file=sys.stdout, highlight=False, width=None if tty else 140)
    funnel = Table(title="elimination funnel")
    for col in ("stage", "in", "out", "errors", "keep", "CPU [s]", "share"):
        funnel.add_column(col, justify="left" if col == "stage" else "right", no_wrap=True)
    for st in result.funnel:
        keep = st.n_out / st.n_in if st.n_in else math.nan
        share = st.cpu_s / total_cpu if total_cpu > 0 else math.nan
        funnel.add_row(
            st.stage,
            str(st.n_in),
            str(st.n_out),
            str(st.errors),
            _fmt(keep, 4),
            _fmt(st.cpu_s, 2),
            _fmt(share, 3),
        )
    console.print(funnel)
    c = result.counts
    occupancy = result.stats.get("plan_occupancy", math.nan)
    console.print(
        f"evaluated {c['evaluated']}, survivors {c['survivors']}, planned {c['planned']} "
        f"({c.get('errors', 0)} raised), pruned by the bound {c['pruned_by_bound']}; "
        f"{c.get('plans_wasted', 0)} speculative plans discarded, plan occupancy {_fmt(occupancy, 2)}"
    )
    if result.top:
        top = Table(title=f"top {len(result.top)} ({planner})")
        for col in ("#", "cost [s]", "LB_seq [s]", "motors", "rank", "modules", "seed"):
            top.add_column(col, justify="left" if col == "modules" else "right", no_wrap=True)
        for i, e in enumerate(result.top, 1):
            top.add_row(
                str(i),
                _fmt(e.cost, 4),
                _fmt(e.lower_bound, 4),
                str(e.n_motors),
                str(e.rank),
                e.composition,
                str(e.seed),
            )
        console.print(top)
    if result.consistency:
        console.print(
            f"consistency (var/mean over {len(result.consistency)} compositions): "
            f"{_fmt(result.consistency_value, 5)} s"
        )


def summary_console() -> Any:
    """The rich console ``celltool show`` prints a result file's summary on (stdout; 140 columns wide
    unless stdout is a terminal)."""
    from rich.console import Console

    tty = bool(getattr(sys.stdout, "isatty", lambda: False)())
    return Console(file=sys.stdout, highlight=False, width=None if tty else 140)


def print_file_header(console: Any, summary: dict[str, Any]) -> None:
    """The first lines of a result file's summary (elimination or optimization): file, kind and
    celltool version, creation time, command, status."""
    console.print(
        f"file        {summary['path']} ({summary['kind']}, celltool {summary['celltool_version']})"
    )
    console.print(f"created     {summary['created']}")
    console.print(f"command     {summary['command']}")
    console.print(
        f"status      {summary['status']}" + ("" if summary["complete"] else " (incomplete: --resume it)")
    )


def print_top(console: Any, top: list[dict[str, Any]]) -> None:
    """The table of a result file's kept compositions (with plans), if any: place, cost, LB_seq, rank,
    modules, seed (the ``top`` entries of :func:`celltool.elimination.summary.top_entry`)."""
    from rich.table import Table

    if not top:
        return
    t = Table(title="top compositions (with plans)")
    for col in ("#", "cost [s]", "LB_seq [s]", "rank", "modules", "seed"):
        t.add_column(col, justify="left" if col == "modules" else "right", no_wrap=True)
    for e in top:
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


def print_elimination(summary: dict[str, Any]) -> None:
    """Print :func:`summarize_elimination`'s summary as tables on stdout."""
    from rich.table import Table

    console = summary_console()
    sp = summary["space"]
    sc = summary["scene"]
    print_file_header(console, summary)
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
        f"{summary['pruned_by_bound']}, passed {summary['passed']}, plans that raised "
        f"{summary.get('errors', 0)}, rejected by a criterion that raised {summary.get('criteria_errors', 0)}"
    )
    if summary.get("errors_first"):
        console.print(
            f"errors      {summary['errors']} plan(s) raised (counted apart from 'no solution'): "
            + "; ".join(summary["errors_first"])
        )
    if summary["funnel"]:
        t = Table(title="funnel")
        for col in ("stage", "in", "out", "errors", "CPU [s]"):
            t.add_column(col, justify="left" if col == "stage" else "right")
        for st in summary["funnel"]:
            t.add_row(
                st["stage"], str(st["in"]), str(st["out"]), str(st.get("errors", 0)), f"{st['cpu_s']:.2f}"
            )
        console.print(t)
    print_top(console, summary["top"])
    progress = summary.get("progress")
    if progress:
        print_progress(console, progress)


def print_progress(console: Any, progress: dict[str, Any]) -> None:
    """Where an unfinished elimination stands (:func:`celltool.elimination.summary._progress`)."""

    def secs(x: float) -> str:
        return "inf" if not math.isfinite(x) else f"{x:.4f} s"

    k = progress["top_k"]
    kth = f"{k}{'th' if 10 <= k % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th')} best"
    median = progress["median_plan_cpu_s"]
    per = (
        ""
        if median is None
        else f" (median {median:.1f} CPU-s each, {progress['plan_cpu_s']:.0f} CPU-s in all)"
    )
    console.print(f"so far      {progress['plans']} plans{per}")
    best = progress["best"]
    if best is not None:
        console.print(
            f"best        {secs(best['cost'])}: {best['composition']} (rank {best['rank']}); "
            f"the {kth}: {secs(progress['kth_best'])}"
        )
    screened = progress["screened"]
    space = progress["space"]
    more = (
        ""
        if space is None or screened >= space
        else f"; screening at {screened} of {space} compositions, more may come"
    )
    console.print(
        f"left        {progress['undecided']} of {progress['survivors']} stored survivors undecided, at most "
        f"{progress['to_plan_at_most']} of them to plan (their LB_seq does not exceed the {kth} cost){more}"
    )
    console.print(
        "            (then the consistency runs, if asked for; continue with the same command and --resume)"
    )


#: The options ``eliminate`` shares with ``optimize`` (celltool/cli/optimize.py), declared once.
SHARED_OPTIONS: dict[str, Any] = {
    "scene_file": typer.Option(None, "--scene", help="A scene JSON file."),
    "scenario": typer.Option(
        None, "--scenario", help="Generated scene SCENARIO:KIND, e.g. palletization:complex (needs --seed)."
    ),
    "seed": typer.Option(
        None,
        "--seed",
        help="Seed of a generated scene and of every plan (needed with --scenario; default 0 with --scene "
        "and for the default run).",
    ),
    "boxes": typer.Option(None, "--boxes", help="Number of boxes of a generated scene."),
    "modules": typer.Option(None, "--modules", help="An alternative module library."),
    "max_modules": typer.Option(
        10, "--max-modules", help="At most this many modules, base and tool included."
    ),
    "max_motors": typer.Option(6, "--max-motors", help="At most this many motors."),
    "min_motors": typer.Option(4, "--min-motors", help="At least this many motors (applied by the space)."),
    "range_": typer.Option(None, "--range", help="Ranks A:B of the design space (sharding)."),
    "planner": typer.Option(DEFAULT_PLANNER, "--planner", help="The motion-level planner."),
    "option": typer.Option(None, "--option", "-o", help="Planner option KEY=VALUE."),
    "criteria": typer.Option(
        None, "--criteria", help="The chain C1,C2,... (default motors,reach,wrist-centre,rank,ik,payload)."
    ),
    "workers": typer.Option(1, "--workers", help="Worker processes (the results do not depend on it)."),
    "scheduler": typer.Option(
        None, "--scheduler", help="A Dask scheduler address tcp://HOST:PORT (or CELLTOOL_SCHEDULER)."
    ),
    "dask_local": typer.Option(None, "--dask-local", help="Run on a local Dask cluster of N workers."),
    "out": typer.Option(None, "--out", help="The HDF5 result file."),
    "resume": typer.Option(False, "--resume", help="Continue the run of --out from where it stopped."),
    "force": typer.Option(False, "--force", help="Overwrite an existing result file."),
    "json_output": typer.Option(False, "--json", help="Print one JSON object instead of the tables."),
}
OPT = SHARED_OPTIONS


@dataclasses.dataclass
class RunInputs:
    """What ``eliminate`` and ``optimize`` resolve from their shared options (:func:`resolve_run`)."""

    scene: Any
    scene_spec: str
    seed: int
    boxes: int | None
    lib_path: str | None
    library: Any
    space: Any
    total: int
    range: tuple[int, int] | None
    planner_cls: Any
    overrides: dict[str, Any]
    planner_options: Any
    chain: list[str]
    cache: Any


def check_out(out: Path | None, resume: bool, force: bool, inputs: tuple[Path | None, ...]) -> None:
    """The ``--out`` / ``--resume`` / ``--force`` rules (an existing file needs one of them)."""
    if resume and out is None:
        raise UsageError("--resume needs the result file to continue (--out FILE)")
    if resume and force:
        raise UsageError("give either --resume or --force, not both")
    if resume and out is not None and not out.exists():
        raise UsageError(f"--resume: result file {out} does not exist")
    if out is not None and not (resume and out.exists()):
        from celltool.fileio import check_output

        if out.exists() and not force:
            raise UsageError(
                f"result file {out} exists; continue it with --resume or overwrite it with --force"
            )
        check_output(out, force=force, what="result file", inputs=inputs)


def resolve_run(
    state: Any,
    pm: Any,
    *,
    command: str,
    scene_file: Path | None,
    scenario: str | None,
    seed: int | None,
    boxes: int | None,
    modules: Path | None,
    max_modules: int,
    max_motors: int,
    min_motors: int,
    range_: str | None,
    sample: int | None,
    planner: str,
    option: list[str] | None,
    criteria: str | None,
    default_range: bool,
) -> RunInputs:
    """Resolve the shared options: the scene, the design space and range, the planner and its ``-o``
    options, the criteria chain (checked), the cache. ``default_range``: without scene, sample and range
    arguments, the compositions around the default arm (``eliminate``'s default run)."""
    from celltool.elimination.registry import criterion_class
    from celltool.elimination.run import check_space_size
    from celltool.evaluate import CacheSpec
    from celltool.overrides import parse_overrides, planner_options
    from celltool.robot import DesignSpace, ModuleLibrary
    from celltool.scenarios import resolve_scene

    if scenario is not None and scene_file is not None:
        raise UsageError("give either --scenario or --scene, not both")
    if sample is not None and range_ is not None:
        raise UsageError("give either --sample or --range, not both")
    no_args = scene_file is None and scenario is None and sample is None and range_ is None
    user_seed = DEFAULT_SEED if seed is None else int(seed)
    if scene_file is not None:
        scene = resolve_scene(str(scene_file), boxes=boxes, pm=pm)
        scene_spec = str(scene_file)
    else:
        scene_spec = scenario or DEFAULT_SCENARIO
        if scenario is not None and seed is None:
            raise UsageError(f"the generated scene '{scene_spec}' needs a seed (--seed)")
        if scenario is None and boxes is None:
            boxes = DEFAULT_BOXES
        scene = resolve_scene(scene_spec, seed=user_seed, boxes=boxes, pm=pm)
    lib_path = None if modules is None else str(modules)
    library = ModuleLibrary.load(lib_path) if lib_path else ModuleLibrary.load()
    space = DesignSpace(library, max_modules=max_modules, max_motors=max_motors, min_motors=min_motors)
    total = space.count()
    check_space_size(total)
    rng_range = None
    if range_ is not None:
        rng_range = parse_range(range_)
        if rng_range[1] > total:
            raise UsageError(f"--range {range_} is outside the design space [0, {total})")
    elif no_args and default_range:
        try:
            centre = space.rank(DEFAULT_RANGE_CENTRE)
        except CelltoolError:
            raise UsageError(
                "the default run eliminates the compositions around the default arm, which this design "
                "space does not hold: give --range A:B or --sample N"
            ) from None
        rng_range = (max(0, centre - DEFAULT_RANGE_HALF_WIDTH), min(total, centre + DEFAULT_RANGE_HALF_WIDTH))
        info(
            state,
            f"celltool: {command}: default run: the {rng_range[1] - rng_range[0]} compositions around the "
            f"default arm (ranks {rng_range[0]}:{rng_range[1]}), which hold feasible designs, on a {boxes}-box "
            f"{scene_spec} scene (seed {user_seed}); see docs/elimination.md",
        )
    if sample is not None and not 1 <= sample <= total:
        raise UsageError(
            f"--sample {sample} is out of range: give 1 to {total} (the design space holds {total} compositions)"
        )
    planner_cls: Any = pm.get_planner(planner)
    overrides = parse_overrides(option, planner_cls.Options, f"planner {planner!r}")
    p_opts = planner_options(planner_cls, option)
    chain = (
        [c.strip() for c in criteria.split(",")]
        if criteria is not None
        else ["motors", "reach", "wrist-centre", "rank", "ik", "payload"]
    )
    if any(not c for c in chain):
        raise UsageError(f"--criteria must be names separated by commas, not {criteria!r}")
    twice = sorted({c for c in chain if chain.count(c) > 1})
    if twice:
        raise UsageError(
            f"--criteria names {', '.join(repr(c) for c in twice)} more than once: give each criterion once"
        )
    for name in chain:
        criterion_class(name, pm)
    cache = CacheSpec(
        directory=None if state.cache_dir is None else str(state.cache_dir),
        enabled=not state.no_cache,
        refresh=state.refresh,
    )
    return RunInputs(
        scene=scene,
        scene_spec=scene_spec,
        seed=user_seed,
        boxes=boxes,
        lib_path=lib_path,
        library=library,
        space=space,
        total=total,
        range=rng_range,
        planner_cls=planner_cls,
        overrides=overrides,
        planner_options=p_opts,
        chain=chain,
        cache=cache,
    )


def describe_chain(
    pm: Any, run: RunInputs, crit_opts: dict[str, dict[str, Any]], bound: dict[str, Any]
) -> list:
    """The result file's ``chain``: the criteria, ``bound`` (with its options) and ``plan:<planner>``."""
    from celltool.api import parse_options
    from celltool.elimination.criteria import describe_criterion
    from celltool.elimination.registry import criterion_class

    out = []
    for name in run.chain:
        cls: Any = criterion_class(name, pm)
        out.append(describe_criterion(cls, parse_options(cls.Options, crit_opts.get(name, {}))))
    out.append(
        {
            "name": "bound",
            "version": "1",
            "options": bound,
            "cost": "LB_seq from the handed-on IK nodes: a dynamic program, about 1 ms",
        }
    )
    out.append(
        {
            "name": f"plan:{run.planner_cls.name}",
            "version": run.planner_cls.version,
            "options": run.planner_options.model_dump(mode="json"),
            "cost": "one motion plan",
        }
    )
    return out


def check_resume(store: Any, out: Path, request: dict[str, Any]) -> None:
    """``--resume`` continues only the run ``out`` holds: the stored request must equal ``request``."""
    stored = store.request()
    diff = [
        k
        for k in sorted(set(stored) | set(request))
        if stored.get(k) != json.loads(json.dumps(request)).get(k)
    ]
    if diff:
        raise UsageError(f"--resume: {out} holds another run (differs in {', '.join(diff)})")


def space_record(run: RunInputs, sample: int | None = None) -> dict[str, Any]:
    """The result file's ``/inputs/space``."""
    return {
        "library": run.lib_path,
        "library_key": _library_key(run.library),
        "max_modules": run.space.max_modules,
        "max_motors": run.space.max_motors,
        "min_motors": run.space.min_motors,
        "count": run.total,
        "range": list(run.range) if run.range else [0, run.total],
        "sample": sample,
    }


def open_out(store_cls: Any, out: Path | None, resume: bool, request: dict[str, Any]) -> Any:
    """The result store of ``--out`` (``store_cls(out)``; None without ``--out``). With ``--resume`` it
    takes the file's writer lock at once (another run writing it is refused, nothing in it changes) and
    checks the stored request against this run's (:func:`check_resume`); the store is closed if either
    fails."""
    if out is None:
        return None
    store = store_cls(out)
    if resume:
        store.take_over()
        try:
            check_resume(store, out, request)
        except BaseException:
            store.close()
            raise
    return store


def start_executor(
    state: Any,
    command: str,
    run: RunInputs,
    workers: int,
    scheduler: str | None,
    dask_local: int | None,
    what: str,
    store: Any = None,
) -> tuple[Any, Any]:
    """The executor of ``--workers`` / ``--scheduler`` / ``--dask-local`` and the workers' cache; prints
    what runs where (and the dashboard link). Started before the result file is created or cut for
    ``--resume`` (a cluster that cannot be reached leaves an existing ``--out`` untouched and no new
    file behind); ``store`` (the ``--out`` store of :func:`open_out`, if any) is closed if it fails."""
    from celltool.evaluate import init_worker
    from celltool.parallel import make_executor, worker_cache_directory

    try:
        executor = make_executor(workers, scheduler, dask_local, initializer=init_worker)
        # on a cluster every worker uses its own machine's cache (never one shared SQLite file)
        cache = dataclasses.replace(
            run.cache, directory=worker_cache_directory(executor, run.cache.directory)
        )
        describe = executor.describe()
        info(
            state,
            f"celltool: {command}: {what}, planner {run.planner_cls.name}, "
            f"{describe.get('workers', workers)} worker(s) ({describe.get('engine', 'local')})",
        )
        link = describe.get("dashboard") or describe.get("dashboard_link")
        if link:
            info(state, f"celltool: {command}: dashboard {link}")
    except BaseException:
        if store is not None:
            store.close()
        raise
    return executor, cache


@contextmanager
def closing_on_error(executor: Any, store: Any) -> Iterator[None]:
    """Close the executor and the ``--out`` store (if any) when the block raises (creating or resuming
    the result file), then re-raise."""
    try:
        yield
    except BaseException:
        executor.close()
        if store is not None:
            store.close()
        raise


def eliminate_command(
    ctx: typer.Context,
    scene_file: Path | None = OPT["scene_file"],
    scenario: str | None = OPT["scenario"],
    seed: int | None = OPT["seed"],
    boxes: int | None = OPT["boxes"],
    modules: Path | None = OPT["modules"],
    max_modules: int = OPT["max_modules"],
    max_motors: int = OPT["max_motors"],
    min_motors: int = OPT["min_motors"],
    sample: int | None = typer.Option(None, "--sample", help="A uniform sample of N compositions."),
    range_: str | None = OPT["range_"],
    planner: str = OPT["planner"],
    option: list[str] | None = OPT["option"],
    criteria: str | None = OPT["criteria"],
    top: int = typer.Option(10, "--top", help="K: keep the K best compositions with their plans."),
    exhaustive: bool = typer.Option(False, "--exhaustive", help="Plan every survivor (no bound pruning)."),
    consistency_top: int = typer.Option(0, "--consistency-top", help="Re-plan the N best (with --repeats)."),
    repeats: int = typer.Option(0, "--repeats", help="M: re-plans per composition for the consistency."),
    block: int = typer.Option(500, "--block", help="Compositions per screening job (and per resume step)."),
    workers: int = OPT["workers"],
    scheduler: str | None = OPT["scheduler"],
    dask_local: int | None = OPT["dask_local"],
    out: Path | None = OPT["out"],
    resume: bool = OPT["resume"],
    force: bool = OPT["force"],
    json_output: bool = OPT["json_output"],
) -> None:
    """Find the time-optimal composition for a cell by hierarchical elimination."""
    from celltool.api import parse_options
    from celltool.elimination.store import EliminationStore
    from celltool.evaluate import evaluate
    from celltool.hashing import derive_rng
    from celltool.optimize import OptimizerContext

    state = get_state(ctx)
    pm = get_pm(state)
    argv = ["celltool", *sys.argv[1:]]
    check_out(out, resume, force, (scene_file, modules))
    check_scheduler(scheduler, dask_local)
    if consistency_top and not repeats:
        raise UsageError(
            f"--consistency-top {consistency_top} needs --repeats M (M >= 2 re-plans per composition)"
        )
    if repeats and not consistency_top:
        raise UsageError(f"--repeats {repeats} needs --consistency-top N (the N best are re-planned)")
    run = resolve_run(
        state,
        pm,
        command="eliminate",
        scene_file=scene_file,
        scenario=scenario,
        seed=seed,
        boxes=boxes,
        modules=modules,
        max_modules=max_modules,
        max_motors=max_motors,
        min_motors=min_motors,
        range_=range_,
        sample=sample,
        planner=planner,
        option=option,
        criteria=criteria,
        default_range=True,
    )
    scene, user_seed, total, rng_range, chain = run.scene, run.seed, run.total, run.range, run.chain
    boxes, lib_path, planner_cls, overrides, p_opts = (
        run.boxes,
        run.lib_path,
        run.planner_cls,
        run.overrides,
        run.planner_options,
    )
    crit_opts: dict[str, dict[str, Any]] = {}
    if "motors" in chain:
        crit_opts["motors"] = {"min_motors": min_motors}
    opt_cls: Any = pm.get_optimizer(OPTIMIZER)
    opt = parse_options(
        opt_cls.Options,
        {
            "criteria": chain,
            "criterion_options": crit_opts,
            "top": top,
            "exhaustive": exhaustive,
            "block": block,
            "range": rng_range,
            "sample": sample,
            "consistency_top": consistency_top,
            "repeats": repeats,
        },
        component=OPTIMIZER,
    )
    chain_desc = describe_chain(pm, run, crit_opts, {"exhaustive": exhaustive, "top_k": top})
    request = {
        "command": "eliminate",
        "scene": run.scene_spec,
        "scene_key": scene.key,
        "seed": user_seed,
        "boxes": boxes,
        "modules": lib_path,
        "max_modules": max_modules,
        "max_motors": max_motors,
        "min_motors": min_motors,
        "range": list(rng_range) if rng_range else None,
        "sample": sample,
        "planner": planner,
        "planner_overrides": overrides,
        "criteria": chain,
        "top": top,
        "exhaustive": exhaustive,
        "block": block,
        "consistency_top": consistency_top,
        "repeats": repeats,
        # a criterion, the bound or the planner whose results changed must not continue an old run
        "versions": {d["name"]: d["version"] for d in chain_desc} | {OPTIMIZER: opt_cls.version},
    }
    store = open_out(EliminationStore, out, resume, request)
    done = None
    n_items = sample if sample is not None else (rng_range[1] - rng_range[0] if rng_range else total)
    # the executor first: a cluster that cannot be reached leaves an existing --out untouched (--force
    # or --resume) and no new file behind
    executor, cache = start_executor(
        state, "eliminate", run, workers, scheduler, dask_local, f"{n_items} of {total} compositions", store
    )
    with closing_on_error(executor, store):
        if store is not None and resume:
            done = store.resume()  # cuts what came after the last commit: only once connected
            if done.complete:
                info(state, f"celltool: eliminate: {out} is complete; nothing to resume (it is not changed)")
        elif store is not None:
            provenance = pm.provenance() if hasattr(pm, "provenance") else []
            store.create(
                command=argv,
                request=request,
                plugins=provenance,
                scene=scene.to_dict(),
                space=space_record(run, sample),
                attrs={
                    "planner": planner,
                    "planner_version": planner_cls.version,
                    "planner_overrides": overrides,
                    "chain": chain_desc,
                    "top_k": top,
                    "exhaustive": exhaustive,
                    "seed": user_seed,
                },
                n_criteria=len(chain) + 1,
                text_width=run.space.text_width(),
                overwrite=force,
            )
    context = OptimizerContext(
        seed=user_seed,
        planner=planner,
        planner_version=planner_cls.version,
        planner_options=p_opts,
        planner_overrides=overrides,
        cache=cache if cache.enabled else None,
        library=lib_path,
        pm=pm,
        resume=done,
        sink=None if done is not None and done.complete else store,
    )
    t0 = time.process_time()
    try:
        # progress goes to stderr, so it shows with --json (stdout) too
        with LiveFunnel(state.show_progress) as live:
            context.progress = live
            result = opt_cls().optimize(
                run.space,
                scene,
                evaluate,
                opt,
                executor=executor,
                rng=derive_rng(user_seed, "elimination", "sample"),
                context=context,
            )
    except BaseException as exc:
        if store is not None:
            store.close()  # the file stays as committed: --resume continues it
        if out is None or not isinstance(exc, KeyboardInterrupt):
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
            consistency=result.consistency,
            records=[e.record for e in result.top if e.record is not None],
            status=result.status,
        )
    total_cpu = sum(s.cpu_s for s in result.funnel) or (time.process_time() - t0)
    if json_output:
        obj = result.as_dict()
        obj.update(
            planner=planner,
            planner_overrides=overrides,
            out=None if out is None else str(out),
            space={"count": total, "range": list(rng_range) if rng_range else None, "sample": sample},
        )
        echo_json(obj)
    else:
        _final_table(result, planner, total_cpu)
    if out is not None:
        info(state, f"celltool: report: celltool report {out} -o report.html")
    n_crit_errors = int(result.counts.get("criteria_errors", 0))
    if n_crit_errors:
        stages = ", ".join(f"{st.stage} {st.errors}" for st in result.funnel[:-2] if st.errors)
        info(
            state,
            f"celltool: warning: {n_crit_errors} compositions were rejected because a criterion raised "
            f"({stages}; their reason starts with 'error in')",
        )
    n_errors = int(result.counts.get("errors", 0))
    if n_errors:
        first = "; ".join(result.errors_first)
        raise CelltoolError(
            f"{n_errors} of {result.counts['planned']} plans raised (counted as errors, not 'no "
            f"solution'; every result is written): {first}",
            exit_code=ExitCode.PLAN_ERROR,
        )
    if result.status != "ok":
        raise CelltoolError(result.message, exit_code=ExitCode.NO_SOLUTION)


def _library_key(library: Any) -> str:
    from celltool.hashing import content_hash

    return content_hash([m.data for m in library])


def register(app: typer.Typer) -> None:
    """Add ``celltool eliminate`` to the application."""
    app.command("eliminate")(eliminate_command)

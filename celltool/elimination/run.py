"""The hierarchical elimination: screening (criteria), branch and bound, planning, top K, consistency.

:func:`eliminate` is the body of the ``hierarchical-elimination`` optimizer (see docs/elimination.md). A
run is three phases around one :class:`celltool.elimination.store.ResumeState`, what the result file
holds so far; a fresh run starts from the empty state, so a run and its resume are one code path:

1. **Screening** (:func:`screen`). The part of the design space asked for (a rank range, or a uniform
   sample of ranks) is cut into blocks of consecutive ranks; each block not yet committed is one executor
   job (:func:`celltool.elimination.chain.screen_block`): the module-data criteria vectorised over the
   block, the model criteria one composition at a time, and the exact sequence lower bound LB_seq of each
   survivor. Blocks complete in any order; they are committed in block order, so the file and the funnel
   do not depend on the worker count.
2. **Bound and plan** (:func:`bound_and_plan`). Speculative branch and bound over the survivors in
   ascending (LB_seq, rank) order. The *reference* is sequential: survivor i is pruned when its bound
   exceeds the k-th best cost of the survivors before it by more than ``BOUND_SLACK`` (then so is every
   later one, their bounds being larger), else it is planned. Up to ``window`` (the worker count) plans
   are in flight at once, started in that order as long as no finished result proves the next survivor
   prunable; a plan is *decided* (committed as a planned row, in order) only when every survivor before
   it is decided and the reference does not prune it. The decisions use only the results of earlier
   survivors, which do not depend on when plans finish, so the rows are the reference's for any window,
   worker count or engine; a speculative plan of a survivor the reference prunes is discarded (counted in
   ``plans_wasted``) and the survivor recorded as pruned.
3. **Top K and consistency** (:func:`top_and_consistency`). The K best are planned again with their
   trajectories (served from the cache when it is on; the plan is deterministic in its seed either way),
   and the N best are re-planned M times with seeds ``plan_seed(user seed, scene key, composition,
   planner, "repeat", r)``. A complete file is only read back.
"""

from __future__ import annotations

import bisect
import math
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from celltool.elimination.chain import ScreenJob, ScreenResult, screen_block
from celltool.elimination.store import (
    ERROR_PREFIX,
    PHASE_BLOCK,
    PHASE_PLAN,
    PHASE_PRUNED,
    PHASE_REPEAT,
    PlanResult,
    ResumeState,
)
from celltool.optimize import Entry, FunnelStage, OptimizationResult, OptimizerContext

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from celltool.evaluate import EvalJob, Outcome
    from celltool.parallel.base import Executor
    from celltool.robot.space import DesignSpace
    from celltool.scene import Scene

#: [s] a survivor is pruned only when LB_seq exceeds the k-th best cost by more than this (float safety)
BOUND_SLACK = 1e-6
#: the largest design space an elimination takes: its ranks are int64 columns of the result file
MAX_SPACE = 2**63 - 1
#: distinct planner error messages kept for the summary line and ``errors_first``
FIRST_ERRORS = 5
#: how the reason of a composition rejected by a criterion that raised begins (celltool.elimination.chain)
CRITERION_ERROR = "error in "


def check_space_size(total: int) -> None:
    """Refuse a design space whose ranks a result file cannot hold (more than :data:`MAX_SPACE`).

    Raises:
        UsageError: the space is larger (e.g. ``--max-modules 30``).
    """
    if total > MAX_SPACE:
        from celltool.errors import UsageError

        raise UsageError(
            f"the design space holds {total} compositions, more than the 2^63 - 1 = {MAX_SPACE} ranks an "
            "elimination result file can hold (int64): lower --max-modules"
        )


@dataclass(frozen=True)
class Survivor:
    """A composition that passed every criterion, waiting for the bound and the planner."""

    rank: int
    composition: str
    n_motors: int
    lower_bound: float
    cpu_s: float
    seed: int

    @property
    def order(self) -> tuple[float, int]:
        """The planning order: ascending (LB_seq, rank); no bound (nan) first."""
        lb = self.lower_bound
        return (-math.inf if math.isnan(lb) else lb, self.rank)


def sample_ranks(total: int, n: int, rng: np.random.Generator) -> list[int]:
    """``n`` distinct ranks drawn uniformly from ``[0, total)``, sorted (``total`` <= :data:`MAX_SPACE`)."""
    if not 0 <= n <= total:
        from celltool.errors import UsageError

        raise UsageError(f"cannot sample {n} compositions from a space of {total}")
    check_space_size(total)
    seen: set[int] = set()
    while len(seen) < n:
        for i in rng.integers(0, total, size=n - len(seen), dtype=np.int64).tolist():
            seen.add(int(i))
            if len(seen) == n:
                break
    return sorted(seen)


def stage_names(chain: list[str], planner: str) -> list[str]:
    """The funnel's stages: the criteria, then ``bound``, then ``plan:<planner>``."""
    return [*chain, "bound", f"plan:{planner}"]


def _rows(n: int) -> dict[str, Any]:
    return {
        "rank": np.zeros(n, dtype=np.int64),
        "composition": [""] * n,
        "n_motors": np.zeros(n, dtype=np.int8),
        "stage": np.zeros(n, dtype=np.int16),
        "passed": np.zeros(n, dtype=bool),
        "pruned": np.zeros(n, dtype=bool),
        "reason": [""] * n,
        "lower_bound": np.full(n, math.nan),
        "cost": np.full(n, math.nan),
        "cpu_s": np.zeros(n),
        "seed": np.full(n, -1, dtype=np.int64),
        "t_start": np.full(n, math.nan),
        "t_end": np.full(n, math.nan),
    }


def _block_rows(res: ScreenResult) -> tuple[dict[str, Any], dict[str, Any]]:
    """Rows of a block's rejected compositions, and its survivors."""
    surv = res.stage == len(res.stage_cpu)
    rej = np.flatnonzero(~surv)
    rows = _rows(len(rej))
    rows["rank"][:] = res.rank[rej]
    rows["composition"] = [res.composition[i] for i in rej]
    rows["n_motors"][:] = res.n_motors[rej]
    rows["stage"][:] = res.stage[rej]
    rows["reason"] = [res.reason[i] for i in rej]
    rows["cpu_s"][:] = res.cpu_s[rej]
    s = np.flatnonzero(surv)
    survivors = {
        "rank": res.rank[s],
        "composition": [res.composition[i] for i in s],
        "n_motors": res.n_motors[s],
        "lower_bound": res.lower_bound[s],
        "cpu_s": res.cpu_s[s],
        "seed": res.seed[s],
    }
    return rows, survivors


def _survivors(columns: dict[str, Any]) -> list[Survivor]:
    return [
        Survivor(
            int(columns["rank"][i]),
            str(columns["composition"][i]),
            int(columns["n_motors"][i]),
            float(columns["lower_bound"][i]),
            float(columns["cpu_s"][i]),
            int(columns["seed"][i]),
        )
        for i in range(len(columns.get("rank", [])))
    ]


class Committer:
    """Hands the commits to the result sink in order, from one background thread.

    The run goes on while the file is written: a plan's slot is refilled at once when its result comes
    back, not after the file was opened, appended and closed (which takes 0.05-0.3 s on a loaded machine
    and would idle a worker each time). :meth:`drain` waits for every commit handed over so far and
    raises the sink's error, if any; the phases drain before they hand on.
    """

    def __init__(self, sink: Any) -> None:
        self.sink = sink
        self._queue: queue.Queue[Any] = queue.Queue()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def commit(self, phase: int, index: int, **data: Any) -> None:
        """Queue one commit (the sink's ``commit(phase, index, **data)``)."""
        if self.sink is None:
            return
        self._raise()
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="celltool-commits", daemon=True)
            self._thread.start()
        self._queue.put((phase, index, data))

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self._error is None:  # after a failure nothing more is written
                    self.sink.commit(item[0], item[1], **item[2])
            except BaseException as exc:  # handed to the run's thread by drain()
                self._error = exc
            finally:
                self._queue.task_done()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def drain(self) -> None:
        """Wait until every queued commit is written; raise the sink's error, if one failed."""
        if self._thread is not None:
            self._queue.join()
        self._raise()

    def close(self) -> None:
        """Write what is queued and stop the thread (idempotent; errors are left to :meth:`drain`)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._queue.put(None)
            thread.join()


@dataclass
class Run:
    """The fixed inputs of one elimination run, and the helpers its phases share."""

    space: DesignSpace
    scene: Scene
    evaluate: Callable[[EvalJob], Outcome]
    options: Any
    executor: Executor
    context: OptimizerContext
    chain: tuple[tuple[str, dict[str, Any]], ...]
    names: list[str]
    total: int
    lo: int
    hi: int
    ranks: list[int]
    committer: Committer
    t0: float = field(default_factory=time.perf_counter)

    @property
    def n_crit(self) -> int:
        return len(self.chain)

    @property
    def bound_stage(self) -> int:
        return self.n_crit

    @property
    def plan_stage(self) -> int:
        return self.n_crit + 1

    @property
    def sampled(self) -> bool:
        return self.options.sample is not None

    @property
    def n_items(self) -> int:
        return len(self.ranks) if self.sampled else self.hi - self.lo

    @property
    def block(self) -> int:
        return int(self.options.block)

    @property
    def n_blocks(self) -> int:
        return (self.n_items + self.block - 1) // self.block

    @property
    def top_k(self) -> int:
        return int(self.options.top)

    def elapsed(self) -> float:
        """Wall-clock seconds since the run started."""
        return time.perf_counter() - self.t0

    def commit(self, phase: int, index: int, **data: Any) -> None:
        """Hand one commit to the result sink (in order, written in the background)."""
        self.committer.commit(phase, index, **data)

    def screen_job(self, b: int) -> ScreenJob:
        if self.sampled:  # block b of the sampled ranks
            part, explicit = tuple(self.ranks[b * self.block : (b + 1) * self.block]), True
        else:  # block b of the rank range, as (first, end)
            a = self.lo + b * self.block
            part, explicit = (a, min(a + self.block, self.hi)), False
        cache = self.context.cache
        cache_dict = None
        if cache is not None:
            cache_dict = {"directory": cache.directory, "enabled": cache.enabled, "refresh": cache.refresh}
        return ScreenJob(
            b,
            part,
            explicit,
            {
                "library": self.context.library,
                "max_modules": self.space.max_modules,
                "max_motors": self.space.max_motors,
                "min_motors": self.space.min_motors,
            },
            self.scene.to_dict(),
            self.chain,
            self.context.planner,
            self.context.planner_options.model_dump(mode="python"),
            self.context.seed,
            cache_dict,
        )

    def eval_job(self, s: Survivor, seed: int, keep: bool, tag: Any) -> EvalJob:
        from celltool.evaluate import EvalJob, RobotSpec

        return EvalJob(
            robot=RobotSpec(composition=s.composition, modules=self.context.library),
            scene=self.scene.to_dict(),
            planner=self.context.planner,
            options=self.context.planner_options,
            seed=int(seed),
            cache=self.context.cache,
            keep_trajectory=keep,
            lower_bound=False,
            tag=tag,
        )


def _setup(
    space: DesignSpace,
    scene: Scene,
    evaluate: Callable[[EvalJob], Outcome],
    options: Any,
    executor: Executor,
    rng: np.random.Generator,
    context: OptimizerContext,
) -> Run:
    from celltool.elimination.registry import criterion_class
    from celltool.errors import UsageError

    chain_names = list(options.criteria)
    for name in chain_names:
        criterion_class(name, context.pm)  # unknown names fail before any work
    total = space.count()
    check_space_size(total)
    ranks: list[int] = []
    if options.sample is not None:
        ranks = sample_ranks(total, int(options.sample), rng)
        lo, hi = 0, total
    else:
        lo, hi = options.range if options.range is not None else (0, total)
        if not (0 <= lo < hi <= total):
            raise UsageError(f"--range {lo}:{hi} is outside the design space [0, {total})")
    return Run(
        space=space,
        scene=scene,
        evaluate=evaluate,
        options=options,
        executor=executor,
        context=context,
        chain=tuple((name, dict(options.criterion_options.get(name, {}))) for name in chain_names),
        names=stage_names(chain_names, context.planner),
        total=total,
        lo=lo,
        hi=hi,
        ranks=ranks,
        committer=Committer(context.sink),
    )


# ---------------------------------------------------------------------------------------- 1. screening


@dataclass
class Screening:
    """What the screening phase hands on: the survivors, the compositions that reached each criterion
    (and, last, survived them all), the CPU time per criterion and of the bounds, and the compositions
    each criterion rejected because it raised (``error in <name>: ...``)."""

    survivors: list[Survivor]
    reached: np.ndarray
    stage_cpu: np.ndarray
    stage_errors: np.ndarray


def screen(run: Run, state: ResumeState) -> Screening:
    """Phase 1: screen the blocks the state lacks, commit them in block order."""
    n_crit = run.n_crit
    stage_cpu = np.zeros(n_crit + 1)
    if state.stage_cpu is not None and state.stage_cpu.size:
        stage_cpu += state.stage_cpu.sum(axis=0)
    reached = np.zeros(n_crit + 1, dtype=np.int64)
    stage_errors = np.zeros(n_crit, dtype=np.int64)
    if state.stage_errors is not None and len(state.stage_errors) == n_crit:
        stage_errors += state.stage_errors
    survivors = _survivors(state.survivors)
    if len(state.rows.get("rank", [])):
        st = state.rows["stage"][state.rows["stage"] < n_crit]
        for k in range(n_crit + 1):
            reached[k] += int(np.count_nonzero(st >= k))
    reached += len(survivors)
    seen = int(sum(min(run.block, run.n_items - b * run.block) for b in state.blocks))
    todo = [b for b in range(run.n_blocks) if b not in state.blocks]

    def event(**extra: Any) -> dict[str, Any]:
        return {
            "phase": "screen",
            "seen": seen,
            "total": run.n_items,
            "reached": reached.tolist(),
            "stages": run.names,
            "elapsed": run.elapsed(),
            **extra,
        }

    run.context.emit(event())
    pending: dict[int, ScreenResult] = {}
    pos = 0

    def jobs() -> Iterator[ScreenJob]:
        for b in todo:
            yield run.screen_job(b)

    for _, res in run.executor.imap(screen_block, jobs(), window=run.options.window or None):
        pending[res.block] = res
        while pos < len(todo) and todo[pos] in pending:
            r = pending.pop(todo[pos])
            pos += 1
            rows, surv = _block_rows(r)
            cpu_row = [*r.stage_cpu, r.bound_cpu]
            errors = np.zeros(n_crit, dtype=np.int64)
            for st, reason in zip(rows["stage"].tolist(), rows["reason"], strict=True):
                if reason.startswith(CRITERION_ERROR):
                    errors[st] += 1
            run.commit(
                PHASE_BLOCK,
                r.block,
                rows=rows,
                survivors=surv,
                stage_cpu=cpu_row,
                stage_errors=errors.tolist(),
            )
            stage_errors += errors
            stage_cpu += np.asarray(cpu_row)
            for k in range(n_crit + 1):
                reached[k] += int(np.count_nonzero(r.stage >= k))
            survivors.extend(_survivors(surv))
            seen += len(r.rank)
            run.context.emit(event())
    run.committer.drain()
    run.context.emit(event(final=True))
    survivors.sort(key=lambda s: s.order)
    return Screening(survivors, reached, stage_cpu, stage_errors)


# ---------------------------------------------------------------------------------------- 2. bound and plan


@dataclass
class Planning:
    """What the bound-and-plan phase decided.

    Attributes:
        planned: rank -> result of every planned survivor, in (LB_seq, rank) order.
        pruned: the survivors pruned by the bound, in that order.
        wasted: speculative plans of this process whose survivors the bound pruned (discarded).
        occupancy: mean plans in flight over this process's planning phase / workers (nan: none).
        window: the plans in flight at most.
    """

    planned: dict[int, PlanResult]
    pruned: list[Survivor]
    wasted: int = 0
    occupancy: float = math.nan
    window: int = 1


def _kth(costs: list[float], k: int) -> float:
    """The k-th best of the sorted finite ``costs`` (inf while there are fewer)."""
    return costs[k - 1] if len(costs) >= k else math.inf


def _occupancy(intervals: list[tuple[float, float]], start: float, end: float, workers: int) -> float:
    """Mean number of the ``intervals`` open over ``[start, end]``, divided by ``workers``."""
    span = end - start
    if not intervals or span <= 0:
        return math.nan
    busy = sum(max(0.0, min(b, end) - max(a, start)) for a, b in intervals)
    return busy / (span * max(1, workers))


def bound_and_plan(run: Run, survivors: list[Survivor], state: ResumeState) -> Planning:
    """Phase 2: speculative branch and bound (see the module docstring), committing each decided plan in
    (LB_seq, rank) order and, at the end, the pruned rows."""
    from celltool.errors import ResultFileError

    order = survivors
    n = len(order)
    exhaustive = bool(run.options.exhaustive)
    k = run.top_k
    planned: dict[int, PlanResult] = {}
    decided_costs: list[float] = []  # sorted finite costs of the decided plans
    finished: dict[int, PlanResult] = {}  # position -> result, not yet decided
    committed = list(state.plans)
    if [s.rank for s in order[: len(committed)]] != committed:
        raise ResultFileError(
            "--resume: the planned rows of the result file do not follow the (lower bound, rank) order of "
            "its survivors; it was not written by this version of celltool"
        )
    for s in order[: len(committed)]:
        r = state.plans[s.rank]
        planned[s.rank] = r
        if math.isfinite(r.cost):
            bisect.insort(decided_costs, r.cost)
    p = len(committed)  # the first survivor not decided
    # sorted finite costs of every finished plan, decided or speculative (the resumed ones included)
    all_costs = list(decided_costs)

    def prunable(pos: int, costs: list[float]) -> bool:
        lb = order[pos].lower_bound
        return not exhaustive and not math.isnan(lb) and lb - BOUND_SLACK > _kth(costs, k)

    def commit_plan(pos: int, r: PlanResult) -> None:
        s = order[pos]
        rows = _rows(1)
        ok = math.isfinite(r.cost)
        for name, value in (
            ("rank", s.rank),
            ("composition", s.composition),
            ("n_motors", s.n_motors),
            ("stage", run.plan_stage),
            ("passed", ok),
            ("reason", r.reason),
            ("lower_bound", s.lower_bound),
            ("cost", r.cost),
            ("cpu_s", r.cpu_s),
            ("seed", s.seed),
            ("t_start", r.t_start),
            ("t_end", r.t_end),
        ):
            rows[name][0] = value
        run.commit(PHASE_PLAN, pos, rows=rows)

    def advance() -> bool:
        """Decide and commit what the results allow, in order; True when the planning is over."""
        nonlocal p
        while p < n:
            if prunable(p, decided_costs):
                return True
            r = finished.pop(p, None)
            if r is None:
                return False
            commit_plan(p, r)
            planned[order[p].rank] = r
            if math.isfinite(r.cost):
                bisect.insort(decided_costs, r.cost)
            p += 1
        return True

    window = int(run.options.plan_window or max(1, int(run.executor.workers)))
    submitted: dict[int, float] = {}  # position -> wall-clock time its plan was started
    received: set[int] = set()
    intervals: list[tuple[float, float]] = []  # (start, end) of every plan of this process
    nxt = p

    def event() -> dict[str, Any]:
        return {
            "phase": "plan",
            "planned": len(planned),
            "in_flight": len(submitted) - len(received),
            "survivors": n,
            "best": decided_costs[0] if decided_costs else math.inf,
            "elapsed": run.elapsed(),
        }

    start = run.elapsed()
    end = start
    if not advance():
        run.context.emit(event())

        def jobs() -> Iterator[EvalJob]:
            nonlocal nxt
            while nxt < n and not prunable(nxt, all_costs):
                pos, nxt = nxt, nxt + 1
                submitted[pos] = run.elapsed()
                s = order[pos]
                yield run.eval_job(s, s.seed, False, pos)

        stream = run.executor.imap(run.evaluate, jobs(), window=window)
        try:
            for _, out in stream:
                pos = int(out.tag)
                t_end = run.elapsed()
                received.add(pos)
                intervals.append((submitted[pos], t_end))
                ok = out.status == "ok" and math.isfinite(out.cost)
                reason = "" if ok else (out.message or out.status)
                if out.status == "error":
                    reason = f"{ERROR_PREFIX}{out.message}"
                r = PlanResult(
                    out.cost if ok else math.inf, order[pos].cpu_s + out.cpu_s, reason, submitted[pos], t_end
                )
                finished[pos] = r
                if ok:
                    bisect.insort(all_costs, r.cost)
                done = advance()
                run.context.emit(event())
                if done:
                    break
        finally:
            close = getattr(stream, "close", None)
            if close is not None:
                close()  # speculative plans still in flight are not needed: cancel them
        end = run.elapsed()
        # plans abandoned in flight (speculative ones the bound pruned meanwhile) end with the phase
        intervals.extend((t, end) for pos, t in submitted.items() if pos not in received)
    if p < n and not prunable(p, decided_costs):  # pragma: no cover - the loop decides every survivor
        raise AssertionError("branch and bound ended with undecided survivors")
    pruned = order[p:]
    if not state.pruned_written:
        rows = _rows(len(pruned))
        for i, s in enumerate(pruned):
            rows["rank"][i] = s.rank
            rows["composition"][i] = s.composition
            rows["n_motors"][i] = s.n_motors
            rows["stage"][i] = run.bound_stage
            rows["pruned"][i] = True
            rows["reason"][i] = f"lower bound {s.lower_bound:.4f} s exceeds the {k}-th best cost"
            rows["lower_bound"][i] = s.lower_bound
            rows["cpu_s"][i] = s.cpu_s
        run.commit(PHASE_PRUNED, 0, rows=rows)
    run.committer.drain()
    wasted = sum(1 for pos in submitted if pos >= p)
    workers = max(1, int(run.executor.workers))
    return Planning(planned, pruned, wasted, _occupancy(intervals, start, end, workers), window)


# ---------------------------------------------------------------------------------------- 3. top K


def top_and_consistency(
    run: Run, survivors: list[Survivor], planning: Planning, state: ResumeState
) -> tuple[list[Entry], list[dict[str, Any]], float]:
    """Phase 3: the top K (re-planned with their trajectories for the file) and the consistency of the N
    best. A complete state is only read: its plans and consistency are in the file already."""
    from celltool.evaluate import plan_seed
    from celltool.metrics import consistency as consistency_of

    options, context, executor = run.options, run.context, run.executor
    by_rank = {s.rank: s for s in survivors}
    ranked = sorted((r.cost, rank) for rank, r in planning.planned.items() if math.isfinite(r.cost))
    top = [
        Entry(
            rank,
            by_rank[rank].composition,
            c,
            by_rank[rank].lower_bound,
            by_rank[rank].seed,
            by_rank[rank].n_motors,
        )
        for c, rank in ranked[: run.top_k]
    ]
    if state.complete:
        runs = [np.asarray([float(c) for c in item["costs"]]) for item in state.consistency]
        value = consistency_of(runs).value if runs else math.nan
        return top, list(state.consistency), value
    if top and options.keep_plans:
        recs: dict[int, Any] = {}
        jobs = [run.eval_job(by_rank[e.rank], e.seed, True, e.rank) for e in top]
        for _, out in executor.imap(run.evaluate, jobs):
            recs[int(out.tag)] = out
        for i, e in enumerate(top):
            rec = recs[e.rank].record
            if rec is not None:
                rec.stats = {
                    **dict(rec.stats or {}),
                    "elimination": {
                        "top_rank": i + 1,
                        "composition": e.composition,
                        "rank": e.rank,
                        "lower_bound": e.lower_bound,
                    },
                }
            e.record = rec
    consistency: list[dict[str, Any]] = []
    value = math.nan
    if options.consistency_top and options.repeats and top:
        chosen = top[: int(options.consistency_top)]
        repeats = int(options.repeats)
        # each re-plan is committed as it finishes (a row of /elimination/repeats), so a resumed run
        # keeps the ones made and plans the rest: the same seeds, so the same numbers
        ranks = {e.rank for e in chosen}
        got = {key: value for key, value in state.repeats.items() if key[0] in ranks}
        jobs = [
            run.eval_job(
                by_rank[e.rank],
                plan_seed(context.seed, run.scene.key, e.composition, context.planner, "repeat", rep),
                False,
                [e.rank, rep],
            )
            for e in chosen
            for rep in range(repeats)
            if (e.rank, rep) not in got
        ]
        done = len(state.repeats)
        for _, out in executor.imap(run.evaluate, jobs):
            key = (int(out.tag[0]), int(out.tag[1]))
            item = {
                "cost": float(out.cost) if out.status == "ok" else math.inf,
                "seed": int(out.seed),
                "cpu_s": float(out.cpu_s),
            }
            got[key] = item
            run.commit(
                PHASE_REPEAT,
                done,
                repeats={
                    "rank": [key[0]],
                    "rep": [key[1]],
                    "cost": [item["cost"]],
                    "seed": [item["seed"]],
                    "cpu_s": [item["cpu_s"]],
                },
            )
            done += 1
        run.committer.drain()
        runs = []
        for e in chosen:
            outs = [got[(e.rank, r)] for r in range(repeats)]
            costs = [float(o["cost"]) for o in outs]
            runs.append(np.asarray(costs))
            consistency.append(
                {
                    "composition": e.composition,
                    "rank": e.rank,
                    "costs": costs,
                    "seeds": [int(o["seed"]) for o in outs],
                    "cpu_s": [float(o["cpu_s"]) for o in outs],
                    "value": consistency_of([np.asarray(costs)]).value,
                }
            )
        value = consistency_of(runs).value
    return top, consistency, value


def eliminate(
    space: DesignSpace,
    scene: Scene,
    evaluate: Callable[[EvalJob], Outcome],
    options: Any,
    *,
    executor: Executor,
    rng: np.random.Generator,
    context: OptimizerContext,
) -> OptimizationResult:
    """Run the hierarchical elimination (see the module docstring); ``options`` are the optimizer's.

    ``context.resume`` is the :class:`ResumeState` of the result file (None: a fresh run, the empty
    state); ``context.sink`` receives every commit (None: nothing is written).
    """
    run = _setup(space, scene, evaluate, options, executor, rng, context)
    state = context.resume if context.resume is not None else ResumeState()
    try:
        screening = screen(run, state)
        planning = bound_and_plan(run, screening.survivors, state)
    finally:
        run.committer.close()  # also after an interrupt: what was handed over is written
    top, consistency, consistency_value = top_and_consistency(run, screening.survivors, planning, state)
    return _result(run, state, screening, planning, top, consistency, consistency_value)


def _result(
    run: Run,
    state: ResumeState,
    screening: Screening,
    planning: Planning,
    top: list[Entry],
    consistency: list[dict[str, Any]],
    consistency_value: float,
) -> OptimizationResult:
    n_in = run.n_items
    chain_names = [name for name, _ in run.chain]
    if not run.sampled and (run.lo, run.hi) == (0, run.total) and chain_names and chain_names[0] == "motors":
        from celltool.robot import DesignSpace

        space = run.space
        n_in = DesignSpace(space.library, max_modules=space.max_modules, max_motors=space.max_motors).count()
    by_rank = {s.rank: s for s in screening.survivors}
    planned = planning.planned
    plan_cpu = sum(r.cpu_s - by_rank[rank].cpu_s for rank, r in planned.items())
    errors = [r.reason[len(ERROR_PREFIX) :] for r in planned.values() if r.error]
    passed = sum(1 for r in planned.values() if math.isfinite(r.cost))
    funnel = [
        FunnelStage(
            run.names[s],
            n_in if s == 0 else int(screening.reached[s]),
            int(screening.reached[s + 1]),
            float(screening.stage_cpu[s]),
            int(screening.stage_errors[s]),
        )
        for s in range(run.n_crit)
    ]
    funnel.append(
        FunnelStage(
            run.names[run.n_crit],
            len(screening.survivors),
            len(planned),
            float(screening.stage_cpu[run.n_crit]),
        )
    )
    funnel.append(FunnelStage(run.names[run.n_crit + 1], len(planned), passed, float(plan_cpu), len(errors)))
    if top:
        status, message = "ok", f"best: {top[0].composition} in {top[0].cost:.3f} s"
    else:
        status = "empty"
        stage = next((i for i, fs in enumerate(funnel) if fs.n_out == 0), None)
        message = (
            "no composition passed"
            if stage is None  # pragma: no cover - a finite cost always lands in the top
            else f"no composition passed stage {stage + 1} ({funnel[stage].stage})"
        )
    return OptimizationResult(
        status=status,
        best=top[0] if top else None,
        top=top,
        funnel=funnel,
        counts={
            "evaluated": run.n_items,
            "planned": len(planned),
            "pruned_by_bound": len(planning.pruned),
            "survivors": len(screening.survivors),
            "passed": passed,
            "errors": len(errors),
            "criteria_errors": int(screening.stage_errors.sum()),
            "blocks": run.n_blocks,
            "blocks_resumed": len(state.blocks),
            "plans_resumed": len(state.plans),
            "repeats_resumed": len(state.repeats),
            "plans_wasted": planning.wasted,
            "plan_window": planning.window,
        },
        consistency=consistency,
        consistency_value=consistency_value,
        message=message,
        errors_first=list(dict.fromkeys(errors))[:FIRST_ERRORS],
        stats={"plan_occupancy": float(planning.occupancy)},
    )

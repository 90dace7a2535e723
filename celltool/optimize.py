"""The optimizer contract: what a high-level optimizer gets (:class:`OptimizerContext`) and returns
(:class:`OptimizationResult`).

``celltool.api.Optimizer.optimize(space, scene, evaluate, options, *, executor, rng, context)`` receives
the design space, the scene, the evaluation service (``celltool.evaluate.evaluate``: one
``EvalJob`` -> one ``Outcome``), its own validated options, an executor
(:func:`celltool.parallel.make_executor`), a generator derived from the user's seed and this context.
Plans inside an optimization take their seed from :func:`celltool.evaluate.plan_seed` (user seed, scene
key, composition text, planner name), so every plan is reproducible on its own with ``celltool plan``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from celltool.elimination.store import (
    COLUMNS,
    ERROR_PREFIX,
    OPTIONAL_COLUMNS,
    EliminationStore,
    read_columns,
)
from celltool.errors import ResultFileError
from celltool.hashing import canonical_json

if TYPE_CHECKING:  # pragma: no cover
    from celltool.api import Options
    from celltool.evaluate import CacheSpec, EvalJob, Outcome
    from celltool.parallel.base import Executor
    from celltool.robot.space import DesignSpace
    from celltool.scene import Scene


class ResultSink(Protocol):
    """Where an optimizer writes what it finished (a result file): ``commit`` appends rows durably."""

    def commit(
        self,
        phase: int,
        index: int,
        rows: Mapping[str, Any] | None = None,
        survivors: Mapping[str, Any] | None = None,
        stage_cpu: Any = None,
        stage_errors: Any = None,
    ) -> None: ...


@dataclass
class OptimizerContext:
    """The run-level inputs of an optimizer.

    Attributes:
        seed: the user's seed.
        planner: the motion-level planner's name; planner_version: its version.
        planner_options: its validated options (the defaults with ``planner_overrides`` applied).
        planner_overrides: the ``-o KEY=VALUE`` values given, as a mapping (for result files).
        cache: how the workers reach the cache (None: no cache).
        library: the module library path of the design space (None: the shipped one).
        pm: the plugin manager.
        progress: called with one JSON-able event dict at every step (None: silent).
        resume: what a previous run committed (an optimizer-specific object), or None for a fresh run.
        sink: where finished results go, or None.
    """

    seed: int
    planner: str
    planner_version: str
    planner_options: Options
    planner_overrides: dict[str, Any] = field(default_factory=dict)
    cache: CacheSpec | None = None
    library: str | None = None
    pm: Any = None
    progress: Callable[[dict[str, Any]], None] | None = None
    resume: Any = None
    sink: ResultSink | None = None

    def emit(self, event: dict[str, Any]) -> None:
        """Pass ``event`` to the progress callback, if any."""
        if self.progress is not None:
            self.progress(event)


@dataclass
class Entry:
    """One composition in an optimizer's result."""

    rank: int
    composition: str
    cost: float
    lower_bound: float
    seed: int
    n_motors: int = 0
    record: Any = None  # a celltool.results.PlanRecord with the trajectory, for the best ones

    def as_dict(self) -> dict[str, Any]:
        return {
            "rank": int(self.rank),
            "composition": self.composition,
            "cost": _num(self.cost),
            "lower_bound": _num(self.lower_bound),
            "seed": int(self.seed),
            "n_motors": int(self.n_motors),
        }


@dataclass
class FunnelStage:
    """One stage of a funnel: compositions in and out, CPU time spent [s], and of those that did not
    pass, how many because the stage raised (``errors``: a planner that raised, never "no solution")."""

    stage: str
    n_in: int
    n_out: int
    cpu_s: float
    errors: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "stage": self.stage,
            "in": int(self.n_in),
            "out": int(self.n_out),
            "cpu_s": float(self.cpu_s),
            "errors": int(self.errors),
        }


@dataclass
class OptimizationResult:
    """What an optimizer returns.

    Attributes:
        status: "ok" (a best composition), "empty" (none passed: ``message`` says which stage emptied
            the funnel) or "interrupted".
        best: the best entry (the first of ``top``), or None.
        top: the best entries, best first (sorted by cost, then rank).
        funnel: the stages in chain order.
        counts: ``evaluated``, ``planned``, ``pruned_by_bound``, ``errors`` (plans that raised) and
            optimizer-specific counts.
        consistency: re-planning results of the best ones (``{"composition", "costs", "seeds", "value"}``).
        message: a one-line summary (why it is empty, when it is).
        errors_first: the first (at most 5) distinct messages of the plans that raised.
        stats: optimizer-specific JSON-able figures of the run (wall-clock ones such as
            ``plan_occupancy`` included: they vary from run to run, the results do not).
        history: sampling optimizers (:func:`run_search`): every proposal's :class:`Trial`, in order.
    """

    status: str
    best: Entry | None
    top: list[Entry]
    funnel: list[FunnelStage]
    counts: dict[str, int]
    consistency: list[dict[str, Any]] = field(default_factory=list)
    consistency_value: float = math.nan
    message: str = ""
    errors_first: list[str] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    history: list[Any] = field(default_factory=list)  # sampling optimizers: every Trial, in proposal order

    def as_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "best": self.best.as_dict() if self.best else None,
            "top": [e.as_dict() for e in self.top],
            "funnel": [s.as_dict() for s in self.funnel],
            **{k: int(v) for k, v in self.counts.items()},
            "consistency": self.consistency,
            "consistency_value": _num(self.consistency_value),
            "message": self.message,
            "errors_first": list(self.errors_first),
            **{k: _num(v) if isinstance(v, float) else v for k, v in self.stats.items()},
        }


def _num(x: float) -> float | str | None:
    """JSON-safe float: nan -> None, inf -> "inf"."""
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


# ---------------------------------------------------------------------------- sampling optimizers
#
# The shared machinery of optimizers that *sample* the design space instead of walking it (the built-in
# ``evolution`` and ``tpe``, and any third-party one): the composition grammar their proposals respect,
# the ask/tell contract of a proposer, and :func:`run_search`, the batch driver that screens proposals
# with the elimination's criteria and lower bound, plans the promising ones within a budget of plans,
# records every proposal in the result file and resumes by replaying the committed batches.

#: The score of a proposal that did not yield a finite cost grows with how early it failed (see
#: :meth:`Trial.score`): planned without a motion, then rejected by the last criterion, ... the first.
PENALTY = 1000.0
#: [s] a survivor is planned only when its LB_seq is below the best cost so far by more than this
SEARCH_BOUND_SLACK = 1e-6
#: the reason of a survivor a proposer with ``select`` did not choose to plan (yet): it stays a candidate
#: for the plans of later batches (see :class:`Proposer`)
DEFERRED = "deferred: not chosen for a plan yet"


@dataclass(frozen=True)
class Trial:
    """What the driver learned about one proposal (one row of ``/optimization/evaluated``).

    Attributes:
        rank: the composition's index in the design space; composition: its text; n_motors.
        batch: the batch that proposed it.
        stage: index of the last stage reached in ``[*criteria, "bound", "plan:<planner>"]``: a criterion
            that rejected it, ``len(criteria)`` for a survivor left unplanned, ``len(criteria) + 1`` planned.
        planned: a plan was made (one unit of the budget).
        passed: planned with a finite cost.
        pruned: a survivor left unplanned for good (its bound cannot beat the best so far, or the budget is
            spent).
        reason: why it failed or was left unplanned ("" when it passed; :data:`DEFERRED` for a survivor
            the proposer's ``select`` left for later).
        lower_bound: LB_seq [s] (nan unless it survived the criteria).
        cost: the plan's cost [s] (nan: not planned; inf: planned, no motion).
        seed: the plan seed (-1 unless it survived the criteria).
        cpu_s: CPU time of its screening and plan [s] (of the plan only, for the second trial of a
            deferred survivor planned in a later batch).
    """

    rank: int
    composition: str
    n_motors: int
    batch: int
    stage: int
    planned: bool
    passed: bool
    pruned: bool
    reason: str
    lower_bound: float
    cost: float
    seed: int
    cpu_s: float

    @property
    def deferred(self) -> bool:
        """A survivor left unplanned for now by the proposer's ``select`` (it may be planned later)."""
        return not self.planned and self.reason == DEFERRED

    def score(self, n_criteria: int) -> float:
        """A number to minimise: the cost when planned with a motion; LB_seq for a survivor left unplanned
        (its cost is at least that); otherwise ``PENALTY`` plus 100 per stage short of a motion, so a
        proposal that got further scores better."""
        if self.passed:
            return float(self.cost)
        if not self.planned and self.stage >= n_criteria and math.isfinite(self.lower_bound):
            return float(self.lower_bound)
        return PENALTY + 100.0 * (n_criteria + 1 - min(self.stage, n_criteria + 1))


class Proposer(Protocol):
    """The ask/tell core of a sampling optimizer, driven by :func:`run_search`.

    ``ask(n, seen)`` returns up to ``n`` distinct ranks of the grammar's subspace that are not in ``seen``
    (every proposal so far, rank -> its latest :class:`Trial`); an empty list ends the search.
    ``tell(trials)`` gets the batch's trials: its proposals in proposal order, then the earlier deferred
    survivors planned in it. A proposer's only randomness is the generator it was built with, and it must
    be a function of what it was told: the driver resumes a run by replaying the committed batches through
    a fresh proposer and checks that it asks for the same compositions.

    Optional, ``select(candidates, budget_left) -> list[rank]``: which survivors to plan now. Without it,
    the driver plans every survivor of a batch whose LB_seq can beat the best cost, in (LB_seq, rank)
    order while the budget lasts. With it, the candidates are every survivor not planned yet whose LB_seq
    can beat the best cost (this batch's and those deferred before; trials of stage ``len(criteria)``, in
    (LB_seq, rank) order); the proposer returns at most ``budget_left`` of them, and the others are
    *deferred* (reason :data:`DEFERRED`): candidates again in later batches, so screening many proposals
    and planning few costs no survivor for good. ``select`` must not change the proposer's state (a
    replay does not call it). When ``ask`` has nothing left, batches without proposals plan what
    ``select`` still chooses.
    """

    def ask(self, n: int, seen: Mapping[int, Trial]) -> list[int]: ...

    def tell(self, trials: Sequence[Trial]) -> None: ...


class CompositionGrammar:
    """The compositions a sampling optimizer may propose: those of a design space, within a rank range.

    Every composition is ``base - interior... - tool`` with fitting connectors, at most ``max_modules``
    modules and ``min_motors`` to ``max_motors`` motors (:func:`celltool.robot.composition.check_modules`
    and the space's bounds); with a range ``[lo, hi)`` its rank must lie in it too. Since the space's order
    is depth-first, a rank range shares a module prefix (:attr:`prefix`), which proposals keep.

    Args:
        space: the design space.
        lo, hi: the rank range (default: the whole space).
    """

    def __init__(self, space: DesignSpace, lo: int = 0, hi: int | None = None) -> None:
        self.space = space
        self.lo = int(lo)
        self.hi = space.count() if hi is None else int(hi)
        if not 0 <= self.lo < self.hi <= space.count():
            raise ValueError(f"rank range {self.lo}:{self.hi} outside [0, {space.count()})")
        lib = space.library
        self.library = lib
        self.interior = [m.id for m in lib.interior()]
        self.tools = [m.id for m in lib.tools()]
        first, last = self.ids(self.lo), self.ids(self.hi - 1)
        n = 0
        while n < min(len(first), len(last)) - 1 and first[n] == last[n]:
            n += 1
        #: the module ids every composition of the range starts with (at least the base when one base)
        self.prefix: tuple[str, ...] = tuple(first[:n])
        self._memo: dict[tuple[str, int, int], bool] = {}

    @property
    def size(self) -> int:
        """The number of compositions in the range."""
        return self.hi - self.lo

    def ids(self, rank: int) -> tuple[str, ...]:
        """The module ids of the composition at ``rank``."""
        return self.space.unrank(int(rank)).ids

    def random_rank(self, rng: np.random.Generator) -> int:
        """A uniform rank of the range."""
        return int(rng.integers(self.lo, self.hi))

    def fits(self, a: str, b: str) -> bool:
        """Whether module ``b`` fits on module ``a`` (output connector on input connector)."""
        return bool(self.library[a].out.fits(self.library[b].inp))

    def choices(self, ids: Sequence[str]) -> list[str]:
        """The modules (interior ones, then tools, in library order) that may follow the chain ``ids``
        (base first, no tool yet) so that some completion is a composition of the space: it fits, and the
        motor and length bounds can still be met (the range is not considered)."""
        used = sum(self.library[m].n_motors for m in ids)
        slots = self.space.max_modules - len(ids)  # modules still allowed, the tool included
        out = []
        for m in [*self.interior, *self.tools] if slots > 1 else self.tools:
            if not self.fits(ids[-1], m):
                continue
            k = used + self.library[m].n_motors
            if m in self.tools:
                if self.space.min_motors <= k <= self.space.max_motors:
                    out.append(m)
            elif k <= self.space.max_motors and self._completes(m, slots - 1, k):
                out.append(m)
        return out

    def _completes(self, module: str, slots: int, used: int) -> bool:
        """Whether a chain ending in interior ``module`` with ``used`` motors can end with a tool within
        ``slots`` more modules and the motor bounds."""
        key = (module, slots, used)
        got = self._memo.get(key)
        if got is None:
            got = False
            for m in self.tools:
                k = used + self.library[m].n_motors
                if self.fits(module, m) and self.space.min_motors <= k <= self.space.max_motors:
                    got = True
                    break
            if not got and slots > 1:
                got = any(
                    self.fits(module, m)
                    and used + self.library[m].n_motors <= self.space.max_motors
                    and self._completes(m, slots - 1, used + self.library[m].n_motors)
                    for m in self.interior
                )
            self._memo[key] = got
        return got

    def rank_of(self, ids: Sequence[str]) -> int | None:
        """The rank of the composition ``ids`` when it is one of the range, else None."""
        from celltool.errors import CompositionError
        from celltool.robot.composition import Composition

        if tuple(ids[: len(self.prefix)]) != self.prefix:
            return None
        try:
            comp = Composition.from_ids(
                list(ids), self.library, max_modules=self.space.max_modules, max_motors=self.space.max_motors
            )
            r = self.space.rank(comp)
        except CompositionError:
            return None
        return r if self.lo <= r < self.hi else None


def search_fields() -> dict[str, Any]:
    """The shared option fields of sampling optimizers, as pydantic field definitions:

    - ``budget``: plans at most (the ``--budget``); ``batch``: proposals per batch (screened and planned
      in parallel; the results do not depend on the worker count);
    - ``max_proposals``: stop after this many proposals (0: 200 per plan of the budget);
    - ``criteria`` / ``criterion_options``: the screening chain (the elimination's criteria);
    - ``range``: ``[a, b)`` ranks of the space to search (None: all of it);
    - ``top``: the K best kept with their plans; ``keep_plans``: re-plan them with trajectories;
    - ``chunk``: proposals per screening job.
    """
    from pydantic import Field

    return {
        "budget": (int, Field(default=20, ge=1, le=1_000_000)),
        "batch": (int, Field(default=8, ge=1, le=10_000)),
        "max_proposals": (int, Field(default=0, ge=0)),
        "criteria": (tuple[str, ...], ("motors", "reach", "wrist-centre", "rank", "ik", "payload")),
        "criterion_options": (dict[str, dict[str, Any]], Field(default_factory=dict)),
        "range": (tuple[int, int] | None, None),
        "top": (int, Field(default=5, ge=1, le=10_000)),
        "keep_plans": (bool, True),
        "chunk": (int, Field(default=2, ge=1, le=10_000)),
    }


def proposal_limit(options: Any) -> int:
    """The proposals a search makes at most: ``max_proposals``, or 200 per plan of the budget when 0."""
    return int(options.max_proposals) or 200 * int(options.budget)


@dataclass
class SearchCommitted:
    """What a previous run of a search result file committed (for ``--resume``): its rows (every column),
    the per-batch stage CPU times, and whether the run had finished (``complete``: then the search is only
    replayed, nothing is planned and nothing written)."""

    rows: dict[str, Any] = field(default_factory=dict)
    batches: int = 0
    stage_cpu: Any = None
    complete: bool = False


def _trial_rows(trials: Sequence[Trial], best0: float) -> dict[str, Any]:
    """The ``/optimization/evaluated`` columns of a batch (``best``: the best cost after each row)."""

    best = []
    b = best0
    for t in trials:
        if t.passed:
            b = min(b, t.cost)
        best.append(b)
    return {
        "rank": np.array([t.rank for t in trials], dtype=np.int64),
        "composition": [t.composition for t in trials],
        "n_motors": np.array([t.n_motors for t in trials], dtype=np.int8),
        "stage": np.array([t.stage for t in trials], dtype=np.int16),
        "passed": np.array([t.passed for t in trials], dtype=bool),
        "pruned": np.array([t.pruned for t in trials], dtype=bool),
        "reason": [t.reason for t in trials],
        "lower_bound": np.array([t.lower_bound for t in trials], dtype=float),
        "cost": np.array([t.cost for t in trials], dtype=float),
        "cpu_s": np.array([t.cpu_s for t in trials], dtype=float),
        "seed": np.array([t.seed for t in trials], dtype=np.int64),
        "batch": np.array([t.batch for t in trials], dtype=np.int32),
        "best": np.array(best, dtype=float),
    }


def trials_from_rows(rows: Mapping[str, Any], plan_stage: int) -> list[Trial]:
    """Rows of ``/optimization/evaluated`` (:func:`read_search`) back as trials (``plan_stage``: the
    number of criteria plus one)."""
    return [
        Trial(
            rank=int(rows["rank"][i]),
            composition=str(rows["composition"][i]),
            n_motors=int(rows["n_motors"][i]),
            batch=int(rows["batch"][i]),
            stage=int(rows["stage"][i]),
            planned=int(rows["stage"][i]) == plan_stage,
            passed=bool(rows["passed"][i]),
            pruned=bool(rows["pruned"][i]),
            reason=str(rows["reason"][i]),
            lower_bound=float(rows["lower_bound"][i]),
            cost=float(rows["cost"][i]),
            seed=int(rows["seed"][i]),
            cpu_s=float(rows["cpu_s"][i]),
        )
        for i in range(len(rows.get("rank", [])))
    ]


def run_search(
    space: DesignSpace,
    scene: Scene,
    evaluate: Callable[[EvalJob], Outcome],
    options: Any,
    *,
    executor: Executor,
    context: OptimizerContext,
    proposer: Proposer,
    grammar: CompositionGrammar,
    name: str,
) -> OptimizationResult:
    """Drive ``proposer`` batch by batch until ``options.budget`` plans are made (see docs/optimize.md).

    Each batch: ``ask(batch)``; the proposals are screened in parallel by the elimination's chain
    (:func:`celltool.elimination.chain.screen_block` on explicit ranks, ``chunk`` per job: the criteria
    and LB_seq); every survivor whose LB_seq is below the best cost so far is planned, in ascending
    (LB_seq, rank) order while the budget lasts, in parallel; the rest are left unplanned (their cost
    cannot beat the best: a rejected or pruned proposal costs its screening only, never a plan). The
    batch's rows are committed to ``context.sink`` and its trials told to the proposer. Nothing depends
    on the order in which jobs finish, so the result is the same for any worker count.

    With ``context.resume`` (a :class:`SearchCommitted`), the committed batches are replayed through the
    fresh proposer without any work (it must ask for the same compositions) and the run carries on; a
    complete one is only replayed (no screening, no plan, the top K not re-planned).
    """
    import time

    from celltool.elimination.chain import ScreenJob
    from celltool.elimination.registry import criterion_class
    from celltool.evaluate import EvalJob, RobotSpec

    chain_names = list(options.criteria)
    for c in chain_names:
        criterion_class(c, context.pm)  # unknown names fail before any work
    chain = tuple((c, dict(options.criterion_options.get(c, {}))) for c in chain_names)
    n_crit = len(chain)
    plan_stage = n_crit + 1
    names = [*chain_names, "bound", f"plan:{context.planner}"]
    budget = int(options.budget)
    max_proposals = proposal_limit(options)
    scene_dict = scene.to_dict()
    planner_opts = context.planner_options.model_dump(mode="python")
    cache = context.cache
    cache_dict = (
        None
        if cache is None
        else {"directory": cache.directory, "enabled": cache.enabled, "refresh": cache.refresh}
    )
    space_dict = {
        "library": context.library,
        "max_modules": space.max_modules,
        "max_motors": space.max_motors,
        "min_motors": space.min_motors,
    }
    done: SearchCommitted = context.resume if context.resume is not None else SearchCommitted()
    committed = trials_from_rows(done.rows, plan_stage)
    sink = context.sink
    seen: dict[int, Trial] = {}
    stage_cpu = np.zeros(n_crit + 2)  # criteria, bound, plan
    if done.stage_cpu is not None and np.size(done.stage_cpu):
        stage_cpu += np.asarray(done.stage_cpu).reshape(-1, n_crit + 2).sum(axis=0)
    best = math.inf
    n_planned = 0
    batch = 0
    t_start = time.perf_counter()

    def job(rank: int, seed: int, keep: bool, composition: str) -> EvalJob:
        return EvalJob(
            robot=RobotSpec(composition=composition, modules=context.library),
            scene=scene_dict,
            planner=context.planner,
            options=context.planner_options,
            seed=int(seed),
            cache=cache,
            keep_trajectory=keep,
            lower_bound=False,
            tag=int(rank),
        )

    def emit(final: bool = False) -> None:
        context.emit(
            {
                "phase": "search",
                "optimizer": name,
                "batch": batch,
                "proposals": len(seen),
                "planned": n_planned,
                "budget": budget,
                "best": best,
                "elapsed": time.perf_counter() - t_start,
                **({"final": True} if final else {}),
            }
        )

    emit()
    select = getattr(proposer, "select", None)
    pool: dict[int, Trial] = {}  # deferred survivors (select only), in deferral order
    events: list[Trial] = []  # every trial, in file order
    while n_planned < budget:
        more = len(seen) < min(max_proposals, grammar.size)
        want = min(int(options.batch), max_proposals - len(seen))
        ranks = [int(r) for r in proposer.ask(want, seen)] if more else []
        if len(set(ranks)) != len(ranks) or any(r in seen for r in ranks) or len(ranks) > want:
            raise ValueError(f"optimizer {name!r} proposed a repeated composition or too many")
        if not ranks and (select is None or not pool):
            break
        if done.complete and batch >= done.batches:
            break  # a finished run replayed: its end was here
        if batch < done.batches:
            trials = [t for t in committed if t.batch == batch]
            if [t.rank for t in trials if t.rank not in seen] != ranks:
                raise ResultFileError(
                    f"--resume: the optimizer's batch {batch} differs from the one stored "
                    "(another optimizer version or options?)"
                )
        else:
            trials, cpu_row = _run_batch(
                ranks,
                batch,
                best,
                budget - n_planned,
                n_crit,
                pool,
                select,
                name,
                int(options.chunk),
                executor,
                evaluate,
                job,
                lambda i, part: ScreenJob(
                    i,
                    part,
                    True,
                    space_dict,
                    scene_dict,
                    chain,
                    context.planner,
                    planner_opts,
                    context.seed,
                    cache_dict,
                ),
            )
            if not trials:  # nothing new to screen and select chose no deferred survivor: done
                break
            if sink is not None:
                sink.commit(batch, batch, rows=_trial_rows(trials, best), stage_cpu=cpu_row)
            stage_cpu += np.asarray(cpu_row)
        for t in trials:
            seen[t.rank] = t
            events.append(t)
            n_planned += int(t.planned)
            if t.passed:
                best = min(best, t.cost)
            if t.deferred:
                pool[t.rank] = t
            else:
                pool.pop(t.rank, None)
        proposer.tell(trials)
        batch += 1
        emit()
    emit(final=True)
    return _search_result(
        events,
        names,
        stage_cpu,
        options,
        executor,
        evaluate,
        job,
        batch,
        done.batches,
        replan=not done.complete,
    )


def sample_search(
    make_proposer: Callable[[CompositionGrammar, Any, np.random.Generator, int], Proposer],
    space: DesignSpace,
    scene: Scene,
    evaluate: Callable[[EvalJob], Outcome],
    options: Any,
    *,
    executor: Executor,
    rng: np.random.Generator,
    context: OptimizerContext,
    name: str,
) -> OptimizationResult:
    """The body of a sampling optimizer's ``optimize``: the grammar of ``options.range`` (the whole
    space without one), the proposer ``make_proposer(grammar, options, rng, n_criteria)``, then
    :func:`run_search`. The built-in ``evolution`` and ``tpe`` are this call with their proposer."""
    lo, hi = options.range if options.range is not None else (0, space.count())
    grammar = CompositionGrammar(space, lo, hi)
    proposer = make_proposer(grammar, options, rng, len(options.criteria))
    return run_search(
        space,
        scene,
        evaluate,
        options,
        executor=executor,
        context=context,
        proposer=proposer,
        grammar=grammar,
        name=name,
    )


def _screen(
    ranks: list[int],
    chunk: int,
    n_crit: int,
    executor: Executor,
    screen_job: Callable[[int, tuple[int, ...]], Any],
) -> tuple[dict[int, dict[str, Any]], list[float]]:
    """Screen ``ranks``, ``chunk`` per executor job: per rank its screening fields, and the stage CPU row."""
    from celltool.elimination.chain import screen_block

    parts = [tuple(ranks[i : i + chunk]) for i in range(0, len(ranks), chunk)]
    screened: dict[int, Any] = {}
    for _, res in executor.imap(screen_block, [screen_job(i, p) for i, p in enumerate(parts)]):
        screened[int(res.block)] = res
    cpu_row = [0.0] * (n_crit + 2)
    info: dict[int, dict[str, Any]] = {}
    for i in range(len(parts)):
        res = screened[i]
        for k, c in enumerate(res.stage_cpu):
            cpu_row[k] += float(c)
        cpu_row[n_crit] += float(res.bound_cpu)
        for j in range(len(res.rank)):
            info[int(res.rank[j])] = {
                "composition": res.composition[j],
                "n_motors": int(res.n_motors[j]),
                "stage": int(res.stage[j]),
                "reason": res.reason[j],
                "lower_bound": float(res.lower_bound[j]),
                "seed": int(res.seed[j]),
                "cpu_s": float(res.cpu_s[j]),
            }
    return info, cpu_row


def _lb_key(lb: float, rank: int) -> tuple[float, int]:
    """The (LB_seq, rank) order of survivors (a missing bound first)."""
    return (-math.inf if math.isnan(lb) else lb, rank)


def _run_batch(
    ranks: list[int],
    batch: int,
    best: float,
    budget_left: int,
    n_crit: int,
    pool: Mapping[int, Trial],
    select: Callable[[list[Trial], int], Sequence[int]] | None,
    name: str,
    chunk: int,
    executor: Executor,
    evaluate: Callable[[EvalJob], Outcome],
    job: Callable[..., EvalJob],
    screen_job: Callable[[int, tuple[int, ...]], Any],
) -> tuple[list[Trial], list[float]]:
    """Screen one batch, plan the survivors chosen; its trials (file order) and stage CPU row."""
    info, cpu_row = _screen(ranks, chunk, n_crit, executor, screen_job)

    def beats(lb: float) -> bool:
        return math.isnan(lb) or lb + SEARCH_BOUND_SLACK < best

    survivors = sorted(
        (r for r in ranks if info[r]["stage"] == n_crit), key=lambda r: _lb_key(info[r]["lower_bound"], r)
    )
    for r in survivors:
        lb = info[r]["lower_bound"]
        if not beats(lb):
            info[r]["reason"] = f"lower bound {lb:.4f} s does not beat the best cost {best:.4f} s"
            info[r]["pruned"] = True
    fresh = [r for r in survivors if not info[r].get("pruned")]
    if select is None:
        to_plan = fresh[:budget_left]
        for r in fresh[budget_left:]:
            info[r]["reason"] = "budget of plans spent"
            info[r]["pruned"] = True
    else:
        candidates = sorted(
            [t for t in pool.values() if beats(t.lower_bound)]
            + [_trial(r, info[r], batch, reason=DEFERRED) for r in fresh],
            key=lambda t: _lb_key(t.lower_bound, t.rank),
        )
        to_plan = [int(r) for r in select(candidates, budget_left)] if candidates else []
        allowed = {t.rank for t in candidates}
        if len(set(to_plan)) != len(to_plan) or not set(to_plan) <= allowed or len(to_plan) > budget_left:
            raise ValueError(
                f"optimizer {name!r} selected a composition that is not a candidate, or too many"
            )
        for r in fresh:
            if r not in to_plan:
                info[r]["reason"] = DEFERRED
    outcomes: dict[int, Outcome] = {}
    if to_plan:
        jobs = [
            job(
                r,
                pool[r].seed if r in pool else info[r]["seed"],
                False,
                (pool[r].composition if r in pool else info[r]["composition"]),
            )
            for r in to_plan
        ]
        for _, out in executor.imap(evaluate, jobs):
            outcomes[int(out.tag)] = out
    trials = []
    for r in [*ranks, *(r for r in to_plan if r in pool)]:
        d = info[r] if r in info else _fields(pool[r])
        out = outcomes.get(r)
        if out is not None:
            cpu_row[n_crit + 1] += float(out.cpu_s)
        trials.append(_trial(r, d, batch, out, n_crit, cpu_s=d["cpu_s"] if r in info else 0.0))
    return trials, cpu_row


def _fields(t: Trial) -> dict[str, Any]:
    """The screening fields of an earlier trial (a deferred survivor planned now)."""
    return {
        "composition": t.composition,
        "n_motors": t.n_motors,
        "stage": t.stage,
        "reason": t.reason,
        "lower_bound": t.lower_bound,
        "seed": t.seed,
        "cpu_s": t.cpu_s,
    }


def _trial(
    rank: int,
    d: Mapping[str, Any],
    batch: int,
    out: Outcome | None = None,
    n_crit: int = 0,
    *,
    reason: str | None = None,
    cpu_s: float | None = None,
) -> Trial:
    """The trial of screening fields ``d`` and, when it was planned, the plan's outcome ``out``."""
    cpu = float(d["cpu_s"] if cpu_s is None else cpu_s)
    stage, planned, passed, cost = int(d["stage"]), False, False, math.nan
    why = str(d["reason"] if reason is None else reason)
    if out is not None:
        planned, stage = True, n_crit + 1
        passed = out.status == "ok" and math.isfinite(out.cost)
        cost = float(out.cost) if passed else math.inf
        why = (
            ""
            if passed
            else (f"{ERROR_PREFIX}{out.message}" if out.status == "error" else out.message or out.status)
        )
        cpu += float(out.cpu_s)
    return Trial(
        rank=rank,
        composition=str(d["composition"]),
        n_motors=int(d["n_motors"]),
        batch=batch,
        stage=stage,
        planned=planned,
        passed=passed,
        pruned=bool(d.get("pruned", False)) and out is None,
        reason=why,
        lower_bound=float(d["lower_bound"]),
        cost=cost,
        seed=int(d["seed"]),
        cpu_s=cpu,
    )


def _search_result(
    events: list[Trial],
    names: list[str],
    stage_cpu: Any,
    options: Any,
    executor: Executor,
    evaluate: Callable[[EvalJob], Outcome],
    job: Callable[..., EvalJob],
    batches: int,
    batches_resumed: int,
    *,
    replan: bool = True,
) -> OptimizationResult:
    """The funnel over every proposal (its latest trial), the top K (re-planned with trajectories unless
    ``replan`` is off: a finished file holds their plans) and the counts; ``history`` holds every trial in
    order."""
    n_crit = len(names) - 2
    trials = list({t.rank: t for t in events}.values())
    stages = [t.stage for t in trials]
    funnel = []
    for s in range(n_crit):
        n_in = sum(1 for x in stages if x >= s)
        funnel.append(FunnelStage(names[s], n_in, sum(1 for x in stages if x > s), float(stage_cpu[s])))
    planned = [t for t in trials if t.planned]
    passed = [t for t in planned if t.passed]
    survivors = sum(1 for x in stages if x >= n_crit)
    funnel.append(FunnelStage(names[n_crit], survivors, len(planned), float(stage_cpu[n_crit])))
    funnel.append(FunnelStage(names[n_crit + 1], len(planned), len(passed), float(stage_cpu[n_crit + 1])))
    ordered = sorted(passed, key=lambda t: (t.cost, t.rank))[: int(options.top)]
    top = [Entry(t.rank, t.composition, t.cost, t.lower_bound, t.seed, t.n_motors) for t in ordered]
    if top and options.keep_plans and replan:
        recs = {}
        for _, out in executor.imap(evaluate, [job(e.rank, e.seed, True, e.composition) for e in top]):
            recs[int(out.tag)] = out.record
        for i, e in enumerate(top):
            rec = recs.get(e.rank)
            if rec is not None:
                rec.stats = {
                    **dict(rec.stats or {}),
                    "optimization": {
                        "top_rank": i + 1,
                        "composition": e.composition,
                        "rank": e.rank,
                        "lower_bound": e.lower_bound,
                    },
                }
            e.record = rec
    errors = [t.reason for t in planned if t.reason.startswith(ERROR_PREFIX)]
    if top:
        status, message = "ok", f"best: {top[0].composition} in {top[0].cost:.3f} s"
    else:
        status = "empty"
        empty = next((i for i, fs in enumerate(funnel) if fs.n_out == 0), len(funnel) - 1)
        message = f"no proposal passed stage {empty + 1} ({funnel[empty].stage})"
    return OptimizationResult(
        status=status,
        best=top[0] if top else None,
        top=top,
        funnel=funnel,
        counts={
            "evaluated": len(trials),
            "planned": len(planned),
            "pruned_by_bound": sum(1 for t in trials if t.pruned and t.reason.startswith("lower bound")),
            "survivors": survivors,
            "passed": len(passed),
            "deferred": sum(1 for t in trials if t.deferred),
            "batches": batches,
            "batches_resumed": batches_resumed,
            "errors": len(errors),
        },
        message=message,
        history=events,
    )


def best_so_far(trials: Sequence[Trial]) -> list[tuple[int, float]]:
    """(plans made, best cost so far) after every plan, in proposal order."""
    out = []
    best, n = math.inf, 0
    for t in trials:
        if t.planned:
            n += 1
            if t.passed:
                best = min(best, t.cost)
            out.append((n, best))
    return out


# ---------------------------------------------------------------------------- the search result file

#: root attribute ``kind`` and group of a sampling optimizer's result file
SEARCH_KIND = "optimization"


def search_columns() -> dict[str, Any]:
    """The columns of ``/optimization/evaluated``: the elimination's, plus ``batch`` (the batch that
    proposed the row) and ``best`` (the best cost after the row, in proposal order). The elimination's
    plan-time columns (``t_start``, ``t_end``: its planning occupancy) are not kept."""
    plain = {k: v for k, v in COLUMNS.items() if k not in OPTIONAL_COLUMNS}
    return {**plain, "batch": np.int32, "best": np.float64}


class SearchStore(EliminationStore):
    """Writes (and, on resume, reopens) a sampling optimizer's result file (docs/optimize.md): the
    elimination store's file handling and columnar appends under ``/optimization``, one commit per
    batch (``/optimization/commits``: batch, rows written so far)."""

    def create(  # type: ignore[override]
        self,
        *,
        command: Any,
        request: Mapping[str, Any],
        plugins: Sequence[Mapping[str, Any]],
        scene: Mapping[str, Any],
        space: Mapping[str, Any],
        attrs: Mapping[str, Any],
        n_stages: int,
        text_width: int | None = None,
        overwrite: bool = False,
    ) -> None:
        """Create the file: root attributes, inputs, the ``/optimization`` group and empty columns
        (``text_width``: as for :meth:`EliminationStore.create`)."""
        with self._create_file(
            kind=SEARCH_KIND,
            columns=search_columns(),
            commit_width=2,
            n_stages=n_stages,
            command=command,
            request=request,
            plugins=plugins,
            scene=scene,
            space=space,
            attrs=attrs,
            text_width=text_width,
            overwrite=overwrite,
        ):
            pass

    def commit(  # type: ignore[override]
        self,
        phase: int,
        index: int,
        rows: Mapping[str, Any] | None = None,
        survivors: Mapping[str, Any] | None = None,
        stage_cpu: Any = None,
    ) -> None:
        """Append batch ``index``'s rows and stage CPU times, then its commit record."""
        with self._open() as f:
            g = f[SEARCH_KIND]
            n_rows = (
                self._append(g["evaluated"], rows or {}, search_columns())
                if rows
                else g["evaluated/rank"].shape[0]
            )
            self._record_commit(f, g, stage_cpu, (index, n_rows))
        self._after_commit()

    def committed(self) -> SearchCommitted:  # type: ignore[override]
        """What was committed (after :meth:`take_over
        <celltool.elimination.store.EliminationStore.take_over>`). A complete file is only read (not a
        byte of it changes); otherwise what was written after the last commit is truncated and the
        outputs of the end (funnel, best, top plans) removed."""
        with self._open("r") as f:
            self._group(f)
            complete = bool(f[SEARCH_KIND].attrs.get("complete", False))
        if complete:
            with self._open("r") as f:
                return self._committed(f[SEARCH_KIND], complete=True)
        with self._open() as f:
            g = f[SEARCH_KIND]
            commits = np.asarray(g["commits"][...]).reshape(-1, 2)
            n_rows = int(commits[-1, 1]) if len(commits) else 0
            for name in search_columns():
                g["evaluated"][name].resize((n_rows,))
            g["stage_cpu"].resize((len(commits), g["stage_cpu"].shape[1]))
            for name in ("funnel", "best"):
                if name in g:
                    del g[name]
            if "plans" in f:
                for name in list(f["plans"]):
                    del f["plans"][name]
            g.attrs["complete"] = False
            g.attrs["status"] = "interrupted"
            out = self._committed(g, complete=False)
            f.flush()
        return out

    def _group(self, f: Any) -> Any:
        if f.attrs.get("kind") != SEARCH_KIND or SEARCH_KIND not in f or "commits" not in f[SEARCH_KIND]:
            raise ResultFileError(f"{self.path} is not an optimization result file")
        return f[SEARCH_KIND]

    @staticmethod
    def _committed(g: Any, *, complete: bool) -> SearchCommitted:
        return SearchCommitted(
            rows=read_columns(g["evaluated"], search_columns()),
            batches=int(g["commits"].shape[0]),
            stage_cpu=np.asarray(g["stage_cpu"][...]),
            complete=complete,
        )

    def finish(  # type: ignore[override]
        self,
        *,
        funnel: list[dict[str, Any]],
        best: Mapping[str, Any] | None,
        records: Sequence[Any],
        status: str,
    ) -> None:
        """Write the funnel, the best entry, the top plans (best first), the status, then ``complete``."""
        from celltool.results import _write_record

        with self._open() as f:
            g = f[SEARCH_KIND]
            for name, value in (("funnel", funnel), ("best", best)):
                if name in g:
                    del g[name]
                g.create_dataset(name, data=canonical_json(value))
            plans = f.require_group("plans")
            for i, rec in enumerate(records):
                pg = plans.create_group(f"{i:04d}")
                _write_record(pg, rec)
                pg.attrs["complete"] = True
            g.attrs["status"] = status
            f.flush()
            g.attrs["complete"] = True
            f.flush()
        self.close()


@dataclass
class SearchFile:
    """A sampling optimizer's result file as read back (:func:`read_search`)."""

    path: Any
    attrs: dict[str, Any]
    optimization: dict[str, Any]
    scene: dict[str, Any]
    space: dict[str, Any]
    evaluated: dict[str, Any]
    funnel: list[dict[str, Any]]
    best: dict[str, Any] | None
    plans: list[Any]


def is_search_file(path: Any) -> bool:
    """Whether ``path`` is an HDF5 result file with root attribute ``kind = "optimization"``."""
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return f.attrs.get("kind") == SEARCH_KIND
    except OSError:
        return False


def read_search(path: Any) -> SearchFile:
    """Read a sampling optimizer's result file.

    Raises:
        ResultFileError: not a readable celltool optimization result file.
    """
    import json

    import h5py

    from celltool.results import read_results

    base = read_results(path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("kind") != SEARCH_KIND or SEARCH_KIND not in f:
                raise ResultFileError(f"{path} is not an optimization result file")
            g = f[SEARCH_KIND]
            attrs = {}
            for k, v in g.attrs.items():
                if k in ("chain", "planner_overrides", "options") and isinstance(v, str):
                    v = json.loads(v)
                attrs[k] = v.item() if hasattr(v, "item") else v
            funnel = json.loads(g["funnel"][()]) if "funnel" in g else []
            best = json.loads(g["best"][()]) if "best" in g else None
            space = json.loads(f["inputs/space"][()])
            evaluated = read_columns(g["evaluated"], search_columns())
    except OSError as exc:
        raise ResultFileError(f"cannot read result file {path}: {exc}") from None
    except KeyError as exc:
        raise ResultFileError(f"{path}: missing {exc}") from None
    return SearchFile(
        path=path,
        attrs=base.attrs,
        optimization=attrs,
        scene=base.inputs.get("scene", {}),
        space=space,
        evaluated=evaluated,
        funnel=funnel,
        best=best,
        plans=base.plans,
    )


def search_plan_robot(path: Any, record: Any) -> Any:
    """The robot of a plan stored in an optimization file (its composition, the file's module library).

    Raises:
        ResultFileError: the plan does not name its composition.
    """
    from celltool.robot import resolve_robot

    comp = (record.stats or {}).get("optimization", {}).get("composition")
    if not comp:
        raise ResultFileError(f"plan {record.name} of {path} does not name its composition")
    return resolve_robot(composition=str(comp), modules=read_search(path).space.get("library"))

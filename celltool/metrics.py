"""Trade-off metrics of a motion-level planner variant against the near-optimal reference.

The source paper (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025, section 2) compares a fast variant ``ĝ`` of
the motion level with the near-optimal ``g*`` over a population of inputs (x = composition, θ = scene).
Costs ``g`` are motion durations [s] (inf when no motion was found), times ``t`` are planning wall times
[s]. The estimators:

- optimality ``O = mean((ĝ - g*) / g*)`` over the samples where both are finite; negative terms (the
  reference is only near-optimal) are kept, never clipped;
- time gain ``T = mean((t* - t̂) / t*)`` over all samples;
- robustness ``R = #{ĝ < inf and g* < inf} / #{g* < inf}``;
- consistency ``C = mean over samples of var(ĝ) / mean(ĝ)`` (ddof = 1) of the finite costs of M runs
  at fixed (x, θ) with different seeds; samples with fewer than 2 finite runs are skipped and failed
  runs counted apart. V/E carries the unit of the cost [s]; ``std / mean`` is reported beside it;
- the gap to the physical limit ``mean(g / LB_seq - 1)``, where ``LB_seq`` is the exact rest-to-rest
  minimum time over the plan's own IK graph (a lower bound for any motion through those IK nodes).

The pure functions (:func:`optimality`, :func:`time_gain`, :func:`robustness`, :func:`consistency`,
:func:`physical_gap`) take plain arrays; :func:`run_study` plans a population of samples with the
reference and the variants on an executor (:class:`celltool.parallel.LocalExecutor`) and returns a
:class:`StudyResult` with one :class:`MetricsReport` per variant.

Determinism: plan j of the study gets its generator from ``derive_rng(seed, sample key, planner,
repeat)`` and the integer seed of its plan context from that generator, so the numbers depend on the
seed and the inputs only, never on the worker count or the order in which jobs finish. Plans share no
result cache (each runs with an in-memory context of its own), so wall times are comparable.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.errors import UsageError

#: Largest sampling step of the trajectories stored in result files [s].
SAMPLE_DT = 0.01

# ---------------------------------------------------------------------------------------- estimators


@dataclass(frozen=True)
class Metric:
    """One metric value with the sample counts behind it.

    Attributes:
        value: the estimate (nan when no sample qualifies).
        n: samples that entered the estimate.
        n_total: samples considered (for robustness: samples with a finite reference cost).
    """

    value: float
    n: int
    n_total: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (nan stays a float; the CLI prints it as null)."""
        return {"value": float(self.value), "n": int(self.n), "n_total": int(self.n_total)}


@dataclass(frozen=True)
class Consistency:
    """The consistency of a planner over repeated runs.

    Attributes:
        value: mean over the used samples of ``var / mean`` (ddof = 1) of the finite costs [s]; nan when
            no sample has 2 finite runs.
        std_over_mean: mean over the same samples of ``std / mean`` (ddof = 1), dimensionless.
        n_samples: samples used (at least 2 finite runs).
        n_skipped: samples skipped (fewer than 2 finite runs).
        n_runs: runs over all samples.
        n_failed: runs without a motion (infinite cost) over all samples.
    """

    value: float
    std_over_mean: float
    n_samples: int
    n_skipped: int
    n_runs: int
    n_failed: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "value": float(self.value),
            "std_over_mean": float(self.std_over_mean),
            "n_samples": int(self.n_samples),
            "n_skipped": int(self.n_skipped),
            "n_runs": int(self.n_runs),
            "n_failed": int(self.n_failed),
        }


def _costs(values: Any, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if np.isnan(arr).any():
        raise UsageError(f"{what} contains nan (use inf for a missing motion)")
    if (arr <= 0).any():
        raise UsageError(f"{what} must be positive durations [s] (inf for a missing motion)")
    return arr


def _pair(a: Any, b: Any, what_a: str, what_b: str) -> tuple[np.ndarray, np.ndarray]:
    x, y = _costs(a, what_a), _costs(b, what_b)
    if x.shape != y.shape:
        raise UsageError(f"{what_a} has {x.size} samples but {what_b} has {y.size}")
    return x, y


def optimality(g_ref: Any, g_var: Any) -> Metric:
    """Optimality ``O = mean((ĝ - g*) / g*)`` over samples where both costs are finite.

    Args:
        g_ref: (n,) reference costs g* [s], inf without a motion.
        g_var: (n,) variant costs ĝ [s], inf without a motion.

    Returns:
        The mean relative excess (negative when the variant beats the reference), ``n`` = samples with
        both finite, ``n_total`` = n.
    """
    ref, var = _pair(g_ref, g_var, "reference costs", "variant costs")
    both = np.isfinite(ref) & np.isfinite(var)
    n = int(both.sum())
    value = float(np.mean((var[both] - ref[both]) / ref[both])) if n else math.nan
    return Metric(value, n, int(ref.size))


def time_gain(t_ref: Any, t_var: Any) -> Metric:
    """Time gain ``T = mean((t* - t̂) / t*)`` over all samples.

    Args:
        t_ref: (n,) reference planning wall times t* [s], positive and finite.
        t_var: (n,) variant planning wall times t̂ [s], positive and finite.

    Returns:
        The mean relative saving (1 = free, 0 = as slow as the reference, negative = slower).
    """
    ref, var = _pair(t_ref, t_var, "reference times", "variant times")
    if not (np.isfinite(ref).all() and np.isfinite(var).all()):
        raise UsageError("planning times must be finite")
    n = int(ref.size)
    value = float(np.mean((ref - var) / ref)) if n else math.nan
    return Metric(value, n, n)


def robustness(g_ref: Any, g_var: Any) -> Metric:
    """Robustness ``R = #{ĝ < inf and g* < inf} / #{g* < inf}``.

    Args:
        g_ref: (n,) reference costs [s], inf without a motion.
        g_var: (n,) variant costs [s], inf without a motion.

    Returns:
        The fraction in [0, 1]; ``n`` = samples with both finite, ``n_total`` = samples with a finite
        reference (nan when there is none).
    """
    ref, var = _pair(g_ref, g_var, "reference costs", "variant costs")
    solved = np.isfinite(ref)
    both = solved & np.isfinite(var)
    n_total = int(solved.sum())
    return Metric(float(both.sum()) / n_total if n_total else math.nan, int(both.sum()), n_total)


def consistency(runs: Sequence[Any]) -> Consistency:
    """Consistency ``C = mean over samples of var / mean`` of repeated runs at fixed (x, θ).

    Args:
        runs: one (M_i,) array per sample: the costs [s] of the repeated runs (inf for a failed run).

    Returns:
        :class:`Consistency` with ``var / mean`` [s] and ``std / mean`` (ddof = 1) averaged over the
        samples with at least 2 finite runs; the others are counted in ``n_skipped``, failed runs in
        ``n_failed``.
    """
    ratios: list[float] = []
    cvs: list[float] = []
    skipped = failed = total = 0
    for i, r in enumerate(runs):
        costs = _costs(r, f"runs of sample {i}")
        finite = costs[np.isfinite(costs)]
        total += int(costs.size)
        failed += int(costs.size - finite.size)
        if finite.size < 2:
            skipped += 1
            continue
        mean = float(np.mean(finite))
        var = float(np.var(finite, ddof=1))
        ratios.append(var / mean)
        cvs.append(math.sqrt(var) / mean)
    value = float(np.mean(ratios)) if ratios else math.nan
    cv = float(np.mean(cvs)) if cvs else math.nan
    return Consistency(value, cv, len(ratios), skipped, total, failed)


def physical_gap(g: Any, lower_bounds: Any) -> Metric:
    """The gap to the physical limit ``mean(g / LB_seq - 1)`` over samples with both finite.

    Args:
        g: (n,) costs [s], inf without a motion.
        lower_bounds: (n,) lower bounds LB_seq [s] (inf or nan when not available).

    Returns:
        The mean relative gap (>= 0 for motions that respect the velocity and acceleration limits).
    """
    cost = _costs(g, "costs")
    lb = np.asarray(lower_bounds, dtype=float).reshape(-1)
    if lb.shape != cost.shape:
        raise UsageError(f"costs have {cost.size} samples but lower bounds have {lb.size}")
    use = np.isfinite(cost) & np.isfinite(lb) & (lb > 0)
    n = int(use.sum())
    return Metric(float(np.mean(cost[use] / lb[use] - 1.0)) if n else math.nan, n, int(cost.size))


# ---------------------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class PlannerSummary:
    """Plain figures of one planner over the study's first runs (repeat 0).

    Attributes:
        planner: planner name.
        n_plans: plans made (repeat 0, one per sample).
        n_solved: plans with a motion.
        mean_cost: mean finite cost [s] (nan when none).
        mean_wall_time_s: mean planning wall time [s].
        physical_gap: ``g / LB_seq - 1`` (see :func:`physical_gap`).
    """

    planner: str
    n_plans: int
    n_solved: int
    mean_cost: float
    mean_wall_time_s: float
    physical_gap: Metric

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "planner": self.planner,
            "n_plans": self.n_plans,
            "n_solved": self.n_solved,
            "mean_cost": float(self.mean_cost),
            "mean_wall_time_s": float(self.mean_wall_time_s),
            "physical_gap": self.physical_gap.as_dict(),
        }


@dataclass(frozen=True)
class MetricsReport:
    """The paper's metrics of one variant against the reference (one row of its Table 1).

    Attributes:
        variant: the variant planner's name.
        reference: the reference planner's name.
        optimality: O (dimensionless).
        time_gain: T (dimensionless).
        robustness: R in [0, 1].
        consistency: C, or None when the study ran no repeats.
        summary: the variant's plain figures.
    """

    variant: str
    reference: str
    optimality: Metric
    time_gain: Metric
    robustness: Metric
    consistency: Consistency | None
    summary: PlannerSummary

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "variant": self.variant,
            "reference": self.reference,
            "optimality": self.optimality.as_dict(),
            "time_gain": self.time_gain.as_dict(),
            "robustness": self.robustness.as_dict(),
            "consistency": None if self.consistency is None else self.consistency.as_dict(),
            "summary": self.summary.as_dict(),
        }


# ---------------------------------------------------------------------------------------- study


@dataclass(frozen=True)
class Sample:
    """One input (x, θ) of a study.

    Attributes:
        scene: the :class:`celltool.scene.Scene` (θ).
        composition: the module composition text (x), base first, tool last.
        name: a label for tables and result files (default: ``"<scene key>/<composition>"``).
    """

    scene: Any
    composition: str
    name: str = ""

    @property
    def key(self) -> str:
        """The content hash of the sample: scene content and composition text."""
        from celltool.hashing import content_hash

        return content_hash({"scene": self.scene.key, "composition": self.composition})

    @property
    def label(self) -> str:
        """``name``, or ``"<scene key prefix>/<composition>"``."""
        return self.name or f"{self.scene.key[:8]}/{self.composition}"


@dataclass(frozen=True)
class PlanJob:
    """One plan of a study (picklable: it travels to a worker process).

    Attributes:
        sample: index of the sample in the study.
        sample_key: :attr:`Sample.key`.
        scene: the scene as a dict (:meth:`Scene.to_dict`).
        composition: the composition text.
        modules: an alternative module library path, or None for the shipped one.
        planner: planner name.
        options: the validated planner options.
        seed: the user's seed.
        repeat: repeat index (0 for the run used by O, T and R).
        keep_record: also return a :class:`celltool.results.PlanRecord` with the sampled trajectory.
    """

    sample: int
    sample_key: str
    scene: dict[str, Any]
    composition: str
    modules: str | None
    planner: str
    options: Any
    seed: int
    repeat: int
    keep_record: bool = False


@dataclass
class PlanOutcome:
    """What one plan of a study produced.

    Attributes:
        sample: sample index.
        planner: planner name.
        repeat: repeat index.
        status: a :class:`celltool.api.Status` value.
        cost: motion duration [s], inf without a motion.
        segments: segment durations [s].
        wall_time_s: planning wall time [s] (the planner call only: IK and motion planning).
        plan_seed: the integer seed of the plan context.
        lower_bound: LB_seq [s] over the plan's own IK graph, or nan when the planner has no IK
            settings to rebuild it from.
        message: why no motion was found, or "".
        stats: the planner's figures.
        record: the plan record for result files, or None.
    """

    sample: int
    planner: str
    repeat: int
    status: str
    cost: float
    segments: list[float]
    wall_time_s: float
    plan_seed: int
    lower_bound: float
    message: str = ""
    stats: dict[str, Any] = field(default_factory=dict)
    record: Any = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (without the record)."""
        return {
            "sample": self.sample,
            "planner": self.planner,
            "repeat": self.repeat,
            "status": self.status,
            "cost": float(self.cost),
            "segments": [float(s) for s in self.segments],
            "wall_time_s": float(self.wall_time_s),
            "plan_seed": int(self.plan_seed),
            "lower_bound": float(self.lower_bound),
            "message": self.message,
        }


_WORKER_ROBOTS: dict[tuple[str, str | None], Any] = {}
_WORKER_PM: list[Any] = []


def _worker_robot(composition: str, modules: str | None) -> Any:
    key = (composition, modules)
    if key not in _WORKER_ROBOTS:
        from celltool.robot import resolve_robot

        _WORKER_ROBOTS[key] = resolve_robot(composition=composition, modules=modules)
    return _WORKER_ROBOTS[key]


def _worker_pm() -> Any:
    if not _WORKER_PM:
        from celltool.plugins import get_plugin_manager

        _WORKER_PM.append(get_plugin_manager())
    return _WORKER_PM[0]


def _preload() -> None:
    """Import the motion core once per process, so first-import time is not charged to one plan."""
    import importlib

    for name in (
        "celltool.planning.context",
        "celltool.planning.search",
        "celltool.planning.ik_graph",
        "celltool.planning.greedy",
        "celltool.motion.vpsto",
        "celltool.motion.ik",
        "celltool.motion.check",
        "celltool.motion.validate",
        "celltool.motion.retime",
        "celltool.motion.aitstar",
        "cma",
        "coal",
    ):
        try:
            importlib.import_module(name)
        except ImportError:  # pragma: no cover - an optional dependency missing
            pass


def run_plan_job(job: PlanJob) -> PlanOutcome:
    """Run one plan of a study (in a worker or in-process).

    The generator is ``derive_rng(job.seed, job.sample_key, job.planner, job.repeat)``; the plan context
    (no cache: nothing is shared between plans) gets its integer seed from it.
    """
    from celltool.api import MotionProblem
    from celltool.hashing import derive_rng
    from celltool.planning.bounds import sequence_lower_bound
    from celltool.planning.context import PlanContext
    from celltool.scene import Scene

    _preload()
    scene = Scene.from_dict(job.scene, source=f"sample {job.sample}")
    robot = _worker_robot(job.composition, job.modules)
    planner_cls = _worker_pm().get_planner(job.planner)
    rng = derive_rng(job.seed, job.sample_key, job.planner, job.repeat)
    plan_seed = int(rng.integers(0, 2**63 - 1))
    problem = MotionProblem(robot=robot, scene=scene)
    context = PlanContext(problem, cache=None, seed=plan_seed)
    start = time.perf_counter()
    result = planner_cls().plan(problem, job.options, context=context)
    wall = time.perf_counter() - start
    lower = sequence_lower_bound(context, job.options)
    record = None
    if job.keep_record:
        from celltool.results import PlanRecord

        record = PlanRecord.from_result(
            result,
            planner=planner_cls.name,
            planner_version=planner_cls.version,
            options=job.options,
            seed=plan_seed,
            wall_time_s=wall,
            dt=SAMPLE_DT,
        )
        record.stats = {
            **record.stats,
            "study": {
                "sample": job.sample,
                "sample_key": job.sample_key,
                "scene_key": scene.key,
                "composition": job.composition,
                "repeat": job.repeat,
                "lower_bound": lower,
            },
        }
    return PlanOutcome(
        sample=job.sample,
        planner=job.planner,
        repeat=job.repeat,
        status=str(getattr(result.status, "value", result.status)),
        cost=float(result.cost),
        segments=[float(s) for s in result.segments],
        wall_time_s=float(wall),
        plan_seed=plan_seed,
        lower_bound=float(lower),
        message=result.message,
        stats=dict(result.stats),
        record=record,
    )


@dataclass
class StudyResult:
    """The outcome of :func:`run_study`.

    Attributes:
        reference: the reference planner's name.
        variants: the variant planners' names, in the order asked.
        samples: the samples.
        seed: the user's seed.
        repeats: runs per sample and variant for consistency (0: none).
        outcomes: every plan, in job order.
        reference_summary: the reference's plain figures.
        reports: one :class:`MetricsReport` per variant.
    """

    reference: str
    variants: list[str]
    samples: list[Sample]
    seed: int
    repeats: int
    outcomes: list[PlanOutcome]
    reference_summary: PlannerSummary
    reports: dict[str, MetricsReport]

    def costs(self, planner: str, repeat: int = 0) -> np.ndarray:
        """(n_samples,) costs [s] of one planner's runs of one repeat index (inf without a motion)."""
        return _column(self.outcomes, len(self.samples), planner, repeat, "cost")

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form: settings, samples, the reference summary, the reports and every plan."""
        return {
            "reference": self.reference,
            "variants": list(self.variants),
            "seed": self.seed,
            "repeats": self.repeats,
            "samples": [
                {
                    "index": i,
                    "name": s.label,
                    "key": s.key,
                    "scene_key": s.scene.key,
                    "composition": s.composition,
                }
                for i, s in enumerate(self.samples)
            ],
            "reference_summary": self.reference_summary.as_dict(),
            "reports": {name: r.as_dict() for name, r in self.reports.items()},
            "plans": [o.as_dict() for o in self.outcomes],
        }


def _column(outcomes: Sequence[PlanOutcome], n: int, planner: str, repeat: int, attr: str) -> np.ndarray:
    out = np.full(n, math.nan)
    for o in outcomes:
        if o.planner == planner and o.repeat == repeat:
            out[o.sample] = getattr(o, attr)
    if np.isnan(out).any() and attr != "lower_bound":
        raise UsageError(f"the study has no run {repeat} of planner {planner!r} for some samples")
    return out


def _summary(outcomes: Sequence[PlanOutcome], n: int, planner: str) -> PlannerSummary:
    g = _column(outcomes, n, planner, 0, "cost")
    t = _column(outcomes, n, planner, 0, "wall_time_s")
    lb = _column(outcomes, n, planner, 0, "lower_bound")
    finite = np.isfinite(g)
    return PlannerSummary(
        planner=planner,
        n_plans=n,
        n_solved=int(finite.sum()),
        mean_cost=float(np.mean(g[finite])) if finite.any() else math.nan,
        mean_wall_time_s=float(np.mean(t)) if n else math.nan,
        physical_gap=physical_gap(g, lb),
    )


def summarize(
    outcomes: Sequence[PlanOutcome], n_samples: int, reference: str, variants: Sequence[str], repeats: int
) -> tuple[PlannerSummary, dict[str, MetricsReport]]:
    """The reference summary and one :class:`MetricsReport` per variant from a study's plans.

    Args:
        outcomes: the plans (any order).
        n_samples: number of samples.
        reference: the reference planner's name.
        variants: the variant names.
        repeats: runs per sample and variant (0 or >= 2; repeats 0..repeats-1 feed the consistency).
    """
    g_ref = _column(outcomes, n_samples, reference, 0, "cost")
    t_ref = _column(outcomes, n_samples, reference, 0, "wall_time_s")
    reports: dict[str, MetricsReport] = {}
    for name in variants:
        g_var = _column(outcomes, n_samples, name, 0, "cost")
        t_var = _column(outcomes, n_samples, name, 0, "wall_time_s")
        cons = None
        if repeats >= 2:
            runs = np.stack([_column(outcomes, n_samples, name, r, "cost") for r in range(repeats)], axis=1)
            cons = consistency(list(runs))
        reports[name] = MetricsReport(
            variant=name,
            reference=reference,
            optimality=optimality(g_ref, g_var),
            time_gain=time_gain(t_ref, t_var),
            robustness=robustness(g_ref, g_var),
            consistency=cons,
            summary=_summary(outcomes, n_samples, name),
        )
    return _summary(outcomes, n_samples, reference), reports


def study_jobs(
    samples: Sequence[Sample],
    reference: str,
    variants: Sequence[str],
    options: Mapping[str, Any],
    *,
    seed: int,
    repeats: int,
    modules: str | None = None,
    keep_records: bool = False,
) -> list[PlanJob]:
    """The plans of a study: per sample the reference once, then each variant ``max(1, repeats)`` times."""
    jobs: list[PlanJob] = []
    for i, s in enumerate(samples):
        scene = s.scene.to_dict()
        key = s.key
        plan = [(reference, 0)] + [(v, r) for v in variants for r in range(max(1, repeats))]
        for planner, r in plan:
            jobs.append(
                PlanJob(
                    sample=i,
                    sample_key=key,
                    scene=scene,
                    composition=s.composition,
                    modules=modules,
                    planner=planner,
                    options=options[planner],
                    seed=int(seed),
                    repeat=r,
                    keep_record=keep_records,
                )
            )
    return jobs


def _as_sample(s: Any) -> Sample:
    if isinstance(s, Sample):
        return s
    if isinstance(s, tuple | list) and len(s) in (2, 3):
        return Sample(*s)
    raise UsageError(
        f"a study sample must be a Sample or a (scene, composition) pair, not {type(s).__name__}"
    )


def resolve_options(
    planners: Sequence[str], planner_options: Mapping[str, Any] | None, pm: Any
) -> dict[str, Any]:
    """Validated options per planner: given models are kept, dicts validated, missing ones the defaults.

    Raises:
        UnknownComponentError: an unknown planner name.
        UsageError: options for a planner that is not in the study.
        OptionsError: invalid option values.
    """
    from celltool.api import parse_options

    given = dict(planner_options or {})
    stray = sorted(set(given) - set(planners))
    if stray:
        raise UsageError(f"options given for planner(s) not in the study: {', '.join(stray)}")
    out: dict[str, Any] = {}
    for name in planners:
        cls = pm.get_planner(name)
        value = given.get(name)
        if value is None:
            out[name] = cls.Options()
        elif isinstance(value, cls.Options):
            out[name] = value
        elif isinstance(value, Mapping):
            out[name] = parse_options(cls.Options, value, component=f"planner {name!r}")
        else:
            raise UsageError(f"options of planner {name!r} must be a {cls.Options.__name__} or a dict")
    return out


def check_study(reference: str, variants: Sequence[str], repeats: int) -> None:
    """Check the planner names and repeat count of a study.

    Raises:
        UsageError: no variant, a variant equal to the reference or given twice, or ``repeats`` not 0
            and not at least 2.
    """
    variants = list(variants)
    if not variants:
        raise UsageError("a study needs at least one variant planner")
    if reference in variants:
        raise UsageError(f"the variant {reference!r} is the reference planner")
    if len(set(variants)) != len(variants):
        raise UsageError(f"a variant is given twice: {', '.join(variants)}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 0 or repeats == 1:
        raise UsageError(f"repeats must be 0 (no consistency) or at least 2, not {repeats!r}")


def run_study(
    samples: Sequence[Any],
    reference: str,
    variants: Sequence[str],
    *,
    planner_options: Mapping[str, Any] | None = None,
    seed: int = 0,
    repeats: int = 0,
    executor: Any = None,
    pm: Any = None,
    modules: str | None = None,
    keep_records: bool = False,
    on_result: Callable[[int, PlanOutcome], None] | None = None,
) -> StudyResult:
    """Plan every sample with the reference and the variants and compute the metrics.

    Args:
        samples: :class:`Sample` objects or ``(scene, composition text)`` pairs.
        reference: the reference planner (the paper's ``near-optimal``).
        variants: the planners compared with it (distinct, not the reference).
        planner_options: options per planner name (models or dicts); missing planners use defaults.
        seed: the user's seed; plan j's generator is ``derive_rng(seed, sample key, planner, repeat)``.
        repeats: runs per sample of each variant for the consistency (0 skips it; else at least 2); run
            0 also feeds O, T and R. The reference runs once per sample.
        executor: an object with ``map(fn, jobs, on_result=...)`` (e.g.
            :class:`celltool.parallel.LocalExecutor`); None runs in-process. Workers build their plugin
            manager from the environment (built-ins, entry points, ``CELLTOOL_LOAD_PLUGINS``).
        pm: the plugin manager used to check planner names and options (default: the environment's).
        modules: an alternative module library path for the compositions.
        keep_records: return a :class:`celltool.results.PlanRecord` (sampled trajectory) with each plan.
        on_result: ``on_result(job index, outcome)`` as plans finish (main process).

    Returns:
        The :class:`StudyResult`.

    Raises:
        UsageError: no samples, a bad repeat count, a variant equal to the reference or given twice.
        UnknownComponentError: an unknown planner name.
    """
    from celltool.parallel import LocalExecutor

    items = [_as_sample(s) for s in samples]
    if not items:
        raise UsageError("a study needs at least one sample")
    variants = list(variants)
    check_study(reference, variants, repeats)
    if pm is None:
        from celltool.plugins import get_plugin_manager

        pm = get_plugin_manager()
    options = resolve_options([reference, *variants], planner_options, pm)
    jobs = study_jobs(
        items,
        reference,
        variants,
        options,
        seed=seed,
        repeats=repeats,
        modules=modules,
        keep_records=keep_records,
    )
    runner = executor if executor is not None else LocalExecutor(1)
    outcomes = runner.map(run_plan_job, jobs, on_result=on_result)
    ref_summary, reports = summarize(outcomes, len(items), reference, variants, repeats)
    return StudyResult(
        reference=reference,
        variants=variants,
        samples=items,
        seed=int(seed),
        repeats=int(repeats),
        outcomes=list(outcomes),
        reference_summary=ref_summary,
        reports=reports,
    )

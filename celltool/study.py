"""Studies: plan a population of (design, scene) samples with a reference and variant planners.

:func:`run_study` is what ``celltool metrics`` runs: each sample is planned once by the reference planner
(the paper's ``near-optimal``) and ``max(1, repeats)`` times by each variant (only on the samples and
variants of a :class:`ConsistencyScope`, once elsewhere), on any executor, through the
evaluation service (:func:`celltool.evaluate.evaluate`); the estimators of :mod:`celltool.metrics` then
give one :class:`MetricsReport` per variant (optimality, time gain, robustness, consistency, the gap to
the physical limit).

Variants: a variant is a planner with option overrides, named ``PLANNER[@KEY=VALUE]...``
(:func:`parse_variant`; ``spline@sort=min-time@max_nodes=3``), so one study can compare option sets of
one planner. Its options are the planner's defaults, then the study's options for that planner (``-o
PLANNER.KEY=VALUE``), then the variant's own overrides (which win). The reference is a variant too.

Determinism: plan j of a study runs with the plan seed ``plan_seed(seed, sample key, variant, repeat)``
(:func:`celltool.evaluate.plan_seed`; for a plain variant the variant name is the planner name),
recorded as ``plan_seed`` in its outcome and result-file record: ``celltool plan --scene S --composition
C --planner P --seed <plan_seed>`` with the variant's options reproduces it exactly. The numbers depend
on the seed and the inputs only, never on the worker count, the engine, the order in which plans finish
or an interruption and resume. Plans share no result cache (each runs with an in-memory context of its
own), so wall times are comparable.

Phases: a study is :func:`prepare_study` (samples, variants and options checked, the jobs listed),
:func:`run_pending` (the jobs that a :class:`StudyState` does not hold yet, each handed to the caller's
commit callback as it finishes) and :func:`finish_study` (the metrics). A fresh study runs from the empty
state; ``celltool metrics --resume`` from the state read back from its result file
(:func:`resume_state`), which is the only difference between the two.

Errors: a plan whose planner raised is an outcome with status ``"error"``; it is no evidence about the
planner's motions, so a sample whose reference or variant run raised is left out of O, T and R, a run
that raised is left out of C, and every summary counts the errors apart from "no solution".
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.errors import ResultFileError, UsageError
from celltool.metrics import (
    Consistency,
    Interval,
    Metric,
    bootstrap_intervals,
    consistency,
    optimality,
    physical_gap,
    robustness,
    time_gain,
)

#: Separates a variant's planner and its options: ``spline@sort=min-time@max_nodes=3``.
VARIANT_SEP = "@"
#: Distinct error messages kept per planner and per study.
FIRST_ERRORS = 5
#: Testing hook: a study process exits (``os._exit``, as abruptly as a kill) right after its N-th commit.
ENV_EXIT_AFTER_COMMITS = "CELLTOOL_TEST_EXIT_AFTER_COMMITS"
#: The exit status of that injected exit.
INJECTED_EXIT_STATUS = 86

# ---------------------------------------------------------------------------------------- variants


@dataclass(frozen=True)
class ConsistencyScope:
    """Which runs feed the consistency C: the samples and the variants that are planned ``repeats`` times.

    The paper measures O, T and R over all its inputs run once and C over a subset run many times (100 of
    its 250 inputs, 20 runs each; A* not at all), which is what a scope expresses. Every other (sample,
    variant) pair is planned once (its run 0, which feeds O, T and R as always).

    Attributes:
        samples: the sample indices whose variants are repeated (sorted, distinct); None: every sample.
        variants: the variant names that are repeated; None: every variant. A variant outside it has no C.
    """

    samples: tuple[int, ...] | None = None
    variants: tuple[str, ...] | None = None

    def covers(self, variant: str, sample: int) -> bool:
        """Whether ``variant`` is repeated on ``sample``."""
        return (self.variants is None or variant in self.variants) and (
            self.samples is None or sample in self.samples
        )

    def runs(self, variant: str, sample: int, repeats: int) -> int:
        """How many times ``variant`` plans ``sample``: ``repeats`` where the scope covers it, else 1."""
        return max(1, repeats) if self.covers(variant, sample) else 1

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (``null`` for "every")."""
        return {
            "samples": None if self.samples is None else list(self.samples),
            "variants": None if self.variants is None else list(self.variants),
        }

    @property
    def is_full(self) -> bool:
        """Whether every sample and every variant is repeated (the default)."""
        return self.samples is None and self.variants is None


#: Every sample and every variant repeated: the default scope.
FULL_SCOPE = ConsistencyScope()


def consistency_scope(
    n_samples: int,
    variants: Sequence[str],
    *,
    n_consistency: int | str | None = None,
    consistency_variants: Sequence[str] | None = None,
    seed: int = 0,
) -> ConsistencyScope:
    """The scope of ``--consistency-samples N|A:B`` and ``--consistency-variants V1,V2``.

    ``N`` (an int or its text): a uniform draw of N samples without replacement from ``derive_rng(seed,
    "study", "consistency-samples")`` (sorted), reproducible and independent of the variants; right for
    a generated population, whose simple scenes come first. ``"A:B"``: the samples A..B-1 in the study's
    order (scene by scene, each with every composition), for a population file ordered on purpose.

    Raises:
        UsageError: N outside ``1..n_samples``, a malformed or empty range, or a name in
            ``consistency_variants`` that is not one of the study's variants.
    """
    samples = None
    if isinstance(n_consistency, str) and ":" in n_consistency:
        a, _, b = n_consistency.partition(":")
        try:
            lo, hi = int(a), int(b)
        except ValueError:
            lo, hi = 0, -1
        if not 0 <= lo < hi <= n_samples:
            raise UsageError(
                f"--consistency-samples A:B must be a range within the {n_samples} samples, not {n_consistency!r}"
            )
        samples = tuple(range(lo, hi))
    elif n_consistency is not None:
        try:
            count = int(n_consistency)
        except ValueError:
            count = 0
        if isinstance(n_consistency, bool) or not 1 <= count <= n_samples:
            raise UsageError(
                f"--consistency-samples must be between 1 and the {n_samples} samples (or A:B), "
                f"not {n_consistency}"
            )
        if count < n_samples:
            from celltool.hashing import derive_rng

            rng = derive_rng(int(seed), "study", "consistency-samples")
            samples = tuple(sorted(int(i) for i in rng.choice(n_samples, size=count, replace=False)))
    chosen = None
    if consistency_variants is not None:
        names = [parse_variant(v).name for v in consistency_variants]
        unknown = [v for v in names if v not in variants]
        if unknown:
            raise UsageError(
                f"--consistency-variants: {', '.join(unknown)} not among the variants ({', '.join(variants)})"
            )
        if len(set(names)) != len(names):
            raise UsageError("--consistency-variants names a variant twice")
        chosen = tuple(v for v in variants if v in names)
    if samples is not None and len(samples) == n_samples:
        samples = None
    return ConsistencyScope(samples, chosen)


@dataclass(frozen=True)
class Variant:
    """A planner with option overrides, compared in a study as one variant.

    Attributes:
        name: ``PLANNER[@KEY=VALUE]...`` as given (spaces around the parts removed): the variant's name
            in tables, JSON, result files and reports, and part of its plans' seeds.
        planner: the registered planner name.
        overrides: the ``KEY=VALUE`` items (the syntax of ``-o``: JSON values, dotted keys).
    """

    name: str
    planner: str
    overrides: tuple[str, ...] = ()


def parse_variant(text: str | Variant) -> Variant:
    """A variant from its name ``PLANNER[@KEY=VALUE]...`` (options separated by ``@``).

    Only the syntax is checked here; the planner and option names are checked by :func:`resolve_options`.

    Raises:
        UsageError: an empty planner name or an option that is not ``KEY=VALUE`` (``spline@``).
    """
    if isinstance(text, Variant):
        return text
    if not isinstance(text, str):
        raise UsageError(f"a variant must be a name PLANNER[@KEY=VALUE]..., not {type(text).__name__}")
    planner, *items = (part.strip() for part in text.strip().split(VARIANT_SEP))
    example = "e.g. spline@sort=min-time@max_nodes=3"
    if not planner:
        raise UsageError(f"variant {text!r} must be PLANNER[@KEY=VALUE]... ({example})")
    for item in items:
        key, sep, _ = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(
                f"variant {text!r}: option {item!r} must be KEY=VALUE (options separated by '@', {example})"
            )
    return Variant(VARIANT_SEP.join([planner, *items]), planner, tuple(items))


# ---------------------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class PlannerSummary:
    """Plain figures of one planner over the study's first runs (repeat 0).

    Attributes:
        planner: the variant's name.
        n_plans: plans made (repeat 0, one per sample).
        n_solved: plans with a motion.
        mean_cost: mean finite cost [s] (nan when none).
        mean_wall_time_s: mean planning wall time [s].
        physical_gap: ``g / LB_seq - 1`` (see :func:`physical_gap`).
        n_errors: plans that raised, over all runs (every repeat).
        n_runs: plans over all runs.
        errors_first: the first distinct error messages (at most :data:`FIRST_ERRORS`, in job order).
    """

    planner: str
    n_plans: int
    n_solved: int
    mean_cost: float
    mean_wall_time_s: float
    physical_gap: Metric
    n_errors: int = 0
    n_runs: int = 0
    errors_first: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "planner": self.planner,
            "n_plans": self.n_plans,
            "n_solved": self.n_solved,
            "mean_cost": float(self.mean_cost),
            "mean_wall_time_s": float(self.mean_wall_time_s),
            "physical_gap": self.physical_gap.as_dict(),
            "errors": self.n_errors,
            "runs": self.n_runs,
            "errors_first": list(self.errors_first),
        }


@dataclass(frozen=True)
class MetricsReport:
    """The paper's metrics of one variant against the reference (one row of its Table 1).

    Attributes:
        variant: the variant's name.
        reference: the reference's name.
        optimality: O (dimensionless).
        time_gain: T (dimensionless).
        robustness: R in [0, 1].
        consistency: C, or None when the study ran no repeats.
        summary: the variant's plain figures (with its error count).
        intervals: 95 % bootstrap intervals of ``"O"``, ``"T"``, ``"R"`` and (with repeats) ``"C"``.
        planner: the variant's planner.
    """

    variant: str
    reference: str
    optimality: Metric
    time_gain: Metric
    robustness: Metric
    consistency: Consistency | None
    summary: PlannerSummary
    intervals: dict[str, Interval] = field(default_factory=dict)
    planner: str = ""

    @property
    def errors(self) -> int:
        """Plans of the variant that raised (every repeat)."""
        return self.summary.n_errors

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form; every metric with its ``interval`` (None when not computed)."""

        def with_interval(d: dict[str, Any] | None, key: str) -> dict[str, Any] | None:
            if d is None:
                return None
            ci = self.intervals.get(key)
            return {**d, "interval": None if ci is None else ci.as_dict()}

        return {
            "variant": self.variant,
            "planner": self.planner or self.variant,
            "reference": self.reference,
            "optimality": with_interval(self.optimality.as_dict(), "O"),
            "time_gain": with_interval(self.time_gain.as_dict(), "T"),
            "robustness": with_interval(self.robustness.as_dict(), "R"),
            "consistency": with_interval(
                None if self.consistency is None else self.consistency.as_dict(), "C"
            ),
            "errors": self.summary.n_errors,
            "errors_first": list(self.summary.errors_first),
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
        planner: the registered planner name.
        variant: the variant's name (:class:`Variant`; the planner name for a plain variant).
        options: the variant's validated options.
        seed: the user's seed (the plan's own seed is :attr:`plan_seed`).
        repeat: repeat index (0 for the run used by O, T and R).
        keep_record: also return a :class:`celltool.results.PlanRecord` with the sampled trajectory.
        scene_key: the content hash of the scene (recorded with the plan).
    """

    sample: int
    sample_key: str
    scene: dict[str, Any]
    composition: str
    modules: str | None
    planner: str
    variant: str
    options: Any
    seed: int
    repeat: int
    keep_record: bool = False
    scene_key: str = ""

    @property
    def plan_seed(self) -> int:
        """The plan seed: ``plan_seed(seed, sample key, variant, repeat)``."""
        from celltool.evaluate import plan_seed

        return plan_seed(self.seed, self.sample_key, self.variant, self.repeat)

    @property
    def key(self) -> tuple[str, str, int]:
        """What identifies the plan in a study and its result file: (sample key, variant, repeat)."""
        return (self.sample_key, self.variant, self.repeat)

    def eval_job(self) -> Any:
        """The :class:`celltool.evaluate.EvalJob` of this plan (no shared cache)."""
        from celltool.evaluate import EvalJob, RobotSpec

        return EvalJob(
            robot=RobotSpec(composition=self.composition, modules=self.modules),
            scene=self.scene,
            planner=self.planner,
            options=self.options,
            seed=self.plan_seed,
            cache=None,
            keep_trajectory=self.keep_record,
            tag={"sample": self.sample, "variant": self.variant, "repeat": self.repeat},
        )


@dataclass
class PlanOutcome:
    """What one plan of a study produced.

    Attributes:
        sample: sample index.
        planner: the registered planner name.
        repeat: repeat index.
        status: ``"ok"``, ``"no solution"`` or ``"error"`` (the planner raised).
        cost: motion duration [s], inf without a motion.
        segments: segment durations [s].
        wall_time_s: planning wall time [s] (the planner call only: IK and motion planning).
        plan_seed: the integer seed of the plan context.
        lower_bound: LB_seq [s] over the plan's own IK graph, or nan when the planner has no IK
            settings to rebuild it from (or raised).
        message: why no motion was found, the error, or "".
        stats: the planner's figures.
        record: the plan record for result files, or None.
        cpu_time_s: CPU time of the plan and its bound [s].
        variant: the variant's name (the planner name when empty).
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
    cpu_time_s: float = math.nan
    variant: str = ""

    def __post_init__(self) -> None:
        if not self.variant:
            self.variant = self.planner

    @property
    def raised(self) -> bool:
        """True when the planner raised (status ``"error"``), as opposed to finding no motion."""
        from celltool.evaluate import STATUS_ERROR

        return self.status == STATUS_ERROR

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (without the record)."""
        return {
            "sample": self.sample,
            "variant": self.variant,
            "planner": self.planner,
            "repeat": self.repeat,
            "status": self.status,
            "cost": float(self.cost),
            "segments": [float(s) for s in self.segments],
            "wall_time_s": float(self.wall_time_s),
            "cpu_time_s": float(self.cpu_time_s),
            "plan_seed": int(self.plan_seed),
            "lower_bound": float(self.lower_bound),
            "message": self.message,
        }


def run_plan_job(job: PlanJob) -> PlanOutcome:
    """Run one plan of a study (in a worker or in-process) through the evaluation service.

    With ``keep_record`` a plan that raised gets a record too (status ``"error"``, its message, no
    trajectory): every plan of a study is stored, which is what a resumed study reads back.
    """
    from celltool.evaluate import evaluate, options_dict
    from celltool.results import PlanRecord

    outcome = evaluate(job.eval_job())
    record = outcome.record
    if record is None and job.keep_record:
        record = PlanRecord(
            planner=outcome.planner or job.planner,
            planner_version=outcome.planner_version,
            options=options_dict(job.options),
            seed=outcome.seed,
            status=outcome.status,
            cost=float(outcome.cost),
            wall_time_s=float(outcome.wall_s),
            stats=dict(outcome.stats),
            message=outcome.message,
            segments=np.asarray(outcome.segments, dtype=float),
        )
    if record is not None:
        record.stats = {
            **record.stats,
            "study": {
                "sample": job.sample,
                "sample_key": job.sample_key,
                "scene_key": job.scene_key,
                "composition": job.composition,
                "variant": job.variant,
                "repeat": job.repeat,
                "lower_bound": outcome.lower_bound,
                "cpu_time_s": outcome.cpu_s,
            },
        }
    return PlanOutcome(
        sample=job.sample,
        planner=job.planner,
        variant=job.variant,
        repeat=job.repeat,
        status=outcome.status,
        cost=float(outcome.cost),
        segments=list(outcome.segments),
        wall_time_s=float(outcome.wall_s),
        plan_seed=outcome.seed,
        lower_bound=float(outcome.lower_bound),
        message=outcome.message,
        stats=dict(outcome.stats),
        record=record,
        cpu_time_s=float(outcome.cpu_s),
    )


def _number(value: Any) -> float:
    """A float of a stored JSON number (canonical JSON writes inf and nan as strings); nan for None."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def outcome_from_record(record: Any) -> PlanOutcome:
    """The outcome of a study plan read back from a result file (the inverse of :func:`run_plan_job`).

    Costs, segments and times come back bit for bit (HDF5 floats and shortest-repr JSON numbers).

    Raises:
        ResultFileError: the record does not say which sample, variant and repeat it belongs to.
    """
    study = record.stats.get("study") if isinstance(record.stats, dict) else None
    if not isinstance(study, dict) or "sample" not in study:
        raise ResultFileError(f"plan {record.name} does not say which sample of a study it belongs to")
    try:
        sample, repeat = int(study["sample"]), int(study.get("repeat", 0))
    except (TypeError, ValueError):
        raise ResultFileError(f"plan {record.name} has a malformed study entry") from None
    return PlanOutcome(
        sample=sample,
        planner=record.planner,
        variant=str(study.get("variant") or record.planner),
        repeat=repeat,
        status=record.status,
        cost=float(record.cost),
        segments=[float(x) for x in np.asarray(record.segments, dtype=float)],
        wall_time_s=float(record.wall_time_s),
        plan_seed=-1 if record.seed is None else int(record.seed),
        lower_bound=_number(study.get("lower_bound")),
        message=record.message,
        stats={k: v for k, v in record.stats.items() if k != "study"},
        cpu_time_s=_number(study.get("cpu_time_s")),
    )


@dataclass
class StudyResult:
    """The outcome of :func:`run_study`.

    Attributes:
        reference: the reference's name.
        variants: the variants' names, in the order asked.
        samples: the samples.
        seed: the user's seed.
        repeats: runs per sample and variant for consistency (0: none).
        outcomes: every plan, in job order.
        reference_summary: the reference's plain figures.
        reports: one :class:`MetricsReport` per variant.
        planners: the planner of every variant (and of the reference), by name.
        scope: which samples and variants were repeated for C (:class:`ConsistencyScope`).
    """

    reference: str
    variants: list[str]
    samples: list[Sample]
    seed: int
    repeats: int
    outcomes: list[PlanOutcome]
    reference_summary: PlannerSummary
    reports: dict[str, MetricsReport]
    planners: dict[str, str] = field(default_factory=dict)
    scope: ConsistencyScope = FULL_SCOPE

    def costs(self, planner: str, repeat: int = 0) -> np.ndarray:
        """(n_samples,) costs [s] of one variant's runs of one repeat index (inf without a motion)."""
        return _column(self.outcomes, len(self.samples), planner, repeat, "cost")

    @property
    def errors(self) -> list[PlanOutcome]:
        """The plans that raised, in job order."""
        return [o for o in self.outcomes if o.raised]

    def errors_first(self) -> list[str]:
        """The first distinct error messages of the study (at most :data:`FIRST_ERRORS`)."""
        return _first_messages(self.errors)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form: settings, samples, the reference summary, the reports, errors and every plan."""
        return {
            "reference": self.reference,
            "variants": list(self.variants),
            "planners": dict(self.planners),
            "seed": self.seed,
            "repeats": self.repeats,
            "consistency_scope": self.scope.as_dict(),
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
            "errors": len(self.errors),
            "errors_first": self.errors_first(),
            "plans": [o.as_dict() for o in self.outcomes],
        }


def _first_messages(outcomes: Sequence[PlanOutcome]) -> list[str]:
    return list(dict.fromkeys(o.message for o in outcomes))[:FIRST_ERRORS]


def _column(outcomes: Sequence[PlanOutcome], n: int, name: str, repeat: int, attr: str) -> np.ndarray:
    out = np.full(n, math.nan)
    for o in outcomes:
        if o.variant == name and o.repeat == repeat:
            out[o.sample] = float(getattr(o, attr))
    if np.isnan(out).any() and attr != "lower_bound":
        raise UsageError(f"the study has no run {repeat} of {name!r} for some samples")
    return out


def _repeated_costs(
    outcomes: Sequence[PlanOutcome], n: int, name: str, repeats: int, covered: Sequence[int]
) -> list[np.ndarray]:
    """(n,) arrays of the costs of runs 0..repeats-1 of ``name`` that did not raise, for the ``covered``
    samples (empty arrays elsewhere, which the consistency estimators skip)."""
    got: dict[tuple[int, int], PlanOutcome] = {
        (o.sample, o.repeat): o for o in outcomes if o.variant == name and o.repeat < repeats
    }
    runs = [np.zeros(0) for _ in range(n)]
    for i in covered:
        row = []
        for r in range(repeats):
            o = got.get((i, r))
            if o is None:
                raise UsageError(f"the study has no run {r} of {name!r} for sample {i}")
            if not o.raised:
                row.append(float(o.cost))
        runs[i] = np.asarray(row, dtype=float)
    return runs


def _raised(outcomes: Sequence[PlanOutcome], n: int, name: str, repeat: int) -> np.ndarray:
    """(n,) bool: which samples' run ``repeat`` of ``name`` raised."""
    out = np.zeros(n, dtype=bool)
    for o in outcomes:
        if o.variant == name and o.repeat == repeat:
            out[o.sample] = o.raised
    return out


def _summary(outcomes: Sequence[PlanOutcome], n: int, name: str) -> PlannerSummary:
    g = _column(outcomes, n, name, 0, "cost")
    t = _column(outcomes, n, name, 0, "wall_time_s")
    lb = _column(outcomes, n, name, 0, "lower_bound")
    finite = np.isfinite(g)
    runs = [o for o in outcomes if o.variant == name]
    errors = [o for o in runs if o.raised]
    return PlannerSummary(
        planner=name,
        n_plans=n,
        n_solved=int(finite.sum()),
        mean_cost=float(np.mean(g[finite])) if finite.any() else math.nan,
        mean_wall_time_s=float(np.mean(t)) if n else math.nan,
        physical_gap=physical_gap(g, lb),
        n_errors=len(errors),
        n_runs=len(runs),
        errors_first=tuple(_first_messages(errors)),
    )


def bootstrap_rng(seed: int, variant: str) -> np.random.Generator:
    """The generator of a variant's bootstrap intervals: ``derive_rng(seed, "study", "bootstrap", variant)``."""
    from celltool.hashing import derive_rng

    return derive_rng(int(seed), "study", "bootstrap", variant)


def summarize(
    outcomes: Sequence[PlanOutcome],
    n_samples: int,
    reference: str,
    variants: Sequence[str],
    repeats: int,
    *,
    seed: int,
    planners: Mapping[str, str] | None = None,
    scope: ConsistencyScope = FULL_SCOPE,
) -> tuple[PlannerSummary, dict[str, MetricsReport]]:
    """The reference summary and one :class:`MetricsReport` per variant from a study's plans.

    A sample whose reference or variant run 0 raised is left out of that variant's O, T and R (their
    counts show it); runs that raised are left out of C. The intervals are percentile bootstrap
    intervals over the samples, from :func:`bootstrap_rng` ``(seed, variant)``.

    Args:
        outcomes: the plans (any order).
        n_samples: number of samples.
        reference: the reference's name.
        variants: the variants' names.
        repeats: runs per sample and variant (0 or >= 2; repeats 0..repeats-1 feed the consistency).
        seed: the user's seed (the intervals' generators derive from it).
        planners: the planner of each variant name (default: the name).
        scope: the samples and variants that were repeated; C is computed over the scope's samples
            (a variant outside it has no C), O, T and R over every sample.
    """
    g_ref = _column(outcomes, n_samples, reference, 0, "cost")
    t_ref = _column(outcomes, n_samples, reference, 0, "wall_time_s")
    err_ref = _raised(outcomes, n_samples, reference, 0)
    reports: dict[str, MetricsReport] = {}
    for name in variants:
        g_var = _column(outcomes, n_samples, name, 0, "cost")
        t_var = _column(outcomes, n_samples, name, 0, "wall_time_s")
        err_var = _raised(outcomes, n_samples, name, 0)
        use = ~(err_ref | err_var)
        # only hand-edited files hold non-positive times: such samples are left out of T
        timed = use & np.isfinite(t_ref) & (t_ref > 0) & np.isfinite(t_var) & (t_var > 0)
        cons = None
        runs = None
        if repeats >= 2 and (scope.variants is None or name in scope.variants):
            covered = range(n_samples) if scope.samples is None else scope.samples
            runs = _repeated_costs(outcomes, n_samples, name, repeats, covered)
            cons = consistency([runs[i] for i in covered])
        intervals = bootstrap_intervals(
            g_ref, g_var, t_ref, t_var, runs, use=use, timed=timed, rng=bootstrap_rng(seed, name)
        )
        reports[name] = MetricsReport(
            variant=name,
            reference=reference,
            optimality=optimality(g_ref[use], g_var[use]),
            time_gain=time_gain(t_ref[timed], t_var[timed]),
            robustness=robustness(g_ref[use], g_var[use]),
            consistency=cons,
            summary=_summary(outcomes, n_samples, name),
            intervals=intervals,
            planner=(planners or {}).get(name, name),
        )
    return _summary(outcomes, n_samples, reference), reports


def _as_sample(s: Any) -> Sample:
    if isinstance(s, Sample):
        return s
    if isinstance(s, tuple | list) and len(s) in (2, 3):
        return Sample(*s)
    raise UsageError(
        f"a study sample must be a Sample or a (scene, composition) pair, not {type(s).__name__}"
    )


def resolve_options(
    variants: Sequence[str | Variant], planner_options: Mapping[str, Any] | None, pm: Any
) -> dict[str, Any]:
    """Validated options per variant name: the planner's defaults, the options given for the planner,
    then the variant's own ``@KEY=VALUE`` overrides (which win).

    Args:
        variants: variant names or :class:`Variant` objects (the reference among them).
        planner_options: options per *planner* name (models or dicts), applied to every variant of that
            planner; missing planners use their defaults.
        pm: the plugin manager.

    Raises:
        UnknownComponentError: an unknown planner name.
        UsageError: options for a planner that is not in the study.
        OptionsError: invalid option names or values (of the planner or of a variant).
    """
    from celltool.api import parse_options
    from celltool.overrides import merge, parse_overrides

    parsed = [parse_variant(v) for v in variants]
    given = dict(planner_options or {})
    stray = sorted(set(given) - {v.planner for v in parsed})
    if stray:
        raise UsageError(f"options given for planner(s) not in the study: {', '.join(stray)}")
    base: dict[str, Any] = {}
    for planner in dict.fromkeys(v.planner for v in parsed):
        cls = pm.get_planner(planner)
        value = given.get(planner)
        if value is None:
            base[planner] = cls.Options()
        elif isinstance(value, cls.Options):
            base[planner] = value
        elif isinstance(value, Mapping):
            base[planner] = parse_options(cls.Options, value, component=f"planner {planner!r}")
        else:
            raise UsageError(f"options of planner {planner!r} must be a {cls.Options.__name__} or a dict")
    out: dict[str, Any] = {}
    for v in parsed:
        options = base[v.planner]
        if v.overrides:
            cls = pm.get_planner(v.planner)
            component = f"variant {v.name!r}"
            over = parse_overrides(v.overrides, cls.Options, component)
            options = parse_options(
                cls.Options, merge(options.model_dump(mode="python"), over), component=component
            )
        out[v.name] = options
    return out


def check_study(reference: str | Variant, variants: Sequence[str | Variant], repeats: int) -> None:
    """Check the variant names and repeat count of a study.

    Raises:
        UsageError: no variant, a malformed variant name, a variant equal to the reference or given
            twice, or ``repeats`` not 0 and not at least 2.
    """
    ref = parse_variant(reference).name
    names = [parse_variant(v).name for v in variants]
    if not names:
        raise UsageError("a study needs at least one variant planner")
    if ref in names:
        raise UsageError(f"the variant {ref!r} is the reference planner")
    if len(set(names)) != len(names):
        raise UsageError(f"a variant is given twice: {', '.join(names)}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 0 or repeats == 1:
        raise UsageError(f"repeats must be 0 (no consistency) or at least 2, not {repeats!r}")


def _check_distinct(variants: Sequence[Variant], options: Mapping[str, Any]) -> None:
    """Two variants with the same planner and options would be one variant measured twice."""
    from celltool.hashing import canonical_json

    seen: dict[tuple[str, str], str] = {}
    for v in variants:
        key = (v.planner, canonical_json(options[v.name]))
        if key in seen:
            raise UsageError(f"variant {v.name!r} has the same planner and options as {seen[key]!r}")
        seen[key] = v.name


# ---------------------------------------------------------------------------------------- phases


@dataclass(frozen=True)
class StudySetup:
    """What a study runs (phase 1, :func:`prepare_study`).

    Attributes:
        samples: the samples.
        reference: the reference variant.
        variants: the compared variants, in the order asked.
        options: the validated options of every variant (and the reference), by name.
        seed: the user's seed.
        repeats: runs per sample of each variant for C (0: none).
        jobs: every plan: per sample the reference once, then each variant ``max(1, repeats)`` times
            where ``scope`` covers the pair, else once.
        scope: the samples and variants repeated for C.
    """

    samples: list[Sample]
    reference: Variant
    variants: list[Variant]
    options: dict[str, Any]
    seed: int
    repeats: int
    jobs: list[PlanJob]
    scope: ConsistencyScope = FULL_SCOPE

    @property
    def planners(self) -> dict[str, str]:
        """The planner of every variant name (the reference included)."""
        return {v.name: v.planner for v in [self.reference, *self.variants]}


@dataclass
class StudyState:
    """What a study has committed: the outcome of every finished job, by job index.

    A fresh study runs from the empty state; a resumed one from :func:`resume_state`.
    """

    done: dict[int, PlanOutcome] = field(default_factory=dict)

    def pending(self, setup: StudySetup) -> list[int]:
        """The indices of the jobs still to run, in job order."""
        return [i for i in range(len(setup.jobs)) if i not in self.done]


def study_jobs(
    samples: Sequence[Sample],
    reference: str | Variant,
    variants: Sequence[str | Variant],
    options: Mapping[str, Any],
    *,
    seed: int,
    repeats: int,
    modules: str | None = None,
    keep_records: bool = False,
    scope: ConsistencyScope = FULL_SCOPE,
) -> list[PlanJob]:
    """The plans of a study: per sample the reference once, then each variant ``max(1, repeats)`` times
    where ``scope`` covers the (variant, sample) pair, else once."""
    ref = parse_variant(reference)
    parsed = [parse_variant(v) for v in variants]
    jobs: list[PlanJob] = []
    for i, s in enumerate(samples):
        scene = s.scene.to_dict()
        scene_key = s.scene.key
        key = s.key
        plan = [(ref, 0)] + [(v, r) for v in parsed for r in range(scope.runs(v.name, i, repeats))]
        for v, r in plan:
            jobs.append(
                PlanJob(
                    sample=i,
                    sample_key=key,
                    scene=scene,
                    composition=s.composition,
                    modules=modules,
                    planner=v.planner,
                    variant=v.name,
                    options=options[v.name],
                    seed=int(seed),
                    repeat=r,
                    keep_record=keep_records,
                    scene_key=scene_key,
                )
            )
    return jobs


def prepare_study(
    samples: Sequence[Any],
    reference: str | Variant,
    variants: Sequence[str | Variant],
    *,
    planner_options: Mapping[str, Any] | None = None,
    seed: int = 0,
    repeats: int = 0,
    pm: Any = None,
    modules: str | None = None,
    keep_records: bool = False,
    scope: ConsistencyScope = FULL_SCOPE,
) -> StudySetup:
    """Phase 1: check the samples, variants and options, and list the study's jobs (no plan runs).

    Raises:
        UsageError: no samples, a bad repeat count, a malformed variant, a variant equal to the reference,
            given twice or with the same planner and options as another; a scope without repeats, or
            naming samples or variants the study does not have.
        UnknownComponentError: an unknown planner name.
        OptionsError: an unknown option or a bad value (of ``planner_options`` or of a variant).
    """
    items = [_as_sample(s) for s in samples]
    if not items:
        raise UsageError("a study needs at least one sample")
    check_study(reference, variants, repeats)
    ref = parse_variant(reference)
    parsed = [parse_variant(v) for v in variants]
    if pm is None:
        from celltool.plugins import get_plugin_manager

        pm = get_plugin_manager()
    options = resolve_options([ref, *parsed], planner_options, pm)
    _check_distinct([ref, *parsed], options)
    _check_scope(scope, len(items), [v.name for v in parsed], repeats)
    jobs = study_jobs(
        items,
        ref,
        parsed,
        options,
        seed=seed,
        repeats=repeats,
        modules=modules,
        keep_records=keep_records,
        scope=scope,
    )
    return StudySetup(items, ref, parsed, options, int(seed), int(repeats), jobs, scope)


def _check_scope(scope: ConsistencyScope, n_samples: int, variants: Sequence[str], repeats: int) -> None:
    if scope.is_full:
        return
    if repeats < 2:
        raise UsageError(
            "a consistency scope (--consistency-samples, --consistency-variants) needs --repeats"
        )
    if scope.samples is not None and (
        not scope.samples
        or list(scope.samples) != sorted(set(scope.samples))
        or not all(0 <= i < n_samples for i in scope.samples)
    ):
        raise UsageError(f"the consistency samples must be distinct sorted indices below {n_samples}")
    if scope.variants is not None and not set(scope.variants) <= set(variants):
        raise UsageError("the consistency variants must be variants of the study")


def resume_state(setup: StudySetup, records: Sequence[Any]) -> StudyState:
    """The state of a study from the plan records its result file holds.

    Raises:
        UsageError: a stored plan that is not one of the study's jobs (another population, variant,
            repeat count or seed).
        ResultFileError: a record without its study entry, or a job stored twice.
    """
    index = {job.key: i for i, job in enumerate(setup.jobs)}
    state = StudyState()
    for record in records:
        outcome = outcome_from_record(record)
        key = str(record.stats["study"].get("sample_key", ""))
        i = index.get((key, outcome.variant, outcome.repeat))
        if i is None or setup.jobs[i].sample != outcome.sample:
            raise UsageError(
                f"the file holds a plan of another study (plan {record.name}: {outcome.variant} run "
                f"{outcome.repeat} of a sample that is not this study's)"
            )
        if outcome.plan_seed != setup.jobs[i].plan_seed:
            raise UsageError(f"the file holds a plan made with another seed (plan {record.name})")
        if i in state.done:
            raise ResultFileError(
                f"the file holds run {outcome.repeat} of {outcome.variant} on sample {outcome.sample} twice"
            )
        state.done[i] = outcome
    return state


def _exit_after_commits() -> int | None:
    raw = os.environ.get(ENV_EXIT_AFTER_COMMITS, "").strip()
    return int(raw) if raw.isdigit() else None


def run_pending(
    setup: StudySetup,
    state: StudyState,
    *,
    executor: Any = None,
    on_result: Callable[[int, PlanOutcome], None] | None = None,
) -> StudyState:
    """Phase 2: run the jobs the state does not hold, adding each outcome to it as it finishes.

    Args:
        setup: the study.
        state: what is committed already (:class:`StudyState` () for a fresh study); updated in place.
        executor: an executor with ``imap`` (:mod:`celltool.parallel`); None runs in-process.
        on_result: the commit: ``on_result(job index, outcome)`` as each plan finishes, in the calling
            process (``celltool metrics --out`` appends the plan to its result file there).

    Returns:
        ``state``, now holding every job.
    """
    from celltool.parallel import LocalExecutor
    from celltool.results import pause_after_commit

    pending = state.pending(setup)
    runner = executor if executor is not None else LocalExecutor(1)
    stop_after = _exit_after_commits()
    commits = 0
    for position, outcome in runner.imap(run_plan_job, [setup.jobs[i] for i in pending]):
        index = pending[position]
        state.done[index] = outcome
        if on_result is not None:
            on_result(index, outcome)
        commits += 1
        if stop_after is not None and commits >= stop_after:
            os._exit(INJECTED_EXIT_STATUS)
        pause_after_commit(commits)  # the injected pause of the tests (celltool.results)
    return state


def finish_study(setup: StudySetup, state: StudyState) -> StudyResult:
    """Phase 3: the metrics of a study whose every job is in ``state``.

    Raises:
        UsageError: a job is missing from the state.
    """
    missing = state.pending(setup)
    if missing:
        raise UsageError(f"the study has {len(missing)} plan(s) still to run")
    outcomes = [state.done[i] for i in range(len(setup.jobs))]
    names = [v.name for v in setup.variants]
    planners = setup.planners
    ref_summary, reports = summarize(
        outcomes,
        len(setup.samples),
        setup.reference.name,
        names,
        setup.repeats,
        seed=setup.seed,
        planners=planners,
        scope=setup.scope,
    )
    return StudyResult(
        reference=setup.reference.name,
        variants=names,
        samples=setup.samples,
        seed=setup.seed,
        repeats=setup.repeats,
        outcomes=outcomes,
        reference_summary=ref_summary,
        reports=reports,
        planners=planners,
        scope=setup.scope,
    )


def run_study(
    samples: Sequence[Any],
    reference: str | Variant,
    variants: Sequence[str | Variant],
    *,
    planner_options: Mapping[str, Any] | None = None,
    seed: int = 0,
    repeats: int = 0,
    executor: Any = None,
    pm: Any = None,
    modules: str | None = None,
    keep_records: bool = False,
    on_result: Callable[[int, PlanOutcome], None] | None = None,
    scope: ConsistencyScope = FULL_SCOPE,
) -> StudyResult:
    """Plan every sample with the reference and the variants and compute the metrics.

    The three phases from the empty state: :func:`prepare_study`, :func:`run_pending`,
    :func:`finish_study`.

    Args:
        samples: :class:`Sample` objects or ``(scene, composition text)`` pairs.
        reference: the reference variant (the paper's ``near-optimal``).
        variants: the variants compared with it: names ``PLANNER[@KEY=VALUE]...`` or :class:`Variant`
            objects (distinct, not the reference).
        planner_options: options per planner name (models or dicts), for every variant of that planner;
            a variant's own overrides win over them. Missing planners use defaults.
        seed: the user's seed; plan j's generator is ``derive_rng(seed, sample key, variant, repeat)``.
        repeats: runs per sample of each variant for the consistency (0 skips it; else at least 2); run
            0 also feeds O, T and R. The reference runs once per sample.
        executor: an executor (e.g. :class:`celltool.parallel.LocalExecutor`); None runs in-process.
            Workers build their plugin manager from the environment (built-ins, entry points,
            ``CELLTOOL_LOAD_PLUGINS``).
        pm: the plugin manager used to check planner names and options (default: the environment's).
        modules: an alternative module library path for the compositions.
        keep_records: return a :class:`celltool.results.PlanRecord` (sampled trajectory) with each plan.
        on_result: ``on_result(job index, outcome)`` as plans finish (main process).
        scope: which samples and variants are repeated for C (default all; see
            :func:`consistency_scope`).

    Returns:
        The :class:`StudyResult`.

    Raises:
        UsageError: no samples, a bad repeat count, a variant equal to the reference or given twice.
        UnknownComponentError: an unknown planner name.
    """
    setup = prepare_study(
        samples,
        reference,
        variants,
        planner_options=planner_options,
        seed=seed,
        repeats=repeats,
        pm=pm,
        modules=modules,
        keep_records=keep_records,
        scope=scope,
    )
    state = run_pending(setup, StudyState(), executor=executor, on_result=on_result)
    return finish_study(setup, state)

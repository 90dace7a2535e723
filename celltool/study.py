"""Studies: plan a population of (design, scene) samples with a reference and variant planners.

:func:`run_study` is what ``celltool metrics`` runs: each sample is planned once by the reference planner
(the paper's ``near-optimal``) and ``max(1, repeats)`` times by each variant, on any executor, through the
evaluation service (:func:`celltool.evaluate.evaluate`); the estimators of :mod:`celltool.metrics` then
give one :class:`MetricsReport` per variant (optimality, time gain, robustness, consistency, the gap to
the physical limit).

Determinism: plan j of a study runs with the plan seed ``plan_seed(seed, sample key, planner, repeat)``
(:func:`celltool.evaluate.plan_seed`), recorded as ``plan_seed`` in its outcome and result-file record:
``celltool plan --scene S --composition C --planner P --seed <plan_seed>`` with the study's planner
options reproduces it exactly. The numbers depend on the seed and the inputs only, never on the worker
count, the engine or the order in which plans finish. Plans share no result cache (each runs with an
in-memory context of its own), so wall times are comparable.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.errors import UsageError
from celltool.metrics import Consistency, Metric, consistency, optimality, physical_gap, robustness, time_gain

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
    options: Any
    seed: int
    repeat: int
    keep_record: bool = False
    scene_key: str = ""

    @property
    def plan_seed(self) -> int:
        """The plan seed: ``plan_seed(seed, sample key, planner, repeat)``."""
        from celltool.evaluate import plan_seed

        return plan_seed(self.seed, self.sample_key, self.planner, self.repeat)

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
            tag={"sample": self.sample, "planner": self.planner, "repeat": self.repeat},
        )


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
    cpu_time_s: float = math.nan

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
            "cpu_time_s": float(self.cpu_time_s),
            "plan_seed": int(self.plan_seed),
            "lower_bound": float(self.lower_bound),
            "message": self.message,
        }


def run_plan_job(job: PlanJob) -> PlanOutcome:
    """Run one plan of a study (in a worker or in-process) through the evaluation service."""
    from celltool.evaluate import evaluate

    outcome = evaluate(job.eval_job())
    record = outcome.record
    if record is not None:
        record.stats = {
            **record.stats,
            "study": {
                "sample": job.sample,
                "sample_key": job.sample_key,
                "scene_key": job.scene_key,
                "composition": job.composition,
                "repeat": job.repeat,
                "lower_bound": outcome.lower_bound,
            },
        }
    return PlanOutcome(
        sample=job.sample,
        planner=job.planner,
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
        scene_key = s.scene.key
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
                    scene_key=scene_key,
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

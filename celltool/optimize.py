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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:  # pragma: no cover
    from celltool.api import Options
    from celltool.evaluate import CacheSpec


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

"""The built-in optimizer ``hierarchical-elimination``: every composition of a design space through a chain
of elimination criteria of increasing cost, the survivors planned in ascending order of their exact
sequence lower bound with branch and bound, the time-optimal composition returned (docs/elimination.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import Field, model_validator

import celltool
from celltool.api import ComponentOptions, Options

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from celltool.evaluate import EvalJob, Outcome
    from celltool.optimize import OptimizationResult, OptimizerContext
    from celltool.parallel.base import Executor
    from celltool.robot.space import DesignSpace
    from celltool.scene import Scene

DEFAULT_CRITERIA = ("motors", "reach", "wrist-centre", "rank", "ik", "payload")


class EliminationOptions(Options):
    """Options of ``hierarchical-elimination``.

    Attributes:
        criteria: the chain, cheapest first (registered criterion names).
        criterion_options: options per criterion name (e.g. ``{"rank": {"min_rank": 4}}``).
        top: K, the number of best compositions kept (with their full plans).
        exhaustive: plan every survivor (no pruning by the bound), to check or measure the pruning.
        plan_window: the most plans in flight during the branch and bound (None: the executor's worker
            count). The rows do not depend on it (the bound decides from earlier survivors' results
            only); a larger window only starts more speculative plans.
        block: compositions per screening job.
        window: screening jobs in flight (None: the executor's default).
        range: ``[a, b)`` ranks of the design space to eliminate (None: all of it).
        sample: eliminate a uniform sample of this many compositions instead (drawn from the user seed).
        consistency_top: re-plan the N best ``repeats`` times and report their consistency (0: none).
        repeats: M, the re-plans per composition for the consistency.
        keep_plans: re-plan the top K with their trajectories for the result file.
    """

    criteria: tuple[str, ...] = DEFAULT_CRITERIA
    criterion_options: dict[str, dict[str, Any]] = Field(default_factory=dict)
    top: int = Field(default=10, ge=1, le=100_000)
    exhaustive: bool = False
    plan_window: int | None = Field(default=None, ge=1, le=100_000)
    block: int = Field(default=500, ge=1, le=1_000_000)
    window: int | None = Field(default=None, ge=1)
    range: tuple[int, int] | None = None
    sample: int | None = Field(default=None, ge=1)
    consistency_top: int = Field(default=0, ge=0)
    repeats: int = Field(default=0, ge=0)
    keep_plans: bool = True

    @model_validator(mode="after")
    def _check(self) -> EliminationOptions:
        if self.range is not None and self.sample is not None:
            raise ValueError("range and sample are exclusive")
        if self.range is not None and not 0 <= self.range[0] < self.range[1]:
            raise ValueError(f"range must be a < b with a >= 0, got {self.range[0]}:{self.range[1]}")
        if bool(self.consistency_top) != bool(self.repeats):
            raise ValueError("consistency_top and repeats go together")
        if self.repeats == 1:
            raise ValueError("repeats must be at least 2 for a consistency")
        return self


class HierarchicalElimination:
    """Hierarchical elimination with exact geometric bounds and branch and bound (see the module)."""

    name: ClassVar[str] = "hierarchical-elimination"
    version: ClassVar[str] = "2"
    Options: ClassVar[type[Options]] = EliminationOptions

    def optimize(
        self,
        space: DesignSpace,
        scene: Scene,
        evaluate: Callable[[EvalJob], Outcome],
        options: ComponentOptions,
        *,
        executor: Executor,
        rng: np.random.Generator,
        context: OptimizerContext,
    ) -> OptimizationResult:
        from celltool.elimination.run import eliminate

        return eliminate(space, scene, evaluate, options, executor=executor, rng=rng, context=context)


@celltool.hookimpl
def celltool_register_optimizers(register: Any) -> None:
    """Register ``hierarchical-elimination``."""
    register(HierarchicalElimination)

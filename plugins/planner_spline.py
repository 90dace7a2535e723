"""The spline motion-level planner: the greedy variant with two-stage VP-STO.

The source paper's Algorithm 2 (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025): start at the IK solution of
the first task pose with the smallest norm; for every next pose, sort the end values of every way to
every IK solution of that pose by distance (``SortDistance``: Euclidean by default, the exact minimum
time as an option) and take the first one that connects. A connection is VP-STO twice:

1. a short feasibility run (``stage1``: small population, few iterations, a large step size, stopping
   at the first valid candidate);
2. a long optimizing run (``stage2``) warm-started from the stage-1 result; the connection's duration is
   the shorter valid result of the two stages.

The chosen trajectory of every segment is confirmed by the dense validator (carried box included).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

import celltool
from celltool.api import MotionProblem, MotionResult, parse_options
from celltool.motion.vpsto import VPSTOOptions
from celltool.planning.greedy import GreedyOptions

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import EdgeEvaluation, PlanContext

#: Stage 1: a short feasibility run (assumption after the paper: pop 25, <= 30 iterations, sigma 10-30).
STAGE1 = VPSTOOptions(
    n_via=5, n_eval=100, pop_size=25, max_iter=30, sigma_init=15.0, stop_at_first_feasible=True
)
#: Stage 2: the optimizing run, warm-started from stage 1 (a local refinement, hence the small step);
#: the paper's range (pop 50-100, 300-1000 iterations). It usually ends early, when the best cost
#: stalls (``tolfunhist``): the embedded default plan (4 boxes, 7 segments) takes about 45 s on 2 cores.
STAGE2 = VPSTOOptions(n_via=5, n_eval=100, pop_size=50, max_iter=300, sigma_init=1.0)


class SplineOptions(GreedyOptions):
    """Options of the ``spline`` planner: those of every greedy planner (``ik``, ``sort``,
    ``max_candidates``, ``max_nodes``; see :class:`celltool.planning.greedy.GreedyOptions`), and:

    Attributes:
        stage1: VP-STO settings of the feasibility run (nested: ``-o stage1.max_iter=20``).
        stage2: VP-STO settings of the optimizing run (nested: ``-o stage2.max_iter=300``).
    """

    stage1: VPSTOOptions = STAGE1
    stage2: VPSTOOptions = STAGE2


class SplinePlanner:
    """Greedy sequence of two-stage VP-STO connections (the paper's spline variant)."""

    name = "spline"
    version = "1"
    Options = SplineOptions

    def plan(
        self, problem: MotionProblem, options: celltool.Options, *, context: PlanContext
    ) -> MotionResult:
        """Plan the motion through every task pose of ``problem.scene``.

        Args:
            problem: the robot and the scene.
            options: :class:`SplineOptions` (or a mapping of them).
            context: the :class:`celltool.PlanContext` of this plan (seed, cache, IK sets, edges).

        Returns:
            The :class:`MotionResult`; stats include ``candidates`` and ``tried`` per segment,
            ``vpsto_runs`` and ``ik_solutions``.
        """
        from celltool.planning.context import require_context
        from celltool.planning.greedy import plan_greedy

        if not isinstance(options, SplineOptions):
            options = parse_options(SplineOptions, options, component=self.name)
        ctx = require_context(context)
        label = f"{self.name}/{self.version}"

        def connect(k: int, qs: np.ndarray, q_end: np.ndarray) -> EdgeEvaluation | None:
            first = ctx.vpsto_edge(k, qs, q_end, options.stage1, stage="feasibility", planner=label)
            if not first.valid:
                return None
            second = ctx.vpsto_edge(
                k, qs, q_end, options.stage2, stage="optimize", planner=label, warm_start=first.via_points
            )
            if second.valid and second.T <= first.T and ctx.accept(k, second):
                return second
            return first

        result = plan_greedy(ctx, connect, **options.search_arguments())
        result.stats["planner"] = self.name
        return result


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``spline`` planner."""
    register(SplinePlanner)

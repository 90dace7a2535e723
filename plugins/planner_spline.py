"""The spline motion-level planner: the greedy variant with two-stage VP-STO.

The source paper's Algorithm 2 (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025): start at the IK solution of
the first task pose with the smallest norm; for every next pose, sort the end values of every way to
every IK solution of that pose by distance (``SortDistance``) and take the first one that connects. A
connection is VP-STO twice:

1. a short feasibility run (``stage1``: small population, few iterations, a large step size, stopping
   at the first valid candidate);
2. a long optimizing run (``stage2``) warm-started from the stage-1 result; the connection's duration is
   the shorter valid result of the two stages.

That is ``-o preset=paper``. The default preset (``best``) changes what the paper leaves open, each
measured (docs/planners.md, "Presets"): candidates are ordered by their exact lower bound plus the
bound of the rest of the motion (``sort=lookahead``, and the start node likewise), and a connection is
the shortest valid of the way's time-optimal trapezoid at its exact bound (``bound``), its direct
joint-space path timed by TOPP-RA (``direct``), the two stages, stage 2 warm-started from the direct
path when it is valid (``warm_start=direct``), and the two stages' path timed by TOPP-RA
(``retime_vpsto``: VP-STO's equal-duration spline segments cannot follow a joint's accelerate-cruise-brake
profile, TOPP-RA can).

The chosen trajectory of every segment is confirmed by the dense validator (carried box included).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Literal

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


#: Label of the two-stage VP-STO connection in "edge" cache keys. It stays ``spline/1`` across planner
#: versions while the connection computes the same thing (version 2 changed which candidates are
#: connected, not a connection), so the ``paper`` preset reproduces version 1 bit for bit.
EDGE_LABEL = "spline/1"


class SplineOptions(GreedyOptions):
    """Options of the ``spline`` planner: those of every greedy planner (``preset``, ``ik``, ``sort``,
    ``start``, ``best_of``, ``bound``, ``direct``, ``retime``, ``max_candidates``, ``max_nodes``,
    ``failure_budget``; see :class:`celltool.planning.greedy.GreedyOptions`), and:

    Attributes:
        stage1: VP-STO settings of the feasibility run (nested: ``-o stage1.max_iter=20``).
        stage2: VP-STO settings of the optimizing run (nested: ``-o stage2.max_iter=300``).
        warm_start: where stage 2 starts: ``stage1`` (the feasibility run's result, the paper's) or
            ``direct`` (the TOPP-RA-timed direct path when it is valid, stage 1 skipped; else stage 1).
            None: the preset's (``best``: ``direct``; ``paper``: ``stage1``).
        retime_vpsto: also time the path of the two stages' result by TOPP-RA
            (:meth:`celltool.PlanContext.retimed_edge`, settings ``retime``) and keep the shorter valid
            one. None: the preset's (``best``: true; ``paper``: false).
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "best": {**GreedyOptions.PRESETS["best"], "warm_start": "direct", "retime_vpsto": True},
        "paper": {**GreedyOptions.PRESETS["paper"], "warm_start": "stage1", "retime_vpsto": False},
    }

    stage1: VPSTOOptions = STAGE1
    stage2: VPSTOOptions = STAGE2
    warm_start: Literal["stage1", "direct"] | None = None
    retime_vpsto: bool | None = None


class SplinePlanner:
    """Greedy sequence of two-stage VP-STO connections (the paper's spline variant)."""

    name = "spline"
    #: 3: the two stages' path timed by TOPP-RA too (``retime_vpsto``, the best preset).
    version = "3"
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
            The :class:`MotionResult`; stats include ``candidates``, ``tried``, ``connected`` and
            ``connection`` per segment (the chosen connection: ``bound``, ``direct``, ``optimize``,
            ``optimize-direct``, ``feasibility`` or ``vpsto-toppra``), ``vpsto_runs`` and ``ik_solutions``.
        """
        from celltool.motion.bounds import min_time
        from celltool.planning.context import require_context
        from celltool.planning.greedy import plan_greedy

        if not isinstance(options, SplineOptions):
            options = parse_options(SplineOptions, options, component=self.name)
        ctx = require_context(context)
        shared = options.shared_connections(ctx)
        from_direct = options.setting("warm_start") == "direct"
        retime_vpsto = bool(options.setting("retime_vpsto"))
        v, a = ctx.robot.v_max, ctx.robot.a_max

        def connect(k: int, qs: np.ndarray, q_end: np.ndarray) -> EdgeEvaluation | None:
            made: list[EdgeEvaluation] = []

            def shared_candidate(make: Any) -> Callable[[], EdgeEvaluation]:
                def run() -> EdgeEvaluation:
                    made.append(make(k, qs, q_end))
                    return made[-1]

                return run

            def two_stage() -> EdgeEvaluation | None:
                direct = next((ev for ev in made if ev.stage == "direct-toppra" and ev.valid), None)
                if from_direct and direct is not None and direct.trajectory is not None and direct.T > 0.0:
                    times = np.linspace(0.0, direct.T, options.stage2.n_via + 1)[1:-1]
                    warm = np.asarray(direct.trajectory.sample(times)[0], dtype=float)
                    return ctx.vpsto_edge(
                        k,
                        qs,
                        q_end,
                        options.stage2,
                        stage="optimize-direct",
                        planner=EDGE_LABEL,
                        warm_start=warm,
                    )
                first = ctx.vpsto_edge(k, qs, q_end, options.stage1, stage="feasibility", planner=EDGE_LABEL)
                if not first.valid:
                    return None
                second = ctx.vpsto_edge(
                    k,
                    qs,
                    q_end,
                    options.stage2,
                    stage="optimize",
                    planner=EDGE_LABEL,
                    warm_start=first.via_points,
                )
                if second.valid and second.T <= first.T and ctx.accept(k, second):
                    return second
                return first

            stages: list[EdgeEvaluation | None] = []

            def two_stage_run() -> EdgeEvaluation | None:
                stages.append(two_stage())
                return stages[-1]

            def retimed() -> EdgeEvaluation | None:
                # best_valid runs the candidates in order: the two stages have run (None: no motion)
                source = stages[-1]
                return None if source is None else ctx.retimed_edge(k, source, options.retime)

            lower = float(min_time(q_end - qs, v, a))
            candidates = [*(shared_candidate(m) for m in shared), two_stage_run]
            if retime_vpsto:
                candidates.append(retimed)
            return ctx.best_valid(k, candidates, lower)

        result = plan_greedy(ctx, connect, **options.search_arguments())
        result.stats["planner"] = self.name
        result.stats["preset"] = options.preset
        return result


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``spline`` planner."""
    register(SplinePlanner)

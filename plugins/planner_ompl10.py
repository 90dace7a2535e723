"""The OMPL-10 motion-level planner: the greedy variant with AIT* and TOPP-RA.

The source paper's OMPL-10 variant (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025): the greedy loop of the
spline planner (minimal-norm start, Extend, SortDistance), where a connection is a joint-space path
found by AIT* (Strub & Gammell 2020, OMPL 1.7) within a time limit (10 s per connection, configurable),
timed by TOPP-RA (Pham & Pham 2018) under velocity, acceleration and torque limits with the carried box.
A candidate is omitted when AIT* finds no exact path in time, when TOPP-RA cannot time it, or when the
timed motion collides (after the retimer's refinements) or fails the dense validator.

AIT* plans in a real vector space whose bounds contain both end points, so the chosen way is kept.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

import celltool
from celltool.api import MotionProblem, MotionResult, parse_options
from celltool.motion.aitstar import AITOptions
from celltool.motion.retime import RetimeOptions
from celltool.planning.greedy import GreedyOptions

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import PlanContext


class OMPL10Options(GreedyOptions):
    """Options of the ``ompl10`` planner: those of every greedy planner (``ik``, ``sort``,
    ``max_candidates``, ``max_nodes``; see :class:`celltool.planning.greedy.GreedyOptions`), and:

    Attributes:
        ait: AIT* settings (nested: ``-o ait.time_limit=2``); the paper's limit is 10 s per connection.
        retime: TOPP-RA settings (nested: ``-o retime.gridpoints=300``).
    """

    ait: AITOptions = AITOptions()
    retime: RetimeOptions = RetimeOptions()


class OMPL10Planner:
    """Greedy sequence of AIT* paths timed by TOPP-RA (the paper's OMPL-10 variant)."""

    name = "ompl10"
    version = "1"
    Options = OMPL10Options

    def plan(
        self, problem: MotionProblem, options: celltool.Options, *, context: PlanContext
    ) -> MotionResult:
        """Plan the motion through every task pose of ``problem.scene``.

        Args:
            problem: the robot and the scene.
            options: :class:`OMPL10Options` (or a mapping of them).
            context: the :class:`celltool.PlanContext` of this plan (seed, cache, IK sets, edges).

        Returns:
            The :class:`MotionResult`; stats include ``candidates`` and ``tried`` per segment,
            ``connections`` (AIT* + TOPP-RA runs computed), ``ait_iterations`` and ``ik_solutions``.
        """
        from celltool.planning.context import require_context
        from celltool.planning.greedy import plan_greedy

        if not isinstance(options, OMPL10Options):
            options = parse_options(OMPL10Options, options, component=self.name)
        ctx = require_context(context)
        label = f"{self.name}/{self.version}"
        ait_iterations: list[int] = []

        def connect(k: int, qs: np.ndarray, q_end: np.ndarray) -> Any:
            key = ctx.edge_key(
                k,
                qs,
                q_end,
                {"ait": options.ait, "retime": options.retime},
                stage="ait-toppra",
                planner=label,
            )
            ev = ctx.cached_edge(key, lambda edge_rng: _connect(ctx, k, qs, q_end, options, edge_rng))
            ait_iterations.append(int(ev.extra.get("iterations", 0)))
            return ev if ev.valid else None

        result = plan_greedy(ctx, connect, **options.search_arguments())
        result.stats["planner"] = self.name
        result.stats["ait_iterations"] = ait_iterations
        return result


def _connect(
    ctx: Any, k: int, qs: np.ndarray, q_end: np.ndarray, options: OMPL10Options, rng: np.random.Generator
) -> Any:
    """One AIT* + TOPP-RA connection of segment ``k`` (an :class:`EdgeEvaluation`)."""
    from celltool.motion import aitstar, retime
    from celltool.planning.context import EdgeEvaluation

    checker = ctx.checker(k)
    seed = int(rng.integers(1, 2**31 - 1))
    found = aitstar.plan_path(qs, q_end, checker, options.ait, seed)
    extra = {"iterations": int(found.iterations), "seed": seed, "ait_time_s": float(found.time_s)}
    path = found.path
    if not (found.solved and found.exact) or path is None:
        return EdgeEvaluation.infeasible("AIT* found no exact path in time", stage="ait-toppra", **extra)
    path = np.asarray(path, dtype=float)
    traj = retime.retime_checked(path, ctx.robot, checker, checker.payload, options.retime)
    if traj is None:
        return EdgeEvaluation.infeasible(
            "TOPP-RA could not time the path collision-free", stage="ait-toppra", **extra
        )
    extra["waypoints"] = int(path.shape[0])
    return EdgeEvaluation(
        T=float(traj.duration),
        cost=float(traj.duration),
        n_c=0,
        valid=True,
        trajectory=traj,
        iterations=extra["iterations"],
        stage="ait-toppra",
        extra=extra,
    )


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``ompl10`` planner."""
    register(OMPL10Planner)

"""The OMPL-10 motion-level planner: the greedy variant with the direct path, AIT* and TOPP-RA.

The source paper's OMPL-10 variant (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025): the greedy loop of the
spline planner (minimal-norm start, Extend, SortDistance), where a connection is a joint-space path timed
by TOPP-RA (Pham & Pham 2018) under velocity, acceleration and torque limits with the carried box. The
paper explains OMPL-10's consistency in free space by its construction: it "selects the direct
joint-space solutions when available". A connection to the chosen way's end value is therefore:

1. **the direct path** (``direct``): the straight joint-space line from the start configuration to the
   way's end value, checked with the segment's batched checker (carried box included) at most
   ``direct_resolution`` apart; when it is free, TOPP-RA times it, the timed motion is re-checked every
   ``retime.check_dt`` seconds and confirmed by the dense validator, and AIT* is not called;
2. otherwise **AIT*** (Strub & Gammell 2020, OMPL 1.7) with its budget (by default a fixed number of
   iterations, the reproducible equivalent of the paper's 10 s; ``ait.budget=time`` for the wall-clock
   10 s), the exact solution shortened by deterministic shortcutting (``ait.simplify``), then timed by
   TOPP-RA (if the shortened path cannot be timed collision-free, AIT*'s own path is).

A candidate is omitted when neither gives a valid motion. AIT* plans in a real vector space whose bounds
contain both end points, so the chosen way is kept.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

import celltool
from celltool.api import MotionProblem, MotionResult, parse_options
from celltool.motion.aitstar import AITOptions
from celltool.planning.greedy import GreedyOptions

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import PlanContext

#: How a segment's motion was found (``stats["connection"]``).
CONNECTION_KINDS = ("bound", "direct", "ait-first", "ait-improved")

#: Label of the AIT* + TOPP-RA connection in "edge" cache keys (its generator derives from the key).
#: It stays ``ompl10/2`` across planner versions while the connection computes the same thing, so the
#: ``paper`` preset reproduces version 2 bit for bit.
EDGE_LABEL = "ompl10/2"


class OMPL10Options(GreedyOptions):
    """Options of the ``ompl10`` planner: those of every greedy planner (``preset``, ``ik``, ``sort``,
    ``start``, ``best_of``, ``bound``, ``direct``, ``direct_resolution``, ``retime``,
    ``max_candidates``, ``max_nodes``, ``failure_budget``; see
    :class:`celltool.planning.greedy.GreedyOptions`), and:

    Attributes:
        ait: AIT* settings (nested: ``-o ait.iterations=2000``, ``-o ait.budget=time``).

    ``direct`` (try each candidate's direct joint-space path before AIT*) is on in both presets: the
    paper explains OMPL-10's consistency by it.
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "best": GreedyOptions.PRESETS["best"],
        "paper": {**GreedyOptions.PRESETS["paper"], "direct": True},
    }

    ait: AITOptions = AITOptions()


class OMPL10Planner:
    """Greedy sequence of direct or AIT* paths timed by TOPP-RA (the paper's OMPL-10 variant)."""

    name = "ompl10"
    version = "4"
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
            ``connection`` per segment (``"bound"``: the time-optimal trapezoid, ``"direct"``,
            ``"ait-first"``: AIT*'s first exact solution, or ``"ait-improved"``: a shorter one AIT*
            found within its budget), ``simplified`` per segment (the shortcutting shortened the AIT*
            path; false otherwise), ``direct_tried`` and ``direct_used`` (candidates whose direct path
            was tried / taken), ``ait_iterations`` and ``ait_stopped_by`` per AIT* query made,
            ``child_cpu_s`` (the AIT* worker processes' CPU of the queries computed, not cached),
            ``connections`` and ``ik_solutions``.
        """
        from celltool.planning.context import require_context
        from celltool.planning.greedy import plan_greedy

        if not isinstance(options, OMPL10Options):
            options = parse_options(OMPL10Options, options, component=self.name)
        ctx = require_context(context)
        ait_iterations: list[int] = []
        ait_stopped_by: list[str] = []
        # child_cpu_s: CPU of the AIT* worker processes of this plan's computed connections
        counts: dict[str, float] = {"direct_tried": 0, "direct_used": 0, "child_cpu_s": 0.0}
        accepted: dict[int, Any] = {}
        use_bound, use_direct = options.setting("bound"), options.setting("direct")

        def connect(k: int, qs: np.ndarray, q_end: np.ndarray) -> Any:
            ev = first_valid(k, qs, q_end)
            if ev is not None:
                accepted[id(ev.trajectory)] = ev
            return ev

        def first_valid(k: int, qs: np.ndarray, q_end: np.ndarray) -> Any:
            # The first valid of: the time-optimal trapezoid, the direct path, AIT*.
            if use_bound:
                ev = ctx.bound_edge(k, qs, q_end)
                if ev.valid and ctx.accept(k, ev):
                    return ev
            if use_direct:
                counts["direct_tried"] += 1
                ev = ctx.direct_edge(k, qs, q_end, options.retime, options.direct_resolution)
                if ev.valid and ctx.accept(k, ev):
                    counts["direct_used"] += 1
                    return ev
            key = ctx.edge_key(
                k,
                qs,
                q_end,
                {"ait": options.ait, "retime": options.retime},
                stage="ait-toppra",
                planner=EDGE_LABEL,
            )

            def run(edge_rng: np.random.Generator) -> Any:
                made = _connect_ait(ctx, k, qs, q_end, options, edge_rng)
                if not options.ait.in_process:  # the search ran in a worker process: count its CPU
                    counts["child_cpu_s"] += float(made.extra.get("ait_cpu_s", 0.0))
                return made

            ev = ctx.cached_edge(key, run)
            ait_iterations.append(int(ev.extra.get("iterations", 0)))
            ait_stopped_by.append(str(ev.extra.get("stopped_by", "")))
            if ev.valid and ctx.accept(k, ev):
                return ev
            return None

        result = plan_greedy(ctx, connect, **options.search_arguments())
        result.stats["planner"] = self.name
        result.stats["preset"] = options.preset
        result.stats["ait_iterations"] = ait_iterations
        result.stats["ait_stopped_by"] = ait_stopped_by
        result.stats.update(counts)
        if result.ok:
            # The chosen evaluation of each segment, found by its trajectory (shifted by whole turns).
            picks = [accepted[id(getattr(seg, "base", seg))] for seg in result.trajectory.segments]
            result.stats["simplified"] = [bool(ev.extra.get("simplified", False)) for ev in picks]
        return result


def _connect_ait(
    ctx: Any, k: int, qs: np.ndarray, q_end: np.ndarray, options: OMPL10Options, rng: np.random.Generator
) -> Any:
    """One AIT* + TOPP-RA connection of segment ``k`` (an :class:`EdgeEvaluation`)."""
    from celltool.motion import aitstar, retime
    from celltool.planning.context import EdgeEvaluation

    checker = ctx.checker(k)
    seed = int(rng.integers(1, 2**31 - 1))
    found = aitstar.plan_path(qs, q_end, checker, options.ait, seed)
    extra: dict[str, Any] = {
        "iterations": int(found.iterations),
        "seed": seed,
        "ait_time_s": float(found.time_s),
        "ait_cpu_s": float(found.cpu_s),
        "stopped_by": found.stopped_by,
        "connection": found.connection,
        "first_cost": float(found.first_cost),
        "first_iteration": int(found.first_iteration),
        "raw_cost": float(found.raw_cost),
        "cost": float(found.cost),
        "simplified": bool(found.simplified),
    }
    if not (found.solved and found.exact) or found.path is None:
        return EdgeEvaluation.infeasible(
            "AIT* found no exact path within its budget", stage="ait-toppra", **extra
        )
    path = np.asarray(found.path, dtype=float)
    traj = retime.retime_checked(path, ctx.robot, checker, checker.payload, options.retime)
    if traj is None and found.simplified and found.raw_path is not None:
        path = np.asarray(found.raw_path, dtype=float)  # AIT*'s own path, when the shortened one fails
        traj = retime.retime_checked(path, ctx.robot, checker, checker.payload, options.retime)
        extra["simplified"] = False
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

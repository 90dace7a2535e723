"""The A* variant of the near-optimal planner (the source paper's Algorithm 1 with a heuristic).

The same IK graph, edge costs and lazy edge evaluation as ``near-optimal``, searched by A* with a
consistent node heuristic: a backward dynamic program over edge lower bounds. ``heuristic=velocity``
is the paper's bound ``max_i |wrap(dq_i)| / v_i``; ``heuristic=min-time`` is the exact rest-to-rest
minimum time, tighter and still admissible. A* returns the same cost as Dijkstra for the same edge
costs, and settles no node Dijkstra would not settle. Both planners evaluate edges under one shared
label, so they reuse each other's cached edge evaluations.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

import celltool
from celltool.api import MotionProblem, MotionResult
from celltool.planning.ik_graph import IKGraphOptions, run_ik_graph_planner

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import PlanContext


class AStarOptions(IKGraphOptions):
    """Options of the ``astar`` planner: those of every IK-graph planner (``preset``, ``ik``,
    ``vpsto``, ``bound``, ``direct``, ``retime``, ``direct_resolution``, ``prune_ways``, ``max_nodes``;
    see :class:`celltool.planning.ik_graph.IKGraphOptions`), and:

    Attributes:
        heuristic: ``velocity`` (the paper's) or ``min-time`` (the exact minimum-time bound: the same
            cost, no more evaluated edges). None: the preset's (``best``: ``min-time``; ``paper``:
            ``velocity``).
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "best": {**IKGraphOptions.PRESETS["best"], "heuristic": "min-time"},
        "paper": {**IKGraphOptions.PRESETS["paper"], "heuristic": "velocity"},
    }

    heuristic: Literal["velocity", "min-time"] | None = None


class AStarPlanner:
    """IK graph + A* with the paper's heuristic (or the exact minimum-time bound)."""

    name = "astar"
    #: 3: every way's VP-STO path timed by TOPP-RA too (``retime_vpsto``, the best preset).
    version = "3"
    Options = AStarOptions

    def plan(
        self, problem: MotionProblem, options: celltool.Options, *, context: PlanContext
    ) -> MotionResult:
        """Plan the motion through every task pose of ``problem.scene``.

        Args:
            problem: the robot and the scene.
            options: :class:`AStarOptions` (or a mapping of them).
            context: the :class:`celltool.PlanContext` of this plan (seed, cache, IK sets, edges).

        Returns:
            The :class:`MotionResult`; stats include ``visited_nodes`` and ``evaluated_edges``.
        """
        if not isinstance(options, AStarOptions):
            options = celltool.parse_options(AStarOptions, options, component=self.name)
        return run_ik_graph_planner(
            self, problem, options, context=context, heuristic=options.setting("heuristic")
        )


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``astar`` planner."""
    register(AStarPlanner)

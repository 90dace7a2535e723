"""The A* variant of the near-optimal planner (the source paper's Algorithm 1 with a heuristic).

The same IK graph, edge costs and lazy edge evaluation as ``near-optimal``, searched by A* with a
consistent node heuristic: a backward dynamic program over edge lower bounds. ``heuristic=velocity``
is the paper's bound ``max_i |wrap(dq_i)| / v_i``; ``heuristic=min-time`` is the exact rest-to-rest
minimum time, tighter and still admissible. A* returns the same cost as Dijkstra for the same edge
costs, and settles no node Dijkstra would not settle. Both planners evaluate edges under one shared
label, so they reuse each other's cached edge evaluations.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

import celltool
from celltool.api import MotionProblem, MotionResult, Options, parse_options
from celltool.motion.graph import GRAPH_VPSTO_DEFAULTS
from celltool.motion.ik import IKOptions
from celltool.motion.vpsto import VPSTOOptions

#: VP-STO settings of every way (shared with the other graph planner).
GRAPH_VPSTO = VPSTOOptions(**GRAPH_VPSTO_DEFAULTS)


class AStarOptions(Options):
    """Options of the ``astar`` planner.

    Attributes:
        ik: IK settings (None: the plan context's).
        vpsto: VP-STO settings of every way (nested: ``-o vpsto.max_iter=100``).
        heuristic: ``velocity`` (the paper's) or ``min-time`` (the exact minimum-time bound).
        prune_ways: result-neutral way pruning (see ``near-optimal``).
        max_nodes: keep at most this many IK nodes per task pose (None: all).
    """

    ik: IKOptions | None = None
    vpsto: VPSTOOptions = GRAPH_VPSTO
    heuristic: Literal["velocity", "min-time"] = "velocity"
    prune_ways: bool = True
    max_nodes: int | None = Field(None, ge=1)


class AStarPlanner:
    """IK graph + A* with the paper's heuristic (or the exact minimum-time bound)."""

    name = "astar"
    version = "1"
    Options = AStarOptions

    def plan(
        self, problem: MotionProblem, options: Any, *, rng: np.random.Generator, context: Any
    ) -> MotionResult:
        """Plan the motion through every task pose of ``problem.scene``.

        Args:
            problem: the robot and the scene.
            options: :class:`AStarOptions` (or a mapping of them).
            rng: used only to seed a fresh context when ``context`` is None.
            context: the :class:`celltool.motion.context.PlanContext`, or None.

        Returns:
            The :class:`MotionResult`; stats include ``visited_nodes`` and ``evaluated_edges``.
        """
        from celltool.motion.context import context_for
        from celltool.motion.graph import plan_ik_graph

        if not isinstance(options, AStarOptions):
            options = parse_options(AStarOptions, options, component=self.name)
        ctx = context_for(problem, context, rng)
        result = plan_ik_graph(
            ctx,
            vpsto_options=options.vpsto,
            ik_options=options.ik,
            heuristic=options.heuristic,
            prune_ways=options.prune_ways,
            max_nodes=options.max_nodes,
        )
        result.stats["planner"] = self.name
        return result


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``astar`` planner."""
    register(AStarPlanner)

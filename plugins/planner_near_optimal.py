"""The near-optimal motion-level planner: the shortest path through the IK graph over all task poses.

This is the reference g* of the source paper (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025, Algorithm 1,
after Wachter, Hartl-Nesic, Kugi 2024): the layers of the graph are the IK solutions of the task poses,
an edge's cost is the shortest valid VP-STO duration over its 2^nq ways (each way one VP-STO run with
cost ``T + 100 n_c``).

Search (``lazy``, default on): LazySP. Every edge starts with the exact minimum-time lower bound of its
ways; only the ways of the current shortest path under these estimates are evaluated, and the search
repeats until that path is fully evaluated and validated. Every way's evaluation depends only on its
content and the seed, so the result is the path and cost of evaluating every edge, bit for bit, with
fewer VP-STO runs (how many fewer depends on how far the optimum lies above the bound). ``lazy=false`` is the paper's Dijkstra, which evaluates edges progressively as
it settles their tails (the same result).

Way pruning (``prune_ways``, default on) evaluates the ways of an edge in ascending exact lower bound
and skips the ways that cannot beat the best one found or improve the head node; the result is exactly
the one without pruning (every way's VP-STO run depends only on its content), with fewer VP-STO runs.
``prune_ways=false`` is the paper-faithful, exhaustive evaluation.

The full planner is very expensive (up to 64 ways per edge at nq = 6, up to 16 IK nodes per pose);
``max_nodes`` caps the nodes per layer and smaller ``vpsto`` settings trade quality for time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import celltool
from celltool.api import MotionProblem, MotionResult
from celltool.planning.ik_graph import IKGraphOptions, run_ik_graph_planner

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import PlanContext


class NearOptimalOptions(IKGraphOptions):
    """Options of the ``near-optimal`` planner: those of every IK-graph planner (``preset``, ``ik``,
    ``vpsto``, ``bound``, ``direct``, ``retime``, ``direct_resolution``, ``prune_ways``, ``max_nodes``;
    see :class:`celltool.planning.ik_graph.IKGraphOptions`), and:

    Attributes:
        lazy: search with LazySP (evaluate only the ways of the current shortest path under exact lower
            bounds); false: the paper's Dijkstra. Both give the same plan.
    """

    lazy: bool = True


class NearOptimalPlanner:
    """IK graph + LazySP (or Dijkstra) with VP-STO-costed edges (the reference g*)."""

    name = "near-optimal"
    #: 3: the best of its valid connections per way (trapezoid, direct path, VP-STO; 2) and LazySP by
    #: default (the same plans as Dijkstra; other statistics and times). 4: every way's VP-STO path timed
    #: by TOPP-RA too (``retime_vpsto``, the best preset).
    version = "4"
    Options = NearOptimalOptions

    def plan(
        self, problem: MotionProblem, options: celltool.Options, *, context: PlanContext
    ) -> MotionResult:
        """Plan the motion through every task pose of ``problem.scene``.

        Args:
            problem: the robot and the scene.
            options: :class:`NearOptimalOptions` (or a mapping of them).
            context: the :class:`celltool.PlanContext` of this plan (seed, cache, IK sets, edges).

        Returns:
            The :class:`MotionResult`; stats include ``visited_nodes``, ``evaluated_edges``,
            ``vpsto_runs``, ``ways_evaluated``, ``pruned_ways``, ``searches``, ``lazy`` and
            ``ik_solutions``.
        """
        if not isinstance(options, NearOptimalOptions):
            options = celltool.parse_options(NearOptimalOptions, options, component=self.name)
        return run_ik_graph_planner(
            self, problem, options, context=context, heuristic=None, lazy=options.lazy
        )


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``near-optimal`` planner."""
    register(NearOptimalPlanner)

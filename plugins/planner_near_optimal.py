"""The near-optimal motion-level planner: the IK graph over all task poses, explored by Dijkstra.

This is the reference g* of the source paper (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025, Algorithm 1,
after Wachter, Hartl-Nesic, Kugi 2024): the layers of the graph are the IK solutions of the task poses,
an edge's cost is the shortest valid VP-STO duration over its 2^nq ways (each way one VP-STO run with
cost ``T + 100 n_c``), and edges are evaluated progressively, as Dijkstra settles their tails.

Way pruning (``prune_ways``, default on) evaluates the ways of an edge in ascending exact lower bound
and skips the ways that cannot beat the best one found or improve the head node; the result is exactly
the one without pruning (every way's VP-STO run depends only on its content), with fewer VP-STO runs.
``prune_ways=false`` is the paper-faithful, exhaustive evaluation.

The full planner is very expensive (up to 64 ways per edge at nq = 6, up to 16 IK nodes per pose);
``max_nodes`` caps the nodes per layer and smaller ``vpsto`` settings trade quality for time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

import celltool
from celltool.api import MotionProblem, MotionResult, Options, parse_options
from celltool.motion.graph import GRAPH_VPSTO_DEFAULTS
from celltool.motion.ik import IKOptions
from celltool.motion.vpsto import VPSTOOptions

#: VP-STO settings of every way (shared with the other graph planner).
GRAPH_VPSTO = VPSTOOptions(**GRAPH_VPSTO_DEFAULTS)


class NearOptimalOptions(Options):
    """Options of the ``near-optimal`` planner.

    Attributes:
        ik: IK settings (None: the plan context's, i.e. the defaults of :class:`IKOptions`).
        vpsto: VP-STO settings of every way (nested: ``-o vpsto.max_iter=100``).
        prune_ways: evaluate ways in ascending lower bound and skip those that cannot win
            (result-neutral); false evaluates every way (paper-faithful timing).
        max_nodes: keep at most this many IK nodes per task pose (None: all).
    """

    ik: IKOptions | None = None
    vpsto: VPSTOOptions = GRAPH_VPSTO
    prune_ways: bool = True
    max_nodes: int | None = Field(None, ge=1)


class NearOptimalPlanner:
    """IK graph + Dijkstra with lazily evaluated, VP-STO-costed edges (the reference g*)."""

    name = "near-optimal"
    version = "1"
    Options = NearOptimalOptions

    def plan(
        self, problem: MotionProblem, options: Any, *, rng: np.random.Generator, context: Any
    ) -> MotionResult:
        """Plan the motion through every task pose of ``problem.scene``.

        Args:
            problem: the robot and the scene.
            options: :class:`NearOptimalOptions` (or a mapping of them).
            rng: used only to seed a fresh context when ``context`` is None.
            context: the :class:`celltool.motion.context.PlanContext` (cache, seed), or None.

        Returns:
            The :class:`MotionResult`; stats include ``visited_nodes``, ``evaluated_edges``,
            ``vpsto_runs``, ``ways_evaluated``, ``pruned_ways`` and ``ik_solutions``.
        """
        from celltool.motion.context import context_for
        from celltool.motion.graph import plan_ik_graph

        if not isinstance(options, NearOptimalOptions):
            options = parse_options(NearOptimalOptions, options, component=self.name)
        ctx = context_for(problem, context, rng)
        result = plan_ik_graph(
            ctx,
            vpsto_options=options.vpsto,
            ik_options=options.ik,
            heuristic=None,
            prune_ways=options.prune_ways,
            max_nodes=options.max_nodes,
        )
        result.stats["planner"] = self.name
        return result


@celltool.hookimpl
def celltool_register_planners(register: Any) -> None:
    """Register the ``near-optimal`` planner."""
    register(NearOptimalPlanner)

"""Lower bounds of a whole plan: LB_seq, the sequence lower bound over the plan's IK graph.

Every planner's cost and the elimination's branch-and-bound are compared against
:func:`sequence_lower_bound`: no motion through the task poses (with the IK nodes the plan used) is
faster. Import it from here: ``from celltool.planning.bounds import sequence_lower_bound``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from celltool.planning.search import backward_heuristic, layer_lower_bounds

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import PlanContext


def sequence_lower_bound(context: PlanContext, options: object) -> float:
    """LB_seq: the exact rest-to-rest minimum time through the plan's IK graph [s].

    A backward dynamic program over the IK layers with edge bounds ``max_j T_j(D_j)`` (no obstacles, no
    torque): no motion through those IK nodes is faster.

    Args:
        context: the plan's :class:`celltool.planning.context.PlanContext` (its IK sets are memoized).
        options: the planner options; their ``ik`` settings and ``max_nodes`` cap select the layers.

    Returns:
        LB_seq [s]; inf when a task pose has no IK node; nan when the options have no ``ik`` settings.
    """
    if not hasattr(options, "ik"):
        return math.nan
    robot = context.robot
    n_p = context.scene.n_poses
    if n_p < 2:
        return math.nan
    ik_options = getattr(options, "ik", None)
    max_nodes = getattr(options, "max_nodes", None)
    layers = []
    for i in range(n_p):
        Q = context.ik(i, ik_options)
        if max_nodes is not None:
            Q = Q[: int(max_nodes)]
        if Q.shape[0] == 0:
            return math.inf
        layers.append(Q)
    v = np.asarray(robot.v_max, dtype=float)
    a = np.asarray(robot.a_max, dtype=float)
    lbs = [
        layer_lower_bounds(layers[i], layers[i + 1], v, a, context.endless, "min-time")
        for i in range(n_p - 1)
    ]
    return float(np.min(backward_heuristic(lbs)[0]))

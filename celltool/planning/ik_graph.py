"""The IK-graph planner body: the near-optimal planner (Dijkstra) and its A* variant.

:func:`plan_ik_graph` builds the layered IK graph of a task-pose sequence from the plan context's
filtered IK sets and searches it with :func:`celltool.planning.search.search`, evaluating edges lazily
through the context (one VP-STO run per admissible way, cached). :class:`IKGraphOptions` and
:func:`run_ik_graph_planner` are the options and the ``plan`` body the two planners share.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import Field

from celltool.api import MotionProblem, MotionResult, Options, Planner, parse_options
from celltool.motion.ik import IKOptions
from celltool.motion.retime import RetimeOptions
from celltool.motion.vpsto import VPSTOOptions
from celltool.planning.context import DIRECT_RESOLUTION
from celltool.planning.presets import PresetOptions
from celltool.planning.search import backward_heuristic, edge_ways, layer_lower_bounds, search

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import EdgeEvaluation, PlanContext


#: Label and version under which the graph planners evaluate edges (part of every "edge" key). The
#: near-optimal planner and its A* variant share it: an edge evaluation depends on its content, not on
#: the search that asked for it, so both planners reuse each other's cached evaluations.
GRAPH_EDGE_LABEL = "ik-graph/1"

#: Default VP-STO settings of every way of the graph planners (an assumption: the paper gives none; a
#: single run from the smoothness prior needs a large step size to get around obstacles). Shared by
#: ``near-optimal`` and ``astar`` so that they evaluate the same edges the same way.
GRAPH_VPSTO_DEFAULTS: dict[str, Any] = {
    "n_via": 5,
    "n_eval": 100,
    "pop_size": 25,
    "max_iter": 300,
    "sigma_init": 10.0,
}


class IKGraphOptions(PresetOptions):
    """Options shared by the IK-graph planners (``near-optimal`` and ``astar``).

    Attributes:
        preset: ``best`` (default) or ``paper`` (VP-STO-only edges, as in the source paper); it decides
            the options left at None below.
        ik: IK settings (None: the plan context's, i.e. the defaults of :class:`IKOptions`).
        vpsto: VP-STO settings of every way (nested: ``-o vpsto.max_iter=100``).
        bound: evaluate every way by its time-optimal trapezoid at the way's exact bound ``T*`` too
            (when it is valid nothing is shorter and the way's other connections are skipped). None:
            the preset's (``best``: true; ``paper``: false).
        direct: evaluate every way by its direct joint-space path timed by TOPP-RA too. None: the
            preset's (``best``: true; ``paper``: false). With either, a way costs the shortest of its
            connections (trapezoid, direct path, VP-STO run) that passes the dense validator.
        retime: TOPP-RA settings of the ``direct`` connection.
        direct_resolution: largest joint-space distance between the checked samples of the direct path
            [rad].
        prune_ways: evaluate ways in ascending lower bound and skip those that cannot win
            (result-neutral); false evaluates every way (paper-faithful timing).
        max_nodes: keep at most this many IK nodes per task pose (None: all).
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "best": {"bound": True, "direct": True},
        "paper": {"bound": False, "direct": False},
    }

    ik: IKOptions | None = None
    vpsto: VPSTOOptions = VPSTOOptions(**GRAPH_VPSTO_DEFAULTS)
    bound: bool | None = None
    direct: bool | None = None
    retime: RetimeOptions = RetimeOptions()
    direct_resolution: float = Field(default=DIRECT_RESOLUTION, gt=0.0, le=0.5)
    prune_ways: bool = True
    max_nodes: int | None = Field(None, ge=1)


def run_ik_graph_planner(
    planner: Planner,
    problem: MotionProblem,
    options: Options | Mapping[str, Any],
    *,
    context: PlanContext,
    heuristic: str | None,
) -> MotionResult:
    """The body of an IK-graph planner's ``plan``: validate its options, then :func:`plan_ik_graph`.

    Args:
        planner: the planner instance (its ``name`` and ``Options`` are used).
        problem: the :class:`celltool.api.MotionProblem` (the context's).
        options: an instance of ``planner.Options`` (an :class:`IKGraphOptions`) or a mapping of them.
        context: the :class:`celltool.planning.context.PlanContext` the host built for this plan.
        heuristic: None (Dijkstra), ``"velocity"`` or ``"min-time"`` (A*).
    """
    from celltool.planning.context import require_context

    if isinstance(options, planner.Options):
        opts: Options = options
    else:
        values = options if isinstance(options, Mapping) else options.model_dump()
        opts = parse_options(planner.Options, values, component=planner.name)
    if not isinstance(opts, IKGraphOptions):
        raise TypeError(f"{planner.name}: its Options must derive from IKGraphOptions")
    ctx = require_context(context)
    result = plan_ik_graph(
        ctx,
        vpsto_options=opts.vpsto,
        ik_options=opts.ik,
        heuristic=heuristic,
        prune_ways=opts.prune_ways,
        max_nodes=opts.max_nodes,
        bound=opts.setting("bound"),
        direct=opts.setting("direct"),
        retime_options=opts.retime,
        direct_resolution=opts.direct_resolution,
    )
    result.stats["planner"] = planner.name
    result.stats["preset"] = opts.preset
    return result


@dataclass
class _ChosenEdge:
    evaluation: EdgeEvaluation
    start: np.ndarray
    end: np.ndarray
    way: int


def plan_ik_graph(
    context: PlanContext,
    *,
    vpsto_options: VPSTOOptions,
    ik_options: IKOptions | None = None,
    heuristic: str | None = None,
    prune_ways: bool = True,
    max_nodes: int | None = None,
    bound: bool = False,
    direct: bool = False,
    retime_options: RetimeOptions | None = None,
    direct_resolution: float = DIRECT_RESOLUTION,
) -> MotionResult:
    """Plan through every task pose by searching the IK graph (Dijkstra or A*).

    Layers are the filtered IK sets of the task poses (:meth:`PlanContext.ik`), optionally capped at
    ``max_nodes`` per layer (the first ones in the solver's order). The cost of an edge (v, u) is the
    shortest duration ``T`` over its admissible ways (:func:`edge_ways`) of a valid VP-STO motion from
    v to the way's end value (:meth:`PlanContext.vpsto_edge`, stage ``"graph"``); inf when no way is
    valid. Ways are evaluated in ascending exact lower bound ``T*(way)`` (ties by way index).

    Connections: by default (the paper's) a way costs its VP-STO run, and the edges of the found path
    are confirmed by the dense validator afterwards (see below). With ``bound`` and/or ``direct`` a way
    costs the shortest of its valid connections (:meth:`PlanContext.best_valid`; the path's edges are
    confirmed by the dense validator afterwards, and a rejected connection leaves its way's next one): the time-optimal trapezoid at ``T*(way)``
    (:meth:`PlanContext.bound_edge`; when valid, nothing is shorter and the rest is skipped), the
    TOPP-RA-timed direct path (:meth:`PlanContext.direct_edge`), and the VP-STO run. Every connection
    is at least ``T*(way)`` long, so way pruning stays result-neutral.

    Way pruning (``prune_ways``): stop evaluating the ways of an edge once ``T*(next way)`` is no
    better than the best valid ``T`` found, or no better than the largest cost that could still improve
    the head node (``dist[u] - dist[v]``). VP-STO's ``T`` is never below ``T*`` and every way's result is
    a deterministic function of its content key, so the returned path and cost are exactly those
    without pruning; only fewer VP-STO runs are made.

    Args:
        context: the :class:`celltool.planning.context.PlanContext`.
        vpsto_options: :class:`celltool.motion.vpsto.VPSTOOptions` of every way.
        ik_options: :class:`celltool.motion.ik.IKOptions`, or None for the context's.
        heuristic: None (Dijkstra), ``"velocity"`` (A* with the paper's heuristic) or ``"min-time"`` (A*
            with the exact minimum-time bound).
        prune_ways: see above.
        max_nodes: keep at most this many IK nodes per layer (None: all).
        bound: also try the time-optimal trapezoid of every way (see above).
        direct: also try the TOPP-RA-timed direct path of every way.
        retime_options: TOPP-RA settings of ``"direct"`` (None: the defaults).
        direct_resolution: check resolution of the direct path [rad].

    Returns:
        A :class:`celltool.api.MotionResult`; stats: ``visited_nodes``, ``evaluated_edges``,
        ``vpsto_runs``, ``ways_evaluated``, ``pruned_ways``, ``nodes_per_layer``, ``ik_solutions``, ...
    """
    from celltool.motion.bounds import min_time

    robot = context.robot
    scene = context.scene
    n_p = scene.n_poses
    layers = []
    for i in range(n_p):
        Q = context.ik(i, ik_options)
        if max_nodes is not None:
            Q = Q[: int(max_nodes)]
        layers.append(Q)
    sizes = [int(Q.shape[0]) for Q in layers]
    stats: dict[str, Any] = {
        "nodes_per_layer": sizes,
        "visited_nodes": 0,
        "evaluated_edges": 0,
        "ways_evaluated": 0,
        "pruned_ways": 0,
        "heuristic": heuristic or "none",
        "prune_ways": bool(prune_ways),
    }
    empty = [i for i, n in enumerate(sizes) if n == 0]
    if empty:
        names = ", ".join(scene.poses[i].name for i in empty)
        return context.no_solution(f"no valid IK solution for task pose(s) {names}", stats)
    if n_p < 2:
        return context.no_solution("a motion needs at least two task poses", stats)

    lo = np.asarray(robot.q_lower, dtype=float)
    hi = np.asarray(robot.q_upper, dtype=float)
    v = np.asarray(robot.v_max, dtype=float)
    a = np.asarray(robot.a_max, dtype=float)
    H = None
    if heuristic is not None:
        lbs = [
            layer_lower_bounds(layers[i], layers[i + 1], v, a, context.endless, heuristic)
            for i in range(n_p - 1)
        ]
        H = backward_heuristic(lbs)
    chosen: dict[tuple[int, int, int], _ChosenEdge] = {}
    seen_edges: set[tuple[int, int, int]] = set()
    seen_ways: set[tuple[int, int, int, int]] = set()
    rejected_ways: set[tuple[int, int, int, int]] = set()

    retime_opts = retime_options if retime_options is not None else RetimeOptions()

    def evaluate_way(layer: int, qs: np.ndarray, q_end: np.ndarray, lower: float) -> EdgeEvaluation:
        def vpsto() -> EdgeEvaluation:
            return context.vpsto_edge(
                layer, qs, q_end, vpsto_options, stage="graph", planner=GRAPH_EDGE_LABEL
            )

        if not (bound or direct):
            return vpsto()
        make: list[Callable[[], EdgeEvaluation]] = []
        if bound:
            make.append(lambda: context.bound_edge(layer, qs, q_end))
        if direct:
            make.append(lambda: context.direct_edge(layer, qs, q_end, retime_opts, direct_resolution))
        best_ev = context.best_valid(layer, [*make, vpsto], lower, confirm=False)
        if best_ev is None:
            from celltool.planning.context import EdgeEvaluation

            return EdgeEvaluation.infeasible("no connection of the way is valid", stage="graph")
        return best_ev

    def edge_cost(layer: int, tail: int, head: int, limit: float) -> float:
        first_time = (layer, tail, head) not in seen_edges
        seen_edges.add((layer, tail, head))
        qs = layers[layer][tail]
        qe = layers[layer + 1][head]
        ends, index = edge_ways(qs, qe, lo, hi)
        if ends.shape[0] == 0:
            return math.inf
        bounds = np.atleast_1d(np.asarray(min_time(ends - qs[None, :], v, a), dtype=float))
        order = np.argsort(bounds, kind="stable")
        best = math.inf
        for pos, j in enumerate(order):
            if prune_ways and (bounds[j] >= best or bounds[j] >= limit):
                if first_time:
                    stats["pruned_ways"] += int(order.shape[0] - pos)
                break
            ev = evaluate_way(layer, qs, ends[j], float(bounds[j]))
            seen_ways.add((layer, tail, head, int(index[j])))
            if (layer, tail, head, int(index[j])) in rejected_ways:
                continue
            if ev.valid and ev.T < best:
                best = float(ev.T)
                chosen[(layer, tail, head)] = _ChosenEdge(ev, qs, ends[j], int(index[j]))
        return best

    # Search; confirm the chosen edges with the dense validator; a rejected way is infeasible from then on
    # (its evaluation is marked invalid) and the search runs again over the memoized evaluations. The
    # final path is optimal for the validated costs: every edge on it is validated, and every other
    # edge's cost can only have been underestimated.
    searches = 0
    rejected = 0
    visited = 0
    while True:
        res = search(sizes, edge_cost, H)
        searches += 1
        visited += res.visited_nodes
        if res.path is None:
            picks = []
            break
        picks = [chosen[(i, res.path[i], res.path[i + 1])] for i in range(n_p - 1)]
        bad = [i for i, p in enumerate(picks) if not context.accept(i, p.evaluation)]
        if not bad:
            break
        rejected += len(bad)
        if not (bound or direct):  # else the rejected connection is invalid now, its way's next one counts
            rejected_ways.update((i, res.path[i], res.path[i + 1], picks[i].way) for i in bad)
    stats["visited_nodes"] = visited
    stats["evaluated_edges"] = len(seen_edges)
    stats["ways_evaluated"] = len(seen_ways)
    stats["searches"] = searches
    stats["rejected_ways"] = rejected
    if res.path is None:
        return context.no_solution("no valid motion through all task poses in the IK graph", stats)
    stats["path"] = [int(j) for j in res.path]
    stats["ways"] = [p.way for p in picks]
    return context.result([(p.evaluation, p.start) for p in picks], layers[0][res.path[0]], stats)

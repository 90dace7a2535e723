"""The IK-graph planner body: the near-optimal planner (LazySP or Dijkstra) and its A* variant.

:func:`plan_ik_graph` builds the layered IK graph of a task-pose sequence from the plan context's
filtered IK sets and searches it, evaluating edges through the context (one VP-STO run per admissible
way, cached): with :func:`celltool.planning.search.lazy_search` (LazySP, the near-optimal planner's
default: only the ways of the current shortest path under exact lower bounds are evaluated) or with
:func:`celltool.planning.search.search` (Dijkstra or A*, evaluating an edge when its tail is settled).
Both return the same path and cost. :class:`IKGraphOptions` and :func:`run_ik_graph_planner` are the
options and the ``plan`` body the two planners share.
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
from celltool.planning.search import (
    backward_heuristic,
    edge_ways_many,
    layer_lower_bounds,
    lazy_search,
    search,
)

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
        retime_vpsto: evaluate every way by its VP-STO run's path timed by TOPP-RA too
            (:meth:`PlanContext.retimed_edge`): the same path without the spline's excess time. None:
            the preset's (``best``: true; ``paper``: false).
        retime: TOPP-RA settings of the ``direct`` and ``retime_vpsto`` connections.
        direct_resolution: largest joint-space distance between the checked samples of the direct path
            [rad].
        prune_ways: evaluate ways in ascending lower bound and skip those that cannot win
            (result-neutral); false evaluates every way (paper-faithful timing).
        max_nodes: keep at most this many IK nodes per task pose (None: all).
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "best": {"bound": True, "direct": True, "retime_vpsto": True},
        "paper": {"bound": False, "direct": False, "retime_vpsto": False},
    }

    ik: IKOptions | None = None
    vpsto: VPSTOOptions = VPSTOOptions(**GRAPH_VPSTO_DEFAULTS)
    bound: bool | None = None
    direct: bool | None = None
    retime_vpsto: bool | None = None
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
    lazy: bool = False,
) -> MotionResult:
    """The body of an IK-graph planner's ``plan``: validate its options, then :func:`plan_ik_graph`.

    Args:
        planner: the planner instance (its ``name`` and ``Options`` are used).
        problem: the :class:`celltool.api.MotionProblem` (the context's).
        options: an instance of ``planner.Options`` (an :class:`IKGraphOptions`) or a mapping of them.
        context: the :class:`celltool.planning.context.PlanContext` the host built for this plan.
        heuristic: None (Dijkstra or LazySP), ``"velocity"`` or ``"min-time"`` (A*).
        lazy: search with LazySP instead of Dijkstra (needs ``heuristic=None``).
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
        retime_vpsto=opts.setting("retime_vpsto"),
        retime_options=opts.retime,
        direct_resolution=opts.direct_resolution,
        lazy=lazy,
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


@dataclass
class _EdgeWays:
    """The admissible ways of one edge in evaluation order: ascending exact lower bound, then way index.

    Attributes:
        ends: (K, nq) end values [rad].
        index: (K,) way indices.
        bounds: (K,) exact rest-to-rest minimum times ``T*(way)`` [s], ascending.
        vpsto_bounds: (K,) lower bounds of the duration of each way's VP-STO run [s]: ``T*`` and the
            bound of the VP-STO spline family (:func:`celltool.motion.vpsto_bound.spline_duration_bound`),
            whichever is larger; equal to ``bounds`` when the planner's VP-STO is not the real one.
    """

    ends: np.ndarray
    index: np.ndarray
    bounds: np.ndarray
    vpsto_bounds: np.ndarray


class _GraphWays:
    """The ways of every edge of the IK graph and their lower bounds, computed once per tail node.

    Both searches read the ways, their order and their bounds from here, so the Dijkstra and the lazy
    search see bit-identical bounds (the lazy search's initial edge estimates are their minima).

    Args:
        layers: the IK nodes per task pose.
        robot: the robot model (limits).
        n_via: the VP-STO segments of every way's run, for the spline bound of its duration; None when
            the evaluation is not :meth:`PlanContext.vpsto_edge` (e.g. a test's stub), whose durations
            are then only known to be at least ``T*``.
    """

    def __init__(self, layers: list[np.ndarray], robot: Any, n_via: int | None = None) -> None:
        self.layers = layers
        self.n_via = n_via
        self.lo = np.asarray(robot.q_lower, dtype=float)
        self.hi = np.asarray(robot.q_upper, dtype=float)
        self.v = np.asarray(robot.v_max, dtype=float)
        self.a = np.asarray(robot.a_max, dtype=float)
        self._rows: dict[tuple[int, int], list[_EdgeWays]] = {}

    def _row(self, layer: int, tail: int) -> list[_EdgeWays]:
        row = self._rows.get((layer, tail))
        if row is None:
            from celltool.motion.bounds import min_time

            qs = self.layers[layer][tail]
            heads = self.layers[layer + 1]
            ends, source, index = edge_ways_many(qs, heads, self.lo, self.hi)
            moves = ends - qs[None, :]
            bounds = np.atleast_1d(np.asarray(min_time(moves, self.v, self.a), dtype=float))
            if self.n_via is None:
                spline = bounds
            else:
                from celltool.motion.vpsto_bound import spline_duration_bound

                spline = np.maximum(bounds, spline_duration_bound(moves, self.v, self.a, self.n_via))
            row = []
            for head in range(heads.shape[0]):
                rows = np.flatnonzero(source == head)
                order = rows[np.argsort(bounds[rows], kind="stable")]
                row.append(_EdgeWays(ends[order], index[order], bounds[order], spline[order]))
            self._rows[(layer, tail)] = row
        return row

    def edge(self, layer: int, tail: int, head: int) -> _EdgeWays:
        """The ways of the edge from node ``tail`` of layer ``layer`` to node ``head`` of the next."""
        return self._row(layer, tail)[head]

    def min_bounds(self, layer: int, *, vpsto: bool = False) -> np.ndarray:
        """(n_layer, n_layer+1) the smallest way bound of every edge [s] (inf for an edge with no way):
        of ``T*``, or with ``vpsto`` of the VP-STO duration bounds (ways evaluated by VP-STO alone)."""
        n_a, n_b = self.layers[layer].shape[0], self.layers[layer + 1].shape[0]
        out = np.full((n_a, n_b), np.inf)
        for tail in range(n_a):
            for head, ways in enumerate(self._row(layer, tail)):
                if ways.bounds.shape[0]:
                    out[tail, head] = ways.vpsto_bounds.min() if vpsto else ways.bounds[0]
        return out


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
    retime_vpsto: bool = False,
    retime_options: RetimeOptions | None = None,
    direct_resolution: float = DIRECT_RESOLUTION,
    lazy: bool = False,
) -> MotionResult:
    """Plan through every task pose by searching the IK graph (LazySP, Dijkstra or A*).

    Layers are the filtered IK sets of the task poses (:meth:`PlanContext.ik`), optionally capped at
    ``max_nodes`` per layer (the first ones in the solver's order). The cost of an edge (v, u) is the
    shortest duration ``T`` over its admissible ways (:func:`celltool.planning.search.edge_ways`) of a
    valid VP-STO motion from v to the way's end value (:meth:`PlanContext.vpsto_edge`, stage
    ``"graph"``) that also passes the dense validator (:meth:`PlanContext.accept`); inf when no way is
    valid. Ways are evaluated in ascending exact lower bound ``T*(way)`` (ties by way index), and among
    ways of equal duration the first in that order is the edge's way.

    Every way's evaluation is a deterministic function of its content key and the plan seed (never of
    the evaluation order or the cache state), and its ``T`` is never below ``T*(way)``. Hence:

    - **LazySP** (``lazy``): every edge starts with the smallest lower bound of its ways (``T*``; with
      VP-STO alone the spline bound of :mod:`celltool.motion.vpsto_bound`); the shortest path under
      these estimates is found, the first edge along it that is not exact has its best way refined by
      one connection (*staged*: the trapezoid and the direct path on every edge of the path before any
      VP-STO run; a way is exact once a valid connection is no longer than the bounds of those not run,
      :class:`_StagedWay`), the edge's estimate becomes the smallest of its ways' estimates, and the
      search repeats; once every edge of the path is exact, its edges are densely validated one at a
      time (a rejected way is infeasible from then on). The path is returned when every edge of it is
      exact and validated. With ``prune_ways=false`` an edge has all its ways evaluated at once.
    - **Dijkstra / A*** (``lazy=false``): an edge is evaluated when its tail is settled. Way pruning
      (``prune_ways``) stops evaluating the ways of an edge once ``T*(next way)`` is no better than the
      best valid ``T`` found, or could neither improve nor tie the head node. The trajectories of the
      best path are then confirmed with the dense validator; a rejected way is infeasible from then on
      and the search runs again over the memoized evaluations.

    Without a heuristic both return the canonical shortest path over the fully evaluated and validated
    graph (:mod:`celltool.planning.search`, "Ties"): the same path, ways and cost bit for bit; the lazy
    search only makes fewer VP-STO runs.

    Connections: by default (the paper's) a way costs its VP-STO run. With ``bound`` and/or ``direct`` a
    way costs the shortest of its valid connections (:meth:`PlanContext.best_valid`): the time-optimal
    trapezoid at ``T*(way)`` (:meth:`PlanContext.bound_edge`; when valid, nothing is shorter and the rest
    is skipped), the TOPP-RA-timed direct path (:meth:`PlanContext.direct_edge`), the VP-STO run, and
    with ``retime_vpsto`` the VP-STO run's path timed by TOPP-RA (:meth:`PlanContext.retimed_edge`,
    whose lower bound is ``T*``, not the spline bound: it can beat VP-STO's own timing).
    Every connection is at least ``T*(way)`` long, so the bounds of both searches stay exact. A
    connection the dense validator rejects is invalid from then on (the paper's VP-STO-only edges: the
    way is infeasible), and the way is evaluated again: its next valid connection counts.

    Args:
        context: the :class:`celltool.planning.context.PlanContext`.
        vpsto_options: :class:`celltool.motion.vpsto.VPSTOOptions` of every way.
        ik_options: :class:`celltool.motion.ik.IKOptions`, or None for the context's.
        heuristic: None (Dijkstra or LazySP), ``"velocity"`` (A* with the paper's heuristic) or
            ``"min-time"`` (A* with the exact minimum-time bound).
        prune_ways: see above.
        max_nodes: keep at most this many IK nodes per layer (None: all).
        bound: also try the time-optimal trapezoid of every way (see above).
        direct: also try the TOPP-RA-timed direct path of every way.
        retime_vpsto: also try every way's VP-STO path timed by TOPP-RA (needs ``bound`` or
            ``direct``: a rejected connection must leave the way's next one).
        retime_options: TOPP-RA settings of ``"direct"`` and ``retime_vpsto`` (None: the defaults).
        direct_resolution: check resolution of the direct path [rad].
        lazy: search with LazySP (needs ``heuristic=None``).

    Returns:
        A :class:`celltool.api.MotionResult`; stats: ``visited_nodes``, ``evaluated_edges``,
        ``vpsto_runs``, ``ways_evaluated``, ``pruned_ways``, ``searches``, ``rejected_ways``,
        ``nodes_per_layer``, ``ik_solutions``, ``lazy``, ...
    """
    if lazy and heuristic is not None:
        raise ValueError("the lazy search takes no heuristic (its edge estimates are the exact bounds)")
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
        "lazy": bool(lazy),
    }
    empty = [i for i, n in enumerate(sizes) if n == 0]
    if empty:
        names = ", ".join(scene.poses[i].name for i in empty)
        return context.no_solution(f"no valid IK solution for task pose(s) {names}", stats)
    if n_p < 2:
        return context.no_solution("a motion needs at least two task poses", stats)

    # the spline bound of VP-STO's durations: only the lazy search reads it, and only for the real VP-STO
    n_via = vpsto_options.n_via if lazy and isinstance(vpsto_options, VPSTOOptions) else None
    graph = _GraphWays(layers, context.robot, n_via)
    seen_ways: set[tuple[int, int, int, int]] = set()
    rejected_ways: set[tuple[int, int, int, int]] = set()

    retime_opts = retime_options if retime_options is not None else RetimeOptions()
    # with connections besides VP-STO, a connection the dense validator rejects is marked invalid in
    # place and the way is evaluated again (its next valid connection counts); with VP-STO alone the way
    # is infeasible from then on
    retry_rejected = bool(bound or direct or retime_vpsto)

    def connections(layer: int, tail: int, head: int, ways: _EdgeWays, pos: int) -> list[_Connection]:
        """The connections of the way at position ``pos`` of an edge's evaluation order, cheapest first,
        each with a lower bound of its duration (memoized by the context)."""
        qs, q_end = layers[layer][tail], ways.ends[pos]
        out: list[_Connection] = []
        t_star = float(ways.bounds[pos])
        if bound:
            out.append(_Connection(lambda: context.bound_edge(layer, qs, q_end), t_star))
        if direct:
            out.append(
                _Connection(
                    lambda: context.direct_edge(layer, qs, q_end, retime_opts, direct_resolution), t_star
                )
            )

        def run_vpsto() -> EdgeEvaluation:
            return context.vpsto_edge(
                layer, qs, q_end, vpsto_options, stage="graph", planner=GRAPH_EDGE_LABEL
            )

        out.append(_Connection(run_vpsto, float(ways.vpsto_bounds[pos]), vpsto=True))
        if retime_vpsto:
            out.append(_Connection(lambda: context.retimed_edge(layer, run_vpsto(), retime_opts), t_star))
        return out

    if lazy:
        picks, path, search_stats = _lazy_graph_search(
            context, graph, sizes, connections, seen_ways, rejected_ways, prune_ways, retry_rejected
        )
    else:

        def evaluate_way(layer: int, tail: int, head: int, ways: _EdgeWays, pos: int) -> EdgeEvaluation:
            """The evaluation of a way: its VP-STO run, or the shortest of its valid connections
            (:meth:`PlanContext.best_valid`; memoized by the context, a rejected one is skipped)."""
            seen_ways.add((layer, tail, head, int(ways.index[pos])))
            links = connections(layer, tail, head, ways, pos)
            if not retry_rejected:
                return links[-1].make()
            best_ev = context.best_valid(
                layer, [c.make for c in links], float(ways.bounds[pos]), confirm=False
            )
            if best_ev is None:
                from celltool.planning.context import EdgeEvaluation

                return EdgeEvaluation.infeasible("no connection of the way is valid", stage="graph")
            return best_ev

        def usable(layer: int, tail: int, head: int, way: int, ev: EdgeEvaluation) -> bool:
            return bool(ev.valid) and (layer, tail, head, way) not in rejected_ways

        picks, path, search_stats = _dijkstra_graph_search(
            context, graph, sizes, heuristic, evaluate_way, usable, rejected_ways, prune_ways, retry_rejected
        )
    stats.update(search_stats)
    stats["ways_evaluated"] = len(seen_ways)
    if path is None:
        return context.no_solution("no valid motion through all task poses in the IK graph", stats)
    stats["path"] = [int(j) for j in path]
    stats["ways"] = [p.way for p in picks]
    return context.result([(p.evaluation, p.start) for p in picks], layers[0][path[0]], stats)


_EvaluateWay = Callable[[int, int, int, _EdgeWays, int], "EdgeEvaluation"]
_Usable = Callable[[int, int, int, int, "EdgeEvaluation"], bool]


def _dijkstra_graph_search(
    context: PlanContext,
    graph: _GraphWays,
    sizes: list[int],
    heuristic: str | None,
    evaluate_way: _EvaluateWay,
    usable: _Usable,
    rejected_ways: set[tuple[int, int, int, int]],
    prune_ways: bool,
    retry_rejected: bool = False,
) -> tuple[list[_ChosenEdge], list[int] | None, dict[str, Any]]:
    """Dijkstra or A* with edges evaluated as tails settle, then dense validation of the best path
    (``retry_rejected``: a rejected connection leaves its way's next one, see :func:`plan_ik_graph`)."""
    n_p = len(sizes)
    layers = graph.layers
    H = None
    if heuristic is not None:
        lbs = [
            layer_lower_bounds(layers[i], layers[i + 1], graph.v, graph.a, context.endless, heuristic)
            for i in range(n_p - 1)
        ]
        H = backward_heuristic(lbs)
    chosen: dict[tuple[int, int, int], _ChosenEdge] = {}
    seen_edges: set[tuple[int, int, int]] = set()
    pruned = 0

    def edge_cost(layer: int, tail: int, head: int, limit: float) -> float:
        nonlocal pruned
        first_time = (layer, tail, head) not in seen_edges
        seen_edges.add((layer, tail, head))
        ways = graph.edge(layer, tail, head)
        best = math.inf
        for pos in range(ways.bounds.shape[0]):
            bound = float(ways.bounds[pos])
            if prune_ways and (bound >= best or bound >= limit):
                if first_time:
                    pruned += int(ways.bounds.shape[0] - pos)
                break
            way = int(ways.index[pos])
            ev = evaluate_way(layer, tail, head, ways, pos)
            if usable(layer, tail, head, way, ev) and ev.T < best:
                best = float(ev.T)
                chosen[(layer, tail, head)] = _ChosenEdge(ev, layers[layer][tail], ways.ends[pos], way)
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
            picks: list[_ChosenEdge] = []
            break
        picks = [chosen[(i, res.path[i], res.path[i + 1])] for i in range(n_p - 1)]
        bad = [i for i, p in enumerate(picks) if not context.accept(i, p.evaluation)]
        if not bad:
            break
        rejected += len(bad)
        if not retry_rejected:
            rejected_ways.update((i, res.path[i], res.path[i + 1], picks[i].way) for i in bad)
    stats = {
        "visited_nodes": visited,
        "evaluated_edges": len(seen_edges),
        "pruned_ways": pruned,
        "searches": searches,
        "rejected_ways": rejected,
    }
    return picks, res.path, stats


@dataclass
class _Connection:
    """One connection of a way: how to run it (memoized by the context) and a lower bound [s] of the
    duration of any valid result (``T*`` of the way; for VP-STO the spline bound, ``vpsto_bounds``)."""

    make: Callable[[], EdgeEvaluation]
    lower: float
    vpsto: bool = False


#: Where a way's staged evaluation stands: ``(estimate, evaluation, exact)``. ``exact``: the evaluation
#: is the way's (None when no connection is valid; the estimate is then inf); else the estimate is a
#: lower bound of the way's value and the evaluation None.
_WayState = tuple[float, "EdgeEvaluation | None", bool]
_INFEASIBLE: _WayState = (math.inf, None, True)


class _StagedWay:
    """The connections of one way, run one at a time in their order (cheapest first), and what the ones
    run so far prove about the way's value.

    The value of a way is the connection :meth:`PlanContext.best_valid` (``confirm=False``) picks from
    all of them: the first valid one in order whose duration reaches the way's bound ``T*`` (nothing is
    shorter; the rest is not looked at), else the shortest valid one (the first on ties). :meth:`state`
    applies that rule to the connections run so far and the lower bounds of the others: once a valid
    connection is no longer than every bound of the remaining ones, no remaining one can be chosen, and
    the way is exact without running them (e.g. a direct path no longer than the VP-STO spline bound
    makes the VP-STO run unnecessary). A connection the dense validator rejected is invalid in place
    and drops out, as it does for :meth:`PlanContext.best_valid`.
    """

    def __init__(self, links: list[_Connection], t_star: float) -> None:
        self.links = links
        self.t_star = t_star
        self.runs: list[EdgeEvaluation] = []

    @property
    def pending(self) -> _Connection | None:
        """The next connection to run, or None when all have run."""
        return self.links[len(self.runs)] if len(self.runs) < len(self.links) else None

    def run_next(self) -> None:
        link = self.pending
        if link is not None:
            self.runs.append(link.make())

    def state(self) -> _WayState:
        found: EdgeEvaluation | None = None
        for ev in self.runs:
            if not ev.valid:
                continue
            if ev.T <= self.t_star * (1.0 + 1e-9):  # best_valid's early end: nothing is shorter
                return float(ev.T), ev, True
            if found is None or ev.T < found.T:
                found = ev
        n = len(self.runs)
        if n < len(self.links):
            rest = min(link.lower for link in self.links[n:])
            if found is None or found.T > rest:
                return (rest if found is None else min(float(found.T), rest)), None, False
        return _INFEASIBLE if found is None else (float(found.T), found, True)


#: Refinement stages of an edge in the lazy search: 0 the best way has a cheap connection (trapezoid,
#: direct path, or the TOPP-RA timing of its VP-STO run's path once that run is made) to run, 1 its
#: VP-STO run is needed, 2 it is exact but not densely validated, 3 exact.
#: Without cheap connections (VP-STO alone) the stages start at 1 and are counted from there (so every
#: edge starts at stage 0, the stage of its first refinement).
_LAZY_STAGES = 3


def _lazy_graph_search(
    context: PlanContext,
    graph: _GraphWays,
    sizes: list[int],
    connections: Callable[[int, int, int, _EdgeWays, int], list[_Connection]],
    seen_ways: set[tuple[int, int, int, int]],
    rejected_ways: set[tuple[int, int, int, int]],
    prune_ways: bool,
    retry_rejected: bool = False,
) -> tuple[list[_ChosenEdge], list[int] | None, dict[str, Any]]:
    """LazySP over the IK graph with staged way evaluations: only the ways of the current shortest path
    are evaluated, one connection at a time (cheap ones first, VP-STO only while a cheap result does not
    already settle the way), then validated (``retry_rejected``: a rejected connection leaves its way's
    next one, see :func:`plan_ik_graph`)."""
    n_p = len(sizes)
    layers = graph.layers
    staged: dict[tuple[int, int, int], list[_StagedWay | None]] = {}
    validated: set[tuple[int, int, int, int]] = set()
    rejected = 0

    def way_state(layer: int, tail: int, head: int, pos: int) -> _WayState:
        ways = graph.edge(layer, tail, head)
        if (layer, tail, head, int(ways.index[pos])) in rejected_ways:
            return _INFEASIBLE
        way = staged[(layer, tail, head)][pos]
        if way is None:  # nothing run yet: the smallest bound of its connections
            first = float(ways.bounds[pos]) if retry_rejected else float(ways.vpsto_bounds[pos])
            return first, None, False
        return way.state()

    def staged_way(layer: int, tail: int, head: int, pos: int) -> _StagedWay:
        slots = staged[(layer, tail, head)]
        way = slots[pos]
        if way is None:
            ways = graph.edge(layer, tail, head)
            seen_ways.add((layer, tail, head, int(ways.index[pos])))
            way = slots[pos] = _StagedWay(connections(layer, tail, head, ways, pos), float(ways.bounds[pos]))
        return way

    def representative(layer: int, tail: int, head: int) -> tuple[int, _WayState]:
        """The first way (in evaluation order) of the edge's smallest estimate, and its state."""
        n_ways = graph.edge(layer, tail, head).bounds.shape[0]
        staged.setdefault((layer, tail, head), [None] * n_ways)
        best_pos, best = -1, _INFEASIBLE
        for pos in range(n_ways):
            state = way_state(layer, tail, head, pos)
            if state[0] < best[0]:
                best_pos, best = pos, state
        return best_pos, best

    def refine(layer: int, tail: int, head: int) -> tuple[float, int]:
        nonlocal rejected
        ways = graph.edge(layer, tail, head)
        pos, (_, ev, exact) = representative(layer, tail, head)
        if not exact:
            todo = [pos] if prune_ways else range(ways.bounds.shape[0])
            for p in todo:
                way = staged_way(layer, tail, head, p)
                if prune_ways:
                    way.run_next()
                else:
                    while way.pending is not None:
                        way.run_next()
        elif ev is not None:
            key = (layer, tail, head, int(ways.index[pos]))
            if context.accept(layer, ev):
                validated.add(key)
            else:  # the evaluation is invalid in place from now on
                rejected += 1
                if not retry_rejected:
                    rejected_ways.add(key)
        pos, (value, ev, exact) = representative(layer, tail, head)
        if not math.isfinite(value):
            return math.inf, stages
        if not exact:
            current = staged[(layer, tail, head)][pos]
            link = current.pending if current is not None else None
            cheap = retry_rejected if current is None else (link is not None and not link.vpsto)
            return value, (0 if cheap else 1) - offset
        return value, (3 if (layer, tail, head, int(ways.index[pos])) in validated else 2) - offset

    offset = 0 if retry_rejected else 1
    stages = _LAZY_STAGES - offset
    estimates = [graph.min_bounds(i, vpsto=not retry_rejected) for i in range(n_p - 1)]
    res = lazy_search(estimates, refine, stages=stages)
    ways_run = [w for slots in staged.values() for w in slots if w is not None]
    stats = {
        "visited_nodes": res.visited_nodes,
        "evaluated_edges": res.evaluated_edges,
        # Ways of the refined edges that never needed an evaluation.
        "pruned_ways": sum(len(slots) for slots in staged.values()) - len(ways_run),
        # Evaluated ways settled (or still bounded) without their VP-STO run.
        "vpsto_skipped": sum(1 for w in ways_run if len(w.runs) < len(w.links)),
        "searches": res.searches,
        "rejected_ways": rejected,
    }
    if res.path is None:
        return [], None, stats
    picks = []
    for i in range(n_p - 1):
        tail, head = res.path[i], res.path[i + 1]
        pos, (_, ev, exact) = representative(i, tail, head)
        if ev is None or not exact:  # unreachable: the search ends only when its path is exact
            raise RuntimeError(f"the lazy search returned an unevaluated edge {i}:{tail} -> {i + 1}:{head}")
        ways = graph.edge(i, tail, head)
        picks.append(_ChosenEdge(ev, layers[i][tail], ways.ends[pos], int(ways.index[pos])))
    return picks, res.path, stats

"""Searches over the layered IK graph of a task-pose sequence.

The motion level of celltool chains rest-to-rest motions through the task poses ``p_1 .. p_n``. The
*IK graph* has one layer per task pose: layer ``i`` holds the IK solutions ``Q[i]`` of pose ``i``
(wrapped to [-pi, pi)), and every node of layer ``i`` is connected to every node of layer ``i + 1``.
A virtual source connects to every node of the first layer at zero cost. The cost of an edge is the
duration of the best motion between its two nodes over the 2^nq ways of the endless joints
(:mod:`celltool.motion.ways`); it is expensive (one VP-STO run per way), so the searches here evaluate
edges *lazily*, through a callback, only when the search needs them:

- :func:`search` is Dijkstra's algorithm (no heuristic, the paper's near-optimal planner) or A*
  (a node heuristic from :func:`backward_heuristic`); an edge is evaluated when its tail is settled,
  and the first settled node of the last layer ends the search with the optimal cost for the given edge
  costs.
- :func:`greedy_search` is the greedy walk of the spline and OMPL-10 variants: from one start
  configuration, take the first candidate end configuration (in a given order) that connects.

Lower bounds of whole layer pairs are computed at once by :func:`layer_lower_bounds` (the paper's
velocity heuristic or the exact rest-to-rest minimum time, :mod:`celltool.motion.bounds`).

Joints with finite position limits: a node's value is then its absolute value, so an edge may only end
exactly at the head node on those joints (:func:`edge_ways`); endless joints may take any way.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import Field

from celltool.api import Options, parse_options
from celltool.errors import UsageError
from celltool.motion.ik import IKOptions
from celltool.motion.vpsto import VPSTOOptions

#: ``edge_cost(layer, tail, head, limit) -> cost``: the cost [s] of the edge from node ``tail`` of layer
#: ``layer`` to node ``head`` of layer ``layer + 1``. ``limit`` is the largest cost that could still
#: improve the head (``dist[head] - dist[tail]``, inf while the head is unreached): the callback may return
#: inf instead of a cost ``>= limit``, which never changes the search result.
EdgeCost = Callable[[int, int, int, float], float]


@dataclass
class SearchResult:
    """The outcome of a layered-graph search.

    Attributes:
        cost: total cost of the best path [s]; inf when no path reaches the last layer.
        path: node index per layer (n_layers ints), or None when there is no path.
        edge_costs: cost of each edge of the path [s] (n_layers - 1 floats), or an empty list.
        visited_nodes: nodes settled (popped for the first time) by the search.
        evaluated_edges: edge-cost callbacks made.
    """

    cost: float
    path: list[int] | None
    edge_costs: list[float] = field(default_factory=list)
    visited_nodes: int = 0
    evaluated_edges: int = 0

    @property
    def found(self) -> bool:
        return self.path is not None


def _check_sizes(layer_sizes: Sequence[int]) -> list[int]:
    sizes = [int(n) for n in layer_sizes]
    if not sizes:
        raise UsageError("a layered graph needs at least one layer")
    if any(n < 0 for n in sizes):
        raise UsageError(f"layer sizes must be non-negative, got {sizes}")
    return sizes


def search(
    layer_sizes: Sequence[int],
    edge_cost: EdgeCost,
    heuristic: Sequence[np.ndarray] | None = None,
) -> SearchResult:
    """Dijkstra (``heuristic=None``) or A* over a layered graph with lazily evaluated edges.

    Every node of the first layer starts at distance 0 (the virtual source). Nodes are settled in
    ascending ``dist + H`` (ties broken by layer, then node index, so the search is deterministic); when
    a node is settled, the edges to the not yet settled nodes of the next layer are evaluated and
    relaxed. The first settled node of the last layer ends the search. With a consistent heuristic
    (``H(v) <= c(v, u) + H(u)``, ``H = 0`` on the last layer) the result is optimal for the given edge
    costs, and A* settles no node that Dijkstra would not settle (up to ties).

    Args:
        layer_sizes: number of nodes per layer (n_layers ints).
        edge_cost: the edge-cost callback (see :data:`EdgeCost`); costs must be >= 0 (inf allowed).
        heuristic: per layer, an (n_i,) array of node heuristics [s] (e.g. :func:`backward_heuristic`),
            or None for Dijkstra.

    Returns:
        The :class:`SearchResult` (path, cost, per-edge costs, visited nodes, evaluated edges).
    """
    sizes = _check_sizes(layer_sizes)
    n_layers = len(sizes)
    if heuristic is None:
        H = [np.zeros(n) for n in sizes]
    else:
        H = [np.asarray(h, dtype=float).reshape(-1) for h in heuristic]
        if [h.shape[0] for h in H] != sizes:
            raise UsageError(f"heuristic sizes {[h.shape[0] for h in H]} do not match layers {sizes}")
    dist = [np.full(n, math.inf) for n in sizes]
    parent = [np.full(n, -1, dtype=np.intp) for n in sizes]
    via = [np.full(n, math.inf) for n in sizes]  # cost of the edge into the node on its best path
    settled = [np.zeros(n, dtype=bool) for n in sizes]
    heap: list[tuple[float, int, int]] = []
    for j in range(sizes[0]):
        dist[0][j] = 0.0
        if math.isfinite(H[0][j]):
            heap.append((float(H[0][j]), 0, j))
    heapq.heapify(heap)
    visited = 0
    evaluated = 0
    while heap:
        _, layer, node = heapq.heappop(heap)
        if settled[layer][node]:
            continue
        settled[layer][node] = True
        visited += 1
        if layer == n_layers - 1:
            path = [node]
            costs: list[float] = []
            for i in range(layer, 0, -1):
                costs.append(float(via[i][path[-1]]))
                path.append(int(parent[i][path[-1]]))
            path.reverse()
            costs.reverse()
            return SearchResult(float(dist[layer][node]), path, costs, visited, evaluated)
        d_v = float(dist[layer][node])
        nxt = layer + 1
        for head in range(sizes[nxt]):
            if settled[nxt][head]:
                continue
            limit = float(dist[nxt][head]) - d_v
            c = float(edge_cost(layer, node, head, limit))
            evaluated += 1
            if c < 0.0 or math.isnan(c):
                raise ValueError(f"edge cost must be >= 0, got {c} for edge {layer}:{node} -> {nxt}:{head}")
            d = d_v + c
            if d < dist[nxt][head]:
                dist[nxt][head] = d
                parent[nxt][head] = node
                via[nxt][head] = c
                f = d + float(H[nxt][head])
                if math.isfinite(f):
                    heapq.heappush(heap, (f, nxt, head))
    return SearchResult(math.inf, None, [], visited, evaluated)


def backward_heuristic(lower_bounds: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The consistent node heuristic of A*: a backward dynamic program over edge lower bounds.

    ``H(v) = min_{u in Q[i+1]} (LB(v, u) + H(u))`` with ``H = 0`` on the last layer. With edge costs
    ``c >= LB`` it is consistent: ``H(v) <= LB(v, u) + H(u) <= c(v, u) + H(u)``.

    Args:
        lower_bounds: for each consecutive layer pair i, an (n_i, n_{i+1}) array of edge lower bounds [s]
            (e.g. :func:`layer_lower_bounds`); inf allowed.

    Returns:
        Per layer an (n_i,) heuristic array [s] (n_layers = len(lower_bounds) + 1).
    """
    mats = [np.asarray(m, dtype=float) for m in lower_bounds]
    for i in range(1, len(mats)):
        if mats[i - 1].shape[1] != mats[i].shape[0]:
            raise UsageError(
                f"lower-bound matrices {i - 1} and {i} do not chain: {mats[i - 1].shape}, {mats[i].shape}"
            )
    if not mats:
        raise UsageError("backward_heuristic needs at least one layer pair")
    H: list[np.ndarray] = [np.zeros(mats[-1].shape[1])]
    for m in reversed(mats):
        nxt = H[0]
        if m.shape[1] == 0:
            H.insert(0, np.full(m.shape[0], math.inf))
        else:
            H.insert(0, np.min(m + nxt[None, :], axis=1))
    return H


def joint_distances(qa: np.ndarray, qb: np.ndarray, endless: np.ndarray) -> np.ndarray:
    """Per-joint distances of the shortest admissible way between every pair of two node sets.

    Args:
        qa: (n_a, nq) tail nodes [rad].
        qb: (n_b, nq) head nodes [rad].
        endless: (nq,) bool, True for joints without position limits (they take the shorter of the two
            ways, ``|wrap(qb - qa)|``); limited joints move exactly to the head value, ``|qb - qa|``.

    Returns:
        (n_a, n_b, nq) distances [rad].
    """
    from celltool.motion.ways import wrap

    qa = np.atleast_2d(np.asarray(qa, dtype=float))
    qb = np.atleast_2d(np.asarray(qb, dtype=float))
    diff = qb[None, :, :] - qa[:, None, :]
    return np.where(np.asarray(endless, dtype=bool)[None, None, :], np.abs(wrap(diff)), np.abs(diff))


def layer_lower_bounds(
    qa: np.ndarray,
    qb: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    endless: np.ndarray,
    kind: str = "min-time",
) -> np.ndarray:
    """Lower bounds of the edge costs between two layers, all pairs at once.

    Args:
        qa: (n_a, nq) tail nodes [rad].
        qb: (n_b, nq) head nodes [rad].
        v_max: (nq,) velocity limits [rad/s].
        a_max: (nq,) acceleration limits [rad/s^2].
        endless: (nq,) bool mask of joints without position limits (see :func:`joint_distances`).
        kind: ``"velocity"`` for the paper's A* heuristic ``max_i D_i / v_i``, or ``"min-time"`` for the
            exact rest-to-rest minimum time ``max_j T_j(D_j)`` (tighter, still admissible).

    Returns:
        (n_a, n_b) lower bounds [s], minimized over the admissible ways.
    """
    from celltool.motion.bounds import min_time, velocity_bound

    D = joint_distances(qa, qb, endless)
    if D.shape[0] == 0 or D.shape[1] == 0:
        return np.zeros(D.shape[:2])
    if kind == "velocity":
        return np.asarray(velocity_bound(D, v_max), dtype=float).reshape(D.shape[:2])
    if kind == "min-time":
        return np.asarray(min_time(D, v_max, a_max), dtype=float).reshape(D.shape[:2])
    raise UsageError(f"unknown lower bound {kind!r} (known: velocity, min-time)")


def edge_ways(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    eps: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """The admissible ways of a graph edge: end values and way indices.

    Endless joints take both directions (:func:`celltool.motion.ways.extend`); a joint with finite limits
    must end exactly at ``qe`` (the node value is absolute there) and inside its limits.

    Args:
        qs: (nq,) tail node [rad].
        qe: (nq,) head node [rad].
        q_lower, q_upper: (nq,) position limits [rad] (inf for endless joints).
        eps: tolerance [rad].

    Returns:
        ``(ends, index)``: (K, nq) end values [rad] and (K,) way indices, ascending.
    """
    from celltool.motion.ways import extend

    qs = np.asarray(qs, dtype=float)
    qe = np.asarray(qe, dtype=float)
    ends, index = extend(qs, qe, q_lower, q_upper, eps, return_index=True)
    limited = np.isfinite(q_lower) | np.isfinite(q_upper)
    if np.any(limited):
        keep = np.all(np.abs(ends[:, limited] - qe[None, limited]) <= 1e-6, axis=1)
        ends, index = ends[keep], index[keep]
    return ends, index


@dataclass
class GreedyStep:
    """One connection of a greedy walk.

    Attributes:
        candidate: index of the chosen candidate in the order given, or -1 when none connected.
        tried: candidates tried (connection callbacks made).
        value: what the connection callback returned for the chosen candidate (None when none).
    """

    candidate: int
    tried: int
    value: Any = None


def greedy_search(
    n_steps: int,
    candidates: Callable[[int], Iterable[Any]],
    connect: Callable[[int, Any], Any | None],
    advance: Callable[[int, Any, Any], None],
) -> tuple[list[GreedyStep], bool]:
    """The greedy walk of the spline and OMPL-10 variants over the layers of the IK graph.

    For each step ``k`` (segment from pose k to pose k + 1), the candidates (end configurations, already
    ordered, e.g. by distance from the current start) are tried in order; the first one whose
    ``connect`` returns a value is taken, ``advance`` moves the walk there, and the next step begins.
    A step with no connecting candidate ends the walk without a motion.

    Args:
        n_steps: number of steps (segments).
        candidates: ``candidates(k)`` yields the ordered candidates of step k (called after the previous
            ``advance``).
        connect: ``connect(k, candidate)`` returns a connection (e.g. an edge evaluation) or None when
            the candidate does not connect.
        advance: ``advance(k, candidate, connection)`` records the chosen connection.

    Returns:
        ``(steps, complete)``: the steps made, and whether every step connected.
    """
    steps: list[GreedyStep] = []
    for k in range(int(n_steps)):
        tried = 0
        chosen: GreedyStep | None = None
        for idx, cand in enumerate(candidates(k)):
            tried += 1
            value = connect(k, cand)
            if value is not None:
                chosen = GreedyStep(idx, tried, value)
                advance(k, cand, value)
                break
        if chosen is None:
            steps.append(GreedyStep(-1, tried, None))
            return steps, False
        steps.append(chosen)
    return steps, True


# ---------------------------------------------------------------------------------------------------
# Planning on the IK graph (the near-optimal planner and its A* variant)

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


class IKGraphOptions(Options):
    """Options shared by the IK-graph planners (``near-optimal`` and ``astar``).

    Attributes:
        ik: IK settings (None: the plan context's, i.e. the defaults of :class:`IKOptions`).
        vpsto: VP-STO settings of every way (nested: ``-o vpsto.max_iter=100``).
        prune_ways: evaluate ways in ascending lower bound and skip those that cannot win
            (result-neutral); false evaluates every way (paper-faithful timing).
        max_nodes: keep at most this many IK nodes per task pose (None: all).
    """

    ik: IKOptions | None = None
    vpsto: VPSTOOptions = VPSTOOptions(**GRAPH_VPSTO_DEFAULTS)
    prune_ways: bool = True
    max_nodes: int | None = Field(None, ge=1)


def run_ik_graph_planner(
    planner: Any, problem: Any, options: Any, *, rng: np.random.Generator, context: Any, heuristic: str | None
) -> Any:
    """The body of an IK-graph planner's ``plan``: validate its options, then :func:`plan_ik_graph`.

    Args:
        planner: the planner instance (its ``name`` and ``Options`` are used).
        problem: the :class:`celltool.api.MotionProblem`.
        options: an instance of ``planner.Options`` (an :class:`IKGraphOptions`) or a mapping of them.
        rng: seeds a fresh context when ``context`` is None.
        context: the :class:`celltool.planning.context.PlanContext`, or None.
        heuristic: None (Dijkstra), ``"velocity"`` or ``"min-time"`` (A*).
    """
    from celltool.planning.context import context_for

    if not isinstance(options, planner.Options):
        options = parse_options(planner.Options, options, component=planner.name)
    ctx = context_for(problem, context, rng)
    result = plan_ik_graph(
        ctx,
        vpsto_options=options.vpsto,
        ik_options=options.ik,
        heuristic=heuristic,
        prune_ways=options.prune_ways,
        max_nodes=options.max_nodes,
    )
    result.stats["planner"] = planner.name
    return result


@dataclass
class _ChosenEdge:
    evaluation: Any
    start: np.ndarray
    end: np.ndarray
    way: int


def plan_ik_graph(
    context: Any,
    *,
    vpsto_options: Any,
    ik_options: Any = None,
    heuristic: str | None = None,
    prune_ways: bool = True,
    max_nodes: int | None = None,
) -> Any:
    """Plan through every task pose by searching the IK graph (Dijkstra or A*).

    Layers are the filtered IK sets of the task poses (:meth:`PlanContext.ik`), optionally capped at
    ``max_nodes`` per layer (the first ones in the solver's order). The cost of an edge (v, u) is the
    shortest duration ``T`` over its admissible ways (:func:`edge_ways`) of a valid VP-STO motion from
    v to the way's end value (:meth:`PlanContext.vpsto_edge`, stage ``"graph"``); inf when no way is
    valid. Ways are evaluated in ascending exact lower bound ``T*(way)`` (ties by way index).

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
            ev = context.vpsto_edge(
                layer, qs, ends[j], vpsto_options, stage="graph", planner=GRAPH_EDGE_LABEL
            )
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


# ---------------------------------------------------------------------------------------------------
# The greedy walk (the spline and OMPL-10 variants)

#: ``connect(k, qs, q_end) -> EdgeEvaluation | None``: a valid connection of segment k, or None.
Connect = Callable[[int, np.ndarray, np.ndarray], Any]


def order_candidates(
    qs: np.ndarray, ends: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, metric: str = "euclidean"
) -> np.ndarray:
    """The paper's ``SortDistance``: indices of the candidate end values, nearest first.

    Args:
        qs: (nq,) start [rad].
        ends: (K, nq) candidate end values [rad].
        v_max, a_max: (nq,) limits [rad/s, rad/s^2] (used by ``"min-time"``).
        metric: ``"euclidean"`` (``||q_end - qs||_2``, the default) or ``"min-time"`` (the exact
            rest-to-rest minimum time of the way).

    Returns:
        (K,) indices into ``ends``, ascending distance (stable: ties keep the input order).
    """
    from celltool.motion.bounds import min_time

    d = np.asarray(ends, dtype=float) - np.asarray(qs, dtype=float)[None, :]
    if metric == "euclidean":
        dist = np.linalg.norm(d, axis=1)
    elif metric == "min-time":
        dist = np.atleast_1d(np.asarray(min_time(d, v_max, a_max), dtype=float))
    else:
        raise UsageError(f"unknown sort metric {metric!r} (known: euclidean, min-time)")
    return np.argsort(dist, kind="stable")


class GreedyOptions(Options):
    """Options shared by the greedy planners (``spline`` and ``ompl10``).

    Attributes:
        ik: IK settings (None: the plan context's).
        sort: the SortDistance metric: ``euclidean`` (the default) or ``min-time``.
        max_candidates: try at most this many candidates per segment (None: all, as in the paper).
        max_nodes: use at most this many IK nodes per task pose (None: all).
    """

    ik: IKOptions | None = None
    sort: Literal["euclidean", "min-time"] = "euclidean"
    max_candidates: int | None = Field(None, ge=1)
    max_nodes: int | None = Field(None, ge=1)

    def search_arguments(self) -> dict[str, Any]:
        """The keyword arguments of :func:`plan_greedy` these options set."""
        return {
            "ik_options": self.ik,
            "sort": self.sort,
            "max_candidates": self.max_candidates,
            "max_nodes": self.max_nodes,
        }


def plan_greedy(
    context: Any,
    connect: Connect,
    *,
    ik_options: Any = None,
    sort: str = "euclidean",
    max_candidates: int | None = None,
    max_nodes: int | None = None,
) -> Any:
    """The greedy motion of the spline and OMPL-10 variants (the paper's Algorithm 2).

    Start at the IK node of the first task pose with the smallest Euclidean norm. For every next pose,
    the candidates are the end values of every way to every IK node of that pose
    (:func:`celltool.motion.ways.extend_many`), sorted by ``sort`` (:func:`order_candidates`); the first
    candidate that ``connect`` connects (and whose trajectory passes the dense validator,
    :meth:`PlanContext.accept`) is taken and becomes the next start (unwrapped). A pose with no
    connecting candidate ends the plan with NO_SOLUTION.

    Args:
        context: the :class:`celltool.planning.context.PlanContext`.
        connect: the connection (see :data:`Connect`).
        ik_options: :class:`celltool.motion.ik.IKOptions`, or None for the context's.
        sort: ``"euclidean"`` or ``"min-time"``.
        max_candidates: try at most this many candidates per segment (None: all, as in the paper).
        max_nodes: use at most this many IK nodes per task pose, the first in the solver's order (None:
            all), as :func:`plan_ik_graph` does.

    Returns:
        A :class:`celltool.api.MotionResult`; stats: ``candidates`` (per segment, the number available),
        ``tried`` (per segment, the number tried), ``ik_solutions``, ...
    """
    from celltool.motion.ways import extend_many

    robot = context.robot
    scene = context.scene
    lo = np.asarray(robot.q_lower, dtype=float)
    hi = np.asarray(robot.q_upper, dtype=float)
    v = np.asarray(robot.v_max, dtype=float)
    a = np.asarray(robot.a_max, dtype=float)
    stats: dict[str, Any] = {"candidates": [], "tried": [], "sort": sort}
    if scene.n_poses < 2:
        return context.no_solution("a motion needs at least two task poses", stats)

    def nodes(i: int) -> np.ndarray:
        Q = context.ik(i, ik_options)
        return Q if max_nodes is None else Q[: int(max_nodes)]

    Q0 = nodes(0)
    if Q0.shape[0] == 0:
        return context.no_solution(f"no valid IK solution for task pose {scene.poses[0].name}", stats)
    start = Q0[int(np.argmin(np.linalg.norm(Q0, axis=1)))].copy()
    state = {"q": start.copy()}
    picks: list[tuple[Any, np.ndarray]] = []
    unreachable: list[str] = []

    def candidates(k: int) -> list[np.ndarray]:
        Qn = nodes(k + 1)
        if Qn.shape[0] == 0:
            unreachable.append(scene.poses[k + 1].name)
            stats["candidates"].append(0)
            return []
        ends, _, _ = extend_many(state["q"], Qn, lo, hi)
        order = order_candidates(state["q"], ends, v, a, sort)
        stats["candidates"].append(int(order.shape[0]))
        if max_candidates is not None:
            order = order[: int(max_candidates)]
        return [ends[j] for j in order]

    def do_connect(k: int, q_end: np.ndarray) -> Any:
        ev = connect(k, state["q"], q_end)
        if ev is None or not ev.valid or not context.accept(k, ev):
            return None
        return ev

    def advance(k: int, q_end: np.ndarray, ev: Any) -> None:
        picks.append((ev, state["q"].copy()))
        state["q"] = np.asarray(q_end, dtype=float).copy()

    steps, complete = greedy_search(scene.n_segments, candidates, do_connect, advance)
    stats["tried"] = [s.tried for s in steps]
    if not complete:
        k = len(steps) - 1
        if unreachable:
            return context.no_solution(f"no valid IK solution for task pose {unreachable[-1]}", stats)
        return context.no_solution(
            f"no candidate of segment {k} ({scene.poses[k].name} -> {scene.poses[k + 1].name}) connects",
            stats,
        )
    return context.result(picks, start, stats)

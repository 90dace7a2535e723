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
- :func:`lazy_search` is LazySP (Dellin & Srinivasa, ICAPS 2016): every edge starts with a lower bound
  of its cost, the shortest path under the current estimates is found by :func:`shortest_path`, and
  only the edges of that path are refined (evaluated), one at a time, until the path is exact. It
  returns the same path and cost as :func:`search` over the exactly evaluated graph while evaluating far
  fewer edges when the bounds are tight.
- :func:`greedy_search` is the greedy walk of the spline and OMPL-10 variants: from one start
  configuration, take the first candidate end configuration (in a given order) that connects.

Lower bounds of whole layer pairs are computed at once by :func:`layer_lower_bounds` (the paper's
velocity heuristic or the exact rest-to-rest minimum time, :mod:`celltool.motion.bounds`).

Joints with finite position limits: a node's value is then its absolute value, so an edge may only end
exactly at the head node on those joints (:func:`edge_ways`); endless joints may take any way.

Ties. Path costs are sums in floating point, accumulated from the first layer on (``d = dist[tail] +
c``), and both :func:`search` (without a heuristic) and :func:`shortest_path` return the *canonical*
shortest path: its last node is the lowest-index node of the last layer at the minimal cost, and the
node before each node ``u`` of it is the lowest-index tail ``v`` with ``dist[v] + c(v, u) == dist[u]``.
With positive edge costs this is a function of the edge costs alone, so Dijkstra over the evaluated
graph and LazySP give the same path bit for bit, ties included.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: ``edge_cost(layer, tail, head, limit) -> cost``: the cost [s] of the edge from node ``tail`` of layer
#: ``layer`` to node ``head`` of layer ``layer + 1``. ``limit`` is a cost from which the edge can neither
#: improve nor tie the head (``dist[tail] + c > dist[head]`` in floating point for every ``c >= limit``,
#: :func:`tie_limit`; inf while the head is unreached): the callback may return inf instead of a cost
#: ``>= limit``, which never changes the search result.
EdgeCost = Callable[[int, int, int, float], float]

#: ``refine(layer, tail, head) -> (estimate, stage)``: one step of work on the edge from node ``tail`` of
#: layer ``layer`` to node ``head`` of layer ``layer + 1`` (e.g. one VP-STO run of one of its ways, or the
#: dense validation of its best way), returning the edge's new cost estimate [s] (a lower bound of its
#: exact cost, never below the previous estimate) and its stage: ``0 <= stage < stages`` while the
#: estimate may still rise, ``stages`` once it is exact. Every call must do work, so that an edge becomes
#: exact after finitely many calls.
EdgeRefine = Callable[[int, int, int], tuple[float, int]]


@dataclass
class SearchResult:
    """The outcome of a layered-graph search.

    Attributes:
        cost: total cost of the best path [s]; inf when no path reaches the last layer.
        path: node index per layer (n_layers ints), or None when there is no path.
        edge_costs: cost of each edge of the path [s] (n_layers - 1 floats), or an empty list.
        visited_nodes: nodes settled (popped for the first time) by :func:`search`; distinct nodes on the
            paths examined by :func:`lazy_search`.
        evaluated_edges: edge-cost callbacks made (:func:`search`); distinct edges refined at least once
            (:func:`lazy_search`).
        refinements: refine callbacks made (:func:`lazy_search`; 0 for :func:`search`).
        searches: shortest-path searches made (:func:`lazy_search`; 1 for :func:`search`).
    """

    cost: float
    path: list[int] | None
    edge_costs: list[float] = field(default_factory=list)
    visited_nodes: int = 0
    evaluated_edges: int = 0
    refinements: int = 0
    searches: int = 1

    @property
    def found(self) -> bool:
        return self.path is not None


def _check_sizes(layer_sizes: Sequence[int]) -> list[int]:
    sizes = [int(n) for n in layer_sizes]
    if not sizes:
        raise ValueError("a layered graph needs at least one layer")
    if any(n < 0 for n in sizes):
        raise ValueError(f"layer sizes must be non-negative, got {sizes}")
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
    relaxed; a head reached at the same distance from a lower-index tail takes that tail as its parent.
    The first settled node of the last layer ends the search. With a consistent heuristic
    (``H(v) <= c(v, u) + H(u)``, ``H = 0`` on the last layer) the result is optimal for the given edge
    costs, and A* settles no node that Dijkstra would not settle (up to ties). Without a heuristic and
    with positive costs the path is the canonical one of the module docstring (that of
    :func:`shortest_path` over the same costs).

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
            raise ValueError(f"heuristic sizes {[h.shape[0] for h in H]} do not match layers {sizes}")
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
            d_head = float(dist[nxt][head])
            c = float(edge_cost(layer, node, head, tie_limit(d_v, d_head)))
            evaluated += 1
            if c < 0.0 or math.isnan(c):
                raise ValueError(f"edge cost must be >= 0, got {c} for edge {layer}:{node} -> {nxt}:{head}")
            d = d_v + c
            if d < d_head:
                dist[nxt][head] = d
                parent[nxt][head] = node
                via[nxt][head] = c
                f = d + float(H[nxt][head])
                if math.isfinite(f):
                    heapq.heappush(heap, (f, nxt, head))
            elif d == d_head and math.isfinite(d) and node < parent[nxt][head]:
                parent[nxt][head] = node  # the canonical tie-break: the lowest-index tail
                via[nxt][head] = c
    return SearchResult(math.inf, None, [], visited, evaluated)


def tie_limit(d_tail: float, d_head: float) -> float:
    """A cost from which an edge can neither improve nor tie its head: ``d_tail + c > d_head`` for every
    ``c >= tie_limit(d_tail, d_head)`` in floating point (inf while the head is unreached).

    ``d_head - d_tail`` itself may be off by an ulp either way, so the limit adds three ulps of
    ``d_head`` (a search may then evaluate an edge that misses the head by less than that; it never
    skips one that could reach or tie it). Floating-point addition is monotone, so every larger cost
    gives a larger sum.
    """
    if math.isinf(d_head):
        return math.inf
    return max(d_head - d_tail, 0.0) + 3.0 * math.ulp(d_head)


def shortest_path(costs: Sequence[np.ndarray]) -> SearchResult:
    """The canonical shortest path through a layered graph whose edge costs are all known.

    A forward dynamic program from the virtual source (every node of the first layer at distance 0):
    ``dist[u] = min_v (dist[v] + c(v, u))``, accumulated in floating point layer by layer, the lowest-
    index tail on ties, and the lowest-index node of the last layer at the minimal distance (the
    canonical path of the module docstring; :func:`search` returns the same one over the same costs).

    Args:
        costs: for each consecutive layer pair i, an (n_i, n_{i+1}) array of edge costs [s] (>= 0, inf
            allowed).

    Returns:
        The :class:`SearchResult` (``visited_nodes`` and ``evaluated_edges`` are 0).
    """
    mats = [np.asarray(m, dtype=float) for m in costs]
    if not mats:
        raise ValueError("shortest_path needs at least one layer pair")
    dist = np.zeros(mats[0].shape[0])
    parents: list[np.ndarray] = []
    for i, m in enumerate(mats):
        if m.shape[0] != dist.shape[0]:
            raise ValueError(
                f"edge-cost matrix {i} has {m.shape[0]} rows, layer {i} has {dist.shape[0]} nodes"
            )
        if m.shape[1] == 0 or m.shape[0] == 0:
            return SearchResult(math.inf, None, [], 0, 0)
        total = dist[:, None] + m
        best = np.argmin(total, axis=0)  # the first (lowest-index) tail of the minimum
        parents.append(best)
        dist = total[best, np.arange(m.shape[1])]
    last = int(np.argmin(dist))
    if not math.isfinite(float(dist[last])):
        return SearchResult(math.inf, None, [], 0, 0)
    path = [last]
    for best in reversed(parents):
        path.append(int(best[path[-1]]))
    path.reverse()
    edge_costs = [float(mats[i][path[i], path[i + 1]]) for i in range(len(mats))]
    return SearchResult(float(dist[last]), path, edge_costs, 0, 0)


def lazy_search(
    estimates: Sequence[np.ndarray],
    refine: EdgeRefine,
    stages: int = 1,
) -> SearchResult:
    """LazySP over a layered graph: refine only the edges of the current shortest path until it is exact.

    Every edge starts with a lower bound of its exact cost at stage 0 (``estimates``). Each iteration finds
    the canonical shortest path under the current estimates (:func:`shortest_path`) and refines one of
    its edges that is not exact yet: the first along the path among those of the lowest stage (so with
    two stages, e.g. VP-STO runs then dense validation, every edge of a path is evaluated before any is
    validated). The search ends when every edge of the shortest path is exact: other paths are at
    least as long under their estimates, hence under their exact costs, and the canonical tie-break is
    a fixed order of paths, so the result is the path and cost :func:`shortest_path` (and
    :func:`search`) would return over the exactly evaluated graph, bit for bit.

    With the first-edge selector an edge is refined only when the path up to its tail is exact: its
    tail lies no farther from the source than the optimum, which is the condition under which Dijkstra
    settles it. So no edge is refined that Dijkstra's search over the exact costs would not evaluate
    (ties aside), and usually far fewer.

    Args:
        estimates: for each consecutive layer pair i, an (n_i, n_{i+1}) array of lower bounds [s] of
            the edge costs (>= 0; inf for an edge known to be infeasible, which is never refined).
        refine: the refine callback (see :data:`EdgeRefine`).
        stages: number of refinement stages of an edge (its stage is ``stages`` once it is exact).

    Returns:
        The :class:`SearchResult`: the path, its exact cost and edge costs, the distinct nodes on the
        paths examined (``visited_nodes``), the edges refined (``evaluated_edges``), the refine calls
        (``refinements``) and the shortest-path searches (``searches``).
    """
    est = [np.array(m, dtype=float, copy=True) for m in estimates]
    if not est:
        raise ValueError("lazy_search needs at least one layer pair")
    for i in range(1, len(est)):
        if est[i - 1].shape[1] != est[i].shape[0]:
            raise ValueError(
                f"estimate matrices {i - 1} and {i} do not chain: {est[i - 1].shape}, {est[i].shape}"
            )
    if any(np.any(np.isnan(m)) or np.any(m < 0.0) for m in est):
        raise ValueError("edge-cost estimates must be >= 0 (inf allowed)")
    stage = [np.where(np.isinf(m), stages, 0).astype(np.intp) for m in est]
    visited: set[tuple[int, int]] = set()
    refined: set[tuple[int, int, int]] = set()
    refinements = 0
    searches = 0
    while True:
        res = shortest_path(est)
        searches += 1
        if res.path is None:
            return SearchResult(math.inf, None, [], len(visited), len(refined), refinements, searches)
        path = res.path
        visited.update(enumerate(path))
        levels = [int(stage[i][path[i], path[i + 1]]) for i in range(len(est))]
        low = min(levels)
        if low >= stages:
            res.visited_nodes = len(visited)
            res.evaluated_edges = len(refined)
            res.refinements = refinements
            res.searches = searches
            return res
        i = levels.index(low)
        tail, head = path[i], path[i + 1]
        value, level = refine(i, tail, head)
        refinements += 1
        refined.add((i, tail, head))
        value = float(value)
        if math.isnan(value) or value < est[i][tail, head]:
            raise ValueError(
                f"a refined estimate must not fall: edge {i}:{tail} -> {i + 1}:{head} went from "
                f"{est[i][tail, head]} to {value}"
            )
        est[i][tail, head] = value
        stage[i][tail, head] = stages if math.isinf(value) else min(max(int(level), 0), stages)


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
            raise ValueError(
                f"lower-bound matrices {i - 1} and {i} do not chain: {mats[i - 1].shape}, {mats[i].shape}"
            )
    if not mats:
        raise ValueError("backward_heuristic needs at least one layer pair")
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
    raise ValueError(f"unknown lower bound {kind!r} (known: velocity, min-time)")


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
    ends, _, index = edge_ways_many(qs, np.asarray(qe, dtype=float)[None, :], q_lower, q_upper, eps)
    return ends, index


def edge_ways_many(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    eps: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`edge_ways` from one tail node to every node of the next layer at once.

    Args:
        qs: (nq,) tail node [rad].
        qe: (m, nq) head nodes [rad].
        q_lower, q_upper, eps: as in :func:`edge_ways`.

    Returns:
        ``(ends, source, index)``: (K, nq) end values [rad], (K,) head of each row and (K,) way index;
        rows ordered by head, then way index (the rows of one head are exactly :func:`edge_ways`'s).
    """
    from celltool.motion.ways import extend_many

    qs = np.asarray(qs, dtype=float)
    qe = np.atleast_2d(np.asarray(qe, dtype=float))
    ends, source, index = extend_many(qs, qe, q_lower, q_upper, eps)
    limited = np.isfinite(q_lower) | np.isfinite(q_upper)
    if np.any(limited):
        keep = np.all(np.abs(ends[:, limited] - qe[source][:, limited]) <= 1e-6, axis=1)
        ends, source, index = ends[keep], source[keep], index[keep]
    return ends, source, index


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

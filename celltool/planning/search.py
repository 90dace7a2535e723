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
from typing import Any

import numpy as np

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

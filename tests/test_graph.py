"""Layered IK-graph searches on synthetic edge costs: Dijkstra and A* against brute force."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest

from celltool.planning.search import (
    backward_heuristic,
    edge_ways,
    greedy_search,
    joint_distances,
    layer_lower_bounds,
    search,
)


def _random_graph(rng: np.random.Generator, sizes: list[int], p_inf: float = 0.2):
    costs = []
    for a, b in itertools.pairwise(sizes):
        c = rng.uniform(0.5, 3.0, size=(a, b))
        c[rng.random((a, b)) < p_inf] = math.inf
        costs.append(c)
    return costs


def _brute_force(costs: list[np.ndarray], sizes: list[int]) -> float:
    best = math.inf
    for path in itertools.product(*[range(n) for n in sizes]):
        total = sum(costs[i][path[i], path[i + 1]] for i in range(len(costs)))
        best = min(best, total)
    return best


def _callback(costs, calls):
    def edge_cost(layer, tail, head, limit):
        calls.append((layer, tail, head))
        return float(costs[layer][tail, head])

    return edge_cost


@pytest.mark.parametrize("graph_seed", range(8))
def test_dijkstra_matches_brute_force(graph_seed: int) -> None:
    rng = np.random.default_rng(graph_seed)
    sizes = [int(n) for n in rng.integers(1, 5, size=4)]
    costs = _random_graph(rng, sizes)
    calls: list = []
    res = search(sizes, _callback(costs, calls))
    expected = _brute_force(costs, sizes)
    if math.isinf(expected):
        assert res.path is None and math.isinf(res.cost)
        return
    assert res.cost == pytest.approx(expected, abs=1e-12)
    assert len(res.path) == len(sizes)
    # The per-edge costs are those of the returned path and sum to the cost.
    along = [costs[i][res.path[i], res.path[i + 1]] for i in range(len(costs))]
    assert res.edge_costs == pytest.approx(along)
    assert sum(res.edge_costs) == pytest.approx(res.cost)
    # Every edge is evaluated at most once (lazy evaluation, memo-free).
    assert len(calls) == len(set(calls)) == res.evaluated_edges


@pytest.mark.parametrize("graph_seed", range(8))
def test_astar_same_cost_fewer_or_equal_evaluations(graph_seed: int) -> None:
    rng = np.random.default_rng(100 + graph_seed)
    sizes = [int(n) for n in rng.integers(2, 6, size=5)]
    costs = _random_graph(rng, sizes, p_inf=0.1)
    # Lower bounds: a random fraction of each finite cost (admissible), zero under inf costs.
    lbs = [np.where(np.isfinite(c), c * rng.uniform(0.3, 1.0, size=c.shape), 0.0) for c in costs]
    H = backward_heuristic(lbs)
    dij_calls: list = []
    ast_calls: list = []
    dij = search(sizes, _callback(costs, dij_calls))
    ast = search(sizes, _callback(costs, ast_calls), heuristic=H)
    assert ast.cost == pytest.approx(dij.cost, abs=1e-12)
    assert ast.evaluated_edges <= dij.evaluated_edges
    assert ast.visited_nodes <= dij.visited_nodes


def test_astar_with_exact_heuristic_follows_the_optimal_path_only() -> None:
    rng = np.random.default_rng(7)
    sizes = [4, 4, 4, 4]
    costs = _random_graph(rng, sizes, p_inf=0.0)
    H = backward_heuristic(costs)  # the exact cost-to-go
    res = search(sizes, _callback(costs, []), heuristic=H)
    assert res.cost == pytest.approx(_brute_force(costs, sizes))
    # Ties aside, A* with the exact cost-to-go settles one node per layer.
    assert res.visited_nodes == len(sizes)
    assert res.evaluated_edges == 4 * (len(sizes) - 1)


def test_limit_pruned_callback_gives_the_same_result() -> None:
    """Returning inf for edges that cannot improve their head changes nothing."""
    rng = np.random.default_rng(3)
    sizes = [3, 5, 4, 5, 2]
    costs = _random_graph(rng, sizes, p_inf=0.15)
    full = search(sizes, _callback(costs, []))
    pruned_limits: list[float] = []

    def pruned(layer, tail, head, limit):
        pruned_limits.append(limit)
        c = float(costs[layer][tail, head])
        return math.inf if c >= limit else c

    res = search(sizes, pruned)
    assert res.cost == full.cost
    assert res.path == full.path
    assert any(math.isfinite(x) for x in pruned_limits)


def test_empty_layer_means_no_path() -> None:
    res = search([2, 0, 3], lambda *a: 1.0)
    assert res.path is None and math.isinf(res.cost) and res.evaluated_edges == 0


def test_backward_heuristic_values() -> None:
    lb = [np.array([[1.0, 2.0], [3.0, 0.5]]), np.array([[2.0], [0.25]])]
    H = backward_heuristic(lb)
    np.testing.assert_allclose(H[2], [0.0])
    np.testing.assert_allclose(H[1], [2.0, 0.25])
    np.testing.assert_allclose(H[0], [min(1 + 2, 2 + 0.25), min(3 + 2, 0.5 + 0.25)])
    with pytest.raises(ValueError):
        backward_heuristic([np.zeros((2, 3)), np.zeros((2, 1))])


def test_layer_lower_bounds_velocity_and_min_time() -> None:
    v = np.array([2.0, 2.0, 2.5, 3.0, 3.0, 3.0])
    a = np.array([5.0, 5.0, 6.0, 8.0, 8.0, 8.0])
    qa = np.zeros((1, 6))
    qb = np.array(
        [[1.0, -2.0, 0.5, 3.0, -0.2, 2.5], [1.0 + 2 * np.pi, -2.0, 0.5, 3.0 - 2 * np.pi, -0.2, 2.5]]
    )
    endless = np.ones(6, dtype=bool)
    T = layer_lower_bounds(qa, qb, v, a, endless, "min-time")
    assert T.shape == (1, 2)
    # The reference check value of the exact bound (joint 2 limits it) is 1.400 s; both rows are equal
    # modulo 2 pi, so both give it.
    np.testing.assert_allclose(T[0], [1.4, 1.4], atol=1e-9)
    h = layer_lower_bounds(qa, qb, v, a, endless, "velocity")
    # max |wrap(dq)| / v: joint 3 wraps 3.0 -> 3.0 (< pi), 3/3 = 1.0; joint 1: 2/2 = 1.0.
    np.testing.assert_allclose(h[0], [1.0, 1.0], atol=1e-12)
    assert np.all(h <= T + 1e-12)
    # A limited joint cannot wrap: its full distance counts.
    limited = endless.copy()
    limited[0] = False
    T2 = layer_lower_bounds(qa, qb, v, a, limited, "min-time")
    assert T2[0, 1] > T2[0, 0]
    with pytest.raises(ValueError):
        layer_lower_bounds(qa, qb, v, a, endless, "bogus")


def test_joint_distances_shape_and_wrap() -> None:
    qa = np.array([[3.0, 0.0]])
    qb = np.array([[-3.0, 0.5], [0.0, -0.5]])
    D = joint_distances(qa, qb, np.array([True, False]))
    assert D.shape == (1, 2, 2)
    np.testing.assert_allclose(D[0, 0], [2 * np.pi - 6.0, 0.5])
    np.testing.assert_allclose(D[0, 1], [3.0, 0.5])


def test_edge_ways_endless_and_limited() -> None:
    qs = np.array([0.1, 0.2, 0.3])
    qe = np.array([1.0, -1.0, 0.3])
    inf = np.full(3, np.inf)
    ends, idx = edge_ways(qs, qe, -inf, inf)
    # Joint 2 does not move, so 2 x 2 ways remain.
    assert ends.shape == (4, 3) and list(idx) == sorted(idx)
    np.testing.assert_allclose(np.mod(ends - qe + np.pi, 2 * np.pi) - np.pi, 0.0, atol=1e-12)
    lo = np.array([-np.inf, -np.pi, -np.inf])
    hi = np.array([np.inf, np.pi, np.inf])
    ends_l, _ = edge_ways(qs, qe, lo, hi)
    assert ends_l.shape == (2, 3)
    np.testing.assert_allclose(ends_l[:, 1], -1.0)


def test_greedy_search_takes_first_connecting_candidate() -> None:
    taken: list = []
    steps, ok = greedy_search(
        3,
        candidates=lambda k: [10 * k + j for j in range(4)],
        connect=lambda k, c: c if c % 10 == (k + 1) % 4 else None,
        advance=lambda k, c, v: taken.append(v),
    )
    assert ok
    assert taken == [1, 12, 23]
    assert [s.tried for s in steps] == [2, 3, 4]
    steps, ok = greedy_search(2, lambda k: [1, 2], lambda k, c: None, lambda *a: None)
    assert not ok and steps[-1].candidate == -1 and steps[-1].tried == 2


class _FakeContext:
    """A plan context over a 1-joint robot with synthetic edge costs (for plan_ik_graph)."""

    def __init__(self, layers, reject=()):
        from types import SimpleNamespace

        self.layers = [np.asarray(layer, dtype=float).reshape(-1, 1) for layer in layers]
        self.robot = SimpleNamespace(
            q_lower=np.array([-np.inf]),
            q_upper=np.array([np.inf]),
            v_max=np.array([1.0]),
            a_max=np.array([np.inf]),
        )
        self.scene = SimpleNamespace(
            n_poses=len(layers), poses=[SimpleNamespace(name=f"pose {i}") for i in range(len(layers))]
        )
        self.endless = np.array([True])
        self.reject = {(k, round(float(q), 6)) for k, q in reject}
        self.runs = 0
        self.accepted: list = []

    def ik(self, i, options=None):
        return self.layers[i]

    def vpsto_edge(self, k, qs, q_end, options, *, stage, planner):
        from celltool.planning.context import EdgeEvaluation

        self.runs += 1
        # Duration: the exact bound |dq| / v plus a deterministic, way-dependent surcharge.
        d = abs(float(q_end[0] - qs[0]))
        T = d + 0.1 + 0.05 * np.sin(3.0 * float(q_end[0]))
        return EdgeEvaluation(T=T, cost=T, n_c=0, valid=True, trajectory=("way", k, float(q_end[0])))

    def accept(self, k, ev):
        key = (k, round(ev.trajectory[2], 6))
        if key in self.reject:
            ev.valid = False
            ev.T = math.inf
            return False
        self.accepted.append(key)
        return True

    def result(self, segments, start, stats):
        return {"segments": [(ev.T, ev.trajectory) for ev, _ in segments], "start": start, "stats": stats}

    def no_solution(self, message, stats):
        return {"message": message, "stats": stats}


def test_plan_ik_graph_prunes_neutrally_and_repairs_rejected_ways() -> None:
    from celltool.planning.ik_graph import plan_ik_graph

    layers = [[0.0, 2.0], [1.0, -2.5, 3.0], [0.5, -1.0]]
    full = _FakeContext(layers)
    ref = plan_ik_graph(full, vpsto_options=None, prune_ways=False)
    pruned_ctx = _FakeContext(layers)
    pruned = plan_ik_graph(pruned_ctx, vpsto_options=None, prune_ways=True)
    assert pruned["segments"] == ref["segments"] and pruned["stats"]["path"] == ref["stats"]["path"]
    assert pruned_ctx.runs < full.runs and pruned["stats"]["pruned_ways"] > 0
    # Reject the first chosen way: the search runs again and avoids it.
    first = ref["segments"][0][1]
    bad = _FakeContext(layers, reject=[(first[1], first[2])])
    repaired = plan_ik_graph(bad, vpsto_options=None, prune_ways=True)
    assert repaired["stats"]["rejected_ways"] >= 1 and repaired["stats"]["searches"] >= 2
    assert all(seg[1] != first for seg in repaired["segments"])
    total = sum(T for T, _ in repaired["segments"])
    assert total >= sum(T for T, _ in ref["segments"])
    # The lazy search repairs the rejection the same way, with fewer VP-STO runs.
    lazy_ctx = _FakeContext(layers, reject=[(first[1], first[2])])
    lazy = plan_ik_graph(lazy_ctx, vpsto_options=None, lazy=True)
    assert lazy["segments"] == repaired["segments"] and lazy["stats"]["path"] == repaired["stats"]["path"]
    assert lazy["stats"]["rejected_ways"] >= 1 and lazy_ctx.runs <= bad.runs
    # A* with either heuristic gives the same path.
    for h in ("velocity", "min-time"):
        astar = plan_ik_graph(_FakeContext(layers), vpsto_options=None, heuristic=h)
        assert astar["segments"] == ref["segments"]
    # An empty layer is no solution, naming the pose.
    none = plan_ik_graph(_FakeContext([[0.0], [], [1.0]]), vpsto_options=None)
    assert "pose 1" in none["message"]


def _fake_ev(k, q_end, T=1.0):
    """A valid synthetic connection of segment k (what plan_greedy reads of an EdgeEvaluation)."""
    return SimpleNamespace(valid=True, T=T, trajectory=("way", k, float(q_end[0])), stage="fake", extra={})


def test_plan_greedy_failure_budget_gives_a_hopeless_segment_up() -> None:
    from celltool.planning.greedy import DEFAULT_FAILURE_BUDGET, GreedyOptions, plan_greedy

    layers = [[0.0], [0.5, 1.0, 1.5, 2.0, 2.5], [3.0, 3.5]]
    calls: list[int] = []

    def hopeless(k, qs, q_end):
        calls.append(k)
        return None if k == 0 else _fake_ev(k, q_end)

    def context():
        ctx = _FakeContext(layers)
        ctx.scene.n_segments = len(layers) - 1
        return ctx

    out = plan_greedy(context(), hopeless, failure_budget=3)
    assert "gave up after 3 failed candidates: failure_budget" in out["message"]
    assert out["stats"]["tried"] == [3] and calls == [0, 0, 0]
    calls.clear()
    out = plan_greedy(context(), hopeless, failure_budget=None)
    n = out["stats"]["candidates"][0]
    assert n > 3 and out["stats"]["tried"] == [n] and len(calls) == n
    assert "failure_budget" not in out["message"]

    def third(k, qs, q_end):  # the third candidate of each segment connects
        calls.append(k)
        ok = calls.count(k) == 3
        return _fake_ev(k, q_end) if ok else None

    calls.clear()
    out = plan_greedy(context(), third, failure_budget=3)
    assert out["stats"]["tried"] == [3, 3] and "segments" in out  # two failures each: within budget
    calls.clear()
    out = plan_greedy(context(), third, failure_budget=2)
    assert out["stats"]["tried"] == [2] and "gave up after 2 failed candidates" in out["message"]
    assert GreedyOptions().failure_budget == DEFAULT_FAILURE_BUDGET
    assert GreedyOptions().search_arguments()["failure_budget"] == DEFAULT_FAILURE_BUDGET


class _FakeConnections(_FakeContext):
    """The fake context with the way connections of ``bound=True, direct=True``: the trapezoid is valid
    at the exact bound |dq| / v, the direct path never is (a collision), VP-STO as above."""

    from celltool.planning.context import PlanContext as _PC

    best_valid = _PC.best_valid

    def __init__(self, layers, reject=()):
        super().__init__(layers, reject)
        self.memo = {}

    def bound_edge(self, k, qs, q_end):
        from celltool.planning.context import EdgeEvaluation

        # Memoized, as PlanContext's evaluations are: a rejected evaluation stays invalid.
        key = (k, round(float(qs[0]), 6), round(float(q_end[0]), 6))
        if key not in self.memo:
            T = abs(float(q_end[0] - qs[0]))
            self.memo[key] = EdgeEvaluation(
                T=T, cost=T, n_c=0, valid=True, trajectory=("bound", k, float(q_end[0]))
            )
        return self.memo[key]

    def direct_edge(self, k, qs, q_end, retime_options, resolution):
        from celltool.planning.context import EdgeEvaluation

        return EdgeEvaluation.infeasible("the direct path collides")

    def accept(self, k, ev):
        if ev.trajectory[0] == "bound" and (k, round(ev.trajectory[2], 6)) in self.reject:
            ev.valid = False
            ev.T = math.inf
            return False
        self.accepted.append((k, ev.trajectory[0]))
        return True


def test_plan_ik_graph_with_connections_takes_the_shortest_and_repairs_a_rejected_one() -> None:
    from celltool.planning.ik_graph import plan_ik_graph

    layers = [[0.0, 2.0], [1.0, -2.5, 3.0], [0.5, -1.0]]
    vpsto_only = plan_ik_graph(_FakeContext(layers), vpsto_options=None)
    ctx = _FakeConnections(layers)
    best = plan_ik_graph(ctx, vpsto_options=None, bound=True, direct=True)
    # Every way's trapezoid is valid and at the way's bound: no VP-STO run at all, and the cost is the
    # shortest path over the bounds, below the VP-STO-only one.
    assert ctx.runs == 0 and all(seg[1][0] == "bound" for seg in best["segments"])
    assert sum(T for T, _ in best["segments"]) < sum(T for T, _ in vpsto_only["segments"])
    # The validator rejects the trapezoid of the first chosen edge: that way's VP-STO run takes over.
    first = best["segments"][0][1]
    bad = _FakeConnections(layers, reject=[(first[1], first[2])])
    repaired = plan_ik_graph(bad, vpsto_options=None, bound=True, direct=True)
    assert repaired["stats"]["rejected_ways"] >= 1 and repaired["stats"]["searches"] >= 2
    assert bad.runs > 0 and ("bound", first[1], first[2]) not in [seg[1] for seg in repaired["segments"]]
    assert sum(T for T, _ in repaired["segments"]) >= sum(T for T, _ in best["segments"])

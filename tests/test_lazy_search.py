"""LazySP over the layered IK graph gives Dijkstra's path and cost bit for bit, with fewer evaluations.

Synthetic graphs first (edges with several ways, each with a lower bound and an exact cost, some
infeasible, costs on a coarse grid so that ties are frequent), then :func:`plan_ik_graph` on a fake
context with a stub edge evaluation and dense-validation rejections, then the real planner on a few
cheap scenes.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from celltool.planning.search import lazy_search, search, shortest_path, tie_limit


class _WayGraph:
    """A layered graph whose edges have ways: bounds ``b`` (ascending) and exact costs ``t >= b``."""

    def __init__(self, rng: np.random.Generator, sizes: list[int], grid: float | None, p_inf: float):
        self.sizes = sizes
        self.bounds: list[np.ndarray] = []
        self.costs: list[np.ndarray] = []
        for a, b in itertools.pairwise(sizes):
            k = int(rng.integers(1, 5))
            lb = np.sort(rng.uniform(0.5, 3.0, size=(a, b, k)), axis=2)
            t = lb * rng.uniform(1.0, 1.6, size=lb.shape)
            t[rng.random(t.shape) < p_inf] = math.inf
            if grid is not None:  # coarse values: many exact ties between paths and between ways
                lb = np.floor(lb / grid) * grid
                t = np.where(np.isfinite(t), np.maximum(np.ceil(t / grid) * grid, lb), t)
            self.bounds.append(lb)
            self.costs.append(t)
        self.runs: list[tuple[int, int, int, int]] = []

    def exact(self) -> list[np.ndarray]:
        return [t.min(axis=2) for t in self.costs]

    def dijkstra_callback(self):
        """Way-pruned edge costs for :func:`search` (ways in ascending bound, as the planner does)."""

        def edge_cost(layer, tail, head, limit):
            best = math.inf
            for k, bound in enumerate(self.bounds[layer][tail, head]):
                if bound >= best or bound >= limit:
                    break
                self.runs.append((layer, tail, head, k))
                best = min(best, float(self.costs[layer][tail, head, k]))
            return best

        return edge_cost

    def lazy_refine(self):
        """One way per call: the first way of the smallest estimate (stage 0 until it is evaluated)."""
        done: dict[tuple[int, int, int], set[int]] = {}

        def estimate(layer, tail, head):
            seen = done.setdefault((layer, tail, head), set())
            values = [
                float(self.costs[layer][tail, head, k]) if k in seen else float(b)
                for k, b in enumerate(self.bounds[layer][tail, head])
            ]
            k = int(np.argmin(values))
            return k, values[k], k in seen

        def refine(layer, tail, head):
            k, _, _ = estimate(layer, tail, head)
            done[(layer, tail, head)].add(k)
            self.runs.append((layer, tail, head, k))
            k, value, exact = estimate(layer, tail, head)
            return value, 1 if exact or math.isinf(value) else 0

        return refine


def _graph_cases():
    for n in range(24):
        rng = np.random.default_rng(1000 + n)
        sizes = [int(s) for s in rng.integers(1, 6, size=int(rng.integers(2, 6)))]
        yield n, sizes, (0.5 if n % 2 else None), (0.25 if n % 3 == 0 else 0.05)


@pytest.mark.parametrize(("case", "sizes", "grid", "p_inf"), list(_graph_cases()))
def test_lazy_search_equals_dijkstra_bit_for_bit(case, sizes, grid, p_inf) -> None:
    full = _WayGraph(np.random.default_rng(case), sizes, grid, p_inf)
    lazy = _WayGraph(np.random.default_rng(case), sizes, grid, p_inf)
    dij = search(sizes, full.dijkstra_callback())
    res = lazy_search([b[:, :, 0] for b in lazy.bounds], lazy.lazy_refine())
    ref = shortest_path(full.exact())
    assert res.path == dij.path == ref.path
    assert res.cost == dij.cost == ref.cost  # exact equality: the same sums in the same order
    assert res.edge_costs == dij.edge_costs
    if res.path is not None:
        assert res.cost == sum(res.edge_costs)
    # The first-edge selector runs no way Dijkstra's pruned search does not run (ties aside: none
    # without the grid).
    if grid is None:
        assert set(lazy.runs) <= set(full.runs)
    assert len(set(lazy.runs)) == len(lazy.runs)  # every way is evaluated at most once
    assert res.evaluated_edges <= dij.evaluated_edges


def _brute_force_canonical(costs: list[np.ndarray]) -> tuple[float, list[int] | None]:
    """The canonical path by definition: minimal left-to-right sum, then the reverse-lexicographic
    smallest node sequence among minimal paths whose every prefix is minimal too."""
    sizes = [costs[0].shape[0]] + [c.shape[1] for c in costs]
    dist = [np.zeros(sizes[0])]
    for c in costs:
        dist.append(np.min(dist[-1][:, None] + c, axis=0))
    best = float(np.min(dist[-1]))
    if math.isinf(best):
        return best, None
    path = [int(np.flatnonzero(dist[-1] == best)[0])]
    for i in range(len(costs) - 1, -1, -1):
        u = path[-1]
        tails = [v for v in range(sizes[i]) if dist[i][v] + costs[i][v, u] == dist[i + 1][u]]
        path.append(min(tails))
    return best, path[::-1]


@pytest.mark.parametrize("seed", range(6))
def test_shortest_path_is_the_canonical_one(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sizes = [4, 5, 3, 4]
    costs = [np.floor(rng.uniform(0.5, 2.5, size=(a, b)) * 2) / 2 for a, b in itertools.pairwise(sizes)]
    res = shortest_path(costs)
    cost, path = _brute_force_canonical(costs)
    assert res.cost == cost and res.path == path
    # Dijkstra with the same costs picks the same path among the (many) ties.
    dij = search(sizes, lambda layer, tail, head, limit: float(costs[layer][tail, head]))
    assert dij.path == path and dij.cost == cost
    # Exhaustive check that the cost is the minimum over all paths.
    totals = [
        sum(costs[i][p[i], p[i + 1]] for i in range(len(costs)))
        for p in itertools.product(*[range(n) for n in sizes])
    ]
    assert cost == pytest.approx(min(totals), abs=1e-12)


def test_tie_limit_is_safe_and_tight() -> None:
    rng = np.random.default_rng(5)
    for d_tail, gap in zip(rng.uniform(0, 10, 200), rng.uniform(-1, 3, 200), strict=True):
        d_head = max(d_tail + gap, 0.0)
        c = tie_limit(d_tail, d_head)
        assert d_tail + c > d_head and d_tail + math.nextafter(c, math.inf) > d_head
        assert c - max(d_head - d_tail, 0.0) <= 4 * math.ulp(d_head)
    assert tie_limit(1.0, math.inf) == math.inf
    assert tie_limit(2.0, 2.0) > 0.0


def test_lazy_evaluates_only_the_best_path_when_the_bounds_are_exact() -> None:
    """With exact bounds LazySP evaluates the edges of one path only; Dijkstra evaluates many more."""
    rng = np.random.default_rng(11)
    sizes = [4, 5, 5, 4]
    costs = [rng.uniform(0.5, 3.0, size=(a, b)) for a, b in itertools.pairwise(sizes)]
    calls: list = []

    def refine(layer, tail, head):
        calls.append((layer, tail, head))
        return float(costs[layer][tail, head]), 1

    res = lazy_search(costs, refine)
    dij = search(sizes, lambda layer, tail, head, limit: float(costs[layer][tail, head]))
    assert res.path == dij.path and res.cost == dij.cost
    assert res.evaluated_edges == len(calls) == len(sizes) - 1
    assert dij.evaluated_edges >= sizes[0] * sizes[1] > res.evaluated_edges
    assert res.searches == len(sizes)  # one search per refined edge, and the final one


def test_lazy_search_refines_lower_stages_first_and_rejects_bad_callbacks() -> None:
    costs = [np.array([[1.0, 2.0]]), np.array([[1.0], [0.5]])]
    order: list = []

    def refine(layer, tail, head):
        stage = sum(1 for c in order if c == (layer, tail, head))
        order.append((layer, tail, head))
        return float(costs[layer][tail, head]) + (
            0.0 if (layer, tail, head) != (0, 0, 0) else 5.0 * stage
        ), stage + 1

    res = lazy_search(costs, refine, stages=2)
    # Path 0-0-0 first: both its edges reach stage 1 before the first is validated (and rises to 6).
    assert order[:3] == [(0, 0, 0), (1, 0, 0), (0, 0, 0)]
    assert res.path == [0, 1, 0] and res.cost == 2.5
    with pytest.raises(ValueError, match="must not fall"):
        lazy_search(costs, lambda layer, tail, head: (0.0, 1))
    with pytest.raises(ValueError, match=">= 0"):
        lazy_search([np.array([[-1.0]])], lambda *a: (1.0, 1))
    none = lazy_search([np.array([[np.inf, np.inf]]), np.array([[1.0], [1.0]])], lambda *a: (1.0, 1))
    assert none.path is None and math.isinf(none.cost) and none.refinements == 0


class _StubContext:
    """A plan context over a 2-joint endless robot whose edge evaluation is a stub.

    A way's duration is its exact bound times a factor in [1, 1.5) drawn from a generator seeded by the
    way's content (start and end values), some ways are infeasible, and the dense validator rejects a
    content-drawn share of the feasible ones: a deterministic function of the content, as the real
    evaluation is.
    """

    def __init__(self, layers, seed: int, p_invalid: float = 0.15, p_reject: float = 0.15):
        from types import SimpleNamespace

        self.layers = [np.asarray(layer, dtype=float).reshape(-1, 2) for layer in layers]
        self.robot = SimpleNamespace(
            q_lower=np.full(2, -np.inf),
            q_upper=np.full(2, np.inf),
            v_max=np.array([1.0, 1.5]),
            a_max=np.array([4.0, np.inf]),
        )
        self.scene = SimpleNamespace(
            n_poses=len(layers), poses=[SimpleNamespace(name=f"pose {i}") for i in range(len(layers))]
        )
        self.endless = np.array([True, True])
        self.seed, self.p_invalid, self.p_reject = seed, p_invalid, p_reject
        self.runs: list = []
        self.validations = 0

    def _draw(self, *values: float) -> np.random.Generator:
        key = [self.seed] + [int(round(v * 1e6)) % 2**31 for v in values]
        return np.random.default_rng(key)

    def ik(self, i, options=None):
        return self.layers[i]

    def vpsto_edge(self, k, qs, q_end, options, *, stage, planner):
        from celltool.motion.bounds import min_time
        from celltool.planning.context import EdgeEvaluation

        self.runs.append((k, *np.round(qs, 9), *np.round(q_end, 9)))
        rng = self._draw(k, *qs, *q_end)
        T = float(min_time(q_end - qs, self.robot.v_max, self.robot.a_max)) * rng.uniform(1.0, 1.5)
        if rng.random() < self.p_invalid:
            return EdgeEvaluation.infeasible("stub: no valid motion")
        return EdgeEvaluation(T=T, cost=T, n_c=0, valid=True, trajectory=("way", k, tuple(q_end)))

    def accept(self, k, ev):
        self.validations += 1
        if self._draw(-1.0, k, *ev.trajectory[2]).random() < self.p_reject:
            ev.valid, ev.T = False, math.inf
            return False
        return True

    def result(self, segments, start, stats):
        return {"segments": [(ev.T, ev.trajectory) for ev, _ in segments], "start": start, "stats": stats}

    def no_solution(self, message, stats):
        return {"message": message, "stats": stats}


@pytest.mark.parametrize("sample", range(24))
def test_plan_ik_graph_lazy_equals_full_on_stub_evaluations(sample: int) -> None:
    from celltool.planning.ik_graph import plan_ik_graph

    rng = np.random.default_rng(500 + sample)
    n_poses = int(rng.integers(2, 6))
    layers = [rng.uniform(-np.pi, np.pi, size=(int(rng.integers(1, 6)), 2)) for _ in range(n_poses)]
    p_invalid = 0.95 if sample % 8 == 7 else 0.15  # some samples have no motion at all
    out, ctxs = {}, {}
    for lazy in (False, True):
        ctxs[lazy] = _StubContext(layers, seed=sample, p_invalid=p_invalid)
        out[lazy] = plan_ik_graph(ctxs[lazy], vpsto_options=None, lazy=lazy)
    full, lazy = out[False], out[True]
    assert ("segments" in full) == ("segments" in lazy)
    if "segments" in full:
        assert lazy["segments"] == full["segments"]  # durations (exact floats) and ways
        np.testing.assert_array_equal(lazy["start"], full["start"])
        assert lazy["stats"]["path"] == full["stats"]["path"]
        assert lazy["stats"]["ways"] == full["stats"]["ways"]
    else:
        assert lazy["message"] == full["message"]
    # LazySP runs a subset of the ways Dijkstra runs (no evaluation is repeated).
    assert set(ctxs[True].runs) <= set(ctxs[False].runs)
    assert len(ctxs[True].runs) == len(set(ctxs[True].runs)) == lazy["stats"]["ways_evaluated"]
    assert lazy["stats"]["evaluated_edges"] <= full["stats"]["evaluated_edges"]
    # prune_ways=false: the lazy search evaluates whole edges, with the same result.
    whole_ctx = _StubContext(layers, seed=sample, p_invalid=p_invalid)
    whole = plan_ik_graph(whole_ctx, vpsto_options=None, lazy=True, prune_ways=False)
    assert whole.get("segments") == lazy.get("segments")
    assert whole["stats"]["ways_evaluated"] >= lazy["stats"]["ways_evaluated"]


def test_plan_ik_graph_lazy_evaluates_strictly_fewer_edges_over_a_long_sequence() -> None:
    """Six poses of five nodes, no infeasible way: Dijkstra settles most nodes, LazySP follows few paths."""
    from celltool.planning.ik_graph import plan_ik_graph

    rng = np.random.default_rng(3)
    layers = [rng.uniform(-np.pi, np.pi, size=(5, 2)) for _ in range(6)]
    stats = {}
    for lazy in (False, True):
        ctx = _StubContext(layers, seed=9, p_invalid=0.0, p_reject=0.0)
        res = plan_ik_graph(ctx, vpsto_options=None, lazy=lazy)
        stats[lazy] = (res["segments"], res["stats"], len(ctx.runs))
    assert stats[True][0] == stats[False][0]
    assert stats[True][1]["evaluated_edges"] < stats[False][1]["evaluated_edges"]
    assert stats[True][2] < stats[False][2]
    assert stats[True][1]["lazy"] and not stats[False][1]["lazy"]


def test_plan_ik_graph_lazy_takes_no_heuristic() -> None:
    from celltool.planning.ik_graph import plan_ik_graph

    ctx = _StubContext([[[0.0, 0.0]], [[1.0, 1.0]]], seed=0)
    with pytest.raises(ValueError, match="no heuristic"):
        plan_ik_graph(ctx, vpsto_options=None, lazy=True, heuristic="min-time")


def _candidate_lists(rng: np.random.Generator):
    """Random connection lists of one way: (durations, validity, lower bounds) with T >= lower."""
    from celltool.planning.context import EdgeEvaluation

    t_star = float(rng.uniform(0.5, 2.0))
    n = int(rng.integers(1, 4))
    lowers = [t_star] * (n - 1) + [t_star * float(rng.choice([1.0, 1.05]))]
    evs = []
    for lower in lowers:
        # a coarse grid: ties between connections and with the bounds are frequent
        T = lower if rng.random() < 0.3 else math.ceil(lower * float(rng.uniform(1.0, 1.3)) * 20) / 20
        ev = EdgeEvaluation(T=T, cost=T, n_c=0, valid=bool(rng.random() < 0.7))
        if not ev.valid:
            ev.T = math.inf
        evs.append(ev)
    return t_star, lowers, evs


@pytest.mark.parametrize("seed", range(3))
def test_a_staged_way_is_exact_only_when_best_valid_would_pick_the_same(seed: int) -> None:
    """After every connection run, a staged way is either exact with the connection best_valid picks
    from all of them (confirm=False), or bounded below that connection's duration."""
    from celltool.planning.context import PlanContext
    from celltool.planning.ik_graph import _Connection, _StagedWay

    rng = np.random.default_rng(seed)
    ctx = PlanContext.__new__(PlanContext)  # best_valid(confirm=False) reads nothing of the context
    saw_early = saw_skip = 0
    for _ in range(300):
        t_star, lowers, evs = _candidate_lists(rng)
        links = [
            _Connection(lambda ev=ev: ev, lo, vpsto=i == len(evs) - 1)
            for i, (ev, lo) in enumerate(zip(evs, lowers, strict=True))
        ]
        ref = ctx.best_valid(0, [link.make for link in links], t_star, confirm=False)
        ref_T = math.inf if ref is None else ref.T
        way = _StagedWay(links, t_star)
        while True:
            estimate, ev, exact = way.state()
            if exact:
                assert ev is ref and estimate == ref_T
                saw_skip += way.pending is not None and way.pending.vpsto
                break
            assert ev is None and estimate <= ref_T
            way.run_next()
        saw_early += ref is not None and ref.T <= t_star
    assert saw_early > 20 and saw_skip > 20  # both shortcuts occur


class _StagedStub(_StubContext):
    """The stub with the connections of preset ``best``, memoized like PlanContext's: the time-optimal
    trapezoid (valid on a content-drawn share, at ``T*``), the direct path (``T*`` to 1.25 ``T*``) and a
    VP-STO run whose duration is at least the spline bound of ``n_via`` segments, as the real one."""

    def __init__(self, layers, seed: int, n_via: int, **kw):
        super().__init__(layers, seed, **kw)
        self.n_via = n_via
        self.memo: dict = {}
        self.kinds: list[str] = []

    def best_valid(self, k, candidates, lower=0.0, *, confirm=True):
        from celltool.planning.context import PlanContext

        return PlanContext.best_valid(self, k, candidates, lower, confirm=confirm)  # type: ignore[arg-type]

    def _memo(self, kind, k, qs, q_end, make):
        key = (kind, k, *np.round(qs, 9), *np.round(q_end, 9))
        if key not in self.memo:
            self.kinds.append(kind)
            self.memo[key] = make(self._draw(len(kind), k, *qs, *q_end))
        return self.memo[key]

    def _ev(self, T, valid, kind, k, q_end):
        from celltool.planning.context import EdgeEvaluation

        if not valid:
            return EdgeEvaluation.infeasible(f"stub: no {kind}")
        return EdgeEvaluation(T=T, cost=T, n_c=0, valid=True, trajectory=(kind, k, tuple(q_end)))

    def _t_star(self, qs, q_end):
        from celltool.motion.bounds import min_time

        return float(min_time(q_end - qs, self.robot.v_max, self.robot.a_max))

    def bound_edge(self, k, qs, q_end):
        return self._memo(
            "bound",
            k,
            qs,
            q_end,
            lambda r: self._ev(self._t_star(qs, q_end), r.random() < 0.1, "bound", k, q_end),
        )

    def direct_edge(self, k, qs, q_end, retime_options, resolution):
        def make(r):
            return self._ev(
                self._t_star(qs, q_end) * r.uniform(1.0, 1.25), r.random() < 0.6, "direct", k, q_end
            )

        return self._memo("direct", k, qs, q_end, make)

    def vpsto_edge(self, k, qs, q_end, options, *, stage, planner):
        from celltool.motion.vpsto_bound import spline_duration_bound

        def make(r):
            self.runs.append((k, *np.round(qs, 9), *np.round(q_end, 9)))
            lb = max(
                self._t_star(qs, q_end),
                float(spline_duration_bound(q_end - qs, self.robot.v_max, self.robot.a_max, self.n_via)),
            )
            return self._ev(lb * r.uniform(1.0, 1.3), r.random() > self.p_invalid, "vpsto", k, q_end)

        return self._memo("vpsto", k, qs, q_end, make)

    def accept(self, k, ev):
        self.validations += 1
        if self._draw(-2.0, k, len(ev.trajectory[0]), *ev.trajectory[2]).random() < self.p_reject:
            ev.valid, ev.T = False, math.inf
            return False
        return True


@pytest.mark.parametrize("sample", range(12))
def test_staged_lazy_search_skips_vpsto_runs_and_equals_dijkstra(sample: int) -> None:
    """With trapezoid, direct path and VP-STO per way (and the spline bound of VP-STO's duration), the
    lazy search settles ways without their VP-STO run where a cheap connection decides them, and
    returns Dijkstra's plan bit for bit, rejections included."""
    from celltool.motion.vpsto import VPSTOOptions
    from celltool.planning.ik_graph import plan_ik_graph

    rng = np.random.default_rng(900 + sample)
    n_poses = int(rng.integers(2, 6))
    layers = [rng.uniform(-np.pi, np.pi, size=(int(rng.integers(1, 5)), 2)) for _ in range(n_poses)]
    vp = VPSTOOptions(n_via=4, n_eval=30)
    out, ctxs = {}, {}
    for lazy in (False, True):
        ctxs[lazy] = _StagedStub(layers, seed=sample, n_via=4, p_invalid=0.4, p_reject=0.2)
        out[lazy] = plan_ik_graph(ctxs[lazy], vpsto_options=vp, bound=True, direct=True, lazy=lazy)
    full, lazy = out[False], out[True]
    assert lazy.get("segments") == full.get("segments")  # durations (exact floats) and trajectories
    assert lazy["stats"].get("path") == full["stats"].get("path")
    assert lazy["stats"].get("ways") == full["stats"].get("ways")
    assert lazy["stats"]["ways_evaluated"] == ctxs[True].kinds.count("bound")
    # ways settled by a cheap connection never run VP-STO
    assert len(ctxs[True].runs) == ctxs[True].kinds.count("vpsto")
    assert lazy["stats"]["vpsto_skipped"] == lazy["stats"]["ways_evaluated"] - len(ctxs[True].runs)
    assert len(ctxs[True].runs) <= len(ctxs[False].runs)


def test_staged_lazy_search_saves_vpsto_runs_over_many_samples() -> None:
    from celltool.motion.vpsto import VPSTOOptions
    from celltool.planning.ik_graph import plan_ik_graph

    skipped = runs = 0
    for sample in range(12):
        rng = np.random.default_rng(900 + sample)
        n_poses = int(rng.integers(2, 6))
        layers = [rng.uniform(-np.pi, np.pi, size=(int(rng.integers(1, 5)), 2)) for _ in range(n_poses)]
        ctx = _StagedStub(layers, seed=sample, n_via=4, p_invalid=0.4, p_reject=0.2)
        res = plan_ik_graph(
            ctx, vpsto_options=VPSTOOptions(n_via=4, n_eval=30), bound=True, direct=True, lazy=True
        )
        skipped += res["stats"]["vpsto_skipped"]
        runs += len(ctx.runs)
    assert skipped >= 0.1 * runs

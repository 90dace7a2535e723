"""Presets of the planners (issue 20): the reference no variant beats, and the paper's construction.

* In free space the reference's way connections include the time-optimal trapezoid and the direct
  path timed by TOPP-RA: ``near-optimal`` is never worse than the direct path, and reaches the exact
  bound; its ``paper`` preset (VP-STO-only edges) does not.
* ``-o preset=paper`` plans exactly what the explicit paper options plan, bit for bit under one seed.
* The greedy walk with ``best_of`` keeps the best connected candidate and skips those whose lower bound
  cannot beat it.

Cheap settings (one segment, few IK nodes, small VP-STO) keep the file to a few seconds per test.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from celltool_plugins.planner_astar import AStarOptions, AStarPlanner
from celltool_plugins.planner_near_optimal import NearOptimalOptions, NearOptimalPlanner
from celltool_plugins.planner_ompl10 import OMPL10Options
from celltool_plugins.planner_spline import SplineOptions, SplinePlanner

from celltool.api import MotionProblem
from celltool.errors import OptionsError
from celltool.motion.bounds import min_time
from celltool.motion.ik import IKOptions
from celltool.motion.retime import RetimeOptions
from celltool.motion.validate import validate_trajectory
from celltool.motion.vpsto import VPSTOOptions
from celltool.motion.ways import extend_many
from celltool.overrides import planner_options
from celltool.planning.bounds import sequence_lower_bound
from celltool.planning.context import PlanContext
from celltool.robot import resolve_robot
from celltool.scene import CarriedBox, Scene, TaskPose

IK = IKOptions(n_seeds=16)
VP = VPSTOOptions(n_via=4, n_eval=30, pop_size=8, max_iter=15, sigma_init=2.0)
STAGE1 = VPSTOOptions(
    n_via=4, n_eval=30, pop_size=8, max_iter=10, sigma_init=10.0, stop_at_first_feasible=True
)
STAGE2 = VPSTOOptions(n_via=4, n_eval=30, pop_size=8, max_iter=20, sigma_init=0.5)
RETIME = RetimeOptions(gridpoints=200)
Q_A = np.array([0.2, -0.6, 1.2, 0.1, 0.8, 0.0])
Q_B = Q_A + np.array([2.4, 0.15, -0.2, 0.1, -0.1, 0.3])


@pytest.fixture(scope="module")
def robot():
    return resolve_robot()


@pytest.fixture(scope="module")
def free(robot) -> MotionProblem:
    """A one-segment cell without obstacles: carry a light box from the TCP frame of Q_A to that of Q_B."""
    fa, fb = robot.fk(Q_A), robot.fk(Q_B)
    box = CarriedBox(size=(0.1, 0.1, 0.1), mass=0.5, pick_pose=fa, place_pose=fb, name="box 1")
    poses = [TaskPose("pick 1", "pick", 0, (fa,)), TaskPose("place 1", "place", 0, (fb,))]
    return MotionProblem(robot=robot, scene=Scene("free", "custom", [], [box], poses))


def _plan(planner, problem, options, seed=2):
    ctx = PlanContext(problem, cache=None, seed=seed)
    return planner().plan(problem, options, context=ctx), ctx


def test_the_reference_is_never_worse_than_the_direct_path_in_free_space(free) -> None:
    options = NearOptimalOptions(ik=IK, vpsto=VP, max_nodes=2, retime=RETIME)
    result, ctx = _plan(NearOptimalPlanner, free, options)
    assert result.ok, result.message
    robot = free.robot
    # Every way of every edge: its direct path lasts at least its exact bound T*, so only the ways with
    # T* below the reference's cost could beat it; their direct paths are no faster than the reference.
    checked = 0
    for qs in ctx.ik(0, IK)[:2]:
        ends, _, _ = extend_many(qs, ctx.ik(1, IK)[:2], robot.q_lower, robot.q_upper)
        bounds = np.asarray(min_time(ends - qs[None, :], robot.v_max, robot.a_max))
        assert np.all(bounds >= result.cost * (1.0 - 1e-9))
        for q_end in ends[bounds <= result.cost * (1.0 + 1e-9)]:
            ev = ctx.direct_edge(0, qs, q_end, RETIME, options.direct_resolution)
            assert ev.valid and ctx.accept(0, ev)  # free space: the direct path is valid
            assert result.cost <= ev.T * (1.0 + 1e-12)
            checked += 1
    assert checked >= 1
    # In free space the time-optimal trapezoid of the best way is valid: the reference is the exact bound.
    assert result.cost == pytest.approx(sequence_lower_bound(ctx, options), rel=1e-9)
    assert result.stats["preset"] == "best"
    report = validate_trajectory(result.trajectory, ctx.checker(0))
    assert report.ok, report.message
    # The paper's reference (VP-STO-only edges) stays above the bound.
    paper, _ = _plan(NearOptimalPlanner, free, options.model_copy(update={"preset": "paper"}))
    assert paper.ok and paper.cost > result.cost * (1.0 + 1e-3)
    assert paper.stats["preset"] == "paper" and paper.stats["vpsto_runs"] > result.stats["vpsto_runs"]


def test_vpsto_s_path_timed_by_toppra_is_never_slower_and_reaches_toward_the_bound(free) -> None:
    """A VP-STO run's geometric path timed by TOPP-RA: valid, at least T*, no slower than VP-STO's own
    timing (up to TOPP-RA's grid), and on a long base turn clearly faster (VP-STO's equal-duration
    spline segments cannot accelerate, cruise and brake)."""
    ctx = PlanContext(free, cache=None, seed=4)
    robot = free.robot
    qs = ctx.ik(0, IK)[0]
    ends, _, _ = extend_many(qs, ctx.ik(1, IK)[:1], robot.q_lower, robot.q_upper)
    bounds = np.asarray(min_time(ends - qs[None, :], robot.v_max, robot.a_max))
    q_end = ends[int(np.argmin(bounds))]
    t_star = float(bounds.min())
    vp = ctx.vpsto_edge(0, qs, q_end, VP, stage="graph", planner="test/1")
    assert vp.valid and vp.T > t_star * 1.005
    ev = ctx.retimed_edge(0, vp, RETIME)
    assert ev.valid and ctx.accept(0, ev), ev.message
    assert ev.extra["connection"] == "vpsto-toppra" and ev.extra["source_T"] == pytest.approx(vp.T)
    assert t_star * (1.0 - 1e-9) <= ev.T <= vp.T * (1.0 + 2e-3)
    assert ev.T < vp.T - 0.25 * (vp.T - t_star)
    report = validate_trajectory(ev.trajectory, ctx.checker(0))
    assert report.ok, report.message
    np.testing.assert_allclose(ev.trajectory.sample(np.array([0.0]))[0][0], qs, atol=1e-6)
    np.testing.assert_allclose(ev.trajectory.sample(np.array([ev.T]))[0][0], q_end, atol=1e-6)
    # Deterministic and keyed by its source: a second context computes the same timing.
    again = PlanContext(free, cache=None, seed=4)
    vp2 = again.vpsto_edge(0, qs, q_end, VP, stage="graph", planner="test/1")
    assert again.retimed_edge(0, vp2, RETIME).T == ev.T
    # A source without a usable path is not retimed.
    assert not ctx.retimed_edge(0, vp.__class__.infeasible("none"), RETIME).valid
    # The reference with VP-STO and its retimed path as its only connections is no worse than with
    # VP-STO alone (the paper's edges), and above the exact bound.
    graph = {"ik": IK, "vpsto": VP, "max_nodes": 2, "retime": RETIME, "bound": False, "direct": False}
    vp_only, c1 = _plan(NearOptimalPlanner, free, NearOptimalOptions(retime_vpsto=False, **graph))
    retimed, c2 = _plan(NearOptimalPlanner, free, NearOptimalOptions(retime_vpsto=True, **graph))
    assert vp_only.ok and retimed.ok
    assert sequence_lower_bound(c2, NearOptimalOptions(**graph)) * (1 - 1e-9) <= retimed.cost
    assert retimed.cost < vp_only.cost
    assert retimed.stats["vpsto_runs"] <= vp_only.stats["vpsto_runs"] + 4
    # The spline planner, its two stages alone (no trapezoid, no direct path): retimed is shorter.
    cheap = {"ik": IK, "stage1": STAGE1, "stage2": STAGE2, "max_nodes": 3, "retime": RETIME}
    plain, _ = _plan(
        SplinePlanner, free, SplineOptions(bound=False, direct=False, retime_vpsto=False, **cheap)
    )
    timed, _ = _plan(SplinePlanner, free, SplineOptions(bound=False, direct=False, **cheap))
    assert plain.ok and timed.ok and timed.stats["connection"] == ["vpsto-toppra"]
    assert timed.cost < plain.cost


def test_the_paper_preset_is_the_explicit_paper_options_bit_for_bit(free) -> None:
    cheap = {"ik": IK, "stage1": STAGE1, "stage2": STAGE2, "max_nodes": 3}
    preset, _ = _plan(SplinePlanner, free, SplineOptions(preset="paper", **cheap))
    explicit, _ = _plan(
        SplinePlanner,
        free,
        SplineOptions(
            sort="euclidean",
            start="min-norm",
            best_of=1,
            bound=False,
            direct=False,
            warm_start="stage1",
            retime_vpsto=False,
            **cheap,
        ),
    )
    assert preset.ok and explicit.ok
    assert preset.cost == explicit.cost and preset.segments == explicit.segments
    np.testing.assert_array_equal(preset.waypoints, explicit.waypoints)
    assert preset.stats["vpsto_runs"] == explicit.stats["vpsto_runs"] > 0
    assert preset.stats["connection"] != ["bound"]
    # The best preset reaches the way's bound with the time-optimal trapezoid, without VP-STO.
    best, ctx = _plan(SplinePlanner, free, SplineOptions(**cheap))
    assert best.ok and best.stats["connection"] == ["bound"] and best.stats["vpsto_runs"] == 0
    assert best.cost == pytest.approx(sequence_lower_bound(ctx, SplineOptions(**cheap)), rel=1e-9)
    assert best.cost < preset.cost
    # The graph planners: the paper preset is VP-STO-only edges and A*'s velocity heuristic.
    graph = {"ik": IK, "vpsto": VP, "max_nodes": 2}
    a, _ = _plan(AStarPlanner, free, AStarOptions(preset="paper", **graph))
    b, _ = _plan(
        AStarPlanner,
        free,
        AStarOptions(bound=False, direct=False, retime_vpsto=False, heuristic="velocity", **graph),
    )
    assert a.cost == b.cost and a.stats["path"] == b.stats["path"] and a.stats["ways"] == b.stats["ways"]
    assert a.stats["heuristic"] == "velocity"


def test_presets_are_options_and_explicit_values_win() -> None:
    from celltool_plugins.planner_ompl10 import OMPL10Planner

    opts = planner_options(SplinePlanner, ["preset=paper", "sort=min-time"])
    assert opts.setting("sort") == "min-time" and opts.setting("best_of") == 1 and not opts.setting("bound")
    assert planner_options(SplinePlanner, []).settings()["sort"] == "lookahead"
    # OMPL-10 as the paper describes it keeps the direct joint-space path.
    assert OMPL10Options(preset="paper").settings()["direct"] is True
    assert planner_options(OMPL10Planner, ["preset=paper"]).setting("bound") is False
    for bad in (["preset=nope"], ["best_of=0"], ["sort=nearest"]):
        with pytest.raises(OptionsError):
            planner_options(SplinePlanner, bad)


class _Context:
    """A plan context over a 1-joint robot for plan_greedy (synthetic connections)."""

    def __init__(self, layers):
        self.layers = [np.asarray(layer, dtype=float).reshape(-1, 1) for layer in layers]
        self.robot = SimpleNamespace(
            q_lower=np.array([-np.inf]),
            q_upper=np.array([np.inf]),
            v_max=np.array([1.0]),
            a_max=np.array([np.inf]),
        )
        self.scene = SimpleNamespace(
            n_poses=len(layers),
            n_segments=len(layers) - 1,
            poses=[SimpleNamespace(name=f"pose {i}") for i in range(len(layers))],
        )
        self.endless = np.array([True])

    def ik(self, i, options=None):
        return self.layers[i]

    def accept(self, k, ev):
        return True

    def result(self, segments, start, stats):
        return {
            "T": [ev.T for ev, _ in segments],
            "ends": [ev.trajectory for ev, _ in segments],
            "stats": stats,
        }

    def no_solution(self, message, stats):
        return {"message": message, "stats": stats}


def test_best_of_keeps_the_best_connection_and_skips_hopeless_candidates() -> None:
    from celltool.planning.greedy import plan_greedy

    ctx = _Context([[0.0], [0.5, 1.0, -2.0]])
    calls = []

    def connect(k, qs, q_end):  # the nearest way is slow (an obstacle), the next ones cost their bound
        d = abs(float(q_end[0] - qs[0]))
        calls.append(round(d, 6))
        T = d + (10.0 if d < 0.6 else 0.0)
        return SimpleNamespace(valid=True, T=T, trajectory=float(q_end[0]), stage="fake", extra={})

    first = plan_greedy(ctx, connect, sort="min-time", best_of=1)
    assert first["T"] == [pytest.approx(10.5)] and calls == [0.5]
    calls.clear()
    best = plan_greedy(ctx, connect, sort="min-time", best_of=3)
    assert best["T"] == [pytest.approx(1.0)] and best["ends"] == [1.0]
    # Candidates by bound: 0.5 (T 10.5), 1.0 (T 1.0), then every other way's bound is >= 1.0: skipped.
    assert calls == [0.5, 1.0] and best["stats"]["connected"] == [2] and best["stats"]["tried"] == [2]


def test_lookahead_weighs_the_rest_of_the_motion() -> None:
    from celltool.planning.greedy import plan_greedy

    # From 0, pose 1 has a near node (0.4) far from every node of pose 2 and a farther one (-0.6) next
    # to it; min-time takes the near one, lookahead the one that makes the whole motion shorter.
    ctx = _Context([[0.0, 3.0], [0.4, -0.6], [-0.7]])

    def connect(k, qs, q_end):
        return SimpleNamespace(
            valid=True, T=abs(float(q_end[0] - qs[0])), trajectory=float(q_end[0]), stage="f", extra={}
        )

    near = plan_greedy(ctx, connect, sort="min-time", start="min-norm")
    ahead = plan_greedy(ctx, connect, sort="lookahead", start="lookahead")
    assert sum(ahead["T"]) < sum(near["T"])
    assert sum(ahead["T"]) == pytest.approx(0.7)
    assert near["stats"]["sort"] == "min-time" and ahead["stats"]["start"] == "lookahead"

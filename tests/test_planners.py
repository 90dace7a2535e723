"""The four motion-level planners on a small scene (2 boxes) with a 6-axis and a 5-axis composition.

Settings are reduced so the whole file runs in a few minutes on two cores (documented in
docs/planners.md, "Settings for tests and quick studies"): 16 IK restarts, at most 3 IK nodes per task
pose, VP-STO with 4 segments, 30 evaluation points, a population of 12 and 40 iterations, AIT* with a
budget of 400 iterations and at most 4 candidates per segment. Under one seed, VP-STO at these settings
spreads by about 10-15 % of the duration; :data:`SPREAD` is that tolerance.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from celltool_plugins.planner_astar import AStarOptions, AStarPlanner
from celltool_plugins.planner_near_optimal import NearOptimalOptions, NearOptimalPlanner
from celltool_plugins.planner_ompl10 import OMPL10Options, OMPL10Planner
from celltool_plugins.planner_spline import SplineOptions, SplinePlanner

from celltool.api import MotionProblem, Status
from celltool.cache import open_cache
from celltool.motion.aitstar import AITOptions
from celltool.motion.ik import IKOptions
from celltool.motion.retime import RetimeOptions
from celltool.motion.validate import validate_trajectory
from celltool.motion.vpsto import VPSTOOptions
from celltool.motion.ways import wrap
from celltool.planning.context import PlanContext
from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS, resolve_robot
from celltool.scenarios import resolve_scene

SEED = 1
SPREAD = 0.15  #: relative VP-STO spread under one seed at the reduced settings
IK = IKOptions(n_seeds=16)
MAX_NODES = 3
VP = VPSTOOptions(n_via=4, n_eval=30, pop_size=12, max_iter=40, sigma_init=2.0)
STAGE1 = VPSTOOptions(
    n_via=4, n_eval=30, pop_size=12, max_iter=15, sigma_init=10.0, stop_at_first_feasible=True
)
STAGE2 = VPSTOOptions(n_via=4, n_eval=30, pop_size=12, max_iter=40, sigma_init=0.5)

PLANNERS = {
    "near-optimal": (NearOptimalPlanner, NearOptimalOptions(ik=IK, vpsto=VP, max_nodes=MAX_NODES)),
    "near-optimal-full": (
        NearOptimalPlanner,
        NearOptimalOptions(ik=IK, vpsto=VP, max_nodes=MAX_NODES, lazy=False),
    ),
    "astar": (AStarPlanner, AStarOptions(ik=IK, vpsto=VP, max_nodes=MAX_NODES)),
    "astar-min-time": (
        AStarPlanner,
        AStarOptions(ik=IK, vpsto=VP, max_nodes=MAX_NODES, heuristic="min-time"),
    ),
    "spline": (SplinePlanner, SplineOptions(ik=IK, stage1=STAGE1, stage2=STAGE2, max_nodes=MAX_NODES)),
    "ompl10": (
        OMPL10Planner,
        OMPL10Options(
            ik=IK,
            ait=AITOptions(iterations=400),
            retime=RetimeOptions(gridpoints=200),
            max_nodes=MAX_NODES,
            max_candidates=4,
        ),
    ),
}


@pytest.fixture(scope="module")
def scene():
    return resolve_scene("palletization:simple", seed=3, boxes=2)


@pytest.fixture(
    scope="module", params=[DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS], ids=["6-axis", "5-axis"]
)
def runs(request, scene, tmp_path_factory):
    """Every planner once on the scene, all with one cache (as a user's repeated runs would be)."""
    robot = resolve_robot(request.param)
    problem = MotionProblem(robot=robot, scene=scene)
    cache = open_cache(tmp_path_factory.mktemp("plan-cache"))
    out = {}
    for name, (cls, options) in PLANNERS.items():
        ctx = PlanContext(problem, cache=cache, seed=SEED)
        result = cls().plan(problem, options, context=ctx)
        out[name] = (result, ctx)
    yield {"robot": robot, "problem": problem, "cache": cache, "results": out}
    cache.close()


def test_graph_planners_find_a_motion(runs) -> None:
    for name in ("near-optimal", "astar", "astar-min-time"):
        result, _ = runs["results"][name]
        assert result.status is Status.OK, (name, result.message)
        assert math.isfinite(result.cost) and result.cost > 0
        assert result.stats["evaluated_edges"] > 0 and result.stats["visited_nodes"] > 0


def test_lazy_near_optimal_gives_the_dijkstra_plan(runs) -> None:
    lazy, _ = runs["results"]["near-optimal"]
    full, _ = runs["results"]["near-optimal-full"]
    assert lazy.ok and full.ok
    assert lazy.cost == full.cost and lazy.segments == full.segments
    assert lazy.stats["path"] == full.stats["path"] and lazy.stats["ways"] == full.stats["ways"]
    np.testing.assert_array_equal(lazy.waypoints, full.waypoints)
    assert lazy.stats["lazy"] and not full.stats["lazy"]
    assert lazy.stats["evaluated_edges"] <= full.stats["evaluated_edges"]
    assert lazy.stats["ways_evaluated"] <= full.stats["ways_evaluated"]


def test_astar_reaches_the_near_optimal_cost_with_no_more_edges(runs) -> None:
    ref, _ = runs["results"]["near-optimal-full"]  # A* against the Dijkstra it refines
    for name in ("astar", "astar-min-time"):
        res, _ = runs["results"][name]
        # Both graph planners evaluate edges under one label: the same edge costs, hence the same optimum.
        assert res.cost == pytest.approx(ref.cost, rel=SPREAD)
        assert res.cost == pytest.approx(ref.cost, rel=1e-12)
        assert res.stats["evaluated_edges"] <= ref.stats["evaluated_edges"]
        assert res.stats["visited_nodes"] <= ref.stats["visited_nodes"]
    tight, _ = runs["results"]["astar-min-time"]
    paper, _ = runs["results"]["astar"]
    assert tight.stats["evaluated_edges"] <= paper.stats["evaluated_edges"]


def test_greedy_variants_are_not_better_than_near_optimal(runs) -> None:
    ref, _ = runs["results"]["near-optimal"]
    assert runs["results"]["spline"][0].ok
    if runs["robot"].nq == 5:  # AIT* connects the 5-axis arm within a few iterations here
        assert runs["results"]["ompl10"][0].ok
    for name in ("spline", "ompl10"):
        res, _ = runs["results"][name]
        if res.ok:
            assert res.cost >= ref.cost * (1.0 - SPREAD), name
        else:
            assert math.isinf(res.cost)


def test_every_returned_trajectory_passes_the_dense_validator(runs) -> None:
    scene = runs["problem"].scene
    checked = 0
    for name, (res, ctx) in runs["results"].items():
        if not res.ok:
            continue
        traj = res.trajectory
        assert len(res.segments) == scene.n_segments
        np.testing.assert_allclose(traj.segment_durations, res.segments, rtol=0, atol=1e-12)
        assert res.cost == pytest.approx(sum(res.segments), rel=1e-12)
        # Waypoints: unwrapped, the segment boundaries of the trajectory, each at an IK node mod 2 pi.
        ends = np.concatenate([[0.0], np.cumsum(res.segments)])
        q_at = traj.sample(np.clip(ends, 0.0, traj.duration))[0]
        np.testing.assert_allclose(q_at[:-1], res.waypoints[:-1], atol=1e-6)
        np.testing.assert_allclose(q_at[-1], res.waypoints[-1], atol=1e-6)
        for i, q in enumerate(res.waypoints):
            nodes = ctx.ik(i, IK)
            assert np.min(np.abs(wrap(nodes - q[None, :])).max(axis=1)) < 1e-6
        for k, seg in enumerate(traj.segments):
            report = validate_trajectory(seg, ctx.checker(k))
            assert report.ok, (name, k, report.message)
            assert (ctx.checker(k).payload is None) == (scene.payload(k) is None)
        checked += 1
    assert checked >= 3


def test_a_repeated_run_is_served_from_the_cache(runs) -> None:
    problem = runs["problem"]
    for name in ("near-optimal", "spline", "ompl10"):
        first, _ = runs["results"][name]
        cls, options = PLANNERS[name]
        ctx = PlanContext(problem, cache=runs["cache"], seed=SEED)
        again = cls().plan(problem, options, context=ctx)
        assert ctx.stats["cache_hits"] > 0, name
        assert ctx.stats["cache_misses"] == 0, name
        assert ctx.stats["vpsto_runs"] == 0 and ctx.stats["connections"] == 0
        assert again.status == first.status
        assert again.cost == first.cost
        assert again.segments == first.segments


def test_an_unreachable_pose_gives_no_solution(runs) -> None:
    scene = runs["problem"].scene
    far = scene.poses[1]
    moved = []
    for f in far.frames:
        g = np.array(f)
        g[0, 3] += 5.0
        moved.append(g)
    poses = list(scene.poses)
    poses[1] = dataclasses.replace(far, frames=tuple(moved))
    bad = dataclasses.replace(scene, poses=poses)
    problem = MotionProblem(robot=runs["robot"], scene=bad)
    for name in ("near-optimal", "astar", "spline", "ompl10"):
        cls, options = PLANNERS[name]
        ctx = PlanContext(problem, cache=None, seed=SEED)
        res = cls().plan(problem, options, context=ctx)
        assert res.status is Status.NO_SOLUTION, name
        assert math.isinf(res.cost) and res.trajectory is None
        assert far.name in res.message
        assert res.stats["ik_solutions"][1] == 0

"""The lazy near-optimal planner on real scenes: edge evaluations depend on their content only, and
LazySP gives the Dijkstra plan bit for bit with fewer VP-STO runs (cheap settings: a small VP-STO, at
most 2-3 IK nodes per pose)."""

from __future__ import annotations

import numpy as np
import pytest
from celltool_plugins.planner_near_optimal import NearOptimalOptions, NearOptimalPlanner

from celltool.api import MotionProblem
from celltool.motion.ik import IKOptions
from celltool.motion.vpsto import VPSTOOptions
from celltool.planning.context import PlanContext
from celltool.planning.ik_graph import GRAPH_EDGE_LABEL
from celltool.robot import DEFAULT_COMPOSITION, resolve_robot
from celltool.scenarios import resolve_scene

VP = VPSTOOptions(n_via=4, n_eval=30, pop_size=8, max_iter=15, sigma_init=2.0)
IK = IKOptions(n_seeds=16)


def _problem(kind: str, seed: int, boxes: int) -> MotionProblem:
    scene = resolve_scene(f"palletization:{kind}", seed=seed, boxes=boxes)
    return MotionProblem(robot=resolve_robot(DEFAULT_COMPOSITION), scene=scene)


def test_an_edge_evaluation_does_not_depend_on_order_or_on_other_evaluations() -> None:
    problem = _problem("simple", 3, 1)
    first = PlanContext(problem, cache=None, seed=6)
    q0, q1 = first.ik(0, IK)[0], first.ik(1, IK)[:2]
    a = first.vpsto_edge(0, q0, q1[1], VP, stage="graph", planner=GRAPH_EDGE_LABEL)
    other = PlanContext(problem, cache=None, seed=6)
    other.vpsto_edge(0, q0, q1[0], VP, stage="graph", planner=GRAPH_EDGE_LABEL)  # another edge first
    b = other.vpsto_edge(0, q0, q1[1], VP, stage="graph", planner=GRAPH_EDGE_LABEL)
    assert a is not b
    assert (a.T, a.cost, a.n_c, a.valid, a.iterations, a.key) == (
        b.T,
        b.cost,
        b.n_c,
        b.valid,
        b.iterations,
        b.key,
    )
    np.testing.assert_array_equal(a.via_points, b.via_points)
    t = np.linspace(0.0, a.trajectory.duration, 50)
    for x, y in zip(a.trajectory.sample(t), b.trajectory.sample(t), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    ("kind", "seed", "boxes", "max_nodes", "preset"),
    [("complex", 2, 2, 2, "best"), ("simple", 3, 1, 3, "best"), ("simple", 3, 1, 2, "paper")],
)
def test_lazy_and_full_give_the_same_plan(
    kind: str, seed: int, boxes: int, max_nodes: int, preset: str
) -> None:
    """Preset best: staged ways (trapezoid, direct path, VP-STO); paper: VP-STO alone, every way starting
    at its spline bound, which the real VP-STO runs must respect for the plans to agree."""
    problem = _problem(kind, seed, boxes)
    results = {}
    for lazy in (False, True):
        options = NearOptimalOptions(ik=IK, vpsto=VP, max_nodes=max_nodes, lazy=lazy, preset=preset)
        ctx = PlanContext(problem, cache=None, seed=seed)  # no cache: every evaluation computed afresh
        results[lazy] = NearOptimalPlanner().plan(problem, options, context=ctx)
    lazy, full = results[True], results[False]
    assert lazy.status is full.status
    assert lazy.cost == full.cost and lazy.segments == full.segments
    assert lazy.stats.get("path") == full.stats.get("path")
    assert lazy.stats.get("ways") == full.stats.get("ways")
    if full.ok:
        np.testing.assert_array_equal(lazy.waypoints, full.waypoints)
    assert lazy.stats["vpsto_runs"] <= full.stats["vpsto_runs"]
    assert lazy.stats["evaluated_edges"] <= full.stats["evaluated_edges"]
    # staged: every evaluated way ran VP-STO unless a cheap connection (or its absence) settled it
    assert lazy.stats["vpsto_runs"] == lazy.stats["ways_evaluated"] - lazy.stats["vpsto_skipped"]


def test_the_lazy_option_is_near_optimal_s_only() -> None:
    from celltool.errors import OptionsError
    from celltool.overrides import planner_options
    from celltool.plugins import get_plugin_manager

    pm = get_plugin_manager(entry_points=False)
    assert NearOptimalOptions().lazy is True
    assert planner_options(pm.get_planner("near-optimal"), ["lazy=false"]).lazy is False
    with pytest.raises(OptionsError, match="lazy"):
        planner_options(pm.get_planner("astar"), ["lazy=false"])

"""Way pruning of the near-optimal planner is result-neutral: same path and cost, fewer VP-STO runs."""

from __future__ import annotations

import numpy as np
import pytest
from celltool_plugins.planner_near_optimal import NearOptimalOptions, NearOptimalPlanner

from celltool.api import MotionProblem
from celltool.motion.ik import IKOptions
from celltool.motion.vpsto import VPSTOOptions
from celltool.planning.context import PlanContext
from celltool.robot import DEFAULT_COMPOSITION, resolve_robot
from celltool.scenarios import resolve_scene

VP = VPSTOOptions(n_via=4, n_eval=30, pop_size=8, max_iter=15, sigma_init=2.0)


@pytest.mark.slow
def test_pruning_changes_nothing_but_the_number_of_vpsto_runs() -> None:
    scene = resolve_scene("palletization:simple", seed=3, boxes=1)
    problem = MotionProblem(robot=resolve_robot(DEFAULT_COMPOSITION), scene=scene)
    results = {}
    for prune in (True, False):
        options = NearOptimalOptions(ik=IKOptions(n_seeds=16), vpsto=VP, max_nodes=2, prune_ways=prune)
        # Separate contexts without a disk cache: every VP-STO run is computed afresh in both.
        ctx = PlanContext(problem, cache=None, seed=4)
        results[prune] = NearOptimalPlanner().plan(problem, options, context=ctx)
    on, off = results[True], results[False]
    assert on.ok and off.ok
    assert on.cost == off.cost
    assert on.segments == off.segments
    assert on.stats["path"] == off.stats["path"] and on.stats["ways"] == off.stats["ways"]
    np.testing.assert_array_equal(on.waypoints, off.waypoints)
    assert on.stats["vpsto_runs"] < off.stats["vpsto_runs"]
    assert on.stats["pruned_ways"] > 0 and off.stats["pruned_ways"] == 0
    # Without pruning every admissible way of every evaluated edge is run.
    assert off.stats["ways_evaluated"] == off.stats["vpsto_runs"]

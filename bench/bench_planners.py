"""Benchmark of the four motion-level planners on a fixed scene and composition.

Prints, for each planner, the wall time, the nodes visited and edges evaluated (graph planners), the
VP-STO runs and AIT* + TOPP-RA connections computed, and the cost; then the near-optimal planner with
and without way pruning (wall time, VP-STO runs, cost: the costs must be equal).

Every run gets a fresh plan context without a disk cache, so every number is computed. All planners
work on the same IK nodes (at most ``--max-nodes`` per pose); the graph planners use a small VP-STO
because the full
near-optimal planner takes hours; the greedy planners use their defaults unless ``--quick`` (OMPL-10
tries at most 8 candidates per segment).

Usage::

    MUJOCO_GL=egl python bench/bench_planners.py                     # complex scene, seed 2, 2 boxes
    python bench/bench_planners.py --scene palletization:simple --boxes 1 --quick
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any


def _run(cls: Any, options: Any, problem: Any, seed: int) -> tuple[Any, float]:
    from celltool.planning.context import PlanContext

    ctx = PlanContext(problem, cache=None, seed=seed)
    start = time.perf_counter()
    result = cls().plan(problem, options, context=ctx)
    return result, time.perf_counter() - start


def _row(label: str, result: Any, wall: float) -> str:
    st = result.stats
    cost = f"{result.cost:8.3f}" if math.isfinite(result.cost) else "     inf"

    def fig(key: str) -> str:
        return f"{st[key]:>7}" if key in st else "      -"

    return (
        f"{label:<24} {wall:8.1f} {fig('visited_nodes')} {fig('evaluated_edges')} {fig('vpsto_runs')} "
        f"{fig('connections')} {cost}  {result.status.value}"
    )


def main() -> None:
    from celltool_plugins.planner_astar import AStarOptions, AStarPlanner
    from celltool_plugins.planner_near_optimal import NearOptimalOptions, NearOptimalPlanner
    from celltool_plugins.planner_ompl10 import OMPL10Options, OMPL10Planner
    from celltool_plugins.planner_spline import SplineOptions, SplinePlanner

    from celltool.api import MotionProblem
    from celltool.motion.aitstar import AITOptions
    from celltool.motion.ik import IKOptions
    from celltool.motion.vpsto import VPSTOOptions
    from celltool.robot import DEFAULT_COMPOSITION, resolve_robot
    from celltool.scenarios import resolve_scene

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="palletization:complex", help="SCENARIO:KIND or a scene file")
    parser.add_argument("--seed", type=int, default=2, help="scenario and planner seed")
    parser.add_argument("--boxes", type=int, default=2, help="boxes of a generated scene")
    parser.add_argument("--composition", default=DEFAULT_COMPOSITION)
    parser.add_argument("--max-nodes", type=int, default=3, help="IK nodes per pose of the graph planners")
    parser.add_argument("--quick", action="store_true", help="reduced greedy settings as in the tests")
    parser.add_argument("--no-unpruned", action="store_true", help="skip near-optimal without pruning")
    args = parser.parse_args()

    scene = resolve_scene(
        args.scene, seed=args.seed, boxes=None if args.scene.endswith(".json") else args.boxes
    )
    robot = resolve_robot(args.composition)
    problem = MotionProblem(robot=robot, scene=scene)
    ik = IKOptions(n_seeds=16)
    vp = VPSTOOptions(n_via=4, n_eval=30, pop_size=12, max_iter=40, sigma_init=2.0)
    graph = {"ik": ik, "vpsto": vp, "max_nodes": args.max_nodes}
    if args.quick:
        spline = SplineOptions(
            ik=ik,
            stage1=VPSTOOptions(
                n_via=4, n_eval=30, pop_size=12, max_iter=15, sigma_init=10.0, stop_at_first_feasible=True
            ),
            stage2=VPSTOOptions(n_via=4, n_eval=30, pop_size=12, max_iter=40, sigma_init=0.5),
            max_nodes=args.max_nodes,
        )
        ompl = OMPL10Options(
            ik=ik, ait=AITOptions(iterations=400), max_candidates=4, max_nodes=args.max_nodes
        )
    else:
        spline = SplineOptions(ik=ik, max_nodes=args.max_nodes)
        # The default AIT* budget (10,000 iterations, the equivalent of the paper's 10 s), but at most 8
        # candidates per segment (a candidate whose direct path collides and that AIT* cannot connect
        # costs the whole budget).
        ompl = OMPL10Options(ik=ik, max_candidates=8, max_nodes=args.max_nodes)

    print(
        f"scene {scene.name} ({len(scene.boxes)} boxes, {scene.n_segments} segments), robot {robot.name} "
        f"(nq {robot.nq}), seed {args.seed}"
    )
    print(
        f"all planners: max_nodes {args.max_nodes}; graph planners: VP-STO n_via {vp.n_via} n_eval {vp.n_eval} "
        f"pop {vp.pop_size} max_iter {vp.max_iter}; greedy planners: {'quick' if args.quick else 'default'} settings"
    )
    print(
        f"{'planner':<24} {'wall s':>8} {'visited':>7} {'edges':>7} {'vpsto':>7} {'conn':>7} {'cost s':>8}  status"
    )
    runs = [
        ("near-optimal", NearOptimalPlanner, NearOptimalOptions(**graph)),
        ("astar (velocity)", AStarPlanner, AStarOptions(**graph)),
        ("astar (min-time)", AStarPlanner, AStarOptions(**graph, heuristic="min-time")),
        ("spline", SplinePlanner, spline),
        ("ompl10", OMPL10Planner, ompl),
    ]
    pruned = None
    for label, cls, options in runs:
        result, wall = _run(cls, options, problem, args.seed)
        if label == "near-optimal":
            pruned = (result, wall)
        print(_row(label, result, wall), flush=True)

    if args.no_unpruned or pruned is None:
        return
    result, wall = _run(NearOptimalPlanner, NearOptimalOptions(**graph, prune_ways=False), problem, args.seed)
    print()
    print("near-optimal way pruning (same seed, no cache):")
    on, t_on = pruned
    print(
        f"  pruned:   {t_on:8.1f} s, {on.stats['vpsto_runs']:6} VP-STO runs "
        f"({on.stats['pruned_ways']} ways skipped), cost {on.cost:.6f} s"
    )
    print(f"  unpruned: {wall:8.1f} s, {result.stats['vpsto_runs']:6} VP-STO runs, cost {result.cost:.6f} s")
    same = on.cost == result.cost and on.stats.get("path") == result.stats.get("path")
    print(f"  same path and cost: {same}; speed-up {wall / max(t_on, 1e-9):.1f}x")


if __name__ == "__main__":
    main()

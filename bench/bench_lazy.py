"""Benchmark of the near-optimal planner's lazy search (LazySP) against its full Dijkstra search.

For each sample (a generated palletization scene and the composition), plans with ``near-optimal`` in a
fresh context without a disk cache (every VP-STO run computed) and prints the CPU time of the process
(IK, search, VP-STO runs and validation; not wall time, which depends on the machine's load), the VP-STO
runs, the edges evaluated, the ways evaluated (at least one connection run), the ways of those settled
without their VP-STO run (``skipped``, the staged evaluation of the lazy search) and the cost; with ``--full`` also with ``-o lazy=false``, alternating, and
whether both plans are equal bit for bit (cost, segment durations, path, ways, waypoints). The medians
close the table.

A warm-up plan (1 box, tiny settings) runs first, so the figures leave out one-off compilation.

Usage::

    python bench/bench_lazy.py                                        # defaults, 3 complex 2-box samples
    python bench/bench_lazy.py --samples complex:2:2 simple:3:2 --full --reduced   # lazy vs full, cheap
    python bench/bench_lazy.py --samples complex:2:4 -o max_nodes=4   # a 4-box sample, one option set
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Any

#: The reduced settings of the tests and quick studies (docs/planners.md).
REDUCED = [
    "ik.n_seeds=16",
    "max_nodes=3",
    "vpsto.n_via=4",
    "vpsto.n_eval=30",
    "vpsto.pop_size=12",
    "vpsto.max_iter=40",
    "vpsto.sigma_init=2",
]


def _plan(problem: Any, overrides: list[str], seed: int) -> tuple[Any, float]:
    from celltool.overrides import planner_options
    from celltool.planning.context import PlanContext
    from celltool.plugins import get_plugin_manager

    cls = get_plugin_manager(entry_points=False).get_planner("near-optimal")
    options = planner_options(cls, overrides)
    ctx = PlanContext(problem, cache=None, seed=seed)
    start = time.process_time()
    result = cls().plan(problem, options, context=ctx)
    return result, time.process_time() - start


def _same(a: Any, b: Any) -> bool:
    import numpy as np

    if (
        a.status is not b.status
        or a.segments != b.segments
        or not (a.cost == b.cost or a.cost == b.cost == math.inf)
    ):
        return False
    if a.stats.get("path") != b.stats.get("path") or a.stats.get("ways") != b.stats.get("ways"):
        return False
    return not a.ok or bool(np.array_equal(a.waypoints, b.waypoints))


def main() -> None:
    from celltool.api import MotionProblem
    from celltool.robot import DEFAULT_COMPOSITION, resolve_robot
    from celltool.scenarios import resolve_scene

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--samples",
        nargs="+",
        default=["complex:2:2", "complex:3:2", "complex:4:2"],
        help="KIND:SEED:BOXES of palletization scenes (the seed is also the plan seed)",
    )
    parser.add_argument("--composition", default=DEFAULT_COMPOSITION)
    parser.add_argument("--full", action="store_true", help="also plan with lazy=false and compare")
    parser.add_argument("--reduced", action="store_true", help="the reduced settings of the tests")
    parser.add_argument("-o", "--option", action="append", default=[], help="a near-optimal option KEY=VALUE")
    args = parser.parse_args()

    overrides = (REDUCED if args.reduced else []) + list(args.option)
    robot = resolve_robot(args.composition)
    warm = resolve_scene("palletization:simple", seed=0, boxes=1)
    _plan(MotionProblem(robot=robot, scene=warm), ["max_nodes=1", "vpsto.max_iter=2", "ik.n_seeds=4"], 0)

    print(f"near-optimal {' '.join('-o ' + o for o in overrides) or '(defaults)'}; {args.composition}")
    header = (
        f"{'sample':<14} {'mode':<5} {'CPU [s]':>8} {'VP-STO':>7} {'edges':>6} {'ways':>6} {'skipped':>7} "
        f"{'cost [s]':>9}"
    )
    print(header + ("  same plan" if args.full else ""))
    figures: dict[str, list[tuple[float, int, int]]] = {"lazy": [], "full": []}
    for spec in args.samples:
        kind, seed, boxes = spec.split(":")
        scene = resolve_scene(f"palletization:{kind}", seed=int(seed), boxes=int(boxes))
        problem = MotionProblem(robot=robot, scene=scene)
        modes = [("lazy", "lazy=true"), ("full", "lazy=false")] if args.full else [("lazy", "lazy=true")]
        results = {}
        for mode, flag in modes:
            result, cpu = _plan(problem, [*overrides, flag], int(seed))
            results[mode] = result
            st = result.stats
            figures[mode].append((cpu, int(st["vpsto_runs"]), int(st["evaluated_edges"])))
            same = f"  {_same(results['lazy'], result)}" if mode == "full" else ""
            print(
                f"{spec:<14} {mode:<5} {cpu:8.1f} {st['vpsto_runs']:>7} {st['evaluated_edges']:>6} "
                f"{st['ways_evaluated']:>6} {st.get('vpsto_skipped', '-'):>7} {result.cost:9.4f}{same}",
                flush=True,
            )
    for mode, rows in figures.items():
        if rows:
            cpu = statistics.median(r[0] for r in rows)
            runs = statistics.median(r[1] for r in rows)
            edges = statistics.median(r[2] for r in rows)
            print(
                f"median {mode}: {cpu:.1f} CPU-s, {runs:g} VP-STO runs, {edges:g} edges over {len(rows)} samples"
            )


if __name__ == "__main__":
    main()

"""Benchmark of AIT* queries (OMPL 1.7): seconds and iterations per query, then TOPP-RA on the path.

Run: ``/work/venv/bin/python bench/bench_aitstar.py [--queries 5] [--time-limit 10]``

Calibration of the default iteration budget (``ait.iterations``, the reproducible stand-in for the
paper's 10 s): ``/work/venv/bin/python bench/bench_aitstar.py --calibrate [--queries 6]`` runs each
query once with the whole wall-clock budget (``budget="time"``, no first-solution stop, as OMPL-10
does) and once with the default iteration budget, and prints the iterations 10 s reached, the search
CPU of the iteration budget and the two path lengths. Run it on an idle machine: under load 10 s
reach fewer iterations.

Robot: the default 6-axis composition in the complex palletization scene (seed 1, 4 boxes, the last
pick -> place segment, carried box included). Queries: random collision-free start and goal
configurations whose straight joint-space line collides. Each query runs in a fresh worker process
(seeded); the figures are the search time, the worker start overhead (wall minus search), AIT*
iterations, validity checks per second, the path length, and the time of ``retime_checked`` on the
path with the duration of the timed motion; each query once as AIT* returns it and once with
``simplify=True``. A free-space query in-process and in a worker shows the worker start cost alone.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from celltool.motion.aitstar import AITOptions, plan_path  # noqa: E402
from celltool.motion.check import BatchChecker  # noqa: E402
from celltool.motion.retime import retime_checked  # noqa: E402
from celltool.robot import resolve_robot  # noqa: E402
from celltool.scenarios import resolve_scene  # noqa: E402


def last_segment_checker() -> tuple[Any, Any, int, BatchChecker]:
    """The default 6-axis composition in the complex palletization scene (seed 1, 4 boxes) and the
    checker of its last segment (pick -> place, the carried box included): robot, scene, segment, checker."""
    robot = resolve_robot()
    scene = resolve_scene("palletization:complex", seed=1, boxes=4)
    k = scene.n_segments - 1
    return robot, scene, k, BatchChecker(robot, scene.segment_obstacles(k), scene.payload(k))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=5)
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument(
        "--calibrate",
        action="store_true",
        help="iterations reached in --time-limit s against the default budget",
    )
    args = ap.parse_args()
    robot, scene, k, checker = last_segment_checker()
    rng = np.random.default_rng(0)
    Q = rng.uniform(-np.pi, np.pi, (20000, robot.nq))
    free = Q[~checker.collisions(Q)]
    queries = []
    for i in range(0, len(free) - 1, 2):
        qs, qe = free[i], free[i + 1]
        if checker.collisions(np.linspace(qs, qe, 200)).any():
            queries.append((qs, qe))
        if len(queries) == args.queries:
            break
    print(
        f"robot: default composition; scene palletization:complex segment {k} "
        f"({len(scene.segment_obstacles(k))} obstacles, payload {scene.payload(k)})"
    )
    if args.calibrate:
        calibrate(queries, checker, args.time_limit)
        return
    for n, (qs, qe) in enumerate(queries):
        for simplify in (False, True):
            options = AITOptions(
                budget="time", time_limit=args.time_limit, stop_at_first_solution=True, simplify=simplify
            )
            print(
                one_query(f"query {n}{' simplified' if simplify else ''}", qs, qe, robot, checker, options, n)
            )
    qa, qb = free[0], free[0] + 0.01
    for in_process in (True, False):
        res = plan_path(qa, qb, checker, AITOptions(in_process=in_process), seed=1)
        print(
            f"free-space query, in_process={in_process}: wall {res.wall_s:.3f} s, search {res.time_s:.4f} s"
        )


def calibrate(queries, checker, time_limit: float) -> None:
    """Iterations AIT* reaches in ``time_limit`` s of search against the default iteration budget."""
    reached = []
    for n, (qs, qe) in enumerate(queries):
        timed = plan_path(qs, qe, checker, AITOptions(budget="time", time_limit=time_limit), seed=n)
        counted = plan_path(qs, qe, checker, AITOptions(), seed=n)
        reached.append(timed.iterations)
        print(
            f"query {n}: {time_limit:g} s reach {timed.iterations:6d} iterations "
            f"(search CPU {timed.cpu_s:5.2f} s, length {timed.cost:6.3f} rad); "
            f"{counted.iterations} iterations take {counted.cpu_s:6.2f} CPU-s (length {counted.cost:6.3f} rad)"
        )
    print(
        f"iterations in {time_limit:g} s: median {np.median(reached):.0f}, range {min(reached)}-{max(reached)};"
        f" default budget {AITOptions().iterations}"
    )


def one_query(label, qs, qe, robot, checker, options, seed) -> str:
    """Plan one query, retime its path, and describe both in one line."""
    res = plan_path(qs, qe, checker, options, seed=seed)
    line = (
        f"{label}: exact={res.exact} search {res.time_s:6.3f} s, worker overhead "
        f"{res.wall_s - res.time_s:4.2f} s, {res.iterations:5d} iterations, "
        f"{res.state_checks / max(res.time_s, 1e-9):7.0f} checks/s"
    )
    if res.exact:
        c0 = time.perf_counter()
        traj = retime_checked(res.path, robot, checker)
        t_rt = time.perf_counter() - c0
        timed = "not retimable" if traj is None else f"{traj.duration:.3f} s"
        line += (
            f", {len(res.path)} waypoints, length {res.cost:5.2f} rad;"
            f" retime_checked {1e3 * t_rt:6.1f} ms -> {timed}"
        )
    return line


if __name__ == "__main__":
    main()

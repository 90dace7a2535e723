"""Benchmark of the batched IK: time per pose, seeds, iterations, solutions, microseconds per problem-iteration.

Run: ``/work/venv/bin/python bench/bench_ik.py [--poses 20] [--seeds 48]``

Robots: the UR5 of example-robot-data (``tool0``) and, when the module library loads, celltool's default
6-axis composition. Poses are forward kinematics of random configurations. For each robot it prints

* one pose at a time (``solve``) and all poses in one batch (``solve_many``): milliseconds per pose,
  microseconds per problem-iteration (one DLS step of one seed), seeds converged, distinct solutions;
* the serial way, measured in the same run: the same DLS iteration run one seed at a time (a Python loop
  over seeds), in microseconds per problem-iteration, and the ratio to the batched solver.

Times are CPU seconds of this process (robust on a shared machine; BLAS runs one thread), with wall
time next to the per-pose figures. The process is pinned to one CPU core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from celltool.motion.ik import IKOptions, IKRobot, InverseKinematics  # noqa: E402


def robots():
    import pinocchio as pin
    from motion_fixtures import ur5_urdf_path

    model = pin.buildModelFromUrdf(str(ur5_urdf_path()))
    yield (
        "UR5 (example-robot-data)",
        IKRobot(
            model, model.getFrameId("tool0"), model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
        ),
    )
    try:
        from celltool.robot import resolve_robot

        robot = resolve_robot()
    except Exception as exc:  # the module library is optional for this benchmark
        print(f"(default composition skipped: {exc})")
        return
    yield f"default composition {robot.name}", robot


def poses(ik: InverseKinematics, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    Q = rng.uniform(-np.pi, np.pi, size=(n, ik.nq))
    return list(ik.chain.tip_pose(Q))


def serial_us_per_problem_iteration(ik: InverseKinematics, T: np.ndarray, n_seeds: int) -> float:
    """The same DLS iteration, one seed at a time (the serial way)."""
    rng = np.random.default_rng(0)
    Rd, pd = T[None, :3, :3], T[None, :3, 3]
    total_rows = 0
    c0 = time.process_time()
    for _ in range(n_seeds):
        _, _, rows = ik._iterate(ik._seeds(rng, 1), Rd, pd)
        total_rows += rows
    return 1e6 * (time.process_time() - c0) / max(total_rows, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=48)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    opts = IKOptions(n_seeds=args.seeds)
    print(f"IK benchmark (one core): {args.poses} random reachable poses, {args.seeds} seeds each")
    for name, robot in robots():
        ik = InverseKinematics(robot, opts)
        rng = np.random.default_rng(1)
        P = poses(ik, args.poses, rng)
        ik.solve(P[0], np.random.default_rng(0))  # warm-up
        # one pose at a time
        c0, t0 = time.process_time(), time.perf_counter()
        single = [ik.solve_detailed(T, np.random.default_rng(i)) for i, T in enumerate(P)]
        t_single, c_single = time.perf_counter() - t0, time.process_time() - c0
        rows_single = sum(r.batch_row_iterations for r in single)
        # all poses in one batch
        c0, t0 = time.process_time(), time.perf_counter()
        many = ik.solve_many_detailed(P, [np.random.default_rng(i) for i in range(len(P))])
        t_many, c_many = time.perf_counter() - t0, time.process_time() - c0
        rows_many = many[0].batch_row_iterations
        conv = np.mean([r.converged_seeds / r.seeds for r in single])
        n_sol = [r.solutions.shape[0] for r in single]
        iters = [r.iterations for r in single]
        us_single = 1e6 * c_single / rows_single
        us_many = 1e6 * c_many / rows_many
        us_serial = serial_us_per_problem_iteration(ik, P[0], args.seeds)
        print(f"\n{name} (nq = {ik.nq})")
        print(
            f"  seeds converged: {100 * conv:.1f} %; solutions per pose: median {int(np.median(n_sol))}, "
            f"min {min(n_sol)}, max {max(n_sol)}; batch iterations per pose: median {int(np.median(iters))}"
        )
        print(
            f"  solve (one pose per call): {1e3 * c_single / len(P):.2f} ms CPU per pose "
            f"({1e3 * t_single / len(P):.2f} ms wall), {us_single:.2f} us CPU per problem-iteration, "
            f"{rows_single / (len(P) * args.seeds):.1f} "
            f"iterations per seed"
        )
        print(
            f"  solve_many (all poses in one batch): {1e3 * c_many / len(P):.2f} ms CPU per pose "
            f"({1e3 * t_many / len(P):.2f} ms wall), {us_many:.2f} us CPU per problem-iteration"
        )
        print(
            f"  serial (one seed per call, same iteration): {us_serial:.1f} us CPU per problem-iteration "
            f"(serial / solve_many = {us_serial / us_many:.1f}x)"
        )


if __name__ == "__main__":
    main()

"""Benchmark of one VP-STO edge on one core: seconds, iterations, T/T*, and where the time goes.

Run: ``/work/venv/bin/python bench/bench_vpsto.py [--runs 5] [--max-iter 1000]``

Cases (rest to rest, default options: 5 via-points, 100 evaluation points, population 25):

* free space, the reference check case q0 = 0, qT = (1, -2, 0.5, 3, -0.2, 2.5) with
  v = (2, 2, 2.5, 3, 3, 3), a = (5, 5, 6, 8, 8, 8) (T* = 1.400 s), ``violations`` always False;
* the UR5 test fixture in its 12-box cluttered cell carrying a 3 kg box, ``violations`` from the batched
  checker (collisions, torques, position limits), between two random collision-free configurations,
  sigma_init 0.5 and 15.

For each case it prints the median over ``--runs`` seeds of the wall time, iterations and T/T*, and the
split between CMA-ES ask/tell, candidate evaluation (spline maps, exact duration, the ``violations``
call) and the dense re-checks (wall-clock split), and the median CPU time of the process. It also times
the evaluation of one population batched (one call) against one call per candidate, the serial way (CPU
time). The process is pinned to one CPU core and BLAS to one thread.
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

from celltool.motion import bounds, vpsto  # noqa: E402
from celltool.motion.vpsto import VPSTOOptions  # noqa: E402

QT = np.array([1.0, -2.0, 0.5, 3.0, -0.2, 2.5])
V = np.array([2.0, 2.0, 2.5, 3.0, 3.0, 3.0])
A = np.array([5.0, 5.0, 6.0, 8.0, 8.0, 8.0])


def free(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
    return np.zeros(Q.shape[0], dtype=bool)


def run_case(name: str, q0, qT, v, a, violations, opts: VPSTOOptions, runs: int) -> None:
    t_star = bounds.min_time(qT - q0, v, a)
    wall, cpu, iters, ratio, valid, split = [], [], [], [], [], []
    for seed in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        res = vpsto.optimize(q0, qT, v, a, violations, opts, np.random.default_rng(seed))
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        iters.append(res.iterations)
        ratio.append(res.T / t_star)
        valid.append(res.valid)
        split.append([res.timing["cma"], res.timing["evaluate"], res.timing["dense"]])
    s = np.median(np.array(split), axis=0)
    w = float(np.median(wall))
    print(f"\n{name}")
    print(
        f"  options: n_via={opts.n_via} n_eval={opts.n_eval} pop={opts.pop_size} sigma_init={opts.sigma_init}"
    )
    print(f"  T* = {t_star:.4f} s; valid in {sum(valid)}/{runs} runs")
    print(
        f"  edge time: median {w:.3f} s wall (min {min(wall):.3f}, max {max(wall):.3f}); "
        f"median {np.median(cpu):.3f} s CPU"
    )
    print(
        f"  iterations: median {int(np.median(iters))}; ms per iteration {1e3 * w / max(np.median(iters), 1):.2f}"
    )
    print(f"  T/T*: median {np.median(ratio):.4f} (min {min(ratio):.4f}, max {max(ratio):.4f})")
    print(
        f"  split: CMA-ES ask/tell {s[0]:.3f} s ({100 * s[0] / w:.0f} %), evaluation {s[1]:.3f} s "
        f"({100 * s[1] / w:.0f} %), dense re-checks {s[2]:.3f} s ({100 * s[2] / w:.0f} %)"
    )


def batched_vs_serial(name: str, q0, qT, v, a, violations, opts: VPSTOOptions, repeat: int = 20) -> None:
    """One population evaluated in one call vs one call per candidate."""
    prob = vpsto._Problem(q0, qT, v, a, violations, opts)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(opts.pop_size, (opts.n_via - 1) * q0.shape[0])) * opts.sigma_init
    P = prob.via(X)

    def batched() -> None:
        prob.evaluate(P)

    def serial() -> None:
        for i in range(P.shape[0]):
            prob.evaluate(P[i : i + 1])

    tb = min(_timed(batched) for _ in range(repeat))
    ts = min(_timed(serial) for _ in range(repeat))
    n = opts.pop_size
    print(
        f"  {name}: population evaluation {1e6 * tb / n:.1f} us per candidate batched, "
        f"{1e6 * ts / n:.1f} us one call per candidate (serial/batched = {ts / tb:.1f}x)"
    )


def _timed(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def ur5_case():
    from motion_fixtures import UR5Robot, carried_box, cluttered_scene

    from celltool.motion.check import BatchChecker

    robot = UR5Robot()
    checker = BatchChecker(robot, cluttered_scene(), carried_box())
    rng = np.random.default_rng(7)
    Q = rng.uniform(-np.pi, np.pi, size=(4000, 6))
    ok = Q[~checker.violations(Q, np.zeros_like(Q), np.zeros_like(Q))]
    # two free configurations about 2 rad apart (max joint distance)
    d = np.abs(ok[:, None, :] - ok[None, :200, :]).max(axis=2)
    i, j = np.argwhere((d > 1.8) & (d < 2.2))[0]
    return robot, checker, ok[i], ok[j]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--max-iter", type=int, default=1000)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    import cma  # noqa: F401  (import time is not edge time)

    opts = VPSTOOptions(max_iter=args.max_iter)
    print("VP-STO edge benchmark (one core)")
    run_case("free space, check case (6 joints)", np.zeros(6), QT, V, A, free, opts, args.runs)
    batched_vs_serial("free space", np.zeros(6), QT, V, A, free, opts)
    robot, checker, q0, q1 = ur5_case()
    for sigma in (0.5, 15.0):
        o = opts.model_copy(update={"sigma_init": sigma})
        run_case(
            f"UR5 fixture, cluttered cell with a 3 kg box, batched checker, sigma_init {sigma}",
            q0,
            q1,
            robot.v_max,
            robot.a_max,
            checker.violations,
            o,
            args.runs,
        )
    batched_vs_serial("UR5 cluttered cell", q0, q1, robot.v_max, robot.a_max, checker.violations, opts)


if __name__ == "__main__":
    main()

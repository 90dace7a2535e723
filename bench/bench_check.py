"""Benchmark of the batched checker: microseconds per configuration, compiled vs numpy vs one call each.

Run: ``python bench/bench_check.py [--batch 2500] [--repeat 5]`` (``--quick``: the headline figures only)

Scenes: the default 6-axis composition in the complex palletization scene (seed 1, 4 boxes, the last
pick -> place segment: carried box plus 7 obstacles), and the UR5 test fixture in its 12-box cluttered
cell with a carried box. For each it prints the best of ``--repeat`` runs over one batch of random
configurations (the size of a VP-STO population times its evaluation points):

* collisions: the numpy checker (one call for the batch), the coal reference (one
  ``pin.computeCollisions`` per configuration) and ``pin.computeCollisionsInParallel`` (1 and 2 threads);
* torques: ``rneaInParallel`` for the batch vs one ``pin.rnea`` per configuration;
* the whole check (``violations``: position limits, collisions and torques);
* first, side by side, the compiled backend (the default) against the numpy reference path for the
  collisions, the torques and the whole check, timed alternately in this process (ratios: numpy time /
  compiled time), on the two batches below and on configurations of real VP-STO populations (the
  stage-2 run of the first segment of the default plan, captured once).

Two batches per scene: uniform random configurations (most collide, so early exits help every method)
and collision-free configurations only (no early exit: the worst case). Single-thread figures are CPU
time of this process (best of the repeats); two-thread figures are wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from celltool.motion.check import BatchChecker  # noqa: E402


def best(fn, repeat: int, clock=time.process_time) -> float:
    """Best of ``repeat`` runs [s]; CPU time of this process by default (robust to a busy machine)."""
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def side_by_side(name, robot, obstacles, payload, batches, repeat) -> None:
    """Compiled vs numpy, timed alternately (best of ``repeat`` CPU times each)."""
    fast = BatchChecker(robot, obstacles, payload, backend="compiled")
    ref = BatchChecker(robot, obstacles, payload, backend="numpy")
    print(f"\n== {name}: compiled vs numpy backend, one thread [us/configuration]")
    print(f"{'batch':<34} {'check':<11} {'numpy':>8} {'compiled':>9} {'ratio':>6}")
    for label, (Q, Qd, Qdd) in batches.items():
        assert np.array_equal(fast.violations(Q, Qd, Qdd), ref.violations(Q, Qd, Qdd))
        us = 1e6 / len(Q)
        for check, fn in (
            ("collisions", lambda c, Q, Qd, Qdd: c.collisions(Q)),
            ("torques", lambda c, Q, Qd, Qdd: c.torque_violations(Q, Qd, Qdd)),
            ("violations", lambda c, Q, Qd, Qdd: c.violations(Q, Qd, Qdd)),
        ):
            t = {"numpy": [], "compiled": []}
            for _ in range(repeat):  # alternate, so that both see the same machine load
                for key, c in (("numpy", ref), ("compiled", fast)):
                    t0 = time.process_time()
                    fn(c, Q, Qd, Qdd)
                    t[key].append(time.process_time() - t0)
            a, b = min(t["numpy"]) * us, min(t["compiled"]) * us
            print(f"{label:<34} {check:<11} {a:8.2f} {b:9.2f} {a / b:5.1f}x")


def vpsto_population(robot, scene, k: int, rng):
    """Configurations of a real stage-2 VP-STO run on segment k (the population of 50 x 100 points)."""
    from celltool.api import MotionProblem
    from celltool.motion import vpsto
    from celltool.planning.context import PlanContext

    ctx = PlanContext(MotionProblem(robot=robot, scene=scene), cache=None, seed=5)
    checker = ctx.checker(k)
    Q0 = ctx.ik(k)
    Q1 = ctx.ik(k + 1)
    seen = []

    def record(Q, Qd, Qdd):
        if len(seen) < 8:
            seen.append((Q.copy(), Qd.copy(), Qdd.copy()))
        return checker.violations(Q, Qd, Qdd)

    opts = vpsto.VPSTOOptions(n_via=5, n_eval=100, pop_size=50, max_iter=8, sigma_init=15.0)
    vpsto.optimize(Q0[0], Q1[0], robot.v_max, robot.a_max, record, opts, rng)
    return tuple(np.concatenate([s[i] for s in seen]) for i in range(3))


def cases():
    from motion_fixtures import UR5Robot, carried_box, cluttered_scene

    from celltool.robot import resolve_robot
    from celltool.scenarios import resolve_scene

    robot = resolve_robot()
    scene = resolve_scene("palletization:complex", seed=1, boxes=4)
    k = scene.n_segments - 1
    yield (
        f"default 6-axis composition, palletization:complex segment {k}",
        robot,
        scene.segment_obstacles(k),
        scene.payload(k),
    )
    yield "UR5 fixture, 12-box cluttered cell", UR5Robot(), cluttered_scene(), carried_box()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=2500)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="only the compiled vs numpy figures")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    for idx, (name, robot, obstacles, payload) in enumerate(cases()):
        ref = BatchChecker(robot, obstacles, payload, backend="numpy")
        many = rng.uniform(-np.pi, np.pi, (40 * args.batch, robot.nq))
        free = many[~ref.collisions(many)][: args.batch]
        batches = {}
        for label, Q in (("uniform random", many[: args.batch]), ("collision-free", free)):
            batches[label] = (Q, rng.normal(scale=0.5, size=Q.shape), rng.normal(scale=2.0, size=Q.shape))
        if idx == 0:
            from celltool.scenarios import resolve_scene

            scene = resolve_scene("palletization:complex", seed=1, boxes=4)
            P = vpsto_population(robot, scene, scene.n_segments - 1, np.random.default_rng(1))
            batches["VP-STO populations (sigma 15)"] = P
        side_by_side(name, robot, obstacles, payload, batches, args.repeat)
    if args.quick:
        return
    for name, robot, obstacles, payload in cases():
        checker = BatchChecker(robot, obstacles, payload, backend="numpy")
        checker2 = BatchChecker(robot, obstacles, payload, n_threads=2, backend="numpy")
        n_pairs = len(checker.geometry_model().collisionPairs)
        B = args.batch
        many = rng.uniform(-np.pi, np.pi, (40 * B, robot.nq))
        free = many[~checker.collisions(many)][:B]
        for label, Q in (("uniform random", many[:B]), ("collision-free", free)):
            run(name, label, robot, obstacles, n_pairs, checker, checker2, Q, rng, args.repeat)


def run(name, label, robot, obstacles, n_pairs, checker, checker2, Q, rng, repeat) -> None:
    if True:
        B = len(Q)
        Qd = rng.normal(scale=0.5, size=Q.shape)
        Qdd = rng.normal(scale=2.0, size=Q.shape)
        hits = checker.collisions(Q)
        assert np.array_equal(hits, checker.reference_collisions(Q))
        print(
            f"\n== {name}; {label}: nq={robot.nq}, {len(robot.sphere_radius)} spheres, "
            f"{len(obstacles)} obstacles, {n_pairs} pairs, B={B}, {hits.mean():.0%} colliding"
        )
        us = 1e6 / B
        t_np = best(lambda: checker.collisions(Q), repeat) * us
        t_ref = best(lambda: checker.reference_collisions(Q), repeat) * us
        checker2.reference_collisions_parallel(Q[:10])
        checker.reference_collisions_parallel(Q[:10])
        t_par1 = best(lambda: checker.reference_collisions_parallel(Q), repeat) * us
        t_par2 = best(lambda: checker2.reference_collisions_parallel(Q), repeat, time.perf_counter) * us
        print("(numpy backend below)")
        print(f"collisions  numpy batched        {t_np:7.2f} us/config")
        print(
            f"collisions  coal, one call each  {t_ref:7.2f} us/config  (numpy is {t_ref / t_np:.1f}x faster)"
        )
        print(
            f"collisions  computeCollisionsInParallel 1 thread {t_par1:7.2f}, 2 threads {t_par2:7.2f} us/config"
            f"  (numpy is {t_par1 / t_np:.1f}x / {t_par2 / t_np:.1f}x faster)"
        )
        checker.torque_violations(Q[:10], Qd[:10], Qdd[:10])
        model = checker.payload_model()
        data = model.createData()

        def loop() -> None:
            for i in range(B):
                pin.rnea(model, data, Q[i], Qd[i], Qdd[i])

        t_tau = best(lambda: checker.torque_violations(Q, Qd, Qdd), repeat) * us
        t_tau2 = best(lambda: checker2.torque_violations(Q, Qd, Qdd), repeat, time.perf_counter) * us
        t_loop = best(loop, repeat) * us
        print(
            f"torques     rneaInParallel 1 thread {t_tau:5.2f}, 2 threads {t_tau2:5.2f} us/config; "
            f"rnea loop {t_loop:5.2f} us/config ({t_loop / t_tau:.1f}x)"
        )
        t_all = best(lambda: checker.violations(Q, Qd, Qdd), repeat) * us
        print(
            f"violations  whole check (limits + collisions + torques) {t_all:7.2f} us/config "
            f"(serial coal + rnea loop: {t_ref + t_loop:.2f}, {(t_ref + t_loop) / t_all:.1f}x)"
        )


if __name__ == "__main__":
    main()

"""Benchmark of the robot models: composition -> model build time, forward kinematics and static
torques per configuration (pinocchio loop vs batched).

Run: ``/work/venv/bin/python bench/bench_robot.py [--n 20000]``. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _per_call(fn, repeat: int) -> float:
    fn()  # warm up
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    import pinocchio as pin

    from celltool.geometry import Payload
    from celltool.robot import DEFAULT_COMPOSITION, DesignSpace, ModuleLibrary, build_robot

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--n",
        type=int,
        default=2500,
        help="configurations per batched measurement (25 x 100: one VP-STO generation)",
    )
    args = parser.parse_args()
    lib = ModuleLibrary.load()
    space = DesignSpace(lib, min_motors=5)
    comps = space.sample(30, np.random.default_rng(0))

    t_lib = _per_call(lambda: ModuleLibrary.load(), 5)
    t_build = _per_call(lambda: build_robot(DEFAULT_COMPOSITION, lib), 20)
    t0 = time.perf_counter()
    for c in comps:
        build_robot(c)
    t_random = (time.perf_counter() - t0) / len(comps)
    robot = build_robot(DEFAULT_COMPOSITION, lib)
    fresh = [build_robot(DEFAULT_COMPOSITION, lib) for _ in range(10)]
    t0 = time.perf_counter()
    for r in fresh:
        r.collision_model  # noqa: B018 - built on first access
    t_geom = (time.perf_counter() - t0) / len(fresh)
    print(f"library load (15 JSON files)            {t_lib * 1e3:8.2f} ms")
    print(f"build default 6-axis robot              {t_build * 1e3:8.2f} ms")
    print(f"build random 5/6-axis robots (mean, 30) {t_random * 1e3:8.2f} ms")
    print(f"  + coal GeometryModel on first use     {t_geom * 1e3:8.2f} ms")
    print(
        f"design space count (fresh DP)           {_per_call(lambda: DesignSpace(lib).count(), 20) * 1e3:8.2f} ms"
    )
    print(
        f"design space unrank (per index)         {_per_call(lambda: space.unrank(123456), 200) * 1e6:8.2f} us"
    )
    some = space.unrank(123456)
    print(f"design space rank (per composition)     {_per_call(lambda: space.rank(some), 200) * 1e6:8.2f} us")

    rng = np.random.default_rng(1)
    Q = rng.uniform(-np.pi, np.pi, (args.n, robot.nq))
    model, data, fid = robot.model, robot.data, robot.tcp_frame_id
    m = min(args.n, 5000)

    def loop_fk() -> None:
        for q in Q[:m]:
            pin.framesForwardKinematics(model, data, q)
            data.oMf[fid].homogeneous  # noqa: B018 - reading the pose is part of the cost

    t_loop = _per_call(loop_fk, 3) / m
    t_batch = _per_call(lambda: robot.fk(Q), 3) / args.n
    print(f"TCP FK, pinocchio loop                  {t_loop * 1e6:8.2f} us/config")
    print(f"TCP FK, numpy batched (B={args.n})       {t_batch * 1e6:8.2f} us/config")
    t_sph = _per_call(lambda: robot.sphere_positions(Q), 3) / args.n
    print(f"{len(robot.sphere_radius)} sphere centres, numpy batched          {t_sph * 1e6:8.2f} us/config")

    box = Payload(mass=5.0, size=(0.3, 0.3, 0.2))
    pm = robot.payload_model(box)
    pdata = pm.createData()

    def loop_g() -> None:
        for q in Q[:m]:
            pin.computeGeneralizedGravity(pm, pdata, q)

    t_gl = _per_call(loop_g, 3) / m
    t_gb = _per_call(lambda: robot.static_torque(Q, box), 3) / args.n
    pool = pin.ModelPool(pm, 2)
    Qc = np.asfortranarray(Q.T)
    Z = np.zeros_like(Qc)
    out = np.zeros_like(Qc)
    t_g2 = _per_call(lambda: pin.rneaInParallel(2, pool, Qc, Z, Z, out), 3) / args.n
    print(f"static torque, pinocchio loop           {t_gl * 1e6:8.2f} us/config")
    print(f"static torque, static_torque batched    {t_gb * 1e6:8.2f} us/config (rneaInParallel, 1 thread)")
    print(f"static torque, rneaInParallel 2 threads {t_g2 * 1e6:8.2f} us/config")


if __name__ == "__main__":
    main()

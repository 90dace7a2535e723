"""Benchmark of TOPP-RA retiming: milliseconds per segment.

Run: ``/work/venv/bin/python bench/bench_retime.py [--segments 20]``

Robot: the default 6-axis composition with a 3 kg carried box. Segments: straight lines (2 waypoints)
and smooth 6-waypoint paths between random configurations. For each, the median CPU time of
:func:`celltool.motion.retime.retime` at 100 / 500 / 1000 gridpoints, with and without the torque
constraint, and the median ratio of the retimed duration to the exact rest-to-rest lower bound
``min_time`` of the end points.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from celltool.geometry import Payload  # noqa: E402
from celltool.motion.bounds import min_time  # noqa: E402
from celltool.motion.retime import RetimeOptions, retime  # noqa: E402
from celltool.robot import resolve_robot  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=20)
    args = ap.parse_args()
    robot = resolve_robot()
    payload = Payload(mass=3.0, size=(0.3, 0.2, 0.2))
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    import toppra  # noqa: F401

    print(f"import toppra: {time.perf_counter() - t0:.2f} s (paid once, lazily)")
    kinds = {
        "straight, 2 waypoints": [rng.uniform(-np.pi, np.pi, (2, robot.nq)) for _ in range(args.segments)],
        "smooth, 6 waypoints": [
            np.cumsum(rng.normal(scale=0.5, size=(6, robot.nq)), axis=0) for _ in range(args.segments)
        ],
    }
    retime(kinds["straight, 2 waypoints"][0], robot, payload)  # warm-up
    print(f"robot: default composition ({robot.nq} joints), payload 3 kg; {args.segments} segments each")
    for kind, paths in kinds.items():
        for use_torque in (True, False):
            for grid in (100, 500, 1000):
                options = RetimeOptions(gridpoints=grid, use_torque=use_torque)
                times, ratios, failed = [], [], 0
                for path in paths:
                    c0 = time.process_time()
                    traj = retime(path, robot, payload, options)
                    times.append(time.process_time() - c0)
                    if traj is None:
                        failed += 1
                        continue
                    ratios.append(traj.duration / min_time(path[-1] - path[0], robot.v_max, robot.a_max))
                print(
                    f"{kind:22s} torque={'on ' if use_torque else 'off'} gridpoints={grid:5d}: "
                    f"{1e3 * np.median(times):6.1f} ms/segment (min {1e3 * np.min(times):5.1f}), "
                    f"T / T* median {np.median(ratios):.3f}, not retimable {failed}"
                )


if __name__ == "__main__":
    main()

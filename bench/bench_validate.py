"""The dense validator's two reference checks, per sample against batched, in one run.

Run: ``/work/venv/bin/python bench/bench_validate.py [--samples 3000] [--repeats 3]``

Robot: the default 6-axis composition in the complex palletization scene (seed 1, 4 boxes, the last
pick -> place segment, carried box included). Samples: a noisy straight joint-space line between two
random configurations, as a dense trajectory check sees them. For each repeat it times, in CPU seconds
of this process, coal's collision question one configuration at a time
(``BatchChecker.reference_collisions``, the validator before) and in one ``computeCollisionsInParallel``
call (``reference_collisions_parallel``, the validator now), then pinocchio's RNEA with the payload per
configuration against one ``rneaInParallel`` call (``reference_torques``), and checks that each pair
gives the same answers bit for bit.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from bench_aitstar import last_segment_checker  # noqa: E402  # bench/ is the script's own directory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    _, _, _, checker = last_segment_checker()
    rng = np.random.default_rng(0)
    qa, qb = rng.uniform(-2.0, 2.0, 6), rng.uniform(-2.0, 2.0, 6)
    Q = np.linspace(qa, qb, args.samples) + rng.normal(0.0, 0.01, (args.samples, 6))
    Qd = rng.normal(0.0, 1.0, Q.shape)
    Qdd = rng.normal(0.0, 3.0, Q.shape)
    checker.reference_collisions(Q[:2])  # set-up outside the timings
    checker.reference_collisions_parallel(Q[:2])
    checker.reference_torques(Q[:2], Qd[:2], Qdd[:2])
    model = checker.payload_model()
    data = model.createData()
    print(
        f"{args.samples} samples, {int(checker.reference_collisions(Q).sum())} in collision; CPU s per call"
    )
    for rep in range(args.repeats):
        c0 = time.process_time()
        one = checker.reference_collisions(Q)
        c1 = time.process_time()
        batch = checker.reference_collisions_parallel(Q)
        c2 = time.process_time()
        tau_one = np.array([pin.rnea(model, data, Q[i], Qd[i], Qdd[i]) for i in range(len(Q))])
        c3 = time.process_time()
        tau_batch = checker.reference_torques(Q, Qd, Qdd)
        c4 = time.process_time()
        print(
            f"repeat {rep}: collisions per sample {c1 - c0:.4f}, batched {c2 - c1:.4f} "
            f"(same: {bool(np.array_equal(one, batch))}); RNEA per sample {c3 - c2:.4f}, batched "
            f"{c4 - c3:.4f} (same bit for bit: {bool(np.array_equal(tau_one, tau_batch))})"
        )


if __name__ == "__main__":
    main()

"""How well cheap screening-level scores predict a full-space elimination's plan costs.

    CELLTOOL_CACHE_DIR=/work/cache-t2 python bench/bench_predictors.py \
        --summary bench/results/table2/complex-spline.json [--alphas 0,0.25,0.5,1,2,4]

A sampling optimizer (docs/optimize.md) can only beat the elimination's own bound order if it can rank
the survivors better than LB_seq does. This script tests one such score on the planned survivors of a
committed Table 2 summary (``bench/results/table2/*.json``: composition, plan seed, LB_seq and cost of
each). For each survivor it rebuilds the plan context (the IK sets come from the cache when it holds
them), takes the node sequence that attains LB_seq (min-time way per segment), and measures which
fraction of each segment's straight joint-space line collides (200 samples, the segment's own checker,
carried box included). The score is ``LB_seq * (1 + alpha * mean fraction)``: alpha 0 is the bound
order itself.

Printed per alpha: the Spearman correlation of the score with the cost over the planned survivors, and
the position of the first design within 1 % of the optimum in score order (0: planned first). It plans
nothing; its CPU is the IK (cached or not) and the collision checks.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    from scipy.stats import spearmanr

    from celltool.api import MotionProblem
    from celltool.evaluate import CacheSpec, worker_state
    from celltool.motion.ways import wrap
    from celltool.planning.context import PlanContext
    from celltool.planning.search import layer_lower_bounds, shortest_path
    from celltool.robot import resolve_robot
    from celltool.scene import Scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summary", required=True, help="a bench/results/table2 summary file")
    ap.add_argument("--alphas", default="0,0.25,0.5,1,2,4")
    ap.add_argument("--samples", type=int, default=200, help="samples of each straight line")
    args = ap.parse_args()
    d = json.loads(open(args.summary, encoding="utf-8").read())
    scene = Scene.from_dict(d["scene"], source=args.summary)
    cache = worker_state().cache(CacheSpec())
    planned = [s for s in d["survivors"] if s["cost"] is not None and np.isfinite(s["cost"])]
    cost, lb, frac = [], [], []
    t0 = time.process_time()
    for s in planned:
        robot = resolve_robot(composition=s["composition"])
        ctx = PlanContext(MotionProblem(robot=robot, scene=scene), cache=cache, seed=int(s["seed"]))
        layers = [ctx.ik(i, None) for i in range(scene.n_poses)]
        v, a = np.asarray(robot.v_max, dtype=float), np.asarray(robot.a_max, dtype=float)
        bounds = [
            layer_lower_bounds(layers[i], layers[i + 1], v, a, ctx.endless, "min-time")
            for i in range(len(layers) - 1)
        ]
        path = shortest_path(bounds).path
        colliding = []
        for k in range(len(bounds)):
            qs, qe = layers[k][path[k]], layers[k + 1][path[k + 1]]
            q_end = np.where(ctx.endless, qs + wrap(qe - qs), qe)
            colliding.append(float(ctx.checker(k).collisions(np.linspace(qs, q_end, args.samples)).mean()))
        cost.append(float(s["cost"]))
        lb.append(float(s["lower_bound"]))
        frac.append(float(np.mean(colliding)))
    c, b, f = np.array(cost), np.array(lb), np.array(frac)
    best = float(c.min())
    within = np.flatnonzero(c <= 1.01 * best)
    print(
        f"{args.summary}: {len(c)} planned survivors, optimum {best:.4f} s, {len(within)} within 1 %; "
        f"colliding fraction of the LB_seq lines: median {np.median(f):.3f}, the optimum's "
        f"{f[int(np.argmin(c))]:.3f} ({time.process_time() - t0:.1f} CPU-s)"
    )
    for alpha in (float(x) for x in args.alphas.split(",")):
        score = b * (1.0 + alpha * f)
        first = min(int(np.sum(score < score[i])) for i in within)
        rho = spearmanr(c, score).correlation
        print(f"  alpha {alpha:<5g} Spearman {rho:.3f}, first design within 1 % at position {first}")


if __name__ == "__main__":
    main()

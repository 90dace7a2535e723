"""Benchmark: motion quality of the planners' presets (issue 20), with CPU time, alternating.

Run:

* ``python bench/bench_motion_quality.py why --scenario palletization:simple --seed 0 --boxes 1
  -c base-ml-mla-l45-mma-r30-ms-msa-ms-vac [--first 8]``: why the paper's greedy construction loses
  time on a plan. For every segment of the paper-preset plan, the first candidates in Euclidean order
  and in the order of their exact bound ``T*`` (lookahead: ``T*`` plus the bound of the rest), each with
  its rank, ``T*``, the bound of the rest, whether its time-optimal trapezoid and its direct path are
  valid, and the two-stage VP-STO duration the paper's connection gets there.
* ``python bench/bench_motion_quality.py compare CASE... --variants paper,best,...``: plans every case
  (``KIND:SEED:BOXES:COMPOSITION``, e.g. ``simple:0:1:base-ml-mla-l45-mma-r30-ms-msa-ms-vac``; ``default``
  is the embedded default plan) with every variant (``PLANNER@KEY=VALUE@...``; a bare ``paper`` / ``best``
  means ``spline@preset=...``), alternating the variants, and prints cost, CPU seconds, LB_seq and
  g/LB-1 per plan, then per variant the mean g/LB-1, the total CPU, and the mean, least and worst
  ratio of its cost to the first variant's (with the reference first, a least ratio below 0.995 means
  a variant beat it by more than 0.5 %).

Every plan gets a fresh plan context without a disk cache. CPU times are ``time.process_time`` of the
planner call plus the CPU of its helper processes (``stats["child_cpu_s"]``: AIT*'s worker; the
machine's load inflates them; compare the variants of one run).
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _problem(kind: str, seed: int, boxes: int | None, composition: str | None):
    from celltool.api import MotionProblem
    from celltool.robot import resolve_robot
    from celltool.scenarios import resolve_scene

    scene = resolve_scene(f"palletization:{kind}", seed=seed, boxes=boxes)
    return MotionProblem(robot=resolve_robot(composition), scene=scene)


def _case(text: str):
    """``KIND:SEED:BOXES:COMPOSITION`` (or ``default``) -> (label, problem, plan seed)."""
    from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS

    if text == "default":
        return "default plan", _problem("complex", 5, None, None), 5
    kind, seed, boxes, comp = (text.split(":") + ["", "", ""])[:4]
    comp = {"6": DEFAULT_COMPOSITION, "5": DEFAULT_COMPOSITION_5AXIS, "": DEFAULT_COMPOSITION}.get(comp, comp)
    return f"{kind} {seed} {boxes}b {comp[:24]}", _problem(kind, int(seed), int(boxes), comp), 0


def _variant(text: str, pm):
    """``PLANNER@KEY=VALUE@...`` -> (planner class, validated options)."""
    from celltool.overrides import planner_options

    if text in ("paper", "best"):
        text = f"spline@preset={text}"
    name, *items = text.split("@")
    cls = pm.get_planner(name)
    return cls, planner_options(cls, items)


def plan(problem, cls, options, seed: int):
    """(result, CPU seconds, LB_seq) of one plan with a fresh context."""
    from celltool.evaluate import child_cpu
    from celltool.planning.bounds import sequence_lower_bound
    from celltool.planning.context import PlanContext

    ctx = PlanContext(problem, cache=None, seed=seed)
    t0 = time.process_time()
    result = cls().plan(problem, options, context=ctx)
    cpu = time.process_time() - t0 + child_cpu(result.stats)  # AIT*'s worker
    return result, cpu, float(sequence_lower_bound(ctx, options))


def compare(args) -> None:
    from celltool.plugins import get_plugin_manager

    pm = get_plugin_manager()
    variants = [(v, *_variant(v, pm)) for v in args.variants.split(",")]
    rows: dict[str, list[tuple[float, float, float]]] = {v: [] for v, _, _ in variants}
    print(f"{'case':<36} {'variant':<44} {'cost s':>9} {'CPU s':>7} {'LB s':>7} {'g/LB-1':>7} tried")
    for text in args.cases:
        label, problem, seed = _case(text)
        for name, cls, options in variants:
            result, cpu, lb = plan(problem, cls, options, seed)
            rows[name].append((float(result.cost), cpu, lb))
            tried = result.stats.get("tried", result.stats.get("ways_evaluated", ""))
            print(
                f"{label:<36} {name:<44} {result.cost:9.4f} {cpu:7.1f} {lb:7.3f} "
                f"{result.cost / lb - 1.0:7.3f} {tried} {result.stats.get('connection', '')}",
                flush=True,
            )
    print()
    first = variants[0][0]
    for name, _, _ in variants:
        c = np.array([r[0] for r in rows[name]])
        lb = np.array([r[2] for r in rows[name]])
        ref = np.array([r[0] for r in rows[first]])
        ok = np.isfinite(c) & np.isfinite(ref)
        worst = float(np.max(c[ok] / ref[ok])) if ok.any() else math.nan
        least = float(np.min(c[ok] / ref[ok])) if ok.any() else math.nan
        print(
            f"{name:<44} mean g/LB-1 {np.mean(c[ok] / lb[ok] - 1.0):.4f}  mean ratio to {first} "
            f"{np.mean(c[ok] / ref[ok]):.4f} (least {least:.4f}, worst {worst:.4f})  "
            f"solved {int(np.isfinite(c).sum())}/{len(c)}  "
            f"CPU {sum(r[1] for r in rows[name]):.1f} s"
        )


def why(args) -> None:
    from celltool_plugins.planner_spline import EDGE_LABEL, SplineOptions, SplinePlanner

    from celltool.motion.bounds import min_time
    from celltool.motion.ways import extend_many
    from celltool.planning.context import PlanContext
    from celltool.planning.greedy import candidate_keys
    from celltool.planning.search import backward_heuristic, layer_lower_bounds

    problem = _problem(args.scenario.split(":")[1], args.seed, args.boxes, args.composition)
    options = SplineOptions(preset="paper")
    ctx = PlanContext(problem, cache=None, seed=args.seed)
    t0 = time.process_time()
    paper = SplinePlanner().plan(problem, options, context=ctx)
    print(
        f"paper preset: cost {paper.cost:.4f} s, segments {np.round(paper.segments, 4).tolist()}, "
        f"tried {paper.stats['tried']}, CPU {time.process_time() - t0:.1f} s"
    )
    robot = problem.robot
    v, a = robot.v_max, robot.a_max
    layers = [ctx.ik(i) for i in range(problem.scene.n_poses)]
    H = backward_heuristic(
        [layer_lower_bounds(layers[i], layers[i + 1], v, a, ctx.endless) for i in range(len(layers) - 1)]
    )
    print(f"LB_seq {float(np.min(H[0])):.4f} s; nodes per pose {[len(q) for q in layers]}")
    waypoints = np.asarray(paper.waypoints) if paper.ok else None
    q = layers[0][int(np.argmin(np.linalg.norm(layers[0], axis=1)))]
    print(
        f"paper start: node {int(np.argmin(np.linalg.norm(layers[0], axis=1)))} with bound of the whole "
        f"motion {H[0][int(np.argmin(np.linalg.norm(layers[0], axis=1)))]:.4f} s (best start {np.min(H[0]):.4f} s)"
    )
    for k in range(problem.scene.n_segments):
        ends, source, _ = extend_many(q, layers[k + 1], robot.q_lower, robot.q_upper)
        tstar = np.asarray(min_time(ends - q, v, a))
        eu, _ = candidate_keys(q, ends, v, a, "euclidean")
        look, _ = candidate_keys(q, ends, v, a, "lookahead", H[k + 1][source])
        print(
            f"\nsegment {k}: {len(ends)} candidates; min T* {tstar.min():.4f} s, min T*+H {look.min():.4f} s"
        )
        print(
            f"  {'order':<10} {'rank':>4} {'|d|':>6} {'T*':>7} {'H':>7} {'bound':>6} {'direct':>7} {'vpsto':>7}"
        )
        for title, keys in (("euclidean", eu), ("min-time", tstar), ("lookahead", look)):
            for rank, j in enumerate(np.argsort(keys, kind="stable")[: args.first]):
                b = ctx.bound_edge(k, q, ends[j])
                d = ctx.direct_edge(k, q, ends[j], options.retime, options.direct_resolution)
                s1 = ctx.vpsto_edge(k, q, ends[j], options.stage1, stage="feasibility", planner=EDGE_LABEL)
                s2 = (
                    ctx.vpsto_edge(
                        k,
                        q,
                        ends[j],
                        options.stage2,
                        stage="optimize",
                        planner=EDGE_LABEL,
                        warm_start=s1.via_points,
                    )
                    if s1.valid
                    else s1
                )
                vp = min(s1.T, s2.T) if s1.valid else math.inf
                print(
                    f"  {title:<10} {rank:4d} {eu[j]:6.3f} {tstar[j]:7.4f} {H[k + 1][source[j]]:7.4f} "
                    f"{'yes' if b.valid else 'no':>6} {d.T:7.4f} {vp:7.4f}",
                    flush=True,
                )
        if waypoints is None:
            break
        q = waypoints[k + 1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    w = sub.add_parser("why", help="candidates of the paper-preset plan, segment by segment")
    w.add_argument("--scenario", default="palletization:simple")
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--boxes", type=int, default=1)
    w.add_argument("-c", "--composition", default="base-ml-mla-l45-mma-r30-ms-msa-ms-vac")
    w.add_argument("--first", type=int, default=6, help="candidates shown per order")
    c = sub.add_parser("compare", help="plan cases with variants, alternating")
    c.add_argument("cases", nargs="+")
    c.add_argument("--variants", default="paper,best")
    args = ap.parse_args()
    {"why": why, "compare": compare}[args.command](args)


if __name__ == "__main__":
    main()

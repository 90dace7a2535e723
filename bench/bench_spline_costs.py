"""Benchmark: the cost distribution and CPU time of ``spline``, reference path vs the default (fast) path.

Run: ``python bench/bench_spline_costs.py [--seeds 2] [--pairs 10] [--boxes 2]``

A fixed set of (scene, composition) pairs (1-2 box palletization scenes, simple and complex, with the
default 6-axis and 5-axis compositions) is planned with ``spline`` at its default settings for several
planner seeds, twice per plan and alternately in this process:

* ``reference``: the numpy checker (``backend="numpy"``) and no failure budget (every candidate is
  tried), i.e. the planner as it was before the compiled checker and the budget;
* ``default``: the compiled checker and the default ``failure_budget``.

Every plan gets a fresh plan context without a disk cache. Printed: per pair the mean cost over the
seeds of both variants and their seed-to-seed standard deviation, the CPU seconds of both and the ratio;
then the mean cost over all plans of both variants, the mean seed-to-seed spread, the mean absolute
difference of paired costs, and the CPU totals. The change is acceptable when the difference of the
means is below the seed-to-seed spread.
"""

from __future__ import annotations

import argparse
import inspect
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

#: (scenario kind, scenario seed, boxes); each with both default compositions: 10 pairs (``--boxes 2``
#: makes them 2-box scenes).
SCENES = [
    ("simple", 1, 1),
    ("simple", 2, 1),
    ("complex", 1, 1),
    ("complex", 2, 1),
    ("complex", 3, 1),
]


def plan(problem, seed: int, *, backend: str, budget: int | None) -> tuple[float, float, int, str]:
    """(cost, CPU seconds, most candidates tried on one segment, status) of one plan."""
    from celltool_plugins.planner_spline import SplineOptions, SplinePlanner

    from celltool.motion import check

    try:  # an earlier source tree (--variant on PYTHONPATH=OLD_TREE)
        from celltool.motion.context import PlanContext
    except ImportError:
        from celltool.planning.context import PlanContext

    old = getattr(check, "DEFAULT_BACKEND", backend)
    check.DEFAULT_BACKEND = backend
    try:
        ctx = PlanContext(problem, cache=None, seed=seed)
        options = (
            SplineOptions()
            if budget is None and "failure_budget" not in SplineOptions.model_fields
            else (SplineOptions(failure_budget=budget))
        )
        t0 = time.process_time()
        if "rng" in inspect.signature(SplinePlanner.plan).parameters:  # an earlier tree
            result = SplinePlanner().plan(problem, options, rng=np.random.default_rng(seed), context=ctx)
        else:
            result = SplinePlanner().plan(problem, options, context=ctx)
        cpu = time.process_time() - t0
    finally:
        check.DEFAULT_BACKEND = old
    tried = max(result.stats.get("tried", [0]) or [0])
    return float(result.cost), cpu, int(tried), result.status.value


def one(pairs, seeds: int, backend: str, budget: int | None) -> None:
    """Plan one variant only; print every cost and the mean (to compare trees run separately)."""
    from celltool.api import MotionProblem
    from celltool.robot import resolve_robot

    costs, cpu = [], 0.0
    for label, scene, comp in pairs:
        problem = MotionProblem(robot=resolve_robot(comp), scene=scene)
        row = []
        for seed in range(seeds):
            cost, t, _, _ = plan(problem, seed, backend=backend, budget=budget)
            row.append(cost)
            cpu += t
        costs += row
        print(f"{label:<26} {comp:<38} " + " ".join(f"{c:.4f}" for c in row), flush=True)
    c = np.array(costs)
    print(
        f"mean cost {c[np.isfinite(c)].mean():.4f} s over {np.isfinite(c).sum()} solved of {len(c)}; CPU {cpu:.1f} s"
    )


def main() -> None:
    from celltool.api import MotionProblem

    try:  # an earlier source tree has no failure budget
        import celltool.motion.graph  # noqa: F401

        DEFAULT_FAILURE_BUDGET = None
    except ImportError:
        from celltool.planning.greedy import DEFAULT_FAILURE_BUDGET
    from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS, resolve_robot
    from celltool.scenarios import resolve_scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="planner seeds per pair")
    ap.add_argument("--pairs", type=int, default=10, help="use the first N pairs")
    ap.add_argument("--boxes", type=int, default=None, help="boxes of every scene (default: as listed)")
    ap.add_argument(
        "--variant",
        choices=["both", "reference", "default"],
        default="both",
        help="plan only one variant (e.g. the reference on an earlier tree: PYTHONPATH=OLD_TREE) and print its costs",
    )
    args = ap.parse_args()
    os.environ.pop("CELLTOOL_CHECKER", None)
    pairs = [
        (
            f"{kind} seed {s} {b} box{'es' if b > 1 else ''}",
            resolve_scene(f"palletization:{kind}", seed=s, boxes=b),
            c,
        )
        for kind, s, b in SCENES
        for c in (DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS)
    ][: args.pairs]
    variants = {"reference": ("numpy", None), "default": ("compiled", DEFAULT_FAILURE_BUDGET)}
    if args.variant != "both":
        one(pairs, args.seeds, *variants[args.variant])
        return
    print(
        f"spline at its default settings; {len(pairs)} pairs x {args.seeds} seeds; reference = numpy checker, "
        f"no failure budget; default = compiled checker, failure_budget {DEFAULT_FAILURE_BUDGET}"
    )
    print(
        f"{'scene':<26} {'composition':<38} {'ref cost':>9} {'sd':>6} {'new cost':>9} {'sd':>6} "
        f"{'ref cpu':>8} {'new cpu':>8} {'ratio':>6} {'tried':>5}"
    )
    costs = {k: [] for k in variants}
    cpus = {k: 0.0 for k in variants}
    spreads: list[float] = []
    diffs: list[float] = []
    for label, scene, comp in pairs:
        problem = MotionProblem(robot=resolve_robot(comp), scene=scene)
        row = {k: [] for k in variants}
        cpu = {k: 0.0 for k in variants}
        most = 0
        for seed in range(args.seeds):
            for name, (backend, budget) in variants.items():  # alternate: both see the same load
                cost, t, tried, _ = plan(problem, seed, backend=backend, budget=budget)
                row[name].append(cost)
                cpu[name] += t
                most = max(most, tried)
            a, b = row["reference"][-1], row["default"][-1]
            diffs.append(
                abs(a - b) if math.isfinite(a) and math.isfinite(b) else (0.0 if a == b else math.inf)
            )
        for name in variants:
            costs[name] += row[name]
            cpus[name] += cpu[name]
        ref, new = np.array(row["reference"]), np.array(row["default"])
        sd = float(np.std(ref, ddof=1)) if len(ref) > 1 else float("nan")
        spreads.append(sd)
        print(
            f"{label:<26} {comp:<38} {ref.mean():9.3f} {sd:6.3f} {new.mean():9.3f} "
            f"{(float(np.std(new, ddof=1)) if len(new) > 1 else float('nan')):6.3f} "
            f"{cpu['reference']:8.1f} {cpu['default']:8.1f} {cpu['reference'] / cpu['default']:5.1f}x {most:5d}",
            flush=True,
        )
    ref, new = np.array(costs["reference"]), np.array(costs["default"])
    finite = np.isfinite(ref) & np.isfinite(new)
    print()
    print(f"plans: {len(ref)}; solved: reference {np.isfinite(ref).sum()}, default {np.isfinite(new).sum()}")
    print(
        f"mean cost over the solved plans: reference {ref[finite].mean():.4f} s, default {new[finite].mean():.4f} s"
    )
    print(f"difference of the means: {abs(ref[finite].mean() - new[finite].mean()):.4f} s")
    print(f"seed-to-seed spread (mean over pairs of the std over seeds): {np.nanmean(spreads):.4f} s")
    print(
        f"mean |paired difference|: {np.mean(diffs):.2e} s; identical costs: {(ref == new).sum()} of {len(ref)}"
    )
    print(
        f"CPU: reference {cpus['reference']:.1f} s, default {cpus['default']:.1f} s, "
        f"ratio {cpus['reference'] / cpus['default']:.2f}x"
    )


if __name__ == "__main__":
    main()

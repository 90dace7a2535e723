"""The AIT* queries of a run, read from its cache: where their CPU went, and reruns of chosen ones.

Two modes, both on a celltool cache directory that an ``ompl10`` run filled (``CELLTOOL_CACHE_DIR`` of
the run, read only):

``scan``: every cached AIT* connection (the ``edge`` namespace entries whose extras hold ``ait_cpu_s``),
with the CPU of its search, what stopped it, and whether its first exact solution was the straight
segment from start to goal (found at iteration 2 or earlier, never improved, the final raw path as long
as the first). Prints the count, the total AIT* CPU, the CPU quantiles and the share of the
straight-line queries::

    python bench/bench_ait_cache.py scan --cache /work/cache-t2

``rerun``: replays one plan with its run's cache (every connection read back, nothing planned) and
captures the AIT* queries whose cached result says they ran into the safety limit or were
straight-line queries; then runs each of them again with this tree's AIT* and compares the path
length, the raw path length and the first solution's length with the cached result, bit for bit.
``--log-cpu S`` also reruns the first captured query in-process without the straight-line stop for S
seconds of CPU and prints AIT*'s counters (iterations, states, nearest-neighbour calls) against its
CPU, which shows how the cost of an iteration grows with the graph::

    python bench/bench_ait_cache.py rerun --cache /work/cache-t2 --scene scene.json \\
        --seed 5139954777223058723 --composition base-mm-mma-mma-r45-msa-s15-msa-ms-vac [--log-cpu 250]

(the scene of an elimination file is its ``/inputs/scene`` dataset; the seed is the row's ``seed``).
Run it with ``PYTHONPATH`` on the tree that made the run when the current one plans differently.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _straight(extra: dict[str, Any]) -> bool:
    first = extra.get("first_iteration")
    return (
        first is not None
        and 0 <= int(first) <= 2
        and extra.get("connection") != "ait-improved"
        and extra.get("raw_cost") == extra.get("first_cost")
        and math.isfinite(float(extra.get("first_cost", math.inf)))
    )


def scan(cache_dir: Path) -> None:
    import diskcache

    store = diskcache.Cache(str(cache_dir))
    rows = []
    for key in store.iterkeys():
        if not str(key).startswith("edge"):
            continue
        try:
            value = store.get(key)
        except Exception:  # noqa: BLE001 - a damaged entry is skipped, as the cache itself does
            continue
        extra = getattr(value, "extra", None) or {}
        if "ait_cpu_s" in extra:
            rows.append((float(extra["ait_cpu_s"]), str(extra.get("stopped_by")), _straight(extra)))
    if not rows:
        print("no AIT* connection in the cache")
        return
    cpu = [r[0] for r in rows]
    straight = [r for r in rows if r[2]]
    stops: dict[str, int] = {}
    for r in rows:
        stops[r[1]] = stops.get(r[1], 0) + 1
    print(f"AIT* connections: {len(rows)}, search CPU {sum(cpu):.0f} s, stopped by {stops}")
    if len(cpu) >= 10:
        print("CPU deciles [s]:", [round(x, 1) for x in statistics.quantiles(cpu, n=10)])
    print(
        f"straight-line queries: {len(straight)}, search CPU {sum(r[0] for r in straight):.0f} s "
        f"({100.0 * sum(r[0] for r in straight) / max(sum(cpu), 1e-12):.1f} %), "
        f"stopped by {sorted({r[1] for r in straight})}"
    )


def _capture(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The plan replayed from the cache; the queries whose cached result qualifies, captured."""
    import os

    os.environ["CELLTOOL_CACHE_DIR"] = str(args.cache)
    from celltool.motion import aitstar
    from celltool.planning import context

    captured: list[dict[str, Any]] = []

    class Captured(Exception):
        pass

    real = aitstar.plan_path

    def capture(qs: Any, qe: Any, checker: Any, options: Any, seed: Any) -> Any:
        captured.append(
            {"qs": np.array(qs), "qe": np.array(qe), "checker": checker, "options": options, "seed": seed}
        )
        raise Captured

    original = context.PlanContext._cached

    def cached(self: Any, namespace: str, key: Any, compute: Any, memo: Any, digest: Any = None) -> Any:
        value = original(self, namespace, key, compute, memo, digest)
        extra = getattr(value, "extra", None) or {}
        if "ait_cpu_s" in extra and (extra.get("stopped_by") == "safety-time-limit" or _straight(extra)):
            aitstar.plan_path = capture
            try:
                compute()  # the connection's own code, up to its AIT* call: the exact query
            except Captured:
                captured[-1]["cached"] = dict(extra)
            finally:
                aitstar.plan_path = real
        return value

    context.PlanContext._cached = cached
    from celltool.cli.main import main

    argv = sys.argv
    sys.argv = ["celltool", "plan", "--scene", str(args.scene), "--seed", str(args.seed),
                "--composition", args.composition, "--planner", "ompl10", "--json"]  # fmt: skip
    try:
        main()
    except SystemExit:
        pass
    finally:
        sys.argv = argv
        context.PlanContext._cached = original
    return captured


def rerun(args: argparse.Namespace) -> None:
    from celltool.motion import aitstar

    queries = _capture(args)
    print(f"\ncaptured {len(queries)} AIT* queries", file=sys.stderr)
    for i, q in enumerate(queries):
        c0 = time.process_time()
        found = aitstar.plan_path(q["qs"], q["qe"], q["checker"], q["options"], q["seed"])
        cached = q["cached"]
        same = all(getattr(found, k) == cached[k] for k in ("cost", "raw_cost", "first_cost"))
        print(
            f"query {i}: cached {cached['stopped_by']} after {cached['iterations']} iterations, "
            f"{cached['ait_cpu_s']:.1f} CPU-s; now {found.stopped_by} after {found.iterations} iterations, "
            f"{found.cpu_s:.2f} CPU-s (with the worker {time.process_time() - c0:.2f}); path of "
            f"{len(found.path)} states, length {found.cost!r}; same lengths as cached: {same}; "
            f"straight segment length {float(np.linalg.norm(q['qe'] - q['qs']))!r}"
        )
    if args.log_cpu and queries:
        _log(queries[0], args.log_cpu)


def _log(q: dict[str, Any], cpu_cap: float) -> None:
    """Query ``q`` in-process without the straight-line stop, AIT*'s counters every 2 CPU-s."""
    from celltool.motion import aitstar

    if not hasattr(aitstar, "setup_query"):
        raise SystemExit("--log-cpu needs a tree whose celltool.motion.aitstar has setup_query (this one's)")
    ob, pdef, planner, _keep = aitstar.setup_query(q["qs"], q["qe"], q["checker"], q["options"], q["seed"])
    progress = planner.getPlannerProgressProperties()
    c0 = time.process_time()
    last = [c0]
    rows: list[dict[str, Any]] = []

    def snap() -> None:
        row = {"cpu_s": round(time.process_time() - c0, 1)}
        for name in (
            "iterations INTEGER",
            "state collision checks INTEGER",
            "nearest neighbour calls INTEGER",
        ):
            row[name.rsplit(" ", 1)[0]] = int(progress[name]())
        row["states of the solution"] = (
            pdef.getSolutionPath().getStateCount() if pdef.hasExactSolution() else 0
        )
        rows.append(row)

    def done() -> bool:
        now = time.process_time()
        if now - last[0] >= 2.0:
            last[0] = now
            snap()
        return now - c0 >= cpu_cap

    planner.solve(ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(done)))
    snap()
    for row in rows[:: max(1, len(rows) // 12)] + [rows[-1]]:
        print(json.dumps(row))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("scan")
    s.add_argument("--cache", type=Path, required=True)
    r = sub.add_parser("rerun")
    r.add_argument("--cache", type=Path, required=True)
    r.add_argument("--scene", type=Path, required=True)
    r.add_argument("--seed", type=int, required=True)
    r.add_argument("--composition", required=True)
    r.add_argument("--log-cpu", type=float, default=0.0)
    args = ap.parse_args()
    scan(args.cache) if args.mode == "scan" else rerun(args)


if __name__ == "__main__":
    main()

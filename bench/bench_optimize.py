"""Sampling optimizers against the exact optimum of an exhaustively eliminated subspace.

    python bench/bench_optimize.py --exact exh.h5 [--seeds 10] [--budget-share 0.5]

``exh.h5`` is an ``eliminate --exhaustive`` result file (every survivor planned: the exact optimum of its
subspace for its planner settings and seed). Without the file, the script makes it first with::

    celltool eliminate --scenario palletization:simple --seed 0 --boxes 2 --range A:B --exhaustive \
        --top 10 -o max_nodes=3 -o stage1.n_eval=30 -o stage1.pop_size=12 -o stage1.max_iter=15 \
        -o stage2.n_eval=30 -o stage2.pop_size=12 -o stage2.max_iter=20 --out exh.h5

where ``A:B`` are the 10,304 compositions (>= 4 motors) that start like the default arm
(``base-ml-mla-l45-...``): a whole prefix subtree, so both optimizers search it without leaving it.

Each optimizer (``evolution``, ``tpe``) then runs over 10 seeds of its own generator (``rng``
``derive_rng(s, "optimize", name)``, s = 0..9) with the plan seeds of the elimination's seed (the
contract's ``context.seed``), so every composition's plan is the elimination's, cost for cost. The runs
are replayed from the file: the executor the optimizer gets answers each screening job and each plan
with the row the elimination recorded (stage, reason, LB_seq, plan seed, cost, and the CPU time the
elimination spent on it). The search itself (:func:`celltool.optimize.run_search` and the proposers) runs
unchanged, so its proposals, plans and results are those of a live run (``--check`` runs one seed live
and compares), and its CPU time is the elimination's measured CPU for the same work plus the search's own
(the proposers, measured here).

Printed per optimizer: the median (and range) over the seeds of the plans and CPU time needed to reach
the optimum and to come within 1 % of it (a seed that does not within its budget counts as "not
reached"), beside the elimination's (all its plans, its whole CPU time, and the plans it needed in its
own lower-bound order). The budget is ``--budget-share`` of the elimination's plans, with at most ``--max-proposals`` proposals (400: a quarter
of the subtree).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

CHEAP = [
    "max_nodes=3",
    "stage1.n_eval=30",
    "stage1.pop_size=12",
    "stage1.max_iter=15",
    "stage2.n_eval=30",
    "stage2.pop_size=12",
    "stage2.max_iter=20",
]


def make_exact(path: Path, boxes: int, k: int) -> None:
    from celltool.robot import DEFAULT_COMPOSITION, DesignSpace

    lo, hi = DesignSpace(min_motors=4).prefix_range(DEFAULT_COMPOSITION, k)
    cmd = [
        "celltool",
        "eliminate",
        "--scenario",
        "palletization:simple",
        "--seed",
        "0",
        "--boxes",
        str(boxes),
    ]
    cmd += ["--range", f"{lo}:{hi}", "--exhaustive", "--top", "10", "--out", str(path), "--json"]
    for o in CHEAP:
        cmd += ["-o", o]
    print("making the exact optimum:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


class Oracle:
    """Every composition of an exhaustive elimination file: its screening and its plan, as recorded."""

    def __init__(self, path: Path, rank_range: tuple[int, int] | None = None) -> None:
        from celltool.elimination.store import read_elimination

        ef = read_elimination(path)
        self.file = ef
        #: the ranks searched: the file's range, or ``rank_range`` inside it (a sub-range of an exhaustive
        #: elimination is an exhaustive elimination of that sub-range: screening is per composition)
        lo, hi = ef.space["range"]
        self.range = (int(lo), int(hi)) if rank_range is None else rank_range
        if not lo <= self.range[0] < self.range[1] <= hi:
            raise SystemExit(f"--range {self.range[0]}:{self.range[1]} is not inside the file's {lo}:{hi}")
        ev = ef.evaluated
        chain = ef.elimination["chain"]
        self.n_crit = len(chain) - 2
        import h5py

        with h5py.File(path, "r") as f:
            sv = {k: f["elimination/survivors"][k][...] for k in ("rank", "cpu_s")}
        screen_cpu = dict(zip(sv["rank"].tolist(), sv["cpu_s"].tolist(), strict=True))
        self.rows: dict[int, dict[str, Any]] = {}
        for i in range(len(ev["rank"])):
            r = int(ev["rank"][i])
            if not self.range[0] <= r < self.range[1]:
                continue
            stage = int(ev["stage"][i])
            planned = stage == self.n_crit + 1
            s_cpu = screen_cpu.get(r, float(ev["cpu_s"][i]))
            self.rows[r] = {
                "composition": str(ev["composition"][i]),
                "n_motors": int(ev["n_motors"][i]),
                "stage": min(stage, self.n_crit),
                "reason": "" if planned else str(ev["reason"][i]),
                "lower_bound": float(ev["lower_bound"][i]),
                "seed": int(ev["seed"][i]),
                "screen_cpu": s_cpu,
                "cost": float(ev["cost"][i]),
                "plan_cpu": float(ev["cpu_s"][i]) - s_cpu if planned else math.nan,
            }
        self.by_text = {v["composition"]: r for r, v in self.rows.items()}
        planned = [v for v in self.rows.values() if not math.isnan(v["plan_cpu"])]
        self.n_plans = len(planned)
        self.optimum = min(v["cost"] for v in planned)
        in_range = (ev["rank"] >= self.range[0]) & (ev["rank"] < self.range[1])
        self.cpu = float(np.sum(ev["cpu_s"][in_range]))
        # the elimination's own anytime figure: plans in ascending (LB_seq, rank), as its waves go
        order = sorted(
            (r for r, v in self.rows.items() if not math.isnan(v["plan_cpu"])),
            key=lambda r: (self.rows[r]["lower_bound"], r),
        )
        costs = np.array([self.rows[r]["cost"] for r in order])
        best = np.minimum.accumulate(costs)
        self.lb_order_reach = int(np.argmax(best <= self.optimum)) + 1
        self.lb_order_1pct = int(np.argmax(best <= self.optimum * 1.01)) + 1


class ReplayExecutor:
    """An executor that answers screening jobs and plans from an :class:`Oracle` (in job order)."""

    def __init__(self, oracle: Oracle) -> None:
        self.oracle = oracle
        self.live = 0  # plans made live (survivors the elimination did not plan)

    def imap(self, fn: Any, jobs: Any, window: int | None = None) -> Any:
        from celltool.elimination.chain import ScreenJob, ScreenResult
        from celltool.evaluate import Outcome

        for i, job in enumerate(jobs):
            if isinstance(job, ScreenJob):
                rows = [self.oracle.rows[int(r)] for r in job.ranks]
                n_crit = self.oracle.n_crit
                yield (
                    i,
                    ScreenResult(
                        block=job.block,
                        rank=np.array(job.ranks, dtype=np.int64),
                        composition=[v["composition"] for v in rows],
                        n_motors=np.array([v["n_motors"] for v in rows], dtype=np.int8),
                        stage=np.array([v["stage"] for v in rows], dtype=np.int16),
                        reason=[v["reason"] for v in rows],
                        cpu_s=np.array([v["screen_cpu"] for v in rows]),
                        lower_bound=np.array(
                            [v["lower_bound"] if v["stage"] == n_crit else math.nan for v in rows]
                        ),
                        seed=np.array(
                            [v["seed"] if v["stage"] == n_crit else -1 for v in rows], dtype=np.int64
                        ),
                        stage_cpu=[0.0] * n_crit,
                        bound_cpu=0.0,
                    ),
                )
            else:
                v = self.oracle.rows[self.oracle.by_text[job.robot.composition]]
                assert job.seed == v["seed"], "the plan seed differs from the elimination's"
                if math.isnan(v["plan_cpu"]):
                    # a survivor a full (not --exhaustive) elimination left unplanned (its bound could
                    # not beat its best): no recorded cost, so it is planned live, here
                    self.live += 1
                    yield i, fn(job)
                    continue
                ok = math.isfinite(v["cost"])
                yield (
                    i,
                    Outcome(
                        status="ok" if ok else "no solution",
                        cost=v["cost"],
                        cpu_s=v["plan_cpu"],
                        seed=job.seed,
                        tag=job.tag,
                    ),
                )

    def map(self, fn: Any, jobs: Any) -> list[Any]:
        return [r for _, r in self.imap(fn, jobs)]

    def close(self) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {"engine": "replay", "workers": 1}


def run_one(
    name: str,
    seed: int,
    oracle: Oracle,
    budget: int,
    max_proposals: int,
    executor: Any = None,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One optimizer run; the plans and CPU time to the optimum and to within 1 % of it."""
    from celltool.api import parse_options
    from celltool.evaluate import CacheSpec, evaluate
    from celltool.hashing import derive_rng
    from celltool.optimize import OptimizerContext
    from celltool.overrides import planner_options
    from celltool.plugins import get_plugin_manager
    from celltool.robot import DesignSpace
    from celltool.scene import Scene

    ef = oracle.file
    pm = get_plugin_manager()
    el = ef.elimination
    planner = str(el["planner"])
    pcls = pm.get_planner(planner)
    overrides = el.get("planner_overrides") or {}
    items = [f"{k}={v}" for k, v in _flatten(overrides)]
    sp = ef.space
    space = DesignSpace(
        max_modules=sp["max_modules"], max_motors=sp["max_motors"], min_motors=sp["min_motors"]
    )
    cls = pm.get_optimizer(name)
    opts = parse_options(
        cls.Options,
        {
            "budget": budget,
            "max_proposals": max_proposals,
            "range": oracle.range,
            "keep_plans": False,
            "top": 1,
            **(options or {}),
        },
        component=name,
    )
    context = OptimizerContext(
        seed=int(el["seed"]),
        planner=planner,
        planner_version=pcls.version,
        planner_options=planner_options(pcls, items),
        cache=None if executor is not None else CacheSpec(enabled=False),
        pm=pm,
    )
    ex = executor if executor is not None else ReplayExecutor(oracle)
    t0 = time.process_time()
    res = cls().optimize(
        space,
        Scene.from_dict(ef.scene),
        evaluate,
        opts,
        executor=ex,
        rng=derive_rng(seed, "optimize", name),
        context=context,
    )
    own_cpu = time.process_time() - t0
    out = {"best": res.best.cost if res.best else math.inf, "proposals": res.counts["evaluated"]}
    plans, cpu, best = 0, 0.0, math.inf
    for t in res.history:
        cpu += t.cpu_s
        plans += int(t.planned)
        if t.passed:
            best = min(best, t.cost)
        for key, level in (("opt", 1.0 + 1e-9), ("1pct", 1.01)):
            if key not in out and best <= oracle.optimum * level:
                out[key] = (plans, cpu)
    out["search_cpu"] = own_cpu
    out["live_plans"] = getattr(ex, "live", 0)
    out["history"] = [(t.rank, t.planned, t.cost) for t in res.history]
    return out


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _flatten(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out


def _median(xs: list[float]) -> str:
    if not xs:
        return "-"
    return f"{np.median(xs):.4g} ({min(xs):.4g}-{max(xs):.4g})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--exact", type=Path, default=Path("exh.h5"), help="an eliminate --exhaustive file")
    ap.add_argument("--boxes", type=int, default=2, help="boxes of the scene, when the file is made")
    ap.add_argument("--prefix", type=int, default=4, help="modules of the default arm fixing the subtree")
    ap.add_argument(
        "--range", default=None, help="A:B: search only these ranks of the file's (default: all of them)"
    )
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed+seeds-1")
    ap.add_argument(
        "--budget-share", type=float, default=0.25, help="budget: this share of the elimination's plans"
    )
    ap.add_argument("--max-proposals", type=int, default=400, help="proposals per run at most")
    ap.add_argument(
        "--optimizers",
        default="evolution,tpe",
        help="comma-separated NAME[@KEY=VALUE]... (options of the optimizer, e.g. evolution@plan_order=bound)",
    )
    ap.add_argument("--check", action="store_true", help="also run seed 0 of each optimizer live and compare")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON")
    args = ap.parse_args()
    os.environ.setdefault("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD", "1")
    if not args.exact.exists():
        make_exact(args.exact, args.boxes, args.prefix)
    rank_range = None if args.range is None else tuple(int(x) for x in args.range.split(":"))
    oracle = Oracle(args.exact, rank_range)
    budget = max(1, math.ceil(args.budget_share * oracle.n_plans))
    target = 0.10 * oracle.n_plans
    print(
        f"subspace: {len(oracle.rows)} compositions (ranks {oracle.range[0]}:{oracle.range[1]}), "
        f"{oracle.n_plans} plans in the exhaustive elimination, exact optimum {oracle.optimum:.4f} s"
    )
    print(
        f"elimination: {oracle.n_plans} plans, {oracle.cpu:.1f} s CPU; in its LB_seq order the optimum after "
        f"{oracle.lb_order_reach} plans, within 1 % after {oracle.lb_order_1pct}"
    )
    print(
        f"budget {budget} plans and {args.max_proposals} proposals per run; target: within 1 % with <= {target:.1f} plans (10 %), median"
    )
    report: dict[str, Any] = {
        "optimum": oracle.optimum,
        "elimination": {
            "plans": oracle.n_plans,
            "cpu_s": oracle.cpu,
            "lb_order_reach": oracle.lb_order_reach,
            "lb_order_1pct": oracle.lb_order_1pct,
        },
        "budget": budget,
        "optimizers": {},
    }
    from celltool.study import parse_variant  # the syntax of metrics --variants: NAME[@KEY=VALUE]...

    for label in args.optimizers.split(","):
        variant = parse_variant(label)
        optimizer, name = variant.planner, variant.name
        options = dict(item.split("=", 1) for item in variant.overrides)
        t0 = time.perf_counter()
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        runs = [run_one(optimizer, s, oracle, budget, args.max_proposals, options=options) for s in seeds]
        rows = {}
        for key in ("opt", "1pct"):
            got = [r[key] for r in runs if key in r]
            plans = [p for p, _ in got]
            # a seed that never reached it counts as the whole budget (its median is then a bound)
            plans_all = sorted(plans + [math.inf] * (len(runs) - len(got)))
            med = (
                plans_all[len(plans_all) // 2]
                if len(plans_all) % 2
                else 0.5 * sum(plans_all[len(plans_all) // 2 - 1 : len(plans_all) // 2 + 1])
            )
            rows[key] = {
                "reached": len(got),
                "plans_median": med,
                "plans": plans,
                "cpu_s": [c for _, c in got],
            }
        print(f"{name}: {args.seeds} runs in {time.perf_counter() - t0:.0f} s", flush=True)
        search_cpu = [r["search_cpu"] for r in runs]
        live = sum(r["live_plans"] for r in runs)
        if live:
            print(f"{name}: {live} live plans (survivors the elimination file does not hold a plan of)")
        proposals = [r["proposals"] for r in runs]
        bests = [r["best"] for r in runs]
        print(
            f"{name}: best found per seed {', '.join(f'{b:.4f}' for b in bests)} s "
            f"({', '.join(f'{100 * (b / oracle.optimum - 1):+.1f} %' for b in bests)} from the optimum)"
        )
        print(
            f"{name}: optimum reached by {rows['opt']['reached']}/{len(runs)} seeds, plans {_median(rows['opt']['plans'])}, "
            f"CPU {_median(rows['opt']['cpu_s'])} s; within 1 %: {rows['1pct']['reached']}/{len(runs)}, plans "
            f"{_median(rows['1pct']['plans'])} (median over all seeds {rows['1pct']['plans_median']}), CPU "
            f"{_median(rows['1pct']['cpu_s'])} s; proposals {_median(proposals)}, search's own CPU {_median(search_cpu)} s"
        )
        report["optimizers"][name] = {
            **rows,
            "search_cpu_s": search_cpu,
            "proposals": proposals,
            "best": bests,
        }
        if args.check:
            from celltool.evaluate import init_worker
            from celltool.parallel import make_executor

            ex = make_executor(1, None, None, initializer=init_worker)
            try:
                live = run_one(optimizer, 0, oracle, min(budget, 6), 60, executor=ex, options=options)
            finally:
                ex.close()
            replay = run_one(optimizer, 0, oracle, min(budget, 6), 60, options=options)
            same = [(a[0], a[1]) for a in live["history"]] == [(a[0], a[1]) for a in replay["history"]]
            costs = all(
                (math.isnan(a[2]) and math.isnan(b[2])) or a[2] == b[2]
                for a, b in zip(live["history"], replay["history"], strict=True)
            )
            print(
                f"{name}: live seed 0 (budget {min(budget, 6)}) equals the replay: proposals {same}, costs {costs}"
            )
    if args.json:
        args.json.write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    sys.exit(main())

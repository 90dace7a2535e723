"""The hierarchical elimination: screening (criteria), branch and bound, planning, top K, consistency.

:func:`eliminate` is the body of the ``hierarchical-elimination`` optimizer (see docs/elimination.md).

1. **Screening.** The part of the design space asked for (a rank range, or a uniform sample of ranks) is
   cut into blocks of consecutive ranks; each block is one executor job (:func:`screen_block`): the
   module-data criteria vectorised over the block, the model criteria one composition at a time, and the
   exact sequence lower bound LB_seq of each survivor. Blocks complete in any order; they are committed
   to the result file in block order, so the file and the funnel do not depend on the worker count.
2. **Branch and bound.** The survivors are planned in ascending order of (LB_seq, rank), in waves of a
   fixed size (``batch``, independent of the worker count). Before a wave is formed, a survivor whose
   lower bound exceeds the k-th best cost found so far by more than ``BOUND_SLACK`` is pruned: its cost is
   at least its bound, so it cannot enter the top k. Because the waves' results, not their completion
   order, decide every pruning, the set of planned compositions is deterministic too; ``exhaustive``
   plans every survivor.
3. **Top K and consistency.** The K best are planned again with their trajectories (served from the
   cache when it is on; the plan is deterministic in its seed either way), and the N best are re-planned
   M times with seeds ``plan_seed(user seed, scene key, composition, planner, "repeat", r)``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from celltool.elimination.chain import ScreenJob, ScreenResult, screen_block
from celltool.elimination.store import PHASE_BLOCK, PHASE_PRUNED, PHASE_WAVE, Committed
from celltool.optimize import Entry, FunnelStage, OptimizationResult, OptimizerContext

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from celltool.evaluate import EvalJob, Outcome
    from celltool.parallel.base import Executor
    from celltool.robot.space import DesignSpace
    from celltool.scene import Scene

#: [s] a survivor is pruned only when LB_seq exceeds the k-th best cost by more than this (float safety)
BOUND_SLACK = 1e-6


@dataclass(frozen=True)
class Survivor:
    rank: int
    composition: str
    n_motors: int
    lower_bound: float
    cpu_s: float
    seed: int

    @property
    def order(self) -> tuple[float, int]:
        lb = self.lower_bound
        return (-math.inf if math.isnan(lb) else lb, self.rank)


def sample_ranks(total: int, n: int, rng: np.random.Generator) -> list[int]:
    """``n`` distinct ranks drawn uniformly from ``[0, total)``, sorted."""
    if not 0 <= n <= total:
        from celltool.errors import UsageError

        raise UsageError(f"cannot sample {n} compositions from a space of {total}")
    seen: set[int] = set()
    while len(seen) < n:
        for i in rng.integers(0, total, size=n - len(seen)).tolist():
            seen.add(int(i))
            if len(seen) == n:
                break
    return sorted(seen)


def stage_names(chain: list[str], planner: str) -> list[str]:
    """The funnel's stages: the criteria, then ``bound``, then ``plan:<planner>``."""
    return [*chain, "bound", f"plan:{planner}"]


def _rows(n: int) -> dict[str, Any]:
    return {
        "rank": np.zeros(n, dtype=np.int64),
        "composition": [""] * n,
        "n_motors": np.zeros(n, dtype=np.int8),
        "stage": np.zeros(n, dtype=np.int16),
        "passed": np.zeros(n, dtype=bool),
        "pruned": np.zeros(n, dtype=bool),
        "reason": [""] * n,
        "lower_bound": np.full(n, math.nan),
        "cost": np.full(n, math.nan),
        "cpu_s": np.zeros(n),
        "seed": np.full(n, -1, dtype=np.int64),
    }


def _block_rows(res: ScreenResult) -> tuple[dict[str, Any], dict[str, Any]]:
    """Rows of a block's rejected compositions, and its survivors."""
    surv = res.stage == len(res.stage_cpu)
    rej = np.flatnonzero(~surv)
    rows = _rows(len(rej))
    rows["rank"][:] = res.rank[rej]
    rows["composition"] = [res.composition[i] for i in rej]
    rows["n_motors"][:] = res.n_motors[rej]
    rows["stage"][:] = res.stage[rej]
    rows["reason"] = [res.reason[i] for i in rej]
    rows["cpu_s"][:] = res.cpu_s[rej]
    s = np.flatnonzero(surv)
    survivors = {
        "rank": res.rank[s],
        "composition": [res.composition[i] for i in s],
        "n_motors": res.n_motors[s],
        "lower_bound": res.lower_bound[s],
        "cpu_s": res.cpu_s[s],
        "seed": res.seed[s],
    }
    return rows, survivors


def eliminate(
    space: DesignSpace,
    scene: Scene,
    evaluate: Callable[[EvalJob], Outcome],
    options: Any,
    *,
    executor: Executor,
    rng: np.random.Generator,
    context: OptimizerContext,
) -> OptimizationResult:
    """Run the hierarchical elimination (see the module docstring); ``options`` are the optimizer's."""
    from celltool.elimination.registry import criterion_class
    from celltool.evaluate import EvalJob, RobotSpec, plan_seed

    chain_names = list(options.criteria)
    for name in chain_names:
        criterion_class(name, context.pm)  # unknown names fail before any work
    chain = tuple((name, dict(options.criterion_options.get(name, {}))) for name in chain_names)
    n_crit = len(chain)
    names = stage_names(chain_names, context.planner)
    bound_stage, plan_stage = n_crit, n_crit + 1
    total = space.count()
    if options.sample is not None:
        ranks = sample_ranks(total, int(options.sample), rng)
        lo, hi = 0, total
    else:
        lo, hi = options.range if options.range is not None else (0, total)
        if not (0 <= lo < hi <= total):
            from celltool.errors import UsageError

            raise UsageError(f"--range {lo}:{hi} is outside the design space [0, {total})")
        ranks = []
    n_items = len(ranks) if options.sample is not None else hi - lo
    block = int(options.block)
    n_blocks = (n_items + block - 1) // block
    scene_dict = scene.to_dict()
    planner_opts = context.planner_options.model_dump(mode="python")
    cache = context.cache
    cache_dict = None
    if cache is not None:
        cache_dict = {"directory": cache.directory, "enabled": cache.enabled, "refresh": cache.refresh}
    space_dict = {
        "library": context.library,
        "max_modules": space.max_modules,
        "max_motors": space.max_motors,
        "min_motors": space.min_motors,
    }
    done: Committed = context.resume if context.resume is not None else Committed()
    sink = context.sink

    def job(b: int) -> ScreenJob:
        if options.sample is not None:  # block b of the sampled ranks
            part, explicit = tuple(ranks[b * block : (b + 1) * block]), True
        else:  # block b of the rank range, as (first, end)
            a = lo + b * block
            part, explicit = (a, min(a + block, hi)), False
        return ScreenJob(
            b,
            part,
            explicit,
            space_dict,
            scene_dict,
            chain,
            context.planner,
            planner_opts,
            context.seed,
            cache_dict,
        )

    # ------------------------------------------------------------------ 1. screening
    stage_cpu = np.zeros(n_crit + 1)  # per criterion, then the lower bound
    if done.stage_cpu is not None and done.stage_cpu.size:
        stage_cpu += done.stage_cpu.sum(axis=0)
    reached = np.zeros(n_crit + 1, dtype=np.int64)  # compositions that reached each criterion / survived
    n_surv = len(done.survivors.get("rank", []))
    if done.rows and len(done.rows.get("rank", [])):
        st = done.rows["stage"][done.rows["stage"] < n_crit]
        for k in range(n_crit + 1):
            reached[k] += int(np.count_nonzero(st >= k))
    reached += n_surv
    seen = int(sum(min(block, n_items - b * block) for b in done.blocks))
    todo = [b for b in range(n_blocks) if b not in done.blocks]
    t_start = time.perf_counter()

    def screen_event() -> dict[str, Any]:
        return {
            "phase": "screen",
            "seen": seen,
            "total": n_items,
            "reached": reached.tolist(),
            "stages": names,
            "elapsed": time.perf_counter() - t_start,
        }

    context.emit(screen_event())
    pending: dict[int, ScreenResult] = {}
    order = iter(todo)
    pos = 0
    new_survivors: list[Survivor] = []

    def jobs() -> Iterator[ScreenJob]:
        for b in order:
            yield job(b)

    for _, res in executor.imap(screen_block, jobs(), window=options.window or None):
        pending[res.block] = res
        while pos < len(todo) and todo[pos] in pending:
            r = pending.pop(todo[pos])
            pos += 1
            rows, surv = _block_rows(r)
            cpu_row = [*r.stage_cpu, r.bound_cpu]
            if sink is not None:
                sink.commit(PHASE_BLOCK, r.block, rows=rows, survivors=surv, stage_cpu=cpu_row)
            stage_cpu += np.asarray(cpu_row)
            for k in range(n_crit + 1):
                reached[k] += int(np.count_nonzero(r.stage >= k))
            for i in range(len(surv["rank"])):
                new_survivors.append(
                    Survivor(
                        int(surv["rank"][i]),
                        surv["composition"][i],
                        int(surv["n_motors"][i]),
                        float(surv["lower_bound"][i]),
                        float(surv["cpu_s"][i]),
                        int(surv["seed"][i]),
                    )
                )
            seen += len(r.rank)
            context.emit(screen_event())

    context.emit({**screen_event(), "final": True})

    # ------------------------------------------------------------------ 2. branch and bound
    survivors = [
        Survivor(
            int(done.survivors["rank"][i]),
            str(done.survivors["composition"][i]),
            int(done.survivors["n_motors"][i]),
            float(done.survivors["lower_bound"][i]),
            float(done.survivors["cpu_s"][i]),
            int(done.survivors["seed"][i]),
        )
        for i in range(n_surv)
    ] + new_survivors
    survivors.sort(key=lambda s: s.order)
    planned: dict[int, dict[str, Any]] = {}
    if done.rows and len(done.rows.get("rank", [])):
        m = done.rows["stage"] == plan_stage
        for j in np.flatnonzero(m).tolist():
            planned[int(done.rows["rank"][j])] = {
                "cost": float(done.rows["cost"][j]),
                "reason": "",
                "cpu_s": float(done.rows["cpu_s"][j]),
            }
    n_resumed_plans = len(planned)
    top_k = int(options.top)
    results: list[tuple[float, int]] = sorted(
        (v["cost"], r) for r, v in planned.items() if math.isfinite(v["cost"])
    )

    def kth() -> float:
        finite = [c for c, _ in results]
        return finite[top_k - 1] if len(finite) >= top_k else math.inf

    library = context.library

    def eval_job(s: Survivor, seed: int, keep: bool, tag: Any) -> EvalJob:
        return EvalJob(
            robot=RobotSpec(composition=s.composition, modules=library),
            scene=scene_dict,
            planner=context.planner,
            options=context.planner_options,
            seed=int(seed),
            cache=cache,
            keep_trajectory=keep,
            lower_bound=False,
            tag=tag,
        )

    pruned: list[Survivor] = []
    queue = list(survivors)
    wave = 0
    n_planned = len(planned)
    context.emit(
        {
            "phase": "plan",
            "planned": n_planned,
            "survivors": len(survivors),
            "pruned": 0,
            "best": results[0][0] if results else math.inf,
            "elapsed": time.perf_counter() - t_start,
        }
    )
    while queue:
        bound = math.inf if options.exhaustive else kth()
        keep_q: list[Survivor] = []
        batch: list[Survivor] = []
        for s in queue:
            if (
                not options.exhaustive
                and not math.isnan(s.lower_bound)
                and s.lower_bound - BOUND_SLACK > bound
            ):
                pruned.append(s)
            elif len(batch) < int(options.batch):
                batch.append(s)
            else:
                keep_q.append(s)
        queue = keep_q
        if not batch:
            break
        fresh = [s for s in batch if s.rank not in planned]
        if fresh:
            outcomes: dict[int, Outcome] = {}
            for _, out in executor.imap(evaluate, [eval_job(s, s.seed, False, s.rank) for s in fresh]):
                outcomes[int(out.tag)] = out
            rows = _rows(len(fresh))
            for i, s in enumerate(fresh):
                out = outcomes[s.rank]
                ok = out.status == "ok" and math.isfinite(out.cost)
                reason = "" if ok else (out.message or out.status)
                if out.status == "error":
                    reason = f"error: {out.message}"
                rows["rank"][i] = s.rank
                rows["composition"][i] = s.composition
                rows["n_motors"][i] = s.n_motors
                rows["stage"][i] = plan_stage
                rows["passed"][i] = ok
                rows["reason"][i] = reason
                rows["lower_bound"][i] = s.lower_bound
                rows["cost"][i] = out.cost if ok else math.inf
                rows["cpu_s"][i] = s.cpu_s + out.cpu_s
                rows["seed"][i] = s.seed
                planned[s.rank] = {
                    "cost": float(rows["cost"][i]),
                    "reason": reason,
                    "cpu_s": float(rows["cpu_s"][i]),
                }
            if sink is not None:
                sink.commit(PHASE_WAVE, wave, rows=rows)
        for s in batch:
            c = planned[s.rank]["cost"]
            if math.isfinite(c):
                results.append((c, s.rank))
        results.sort()
        wave += 1
        context.emit(
            {
                "phase": "plan",
                "planned": len(planned),
                "survivors": len(survivors),
                "pruned": len(pruned),
                "best": results[0][0] if results else math.inf,
                "elapsed": time.perf_counter() - t_start,
            }
        )
    if not done.pruned_written:
        rows = _rows(len(pruned))
        for i, s in enumerate(pruned):
            rows["rank"][i] = s.rank
            rows["composition"][i] = s.composition
            rows["n_motors"][i] = s.n_motors
            rows["stage"][i] = bound_stage
            rows["pruned"][i] = True
            rows["reason"][i] = f"lower bound {s.lower_bound:.4f} s exceeds the {top_k}-th best cost"
            rows["lower_bound"][i] = s.lower_bound
            rows["cpu_s"][i] = s.cpu_s
        if sink is not None:
            sink.commit(PHASE_PRUNED, 0, rows=rows)

    # ------------------------------------------------------------------ 3. top K, consistency, funnel
    by_rank = {s.rank: s for s in survivors}
    top_pairs = sorted(results)[:top_k]
    top = [
        Entry(r, by_rank[r].composition, c, by_rank[r].lower_bound, by_rank[r].seed, by_rank[r].n_motors)
        for c, r in top_pairs
    ]
    if top and options.keep_plans:
        recs: dict[int, Any] = {}
        for _, out in executor.imap(evaluate, [eval_job(by_rank[e.rank], e.seed, True, e.rank) for e in top]):
            recs[int(out.tag)] = out
        for i, e in enumerate(top):
            out = recs[e.rank]
            rec = out.record
            if rec is not None:
                rec.stats = {
                    **dict(rec.stats or {}),
                    "elimination": {
                        "top_rank": i + 1,
                        "composition": e.composition,
                        "rank": e.rank,
                        "lower_bound": e.lower_bound,
                    },
                }
            e.record = rec
    consistency: list[dict[str, Any]] = []
    consistency_value = math.nan
    if options.consistency_top and options.repeats and top:
        from celltool.metrics import consistency as consistency_of

        chosen = top[: int(options.consistency_top)]
        jobs_c = []
        for e in chosen:
            for rep in range(int(options.repeats)):
                seed = plan_seed(context.seed, scene.key, e.composition, context.planner, "repeat", rep)
                jobs_c.append(eval_job(by_rank[e.rank], seed, False, [e.rank, rep]))
        got: dict[tuple[int, int], Outcome] = {}
        for _, out in executor.imap(evaluate, jobs_c):
            got[(int(out.tag[0]), int(out.tag[1]))] = out
        runs = []
        for e in chosen:
            outs = [got[(e.rank, r)] for r in range(int(options.repeats))]
            costs = [float(o.cost) if o.status == "ok" else math.inf for o in outs]
            runs.append(np.asarray(costs))
            one = consistency_of([np.asarray(costs)])
            consistency.append(
                {
                    "composition": e.composition,
                    "rank": e.rank,
                    "costs": costs,
                    "seeds": [int(o.seed) for o in outs],
                    "value": one.value,
                }
            )
        consistency_value = consistency_of(runs).value

    n_in = n_items
    if options.sample is None and (lo, hi) == (0, total) and chain_names and chain_names[0] == "motors":
        from celltool.robot import DesignSpace

        n_in = DesignSpace(space.library, max_modules=space.max_modules, max_motors=space.max_motors).count()
    plan_cpu = sum(v["cpu_s"] for v in planned.values()) - sum(by_rank[r].cpu_s for r in planned)
    funnel = _funnel(names, reached, survivors, planned, pruned, stage_cpu, n_in, plan_cpu)
    evaluated = n_items
    passed = sum(1 for v in planned.values() if math.isfinite(v["cost"]))
    status = "ok" if top else "empty"
    message = ""
    if not top:
        for i, fs in enumerate(funnel):
            if fs.n_out == 0:
                message = f"no composition passed stage {i + 1} ({fs.stage})"
                break
        else:  # pragma: no cover - a finite cost always lands in the top
            message = "no composition passed"
    else:
        message = f"best: {top[0].composition} in {top[0].cost:.3f} s"
    return OptimizationResult(
        status=status,
        best=top[0] if top else None,
        top=top,
        funnel=funnel,
        counts={
            "evaluated": evaluated,
            "planned": len(planned),
            "pruned_by_bound": len(pruned),
            "survivors": len(survivors),
            "passed": passed,
            "blocks": n_blocks,
            "blocks_resumed": len(done.blocks),
            "plans_resumed": n_resumed_plans,
        },
        consistency=consistency,
        consistency_value=consistency_value,
        message=message,
    )


def _funnel(
    names: list[str],
    reached: np.ndarray,
    survivors: list[Survivor],
    planned: dict[int, dict[str, Any]],
    pruned: list[Survivor],
    stage_cpu: np.ndarray,
    n_in: int,
    plan_cpu: float,
) -> list[FunnelStage]:
    """The funnel in chain order: each criterion, the bound (in: survivors, out: planned; its CPU time is
    the lower bounds'), the planner (in: planned, out: a finite cost)."""
    n_crit = len(names) - 2
    out = []
    for s in range(n_crit):
        out.append(
            FunnelStage(
                names[s], n_in if s == 0 else int(reached[s]), int(reached[s + 1]), float(stage_cpu[s])
            )
        )
    out.append(FunnelStage(names[n_crit], len(survivors), len(planned), float(stage_cpu[n_crit])))
    passed = sum(1 for v in planned.values() if math.isfinite(v["cost"]))
    out.append(FunnelStage(names[n_crit + 1], len(planned), passed, float(plan_cpu)))
    return out

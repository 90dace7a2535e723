"""Running a chain of criteria over a block of the design space (stages 1-4 of the elimination).

A block is a range of ranks (or an explicit list of ranks, for samples). :func:`screen_block` is the job
function the executor runs: it streams the block's compositions, passes the whole block through each
module-data criterion at once (vectorised), then the survivors one by one through the model criteria,
and computes the exact sequence lower bound LB_seq of every composition that survived all of them from
the IK nodes the criteria handed on. It returns columns (one row per composition of the block), never
one object per composition, and it never raises for a composition-level failure: an exception inside a
criterion becomes that composition's rejection reason (``error in <criterion>: ...``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.elimination.criteria import Candidate, Setup, timed_check


@dataclass(frozen=True)
class ScreenJob:
    """One block of the screening (picklable).

    Attributes:
        block: the block's index (results are written in block order).
        ranks: ``(start, stop)`` rank range, or an explicit tuple of ranks.
        space: ``{"library": path or None, "max_modules", "max_motors", "min_motors"}``.
        scene: the scene as a dict.
        chain: ``((name, options dict), ...)`` in order.
        planner: planner name; planner_options: its validated options (JSON form).
        seed: the user's seed.
        cache: ``{"directory", "enabled", "refresh"}`` or None (no cache).
    """

    block: int
    ranks: tuple[int, ...]
    explicit: bool
    space: dict[str, Any]
    scene: dict[str, Any]
    chain: tuple[tuple[str, dict[str, Any]], ...]
    planner: str
    planner_options: dict[str, Any]
    seed: int
    cache: dict[str, Any] | None = None


@dataclass
class ScreenResult:
    """The columns of one screened block (see the result file's ``/elimination/evaluated``).

    ``stage`` is the index in the chain of the criterion that rejected the composition, or
    ``len(chain)`` for a survivor; ``stage_cpu`` the CPU time spent in each criterion [s].
    """

    block: int
    rank: np.ndarray
    composition: list[str]
    n_motors: np.ndarray
    stage: np.ndarray
    reason: list[str]
    cpu_s: np.ndarray
    lower_bound: np.ndarray
    seed: np.ndarray
    stage_cpu: list[float] = field(default_factory=list)
    bound_cpu: float = 0.0
    wall_s: float = 0.0

    @property
    def survivors(self) -> np.ndarray:
        """Row indices of the compositions that passed every criterion."""
        return np.flatnonzero(self.stage == len(self.stage_cpu))


_STATE: dict[str, Any] = {}


def _state(job: ScreenJob) -> dict[str, Any]:
    """Per-process state of a run: the space, the setup, the criteria (built once per process)."""
    from celltool.hashing import content_hash

    key = content_hash(
        {
            "space": job.space,
            "scene": job.scene,
            "chain": [list(c) for c in job.chain],
            "planner": job.planner,
            "options": job.planner_options,
            "seed": job.seed,
            "cache": job.cache,
        }
    )
    if _STATE.get("key") == key:
        return _STATE
    from celltool.api import parse_options
    from celltool.elimination.registry import criterion_class
    from celltool.evaluate import CacheSpec, worker_state
    from celltool.robot import DesignSpace, ModuleLibrary
    from celltool.scene import Scene

    # the process's worker state: one plugin manager and one handle per cache, shared with the plans
    # the evaluation service runs in this worker
    worker = worker_state()
    pm = worker.plugin_manager()
    library = ModuleLibrary.load(job.space["library"]) if job.space.get("library") else ModuleLibrary.load()
    space = DesignSpace(
        library,
        max_modules=job.space["max_modules"],
        max_motors=job.space["max_motors"],
        min_motors=job.space["min_motors"],
    )
    scene = Scene.from_dict(job.scene, source="elimination scene")
    planner_cls: Any = pm.get_planner(job.planner)
    planner_options = parse_options(planner_cls.Options, job.planner_options, component=job.planner)
    cache = None if job.cache is None else worker.cache(CacheSpec(**job.cache))
    setup = Setup(
        scene=scene,
        library=library,
        planner=job.planner,
        planner_options=planner_options,
        cache=cache,
        plan_seed=seed_function(job.seed, scene.key),
        pm=pm,
    )
    criteria = []
    for name, opts in job.chain:
        cls = criterion_class(name, pm)
        criteria.append(cls(parse_options(cls.Options, opts, component=f"criterion {name}"), setup))
    _STATE.clear()
    _STATE.update(key=key, space=space, setup=setup, criteria=criteria)
    return _STATE


def seed_function(user_seed: int, scene_key: str) -> Callable[[str], int]:
    """composition text -> its plan seed, ``plan_seed(user seed, scene key, composition)``.

    The planner is not part of it: the seed also seeds the IK sets of the screening, which every planner
    with the same IK settings shares (a second planner's run reads the screening from the cache).
    """
    from celltool.evaluate import plan_seed

    return lambda text: int(plan_seed(int(user_seed), scene_key, text))


def _compositions(space: Any, job: ScreenJob) -> list[tuple[int, Any]]:
    if job.explicit:
        return [(int(r), space.unrank(int(r))) for r in job.ranks]
    start, stop = job.ranks
    return list(zip(range(start, stop), space.iter_range(start, stop), strict=False))


def run_chain(
    candidates: Sequence[Candidate], criteria: Sequence[Any], lower_bound: bool = True
) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray, list[float], float]:
    """Pass ``candidates`` through ``criteria`` in order.

    Module-data criteria see every candidate still alive at once; model criteria (``needs_model``) see
    them one at a time, so the CPU time of each composition is measured, not apportioned.

    Returns:
        stage (index of the rejecting criterion, ``len(criteria)`` for survivors), reasons, CPU time per
        candidate [s], LB_seq per candidate (nan unless it survived), CPU time per criterion [s], CPU
        time of the lower bounds [s].
    """
    n = len(candidates)
    stage = np.full(n, len(criteria), dtype=np.int16)
    reasons = [""] * n
    cpu = np.zeros(n)
    stage_cpu = [0.0] * len(criteria)
    alive = list(range(n))
    for s, crit in enumerate(criteria):
        if not alive:
            break
        if getattr(crit, "needs_model", True):
            groups = [[i] for i in alive]
        else:
            groups = [alive]
        survivors = []
        for group in groups:
            items = [candidates[i] for i in group]
            try:
                verdicts, dt = timed_check(crit, items)
            except Exception as exc:  # a criterion's failure rejects its compositions, named
                if len(group) > 1:  # find the culprit: one at a time
                    verdicts, dt = [], 0.0
                    for item in items:
                        try:
                            got, d = timed_check(crit, [item])
                        except Exception as one:
                            from celltool.elimination.criteria import Verdict

                            got, d = (
                                [Verdict(False, f"error in {crit.name}: {type(one).__name__}: {one}")],
                                0.0,
                            )
                        verdicts += got
                        dt += d
                else:
                    from celltool.elimination.criteria import Verdict

                    verdicts, dt = [Verdict(False, f"error in {crit.name}: {type(exc).__name__}: {exc}")], 0.0
            stage_cpu[s] += dt
            share = dt / max(len(group), 1)
            for i, v in zip(group, verdicts, strict=True):
                cpu[i] += share
                if v.passed:
                    survivors.append(i)
                else:
                    stage[i] = s
                    reasons[i] = v.reason or f"rejected by {crit.name}"
        alive = survivors
    lbs = np.full(n, math.nan)
    bound_cpu = 0.0
    if lower_bound:
        from celltool.planning.bounds import sequence_lower_bound

        for i in alive:
            c = candidates[i]
            t0 = time.process_time()
            try:
                lbs[i] = sequence_lower_bound(c.context(), c.setup.planner_options)
            except Exception:  # no bound: the composition is planned (never pruned)
                lbs[i] = math.nan
            dt = time.process_time() - t0
            cpu[i] += dt
            bound_cpu += dt
    return stage, reasons, cpu, lbs, stage_cpu, bound_cpu


def screen_block(job: ScreenJob) -> ScreenResult:
    """Screen one block (the executor's job function; see the module docstring)."""
    t0 = time.perf_counter()
    state = _state(job)
    space, setup, criteria = state["space"], state["setup"], state["criteria"]
    pairs = _compositions(space, job)
    candidates = [Candidate(rank=r, composition=c, setup=setup) for r, c in pairs]
    stage, reasons, cpu, lbs, stage_cpu, bound_cpu = run_chain(candidates, criteria)
    seeds = np.full(len(candidates), -1, dtype=np.int64)
    for i in np.flatnonzero(stage == len(criteria)):
        seeds[i] = candidates[i].seed
    return ScreenResult(
        block=job.block,
        rank=np.array([r for r, _ in pairs], dtype=np.int64),
        composition=[c.text for _, c in pairs],
        n_motors=np.array([c.n_motors for _, c in pairs], dtype=np.int8),
        stage=stage,
        reason=reasons,
        cpu_s=cpu,
        lower_bound=lbs,
        seed=seeds,
        stage_cpu=stage_cpu,
        bound_cpu=bound_cpu,
        wall_s=time.perf_counter() - t0,
    )

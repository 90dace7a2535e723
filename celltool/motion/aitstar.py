"""Joint-space path planning with AIT* (Strub & Gammell, ICRA 2020) from OMPL 1.7.

:func:`plan_path` finds a collision-free joint path from ``qs`` to ``qe`` for one robot in one static
environment (a :class:`celltool.motion.check.BatchChecker`). It is the geometric half of the OMPL-10
variant of the paper; :func:`celltool.motion.retime.retime_checked` then times the path.

Set-up (see also the reference notes in the project's motion documentation):

* **State space**: ``RealVectorStateSpace`` with per-joint bounds that contain both ends with a full
  turn of room, ``[min(qs - 2 pi, qe), max(qs + 2 pi, qe)]``, clipped to finite position limits. Not SO(2):
  that would take the short way round and undo the way (direction of each endless joint) the caller
  chose through ``qe``.
* **Validity**: :meth:`BatchChecker.is_valid` (pinocchio/coal on the checker's geometry: the same spheres,
  boxes and pairs as the batched checker) at every state AIT* checks, edges being checked at the
  explicit ``resolution`` [rad].
* **Objective**: path length in joint space (AIT*'s default, built in C++).
* **Termination**: the time limit, OR-ed with ``max_iterations`` (AIT*'s "iterations" progress property)
  and, with ``stop_at_first_solution``, the first exact solution. The source paper gives AIT* a 10 s
  budget but does not say whether it stops at the first solution; stopping there is the default here
  because the path is retimed by TOPP-RA anyway and a longer search mostly shortens it.
* **Determinism**: OMPL's random generator can be seeded only once per process, so by default every query
  runs in a fresh worker process that seeds OMPL with the caller's seed, solves and returns the path.
  With a seed, an iteration-count or first-solution termination that is reached before the time limit
  gives identical paths run after run. Workers are forked from a fork server that has the heavy modules
  imported (about 0.2 s per query; ``start_method="spawn"``: a fresh interpreter, about 0.5 s; the
  checker is pickled to the worker, a RobotModel rebuilds itself there). ``in_process=True`` avoids
  the worker, but then only the first query of the process is seeded.

``ompl`` is imported lazily, with ``ompl.dll_loader`` disabled first: the 1.7.0 wheel otherwise loads a
second copy of libompl and crashes at interpreter exit.
"""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field

from celltool.api import Options
from celltool.errors import UsageError

TWO_PI = 2.0 * math.pi


class AITOptions(Options):
    """Settings of an AIT* query.

    Attributes:
        time_limit: wall-clock budget of the search [s] (the paper's OMPL-10 uses 10 s).
        max_iterations: stop after this many AIT* iterations (None: no iteration limit). An iteration
            limit makes runs with one seed identical even when no solution is found.
        stop_at_first_solution: stop at the first exact solution instead of improving it until a limit.
        resolution: validity-checking resolution along edges [rad] (joint-space distance between
            checked states).
        batch_size: states AIT* samples per batch.
        simplify: shorten an exact solution with OMPL's path simplifier (``simplifyMax``: shortcuts and
            vertex reduction until no improvement; deterministic for a seed). Off by default, as in the
            source paper, which retimes AIT*'s path as it is.
        in_process: solve in this process instead of a fresh worker (faster start; seeded only once
            per process, so not reproducible).
        start_method: how workers start: "forkserver" (default where available: a server process that
            has imported celltool, pinocchio and coal forks each worker, about 0.2 s per query) or
            "spawn" (a fresh interpreter per query, about 0.5 s).
    """

    time_limit: float = Field(default=10.0, gt=0.0, le=3600.0)
    max_iterations: int | None = Field(default=None, ge=1)
    stop_at_first_solution: bool = True
    resolution: float = Field(default=0.02, gt=0.0, le=1.0)
    batch_size: int = Field(default=100, ge=1, le=100_000)
    simplify: bool = False
    in_process: bool = False
    start_method: Literal["forkserver", "spawn"] = "forkserver"


@dataclass(frozen=True)
class PathResult:
    """The outcome of :func:`plan_path`.

    Attributes:
        path: (m, nq) waypoints [rad] from ``qs`` to the solution's end (``qe`` when exact), or None when
            nothing was found.
        solved: OMPL returned a solution (exact or approximate).
        exact: the solution reaches ``qe``.
        iterations: AIT* iterations performed.
        time_s: wall time of the search and the optional simplification [s] (without the worker start).
        cost: joint-space length of the path [rad] (inf without a path).
        wall_s: wall time of the whole query including the worker start [s].
        state_checks: states whose validity AIT* checked (its "state collision checks" property).
    """

    path: np.ndarray | None
    solved: bool
    exact: bool
    iterations: int
    time_s: float
    cost: float
    wall_s: float = 0.0
    state_checks: int = 0


def _import_ompl() -> tuple[Any, Any, Any]:
    import ompl

    ompl.dll_loader = lambda lib, path: None  # must precede every other ompl import
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    return ob, og, ou


def state_bounds(
    qs: np.ndarray, qe: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint state-space bounds containing both ends with a full turn of room.

    Returns:
        ``(low (nq,), high (nq,))`` [rad]: ``[min(qs - 2 pi, qe), max(qs + 2 pi, qe)]`` clipped to the
        finite position limits.
    """
    low = np.maximum(np.minimum(qs - TWO_PI, qe), q_lower)
    high = np.minimum(np.maximum(qs + TWO_PI, qe), q_upper)
    return low, high


def _solve(qs: np.ndarray, qe: np.ndarray, checker: Any, options: AITOptions, seed: int | None) -> PathResult:
    """Run one AIT* query in the current process (the worker's body)."""
    ob, og, ou = _import_ompl()
    ou.setLogLevel(ou.LogLevel.LOG_ERROR)  # AIT* warns that it defaults to path length
    if seed is not None:
        ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    nq = len(qs)
    low, high = state_bounds(qs, qe, checker._q_lower, checker._q_upper)
    space = ob.RealVectorStateSpace(nq)
    bounds = ob.RealVectorBounds(nq)
    for i in range(nq):
        bounds.setLow(i, float(low[i]))
        bounds.setHigh(i, float(high[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    is_valid = checker.is_valid

    def valid(state: Any) -> bool:
        return is_valid([state[i] for i in range(nq)])

    si.setStateValidityChecker(ob.StateValidityCheckerFn(valid))
    si.setStateValidityCheckingResolution(min(1.0, options.resolution / space.getMaximumExtent()))
    si.setup()
    start, goal = ob.State(space), ob.State(space)
    for i in range(nq):
        start[i] = float(qs[i])
        goal[i] = float(qe[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal)
    planner = og.AITstar(si)
    planner.setBatchSize(int(options.batch_size))
    planner.setProblemDefinition(pdef)
    planner.setup()
    progress = planner.getPlannerProgressProperties()
    iterations = progress["iterations INTEGER"]

    conditions = [ob.timedPlannerTerminationCondition(float(options.time_limit))]
    if options.max_iterations is not None:
        limit = int(options.max_iterations)
        conditions.append(
            ob.PlannerTerminationCondition(
                ob.PlannerTerminationConditionFn(lambda: int(iterations()) >= limit)
            )
        )
    if options.stop_at_first_solution:
        conditions.append(
            ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(pdef.hasExactSolution))
        )
    condition = conditions[0]
    for extra in conditions[1:]:
        condition = ob.plannerOrTerminationCondition(condition, extra)

    t0 = time.perf_counter()
    planner.solve(condition)
    exact = bool(pdef.hasExactSolution())
    solved = bool(pdef.hasSolution())
    path = None
    cost = math.inf
    if solved:
        sol = pdef.getSolutionPath()
        if exact and options.simplify:
            og.PathSimplifier(si).simplifyMax(sol)
    elapsed = time.perf_counter() - t0
    if solved:
        path = np.array([[sol.getState(k)[i] for i in range(nq)] for k in range(sol.getStateCount())])
        cost = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return PathResult(
        path=path,
        solved=solved,
        exact=exact,
        iterations=int(iterations()),
        time_s=elapsed,
        cost=cost,
        state_checks=int(progress["state collision checks INTEGER"]()),
    )


#: Modules the fork server imports once, so that forked workers start with them loaded ("__main__" as in
#: multiprocessing's default, so that objects defined in the main script unpickle; not ompl: every
#: worker imports and seeds it itself).
FORKSERVER_PRELOAD = [
    "__main__",
    "numpy",
    "pinocchio",
    "coal",
    "celltool.motion.check",
    "celltool.motion.aitstar",
]


def _worker_context(method: str) -> Any:
    """The multiprocessing context for AIT* workers ("spawn" where forkserver is unavailable)."""
    import multiprocessing as mp

    if method == "forkserver" and "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(FORKSERVER_PRELOAD)  # no effect once the server runs
        return ctx
    return mp.get_context("spawn")


def _solve_job(job: bytes) -> PathResult:
    """Worker entry point: unpickle the query and solve it (see :func:`_solve`)."""
    return _solve(*pickle.loads(job))


def plan_path(
    qs: Any, qe: Any, checker: Any, options: AITOptions | None = None, seed: int | None = None
) -> PathResult:
    """Plan a collision-free joint path from ``qs`` to ``qe`` with AIT*.

    Args:
        qs: (nq,) start [rad] (unwrapped values allowed).
        qe: (nq,) goal [rad]: the end value of the chosen way (e.g. ``qs + delta``), not wrapped.
        checker: the :class:`celltool.motion.check.BatchChecker` of the robot, obstacles and payload.
        options: :class:`AITOptions` (defaults if None).
        seed: OMPL seed (e.g. drawn from the caller's numpy generator); None leaves OMPL unseeded.

    Returns:
        A :class:`PathResult`. An invalid start or goal gives ``solved=False`` and no path.
    """
    options = options or AITOptions()
    nq = int(checker.nq)
    qs = np.asarray(qs, dtype=float).reshape(-1)
    qe = np.asarray(qe, dtype=float).reshape(-1)
    if qs.shape != (nq,) or qe.shape != (nq,):
        raise UsageError(f"AIT* start and goal must have shape ({nq},), got {qs.shape} and {qe.shape}")
    if not (np.all(np.isfinite(qs)) and np.all(np.isfinite(qe))):
        raise UsageError("AIT* start and goal must be finite")
    t0 = time.perf_counter()
    if not (checker.is_valid(qs) and checker.is_valid(qe)):
        return PathResult(None, False, False, 0, 0.0, math.inf, time.perf_counter() - t0)
    if options.in_process:
        result = _solve(qs, qe, checker, options, seed)
    else:
        try:
            job = pickle.dumps((qs, qe, checker, options, seed))
        except Exception as exc:  # a robot model that cannot travel to a worker
            raise UsageError(
                f"AIT* runs in a worker process and needs a picklable checker and robot ({exc}); "
                "use in_process=True for this robot"
            ) from None
        with _worker_context(options.start_method).Pool(1) as pool:
            result = pool.apply(_solve_job, (job,))
    return PathResult(
        path=result.path,
        solved=result.solved,
        exact=result.exact,
        iterations=result.iterations,
        time_s=result.time_s,
        cost=result.cost,
        wall_s=time.perf_counter() - t0,
        state_checks=result.state_checks,
    )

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
* **Budget** (``budget``): the source paper gives AIT* 10 s per connection (hence "OMPL-10") and uses
  them to improve the path. A wall-clock limit makes the result depend on the machine's speed and load,
  so the default budget is a number of AIT* iterations (its "iterations" progress property),
  ``iterations``, calibrated to what 10 s of AIT* search reach on an idle 2-core x86-64 VM: the same seed
  gives the same path on every machine. ``budget="time"`` uses the wall-clock ``time_limit`` instead
  (the paper's literal setting; not reproducible). In iteration mode a generous ``safety_time_limit``
  stops a pathological query; a query it stops is flagged (``stopped_by``). It counts the CPU time of
  the search's own process, not wall-clock time: on a machine shared with other runs a long query's wall
  time can grow several-fold, and a wall-clock stop would then cut it at an iteration that depends on
  the load. A query that finishes its iterations within the limit gives the same path at any load.
  ``stop_at_first_solution`` ends the search at the first exact solution (celltool's behaviour before
  version 2 of the ``ompl10`` planner), ``max_iterations`` caps the iterations in either mode.
  In every mode the search ends as soon as its solution is the straight segment from start to goal
  (``stopped_by="straight-line"``): under the path-length objective no path is shorter, so AIT* would
  keep that solution to the end of its budget while its graph, and its CPU per iteration, grew. The
  path is the one the whole budget would return, so stopping there changes no result, only the
  iterations and the CPU spent. Such queries arise where the direct path failed the planner's finer
  checks (its dense validation, or TOPP-RA's timing with the carried box) but is free at AIT*'s coarser
  ``resolution``; before this stop they ran up to the safety limit.
* **Simplification** (``simplify``, on by default): the exact solution is shortened by
  :func:`shortcut_path`, deterministic random shortcutting with batched collision checks of each
  shortcut at ``shortcut_resolution``, drawn from a numpy generator derived from the query's seed.
* **Determinism**: OMPL's random generator can be seeded only once per process, so by default every query
  runs in a fresh worker process that seeds OMPL with the caller's seed, solves and returns the path.
  With a seed and the iteration budget (or a first-solution stop reached before the time limit), the
  path is identical run after run. Workers are forked from a fork server that has the heavy modules
  imported (about 0.2 s per query; ``start_method="spawn"``: a fresh interpreter, about 0.5 s; the
  checker is pickled to the worker, a RobotModel rebuilds itself there). A daemonic caller (a Dask
  worker, a ``multiprocessing.Pool`` worker) starts the query's worker the same way, so the path is the
  same on the local pool and on a cluster. ``in_process=True`` avoids the worker, but then only the
  first query of the process is seeded.

``ompl`` is imported lazily, with ``ompl.dll_loader`` disabled first: the 1.7.0 wheel otherwise loads a
second copy of libompl and crashes at interpreter exit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import pickle
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field

from celltool.api import Options
from celltool.errors import UsageError

TWO_PI = 2.0 * math.pi


#: Default AIT* iteration budget per connection: about what 10 s of AIT* search reach on an idle 2-core
#: x86-64 VM in the palletization cells (measured with ``bench/bench_aitstar.py --calibrate`` in two idle
#: runs of six queries: 3,600-7,300 iterations, median about 5,000, with the 6-axis default composition
#: and a carried box). AIT*'s cost per iteration grows with its graph, so the first thousand iterations
#: are much cheaper than the last.
DEFAULT_ITERATIONS = 5_000


class AITOptions(Options):
    """Settings of an AIT* query.

    Attributes:
        budget: ``"iterations"`` (default: stop after ``iterations`` AIT* iterations; reproducible on any
            machine) or ``"time"`` (stop after ``time_limit`` seconds of wall time, the paper's setting;
            results then depend on the machine's speed and load).
        iterations: the iteration budget of ``budget="iterations"`` (the default, 5,000, is about what 10 s
            of AIT* search reach on an idle 2-core VM).
        time_limit: the wall-clock budget of ``budget="time"`` [s] (the paper's OMPL-10 uses 10 s).
        safety_time_limit: with ``budget="iterations"``, a stop after this much CPU time of the search's
            process [s] against pathological queries (a query it stops is no longer reproducible and
            says so in ``stopped_by``; CPU time, not wall-clock time, so that the load of the machine
            does not decide which queries it stops).
        max_iterations: also stop after this many iterations, in either mode (None: no extra cap).
        stop_at_first_solution: stop at the first exact solution instead of using the whole budget to
            improve it.
        resolution: validity-checking resolution along AIT*'s edges [rad] (joint-space distance between
            checked states).
        batch_size: states AIT* samples per batch.
        simplify: shorten an exact solution with :func:`shortcut_path` (deterministic under the seed).
        shortcut_attempts: random shortcuts tried by the simplification.
        shortcut_resolution: checking resolution of the shortcuts [rad]. Shortcuts run tangent to the
            obstacles, so they are checked finer than AIT*'s edges (at 0.02 rad, shortcuts grazed
            obstacles between the checked states and the timed motion was then rejected).
        in_process: solve in this process instead of a fresh worker (faster start; seeded only once
            per process, so not reproducible).
        start_method: how workers start: "forkserver" (default where available: a server process that
            has imported celltool, pinocchio and coal forks each worker, about 0.2 s per query) or
            "spawn" (a fresh interpreter per query, about 0.5 s).
    """

    budget: Literal["iterations", "time"] = "iterations"
    iterations: int = Field(default=DEFAULT_ITERATIONS, ge=1, le=100_000_000)
    time_limit: float = Field(default=10.0, gt=0.0, le=3600.0)
    safety_time_limit: float = Field(default=600.0, gt=0.0, le=86_400.0)
    max_iterations: int | None = Field(default=None, ge=1)
    stop_at_first_solution: bool = False
    resolution: float = Field(default=0.02, gt=0.0, le=1.0)
    batch_size: int = Field(default=100, ge=1, le=100_000)
    simplify: bool = True
    shortcut_attempts: int = Field(default=100, ge=0, le=100_000)
    shortcut_resolution: float = Field(default=0.005, gt=0.0, le=1.0)
    in_process: bool = False
    start_method: Literal["forkserver", "spawn"] = "forkserver"


@dataclass(frozen=True)
class PathResult:
    """The outcome of :func:`plan_path`.

    Attributes:
        path: (m, nq) waypoints [rad] from ``qs`` to the solution's end (``qe`` when exact), simplified
            when asked, or None when nothing was found.
        solved: OMPL returned a solution (exact or approximate).
        exact: the solution reaches ``qe``.
        iterations: AIT* iterations performed.
        time_s: wall time of the search [s] (without the worker start and the simplification).
        cost: joint-space length of ``path`` [rad] (inf without a path).
        wall_s: wall time of the whole query including the worker start [s].
        state_checks: states whose validity AIT* checked (its "state collision checks" property).
        cpu_s: process CPU time of the search [s].
        raw_path: AIT*'s own path before the simplification (the same as ``path`` without it).
        raw_cost: joint-space length of ``raw_path`` [rad].
        first_cost: length of AIT*'s first exact solution [rad] (inf when none was found).
        first_iteration: the iteration at which it was found (-1 when none).
        improved: AIT* returned a shorter path than its first exact solution.
        simplified: the simplification shortened the path.
        stopped_by: what ended the search: ``"iterations"``, ``"time"``, ``"first-solution"``,
            ``"straight-line"`` (the solution is the straight segment, the shortest path there is),
            ``"max-iterations"``, ``"safety-time-limit"`` or ``"invalid-ends"``.
    """

    path: np.ndarray | None
    solved: bool
    exact: bool
    iterations: int
    time_s: float
    cost: float
    wall_s: float = 0.0
    state_checks: int = 0
    cpu_s: float = 0.0
    raw_path: np.ndarray | None = None
    raw_cost: float = math.inf
    first_cost: float = math.inf
    first_iteration: int = -1
    improved: bool = False
    simplified: bool = False
    stopped_by: str = ""

    @property
    def connection(self) -> str:
        """``"ait-first"`` (AIT*'s first exact solution) or ``"ait-improved"``; ``""`` without one."""
        if not self.exact or self.path is None:
            return ""
        return "ait-improved" if self.improved else "ait-first"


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


def setup_query(
    qs: np.ndarray, qe: np.ndarray, checker: Any, options: AITOptions, seed: int | None
) -> tuple[Any, Any, Any, tuple[Any, ...]]:
    """An AIT* query set up in the current process, not yet solved: ``(ob, pdef, planner, keep)``, the
    OMPL base module, the problem definition, the planner (``planner.solve(condition)`` runs it) and the
    Python objects OMPL calls back or points into (the validity function, the space, the states), which
    the caller holds until the search is over. OMPL's generator is seeded with ``seed`` (once per
    process: see the module docstring)."""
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
    return ob, pdef, planner, (space, si, valid, start, goal)


def _solve(qs: np.ndarray, qe: np.ndarray, checker: Any, options: AITOptions, seed: int | None) -> PathResult:
    """Run one AIT* query in the current process (the worker's body)."""
    nq = len(qs)
    ob, pdef, planner, _keep = setup_query(qs, qe, checker, options, seed)
    progress = planner.getPlannerProgressProperties()
    iterations = progress["iterations INTEGER"]
    first = {"iteration": -1, "cost": math.inf}

    def solution() -> np.ndarray:
        sol = pdef.getSolutionPath()
        return np.array([[sol.getState(k)[i] for i in range(nq)] for k in range(sol.getStateCount())])

    def watch() -> bool:  # records AIT*'s first exact solution; never terminates
        if first["iteration"] < 0 and pdef.hasExactSolution():
            first["iteration"] = int(iterations())
            first["cost"] = path_length(solution())
        return False

    def condition_fn(fn: Any) -> Any:
        return ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(fn))

    straight = {"found": False}

    def at_minimum() -> bool:
        # An exact solution of two states is the straight segment from start to goal: under the
        # path-length objective nothing is shorter, so AIT* cannot replace it and every further
        # iteration only grows its graph (the cost per iteration grows with it).
        if not straight["found"] and pdef.hasExactSolution():
            straight["found"] = pdef.getSolutionPath().getStateCount() == 2
        return straight["found"]

    c0 = time.process_time()
    if options.budget == "iterations":
        budget = int(options.iterations)
        cpu_limit = c0 + float(options.safety_time_limit)
        conditions = [
            condition_fn(lambda: int(iterations()) >= budget),
            condition_fn(lambda: time.process_time() >= cpu_limit),
        ]
    else:
        conditions = [ob.timedPlannerTerminationCondition(float(options.time_limit))]
    if options.max_iterations is not None:
        limit = int(options.max_iterations)
        conditions.append(condition_fn(lambda: int(iterations()) >= limit))
    if options.stop_at_first_solution:
        conditions.append(condition_fn(pdef.hasExactSolution))
    conditions.append(condition_fn(at_minimum))
    condition = condition_fn(watch)
    for extra in conditions:
        condition = ob.plannerOrTerminationCondition(condition, extra)

    t0 = time.perf_counter()
    planner.solve(condition)
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - c0
    watch()
    exact = bool(pdef.hasExactSolution())
    solved = bool(pdef.hasSolution())
    n_it = int(iterations())
    path = None
    cost = math.inf
    if solved:
        path = solution()
        cost = path_length(path)
    if exact and straight["found"]:
        stopped_by = "straight-line"
    elif options.stop_at_first_solution and exact and n_it <= max(first["iteration"], 0) + 1:
        stopped_by = "first-solution"
    elif options.budget == "iterations" and n_it >= options.iterations:
        stopped_by = "iterations"
    elif options.max_iterations is not None and n_it >= options.max_iterations:
        stopped_by = "max-iterations"
    elif options.budget == "iterations":
        stopped_by = "safety-time-limit"
    else:
        stopped_by = "time"
    first_cost = float(first["cost"]) if exact else math.inf
    improved = bool(exact and math.isfinite(first_cost) and cost < first_cost * (1.0 - 1e-9))
    return PathResult(
        path=path,
        solved=solved,
        exact=exact,
        iterations=n_it,
        time_s=elapsed,
        cost=cost,
        state_checks=int(progress["state collision checks INTEGER"]()),
        cpu_s=cpu,
        raw_path=path,
        raw_cost=cost,
        first_cost=first_cost,
        first_iteration=int(first["iteration"]) if exact else -1,
        improved=improved,
        stopped_by=stopped_by,
    )


def path_length(path: np.ndarray) -> float:
    """Joint-space length of a polyline (m, nq) [rad]."""
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(path, dtype=float), axis=0), axis=1)))


def densify(qa: np.ndarray, qb: np.ndarray, resolution: float) -> np.ndarray:
    """The straight joint-space segment from ``qa`` to ``qb`` (nq,) sampled at most ``resolution`` apart.

    Returns:
        (n, nq) configurations, both ends included (n >= 2).
    """
    qa = np.asarray(qa, dtype=float)
    qb = np.asarray(qb, dtype=float)
    n = max(2, int(math.ceil(float(np.linalg.norm(qb - qa)) / float(resolution))) + 1)
    return qa[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (qb - qa)[None, :]


def segments_free(checker: Any, starts: np.ndarray, ends: np.ndarray, resolution: float) -> np.ndarray:
    """Which straight joint-space segments are free of collisions and position-limit violations.

    Every segment is sampled at most ``resolution`` [rad] apart, ends included, and all samples of all
    segments are checked in one batched call (``checker.collisions`` and
    ``checker.position_violations``).

    Args:
        checker: the :class:`celltool.motion.check.BatchChecker`.
        starts, ends: (n, nq) segment ends [rad].
        resolution: largest joint-space distance between checked samples [rad].

    Returns:
        (n,) bool, True where every sample of the segment is valid.
    """
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    ends = np.atleast_2d(np.asarray(ends, dtype=float))
    if starts.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    samples = [densify(a, b, resolution) for a, b in zip(starts, ends, strict=True)]
    owner = np.repeat(np.arange(len(samples)), [len(x) for x in samples])
    Q = np.concatenate(samples)
    bad = checker.collisions(Q) | checker.position_violations(Q)
    return ~np.bincount(owner[bad], minlength=len(samples)).astype(bool)


def shortcut_path(
    path: np.ndarray, checker: Any, rng: np.random.Generator, resolution: float, attempts: int = 100
) -> np.ndarray:
    """Shorten a collision-free joint path by deterministic shortcutting.

    1. Vertex reduction (:func:`reduce_vertices`).
    2. ``attempts`` random shortcuts: two points drawn uniformly by arc length on different segments
       of the path; when the straight segment between them is free, the path between them is replaced.
       A shortcut is kept only if it makes the path shorter.
    3. Vertex reduction again (shortcuts leave waypoints on straight runs).

    Segments are checked with :func:`segments_free` at ``resolution``. The result depends only on the
    path, the checker and the generator's state.

    Args:
        path: (m, nq) waypoints [rad] whose straight segments are free.
        checker: the :class:`celltool.motion.check.BatchChecker`.
        rng: the generator the shortcuts are drawn from.
        resolution: checking resolution [rad].
        attempts: random shortcuts to try.

    Returns:
        (k, nq) waypoints with the same ends, k <= m + 2 * attempts, no longer than ``path``.
    """
    W = reduce_vertices(np.asarray(path, dtype=float), checker, resolution)
    for _ in range(int(attempts)):
        if len(W) <= 2:
            break
        seg_len = np.linalg.norm(np.diff(W, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        u, v = np.sort(rng.uniform(0.0, cum[-1], size=2))
        ia = int(np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(W) - 2))
        ib = int(np.clip(np.searchsorted(cum, v, side="right") - 1, 0, len(W) - 2))
        if ia == ib:
            continue
        pa = W[ia] + (u - cum[ia]) / max(seg_len[ia], 1e-300) * (W[ia + 1] - W[ia])
        pb = W[ib] + (v - cum[ib]) / max(seg_len[ib], 1e-300) * (W[ib + 1] - W[ib])
        if float(np.linalg.norm(pb - pa)) >= (v - u) * (1.0 - 1e-12):  # v - u: the path between them
            continue
        if segments_free(checker, pa[None, :], pb[None, :], resolution)[0]:
            rows = [W[: ia + 1], pa[None, :], pb[None, :], W[ib + 1 :]]
            W = np.concatenate(rows)
            keep = np.concatenate([[True], np.linalg.norm(np.diff(W, axis=0), axis=1) > 1e-12])
            keep[-1] = True
            W = W[keep]
    return reduce_vertices(W, checker, resolution)


def reduce_vertices(path: np.ndarray, checker: Any, resolution: float) -> np.ndarray:
    """Drop waypoints a free straight segment can skip: from each kept waypoint, jump to the farthest
    later one it reaches (the candidate segments of one waypoint are checked in one batch).

    Args:
        path: (m, nq) waypoints [rad] whose straight segments are free.
        checker: the :class:`celltool.motion.check.BatchChecker`.
        resolution: checking resolution [rad] (:func:`segments_free`).

    Returns:
        (k, nq) waypoints, a subsequence of ``path`` with the same ends.
    """
    W = np.asarray(path, dtype=float)
    if len(W) <= 2:
        return W.copy()
    kept = [0]
    i = 0
    while i < len(W) - 1:
        later = np.arange(len(W) - 1, i + 1, -1)  # farthest first
        free = segments_free(checker, np.repeat(W[i][None, :], len(later), axis=0), W[later], resolution)
        i = int(later[np.argmax(free)]) if free.any() else i + 1
        kept.append(i)
    return W[kept]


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


@contextlib.contextmanager
def _children_allowed() -> Iterator[None]:
    """Let a daemonic process start the query's worker.

    multiprocessing refuses children to a daemonic process ("daemonic processes are not allowed to have
    children"), and the worker processes of a Dask cluster (the nanny starts them as daemons), of a
    ``multiprocessing.Pool`` and the like are daemonic. The flag only guards against children that
    outlive their parent: the query's pool is closed before this block ends (its worker is terminated
    on any error), so the flag is lifted while the pool runs and set again afterwards. The query runs
    in the same fresh, seeded worker process as elsewhere, so its path does not depend on where
    ``plan_path`` is called.
    """
    import multiprocessing as mp

    process = mp.current_process()
    if not process.daemon:
        yield
        return
    process.daemon = False
    try:
        yield
    finally:
        process.daemon = True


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
        A :class:`PathResult`; with ``options.simplify`` an exact path is shortened by
        :func:`shortcut_path` (generator derived from ``seed``; ``raw_path`` keeps AIT*'s own). An
        invalid start or goal gives ``solved=False`` and no path.
    """
    options = options or AITOptions()
    nq = int(checker.nq)
    qs = np.asarray(qs, dtype=float).reshape(-1)
    qe = np.asarray(qe, dtype=float).reshape(-1)
    if qs.shape != (nq,) or qe.shape != (nq,):
        raise ValueError(f"AIT* start and goal must have shape ({nq},), got {qs.shape} and {qe.shape}")
    if not (np.all(np.isfinite(qs)) and np.all(np.isfinite(qe))):
        raise ValueError("AIT* start and goal must be finite")
    t0 = time.perf_counter()
    if not (checker.is_valid(qs) and checker.is_valid(qe)):
        return PathResult(
            None, False, False, 0, 0.0, math.inf, time.perf_counter() - t0, stopped_by="invalid-ends"
        )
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
        with _children_allowed(), _worker_context(options.start_method).Pool(1) as pool:
            result = pool.apply(_solve_job, (job,))
    path, cost, simplified = result.path, result.cost, False
    if options.simplify and result.exact and path is not None and len(path) > 2:
        rng = np.random.default_rng([0 if seed is None else int(seed) % (2**63), 0x5C])
        short = shortcut_path(path, checker, rng, options.shortcut_resolution, options.shortcut_attempts)
        short_cost = path_length(short)
        if short_cost < cost * (1.0 - 1e-12):
            path, cost, simplified = short, short_cost, True
    return dataclasses.replace(
        result, path=path, cost=cost, simplified=simplified, wall_s=time.perf_counter() - t0
    )

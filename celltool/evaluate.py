"""The evaluation service: one motion-level plan of one design in one scene, anywhere.

Every command and optimizer that plans goes through :func:`evaluate`: ``celltool plan``, the studies of
``celltool metrics`` (:mod:`celltool.study`), ``celltool eliminate`` and any optimizer plugin, on any
executor (the calling process, a local pool, a Dask cluster). An :class:`EvalJob` is small and picklable:
it names the robot (a composition or a URDF file), carries the scene as a dict, the planner name and its
validated options, the plan seed and how to reach the cache; an :class:`Outcome` is small and
serialisable: status, cost, segment durations, the sequence lower bound, wall and CPU time, the planner's
figures and, when asked, the sampled trajectory.

The seed rule (one rule for every plan):
    A plan with seed ``S`` runs its planner with ``PlanContext(problem, seed=S)``: every IK solve and every
    connection derives its generator from ``S`` and its content key, and a planner's own stochastic parts
    use ``context.rng(...)`` (``derive_rng(S, "plan", ...)``); a planner has no other generator.
    ``celltool plan --scene FILE --seed S`` (or
    ``--scenario SCENARIO:KIND --seed S``, where S also seeds the scene) is exactly that plan. A study or an
    elimination gives each of its plans the seed :func:`plan_seed` ``(user seed, content...)`` and records
    it, so each of its plans is reproduced exactly by ``celltool plan`` with the recorded seed.

Worker state: each process keeps the robots, plugin manager and caches it has built (keyed by their
descriptions), so a worker that evaluates many jobs builds each robot model once.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from celltool.errors import CelltoolError, PluginError

if TYPE_CHECKING:  # pragma: no cover
    from celltool.cache import Cache
    from celltool.plugins import PluginManager
    from celltool.results import PlanRecord
    from celltool.robot.model import RobotModel

#: The largest sampling step of stored trajectories [s].
SAMPLE_DT = 0.01
#: Outcome statuses beyond the planner's own ("ok", "no solution").
STATUS_ERROR = "error"


@dataclass(frozen=True)
class CacheSpec:
    """How a job reaches its cache: a directory on the machine where it runs.

    Attributes:
        directory: the cache directory; None means the default of the machine the job runs on
            (``CELLTOOL_CACHE_DIR`` there, else the platform's user cache directory). On a cluster every
            worker uses its own machine's cache: SQLite-backed caches must not be shared over a network
            file system.
        enabled: False runs without a cache.
        refresh: recompute and overwrite entries instead of reading them.
    """

    directory: str | None = None
    enabled: bool = True
    refresh: bool = False


@dataclass(frozen=True)
class RobotSpec:
    """The robot of a job: a module composition (default) or a URDF file.

    Attributes:
        composition: module ids joined by ``-`` (None with ``urdf`` None: the 6-axis default).
        urdf: a URDF file path instead of a composition.
        modules: an alternative module library (a celltool library folder or a Timor ``modules.json``).
        endless: treat the revolute joints of a URDF or Timor robot as endless.
    """

    composition: str | None = None
    urdf: str | None = None
    modules: str | None = None
    endless: bool = False


@dataclass(frozen=True)
class EvalJob:
    """One plan to evaluate (picklable: it travels to worker processes and cluster nodes).

    Attributes:
        robot: the robot design.
        scene: the scene as a dict (:meth:`celltool.scene.Scene.to_dict`).
        planner: the planner's registered name.
        options: the planner's options: its validated ``Options`` model, or a dict validated against it
            where the job runs (:func:`options_dict` of validated options).
        seed: the plan seed (see the module docstring: ``celltool plan --seed SEED`` reproduces the plan).
        cache: how to reach the cache, or None for none.
        keep_trajectory: also return the :class:`celltool.results.PlanRecord` with the sampled trajectory.
        lower_bound: compute LB_seq, the exact minimum time through the plan's IK graph.
        tag: the caller's label (JSON-able), returned unchanged in the outcome.
    """

    robot: RobotSpec
    scene: dict[str, Any]
    planner: str
    options: Any
    seed: int
    cache: CacheSpec | None = None
    keep_trajectory: bool = False
    lower_bound: bool = True
    tag: Any = None


@dataclass
class Outcome:
    """What one evaluation produced (small and serialisable).

    Attributes:
        status: ``"ok"``, ``"no solution"`` or ``"error"`` (the planner raised; ``message`` says how).
        cost: the motion duration [s]; inf without a motion.
        segments: the segment durations [s].
        lower_bound: LB_seq [s]; inf when a task pose has no IK node; nan when not computed (not asked, an
            error, or a planner without IK settings).
        wall_s: wall time of the plan [s] (the planner call: IK and motion planning).
        cpu_s: CPU time of the process during the plan and the bound [s].
        seed: the plan seed.
        planner: the planner's name.
        planner_version: the planner's version.
        stats: the planner's figures (JSON-able).
        message: why there is no motion, or the error.
        cache: ``{"hits": n, "misses": n}`` of the plan's cache lookups.
        record: the plan record with the sampled trajectory, when asked.
        tag: the job's tag.
    """

    status: str
    cost: float
    segments: list[float] = field(default_factory=list)
    lower_bound: float = math.nan
    wall_s: float = 0.0
    cpu_s: float = 0.0
    seed: int = 0
    planner: str = ""
    planner_version: str = ""
    stats: dict[str, Any] = field(default_factory=dict)
    message: str = ""
    cache: dict[str, int] = field(default_factory=lambda: {"hits": 0, "misses": 0})
    record: PlanRecord | None = None
    tag: Any = None

    @property
    def ok(self) -> bool:
        """True when a motion was found."""
        return self.status == "ok"

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (without the record)."""
        return {
            "status": self.status,
            "cost": float(self.cost),
            "segments": [float(s) for s in self.segments],
            "lower_bound": float(self.lower_bound),
            "wall_s": float(self.wall_s),
            "cpu_s": float(self.cpu_s),
            "seed": int(self.seed),
            "planner": self.planner,
            "planner_version": self.planner_version,
            "stats": self.stats,
            "message": self.message,
            "cache": dict(self.cache),
            "tag": self.tag,
        }


def plan_seed(user_seed: int, *content: Any) -> int:
    """The plan seed of one plan inside a study or an elimination.

    ``derive_rng(user_seed, *content)`` draws one integer in ``[0, 2**63 - 1)``: the seed depends on the
    user's seed and the plan's content (scene key, composition, planner, repeat...), never on the worker
    count, the engine or the order in which plans run.
    """
    from celltool.hashing import derive_rng

    return int(derive_rng(int(user_seed), *content).integers(0, 2**63 - 1))


# ------------------------------------------------------------------------------------------- worker state


class WorkerState:
    """What one process keeps between jobs: robots, plugin managers and caches, by description."""

    def __init__(self) -> None:
        self._robots: dict[RobotSpec, RobotModel] = {}
        self._pms: dict[tuple[str, ...], PluginManager] = {}
        self._caches: dict[CacheSpec, Cache] = {}
        self._preloaded = False

    def robot(self, spec: RobotSpec) -> RobotModel:
        """The robot model of ``spec`` (built once per process)."""
        if spec not in self._robots:
            from celltool.robot import resolve_robot

            self._robots[spec] = resolve_robot(
                composition=spec.composition, robot=spec.urdf, modules=spec.modules, endless=spec.endless
            )
        return self._robots[spec]

    def plugin_manager(self) -> PluginManager:
        """The plugin manager of this process's environment (built-ins, entry points, env selection)."""
        from celltool.plugins import ENV_DISABLE, ENV_LOAD, ENV_NO_AUTOLOAD

        # the plugin set depends on the selection variables and on what is importable
        key = (
            *(os.environ.get(name, "") for name in (ENV_LOAD, ENV_DISABLE, ENV_NO_AUTOLOAD)),
            *sys.path,
        )
        if key not in self._pms:
            from celltool.plugins import get_plugin_manager

            self._pms[key] = get_plugin_manager()
        return self._pms[key]

    def cache(self, spec: CacheSpec | None) -> Cache | None:
        """The open cache of ``spec`` (None: no cache)."""
        if spec is None or not spec.enabled:
            return None
        if spec not in self._caches:
            from celltool.cache import open_cache

            self._caches[spec] = open_cache(spec.directory, enabled=True, refresh=spec.refresh)
        return self._caches[spec]

    def preload(self) -> None:
        """Import the motion core once per process, so first-import time is not charged to one plan."""
        if self._preloaded:
            return
        import importlib

        from celltool.motion.cmaes import import_cma

        import_cma()  # pycma without its plotting and statistics imports
        for name in ("celltool.planning.context", "celltool.planning.search", "coal"):
            try:
                importlib.import_module(name)
            except ImportError:  # pragma: no cover - an optional dependency missing
                pass
        self._preloaded = True

    def close(self) -> None:
        """Close the caches this process opened."""
        for cache in self._caches.values():
            cache.close()
        self._caches.clear()


_STATE: WorkerState | None = None


def worker_state() -> WorkerState:
    """This process's :class:`WorkerState` (created on first use)."""
    global _STATE
    if _STATE is None:
        _STATE = WorkerState()
    return _STATE


def init_worker() -> None:
    """Executor initializer: build the worker state and import the motion core before the first job."""
    state = worker_state()
    state.preload()
    state.plugin_manager()


# ------------------------------------------------------------------------------------------- evaluation


def _describe_planner(pm: Any, name: str) -> str:
    """``planner 'x' of plugin 'p' (origin)`` for messages."""
    try:
        info = pm.component_info("planner", name)
    except CelltoolError:
        return f"planner {name!r}"
    return f"planner {name!r} of plugin {info.plugin!r} ({info.origin})"


def _is_builtin(pm: Any, name: str) -> bool:
    try:
        return str(pm.component_info("planner", name).origin) == "builtin"
    except CelltoolError:
        return False


def evaluate(
    job: EvalJob,
    *,
    pm: PluginManager | None = None,
    cache: Cache | None = None,
    robot: RobotModel | None = None,
    catch: bool = True,
) -> Outcome:
    """Plan ``job`` and return its outcome.

    Args:
        job: what to plan.
        pm: the plugin manager (default: this process's, from its environment).
        cache: an open cache to use instead of ``job.cache`` (the calling process's own).
        robot: the robot model of ``job.robot``, when the caller has built it already.
        catch: turn an exception raised inside the planner into an outcome with status ``"error"``
            (the default: one failing design never stops a study or an elimination). With False, a
            third-party planner's exception becomes a :class:`celltool.errors.PluginError` naming the
            planner, its plugin and its distribution, and a built-in planner's exception propagates
            unchanged (a celltool bug).

    Returns:
        The :class:`Outcome`. Input errors of the job itself (an unknown planner, invalid options, a
        malformed scene or composition) raise :class:`celltool.errors.CelltoolError`.
    """
    from celltool.api import MotionProblem, parse_options
    from celltool.planning.context import PlanContext
    from celltool.scene import Scene

    state = worker_state()
    state.preload()
    pm = pm if pm is not None else state.plugin_manager()
    planner_cls: Any = pm.get_planner(job.planner)
    options = (
        job.options
        if isinstance(job.options, planner_cls.Options)
        else parse_options(planner_cls.Options, job.options, component=f"planner {job.planner!r}")
    )
    scene = Scene.from_dict(job.scene, source="the job's scene")
    robot = robot if robot is not None else state.robot(job.robot)
    store = cache if cache is not None else state.cache(job.cache)
    seed = int(job.seed)
    problem = MotionProblem(robot=robot, scene=scene)
    context = PlanContext(problem, cache=store, seed=seed, pm=pm)
    base = {
        "seed": seed,
        "planner": planner_cls.name,
        "planner_version": str(planner_cls.version),
        "tag": job.tag,
    }
    cpu0 = time.process_time()
    start = time.perf_counter()
    try:
        result = planner_cls().plan(problem, options, context=context)
    except Exception as exc:
        wall = time.perf_counter() - start
        who = _describe_planner(pm, planner_cls.name)
        text = " ".join(str(exc).split())
        message = f"{who} raised {type(exc).__name__}{': ' + text if text else ''}"
        if not catch:
            if _is_builtin(pm, planner_cls.name):
                raise
            raise PluginError(message) from exc
        return Outcome(
            status=STATUS_ERROR,
            cost=math.inf,
            wall_s=wall,
            cpu_s=time.process_time() - cpu0,
            message=message,
            **base,
        )
    wall = time.perf_counter() - start
    lower = math.nan
    if job.lower_bound:
        from celltool.planning.bounds import sequence_lower_bound

        lower = float(sequence_lower_bound(context, options))
    # CPU of helper processes the planner ran for this plan (AIT*'s worker), which process_time misses
    cpu = time.process_time() - cpu0 + child_cpu(result.stats)
    record = None
    if job.keep_trajectory:
        from celltool.results import PlanRecord

        record = PlanRecord.from_result(
            result,
            planner=planner_cls.name,
            planner_version=planner_cls.version,
            options=options,
            seed=seed,
            wall_time_s=wall,
            dt=SAMPLE_DT,
        )
    return Outcome(
        status=str(result.status),
        cost=float(result.cost),
        segments=[float(s) for s in result.segments],
        lower_bound=lower,
        wall_s=float(wall),
        cpu_s=float(cpu),
        stats=dict(result.stats),
        message=result.message,
        cache={"hits": int(context.stats["cache_hits"]), "misses": int(context.stats["cache_misses"])},
        record=record,
        **base,
    )


def child_cpu(stats: Any) -> float:
    """``stats["child_cpu_s"]`` of a planner's result: the CPU time [s] of the helper processes it ran
    for the plan (0 when it ran none, or the value is not a finite non-negative number)."""
    try:
        value = float(stats.get("child_cpu_s", 0.0))
    except (TypeError, ValueError, AttributeError):
        return 0.0
    return value if math.isfinite(value) and value > 0.0 else 0.0


def options_dict(options: Any) -> dict[str, Any]:
    """Validated planner options as a plain dict (floats kept exactly, inf included)."""
    dump = getattr(options, "model_dump", None)
    return dict(dump(mode="python")) if callable(dump) else dict(options or {})

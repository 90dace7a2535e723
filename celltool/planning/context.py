"""The plan context: cached IK sets, batched checkers and cached edge evaluations of one plan.

A planner receives a :class:`PlanContext` for one motion problem (a robot and a scene). It provides:

- :meth:`PlanContext.ik`: the IK nodes of a task pose (the union over its alternative TCP frames,
  wrapped to [-pi, pi)), without the nodes that collide in the environments of the segments before and
  after the pose or whose static torque with the adjacent payloads exceeds ``tau_max``;
- :meth:`PlanContext.checker`: the batched checker of a segment (its obstacles and carried box);
- :meth:`PlanContext.vpsto_edge`: one VP-STO run between two configurations, with a dense validation of
  its result (the carried box included);
- :meth:`PlanContext.bound_edge`: the time-optimal trapezoid of a way at its exact bound ``T*`` (valid
  when it is free and within the torque limits);
- :meth:`PlanContext.direct_edge`: the direct joint-space path of a way timed by TOPP-RA;
- :meth:`PlanContext.retimed_edge`: the geometric path of another connection (a VP-STO run) timed by
  TOPP-RA;
- :meth:`PlanContext.best_valid`: the shortest of several connections of a way that passes the dense
  validator;
- :meth:`PlanContext.cached_edge`: any other cached connection (AIT* + TOPP-RA).

Caching. IK sets live in the cache namespace ``"ik"`` and edge evaluations in ``"edge"``; both keys are
*content* descriptions: the robot's key, the task frames or end points (joint values rounded to 1e-9
rad, so one node always hashes the same), the segment environment (:meth:`BatchChecker.describe`), the
solver options, the stage, the evaluating planner's label and version, and the seed. A repeated plan is
therefore served from the cache.

Determinism (the one randomness rule of planners). The context's ``seed`` is the plan seed
(``celltool plan --seed``, or the seed a study or elimination records for the plan). Every IK set and
edge evaluation draws its random numbers from its own generator, ``derive_rng(seed, namespace, key)``
(an IK set from the hash of its pose's frames, :func:`ik_rng`):
a result never depends on evaluation order, pruning or worker count, only on its content. This is
what makes the way pruning of the graph planners result-neutral. A planner's own stochastic parts use
:meth:`PlanContext.rng` (``derive_rng(seed, "plan", *labels)``); a planner has no other generator.

Counters (``stats``): ``connections_requested`` (edge evaluations asked for, cached or not), ``vpsto_runs`` (VP-STO runs
actually computed, not served from the cache), ``connections`` (other connections computed),
``validations``, ``cache_hits``, ``cache_misses``, ``ik_solutions`` (nodes per pose after filtering) and
``ik_raw`` (before filtering).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from celltool.api import MotionProblem, MotionResult, Status
from celltool.hashing import content_hash, derive_rng

if TYPE_CHECKING:  # pragma: no cover
    from celltool.cache import Cache
    from celltool.motion.check import BatchChecker
    from celltool.motion.ik import IKOptions
    from celltool.motion.retime import RetimeOptions
    from celltool.motion.trajectory import Trajectory
    from celltool.motion.validate import ValidationReport
    from celltool.motion.vpsto import VPSTOOptions
    from celltool.plugins import PluginManager
    from celltool.robot.model import RobotModel
    from celltool.scene import Scene

#: Version of the IK set computation (IK solve + filtering); part of every "ik" key. 2: the generator of a
#: pose's seeds derives from the plan seed and the pose's frames alone (:func:`raw_ik_solutions`), and the
#: IK backend is part of the key.
IK_VERSION = "2"
#: Version of the edge evaluation (VP-STO run + dense validation); part of every "edge" key.
EDGE_VERSION = "2"
#: Joint values in cache keys are rounded to this many decimals [rad].
KEY_DECIMALS = 9
#: Label of the deterministic connections every planner shares (the time-optimal trapezoid and the
#: TOPP-RA-timed direct path); part of their "edge" keys. Bump it when their results change.
CONNECTION_LABEL = "connection/1"
#: Default largest distance between the checked samples of a direct joint-space path [rad].
DIRECT_RESOLUTION = 0.005
#: Time step [s] of the batched check of the time-optimal trapezoid (:meth:`PlanContext.bound_edge`).
CHECK_DT = 1e-3
#: Waypoints, equally spaced by arc length, of the path :meth:`PlanContext.retimed_edge` gives TOPP-RA.
RETIME_WAYPOINTS = 32
#: Samples of the source trajectory the arc length of :meth:`PlanContext.retimed_edge` is measured on.
RETIME_SAMPLES = 2001


def key_array(q: Any) -> list[Any]:
    """Joint values as a nested list rounded to 1e-9 rad (for cache keys); ``-0.0`` becomes ``0.0``."""
    arr = np.round(np.asarray(q, dtype=float), KEY_DECIMALS) + 0.0
    return arr.tolist()


@dataclass
class EdgeEvaluation:
    """The result of one connection between two configurations.

    Attributes:
        T: duration of the returned trajectory [s] (inf when there is none).
        cost: its optimization cost ``T + 100 n_c`` [s] (inf when there is none).
        n_c: violating evaluation points of the returned trajectory (0 when valid).
        valid: True when the connection is feasible: the solver found a valid motion *and* it passed the
            dense validator (collision with the carried box, torque, limits).
        trajectory: the timed motion from the start to the end configuration (a
            :class:`celltool.Trajectory`), or None.
        via_points: (n_via - 1, nq) interior VP-STO nodes [rad] (warm starts), or None.
        iterations: solver iterations.
        evaluations: candidates evaluated (VP-STO) or validity checks (AIT*).
        stage: the stage label the caller gave (e.g. ``"graph"``, ``"feasibility"``, ``"optimize"``).
        message: why the connection is infeasible (empty when valid).
        extra: solver figures (JSON-able).
        key: the content hash of the evaluation's cache key (identifies it for :meth:`PlanContext.accept`).
    """

    T: float
    cost: float
    n_c: int
    valid: bool
    trajectory: Trajectory | None = None
    via_points: np.ndarray | None = None
    iterations: int = 0
    evaluations: int = 0
    stage: str = ""
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    key: str = ""

    @classmethod
    def infeasible(cls, message: str, *, stage: str = "", **extra: Any) -> EdgeEvaluation:
        return cls(math.inf, math.inf, 0, False, stage=stage, message=message, extra=dict(extra))


class OffsetTrajectory:
    """A trajectory shifted by a constant joint offset (whole turns of endless joints).

    Args:
        base: the trajectory to shift.
        offset: (nq,) constant added to every position [rad]; velocities and accelerations are unchanged.
    """

    def __init__(self, base: Trajectory, offset: np.ndarray) -> None:
        self.base = base
        self.offset = np.asarray(offset, dtype=float).reshape(int(base.nq))

    @property
    def duration(self) -> float:
        """Duration [s]."""
        return float(self.base.duration)

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.base.nq)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations at times ``t`` (each (n, nq))."""
        q, qd, qdd = self.base.sample(t)
        return q + self.offset[None, :], qd, qdd


def dedupe_wrapped(Q: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Drop configurations equal to an earlier one modulo 2 pi (``max_k |wrap(q_i,k - q_j,k)| < tol``).

    Args:
        Q: (k, nq) configurations [rad].
        tol: tolerance [rad].

    Returns:
        (k', nq) the first representative of each class, in input order.
    """
    from celltool.motion.ik_compiled import dedupe

    Q = np.asarray(Q, dtype=float).reshape(-1, Q.shape[-1] if np.ndim(Q) else 0)
    if Q.shape[0] <= 1:
        return Q
    return Q[dedupe(Q, tol, kept_first=False)]  # compiled: no (k, k, nq) difference array


def ik_rng(seed: int, frames: Any) -> np.random.Generator:
    """The generator of the IK seeds of one task pose: ``derive_rng(seed, "ik", hash of its frames)``.

    It depends on the plan seed and the pose's frames (rounded as in every key) only, not on the robot
    or the segment environments, so the elimination's IK stage, which solves before it builds a robot
    model, draws exactly the seeds the plan context draws.
    """
    arr = np.ascontiguousarray(np.asarray(frames, dtype=float))
    return derive_rng(int(seed), "ik", _frames_digest(arr.tobytes(), arr.shape))


@lru_cache(maxsize=4096)
def _frames_digest(data: bytes, shape: tuple[int, ...]) -> str:
    """The content hash of a pose's frames (rounded as in every key), memoized: a run solves the same
    few task poses for thousands of robots."""
    frames = np.frombuffer(data, dtype=float).reshape(shape)
    return content_hash([key_array(f) for f in frames])


def raw_ik_solutions(solver: Any, scene: Scene, i: int, seed: int) -> np.ndarray:
    """The IK solutions of task pose ``i`` before any collision or torque filter.

    Args:
        solver: a :class:`celltool.motion.ik.InverseKinematics` of the robot.
        scene: the scene.
        i: task pose index.
        seed: the plan seed.

    Returns:
        (k, nq) solutions wrapped to [-pi, pi) and deduplicated (:func:`dedupe_wrapped`), in the solver's
        deterministic order [rad].
    """
    from celltool.motion.ways import wrap

    frames = [np.asarray(f, dtype=float) for f in scene.poses[int(i)].frames]
    Q = np.asarray(solver.solve(frames, ik_rng(seed, frames)), dtype=float).reshape(-1, solver.nq)
    return dedupe_wrapped(wrap(Q))


def static_violations(checker: BatchChecker, Q: np.ndarray) -> np.ndarray:
    """Which configurations collide, leave their limits or need more than ``tau_max`` at rest.

    Args:
        checker: a :class:`celltool.motion.check.BatchChecker` (its payload counts for the torques).
        Q: (B, nq) configurations [rad].

    Returns:
        (B,) bool.
    """
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    n = Q.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    zero = np.zeros_like(Q)
    return np.asarray(checker.violations(Q, zero, zero), dtype=bool)


class PlanContext:
    """Cached IK sets, checkers and edge evaluations for one motion problem.

    Args:
        problem: the robot and the scene.
        cache: a :class:`celltool.cache.Cache`, or None for no disk cache (results are still memoized
            within this context).
        seed: the plan seed (every IK set, edge evaluation and :meth:`rng` derives its generator from it).
        ik_options: :class:`celltool.motion.ik.IKOptions` used when a planner asks for IK without its own
            (None: the defaults).
        pm: the plugin manager of the calling command (planners may look other components up in it), or None.
        n_threads: threads for pinocchio's batched calls in the checkers.

    Attributes:
        stats: the counters listed in the module docstring.
    """

    def __init__(
        self,
        problem: MotionProblem,
        *,
        cache: Cache | None = None,
        seed: int = 0,
        ik_options: IKOptions | None = None,
        pm: PluginManager | None = None,
        n_threads: int = 1,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise TypeError(f"the plan seed must be an integer, not {type(seed).__name__}")
        self.problem = problem
        self.robot: RobotModel = problem.robot
        self.scene: Scene = problem.scene
        self.cache = cache
        self.seed = int(seed)
        self.ik_options = ik_options
        self.pm = pm
        self.n_threads = int(n_threads)
        self._checkers: dict[int, BatchChecker] = {}
        self._ik: dict[str, np.ndarray] = {}
        self._edges: dict[str, EdgeEvaluation] = {}
        self._verdicts: dict[str, dict[str, Any]] = {}
        self.stats: dict[str, Any] = {
            "connections_requested": 0,
            "vpsto_runs": 0,
            "connections": 0,
            "validations": 0,
            "cache_hits": 0,
            "cache_misses": 0,
            "ik_solutions": [None] * self.scene.n_poses,
            "ik_raw": [None] * self.scene.n_poses,
        }

    # ------------------------------------------------------------------ cache plumbing

    def _cached(
        self,
        namespace: str,
        key: dict[str, Any],
        compute: Callable[[], Any],
        memo: dict[str, Any],
        digest: str | None = None,
    ) -> Any:
        """``compute()`` once per key: from the memo, else from the disk cache, else computed and stored.
        ``digest`` is ``content_hash(key)`` when the caller has it already (it is computed otherwise)."""
        digest = content_hash(key) if digest is None else digest
        if digest in memo:
            return memo[digest]
        value: Any = None
        if self.cache is not None:
            from celltool.cache import MISSING

            value = self.cache.get(namespace, key)
            if value is MISSING:
                self.stats["cache_misses"] += 1
                value = None
            else:
                self.stats["cache_hits"] += 1
        if value is None:
            value = compute()
            if self.cache is not None:
                self.cache.set(namespace, key, value)
        memo[digest] = value
        return value

    def rng_for(self, namespace: str, key: dict[str, Any], digest: str | None = None) -> np.random.Generator:
        """The generator of one job: ``derive_rng(seed, namespace, content_hash(key))`` (``digest`` is
        ``content_hash(key)`` when the caller has it already)."""
        return derive_rng(self.seed, namespace, content_hash(key) if digest is None else digest)

    def rng(self, *labels: str | int) -> np.random.Generator:
        """A generator for a planner's own stochastic part: ``derive_rng(seed, "plan", *labels)``.

        Give each independent part its own labels (e.g. the planner name and a stage); the same
        labels always give the same stream for the same plan seed.
        """
        return derive_rng(self.seed, "plan", *labels)

    # ------------------------------------------------------------------ checkers

    @property
    def endless(self) -> np.ndarray:
        """(nq,) bool: joints without position limits."""
        return ~(np.isfinite(self.robot.q_lower) | np.isfinite(self.robot.q_upper))

    def checker(self, k: int) -> BatchChecker:
        """The :class:`celltool.motion.check.BatchChecker` of segment ``k`` (memoized).

        Its obstacles are ``scene.segment_obstacles(k)`` and its payload ``scene.payload(k)``.
        """
        k = int(k)
        if k not in self._checkers:
            from celltool.motion.check import BatchChecker

            self._checkers[k] = BatchChecker(
                self.robot, self.scene.segment_obstacles(k), self.scene.payload(k), n_threads=self.n_threads
            )
        return self._checkers[k]

    def adjacent_segments(self, i: int) -> list[int]:
        """Segments that start or end at task pose ``i`` (``i - 1`` and ``i`` when they exist)."""
        return [k for k in (int(i) - 1, int(i)) if 0 <= k < self.scene.n_segments]

    # ------------------------------------------------------------------ IK

    def _ik_options(self, options: IKOptions | None) -> IKOptions:
        from celltool.motion.ik import IKOptions

        if options is not None:
            return options
        return self.ik_options if self.ik_options is not None else IKOptions()

    def ik_key(self, i: int, options: IKOptions | None = None) -> dict[str, Any]:
        """The content key of the IK set of task pose ``i``."""
        from celltool.motion.ik import default_backend

        pose = self.scene.poses[int(i)]
        return {
            "robot": self.robot.key,
            "frames": [key_array(f) for f in pose.frames],
            "ik": self._ik_options(options),
            "filter": [self.checker(k).describe() for k in self.adjacent_segments(i)],
            "backend": default_backend(),
            "seed": self.seed,
            "version": IK_VERSION,
        }

    def ik(self, i: int, options: IKOptions | None = None) -> np.ndarray:
        """The filtered IK nodes of task pose ``i``.

        Args:
            i: task pose index (0-based).
            options: :class:`celltool.motion.ik.IKOptions`, or None for the context's.

        Returns:
            (k, nq) joint values [rad] wrapped to [-pi, pi) (k may be 0: the pose is unreachable), in the
            solver's deterministic order, free of collisions and static-torque violations in the
            environments of the adjacent segments.
        """
        opts = self._ik_options(options)
        key = self.ik_key(i, opts)

        def compute() -> dict[str, Any]:
            from celltool.motion.ik import InverseKinematics

            Q = raw_ik_solutions(InverseKinematics(self.robot, opts), self.scene, i, self.seed)
            raw = Q.shape[0]
            if Q.shape[0]:
                bad = np.zeros(Q.shape[0], dtype=bool)
                for k in self.adjacent_segments(i):
                    bad |= static_violations(self.checker(k), Q)
                Q = Q[~bad]
            return {"nodes": Q, "raw": raw}

        value = self._cached("ik", key, compute, self._ik)
        nodes = np.asarray(value["nodes"], dtype=float).reshape(-1, self.robot.nq)
        self.stats["ik_solutions"][int(i)] = int(nodes.shape[0])
        self.stats["ik_raw"][int(i)] = int(value["raw"])
        return nodes

    # ------------------------------------------------------------------ edges

    def edge_key(
        self,
        k: int,
        qs: np.ndarray,
        q_end: np.ndarray,
        options: Any,
        *,
        stage: str,
        planner: str,
        extra: Any = None,
    ) -> dict[str, Any]:
        """The content key of one connection of segment ``k`` from ``qs`` to ``q_end``.

        Args:
            k: segment index.
            qs: (nq,) start [rad].
            q_end: (nq,) end value of the way [rad] (unwrapped).
            options: the solver options (a pydantic model or JSON-able description).
            stage: the stage label.
            planner: the evaluating planner's label and version, e.g. ``"ik-graph/1"``.
            extra: anything else the result depends on (a warm start...), JSON-able.
        """
        return {
            "robot": self.robot.key,
            "segment": self.checker(k).describe(),
            "qs": key_array(qs),
            "qe": key_array(q_end),
            "options": options,
            "stage": stage,
            "planner": planner,
            "extra": extra,
            "seed": self.seed,
            "version": EDGE_VERSION,
        }

    def validate(self, k: int, trajectory: Trajectory) -> ValidationReport:
        """Dense validation of a trajectory of segment ``k`` (carried box included), not cached.

        Returns:
            The :class:`celltool.motion.validate.ValidationReport`.
        """
        from celltool.motion.validate import validate_trajectory

        self.stats["validations"] += 1
        return validate_trajectory(trajectory, self.checker(k))

    def accept(self, k: int, evaluation: EdgeEvaluation) -> bool:
        """Whether a valid edge evaluation of segment ``k`` also passes the dense validator (cached).

        The validator (:func:`celltool.motion.validate.validate_trajectory`) samples the trajectory at
        1 ms steps (at least 2000 samples) and checks limits, torques with the carried box, and
        collisions with the coal reference. The answer is cached in the ``"edge"`` namespace under the
        evaluation's key, and an evaluation that fails is marked invalid in place (``valid = False``,
        ``T = inf``, ``message`` says why).
        """
        trajectory = evaluation.trajectory
        if not evaluation.valid or trajectory is None:
            return False

        def compute() -> dict[str, Any]:
            report = self.validate(k, trajectory)
            return {"ok": bool(report.ok), "message": str(report.message)}

        if evaluation.key:
            key = {"validate": evaluation.key, "version": EDGE_VERSION}
            verdict = self._cached("edge", key, compute, self._verdicts)
        else:
            verdict = compute()
        if not verdict["ok"]:
            evaluation.valid = False
            evaluation.T = math.inf
            evaluation.message = f"dense validation failed: {verdict['message']}"
        return bool(verdict["ok"])

    def vpsto_edge(
        self,
        k: int,
        qs: np.ndarray,
        q_end: np.ndarray,
        options: VPSTOOptions,
        *,
        stage: str,
        planner: str,
        warm_start: np.ndarray | None = None,
    ) -> EdgeEvaluation:
        """One cached VP-STO run of segment ``k`` from ``qs`` to ``q_end``, densely validated.

        Args:
            k: segment index (its checker supplies obstacles and payload).
            qs: (nq,) start [rad], possibly unwrapped.
            q_end: (nq,) end value of the way [rad].
            options: :class:`celltool.motion.vpsto.VPSTOOptions`.
            stage: stage label (part of the key).
            planner: the evaluating planner's label and version (part of the key).
            warm_start: optional (n_via - 1, nq) initial via-points [rad] (part of the key).

        Returns:
            The :class:`EdgeEvaluation`; ``valid`` means VP-STO found a valid motion (checked on its
            evaluation grid and re-checked at ``dense_factor * n_eval`` points with the batched checker);
            ``T`` is then its duration, else inf. Before a planner returns an evaluation as part of a
            motion it confirms it with :meth:`accept` (the independent dense validator).
        """
        qs = np.asarray(qs, dtype=float)
        q_end = np.asarray(q_end, dtype=float)
        warm = None if warm_start is None else key_array(warm_start)
        key = self.edge_key(k, qs, q_end, options, stage=stage, planner=planner, extra={"warm_start": warm})
        digest = content_hash(key)  # the memo's key, the run's generator and the evaluation's key
        self.stats["connections_requested"] += 1

        def compute() -> EdgeEvaluation:
            from celltool.motion import vpsto

            self.stats["vpsto_runs"] += 1
            res = vpsto.optimize(
                qs,
                q_end,
                self.robot.v_max,
                self.robot.a_max,
                self.checker(k).violations,
                options,
                self.rng_for("edge", key, digest),
                warm_start=None if warm_start is None else np.asarray(warm_start, dtype=float),
            )
            valid = bool(res.valid)
            return EdgeEvaluation(
                T=float(res.T) if valid else math.inf,
                cost=float(res.cost),
                n_c=int(res.n_c),
                valid=valid,
                trajectory=res.trajectory,
                via_points=np.asarray(res.via_points, dtype=float),
                iterations=int(res.iterations),
                evaluations=int(res.evaluations),
                stage=stage,
                message="" if valid else f"VP-STO found no valid motion ({res.n_c} violating points)",
                extra={"stop_reason": str(res.stop_reason), "best_T": float(res.T)},
                key=digest,
            )

        return self._cached("edge", key, compute, self._edges, digest)

    def bound_edge(self, k: int, qs: np.ndarray, q_end: np.ndarray) -> EdgeEvaluation:
        """The time-optimal motion of the way, when it is valid: the synchronized trapezoid at ``T*``.

        Every joint follows its trapezoidal (or triangular) velocity profile at full acceleration and
        all end together at the exact rest-to-rest minimum time ``T*`` of the way
        (:class:`celltool.motion.trajectory.SynchronizedTrapezoid`). Nothing is faster, so when this
        motion is free of collisions and within the torque limits (checked with the segment's batched
        checker every :data:`CHECK_DT`; confirm it with :meth:`accept`) it is the best connection of the
        way. Deterministic and cached (stage ``"bound"``, shared by every planner).

        Returns:
            The :class:`EdgeEvaluation` (``valid`` when the batched check passes).
        """
        qs = np.asarray(qs, dtype=float)
        q_end = np.asarray(q_end, dtype=float)
        key = self.edge_key(k, qs, q_end, {"check_dt": CHECK_DT}, stage="bound", planner=CONNECTION_LABEL)

        def compute(_rng: np.random.Generator) -> EdgeEvaluation:
            from celltool.motion.trajectory import SynchronizedTrapezoid

            traj = SynchronizedTrapezoid(qs, q_end, self.robot.v_max, self.robot.a_max)
            if not self.batch_valid(k, traj):
                return EdgeEvaluation.infeasible(
                    "the time-optimal trapezoid collides or breaks a torque limit", stage="bound"
                )
            T = float(traj.duration)
            return EdgeEvaluation(
                T, T, 0, True, trajectory=traj, stage="bound", extra={"connection": "bound"}
            )

        return self.cached_edge(key, compute)

    def direct_edge(
        self, k: int, qs: np.ndarray, q_end: np.ndarray, retime_options: RetimeOptions, resolution: float
    ) -> EdgeEvaluation:
        """The direct joint-space path of the way timed by TOPP-RA, when it is collision-free (cached).

        The straight line from ``qs`` to ``q_end`` is checked with the segment's batched checker (carried
        box included) at most ``resolution`` rad apart; when it is free, TOPP-RA times it under the
        velocity, acceleration and torque limits and the timed motion is re-checked every
        ``retime_options.check_dt``. Deterministic (stage ``"direct-toppra"``, shared by every
        planner); confirm a valid result with :meth:`accept`.

        Args:
            k: segment index.
            qs: (nq,) start [rad]; q_end: (nq,) end value of the way [rad].
            retime_options: :class:`celltool.motion.retime.RetimeOptions`.
            resolution: largest joint-space distance between the checked samples of the line [rad].
        """
        qs = np.asarray(qs, dtype=float)
        q_end = np.asarray(q_end, dtype=float)
        key = self.edge_key(
            k,
            qs,
            q_end,
            {"resolution": resolution, "retime": retime_options},
            stage="direct-toppra",
            planner=CONNECTION_LABEL,
        )
        return self.cached_edge(key, lambda _rng: self._direct(k, qs, q_end, retime_options, resolution))

    def _direct(
        self, k: int, qs: np.ndarray, q_end: np.ndarray, retime_options: RetimeOptions, resolution: float
    ) -> EdgeEvaluation:
        from celltool.motion import aitstar, retime

        checker = self.checker(k)
        stage = "direct-toppra"
        if float(np.linalg.norm(q_end - qs)) == 0.0:
            traj = retime.RetimedTrajectory.at_rest(qs)
            return EdgeEvaluation(
                0.0, 0.0, 0, True, trajectory=traj, stage=stage, extra={"connection": "direct"}
            )
        if not aitstar.segments_free(checker, qs[None, :], q_end[None, :], resolution)[0]:
            return EdgeEvaluation.infeasible("the direct path collides", stage=stage, connection="direct")
        # A straight line stays straight however it is refined: a collision of the timed motion is final.
        timing = retime_options.model_copy(update={"max_refinements": 0})
        traj = retime.retime_checked(np.stack([qs, q_end]), self.robot, checker, checker.payload, timing)
        if traj is None:
            return EdgeEvaluation.infeasible(
                "TOPP-RA could not time the direct path collision-free", stage=stage, connection="direct"
            )
        T = float(traj.duration)
        return EdgeEvaluation(
            T, T, 0, True, trajectory=traj, stage=stage, extra={"connection": "direct", "waypoints": 2}
        )

    def retimed_edge(self, k: int, source: EdgeEvaluation, retime_options: RetimeOptions) -> EdgeEvaluation:
        """The geometric path of ``source`` (a VP-STO run of segment ``k``) timed by TOPP-RA (cached).

        VP-STO's motions are splines with equal segment durations, so a joint that should accelerate,
        cruise at its limit and brake cannot: its durations stay above the way's exact bound ``T*``
        (by the spline bound of :mod:`celltool.motion.vpsto_bound`, 2-3 % on long base turns). TOPP-RA
        finds the fastest timing of the same path under the velocity, acceleration and torque limits,
        which is never slower than VP-STO's own timing up to its grid. The source trajectory is sampled
        at :data:`RETIME_SAMPLES` instants, :data:`RETIME_WAYPOINTS` waypoints equally spaced by arc
        length are taken from it, and :func:`celltool.motion.retime.retime_checked` times them and
        re-checks the timed motion every ``retime_options.check_dt`` (collisions with the carried box,
        position limits), refining the path where it strays. A deterministic function of the source's
        content key (stage ``"vpsto-toppra"``); confirm a valid result with :meth:`accept`.

        Only a source with a trajectory and no violating evaluation point (``n_c == 0``) is retimed;
        whether the dense validator has rejected the source does not matter (the result depends on the
        source's content alone, never on the order of the evaluations).

        Args:
            k: segment index.
            source: the connection whose path is retimed (its ``key`` identifies it).
            retime_options: :class:`celltool.motion.retime.RetimeOptions`.

        Returns:
            The :class:`EdgeEvaluation` (``extra["connection"] = "vpsto-toppra"``, ``extra["source_T"]``
            the source's duration), infeasible when the source has no usable path or TOPP-RA cannot
            time it collision-free.
        """
        stage = "vpsto-toppra"
        if source.trajectory is None or source.n_c != 0 or not source.key:
            self.stats["connections_requested"] += 1
            return EdgeEvaluation.infeasible(
                "the source connection has no valid path to retime", stage=stage, connection=stage
            )
        key = {
            "source": source.key,
            "retime": retime_options,
            "waypoints": RETIME_WAYPOINTS,
            "samples": RETIME_SAMPLES,
            "stage": stage,
            "planner": CONNECTION_LABEL,
            "version": EDGE_VERSION,
        }
        trajectory = source.trajectory
        source_T = float(source.extra.get("best_T", source.T))

        def compute(_rng: np.random.Generator) -> EdgeEvaluation:
            from celltool.motion import retime

            T0 = float(trajectory.duration)
            q = np.asarray(trajectory.sample(np.linspace(0.0, T0, RETIME_SAMPLES))[0], dtype=float)
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
            if arc[-1] <= 0.0:
                traj = retime.RetimedTrajectory.at_rest(q[0])
                return EdgeEvaluation(
                    0.0, 0.0, 0, True, trajectory=traj, stage=stage, extra={"connection": stage}
                )
            u = np.linspace(0.0, float(arc[-1]), RETIME_WAYPOINTS)
            W = np.stack([np.interp(u, arc, q[:, j]) for j in range(q.shape[1])], axis=1)
            checker = self.checker(k)
            traj = retime.retime_checked(W, self.robot, checker, checker.payload, retime_options)
            if traj is None:
                return EdgeEvaluation.infeasible(
                    "TOPP-RA could not time the path collision-free", stage=stage, connection=stage
                )
            T = float(traj.duration)
            return EdgeEvaluation(
                T, T, 0, True, trajectory=traj, stage=stage, extra={"connection": stage, "source_T": source_T}
            )

        return self.cached_edge(key, compute)

    def batch_valid(self, k: int, trajectory: Trajectory) -> bool:
        """Whether a trajectory of segment ``k`` passes the batched checker every :data:`CHECK_DT`
        (collisions with the carried box, torques, position limits; at least 200 samples)."""
        n = max(200, int(math.ceil(float(trajectory.duration) / CHECK_DT)) + 1)
        q, qd, qdd = trajectory.sample(np.linspace(0.0, float(trajectory.duration), n))
        return not bool(np.any(self.checker(k).violations(q, qd, qdd)))

    def best_valid(
        self,
        k: int,
        candidates: Sequence[Callable[[], EdgeEvaluation | None]],
        lower: float = 0.0,
        *,
        confirm: bool = True,
    ) -> EdgeEvaluation | None:
        """The shortest of several connections of one way that passes the dense validator.

        The candidates are evaluated in order; one that is valid and reaches ``lower`` (the way's exact
        bound ``T*``: nothing can be shorter) and passes :meth:`accept` ends the evaluation at once, so
        put the cheapest candidates first. The others are confirmed with :meth:`accept` in ascending
        duration (stable) until one passes.

        Args:
            k: segment index.
            candidates: callables returning an :class:`EdgeEvaluation` (or None for "not tried").
            lower: the way's exact lower bound [s].
            confirm: False skips :meth:`accept`: the shortest candidate valid for its own (batched)
                checks is returned, and the caller confirms it when it uses it (the graph planners
                confirm the edges of their path; a rejected evaluation is marked invalid in place, so a
                second call returns the next one).

        Returns:
            The shortest (confirmed) evaluation, or None when no candidate is valid.
        """
        found: list[EdgeEvaluation] = []
        for make in candidates:
            ev = make()
            if ev is None or not ev.valid:
                continue
            if ev.T <= lower * (1.0 + 1e-9) and (not confirm or self.accept(k, ev)):
                return ev
            found.append(ev)
        for ev in sorted(found, key=lambda e: e.T):
            if not confirm or self.accept(k, ev):
                return ev
        return None

    def cached_edge(
        self, key: dict[str, Any], compute: Callable[[np.random.Generator], EdgeEvaluation]
    ) -> EdgeEvaluation:
        """A cached connection of another kind (e.g. AIT* + TOPP-RA), keyed by :meth:`edge_key`.

        Args:
            key: the content key (build it with :meth:`edge_key`).
            compute: ``compute(rng) -> EdgeEvaluation`` with the connection's own generator.
        """
        self.stats["connections_requested"] += 1
        digest = content_hash(key)  # the memo's key, the generator's and the evaluation's

        def run() -> EdgeEvaluation:
            self.stats["connections"] += 1
            ev = compute(self.rng_for("edge", key, digest))
            ev.key = digest
            return ev

        return self._cached("edge", key, run, self._edges, digest)

    # ------------------------------------------------------------------ results

    def result(
        self,
        segments: list[tuple[EdgeEvaluation, np.ndarray]],
        start: np.ndarray,
        stats: dict[str, Any],
    ) -> MotionResult:
        """Assemble the :class:`MotionResult` of a complete motion.

        Args:
            segments: per segment, the chosen edge evaluation and the (nq,) start value its trajectory
                was computed from [rad] (the actual, unwrapped start may differ by whole turns of endless
                joints: the trajectory is shifted accordingly).
            start: (nq,) the actual start configuration at the first task pose [rad].
            stats: planner figures to report (the context's counters are added).

        Returns:
            An OK result: cost = sum of segment durations, unwrapped waypoints (n_p, nq) and a
            :class:`celltool.motion.trajectory.PiecewiseTrajectory` whose segment durations equal
            ``segments``.
        """
        from celltool.motion.trajectory import PiecewiseTrajectory

        q = np.asarray(start, dtype=float).copy()
        waypoints = [q.copy()]
        trajs: list[Trajectory] = []
        durations = []
        for k, (ev, q_from) in enumerate(segments):
            if ev.trajectory is None:
                raise ValueError(f"segment {k} of the motion has no trajectory")
            offset = q - np.asarray(q_from, dtype=float)
            traj: Trajectory = (
                ev.trajectory if not np.any(offset) else OffsetTrajectory(ev.trajectory, offset)
            )
            trajs.append(traj)
            durations.append(float(ev.T))
            q_end = traj.sample(np.array([traj.duration]))[0][0]
            q = q_end
            waypoints.append(q.copy())
        all_stats = dict(self.public_stats())
        all_stats.update(stats)
        return MotionResult(
            status=Status.OK,
            cost=float(sum(durations)),
            segments=durations,
            waypoints=np.array(waypoints),
            trajectory=PiecewiseTrajectory(trajs) if trajs else None,
            stats=all_stats,
        )

    def no_solution(self, message: str, stats: dict[str, Any]) -> MotionResult:
        """A NO_SOLUTION result (cost inf) with the context's counters and ``stats``."""
        all_stats = dict(self.public_stats())
        all_stats.update(stats)
        return MotionResult.no_solution(message, **all_stats)

    def public_stats(self) -> dict[str, Any]:
        """The counters as JSON-able values."""
        return {k: (list(v) if isinstance(v, list) else v) for k, v in self.stats.items()}


def require_context(context: object) -> PlanContext:
    """``context`` itself when it is a :class:`PlanContext` (what a planner's ``plan`` receives).

    Raises:
        TypeError: anything else (a planner needs the context the host builds: it holds the plan
            seed and the cache).
    """
    if not isinstance(context, PlanContext):
        raise TypeError(
            f"a planner needs a celltool.PlanContext (its seed, cache and plugin manager), "
            f"got {type(context).__name__}; build one with PlanContext(problem, seed=...)"
        )
    return context

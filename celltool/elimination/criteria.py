"""Elimination criteria: the contract and the built-in chain.

A criterion is a registered component (kind ``"criterion"``, hook ``celltool_register_criteria``) with a
kebab-case ``name``, a ``version`` (part of every result key: bump it whenever its verdicts change), an
``Options`` model, a documented ``cost`` (a sentence: what it costs per composition and what it builds)
and ``needs_model`` (False: it works from module data alone and never builds a robot model). It is
constructed once per worker process with its validated options and the :class:`Setup` of the run, and
answers :meth:`Criterion.check` for a list of :class:`Candidate` s (a block of the design space; a
criterion vectorises over the block where it can) with one :class:`Verdict` each.

Handing on. ``Candidate.data`` travels along the chain: a criterion may read what earlier ones stored
and store what later ones can reuse. The built-in ones use these keys:

- ``"kinematics"`` (:class:`celltool.elimination.geometry.Kinematics`): joint placements from module
  data (stored by the first geometric criterion that needs them);
- ``"robot"`` (:class:`celltool.robot.model.RobotModel`) and ``"context"``: the plan context of the
  composition's plan (``PlanContext(seed=<the plan seed>)``, with the run's cache), built lazily by
  :meth:`Candidate.context`;
- ``"ik_raw"``: per task pose tested for collisions (every pose, for a composition that passed), the IK
  solutions (deduplicated, wrapped) and which of them are free of collision; ``"ik"``: per task pose, the nodes that also hold the adjacent payloads within the torque
  limits. The payload criterion stores these final node sets in the plan context under the context's
  own IK key (memo and disk cache), so the bound and the planner reuse them and never solve IK again.

The default chain, cheapest first: ``motors`` (applied by the design space itself), ``reach``,
``wrist-centre``, ``rank`` (module data only), ``ik``, ``payload`` (robot model, IK pose by pose).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from celltool.api import Criterion, Options

__all__ = ["Criterion", "Candidate", "Setup", "Verdict", "PASS", "BUILTIN_CRITERIA", "DEFAULT_CHAIN"]

#: The default chain, in order (after the design space's own motor floor).
DEFAULT_CHAIN = ("motors", "reach", "wrist-centre", "rank", "ik", "payload")
#: Slack of the geometric bounds [m]: the IK accepts a solution within 1e-4 of the pose.
GEOMETRY_TOL = 1e-3
#: Cache namespace of the IK stage's per-pose results.
IK_STAGE_NAMESPACE = "elim-ik"


@dataclass(frozen=True)
class Verdict:
    """A criterion's answer for one composition: ``passed``, and why not (``reason``, one line)."""

    passed: bool
    reason: str = ""


PASS = Verdict(True)


@dataclass
class Setup:
    """What every criterion of one run knows.

    Attributes:
        scene: the :class:`celltool.scene.Scene`.
        library: the :class:`celltool.robot.modules.ModuleLibrary` of the design space.
        planner: the planner's name.
        planner_options: the planner's validated options (their ``ik`` and ``max_nodes`` select the IK
            nodes the planner will use: the IK criteria compute exactly those).
        cache: a :class:`celltool.cache.Cache`, or None.
        plan_seed: composition text -> the seed of its plan (and of its plan context).
        pm: the plugin manager, or None.
    """

    scene: Any
    library: Any
    planner: str
    planner_options: Any
    cache: Any
    plan_seed: Callable[[str], int]
    pm: Any = None


@dataclass
class Candidate:
    """One composition on its way through the chain.

    Attributes:
        rank: its index in the design space.
        composition: the :class:`celltool.robot.composition.Composition`.
        setup: the run's :class:`Setup`.
        data: what criteria hand on to later ones (see the module docstring).
    """

    rank: int
    composition: Any
    setup: Setup
    data: dict[str, Any] = field(default_factory=dict)

    @property
    def text(self) -> str:
        return str(self.composition.text)

    @property
    def seed(self) -> int:
        """The plan seed of this composition."""
        if "seed" not in self.data:
            self.data["seed"] = int(self.setup.plan_seed(self.text))
        return int(self.data["seed"])

    def robot(self) -> Any:
        """The robot model (built once, on first use)."""
        if "robot" not in self.data:
            from celltool.robot import build_robot

            self.data["robot"] = build_robot(self.composition, self.setup.library)
        return self.data["robot"]

    def context(self) -> Any:
        """The plan context of this composition's plan (built once, on first use)."""
        if "context" not in self.data:
            from celltool.api import MotionProblem
            from celltool.planning.context import PlanContext

            problem = MotionProblem(robot=self.robot(), scene=self.setup.scene)
            self.data["context"] = PlanContext(
                problem, cache=self.setup.cache, seed=self.seed, pm=self.setup.pm
            )
        return self.data["context"]

    def ik_options(self) -> Any:
        """The planner's IK options (None: the context's defaults), as the planner passes them."""
        return getattr(self.setup.planner_options, "ik", None)


def describe_criterion(cls: Any, options: Options) -> dict[str, Any]:
    """``{"name", "version", "options", "cost"}`` of a criterion (the result file's ``chain`` entries)."""
    return {
        "name": cls.name,
        "version": cls.version,
        "options": options.model_dump(mode="json"),
        "cost": cls.cost,
    }


# ---------------------------------------------------------------------------- module-data criteria


def _kinematics(c: Candidate) -> Any:
    if "kinematics" not in c.data:
        from celltool.elimination.geometry import ChainGeometry

        geo = _GEOMETRY.get(id(c.setup.library))
        if geo is None or geo.library is not c.setup.library:
            geo = ChainGeometry(c.setup.library)
            _GEOMETRY.clear()
            _GEOMETRY[id(c.setup.library)] = geo
        c.data["kinematics"] = geo.kinematics(c.composition.ids)
    return c.data["kinematics"]


_GEOMETRY: dict[int, Any] = {}


def _pose_arrays(scene: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Task positions (n_p, 3), every alternative frame (n_f, 4, 4) and its pose index (n_f,)."""
    positions = np.array([p.position for p in scene.poses], dtype=float).reshape(-1, 3)
    frames = [np.asarray(f, dtype=float) for p in scene.poses for f in p.frames]
    owner = np.array([i for i, p in enumerate(scene.poses) for _ in p.frames], dtype=np.intp)
    return positions, np.array(frames).reshape(-1, 4, 4), owner


class _Builtin:
    """What every built-in criterion keeps: its validated options and the run's set-up."""

    def __init__(self, options: Any, setup: Setup) -> None:
        self.options = options
        self.setup = setup


class MotorCountOptions(Options):
    """Options of ``motors``: ``min_motors``, the fewest actuated joints a composition may have."""

    min_motors: int = Field(default=4, ge=0, le=64)


class MotorCount(_Builtin):
    """At least ``min_motors`` motors. The design space applies this bound itself when it is built
    (``DesignSpace(min_motors=...)``), so the compositions below it are never enumerated; the check
    here only guards a space built otherwise."""

    name: ClassVar[str] = "motors"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = MotorCountOptions
    cost: ClassVar[str] = "none: applied by the design space's counting, nothing is enumerated"
    needs_model: ClassVar[bool] = False

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        k = self.options.min_motors
        return [
            PASS if c.composition.n_motors >= k else Verdict(False, f"{c.composition.n_motors} motors < {k}")
            for c in candidates
        ]


class GeometryOptions(Options):
    """Options of the geometric bounds: ``tolerance`` [m], the slack granted to every distance test."""

    tolerance: float = Field(default=GEOMETRY_TOL, ge=0.0, le=0.5)


class Reach(_Builtin):
    """No task position farther from the first motor axis' origin than the chain reaches.

    Exact (a necessary condition): every joint rotation keeps the next joint's origin at a fixed
    distance from its own, so by the triangle inequality the TCP stays within the sum of the distances
    between consecutive joint origins plus the TCP's distance from the last one, whatever the joint
    angles. Module data only.
    """

    name: ClassVar[str] = "reach"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = GeometryOptions
    cost: ClassVar[str] = (
        "about 70 us per composition: it builds the module-data kinematics that wrist-centre and rank "
        "reuse; no robot model"
    )
    needs_model: ClassVar[bool] = False

    def __init__(self, options: Any, setup: Setup) -> None:
        super().__init__(options, setup)
        self.positions, _, _ = _pose_arrays(setup.scene)

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        if not candidates:
            return []
        o1 = np.zeros((len(candidates), 3))
        reach = np.zeros(len(candidates))
        for b, c in enumerate(candidates):
            kin = _kinematics(c)
            if kin.n == 0:
                o1[b] = kin.tcp[:3, 3]
                continue
            o1[b] = kin.placements[0, :3, 3]
            reach[b] = np.linalg.norm(kin.placements[1:, :3, 3], axis=1).sum() + np.linalg.norm(
                kin.tcp[:3, 3]
            )
        dist = np.linalg.norm(self.positions[None, :, :] - o1[:, None, :], axis=2)  # (B, n_p)
        excess = dist - reach[:, None]
        out = []
        for b in range(len(candidates)):
            worst = int(np.argmax(excess[b]))
            if excess[b, worst] > self.options.tolerance:
                pose = self.setup.scene.poses[worst]
                out.append(
                    Verdict(
                        False,
                        f"{pose.name} is {dist[b, worst]:.3f} m away, the chain reaches {reach[b]:.3f} m",
                    )
                )
            else:
                out.append(PASS)
        return out


class WristCentre(_Builtin):
    """The frame of the last motor is fixed by the task frame; the one before it lies on a circle.

    At a task frame F (the TCP pose), the last joint's frame after its rotation is ``F @ inv(tcp)``:
    its origin and axis are fixed whatever the joint angles. The origin of the joint before it is then
    on a circle about that axis (the last joint's rotation is the only freedom left), and it must be
    within the reach of the joints before it (the sum of the distances between their origins) from
    the first joint's origin. A pose passes when one of its alternative frames does. Exact (a necessary
    condition, by the triangle inequality), module data only; it contains the reach bound.
    """

    name: ClassVar[str] = "wrist-centre"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = GeometryOptions
    cost: ClassVar[str] = "about 30 us per composition: module data only, no robot model"
    needs_model: ClassVar[bool] = False

    def __init__(self, options: Any, setup: Setup) -> None:
        super().__init__(options, setup)
        _, self.frames, self.owner = _pose_arrays(setup.scene)
        self.n_poses = setup.scene.n_poses

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        if not candidates:
            return []
        B = len(candidates)
        o1 = np.zeros((B, 3))
        Rt = np.tile(np.eye(3), (B, 1, 1))
        tt = np.zeros((B, 3))
        v = np.zeros((B, 3))  # origin of joint n-1 in the frame of joint n
        inner = np.zeros(B)  # reach of joints 1..n-1 (sum of origin distances 1->2 ... n-2->n-1)
        single = np.zeros(B, dtype=bool)
        for b, c in enumerate(candidates):
            kin = _kinematics(c)
            Rt[b] = kin.tcp[:3, :3]
            tt[b] = kin.tcp[:3, 3]
            if kin.n == 0:
                single[b] = True  # no motor: the TCP itself is fixed; o1 = TCP origin, radius 0
                o1[b] = kin.tcp[:3, 3]
                Rt[b] = np.eye(3)
                tt[b] = 0.0
                continue
            o1[b] = kin.placements[0, :3, 3]
            if kin.n == 1:
                single[b] = True
                continue
            Pn = kin.placements[-1]
            v[b] = -Pn[:3, :3].T @ Pn[:3, 3]
            inner[b] = np.linalg.norm(kin.placements[1:-1, :3, 3], axis=1).sum()
        FR = self.frames[:, :3, :3]  # (n_f, 3, 3)
        Fp = self.frames[:, :3, 3]
        # last joint frame (after rotation) in the world: R_n = F_R @ Rt^T, o_n = F_p - R_n @ tt
        Rn = np.einsum("fij,bkj->bfik", FR, Rt)  # (B, n_f, 3, 3)
        on = Fp[None, :, :] - np.einsum("bfij,bj->bfi", Rn, tt)
        an = Rn[..., 2]  # (B, n_f, 3) the last axis
        centre = on + v[:, None, 2:3] * an
        rho = np.hypot(v[:, 0], v[:, 1])[:, None]
        w = o1[:, None, :] - centre
        h = np.einsum("bfi,bfi->bf", w, an)
        perp = np.linalg.norm(w - h[..., None] * an, axis=2)
        dmin = np.hypot(h, perp - rho)  # distance from o1 to the circle of joint n-1's origin
        dmin = np.where(single[:, None], np.linalg.norm(o1[:, None, :] - on, axis=2), dmin)
        excess = dmin - inner[:, None]  # (B, n_f)
        per_pose = np.full((B, self.n_poses), np.inf)
        for f, i in enumerate(self.owner.tolist()):  # a pose passes if one of its frames does
            per_pose[:, i] = np.minimum(per_pose[:, i], excess[:, f])
        out = []
        for b in range(B):
            worst = int(np.argmax(per_pose[b]))
            if per_pose[b, worst] > self.options.tolerance:
                pose = self.setup.scene.poses[worst]
                out.append(
                    Verdict(
                        False,
                        f"{pose.name}: the wrist is {per_pose[b, worst] + inner[b]:.3f} m from the first axis, "
                        f"the joints before it reach {inner[b]:.3f} m",
                    )
                )
            else:
                out.append(PASS)
        return out


class RankOptions(Options):
    """Options of ``rank``: ``min_rank`` (the Jacobian rank a composition must reach), ``samples``
    (random configurations tried) and ``tolerance`` (singular values above it count)."""

    min_rank: int = Field(default=5, ge=0, le=6)
    samples: int = Field(default=4, ge=1, le=1000)
    tolerance: float = Field(default=1e-6, gt=0.0)


class Rank(_Builtin):
    """The TCP Jacobian must reach rank ``min_rank`` (default 5) somewhere.

    A chain of generic rank r moves the tool on an r-dimensional set of poses. Holding the tool down
    (gripper pointing at the floor) at poses that differ in position and in yaw needs rank 5 with
    revolute joints: rank 4 holds the tool down only with the yaw tied to the position (a yaw-pitch-
    pitch-pitch arm turns the box with its base), which a scene's box yaws do not follow unless they
    are laid out that way. The test is therefore exact for task poses in general position; for a
    custom scene whose box yaws follow the arm's azimuth, lower ``min_rank``. The generic rank is the
    largest rank over ``samples`` random configurations (a fixed generator: the same every run); it is
    reached at almost every configuration. Module data only.
    """

    name: ClassVar[str] = "rank"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = RankOptions
    cost: ClassVar[str] = "about 60 us per composition: batched kinematics from module data, no robot model"
    needs_model: ClassVar[bool] = False

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        from celltool.elimination.geometry import jacobian_rank

        out = []
        for c in candidates:
            kin = _kinematics(c)
            if kin.n < self.options.min_rank:
                out.append(
                    Verdict(False, f"{kin.n} motors cannot reach Jacobian rank {self.options.min_rank}")
                )
                continue
            rng = np.random.default_rng(kin.n)  # fixed configurations per joint count
            Q = rng.uniform(-np.pi, np.pi, size=(self.options.samples, kin.n))
            r = jacobian_rank(kin, Q, self.options.tolerance)
            out.append(
                PASS
                if r >= self.options.min_rank
                else Verdict(False, f"Jacobian rank {r} < {self.options.min_rank}")
            )
        return out


# ---------------------------------------------------------------------------- model criteria


class NoOptions(Options):
    """This criterion has no options (it uses the planner's IK settings)."""


def _adjacent_checkers(ctx: Any, i: int) -> list[Any]:
    return [ctx.checker(k) for k in ctx.adjacent_segments(i)]


def kinematic_robot(c: Candidate) -> Any:
    """The IK robot of a composition from module data alone (no robot model, no collision geometry).

    Its kinematic chain (:meth:`celltool.motion.kinematics.SerialChain.from_placements`: the motor
    joints about z at the placements of :class:`celltool.elimination.geometry.Kinematics`, the TCP on the
    last) has the tables :class:`celltool.robot.model.RobotModel`'s pinocchio model gives, to the bit,
    and the same position limits: its IK is exactly that of the composition's robot model (the same
    seed boxes too), without building any pinocchio model.
    """
    from celltool.motion.ik import IKRobot
    from celltool.motion.kinematics import SerialChain

    kin = _kinematics(c)
    motors = [j for m in c.composition.modules for j in m.joints if j.type != "fixed"]
    lower = np.array([-np.inf if j.endless else float(j.lower) for j in motors], dtype=float)
    upper = np.array([np.inf if j.endless else float(j.upper) for j in motors], dtype=float)
    return IKRobot(None, -1, lower, upper, chain=SerialChain.from_placements(kin.placements, kin.tcp))


class InverseKinematicsCriterion(_Builtin):
    """At every task pose, at least one IK solution free of collision.

    In two passes with early exit. First the IK of every pose, in task order, on the composition's
    kinematic chain from module data (:func:`kinematic_robot`, no robot model): the first pose without a
    solution rejects the composition and the later poses are never solved. Only when every pose has
    solutions is the robot model built, for the collision tests, again pose by pose until a pose whose
    solutions all collide. The solutions are those the planner would compute (its IK settings, the plan
    context's generator for the pose, the same deduplication: :func:`celltool.planning.context.raw_ik_solutions`);
    collision means the static obstacles, the boxes placed and waiting during the adjacent segments,
    self-collision, and the carried box on a segment that carries one, plus the position limits. (A
    composition rejected by both tests is reported for the first pose without a solution.) The solutions and their collision verdicts are
    handed on (``data["ik_raw"]``) and cached by content, one entry per composition (key: composition,
    module library, robot model version, scene, IK settings and backend, IK seed): a later run of the
    same scene and space, with any planner whose IK settings are the same, reads them without building
    anything.
    """

    name: ClassVar[str] = "ik"
    version: ClassVar[str] = "2"
    Options: ClassVar[type[Options]] = NoOptions
    cost: ClassVar[str] = (
        "compiled IK from module data pose by pose (about 1-3 ms per pose solved); the robot model "
        "(about 6 ms) only for the collision tests of a pose with solutions; most compositions stop at "
        "the first pose"
    )
    needs_model: ClassVar[bool] = True

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        return [self._one(c) for c in candidates]

    def stage_key(self, c: Candidate, opts: Any) -> dict[str, Any]:
        """The cache key of a composition's IK stage result (computable without a robot model)."""
        from celltool.motion.ik import default_backend
        from celltool.planning.context import IK_VERSION
        from celltool.robot.model import MODEL_VERSION

        return {
            "stage": self.name,
            "version": self.version,
            "ik_version": IK_VERSION,
            "composition": c.text,
            "library": _library_key(c.setup.library),
            "model_version": MODEL_VERSION,
            "scene": _scene_key(c.setup.scene),
            "ik": opts,
            "backend": default_backend(),
            "seed": c.seed,
        }

    def _one(self, c: Candidate) -> Verdict:
        from celltool.motion.ik import IKOptions, InverseKinematics

        opts = c.ik_options() if c.ik_options() is not None else IKOptions()
        cache = self.setup.cache
        key = self.stage_key(c, opts) if cache is not None else None
        value = None
        if cache is not None:
            from celltool.cache import MISSING

            got = cache.get(IK_STAGE_NAMESPACE, key)
            value = None if got is MISSING else got
        if value is None:
            # 1. the solutions of every pose, on the kinematic chain, until a pose has none
            solver = InverseKinematics(kinematic_robot(c), opts)
            sols: list[np.ndarray] = []
            for i in range(self.setup.scene.n_poses):
                sols.append(_raw_solutions(solver, c, i))
                if sols[-1].shape[0] == 0:
                    break
            # 2. only then the robot model, for the collision tests, until a pose has no free solution
            frees: list[np.ndarray] = []
            if sols[-1].shape[0]:
                ctx = c.context()
                for i, Q in enumerate(sols):
                    free = np.ones(Q.shape[0], dtype=bool)
                    for chk in _adjacent_checkers(ctx, i):
                        free &= ~(chk.position_violations(Q) | chk.collisions(Q))
                    frees.append(free)
                    if not free.any():
                        break
            value = {"Q": sols, "free": frees}  # frees: the poses tested for collisions (maybe none)
            if cache is not None:
                cache.set(IK_STAGE_NAMESPACE, key, value)
        nq = _kinematics(c).n
        sols = [np.asarray(q, dtype=float).reshape(-1, nq) for q in value["Q"]]
        frees = [np.asarray(f, dtype=bool).reshape(-1) for f in value["free"]]
        c.data["ik_raw"] = list(zip(sols, frees, strict=False))
        poses = self.setup.scene.poses
        if sols[-1].shape[0] == 0:
            return Verdict(False, f"{poses[len(sols) - 1].name}: no IK solution")
        if not frees[-1].any():
            i = len(frees) - 1
            return Verdict(False, f"{poses[i].name}: all {sols[i].shape[0]} IK solutions collide")
        return PASS


def _raw_solutions(solver: Any, c: Candidate, i: int) -> np.ndarray:
    """The deduplicated, wrapped IK solutions of task pose ``i`` exactly as the plan context solves them."""
    from celltool.planning.context import raw_ik_solutions

    return raw_ik_solutions(solver, c.setup.scene, i, c.seed)


_KEYS: dict[int, tuple[Any, str]] = {}


def _memo_key(obj: Any, compute: Callable[[], str]) -> str:
    """``compute()`` once per object (the scene and library of a run), memoized by identity."""
    hit = _KEYS.get(id(obj))
    if hit is None or hit[0] is not obj:
        hit = (obj, compute())
        _KEYS[id(obj)] = hit
    return hit[1]


def _scene_key(scene: Any) -> str:
    return _memo_key(scene, lambda: str(scene.key))


def _library_key(library: Any) -> str:
    from celltool.hashing import content_hash

    return _memo_key(
        library,
        lambda: content_hash({"modules": [m.data for m in library], "endless": bool(library.endless)}),
    )


class Payload(_Builtin):
    """At every task pose, some collision-free IK solution holds the adjacent payloads at rest within
    the torque limits (the box carried on the segment before or after the pose hangs below the TCP;
    poses without one are checked without payload, which the model's own weight can already fail).

    It reuses the IK stage's solutions (``data["ik_raw"]``; it solves them itself only when no IK stage
    ran before it). The final node sets (collision-free and within the torque limits) are exactly the
    plan context's IK sets: they are stored under the context's IK key (its memo and the disk cache),
    so the sequence lower bound and the planner take them from there.
    """

    name: ClassVar[str] = "payload"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = NoOptions
    cost: ClassVar[str] = "static torques (RNEA) of the collision-free IK solutions: about 0.1 ms per pose"
    needs_model: ClassVar[bool] = True

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        return [self._one(c) for c in candidates]

    def _one(self, c: Candidate) -> Verdict:
        if "ik_raw" not in c.data or len(c.data["ik_raw"]) < self.setup.scene.n_poses:
            verdict = InverseKinematicsCriterion(NoOptions(), self.setup)._one(c)
            if not verdict.passed:
                return verdict
        ctx = c.context()
        opts = ctx._ik_options(c.ik_options())
        nodes: list[np.ndarray] = []
        for i, pose in enumerate(self.setup.scene.poses):
            Q, free = c.data["ik_raw"][i]
            ok = free.copy()
            if ok.any():
                for chk in _adjacent_checkers(ctx, i):
                    zero = np.zeros_like(Q[ok])
                    bad = np.asarray(chk.torque_violations(Q[ok], zero, zero), dtype=bool)
                    idx = np.flatnonzero(ok)
                    ok[idx[bad]] = False
            N = Q[ok]
            nodes.append(N)
            if N.shape[0] == 0:
                c.data["ik"] = nodes
                return Verdict(False, f"{pose.name}: no collision-free IK solution within the torque limits")
            key = ctx.ik_key(i, opts)
            value = {"nodes": N, "raw": int(Q.shape[0])}
            ctx._cached("ik", key, lambda value=value: value, ctx._ik)
        c.data["ik"] = nodes
        return PASS


#: The built-in criteria, by name.
BUILTIN_CRITERIA: dict[str, type] = {
    cls.name: cls for cls in (MotorCount, Reach, WristCentre, Rank, InverseKinematicsCriterion, Payload)
}


def timed_check(criterion: Any, candidates: Sequence[Candidate]) -> tuple[list[Verdict], float]:
    """``criterion.check(candidates)`` and the process CPU time it took [s]."""
    t0 = time.process_time()
    verdicts = list(criterion.check(candidates))
    if len(verdicts) != len(candidates):
        raise RuntimeError(
            f"criterion {criterion.name!r} returned {len(verdicts)} verdicts for {len(candidates)} compositions"
        )
    return verdicts, time.process_time() - t0

"""Robot models: a composition (or a URDF robot) turned into what every planner uses.

The model is a serial chain of single-coordinate revolute joints (pinocchio ``JointModelRZ`` in a joint
frame whose z axis is the motor axis), so ``nq == nv`` and the parent of joint ``i`` is joint ``i - 1``.
Joint 0 is pinocchio's universe: the base and everything rigidly bolted to it. Every module body is
lumped onto the joint that moves it (``appendBodyToJoint``), link and tool masses included.

Collision geometry: every body's capsules become chains of covering spheres (spacing ``s`` at most
``SPHERE_SPACING * r``, radius ``sqrt(r^2 + (s/2)^2)``), so the spheres contain the capsule
(conservative) and collision tests are exact, cheap and vectorise.

Self-collision pairs (``self_pairs``): sphere pairs on joints at least two apart (never within one
rigid body, never between bodies connected by a joint), minus pairs that overlap in every one of
``PAIR_SAMPLES`` configurations (q = 0 and random ones from a fixed generator): such pairs are in
contact by construction (e.g. across a short bracket) and can never separate, so checking them would
reject every configuration.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.geometry import Box, Payload
from celltool.hashing import content_hash
from celltool.robot.modules import ROT_X_PI, Body, Joint, Visual

#: Version of how a robot description becomes a robot model (collision spheres, the grasp contact); part
#: of every robot's description, so of every cache key. 2: every module's collision geometry contains
#: its visual shapes (the tool's cup included) and only the tool touches the carried box.
MODEL_VERSION = 2
MAX_CAPSULE_SPHERES = 1000  #: the most covering spheres of one capsule (a thinner one is an input error)
MAX_ROBOT_SPHERES = 4000  #: the most covering spheres of one robot (the default arm has 46)
SPHERE_SPACING = 1.5  #: capsule sphere spacing as a multiple of the capsule radius (radius grows <= 25 %)
PAIR_SAMPLES = 256  #: configurations used to find self pairs that are always in contact
POSITION_LIMIT_ENDLESS = 1e10  #: pinocchio model position limit used for endless joints [rad]
GRAVITY = np.array([0.0, 0.0, -9.81])  #: world gravity [m/s^2]


@dataclass
class LinkSpec:
    """One pinocchio joint and the bodies it moves.

    Attributes:
        name: joint name ("universe" for the root).
        joint: the joint's data (limits), None for the root.
        placement: (4, 4) joint frame in the parent joint frame (identity for the root).
        bodies: (body, (4, 4) body pose in this joint frame, owner name) triples.
    """

    name: str
    joint: Joint | None
    placement: np.ndarray
    bodies: list[tuple[Body, np.ndarray, str]] = field(default_factory=list)


@dataclass
class ChainSpec:
    """A serial robot before it becomes a pinocchio model: links (index = pinocchio joint id) and the
    TCP pose (4, 4) in the last joint frame."""

    name: str
    links: list[LinkSpec]
    tcp_pose: np.ndarray
    #: owners (module ids, URDF link names) of the gripping parts: the only parts that touch the box
    #: the robot carries (see :attr:`RobotModel.sphere_contact`)
    contact_owners: frozenset[str] = frozenset()


def chain_from_modules(modules: tuple | list, name: str) -> ChainSpec:
    """Flatten a chain of :class:`~celltool.robot.modules.Module` into a :class:`ChainSpec`."""
    links = [LinkSpec("universe", None, np.eye(4))]
    # current body frame in the current joint frame; the base connector mates with the world origin
    T = ROT_X_PI @ np.linalg.inv(modules[0].inp.pose)
    n = 0
    prev = None
    for m in modules:
        if prev is not None:
            T = T @ prev.out.pose @ ROT_X_PI @ np.linalg.inv(m.inp.pose)
        for bi, body in enumerate(m.bodies):
            if bi > 0:
                j = m.joints[bi - 1]
                if j.type == "fixed":
                    T = T @ j.pose_parent @ j.pose_child
                else:
                    n += 1
                    links.append(LinkSpec(f"joint{n}_{m.id}", j, T @ j.pose_parent))
                    T = j.pose_child.copy()
            links[-1].bodies.append((body, T.copy(), m.id))
        prev = m
    if prev is None:
        raise ValueError("a chain needs at least one module")
    tools = frozenset(m.id for m in modules if m.is_tool)
    return ChainSpec(name, links, T @ prev.out.pose, tools)


def _capsule_spheres(a: np.ndarray, b: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Covering spheres of a capsule: centres (n, 3) and radii (n,)."""
    length = float(np.linalg.norm(b - a))
    if length < 1e-9:
        return a[None, :].copy(), np.array([r])
    n = int(math.ceil(length / (SPHERE_SPACING * r))) + 1
    s = length / (n - 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a), np.full(n, math.sqrt(r * r + 0.25 * s * s))


class RobotModel:
    """A robot design ready for planning (see docs/ARCHITECTURE.md, "Robot").

    Attributes:
        name: composition text or URDF robot name.
        description: canonical JSON-able dict (composition text and the JSON of every module, or the
            URDF text and load options): every cache key uses it.
        key: ``content_hash(description)``.
        model: pinocchio Model (serial chain of RZ joints, nq == nv).
        nq: number of joints.
        v_max, a_max, tau_max: (nq,) limits [rad/s], [rad/s^2], [N m] (inf allowed).
        q_lower, q_upper: (nq,) position limits [rad]; -inf/+inf for endless joints.
        tcp_frame_id: pinocchio frame index of the TCP (z axis out of the tool).
        sphere_joint: (m,) joint index of each collision sphere (0 = fixed to the base).
        sphere_center: (m, 3) sphere centres in their joint frame [m].
        sphere_radius: (m,) radii [m].
        sphere_contact: (m,) bool: the sphere belongs to the gripper (the tool module; for a URDF robot
            the TCP link), the only part allowed to touch the carried box (the grasp contact).
        self_pairs: (k, 2) sphere index pairs checked for self-collision.
        visuals: (joint index, (4, 4) pose in the joint frame, Visual) triples for export and rendering.
        joint_names: names of joints 1..nq.
    """

    def __init__(self, chain: ChainSpec, description: dict[str, Any], rebuild: tuple | None = None) -> None:
        import pinocchio as pin

        self._rebuild_args = rebuild
        self.name = chain.name
        self.description = description
        self.key = content_hash(description)
        model = pin.Model()
        model.name = chain.name
        model.gravity = pin.Motion(GRAVITY, np.zeros(3))
        n = len(chain.links) - 1
        self.nq = n
        self.v_max = np.empty(n)
        self.a_max = np.empty(n)
        self.tau_max = np.empty(n)
        self.q_lower = np.empty(n)
        self.q_upper = np.empty(n)
        self.joint_names: list[str] = []
        self.visuals: list[tuple[int, np.ndarray, Visual]] = []
        self.body_owners: list[tuple[int, str, str]] = []
        centers, radii, joints, contact = [], [], [], []
        for k, link in enumerate(chain.links):
            if k > 0:
                j = link.joint
                assert j is not None
                lo, hi = (-math.inf, math.inf) if j.endless else (j.lower, j.upper)
                big = POSITION_LIMIT_ENDLESS
                jid = model.addJoint(
                    k - 1,
                    pin.JointModelRZ(),
                    pin.SE3(link.placement),
                    link.name,
                    np.array([min(j.torque, 1e10)]),
                    np.array([min(j.velocity, 1e10)]),
                    np.array([max(lo, -big)]),
                    np.array([min(hi, big)]),
                )
                assert jid == k
                self.v_max[k - 1], self.a_max[k - 1], self.tau_max[k - 1] = (
                    j.velocity,
                    j.acceleration,
                    j.torque,
                )
                self.q_lower[k - 1], self.q_upper[k - 1] = lo, hi
                model.armature[k - 1] = j.armature
                self.joint_names.append(link.name)
            for body, T, owner in link.bodies:
                if body.mass > 0:
                    model.appendBodyToJoint(k, pin.Inertia(body.mass, body.com, body.inertia), pin.SE3(T))
                self.body_owners.append((k, owner, body.id))
                for cap in body.capsules:
                    a = T[:3, :3] @ np.asarray(cap.a) + T[:3, 3]
                    b = T[:3, :3] @ np.asarray(cap.b) + T[:3, 3]
                    length = float(np.linalg.norm(b - a))
                    if not (cap.radius > 0 and length <= MAX_CAPSULE_SPHERES * SPHERE_SPACING * cap.radius):
                        from celltool.errors import InputError

                        raise InputError(
                            f"{owner} body {body.id!r}: a collision capsule of radius {cap.radius:g} m and "
                            f"length {length:g} m is too thin for its length (it would need more than "
                            f"{MAX_CAPSULE_SPHERES} covering spheres)"
                        )
                    c, r = _capsule_spheres(a, b, cap.radius)
                    centers.append(c)
                    radii.append(r)
                    joints.append(np.full(len(r), k))
                    contact.append(np.full(len(r), owner in chain.contact_owners))
                for vis in body.visuals:
                    self.visuals.append((k, T @ vis.pose, vis))
        self.tcp_placement = np.asarray(chain.tcp_pose, dtype=float).copy()
        self.tcp_frame_id = model.addFrame(
            pin.Frame("tcp", n, 0, pin.SE3(self.tcp_placement), pin.FrameType.OP_FRAME)
        )
        self.model = model
        if sum(len(r) for r in radii) > MAX_ROBOT_SPHERES:
            from celltool.errors import InputError

            raise InputError(
                f"robot {chain.name!r}: its collision geometry needs {sum(len(r) for r in radii)} covering "
                f"spheres, more than {MAX_ROBOT_SPHERES} (capsules far too thin for their length)"
            )
        self.sphere_center = np.concatenate(centers) if centers else np.zeros((0, 3))
        self.sphere_radius = np.concatenate(radii) if radii else np.zeros(0)
        self.sphere_joint = np.concatenate(joints).astype(int) if joints else np.zeros(0, dtype=int)
        self.sphere_contact = np.concatenate(contact).astype(bool) if contact else np.zeros(0, dtype=bool)
        self._placements = (
            np.stack([np.asarray(model.jointPlacements[k].homogeneous) for k in range(1, n + 1)])
            if n
            else np.zeros((0, 4, 4))
        )
        # spheres are stored in joint order: joint k owns the slice [a, b)
        bounds = np.searchsorted(self.sphere_joint, np.arange(n + 2))
        self._sphere_slices = [(int(bounds[k]), int(bounds[k + 1])) for k in range(n + 1)]
        self._sphere_center_T = np.ascontiguousarray(self.sphere_center.T)
        self.self_pairs = self._self_pairs()
        self._collision_model = None
        self._data = None
        self._payload_models: dict[tuple, Any] = {}
        self._pools: dict[tuple | None, Any] = {}

    # ------------------------------------------------------------------ pickling
    def __reduce__(self) -> tuple:
        # pinocchio/coal objects are rebuilt in the receiving process from how this robot was made
        # (the library files or the URDF file): a robot of an in-memory library cannot be pickled
        if self._rebuild_args is None:
            raise TypeError(
                f"robot {self.name!r} comes from an in-memory module library and cannot be pickled"
            )
        return self._rebuild_args

    # ------------------------------------------------------------------ geometry
    def _self_pairs(self) -> np.ndarray:
        m = len(self.sphere_radius)
        if m < 2:
            return np.zeros((0, 2), dtype=int)
        i, j = np.triu_indices(m, 1)
        keep = np.abs(self.sphere_joint[i] - self.sphere_joint[j]) >= 2
        i, j = i[keep], j[keep]
        if len(i) == 0:
            return np.zeros((0, 2), dtype=int)
        rng = np.random.default_rng(20250101)
        Q = np.vstack([np.zeros(self.nq), rng.uniform(-np.pi, np.pi, size=(PAIR_SAMPLES - 1, self.nq))])
        P = self.sphere_positions(Q)  # (S, m, 3)
        d = np.linalg.norm(P[:, i] - P[:, j], axis=-1)
        always = np.all(d < (self.sphere_radius[i] + self.sphere_radius[j])[None, :], axis=0)
        return np.stack([i[~always], j[~always]], axis=1).astype(int)

    @property
    def collision_model(self) -> Any:
        """pinocchio GeometryModel: the collision spheres (coal.Sphere, placed in their joint frames)
        with ``self_pairs`` as collision pairs."""
        if self._collision_model is None:
            import coal
            import pinocchio as pin

            geom = pin.GeometryModel()
            for s, (jid, c, r) in enumerate(
                zip(self.sphere_joint, self.sphere_center, self.sphere_radius, strict=True)
            ):
                T = pin.SE3(np.eye(3), np.asarray(c, dtype=float))
                geom.addGeometryObject(pin.GeometryObject(f"sphere{s}", int(jid), T, coal.Sphere(float(r))))
            for a, b in self.self_pairs:
                geom.addCollisionPair(pin.CollisionPair(int(a), int(b)))
            self._collision_model = geom
        return self._collision_model

    def collision_model_with(self, obstacles: list[Box], payload: Payload | None = None) -> Any:
        """A GeometryModel with the robot spheres, the ``obstacles`` (coal.Box on the universe joint,
        named ``obstacle_<name>``) and, when given, the carried ``payload`` box on the last joint.

        Collision pairs: ``self_pairs``, every moving sphere (joint != 0) with every obstacle, and the
        payload with every obstacle. Spheres fixed to the base are not paired with obstacles: their
        clearance does not depend on the motion (the scene keeps the base area free).
        """
        import coal
        import pinocchio as pin

        geom = pin.GeometryModel(self.collision_model)
        ns = len(self.sphere_radius)
        first = ns
        for box in obstacles:
            geom.addGeometryObject(
                pin.GeometryObject(
                    f"obstacle_{box.name}",
                    0,
                    pin.SE3(np.asarray(box.pose, dtype=float)),
                    coal.Box(*map(float, box.size)),
                )
            )
        n_obs = len(obstacles)
        moving = [k for k in range(ns) if self.sphere_joint[k] != 0]
        for k in moving:
            for o in range(first, first + n_obs):
                geom.addCollisionPair(pin.CollisionPair(k, o))
        if payload is not None:
            jid, T = self.payload_pose_in_joint(payload)
            pid = geom.addGeometryObject(
                pin.GeometryObject("payload", jid, pin.SE3(T), coal.Box(*map(float, payload.size)))
            )
            for o in range(first, first + n_obs):
                geom.addCollisionPair(pin.CollisionPair(o, pid))
        return geom

    # ------------------------------------------------------------------ kinematics and statics
    @property
    def data(self) -> Any:
        """A pinocchio Data of ``model`` owned by this process (one per worker: never shared)."""
        if self._data is None:
            self._data = self.model.createData()
        return self._data

    def new_data(self) -> Any:
        """A fresh pinocchio Data of ``model``."""
        return self.model.createData()

    def _frames(self, Q: np.ndarray):
        """Yield (k, R (B, 3, 3), p (B, 3)) world rotation and origin of joint frames k = 0..nq.

        Column form: each placement is one (B*3, 3) @ (3, 3) product, each rotation about z updates
        two rotation columns; every step yields new arrays.
        """
        B = Q.shape[0]
        R = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
        p = np.zeros((B, 3))
        yield 0, R, p
        c, s = np.cos(Q), np.sin(Q)
        for k in range(self.nq):
            M = self._placements[k]
            p = p + (R.reshape(B * 3, 3) @ M[:3, 3]).reshape(B, 3)
            R = (R.reshape(B * 3, 3) @ M[:3, :3]).reshape(B, 3, 3)
            x = R[:, :, 0].copy()
            ck, sk = c[:, k, None], s[:, k, None]
            R[:, :, 0] = ck * x + sk * R[:, :, 1]
            R[:, :, 1] = ck * R[:, :, 1] - sk * x
            yield k + 1, R, p

    def joint_poses(self, Q: np.ndarray) -> np.ndarray:
        """World poses of the joint frames, batched with numpy.

        Args:
            Q: (B, nq) joint angles [rad].

        Returns:
            (B, nq + 1, 4, 4): index 0 is the base (identity), index i the frame of joint i.
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.zeros((Q.shape[0], self.nq + 1, 4, 4))
        out[:, :, 3, 3] = 1.0
        for k, R, p in self._frames(Q):
            out[:, k, :3, :3] = R
            out[:, k, :3, 3] = p
        return out

    def fk(self, q: np.ndarray) -> np.ndarray:
        """TCP pose(s) in the world frame (numpy, batched).

        Args:
            q: (nq,) or (B, nq) joint angles [rad].

        Returns:
            (4, 4) or (B, 4, 4) homogeneous TCP poses.
        """
        q = np.asarray(q, dtype=float)
        Q = q.reshape(q.shape[0] if q.ndim == 2 else 1, self.nq)
        B = Q.shape[0]
        _, R, p = deque(self._frames(Q), maxlen=1)[0]  # the last joint frame
        T = np.zeros((B, 4, 4))
        T[:, 3, 3] = 1.0
        Mt = self.tcp_placement
        T[:, :3, :3] = (R.reshape(B * 3, 3) @ Mt[:3, :3]).reshape(B, 3, 3)
        T[:, :3, 3] = p + (R.reshape(B * 3, 3) @ Mt[:3, 3]).reshape(B, 3)
        return T[0] if q.ndim == 1 else T

    def fk_pinocchio(self, q: np.ndarray) -> np.ndarray:
        """TCP pose (4, 4) of one configuration (nq,) via pinocchio (the reference for :meth:`fk`)."""
        import pinocchio as pin

        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.array(self.data.oMf[self.tcp_frame_id].homogeneous)

    def sphere_positions(self, Q: np.ndarray) -> np.ndarray:
        """World centres (B, m, 3) of the collision spheres at configurations Q (B, nq) [m]."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        B = Q.shape[0]
        out = np.empty((B, 3, len(self.sphere_radius)))
        for k, R, p in self._frames(Q):
            a, b = self._sphere_slices[k]
            if b > a:
                out[:, :, a:b] = (R.reshape(B * 3, 3) @ self._sphere_center_T[:, a:b]).reshape(B, 3, b - a)
                out[:, :, a:b] += p[:, :, None]
        return out.transpose(0, 2, 1)

    def payload_model(self, payload: Payload) -> Any:
        """A copy of ``model`` with the payload's mass and inertia added to the last joint at
        ``TCP @ payload.pose_in_tcp`` (cached per payload)."""
        key = (float(payload.mass), tuple(float(v) for v in payload.size))
        if key not in self._payload_models:
            import pinocchio as pin

            m = pin.Model(self.model)
            T = self.tcp_placement @ payload.pose_in_tcp
            m.appendBodyToJoint(
                self.nq, pin.Inertia(float(payload.mass), np.zeros(3), payload.inertia), pin.SE3(T)
            )
            self._payload_models[key] = m
        return self._payload_models[key]

    def payload_pose_in_joint(self, payload: Payload) -> tuple[int, np.ndarray]:
        """Where a carried box sits: (joint index, (4, 4) pose of the box centre in that joint frame)."""
        return self.nq, self.tcp_placement @ payload.pose_in_tcp

    def static_torque(self, q: np.ndarray, payload: Payload | None = None) -> np.ndarray:
        """Gravity torques g(q) [N m] that hold the robot (and the payload) at rest.

        Args:
            q: (nq,) or (B, nq) joint angles [rad].
            payload: the carried box, or None.

        Returns:
            (nq,) or (B, nq) torques.
        """
        import pinocchio as pin

        model = self.model if payload is None else self.payload_model(payload)
        q = np.asarray(q, dtype=float)
        Q = q.reshape(q.shape[0] if q.ndim == 2 else 1, self.nq)
        if self.nq == 0:
            tau = np.zeros((Q.shape[0], 0))
        elif Q.shape[0] == 1:
            data = self.data if payload is None else model.createData()
            tau = np.array(pin.computeGeneralizedGravity(model, data, Q[0]))[None, :]
        else:
            key = None if payload is None else (float(payload.mass), tuple(float(v) for v in payload.size))
            pool = self._pools.get(key)
            if pool is None:
                pool = self._pools[key] = pin.ModelPool(model, 1)
            Qc = np.asfortranarray(Q.T)
            Z = np.zeros_like(Qc)
            res = np.zeros_like(Qc)
            pin.rneaInParallel(1, pool, Qc, Z, Z, res)
            tau = res.T
        return tau[0] if q.ndim == 1 else tau

    def summary(self) -> dict[str, Any]:
        """A JSON-able summary: joints, limits, mass, sphere counts, reach."""
        return {
            "name": self.name,
            "key": self.key,
            "nq": self.nq,
            "joints": self.joint_names,
            "v_max": self.v_max.tolist(),
            "a_max": self.a_max.tolist(),
            "tau_max": self.tau_max.tolist(),
            "mass": float(sum(i.mass for i in self.model.inertias)),
            "spheres": int(len(self.sphere_radius)),
            "self_pairs": int(len(self.self_pairs)),
            "reach": self.reach(),
        }

    def reach(self) -> float:
        """An upper bound of the TCP's distance from the first joint's origin [m]: the sum of the
        distances between consecutive joint origins and the TCP (the arm "stretched")."""
        if self.nq == 0:
            return float(np.linalg.norm(self.tcp_placement[:3, 3]))
        d = sum(float(np.linalg.norm(self._placements[k][:3, 3])) for k in range(1, self.nq))
        return d + float(np.linalg.norm(self.tcp_placement[:3, 3]))

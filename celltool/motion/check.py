"""Batched collision, torque and position-limit checks of robot configurations.

The planners ask one question thousands of times: which of these configurations (one row per
trajectory sample, a whole CMA-ES population at once) are invalid? :class:`BatchChecker` answers it for
a matrix ``Q`` of shape (B, nq), by default with the compiled kernels of
:mod:`celltool.motion.check_compiled` (blocks of configurations in SIMD loops, exact tests only where
a broad phase is hit), or with ``backend="numpy"`` by the vectorized numpy geometry and one batched pinocchio
call described here, the reference the compiled kernels are tested against. Both test:

* **robot self collision**: sphere pairs ``robot.self_pairs`` (sphere-sphere distance);
* **robot vs obstacles**: every sphere on a moving body against every obstacle box (exact
  sphere-oriented-box distance). Spheres fixed to the base (joint 0) are never tested against
  obstacles: both are static, so such a pair would always give the same answer (a base standing on
  the floor would always touch it);
* **carried box vs obstacles**: the payload box hanging below the TCP against every obstacle box
  (exact separating-axis test on the 15 axes);
* **carried box vs robot**: the payload box against the robot spheres, except the gripper's
  (``robot.sphere_contact``: the tool module, whose cup touches the box by design; robots without
  the attribute: every sphere on the TCP's joint);
* **torques**: inverse dynamics (RNEA with the payload's inertia at the TCP, ``pin.rneaInParallel``)
  against ``robot.tau_max``;
* **position limits**: joints with finite limits.

A broad phase skips far pairs, so the exact tests only run on candidate pairs: the spheres of each
body are grouped into clusters of up to ``CLUSTER_SIZE`` neighbours, and the clusters' bounding spheres
are tested against each other (self pairs), against the obstacles' world bounding boxes and against the
carried box; the payload's bounding sphere is tested against the obstacles' bounding boxes. Sphere
centres come from one small matrix product per body on the structure-of-arrays joint frames of
:meth:`celltool.motion.kinematics.SerialChain.frames_soa`.

``margin`` [m] is a safety distance: two things collide when they are closer than ``margin``. For the
box-box test the carried box is grown by ``margin`` on every side (a slightly conservative rounding of
the exact offset surface).

:meth:`BatchChecker.reference_collisions` answers the same collision question one configuration at a
time with pinocchio and coal on :meth:`BatchChecker.geometry_model` (the same objects and exactly the
same pairs); it is the independent reference the tests and the dense validator use.
"""

from __future__ import annotations

import os
import threading
from types import SimpleNamespace
from typing import Any

import numpy as np

from celltool.errors import UsageError
from celltool.geometry import Box, Payload
from celltool.geometry import obb_overlap as boxes_overlap
from celltool.motion.kinematics import SerialChain

#: Configurations processed per vectorized chunk (keeps the temporaries in cache).
CHUNK = 1024
#: Spheres per broad-phase cluster.
CLUSTER_SIZE = 3
#: The checker implementations: compiled kernels (blocks of configurations, SIMD loops) and the numpy path.
BACKENDS = ("compiled", "numpy")
#: The backend a checker uses when none is named (the environment variable ``CELLTOOL_CHECKER``,
#: ``compiled`` or ``numpy``, overrides it when a checker is created).
DEFAULT_BACKEND = "compiled"


def _clusters(local: np.ndarray, size: int) -> list[np.ndarray]:
    """Split the spheres of one body into groups of at most ``size`` neighbours.

    Greedy: the first ungrouped sphere and its nearest ungrouped neighbours form a group.

    Args:
        local: (k, 3) sphere centres in the body's joint frame [m].

    Returns:
        Index arrays into ``local``.
    """
    left = list(range(len(local)))
    groups = []
    while left:
        seed = local[left[0]]
        order = sorted(left, key=lambda i: float(np.sum((local[i] - seed) ** 2)))
        group = order[:size]
        groups.append(np.array(group, dtype=int))
        left = [i for i in left if i not in group]
    return groups


def _as_batch(Q: Any, nq: int, what: str = "Q") -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 1:
        Q = Q[None, :]
    if Q.ndim != 2 or Q.shape[1] != nq:
        raise ValueError(f"{what} must have shape (B, {nq}), got {Q.shape}")
    return Q


def _box_arrays(boxes: list[Box]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotations (n, 3, 3), centres (n, 3) and half extents (n, 3) of ``boxes``."""
    n = len(boxes)
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    h = np.empty((n, 3))
    for k, box in enumerate(boxes):
        pose = np.asarray(box.pose, dtype=float).reshape(4, 4)
        R[k] = pose[:3, :3]
        p[k] = pose[:3, 3]
        h[k] = box.half_extents
        if np.any(h[k] <= 0.0) or not np.all(np.isfinite(pose)):
            raise ValueError(f"obstacle {box.name!r} needs positive finite sizes and a finite pose")
    return R, p, h


def _robot_tables(robot: Any, margin: float) -> SimpleNamespace:
    """The checker's tables that depend on the robot and the margin only (not on obstacles or payload):
    the chain, the spheres and their broad-phase clusters, the self-collision pair tables, the limits.

    Memoized per robot object (:func:`_robot_tables_of`): a plan context builds one checker per segment
    of the same robot, and the tables (their Python loops over spheres and pairs) are the bulk of a
    checker's set-up. The checkers of one robot share these arrays; nothing writes to them.
    """
    t = SimpleNamespace()
    model = robot.model
    t.nq = int(model.nq)
    t.chain = SerialChain(model, robot.tcp_frame_id)
    tcp = model.frames[int(robot.tcp_frame_id)]
    t.tcp_joint = int(tcp.parentJoint)

    sj = np.asarray(robot.sphere_joint, dtype=int).reshape(-1)
    # the grasp contact: only the gripper's spheres may touch the carried box (robots without the
    # attribute: every sphere on the TCP's joint)
    contact = getattr(robot, "sphere_contact", None)
    contact = sj == t.tcp_joint if contact is None else np.asarray(contact, dtype=bool).reshape(-1)
    sc = np.asarray(robot.sphere_center, dtype=float).reshape(-1, 3)
    sr = np.asarray(robot.sphere_radius, dtype=float).reshape(-1)
    if not (len(sj) == len(sc) == len(sr)):
        raise ValueError("robot sphere_joint, sphere_center and sphere_radius differ in length")
    t.sphere_joint, t.sphere_center, t.sphere_radius = sj, sc, sr
    t.self_pairs = np.asarray(robot.self_pairs, dtype=int).reshape(-1, 2)
    m = float(margin)
    ns = len(sr)

    # Clusters of nearby spheres on one body, each with a bounding sphere: the broad phase.
    members, cl_joint, cl_centre, cl_bound, cl_contact = [], [], [], [], []
    for j in range(t.nq + 1):
        for touching in (False, True):  # a cluster never mixes gripper and other spheres
            idx = np.flatnonzero((sj == j) & (contact == touching))
            for group in _clusters(sc[idx], CLUSTER_SIZE) if len(idx) else ():
                g = idx[group]
                lo, hi = sc[g].min(axis=0), sc[g].max(axis=0)
                centre = 0.5 * (lo + hi)
                members.append(g)
                cl_joint.append(j)
                cl_contact.append(touching)
                cl_centre.append(centre)
                cl_bound.append(float(np.max(np.linalg.norm(sc[g] - centre, axis=1) + sr[g])))
    nc = len(members)
    t._n_spheres = ns
    t._cl_joint = np.array(cl_joint, dtype=int)
    t._cl_bound = np.array(cl_bound, dtype=float)
    t._cl_of = np.empty(ns, dtype=int)
    t._cl_members = np.zeros((nc, CLUSTER_SIZE), dtype=int)
    t._cl_valid = np.zeros((nc, CLUSTER_SIZE), dtype=bool)
    for c, g in enumerate(members):
        t._cl_of[g] = c
        t._cl_members[c, : len(g)] = g
        t._cl_valid[c, : len(g)] = True
    # Sphere and cluster centres are computed together, grouped by joint: R_j @ local + p_j.
    all_joint = np.concatenate([sj, t._cl_joint])
    t._cl_centre = np.array(cl_centre, dtype=float).reshape(-1, 3)
    all_local = np.concatenate([sc, t._cl_centre])
    # Group j maps the 9 entries of R_j (row-major) to its 3 k coordinates: kron(I_3, local).
    t._groups = []
    for j in range(t.nq + 1):
        idx = np.flatnonzero(all_joint == j)
        if len(idx):
            t._groups.append((j, idx, all_local[idx].T.copy(), np.kron(np.eye(3), all_local[idx])))

    # Self pairs, grouped by cluster pair; narrow-phase tables padded with never-hitting pairs.
    a, b = t.self_pairs.T
    ca, cb = t._cl_of[a], t._cl_of[b]
    keys, inverse = np.unique(np.stack([ca, cb], axis=1), axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    t._cp_a, t._cp_b = keys[:, 0].copy(), keys[:, 1].copy()
    t._cp_r2 = (t._cl_bound[t._cp_a] + t._cl_bound[t._cp_b] + m) ** 2
    width = int(np.bincount(inverse).max()) if len(inverse) else 1
    t._np_a = np.zeros((len(keys), width), dtype=int)
    t._np_b = np.zeros((len(keys), width), dtype=int)
    t._np_r2 = np.full((len(keys), width), -1.0)
    # pair k goes to the next free slot of its cluster pair, in pair order
    order = np.argsort(inverse, kind="stable")
    counts = np.bincount(inverse, minlength=len(keys))
    slot = np.empty(len(inverse), dtype=int)
    slot[order] = np.arange(len(inverse)) - np.repeat(np.cumsum(counts) - counts, counts)
    t._np_a[inverse, slot] = a
    t._np_b[inverse, slot] = b
    t._np_r2[inverse, slot] = (sr[a] + sr[b] + m) ** 2

    # Sphere radii grown by the margin, per cluster slot (padding never hits).
    t._cl_r2 = np.where(t._cl_valid, (sr[t._cl_members] + m) ** 2, -1.0)

    t.tau_max = np.asarray(robot.tau_max, dtype=float).reshape(t.nq)
    ql = np.asarray(robot.q_lower, dtype=float).reshape(t.nq)
    qu = np.asarray(robot.q_upper, dtype=float).reshape(t.nq)
    t._limited = np.flatnonzero(np.isfinite(ql) | np.isfinite(qu))
    t._limited_list = [int(j) for j in t._limited]
    t._q_lower, t._q_upper = ql, qu
    t._contact = contact
    t._cl_contact = np.array(cl_contact, dtype=bool)
    t._tcp_placement = np.asarray(tcp.placement.homogeneous, dtype=float)
    return t


#: The robot attributes the tables are made of (a memo entry holds when every one is the same object).
_TABLE_INPUTS = (
    "model",
    "tcp_frame_id",
    "sphere_joint",
    "sphere_contact",
    "sphere_center",
    "sphere_radius",
    "self_pairs",
    "tau_max",
    "q_lower",
    "q_upper",
)
#: (robot, margin) -> (robot, its inputs, its tables) for the last few robots (held by reference).
_TABLES: dict[tuple[int, float], tuple[Any, tuple[Any, ...], SimpleNamespace]] = {}
_TABLES_KEPT = 8
_TABLES_LOCK = threading.Lock()


def _robot_tables_of(robot: Any, margin: float) -> SimpleNamespace:
    """:func:`_robot_tables`, computed once per robot object and margin (the last :data:`_TABLES_KEPT`).

    An entry is reused while the robot and each of its attributes in :data:`_TABLE_INPUTS` are the same
    objects (a robot whose attribute is replaced gets new tables; arrays are not to be edited in place).
    """
    key = (id(robot), float(margin))
    inputs = tuple(getattr(robot, name, None) for name in _TABLE_INPUTS)
    with _TABLES_LOCK:  # checkers may be built in threads (a Dask worker's)
        hit = _TABLES.get(key)
    if hit is None or hit[0] is not robot or any(a is not b for a, b in zip(hit[1], inputs, strict=True)):
        hit = (robot, inputs, _robot_tables(robot, margin))
        with _TABLES_LOCK:
            _TABLES.pop(key, None)
            while len(_TABLES) >= _TABLES_KEPT:
                _TABLES.pop(next(iter(_TABLES)))
            _TABLES[key] = hit
    return hit[2]


class BatchChecker:
    """Batched validity checks of configurations of one robot in one static environment.

    Args:
        robot: a :class:`celltool.robot.model.RobotModel` (or an object with the same attributes:
            ``model``, ``tcp_frame_id``, ``sphere_joint``, ``sphere_center``, ``sphere_radius``,
            ``self_pairs``, ``tau_max``, ``q_lower``, ``q_upper``, ``payload_model``).
        obstacles: static obstacle boxes in the world frame.
        payload: the carried box (hanging at ``payload.pose_in_tcp`` below the TCP), or None.
        n_threads: threads for pinocchio's batched calls (RNEA of the numpy backend, reference
            collisions).
        margin: safety distance [m] (>= 0); see the module docstring.
        backend: ``"compiled"`` (the default, :data:`DEFAULT_BACKEND`): the compiled kernels of
            :mod:`celltool.motion.check_compiled`, one thread, in blocks of configurations; ``"numpy"``: the
            vectorized numpy path with pinocchio's batched RNEA, the reference the compiled kernels are
            tested against. Both give the same answers (see :mod:`celltool.motion.check_compiled`).
            None: ``CELLTOOL_CHECKER`` from the environment, else :data:`DEFAULT_BACKEND`.

    The checker is picklable (caches are rebuilt on demand), so AIT* worker processes can use it.
    """

    def __init__(
        self,
        robot: Any,
        obstacles: list[Box],
        payload: Payload | None = None,
        *,
        n_threads: int = 1,
        margin: float = 0.0,
        backend: str | None = None,
    ) -> None:
        if backend is None:
            backend = os.environ.get("CELLTOOL_CHECKER", "").strip() or DEFAULT_BACKEND
            if backend not in BACKENDS:  # an input boundary: the user's environment
                raise UsageError(
                    f"unknown checker backend {backend!r} in CELLTOOL_CHECKER; choose one of {', '.join(BACKENDS)}"
                )
        backend = str(backend)
        if backend not in BACKENDS:
            raise ValueError(f"unknown checker backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if not np.isfinite(margin) or margin < 0.0:
            raise ValueError(f"checker margin must be a finite distance >= 0 m, got {margin}")
        if int(n_threads) < 1:
            raise ValueError(f"n_threads must be >= 1, got {n_threads}")
        self.robot = robot
        self.obstacles = list(obstacles)
        self.payload = payload
        self.n_threads = int(n_threads)
        self.margin = float(margin)
        self.backend = backend
        self._setup()

    # ------------------------------------------------------------------ set-up and pickling

    def _setup(self) -> None:
        t = _robot_tables_of(self.robot, self.margin)  # shared by the checkers of this robot
        self.nq: int = t.nq
        self.chain = t.chain
        self.tcp_joint = t.tcp_joint
        self.sphere_joint = t.sphere_joint
        self.sphere_center = t.sphere_center
        self.sphere_radius = t.sphere_radius
        self.self_pairs = t.self_pairs
        self._n_spheres = t._n_spheres
        self._cl_joint = t._cl_joint
        self._cl_bound = t._cl_bound
        self._cl_of = t._cl_of
        self._cl_members = t._cl_members
        self._cl_valid = t._cl_valid
        self._cl_centre = t._cl_centre
        self._groups = t._groups
        self._cp_a = t._cp_a
        self._cp_b = t._cp_b
        self._cp_r2 = t._cp_r2
        self._np_a = t._np_a
        self._np_b = t._np_b
        self._np_r2 = t._np_r2
        self._cl_r2 = t._cl_r2
        self.tau_max = t.tau_max
        self._limited = t._limited
        self._limited_list = t._limited_list
        self._q_lower = t._q_lower
        self._q_upper = t._q_upper
        self._contact = t._contact
        self._cl_contact = t._cl_contact
        self._tcp_placement = t._tcp_placement
        m = self.margin
        contact = self._contact

        # Obstacles, against the clusters of moving bodies only (two static things never move apart).
        self._oR, self._op, self._oh = _box_arrays(self.obstacles)
        self._o_aabb = np.einsum("oij,oj->oi", np.abs(self._oR), self._oh)  # world AABB half extents
        self._moving = np.flatnonzero(self._cl_joint > 0)
        # (3, n_moving, n_o, 1): AABB half extents grown by each cluster's bounding radius and the margin.
        self._o_reach = (
            self._o_aabb[None, :, :] + (self._cl_bound[self._moving] + m)[:, None, None]
        ).transpose(2, 0, 1)[..., None]
        self._o_centre = self._op.T[:, None, :, None]  # (3, 1, n_o, 1)

        # Payload.
        payload = self.payload
        self._has_payload = payload is not None
        if payload is not None:
            P = self._tcp_placement @ np.asarray(payload.pose_in_tcp, dtype=float)
            self._pl_R = P[:3, :3].copy()  # payload frame in the TCP joint's frame
            self._pl_p = P[:3, 3].copy()
            self._pl_h = np.asarray(payload.size, dtype=float) * 0.5
            if np.any(self._pl_h <= 0.0):
                raise ValueError("payload size must be positive")
            self._pl_h_grown = self._pl_h + m
            self._pl_spheres = np.flatnonzero(~contact)
            self._pl_clusters = np.flatnonzero(~self._cl_contact)
            self._o_reach_payload = (self._o_aabb + float(np.linalg.norm(self._pl_h_grown))).T[:, :, None]
        self._pool: Any = None
        self._tau_pool: Any = None
        self._geom: Any = None
        self._geom_data: Any = None
        self._pin_model: Any = None
        self._pin_data: Any = None
        self._payload_model: Any = None
        self._kernel_args: Any = None
        if self.backend == "compiled":
            self._compiled_setup()

    def _compiled_setup(self) -> None:
        """The tables of the compiled kernels (contiguous arrays, in the numpy path's layout)."""
        from celltool.motion import check_compiled as cc

        f8 = np.float64
        c = np.ascontiguousarray
        chain = (c(self.chain._Rp, f8), c(self.chain._pp, f8), c(self.chain._M1, f8), c(self.chain._M2, f8))
        cl_local = self._cl_centre
        no, nm = len(self.obstacles), len(self._moving)
        i8 = np.int64
        if self._has_payload:
            pl = (
                c(self._pl_R),
                c(self._pl_p),
                c(self._pl_h, f8).reshape(1, 3),
                c(self._pl_h_grown, f8),
                c(self._pl_clusters, i8),
                c(self._o_reach_payload[:, :, 0].T),
            )
        else:
            pl = (np.eye(3), np.zeros(3), np.ones((1, 3)), np.ones(3), np.zeros(0, i8), np.zeros((no, 3)))
        geo = (
            c(self.sphere_joint, i8),
            c(self.sphere_center, f8),
            c(self._cl_joint, i8),
            c(cl_local),
            c(self._cl_bound, f8),
            c(self._cl_members, i8),
            c(self._cl_r2, f8),
            c(self._cp_a, i8),
            c(self._cp_b, i8),
            c(self._cp_r2, f8),
            c(self._np_a, i8),
            c(self._np_b, i8),
            c(self._np_r2, f8),
            c(self._moving, i8),
            c(self._o_reach[..., 0].transpose(1, 2, 0)).reshape(nm, no, 3),
            c(self._oR, f8).reshape(no, 3, 3),
            c(self._op, f8).reshape(no, 3),
            c(self._oh, f8).reshape(no, 3),
            bool(self._has_payload),
            int(self.tcp_joint),
            *pl,
            float(self.margin),
        )
        mass, lever, inertia, armature, gravity = cc.dynamics_tables(self.payload_model())
        dyn = (
            c(self.chain.axes, f8),
            mass,
            lever,
            inertia,
            armature,
            gravity,
            c(self.tau_max, f8),
            c(self._limited, i8),
            c(self._q_lower, f8),
            c(self._q_upper, f8),
        )
        self._kernels = cc
        self._kernel_args = (chain, geo, dyn)

    def _run_kernel(self, mode: int, Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        out = np.empty(len(Q), dtype=bool)
        if len(Q):
            chain, geo, dyn = self._kernel_args
            self._kernels.violations_kernel(
                np.ascontiguousarray(Q, dtype=float),
                np.ascontiguousarray(Qd, dtype=float),
                np.ascontiguousarray(Qdd, dtype=float),
                mode,
                out,
                chain,
                geo,
                dyn,
            )
        return out

    def __getstate__(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "obstacles": self.obstacles,
            "payload": self.payload,
            "n_threads": self.n_threads,
            "margin": self.margin,
            "backend": self.backend,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("backend", DEFAULT_BACKEND)
        self.__dict__.update(state)
        self._setup()

    def describe(self) -> dict[str, Any]:
        """Canonical description of the environment (for cache keys): obstacles, payload, margin."""
        return {
            "obstacles": [b.to_dict() for b in self.obstacles],
            "payload": None if self.payload is None else self.payload.to_dict(),
            "margin": self.margin,
        }

    # ------------------------------------------------------------------ batched numpy checks

    def sphere_centres(self, Rs: list[np.ndarray], ps: list[np.ndarray]) -> np.ndarray:
        """World centres of the robot spheres, followed by those of the broad-phase clusters.

        Args:
            Rs: nq + 1 joint rotations (3, 3, B) (from :meth:`SerialChain.frames_soa`).
            ps: nq + 1 joint positions (3, B) [m].

        Returns:
            (3, m + n_clusters, B) centres [m]; the first m columns are the robot spheres.
        """
        B = ps[0].shape[1]
        C = np.empty((3, self._n_spheres + len(self._cl_joint), B))
        for j, idx, localT, M in self._groups:
            if j == 0:  # fixed to the base: the local coordinates are world coordinates
                C[:, idx, :] = localT[:, :, None]
            else:
                R9 = np.ascontiguousarray(Rs[j]).reshape(9, B)
                C[:, idx, :] = (M @ R9).reshape(3, len(idx), B) + ps[j][:, None, :]
        return C

    def collisions(self, Q: Any) -> np.ndarray:
        """Which configurations collide (self, obstacles, carried box).

        Args:
            Q: (B, nq) joint angles [rad].

        Returns:
            (B,) bool, True where the configuration is in collision.
        """
        Q = _as_batch(Q, self.nq)
        if self._kernel_args is not None:
            return self._run_kernel(0, Q, Q, Q)
        out = np.zeros(len(Q), dtype=bool)
        for s in range(0, len(Q), CHUNK):
            out[s : s + CHUNK] = self._collisions_chunk(Q[s : s + CHUNK])
        return out

    def _collisions_chunk(self, Q: np.ndarray) -> np.ndarray:
        Rs, ps = self.chain.frames_soa(Q)
        P = self.sphere_centres(Rs, ps)
        CL = P[:, self._n_spheres :]
        # Narrow phases gather sphere centres from the flat view: sphere s of configuration b is column
        # s * B + b (np.take on it is much faster than fancy indexing of the 3-D array).
        Pf = P.reshape(3, -1)
        hit = np.zeros(len(Q), dtype=bool)
        if len(self.obstacles) and len(self._moving):
            self._spheres_vs_obstacles(Pf, CL, hit)
        if len(self._cp_a):
            self._self_collisions(Pf, CL, hit)
        if self._has_payload:
            Rt, pt = Rs[self.tcp_joint], ps[self.tcp_joint]
            PR = np.einsum("ilb,lj->ijb", Rt, self._pl_R, optimize=False)  # (3, 3, B)
            Pp = pt + np.einsum("ilb,l->ib", Rt, self._pl_p, optimize=False)  # (3, B)
            if len(self.obstacles):
                self._payload_vs_obstacles(PR, Pp, hit)
            if len(self._pl_clusters):
                self._payload_vs_spheres(PR, Pp, Pf, CL, hit)
        return hit

    def _self_collisions(self, Pf: np.ndarray, CL: np.ndarray, hit: np.ndarray) -> None:
        d = CL[:, self._cp_a] - CL[:, self._cp_b]  # (3, n_cp, B)
        near = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) < self._cp_r2[:, None]
        near &= ~hit
        cp, bi = np.nonzero(near)
        if not len(bi):
            return
        col = bi[:, None]
        B = len(hit)
        X = np.take(Pf, self._np_a[cp] * B + col, axis=1) - np.take(Pf, self._np_b[cp] * B + col, axis=1)
        d2 = X[0] * X[0] + X[1] * X[1] + X[2] * X[2]
        pair_hit = np.any(d2 < self._np_r2[cp], axis=1)
        hit[bi[pair_hit]] = True

    def _spheres_vs_obstacles(self, Pf: np.ndarray, CL: np.ndarray, hit: np.ndarray) -> None:
        # Broad phase: cluster bounding spheres against the obstacles' world AABBs.
        M = CL[:, self._moving, None, :]  # (3, n_moving, 1, B)
        o, r = self._o_centre, self._o_reach
        near = np.abs(M[0] - o[0]) <= r[0]  # (n_moving, n_o, B)
        near &= np.abs(M[1] - o[1]) <= r[1]
        near &= np.abs(M[2] - o[2]) <= r[2]
        near &= ~hit
        ci, oi, bi = np.nonzero(near)
        if not len(bi):
            return
        # Narrow phase: each sphere of a candidate cluster against the obstacle, in the obstacle's frame.
        cl = self._moving[ci]
        D = (
            np.take(Pf, self._cl_members[cl] * len(hit) + bi[:, None], axis=1) - self._op.T[:, oi, None]
        )  # (3, n, K)
        Ro = self._oR[oi]  # (n, 3, 3)
        h = self._oh[oi]
        d2 = np.zeros(D.shape[1:])
        for a in range(3):
            La = D[0] * Ro[:, 0, a, None] + D[1] * Ro[:, 1, a, None] + D[2] * Ro[:, 2, a, None]
            e = np.maximum(np.abs(La) - h[:, a, None], 0.0)
            d2 += e * e
        pair_hit = np.any(d2 < self._cl_r2[cl], axis=1)
        hit[bi[pair_hit]] = True

    def _payload_vs_obstacles(self, PR: np.ndarray, Pp: np.ndarray, hit: np.ndarray) -> None:
        hA = self._pl_h_grown
        o, r = self._op.T[:, :, None], self._o_reach_payload  # (3, n_o, 1)
        near = np.abs(Pp[0] - o[0]) <= r[0]  # (n_o, B)
        near &= np.abs(Pp[1] - o[1]) <= r[1]
        near &= np.abs(Pp[2] - o[2]) <= r[2]
        near &= ~hit
        oi, bi = np.nonzero(near)
        if not len(bi):
            return
        RA = np.ascontiguousarray(PR[:, :, bi].transpose(2, 0, 1))
        overlap = boxes_overlap(RA, Pp[:, bi].T, hA, self._oR[oi], self._op[oi], self._oh[oi])
        hit[bi[overlap]] = True

    def _payload_vs_spheres(
        self, PR: np.ndarray, Pp: np.ndarray, Pf: np.ndarray, CL: np.ndarray, hit: np.ndarray
    ) -> None:
        # Broad phase: cluster bounding spheres against the box (exact sphere-box test, grown radius).
        cls = self._pl_clusters
        X = CL[:, cls] - Pp[:, None, :]  # (3, k, B) offsets from the box centre
        d2 = np.zeros(X.shape[1:])
        for a in range(3):
            La = X[0] * PR[0, a] + X[1] * PR[1, a] + X[2] * PR[2, a]  # coordinate along box axis a
            e = np.maximum(np.abs(La) - self._pl_h[a], 0.0)
            d2 += e * e
        near = d2 < ((self._cl_bound[cls] + self.margin) ** 2)[:, None]
        near &= ~hit
        ci, bi = np.nonzero(near)
        if not len(bi):
            return
        cl = cls[ci]
        D = np.take(Pf, self._cl_members[cl] * len(hit) + bi[:, None], axis=1) - Pp[:, bi, None]  # (3, n, K)
        Rb = PR[:, :, bi]  # (3, 3, n)
        d2 = np.zeros(D.shape[1:])
        for a in range(3):
            La = D[0] * Rb[0, a, :, None] + D[1] * Rb[1, a, :, None] + D[2] * Rb[2, a, :, None]
            e = np.maximum(np.abs(La) - self._pl_h[a], 0.0)
            d2 += e * e
        pair_hit = np.any(d2 < self._cl_r2[cl], axis=1)
        hit[bi[pair_hit]] = True

    def _batches(self, Q: Any, Qd: Any, Qdd: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Q = _as_batch(Q, self.nq)
        Qd = _as_batch(Qd, self.nq, "Qd")
        Qdd = _as_batch(Qdd, self.nq, "Qdd")
        if not (Q.shape == Qd.shape == Qdd.shape):
            raise ValueError(f"Q, Qd, Qdd must have equal shapes, got {Q.shape}, {Qd.shape}, {Qdd.shape}")
        return Q, Qd, Qdd

    def torques(self, Q: Any, Qd: Any, Qdd: Any) -> np.ndarray:
        """Inverse-dynamics joint torques (B, nq) [N m] with the payload (RNEA, ``pin.rneaInParallel``).

        Args:
            Q, Qd, Qdd: (B, nq) joint angles [rad], velocities [rad/s], accelerations [rad/s^2].
        """
        Q, Qd, Qdd = self._batches(Q, Qd, Qdd)
        if self._kernel_args is not None:
            chain, _, dyn = self._kernel_args
            tau = np.empty(Q.shape)
            if len(Q):
                self._kernels.torques_kernel(
                    np.ascontiguousarray(Q),
                    np.ascontiguousarray(Qd),
                    np.ascontiguousarray(Qdd),
                    tau,
                    chain,
                    dyn,
                )
            return tau
        return self._pinocchio_torques(Q, Qd, Qdd)

    def _pinocchio_torques(self, Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        """RNEA of checked (B, nq) batches over :meth:`payload_model` in one ``pin.rneaInParallel`` call."""
        import pinocchio as pin

        if not len(Q):
            return np.empty(Q.shape)
        if self._tau_pool is None:
            self._tau_pool = pin.ModelPool(self.payload_model(), self.n_threads)
        # pinocchio wants (nq, B) column batches: the transpose of a C-ordered (B, nq) is F-ordered.
        tau = pin.rneaInParallel(
            self.n_threads,
            self._tau_pool,
            np.ascontiguousarray(Q).T,
            np.ascontiguousarray(Qd).T,
            np.ascontiguousarray(Qdd).T,
        )
        # A batch of one comes back as a flat vector: keep the (B, nq) shape in every case.
        return np.asarray(tau).reshape(self.nq, -1).T

    def torque_violations(self, Q: Any, Qd: Any, Qdd: Any) -> np.ndarray:
        """Which configurations need more than ``robot.tau_max`` on some joint: (B,) bool."""
        if self._kernel_args is not None:
            Q, Qd, Qdd = self._batches(Q, Qd, Qdd)
            return self._run_kernel(2, Q, Qd, Qdd)
        tau = self.torques(Q, Qd, Qdd)
        return np.any(np.abs(tau) > self.tau_max, axis=1)

    def position_violations(self, Q: Any) -> np.ndarray:
        """Which configurations leave the position limits of a finite-limit joint: (B,) bool."""
        Q = _as_batch(Q, self.nq)
        if not len(self._limited):
            return np.zeros(len(Q), dtype=bool)
        q = Q[:, self._limited]
        return np.any((q < self._q_lower[self._limited]) | (q > self._q_upper[self._limited]), axis=1)

    def violations(self, Q: Any, Qd: Any, Qdd: Any) -> np.ndarray:
        """Which configurations collide, exceed a torque limit or a position limit: (B,) bool.

        This is the cost function's question in VP-STO (one call per population). The compiled
        backend answers it for blocks of configurations at once (position limits, collisions and torques
        of every configuration of the block, combined).
        """
        if self._kernel_args is not None:
            Q, Qd, Qdd = self._batches(Q, Qd, Qdd)
            return self._run_kernel(1, Q, Qd, Qdd)
        return self.position_violations(Q) | self.collisions(Q) | self.torque_violations(Q, Qd, Qdd)

    def reference_torques(self, Q: Any, Qd: Any, Qdd: Any) -> np.ndarray:
        """Inverse-dynamics joint torques (B, nq) [N m] with the payload from pinocchio's RNEA alone
        (``pin.rneaInParallel`` over :meth:`payload_model`, never the compiled kernel): the reference
        the dense validator checks torques with. Bit for bit the torques of ``pin.rnea`` called per
        configuration.

        Args:
            Q, Qd, Qdd: (B, nq) joint angles [rad], velocities [rad/s], accelerations [rad/s^2].
        """
        return self._pinocchio_torques(*self._batches(Q, Qd, Qdd))

    def payload_model(self) -> Any:
        """The pinocchio model with the payload's inertia at the TCP (the robot's model without one)."""
        if self._payload_model is None:
            if self.payload is None:
                self._payload_model = self.robot.model
            else:
                self._payload_model = self.robot.payload_model(self.payload)
        return self._payload_model

    # ------------------------------------------------------------------ pinocchio/coal reference

    def geometry_model(self) -> Any:
        """The combined pinocchio GeometryModel the reference checks use.

        Objects: the robot spheres (``sphere_k``, coal.Sphere on their joints), the obstacles
        (``obstacle_i_<name>``, coal.Box on joint 0 at their pose) and, with a payload, the carried
        box (``payload``, coal.Box on the TCP's joint at the TCP placement times
        ``payload.pose_in_tcp``; against obstacles a copy grown by ``margin``, ``payload_grown``). Collision pairs are exactly those of the numpy checks; the
        security margin of each pair is set in :meth:`geometry_data`.
        """
        if self._geom is None:
            self._geom, self._pair_margins = self._build_geometry()
        return self._geom

    def _build_geometry(self) -> tuple[Any, np.ndarray]:
        import coal
        import pinocchio as pin

        geom = pin.GeometryModel()
        ns = len(self.sphere_joint)
        for k in range(ns):
            placement = pin.SE3(np.eye(3), self.sphere_center[k].copy())
            geom.addGeometryObject(
                pin.GeometryObject(
                    f"sphere_{k}",
                    int(self.sphere_joint[k]),
                    placement,
                    coal.Sphere(float(self.sphere_radius[k])),
                )
            )
        obstacle_ids = []
        for i, box in enumerate(self.obstacles):
            pose = np.asarray(box.pose, dtype=float)
            placement = pin.SE3(pose[:3, :3].copy(), pose[:3, 3].copy())
            size = [float(v) for v in box.size]
            obstacle_ids.append(
                geom.addGeometryObject(
                    pin.GeometryObject(f"obstacle_{i}_{box.name}", 0, placement, coal.Box(*size))
                )
            )
        pairs: list[tuple[int, int, float]] = [(int(a), int(b), self.margin) for a, b in self.self_pairs]
        moving = [k for k in range(ns) if self.sphere_joint[k] != 0]
        pairs += [(k, o, self.margin) for k in moving for o in obstacle_ids]
        if self._has_payload:
            P = pin.SE3(self._pl_R.copy(), self._pl_p.copy())
            payload_id = geom.addGeometryObject(
                pin.GeometryObject("payload", self.tcp_joint, P, coal.Box(*(2.0 * self._pl_h)))
            )
            grown_id = payload_id
            if self.margin > 0.0:
                grown_id = geom.addGeometryObject(
                    pin.GeometryObject(
                        "payload_grown", self.tcp_joint, P, coal.Box(*(2.0 * self._pl_h_grown))
                    )
                )
            pairs += [(grown_id, o, 0.0) for o in obstacle_ids]
            pairs += [(int(k), payload_id, self.margin) for k in self._pl_spheres]
        for a, b, _ in pairs:
            geom.addCollisionPair(pin.CollisionPair(a, b))
        return geom, np.array([mg for _, _, mg in pairs], dtype=float)

    def geometry_data(self) -> Any:
        """A fresh GeometryData of :meth:`geometry_model` with the pairs' security margins set."""
        geom = self.geometry_model()
        data = geom.createData()
        self._apply_margins(data)
        return data

    def _apply_margins(self, data: Any) -> None:
        for k, mg in enumerate(self._pair_margins):
            data.collisionRequests[k].security_margin = float(mg)

    def reference_collisions(self, Q: Any) -> np.ndarray:
        """The collision question answered one configuration at a time with ``pin.computeCollisions``.

        Args:
            Q: (B, nq) joint angles [rad].

        Returns:
            (B,) bool, True where some pair of :meth:`geometry_model` collides.
        """
        import pinocchio as pin

        Q = _as_batch(Q, self.nq)
        geom = self.geometry_model()
        if self._geom_data is None:
            self._geom_data = self.geometry_data()
            self._pin_model = self.robot.model
            self._pin_data = self._pin_model.createData()
        model, data, gdata = self._pin_model, self._pin_data, self._geom_data
        out = np.zeros(len(Q), dtype=bool)
        for i, q in enumerate(Q):
            out[i] = pin.computeCollisions(model, data, geom, gdata, q, True)
        return out

    def is_valid(self, q: Any) -> bool:
        """Whether one configuration is free and within its position limits (the fastest single check).

        For single configurations (a sampling planner's validity callback) the batched numpy path costs
        its fixed overhead of a few hundred microseconds, so this uses one ``pin.computeCollisions``
        call on :meth:`geometry_model` (same objects, same pairs; a few microseconds).

        Args:
            q: (nq,) joint angles [rad] (any sequence of floats).
        """
        import pinocchio as pin

        q = np.asarray(q, dtype=float).reshape(self.nq)
        for j in self._limited_list:
            if q[j] < self._q_lower[j] or q[j] > self._q_upper[j]:
                return False
        if self._geom_data is None:
            self.reference_collisions(q[None, :])
        return not pin.computeCollisions(
            self._pin_model, self._pin_data, self._geom, self._geom_data, q, True
        )

    def reference_collisions_parallel(self, Q: Any) -> np.ndarray:
        """The reference collision question for a batch with ``pin.computeCollisionsInParallel``.

        Args:
            Q: (B, nq) joint angles [rad].

        Returns:
            (B,) bool.
        """
        import pinocchio as pin

        Q = _as_batch(Q, self.nq)
        if self._pool is None:
            self._pool = pin.GeometryPool(self.robot.model, self.geometry_model(), self.n_threads)
            for gd in self._pool.getGeometryDatas():
                self._apply_margins(gd)
        res = pin.computeCollisionsInParallel(
            self.n_threads, self._pool, np.ascontiguousarray(Q).T, True, False
        )
        return np.asarray(res, dtype=bool).reshape(len(Q))

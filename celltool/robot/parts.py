"""The parts of a module: bodies, joints, connectors, collision capsules and visuals, and poses.

These are the normalised types every module format ends up as (celltool's own JSON,
:mod:`celltool.robot.modules`, and Timor/CoBRA databases, :mod:`celltool.robot.timor`), and the
pose parser both formats share. Frames and conventions: see :mod:`celltool.robot.modules`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from celltool.errors import ModuleLibraryError
from celltool.geometry import pose_from_xyz_rpy

ROT_X_PI = np.diag([1.0, -1.0, -1.0, 1.0])  #: 4x4 rotation by pi about x (connector mating)


@dataclass(frozen=True)
class Capsule:
    """A collision capsule: the points within ``radius`` [m] of the segment ``a``-``b`` (3,) [m], in the
    frame of the body that owns it. A sphere is a capsule with ``a == b``."""

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Visual:
    """A visual shape: ``kind`` cylinder (``radius``, ``length`` along z), box (``size`` full sides),
    sphere (``radius``) or capsule (``radius``, ``length`` of the segment along z); ``pose`` (4x4) is the
    shape centre in the body frame; ``rgba`` its colour."""

    kind: str
    params: dict[str, Any]
    pose: np.ndarray
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.72, 1.0)


@dataclass(frozen=True)
class Body:
    """A rigid body of a module: ``mass`` [kg], ``com`` (3,) [m] and ``inertia`` (3, 3) [kg m^2] about the
    centre of mass, in the body frame; collision ``capsules`` and ``visuals`` in the body frame."""

    id: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    capsules: tuple[Capsule, ...] = ()
    visuals: tuple[Visual, ...] = ()


@dataclass(frozen=True)
class Joint:
    """A joint between two bodies of one module.

    Attributes:
        type: revolute | continuous | prismatic | fixed.
        pose_parent: (4, 4) joint frame in the parent body frame (z = axis).
        pose_child: (4, 4) child body frame in the joint frame.
        lower, upper: position limits [rad] (-inf/+inf for endless joints).
        velocity, acceleration, torque: limits [rad/s], [rad/s^2], [N m] (inf allowed).
        armature: reflected rotor inertia gear_ratio^2 * motor_inertia [kg m^2].
    """

    id: str
    parent: str
    child: str
    type: str
    pose_parent: np.ndarray
    pose_child: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf
    acceleration: float = math.inf
    torque: float = math.inf
    armature: float = 0.0

    @property
    def endless(self) -> bool:
        return self.type == "continuous" or (math.isinf(self.lower) and math.isinf(self.upper))


@dataclass(frozen=True)
class Connector:
    """An interface of a module: on ``body``, at ``pose`` (4x4, z pointing away from the body).

    Two connectors fit when ``type`` and ``size`` are equal and the genders are m/f or h/h.
    """

    id: str
    body: str
    pose: np.ndarray
    type: str
    size: tuple[Any, ...]
    gender: str

    def fits(self, other: Connector) -> bool:
        genders = {self.gender, other.gender}
        return (
            self.type == other.type
            and tuple(self.size) == tuple(other.size)
            and (genders == {"m", "f"} or genders == {"h"})
        )

    def describe(self) -> str:
        size = "/".join(str(s) for s in self.size) or "-"
        return f"{self.type}:{size}:{self.gender}"


@dataclass(frozen=True)
class Module:
    """One module, normalised (see the module docstring for frames).

    Attributes:
        id: the id used in composition strings (never contains ``-``).
        name: human-readable name.
        kind: base | motor | link | elbow | tool.
        bodies: bodies in chain order, from the ``in`` connector's body to the ``out`` connector's body.
        joints: joints in chain order; joint k connects ``bodies[k']`` to the next body.
        inp, out: the two connectors.
        data: the module's source JSON (canonical, part of every robot's cache key).
    """

    id: str
    name: str
    kind: str
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    inp: Connector
    out: Connector
    data: dict[str, Any] = field(repr=False, compare=False, default_factory=dict)

    @cached_property
    def n_motors(self) -> int:
        """Number of actuated joints (each counts as one motor; computed once: the design space's ranking
        reads it millions of times)."""
        return sum(1 for j in self.joints if j.type != "fixed")

    @property
    def mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    @property
    def is_base(self) -> bool:
        return self.inp.type == "base"

    @property
    def is_tool(self) -> bool:
        return self.out.type == "eef"

    @property
    def supported(self) -> bool:
        """Whether a celltool robot can be built with it (revolute, continuous and fixed joints only)."""
        return all(j.type in ("revolute", "continuous", "fixed") for j in self.joints)

    def summary(self) -> dict[str, Any]:
        """A short JSON-able description (for ``celltool modules list``)."""
        return {
            "id": self.id,
            "name": self.name,
            "kind": self.kind,
            "motors": self.n_motors,
            "mass": round(self.mass, 6),
            "in": self.inp.describe(),
            "out": self.out.describe(),
        }


#: The largest distance [m] a module's geometry may span from its body frames (a coordinate, a size):
#: far beyond any module, small enough that nothing downstream overflows.
MAX_MODULE_LENGTH = 10.0
#: The largest mass of one body [kg].
MAX_BODY_MASS = 1e5


def parse_vector(v: Any, n: int, where: str, key: str, *, length: bool = False) -> np.ndarray:
    """``n`` finite numbers from ``v`` (ModuleLibraryError naming ``where`` and ``key`` otherwise);
    ``length``: coordinates [m], each within :data:`MAX_MODULE_LENGTH`."""
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ModuleLibraryError(f"{where}: {key!r} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ModuleLibraryError(f"{where}: {key!r} must be {n} finite numbers, got {v!r}")
    if length and np.abs(a).max(initial=0.0) > MAX_MODULE_LENGTH:
        raise ModuleLibraryError(
            f"{where}: {key!r} must lie within {MAX_MODULE_LENGTH:g} m, got {a.tolist()}"
        )
    return a


def check_number(
    value: float,
    where: str,
    key: str,
    *,
    ge: float | None = None,
    gt: float | None = None,
    inf: bool = False,
    error: type[Exception] = ModuleLibraryError,
) -> float:
    """``value`` if it is a number in range, else one ``error`` naming ``where`` and ``key``.

    Every number read from a module library, a Timor database or a URDF goes through here: NaN is
    never accepted, infinities only where ``inf`` is true (limits that do not exist), and the bounds
    ``ge`` (>=) and ``gt`` (>) are checked.
    """
    x = float(value)
    if math.isnan(x):
        raise error(f"{where}: {key} is NaN; it must be a number")
    if math.isinf(x) and not inf:
        raise error(f"{where}: {key} must be finite, got {x}")
    if ge is not None and not x >= ge:
        raise error(f"{where}: {key} must be >= {ge:g}, got {x}")
    if gt is not None and not x > gt:
        raise error(
            f"{where}: {key} must be positive, got {x}"
            if gt == 0
            else f"{where}: {key} must be > {gt:g}, got {x}"
        )
    return x


def parse_inertia(v: Any, where: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape == (3,):
        a = np.diag(a)
    elif a.shape == (6,):  # ixx iyy izz ixy ixz iyz
        ixx, iyy, izz, ixy, ixz, iyz = a
        a = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if a.shape != (3, 3) or not np.all(np.isfinite(a)) or not np.allclose(a, a.T, atol=1e-12):
        raise ModuleLibraryError(f"{where}: inertia must be [ixx, iyy, izz], 6 values or a symmetric 3x3")
    if np.linalg.eigvalsh(a).min() < -1e-12:
        raise ModuleLibraryError(f"{where}: inertia is not positive semi-definite")
    return a


def parse_pose(v: Any, where: str) -> np.ndarray:
    """A pose from ``{"xyz": [...], "rpy": [...]}`` (R = Rz Ry Rx) or a 4x4 nested list."""
    if v is None:
        return np.eye(4)
    if isinstance(v, Mapping):
        xyz = parse_vector(v.get("xyz", [0, 0, 0]), 3, where, "xyz", length=True)
        rpy = parse_vector(v.get("rpy", [0, 0, 0]), 3, where, "rpy")
        return pose_from_xyz_rpy(xyz, rpy)
    try:
        T = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ModuleLibraryError(f"{where}: pose must be {{xyz, rpy}} or a 4x4 matrix") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ModuleLibraryError(f"{where}: pose must be {{xyz, rpy}} or a 4x4 homogeneous matrix")
    if np.abs(T[:3, 3]).max() > MAX_MODULE_LENGTH:
        raise ModuleLibraryError(f"{where}: pose translation must lie within {MAX_MODULE_LENGTH:g} m")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ModuleLibraryError(f"{where}: pose rotation is not a proper rotation")
    return T

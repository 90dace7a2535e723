"""Small shared geometric types: oriented boxes (obstacles, conveyor, pallet, carried boxes) and payloads.

Frames: the world frame has z up and the robot base at its origin. Poses are 4x4 homogeneous
matrices (float64) mapping local coordinates to world coordinates; lengths are in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def pose_from_xyz_rpy(xyz: Any, rpy: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 pose from a translation [m] and roll-pitch-yaw [rad] (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T


def rot_z(angle: float) -> np.ndarray:
    """3x3 rotation about z by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Box:
    """An oriented box: ``size`` are the full side lengths [m] along its local x, y, z; ``pose`` is
    the world pose of its centre (4x4)."""

    name: str
    size: tuple[float, float, float]
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    kind: str = "obstacle"  #: obstacle | conveyor | pallet | floor | box (a box to palletize)

    @property
    def half_extents(self) -> np.ndarray:
        return 0.5 * np.asarray(self.size, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "size": [float(v) for v in self.size],
            "pose": np.asarray(self.pose, dtype=float).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Box:
        return cls(
            name=str(d["name"]),
            size=tuple(float(v) for v in d["size"]),  # type: ignore[arg-type]
            pose=np.asarray(d["pose"], dtype=float).reshape(4, 4),
            kind=str(d.get("kind", "obstacle")),
        )


@dataclass(frozen=True)
class Payload:
    """A box carried by the vacuum gripper.

    The box hangs below the tool: its centre lies at ``(0, 0, size[2] / 2)`` in the TCP frame (the TCP
    z axis points out of the tool, towards the box), its sides aligned with the TCP axes.
    ``mass`` [kg]; the inertia is that of a homogeneous box.
    """

    mass: float
    size: tuple[float, float, float]

    @property
    def pose_in_tcp(self) -> np.ndarray:
        T = np.eye(4)
        T[2, 3] = 0.5 * float(self.size[2])
        return T

    @property
    def inertia(self) -> np.ndarray:
        """3x3 inertia about the box centre [kg m^2]."""
        x, y, z = (float(v) for v in self.size)
        m = float(self.mass)
        return np.diag([m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0])

    def to_dict(self) -> dict[str, Any]:
        return {"mass": float(self.mass), "size": [float(v) for v in self.size]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Payload:
        return cls(mass=float(d["mass"]), size=tuple(float(v) for v in d["size"]))  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------------------------
# overlap of oriented boxes: the one separating-axis test (the checker, scenes and scenarios use it)


def obb_overlap(
    RA: np.ndarray,
    pA: np.ndarray,
    hA: np.ndarray,
    RB: np.ndarray,
    pB: np.ndarray,
    hB: np.ndarray,
    *,
    tol: float = 0.0,
) -> np.ndarray:
    """Exact overlap test of oriented box pairs (separating-axis theorem, all 15 axes), vectorized.

    Leading dimensions broadcast against each other (e.g. ``(N, 1, ...)`` with ``(1, M, ...)`` gives
    every pair of two lists).

    Args:
        RA: (..., 3, 3) rotations of boxes A (columns: the box axes in the world frame).
        pA: (..., 3) centres of boxes A [m].
        hA: (..., 3) or (3,) half extents of boxes A [m].
        RB, pB, hB: the same for boxes B.
        tol: [m] a penetration of at most ``tol`` along some axis counts as touching, not overlapping
            (stacked boxes touch). Touching boxes are separated.

    Returns:
        (...) bool, True where the boxes overlap.
    """
    RA = np.asarray(RA, dtype=float)
    RB = np.asarray(RB, dtype=float)
    pA = np.asarray(pA, dtype=float)
    pB = np.asarray(pB, dtype=float)
    shape = np.broadcast_shapes(RA.shape[:-2], RB.shape[:-2], pA.shape[:-1], pB.shape[:-1])
    hA = np.broadcast_to(np.asarray(hA, dtype=float), (*shape, 3))
    hB = np.broadcast_to(np.asarray(hB, dtype=float), (*shape, 3))
    Rm = np.einsum("...ji,...jk->...ik", RA, RB)  # B's axes in A's frame
    t = np.einsum("...ji,...j->...i", RA, pB - pA)  # B's centre in A's frame
    absR = np.abs(Rm) + 1e-12  # guards the edge-edge axes of (nearly) parallel edges
    sep = np.zeros(shape, dtype=bool)
    # Face axes of A: L = a_i.
    rB = np.einsum("...ij,...j->...i", absR, hB)
    sep |= np.any(np.abs(t) >= hA + rB - tol, axis=-1)
    # Face axes of B: L = b_j.
    rA = np.einsum("...ij,...i->...j", absR, hA)
    tB = np.einsum("...ij,...i->...j", Rm, t)
    sep |= np.any(np.abs(tB) >= rA + hB - tol, axis=-1)
    # Edge-edge axes: L = a_i x b_j (length sin(angle) = sqrt(1 - Rm_ij^2): the tolerance scales with it).
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = hA[..., i1] * absR[..., i2, j] + hA[..., i2] * absR[..., i1, j]
            rb = hB[..., j1] * absR[..., i, j2] + hB[..., j2] * absR[..., i, j1]
            tl = np.abs(t[..., i2] * Rm[..., i1, j] - t[..., i1] * Rm[..., i2, j])
            if tol:
                length = np.sqrt(np.maximum(0.0, 1.0 - Rm[..., i, j] ** 2))
                sep |= (length > 1e-9) & (tl >= ra + rb - tol * length)
            else:
                sep |= tl >= ra + rb
    return ~sep


def _box_arrays(boxes: Sequence[Box], margin: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    T = np.array([np.asarray(b.pose, dtype=float) for b in boxes]).reshape(-1, 4, 4)
    h = np.array([b.half_extents for b in boxes], dtype=float).reshape(-1, 3) + margin
    return T[:, :3, :3], T[:, :3, 3], h


def overlap_matrix(a: Sequence[Box], b: Sequence[Box], margin: float = 0.0, tol: float = 1e-9) -> np.ndarray:
    """Which boxes of ``a`` overlap which boxes of ``b`` (:func:`obb_overlap` of every pair).

    Args:
        a: N boxes (grown by ``margin`` [m] on every side).
        b: M boxes.
        margin: [m] (a conservative, square-cornered inflation of ``a``).
        tol: [m] penetration below this counts as touching.

    Returns:
        (N, M) bool.
    """
    if not a or not b:
        return np.zeros((len(a), len(b)), dtype=bool)
    RA, pA, hA = _box_arrays(a, margin)
    RB, pB, hB = _box_arrays(b)
    return obb_overlap(RA[:, None], pA[:, None], hA[:, None], RB[None], pB[None], hB[None], tol=float(tol))


def boxes_overlap(a: Box, b: Box, margin: float = 0.0, tol: float = 1e-9) -> bool:
    """Whether two oriented boxes overlap (see :func:`overlap_matrix`; ``margin`` grows ``a``)."""
    return bool(overlap_matrix([a], [b], margin=margin, tol=tol)[0, 0])


def points_in_box(points: np.ndarray, box: Box, margin: float = 0.0) -> np.ndarray:
    """Which points lie strictly inside ``box`` grown by ``margin`` on every side.

    Args:
        points: (n, 3) world points [m].
        box: the box.
        margin: [m] added to each half extent (negative shrinks).

    Returns:
        (n,) bool.
    """
    P = np.atleast_2d(np.asarray(points, dtype=float))
    T = np.asarray(box.pose, dtype=float)
    local = (P - T[:3, 3]) @ T[:3, :3]
    return np.all(np.abs(local) < box.half_extents + margin, axis=1)

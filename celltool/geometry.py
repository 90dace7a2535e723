"""Small shared geometric types: oriented boxes (obstacles, conveyor, pallet, carried boxes) and payloads.

Frames: the world frame has z up and the robot base at its origin. Poses are 4x4 homogeneous
matrices (float64) mapping local coordinates to world coordinates; lengths are in metres.
"""

from __future__ import annotations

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

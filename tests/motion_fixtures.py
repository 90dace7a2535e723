"""Shared robots and scenes for the motion-core tests and benchmarks.

:class:`UR5Robot` mirrors the attributes of :class:`celltool.robot.model.RobotModel` that the motion core
uses (pinocchio ``model``, limits, ``tcp_frame_id``, collision spheres, ``self_pairs``,
``collision_model``, ``payload_model``), built from the UR5 URDF of example-robot-data with a hand-made
sphere decomposition of its links. It lets the checker, validator, retimer and AIT* be tested on a
well-known 6-axis arm without depending on the module library.

The UR5 has no acceleration limits in its URDF; the values used here (8 rad/s^2 for the three large
joints, 10 rad/s^2 for the wrist) are assumptions of this fixture.
"""

from __future__ import annotations

import sysconfig
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from celltool.geometry import Box, Payload, pose_from_xyz_rpy
from celltool.hashing import content_hash

#: Hand-made sphere decomposition of the UR5 links: (joint index, centre in the joint frame [m], radius [m]).
#: Joint frames follow the URDF (pinocchio): the upper arm runs along z of joint 2 to the elbow at
#: (0, -0.1197, 0.425); the forearm along z of joint 3 to (0, 0, 0.39225).
UR5_SPHERES: list[tuple[int, tuple[float, float, float], float]] = [
    (0, (0.0, 0.0, 0.03), 0.06),  # base
    (1, (0.0, 0.0, 0.0), 0.075),  # shoulder
    (1, (0.0, 0.07, 0.0), 0.07),
    (2, (0.0, 0.0, 0.0), 0.075),  # upper arm
    (2, (0.0, 0.0, 0.11), 0.06),
    (2, (0.0, 0.0, 0.22), 0.06),
    (2, (0.0, 0.0, 0.33), 0.06),
    (2, (0.0, -0.05, 0.425), 0.065),  # elbow
    (3, (0.0, 0.0, 0.09), 0.05),  # forearm
    (3, (0.0, 0.0, 0.19), 0.05),
    (3, (0.0, 0.0, 0.29), 0.05),
    (3, (0.0, 0.0, 0.39), 0.05),
    (4, (0.0, 0.06, 0.0), 0.045),  # wrist 1
    (5, (0.0, 0.0, 0.06), 0.045),  # wrist 2
    (6, (0.0, 0.04, 0.0), 0.045),  # wrist 3 and flange
]


def ur5_urdf_path() -> Path:
    """Path of the UR5 URDF shipped by example-robot-data (found through site-packages)."""
    root = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    return root / "ur_description" / "urdf" / "ur5_robot.urdf"


@dataclass
class UR5Robot:
    """A UR5 exposing the RobotModel attributes the motion core needs (see the module docstring).

    Attributes:
        model: pinocchio Model (6 revolute joints, nq == nv == 6).
        v_max, a_max, tau_max: (6,) limits [rad/s, rad/s^2, N m].
        q_lower, q_upper: (6,) position limits [rad] (the URDF's +-2 pi, elbow +-pi).
        tcp_frame_id: the ``tool0`` frame (z out of the flange).
        sphere_joint (m,), sphere_center (m, 3), sphere_radius (m,): collision spheres.
        self_pairs (k, 2): sphere pairs on bodies at least two joints apart.
    """

    model: Any = field(default=None)
    name: str = "ur5-fixture"

    def __post_init__(self) -> None:
        if self.model is None:
            self.model = pin.buildModelFromUrdf(str(ur5_urdf_path()))
        m = self.model
        self.nq = int(m.nq)
        self.v_max = np.array(m.velocityLimit, dtype=float)
        self.a_max = np.array([8.0, 8.0, 8.0, 10.0, 10.0, 10.0])
        self.tau_max = np.array(m.effortLimit, dtype=float)
        self.q_lower = np.array(m.lowerPositionLimit, dtype=float)
        self.q_upper = np.array(m.upperPositionLimit, dtype=float)
        self.tcp_frame_id = int(m.getFrameId("tool0"))
        self.sphere_joint = np.array([s[0] for s in UR5_SPHERES], dtype=int)
        self.sphere_center = np.array([s[1] for s in UR5_SPHERES], dtype=float)
        self.sphere_radius = np.array([s[2] for s in UR5_SPHERES], dtype=float)
        i, j = np.triu_indices(len(UR5_SPHERES), k=1)
        keep = np.abs(self.sphere_joint[i] - self.sphere_joint[j]) >= 2
        self.self_pairs = np.stack([i[keep], j[keep]], axis=1)
        self.description = {"fixture": self.name, "spheres": UR5_SPHERES}
        self.key = content_hash(self.description)

    @cached_property
    def collision_model(self) -> Any:
        """The spheres as coal.Sphere geometry objects, with ``self_pairs`` as collision pairs."""
        import coal

        geom = pin.GeometryModel()
        for k, (joint, centre, radius) in enumerate(UR5_SPHERES):
            placement = pin.SE3(np.eye(3), np.array(centre))
            geom.addGeometryObject(pin.GeometryObject(f"sphere_{k}", joint, placement, coal.Sphere(radius)))
        for a, b in self.self_pairs:
            geom.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        return geom

    def payload_model(self, payload: Payload | None) -> Any:
        """A copy of ``model`` with the payload's inertia added to the TCP's joint."""
        model = pin.Model(self.model)
        if payload is None:
            return model
        frame = model.frames[self.tcp_frame_id]
        placement = frame.placement * pin.SE3(payload.pose_in_tcp)
        inertia = pin.Inertia(float(payload.mass), np.zeros(3), payload.inertia)
        model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + placement.act(inertia)
        return model

    def fk(self, q: Any) -> np.ndarray:
        """TCP pose (4, 4) at ``q`` (6,) [rad]."""
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return np.array(data.oMf[self.tcp_frame_id].homogeneous)


def cluttered_scene() -> list[Box]:
    """A palletization-like cell around the UR5: floor, conveyor, pallet, pillars, a wall and stacked boxes.

    Returns:
        Twelve obstacle boxes, some rotated about z and one tilted, all within reach of the arm.
    """
    boxes = [
        Box("floor", (3.0, 3.0, 0.1), pose_from_xyz_rpy((0.0, 0.0, -0.05)), "floor"),
        Box("conveyor", (1.6, 0.4, 0.35), pose_from_xyz_rpy((0.0, 0.6, 0.175)), "conveyor"),
        Box("pallet", (0.6, 0.5, 0.15), pose_from_xyz_rpy((0.55, -0.3, 0.075), (0, 0, 0.3)), "pallet"),
        Box("pillar_a", (0.12, 0.12, 1.2), pose_from_xyz_rpy((-0.5, -0.5, 0.6)), "obstacle"),
        Box("pillar_b", (0.1, 0.1, 1.0), pose_from_xyz_rpy((0.7, 0.45, 0.5), (0, 0, 0.7)), "obstacle"),
        Box("wall", (0.05, 1.6, 1.4), pose_from_xyz_rpy((-0.85, 0.0, 0.7)), "obstacle"),
        Box("beam", (1.2, 0.08, 0.08), pose_from_xyz_rpy((0.2, 0.0, 1.05), (0.2, 0.1, 0.4)), "obstacle"),
        Box("stack_1", (0.3, 0.2, 0.2), pose_from_xyz_rpy((0.45, -0.35, 0.25), (0, 0, 0.3)), "box"),
        Box("stack_2", (0.3, 0.2, 0.2), pose_from_xyz_rpy((0.65, -0.25, 0.25), (0, 0, 0.3)), "box"),
        Box("stack_3", (0.3, 0.2, 0.2), pose_from_xyz_rpy((0.55, -0.3, 0.45), (0, 0, 0.3)), "box"),
        Box("waiting", (0.3, 0.2, 0.2), pose_from_xyz_rpy((-0.3, 0.6, 0.45), (0, 0, 1.2)), "box"),
        Box("shelf", (0.4, 0.3, 0.02), pose_from_xyz_rpy((-0.4, -0.6, 0.8), (0.3, 0.0, 0.0)), "obstacle"),
    ]
    return boxes


def carried_box() -> Payload:
    """A 3 kg box of 0.3 x 0.2 x 0.2 m carried below the TCP."""
    return Payload(mass=3.0, size=(0.3, 0.2, 0.2))

"""The dense validator passes exact limit-riding motions and catches collisions and limit breaches."""

from __future__ import annotations

import numpy as np
import pytest
from motion_fixtures import UR5Robot

from celltool.geometry import Box, Payload, pose_from_xyz_rpy
from celltool.motion.check import BatchChecker
from celltool.motion.trajectory import SynchronizedTrapezoid
from celltool.motion.validate import validate_trajectory

Q_A = np.array([0.3, -1.9, 1.4, -1.1, -1.57, 0.0])
Q_B = np.array([1.9, -1.3, 0.9, -1.4, -1.57, 0.8])
FLOOR = Box("floor", (3.0, 3.0, 0.1), pose_from_xyz_rpy((0.0, 0.0, -0.05)), "floor")


@pytest.fixture(scope="module")
def robot() -> UR5Robot:
    return UR5Robot()


def test_minimum_time_motion_is_valid_and_rides_a_limit(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, [FLOOR])
    assert not checker.reference_collisions(np.stack([Q_A, Q_B])).any()
    traj = SynchronizedTrapezoid(Q_A, Q_B, robot.v_max, robot.a_max)
    report = validate_trajectory(traj, checker)
    assert report.ok, report.message
    assert report.n_samples >= 2000
    assert report.first_violation_time is None
    # The time-optimal motion saturates the acceleration (and here also the velocity) of joint 0.
    assert report.max_acceleration_ratio == pytest.approx(1.0, abs=1e-9)
    assert 0.0 < report.max_velocity_ratio <= 1.0 + 1e-9
    assert 0.0 < report.max_torque_ratio < 1.0


def test_velocity_violation_is_caught(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, [FLOOR])
    traj = SynchronizedTrapezoid(Q_A, Q_B, 1.5 * robot.v_max, robot.a_max)
    report = validate_trajectory(traj, checker)
    assert not report.ok
    # Every joint peaks at mid-motion; the sample grid comes within one step of that peak.
    peak = float(np.max(np.abs(traj.sample(np.array([0.5 * traj.duration]))[1][0]) / robot.v_max))
    assert peak * (1.0 - 2e-3) <= report.max_velocity_ratio <= peak * (1.0 + 1e-12)
    assert report.max_velocity_ratio > 1.1
    assert 0.0 < report.first_violation_time < traj.duration
    assert "velocity" in report.message


def test_motion_through_an_obstacle_is_caught(robot: UR5Robot) -> None:
    mid = 0.5 * (Q_A + Q_B)
    tcp = robot.fk(mid)[:3, 3]
    block = Box("block", (0.15, 0.15, 0.15), pose_from_xyz_rpy(tcp))
    checker = BatchChecker(robot, [FLOOR, block])
    assert not checker.reference_collisions(np.stack([Q_A, Q_B])).any()
    traj = SynchronizedTrapezoid(Q_A, Q_B, robot.v_max, robot.a_max)
    report = validate_trajectory(traj, checker, dt=2e-3)
    assert not report.ok
    assert report.n_collisions > 0
    assert report.n_samples == int(np.ceil(traj.duration / 2e-3 - 1e-9)) + 1
    assert 0.0 < report.first_violation_time < 0.5 * traj.duration


def test_heavy_payload_breaks_torque(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, [FLOOR], Payload(mass=60.0, size=(0.3, 0.2, 0.2)))
    traj = SynchronizedTrapezoid(Q_A, Q_B, robot.v_max, robot.a_max)
    report = validate_trajectory(traj, checker, n=500)
    assert not report.ok and report.n_torque > 0 and report.max_torque_ratio > 1.0
    assert report.n_samples == 500


def test_bad_sampling_request(robot: UR5Robot) -> None:
    traj = SynchronizedTrapezoid(Q_A, Q_B, robot.v_max, robot.a_max)
    with pytest.raises(ValueError, match="at least 2 samples"):
        validate_trajectory(traj, BatchChecker(robot, []), n=1)
    with pytest.raises(ValueError, match="dt"):
        validate_trajectory(traj, BatchChecker(robot, []), dt=0.0)

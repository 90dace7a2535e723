"""Batched damped-least-squares IK on the UR5 (example-robot-data) and on reduced 5-axis models."""

from __future__ import annotations

import site
from pathlib import Path

import numpy as np
import pytest

from celltool.motion.ik import IKOptions, IKRobot, InverseKinematics, log3
from celltool.motion.ways import wrap

pin = pytest.importorskip("pinocchio")


def _ur5_urdf() -> Path:
    for root in site.getsitepackages():
        path = Path(root) / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
        if path.exists():
            return path
    pytest.skip("example-robot-data UR5 URDF not installed")


@pytest.fixture(scope="module")
def ur5() -> IKRobot:
    model = pin.buildModelFromUrdf(str(_ur5_urdf()))
    return IKRobot(
        model, model.getFrameId("tool0"), model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    )


def _fk(robot: IKRobot, q: np.ndarray) -> np.ndarray:
    """Reference TCP pose by pinocchio (independent of the batched kinematics)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return np.array(data.oMf[robot.tcp_frame_id].homogeneous)


def _pose_error(T: np.ndarray, Td: np.ndarray) -> tuple[float, float]:
    dp = float(np.linalg.norm(T[:3, 3] - Td[:3, 3]))
    dr = float(np.linalg.norm(pin.log3(Td[:3, :3] @ T[:3, :3].T)))
    return dp, dr


def test_fk_of_every_solution_matches_random_reachable_poses(ur5: IKRobot) -> None:
    ik = InverseKinematics(ur5)
    rng = np.random.default_rng(42)
    for trial in range(6):
        q_true = rng.uniform(-np.pi, np.pi, 6)
        q_true[4] = np.sign(q_true[4]) * max(abs(q_true[4]), 0.3)  # keep away from the wrist singularity
        Td = _fk(ur5, q_true)
        sols = ik.solve(Td, np.random.default_rng(trial))
        assert sols.shape[0] >= 2 and sols.shape[1] == 6
        assert np.all((sols >= -np.pi) & (sols < np.pi))
        for q in sols:
            dp, dr = _pose_error(_fk(ur5, q), Td)
            assert dp < 1e-4 and dr < 1e-4
        # the configuration the pose came from is among the solutions
        assert np.min(np.abs(wrap(sols - q_true)).max(axis=1)) < 1e-6


def test_ur5_generic_pose_has_the_eight_analytic_families(ur5: IKRobot) -> None:
    q_true = np.array([0.4, -1.1, 1.3, -0.7, 1.2, 0.5])
    Td = _fk(ur5, q_true)
    res = InverseKinematics(ur5).solve_detailed(Td, np.random.default_rng(0))
    sols = res.solutions
    assert sols.shape == (8, 6)
    assert np.all(res.residuals < 1e-4)
    dist = np.abs(wrap(sols[:, None] - sols[None])).max(axis=2) + np.eye(8) * 10
    assert dist.min() > 1e-2  # eight distinct solutions
    # shoulder left/right: two values of q1, four solutions each
    q1 = np.sort(sols[:, 0])
    assert abs(q1[3] - q1[0]) < 1e-6 and abs(q1[7] - q1[4]) < 1e-6 and q1[4] - q1[3] > 0.1
    for shoulder in (q1[0], q1[4]):
        group = sols[np.abs(sols[:, 0] - shoulder) < 1e-6]
        # wrist flip: q5 = +-c; elbow up/down: for each wrist, q3 = +-e (closed form of the UR arm)
        q5 = np.sort(group[:, 4])
        assert abs(q5[0] + q5[3]) < 1e-6 and abs(q5[0] - q5[1]) < 1e-6
        for wrist in (q5[0], q5[3]):
            pair = group[np.abs(group[:, 4] - wrist) < 1e-6]
            assert pair.shape[0] == 2 and abs(pair[0, 2] + pair[1, 2]) < 1e-6
        assert {(np.sign(q[2]), np.sign(q[4])) for q in group} == {(-1, -1), (-1, 1), (1, -1), (1, 1)}


def test_same_seed_gives_identical_solutions(ur5: IKRobot) -> None:
    Td = _fk(ur5, np.array([1.0, -0.5, 0.8, 0.3, -1.0, 2.0]))
    ik = InverseKinematics(ur5)
    a = ik.solve(Td, np.random.default_rng(5))
    b = ik.solve(Td, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    # lexicographic order
    assert all(tuple(a[i]) <= tuple(a[i + 1]) for i in range(len(a) - 1))


def test_unreachable_pose_gives_an_empty_set(ur5: IKRobot) -> None:
    Td = np.eye(4)
    Td[:3, 3] = [2.0, 0.0, 0.5]  # beyond the UR5's 0.85 m reach
    sols = InverseKinematics(ur5, IKOptions(n_seeds=16, max_iter=40)).solve(Td, np.random.default_rng(0))
    assert sols.shape == (0, 6)


def test_alternative_frames_and_batched_poses(ur5: IKRobot) -> None:
    ik = InverseKinematics(ur5)
    T1 = _fk(ur5, np.array([0.4, -1.1, 1.3, -0.7, 1.2, 0.5]))
    T2 = T1.copy()
    T2[:3, :3] = T1[:3, :3] @ np.diag([-1.0, -1.0, 1.0])  # the same pose turned by a half turn about tool z
    s1 = ik.solve(T1, np.random.default_rng(1))
    s2 = ik.solve(T2, np.random.default_rng(1))
    both = ik.solve_detailed([T1, T2], np.random.default_rng(1))
    assert both.solutions.shape[0] == s1.shape[0] + s2.shape[0]
    assert set(both.alternative.tolist()) == {0, 1}
    for q, k in zip(both.solutions, both.alternative, strict=True):
        dp, dr = _pose_error(_fk(ur5, q), [T1, T2][k])
        assert dp < 1e-4 and dr < 1e-4
    many = ik.solve_many([T1, T2], [np.random.default_rng(1), np.random.default_rng(1)])
    np.testing.assert_allclose(many[0], s1, atol=1e-9)
    np.testing.assert_allclose(many[1], s2, atol=1e-9)


def test_finite_limits_drop_solutions_outside(ur5: IKRobot) -> None:
    Td = _fk(ur5, np.array([0.4, -1.1, 1.3, -0.7, 1.2, 0.5]))
    free = InverseKinematics(ur5).solve(Td, np.random.default_rng(0))
    lo, hi = ur5.q_lower.copy(), ur5.q_upper.copy()
    lo[2], hi[2] = 0.0, 3.0  # elbow: only positive values
    limited = IKRobot(ur5.model, ur5.tcp_frame_id, lo, hi)
    sols = InverseKinematics(limited).solve(Td, np.random.default_rng(0))
    assert sols.shape[0] == int(np.sum(free[:, 2] > 0)) == 4
    assert np.all(sols[:, 2] > 0)


def _ur5_locked_wrist(ur5: IKRobot) -> IKRobot:
    """A 5-axis arm: the UR5 with its last joint locked at 0."""
    model = pin.buildReducedModel(ur5.model, [6], pin.neutral(ur5.model))
    return IKRobot(
        model, model.getFrameId("tool0"), model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    )


def test_five_axis_robot_reaches_its_poses_and_rejects_a_wrong_yaw(ur5: IKRobot) -> None:
    arm5 = _ur5_locked_wrist(ur5)
    assert arm5.nq == 5
    ik = InverseKinematics(arm5, IKOptions(n_seeds=32))
    q_true = np.array([0.3, -1.2, 1.4, -0.6, 1.1])
    Td = _fk(arm5, q_true)
    sols = ik.solve(Td, np.random.default_rng(0))
    assert sols.shape[0] >= 1 and sols.shape[1] == 5
    assert np.min(np.abs(wrap(sols - q_true)).max(axis=1)) < 1e-6
    for q in sols:
        dp, dr = _pose_error(_fk(arm5, q), Td)
        assert dp < 1e-4 and dr < 1e-4
    # the same position and tool axis with another yaw about the tool axis: not exactly reachable
    Tw = Td.copy()
    c, s = np.cos(0.4), np.sin(0.4)
    Tw[:3, :3] = Td[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert ik.solve(Tw, np.random.default_rng(0)).shape == (0, 5)


def test_error_jacobian_matches_finite_differences(ur5: IKRobot) -> None:
    ik = InverseKinematics(ur5)
    rng = np.random.default_rng(3)
    Q = rng.uniform(-np.pi, np.pi, size=(5, 6))
    Td = _fk(ur5, rng.uniform(-np.pi, np.pi, 6))
    Rd = np.repeat(Td[None, :3, :3], 5, axis=0)
    pd = np.repeat(Td[None, :3, 3], 5, axis=0)
    e, Je = ik._error(Q, Rd, pd, jacobian=True)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        ep, _ = ik._error(Q + dq, Rd, pd, jacobian=False)
        em, _ = ik._error(Q - dq, Rd, pd, jacobian=False)
        np.testing.assert_allclose((ep - em) / (2 * h), -Je[:, :, j], atol=1e-5)


def test_log3_inverts_exp3_near_zero_and_pi() -> None:
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [
            rng.uniform(0, np.pi, 100),
            np.pi - 10.0 ** rng.uniform(-12, -2, 100),
            10.0 ** rng.uniform(-12, -2, 100),
        ]
    )
    phi = axes * angles[:, None]
    R = np.stack([pin.exp3(p) for p in phi])
    out = log3(R)
    back = np.stack([pin.exp3(p) for p in out])
    np.testing.assert_allclose(back, R, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), angles, atol=1e-7)


def test_bad_poses_raise_usage_errors(ur5: IKRobot) -> None:
    ik = InverseKinematics(ur5)
    with pytest.raises(ValueError, match="4x4"):
        ik.solve(np.eye(3), np.random.default_rng(0))
    skewed = np.eye(4)
    skewed[0, 1] = 0.5
    with pytest.raises(ValueError, match="rigid"):
        ik.solve(skewed, np.random.default_rng(0))
    with pytest.raises(ValueError, match="generators"):
        ik.solve_many([np.eye(4), np.eye(4)], [np.random.default_rng(0)])


@pytest.mark.parametrize("five_axis", [False, True])
def test_celltool_compositions(five_axis: bool) -> None:
    """IK on celltool's own robot models (the default 6-axis arm and 5-axis palletizer)."""
    robot_mod = pytest.importorskip("celltool.robot")
    text = robot_mod.DEFAULT_COMPOSITION_5AXIS if five_axis else robot_mod.DEFAULT_COMPOSITION
    robot = robot_mod.build_robot(text)
    ik = InverseKinematics(robot)
    rng = np.random.default_rng(8)
    found = 0
    for trial in range(4):
        q_true = rng.uniform(-np.pi, np.pi, robot.nq)
        Td = robot.fk(q_true)
        sols = ik.solve(Td, np.random.default_rng(trial))
        assert sols.shape[1] == robot.nq
        for q in sols:
            T = robot.fk(q)
            assert np.linalg.norm(T[:3, 3] - Td[:3, 3]) < 1e-4
            assert np.linalg.norm(pin.log3(Td[:3, :3] @ T[:3, :3].T)) < 1e-4
        found += int(sols.shape[0] > 0 and np.min(np.abs(wrap(sols - q_true)).max(axis=1)) < 1e-6)
    assert found >= 3
    if five_axis:
        # a reachable position with an arbitrary orientation: not exactly reachable by 5 axes, so no
        # approximate solution may come back
        for trial in range(3):
            Tr = robot.fk(rng.uniform(-np.pi, np.pi, robot.nq))
            Tr[:3, :3] = pin.exp3(rng.normal(size=3))
            assert ik.solve(Tr, np.random.default_rng(trial)).shape == (0, robot.nq)

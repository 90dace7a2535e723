"""The batched numpy kinematics equal pinocchio's, configuration by configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from celltool.motion.kinematics import SerialChain


def _ur5_path() -> Path:
    import sysconfig

    root = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    path = root / "ur_description" / "urdf" / "ur5_robot.urdf"
    if not path.exists():
        pytest.fail(f"example-robot-data UR5 URDF not found at {path}")
    return path


def _random_chain(rng: np.random.Generator, nq: int) -> pin.Model:
    """A serial chain with random joint placements and a random mix of joint types."""
    model = pin.Model()
    parent = 0
    for i in range(nq):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.3, size=3))
        kind = i % 4
        if kind == 0:
            joint = pin.JointModelRZ()
        elif kind == 1:
            joint = pin.JointModelRX()
        elif kind == 2:
            joint = pin.JointModelRY()
        else:
            axis = rng.normal(size=3)
            joint = pin.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis))
        parent = model.addJoint(parent, joint, placement, f"j{i}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    tip = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.2, size=3))
    model.addFrame(pin.Frame("tcp", parent, tip, pin.FrameType.OP_FRAME))
    return model


@pytest.mark.parametrize("source", ["ur5", "random"])
def test_tip_pose_and_jacobian_equal_pinocchio(source: str) -> None:
    rng = np.random.default_rng(3)
    if source == "ur5":
        model = pin.buildModelFromUrdf(str(_ur5_path()))
        frame = model.getFrameId("tool0")
    else:
        model = _random_chain(rng, 7)
        frame = model.getFrameId("tcp")
    data = model.createData()
    chain = SerialChain(model, frame)
    Q = rng.uniform(-np.pi, np.pi, size=(25, model.nq))
    R, p, J = chain.tip_jacobian(Q)
    T = chain.tip_pose(Q)
    for b, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        M = data.oMf[frame]
        np.testing.assert_allclose(p[b], M.translation, atol=1e-12)
        np.testing.assert_allclose(R[b], M.rotation, atol=1e-12)
        np.testing.assert_allclose(T[b, :3, 3], M.translation, atol=1e-12)
        Jref = pin.computeFrameJacobian(model, data, q, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J[b], Jref, atol=1e-12)


def test_points_follow_their_joints() -> None:
    rng = np.random.default_rng(5)
    model = _random_chain(rng, 6)
    data = model.createData()
    chain = SerialChain(model, model.getFrameId("tcp"))
    joint = np.array([0, 1, 3, 6, 6])
    local = rng.normal(size=(5, 3))
    Q = rng.uniform(-np.pi, np.pi, size=(10, 6))
    P = chain.points(Q, joint, local)
    for b, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        for k in range(5):
            np.testing.assert_allclose(P[b, k], data.oMi[int(joint[k])].act(local[k]), atol=1e-12)


def test_rejects_non_serial_models() -> None:
    model = pin.Model()
    a = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "a")
    model.addJoint(a, pin.JointModelRZ(), pin.SE3.Identity(), "b")
    model.addJoint(a, pin.JointModelRZ(), pin.SE3.Identity(), "c")  # a branch
    with pytest.raises(ValueError, match="serial chain"):
        SerialChain(model)
    free = pin.Model()
    free.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "ff")
    with pytest.raises(ValueError):
        SerialChain(free)


def test_a_chain_from_placements_has_the_tables_of_its_pinocchio_model() -> None:
    """Joints about z at 4x4 placements and a tip frame: the same tables as the RZ model, to the bit."""
    rng = np.random.default_rng(4)
    for nq in (1, 5, 6):
        P = np.array(
            [
                pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.3, size=3)).homogeneous
                for _ in range(nq)
            ]
        )
        tip = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.2, size=3)).homogeneous
        model = pin.Model()
        for k in range(nq):
            model.addJoint(k, pin.JointModelRZ(), pin.SE3(P[k]), f"j{k}")
        tcp = model.addFrame(pin.Frame("tcp", nq, 0, pin.SE3(tip), pin.FrameType.OP_FRAME))
        ref = SerialChain(model, tcp)
        got = SerialChain.from_placements(P, tip)
        for name in ("axes", "_Rp", "_pp", "_M1", "_M2", "_tip_R", "_tip_p"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
        assert got.nq == ref.nq == nq and got.tip_joint == ref.tip_joint == nq
        Q = rng.uniform(-np.pi, np.pi, (20, nq))
        np.testing.assert_array_equal(got.tip_pose(Q), ref.tip_pose(Q))

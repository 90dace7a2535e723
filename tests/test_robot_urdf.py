"""URDF robots as fixed designs."""

from __future__ import annotations

import sysconfig
from pathlib import Path

import numpy as np
import pytest

from celltool.errors import RobotFileError, UsageError
from celltool.robot import load_urdf_robot, resolve_robot
from celltool.robot.urdf import DEFAULT_ACCELERATION


def _ur5() -> Path:
    base = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    f = base / "ur_description" / "urdf" / "ur5_robot.urdf"
    if not f.is_file():
        pytest.skip("example-robot-data is not installed")
    return f


def test_ur5_loads_with_its_limits_and_fk() -> None:
    import pinocchio as pin

    f = _ur5()
    r = load_urdf_robot(f)
    assert r.nq == 6 and r.model.nq == r.model.nv == 6
    np.testing.assert_allclose(r.tau_max, [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(r.v_max, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    np.testing.assert_allclose(r.a_max, DEFAULT_ACCELERATION)
    np.testing.assert_allclose(
        r.q_upper, [6.28318530718, 6.28318530718, 3.14159265359, 6.28318530718, 6.28318530718, 6.28318530718]
    )
    ref = pin.buildModelFromUrdf(str(f))
    data = ref.createData()
    fid = ref.getFrameId("tool0")
    rng = np.random.default_rng(0)
    for q in rng.uniform(-3, 3, (10, 6)):
        pin.framesForwardKinematics(ref, data, q)
        np.testing.assert_allclose(r.fk(q), data.oMf[fid].homogeneous, atol=1e-12)
    # collision spheres from the STL collision meshes, and the robot mass from the URDF
    assert len(r.sphere_radius) > 6
    assert sum(i.mass for i in r.model.inertias) == pytest.approx(sum(i.mass for i in ref.inertias))


def test_ur5_options() -> None:
    f = _ur5()
    r = load_urdf_robot(f, endless=True, tcp_frame="ee_link", acceleration=5.0)
    assert np.all(np.isinf(r.q_lower)) and np.all(r.a_max == 5.0)
    with pytest.raises(RobotFileError, match="unknown TCP link 'nope'"):
        load_urdf_robot(f, tcp_frame="nope")
    assert resolve_robot(robot=f).nq == 6
    with pytest.raises(UsageError, match="either --robot or --composition"):
        resolve_robot(composition="base-ml-r30-vac", robot=f)


URDF = """<robot name="t">
  <link name="a"/><link name="b"><collision><geometry><box size="0.1 0.2 0.3"/></geometry></collision></link>
  <joint name="j" type="{type}"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>{limit}</joint>
</robot>"""


def test_bad_urdf_files(tmp_path: Path) -> None:
    f = tmp_path / "r.urdf"
    f.write_text("<robot><link")
    with pytest.raises(RobotFileError, match="not valid XML"):
        load_urdf_robot(f)
    f.write_text(URDF.format(type="prismatic", limit='<limit effort="1" velocity="1" lower="0" upper="1"/>'))
    with pytest.raises(RobotFileError, match="joint 'j': prismatic joints are not supported"):
        load_urdf_robot(f)
    f.write_text(URDF.format(type="revolute", limit=""))
    with pytest.raises(RobotFileError, match="joint 'j': a revolute joint needs <limit>"):
        load_urdf_robot(f)
    with pytest.raises(RobotFileError, match="cannot read URDF file"):
        load_urdf_robot(tmp_path / "missing.urdf")


def test_axis_alignment_of_a_continuous_joint(tmp_path: Path) -> None:
    f = tmp_path / "r.urdf"
    f.write_text(URDF.format(type="continuous", limit='<limit effort="7" velocity="2"/>'))
    r = load_urdf_robot(f)
    assert r.nq == 1 and r.model.joints[1].shortname() == "JointModelRZ"
    # rotating about the URDF x axis: the TCP frame (link b) rotates about world x
    T = r.fk(np.array([0.5]))
    np.testing.assert_allclose(
        T[:3, :3], [[1, 0, 0], [0, np.cos(0.5), -np.sin(0.5)], [0, np.sin(0.5), np.cos(0.5)]], atol=1e-12
    )
    # the box becomes a capsule along its longest side (z) containing the box
    assert r.sphere_radius.min() >= 0.5 * np.hypot(0.1, 0.2) - 1e-12


def test_urdf_robot_pickles_and_bad_numbers(tmp_path: Path) -> None:
    import pickle

    f = tmp_path / "r.urdf"
    f.write_text(URDF.format(type="continuous", limit='<limit effort="7" velocity="2"/>'))
    r = load_urdf_robot(f)
    clone = pickle.loads(pickle.dumps(r))
    assert clone.key == r.key
    np.testing.assert_allclose(clone.fk(np.array([0.3])), r.fk(np.array([0.3])), atol=0)
    f.write_text(URDF.format(type="continuous", limit='<limit effort="lots" velocity="2"/>'))
    with pytest.raises(RobotFileError, match="joint 'j': limit effort='lots' is not a number"):
        load_urdf_robot(f)
    with pytest.raises(UsageError, match="needs a --composition"):
        resolve_robot(modules=tmp_path)

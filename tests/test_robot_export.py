"""URDF and MJCF export: the exported files reproduce the pinocchio model's kinematics."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from celltool.robot import DEFAULT_COMPOSITION, DesignSpace, ModuleLibrary, build_robot, load_urdf_robot
from celltool.robot.export import to_mjcf, to_urdf

TIMOR = Path(__file__).resolve().parent / "data" / "timor"


def _robots():
    lib = ModuleLibrary.load()
    robots = [build_robot(DEFAULT_COMPOSITION, lib)]
    robots += [build_robot(c) for c in DesignSpace(lib, min_motors=1).sample(6, np.random.default_rng(21))]
    improv = ModuleLibrary.load(TIMOR / "IMPROV" / "modules.json")  # finite limits
    robots += [
        build_robot(c)
        for c in DesignSpace(improv, max_modules=7, min_motors=2).sample(2, np.random.default_rng(2))
    ]
    return robots


@pytest.fixture(scope="module")
def robots():
    return _robots()


def _check_pose(T_ref: np.ndarray, p: np.ndarray, R: np.ndarray) -> None:
    assert np.max(np.abs(p - T_ref[:3, 3])) < 1e-9
    # rotation error angle [rad]
    c = (np.trace(T_ref[:3, :3].T @ R) - 1.0) / 2.0
    assert math.acos(min(1.0, max(-1.0, c))) < 1e-9 or np.max(np.abs(R - T_ref[:3, :3])) < 1e-12


def test_mjcf_fk_equals_pinocchio(robots) -> None:
    import mujoco

    rng = np.random.default_rng(0)
    for r in robots:
        m = mujoco.MjModel.from_xml_string(to_mjcf(r))
        d = mujoco.MjData(m)
        assert m.nq == r.nq
        assert [m.joint(k).name for k in range(m.njnt)] == list(r.model.names[1:])
        sid = m.site("tcp").id
        for _ in range(5):
            q = rng.uniform(-2 * np.pi, 2 * np.pi, r.nq)
            if np.isfinite(r.q_lower).any():
                q = rng.uniform(r.q_lower, r.q_upper)
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            _check_pose(r.fk_pinocchio(q), d.site_xpos[sid], d.site_xmat[sid].reshape(3, 3))
        limited = np.isfinite(r.q_lower)
        assert list(m.jnt_limited.astype(bool)) == list(limited)


def test_urdf_fk_equals_pinocchio(robots, tmp_path: Path) -> None:
    import pinocchio as pin

    rng = np.random.default_rng(1)
    for k, r in enumerate(robots):
        f = tmp_path / f"r{k}.urdf"
        f.write_text(to_urdf(r))
        pm = pin.buildModelFromUrdf(str(f))  # pinocchio's own parser: continuous joints as (cos, sin)
        pd = pm.createData()
        fid = pm.getFrameId("tcp")
        back = load_urdf_robot(f, tcp_frame="tcp")
        np.testing.assert_allclose(back.v_max, r.v_max)
        np.testing.assert_allclose(back.tau_max, r.tau_max)
        np.testing.assert_array_equal(back.q_lower, r.q_lower)
        for _ in range(5):
            q = rng.uniform(-np.pi, np.pi, r.nq)
            if np.isfinite(r.q_lower).any():
                q = rng.uniform(r.q_lower, r.q_upper)
            parts = []
            for j, a in enumerate(q):
                parts += [math.cos(a), math.sin(a)] if pm.joints[j + 1].nq == 2 else [a]
            pin.framesForwardKinematics(pm, pd, np.array(parts))
            T = pd.oMf[fid].homogeneous
            _check_pose(r.fk_pinocchio(q), T[:3, 3], T[:3, :3])
            np.testing.assert_allclose(back.fk(q), r.fk(q), atol=1e-9)


def test_mjcf_scene_insertion(robots) -> None:
    import mujoco

    r = robots[0]
    extra = '<geom name="floor" type="plane" size="2 2 0.1"/><light pos="0 0 3"/>'
    m = mujoco.MjModel.from_xml_string(
        to_mjcf(
            r,
            worldbody_extra=extra,
            assets_extra='<texture name="t" type="2d" builtin="checker" width="8" height="8"/>',
            name="cell",
        )
    )
    assert m.geom("floor").id >= 0 and m.ntex == 1


RENDER = """
import sys, mujoco, numpy as np
from celltool.robot import build_robot, DEFAULT_COMPOSITION
from celltool.robot.export import to_mjcf
m = mujoco.MjModel.from_xml_string(to_mjcf(build_robot(DEFAULT_COMPOSITION)))
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
with mujoco.Renderer(m, 64, 64) as r:
    r.update_scene(d)
    img = r.render()
print(img.shape, float(img.std()))
"""


def test_robot_only_mjcf_renders_offscreen() -> None:
    # MUJOCO_GL is read when mujoco is imported: render in a fresh interpreter
    env = {**os.environ, "MUJOCO_GL": "egl"}
    res = subprocess.run([sys.executable, "-c", RENDER], env=env, capture_output=True, text=True, timeout=120)
    if res.returncode != 0 and ("EGL" in res.stderr or "OpenGL" in res.stderr or "gladLoadGL" in res.stderr):
        pytest.skip(f"no offscreen OpenGL here: {res.stderr.strip().splitlines()[-1]}")
    assert res.returncode == 0, res.stderr
    shape, std = res.stdout.strip().rsplit(" ", 1)
    assert shape == "(64, 64, 3)" and float(std) > 0

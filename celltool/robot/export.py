"""Export a robot model as URDF or MJCF.

Both describe the pinocchio model exactly: one link/body per pinocchio joint carrying that joint's
lumped inertia, joint frames placed as ``model.jointPlacements``, endless joints as URDF
``continuous`` / MJCF unlimited hinges, joint names equal to the pinocchio joint names (MJCF qpos
order = pinocchio q order), and a ``tcp`` link (URDF, fixed joint) or site (MJCF). Geometry: the
visual shapes of the modules, and the collision spheres (URDF ``<collision>``; MJCF geoms in group 3,
``contype``/``conaffinity`` 0 so they never generate contacts). A body whose lumped mass is zero gets
a tiny mass (1e-6 kg) in MJCF, which needs positive masses on moving bodies; kinematics is unaffected.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import numpy as np

from celltool.robot.model import RobotModel

_MIN_MASS = 1e-6


def _f(x: float) -> str:
    return repr(float(x))


def _v(a: np.ndarray | tuple | list) -> str:
    return " ".join(_f(x) for x in np.asarray(a, dtype=float).reshape(-1))


def _rpy(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw of R (R = Rz(y) Ry(p) Rx(r)), exact for every rotation incl. gimbal lock."""
    import pinocchio as pin

    return np.asarray(pin.rpy.matrixToRpy(np.asarray(R, dtype=float)))


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of R."""
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    return np.array([q.w, q.x, q.y, q.z])


def _inertia_parts(robot: RobotModel, k: int) -> tuple[float, np.ndarray, np.ndarray]:
    inertia = robot.model.inertias[k]
    return float(inertia.mass), np.asarray(inertia.lever), np.asarray(inertia.inertia)


def _link_name(robot: RobotModel, k: int) -> str:
    return "base_link" if k == 0 else f"link{k}"


def to_urdf(robot: RobotModel) -> str:
    """The URDF text of ``robot``; pinocchio loads it with the same forward kinematics."""
    out = [f'<?xml version="1.0"?>\n<robot name={quoteattr(robot.name)}>']
    by_joint: dict[int, list[str]] = {}
    for s, (jid, c, r) in enumerate(
        zip(robot.sphere_joint, robot.sphere_center, robot.sphere_radius, strict=True)
    ):
        by_joint.setdefault(int(jid), []).append(
            f'    <collision name="sphere{s}"><origin xyz="{_v(c)}" rpy="0 0 0"/>'
            f'<geometry><sphere radius="{_f(r)}"/></geometry></collision>'
        )
    for jid, T, vis in robot.visuals:
        geo = _urdf_geometry(vis.kind, vis.params)
        if geo:
            by_joint.setdefault(int(jid), []).append(
                f'    <visual><origin xyz="{_v(T[:3, 3])}" rpy="{_v(_rpy(T[:3, :3]))}"/>'
                f"<geometry>{geo}</geometry></visual>"
            )
    for k in range(robot.nq + 1):
        mass, lever, inertia = _inertia_parts(robot, k)
        out.append(f'  <link name="{_link_name(robot, k)}">')
        if mass > 0:
            i = inertia
            out.append(
                f'    <inertial><origin xyz="{_v(lever)}" rpy="0 0 0"/><mass value="{_f(mass)}"/>'
                f'<inertia ixx="{_f(i[0, 0])}" ixy="{_f(i[0, 1])}" ixz="{_f(i[0, 2])}" iyy="{_f(i[1, 1])}" '
                f'iyz="{_f(i[1, 2])}" izz="{_f(i[2, 2])}"/></inertial>'
            )
        out.extend(by_joint.get(k, []))
        out.append("  </link>")
        if k > 0:
            M = np.asarray(robot.model.jointPlacements[k].homogeneous)
            name = robot.model.names[k]
            lo, hi = robot.q_lower[k - 1], robot.q_upper[k - 1]
            jtype = "continuous" if math.isinf(lo) and math.isinf(hi) else "revolute"
            lim = f'<limit effort="{_f(robot.tau_max[k - 1])}" velocity="{_f(robot.v_max[k - 1])}"'
            lim += f' lower="{_f(lo)}" upper="{_f(hi)}"/>' if jtype == "revolute" else "/>"
            out.append(
                f'  <joint name={quoteattr(name)} type="{jtype}"><parent link="{_link_name(robot, k - 1)}"/>'
                f'<child link="{_link_name(robot, k)}"/><origin xyz="{_v(M[:3, 3])}" rpy="{_v(_rpy(M[:3, :3]))}"/>'
                f'<axis xyz="0 0 1"/>{lim}</joint>'
            )
    T = robot.tcp_placement
    out.append('  <link name="tcp"/>')
    out.append(
        f'  <joint name="tcp_joint" type="fixed"><parent link="{_link_name(robot, robot.nq)}"/><child link="tcp"/>'
        f'<origin xyz="{_v(T[:3, 3])}" rpy="{_v(_rpy(T[:3, :3]))}"/></joint>'
    )
    out.append("</robot>\n")
    return "\n".join(out)


def _urdf_geometry(kind: str, p: dict) -> str:
    if kind in ("cylinder", "capsule"):
        return f'<cylinder radius="{_f(p["radius"])}" length="{_f(max(p["length"], 1e-6))}"/>'
    if kind == "box":
        return f'<box size="{_v(p["size"])}"/>'
    if kind == "sphere":
        return f'<sphere radius="{_f(p["radius"])}"/>'
    return ""


def _mjcf_geom(kind: str, p: dict, T: np.ndarray, rgba: tuple) -> str:
    pos, quat = _v(T[:3, 3]), _v(_quat(T[:3, :3]))
    col = _v(rgba)
    if kind == "cylinder":
        size = f"{_f(p['radius'])} {_f(max(0.5 * p['length'], 1e-6))}"
    elif kind == "capsule":
        if p["length"] < 1e-9:
            kind, size = "sphere", _f(p["radius"])
        else:
            size = f"{_f(p['radius'])} {_f(0.5 * p['length'])}"
    elif kind == "box":
        size = _v(0.5 * np.asarray(p["size"], dtype=float))
    elif kind == "sphere":
        size = _f(p["radius"])
    else:
        return ""
    return (
        f'<geom type="{kind}" size="{size}" pos="{pos}" quat="{quat}" rgba="{col}" '
        f'contype="0" conaffinity="0" group="1" mass="0"/>'
    )


def to_mjcf(
    robot: RobotModel, *, worldbody_extra: str = "", assets_extra: str = "", name: str = "celltool"
) -> str:
    """A complete MJCF model of ``robot``.

    Args:
        robot: the robot.
        worldbody_extra: XML inserted into ``<worldbody>`` (the cell: floor, conveyor, pallet, light).
        assets_extra: XML inserted into ``<asset>``.
        name: the model name.

    Returns:
        MJCF text; hinge joints named as the pinocchio joints, a site ``tcp`` at the TCP.
    """
    geoms: dict[int, list[str]] = {}
    for jid, T, vis in robot.visuals:
        g = _mjcf_geom(vis.kind, vis.params, T, vis.rgba)
        if g:
            geoms.setdefault(int(jid), []).append(g)
    for s, (jid, c, r) in enumerate(
        zip(robot.sphere_joint, robot.sphere_center, robot.sphere_radius, strict=True)
    ):
        geoms.setdefault(int(jid), []).append(
            f'<geom name="sphere{s}" type="sphere" size="{_f(r)}" pos="{_v(c)}" rgba="1 0.2 0.2 0.3" '
            f'contype="0" conaffinity="0" group="3" mass="0"/>'
        )
    lines = [
        f"<mujoco model={quoteattr(name)}>",
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option gravity="0 0 -9.81"/>',
        f"  <asset>{assets_extra}</asset>",
        "  <worldbody>",
        '    <body name="base_link" pos="0 0 0">',
    ]
    lines += ["      " + g for g in geoms.get(0, [])]
    indent = "      "
    for k in range(1, robot.nq + 1):
        M = np.asarray(robot.model.jointPlacements[k].homogeneous)
        mass, lever, inertia = _inertia_parts(robot, k)
        if mass < _MIN_MASS:
            mass, lever, inertia = _MIN_MASS, np.zeros(3), np.eye(3) * _MIN_MASS
        i = inertia
        full = " ".join(_f(x) for x in (i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]))
        lo, hi = robot.q_lower[k - 1], robot.q_upper[k - 1]
        limited = "" if math.isinf(lo) and math.isinf(hi) else f' limited="true" range="{_f(lo)} {_f(hi)}"'
        lines.append(f'{indent}<body name="link{k}" pos="{_v(M[:3, 3])}" quat="{_v(_quat(M[:3, :3]))}">')
        indent += "  "
        lines.append(f'{indent}<inertial pos="{_v(lever)}" mass="{_f(mass)}" fullinertia="{full}"/>')
        arm = float(robot.model.armature[k - 1])
        lines.append(
            f'{indent}<joint name={quoteattr(robot.model.names[k])} type="hinge" axis="0 0 1"{limited}'
            f"{f' armature={chr(34)}{_f(arm)}{chr(34)}' if arm > 0 else ''}/>"
        )
        lines += [indent + g for g in geoms.get(k, [])]
    T = robot.tcp_placement
    lines.append(f'{indent}<site name="tcp" pos="{_v(T[:3, 3])}" quat="{_v(_quat(T[:3, :3]))}" size="0.01"/>')
    for _ in range(robot.nq):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("    </body>")
    if worldbody_extra:
        lines.append(worldbody_extra)
    lines += ["  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)

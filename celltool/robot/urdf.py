"""A URDF robot as a fixed design: the same :class:`~celltool.robot.model.RobotModel` as a composition.

The URDF's kinematic chain from its root link to the TCP link must be serial: revolute and continuous
joints (any axis: each becomes an RZ joint in a frame whose z is the axis), fixed joints merged into
their parent. Limits: ``velocity`` and ``effort`` from ``<limit>``; URDF has no acceleration limit, so
``acceleration`` (default :data:`DEFAULT_ACCELERATION`, rad/s^2, an assumption) applies to every joint;
``endless=True`` drops the position limits of revolute joints (continuous joints never have them).
Collision geometry: boxes, cylinders, spheres and meshes (STL/DAE/VRML, ``package://`` paths
resolved against the URDF's ancestor folders and ``ROS_PACKAGE_PATH``) become containing capsules.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from celltool.errors import InputError, RobotFileError
from celltool.geometry import pose_from_xyz_rpy
from celltool.robot.meshes import capsule_from_points, read_mesh_vertices
from celltool.robot.model import MODEL_VERSION, ChainSpec, LinkSpec, RobotModel
from celltool.robot.parts import Body, Capsule, Joint, Visual, check_number

DEFAULT_ACCELERATION = 10.0  #: joint acceleration limit for URDF robots [rad/s^2] (assumed)


def _floats(text: str | None, n: int, where: str, default: tuple[float, ...]) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        raise RobotFileError(f"{where}: expected {n} numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise RobotFileError(f"{where}: expected {n} finite numbers, got {text!r}")
    return v


def _attr(
    el: ET.Element, key: str, where: str, default: float, label: str | None = None, **bounds: object
) -> float:
    """A numeric attribute of ``el``, checked (see :func:`celltool.robot.modules.check_number`)."""
    text = el.get(key)
    if text is None:
        return default
    name = label or key
    try:
        x = float(text)
    except ValueError:
        raise RobotFileError(f"{where}: {name}={text!r} is not a number") from None
    return check_number(x, where, name, error=RobotFileError, **bounds)  # type: ignore[arg-type]


def _origin(el: ET.Element | None, where: str) -> np.ndarray:
    if el is None:
        return np.eye(4)
    return pose_from_xyz_rpy(
        _floats(el.get("xyz"), 3, where, (0, 0, 0)), _floats(el.get("rpy"), 3, where, (0, 0, 0))
    )


def _align_z(axis: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose z column is ``axis`` (unit)."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    if np.allclose(z, [0, 0, 1]):
        return np.eye(3)
    return np.column_stack([x, np.cross(z, x), z])


def _resolve(filename: str, urdf: Path) -> Path:
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        roots = [*urdf.resolve().parents]
        roots += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
        for root in roots:
            for cand in (root / rest, root / pkg / rest) if root.name == pkg else (root / pkg / rest,):
                if cand.is_file():
                    return cand
        raise RobotFileError(f"{urdf}: cannot resolve mesh {filename!r}")
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    p = Path(filename)
    return p if p.is_absolute() else urdf.parent / p


def _link_body(link: ET.Element, urdf: Path) -> Body:
    try:
        return _parse_link_body(link, urdf)
    except (ValueError, TypeError, IndexError) as exc:
        raise RobotFileError(f"{urdf}: link {link.get('name')!r}: malformed ({exc})") from None


def _parse_link_body(link: ET.Element, urdf: Path) -> Body:
    name = link.get("name", "")
    where = f"{urdf}: link {name!r}"
    mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
    inert = link.find("inertial")
    if inert is not None:
        T = _origin(inert.find("origin"), where)
        m_el = inert.find("mass")
        mass = _attr(m_el, "value", f"{where} mass", 0.0, ge=0.0) if m_el is not None else 0.0
        i_el = inert.find("inertia")
        if i_el is not None:
            g = {
                k: _attr(i_el, k, f"{where} inertia", 0.0) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            }
            I_local = np.array(
                [
                    [g["ixx"], g["ixy"], g["ixz"]],
                    [g["ixy"], g["iyy"], g["iyz"]],
                    [g["ixz"], g["iyz"], g["izz"]],
                ]
            )
            if np.linalg.eigvalsh(I_local).min() < -1e-9 * max(1.0, float(np.abs(I_local).max())):
                raise RobotFileError(f"{where}: inertia is not positive semi-definite")
            inertia = T[:3, :3] @ I_local @ T[:3, :3].T
        com = T[:3, 3].copy()
    caps: list[Capsule] = []
    vis: list[Visual] = []
    for c in link.findall("collision"):
        T = _origin(c.find("origin"), where)
        geo = c.find("geometry")
        shape = geo[0] if geo is not None and len(geo) else None
        if shape is None:
            continue

        def w(a: np.ndarray, T: np.ndarray = T) -> tuple[float, float, float]:
            v = T[:3, :3] @ a + T[:3, 3]
            return (float(v[0]), float(v[1]), float(v[2]))

        if shape.tag == "sphere":
            r = _attr(shape, "radius", f"{where} collision sphere", 0.0, gt=0.0)
            caps.append(Capsule(w(np.zeros(3)), w(np.zeros(3)), r))
        elif shape.tag == "cylinder":
            r = _attr(shape, "radius", f"{where} collision cylinder", 0.0, gt=0.0)
            h = 0.5 * _attr(shape, "length", f"{where} collision cylinder", 0.0, ge=0.0)
            caps.append(Capsule(w(np.array([0, 0, -h])), w(np.array([0, 0, h])), r))
        elif shape.tag == "box":
            ext = _floats(shape.get("size"), 3, where, (0, 0, 0))
            if not np.all(ext > 0):
                raise RobotFileError(f"{where}: collision box size must be 3 positive numbers")
            ax = int(np.argmax(ext))
            e = np.zeros(3)
            e[ax] = 0.5 * ext[ax]
            caps.append(Capsule(w(-e), w(e), float(0.5 * np.linalg.norm(np.delete(ext, ax)))))
        elif shape.tag == "mesh":
            f = _resolve(shape.get("filename", ""), urdf)
            scale = _floats(shape.get("scale"), 3, where, (1, 1, 1))
            try:
                V = read_mesh_vertices(f) * scale
            except InputError as exc:
                raise RobotFileError(f"{where}: {exc.message}") from None
            a, b, r = capsule_from_points(V)
            caps.append(Capsule(w(a), w(b), r))
    for cap in caps:  # visual: the collision capsules (URDF visual meshes are not exported)
        a, b = np.array(cap.a), np.array(cap.b)
        axis = b - a
        length = float(np.linalg.norm(axis))
        T = np.eye(4)
        T[:3, :3] = _align_z(axis) if length > 1e-9 else np.eye(3)
        T[:3, 3] = 0.5 * (a + b)
        vis.append(Visual("capsule", {"radius": cap.radius, "length": length}, T))
    return Body(name, mass, com, inertia, tuple(caps), tuple(vis))


def load_urdf_robot(
    path: str | Path,
    *,
    endless: bool = False,
    tcp_frame: str | None = None,
    acceleration: float | None = None,
) -> RobotModel:
    """Load a URDF robot as a fixed design.

    Args:
        path: URDF file.
        endless: drop the position limits of revolute joints.
        tcp_frame: the link whose frame is the TCP (default: the leaf link with the most movable joints
            above it; the last such link in the file).
        acceleration: joint acceleration limit [rad/s^2] (default :data:`DEFAULT_ACCELERATION`).

    Raises:
        RobotFileError: unreadable or malformed URDF, a branching or prismatic chain, unknown TCP link.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        raise RobotFileError(f"cannot read URDF file {str(path)!r}") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotFileError(f"URDF file {str(path)!r} is not valid XML: {exc}") from None
    if root.tag != "robot":
        raise RobotFileError(f"URDF file {str(path)!r}: the root element must be <robot>")
    acc = DEFAULT_ACCELERATION if acceleration is None else float(acceleration)
    if not (acc > 0 and math.isfinite(acc)):
        raise RobotFileError(f"acceleration limit must be positive and finite, got {acc}")
    links: dict[str, ET.Element] = {}
    for el in root.findall("link"):
        lname = el.get("name")
        if not lname or lname in links:
            raise RobotFileError(f"{path}: every link needs a unique name (got {lname!r})")
        links[lname] = el
    children: dict[str, list[tuple[str, ET.Element]]] = {}  # parent link -> (child link, joint)
    parent_of: dict[str, str] = {}
    joint_to: dict[str, ET.Element] = {}  # child link -> the joint leading to it
    for j in root.findall("joint"):
        p_el, c_el = j.find("parent"), j.find("child")
        pname = p_el.get("link", "") if p_el is not None else ""
        cname = c_el.get("link", "") if c_el is not None else ""
        if pname not in links or cname not in links:
            raise RobotFileError(f"{path}: joint {j.get('name')!r} needs existing parent and child links")
        if cname in parent_of:
            raise RobotFileError(f"{path}: link {cname!r} has two parent joints")
        children.setdefault(pname, []).append((cname, j))
        parent_of[cname] = pname
        joint_to[cname] = j
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise RobotFileError(f"{path}: needs exactly one root link, found {len(roots)}")
    order = list(links)

    def n_movable(link: str) -> int:
        n = 0
        while link in parent_of:
            n += joint_to[link].get("type") != "fixed"
            link = parent_of[link]
        return n

    if tcp_frame is None:  # the leaf link with the most movable joints above it, the last such in the file
        leaves = [n for n in order if n not in children]
        tcp_link = max(reversed(leaves), key=n_movable)
    elif tcp_frame not in links:
        raise RobotFileError(f"{path}: unknown TCP link {tcp_frame!r} (links: {', '.join(order)})")
    else:
        tcp_link = tcp_frame
    chain_links = [tcp_link]
    while chain_links[-1] in parent_of:
        chain_links.append(parent_of[chain_links[-1]])
    chain_links.reverse()
    on_chain = set(chain_links)
    specs = [LinkSpec("universe", None, np.eye(4))]
    T: np.ndarray = np.eye(4)  # current link frame in the current joint frame
    pending: list[tuple[str, np.ndarray]] = [(chain_links[0], T)]

    def add_fixed_subtree(link: str, T_link: np.ndarray) -> None:
        specs[-1].bodies.append((_link_body(links[link], path), T_link.copy(), link))
        for c, j in children.get(link, []):
            if c in on_chain:
                continue
            if j.get("type") != "fixed":
                raise RobotFileError(
                    f"{path}: joint {j.get('name')!r} branches off the chain; celltool robots are serial"
                )
            add_fixed_subtree(c, T_link @ _origin(j.find("origin"), f"{path}: joint {j.get('name')!r}"))

    add_fixed_subtree(*pending[0])
    for parent, child in zip(chain_links[:-1], chain_links[1:], strict=True):
        j = joint_to[child]
        name, jtype = j.get("name", ""), j.get("type")
        where = f"{path}: joint {name!r}"
        origin = _origin(j.find("origin"), where)
        if jtype == "fixed":
            T = T @ origin
        elif jtype in ("revolute", "continuous"):
            axis_el = j.find("axis")
            axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3, where, (1, 0, 0))
            if np.linalg.norm(axis) < 1e-12:
                raise RobotFileError(f"{where}: zero joint axis")
            R = np.eye(4)
            R[:3, :3] = _align_z(axis)
            lim = j.find("limit")

            def limit(
                key: str,
                default: float,
                lim: ET.Element | None = lim,
                where: str = where,
                **bounds: object,
            ) -> float:
                if lim is None:
                    return default
                return _attr(lim, key, where, default, f"limit {key}", inf=True, **bounds)

            lo, hi = limit("lower", -math.inf), limit("upper", math.inf)
            if not lo < hi and jtype == "revolute" and not endless:
                raise RobotFileError(f"{where}: limit lower={lo} must be below upper={hi}")
            if jtype == "continuous" or endless:
                jtype, lo, hi = "continuous", -math.inf, math.inf
            elif lim is None:
                raise RobotFileError(f"{where}: a revolute joint needs <limit>")
            joint = Joint(
                name,
                parent,
                child,
                jtype,
                R,
                np.linalg.inv(R),
                lo,
                hi,
                limit("velocity", math.inf, gt=0.0),
                acc,
                limit("effort", math.inf, gt=0.0),
            )
            specs.append(LinkSpec(name, joint, T @ origin @ R))
            T = np.linalg.inv(R)
        else:
            raise RobotFileError(f"{where}: {jtype} joints are not supported (revolute, continuous, fixed)")
        add_fixed_subtree(child, T)
    tcp_pose = T
    if len(specs) == 1:
        raise RobotFileError(f"{path}: no revolute or continuous joint on the chain to {tcp_link!r}")
    name = root.get("name", path.stem)
    description = {
        "model_version": MODEL_VERSION,
        "kind": "urdf",
        "urdf": text,
        "tcp_frame": tcp_link,
        "endless": bool(endless),
        "acceleration": acc,
    }
    rebuild = (_rebuild_urdf, (str(path.resolve()), bool(endless), tcp_frame, acceleration))
    return RobotModel(ChainSpec(name, specs, tcp_pose, frozenset({tcp_link})), description, rebuild)


def _rebuild_urdf(path: str, endless: bool, tcp_frame: str | None, acceleration: float | None) -> RobotModel:
    """Rebuild a URDF robot in another process (pickling; see :meth:`RobotModel.__reduce__`)."""
    return load_urdf_robot(path, endless=endless, tcp_frame=tcp_frame, acceleration=acceleration)

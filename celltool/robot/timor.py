"""Import of Timor/CoBRA ``modules.json`` module databases (e.g. IMPROV, geometric primitives).

Format (Külz, Mayer, Althoff; timor-python, MIT): ``{"modules": [{header, bodies, joints}]}``. Each
module becomes a celltool :class:`~celltool.robot.modules.Module`:

* bodies are ordered along the module's joints from the body with the proximal connector (the one
  that is not of type ``eef`` and has gender ``f``, or the ``base`` connector) to the body with the
  other connector; modules that are not such a serial chain are rejected;
* connectors keep their Timor type, size and gender and mate by Timor's rules (equal type and size,
  genders m/f or h/h, joined via rot_x(pi));
* joint limits come from ``limits`` (``Infinity`` allowed); ``endless=True`` turns revolute joints
  into endless ones; ``armature = gearRatio^2 * motorInertia``;
* collision geometry becomes capsules: a sphere stays a sphere, a cylinder (r, z) becomes the capsule
  of radius r along its axis over its height, a box the capsule along its longest side with the
  half-diagonal of the other two as radius, and a mesh (STL, or VRML ``point [...]`` lists) the capsule
  along the principal axis of its vertices that contains every vertex (a missing or unreadable mesh
  file is a :class:`~celltool.errors.ModuleLibraryError` naming it). Visual shapes are kept for
  primitives; visual meshes are shown as the collision capsules by export and rendering.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import InputError, ModuleLibraryError
from celltool.robot.meshes import capsule_from_points, read_mesh_vertices
from celltool.robot.parts import Body, Capsule, Connector, Joint, Module, Visual, check_number, parse_pose
from celltool.robot.parts import parse_inertia as _inertia

_KIND_COLOURS = {"motor": (0.16, 0.32, 0.62, 1.0), "tool": (0.95, 0.55, 0.1, 1.0)}


def read_timor_modules(path: str | Path, *, endless: bool = False, data: Any = None) -> list[Module]:
    """Read the modules of a Timor ``modules.json`` (``ModuleLibrary.load`` makes the library of them).

    Args:
        path: the ``modules.json`` file (mesh paths are relative to its folder).
        endless: treat revolute joints as endless (no position limits).
        data: the already parsed JSON (optional).

    Raises:
        ModuleLibraryError: malformed database, naming the module and field.
    """
    path = Path(path)
    if data is None:
        from celltool.fileio import loads_json

        try:
            data = loads_json(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ModuleLibraryError(f"cannot read Timor module database {str(path)!r}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("modules"), list):
        raise ModuleLibraryError(f"{str(path)!r}: a Timor database needs a 'modules' list")
    modules = []
    for k, d in enumerate(data["modules"]):
        where = f"{path}: module {k}"
        try:
            modules.append(_module(d, path.parent, endless, where))
        except ModuleLibraryError:
            raise
        except (AttributeError, TypeError, KeyError, IndexError, ValueError) as exc:
            raise ModuleLibraryError(f"{where} is malformed ({type(exc).__name__}: {exc})") from None
    return modules


def _module(d: Any, folder: Path, endless: bool, where: str) -> Module:
    if not isinstance(d, dict) or not isinstance(d.get("header"), dict):
        raise ModuleLibraryError(f"{where}: needs a 'header'")
    mid = str(d["header"].get("ID", ""))
    where = f"{where} ({mid!r})"
    raw_bodies = d.get("bodies") or []
    if not raw_bodies:
        raise ModuleLibraryError(f"{where}: needs bodies")
    bodies: dict[str, Body] = {}
    conns: list[tuple[str, Connector]] = []
    for b in raw_bodies:
        bid = str(b.get("ID"))
        wb = f"{where} body {bid!r}"
        try:
            mass = _number(b.get("mass", 0.0), wb, "mass", ge=0.0)
            com = np.asarray(b.get("r_com", [0, 0, 0]), dtype=float).reshape(3)
            inertia = np.asarray(b.get("inertia", np.zeros((3, 3))), dtype=float).reshape(3, 3)
        except (TypeError, ValueError):
            raise ModuleLibraryError(f"{wb}: mass, r_com and inertia must be numbers") from None
        if not np.all(np.isfinite(com)):
            raise ModuleLibraryError(f"{wb}: r_com must be 3 finite numbers, got {com.tolist()}")
        inertia = _inertia(inertia, wb)
        caps = tuple(c for g in b.get("collision") or [] for c in _capsules(g, folder, f"{wb} collision"))
        vis = tuple(v for g in b.get("visual") or [] for v in _visual(g, wb))
        bodies[bid] = Body(bid, mass, com, inertia, caps, vis)
        for c in b.get("connectors") or []:
            size = c.get("size", [])
            conns.append(
                (
                    bid,
                    Connector(
                        str(c.get("ID", "")),
                        bid,
                        parse_pose(c.get("pose"), f"{wb} connector"),
                        str(c.get("type", "")),
                        tuple(size) if isinstance(size, list) else (size,),
                        str(c.get("gender", "")),
                    ),
                )
            )
    if len(conns) != 2:
        raise ModuleLibraryError(f"{where}: celltool modules need exactly 2 connectors, found {len(conns)}")
    (b0, c0), (b1, c1) = conns
    # the proximal connector: base type, or female, or the one that is not the end effector
    if c1.type == "base" or (
        c0.type != "base" and (c0.type == "eef" or (c0.gender == "m" and c1.gender == "f"))
    ):
        (b0, c0), (b1, c1) = (b1, c1), (b0, c0)
    joints_raw = {str(j.get("parent")): j for j in d.get("joints") or []}
    if len(joints_raw) != len(d.get("joints") or []):
        raise ModuleLibraryError(f"{where}: joints branch; celltool modules must be serial chains")
    order, joints = [b0], []
    while order[-1] in joints_raw:
        j = joints_raw[order[-1]]
        child = str(j.get("child"))
        if child not in bodies or child in order:
            raise ModuleLibraryError(
                f"{where}: joint {j.get('ID')!r} leads to unknown or repeated body {child!r}"
            )
        joints.append(_joint(j, endless, f"{where} joint {j.get('ID')!r}"))
        order.append(child)
    if order[-1] != b1 or len(order) != len(bodies):
        raise ModuleLibraryError(f"{where}: bodies do not form a chain from connector {c0.id!r} to {c1.id!r}")
    n_act = sum(1 for j in joints if j.type != "fixed")
    kind = "base" if c0.type == "base" else "tool" if c1.type == "eef" else "motor" if n_act else "link"
    data = {"format": "timor", "endless": bool(endless), "module": copy.deepcopy(d)}
    name = str(d["header"].get("name", mid))
    return Module(mid, name, kind, tuple(bodies[b] for b in order), tuple(joints), c0, c1, data)


def _joint(j: dict, endless: bool, where: str) -> Joint:
    jtype = str(j.get("type", ""))
    if jtype not in ("revolute", "continuous", "prismatic", "fixed"):
        raise ModuleLibraryError(f"{where}: unknown joint type {jtype!r}")
    lim = j.get("limits") or {}
    if not isinstance(lim, dict):
        raise ModuleLibraryError(f"{where}: 'limits' must be an object")
    lo = _number(lim.get("positionLower", -math.inf), where, "positionLower", inf=True)
    hi = _number(lim.get("positionUpper", math.inf), where, "positionUpper", inf=True)
    if jtype == "continuous" or (endless and jtype == "revolute"):
        jtype, lo, hi = "continuous", -math.inf, math.inf
    if jtype != "fixed" and not lo < hi:
        raise ModuleLibraryError(f"{where}: positionLower {lo} must be below positionUpper {hi}")
    velocity = _number(lim.get("velocity", math.inf), where, "velocity", gt=0.0, inf=True)
    acceleration = _number(lim.get("acceleration", math.inf), where, "acceleration", gt=0.0, inf=True)
    torque = _number(lim.get("peakTorque", math.inf), where, "peakTorque", gt=0.0, inf=True)
    gear = _number(j.get("gearRatio", 1.0), where, "gearRatio", gt=0.0)
    rotor = _number(j.get("motorInertia", 0.0), where, "motorInertia", ge=0.0)
    return Joint(
        str(j.get("ID", "")),
        str(j.get("parent")),
        str(j.get("child")),
        jtype,
        parse_pose(j.get("poseParent"), where),
        parse_pose(j.get("poseChild"), where),
        lo,
        hi,
        velocity,
        acceleration,
        torque,
        gear**2 * rotor,
    )


def _number(value: Any, where: str, key: str, **bounds: Any) -> float:
    """A number of the database, checked (NaN never; infinity only with ``inf=True``; bounds)."""
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ModuleLibraryError(f"{where}: {key} must be a number, got {value!r}")
    try:
        x = float(value)
    except ValueError:
        raise ModuleLibraryError(f"{where}: {key} must be a number, got {value!r}") from None
    return check_number(x, where, key, **bounds)


def _capsules(g: dict, folder: Path, where: str) -> list[Capsule]:
    T = parse_pose(g.get("pose"), where)
    p = g.get("parameters") or {}
    kind = g.get("type")

    def world(a: np.ndarray) -> tuple[float, float, float]:
        v = T[:3, :3] @ a + T[:3, 3]
        return (float(v[0]), float(v[1]), float(v[2]))

    try:
        caps = _capsule_of(kind, p, T, world, folder, where)
    except (KeyError, TypeError, ValueError):
        raise ModuleLibraryError(f"{where}: malformed {kind} parameters {p!r}") from None
    for c in caps:
        check_number(c.radius, where, f"{kind} size", gt=0.0)
        if not np.all(np.isfinite([*c.a, *c.b])):
            raise ModuleLibraryError(f"{where}: {kind} parameters must be finite, got {p!r}")
    return caps


def _capsule_of(kind: Any, p: dict, T: np.ndarray, world: Any, folder: Path, where: str) -> list[Capsule]:
    if kind == "sphere":
        c = world(np.zeros(3))
        return [Capsule(c, c, float(p["r"]))]
    if kind == "cylinder":
        h = 0.5 * float(p["z"])
        return [Capsule(world(np.array([0, 0, -h])), world(np.array([0, 0, h])), float(p["r"]))]
    if kind == "box":
        ext = np.array([float(p["x"]), float(p["y"]), float(p["z"])])
        ax = int(np.argmax(ext))
        other = np.delete(ext, ax)
        e = np.zeros(3)
        e[ax] = 0.5 * ext[ax]
        return [Capsule(world(-e), world(e), float(0.5 * np.linalg.norm(other)))]
    if kind == "mesh":
        f = folder / str(p.get("file", ""))
        scale = np.asarray(p.get("scale", [1, 1, 1]), dtype=float)
        try:
            V = read_mesh_vertices(f) * scale
        except InputError as exc:
            raise ModuleLibraryError(f"{where}: {exc.message}") from None
        a, b, r = capsule_from_points(V)
        return [Capsule(world(a), world(b), r)]
    raise ModuleLibraryError(f"{where}: unknown geometry type {kind!r}")


def _visual(g: dict, where: str) -> list[Visual]:
    try:
        return _visual_of(g, where)
    except (KeyError, TypeError, ValueError):
        raise ModuleLibraryError(f"{where}: malformed visual {g.get('type')} parameters") from None


def _visual_of(g: dict, where: str) -> list[Visual]:
    T = parse_pose(g.get("pose"), where)
    p = g.get("parameters") or {}
    kind = g.get("type")
    for key, v in p.items() if isinstance(p, dict) else ():
        if key in ("r", "x", "y", "z"):
            check_number(float(v), f"{where} visual", key, gt=0.0)
    if kind == "sphere":
        return [Visual("sphere", {"radius": float(p["r"])}, T)]
    if kind == "cylinder":
        return [Visual("cylinder", {"radius": float(p["r"]), "length": float(p["z"])}, T)]
    if kind == "box":
        return [Visual("box", {"size": [float(p["x"]), float(p["y"]), float(p["z"])]}, T)]
    return []  # meshes: export and rendering show the collision capsules instead

"""The module library: the building blocks of modular robots.

A module is a small serial chain of rigid **bodies** connected by **joints**, with two **connectors**:
``in`` (towards the base) and ``out`` (towards the tool). Modules are read from celltool's own JSON
format (``data/modules/*.json``, schema in ``data/modules/README.md``) or from a Timor/CoBRA
``modules.json`` database (:mod:`celltool.robot.timor`); both end up as the normalised
:class:`Module` objects below, which :mod:`celltool.robot.model` turns into robot models.

Frames and conventions (shared by both formats after normalisation):

* Every body has its own frame; masses [kg], centres of mass [m] and inertias [kg m^2] (3x3, about
  the centre of mass, in body axes) are given in that frame.
* A joint connects ``parent`` to ``child`` body. ``pose_parent`` is the joint frame in the parent
  body frame, ``pose_child`` is the child body frame in the joint frame; motion is a rotation about
  the joint frame's z axis.
* Connector poses are given in the frame of the body they sit on, with their z axis pointing *away*
  from that body (the Timor convention). Two modules are joined by placing the next module's ``in``
  connector on the previous module's ``out`` connector rotated by pi about x:
  ``T_next_body = T_prev_body @ out.pose @ rot_x(pi) @ inv(in.pose)``.
* A connector of type ``"base"`` marks the base (bolted to the world at the origin); a connector of
  type ``"eef"`` marks the tool centre point (TCP), its z axis pointing out of the tool.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import ModuleLibraryError
from celltool.robot.parts import (  # noqa: F401 (the module types are re-exported here)
    MAX_BODY_MASS,
    MAX_MODULE_LENGTH,
    ROT_X_PI,
    Body,
    Capsule,
    Connector,
    Joint,
    Module,
    Visual,
    check_number,
    parse_pose,
)
from celltool.robot.parts import parse_inertia as _inertia
from celltool.robot.parts import parse_vector as _vec

CELLTOOL_SCHEMA = "celltool-module/1"
MODULE_KINDS = ("base", "motor", "link", "elbow", "tool")
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")


class ModuleLibrary:
    """An ordered collection of modules, by id.

    The order (sorted by id) fixes the enumeration order of the design space.
    """

    def __init__(self, modules: list[Module], *, name: str = "celltool", source: str = "") -> None:
        seen: dict[str, Module] = {}
        for m in modules:
            if m.id in seen:
                raise ModuleLibraryError(f"module library {source or name}: duplicate module id {m.id!r}")
            if "-" in m.id or not m.id:
                raise ModuleLibraryError(
                    f"module library {source or name}: module id {m.id!r} must be non-empty without '-'"
                )
            seen[m.id] = m
        self._modules = dict(sorted(seen.items()))
        self.name = name
        self.source = source
        self.endless = False  #: set by the Timor importer when revolute joints were made endless

    @classmethod
    def load(cls, path: str | Path | None = None, *, endless: bool = False) -> ModuleLibrary:
        """Load a library.

        Args:
            path: a folder of celltool module JSON files, one celltool JSON file (a module or
                ``{"modules": [...]}``), or a Timor/CoBRA ``modules.json`` (detected by content);
                None loads the default library shipped in ``celltool_data/modules``.
            endless: for Timor databases, treat revolute joints as endless (no position limits).

        Raises:
            ModuleLibraryError: the path is missing, unreadable or holds an invalid module.
        """
        if path is None:
            from celltool_data import MODULES_DIR

            return cls._load_dir(MODULES_DIR, name="celltool")
        p = Path(path)
        if p.is_dir():
            if (p / "modules.json").is_file() and _is_timor(_read_json(p / "modules.json")):
                return cls._load_file(p / "modules.json", endless=endless)
            return cls._load_dir(p, name=p.name)
        if p.is_file():
            return cls._load_file(p, endless=endless)
        raise ModuleLibraryError(f"module library {str(p)!r} does not exist")

    @classmethod
    def _load_dir(cls, folder: Path, *, name: str) -> ModuleLibrary:
        files = sorted(folder.glob("*.json"))
        if not files:
            raise ModuleLibraryError(f"module library {str(folder)!r} holds no *.json module files")
        modules: list[Module] = []
        for f in files:
            data = _read_json(f)
            items = data["modules"] if isinstance(data, dict) and "modules" in data else [data]
            modules.extend(_parse_items(items, str(f)))
        return cls(modules, name=name, source=str(folder))

    @classmethod
    def _load_file(cls, f: Path, *, endless: bool) -> ModuleLibrary:
        data = _read_json(f)
        if _is_timor(data):
            from celltool.robot.timor import read_timor_modules

            lib = cls(
                read_timor_modules(f, endless=endless, data=data),
                name=f.parent.name or "timor",
                source=str(f),
            )
            lib.endless = endless
            return lib
        items = data["modules"] if isinstance(data, dict) and "modules" in data else [data]
        return cls(_parse_items(items, str(f)), name=f.stem, source=str(f))

    def __contains__(self, module_id: object) -> bool:
        return module_id in self._modules

    def __getitem__(self, module_id: str) -> Module:
        try:
            return self._modules[module_id]
        except KeyError:
            known = ", ".join(self._modules)
            raise ModuleLibraryError(f"unknown module {module_id!r} (known: {known})") from None

    def __iter__(self) -> Iterator[Module]:
        return iter(self._modules.values())

    def __len__(self) -> int:
        return len(self._modules)

    def ids(self) -> list[str]:
        return list(self._modules)

    def bases(self) -> list[Module]:
        return [m for m in self if m.is_base and m.supported]

    def tools(self) -> list[Module]:
        return [m for m in self if m.is_tool and not m.is_base and m.supported]

    def interior(self) -> list[Module]:
        """Modules that may sit between base and tool (neither base nor tool, buildable)."""
        return [m for m in self if not m.is_base and not m.is_tool and m.supported]


# --------------------------------------------------------------------------------------------------
# celltool JSON format


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModuleLibraryError(f"cannot read module file {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ModuleLibraryError(f"module file {str(path)!r} is not UTF-8 text") from None
    from celltool.fileio import JSONDepthError, loads_json

    try:
        return loads_json(text)
    except JSONDepthError as exc:
        raise ModuleLibraryError(f"module file {str(path)!r}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ModuleLibraryError(
            f"module file {str(path)!r} is not valid JSON: {exc.msg} at line {exc.lineno}"
        ) from None


def _parse_items(items: Any, where: str) -> list[Module]:
    """The modules of one celltool JSON file; a structure the validator did not foresee (a list where
    an object belongs, ...) is still one error naming the file and the module."""
    if not isinstance(items, list):
        raise ModuleLibraryError(f"{where}: 'modules' must be a list of module objects")
    out = []
    for k, d in enumerate(items):
        try:
            out.append(parse_celltool_module(d, where=where))
        except ModuleLibraryError:
            raise
        except (AttributeError, TypeError, KeyError, IndexError, ValueError) as exc:
            mid = d.get("id") if isinstance(d, Mapping) else None
            raise ModuleLibraryError(
                f"{where}: module {mid if mid is not None else k!r} is malformed ({type(exc).__name__}: {exc})"
            ) from None
    return out


def _is_timor(data: Any) -> bool:
    if not isinstance(data, dict) or not isinstance(data.get("modules"), list) or not data["modules"]:
        return False
    first = data["modules"][0]
    return isinstance(first, dict) and "header" in first and "bodies" in first


def _num(
    d: Mapping[str, Any],
    key: str,
    where: str,
    default: float | None = None,
    *,
    ge: float | None = None,
    gt: float | None = None,
    inf: bool = False,
    label: str | None = None,
) -> float:
    if key not in d or d[key] is None:
        if default is not None:
            return default
        raise ModuleLibraryError(f"{where}: missing number {key!r}")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise ModuleLibraryError(f"{where}: {key!r} must be a number, got {v!r}")
    try:
        x = float(v)
    except ValueError:
        raise ModuleLibraryError(f"{where}: {key!r} must be a number, got {v!r}") from None
    return check_number(x, where, label or repr(key), ge=ge, gt=gt, inf=inf)


def _provenance(d: Mapping[str, Any], where: str) -> None:
    if not (isinstance(d.get("source"), str) and d["source"].strip()) and d.get("assumed") is not True:
        raise ModuleLibraryError(f"{where}: numbers need a 'source' or \"assumed\": true")


#: The smallest collision radius [m] (thinner capsules would need a huge number of covering spheres).
MIN_RADIUS = 1e-3


def _capsules(items: Any, where: str) -> tuple[Capsule, ...]:
    out = []
    for k, g in enumerate(items or []):
        w = f"{where} collision[{k}]"
        if not isinstance(g, Mapping):
            raise ModuleLibraryError(f"{w}: must be an object")
        r = _num(g, "radius", w, gt=0.0)
        if not MIN_RADIUS <= r <= MAX_MODULE_LENGTH:
            raise ModuleLibraryError(
                f"{w}: radius must be {MIN_RADIUS:g} to {MAX_MODULE_LENGTH:g} m, got {r}"
            )
        if g.get("type") == "capsule":
            a, b = _vec(g.get("a"), 3, w, "a", length=True), _vec(g.get("b"), 3, w, "b", length=True)
        elif g.get("type") == "sphere":
            a = b = _vec(g.get("center"), 3, w, "center", length=True)
        else:
            raise ModuleLibraryError(f"{w}: type must be 'capsule' or 'sphere', got {g.get('type')!r}")
        out.append(Capsule(tuple(a), tuple(b), r))  # type: ignore[arg-type]
    return tuple(out)


def _visuals(items: Any, where: str) -> tuple[Visual, ...]:
    out = []
    for k, g in enumerate(items or []):
        w = f"{where} visual[{k}]"
        kind = g.get("type") if isinstance(g, Mapping) else None
        if kind == "cylinder" or kind == "capsule":
            params = {"radius": _num(g, "radius", w, gt=0.0), "length": _num(g, "length", w, ge=0.0)}
            if max(params.values()) > MAX_MODULE_LENGTH:
                raise ModuleLibraryError(f"{w}: radius and length must be at most {MAX_MODULE_LENGTH:g} m")
        elif kind == "box":
            size = _vec(g.get("size"), 3, w, "size", length=True)
            if not np.all(size > 0):
                raise ModuleLibraryError(f"{w}: 'size' must be 3 positive numbers, got {size.tolist()}")
            params = {"size": size.tolist()}
        elif kind == "sphere":
            params = {"radius": _num(g, "radius", w, gt=0.0)}
            if params["radius"] > MAX_MODULE_LENGTH:
                raise ModuleLibraryError(f"{w}: radius must be at most {MAX_MODULE_LENGTH:g} m")
        else:
            raise ModuleLibraryError(f"{w}: type must be cylinder, capsule, box or sphere, got {kind!r}")
        rgba = tuple(_vec(g.get("rgba", [0.7, 0.7, 0.72, 1.0]), 4, w, "rgba"))
        out.append(Visual(kind, params, parse_pose(g.get("pose"), w), rgba))  # type: ignore[arg-type]
    return tuple(out)


def _connector(d: Any, body: str, where: str, *, pose: np.ndarray) -> Connector:
    if not isinstance(d, Mapping):
        raise ModuleLibraryError(f"{where}: connector must be an object")
    for key in ("type", "gender"):
        if not isinstance(d.get(key), str):
            raise ModuleLibraryError(f"{where}: connector needs a string {key!r}")
    if d["gender"] not in ("m", "f", "h"):
        raise ModuleLibraryError(f"{where}: connector gender must be m, f or h, got {d['gender']!r}")
    size = d.get("size", [])
    size = tuple(size) if isinstance(size, list) else (size,)
    return Connector(str(d.get("id", "")), body, pose, d["type"], size, d["gender"])


def parse_celltool_module(d: Any, *, where: str = "module") -> Module:
    """Validate one module of the celltool JSON format (``data/modules/README.md``) and normalise it.

    Raises:
        ModuleLibraryError: naming the file, the module and the offending field.
    """
    if not isinstance(d, Mapping):
        raise ModuleLibraryError(f"{where}: a module must be a JSON object")
    mid = d.get("id")
    if not isinstance(mid, str):
        raise ModuleLibraryError(f"{where}: module needs a string 'id'")
    w = f"{where}: module {mid!r}"
    if d.get("schema", CELLTOOL_SCHEMA) != CELLTOOL_SCHEMA:
        raise ModuleLibraryError(f"{w}: unknown schema {d.get('schema')!r} (expected {CELLTOOL_SCHEMA!r})")
    kind = d.get("kind")
    if kind not in MODULE_KINDS:
        raise ModuleLibraryError(f"{w}: kind must be one of {', '.join(MODULE_KINDS)}, got {kind!r}")
    raw_bodies = d.get("bodies")
    if not isinstance(raw_bodies, list) or not raw_bodies:
        raise ModuleLibraryError(f"{w}: needs a non-empty 'bodies' list")
    bodies = []
    for k, b in enumerate(raw_bodies):
        wb = f"{w} body {b.get('id', k) if isinstance(b, Mapping) else k!r}"
        if not isinstance(b, Mapping) or not isinstance(b.get("id"), str):
            raise ModuleLibraryError(f"{wb}: a body needs a string 'id'")
        inert = b.get("inertial")
        if not isinstance(inert, Mapping):
            raise ModuleLibraryError(f"{wb}: needs an 'inertial' object (mass, com, inertia)")
        _provenance(inert, f"{wb} inertial")
        mass = _num(inert, "mass", f"{wb} inertial", ge=0.0)
        if mass > MAX_BODY_MASS:
            raise ModuleLibraryError(
                f"{wb} inertial: 'mass' must be at most {MAX_BODY_MASS:g} kg, got {mass}"
            )
        com = _vec(inert.get("com", [0, 0, 0]), 3, wb, "com", length=True)
        inertia = _inertia(inert.get("inertia", [0, 0, 0]), wb)
        bodies.append(
            Body(
                b["id"], mass, com, inertia, _capsules(b.get("collision"), wb), _visuals(b.get("visual"), wb)
            )
        )
    ids = [b.id for b in bodies]
    if len(set(ids)) != len(ids):
        raise ModuleLibraryError(f"{w}: duplicate body ids")
    joints = []
    for k, j in enumerate(d.get("joints") or []):
        wj = f"{w} joint {j.get('id', k) if isinstance(j, Mapping) else k!r}"
        if not isinstance(j, Mapping):
            raise ModuleLibraryError(f"{wj}: must be an object")
        jtype = j.get("type")
        if jtype not in ("revolute", "continuous", "fixed"):
            raise ModuleLibraryError(f"{wj}: type must be revolute, continuous or fixed, got {jtype!r}")
        parent, child = j.get("parent"), j.get("child")
        if k + 1 >= len(ids) or parent != ids[k] or child != ids[k + 1]:
            raise ModuleLibraryError(
                f"{wj}: joints must chain the bodies in order (joint {k} from {ids[k]!r} to "
                f"{ids[k + 1] if k + 1 < len(ids) else '?'!r}), got {parent!r} -> {child!r}"
            )
        lim = j.get("limits") or {}
        if jtype != "fixed":
            if not isinstance(lim, Mapping):
                raise ModuleLibraryError(f"{wj}: 'limits' must be an object")
            _provenance(lim, f"{wj} limits")
        lo = -math.inf if jtype == "continuous" else _num(lim, "lower", wj, -math.inf, inf=True)
        hi = math.inf if jtype == "continuous" else _num(lim, "upper", wj, math.inf, inf=True)
        vals = {}
        for key in ("velocity", "acceleration", "torque"):
            vals[key] = (
                math.inf if jtype == "fixed" else _num(lim, key, wj, gt=0.0, inf=True, label=f"{key} limit")
            )
        if lo >= hi:
            raise ModuleLibraryError(f"{wj}: lower limit {lo} must be below upper limit {hi}")
        armature = _num(j, "gear_ratio", wj, 1.0, gt=0.0) ** 2 * _num(j, "rotor_inertia", wj, 0.0, ge=0.0)
        joints.append(
            Joint(
                str(j.get("id", f"j{k}")),
                parent,
                child,
                jtype,
                parse_pose(j.get("pose"), wj),
                np.eye(4),
                lo,
                hi,
                vals["velocity"],
                vals["acceleration"],
                vals["torque"],
                armature,
            )
        )
    if len(joints) != len(bodies) - 1:
        raise ModuleLibraryError(
            f"{w}: {len(bodies)} bodies need {len(bodies) - 1} joints, got {len(joints)}"
        )
    conns = d.get("connectors")
    if not isinstance(conns, Mapping) or "in" not in conns or "out" not in conns:
        raise ModuleLibraryError(f"{w}: needs 'connectors' with 'in' and 'out'")
    # celltool format: the in connector sits at the first body's origin, its z pointing back (into the
    # previous module); the out connector pose is the next module's frame (z pointing onward).
    inp = _connector(conns["in"], ids[0], f"{w} connector 'in'", pose=ROT_X_PI.copy())
    out = _connector(
        conns["out"], ids[-1], f"{w} connector 'out'", pose=parse_pose(conns["out"].get("pose"), w)
    )
    if (kind == "base") != (inp.type == "base"):
        raise ModuleLibraryError(f"{w}: a base (and only a base) has an 'in' connector of type 'base'")
    if (kind == "tool") != (out.type == "eef"):
        raise ModuleLibraryError(f"{w}: a tool (and only a tool) has an 'out' connector of type 'eef'")
    n_motor = sum(1 for j in joints if j.type != "fixed")
    if (kind == "motor") != (n_motor > 0):
        raise ModuleLibraryError(f"{w}: kind 'motor' must have a joint, other kinds none")
    name = str(d.get("name", mid))
    return Module(mid, name, kind, tuple(bodies), tuple(joints), inp, out, copy.deepcopy(dict(d)))


# --------------------------------------------------------------------------------------------------
# collision geometry that contains the visual shapes

#: How far the tool's collision geometry may reach beyond the TCP along the tool axis [m]: less than
#: the default task pose clearance (0.02 m), so at a pick or place pose the cup's geometry stays clear
#: of the box below it; the carried box touches only the tool (see docs/scenes.md).
TOOL_OVERHANG = 0.015


def covering_capsule(vis: Visual, *, cap_face: float | None = None) -> Capsule:
    """A capsule that contains the visual shape ``vis`` (in the body frame).

    A cylinder or box becomes the capsule along its long axis whose end caps pass through the rims
    (corners) of its end faces, set in by ``delta = min(half length, rim radius / 2)``: radius
    ``sqrt(rim^2 + delta^2)``; a sphere stays a sphere, a capsule stays itself.

    Args:
        vis: the visual shape.
        cap_face: for a cylinder along z whose +z face is the contact face (the suction cup at the
            TCP): the largest reach [m] of the capsule beyond that face; the capsule then ends in a
            sphere through the face's rim that reaches no further.
    """
    k, p = vis.kind, vis.params
    R, t = vis.pose[:3, :3], vis.pose[:3, 3]
    if k == "sphere":
        c = tuple(float(v) for v in t)
        return Capsule(c, c, float(p["radius"]))  # type: ignore[arg-type]
    if k == "box":
        h = np.asarray(p["size"], dtype=float) / 2
        ax = int(np.argmax(h))
        half, rim = float(h[ax]), float(np.linalg.norm(np.delete(h, ax)))
        axis = R[:, ax]
    else:
        half, rim = float(p["length"]) / 2, float(p["radius"])
        axis = R[:, 2]
        if k == "capsule":
            a, b = t - half * axis, t + half * axis
            return Capsule(tuple(a.tolist()), tuple(b.tolist()), rim)  # type: ignore[arg-type]
    if cap_face is not None:
        # centre d behind the face with sqrt(rim^2 + d^2) - d = cap_face: d = (rim^2 - o^2) / (2 o)
        d = (rim * rim - cap_face * cap_face) / (2 * cap_face)
        radius = math.hypot(rim, d)
        top = t - half * axis
        end = t + (half - d) * axis
        # the far (top) rim must be inside too: extend the segment back to it if needed
        a = top + min(rim / 2, half) * axis if half - d > min(rim / 2, half) else end
        return Capsule(tuple(a.tolist()), tuple(end.tolist()), radius)  # type: ignore[arg-type]
    delta = min(half, rim / 2)
    a, b = t - (half - delta) * axis, t + (half - delta) * axis
    return Capsule(tuple(a.tolist()), tuple(b.tolist()), math.hypot(rim, delta))  # type: ignore[arg-type]

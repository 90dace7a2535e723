"""Scenes: the fixed parameters theta of the bilevel problem (a palletization cell and its task).

A :class:`Scene` holds the static obstacles of the cell (floor, conveyor, pallet, pillars, walls), the boxes to
palletize (:class:`CarriedBox`: size, mass, where each waits on the conveyor and where it goes on the pallet)
and the task pose sequence P = [p1 .. pn] (:class:`TaskPose`): pick 1, place 1, pick 2, place 2, ...
Segment k is the motion from pose k to pose k + 1; on a pick -> place segment the box is carried (its mass
loads the robot and its volume moves with the tool), on a place -> pick segment nothing is carried and the
next box waits on the conveyor.

Frames and units: world frame with z up and the robot base at the origin; poses are 4x4 homogeneous
matrices (float64) mapping local to world coordinates; lengths in metres, masses in kilograms.

Task pose convention (gripper pointing down): the TCP z axis is world -z and the TCP x axis is the box's x
axis, so the TCP rotation is ``Rz(yaw) Rx(pi)``; the TCP lies ``clearance`` above the centre of the box's top
face. A box symmetric under a half turn about its vertical axis (every rectangular box) can be gripped in two
ways, yaw and yaw + pi: such a pose has both frames. With the carried box attached as a
:class:`celltool.geometry.Payload` (its top face at the TCP), the carried box at a pick or place pose hangs
exactly ``clearance`` above where it rests.

Scene files are JSON (see docs/scenes.md); :meth:`Scene.to_json` is byte-stable and :meth:`Scene.from_dict`
validates everything, raising one :class:`celltool.errors.SceneError` that names the offending field.

Scenes are data: this module never looks at plugins. Scenes named on a command line (files or
``SCENARIO:KIND``) and populations are resolved by :mod:`celltool.scenarios`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import SceneError
from celltool.geometry import Box, Payload, boxes_overlap, overlap_matrix, points_in_box  # noqa: F401 (re-exported)
from celltool.hashing import canonical_json, content_hash

FORMAT = "celltool-scene"  #: the ``format`` field of every scene file
FORMAT_VERSION = 1  #: the ``version`` field this celltool writes and reads
DEFAULT_CLEARANCE = 0.02  #: [m] TCP height above the top face of the box at pick and place poses
SCENE_KINDS = ("simple", "complex", "custom")
OBSTACLE_KINDS = ("floor", "conveyor", "pallet", "obstacle")
POSE_KINDS = ("pick", "place")
#: Full sides [m] (x, y, z) of the tool column: the free volume the gripper and wrist need above a task pose.
TOOL_COLUMN = (0.10, 0.10, 0.25)
#: The largest magnitude of any number of a scene file (a coordinate [m], a size [m], a mass [kg]).
MAX_SCENE_NUMBER = 1e4
RIGID_TOL = 1e-6  #: tolerance on rotation orthonormality and on frame consistency
FRAME_TOL = 1e-6  #: [m] tolerance on the position of a task frame relative to its box
POPULATION_FORMAT = "celltool-scene-population"  #: the ``format`` field of a population file
POPULATION_VERSION = 1


# --------------------------------------------------------------------------------------------------------------
# geometric helpers


def tcp_frames(
    box_pose: np.ndarray, size: Sequence[float], clearance: float, symmetric: bool
) -> list[np.ndarray]:
    """The TCP frames that grip an upright box from above.

    Args:
        box_pose: (4, 4) world pose of the box centre; its z axis must be world z.
        size: full sides [m] of the box along its local x, y, z.
        clearance: [m] height of the TCP above the centre of the box's top face.
        symmetric: also give the frame turned by a half turn about the vertical (yaw + pi).

    Returns:
        One or two (4, 4) TCP poses: z axis world -z, x axis along the box x axis (then its opposite).
    """
    B = np.asarray(box_pose, dtype=float)
    c, s = float(B[0, 0]), float(B[1, 0])
    p = B[:3, 3] + np.array([0.0, 0.0, 0.5 * float(size[2]) + float(clearance)])
    first = np.array([[c, s, 0.0, p[0]], [s, -c, 0.0, p[1]], [0.0, 0.0, -1.0, p[2]], [0.0, 0.0, 0.0, 1.0]])
    frames = [first]
    if symmetric:
        second = first.copy()
        second[:2, :2] *= -1.0
        frames.append(second)
    return [_normalise_zero(f) for f in frames]


def _normalise_zero(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=float)
    out[out == 0.0] = 0.0  # -0.0 -> 0.0, so files do not depend on the sign of zero
    return out


def horizontal_distance_to_axis(box: Box) -> float:
    """[m] distance in the xy plane from the world z axis (the robot base axis) to the box's footprint."""
    T = np.asarray(box.pose, dtype=float)
    local = -T[:3, 3] @ T[:3, :3]  # the origin in box coordinates
    closest = np.clip(local, -box.half_extents, box.half_extents)
    world = T[:3, :3] @ closest + T[:3, 3]
    return float(np.hypot(world[0], world[1]))


def tool_column(frame: np.ndarray) -> Box:
    """The free volume the gripper needs above a task frame: a :data:`TOOL_COLUMN` box from the TCP upwards."""
    F = np.asarray(frame, dtype=float)
    T = F.copy()
    T[:3, 3] = F[:3, 3] - F[:3, 2] * (0.5 * TOOL_COLUMN[2])  # TCP z points down: the column goes along -z_tcp
    return Box(name="tool column", size=TOOL_COLUMN, pose=T, kind="obstacle")


# --------------------------------------------------------------------------------------------------------------
# scene types


def _frozen_pose(a: Any) -> np.ndarray:
    out = np.array(a, dtype=float).reshape(4, 4)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class CarriedBox:
    """A box to palletize.

    Attributes:
        size: full sides [m] along the box's local x, y, z (x is the side the gripper's x axis follows).
        mass: [kg].
        pick_pose: (4, 4) world pose of the box centre where it waits on the conveyor (upright).
        place_pose: (4, 4) world pose of the box centre where it rests on the pallet (upright).
        symmetric_half_turn: the box may be gripped at yaw and yaw + pi (true for every rectangular box).
        name: a label, e.g. "box 1".
    """

    size: tuple[float, float, float]
    mass: float
    pick_pose: np.ndarray
    place_pose: np.ndarray
    symmetric_half_turn: bool = True
    name: str = "box"

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", tuple(float(v) for v in self.size))
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "pick_pose", _frozen_pose(self.pick_pose))
        object.__setattr__(self, "place_pose", _frozen_pose(self.place_pose))
        object.__setattr__(self, "symmetric_half_turn", bool(self.symmetric_half_turn))

    @property
    def payload(self) -> Payload:
        """The box as a tool payload (mass and geometry hanging below the TCP)."""
        return Payload(mass=self.mass, size=self.size)

    def box_at(self, where: str) -> Box:
        """The box resting at ``where`` ("pick": on the conveyor, "place": on the pallet), kind "box"."""
        pose = self.pick_pose if where == "pick" else self.place_pose
        label = "on conveyor" if where == "pick" else "on pallet"
        return Box(name=f"{self.name} {label}", size=self.size, pose=np.array(pose), kind="box")

    def carried_at(self, frame: np.ndarray) -> Box:
        """The box as carried by the TCP at ``frame`` (4, 4): its world volume hanging below the tool."""
        pose = np.asarray(frame, dtype=float) @ self.payload.pose_in_tcp
        return Box(name=f"{self.name} (carried)", size=self.size, pose=pose, kind="box")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "size": list(self.size),
            "mass": self.mass,
            "pick_pose": self.pick_pose.tolist(),
            "place_pose": self.place_pose.tolist(),
            "symmetric_half_turn": self.symmetric_half_turn,
        }


@dataclass(frozen=True, eq=False)
class TaskPose:
    """One task pose p_i.

    Attributes:
        name: e.g. "pick 1", "place 1".
        kind: "pick" or "place".
        box: index into ``Scene.boxes`` of the box picked or placed.
        frames: 1 or 2 alternative (4, 4) TCP poses (both yaws of a box symmetric under a half turn);
            reaching any one of them fulfils the pose.
    """

    name: str
    kind: str
    box: int
    frames: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "frames", tuple(_frozen_pose(f) for f in self.frames))
        object.__setattr__(self, "box", int(self.box))

    @property
    def position(self) -> np.ndarray:
        """(3,) TCP position [m] (shared by every frame)."""
        return np.array(self.frames[0][:3, 3])

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "box": self.box,
            "frames": [f.tolist() for f in self.frames],
        }


def build_task_poses(boxes: Sequence[CarriedBox], clearance: float = DEFAULT_CLEARANCE) -> list[TaskPose]:
    """The task pose sequence pick 1, place 1, pick 2, place 2, ... for ``boxes`` (see the module docstring)."""
    poses: list[TaskPose] = []
    for i, b in enumerate(boxes):
        for kind, pose in (("pick", b.pick_pose), ("place", b.place_pose)):
            frames = tcp_frames(pose, b.size, clearance, b.symmetric_half_turn)
            poses.append(TaskPose(name=f"{kind} {i + 1}", kind=kind, box=i, frames=tuple(frames)))
    return poses


@dataclass(frozen=True, eq=False)
class Scene:
    """A palletization cell and its task: the fixed parameters theta of the bilevel problem.

    Attributes:
        name: a label, e.g. "palletization-complex-7".
        kind: "simple", "complex" (as drawn by the palletization scenario) or "custom".
        obstacles: static boxes: kinds floor, conveyor, pallet, obstacle (pillars and walls).
        boxes: the boxes to palletize, in task order.
        poses: the task poses: pick 1, place 1, pick 2, place 2, ... (2 per box).
        clearance: [m] TCP height above the top face of the box at the task poses.
        seed: the seed the scene was generated with, or None.
        generator: ``{"scenario", "version", "options"}`` of the generating scenario plugin, or None.

    Equality compares the canonical content (``key``).
    """

    name: str
    kind: str
    obstacles: list[Box]
    boxes: list[CarriedBox]
    poses: list[TaskPose]
    clearance: float = DEFAULT_CLEARANCE
    seed: int | None = None
    generator: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", list(self.obstacles))
        object.__setattr__(self, "boxes", list(self.boxes))
        object.__setattr__(self, "poses", list(self.poses))
        object.__setattr__(self, "clearance", float(self.clearance))

    # ---- task structure

    @property
    def n_poses(self) -> int:
        """Number of task poses n_p."""
        return len(self.poses)

    @property
    def n_segments(self) -> int:
        """Number of motion segments (n_p - 1)."""
        return max(len(self.poses) - 1, 0)

    def _segment(self, k: int) -> int:
        k = int(k)
        if not 0 <= k < self.n_segments:
            raise IndexError(f"segment {k} out of range: the scene has {self.n_segments} segments")
        return k

    def carried_box(self, k: int) -> int | None:
        """Index of the box carried on segment k (pick i -> place i carries box i), or None."""
        k = self._segment(k)
        a, b = self.poses[k], self.poses[k + 1]
        if a.kind == "pick" and b.kind == "place" and a.box == b.box:
            return a.box
        return None

    def payload(self, k: int) -> Payload | None:
        """The payload carried on segment k (from pose k to pose k + 1), or None when nothing is carried."""
        i = self.carried_box(k)
        return None if i is None else self.boxes[i].payload

    def placed_boxes(self, k: int) -> list[int]:
        """Indices of the boxes already resting on the pallet during segment k."""
        k = self._segment(k)
        return sorted({p.box for p in self.poses[: k + 1] if p.kind == "place"})

    def waiting_box(self, k: int) -> int | None:
        """Index of the box waiting on the conveyor during segment k (the one picked at the segment's end)."""
        k = self._segment(k)
        end = self.poses[k + 1]
        return end.box if end.kind == "pick" else None

    def segment_obstacles(self, k: int) -> list[Box]:
        """Every box the robot (and the carried box) must not hit on segment k.

        The static obstacles, the boxes already placed on the pallet before segment k, and the box waiting on
        the conveyor when it is not the carried one (after box i is placed, box i + 1 appears on the conveyor).
        """
        out = list(self.obstacles)
        out += [self.boxes[i].box_at("place") for i in self.placed_boxes(k)]
        w = self.waiting_box(k)
        if w is not None:
            out.append(self.boxes[w].box_at("pick"))
        return out

    # ---- serialisation

    def to_dict(self) -> dict[str, Any]:
        """The scene as plain JSON-able data (the scene file's content)."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "name": self.name,
            "kind": self.kind,
            "seed": self.seed,
            "generator": self.generator,
            "clearance": self.clearance,
            "obstacles": [o.to_dict() for o in self.obstacles],
            "boxes": [b.to_dict() for b in self.boxes],
            "poses": [p.to_dict() for p in self.poses],
        }

    @classmethod
    def from_dict(cls, d: Any, *, source: str = "scene") -> Scene:
        """Validate and build a scene from its JSON data.

        Args:
            d: the parsed JSON (a dict).
            source: how to name the input in error messages (the file name).

        Raises:
            SceneError: one line naming the first bad field, e.g.
                ``scene.json: poses[3].frames[0] is not a rigid transform``.
        """
        return _SceneReader(source).scene(d)

    def to_json(self) -> str:
        """Byte-stable JSON text: sorted keys, shortest round-trip floats, one line per matrix row, a final newline."""
        return _pretty(json.loads(canonical_json(self.to_dict()))) + "\n"

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_json` to ``path`` (UTF-8)."""
        Path(path).write_text(self.to_json(), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read and validate a scene file.

        Raises:
            SceneError: an unreadable file, malformed JSON or inconsistent content, naming the file.
        """
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SceneError(f"scene file '{p}' does not exist") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"cannot read scene file '{p}': {exc}") from None
        from celltool.fileio import JSONDepthError, loads_json

        try:
            data = loads_json(text)
        except json.JSONDecodeError as exc:
            raise SceneError(
                f"{p}: not valid JSON (line {exc.lineno} column {exc.colno}: {exc.msg})"
            ) from None
        except JSONDepthError as exc:
            raise SceneError(f"{p}: {exc}") from None
        return cls.from_dict(data, source=str(p))

    @cached_property
    def key(self) -> str:
        """Content hash of :meth:`to_dict` (32 hex characters): the scene's part of every cache key."""
        return content_hash(self.to_dict())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scene) and canonical_json(self.to_dict()) == canonical_json(other.to_dict())

    def __hash__(self) -> int:
        return hash(self.key)

    # ---- checks and summary

    def check(self) -> list[str]:
        """Geometric problems of the task, as readable lines (empty when the scene is sound).

        Checked: no TCP position inside an obstacle of an adjacent segment; the tool column (:data:`TOOL_COLUMN`)
        above every task frame is free; the carried box at its pick and place frames hits nothing of its
        segment; the boxes on the pallet do not overlap one another.
        """
        problems: list[str] = []
        seg_obs = [self.segment_obstacles(k) for k in range(self.n_segments)]
        for j, pose in enumerate(self.poses):
            near: dict[str, Box] = {}
            for k in (j - 1, j):
                if 0 <= k < self.n_segments:
                    near.update({o.name: o for o in seg_obs[k]})
            others = list(near.values())
            inside = [points_in_box(pose.position[None], o)[0] for o in others]
            blocked = np.any(overlap_matrix([tool_column(f) for f in pose.frames], others), axis=0).tolist()
            for o, pt, col in zip(others, inside, blocked, strict=True):
                if pt:
                    problems.append(f"the TCP of '{pose.name}' lies inside '{o.name}'")
                elif col:
                    problems.append(f"the tool column above '{pose.name}' hits '{o.name}'")
        for k in range(self.n_segments):
            i = self.carried_box(k)
            if i is None:
                continue
            for j in (k, k + 1):
                carried = [self.boxes[i].carried_at(f) for f in self.poses[j].frames]
                hits = np.any(overlap_matrix(carried, seg_obs[k]), axis=0).tolist()
                for o in (o for o, h in zip(seg_obs[k], hits, strict=True) if h):
                    problems.append(f"{self.boxes[i].name} carried at '{self.poses[j].name}' hits '{o.name}'")
        placed = [b.box_at("place") for b in self.boxes]
        pairs = overlap_matrix(placed, placed)
        for a, b in zip(*np.nonzero(np.triu(pairs, k=1)), strict=True):
            problems.append(f"{self.boxes[a].name} and {self.boxes[b].name} overlap on the pallet")
        return problems

    def summary(self) -> str:
        """A readable multi-line description of the cell and its task (``celltool scenario show``)."""
        lines = [f"scene {self.name!r}: kind {self.kind}, seed {self.seed}, key {self.key}"]
        if self.generator:
            opts = ", ".join(f"{k}={v}" for k, v in sorted((self.generator.get("options") or {}).items()))
            lines.append(
                f"  generated by scenario {self.generator.get('scenario')!r} "
                f"version {self.generator.get('version')} ({opts})"
            )
        lines.append(
            f"  {len(self.boxes)} boxes, {self.n_poses} task poses, {self.n_segments} segments, "
            f"clearance {self.clearance:.3f} m"
        )
        lines.append(f"obstacles ({len(self.obstacles)}):")
        for o in self.obstacles:
            lines.append(
                f"  {o.name:<12} {o.kind:<9} size {_fmt(o.size)} m  centre {_fmt(o.pose[:3, 3])} m  "
                f"yaw {_yaw_deg(o.pose):7.1f} deg  {horizontal_distance_to_axis(o):.2f} m from the base axis"
            )
        lines.append("boxes:")
        for b in self.boxes:
            lines.append(
                f"  {b.name:<6} size {_fmt(b.size)} m  mass {b.mass:.2f} kg  "
                f"conveyor {_fmt(b.pick_pose[:3, 3])}  pallet {_fmt(b.place_pose[:3, 3])} m"
                + ("" if b.symmetric_half_turn else "  (one grip yaw only)")
            )
        lines.append("task poses (TCP):")
        for p in self.poses:
            pos = p.position
            yaws = ", ".join(f"{_yaw_deg(f):.1f}" for f in p.frames)
            lines.append(
                f"  {p.name:<8} at {_fmt(pos)} m  radius {math.hypot(pos[0], pos[1]):.3f} m  "
                f"height {pos[2]:.3f} m  yaw {yaws} deg"
            )
        lines.append("segments:")
        for k in range(self.n_segments):
            i = self.carried_box(k)
            carried = "empty" if i is None else f"carries {self.boxes[i].name} ({self.boxes[i].mass:.2f} kg)"
            lines.append(
                f"  {k}: {self.poses[k].name} -> {self.poses[k + 1].name}  {carried}, "
                f"{len(self.segment_obstacles(k))} obstacles"
            )
        problems = self.check()
        if problems:
            lines.append("problems:")
            lines += [f"  {p}" for p in problems]
        return "\n".join(lines)


def _fmt(v: Iterable[float]) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in v) + ")"


def _yaw_deg(T: np.ndarray) -> float:
    return math.degrees(math.atan2(float(T[1, 0]), float(T[0, 0])))


def _pretty(obj: Any, indent: int = 0) -> str:
    """Indented JSON with sorted keys; lists of scalars (vectors, matrix rows) stay on one line."""
    pad, inner = "  " * indent, "  " * (indent + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_pretty(obj[k], indent + 1)}" for k in sorted(obj)]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list):
        if all(not isinstance(v, dict | list) for v in obj):
            return "[" + ", ".join(json.dumps(v) for v in obj) + "]"
        return "[\n" + ",\n".join(inner + _pretty(v, indent + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False)


# --------------------------------------------------------------------------------------------------------------
# validation


class _SceneReader:
    """Validates scene JSON, raising one SceneError naming the source and the field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, message: str) -> SceneError:
        where = f"{path} " if path else ""
        return SceneError(f"{self.source}: {where}{message}")

    def obj(self, v: Any, path: str, required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, Any]:
        if not isinstance(v, Mapping):
            raise self.fail(path or "the top level", f"must be a JSON object, not {_json_type(v)}")
        for k in required:
            if k not in v:
                raise (
                    self.fail(path, f"is missing the field '{k}'")
                    if path
                    else self.fail("", f"missing field '{k}'")
                )
        unknown = sorted(set(v) - set(required) - set(optional))
        if unknown:
            known = ", ".join(sorted([*required, *optional]))
            raise self.fail(_join(path, unknown[0]), f"is not a known field (known: {known})")
        return dict(v)

    def string(self, v: Any, path: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(v, str):
            raise self.fail(path, f"must be a string, not {_json_type(v)}")
        if choices is not None and v not in choices:
            raise self.fail(path, f"is {v!r}; expected one of {', '.join(choices)}")
        return v

    def number(self, v: Any, path: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(path, f"must be a number, not {_json_type(v)}")
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(path, f"must be finite, not {x}")
        if abs(x) > MAX_SCENE_NUMBER:
            raise self.fail(path, f"must be within ±{MAX_SCENE_NUMBER:g} (m or kg), not {x:g}")
        if positive and x <= 0:
            raise self.fail(path, f"must be positive, not {x}")
        if nonnegative and x < 0:
            raise self.fail(path, f"must not be negative, not {x}")
        return x

    def vec3(self, v: Any, path: str, *, positive: bool = False) -> tuple[float, float, float]:
        if not isinstance(v, list) or len(v) != 3:
            raise self.fail(path, "must be a list of 3 numbers")
        a, b, c = (self.number(x, f"{path}[{i}]", positive=positive) for i, x in enumerate(v))
        return (a, b, c)

    def pose(self, v: Any, path: str) -> np.ndarray:
        """A 4x4 rigid transform, given as a matrix or as {"xyz": [..], "rpy": [..] (rad)}."""
        if isinstance(v, Mapping):
            from celltool.geometry import pose_from_xyz_rpy

            d = self.obj(v, path, ["xyz"], ["rpy"])
            return pose_from_xyz_rpy(
                self.vec3(d["xyz"], f"{path}.xyz"), self.vec3(d.get("rpy", [0, 0, 0]), f"{path}.rpy")
            )
        if not (isinstance(v, list) and len(v) == 4 and all(isinstance(r, list) and len(r) == 4 for r in v)):
            raise self.fail(
                path, 'must be a 4x4 matrix (a list of 4 rows of 4 numbers) or {"xyz": [...], "rpy": [...]}'
            )
        T = np.array(
            [[self.number(x, f"{path}[{i}][{j}]") for j, x in enumerate(r)] for i, r in enumerate(v)]
        )
        R = T[:3, :3]
        err = max(
            float(np.abs(R.T @ R - np.eye(3)).max()),
            float(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max()),
            abs(float(np.linalg.det(R)) - 1.0),
        )
        if err > RIGID_TOL:
            raise self.fail(path, f"is not a rigid transform (off by {err:.2g})")
        return T

    def scene(self, d: Any) -> Scene:
        d = self.obj(
            d,
            "",
            ["format", "version", "obstacles", "boxes"],
            ["name", "kind", "seed", "generator", "clearance", "poses"],
        )
        if d["format"] != FORMAT:
            raise self.fail("format", f"is {d['format']!r}; a celltool scene file has {FORMAT!r}")
        if (
            isinstance(d["version"], bool)
            or not isinstance(d["version"], int)
            or d["version"] != FORMAT_VERSION
        ):
            raise self.fail(
                "version", f"is {d['version']!r}; this celltool reads scene files of version {FORMAT_VERSION}"
            )
        name = self.string(d.get("name", Path(self.source).stem), "name")
        kind = self.string(d.get("kind", "custom"), "kind", SCENE_KINDS)
        seed = d.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise self.fail("seed", f"must be an integer or null, not {_json_type(seed)}")
        generator = d.get("generator")
        if generator is not None:
            generator = self.obj(generator, "generator", ["scenario", "version"], ["options"])
            self.string(generator["scenario"], "generator.scenario")
            self.string(generator["version"], "generator.version")
            if not isinstance(generator.get("options", {}), Mapping):
                raise self.fail("generator.options", "must be a JSON object")
        clearance = self.number(d.get("clearance", DEFAULT_CLEARANCE), "clearance", nonnegative=True)

        if not isinstance(d["obstacles"], list):
            raise self.fail("obstacles", f"must be a list, not {_json_type(d['obstacles'])}")
        obstacles = [self.obstacle(o, f"obstacles[{i}]", i) for i, o in enumerate(d["obstacles"])]
        seen: dict[str, int] = {}
        for i, o in enumerate(obstacles):
            if o.name in seen:
                raise self.fail(
                    f"obstacles[{i}].name", f"{o.name!r} is also the name of obstacles[{seen[o.name]}]"
                )
            seen[o.name] = i

        if not isinstance(d["boxes"], list) or not d["boxes"]:
            raise self.fail("boxes", "must be a non-empty list of boxes to palletize")
        boxes = [self.carried(b, f"boxes[{i}]", i) for i, b in enumerate(d["boxes"])]

        if "poses" in d:
            if not isinstance(d["poses"], list):
                raise self.fail("poses", f"must be a list, not {_json_type(d['poses'])}")
            poses = [self.task_pose(p, f"poses[{j}]", len(boxes)) for j, p in enumerate(d["poses"])]
        else:
            poses = build_task_poses(boxes, clearance)
        scene = Scene(
            name=name,
            kind=kind,
            obstacles=obstacles,
            boxes=boxes,
            poses=poses,
            clearance=clearance,
            seed=seed,
            generator=generator,
        )
        self.consistency(scene)
        return scene

    def obstacle(self, v: Any, path: str, i: int) -> Box:
        d = self.obj(v, path, ["size", "pose"], ["name", "kind"])
        return Box(
            name=self.string(d.get("name", f"obstacle {i + 1}"), f"{path}.name"),
            size=self.vec3(d["size"], f"{path}.size", positive=True),
            pose=self.pose(d["pose"], f"{path}.pose"),
            kind=self.string(d.get("kind", "obstacle"), f"{path}.kind", OBSTACLE_KINDS),
        )

    def carried(self, v: Any, path: str, i: int) -> CarriedBox:
        d = self.obj(v, path, ["size", "mass", "pick_pose", "place_pose"], ["name", "symmetric_half_turn"])
        sym = d.get("symmetric_half_turn", True)
        if not isinstance(sym, bool):
            raise self.fail(f"{path}.symmetric_half_turn", f"must be true or false, not {_json_type(sym)}")
        box = CarriedBox(
            name=self.string(d.get("name", f"box {i + 1}"), f"{path}.name"),
            size=self.vec3(d["size"], f"{path}.size", positive=True),
            mass=self.number(d["mass"], f"{path}.mass", positive=True),
            pick_pose=self.pose(d["pick_pose"], f"{path}.pick_pose"),
            place_pose=self.pose(d["place_pose"], f"{path}.place_pose"),
            symmetric_half_turn=sym,
        )
        for key, T in (("pick_pose", box.pick_pose), ("place_pose", box.place_pose)):
            if abs(T[2, 2] - 1.0) > RIGID_TOL:
                raise self.fail(f"{path}.{key}", "must keep the box upright (its z axis along world z)")
        return box

    def task_pose(self, v: Any, path: str, n_boxes: int) -> TaskPose:
        d = self.obj(v, path, ["kind", "box", "frames"], ["name"])
        kind = self.string(d["kind"], f"{path}.kind", POSE_KINDS)
        b = d["box"]
        if isinstance(b, bool) or not isinstance(b, int):
            raise self.fail(f"{path}.box", f"must be a box index (integer), not {_json_type(b)}")
        if not 0 <= b < n_boxes:
            raise self.fail(
                f"{path}.box", f"is {b}, but there are {n_boxes} boxes (indices 0..{n_boxes - 1})"
            )
        frames = d["frames"]
        if not isinstance(frames, list) or not 1 <= len(frames) <= 2:
            raise self.fail(f"{path}.frames", "must be a list of 1 or 2 TCP poses")
        return TaskPose(
            name=self.string(d.get("name", f"{kind} {b + 1}"), f"{path}.name"),
            kind=kind,
            box=b,
            frames=tuple(self.pose(f, f"{path}.frames[{i}]") for i, f in enumerate(frames)),
        )

    def consistency(self, scene: Scene) -> None:
        """The task order, and every task frame gripping its box as the conventions say."""
        if len(scene.poses) != 2 * len(scene.boxes):
            raise self.fail(
                "poses",
                f"has {len(scene.poses)} task poses; {len(scene.boxes)} boxes need {2 * len(scene.boxes)}",
            )
        for j, pose in enumerate(scene.poses):
            kind, box = POSE_KINDS[j % 2], j // 2
            if pose.kind != kind:
                raise self.fail(
                    f"poses[{j}].kind",
                    f"is {pose.kind!r}; the task order pick, place, pick, ... needs {kind!r}",
                )
            if pose.box != box:
                raise self.fail(
                    f"poses[{j}].box", f"is {pose.box}; the task order {kind} {box + 1} needs box index {box}"
                )
            b = scene.boxes[box]
            expected = tcp_frames(
                b.pick_pose if kind == "pick" else b.place_pose,
                b.size,
                scene.clearance,
                b.symmetric_half_turn,
            )
            if len(pose.frames) != len(expected):
                what = (
                    "symmetric under a half turn"
                    if b.symmetric_half_turn
                    else "not symmetric under a half turn"
                )
                raise self.fail(
                    f"poses[{j}].frames",
                    f"has {len(pose.frames)} frames; box {box + 1} is {what} and needs {len(expected)}",
                )
            for i, F in enumerate(pose.frames):
                if not any(_close(F, E) for E in expected):
                    raise self.fail(
                        f"poses[{j}].frames[{i}]",
                        f"does not grip box {box + 1} at its {kind} pose: the TCP must be {scene.clearance:g} m above "
                        "the centre of the box's top face, z axis pointing down, x axis along the box's x axis",
                    )
            if len(pose.frames) == 2 and _close(pose.frames[0], pose.frames[1]):
                raise self.fail(
                    f"poses[{j}].frames",
                    "holds the same frame twice; the second is the half turn of the first",
                )


def _close(A: np.ndarray, B: np.ndarray) -> bool:
    return bool(
        np.abs(A[:3, :3] - B[:3, :3]).max() < RIGID_TOL and np.abs(A[:3, 3] - B[:3, 3]).max() < FRAME_TOL
    )


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _json_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int | float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, Mapping):
        return "an object"
    return type(v).__name__

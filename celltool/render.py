"""Offscreen pictures of scenes and motions (MuJoCo, EGL).

The cell is drawn in the spirit of the paper's Figure 2, from an oblique camera that frames the whole cell:
floor (blue-grey), conveyor (white), pallet (light brown), obstacles (black), the box waiting on the conveyor
and the boxes on the pallet (dark brown; the pallet targets not yet filled are translucent), the task frames
as small axes (x red, y green, z blue) and, when given, the robot (exported with
:func:`celltool.robot.export.to_mjcf`). Motions are frame sequences written as GIFs; during a carried segment
the box is drawn hanging below the TCP.

MuJoCo is imported lazily; ``MUJOCO_GL`` defaults to ``egl`` (headless rendering, no display needed).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import UsageError
from celltool.scene import Scene

#: RGBA colours of the cell (Figure 2 of the paper: white conveyor, light brown pallet, black obstacles,
#: dark brown boxes).
COLOURS: dict[str, tuple[float, float, float, float]] = {
    "floor": (0.55, 0.62, 0.70, 1.0),
    "conveyor": (0.94, 0.94, 0.94, 1.0),
    "pallet": (0.82, 0.66, 0.44, 1.0),
    "obstacle": (0.08, 0.08, 0.08, 1.0),
    "box": (0.40, 0.22, 0.08, 1.0),
    "target": (0.40, 0.22, 0.08, 0.35),
    "base": (0.45, 0.45, 0.50, 1.0),
    "x": (0.90, 0.10, 0.10, 1.0),
    "y": (0.10, 0.75, 0.10, 1.0),
    "z": (0.15, 0.25, 0.95, 1.0),
}
AXIS_LENGTH = 0.10  #: [m] length of the drawn task frame axes
AXIS_RADIUS = 0.008  #: [m]
HIDDEN_GROUP = 5  #: MuJoCo geom group not drawn (default visibility of group 5 is off)
FOVY = 45.0  #: [deg] vertical field of view of the free camera


@dataclass(frozen=True)
class CameraView:
    """A free camera looking at ``lookat``.

    Attributes:
        lookat: (3,) world point the camera looks at [m].
        distance: [m] from the camera to ``lookat``.
        azimuth: [deg] direction of view in the xy plane, counter-clockwise from world x.
        elevation: [deg] negative looks down.
    """

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float = -35.0


def auto_camera(scene: Scene, *, azimuth: float | None = None, elevation: float = -35.0) -> CameraView:
    """An oblique view that frames the robot base, conveyor, pallet, obstacles and task poses.

    By default the camera looks from behind the robot towards the middle of the task poses (between conveyor
    and pallet, where the obstacles of a complex scene stand), turned by 25 degrees, so the robot stands in
    the foreground of the cell.

    Args:
        scene: the scene.
        azimuth: [deg] override the direction of view.
        elevation: [deg] negative looks down.
    """
    pts = [np.zeros(3), np.array([0.0, 0.0, 1.0])]
    for o in scene.obstacles:
        if o.kind == "floor":
            continue
        T = np.asarray(o.pose)
        corners = (
            np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * o.half_extents
        )
        pts.extend(corners @ T[:3, :3].T + T[:3, 3])
    pts.extend(p.position for p in scene.poses)
    P = np.array(pts)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(P - centre, axis=1).max())
    if azimuth is None:
        anchors = [p.position[:2] for p in scene.poses]
        mean = np.mean([a / max(float(np.linalg.norm(a)), 1e-9) for a in anchors], axis=0)
        azimuth = math.degrees(math.atan2(mean[1], mean[0])) + 25.0 if np.linalg.norm(mean) > 1e-3 else 135.0
    distance = 0.9 * radius / math.sin(math.radians(0.5 * FOVY))
    return CameraView(
        lookat=(float(centre[0]), float(centre[1]), float(centre[2])),
        distance=distance,
        azimuth=float(azimuth),
        elevation=float(elevation),
    )


# --------------------------------------------------------------------------------------------------------------
# MJCF


def _f(v: Sequence[float] | np.ndarray) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def _rgba(name: str) -> str:
    return _f(COLOURS[name])


def _box_geom(name: str, size: Sequence[float], pose: np.ndarray, colour: str, group: int = 0) -> str:
    T = np.asarray(pose, dtype=float)
    xy = np.concatenate([T[:3, 0], T[:3, 1]])
    half = 0.5 * np.asarray(size, dtype=float)
    return (
        f'<geom name="{name}" type="box" size="{_f(half)}" pos="{_f(T[:3, 3])}" xyaxes="{_f(xy)}" '
        f'rgba="{_rgba(colour)}" group="{group}" contype="0" conaffinity="0"/>'
    )


def _frame_geoms(name: str, frame: np.ndarray) -> list[str]:
    T = np.asarray(frame, dtype=float)
    p = T[:3, 3]
    out = []
    for k, axis in enumerate("xyz"):
        q = p + AXIS_LENGTH * T[:3, k]
        out.append(
            f'<geom name="{name} {axis}" type="capsule" fromto="{_f(p)} {_f(q)}" size="{AXIS_RADIUS:.6g}" '
            f'rgba="{_rgba(axis)}" contype="0" conaffinity="0"/>'
        )
    return out


def _geom_name(text: str) -> str:
    """``text`` escaped for an XML attribute value."""
    from xml.sax.saxutils import escape

    return escape(text, {'"': "&quot;"})


def scene_worldbody(
    scene: Scene, *, robot: bool = False, show_frames: bool = True, motion: bool = False
) -> str:
    """The cell as MJCF worldbody elements (geoms and, for motions, mocap bodies of the carried boxes).

    Geom names: ``obstacle:<name>``, ``conveyor box:<i>`` (box i waiting on the conveyor), ``pallet box:<i>``
    (box i on the pallet), ``target:<i>`` (its translucent target), ``frame:<pose index>:<pose name> x|y|z``,
    ``carried box:<i>`` (in the mocap body ``carried:<i>``, only with ``motion``).

    Args:
        scene: the scene.
        robot: a robot is drawn as well (then no base marker is drawn).
        show_frames: draw the task frames.
        motion: add the geoms that :func:`render_motion` shows and hides per frame.
    """
    lines = [
        '<light name="sun" directional="true" castshadow="false" pos="0 0 4" dir="0.3 0.2 -1" '
        'diffuse="0.45 0.45 0.45" specular="0 0 0"/>'
    ]
    for o in scene.obstacles:
        colour = o.kind if o.kind in COLOURS else "obstacle"
        lines.append(_box_geom(_geom_name(f"obstacle:{o.name}"), o.size, o.pose, colour))
    for i, b in enumerate(scene.boxes):
        # the first box waits on the conveyor; with motion every box has its conveyor and pallet geom
        if motion or i == 0:
            lines.append(
                _box_geom(f"conveyor box:{i}", b.size, b.pick_pose, "box", 0 if i == 0 else HIDDEN_GROUP)
            )
        if motion:
            lines.append(_box_geom(f"pallet box:{i}", b.size, b.place_pose, "box", HIDDEN_GROUP))
        lines.append(_box_geom(f"target:{i}", b.size, b.place_pose, "target"))
    if show_frames:
        for j, p in enumerate(scene.poses):
            lines += _frame_geoms(_geom_name(f"frame:{j}:{p.name}"), p.frames[0])
    if not robot:
        lines.append(
            f'<geom name="robot base" type="cylinder" size="0.09 0.06" pos="0 0 0.06" rgba="{_rgba("base")}" '
            'contype="0" conaffinity="0"/>'
        )
    if motion:
        for i, b in enumerate(scene.boxes):
            half = 0.5 * np.asarray(b.size)
            lines.append(
                f'<body name="carried:{i}" mocap="true" pos="0 0 -10">'
                f'<geom name="carried box:{i}" type="box" size="{_f(half)}" rgba="{_rgba("box")}" '
                f'group="{HIDDEN_GROUP}" contype="0" conaffinity="0"/></body>'
            )
    return "\n".join(lines)


#: MJCF assets of the picture: a light gradient sky behind the cell.
SKY_ASSETS = '<texture name="celltool sky" type="skybox" builtin="gradient" rgb1="0.80 0.88 0.97" rgb2="0.58 0.70 0.88" width="64" height="64"/>'


def scene_mjcf(scene: Scene, robot: Any = None, *, show_frames: bool = True, motion: bool = False) -> str:
    """A complete MJCF model of the cell, with the robot when given.

    Args:
        scene: the scene.
        robot: a :class:`celltool.robot.model.RobotModel`, or None.
        show_frames: draw the task frames as small axes.
        motion: add the per-frame geoms of :func:`render_motion` (see :func:`scene_worldbody`).

    Returns:
        MJCF XML text.
    """
    world = scene_worldbody(scene, robot=robot is not None, show_frames=show_frames, motion=motion)
    if robot is not None:
        from celltool.robot.export import to_mjcf

        return to_mjcf(robot, worldbody_extra=world, assets_extra=SKY_ASSETS, name=scene.name or "celltool")
    return (
        f'<mujoco model="{_geom_name(scene.name)}">\n'
        '<visual><global offwidth="640" offheight="480"/></visual>\n'
        f"<asset>{SKY_ASSETS}</asset>\n"
        "<worldbody>\n" + world + "\n</worldbody>\n</mujoco>\n"
    )


# --------------------------------------------------------------------------------------------------------------
# rendering


def _mujoco() -> Any:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    return mujoco


class _Stage:
    """A loaded MuJoCo model of a scene with one offscreen renderer (close it when done)."""

    def __init__(
        self, scene: Scene, robot: Any, width: int, height: int, *, motion: bool, show_frames: bool
    ) -> None:
        if not (16 <= int(width) <= 4096 and 16 <= int(height) <= 4096):
            raise UsageError(f"picture size {width}x{height} is out of range (16..4096 pixels per side)")
        mj = _mujoco()
        self.mj = mj
        self.model = mj.MjModel.from_xml_string(
            scene_mjcf(scene, robot, show_frames=show_frames, motion=motion)
        )
        m = self.model
        m.vis.global_.offwidth = max(int(width), int(m.vis.global_.offwidth))
        m.vis.global_.offheight = max(int(height), int(m.vis.global_.offheight))
        m.vis.headlight.ambient[:] = 0.45
        m.vis.headlight.diffuse[:] = 0.35
        m.vis.headlight.specular[:] = 0.0
        m.vis.map.znear = 0.01
        m.vis.map.zfar = 50.0
        self.data = mj.MjData(m)
        self.qpos_index = self._qpos_index(robot)
        self.renderer = mj.Renderer(m, int(height), int(width))
        self.option = mj.MjvOption()

    def _qpos_index(self, robot: Any) -> np.ndarray:
        if robot is None:
            return np.zeros(0, dtype=int)
        names = list(robot.model.names)[1 : robot.nq + 1]
        idx = []
        for name in names:
            j = self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise RuntimeError(f"the robot's MJCF has no joint named {name!r}")
            idx.append(int(self.model.jnt_qposadr[j]))
        return np.array(idx, dtype=int)

    def geom(self, name: str) -> int:
        return int(self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_GEOM, name))

    def set_q(self, q: Any) -> None:
        if self.qpos_index.size:
            q = np.asarray(q, dtype=float).reshape(-1)
            if q.shape != self.qpos_index.shape:
                raise UsageError(
                    f"joint values have {q.size} entries; the robot has {self.qpos_index.size} joints"
                )
            self.data.qpos[self.qpos_index] = q

    def render(self, camera: CameraView) -> np.ndarray:
        mj = self.mj
        mj.mj_kinematics(self.model, self.data)
        cam = mj.MjvCamera()
        cam.type = mj.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = camera.lookat
        cam.distance = camera.distance
        cam.azimuth = camera.azimuth
        cam.elevation = camera.elevation
        self.renderer.update_scene(self.data, camera=cam, scene_option=self.option)
        return np.array(self.renderer.render(), dtype=np.uint8)

    def close(self) -> None:
        self.renderer.close()


def render_scene(
    scene: Scene,
    robot: Any = None,
    q: Any = None,
    *,
    width: int = 640,
    height: int = 480,
    camera: CameraView | None = None,
    show_frames: bool = True,
) -> np.ndarray:
    """A picture of the cell.

    Args:
        scene: the scene.
        robot: a :class:`celltool.robot.model.RobotModel` to draw at the base, or None.
        q: (nq,) joint angles [rad] of the robot (default zeros).
        width, height: picture size [pixels].
        camera: the view (default :func:`auto_camera`).
        show_frames: draw the task frames.

    Returns:
        (height, width, 3) uint8 RGB image.
    """
    stage = _Stage(scene, robot, width, height, motion=False, show_frames=show_frames)
    try:
        if robot is not None:
            stage.set_q(np.zeros(robot.nq) if q is None else q)
        return stage.render(camera or auto_camera(scene))
    finally:
        stage.close()


def motion_states(
    scene: Scene, carried: Sequence[int | None]
) -> list[tuple[list[int], int | None, int | None]]:
    """Which boxes rest where in each frame of a motion, from the carried box of each frame.

    Frames are in time order. A frame carrying box i has boxes 0..i-1 on the pallet and none on the
    conveyor; a frame carrying nothing after box i was carried has boxes 0..i on the pallet and box i + 1
    (if any) on the conveyor; before anything was carried, box 0 waits on the conveyor.

    Returns:
        Per frame: (indices of boxes on the pallet, box on the conveyor or None, carried box or None).
    """
    n = len(scene.boxes)
    states: list[tuple[list[int], int | None, int | None]] = []
    last: int | None = None
    for c in carried:
        if c is not None:
            c = int(c)
            if not 0 <= c < n:
                raise UsageError(f"carried box index {c} is out of range: the scene has {n} boxes")
            last = c
            states.append((list(range(c)), None, c))
        elif last is None:
            states.append(([], 0, None))
        else:
            states.append((list(range(last + 1)), last + 1 if last + 1 < n else None, None))
    return states


def render_motion(
    scene: Scene,
    robot: Any,
    times: Any,
    qs: Any,
    carried: Sequence[int | None],
    *,
    fps: float = 20.0,
    width: int = 480,
    height: int = 360,
    camera: CameraView | None = None,
    show_frames: bool = True,
) -> list[np.ndarray]:
    """Pictures of a motion through the scene, one every 1/fps seconds.

    Args:
        scene: the scene.
        robot: the :class:`celltool.robot.model.RobotModel` that moves.
        times: (N,) increasing sample times [s].
        qs: (N, nq) joint angles [rad] at those times (linearly interpolated between samples).
        carried: (N,) index of the box carried at each sample, or None (see :func:`motion_states`).
        fps: frames per second of the result.
        width, height: picture size [pixels].
        camera: the view (default :func:`auto_camera`).
        show_frames: draw the task frames.

    Returns:
        A list of (height, width, 3) uint8 RGB frames (at least one).
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    Q = np.asarray(qs, dtype=float)
    if Q.ndim != 2 or Q.shape[0] != t.size or t.size == 0:
        raise UsageError(f"motion samples disagree: {t.size} times, joint array of shape {Q.shape}")
    if len(carried) != t.size:
        raise UsageError(f"motion samples disagree: {t.size} times, {len(carried)} carried entries")
    if np.any(np.diff(t) < 0):
        raise UsageError("motion sample times must not decrease")
    if not fps > 0:
        raise UsageError(f"fps must be positive, not {fps}")
    frame_t = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1) / fps
    Qf = np.stack([np.interp(frame_t, t, Q[:, j]) for j in range(Q.shape[1])], axis=1)
    sample = np.clip(np.searchsorted(t, frame_t, side="right") - 1, 0, t.size - 1)
    states = motion_states(scene, [carried[int(i)] for i in sample])
    tcp = np.asarray(robot.fk(Qf)).reshape(-1, 4, 4)  # (F, 4, 4) batched forward kinematics

    stage = _Stage(scene, robot, width, height, motion=True, show_frames=show_frames)
    try:
        m = stage.model
        n = len(scene.boxes)
        conveyor = [stage.geom(f"conveyor box:{i}") for i in range(n)]
        pallet = [stage.geom(f"pallet box:{i}") for i in range(n)]
        target = [stage.geom(f"target:{i}") for i in range(n)]
        body = [
            int(m.body_mocapid[stage.mj.mj_name2id(m, stage.mj.mjtObj.mjOBJ_BODY, f"carried:{i}")])
            for i in range(n)
        ]
        carried_geom = [stage.geom(f"carried box:{i}") for i in range(n)]
        view = camera or auto_camera(scene)
        frames = []
        for f, (on_pallet, waiting, held) in enumerate(states):
            for i in range(n):
                m.geom_group[conveyor[i]] = 0 if waiting == i else HIDDEN_GROUP
                m.geom_group[pallet[i]] = 0 if i in on_pallet else HIDDEN_GROUP
                m.geom_group[target[i]] = HIDDEN_GROUP if i in on_pallet else 0
                m.geom_group[carried_geom[i]] = 0 if held == i else HIDDEN_GROUP
            if held is not None:
                pose = tcp[f] @ scene.boxes[held].payload.pose_in_tcp
                stage.data.mocap_pos[body[held]] = pose[:3, 3]
                quat = np.zeros(4)
                stage.mj.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3]).reshape(-1))
                stage.data.mocap_quat[body[held]] = quat
            stage.set_q(Qf[f])
            frames.append(stage.render(view))
        return frames
    finally:
        stage.close()


# --------------------------------------------------------------------------------------------------------------
# files


def save_png(img: np.ndarray, path: str | Path) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG."""
    from PIL import Image

    Image.fromarray(np.asarray(img, dtype=np.uint8)).save(Path(path), format="PNG")


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 20.0) -> None:
    """Write (H, W, 3) uint8 RGB frames as a looping GIF shown at ``fps`` frames per second."""
    from PIL import Image

    if not frames:
        raise UsageError("no frames to write")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    duration = max(int(round(1000.0 / float(fps))), 20)  # [ms]; GIF players clamp shorter delays
    images[0].save(
        Path(path), format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0
    )

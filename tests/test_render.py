"""Offscreen pictures: the cell's parts are visible in their colours; robots and carried boxes are drawn."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from celltool_plugins.scenario_palletization import PalletizationScenario

from celltool.errors import UsageError
from celltool.render import (
    COLOURS,
    auto_camera,
    motion_states,
    render_motion,
    render_scene,
    save_gif,
    save_png,
    scene_mjcf,
)
from celltool.scene import Scene

W, H = 160, 120


def _scene(kind: str = "complex", seed: int = 3, boxes: int = 3) -> Scene:
    return PalletizationScenario().generate(PalletizationScenario.Options(kind=kind, boxes=boxes), seed)


def colour_classes(img: np.ndarray) -> dict[str, int]:
    """Pixel counts of the cell's colours, robust to shading: chromaticity plus a brightness range."""
    x = img.astype(float) / 255.0
    mean = x.mean(axis=-1)
    chroma = x / np.maximum(x.sum(axis=-1), 1e-6)[..., None]

    def near(name: str, tol: float) -> np.ndarray:
        c = np.array(COLOURS[name][:3])
        return np.linalg.norm(chroma - c / c.sum(), axis=-1) < tol

    neutral = np.linalg.norm(chroma - 1.0 / 3.0, axis=-1) < 0.012
    return {
        "obstacle": int((neutral & (mean < 0.15)).sum()),
        "conveyor": int((neutral & (mean > 0.45)).sum()),
        "pallet": int((near("pallet", 0.02) & (mean > 0.3)).sum()),
        "box": int(near("box", 0.04).sum()),
        "floor": int(near("floor", 0.01).sum()),
    }


@pytest.fixture(scope="module")
def complex_scene() -> Scene:
    return _scene()


@pytest.fixture(scope="module")
def complex_picture(complex_scene: Scene) -> np.ndarray:
    return render_scene(complex_scene, width=W, height=H)


def test_picture_is_not_blank_and_shows_every_part(complex_picture: np.ndarray):
    img = complex_picture
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    assert img.std() > 20
    counts = colour_classes(img)
    n = W * H
    assert counts["floor"] > 0.2 * n
    assert counts["conveyor"] > 0.01 * n
    assert counts["pallet"] > 0.005 * n
    assert counts["obstacle"] > 0.005 * n
    assert counts["box"] > 0.001 * n


def test_obstacle_pixels_come_from_the_obstacles(complex_scene: Scene, complex_picture: np.ndarray):
    d = complex_scene.to_dict()
    d["obstacles"] = [o for o in d["obstacles"] if o["kind"] != "obstacle"]
    without = colour_classes(render_scene(Scene.from_dict(d), width=W, height=H))
    assert colour_classes(complex_picture)["obstacle"] > 100
    assert without["obstacle"] < 5
    assert without["conveyor"] > 0 and without["pallet"] > 0
    simple = colour_classes(render_scene(_scene("simple", 8), width=W, height=H))
    assert simple["obstacle"] < 5 and simple["conveyor"] > 0.01 * W * H


def test_same_scene_same_picture(complex_scene: Scene, complex_picture: np.ndarray):
    assert np.array_equal(render_scene(complex_scene, width=W, height=H), complex_picture)


def test_mjcf_has_one_geom_per_part(complex_scene: Scene):
    root = ET.fromstring(scene_mjcf(complex_scene))
    names = [g.get("name") for g in root.iter("geom")]
    for o in complex_scene.obstacles:
        assert f"obstacle:{o.name}" in names
    assert "conveyor box:0" in names
    assert sum(n.startswith("target:") for n in names) == len(complex_scene.boxes)
    assert sum(n.startswith("frame:") for n in names) == 3 * complex_scene.n_poses
    conveyor = next(g for g in root.iter("geom") if g.get("name") == "obstacle:conveyor")
    size = [float(v) for v in conveyor.get("size").split()]
    assert np.allclose(size, 0.5 * np.array(complex_scene.obstacles[1].size), rtol=1e-5)
    motion = ET.fromstring(scene_mjcf(complex_scene, motion=True))
    bodies = [b.get("name") for b in motion.iter("body") if b.get("mocap") == "true"]
    assert bodies == [f"carried:{i}" for i in range(len(complex_scene.boxes))]


def test_any_names_render(complex_scene: Scene, robot):
    d = complex_scene.to_dict()
    d["name"] = 'cell "A" & <B>'
    d["obstacles"][3]["name"] = 'pillar "1" & <x>'
    for p in d["poses"]:
        p["name"] = "same"  # pose names need not be unique
    scene = Scene.from_dict(d)
    assert render_scene(scene, width=32, height=24).shape == (24, 32, 3)
    assert render_scene(scene, robot, width=32, height=24).shape == (24, 32, 3)


def test_auto_camera_frames_the_cell(complex_scene: Scene):
    cam = auto_camera(complex_scene)
    assert -90 < cam.elevation < 0
    lookat = np.array(cam.lookat)
    for p in complex_scene.poses:
        assert np.linalg.norm(p.position - lookat) < cam.distance
    assert auto_camera(complex_scene, azimuth=10.0).azimuth == 10.0


def test_save_png_round_trip(tmp_path: Path, complex_picture: np.ndarray):
    from PIL import Image

    p = tmp_path / "scene.png"
    save_png(complex_picture, p)
    with Image.open(p) as im:
        assert im.format == "PNG" and im.size == (W, H)
        assert np.array_equal(np.asarray(im.convert("RGB")), complex_picture)


def test_picture_size_is_checked(complex_scene: Scene):
    with pytest.raises(UsageError, match="picture size"):
        render_scene(complex_scene, width=4, height=H)


def test_motion_states_follow_the_task():
    scene = _scene(boxes=3)
    states = motion_states(scene, [None, 0, 0, None, 1, None, 2, 2])
    assert states[0] == ([], 0, None)
    assert states[1] == ([], None, 0)
    assert states[3] == ([0], 1, None)
    assert states[4] == ([0], None, 1)
    assert states[5] == ([0, 1], 2, None)
    assert states[7] == ([0, 1], None, 2)
    assert motion_states(scene, [2, None])[1] == ([0, 1, 2], None, None)
    with pytest.raises(UsageError, match="out of range"):
        motion_states(scene, [3])


@pytest.fixture(scope="module")
def robot():
    from celltool.robot import resolve_robot

    return resolve_robot()


def test_robot_is_drawn(complex_scene: Scene, robot, complex_picture: np.ndarray):
    q = np.zeros(robot.nq)
    q[1] = -0.6
    with_robot = render_scene(complex_scene, robot, q, width=W, height=H)
    changed = np.abs(with_robot.astype(int) - complex_picture.astype(int)).sum(-1) > 30
    assert changed.sum() > 0.005 * W * H  # the arm covers about 1 % of a 160x120 picture
    q2 = q.copy()
    q2[0] += 1.5
    moved = render_scene(complex_scene, robot, q2, width=W, height=H)
    assert (np.abs(moved.astype(int) - with_robot.astype(int)).sum(-1) > 30).sum() > 0.005 * W * H
    with pytest.raises(UsageError, match="joint values have 2 entries"):
        render_scene(complex_scene, robot, [0.0, 1.0], width=W, height=H)


def _box_centroid(img: np.ndarray) -> np.ndarray:
    x = img.astype(float) / 255.0
    chroma = x / np.maximum(x.sum(-1), 1e-6)[..., None]
    c = np.array(COLOURS["box"][:3])
    mask = np.linalg.norm(chroma - c / c.sum(), axis=-1) < 0.04
    mask &= x.mean(-1) < 0.35  # solid boxes, not the translucent targets
    ys, xs = np.nonzero(mask)
    assert xs.size > 5, "no box pixels"
    return np.array([xs.mean(), ys.mean()])


def test_motion_frames_and_carried_box(tmp_path: Path, complex_scene: Scene, robot):
    q = np.zeros(robot.nq)
    q[1], q[2] = -0.8, 0.6  # the arm raised above the cell
    times = np.array([0.0, 0.5, 1.0])
    qs = np.stack([q, q, q + np.r_[0.2, np.zeros(robot.nq - 1)]])
    frames = render_motion(complex_scene, robot, times, qs, [0, 0, 0], fps=4, width=W, height=H)
    assert len(frames) == 5 and all(f.shape == (H, W, 3) for f in frames)
    idle = render_motion(complex_scene, robot, times, qs, [None, None, None], fps=4, width=W, height=H)
    # carrying box 1, the conveyor is empty and the box hangs at the tool; idle, it waits on the conveyor
    assert np.linalg.norm(_box_centroid(frames[0]) - _box_centroid(idle[0])) > 5
    assert not np.array_equal(frames[0], frames[-1])  # the robot turned
    p = tmp_path / "motion.gif"
    save_gif(frames, p, fps=4)
    from PIL import Image

    with Image.open(p) as im:
        assert im.format == "GIF" and 2 <= im.n_frames <= 5  # Pillow merges identical frames...
        total = 0
        for k in range(im.n_frames):
            im.seek(k)
            total += im.info["duration"]
        assert total == 5 * 250  # ...keeping the playing time: 5 frames of 250 ms


def test_motion_input_is_checked(complex_scene: Scene, robot):
    q = np.zeros((2, robot.nq))
    with pytest.raises(UsageError, match="2 times, 1 carried"):
        render_motion(complex_scene, robot, [0.0, 1.0], q, [None], width=W, height=H)
    with pytest.raises(UsageError, match="must not decrease"):
        render_motion(complex_scene, robot, [1.0, 0.0], q, [None, None], width=W, height=H)
    with pytest.raises(UsageError, match="no frames"):
        save_gif([], "x.gif")

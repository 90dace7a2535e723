"""Scenes: JSON round trip, byte-stable files, validation errors, per-segment payloads and obstacles."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from celltool_plugins.scenario_palletization import PalletizationScenario

from celltool.errors import OptionsError, SceneError, UnknownComponentError, UsageError
from celltool.geometry import Box, pose_from_xyz_rpy
from celltool.scenarios import build_population, load_population, resolve_scene
from celltool.scene import (
    CarriedBox,
    Scene,
    boxes_overlap,
    build_task_poses,
    horizontal_distance_to_axis,
    points_in_box,
    tcp_frames,
)


def _scene(kind: str = "complex", seed: int = 3, boxes: int | None = 3) -> Scene:
    return PalletizationScenario().generate(PalletizationScenario.Options(kind=kind, boxes=boxes), seed)


def _hand_scene() -> Scene:
    """Two boxes, a floor, a conveyor and a pallet at known places."""
    floor = Box("floor", (4.0, 4.0, 0.05), pose_from_xyz_rpy((0, 0, -0.025)), "floor")
    conveyor = Box("conveyor", (1.0, 0.5, 0.4), pose_from_xyz_rpy((0.6, 0.0, 0.2)), "conveyor")
    pallet = Box("pallet", (0.8, 0.6, 0.15), pose_from_xyz_rpy((0.0, 0.7, 0.075)), "pallet")
    b1 = CarriedBox(
        size=(0.3, 0.2, 0.1),
        mass=2.0,
        pick_pose=pose_from_xyz_rpy((0.6, 0.0, 0.45)),
        place_pose=pose_from_xyz_rpy((-0.2, 0.7, 0.2), (0, 0, math.pi / 2)),
        name="box 1",
    )
    b2 = CarriedBox(
        size=(0.2, 0.2, 0.2),
        mass=3.0,
        pick_pose=pose_from_xyz_rpy((0.6, 0.0, 0.5)),
        place_pose=pose_from_xyz_rpy((0.2, 0.7, 0.25)),
        symmetric_half_turn=False,
        name="box 2",
    )
    boxes = [b1, b2]
    return Scene(
        name="hand",
        kind="custom",
        obstacles=[floor, conveyor, pallet],
        boxes=boxes,
        poses=build_task_poses(boxes, 0.02),
        clearance=0.02,
    )


# ---------------------------------------------------------------------------------------------------- conventions


def test_tcp_frames_grip_the_box_from_above():
    B = pose_from_xyz_rpy((0.5, 0.2, 0.3), (0, 0, 0.7))
    frames = tcp_frames(B, (0.3, 0.2, 0.1), 0.02, symmetric=True)
    assert len(frames) == 2
    for F in frames:
        assert np.allclose(F[:3, 2], [0, 0, -1], atol=1e-12)  # gripper pointing down
        assert np.allclose(
            F[:3, 3], [0.5, 0.2, 0.3 + 0.05 + 0.02], atol=1e-12
        )  # clearance above the top face
        assert np.allclose(F[:3, :3].T @ F[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(F[:3, :3]) == pytest.approx(1.0)
    assert np.allclose(frames[0][:3, 0], B[:3, 0])  # x along the box's x
    assert np.allclose(frames[1][:3, 0], -B[:3, 0])  # the half turn
    # the TCP rotation is Rz(yaw) Rx(pi)
    Rx = np.diag([1.0, -1.0, -1.0])
    assert np.allclose(frames[0][:3, :3], B[:3, :3] @ Rx, atol=1e-12)
    assert len(tcp_frames(B, (0.3, 0.2, 0.1), 0.02, symmetric=False)) == 1


def test_carried_box_hangs_clearance_above_its_resting_place():
    scene = _hand_scene()
    b = scene.boxes[0]
    for pose, rest in ((scene.poses[0], b.pick_pose), (scene.poses[1], b.place_pose)):
        for F in pose.frames:
            carried = b.carried_at(F)
            assert np.allclose(carried.pose[:3, 3], rest[:3, 3] + [0, 0, 0.02], atol=1e-12)
            # same volume: the box axes map onto each other up to sign
            assert np.allclose(np.abs(carried.pose[:3, :3].T @ rest[:3, :3]), np.eye(3), atol=1e-12)


def test_task_order_payloads_and_segment_obstacles():
    scene = _hand_scene()
    assert scene.n_poses == 4 and scene.n_segments == 3
    assert [p.name for p in scene.poses] == ["pick 1", "place 1", "pick 2", "place 2"]
    assert [len(p.frames) for p in scene.poses] == [2, 2, 1, 1]
    p0, p1, p2 = (scene.payload(k) for k in range(3))
    assert p0 is not None and p0.mass == 2.0 and p0.size == (0.3, 0.2, 0.1)
    assert p1 is None
    assert p2 is not None and p2.mass == 3.0
    names = [[o.name for o in scene.segment_obstacles(k)] for k in range(3)]
    static = ["floor", "conveyor", "pallet"]
    assert names[0] == static  # box 1 is carried, nothing on the pallet or conveyor
    assert names[1] == [*static, "box 1 on pallet", "box 2 on conveyor"]
    assert names[2] == [*static, "box 1 on pallet"]  # box 2 is carried
    waiting = scene.segment_obstacles(1)[-1]
    assert np.allclose(waiting.pose, scene.boxes[1].pick_pose) and waiting.kind == "box"
    with pytest.raises(IndexError):
        scene.payload(3)


def test_generated_scene_segments_follow_the_task():
    scene = _scene(boxes=4)
    n_static = len(scene.obstacles)
    for k in range(scene.n_segments):
        i = k // 2
        if k % 2 == 0:
            assert scene.payload(k).mass == scene.boxes[i].mass
            assert len(scene.segment_obstacles(k)) == n_static + i
        else:
            assert scene.payload(k) is None
            assert len(scene.segment_obstacles(k)) == n_static + (i + 1) + 1


# ---------------------------------------------------------------------------------------------------- JSON


def test_round_trip_and_byte_stable_files(tmp_path: Path):
    scene = _scene()
    again = Scene.from_dict(json.loads(scene.to_json()))
    assert again == scene and again.key == scene.key
    assert again.to_json() == scene.to_json()
    assert scene.to_json().endswith("}\n")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    scene.save(a)
    Scene.load(a).save(b)
    assert a.read_bytes() == b.read_bytes()
    for p, q in zip(Scene.load(a).poses, scene.poses, strict=True):
        assert p.name == q.name and all(np.array_equal(x, y) for x, y in zip(p.frames, q.frames, strict=True))


def test_key_changes_with_content():
    a, b = _scene(seed=3), _scene(seed=4)
    assert len(a.key) == 32 and a.key != b.key
    assert _scene(seed=3).key == a.key


def test_poses_may_be_left_out_and_are_derived():
    d = _scene().to_dict()
    poses = d.pop("poses")
    scene = Scene.from_dict(d)
    assert scene.to_dict()["poses"] == poses


def test_pose_given_as_xyz_rpy():
    d = _hand_scene().to_dict()
    d["obstacles"][1]["pose"] = {"xyz": [0.6, 0.0, 0.2]}
    d["boxes"][0]["place_pose"] = {"xyz": [-0.2, 0.7, 0.2], "rpy": [0, 0, math.pi / 2]}
    scene = Scene.from_dict(d)
    assert scene == _hand_scene()


def _error(d: object, source: str = "scene.json") -> str:
    with pytest.raises(SceneError) as info:
        Scene.from_dict(d, source=source)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{source}: ")
    return msg


def test_bad_json_file(tmp_path: Path):
    p = tmp_path / "scene.json"
    p.write_text('{"format": "celltool-scene", ', encoding="utf-8")
    with pytest.raises(SceneError, match=r"scene\.json: not valid JSON \(line 1"):
        Scene.load(p)
    with pytest.raises(SceneError, match="does not exist"):
        Scene.load(tmp_path / "missing.json")


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda d: d.pop("boxes"), "missing field 'boxes'"),
        (lambda d: d.update(format="other"), "format is 'other'"),
        (lambda d: d.update(version=2), "version is 2"),
        (lambda d: d.update(colour="red"), "colour is not a known field"),
        (lambda d: d.update(kind="medium"), "kind is 'medium'; expected one of simple, complex, custom"),
        (lambda d: d.update(clearance=-0.1), "clearance must not be negative"),
        (lambda d: d.update(seed="7"), "seed must be an integer or null"),
        (lambda d: d["obstacles"][1].pop("size"), r"obstacles\[1\] is missing the field 'size'"),
        (
            lambda d: d["obstacles"][2]["size"].__setitem__(1, 0.0),
            r"obstacles\[2\].size\[1\] must be positive",
        ),
        (lambda d: d["obstacles"][1].update(kind="lamp"), r"obstacles\[1\].kind is 'lamp'"),
        (
            lambda d: d["obstacles"][2].update(name="floor"),
            r"obstacles\[2\].name 'floor' is also the name of obstacles\[0\]",
        ),
        (
            lambda d: d["obstacles"][0]["pose"][0].__setitem__(0, 2.0),
            r"obstacles\[0\].pose is not a rigid transform",
        ),
        (
            lambda d: d["obstacles"][0].update(pose=[[1, 0, 0], [0, 1, 0]]),
            r"obstacles\[0\].pose must be a 4x4 matrix",
        ),
        (lambda d: d["boxes"][1].update(mass=0), r"boxes\[1\].mass must be positive"),
        (lambda d: d["boxes"][0].update(mass=float("nan")), r"boxes\[0\].mass must be finite"),
        (lambda d: d.update(boxes=[]), "boxes must be a non-empty list"),
        (
            lambda d: d["boxes"][0].update(pick_pose=pose_from_xyz_rpy((0.6, 0, 0.45), (0.3, 0, 0)).tolist()),
            r"boxes\[0\].pick_pose must keep the box upright",
        ),
        (
            lambda d: d["poses"][3]["frames"][0][1].__setitem__(0, 0.5),
            r"poses\[3\].frames\[0\] is not a rigid transform",
        ),
        (lambda d: d["poses"][3].update(box=7), r"poses\[3\].box is 7, but there are 2 boxes"),
        (
            lambda d: d["poses"][3].update(box=0),
            r"poses\[3\].box is 0; the task order place 2 needs box index 1",
        ),
        (lambda d: d["poses"][1].update(kind="pick"), r"poses\[1\].kind is 'pick'; the task order"),
        (lambda d: d["poses"].pop(), "poses has 3 task poses; 2 boxes need 4"),
        (lambda d: d["poses"][0]["frames"].pop(), r"poses\[0\].frames has 1 frames; box 1 is symmetric"),
        (lambda d: d["poses"][2].update(frames=[]), r"poses\[2\].frames must be a list of 1 or 2 TCP poses"),
        (
            lambda d: d["poses"][1]["frames"][0][2].__setitem__(3, 0.5),
            r"poses\[1\].frames\[0\] does not grip box 1",
        ),
        (
            lambda d: d["poses"][0]["frames"].__setitem__(1, d["poses"][0]["frames"][0]),
            r"poses\[0\].frames holds the same frame twice",
        ),
    ],
)
def test_malformed_or_inconsistent_scene_gives_one_clear_error(edit, expected):
    d = copy.deepcopy(_hand_scene().to_dict())
    edit(d)
    msg = _error(d)
    assert re.search(expected, msg), msg


def test_non_object_top_level():
    assert "the top level must be a JSON object, not a list" in _error([1, 2])


def test_load_names_the_file(tmp_path: Path):
    d = _hand_scene().to_dict()
    d["poses"][3]["frames"][0][1][0] = 0.5
    p = tmp_path / "cell.json"
    p.write_text(json.dumps(d), encoding="utf-8")
    with pytest.raises(SceneError, match=r"cell\.json: poses\[3\]\.frames\[0\] is not a rigid transform"):
        Scene.load(p)


# ---------------------------------------------------------------------------------------------------- geometry


def test_points_in_box_matches_local_coordinates():
    rng = np.random.default_rng(0)
    box = Box("b", (0.4, 0.2, 0.6), pose_from_xyz_rpy((0.3, -0.2, 0.5), (0.3, -0.5, 1.1)))
    local = rng.uniform(-0.4, 0.4, size=(2000, 3))
    world = local @ box.pose[:3, :3].T + box.pose[:3, 3]
    inside = np.all(np.abs(local) < box.half_extents, axis=1)
    assert 100 < inside.sum() < 1900
    assert np.array_equal(points_in_box(world, box), inside)
    grown = np.all(np.abs(local) < box.half_extents + 0.05, axis=1)
    assert np.array_equal(points_in_box(world, box, margin=0.05), grown)


def test_boxes_overlap_agrees_with_sampling():
    """The separating axis test against dense point sampling of one box inside the other."""
    rng = np.random.default_rng(1)
    grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 13)] * 3, indexing="ij"), -1).reshape(-1, 3)
    agree = 0
    for _ in range(120):
        a = Box(
            "a",
            tuple(rng.uniform(0.1, 0.5, 3)),
            pose_from_xyz_rpy(rng.uniform(-0.3, 0.3, 3), rng.uniform(-3, 3, 3)),
        )
        b = Box(
            "b",
            tuple(rng.uniform(0.1, 0.5, 3)),
            pose_from_xyz_rpy(rng.uniform(-0.3, 0.3, 3), rng.uniform(-3, 3, 3)),
        )
        pts_b = (grid * b.size) @ b.pose[:3, :3].T + b.pose[:3, 3]
        pts_a = (grid * a.size) @ a.pose[:3, :3].T + a.pose[:3, 3]
        sampled = bool(points_in_box(pts_b, a).any() or points_in_box(pts_a, b).any())
        sat = boxes_overlap(a, b)
        if sampled:  # a sampled common point proves the overlap
            assert sat
        agree += sat == sampled
    assert agree >= 110  # sampling misses only thin overlaps


def test_touching_boxes_do_not_overlap():
    a = Box("a", (0.2, 0.2, 0.2), pose_from_xyz_rpy((0, 0, 0.1)))
    b = Box("b", (0.1, 0.1, 0.1), pose_from_xyz_rpy((0, 0, 0.25)))  # stacked on a
    assert not boxes_overlap(a, b)
    assert boxes_overlap(a, b, margin=0.01)
    assert boxes_overlap(a, Box("c", (0.1, 0.1, 0.1), pose_from_xyz_rpy((0, 0, 0.24))))


def test_horizontal_distance_to_axis():
    box = Box("b", (0.2, 0.4, 1.0), pose_from_xyz_rpy((0.5, 0.0, 0.5), (0, 0, math.pi / 2)))
    assert horizontal_distance_to_axis(box) == pytest.approx(0.3)  # the 0.4 m side points at the axis
    assert horizontal_distance_to_axis(Box("c", (1, 1, 1), np.eye(4))) == 0.0


def test_check_reports_problems():
    scene = _hand_scene()
    assert scene.check() == []
    pillar = Box("pillar", (0.1, 0.1, 2.0), pose_from_xyz_rpy((0.6, 0.0, 1.0)), "obstacle")
    bad = Scene("bad", "custom", [*scene.obstacles, pillar], scene.boxes, scene.poses, scene.clearance)
    problems = bad.check()
    assert "the TCP of 'pick 1' lies inside 'pillar'" in problems
    assert any("box 1 carried at 'pick 1' hits 'pillar'" in p for p in problems)
    overlap = [
        scene.boxes[0],
        CarriedBox((0.2, 0.2, 0.2), 1.0, scene.boxes[1].pick_pose, scene.boxes[0].place_pose),
    ]
    both = Scene("both", "custom", scene.obstacles, overlap, build_task_poses(overlap), 0.02)
    assert any("overlap on the pallet" in p for p in both.check())
    assert "problems:" in both.summary()


def test_summary_is_readable():
    text = _scene(boxes=2).summary()
    assert "palletization-complex-3" in text
    for word in (
        "obstacles (",
        "pillar 1",
        "conveyor",
        "pallet",
        "pick 1",
        "place 2",
        "carries box 1",
        "empty",
    ):
        assert word in text
    assert "problems" not in text


# ---------------------------------------------------------------------------------------------------- resolve


def test_resolve_scene_from_file_and_generator(tmp_path: Path, make_pm):
    pm = make_pm(builtins=True)
    generated = resolve_scene("palletization:complex", seed=5, boxes=2, pm=pm)
    assert generated == _scene("complex", 5, 2)
    p = tmp_path / "s.json"
    generated.save(p)
    assert resolve_scene(str(p)) == generated
    assert resolve_scene(str(p), seed=99) == generated  # the seed is the planners' for files


def test_resolve_scene_errors(tmp_path: Path, make_pm):
    pm = make_pm(builtins=True)
    with pytest.raises(UsageError, match="needs a seed"):
        resolve_scene("palletization:simple", pm=pm)
    with pytest.raises(SceneError, match="neither a scene file nor SCENARIO:KIND"):
        resolve_scene("palletization", pm=pm)
    with pytest.raises(SceneError, match="scene file 'cells/missing.json' does not exist"):
        resolve_scene("cells/missing.json", seed=1, pm=pm)
    with pytest.raises(UnknownComponentError, match="nosuch"):
        resolve_scene("nosuch:simple", seed=1, pm=pm)
    with pytest.raises(OptionsError, match="kind"):
        resolve_scene("palletization:medium", seed=1, pm=pm)
    with pytest.raises(OptionsError, match="boxes"):
        resolve_scene("palletization:simple", seed=1, boxes=5, pm=pm)
    p = tmp_path / "s.json"
    _hand_scene().save(p)
    with pytest.raises(UsageError, match="--boxes applies to generated scenes only"):
        resolve_scene(str(p), boxes=2)


# ---------------------------------------------------------------------------------------------------- populations


def test_population_half_simple_half_complex(tmp_path: Path, make_pm):
    pm = make_pm(builtins=True)
    pop = build_population(5, 11, pm=pm)
    kinds = [e["kind"] for e in pop["scenes"]]
    assert kinds == ["simple", "simple", "simple", "complex", "complex"]
    seeds = [e["seed"] for e in pop["scenes"]]
    assert len(set(seeds)) == 5
    for e in pop["scenes"]:  # each scene regenerates alone from its spec and seed
        assert resolve_scene(e["spec"], seed=e["seed"], pm=pm).key == e["key"]
    assert build_population(5, 11, pm=pm) == pop
    assert build_population(5, 12, pm=pm)["scenes"][0]["seed"] != seeds[0]
    p = tmp_path / "pop.json"
    p.write_text(json.dumps(pop), encoding="utf-8")
    scenes = load_population(p, pm=pm)
    assert [s.key for s in scenes] == [e["key"] for e in pop["scenes"]]
    # entries may hold only spec and seed
    slim = dict(pop, scenes=[{"spec": e["spec"], "seed": e["seed"]} for e in pop["scenes"]])
    p.write_text(json.dumps(slim), encoding="utf-8")
    assert [s.key for s in load_population(p, pm=pm)] == [e["key"] for e in pop["scenes"]]


def test_population_errors(tmp_path: Path, make_pm):
    pm = make_pm(builtins=True)
    with pytest.raises(UsageError, match="between 1 and 10000"):
        build_population(0, 1, pm=pm)
    p = tmp_path / "pop.json"
    p.write_text(json.dumps({"format": "celltool-scene-population", "version": 1, "scenes": [{"x": 1}]}))
    with pytest.raises(SceneError, match=r"scenes\[0\] must hold a 'scene'"):
        load_population(p, pm=pm)
    pop = build_population(2, 1, pm=pm)
    pop["scenes"][1]["scene"]["boxes"][0]["mass"] = -1
    p.write_text(json.dumps(pop))
    with pytest.raises(SceneError, match=r"pop\.json: scenes\[1\]\.scene: boxes\[0\]\.mass must be positive"):
        load_population(p, pm=pm)
    p.write_text("{}")
    with pytest.raises(SceneError, match="not a celltool scene population"):
        load_population(p)

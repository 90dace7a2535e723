"""The palletization scenario: determinism and the generator's guarantees over many seeds."""

from __future__ import annotations

import math
import subprocess
import sys

import celltool_plugins.scenario_palletization as pal
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from celltool.api import check_component, parse_options
from celltool.errors import OptionsError
from celltool.geometry import Box
from celltool.scene import Scene, boxes_overlap, horizontal_distance_to_axis, points_in_box

SCENARIO = pal.PalletizationScenario()
SEEDS = st.integers(min_value=0, max_value=2**63 - 1)
PROPERTY = settings(
    max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)


def generate(kind: str, seed: int, boxes: int | None = None, **more: float) -> Scene:
    return SCENARIO.generate(pal.PalletizationOptions(kind=kind, boxes=boxes, **more), seed)


def test_registered_component_fulfils_the_contract(make_pm):
    check_component("scenario", pal.PalletizationScenario)
    pm = make_pm(builtins=True)
    assert pm.get_scenario("palletization") is pal.PalletizationScenario


def test_same_seed_same_bytes_other_seed_other_scene():
    a = generate("complex", 42).to_json()
    assert generate("complex", 42).to_json() == a
    assert generate("complex", 43).to_json() != a
    assert generate("simple", 42).to_json() != a


def test_same_seed_same_bytes_across_processes(tmp_path):
    code = (
        "import sys; from celltool_plugins.scenario_palletization import PalletizationScenario as P;"
        "sys.stdout.write(P().generate(P.Options(kind='complex'), 1234).to_json())"
    )
    out = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, check=True).stdout for _ in range(2)
    ]
    assert out[0] == out[1] == generate("complex", 1234).to_json().encode()


def test_box_count_option_changes_only_the_count():
    scenes = [generate("simple", 7, boxes=n) for n in (1, 2, 3, 4)]
    assert [len(s.boxes) for s in scenes] == [1, 2, 3, 4]
    assert [s.n_poses for s in scenes] == [2, 4, 6, 8]
    # boxes are drawn before the layout: the first box has the same size and mass in every count
    assert len({(s.boxes[0].size, s.boxes[0].mass) for s in scenes}) == 1


def test_options_are_validated():
    for bad in ({"boxes": 0}, {"boxes": 5}, {"kind": "hard"}, {"clearance": -0.01}, {"colour": "red"}):
        with pytest.raises(OptionsError):
            parse_options(pal.PalletizationOptions, bad, component="scenario 'palletization'")


def test_clearance_option_sets_the_tcp_height_above_the_boxes():
    for clearance in (0.0, 0.05):
        scene = generate("simple", 5, clearance=clearance)
        assert scene.clearance == clearance
        for p in scene.poses:
            b = scene.boxes[p.box]
            rest = b.pick_pose if p.kind == "pick" else b.place_pose
            assert p.position[2] - (rest[2, 3] + 0.5 * b.size[2]) == pytest.approx(clearance, abs=1e-12)


def test_box_count_is_drawn_from_one_to_four():
    counts = {len(generate("simple", s).boxes) for s in range(40)}
    assert counts == {1, 2, 3, 4}


def _static(scene: Scene, kind: str) -> list[Box]:
    return [o for o in scene.obstacles if o.kind == kind]


def _check_guarantees(scene: Scene) -> None:
    kinds = [o.kind for o in scene.obstacles]
    assert kinds.count("floor") == kinds.count("conveyor") == kinds.count("pallet") == 1
    assert 1 <= len(scene.boxes) <= pal.MAX_BOXES
    assert scene.n_poses == 2 * len(scene.boxes)
    (floor,) = _static(scene, "floor")
    assert floor.pose[2, 3] + 0.5 * floor.size[2] == pytest.approx(0.0)
    # every TCP pose in the reachable band, gripper pointing down
    for p in scene.poses:
        r = math.hypot(p.position[0], p.position[1])
        assert pal.REACH_BAND[0] - 1e-9 <= r <= pal.REACH_BAND[1] + 1e-9, (p.name, r)
        assert pal.HEIGHT_BAND[0] - 1e-9 <= p.position[2] <= pal.HEIGHT_BAND[1] + 1e-9, (p.name, p.position)
        for F in p.frames:
            assert np.allclose(F[:3, 2], [0, 0, -1])
        assert len(p.frames) == 2
    # poses and carried boxes inside no obstacle of their segments
    for k in range(scene.n_segments):
        obstacles = scene.segment_obstacles(k)
        for j in (k, k + 1):
            pts = np.array([p.position for p in scene.poses[j : j + 1]])
            for o in obstacles:
                assert not points_in_box(pts, o).any(), (scene.poses[j].name, o.name)
        i = scene.carried_box(k)
        if i is not None:
            for j in (k, k + 1):
                for F in scene.poses[j].frames:
                    carried = scene.boxes[i].carried_at(F)
                    for o in obstacles:
                        assert not boxes_overlap(carried, o), (
                            scene.boxes[i].name,
                            scene.poses[j].name,
                            o.name,
                        )
    # boxes on the pallet: no overlap, on top of the pallet or of one earlier box, within the pallet
    (pallet,) = _static(scene, "pallet")
    top = pallet.pose[2, 3] + 0.5 * pallet.size[2]
    placed = [b.box_at("place") for b in scene.boxes]
    for a in range(len(placed)):
        for b in range(a + 1, len(placed)):
            assert not boxes_overlap(placed[a], placed[b])
    for i, b in enumerate(scene.boxes):
        bottom = b.place_pose[2, 3] - 0.5 * b.size[2]
        local = (b.place_pose[:3, 3] - pallet.pose[:3, 3]) @ pallet.pose[:3, :3]
        assert np.all(np.abs(local[:2]) < 0.5 * np.array(pallet.size[:2])), "box centre off the pallet"
        if abs(bottom - top) > 1e-9:
            below = [
                j for j in range(i) if abs(placed[j].pose[2, 3] + 0.5 * placed[j].size[2] - bottom) < 1e-9
            ]
            assert below, f"{b.name} floats above the pallet"
            assert any(np.allclose(placed[j].pose[:2, 3], b.place_pose[:2, 3]) for j in below)
        # picks wait on top of the conveyor
        (conveyor,) = _static(scene, "conveyor")
        assert b.pick_pose[2, 3] - 0.5 * b.size[2] == pytest.approx(
            conveyor.pose[2, 3] + 0.5 * conveyor.size[2]
        )
        assert points_in_box(b.pick_pose[None, :3, 3], conveyor, margin=0.5 * b.size[2] + 1e-9)[0]
        assert pal.BOX_SIDE[0] <= min(b.size[:2]) and max(b.size[:2]) <= pal.BOX_SIDE[1]
        assert pal.BOX_HEIGHT[0] <= b.size[2] <= pal.BOX_HEIGHT[1]
        assert pal.BOX_MASS[0] <= b.mass <= pal.BOX_MASS[1]
    assert not boxes_overlap(conveyor, pallet)
    assert scene.check() == []


@PROPERTY
@given(seed=SEEDS)
def test_simple_scene_guarantees(seed):
    scene = generate("simple", seed)
    _check_guarantees(scene)
    assert sorted(o.kind for o in scene.obstacles) == ["conveyor", "floor", "pallet"]


@PROPERTY
@given(seed=SEEDS, boxes=st.sampled_from([None, 4]))
def test_complex_scene_guarantees(seed, boxes):
    scene = generate("complex", seed, boxes)
    _check_guarantees(scene)
    blockers = _static(scene, "obstacle")
    assert pal.OBSTACLE_COUNT[0] <= len(blockers) <= pal.OBSTACLE_COUNT[1]
    near = [horizontal_distance_to_axis(o) for o in blockers]
    assert all(pal.OBSTACLE_RADIUS[0] - 1e-9 <= d <= pal.OBSTACLE_RADIUS[1] + 1e-9 for d in near)
    # the obstacles stand in the shorter arc from the pick direction to the pallet, the longer arc stays free
    pick = math.atan2(scene.poses[0].position[1], scene.poses[0].position[0])
    (pallet,) = _static(scene, "pallet")
    span = _wrap(math.atan2(pallet.pose[1, 3], pallet.pose[0, 3]) - pick)
    assert math.radians(pal.AZIMUTH_GAP_COMPLEX[0]) - 1e-9 <= abs(span) <= math.pi + 1e-9
    for o in blockers:
        corners = np.array([[sx, sy, 0.0] for sx in (-1, 1) for sy in (-1, 1)]) * o.half_extents
        for c in corners @ o.pose[:3, :3].T + o.pose[:3, 3]:
            rel = _wrap(math.atan2(c[1], c[0]) - pick)
            assert np.sign(rel) == np.sign(span) and abs(rel) < abs(span), (o.name, rel, span)
    # the direct sweep of the arm from the pick direction to the pallet at 0.3-1.0 m meets an obstacle
    sweep = pick + np.linspace(0.0, span, 721)
    radii = np.linspace(0.3, 1.0, 29)
    pts = np.array([[rr * math.cos(a), rr * math.sin(a), 0.5] for a in sweep for rr in radii])
    assert any(points_in_box(pts, o).any() for o in blockers)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("composition", [None, "base-ml-mla-l45-mma-r45-s15-msa-ms-vac"])
def test_default_compositions_reach_every_pose_without_collision(composition):
    """The reach band fits the shipped 6-axis and 5-axis compositions: every pose has a collision-free IK
    solution (with the carried box on pick -> place segments)."""
    from celltool.motion.check import BatchChecker
    from celltool.motion.ik import IKOptions, InverseKinematics
    from celltool.robot import resolve_robot

    robot = resolve_robot(composition=composition)
    ik = InverseKinematics(robot, IKOptions())
    for kind, seed in (("simple", 11), ("complex", 12), ("complex", 13)):
        scene = generate(kind, seed, boxes=2)
        results = ik.solve_many_detailed([list(p.frames) for p in scene.poses], np.random.default_rng(seed))
        for j, (pose, res) in enumerate(zip(scene.poses, results, strict=True)):
            assert len(res.solutions) > 0, (kind, seed, pose.name)
            k = min(j, scene.n_segments - 1)
            checker = BatchChecker(robot, scene.segment_obstacles(k), scene.payload(k))
            assert (~checker.collisions(np.asarray(res.solutions))).any(), (kind, seed, pose.name)

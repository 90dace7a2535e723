"""Robot models built from compositions: kinematics, inertia, limits, spheres, statics, payload."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from celltool.geometry import Payload
from celltool.robot import (
    DEFAULT_COMPOSITION,
    DEFAULT_COMPOSITION_5AXIS,
    DesignSpace,
    ModuleLibrary,
    build_robot,
    resolve_robot,
)

G = 9.81


@pytest.fixture(scope="module")
def lib() -> ModuleLibrary:
    return ModuleLibrary.load()


@pytest.fixture(scope="module")
def robot(lib: ModuleLibrary):
    return build_robot(DEFAULT_COMPOSITION, lib)


def test_model_structure(robot) -> None:
    import pinocchio as pin

    m = robot.model
    assert robot.nq == m.nq == m.nv == 6
    for k in range(1, m.njoints):
        assert m.joints[k].shortname() == "JointModelRZ"
        assert m.parents[k] == k - 1
    assert np.all(np.isinf(robot.q_lower)) and np.all(np.isinf(robot.q_upper))
    assert np.all(robot.q_lower < 0) and np.all(robot.q_upper > 0)
    np.testing.assert_allclose(robot.tau_max, [330, 330, 120, 40, 40, 40])
    np.testing.assert_allclose(robot.v_max, [2.1, 2.1, 2.8, 3.2, 3.2, 3.2])
    assert m.frames[robot.tcp_frame_id].name == "tcp"
    assert m.frames[robot.tcp_frame_id].type == pin.FrameType.OP_FRAME


def test_masses_are_lumped_onto_joints(robot, lib: ModuleLibrary) -> None:
    ids = DEFAULT_COMPOSITION.split("-")
    total = sum(lib[i].mass for i in ids)
    assert sum(i.mass for i in robot.model.inertias) == pytest.approx(total, abs=1e-12)
    # joint 0 (fixed to the world) carries the base and the housing of the first motor
    assert robot.model.inertias[0].mass == pytest.approx(lib["base"].mass + lib["ml"].bodies[0].mass)


def test_numpy_fk_equals_pinocchio(robot) -> None:
    rng = np.random.default_rng(0)
    Q = rng.uniform(-2 * np.pi, 2 * np.pi, (50, robot.nq))
    T = robot.fk(Q)
    assert T.shape == (50, 4, 4)
    for q, Tq in zip(Q, T, strict=True):
        np.testing.assert_allclose(Tq, robot.fk_pinocchio(q), atol=1e-12)
    np.testing.assert_allclose(robot.fk(Q[0]), T[0], atol=1e-15)


def test_tcp_points_out_of_the_tool(robot) -> None:
    # at q = 0 the arm stands straight up: the tool points up (TCP z = world z) at the arm's tip
    T = robot.fk(np.zeros(robot.nq))
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-12)
    # hand sum of the module lengths along the chain: base 0.10, ml 0.20, mla 0.20, l45, mma 0.15,
    # r45, ms 0.10, msa 0.10, ms 0.10, vac 0.12 (TCP at the suction cup)
    assert T[2, 3] == pytest.approx(0.10 + 0.20 + 0.20 + 0.45 + 0.15 + 0.45 + 0.10 + 0.10 + 0.10 + 0.12)


def test_gravity_torque_of_a_stretched_horizontal_arm_equals_hand_computation(lib: ModuleLibrary) -> None:
    r = build_robot("base-mla-l30-r30-vac", lib)
    q = np.array([np.pi / 2])
    T = r.fk(q)
    # the arm lies horizontal along +/- x at the joint axis height
    assert abs(T[2, 3] - (0.10 + 0.10)) < 1e-12 and abs(abs(T[0, 3]) - (0.10 + 0.30 + 0.30 + 0.12)) < 1e-12
    # hand computation: lever arms from the axis of every moving body's centre of mass [m] times mass [kg]
    moments = [
        (7.8 * 0.3, 0.05),  # output arm of the angled motor: 30 % of 7.8 kg at half its 0.10 m arm
        (0.78, 0.10 + 0.15),  # 0.30 m link, 2.6 kg/m, centre at its middle
        (0.66, 0.40 + 0.15),  # 0.30 m reducing link, 2.2 kg/m
        (2.5, 0.70 + 0.05),  # vacuum gripper, centre 0.05 m from its flange
    ]
    hand = G * sum(m * x for m, x in moments)
    tau = r.static_torque(q)
    assert abs(tau[0]) == pytest.approx(hand, rel=1e-9)
    box = Payload(mass=4.0, size=(0.3, 0.2, 0.2))
    hand_box = hand + G * 4.0 * (0.70 + 0.12 + 0.10)  # box centre half its height beyond the TCP
    assert abs(r.static_torque(q, box)[0]) == pytest.approx(hand_box, rel=1e-9)
    assert np.sign(r.static_torque(q, box)[0]) == np.sign(tau[0])
    assert r.static_torque(np.zeros(1))[0] == pytest.approx(0.0, abs=1e-12)  # upright: no lever


def test_static_torque_batched_and_defaults_carry_5kg_stretched(robot, lib: ModuleLibrary) -> None:
    rng = np.random.default_rng(1)
    Q = rng.uniform(-np.pi, np.pi, (20, robot.nq))
    box = Payload(mass=5.0, size=(0.3, 0.3, 0.2))
    tau = robot.static_torque(Q, box)
    assert tau.shape == (20, robot.nq)
    for q, t in zip(Q, tau, strict=True):
        np.testing.assert_allclose(robot.static_torque(q, box), t, atol=1e-9)
    for text in (DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS):
        r = build_robot(text, lib)
        for s in (1.0, -1.0):
            q = np.zeros(r.nq)
            q[1] = s * np.pi / 2
            assert np.all(np.abs(r.static_torque(q, box)) <= r.tau_max)


def test_payload_model_adds_mass_and_is_cached(robot) -> None:
    box = Payload(mass=3.0, size=(0.2, 0.2, 0.1))
    pm = robot.payload_model(box)
    assert pm is robot.payload_model(Payload(mass=3.0, size=(0.2, 0.2, 0.1)))
    assert sum(i.mass for i in pm.inertias) == pytest.approx(sum(i.mass for i in robot.model.inertias) + 3.0)
    jid, T = robot.payload_pose_in_joint(box)
    assert jid == robot.nq
    q = np.random.default_rng(2).uniform(-3, 3, robot.nq)
    world = robot.joint_poses(q[None])[0, jid] @ T
    np.testing.assert_allclose(world, robot.fk(q) @ box.pose_in_tcp, atol=1e-12)


def test_spheres_cover_the_capsules(lib: ModuleLibrary) -> None:
    from celltool.robot.model import _capsule_spheres

    rng = np.random.default_rng(3)
    for m in lib:
        for b in m.bodies:
            for cap in b.capsules:
                a, bb = np.array(cap.a), np.array(cap.b)
                C, R = _capsule_spheres(a, bb, cap.radius)
                # random points of the capsule are inside some sphere
                t = rng.uniform(0, 1, (400, 1))
                d = rng.normal(size=(400, 3))
                d *= (cap.radius * rng.uniform(0, 1, (400, 1)) ** (1 / 3)) / np.linalg.norm(
                    d, axis=1, keepdims=True
                )
                P = a + t * (bb - a) + d
                inside = np.linalg.norm(P[:, None] - C[None], axis=-1) <= R[None] + 1e-12
                assert inside.any(axis=1).all()


def test_sphere_count_and_self_pairs(robot) -> None:
    assert 20 <= len(robot.sphere_radius) <= 60
    assert robot.sphere_center.shape == (len(robot.sphere_radius), 3)
    i, j = robot.self_pairs.T
    assert np.all(np.abs(robot.sphere_joint[i] - robot.sphere_joint[j]) >= 2)
    # no listed pair is in contact at every configuration, so q = 0 (arm upright) is collision-free
    P = robot.sphere_positions(np.zeros((1, robot.nq)))[0]
    d = np.linalg.norm(P[i] - P[j], axis=1)
    assert np.all(d > robot.sphere_radius[i] + robot.sphere_radius[j])
    # the base's spheres contain its foot on the floor, so they reach below z = 0: they are never
    # tested against obstacles (both are static), only against the arm's spheres
    base = robot.sphere_joint == 0
    assert base.any() and np.all(robot.sphere_center[base, 2] > 0)
    # only the gripper's spheres may touch the carried box
    assert robot.sphere_contact.any() and np.all(robot.sphere_joint[robot.sphere_contact] == robot.nq)


def test_collision_model_matches_spheres(robot) -> None:
    import pinocchio as pin

    geom = robot.collision_model
    assert geom.ngeoms == len(robot.sphere_radius)
    assert len(geom.collisionPairs) == len(robot.self_pairs)
    data, gdata = robot.new_data(), geom.createData()
    rng = np.random.default_rng(4)
    Q = rng.uniform(-np.pi, np.pi, (40, robot.nq))
    P = robot.sphere_positions(Q)
    i, j = robot.self_pairs.T
    ours = np.any(
        np.linalg.norm(P[:, i] - P[:, j], axis=-1) < (robot.sphere_radius[i] + robot.sphere_radius[j]), axis=1
    )
    theirs = [pin.computeCollisions(robot.model, data, geom, gdata, q, False) for q in Q]
    assert list(ours) == theirs
    assert any(theirs) and not all(theirs)


def test_pickle_round_trip_and_key(robot, lib: ModuleLibrary, tmp_path: Path) -> None:
    clone = pickle.loads(pickle.dumps(robot))
    assert clone.key == robot.key and clone.nq == robot.nq
    q = np.full(robot.nq, 0.3)
    np.testing.assert_allclose(clone.fk(q), robot.fk(q), atol=0)
    # any change of module data changes the key
    folder = tmp_path / "lib"
    folder.mkdir()
    for f in Path(lib.source).glob("*.json"):
        d = json.loads(f.read_text())
        if d["id"] == "vac":
            d["bodies"][0]["inertial"]["mass"] = 2.6
        (folder / f.name).write_text(json.dumps(d))
    other = resolve_robot(DEFAULT_COMPOSITION, modules=folder)
    assert other.key != robot.key
    assert resolve_robot().key == robot.key


def test_random_compositions_build(lib: ModuleLibrary) -> None:
    space = DesignSpace(lib, min_motors=1)
    for c in space.sample(15, np.random.default_rng(11)):
        r = build_robot(c)
        assert r.nq == c.n_motors
        q = np.random.default_rng(0).uniform(-3, 3, r.nq)
        np.testing.assert_allclose(r.fk(q), r.fk_pinocchio(q), atol=1e-12)


def test_collision_model_with_obstacles_and_payload(robot) -> None:
    import pinocchio as pin

    from celltool.geometry import Box

    # a wall 0.5 m in front of the base: the upright arm is clear, the arm stretched along +x is not
    wall = Box(
        "wall", (0.1, 2.0, 2.0), np.array([[1, 0, 0, 0.6], [0, 1, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1.0]])
    )
    box = Payload(mass=2.0, size=(0.3, 0.3, 0.2))
    geom = robot.collision_model_with([wall], box)
    n_moving = int(np.sum(robot.sphere_joint != 0))
    assert geom.ngeoms == len(robot.sphere_radius) + 2
    assert len(geom.collisionPairs) == len(robot.self_pairs) + n_moving + 1
    data, gdata = robot.new_data(), geom.createData()
    upright = np.zeros(robot.nq)
    assert not pin.computeCollisions(robot.model, data, geom, gdata, upright, False)
    stretched = upright.copy()
    stretched[1] = np.pi / 2 if robot.fk(np.r_[0, np.pi / 2, 0, 0, 0, 0])[0, 3] > 0 else -np.pi / 2
    assert pin.computeCollisions(robot.model, data, geom, gdata, stretched, True)


@pytest.mark.parametrize("text", [DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS])
def test_defaults_reach_the_palletization_band_gripper_down(lib: ModuleLibrary, text: str) -> None:
    from scipy.optimize import least_squares

    r = build_robot(text, lib)
    rng = np.random.default_rng(0)
    failures = []
    for radius in np.linspace(0.45, 0.85, 5):
        for height in np.linspace(0.15, 0.9, 5):
            angle = rng.uniform(-np.pi, np.pi)
            target = np.array([radius * np.cos(angle), radius * np.sin(angle), height])

            def residual(q: np.ndarray, target: np.ndarray = target) -> np.ndarray:
                T = r.fk(q)
                return np.concatenate([T[:3, 3] - target, T[:3, 2] - [0.0, 0.0, -1.0]])

            for q0 in rng.uniform(-np.pi, np.pi, (8, r.nq)):  # restarts until one converges
                sol = least_squares(residual, q0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
                if np.max(np.abs(residual(sol.x))) < 1e-6:
                    break
            else:
                failures.append((radius, height))
    assert failures == []

"""The batched numpy checker agrees with pinocchio/coal called one configuration at a time."""

from __future__ import annotations

import pickle

import numpy as np
import pinocchio as pin
import pytest
from motion_fixtures import UR5Robot, carried_box, cluttered_scene

from celltool.geometry import Box, pose_from_xyz_rpy
from celltool.hashing import canonical_json
from celltool.motion.check import BatchChecker, boxes_overlap


@pytest.fixture(scope="module")
def robot() -> UR5Robot:
    return UR5Robot()


def _configurations(n: int, seed: int) -> np.ndarray:
    """Random UR5 configurations, shoulder mostly lifted so that about half are free."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-np.pi, np.pi, (n, 6))
    Q[:, 1] = rng.uniform(-np.pi, 0.0, n)
    Q[:, 2] = rng.uniform(-2.5, 2.5, n)
    return Q


def _far_from_contact(checker: BatchChecker, Q: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    """Rows whose every pair distance (coal) differs from its collision threshold by more than ``eps``."""
    geom = checker.geometry_model()
    gdata = checker.geometry_data()
    model = checker.robot.model
    data = model.createData()
    margins = np.array([gdata.collisionRequests[k].security_margin for k in range(len(geom.collisionPairs))])
    keep = np.ones(len(Q), dtype=bool)
    for i, q in enumerate(Q):
        pin.computeDistances(model, data, geom, gdata, q)
        d = np.array([r.min_distance for r in gdata.distanceResults])
        keep[i] = np.all(np.abs(d - margins) > eps)
    return keep


@pytest.mark.parametrize(("with_payload", "margin"), [(False, 0.0), (True, 0.0), (True, 0.01)])
def test_batched_counts_equal_reference(robot: UR5Robot, with_payload: bool, margin: float) -> None:
    payload = carried_box() if with_payload else None
    checker = BatchChecker(robot, cluttered_scene(), payload, margin=margin)
    Q = _configurations(3000, seed=11)
    Q = Q[_far_from_contact(checker, Q)]
    assert len(Q) > 2900
    batched = checker.collisions(Q)
    reference = checker.reference_collisions(Q)
    assert 0.2 < reference.mean() < 0.95  # a real mix of free and colliding configurations
    np.testing.assert_array_equal(batched, reference)
    np.testing.assert_array_equal(checker.reference_collisions_parallel(Q), reference)


@pytest.mark.parametrize("with_payload", [False, True])
def test_reference_torques_are_pinocchios_rnea_bit_for_bit(robot: UR5Robot, with_payload: bool) -> None:
    """The validator's batched torques (one ``rneaInParallel`` call) equal ``pin.rnea`` per configuration."""
    checker = BatchChecker(robot, cluttered_scene(), carried_box() if with_payload else None)
    rng = np.random.default_rng(4)
    Q = _configurations(700, seed=4)
    Qd = rng.normal(0.0, 1.5, Q.shape)
    Qdd = rng.normal(0.0, 6.0, Q.shape)
    model = checker.payload_model()
    data = model.createData()
    one_by_one = np.array([pin.rnea(model, data, Q[i], Qd[i], Qdd[i]) for i in range(len(Q))])
    np.testing.assert_array_equal(checker.reference_torques(Q, Qd, Qdd), one_by_one)
    np.testing.assert_array_equal(checker.reference_torques(Q[:1], Qd[:1], Qdd[:1]), one_by_one[:1])
    assert checker.reference_torques(Q[:0], Qd[:0], Qdd[:0]).shape == (0, 6)
    if with_payload:  # the box's inertia is in: the torques differ from the bare arm's
        bare = BatchChecker(robot, cluttered_scene()).reference_torques(Q, Qd, Qdd)
        assert np.abs(bare - one_by_one).max() > 0.1


def test_payload_and_margin_add_collisions(robot: UR5Robot) -> None:
    Q = _configurations(2000, seed=5)
    bare = BatchChecker(robot, cluttered_scene()).collisions(Q)
    loaded = BatchChecker(robot, cluttered_scene(), carried_box()).collisions(Q)
    padded = BatchChecker(robot, cluttered_scene(), carried_box(), margin=0.05).collisions(Q)
    assert np.all(loaded >= bare) and loaded.sum() > bare.sum()
    assert np.all(padded >= loaded) and padded.sum() > loaded.sum()


def test_static_pairs_and_holding_body_are_skipped(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, cluttered_scene(), carried_box())
    geom = checker.geometry_model()
    names = [
        (geom.geometryObjects[p.first].name, geom.geometryObjects[p.second].name) for p in geom.collisionPairs
    ]
    base = [k for k in range(len(robot.sphere_joint)) if robot.sphere_joint[k] == 0]
    held = [k for k in range(len(robot.sphere_joint)) if robot.sphere_joint[k] == checker.tcp_joint]
    assert base and held
    for k in base:
        assert not any(a == f"sphere_{k}" and b.startswith("obstacle_") for a, b in names)
    for k in held:
        assert (f"sphere_{k}", "payload") not in names
    # The base sphere overlaps the floor and the flange sphere overlaps the carried box by design, yet
    # free configurations exist.
    assert not checker.collisions(_configurations(500, seed=1)).all()


def test_torque_violations_equal_rnea_loop(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, [], carried_box())
    rng = np.random.default_rng(7)
    Q = _configurations(1500, seed=2)
    Qd = rng.normal(scale=2.0, size=Q.shape)
    Qdd = rng.normal(scale=15.0, size=Q.shape)
    model = robot.payload_model(carried_box())
    data = model.createData()
    tau = np.array([pin.rnea(model, data, Q[i], Qd[i], Qdd[i]) for i in range(len(Q))])
    np.testing.assert_allclose(checker.torques(Q, Qd, Qdd), tau, rtol=0, atol=1e-9)
    expected = np.any(np.abs(tau) > robot.tau_max, axis=1)
    assert 0.05 < expected.mean() < 0.95
    np.testing.assert_array_equal(checker.torque_violations(Q, Qd, Qdd), expected)
    # a batch of one keeps its (1, nq) shape
    np.testing.assert_allclose(checker.torques(Q[:1], Qd[:1], Qdd[:1]), tau[:1], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(checker.torque_violations(Q[3], Qd[3], Qdd[3]), expected[3:4])
    heavier = BatchChecker(robot, [], carried_box().__class__(mass=20.0, size=(0.3, 0.2, 0.2)))
    assert heavier.torque_violations(Q, Qd, Qdd).sum() > expected.sum()


def test_position_limits_and_violations(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, cluttered_scene())
    Q = np.array(
        [[0.0, -1.6, 1.0, 0.0, 0.0, 0.0], [0.0, -1.6, 3.3, 0.0, 0.0, 0.0], [7.0, -1.6, 1.0, 0, 0, 0]]
    )
    np.testing.assert_array_equal(checker.position_violations(Q), [False, True, True])
    Z = np.zeros_like(Q)
    v = checker.violations(Q, Z, Z)
    assert v[1] and v[2]
    assert v[0] == checker.collisions(Q[:1])[0]


def test_boxes_overlap_equals_coal() -> None:
    import coal

    rng = np.random.default_rng(3)
    n = 2000
    RA = np.array([pin.exp3(rng.normal(size=3)) for _ in range(n)])
    RB = np.array([pin.exp3(rng.normal(size=3)) for _ in range(n)])
    pA = rng.uniform(-0.2, 0.2, (n, 3))
    pB = rng.uniform(-0.2, 0.2, (n, 3))
    hA = rng.uniform(0.02, 0.2, (n, 3))
    hB = rng.uniform(0.02, 0.2, (n, 3))
    # Face-aligned pairs exercise the parallel-edge guard.
    RB[:200] = RA[:200]
    ours = boxes_overlap(RA, pA, hA, RB, pB, hB)
    theirs = np.zeros(n, dtype=bool)
    dist = np.zeros(n)
    for i in range(n):
        a, b = coal.Box(*(2 * hA[i])), coal.Box(*(2 * hB[i]))
        ta, tb = coal.Transform3s(RA[i], pA[i]), coal.Transform3s(RB[i], pB[i])
        res = coal.CollisionResult()
        theirs[i] = coal.collide(a, ta, b, tb, coal.CollisionRequest(), res) > 0
        dres = coal.DistanceResult()
        dist[i] = coal.distance(a, ta, b, tb, coal.DistanceRequest(), dres)
    keep = np.abs(dist) > 1e-7
    assert 0.2 < theirs.mean() < 0.8
    np.testing.assert_array_equal(ours[keep], theirs[keep])


def test_pickle_roundtrip_and_description(robot: UR5Robot) -> None:
    checker = BatchChecker(robot, cluttered_scene(), carried_box(), margin=0.01)
    clone = pickle.loads(pickle.dumps(checker))
    Q = _configurations(300, seed=9)
    np.testing.assert_array_equal(clone.collisions(Q), checker.collisions(Q))
    desc = checker.describe()
    assert canonical_json(desc) == canonical_json(clone.describe())
    assert desc["margin"] == 0.01 and desc["payload"]["mass"] == 3.0 and len(desc["obstacles"]) == 12
    assert canonical_json(BatchChecker(robot, cluttered_scene()).describe()) != canonical_json(desc)


def test_bad_input_is_reported(robot: UR5Robot) -> None:
    with pytest.raises(ValueError, match="margin"):
        BatchChecker(robot, [], margin=-0.1)
    with pytest.raises(ValueError, match="flat"):
        BatchChecker(robot, [Box("flat", (1.0, 0.0, 1.0), pose_from_xyz_rpy((0, 0, 0)))])
    checker = BatchChecker(robot, [])
    with pytest.raises(ValueError, match=r"shape \(B, 6\)"):
        checker.collisions(np.zeros((4, 5)))


def test_default_composition_in_the_complex_scenario() -> None:
    """The same agreement for the shipped 6-axis composition in a generated palletization cell."""
    from celltool.robot import resolve_robot
    from celltool.scenarios import resolve_scene

    robot = resolve_robot()
    scene = resolve_scene("palletization:complex", seed=1, boxes=4)
    rng = np.random.default_rng(21)
    for k in (scene.n_segments - 2, scene.n_segments - 1):  # place -> pick (no box), pick -> place (box)
        checker = BatchChecker(robot, scene.segment_obstacles(k), scene.payload(k))
        Q = rng.uniform(-np.pi, np.pi, (1500, robot.nq))
        Q = Q[_far_from_contact(checker, Q)]
        reference = checker.reference_collisions(Q)
        assert 0.2 < reference.mean() < 0.98
        np.testing.assert_array_equal(checker.collisions(Q), reference)
        free = Q[~reference][:50]
        assert all(checker.is_valid(q) for q in free)
        assert not any(checker.is_valid(q) for q in Q[reference][:50])


def test_the_checkers_of_one_robot_share_its_tables(robot: UR5Robot) -> None:
    """The robot's tables are built once for all its checkers (the segments of a plan context), equal to
    the pair table filled pair by pair, and rebuilt for a robot whose attribute was replaced."""
    import copy

    from celltool.motion.check import _robot_tables

    a = BatchChecker(robot, cluttered_scene())
    b = BatchChecker(robot, [], carried_box(), margin=0.0)
    assert a._np_a is b._np_a and a.chain is b.chain  # shared
    fresh = _robot_tables(robot, 0.0)
    # the pair table as the checker used to fill it: pair k in the next free slot of its cluster pair
    keys = {(int(x), int(y)): i for i, (x, y) in enumerate(zip(fresh._cp_a, fresh._cp_b, strict=True))}
    fill = np.zeros(len(keys), dtype=int)
    sr = robot.sphere_radius
    expect_a, expect_r2 = np.zeros_like(fresh._np_a), np.full(fresh._np_r2.shape, -1.0)
    for i, j in robot.self_pairs:
        cp = keys[(int(fresh._cl_of[i]), int(fresh._cl_of[j]))]
        expect_a[cp, fill[cp]] = i
        expect_r2[cp, fill[cp]] = (sr[i] + sr[j]) ** 2
        fill[cp] += 1
    np.testing.assert_array_equal(a._np_a, expect_a)
    np.testing.assert_array_equal(a._np_r2, expect_r2)
    Q = _configurations(400, 3)
    fresh_checker = BatchChecker(robot, cluttered_scene(), margin=0.02)  # another margin: its own tables
    assert fresh_checker._np_r2 is not a._np_r2
    np.testing.assert_array_equal(
        a.collisions(Q), BatchChecker(robot, cluttered_scene(), backend="numpy").collisions(Q)
    )
    bigger = copy.copy(robot)
    bigger.sphere_radius = robot.sphere_radius * 1.5
    c = BatchChecker(bigger, cluttered_scene())
    assert c._np_r2 is not a._np_r2 and np.all(c._np_r2[c._np_r2 > 0] > a._np_r2[a._np_r2 > 0])
    assert c.collisions(Q).sum() > a.collisions(Q).sum()

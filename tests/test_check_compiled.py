"""The compiled checker gives the numpy reference checker's answers (booleans, torques to 1e-9)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from motion_fixtures import UR5Robot, carried_box, cluttered_scene

from celltool.errors import UsageError
from celltool.geometry import Payload
from celltool.hashing import canonical_json
from celltool.motion.check import BatchChecker
from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS, resolve_robot
from celltool.scenarios import resolve_scene

IMPROV = Path(__file__).resolve().parent / "data" / "timor" / "IMPROV" / "modules.json"


def _robot(name: str):
    if name == "6-axis":
        return resolve_robot(DEFAULT_COMPOSITION)
    if name == "5-axis":
        return resolve_robot(DEFAULT_COMPOSITION_5AXIS)
    if name == "timor":
        return resolve_robot("1-21-4-22-5-23-12", modules=IMPROV)
    return UR5Robot()


def _environment(robot_name: str, scene_name: str, with_payload: bool):
    if robot_name == "ur5":
        return cluttered_scene(), carried_box() if with_payload else None
    scene = resolve_scene(f"palletization:{scene_name}", seed=3, boxes=2)
    k = scene.n_segments - 1
    payload = scene.payload(k) if with_payload else None
    return scene.segment_obstacles(k), payload


def _pair(robot, obstacles, payload, margin=0.0):
    return (
        BatchChecker(robot, obstacles, payload, margin=margin, backend="numpy"),
        BatchChecker(robot, obstacles, payload, margin=margin, backend="compiled"),
    )


def _random(robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.q_lower), robot.q_lower, -np.pi)
    hi = np.where(np.isfinite(robot.q_upper), robot.q_upper, np.pi)
    return rng.uniform(lo - 0.2, hi + 0.2, (n, robot.nq))  # some rows leave the position limits


def _near_contact(
    numpy_checker: BatchChecker, Q: np.ndarray, steps: int = 32
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of configurations on both sides of the collision boundary, 2^-steps apart along a segment.

    Segments join free and colliding configurations (the numpy checker's answer); bisection keeps one
    end free and the other colliding.
    """
    hit = numpy_checker.collisions(Q)
    free, bad = Q[~hit], Q[hit]
    n = min(len(free), len(bad))
    assert n >= 20
    lo, hi = free[:n].copy(), bad[:n].copy()
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        h = numpy_checker.collisions(mid)
        hi[h] = mid[h]
        lo[~h] = mid[~h]
    return lo, hi


CASES = [
    ("ur5", "cluttered", True, 0.0),
    ("ur5", "cluttered", False, 0.01),
    ("6-axis", "complex", True, 0.0),
    ("6-axis", "simple", False, 0.0),
    ("5-axis", "complex", True, 0.005),
    ("timor", "simple", True, 0.0),
]


@pytest.mark.parametrize(("robot_name", "scene_name", "with_payload", "margin"), CASES)
def test_same_collisions_on_random_and_near_contact_configurations(
    robot_name: str, scene_name: str, with_payload: bool, margin: float
) -> None:
    robot = _robot(robot_name)
    reference, compiled = _pair(robot, *_environment(robot_name, scene_name, with_payload), margin=margin)
    Q = _random(robot, 4000, seed=7)
    expected = reference.collisions(Q)
    assert 0.05 < expected.mean() < 0.98  # a real mix of free and colliding configurations
    np.testing.assert_array_equal(compiled.collisions(Q), expected)
    lo, hi = _near_contact(reference, Q)
    assert not reference.collisions(lo).any() and reference.collisions(hi).all()
    np.testing.assert_array_equal(compiled.collisions(lo), np.zeros(len(lo), dtype=bool))
    np.testing.assert_array_equal(compiled.collisions(hi), np.ones(len(hi), dtype=bool))
    assert np.max(np.abs(hi - lo)) < 1e-8  # really at the boundary


@pytest.mark.parametrize(("robot_name", "scene_name", "with_payload", "margin"), CASES)
def test_same_torques_and_violations(
    robot_name: str, scene_name: str, with_payload: bool, margin: float
) -> None:
    robot = _robot(robot_name)
    reference, compiled = _pair(robot, *_environment(robot_name, scene_name, with_payload), margin=margin)
    rng = np.random.default_rng(3)
    Q = _random(robot, 3000, seed=5)
    Qd = rng.normal(scale=1.0, size=Q.shape)
    Qdd = rng.normal(scale=1.0, size=Q.shape)
    tau = reference.torques(Q, Qd, Qdd)
    np.testing.assert_allclose(compiled.torques(Q, Qd, Qdd), tau, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(compiled.violations(Q, Qd, Qdd), reference.violations(Q, Qd, Qdd))
    np.testing.assert_array_equal(compiled.position_violations(Q), reference.position_violations(Q))
    # The torques are affine in s along (Qd sqrt(s), Qdd s): bisect each row to its torque limit.
    zero = np.zeros_like(Q)
    keep = ~reference.torque_violations(Q, zero, zero) & reference.torque_violations(Q, Qd * 100.0, Qdd * 1e4)
    q, qd, qdd = Q[keep], Qd[keep], Qdd[keep]
    assert len(q) >= 100
    lo, hi = np.zeros(len(q)), np.full(len(q), 1e4)
    for _ in range(40):  # s to about 1e-8: far above rounding (1e-13 N m), yet at the limit
        mid = 0.5 * (lo + hi)
        bad = reference.torque_violations(q, qd * np.sqrt(mid)[:, None], qdd * mid[:, None])
        hi[bad], lo[~bad] = mid[bad], mid[~bad]
    mixed = lo * rng.uniform(0.5, 1.5, len(lo))
    for s, want in ((lo, False), (hi, True), (mixed, None)):
        args = (q, qd * np.sqrt(s)[:, None], qdd * s[:, None])
        expected_tau = reference.torque_violations(*args)
        if want is not None:
            assert np.all(expected_tau == want)
        else:
            assert 0.2 < expected_tau.mean() < 0.8
        np.testing.assert_array_equal(compiled.torque_violations(*args), expected_tau)
        np.testing.assert_array_equal(compiled.violations(*args), reference.violations(*args))
        np.testing.assert_allclose(compiled.torques(*args), reference.torques(*args), rtol=0, atol=1e-9)


def test_a_heavy_payload_adds_torque_violations() -> None:
    robot = resolve_robot(DEFAULT_COMPOSITION)
    light = Payload(size=(0.3, 0.2, 0.2), mass=1.0)
    heavy = Payload(size=(0.3, 0.2, 0.2), mass=40.0)
    Q = _random(robot, 2000, seed=1)
    zero = np.zeros_like(Q)
    a = BatchChecker(robot, [], light).torque_violations(Q, zero, zero)
    b = BatchChecker(robot, [], heavy).torque_violations(Q, zero, zero)
    assert np.all(b >= a) and b.sum() > a.sum()
    ref = BatchChecker(robot, [], heavy, backend="numpy")
    np.testing.assert_allclose(
        BatchChecker(robot, [], heavy).torques(Q, zero, zero), ref.torques(Q, zero, zero), rtol=0, atol=1e-9
    )


def test_backend_option_pickle_and_description() -> None:
    robot = UR5Robot()
    reference, compiled = _pair(robot, cluttered_scene(), carried_box())
    assert compiled.backend == "compiled" and reference.backend == "numpy"
    assert BatchChecker(robot, cluttered_scene()).backend == "compiled"  # the default
    assert canonical_json(compiled.describe()) == canonical_json(reference.describe())
    clone = pickle.loads(pickle.dumps(compiled))
    assert clone.backend == "compiled"
    Q = _random(robot, 500, seed=2)
    np.testing.assert_array_equal(clone.collisions(Q), reference.collisions(Q))
    assert pickle.loads(pickle.dumps(reference)).backend == "numpy"
    with pytest.raises(ValueError, match="unknown checker backend 'fortran'"):
        BatchChecker(robot, cluttered_scene(), backend="fortran")
    empty = np.zeros((0, robot.nq))
    assert compiled.violations(empty, empty, empty).shape == (0,)
    assert compiled.torques(empty, empty, empty).shape == (0, robot.nq)
    with pytest.raises(ValueError, match="must have shape"):
        compiled.violations(np.zeros((3, 5)), np.zeros((3, 5)), np.zeros((3, 5)))


def test_environment_selects_the_default_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CELLTOOL_CHECKER", "numpy")
    assert BatchChecker(UR5Robot(), cluttered_scene()).backend == "numpy"
    assert BatchChecker(UR5Robot(), cluttered_scene(), backend="compiled").backend == "compiled"
    monkeypatch.setenv("CELLTOOL_CHECKER", "gpu")
    with pytest.raises(UsageError, match="unknown checker backend 'gpu'"):
        BatchChecker(UR5Robot(), cluttered_scene())


def test_block_sines_and_cosines_match_the_c_library() -> None:
    from celltool.motion.check_compiled import sincos1m

    rng = np.random.default_rng(11)
    quarter = np.pi / 2 * np.arange(-40, 41)
    x = np.concatenate(
        [
            rng.uniform(-100.0, 100.0, 200_000),
            quarter,  # quadrant boundaries and just beside them
            np.nextafter(quarter, np.inf),
            np.nextafter(quarter, -np.inf),
            quarter + rng.uniform(-1e-9, 1e-9, quarter.size),
            [0.0, -0.0, 1e-300, -1e-300],
        ]
    )
    s, c1 = np.empty_like(x), np.empty_like(x)
    sincos1m(x, s, c1)
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=4.5e-16)
    np.testing.assert_allclose(c1, 1.0 - np.cos(x), rtol=0, atol=4.5e-16)
    assert s[-2] == 1e-300 and s[-1] == -1e-300 and c1[-2] == 0.0
    # 1 - cos is computed directly, so it keeps its relative accuracy where 1 - np.cos(x) cancels
    small = rng.uniform(-1e-4, 1e-4, 10_000)
    s, c1 = np.empty_like(small), np.empty_like(small)
    sincos1m(small, s, c1)
    exact = 2.0 * np.sin(0.5 * small) ** 2
    np.testing.assert_allclose(c1, exact, rtol=1e-15, atol=0)
    np.testing.assert_allclose(s, np.sin(small), rtol=1e-15, atol=0)


@pytest.mark.parametrize("robot_name", ["6-axis", "ur5"])
def test_answers_do_not_depend_on_the_block_a_configuration_falls_in(robot_name: str) -> None:
    """Batches of every size around the block length give each configuration the answer it gets alone."""
    from celltool.motion.check_compiled import NB

    robot = _robot(robot_name)
    reference, compiled = _pair(robot, *_environment(robot_name, "complex", True))
    rng = np.random.default_rng(21)
    Q = _random(robot, 3 * NB + 5, seed=9)
    Qd = rng.normal(scale=1.5, size=Q.shape)
    Qdd = rng.normal(scale=4.0, size=Q.shape)
    whole = reference.violations(Q, Qd, Qdd)
    assert 0.05 < whole.mean() < 0.95
    np.testing.assert_array_equal(compiled.violations(Q, Qd, Qdd), whole)
    one_by_one = np.array(
        [compiled.violations(Q[i : i + 1], Qd[i : i + 1], Qdd[i : i + 1])[0] for i in range(len(Q))]
    )
    np.testing.assert_array_equal(one_by_one, whole)
    for size in (1, NB - 1, NB, NB + 1, 2 * NB + 3):
        order = rng.permutation(len(Q))[:size]
        np.testing.assert_array_equal(compiled.violations(Q[order], Qd[order], Qdd[order]), whole[order])
        np.testing.assert_array_equal(compiled.collisions(Q[order]), reference.collisions(Q[order]))
        np.testing.assert_allclose(
            compiled.torques(Q[order], Qd[order], Qdd[order]),
            reference.torques(Q[order], Qd[order], Qdd[order]),
            rtol=0,
            atol=1e-9,
        )
    assert compiled.violations(Q[:0], Qd[:0], Qdd[:0]).shape == (0,)

"""TOPP-RA retiming: limits hold densely, durations respect the lower bound, failures are None."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from motion_fixtures import UR5Robot, carried_box

from celltool.api import parse_options
from celltool.errors import OptionsError
from celltool.geometry import Payload
from celltool.motion.bounds import min_time
from celltool.motion.check import BatchChecker
from celltool.motion.retime import RetimeOptions, clean_path, retime, retime_checked
from celltool.motion.validate import validate_trajectory

Q_A = np.array([0.3, -1.9, 1.4, -1.1, -1.57, 0.0])
Q_B = np.array([1.9, -1.3, 0.9, -1.4, -1.57, 0.8])
PATH = np.stack([Q_A, 0.5 * (Q_A + Q_B) + [0.0, -0.3, 0.2, 0.0, 0.0, 0.0], Q_B])


@pytest.fixture(scope="module")
def robot() -> UR5Robot:
    return UR5Robot()


def _weak_robot(factor: float) -> UR5Robot:
    weak = UR5Robot()
    weak.tau_max = weak.tau_max.copy()
    weak.tau_max[:3] *= factor
    return weak


@pytest.mark.parametrize("payload", [None, carried_box()])
def test_retimed_path_is_valid_and_not_below_the_bound(robot: UR5Robot, payload: Payload | None) -> None:
    traj = retime(PATH, robot, payload)
    assert traj is not None
    report = validate_trajectory(traj, BatchChecker(robot, [], payload), n=5001)
    assert report.ok, report.message
    assert traj.duration >= min_time(Q_B - Q_A, robot.v_max, robot.a_max)
    # Time-optimal: some limit is active.
    assert max(report.max_velocity_ratio, report.max_acceleration_ratio) > 0.999
    q, qd, _ = traj.sample(np.array([0.0, traj.duration]))
    np.testing.assert_allclose(q, PATH[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(qd, 0.0, atol=1e-9)


def test_torque_limits_hold_when_they_bind(robot: UR5Robot) -> None:
    payload = carried_box()
    free = retime(PATH, robot, payload)
    weak = _weak_robot(0.45)
    traj = retime(PATH, weak, payload)
    assert traj is not None and free is not None
    report = validate_trajectory(traj, BatchChecker(weak, [], payload), n=20001)
    assert report.ok, report.message
    assert report.max_torque_ratio > 0.99  # the torque constraint is active ...
    assert traj.duration > free.duration  # ... and costs time
    unlimited = retime(PATH, weak, payload, RetimeOptions(use_torque=False))
    assert unlimited is not None
    assert validate_trajectory(unlimited, BatchChecker(weak, [], payload), n=5001).max_torque_ratio > 1.01


def test_impossible_payload_is_not_retimable(robot: UR5Robot) -> None:
    assert retime(PATH, robot, Payload(mass=200.0, size=(0.3, 0.2, 0.2))) is None


def test_straight_segment_and_duplicates(robot: UR5Robot) -> None:
    path = np.stack([Q_A, Q_A, Q_B, Q_B + 1e-12])
    W, s = clean_path(path)
    assert len(W) == 2 and s[-1] == pytest.approx(np.linalg.norm(Q_B - Q_A))
    traj = retime(path, robot, options=RetimeOptions(use_torque=False))
    assert traj is not None
    # Along a straight line the rest-to-rest optimum under box limits is the straight-line bound:
    # TOPP-RA on a grid comes within a fraction of a percent of it, never below the exact T*.
    t_star = min_time(Q_B - Q_A, robot.v_max, robot.a_max)
    assert t_star <= traj.duration <= 1.02 * t_star + 1e-3
    still = retime(np.stack([Q_A, Q_A]), robot)
    assert still is not None and still.duration == 0.0
    q, qd, qdd = still.sample(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(q, np.stack([Q_A, Q_A]))
    assert not qd.any() and not qdd.any()


class _JointSpaceRegion:
    """A test environment defined in joint space: configurations with q[1] < q1_min collide."""

    def __init__(self, q1_min: float) -> None:
        self.q1_min = q1_min
        self.payload = None
        self.calls = 0

    def collisions(self, Q: np.ndarray) -> np.ndarray:
        self.calls += 1
        return np.asarray(Q)[:, 1] < self.q1_min

    def position_violations(self, Q: np.ndarray) -> np.ndarray:
        return np.zeros(len(Q), dtype=bool)


def test_retime_checked_refines_where_the_spline_strays(robot: UR5Robot) -> None:
    corner = Q_A + [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    path = np.stack([Q_A, corner, corner + [0.0, 1.2, 0.0, 0.0, 0.0, 0.0]])
    env = _JointSpaceRegion(q1_min=Q_A[1] - 0.02)  # the L-shaped polyline itself stays clear
    plain = retime(path, robot)
    assert plain is not None
    q = plain.sample(np.linspace(0.0, plain.duration, 2001))[0]
    assert env.collisions(q).any()  # the spline overshoots the corner into the region
    checked = retime_checked(path, robot, env)
    assert checked is not None and env.calls > 1
    q = checked.sample(np.linspace(0.0, checked.duration, 4001))[0]
    assert not env.collisions(q).any()
    assert len(checked.waypoints) > len(path)
    # With no refinement allowed the same request fails.
    assert retime_checked(path, robot, env, options=RetimeOptions(max_refinements=0)) is None


def test_options_and_bad_paths(robot: UR5Robot) -> None:
    with pytest.raises(OptionsError, match="gridpoints"):
        parse_options(RetimeOptions, {"gridpoints": 10})
    with pytest.raises(OptionsError, match="unknown option"):
        parse_options(RetimeOptions, {"grid": 500})
    with pytest.raises(ValueError, match="finite"):
        retime(np.array([[0.0] * 6, [np.nan] * 6]), robot)
    with pytest.raises(ValueError, match="joints"):
        retime(np.zeros((3, 5)), robot)


def test_batched_torque_constraint_equals_toppra_reference(robot: UR5Robot) -> None:
    import pinocchio as pin
    import toppra
    import toppra.constraint as constraint

    from celltool.motion.retime import _torque_constraint

    model = robot.payload_model(carried_box())
    data = model.createData()
    W, s = clean_path(PATH)
    spline = toppra.SplineInterpolator(s, W)
    grid = np.linspace(0.0, s[-1], 101)
    tau = np.asarray(robot.tau_max)
    ours = _torque_constraint(model, tau).compute_constraint_params(spline, grid)
    theirs = constraint.JointTorqueConstraint(
        lambda q, v, a: pin.rnea(model, data, q, v, a),
        np.stack([-tau, tau], axis=1),
        np.zeros(6),
        discretization_scheme=constraint.DiscretizationType.Interpolation,
    ).compute_constraint_params(spline, grid)
    for x, y in zip(ours, theirs, strict=True):
        if y is None:
            assert x is None
        else:
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-9)


def test_random_curvy_paths_stay_within_every_limit() -> None:
    """Between gridpoints TOPP-RA's motion can overshoot; the dense re-check must catch and fix that."""
    from celltool.robot import resolve_robot

    robot = resolve_robot()
    payload = Payload(mass=3.0, size=(0.3, 0.2, 0.2))
    checker = BatchChecker(robot, [], payload)
    rng = np.random.default_rng(1)
    unverified_over = 0
    for _ in range(6):
        path = np.cumsum(rng.normal(scale=0.6, size=(int(rng.integers(3, 8)), robot.nq)), axis=0)
        traj = retime(path, robot, payload)
        assert traj is not None
        report = validate_trajectory(traj, checker, n=20001)  # relative tolerance 1e-6
        assert (
            max(report.max_velocity_ratio, report.max_acceleration_ratio, report.max_torque_ratio) <= 1 + 1e-6
        )
        assert report.n_torque == 0
        raw = retime(path, robot, payload, RetimeOptions(verify_limits=False))
        raw_report = validate_trajectory(raw, checker, n=20001)
        unverified_over += max(raw_report.max_velocity_ratio, raw_report.max_acceleration_ratio) > 1 + 1e-6
        assert traj.duration >= raw.duration  # the tightened limits cost (a little) time
        assert traj.duration <= 1.01 * raw.duration
    assert unverified_over > 0  # without the re-check, the overshoot is real


def test_sampling_equals_toppra_const_accel_output(robot: UR5Robot) -> None:
    import toppra
    import toppra.algorithm as algo

    from celltool.motion.retime import RetimedTrajectory, _grid, _limit_constraints

    W, s = clean_path(PATH)
    spline = toppra.SplineInterpolator(s, W)
    grid = _grid(s, 200)
    v, a = tuple(robot.v_max.tolist()), tuple(robot.a_max.tolist())
    instance = algo.TOPPRA(
        list(_limit_constraints(v, a)), spline, gridpoints=grid, parametrizer="ParametrizeConstAccel"
    )
    out = instance.compute_trajectory(0.0, 0.0)
    ours = RetimedTrajectory(spline, W, s, grid, instance.problem_data.sd_vec)
    assert ours.duration == pytest.approx(out.duration, rel=1e-12)
    t = np.random.default_rng(0).uniform(0.0, out.duration, 300)
    q, qd, qdd = ours.sample(t)
    np.testing.assert_allclose(q, out(t), atol=1e-10)
    np.testing.assert_allclose(qd, out(t, 1), atol=1e-9)
    np.testing.assert_allclose(qdd, out(t, 2), atol=1e-7)


def test_toppra_is_imported_without_matplotlib_and_times_the_same() -> None:
    # A fresh interpreter: retiming imports toppra but not matplotlib; toppra's plotting helpers still
    # reach the real matplotlib.pyplot when used; the duration equals the one timed in this process.
    expected = retime(PATH, UR5Robot(), None)
    assert expected is not None
    code = """
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from motion_fixtures import UR5Robot
from celltool.motion.retime import retime
traj = retime(np.array(json.loads(sys.argv[2])), UR5Robot(), None)
before = sorted(m for m in ("matplotlib", "matplotlib.pyplot") if m in sys.modules)
import toppra.algorithm.algorithm as algorithm
has_plot = callable(algorithm.plt.plot)
print(json.dumps({"T": traj.duration, "before": before, "toppra": "toppra" in sys.modules,
                  "plot": has_plot, "pyplot": type(sys.modules["matplotlib.pyplot"]).__name__}))
"""
    tests_dir = str(Path(__file__).parent)
    proc = subprocess.run(
        [sys.executable, "-c", code, tests_dir, json.dumps(PATH.tolist())],
        capture_output=True,
        text=True,
        check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["toppra"] and out["before"] == []
    assert out["plot"] and out["pyplot"] == "module"  # the real module, imported on first use
    assert out["T"] == expected.duration


def test_a_stand_in_read_during_the_import_imports_the_real_modules() -> None:
    # Were toppra to use ``plt`` while it is imported, the stand-ins step aside and the real
    # matplotlib.pyplot is imported, as it would be without them (run in a fresh interpreter).
    code = """
import sys
from celltool.motion import retime
stand_ins = {name: retime._DeferredModule(name) for name in retime.TOPPRA_PLOT_MODULES}
stand_ins["matplotlib"].pyplot = stand_ins["matplotlib.pyplot"]
sys.modules.update(stand_ins)
plot = stand_ins["matplotlib.pyplot"].plot
real = sys.modules["matplotlib.pyplot"]
print(type(real).__name__, plot is real.plot, type(sys.modules["matplotlib"]).__name__)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["module", "True", "module"]

"""VP-STO: spline maps, exact duration, free-space quality, constraint counting, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from celltool.api import parse_options
from celltool.errors import OptionsError
from celltool.motion import bounds, vpsto
from celltool.motion.vpsto import VPSTOOptions

QT = np.array([1.0, -2.0, 0.5, 3.0, -0.2, 2.5])
V = np.array([2.0, 2.0, 2.5, 3.0, 3.0, 3.0])
A = np.array([5.0, 5.0, 6.0, 8.0, 8.0, 8.0])


def free(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
    return np.zeros(Q.shape[0], dtype=bool)


@pytest.mark.parametrize(("n_via", "n_eval"), [(2, 7), (5, 100), (8, 33)])
def test_spline_maps_equal_scipy_cubic_spline(n_via: int, n_eval: int) -> None:
    maps = vpsto.spline_maps(n_via, n_eval)
    rng = np.random.default_rng(n_via)
    W = rng.normal(size=(n_via + 3, 4))
    ref = CubicSpline(np.linspace(0, 1, n_via + 1), W[: n_via + 1], bc_type=((1, W[-2]), (1, W[-1])))
    for order, phi in enumerate((maps.phi, maps.dphi, maps.ddphi)):
        want = ref(maps.s, order)
        np.testing.assert_allclose(phi @ W, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
    knots = np.linspace(0, 1, n_via + 1)
    np.testing.assert_allclose(maps.moments @ W, ref(knots, 2), atol=1e-10)
    np.testing.assert_allclose(maps.node_slopes @ W, ref(knots, 1), atol=1e-10)


def test_prior_matches_the_reference_figures() -> None:
    maps = vpsto.spline_maps(5, 100)
    std = np.sqrt(np.diag(maps.prior_chol @ maps.prior_chol.T))
    np.testing.assert_allclose(std, [0.036, 0.067, 0.067, 0.036], atol=1e-3)
    # the minimum-acceleration rest-to-rest mean is close to the cubic blend q0 + (qT - q0)(3s^2 - 2s^3)
    s = np.linspace(0, 1, 6)[1:-1]
    mean = maps.prior_mean @ np.array([0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(mean, 3 * s**2 - 2 * s**3, atol=0.03)


def test_exact_duration_is_tight_on_a_dense_grid() -> None:
    rng = np.random.default_rng(4)
    N, P, nq = 5, 60, 3
    W = np.zeros((P, N + 3, nq))
    W[:, : N + 1] = rng.normal(scale=1.5, size=(P, N + 1, nq))
    v, a = np.array([1.0, 2.0, np.inf]), np.array([3.0, np.inf, 10.0])
    T = vpsto.exact_duration(W, v, a)
    dense = vpsto.spline_maps(N, 20001)
    xd = np.abs(dense.dphi @ W).max(axis=1)
    xdd = np.abs(dense.ddphi @ W).max(axis=1)
    with np.errstate(divide="ignore"):
        ratio_v = np.where(np.isfinite(v), xd / T[:, None] / v, 0.0)
        ratio_a = np.where(np.isfinite(a), xdd / T[:, None] ** 2 / a, 0.0)
    worst = np.maximum(ratio_v, ratio_a).max(axis=1)
    assert np.all(worst <= 1.0 + 1e-9)  # never exceeded anywhere
    assert np.all(worst >= 1.0 - 1e-4)  # and tight: a limit is reached


def _numpy_duration(W: np.ndarray, v: np.ndarray, a: np.ndarray, floor: float = vpsto.T_FLOOR) -> np.ndarray:
    """The exact duration as whole-array numpy operations (the formula the compiled kernel follows)."""
    N = W.shape[-2] - 3
    _, Gm, Gb, Gd = vpsto._node_maps(N)
    h = 1.0 / N
    M, b, slopes = Gm @ W, Gb @ W, Gd @ W
    M0, M1 = M[:, :-1], M[:, 1:]
    cross = M0 * M1 < 0.0
    denom = np.where(cross, M0 - M1, 1.0)
    us = np.where(cross, h * M0 / denom, 0.0)
    peak = np.where(cross, np.abs(b + M0 * us + (M1 - M0) * us**2 / (2.0 * h)), 0.0)
    vel = np.maximum(np.abs(slopes).max(axis=1), peak.max(axis=1))
    acc = np.abs(M).max(axis=1)
    t_vel = np.where(np.isfinite(v), vel / np.where(np.isfinite(v), v, 1.0), 0.0)
    t_acc = np.where(np.isfinite(a), np.sqrt(acc / np.where(np.isfinite(a), a, 1.0)), 0.0)
    return np.maximum(np.maximum(t_vel, t_acc).max(axis=1), floor)


@pytest.mark.parametrize("n_via", [2, 5, 8])
def test_exact_duration_equals_the_numpy_formula_bit_for_bit(n_via: int) -> None:
    rng = np.random.default_rng(n_via)
    P, nq = 200, 6
    W = np.zeros((P, n_via + 3, nq))
    W[:, : n_via + 1] = rng.normal(scale=rng.uniform(1e-4, 3.0, size=(P, 1, 1)), size=(P, n_via + 1, nq))
    W[:3] = 0.0  # zero moves: the floor
    for v, a in [
        (V, A),
        (np.array([1.0, 2.0, np.inf, 3.0, np.inf, 0.5]), np.array([3.0, np.inf, 10.0, 1.0, 2.0, np.inf])),
    ]:
        T = vpsto.exact_duration(W, v, a)
        np.testing.assert_array_equal(T, _numpy_duration(W, v, a))
        assert np.all(T[:3] == vpsto.T_FLOOR)


@pytest.mark.parametrize(
    ("qT", "v", "a"),
    [
        (QT, V, A),
        (np.array([-0.4, 2.8, 1.2]), np.array([1.0, 3.0, 2.0]), np.array([4.0, 6.0, 20.0])),
        (np.array([0.1, 0.15, -0.2, 0.05]), np.full(4, 3.0), np.full(4, 8.0)),
    ],
)
def test_free_space_within_five_percent_of_the_lower_bound(
    qT: np.ndarray, v: np.ndarray, a: np.ndarray
) -> None:
    q0 = np.zeros_like(qT)
    t_star = bounds.min_time(qT - q0, v, a)
    res = vpsto.optimize(q0, qT, v, a, free, VPSTOOptions(n_via=5, max_iter=400), np.random.default_rng(7))
    assert res.valid and res.n_c == 0 and res.cost == res.T
    assert t_star <= res.T <= 1.05 * t_star
    assert res.trajectory.duration == res.T
    t = np.linspace(0, res.T, 5001)
    q, qd, qdd = res.trajectory.sample(t)
    np.testing.assert_allclose(q[[0, -1]], [q0, qT], atol=1e-12)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)
    assert np.all(np.abs(qd) <= v * (1 + 1e-9)) and np.all(np.abs(qdd) <= a * (1 + 1e-9))
    np.testing.assert_allclose(res.via_points, res.trajectory.via_points)


def test_one_violations_call_per_population_and_n_c_counting() -> None:
    calls: list[int] = []

    def end_forbidden(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        calls.append(Q.shape[0])
        return Q[:, 0] > 0.8  # the goal (q_0 = 1) itself is forbidden: no valid motion exists

    q0, qT = np.zeros(2), np.array([1.0, 0.5])
    opts = VPSTOOptions(n_via=4, n_eval=30, pop_size=10, max_iter=15, dense_factor=5)
    res = vpsto.optimize(q0, qT, np.ones(2), np.ones(2), end_forbidden, opts, np.random.default_rng(0))
    assert not res.valid
    assert res.iterations == 15 and res.evaluations == 1 + 15 * 10 and res.dense_checks == 0
    assert calls == [30] + [300] * 15
    # n_c counts the violating evaluation points of the returned trajectory, ends included
    q = res.trajectory.sample(np.linspace(0, res.T, 30))[0]
    assert res.n_c == int(np.sum(q[:, 0] > 0.8)) >= 1
    assert res.cost == pytest.approx(res.T + 100.0 * res.n_c)
    assert res.T >= bounds.min_time(qT - q0, np.ones(2), np.ones(2))


def test_finds_a_way_around_a_forbidden_box_in_joint_space() -> None:
    centre, half = np.array([0.5, 0.5]), np.array([0.15, 0.15])

    def box(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        return np.all(np.abs(Q - centre) < half, axis=1)

    q0, qT = np.zeros(2), np.ones(2)
    v, a = np.array([1.0, 1.0]), np.array([2.0, 2.0])
    opts = VPSTOOptions(n_via=4, sigma_init=15.0, max_iter=150)
    res = vpsto.optimize(q0, qT, v, a, box, opts, np.random.default_rng(3))
    assert res.valid and res.n_c == 0 and res.dense_checks >= 1
    # no violation at the dense re-check phases ...
    q = res.trajectory.sample(np.linspace(0, res.T, opts.dense_factor * opts.n_eval))[0]
    assert not np.any(box(q, q, q))
    # ... and in between at most a graze of the corner: the depth is below one dense step of motion
    q = res.trajectory.sample(np.linspace(0, res.T, 20001))[0]
    depth = np.clip(np.min(half - np.abs(q - centre), axis=1), 0.0, None).max()
    step = np.abs(np.diff(res.trajectory.sample(np.linspace(0, res.T, 1000))[0], axis=0)).max()
    assert depth <= step
    assert res.T > bounds.min_time(qT - q0, v, a)  # the detour costs time


def test_thin_obstacles_are_not_tunnelled() -> None:
    def slab(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        return np.abs(Q[:, 0] - 0.5) < 0.004  # every motion from 0 to 1 crosses it

    opts = VPSTOOptions(n_via=3, n_eval=8, pop_size=8, max_iter=40, dense_factor=100)
    res = vpsto.optimize(
        np.zeros(1), np.ones(1), np.ones(1), np.ones(1), slab, opts, np.random.default_rng(1)
    )
    assert res.dense_checks >= 1  # coarse-feasible candidates were found, and rejected densely
    assert not res.valid


def test_same_seed_same_result_and_seed_matters() -> None:
    q0, qT = np.zeros(3), np.array([1.0, -1.0, 2.0])
    v, a = np.full(3, 2.0), np.full(3, 4.0)
    opts = VPSTOOptions(max_iter=60, sigma_init=2.0)
    r1 = vpsto.optimize(q0, qT, v, a, free, opts, np.random.default_rng(11))
    r2 = vpsto.optimize(q0, qT, v, a, free, opts, np.random.default_rng(11))
    r3 = vpsto.optimize(q0, qT, v, a, free, opts, np.random.default_rng(12))
    assert r1.T == r2.T and r1.iterations == r2.iterations
    np.testing.assert_array_equal(r1.via_points, r2.via_points)
    assert not np.array_equal(r1.via_points, r3.via_points)


def test_warm_start_and_stop_at_first_feasible() -> None:
    q0, qT = np.zeros(2), np.array([2.0, -1.0])
    v, a = np.full(2, 2.0), np.full(2, 5.0)
    first = vpsto.optimize(
        q0, qT, v, a, free, VPSTOOptions(stop_at_first_feasible=True), np.random.default_rng(0)
    )
    assert first.valid and first.iterations == 0 and first.stop_reason == "feasible"
    long = vpsto.optimize(
        q0, qT, v, a, free, VPSTOOptions(max_iter=200), np.random.default_rng(0), first.trajectory
    )
    assert long.T <= first.T
    again = vpsto.optimize(
        q0, qT, v, a, free, VPSTOOptions(max_iter=1), np.random.default_rng(0), long.via_points
    )
    assert again.T <= long.T + 1e-12  # the warm start itself is evaluated first
    with pytest.raises(ValueError, match="warm_start"):
        vpsto.optimize(q0, qT, v, a, free, VPSTOOptions(), np.random.default_rng(0), np.zeros((3, 3)))


def test_bad_input_raises_celltool_errors() -> None:
    with pytest.raises(OptionsError, match="n_eval"):
        parse_options(VPSTOOptions, {"n_via": 10, "n_eval": 5})
    with pytest.raises(OptionsError, match="pop_siz"):
        parse_options(VPSTOOptions, {"pop_siz": 10})
    with pytest.raises(ValueError, match="qT"):
        vpsto.optimize(np.zeros(2), np.zeros(3), np.ones(2), np.ones(2), free, None, np.random.default_rng(0))
    with pytest.raises(ValueError, match="limits"):
        vpsto.optimize(np.zeros(2), np.ones(2), np.zeros(2), np.ones(2), free, None, np.random.default_rng(0))

    def wrong(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        return np.zeros(3, dtype=bool)

    with pytest.raises(ValueError, match="violations"):
        vpsto.optimize(np.zeros(2), np.ones(2), np.ones(2), np.ones(2), wrong, None, np.random.default_rng(0))


def test_returned_trajectories_pass_the_dense_validator_in_a_cluttered_cell() -> None:
    """With the batched checker of a UR5 in a cluttered cell (carrying a box): every valid result lasts at
    least T* and passes the independent dense validator (exact geometry; planning used a 1 cm margin)."""
    from motion_fixtures import UR5Robot, carried_box, cluttered_scene

    from celltool.motion.check import BatchChecker
    from celltool.motion.validate import validate_trajectory

    robot = UR5Robot()
    plan = BatchChecker(robot, cluttered_scene(), carried_box(), margin=0.01)
    exact = BatchChecker(robot, cluttered_scene(), carried_box())
    rng = np.random.default_rng(7)
    Q = rng.uniform(-np.pi, np.pi, size=(3000, 6))
    free_q = Q[~plan.violations(Q, np.zeros_like(Q), np.zeros_like(Q))]
    opts = VPSTOOptions(sigma_init=15.0, max_iter=60, n_eval=50)
    n_valid = 0
    for k in range(3):
        q0, q1 = free_q[2 * k], free_q[2 * k + 1]
        res = vpsto.optimize(
            q0, q1, robot.v_max, robot.a_max, plan.violations, opts, np.random.default_rng(k)
        )
        assert res.T >= bounds.min_time(q1 - q0, robot.v_max, robot.a_max)
        if res.valid:
            n_valid += 1
            report = validate_trajectory(res.trajectory, exact)
            assert report.ok, report.message
            assert report.max_velocity_ratio <= 1 + 1e-6 and report.max_acceleration_ratio <= 1 + 1e-6
        else:
            assert res.n_c >= 1 and res.cost == pytest.approx(res.T + 100.0 * res.n_c)
    assert n_valid >= 1


def test_zero_move_stops_at_the_floor_duration() -> None:
    q = np.array([0.5, -1.0, 2.0])
    res = vpsto.optimize(q, q.copy(), np.ones(3), np.ones(3), free, VPSTOOptions(), np.random.default_rng(0))
    assert res.valid and res.T == pytest.approx(vpsto.T_FLOOR)
    assert res.iterations == 0 and res.stop_reason == "lower_bound"
    np.testing.assert_allclose(res.trajectory.sample(np.linspace(0, res.T, 5))[0], np.tile(q, (5, 1)))


def test_random_free_space_moves_with_eight_via_points_are_near_optimal() -> None:
    rng = np.random.default_rng(11)
    for _ in range(2):
        qT = rng.uniform(-np.pi, np.pi, 6)
        res = vpsto.optimize(np.zeros(6), qT, V, A, free, VPSTOOptions(n_via=8), np.random.default_rng(0))
        t_star = bounds.min_time(qT, V, A)
        assert res.valid and t_star <= res.T <= 1.05 * t_star


def test_blas_threads_are_limited_during_a_run_and_restored() -> None:
    before = vpsto.blas_threads()
    if before is None:
        pytest.skip("numpy does not use a bundled OpenBLAS here")
    seen: list[int | None] = []

    def probe(Q: np.ndarray, Qd: np.ndarray, Qdd: np.ndarray) -> np.ndarray:
        seen.append(vpsto.blas_threads())
        return np.zeros(Q.shape[0], dtype=bool)

    opts = VPSTOOptions(max_iter=2, blas_threads=1)
    vpsto.optimize(np.zeros(2), np.ones(2), np.ones(2), np.ones(2), probe, opts, np.random.default_rng(0))
    assert seen and set(seen) == {1}
    assert vpsto.blas_threads() == before
    seen.clear()
    opts = VPSTOOptions(max_iter=2, blas_threads=None)
    vpsto.optimize(np.zeros(2), np.ones(2), np.ones(2), np.ones(2), probe, opts, np.random.default_rng(0))
    assert set(seen) == {before}


KERNEL_PROBE = """
import json, os, sys
import celltool
import numpy
from celltool.motion.blas import openblas_kernel
print(json.dumps({"kernel": openblas_kernel(), "env": os.environ.get("OPENBLAS_CORETYPE")}))
"""


def _kernel_in_subprocess(**env: str) -> dict:
    import json
    import os
    import platform
    import subprocess
    import sys

    clean = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    out = subprocess.run(
        [sys.executable, "-c", KERNEL_PROBE],
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout)
    got["x86"] = platform.machine().lower() in ("x86_64", "amd64")
    return got


def test_celltool_pins_one_openblas_kernel_on_x86_64_and_a_users_choice_wins() -> None:
    """VP-STO multiplies matrices, and OpenBLAS's kernels round them differently by CPU generation:
    ``import celltool`` asks for one kernel set on every x86-64 machine unless the user chose one."""
    import celltool

    default = _kernel_in_subprocess()
    if default["x86"]:
        assert default["env"] == celltool.BLAS_KERNEL == "Haswell"
        assert default["kernel"] in (None, "Haswell")  # None: numpy without its bundled OpenBLAS
    else:
        assert default["env"] is None  # other machines keep OpenBLAS's own choice
    chosen = _kernel_in_subprocess(OPENBLAS_CORETYPE="Sandybridge")
    assert chosen["env"] == "Sandybridge"
    if chosen["x86"] and chosen["kernel"] is not None:
        assert chosen["kernel"] == "Sandybridge"

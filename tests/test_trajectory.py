"""Trajectories: the VP-STO spline, the synchronized trapezoid and their concatenation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from celltool.motion.trajectory import (
    PiecewiseTrajectory,
    SplineTrajectory,
    SynchronizedTrapezoid,
    Trajectory,
)


def _spline(seed: int, T: float = 2.0) -> SplineTrajectory:
    rng = np.random.default_rng(seed)
    nodes = np.cumsum(rng.normal(size=(6, 3)), axis=0)
    return SplineTrajectory(nodes, T)


def test_spline_passes_its_nodes_at_the_knot_times_and_rests_at_the_ends() -> None:
    tr = _spline(0, T=2.5)
    assert isinstance(tr, Trajectory)
    assert tr.nq == 3 and tr.duration == 2.5
    np.testing.assert_allclose(tr.knot_times, np.linspace(0, 2.5, 6))
    q, qd, _ = tr.sample(tr.knot_times)
    np.testing.assert_allclose(q, tr.nodes, atol=1e-12)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_array_equal(tr.via_points, tr.nodes[1:-1])


def test_spline_derivatives_are_consistent_and_c2() -> None:
    tr = _spline(1)
    t = np.linspace(0, tr.duration, 40001)
    q, qd, qdd = tr.sample(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(q, dt, axis=0)[1:-1], qd[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(qd, dt, axis=0)[1:-1], qdd[1:-1], atol=1e-2)
    # the acceleration is continuous across the knots
    k = tr.knot_times[1:-1]
    left = tr.sample(k - 1e-9)[2]
    right = tr.sample(k + 1e-9)[2]
    np.testing.assert_allclose(left, right, atol=1e-5)


def test_spline_end_velocities_and_scipy_equivalence() -> None:
    rng = np.random.default_rng(2)
    nodes = rng.normal(size=(4, 2))
    qd0, qdT = np.array([0.3, -0.1]), np.array([0.0, 0.5])
    tr = SplineTrajectory(nodes, 1.7, qd0, qdT)
    t = np.linspace(0, 1.7, 101)
    ref = CubicSpline(np.linspace(0, 1.7, 4), nodes, bc_type=((1, qd0), (1, qdT)))
    np.testing.assert_allclose(tr.sample(t)[0], ref(t), atol=1e-12)
    np.testing.assert_allclose(tr.sample(np.array([0.0, 1.7]))[1], [qd0, qdT], atol=1e-12)


def test_sampling_clips_time_and_rejects_bad_input() -> None:
    tr = _spline(3)
    q, qd, _ = tr.sample(np.array([-1.0, 99.0]))
    np.testing.assert_allclose(q, tr.nodes[[0, -1]])
    np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    with pytest.raises(ValueError):
        tr.sample(np.array([np.nan]))
    with pytest.raises(ValueError):
        SplineTrajectory(np.zeros((1, 3)), 1.0)
    with pytest.raises(ValueError):
        SplineTrajectory(np.zeros((3, 3)), 0.0)


def test_trapezoid_rejects_durations_below_the_minimum_and_slows_down() -> None:
    v, a = np.array([1.0, 2.0]), np.array([2.0, 4.0])
    with pytest.raises(ValueError, match="below the minimum"):
        SynchronizedTrapezoid(np.zeros(2), np.ones(2), v, a, T=0.5)
    slow = SynchronizedTrapezoid(np.zeros(2), np.array([1.0, -1.0]), v, a, T=3.0)
    q, qd, qdd = slow.sample(np.linspace(0, 3.0, 3001))
    np.testing.assert_allclose(q[-1], [1.0, -1.0], atol=1e-12)
    assert np.all(np.abs(qd) <= v + 1e-12) and np.all(np.abs(qdd) <= a + 1e-12)
    still = SynchronizedTrapezoid(np.ones(2), np.ones(2), v, a)
    assert still.duration == 0.0
    np.testing.assert_allclose(still.sample(np.array([0.0]))[0], [[1.0, 1.0]])


def test_piecewise_concatenates_in_time_and_samples_boundaries_exactly() -> None:
    v, a = np.array([1.0, 1.0]), np.array([2.0, 2.0])
    s1 = SynchronizedTrapezoid(np.zeros(2), np.array([1.0, 0.5]), v, a)
    s2 = SplineTrajectory(np.array([[1.0, 0.5], [2.0, 0.0], [0.0, 1.0]]), 1.3)
    s3 = SynchronizedTrapezoid(np.array([0.0, 1.0]), np.array([-2.0, 1.0]), v, a)
    pw = PiecewiseTrajectory([s1, s2, s3])
    np.testing.assert_allclose(pw.segment_durations, [s1.duration, 1.3, s3.duration])
    np.testing.assert_allclose(pw.segment_starts, [0.0, s1.duration, s1.duration + 1.3])
    assert pw.duration == pytest.approx(s1.duration + 1.3 + s3.duration)
    t_mid = s1.duration + 0.4
    np.testing.assert_allclose(pw.sample(np.array([t_mid]))[0], s2.sample(np.array([0.4]))[0])
    t, q, qd, qdd, first = pw.sample_uniform(0.07)
    assert t[0] == 0.0 and t[-1] == pytest.approx(pw.duration)
    np.testing.assert_allclose(t[first], pw.segment_starts)
    assert np.all(np.diff(t) <= 0.07 + 1e-12) and np.all(np.diff(t) >= 0)
    assert q.shape == qd.shape == qdd.shape == (t.shape[0], 2)
    np.testing.assert_allclose(q, pw.sample(t)[0], atol=1e-12)
    np.testing.assert_allclose(q[first[1]], [1.0, 0.5], atol=1e-12)


def test_piecewise_rejects_gaps() -> None:
    v, a = np.ones(2), np.ones(2)
    s1 = SynchronizedTrapezoid(np.zeros(2), np.ones(2), v, a)
    s2 = SynchronizedTrapezoid(np.zeros(2), np.ones(2), v, a)
    with pytest.raises(ValueError, match="segment 1"):
        PiecewiseTrajectory([s1, s2])
    with pytest.raises(ValueError):
        PiecewiseTrajectory([])

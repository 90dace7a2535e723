"""Exact rest-to-rest minimum time, the A* heuristic and their minimum over the ways."""

from __future__ import annotations

import numpy as np
import pytest

from celltool.motion import bounds, ways
from celltool.motion.trajectory import SynchronizedTrapezoid

QT = np.array([1.0, -2.0, 0.5, 3.0, -0.2, 2.5])
V = np.array([2.0, 2.0, 2.5, 3.0, 3.0, 3.0])
A = np.array([5.0, 5.0, 6.0, 8.0, 8.0, 8.0])


def test_reference_check_value() -> None:
    # algorithms.md section 3: T* = 1.400 s, set by joint 2 (index 1): 2/2 + 2/5
    assert bounds.min_time(QT, V, A) == pytest.approx(1.4, abs=1e-12)
    per_joint = bounds.joint_min_time(np.abs(QT), V, A)
    assert int(np.argmax(per_joint)) == 1
    # joint 1: D = 1 >= v^2/a = 0.8, a trapezoid 1/2 + 2/5
    assert per_joint[0] == pytest.approx(0.9)
    # joint 3 (D = 0.5 < 2.5^2/6): triangle 2 sqrt(0.5 / 6)
    assert per_joint[2] == pytest.approx(2.0 * np.sqrt(0.5 / 6.0))


def test_infinite_limits() -> None:
    D = np.array([0.0, 2.0, 2.0, 2.0, np.inf])
    v = np.array([1.0, 4.0, np.inf, np.inf, 1.0])
    a = np.array([np.inf, np.inf, 2.0, np.inf, 1.0])
    np.testing.assert_allclose(bounds.joint_min_time(D, v, a), [0.0, 0.5, 2.0, 0.0, np.inf])
    with pytest.raises(ValueError, match="velocity"):
        bounds.joint_min_time(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="acceleration"):
        bounds.min_time(np.ones(2), np.ones(2), np.array([1.0, -1.0]))


def test_min_time_broadcasts_over_leading_axes() -> None:
    rng = np.random.default_rng(0)
    dq = rng.uniform(-4, 4, size=(3, 7, 6))
    out = bounds.min_time(dq, V, A)
    assert out.shape == (3, 7)
    assert out[2, 5] == pytest.approx(bounds.min_time(dq[2, 5], V, A))


def test_min_over_ways_equals_brute_force_and_bounds_heuristic() -> None:
    rng = np.random.default_rng(1)
    qs = rng.uniform(-6, 6, size=(4, 1, 6))
    qe = rng.uniform(-np.pi, np.pi, size=(1, 5, 6))
    fast = bounds.min_time_over_ways(qs, qe, V, A)
    h = bounds.astar_heuristic(qs, qe, V)
    assert fast.shape == (4, 5) and h.shape == (4, 5)
    for i in range(4):
        for j in range(5):
            ends = ways.extend(qs[i, 0], qe[0, j])
            per_way = bounds.min_time(ends - qs[i, 0], V, A)
            assert fast[i, j] == pytest.approx(per_way.min(), rel=1e-12)
            h_ways = bounds.velocity_bound(ends - qs[i, 0], V)
            assert h[i, j] == pytest.approx(h_ways.min(), rel=1e-12)
    assert np.all(h <= fast + 1e-12)


def test_heuristic_never_exceeds_exact_bound() -> None:
    rng = np.random.default_rng(2)
    dq = rng.uniform(-2 * np.pi, 2 * np.pi, size=(5000, 6))
    v = rng.uniform(0.5, 4.0, size=6)
    a = rng.uniform(1.0, 20.0, size=6)
    assert np.all(bounds.velocity_bound(dq, v) <= bounds.min_time(dq, v, a) + 1e-12)


def test_limits_restrict_the_ways_of_the_bound() -> None:
    qs = np.array([0.0, 3.0])
    qe = np.array([0.0, -3.0])  # shortest: +0.283 rad through pi, outside [-pi, pi]
    v, a = np.array([1.0, 1.0]), np.array([np.inf, np.inf])
    lo, hi = np.array([-np.inf, -np.pi]), np.array([np.inf, np.pi])
    assert bounds.min_time_over_ways(qs, qe, v, a) == pytest.approx(2 * np.pi - 6.0)
    assert bounds.min_time_over_ways(qs, qe, v, a, lo, hi) == pytest.approx(6.0)
    assert bounds.astar_heuristic(qs, qe, v, lo, hi) == pytest.approx(6.0)
    assert (
        bounds.min_time_over_ways(qs, np.array([0.0, 3.5]), v, a, np.array([-1, 2.0]), np.array([1, 3.2]))
        == np.inf
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bound_is_reached_by_the_synchronized_trapezoid(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-3, 3, size=6)
    q1 = q0 + rng.uniform(-2 * np.pi, 2 * np.pi, size=6)
    traj = SynchronizedTrapezoid(q0, q1, V, A)
    t_star = bounds.min_time(q1 - q0, V, A)
    assert traj.duration == pytest.approx(t_star)
    t = np.linspace(0.0, traj.duration, 20001)
    q, qd, qdd = traj.sample(t)
    np.testing.assert_allclose(q[0], q0, atol=1e-12)
    np.testing.assert_allclose(q[-1], q1, atol=1e-9)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-9)
    assert np.all(np.abs(qd) <= V * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= A * (1 + 1e-9))
    # positions are the integral of the velocities (trapezoid rule on a fine grid)
    dt = t[1] - t[0]
    integ = q0 + np.vstack([np.zeros(6), np.cumsum(0.5 * (qd[1:] + qd[:-1]) * dt, axis=0)])
    np.testing.assert_allclose(integ, q, atol=1e-6)

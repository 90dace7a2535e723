"""The spline bound of VP-STO's duration: never above what any VP-STO spline takes, and nearly tight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from celltool.motion.bounds import min_time
from celltool.motion.vpsto import VPSTOOptions, exact_duration, optimize
from celltool.motion.vpsto_bound import spline_duration_bound


@pytest.mark.parametrize("n_via", [2, 4, 5])
def test_no_spline_is_faster_than_the_bound(n_via: int) -> None:
    rng = np.random.default_rng(n_via)
    v = np.array([2.0, 1.5, np.inf])
    a = np.array([5.0, np.inf, 4.0])
    worst = math.inf
    for _ in range(60):
        q0 = rng.normal(size=3)
        qT = q0 + rng.normal(size=3) * rng.choice([0.01, 0.3, 3.0])
        W = np.zeros((400, n_via + 3, 3))
        W[:, 0], W[:, n_via] = q0, qT
        straight = q0 + np.linspace(0.0, 1.0, n_via + 1)[1:-1, None] * (qT - q0)
        W[:, 1:n_via] = straight + rng.normal(size=(400, n_via - 1, 3)) * rng.choice([1e-3, 0.05, 0.5])
        T = exact_duration(W, v, a, floor=0.0)
        worst = min(worst, float(np.min(T / spline_duration_bound(qT - q0, v, a, n_via))))
    assert worst >= 1.0


def test_the_bound_is_nearly_reached_and_above_the_bang_bang_bound() -> None:
    """One joint, four segments: the best spline found by Nelder-Mead lies within 0.5 % of the bound;
    without a velocity limit the bound is sqrt(beta / 4) above T* = 2 sqrt(D / a), with the least node
    curvature beta = 48 / 11 of a unit spline of four segments."""
    from scipy.optimize import minimize

    n_via, a = 4, np.array([5.0])
    for v, D in ((np.array([np.inf]), 0.7), (np.array([2.0]), 3.0)):

        def duration(y: np.ndarray, v: np.ndarray = v, D: float = D) -> float:
            W = np.zeros((1, n_via + 3, 1))
            W[0, n_via, 0] = D
            W[0, 1:n_via, 0] = y
            return float(exact_duration(W, v, a, floor=0.0)[0])

        rng = np.random.default_rng(0)
        straight = np.linspace(0.0, D, n_via + 1)[1:-1]
        best = min(
            minimize(
                duration,
                straight + rng.normal(size=n_via - 1) * 0.05 * D,
                method="Nelder-Mead",
                options={"xatol": 1e-10, "fatol": 1e-12},
            ).fun
            for _ in range(8)
        )
        bound = float(spline_duration_bound(np.array([D]), v, a, n_via))
        assert bound <= best <= bound * 1.005
    t_star = float(min_time(np.array([0.7]), np.array([np.inf]), a))
    ratio = float(spline_duration_bound(np.array([0.7]), np.array([np.inf]), a, n_via)) / t_star
    assert ratio == pytest.approx(math.sqrt(12.0 / 11.0), rel=1e-4)


def test_vpsto_results_respect_the_bound_and_reach_it_in_free_space() -> None:
    v, a = np.array([1.5, 2.0]), np.array([6.0, 3.0])
    opts = VPSTOOptions(n_via=4, n_eval=20, pop_size=10, max_iter=80)
    q0, qT = np.array([0.2, -0.4]), np.array([1.4, 0.9])
    res = optimize(
        q0, qT, v, a, lambda Q, Qd, Qdd: np.zeros(Q.shape[0], dtype=bool), opts, np.random.default_rng(0)
    )
    bound = float(spline_duration_bound(qT - q0, v, a, 4))
    assert res.valid and bound <= res.T <= bound * 1.03
    assert bound > float(min_time(qT - q0, v, a)) * 1.02


def test_zero_moves_and_bad_segment_counts() -> None:
    v, a = np.ones(2), np.ones(2)
    np.testing.assert_array_equal(spline_duration_bound(np.zeros((3, 2)), v, a, 5), np.zeros(3))
    with pytest.raises(ValueError, match="n_via"):
        spline_duration_bound(np.ones(2), v, a, 1)

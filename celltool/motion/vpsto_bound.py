"""A lower bound of the duration of every VP-STO motion, tighter than the exact bound ``T*``.

VP-STO (:mod:`celltool.motion.vpsto`) moves each joint along a clamped cubic spline with ``N = n_via``
equal segments and zero end slopes, and its duration is the smallest ``T`` that keeps every joint within
its limits (:func:`celltool.motion.vpsto.exact_duration`):
``T = max_j max(D_j alpha(u_j) / v_j, sqrt(D_j beta(u_j) / a_j))``, where ``u_j`` is joint j's spline
scaled to go from 0 to 1 (``D_j`` the joint's distance), ``alpha(u) = max_s |u'(s)|`` and
``beta(u) = max_n |u''(s_n)|`` (at the nodes, where the piecewise linear second derivative peaks). The
joints' shapes are independent, so no spline of this family, whatever its via-points (and whatever
obstacles it avoids), is faster than ``max_j T_spline(D_j)`` with

    T_spline(D) = min over unit shapes u of max(D alpha(u) / v, sqrt(D beta(u) / a)).

Unlike the bang-bang motion behind ``T*``, a cubic spline cannot switch its acceleration at once, so
``T_spline`` exceeds ``T_j(D)`` (:func:`celltool.motion.bounds.joint_min_time`); by 4-10 % on the ways of
a palletization plan with 4 or 5 segments (measured).

Computation (:func:`spline_front`, once per ``N``): the Pareto front ``beta_min(A) = min {beta(u) :
alpha(u) <= A}`` is a linear program over the ``N - 1`` interior nodes (the spline, its slope and its
node curvatures are linear in them). The velocity constraint is imposed at the nodes and at a fine grid
of phases only, a relaxation, so the computed front lies on or below the true one. On a grid
``A_0 = 1 < A_1 < .. < A_K`` (no unit shape has ``alpha < 1``), a shape with ``alpha`` in
``[A_k, A_k+1]`` has ``beta >= beta_min(A_k+1)``, hence

    T_spline(D) >= min_k max(D A_k / v, sqrt(D beta_min(A_k+1) / a))

(``beta_min(A_K+1)`` is the unconstrained minimum). The front is lowered by a relative margin of
:data:`LP_MARGIN` against the solver's tolerances. :func:`spline_duration_bound` evaluates the bound for
whole arrays of moves; it is never above the duration VP-STO returns for a move (tested against
:func:`celltool.motion.vpsto.exact_duration` on random splines).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

#: Relative margin by which the computed front is lowered (far above the LP solver's tolerances, far
#: below what the bound gains over ``T*``).
LP_MARGIN = 1e-4
#: Grid of the front: this many velocity caps ``A_k``, geometrically spaced from 1 to the velocity peak
#: of the shape of least curvature.
FRONT_POINTS = 48
#: Phases per segment at which the velocity constraint is imposed.
PHASES_PER_SEGMENT = 100


def _linprog_min(c: np.ndarray, A_ub: np.ndarray, b_ub: np.ndarray) -> tuple[float, np.ndarray | None]:
    from scipy.optimize import linprog

    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * c.shape[0], method="highs")
    if res.status != 0:
        return np.inf, None
    return float(res.fun), np.asarray(res.x, dtype=float)


@lru_cache(maxsize=16)
def spline_front(n_via: int) -> tuple[np.ndarray, np.ndarray]:
    """The grid of the lower bound of unit VP-STO splines with ``n_via`` segments.

    Returns:
        ``(A, B)``: (K,) velocity caps ``A_k`` (ascending, ``A_0 = 1``) and (K,) curvature floors
        ``B_k`` (non-increasing, inf where no unit shape reaches the cap): every unit shape with
        ``alpha(u) >= A_k`` and ``alpha(u) <= A_k+1`` (any ``alpha >= A_k`` for the last k) has
        ``beta(u) >= B_k``. Read-only arrays.
    """
    from celltool.motion.vpsto import _node_maps, spline_maps

    N = int(n_via)
    if N < 2:
        raise ValueError(f"the spline bound needs n_via >= 2, got {n_via}")
    _, Gm, _, Gd = _node_maps(N)
    dense = spline_maps(N, N * PHASES_PER_SEGMENT + 1)
    fixed = np.zeros(N + 3)
    fixed[N] = 1.0  # y_0 = 0, y_N = 1, m_0 = m_N = 0
    free = np.arange(1, N)
    slope = np.vstack([dense.dphi, Gd])
    S, s0 = slope[:, free], slope @ fixed
    M, m0 = Gm[:, free], Gm @ fixed
    # variables: the N - 1 interior nodes and beta; minimize beta subject to |M y + m0| <= beta (and
    # |S y + s0| <= A for a velocity cap A)
    c = np.zeros(N)
    c[-1] = 1.0
    col = -np.ones((M.shape[0], 1))
    acc_rows = np.vstack([np.hstack([M, col]), np.hstack([-M, col])])
    acc_rhs = np.concatenate([-m0, m0])
    vel_rows = np.vstack(
        [np.hstack([S, np.zeros((S.shape[0], 1))]), np.hstack([-S, np.zeros((S.shape[0], 1))])]
    )
    beta_inf, x = _linprog_min(c, acc_rows, acc_rhs)
    if x is None:  # unreachable: the minimum-curvature shape always exists
        raise RuntimeError(f"no unit spline with {N} segments")
    a_sat = float(np.abs(S @ x[:-1] + s0).max())
    caps = np.geomspace(1.0, max(a_sat, 1.0 + 1e-6), FRONT_POINTS)
    floors = np.empty(FRONT_POINTS)
    for k, cap in enumerate(caps):
        vel_rhs = np.concatenate([cap - s0, cap + s0])
        floors[k], _ = _linprog_min(c, np.vstack([acc_rows, vel_rows]), np.concatenate([acc_rhs, vel_rhs]))
    # B_k = beta_min(A_k+1); the last one the unconstrained minimum
    B = np.append(floors[1:], beta_inf) * (1.0 - LP_MARGIN)
    A = caps.copy()
    A.setflags(write=False)
    B.setflags(write=False)
    return A, B


def spline_duration_bound(dq: np.ndarray, v: np.ndarray, a: np.ndarray, n_via: int) -> np.ndarray:
    """A lower bound of the duration of every rest-to-rest VP-STO spline with ``n_via`` segments.

    Args:
        dq: (..., nq) joint increments [rad] (signs are ignored).
        v: (nq,) velocity limits [rad/s] (inf allowed).
        a: (nq,) acceleration limits [rad/s^2] (inf allowed).
        n_via: the VP-STO segments N (``VPSTOOptions.n_via``), at least 2.

    Returns:
        (...) bounds [s]: ``max_j min_k max(D_j A_k / v_j, sqrt(D_j B_k / a_j))`` over the grid of
        :func:`spline_front` (0 for a zero move; it ignores VP-STO's duration floor).
    """
    A, B = spline_front(int(n_via))
    D = np.abs(np.asarray(dq, dtype=float))[..., None]  # (..., nq, 1)
    v = np.asarray(v, dtype=float)[:, None]
    a = np.asarray(a, dtype=float)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        t_vel = np.where(np.isfinite(v), D * A / v, 0.0)
        t_acc = np.where(np.isfinite(a) & (D > 0.0), np.sqrt(D * B / a), 0.0)
    t = np.maximum(t_vel, t_acc).min(axis=-1)  # (..., nq)
    t = np.where(D[..., 0] == 0.0, 0.0, t)
    return t.max(axis=-1) if t.shape[-1] else np.zeros(t.shape[:-1])

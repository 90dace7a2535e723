"""Compiled kernel of the batched IK (numba, cached machine code, no Python per seed or iteration).

:class:`celltool.motion.ik.InverseKinematics` with ``backend="compiled"`` (the default) runs the damped
least-squares iteration of every row of its stacked problem (poses x alternative frames x seeds) with
:func:`dls_kernel`, and verifies the final rows with :func:`error_kernel`. They compute what the numpy
reference path computes, with the same formulas:

1. forward kinematics of the chain, ``A_i = Rp_i + sin q M1_i + (1 - cos q) M2_i``, ``p_{i+1} = p_i +
   R_i pp_i``, ``R_{i+1} = R_i A_i`` (as :class:`celltool.motion.kinematics.SerialChain`);
2. the 6D error ``e = (p_d - p, log3(R_d R^T))`` with the same SO(3) logarithm (the branch near pi
   included) and the error Jacobian ``J_e = [J_v; Jr^-1(phi) J_w]``;
3. the damped step ``dq = J_e^T (J_e J_e^T + lambda I)^-1 e``, scaled down to ``max_step``, then wrapped
   to [-pi, pi);
4. the same exit rules per row: a row stops when its error is below the polishing tolerance, or when it
   has not improved by 10 % within ``patience`` iterations while still above ``tol``, or after
   ``max_iter`` iterations.

**One row at a time.** Every row (one seed of one frame) iterates on its own from its seed to its exit,
in scalar code with its kinematics in a few small work arrays: a row that converges in 5 iterations costs
5 iterations, whatever the other rows do (the early exit per row of the numpy path, without its
compaction of the batch). The rows are independent, so the results do not depend on how the rows are
batched.

Arithmetic. The 6x6 system is solved by Cholesky (it is symmetric positive definite for ``lambda > 0``;
the numpy path uses LU, ``np.linalg.solve``); sines and cosines come from the fdlibm port of the checker
(:func:`celltool.motion.check_compiled._sincos1m_scalar`, within 1 ulp of the C library). The
iterates therefore agree with the numpy path to rounding (about 1e-15 rad per step). A converging row
contracts such differences, so both paths return the same solutions to well within the deduplication
tolerance; a row that wanders for many steps before it converges can in rare cases amplify them and end
in another solution family (the tests measure how often: the solution sets of the two paths agree for
almost every pose). With ``lambda = 0`` a singular system stops its row (the numpy path would take a
huge step and scale it down).

The kernels are compiled once per machine and cached next to this module (``cache=True``; numba's cache
directory rules apply, e.g. ``NUMBA_CACHE_DIR``); they release the GIL (``nogil=True``). The first call
in a fresh environment compiles them (a few seconds, once).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from celltool.motion.check_compiled import _sincos1m_scalar

#: Compiled once per machine and cached (no compile on a later start), GIL released, IEEE arithmetic.
_jit: Any = njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
_inline: Any = njit(inline="always", cache=True, nogil=True, fastmath=False)

_PI = np.pi
_TWO_PI = 2.0 * np.pi


@_inline
def _wrap(x):  # type: ignore[no-untyped-def]
    """((x + pi) mod 2 pi) - pi with Python's (and numpy's) floating mod, in [-pi, pi)."""
    m = (x + _PI) % _TWO_PI
    if m == _TWO_PI:  # fmod of a tiny negative number plus 2 pi rounds to 2 pi: numpy gives 0
        m = 0.0
    return m - _PI


@_inline
def _log3(R, phi):  # type: ignore[no-untyped-def]
    """phi <- the rotation vector of the 3x3 rotation R (celltool.motion.ik.log3, the same branches)."""
    s0 = 0.5 * (R[2, 1] - R[1, 2])
    s1 = 0.5 * (R[0, 2] - R[2, 0])
    s2 = 0.5 * (R[1, 0] - R[0, 1])
    c = 0.5 * (((R[0, 0] + R[1, 1]) + R[2, 2]) - 1.0)
    sn = np.sqrt((s0 * s0 + s1 * s1) + s2 * s2)
    theta = np.arctan2(sn, c)
    factor = theta / sn if sn > 1e-12 else 1.0
    phi[0] = s0 * factor
    phi[1] = s1 * factor
    phi[2] = s2 * factor
    if c < -0.99:
        # theta close to pi: the axis from R + R^T = 2 (cos I + (1 - cos) a a^T), its largest diagonal
        den = 1.0 - c
        d0 = (R[0, 0] - c) / den
        d1 = (R[1, 1] - c) / den
        d2 = (R[2, 2] - c) / den
        col = 0
        if d1 > d0:
            col = 1
        if d2 > max(d0, d1):
            col = 2
        dd = d0 if col == 0 else (d1 if col == 1 else d2)
        norm = np.sqrt(max(dd, 1e-300))
        a0 = ((0.5 * (R[0, col] + R[col, 0]) - (c if col == 0 else 0.0)) / den) / norm
        a1 = ((0.5 * (R[1, col] + R[col, 1]) - (c if col == 1 else 0.0)) / den) / norm
        a2 = ((0.5 * (R[2, col] + R[col, 2]) - (c if col == 2 else 0.0)) / den) / norm
        sign = -1.0 if (a0 * s0 + a1 * s1) + a2 * s2 < 0.0 else 1.0
        phi[0] = a0 * (sign * theta)
        phi[1] = a1 * (sign * theta)
        phi[2] = a2 * (sign * theta)


@_inline
def _tip(q, nq, Rp, pp, M1, M2, tip_joint, tip_R, tip_p, Rw, pw, Rt, pt):  # type: ignore[no-untyped-def]
    """World frames Rw (nq + 1, 3, 3), pw (nq + 1, 3) of the joints and the tip pose Rt, pt of q."""
    for a in range(3):
        for b in range(3):
            Rw[0, a, b] = 1.0 if a == b else 0.0
        pw[0, a] = 0.0
    for i in range(nq):
        s, c1 = _sincos1m_scalar(q[i])
        for a in range(3):
            pw[i + 1, a] = pw[i, a] + ((Rw[i, a, 0] * pp[i, 0] + Rw[i, a, 1] * pp[i, 1]) + Rw[i, a, 2] * pp[i, 2])
        a00 = Rp[i, 0, 0] + M1[i, 0, 0] * s + M2[i, 0, 0] * c1
        a01 = Rp[i, 0, 1] + M1[i, 0, 1] * s + M2[i, 0, 1] * c1
        a02 = Rp[i, 0, 2] + M1[i, 0, 2] * s + M2[i, 0, 2] * c1
        a10 = Rp[i, 1, 0] + M1[i, 1, 0] * s + M2[i, 1, 0] * c1
        a11 = Rp[i, 1, 1] + M1[i, 1, 1] * s + M2[i, 1, 1] * c1
        a12 = Rp[i, 1, 2] + M1[i, 1, 2] * s + M2[i, 1, 2] * c1
        a20 = Rp[i, 2, 0] + M1[i, 2, 0] * s + M2[i, 2, 0] * c1
        a21 = Rp[i, 2, 1] + M1[i, 2, 1] * s + M2[i, 2, 1] * c1
        a22 = Rp[i, 2, 2] + M1[i, 2, 2] * s + M2[i, 2, 2] * c1
        for a in range(3):
            r0, r1, r2 = Rw[i, a, 0], Rw[i, a, 1], Rw[i, a, 2]
            Rw[i + 1, a, 0] = (r0 * a00 + r1 * a10) + r2 * a20
            Rw[i + 1, a, 1] = (r0 * a01 + r1 * a11) + r2 * a21
            Rw[i + 1, a, 2] = (r0 * a02 + r1 * a12) + r2 * a22
    j = tip_joint
    for a in range(3):
        r0, r1, r2 = Rw[j, a, 0], Rw[j, a, 1], Rw[j, a, 2]
        for b in range(3):
            Rt[a, b] = (r0 * tip_R[0, b] + r1 * tip_R[1, b]) + r2 * tip_R[2, b]
        pt[a] = pw[j, a] + ((r0 * tip_p[0] + r1 * tip_p[1]) + r2 * tip_p[2])


@_inline
def _error(Rd, pd, Rt, pt, Rerr, e):  # type: ignore[no-untyped-def]
    """e (6,) <- (pd - pt, log3(Rd Rt^T)); returns e . e."""
    for a in range(3):
        for b in range(3):
            Rerr[a, b] = (Rd[a, 0] * Rt[b, 0] + Rd[a, 1] * Rt[b, 1]) + Rd[a, 2] * Rt[b, 2]
    for a in range(3):
        e[a] = pd[a] - pt[a]
    _log3(Rerr, e[3:])
    total = 0.0
    for a in range(6):
        total += e[a] * e[a]
    return total


@_inline
def _jacobian(nq, axes, tip_joint, Rw, pw, pt, e, J):  # type: ignore[no-untyped-def]
    """J (6, nq) <- the error Jacobian [J_v; Jr^-1(phi) J_w] (de/dq = -J), phi = e[3:]."""
    p0, p1, p2 = e[3], e[4], e[5]
    theta = np.sqrt((p0 * p0 + p1 * p1) + p2 * p2)
    if theta < 1e-4:
        coef = 1.0 / 12.0 + theta * theta / 720.0
    else:
        half = 0.5 * theta
        coef = 1.0 / (theta * theta) - np.cos(half) / (2.0 * theta * np.sin(half))
    # Jr^-1 = I + S / 2 + coef S^2, S = skew(phi)
    s01, s02, s12 = -p2, p1, -p0
    q00 = -(p1 * p1 + p2 * p2)
    q11 = -(p0 * p0 + p2 * p2)
    q22 = -(p0 * p0 + p1 * p1)
    q01, q02, q12 = p0 * p1, p0 * p2, p1 * p2
    j00 = 1.0 + coef * q00
    j11 = 1.0 + coef * q11
    j22 = 1.0 + coef * q22
    j01 = 0.5 * s01 + coef * q01
    j10 = -0.5 * s01 + coef * q01
    j02 = 0.5 * s02 + coef * q02
    j20 = -0.5 * s02 + coef * q02
    j12 = 0.5 * s12 + coef * q12
    j21 = -0.5 * s12 + coef * q12
    for i in range(nq):
        if i >= tip_joint:
            for a in range(6):
                J[a, i] = 0.0
            continue
        w0 = (Rw[i + 1, 0, 0] * axes[i, 0] + Rw[i + 1, 0, 1] * axes[i, 1]) + Rw[i + 1, 0, 2] * axes[i, 2]
        w1 = (Rw[i + 1, 1, 0] * axes[i, 0] + Rw[i + 1, 1, 1] * axes[i, 1]) + Rw[i + 1, 1, 2] * axes[i, 2]
        w2 = (Rw[i + 1, 2, 0] * axes[i, 0] + Rw[i + 1, 2, 1] * axes[i, 1]) + Rw[i + 1, 2, 2] * axes[i, 2]
        r0 = pt[0] - pw[i + 1, 0]
        r1 = pt[1] - pw[i + 1, 1]
        r2 = pt[2] - pw[i + 1, 2]
        J[0, i] = w1 * r2 - w2 * r1
        J[1, i] = w2 * r0 - w0 * r2
        J[2, i] = w0 * r1 - w1 * r0
        J[3, i] = (j00 * w0 + j01 * w1) + j02 * w2
        J[4, i] = (j10 * w0 + j11 * w1) + j12 * w2
        J[5, i] = (j20 * w0 + j21 * w1) + j22 * w2


@_inline
def _step(nq, J, e, damping, max_step, A, x, dq):  # type: ignore[no-untyped-def]
    """dq <- J^T (J J^T + damping I)^-1 e scaled to max_step (Cholesky); False when the system is singular."""
    for a in range(6):
        for b in range(a + 1):
            t = 0.0
            for i in range(nq):
                t += J[a, i] * J[b, i]
            A[a, b] = t + (damping if a == b else 0.0)
    # Cholesky A = L L^T in the lower triangle, then L y = e, L^T x = y
    for a in range(6):
        d = A[a, a]
        for k in range(a):
            d -= A[a, k] * A[a, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        A[a, a] = d
        for b in range(a + 1, 6):
            t = A[b, a]
            for k in range(a):
                t -= A[b, k] * A[a, k]
            A[b, a] = t / d
    for a in range(6):
        t = e[a]
        for k in range(a):
            t -= A[a, k] * x[k]
        x[a] = t / A[a, a]
    for a in range(5, -1, -1):
        t = x[a]
        for k in range(a + 1, 6):
            t -= A[k, a] * x[k]
        x[a] = t / A[a, a]
    biggest = 0.0
    for i in range(nq):
        t = 0.0
        for a in range(6):
            t += J[a, i] * x[a]
        dq[i] = t
        biggest = max(biggest, abs(t))
    scale = min(1.0, max_step / max(biggest, 1e-300))
    for i in range(nq):
        dq[i] *= scale
    return True


@_jit
def dls_kernel(Q, Rd, pd, steps, chain, settings):  # type: ignore[no-untyped-def]
    """Run the DLS iteration of every row of Q (B, nq) in place, towards Rd (B, 3, 3), pd (B, 3).

    chain: (Rp, pp, M1, M2, axes, tip_joint, tip_R, tip_p); settings: (max_iter, patience, tol, polish,
    damping, max_step), patience already max_iter + 1 when disabled. steps (B,) <- the steps each row took
    (its problem-iterations).
    """
    Rp, pp, M1, M2, axes, tip_joint, tip_R, tip_p = chain
    max_iter, patience, tol, polish, damping, max_step = settings
    B, nq = Q.shape
    Rw = np.empty((nq + 1, 3, 3))
    pw = np.empty((nq + 1, 3))
    Rt = np.empty((3, 3))
    pt = np.empty(3)
    Rerr = np.empty((3, 3))
    e = np.empty(6)
    J = np.empty((6, nq))
    A = np.empty((6, 6))
    x = np.empty(6)
    dq = np.empty(nq)
    q = np.empty(nq)
    tol2 = tol * tol
    polish2 = polish * polish
    for r in range(B):
        for i in range(nq):
            q[i] = _wrap(Q[r, i])
        best = np.inf
        since = 0
        done = 0
        while done < max_iter:
            _tip(q, nq, Rp, pp, M1, M2, tip_joint, tip_R, tip_p, Rw, pw, Rt, pt)
            err2 = _error(Rd[r], pd[r], Rt, pt, Rerr, e)
            if err2 < 0.81 * best:  # the error norm fell by 10 %
                best = err2
                since = 0
            else:
                since += 1
            if not (err2 >= polish2 and (since < patience or err2 < tol2)):
                break  # polished, or stalled above the tolerance (an unreachable family)
            _jacobian(nq, axes, tip_joint, Rw, pw, pt, e, J)
            if not _step(nq, J, e, damping, max_step, A, x, dq):
                break
            for i in range(nq):
                q[i] = _wrap(q[i] + dq[i])
            done += 1
        for i in range(nq):
            Q[r, i] = q[i]
        steps[r] = done


@_jit
def error_kernel(Q, Rd, pd, out, chain):  # type: ignore[no-untyped-def]
    """out (B, 6) <- the 6D errors of the rows of Q against Rd, pd (the verification by forward kinematics)."""
    Rp, pp, M1, M2, axes, tip_joint, tip_R, tip_p = chain
    B, nq = Q.shape
    Rw = np.empty((nq + 1, 3, 3))
    pw = np.empty((nq + 1, 3))
    Rt = np.empty((3, 3))
    pt = np.empty(3)
    Rerr = np.empty((3, 3))
    e = np.empty(6)
    for r in range(B):
        _tip(Q[r], nq, Rp, pp, M1, M2, tip_joint, tip_R, tip_p, Rw, pw, Rt, pt)
        _error(Rd[r], pd[r], Rt, pt, Rerr, e)
        for a in range(6):
            out[r, a] = e[a]


def chain_tables(chain: Any) -> tuple[Any, ...]:
    """The kernels' tables of a :class:`celltool.motion.kinematics.SerialChain` (contiguous float64)."""
    c = np.ascontiguousarray
    f8 = np.float64
    return (
        c(chain._Rp, f8),
        c(chain._pp, f8),
        c(chain._M1, f8),
        c(chain._M2, f8),
        c(chain.axes, f8),
        int(chain.tip_joint),
        c(chain._tip_R, f8),
        c(chain._tip_p, f8),
    )

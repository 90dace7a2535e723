"""Compiled kernel of the batched IK (numba, cached machine code, no Python per seed or iteration).

:class:`celltool.motion.ik.InverseKinematics` with ``backend="compiled"`` (the default) runs the damped
least-squares iteration of every row of its stacked problem (poses x alternative frames x seeds) with
:func:`dls_kernel`, and verifies the final rows with :func:`error_kernel`. They compute what the numpy
reference path computes, with the same formulas:

1. forward kinematics of the chain, ``A_i = Rp_i + sin q M1_i + (1 - cos q) M2_i``, ``p_{i+1} = p_i +
   R_i pp_i``, ``R_{i+1} = R_i A_i`` (as :class:`celltool.motion.kinematics.SerialChain`; the checker's
   kernel :func:`celltool.motion.check_compiled._chain_frames` on the lanes' rows);
2. the 6D error ``e = (p_d - p, log3(R_d R^T))`` with the same SO(3) logarithm (the branch near pi
   included) and the error Jacobian ``J_e = [J_v; Jr^-1(phi) J_w]``;
3. the damped step ``dq = J_e^T (J_e J_e^T + lambda I)^-1 e``, scaled down to ``max_step``, then wrapped
   to [-pi, pi);
4. the same exit rules per row: a row stops when its error is below the polishing tolerance, or when it
   has not improved by 10 % within ``patience`` iterations while still above ``tol``, or after
   ``max_iter`` iterations.

**Lanes.** The rows run in the :data:`NB` lanes of a block: every quantity of a lane (a sine, an entry
of a frame's rotation, of the Jacobian, of the Cholesky factor) is a row of NB numbers in one workspace,
indexed by unsigned integers as in :mod:`celltool.motion.check_compiled`. Each row iterates on its own
from its seed to its exit; when a row exits, its lane takes the next row of the batch at once (and
skips the step of that round), so a row that converges in 5 iterations costs 5 iterations whatever the
other rows do (the early exit per row of the numpy path, without its compaction of the batch). The rows
are independent, so the results do not depend on how the rows are batched.

**Deduplication.** :func:`dedupe_kernel` is the greedy deduplication of the post-processing (and of
:func:`celltool.planning.context.dedupe_wrapped`) with the same decisions, a row compared with the kept
rows only; the post-processing of the numpy backend keeps its numpy version.

Arithmetic. The 6x6 system is solved by Cholesky (it is symmetric positive definite for ``lambda > 0``;
the numpy path uses LU, ``np.linalg.solve``); sines and cosines come from the fdlibm port of the checker
(:func:`celltool.motion.check_compiled._sincos1m_scalar`, within 1 ulp of the C library). The
iterates therefore agree with the numpy path to rounding (about 1e-15 rad per step). A converging row
contracts such differences, so both paths return the same solutions to well within the deduplication
tolerance; a row that wanders for many steps before it converges can in rare cases amplify them and end
in another solution family (on the tests' random chains every converged row ends within 4e-13 rad of
the numpy path's and every solution set agrees). With ``lambda = 0`` a singular system stops its row (the numpy path would take a
huge step and scale it down).

The kernels are compiled once per machine and cached next to this module (``cache=True``; numba's cache
directory rules apply, e.g. ``NUMBA_CACHE_DIR``); they release the GIL (``nogil=True``). The first call
in a fresh environment compiles them (about 20 s of CPU on this machine, once). The lane loops compile
mostly to scalar code (LLVM unrolls them rather than vectorizing); the gain over the numpy path is the
removal of its per-iteration array overhead.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from celltool.motion.check_compiled import _chain_frames, _sincos1m_scalar

#: Compiled once per machine and cached (no compile on a later start), GIL released, IEEE arithmetic.
_jit: Any = njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
_inline: Any = njit(inline="always", cache=True, nogil=True, fastmath=False)

_PI = np.pi
_TWO_PI = 2.0 * np.pi


@_inline
def _wrap(x):  # type: ignore[no-untyped-def]
    """((x + pi) mod 2 pi) - pi with Python's (and numpy's) floating mod, in [-pi, pi)."""
    y = x + _PI
    if 0.0 <= y < _TWO_PI:  # the mod of y is y itself (the sign of a zero is lost in - pi): no fmod
        return y - _PI
    m = y % _TWO_PI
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
            pw[i + 1, a] = pw[i, a] + (
                (Rw[i, a, 0] * pp[i, 0] + Rw[i, a, 1] * pp[i, 1]) + Rw[i, a, 2] * pp[i, 2]
            )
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


#: Rows iterated side by side (the lanes of a block).
NB = 16
#: Unsigned workspace indices (as in :mod:`celltool.motion.check_compiled`: they keep the lane loops SIMD).
U = np.uint64


@_jit
def dls_kernel(Q, Rd, pd, steps, chain, settings):  # type: ignore[no-untyped-def]
    """Run the DLS iteration of every row of Q (B, nq) in place, towards Rd (B, 3, 3), pd (B, 3).

    chain: (Rp, pp, M1, M2, axes, tip_joint, tip_R, tip_p); settings: (max_iter, patience, tol, polish,
    damping, max_step), patience already max_iter + 1 when disabled. steps (B,) <- the steps each row took
    (its problem-iterations). The rows run in the NB lanes of a block, every quantity a row of NB numbers;
    a lane whose row exits takes the next row (see the module docstring).
    """
    Rp, pp, M1, M2, axes, tip_joint, tip_R, tip_p = chain
    max_iter, patience, tol, polish, damping, max_step = settings
    B, nq = Q.shape
    tol2 = tol * tol
    polish2 = polish * polish
    q = np.zeros(nq * NB)
    lay, rows = _layout(nq)
    W = np.zeros(rows * NB)
    D = np.zeros(12 * NB)  # the lane's desired rotation (row-major) and position
    err2 = np.empty(NB)
    row = np.full(NB, -1, np.int64)
    best = np.full(NB, np.inf)
    since = np.zeros(NB, np.int64)
    done = np.zeros(NB, np.int64)
    hold = np.zeros(NB, np.bool_)  # the lane's q must not move this round (a new row, an idle lane)
    stop = np.zeros(NB, np.bool_)  # the lane's system was singular: its row leaves
    ok = np.empty(NB, np.bool_)
    nxt = 0
    active = 0
    for n in range(NB):
        if nxt < B:
            _load_lane(n, nxt, Q, Rd, pd, q, D, nq)
            row[n] = nxt
            nxt += 1
            active += 1
    while active > 0:
        _lanes_error(q, nq, Rp, pp, M1, M2, tip_joint, tip_R, tip_p, D, W, lay, err2)
        for n in range(NB):  # exits and refills, lane by lane
            hold[n] = False
            r = row[n]
            if r < 0:
                hold[n] = True
                continue
            leave = stop[n] or done[n] >= max_iter
            if not leave:
                e2 = err2[n]
                if e2 < 0.81 * best[n]:  # the error norm fell by 10 %
                    best[n] = e2
                    since[n] = 0
                else:
                    since[n] += 1
                leave = not (e2 >= polish2 and (since[n] < patience or e2 < tol2))
            if leave:
                for i in range(nq):
                    Q[r, i] = q[U(i * NB + n)]
                steps[r] = done[n]
                hold[n] = True
                stop[n] = False
                done[n] = 0
                since[n] = 0
                best[n] = np.inf
                if nxt < B:
                    _load_lane(n, nxt, Q, Rd, pd, q, D, nq)
                    row[n] = nxt
                    nxt += 1
                else:
                    row[n] = -1
                    active -= 1
        if active == 0:
            break
        _lanes_step(nq, axes, tip_joint, damping, max_step, W, lay, ok)
        dq = lay[10] * NB
        for n in range(NB):
            if not hold[n]:
                if ok[n]:
                    done[n] += 1
                else:
                    stop[n] = True
                    hold[n] = True
        for i in range(nq):
            for n in range(NB):
                k = U(i * NB + n)
                w = _wrap(q[k] + W[U(dq + i * NB + n)])
                q[k] = q[k] if hold[n] else w


@_jit
def _layout(nq):  # type: ignore[no-untyped-def]
    """The first row (in rows of NB) of each quantity in the workspace, and the workspace's rows.

    S, C: sin q and 1 - cos q (nq rows each); R, P: world rotations (row-major) and positions of the
    frames 0..nq; T: the tip rotation and position (12); E: the 6D error; JR: Jr^-1 of the rotation error
    (9); J: the error Jacobian (row a * nq + i); A: J J^T + damping I, then its Cholesky factor (36); X:
    the solution (6); DQ: the step (nq); AUX: 4 scratch rows.
    """
    S = 0
    C = S + nq
    R = C + nq
    P = R + 9 * (nq + 1)
    T = P + 3 * (nq + 1)
    E = T + 12
    JR = E + 6
    J = JR + 9
    A = J + 6 * nq
    X = A + 36
    DQ = X + 6
    AUX = DQ + nq
    return (S, C, R, P, T, E, JR, J, A, X, DQ, AUX), AUX + 4


@_inline
def _load_lane(n, r, Q, Rd, pd, q, D, nq):  # type: ignore[no-untyped-def]
    for i in range(nq):
        q[U(i * NB + n)] = _wrap(Q[r, i])
    for a in range(3):
        for b in range(3):
            D[U((3 * a + b) * NB + n)] = Rd[r, a, b]
        D[U((9 + a) * NB + n)] = pd[r, a]


@_jit
def _lanes_error(q, nq, Rp, pp, M1, M2, tip_joint, tip_R, tip_p, D, W, lay, err2):  # type: ignore[no-untyped-def]
    """Frames (rows R, P of W), the tip pose (T) and the 6D error (E, err2 <- e . e) of every lane: the
    arithmetic of :func:`_tip` and :func:`_error`."""
    S0, C0, R0, P0, T0, E0, _, _, _, _, _, X0 = lay
    for i in range(nq):
        for n in range(NB):
            s, c1 = _sincos1m_scalar(q[U(i * NB + n)])
            W[U((S0 + i) * NB + n)] = s
            W[U((C0 + i) * NB + n)] = c1
    _chain_frames(W, NB, nq, NB, Rp, pp, M1, M2, S0, C0, 1, R0, 9, P0, 3, 0, False)
    rj = R0 + 9 * tip_joint
    pj = P0 + 3 * tip_joint
    t00, t01, t02 = tip_R[0, 0], tip_R[0, 1], tip_R[0, 2]
    t10, t11, t12 = tip_R[1, 0], tip_R[1, 1], tip_R[1, 2]
    t20, t21, t22 = tip_R[2, 0], tip_R[2, 1], tip_R[2, 2]
    tx, ty, tz = tip_p[0], tip_p[1], tip_p[2]
    for a in range(3):
        for n in range(NB):
            u0 = W[U((rj + 3 * a) * NB + n)]
            u1 = W[U((rj + 3 * a + 1) * NB + n)]
            u2 = W[U((rj + 3 * a + 2) * NB + n)]
            W[U((T0 + 3 * a) * NB + n)] = (u0 * t00 + u1 * t10) + u2 * t20
            W[U((T0 + 3 * a + 1) * NB + n)] = (u0 * t01 + u1 * t11) + u2 * t21
            W[U((T0 + 3 * a + 2) * NB + n)] = (u0 * t02 + u1 * t12) + u2 * t22
            W[U((T0 + 9 + a) * NB + n)] = W[U((pj + a) * NB + n)] + ((u0 * tx + u1 * ty) + u2 * tz)
    # the rotation error Rd T^T: its skew part (AUX rows 0-2) and half its trace minus one (row 3)
    for n in range(NB):
        d0, d1, d2 = D[U(n)], D[U(NB + n)], D[U(2 * NB + n)]
        d3, d4, d5 = D[U(3 * NB + n)], D[U(4 * NB + n)], D[U(5 * NB + n)]
        d6, d7, d8 = D[U(6 * NB + n)], D[U(7 * NB + n)], D[U(8 * NB + n)]
        t0, t1, t2 = W[U(T0 * NB + n)], W[U((T0 + 1) * NB + n)], W[U((T0 + 2) * NB + n)]
        t3, t4, t5 = W[U((T0 + 3) * NB + n)], W[U((T0 + 4) * NB + n)], W[U((T0 + 5) * NB + n)]
        t6, t7, t8 = W[U((T0 + 6) * NB + n)], W[U((T0 + 7) * NB + n)], W[U((T0 + 8) * NB + n)]
        e00 = (d0 * t0 + d1 * t1) + d2 * t2
        e11 = (d3 * t3 + d4 * t4) + d5 * t5
        e22 = (d6 * t6 + d7 * t7) + d8 * t8
        e01 = (d0 * t3 + d1 * t4) + d2 * t5
        e10 = (d3 * t0 + d4 * t1) + d5 * t2
        e02 = (d0 * t6 + d1 * t7) + d2 * t8
        e20 = (d6 * t0 + d7 * t1) + d8 * t2
        e12 = (d3 * t6 + d4 * t7) + d5 * t8
        e21 = (d6 * t3 + d7 * t4) + d8 * t5
        W[U(X0 * NB + n)] = 0.5 * (e21 - e12)
        W[U((X0 + 1) * NB + n)] = 0.5 * (e02 - e20)
        W[U((X0 + 2) * NB + n)] = 0.5 * (e10 - e01)
        W[U((X0 + 3) * NB + n)] = 0.5 * (((e00 + e11) + e22) - 1.0)
    for a in range(3):
        for n in range(NB):
            W[U((E0 + a) * NB + n)] = D[U((9 + a) * NB + n)] - W[U((T0 + 9 + a) * NB + n)]
    Rerr = np.empty((3, 3))
    phi = np.empty(3)
    for n in range(NB):  # the logarithm itself (arctan2, the branch near pi) lane by lane
        s0 = W[U(X0 * NB + n)]
        s1 = W[U((X0 + 1) * NB + n)]
        s2 = W[U((X0 + 2) * NB + n)]
        c = W[U((X0 + 3) * NB + n)]
        if c < -0.99:
            for a in range(3):
                for b in range(3):
                    Rerr[a, b] = (
                        D[U(3 * a * NB + n)] * W[U((T0 + 3 * b) * NB + n)]
                        + D[U((3 * a + 1) * NB + n)] * W[U((T0 + 3 * b + 1) * NB + n)]
                    ) + D[U((3 * a + 2) * NB + n)] * W[U((T0 + 3 * b + 2) * NB + n)]
            _log3(Rerr, phi)
            for a in range(3):
                W[U((E0 + 3 + a) * NB + n)] = phi[a]
        else:
            sn = np.sqrt((s0 * s0 + s1 * s1) + s2 * s2)
            theta = np.arctan2(sn, c)
            factor = theta / sn if sn > 1e-12 else 1.0
            W[U((E0 + 3) * NB + n)] = s0 * factor
            W[U((E0 + 4) * NB + n)] = s1 * factor
            W[U((E0 + 5) * NB + n)] = s2 * factor
    for n in range(NB):
        err2[n] = 0.0
    for a in range(6):
        for n in range(NB):
            v = W[U((E0 + a) * NB + n)]
            err2[n] += v * v


@_jit
def _lanes_step(nq, axes, tip_joint, damping, max_step, W, lay, ok):  # type: ignore[no-untyped-def]
    """The error Jacobian J = [J_v; Jr^-1(phi) J_w] (de/dq = -J) and the damped step
    DQ = J^T (J J^T + damping I)^-1 e, scaled to max_step, of every lane (Cholesky); ok <- False where the
    system is singular."""
    _, _, R0, P0, T0, E0, JR, J0, A0, X0, DQ, AUX = lay
    for n in range(NB):  # Jr^-1 = I + S / 2 + coef S^2 of phi = e[3:]
        p0 = W[U((E0 + 3) * NB + n)]
        p1 = W[U((E0 + 4) * NB + n)]
        p2 = W[U((E0 + 5) * NB + n)]
        theta = np.sqrt((p0 * p0 + p1 * p1) + p2 * p2)
        # the closed form at a safe angle where the series is used: an unused lane (theta 0) must not divide
        # by zero (numba raises ZeroDivisionError); for theta >= 1e-4 the numbers are the closed form's
        ts = theta if theta >= 1e-4 else 1.0
        sh, c1h = _sincos1m_scalar(0.5 * ts)
        big = 1.0 / (ts * ts) - (1.0 - c1h) / (2.0 * ts * sh)
        coef = 1.0 / 12.0 + theta * theta / 720.0 if theta < 1e-4 else big
        q01, q02, q12 = p0 * p1, p0 * p2, p1 * p2
        W[U(JR * NB + n)] = 1.0 - coef * (p1 * p1 + p2 * p2)
        W[U((JR + 4) * NB + n)] = 1.0 - coef * (p0 * p0 + p2 * p2)
        W[U((JR + 8) * NB + n)] = 1.0 - coef * (p0 * p0 + p1 * p1)
        W[U((JR + 1) * NB + n)] = -0.5 * p2 + coef * q01
        W[U((JR + 3) * NB + n)] = 0.5 * p2 + coef * q01
        W[U((JR + 2) * NB + n)] = 0.5 * p1 + coef * q02
        W[U((JR + 6) * NB + n)] = -0.5 * p1 + coef * q02
        W[U((JR + 5) * NB + n)] = -0.5 * p0 + coef * q12
        W[U((JR + 7) * NB + n)] = 0.5 * p0 + coef * q12
    for i in range(nq):
        if i >= tip_joint:
            for a in range(6):
                for n in range(NB):
                    W[U((J0 + a * nq + i) * NB + n)] = 0.0
            continue
        f = R0 + 9 * (i + 1)
        g = P0 + 3 * (i + 1)
        x0, x1, x2 = axes[i, 0], axes[i, 1], axes[i, 2]
        for n in range(NB):
            w0 = (W[U(f * NB + n)] * x0 + W[U((f + 1) * NB + n)] * x1) + W[U((f + 2) * NB + n)] * x2
            w1 = (W[U((f + 3) * NB + n)] * x0 + W[U((f + 4) * NB + n)] * x1) + W[U((f + 5) * NB + n)] * x2
            w2 = (W[U((f + 6) * NB + n)] * x0 + W[U((f + 7) * NB + n)] * x1) + W[U((f + 8) * NB + n)] * x2
            r0 = W[U((T0 + 9) * NB + n)] - W[U(g * NB + n)]
            r1 = W[U((T0 + 10) * NB + n)] - W[U((g + 1) * NB + n)]
            r2 = W[U((T0 + 11) * NB + n)] - W[U((g + 2) * NB + n)]
            W[U((J0 + i) * NB + n)] = w1 * r2 - w2 * r1
            W[U((J0 + nq + i) * NB + n)] = w2 * r0 - w0 * r2
            W[U((J0 + 2 * nq + i) * NB + n)] = w0 * r1 - w1 * r0
            for a in range(3):
                W[U((J0 + (3 + a) * nq + i) * NB + n)] = (
                    W[U((JR + 3 * a) * NB + n)] * w0 + W[U((JR + 3 * a + 1) * NB + n)] * w1
                ) + W[U((JR + 3 * a + 2) * NB + n)] * w2
    # A = J J^T + damping I (lower triangle)
    for a in range(6):
        for b in range(a + 1):
            o = (A0 + 6 * a + b) * NB
            for n in range(NB):
                W[U(o + n)] = 0.0
            for i in range(nq):
                ja = (J0 + a * nq + i) * NB
                jb = (J0 + b * nq + i) * NB
                for n in range(NB):
                    W[U(o + n)] += W[U(ja + n)] * W[U(jb + n)]
            if a == b:
                for n in range(NB):
                    W[U(o + n)] += damping
    # Cholesky A = L L^T in place, then L y = e, L^T x = y
    for n in range(NB):
        ok[n] = True
    for a in range(6):
        da = (A0 + 7 * a) * NB
        for k in range(a):
            ak = (A0 + 6 * a + k) * NB
            for n in range(NB):
                W[U(da + n)] -= W[U(ak + n)] * W[U(ak + n)]
        for n in range(NB):
            d = W[U(da + n)]
            good = d > 0.0
            ok[n] = ok[n] & good
            W[U(da + n)] = np.sqrt(d if good else 1.0)
        for b in range(a + 1, 6):
            ba = (A0 + 6 * b + a) * NB
            for k in range(a):
                bk = (A0 + 6 * b + k) * NB
                ak = (A0 + 6 * a + k) * NB
                for n in range(NB):
                    W[U(ba + n)] -= W[U(bk + n)] * W[U(ak + n)]
            for n in range(NB):
                W[U(ba + n)] = W[U(ba + n)] / W[U(da + n)]
    for a in range(6):
        xa = (X0 + a) * NB
        for n in range(NB):
            W[U(xa + n)] = W[U((E0 + a) * NB + n)]
        for k in range(a):
            ak = (A0 + 6 * a + k) * NB
            xk = (X0 + k) * NB
            for n in range(NB):
                W[U(xa + n)] -= W[U(ak + n)] * W[U(xk + n)]
        da = (A0 + 7 * a) * NB
        for n in range(NB):
            W[U(xa + n)] = W[U(xa + n)] / W[U(da + n)]
    for a in range(5, -1, -1):
        xa = (X0 + a) * NB
        for k in range(a + 1, 6):
            ka = (A0 + 6 * k + a) * NB
            xk = (X0 + k) * NB
            for n in range(NB):
                W[U(xa + n)] -= W[U(ka + n)] * W[U(xk + n)]
        da = (A0 + 7 * a) * NB
        for n in range(NB):
            W[U(xa + n)] = W[U(xa + n)] / W[U(da + n)]
    # dq = J^T x, scaled so that no joint moves more than max_step
    big = AUX * NB
    for n in range(NB):
        W[U(big + n)] = 0.0
    for i in range(nq):
        o = (DQ + i) * NB
        for n in range(NB):
            W[U(o + n)] = 0.0
        for a in range(6):
            ja = (J0 + a * nq + i) * NB
            xa = (X0 + a) * NB
            for n in range(NB):
                W[U(o + n)] += W[U(ja + n)] * W[U(xa + n)]
        for n in range(NB):
            W[U(big + n)] = max(W[U(big + n)], abs(W[U(o + n)]))
    for n in range(NB):
        W[U(big + n)] = min(1.0, max_step / max(W[U(big + n)], 1e-300))
    for i in range(nq):
        o = (DQ + i) * NB
        for n in range(NB):
            W[U(o + n)] *= W[U(big + n)]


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


@_jit
def dedupe_kernel(Q, tol, kept_first, keep):  # type: ignore[no-untyped-def]
    """keep (n,) <- whether row i of Q (n, nq) is the first of its class: no earlier kept row k within tol.

    Rows k and i are one when ``max_j |wrap(d_j)| < tol`` with ``d = Q[k] - Q[i]`` (``kept_first``) or
    ``Q[i] - Q[k]``, wrapped by :func:`_wrap` (numpy's ``wrap``, to the bit): the greedy deduplication
    of :meth:`celltool.motion.ik.InverseKinematics._postprocess` (``kept_first``) and of
    :func:`celltool.planning.context.dedupe_wrapped`, without their (n, n, nq) difference array. A row is
    compared with the kept rows only, and only until a joint differs by tol or more.
    """
    n, nq = Q.shape
    kept = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        dup = False
        for t in range(m):
            k = kept[t]
            near = True
            for j in range(nq):
                d = Q[k, j] - Q[i, j] if kept_first else Q[i, j] - Q[k, j]
                if not abs(_wrap(d)) < tol:
                    near = False
                    break
            if near:
                dup = True
                break
        keep[i] = not dup
        if not dup:
            kept[m] = i
            m += 1


def dedupe(Q: np.ndarray, tol: float, kept_first: bool) -> np.ndarray:
    """The mask of :func:`dedupe_kernel` for the rows of Q (n, nq)."""
    keep = np.zeros(Q.shape[0], dtype=np.bool_)
    if Q.shape[0]:
        dedupe_kernel(np.ascontiguousarray(Q, dtype=np.float64), float(tol), bool(kept_first), keep)
    return keep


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

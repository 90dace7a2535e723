"""Compiled kernels of the batched checker (numba, cached machine code, no Python per configuration).

:class:`celltool.motion.check.BatchChecker` with ``backend="compiled"`` (the default) answers its
questions with the kernels of this module. They compute exactly what the numpy reference path of the
checker computes, with the same formulas, the same broad phase and the same pairs, but one configuration
at a time inside compiled loops:

1. position limits (the cheapest test);
2. forward kinematics of the chain (the same product ``Rp_i (I + sin q K_i + (1 - cos q) K_i^2)`` as
   :class:`celltool.motion.kinematics.SerialChain`);
3. self collisions, the spheres of the moving bodies against the obstacles, the carried box against the
   obstacles and against the robot spheres; sphere centres are computed only when a broad-phase cluster
   needs them;
4. the joint torques by the recursive Newton-Euler algorithm in the joint frames (pinocchio's ``rnea``
   with the payload's inertia at the TCP, joint armature included) against ``tau_max``.

The fused :func:`violations` kernel stops at the first violation of a configuration. The only memory a
call needs is a few scratch vectors per call (frames, sphere centres, spatial velocities), so nothing
grows with the batch apart from the (B,) answer.

The kernels are compiled once per machine and cached next to this module (``cache=True``, numba's
cache directory rules apply, e.g. ``NUMBA_CACHE_DIR``); they release the GIL (``nogil=True``).
Sphere centres and torques may differ from the numpy path in the last bits (a different summation order
than BLAS), so a configuration closer than about 1e-15 m to a contact can in principle be answered
differently; anything farther gets the same answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

#: Compiled once per machine and cached (no compile on a later start), GIL released, IEEE arithmetic.
_jit: Any = njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
_jit_inline: Any = njit(inline="always", cache=True, nogil=True, fastmath=False, boundscheck=False)


@_jit
def _fk(Q, row, Rp, pp, M1, M2, R, p, Arot):  # type: ignore[no-untyped-def]
    """World frames of the base and every joint of configuration Q[row] into R (nq+1, 3, 3), p (nq+1, 3).

    The same arithmetic as :meth:`SerialChain.frames_soa`: ``A_i = Rp_i + sin q M1_i + (1 - cos q) M2_i``,
    ``p_{i+1} = p_i + R_i pp_i``, ``R_{i+1} = R_i A_i``. The joint rotations A_i go to Arot (nq, 3, 3)
    for the dynamics (one sine and cosine per joint).
    """
    nq = Q.shape[1]
    for a in range(3):
        p[0, a] = 0.0
        for b in range(3):
            R[0, a, b] = 1.0 if a == b else 0.0
    for i in range(nq):
        s = np.sin(Q[row, i])
        c1 = 1.0 - np.cos(Q[row, i])
        a0 = Rp[i, 0, 0] + M1[i, 0, 0] * s + M2[i, 0, 0] * c1
        a1 = Rp[i, 0, 1] + M1[i, 0, 1] * s + M2[i, 0, 1] * c1
        a2 = Rp[i, 0, 2] + M1[i, 0, 2] * s + M2[i, 0, 2] * c1
        a3 = Rp[i, 1, 0] + M1[i, 1, 0] * s + M2[i, 1, 0] * c1
        a4 = Rp[i, 1, 1] + M1[i, 1, 1] * s + M2[i, 1, 1] * c1
        a5 = Rp[i, 1, 2] + M1[i, 1, 2] * s + M2[i, 1, 2] * c1
        a6 = Rp[i, 2, 0] + M1[i, 2, 0] * s + M2[i, 2, 0] * c1
        a7 = Rp[i, 2, 1] + M1[i, 2, 1] * s + M2[i, 2, 1] * c1
        a8 = Rp[i, 2, 2] + M1[i, 2, 2] * s + M2[i, 2, 2] * c1
        Arot[i, 0, 0], Arot[i, 0, 1], Arot[i, 0, 2] = a0, a1, a2
        Arot[i, 1, 0], Arot[i, 1, 1], Arot[i, 1, 2] = a3, a4, a5
        Arot[i, 2, 0], Arot[i, 2, 1], Arot[i, 2, 2] = a6, a7, a8
        for a in range(3):
            r0, r1, r2 = R[i, a, 0], R[i, a, 1], R[i, a, 2]
            p[i + 1, a] = p[i, a] + (r0 * pp[i, 0] + r1 * pp[i, 1] + r2 * pp[i, 2])
            R[i + 1, a, 0] = r0 * a0 + r1 * a3 + r2 * a6
            R[i + 1, a, 1] = r0 * a1 + r1 * a4 + r2 * a7
            R[i + 1, a, 2] = r0 * a2 + r1 * a5 + r2 * a8


@_jit_inline
def _centre(R, p, j, local, c, out, k):  # type: ignore[no-untyped-def]
    """World position of point local[c] fixed in joint frame j into out[k]."""
    x, y, z = local[c, 0], local[c, 1], local[c, 2]
    if j == 0:
        out[k, 0], out[k, 1], out[k, 2] = x, y, z
    else:
        out[k, 0] = (R[j, 0, 0] * x + R[j, 0, 1] * y + R[j, 0, 2] * z) + p[j, 0]
        out[k, 1] = (R[j, 1, 0] * x + R[j, 1, 1] * y + R[j, 1, 2] * z) + p[j, 1]
        out[k, 2] = (R[j, 2, 0] * x + R[j, 2, 1] * y + R[j, 2, 2] * z) + p[j, 2]


@_jit_inline
def _box_dist2(dx, dy, dz, Rb, o, h, ho):  # type: ignore[no-untyped-def]
    """Squared distance of a point (offset dx, dy, dz from the centre of box o) to the box.

    Rb[o]: (3, 3) box axes as columns; h[ho]: (3,) half extents.
    """
    d2 = 0.0
    for a in range(3):
        La = dx * Rb[o, 0, a] + dy * Rb[o, 1, a] + dz * Rb[o, 2, a]
        e = abs(La) - h[ho, a]
        if e < 0.0:
            e = 0.0
        d2 += e * e
    return d2


@_jit
def _boxes_overlap(RA, pA, hA, RB, pB, hB):  # type: ignore[no-untyped-def]
    """Separating-axis test of two oriented boxes (the 15 axes), as :func:`check.boxes_overlap`."""
    Rm = np.empty((3, 3))
    absR = np.empty((3, 3))
    t = np.empty(3)
    d = np.empty(3)
    for a in range(3):
        d[a] = pB[a] - pA[a]
    for i in range(3):
        t[i] = RA[0, i] * d[0] + RA[1, i] * d[1] + RA[2, i] * d[2]
        for k in range(3):
            Rm[i, k] = RA[0, i] * RB[0, k] + RA[1, i] * RB[1, k] + RA[2, i] * RB[2, k]
            absR[i, k] = abs(Rm[i, k]) + 1e-12
    for i in range(3):
        rB = absR[i, 0] * hB[0] + absR[i, 1] * hB[1] + absR[i, 2] * hB[2]
        if abs(t[i]) > hA[i] + rB:
            return False
    for k in range(3):
        rA = absR[0, k] * hA[0] + absR[1, k] * hA[1] + absR[2, k] * hA[2]
        tB = Rm[0, k] * t[0] + Rm[1, k] * t[1] + Rm[2, k] * t[2]
        if abs(tB) > rA + hB[k]:
            return False
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for k in range(3):
            k1, k2 = (k + 1) % 3, (k + 2) % 3
            ra = hA[i1] * absR[i2, k] + hA[i2] * absR[i1, k]
            rb = hB[k1] * absR[i, k2] + hB[k2] * absR[i, k1]
            tl = abs(t[i2] * Rm[i1, k] - t[i1] * Rm[i2, k])
            if tl > ra + rb:
                return False
    return True


@_jit
def _centres(R, p, s_joint, s_local, S, cl_joint, cl_local, CL):  # type: ignore[no-untyped-def]
    """World centres of the robot spheres (S) and of the broad-phase clusters (CL)."""
    for s in range(s_joint.shape[0]):
        _centre(R, p, s_joint[s], s_local, s, S, s)
    for c in range(cl_joint.shape[0]):
        _centre(R, p, cl_joint[c], cl_local, c, CL, c)


@_jit
def _self_collides(S, CL, cp_a, cp_b, cp_r2, np_a, np_b, np_r2):  # type: ignore[no-untyped-def]
    """Self collisions: cluster pairs (bounding spheres), then their sphere pairs."""
    for k in range(cp_a.shape[0]):
        a, b = cp_a[k], cp_b[k]
        dx = CL[a, 0] - CL[b, 0]
        dy = CL[a, 1] - CL[b, 1]
        dz = CL[a, 2] - CL[b, 2]
        if dx * dx + dy * dy + dz * dz < cp_r2[k]:
            for m in range(np_a.shape[1]):
                r2 = np_r2[k, m]
                if r2 < 0.0:
                    continue
                sa, sb = np_a[k, m], np_b[k, m]
                ex = S[sa, 0] - S[sb, 0]
                ey = S[sa, 1] - S[sb, 1]
                ez = S[sa, 2] - S[sb, 2]
                if ex * ex + ey * ey + ez * ez < r2:
                    return True
    return False


@_jit
def _obstacles_collide(S, CL, moving, o_reach, cl_members, cl_r2, oR, op, oh):  # type: ignore[no-untyped-def]
    """Spheres of moving bodies vs obstacles: cluster bounding spheres vs the obstacles' world AABBs,
    then each sphere of a candidate cluster vs the box (exact distance)."""
    no = op.shape[0]
    width = cl_members.shape[1]
    for mi in range(moving.shape[0]):
        c = moving[mi]
        cx, cy, cz = CL[c, 0], CL[c, 1], CL[c, 2]
        for o in range(no):
            if (
                abs(cx - op[o, 0]) <= o_reach[mi, o, 0]
                and abs(cy - op[o, 1]) <= o_reach[mi, o, 1]
                and abs(cz - op[o, 2]) <= o_reach[mi, o, 2]
            ):
                for m in range(width):
                    r2 = cl_r2[c, m]
                    if r2 < 0.0:
                        continue
                    s = cl_members[c, m]
                    d2 = _box_dist2(S[s, 0] - op[o, 0], S[s, 1] - op[o, 1], S[s, 2] - op[o, 2], oR, o, oh, o)
                    if d2 < r2:
                        return True
    return False


@_jit
def _payload_collides(  # type: ignore[no-untyped-def]
    R, p, S, CL, tcp_joint, pl_R, pl_p, pl_h, pl_h_grown, pl_clusters, o_reach_payload, margin, PR, Pp,
    cl_bound, cl_members, cl_r2, oR, op, oh,
):  # fmt: skip
    """The carried box vs the obstacles (separating axes) and vs the robot spheres (exact distance)."""
    j = tcp_joint
    for a in range(3):
        Pp[a] = p[j, a] + (R[j, a, 0] * pl_p[0] + R[j, a, 1] * pl_p[1] + R[j, a, 2] * pl_p[2])
        for b in range(3):
            PR[0, a, b] = R[j, a, 0] * pl_R[0, b] + R[j, a, 1] * pl_R[1, b] + R[j, a, 2] * pl_R[2, b]
    for o in range(op.shape[0]):
        if (
            abs(Pp[0] - op[o, 0]) <= o_reach_payload[o, 0]
            and abs(Pp[1] - op[o, 1]) <= o_reach_payload[o, 1]
            and abs(Pp[2] - op[o, 2]) <= o_reach_payload[o, 2]
        ):
            if _boxes_overlap(PR[0], Pp, pl_h_grown, oR[o], op[o], oh[o]):
                return True
    width = cl_members.shape[1]
    # The box's bounding sphere first (the exact box distance is at least the centre distance minus its
    # radius; the 1e-9 m slack keeps this pre-test conservative under rounding), then the box distance.
    radius = np.sqrt(pl_h[0, 0] * pl_h[0, 0] + pl_h[0, 1] * pl_h[0, 1] + pl_h[0, 2] * pl_h[0, 2]) + 1e-9
    for ci in range(pl_clusters.shape[0]):
        c = pl_clusters[ci]
        dx, dy, dz = CL[c, 0] - Pp[0], CL[c, 1] - Pp[1], CL[c, 2] - Pp[2]
        bound = cl_bound[c] + margin
        reach = bound + radius
        if dx * dx + dy * dy + dz * dz >= reach * reach:
            continue
        d2 = _box_dist2(dx, dy, dz, PR, 0, pl_h, 0)
        if d2 < bound * bound:
            for m in range(width):
                r2 = cl_r2[c, m]
                if r2 < 0.0:
                    continue
                s = cl_members[c, m]
                d2s = _box_dist2(S[s, 0] - Pp[0], S[s, 1] - Pp[1], S[s, 2] - Pp[2], PR, 0, pl_h, 0)
                if d2s < r2:
                    return True
    return False


@_jit_inline
def _cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@_jit_inline
def _act_inv(X, i, Arot, px, py, pz):  # type: ignore[no-untyped-def]
    """X[i + 1] = liMi^-1 X[i] for a spatial motion X (rows [linear, angular])."""
    lx, ly, lz = X[i, 0], X[i, 1], X[i, 2]
    ax_, ay_, az_ = X[i, 3], X[i, 4], X[i, 5]
    cx, cy, cz = _cross(px, py, pz, ax_, ay_, az_)
    ux, uy, uz = lx - cx, ly - cy, lz - cz
    for b in range(3):
        X[i + 1, b] = Arot[i, 0, b] * ux + Arot[i, 1, b] * uy + Arot[i, 2, b] * uz
        X[i + 1, 3 + b] = Arot[i, 0, b] * ax_ + Arot[i, 1, b] * ay_ + Arot[i, 2, b] * az_


@_jit
def _rnea(
    q, qd, qdd, Rp, pp, M1, M2, axes, mass, lever, inertia, armature, gravity, V, Acc, F, Arot, tau, need_rot
):  # type: ignore[no-untyped-def]
    """Joint torques of one configuration (pinocchio's RNEA in local joint frames) into ``tau``.

    V, Acc, F: (nq + 1, 6) scratch spatial velocities, accelerations, forces ([linear, angular]);
    Arot: (nq, 3, 3) joint rotations relative to the parent: computed here when ``need_rot``, else
    as :func:`_fk` left them.
    """
    nq = q.shape[0]
    for a in range(6):
        V[0, a] = 0.0
        Acc[0, a] = 0.0
    Acc[0, 0], Acc[0, 1], Acc[0, 2] = -gravity[0], -gravity[1], -gravity[2]
    for i in range(nq):
        if need_rot:
            s = np.sin(q[i])
            c1 = 1.0 - np.cos(q[i])
            for a in range(3):
                for b in range(3):
                    Arot[i, a, b] = Rp[i, a, b] + M1[i, a, b] * s + M2[i, a, b] * c1
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        wx, wy, wz = axes[i, 0], axes[i, 1], axes[i, 2]
        # v_i = X^-1 v_{i-1} + S qd ; a_i = X^-1 a_{i-1} + S qdd + v_i x S qd.
        _act_inv(V, i, Arot, px, py, pz)
        _act_inv(Acc, i, Arot, px, py, pz)
        k = i + 1
        V[k, 3] += wx * qd[i]
        V[k, 4] += wy * qd[i]
        V[k, 5] += wz * qd[i]
        sx, sy, sz = wx * qd[i], wy * qd[i], wz * qd[i]
        # v x (0, s): linear v_lin x s, angular w x s.
        lx, ly, lz = _cross(V[k, 0], V[k, 1], V[k, 2], sx, sy, sz)
        ax_, ay_, az_ = _cross(V[k, 3], V[k, 4], V[k, 5], sx, sy, sz)
        Acc[k, 0] += lx
        Acc[k, 1] += ly
        Acc[k, 2] += lz
        Acc[k, 3] += ax_ + wx * qdd[i]
        Acc[k, 4] += ay_ + wy * qdd[i]
        Acc[k, 5] += az_ + wz * qdd[i]
        # f = I a + v x* (I v); I (v, w) = (m (v - c x w), I_c w + c x f_lin).
        m = mass[i]
        cx, cy, cz = lever[i, 0], lever[i, 1], lever[i, 2]
        # I a
        tx, ty, tz = _cross(cx, cy, cz, Acc[k, 3], Acc[k, 4], Acc[k, 5])
        fax, fay, faz = m * (Acc[k, 0] - tx), m * (Acc[k, 1] - ty), m * (Acc[k, 2] - tz)
        gx, gy, gz = _cross(cx, cy, cz, fax, fay, faz)
        nax = inertia[i, 0, 0] * Acc[k, 3] + inertia[i, 0, 1] * Acc[k, 4] + inertia[i, 0, 2] * Acc[k, 5] + gx
        nay = inertia[i, 1, 0] * Acc[k, 3] + inertia[i, 1, 1] * Acc[k, 4] + inertia[i, 1, 2] * Acc[k, 5] + gy
        naz = inertia[i, 2, 0] * Acc[k, 3] + inertia[i, 2, 1] * Acc[k, 4] + inertia[i, 2, 2] * Acc[k, 5] + gz
        # I v
        tx, ty, tz = _cross(cx, cy, cz, V[k, 3], V[k, 4], V[k, 5])
        fvx, fvy, fvz = m * (V[k, 0] - tx), m * (V[k, 1] - ty), m * (V[k, 2] - tz)
        gx, gy, gz = _cross(cx, cy, cz, fvx, fvy, fvz)
        nvx = inertia[i, 0, 0] * V[k, 3] + inertia[i, 0, 1] * V[k, 4] + inertia[i, 0, 2] * V[k, 5] + gx
        nvy = inertia[i, 1, 0] * V[k, 3] + inertia[i, 1, 1] * V[k, 4] + inertia[i, 1, 2] * V[k, 5] + gy
        nvz = inertia[i, 2, 0] * V[k, 3] + inertia[i, 2, 1] * V[k, 4] + inertia[i, 2, 2] * V[k, 5] + gz
        # v x* (f, n) = (w x f, w x n + v x f)
        ex, ey, ez = _cross(V[k, 3], V[k, 4], V[k, 5], fvx, fvy, fvz)
        hx, hy, hz = _cross(V[k, 3], V[k, 4], V[k, 5], nvx, nvy, nvz)
        jx, jy, jz = _cross(V[k, 0], V[k, 1], V[k, 2], fvx, fvy, fvz)
        F[k, 0], F[k, 1], F[k, 2] = fax + ex, fay + ey, faz + ez
        F[k, 3], F[k, 4], F[k, 5] = nax + hx + jx, nay + hy + jy, naz + hz + jz
    for i in range(nq - 1, -1, -1):
        k = i + 1
        tau[i] = axes[i, 0] * F[k, 3] + axes[i, 1] * F[k, 4] + axes[i, 2] * F[k, 5] + armature[i] * qdd[i]
        if i > 0:
            # f_parent += X f: (A f, A n + p x (A f)).
            flx = Arot[i, 0, 0] * F[k, 0] + Arot[i, 0, 1] * F[k, 1] + Arot[i, 0, 2] * F[k, 2]
            fly = Arot[i, 1, 0] * F[k, 0] + Arot[i, 1, 1] * F[k, 1] + Arot[i, 1, 2] * F[k, 2]
            flz = Arot[i, 2, 0] * F[k, 0] + Arot[i, 2, 1] * F[k, 1] + Arot[i, 2, 2] * F[k, 2]
            nlx = Arot[i, 0, 0] * F[k, 3] + Arot[i, 0, 1] * F[k, 4] + Arot[i, 0, 2] * F[k, 5]
            nly = Arot[i, 1, 0] * F[k, 3] + Arot[i, 1, 1] * F[k, 4] + Arot[i, 1, 2] * F[k, 5]
            nlz = Arot[i, 2, 0] * F[k, 3] + Arot[i, 2, 1] * F[k, 4] + Arot[i, 2, 2] * F[k, 5]
            qx, qy, qz = _cross(pp[i, 0], pp[i, 1], pp[i, 2], flx, fly, flz)
            F[i, 0] += flx
            F[i, 1] += fly
            F[i, 2] += flz
            F[i, 3] += nlx + qx
            F[i, 4] += nly + qy
            F[i, 5] += nlz + qz


@_jit
def _outside_limits(q, limited, lower, upper):  # type: ignore[no-untyped-def]
    for k in range(limited.shape[0]):
        j = limited[k]
        if q[j] < lower[j] or q[j] > upper[j]:
            return True
    return False


@_jit
def violations_kernel(  # type: ignore[no-untyped-def]
    Q, Qd, Qdd, mode, out, chain, geo, dyn
):
    """The checker's questions for a batch, one configuration at a time, into ``out`` (B,) bool.

    mode: 0 collisions only; 1 position limits, collisions and torques (stopping at the first
    violation); 2 torque violations only; 3 position limits only.
    """
    Rp, pp, M1, M2 = chain
    (
        s_joint,
        s_local,
        cl_joint,
        cl_local,
        cl_bound,
        cl_members,
        cl_r2,
        cp_a,
        cp_b,
        cp_r2,
        np_a,
        np_b,
        np_r2,
        moving,
        o_centre,
        o_reach,
        oR,
        op,
        oh,
        has_payload,
        tcp_joint,
        pl_R,
        pl_p,
        pl_h,
        pl_h_grown,
        pl_clusters,
        o_reach_payload,
        margin,
    ) = geo
    axes, mass, lever, inertia, armature, gravity, tau_max, limited, lower, upper = dyn
    B, nq = Q.shape
    R = np.empty((nq + 1, 3, 3))
    p = np.empty((nq + 1, 3))
    S = np.empty((s_joint.shape[0], 3))
    CL = np.empty((cl_joint.shape[0], 3))
    PR = np.empty((1, 3, 3))
    Pp = np.empty(3)
    V = np.empty((nq + 1, 6))
    Acc = np.empty((nq + 1, 6))
    F = np.zeros((nq + 1, 6))
    Arot = np.empty((nq, 3, 3))
    tau = np.empty(nq)
    for b in range(B):
        q = Q[b]
        if mode == 1 or mode == 3:
            if _outside_limits(q, limited, lower, upper):
                out[b] = True
                continue
            if mode == 3:
                out[b] = False
                continue
        if mode <= 1:
            _fk(Q, b, Rp, pp, M1, M2, R, p, Arot)
            _centres(R, p, s_joint, s_local, S, cl_joint, cl_local, CL)
            if (
                _self_collides(S, CL, cp_a, cp_b, cp_r2, np_a, np_b, np_r2)
                or _obstacles_collide(S, CL, moving, o_reach, cl_members, cl_r2, oR, op, oh)
                or (
                    has_payload
                    and _payload_collides(
                        R, p, S, CL, tcp_joint, pl_R, pl_p, pl_h, pl_h_grown, pl_clusters, o_reach_payload,
                        margin, PR, Pp, cl_bound, cl_members, cl_r2, oR, op, oh,
                    )
                )
            ):  # fmt: skip
                out[b] = True
                continue
            if mode == 0:
                out[b] = False
                continue
        for a in range(6):
            for k in range(nq + 1):
                F[k, a] = 0.0
        _rnea(
            q,
            Qd[b],
            Qdd[b],
            Rp,
            pp,
            M1,
            M2,
            axes,
            mass,
            lever,
            inertia,
            armature,
            gravity,
            V,
            Acc,
            F,
            Arot,
            tau,
            mode == 2,
        )
        bad = False
        for j in range(nq):
            if abs(tau[j]) > tau_max[j]:
                bad = True
                break
        out[b] = bad


@_jit
def torques_kernel(Q, Qd, Qdd, out, chain, dyn):  # type: ignore[no-untyped-def]
    """Joint torques (B, nq) into ``out``."""
    Rp, pp, M1, M2 = chain
    axes, mass, lever, inertia, armature, gravity, tau_max, limited, lower, upper = dyn
    B, nq = Q.shape
    V = np.empty((nq + 1, 6))
    Acc = np.empty((nq + 1, 6))
    F = np.zeros((nq + 1, 6))
    Arot = np.empty((nq, 3, 3))
    for b in range(B):
        for a in range(6):
            for k in range(nq + 1):
                F[k, a] = 0.0
        _rnea(
            Q[b],
            Qd[b],
            Qdd[b],
            Rp,
            pp,
            M1,
            M2,
            axes,
            mass,
            lever,
            inertia,
            armature,
            gravity,
            V,
            Acc,
            F,
            Arot,
            out[b],
            True,
        )


def dynamics_tables(model: Any) -> tuple[np.ndarray, ...]:
    """(mass (nq,), lever (nq, 3), inertia (nq, 3, 3), armature (nq,), gravity (3,)) of a pinocchio model."""
    nq = int(model.nq)
    mass = np.array([float(model.inertias[i].mass) for i in range(1, nq + 1)])
    lever = np.array([np.asarray(model.inertias[i].lever, dtype=float) for i in range(1, nq + 1)]).reshape(
        nq, 3
    )
    inertia = np.array(
        [np.asarray(model.inertias[i].inertia, dtype=float) for i in range(1, nq + 1)]
    ).reshape(nq, 3, 3)
    armature = np.asarray(model.armature, dtype=float).reshape(nq).copy()
    gravity = np.asarray(model.gravity.linear, dtype=float).reshape(3).copy()
    return mass, lever, inertia, armature, gravity

"""Compiled kernels of the batched checker (numba, cached machine code, no Python per configuration).

:class:`celltool.motion.check.BatchChecker` with ``backend="compiled"`` (the default) answers its
questions with the kernels of this module. They compute what the numpy reference path of the checker
computes, with the same formulas, the same broad phase and the same pairs:

1. position limits;
2. forward kinematics of the chain (the same product ``Rp_i (I + sin q K_i + (1 - cos q) K_i^2)`` as
   :class:`celltool.motion.kinematics.SerialChain`);
3. self collisions, the spheres of the moving bodies against the obstacles, the carried box against the
   obstacles and against the robot spheres;
4. the joint torques by the recursive Newton-Euler algorithm in the joint frames (pinocchio's ``rnea``
   with the payload's inertia at the TCP, joint armature included) against ``tau_max``.

**Blocks of configurations.** A batch is processed in blocks of :data:`NB` configurations. Inside a
block every quantity is stored "structure of arrays": one row of ``NB`` numbers per scalar (a rotation
entry of joint 3, the x of sphere 17, ...), so that each step of the kinematics, the sphere centres, the
broad phases and the dynamics is a straight loop over the configurations of the block, which the compiler
turns into SIMD instructions (4 configurations per instruction with AVX2). The exact sphere-box distances
(robot spheres vs obstacles and vs the carried box) and the carried box's separating axes run for the
whole block, masked by their broad phase, as soon as one configuration of the block not yet in collision
passes it; the sphere-pair tests of self collisions run per configuration, only where a cluster pair's
bounding spheres meet. Nearly every configuration a planner checks is valid, so a configuration does not
stop at its first violation: the tests run for the whole block, and a configuration found in collision
only drops out of the later exact tests.

Two rules keep the loops vectorizable: the kinematic and dynamic rows of a block live in one workspace
array (one record of :data:`REC` rows per joint frame), so that the compiler sees constant
distances between the rows it reads and writes; and every index into a workspace is an unsigned integer
(``U(...)``), because numba's handling of negative indices would otherwise make each address depend on a
comparison and defeat vectorization.

Sines and cosines come from :func:`_sincos_rows`, a branch-free port of the fdlibm kernels (Cody-Waite
reduction by pi/2, minimax polynomials on [-pi/4, pi/4]): within 1 ulp of the C library for the joint
angles a robot reaches (|q| < 1e5 rad), and it returns ``1 - cos q`` directly (accurate near 0).

The kernels are compiled once per machine and cached next to this module (``cache=True``, numba's cache
directory rules apply, e.g. ``NUMBA_CACHE_DIR``); they release the GIL (``nogil=True``). Sphere centres
and torques may differ from the numpy path in the last bits (another summation order than BLAS, another
sine), so a configuration within about 1e-15 m of a contact can in principle be answered differently;
anything farther gets the same answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

#: Compiled once per machine and cached (no compile on a later start), GIL released, IEEE arithmetic.
_jit: Any = njit(cache=True, nogil=True, fastmath=False, boundscheck=False)

#: Unsigned workspace indices (see the module docstring).
U = np.uint64

#: Configurations per block.
NB = 64

# One record of rows per joint frame r = 0..nq in the workspace (row-major: record, row, configuration).
_R = 0  # 9 rows: world rotation of frame r (row-major)
_P = 9  # 3 rows: world position of frame r
_V = 12  # 6 rows: spatial velocity of body r in its frame ([linear, angular])
_ACC = 18  # 6 rows: spatial acceleration
_F = 24  # 6 rows: spatial force
_ROT = 30  # 9 rows: rotation of joint r (frame r -> r + 1), for r < nq
_Q = 39  # joint r's angle, velocity, acceleration (r < nq)
_QD = 40
_QDD = 41
_SN = 42  # sin q_r
_C1 = 43  # 1 - cos q_r
_TAU = 44  # torque of joint r
#: Rows per record.
REC = 45

# fdlibm: 2/pi, pi/2 in three parts (Cody-Waite), the sine and cosine kernels' coefficients.
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1C = 4.16666666666666019037e-02
_C2C = -1.38888888888741095749e-03
_C3C = 2.48015872894767294178e-05
_C4C = -2.75573143513906633035e-07
_C5C = 2.08757232129817482790e-09
_C6C = -1.13596475577881948265e-11


@_jit
def sincos1m(x, s_out, c1_out):  # type: ignore[no-untyped-def]
    """sin(x) and 1 - cos(x) of the 1-D arrays x into s_out and c1_out (the kernel of _sincos_rows)."""
    for n in range(x.shape[0]):
        s, c1 = _sincos1m_scalar(x[n])
        s_out[n] = s
        c1_out[n] = c1


@njit(inline="always", cache=True, nogil=True, fastmath=False)
def _sincos1m_scalar(v):  # type: ignore[no-untyped-def]
    k = np.floor(v * _INVPIO2 + 0.5)
    r = ((v - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    sr = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cp = z * z * (_C1C + z * (_C2C + z * (_C3C + z * (_C4C + z * (_C5C + z * _C6C)))))
    hz = 0.5 * z
    om = hz - cp  # 1 - cos r
    cr = 1.0 - om  # cos r
    quadrant = k - 4.0 * np.floor(k * 0.25)  # 0, 1, 2 or 3
    odd = quadrant == 1.0 or quadrant == 3.0
    high = quadrant >= 2.0
    # sin x: sr, cr, -sr, -cr; 1 - cos x: om, 1 + sr, 2 - om, 1 - sr (quadrants 0..3)
    s = cr if odd else sr
    if high:
        s = -s
    if odd:
        c1 = 1.0 - sr if high else 1.0 + sr
    else:
        c1 = 2.0 - om if high else om
    return s, c1


@njit(inline="always", cache=True, nogil=True, fastmath=False)
def _get3(W, o, n):  # type: ignore[no-untyped-def]
    """Rows o, o + 1, o + 2 (in rows of NB) of the workspace at configuration n."""
    return W[U(o * NB + n)], W[U((o + 1) * NB + n)], W[U((o + 2) * NB + n)]


@njit(inline="always", cache=True, nogil=True, fastmath=False)
def _set3(W, o, n, x, y, z):  # type: ignore[no-untyped-def]
    W[U(o * NB + n)] = x
    W[U((o + 1) * NB + n)] = y
    W[U((o + 2) * NB + n)] = z


@njit(inline="always", cache=True, nogil=True, fastmath=False)
def _cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@_jit
def _sincos_rows(W, nq, nb):  # type: ignore[no-untyped-def]
    """sin q and 1 - cos q of every joint of the block (rows _SN and _C1 from row _Q)."""
    for i in range(nq):
        o = i * REC * NB
        for n in range(nb):
            s, c1 = _sincos1m_scalar(W[U(o + _Q * NB + n)])
            W[U(o + _SN * NB + n)] = s
            W[U(o + _C1 * NB + n)] = c1


@_jit
def _block_fk(W, nq, nb, Rp, pp, M1, M2):  # type: ignore[no-untyped-def]
    """World frames (rows _R, _P of records 0..nq) and joint rotations (_ROT) of the block.

    The same arithmetic as :meth:`SerialChain.frames_soa`: ``A_i = Rp_i + sin q M1_i + (1 - cos q) M2_i``,
    ``p_{i+1} = p_i + R_i pp_i``, ``R_{i+1} = R_i A_i`` (:func:`_chain_frames` on the records' rows).
    """
    _sincos_rows(W, nq, nb)
    _chain_frames(W, NB, nq, nb, Rp, pp, M1, M2, _SN, _C1, REC, _R, REC, _P, REC, _ROT, True)


@njit(inline="always", cache=True, nogil=True, fastmath=False)
def _chain_frames(W, w, nq, nb, Rp, pp, M1, M2, s0, c0, sc_step, r0, r_step, p0, p_step, rot0, store_rot):  # type: ignore[no-untyped-def]
    """World frames of the chain in configurations 0..nb-1 of the workspace W (rows of w numbers).

    Frame 0 is the identity; ``A_i = Rp_i + sin q M1_i + (1 - cos q) M2_i``, ``p_{i+1} = p_i + R_i pp_i``,
    ``R_{i+1} = R_i A_i`` (the arithmetic of :meth:`SerialChain.frames_soa`, in this summation order).
    Joint i's sine and 1 - cos are read from rows ``s0 + i sc_step`` and ``c0 + i sc_step``; frame r's
    rotation (9 rows, row-major) is written from row ``r0 + r r_step``, its position (3 rows) from row
    ``p0 + r p_step``; with ``store_rot``, ``A_i`` (9 rows) from row ``rot0 + i sc_step``. The checker's
    records (:func:`_block_fk`, w = :data:`NB`) and the IK lanes
    (:func:`celltool.motion.ik_compiled._lanes_error`, w = its ``NB``) share this kernel. It is inlined
    into both, so that their constant row widths and distances stay visible to the compiler.
    """
    for a in range(9):
        one = 1.0 if a % 4 == 0 else 0.0
        for n in range(nb):
            W[U((r0 + a) * w + n)] = one
    for a in range(3):
        for n in range(nb):
            W[U((p0 + a) * w + n)] = 0.0
    for i in range(nq):
        r00, r01, r02 = Rp[i, 0, 0], Rp[i, 0, 1], Rp[i, 0, 2]
        r10, r11, r12 = Rp[i, 1, 0], Rp[i, 1, 1], Rp[i, 1, 2]
        r20, r21, r22 = Rp[i, 2, 0], Rp[i, 2, 1], Rp[i, 2, 2]
        m00, m01, m02 = M1[i, 0, 0], M1[i, 0, 1], M1[i, 0, 2]
        m10, m11, m12 = M1[i, 1, 0], M1[i, 1, 1], M1[i, 1, 2]
        m20, m21, m22 = M1[i, 2, 0], M1[i, 2, 1], M1[i, 2, 2]
        k00, k01, k02 = M2[i, 0, 0], M2[i, 0, 1], M2[i, 0, 2]
        k10, k11, k12 = M2[i, 1, 0], M2[i, 1, 1], M2[i, 1, 2]
        k20, k21, k22 = M2[i, 2, 0], M2[i, 2, 1], M2[i, 2, 2]
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        si = s0 + i * sc_step
        ci = c0 + i * sc_step
        roti = rot0 + i * sc_step
        ri = r0 + i * r_step
        rk = r0 + (i + 1) * r_step
        pi_ = p0 + i * p_step
        pk = p0 + (i + 1) * p_step
        for n in range(nb):
            s = W[U(si * w + n)]
            c = W[U(ci * w + n)]
            a0 = r00 + m00 * s + k00 * c
            a1 = r01 + m01 * s + k01 * c
            a2 = r02 + m02 * s + k02 * c
            a3 = r10 + m10 * s + k10 * c
            a4 = r11 + m11 * s + k11 * c
            a5 = r12 + m12 * s + k12 * c
            a6 = r20 + m20 * s + k20 * c
            a7 = r21 + m21 * s + k21 * c
            a8 = r22 + m22 * s + k22 * c
            if store_rot:
                W[U(roti * w + n)] = a0
                W[U((roti + 1) * w + n)] = a1
                W[U((roti + 2) * w + n)] = a2
                W[U((roti + 3) * w + n)] = a3
                W[U((roti + 4) * w + n)] = a4
                W[U((roti + 5) * w + n)] = a5
                W[U((roti + 6) * w + n)] = a6
                W[U((roti + 7) * w + n)] = a7
                W[U((roti + 8) * w + n)] = a8
            for a in range(3):
                u0 = W[U((ri + 3 * a) * w + n)]
                u1 = W[U((ri + 3 * a + 1) * w + n)]
                u2 = W[U((ri + 3 * a + 2) * w + n)]
                W[U((pk + a) * w + n)] = W[U((pi_ + a) * w + n)] + ((u0 * px + u1 * py) + u2 * pz)
                W[U((rk + 3 * a) * w + n)] = (u0 * a0 + u1 * a3) + u2 * a6
                W[U((rk + 3 * a + 1) * w + n)] = (u0 * a1 + u1 * a4) + u2 * a7
                W[U((rk + 3 * a + 2) * w + n)] = (u0 * a2 + u1 * a5) + u2 * a8


@_jit
def _block_points(W, nb, joint, local, X, first):  # type: ignore[no-untyped-def]
    """World positions of the points local (m, 3) fixed in the frames joint (m,): X rows 3 (first + s) + a."""
    for s in range(joint.shape[0]):
        j = joint[s]
        x, y, z = local[s, 0], local[s, 1], local[s, 2]
        o = 3 * (first + s)
        if j == 0:  # fixed to the base: the local coordinates are world coordinates
            for n in range(nb):
                _set3(X, o, n, x, y, z)
        else:
            f = j * REC
            for n in range(nb):
                r0, r1, r2 = _get3(W, f + _R, n)
                r3, r4, r5 = _get3(W, f + _R + 3, n)
                r6, r7, r8 = _get3(W, f + _R + 6, n)
                px, py, pz = _get3(W, f + _P, n)
                _set3(
                    X,
                    o,
                    n,
                    (r0 * x + r1 * y + r2 * z) + px,
                    (r3 * x + r4 * y + r5 * z) + py,
                    (r6 * x + r7 * y + r8 * z) + pz,
                )


@_jit
def _block_box_dist2(nb, X, s, PB, h, d2):  # type: ignore[no-untyped-def]
    """d2 <- squared distance of the point rows s of X to the block's box PB (half extents h[0]).

    PB: 12 rows, the box's rotation (row-major, axes as columns) and centre. The exact point-box distance:
    the offset in the box's axes, clamped to the faces.
    """
    h0, h1, h2 = h[0, 0], h[0, 1], h[0, 2]
    for n in range(nb):
        dx = X[U(s + n)] - PB[U(9 * NB + n)]
        dy = X[U(s + NB + n)] - PB[U(10 * NB + n)]
        dz = X[U(s + 2 * NB + n)] - PB[U(11 * NB + n)]
        e0 = abs(dx * PB[U(n)] + dy * PB[U(3 * NB + n)] + dz * PB[U(6 * NB + n)]) - h0
        e1 = abs(dx * PB[U(NB + n)] + dy * PB[U(4 * NB + n)] + dz * PB[U(7 * NB + n)]) - h1
        e2 = abs(dx * PB[U(2 * NB + n)] + dy * PB[U(5 * NB + n)] + dz * PB[U(8 * NB + n)]) - h2
        e0 = e0 if e0 > 0.0 else 0.0
        e1 = e1 if e1 > 0.0 else 0.0
        e2 = e2 if e2 > 0.0 else 0.0
        d2[n] = (e0 * e0 + e1 * e1) + e2 * e2


@_jit
def _block_self(nb, X, ncl0, cp_a, cp_b, cp_r2, np_a, np_b, np_r2, d2, hit):  # type: ignore[no-untyped-def]
    """Self collisions: cluster pairs (bounding spheres, the whole block), then their sphere pairs.

    X: sphere rows then cluster rows (cluster c at point index ncl0 + c).
    """
    for k in range(cp_a.shape[0]):
        a = 3 * (ncl0 + cp_a[k]) * NB
        b = 3 * (ncl0 + cp_b[k]) * NB
        r2k = cp_r2[k]
        close = 0
        for n in range(nb):
            dx = X[U(a + n)] - X[U(b + n)]
            dy = X[U(a + NB + n)] - X[U(b + NB + n)]
            dz = X[U(a + 2 * NB + n)] - X[U(b + 2 * NB + n)]
            d2[n] = dx * dx + dy * dy + dz * dz
            close += d2[n] < r2k
        if close == 0:
            continue
        for n in range(nb):
            if d2[n] < r2k and not hit[n]:
                for m in range(np_a.shape[1]):
                    r2 = np_r2[k, m]
                    if r2 < 0.0:
                        continue
                    sa = 3 * np_a[k, m] * NB + n
                    sb = 3 * np_b[k, m] * NB + n
                    ex = X[U(sa)] - X[U(sb)]
                    ey = X[U(sa + NB)] - X[U(sb + NB)]
                    ez = X[U(sa + 2 * NB)] - X[U(sb + 2 * NB)]
                    if ex * ex + ey * ey + ez * ez < r2:
                        hit[n] = True
                        break


@_jit
def _block_sphere_box(nb, X, s, r2, Rb, pb, hb, inside, hit):  # type: ignore[no-untyped-def]
    """hit |= inside and (squared distance of the point rows s of X to the box < r2), the whole block.

    The exact point-box distance (the offset in the box's axes, clamped to the faces), branch-free. Rb: (3, 3)
    box axes as columns; pb, hb: centre, half extents.
    """
    ox, oy, oz = pb[0], pb[1], pb[2]
    r00, r10, r20 = Rb[0, 0], Rb[1, 0], Rb[2, 0]
    r01, r11, r21 = Rb[0, 1], Rb[1, 1], Rb[2, 1]
    r02, r12, r22 = Rb[0, 2], Rb[1, 2], Rb[2, 2]
    h0, h1, h2 = hb[0], hb[1], hb[2]
    for n in range(nb):
        dx = X[U(s + n)] - ox
        dy = X[U(s + NB + n)] - oy
        dz = X[U(s + 2 * NB + n)] - oz
        e0 = abs(dx * r00 + dy * r10 + dz * r20) - h0
        e1 = abs(dx * r01 + dy * r11 + dz * r21) - h1
        e2 = abs(dx * r02 + dy * r12 + dz * r22) - h2
        e0 = e0 if e0 > 0.0 else 0.0
        e1 = e1 if e1 > 0.0 else 0.0
        e2 = e2 if e2 > 0.0 else 0.0
        hit[n] = hit[n] | (inside[n] & ((e0 * e0 + e1 * e1) + e2 * e2 < r2))


@_jit
def _block_obstacles(nb, X, ncl0, moving, o_reach, cl_members, cl_r2, oR, op, oh, inside, hit):  # type: ignore[no-untyped-def]
    """Spheres of moving bodies vs obstacles: cluster bounding spheres vs the obstacles' world AABBs (the
    whole block), then each sphere of a candidate cluster vs the box (exact distance)."""
    width = cl_members.shape[1]
    for mi in range(moving.shape[0]):
        c = moving[mi]
        oc = 3 * (ncl0 + c) * NB
        for o in range(op.shape[0]):
            ox, oy, oz = op[o, 0], op[o, 1], op[o, 2]
            rx, ry, rz = o_reach[mi, o, 0], o_reach[mi, o, 1], o_reach[mi, o, 2]
            near = 0
            for n in range(nb):
                inside[n] = (
                    (abs(X[U(oc + n)] - ox) <= rx)
                    & (abs(X[U(oc + NB + n)] - oy) <= ry)
                    & (abs(X[U(oc + 2 * NB + n)] - oz) <= rz)
                    & (not hit[n])  # a configuration already in collision needs no more tests
                )
                near += inside[n]
            if near == 0:
                continue
            for m in range(width):  # the exact distances, for the whole block
                r2 = cl_r2[c, m]
                if r2 >= 0.0:
                    _block_sphere_box(nb, X, 3 * cl_members[c, m] * NB, r2, oR[o], op[o], oh[o], inside, hit)


@_jit
def _block_box_box(nb, PB, hA, RB, pB, hB, inside, hit):  # type: ignore[no-untyped-def]
    """hit |= inside and (the block's box PB, half extents hA, overlaps box (RB, pB, hB)), the whole block.

    The separating-axis test of :func:`celltool.geometry.obb_overlap` (the same 15 axes and arithmetic),
    branch-free.
    PB: 12 rows, the rotation (row-major, axes as columns) and the centre of the block's box.
    """
    b00 = RB[0, 0]
    b01 = RB[0, 1]
    b02 = RB[0, 2]
    b10 = RB[1, 0]
    b11 = RB[1, 1]
    b12 = RB[1, 2]
    b20 = RB[2, 0]
    b21 = RB[2, 1]
    b22 = RB[2, 2]
    hA0, hA1, hA2 = hA[0], hA[1], hA[2]
    hB0, hB1, hB2 = hB[0], hB[1], hB[2]
    for n in range(nb):
        a00 = PB[U(0 * NB + n)]
        a01 = PB[U(1 * NB + n)]
        a02 = PB[U(2 * NB + n)]
        a10 = PB[U(3 * NB + n)]
        a11 = PB[U(4 * NB + n)]
        a12 = PB[U(5 * NB + n)]
        a20 = PB[U(6 * NB + n)]
        a21 = PB[U(7 * NB + n)]
        a22 = PB[U(8 * NB + n)]
        d0 = pB[0] - PB[U(9 * NB + n)]
        d1 = pB[1] - PB[U(10 * NB + n)]
        d2 = pB[2] - PB[U(11 * NB + n)]
        t0 = a00 * d0 + a10 * d1 + a20 * d2
        t1 = a01 * d0 + a11 * d1 + a21 * d2
        t2 = a02 * d0 + a12 * d1 + a22 * d2
        m00 = a00 * b00 + a10 * b10 + a20 * b20
        e00 = abs(m00) + 1e-12
        m01 = a00 * b01 + a10 * b11 + a20 * b21
        e01 = abs(m01) + 1e-12
        m02 = a00 * b02 + a10 * b12 + a20 * b22
        e02 = abs(m02) + 1e-12
        m10 = a01 * b00 + a11 * b10 + a21 * b20
        e10 = abs(m10) + 1e-12
        m11 = a01 * b01 + a11 * b11 + a21 * b21
        e11 = abs(m11) + 1e-12
        m12 = a01 * b02 + a11 * b12 + a21 * b22
        e12 = abs(m12) + 1e-12
        m20 = a02 * b00 + a12 * b10 + a22 * b20
        e20 = abs(m20) + 1e-12
        m21 = a02 * b01 + a12 * b11 + a22 * b21
        e21 = abs(m21) + 1e-12
        m22 = a02 * b02 + a12 * b12 + a22 * b22
        e22 = abs(m22) + 1e-12
        tb0 = m00 * t0 + m10 * t1 + m20 * t2
        tb1 = m01 * t0 + m11 * t1 + m21 * t2
        tb2 = m02 * t0 + m12 * t1 + m22 * t2
        separated = (
            (abs(t0) > hA0 + (e00 * hB0 + e01 * hB1 + e02 * hB2))
            | (abs(t1) > hA1 + (e10 * hB0 + e11 * hB1 + e12 * hB2))
            | (abs(t2) > hA2 + (e20 * hB0 + e21 * hB1 + e22 * hB2))
            | (abs(tb0) > (e00 * hA0 + e10 * hA1 + e20 * hA2) + hB0)
            | (abs(tb1) > (e01 * hA0 + e11 * hA1 + e21 * hA2) + hB1)
            | (abs(tb2) > (e02 * hA0 + e12 * hA1 + e22 * hA2) + hB2)
            | (abs(t2 * m10 - t1 * m20) > (hA1 * e20 + hA2 * e10) + (hB1 * e02 + hB2 * e01))
            | (abs(t2 * m11 - t1 * m21) > (hA1 * e21 + hA2 * e11) + (hB2 * e00 + hB0 * e02))
            | (abs(t2 * m12 - t1 * m22) > (hA1 * e22 + hA2 * e12) + (hB0 * e01 + hB1 * e00))
            | (abs(t0 * m20 - t2 * m00) > (hA2 * e00 + hA0 * e20) + (hB1 * e12 + hB2 * e11))
            | (abs(t0 * m21 - t2 * m01) > (hA2 * e01 + hA0 * e21) + (hB2 * e10 + hB0 * e12))
            | (abs(t0 * m22 - t2 * m02) > (hA2 * e02 + hA0 * e22) + (hB0 * e11 + hB1 * e10))
            | (abs(t1 * m00 - t0 * m10) > (hA0 * e10 + hA1 * e00) + (hB1 * e22 + hB2 * e21))
            | (abs(t1 * m01 - t0 * m11) > (hA0 * e11 + hA1 * e01) + (hB2 * e20 + hB0 * e22))
            | (abs(t1 * m02 - t0 * m12) > (hA0 * e12 + hA1 * e02) + (hB0 * e21 + hB1 * e20))
        )
        hit[n] = hit[n] | (inside[n] & (not separated))


@_jit
def _block_payload(  # type: ignore[no-untyped-def]
    W, nb, X, ncl0, tcp_joint, pl_R, pl_p, pl_h, pl_h_grown, pl_clusters, o_reach_payload, margin, PB, d2,
    cl_bound, cl_members, cl_r2, oR, op, oh, inside, hit,
):  # fmt: skip
    """The carried box vs the obstacles (separating axes) and vs the robot spheres (exact distance).

    PB: 12 rows, the box pose of the block (rotation row-major, then position).
    """
    f = tcp_joint * REC
    for a in range(3):
        for n in range(nb):
            r0, r1, r2 = _get3(W, f + _R + 3 * a, n)
            PB[U((9 + a) * NB + n)] = W[U((f + _P + a) * NB + n)] + (
                r0 * pl_p[0] + r1 * pl_p[1] + r2 * pl_p[2]
            )
            _set3(
                PB,
                3 * a,
                n,
                r0 * pl_R[0, 0] + r1 * pl_R[1, 0] + r2 * pl_R[2, 0],
                r0 * pl_R[0, 1] + r1 * pl_R[1, 1] + r2 * pl_R[2, 1],
                r0 * pl_R[0, 2] + r1 * pl_R[1, 2] + r2 * pl_R[2, 2],
            )
    for o in range(op.shape[0]):
        ox, oy, oz = op[o, 0], op[o, 1], op[o, 2]
        rx, ry, rz = o_reach_payload[o, 0], o_reach_payload[o, 1], o_reach_payload[o, 2]
        near = 0
        for n in range(nb):
            inside[n] = (
                (abs(PB[U(9 * NB + n)] - ox) <= rx)
                & (abs(PB[U(10 * NB + n)] - oy) <= ry)
                & (abs(PB[U(11 * NB + n)] - oz) <= rz)
                & (not hit[n])
            )
            near += inside[n]
        if near > 0:  # the separating axes, for the whole block
            _block_box_box(nb, PB, pl_h_grown, oR[o], op[o], oh[o], inside, hit)
    width = cl_members.shape[1]
    # The box's bounding sphere first (the exact box distance is at least the centre distance minus its
    # radius; the 1e-9 m slack keeps this pre-test conservative under rounding), then the box distance.
    radius = np.sqrt(pl_h[0, 0] * pl_h[0, 0] + pl_h[0, 1] * pl_h[0, 1] + pl_h[0, 2] * pl_h[0, 2]) + 1e-9
    for ci in range(pl_clusters.shape[0]):
        c = pl_clusters[ci]
        oc = 3 * (ncl0 + c) * NB
        bound = cl_bound[c] + margin
        reach = bound + radius
        reach2 = reach * reach
        near = 0
        for n in range(nb):
            dx = X[U(oc + n)] - PB[U(9 * NB + n)]
            dy = X[U(oc + NB + n)] - PB[U(10 * NB + n)]
            dz = X[U(oc + 2 * NB + n)] - PB[U(11 * NB + n)]
            inside[n] = (dx * dx + dy * dy + dz * dz < reach2) & (not hit[n])
            near += inside[n]
        if near == 0:
            continue
        _block_box_dist2(nb, X, oc, PB, pl_h, d2)  # the cluster's centre to the box: within its bound?
        b2 = bound * bound
        for n in range(nb):
            inside[n] = inside[n] & (d2[n] < b2)
        for m in range(width):  # then each sphere of the cluster, for the whole block
            r2 = cl_r2[c, m]
            if r2 < 0.0:
                continue
            _block_box_dist2(nb, X, 3 * cl_members[c, m] * NB, PB, pl_h, d2)
            for n in range(nb):
                hit[n] = hit[n] | (inside[n] & (d2[n] < r2))


@_jit
def _block_rnea(W, nq, nb, pp, axes, mass, lever, inertia, armature, gravity):  # type: ignore[no-untyped-def]
    """Joint torques of the block (rows _TAU) by RNEA in the joint frames (pinocchio's ``rnea``).

    Reads the joint rotations (_ROT, from :func:`_block_fk`), velocities and accelerations (_QD, _QDD);
    the base accelerates against gravity. Spatial vectors are [linear, angular]; the rotation A of joint
    i maps frame i + 1 to frame i, its translation is pp[i].
    """
    for n in range(nb):
        _set3(W, _V, n, 0.0, 0.0, 0.0)
        _set3(W, _V + 3, n, 0.0, 0.0, 0.0)
        _set3(W, _ACC, n, -gravity[0], -gravity[1], -gravity[2])
        _set3(W, _ACC + 3, n, 0.0, 0.0, 0.0)
    for i in range(nq):
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        wx, wy, wz = axes[i, 0], axes[i, 1], axes[i, 2]
        m = mass[i]
        cx, cy, cz = lever[i, 0], lever[i, 1], lever[i, 2]
        I00, I01, I02 = inertia[i, 0, 0], inertia[i, 0, 1], inertia[i, 0, 2]
        I10, I11, I12 = inertia[i, 1, 0], inertia[i, 1, 1], inertia[i, 1, 2]
        I20, I21, I22 = inertia[i, 2, 0], inertia[i, 2, 1], inertia[i, 2, 2]
        ri = i * REC
        rk = (i + 1) * REC
        for n in range(nb):
            a0, a1, a2 = _get3(W, ri + _ROT, n)
            a3, a4, a5 = _get3(W, ri + _ROT + 3, n)
            a6, a7, a8 = _get3(W, ri + _ROT + 6, n)
            qd = W[U((ri + _QD) * NB + n)]
            qdd = W[U((ri + _QDD) * NB + n)]
            # v_k = A^T (v_lin - p x w, w) + S qd
            lx, ly, lz = _get3(W, ri + _V, n)
            ax_, ay_, az_ = _get3(W, ri + _V + 3, n)
            tx, ty, tz = _cross(px, py, pz, ax_, ay_, az_)
            ux, uy, uz = lx - tx, ly - ty, lz - tz
            vlx = a0 * ux + a3 * uy + a6 * uz
            vly = a1 * ux + a4 * uy + a7 * uz
            vlz = a2 * ux + a5 * uy + a8 * uz
            vax = (a0 * ax_ + a3 * ay_ + a6 * az_) + wx * qd
            vay = (a1 * ax_ + a4 * ay_ + a7 * az_) + wy * qd
            vaz = (a2 * ax_ + a5 * ay_ + a8 * az_) + wz * qd
            # a_k = A^T (a_lin - p x a_ang, a_ang) + S qdd + v x S qd
            lx, ly, lz = _get3(W, ri + _ACC, n)
            ax_, ay_, az_ = _get3(W, ri + _ACC + 3, n)
            tx, ty, tz = _cross(px, py, pz, ax_, ay_, az_)
            ux, uy, uz = lx - tx, ly - ty, lz - tz
            sx, sy, sz = wx * qd, wy * qd, wz * qd
            ex, ey, ez = _cross(vlx, vly, vlz, sx, sy, sz)
            alx = (a0 * ux + a3 * uy + a6 * uz) + ex
            aly = (a1 * ux + a4 * uy + a7 * uz) + ey
            alz = (a2 * ux + a5 * uy + a8 * uz) + ez
            ex, ey, ez = _cross(vax, vay, vaz, sx, sy, sz)
            aax = (a0 * ax_ + a3 * ay_ + a6 * az_) + (ex + wx * qdd)
            aay = (a1 * ax_ + a4 * ay_ + a7 * az_) + (ey + wy * qdd)
            aaz = (a2 * ax_ + a5 * ay_ + a8 * az_) + (ez + wz * qdd)
            _set3(W, rk + _V, n, vlx, vly, vlz)
            _set3(W, rk + _V + 3, n, vax, vay, vaz)
            _set3(W, rk + _ACC, n, alx, aly, alz)
            _set3(W, rk + _ACC + 3, n, aax, aay, aaz)
            # f = I a + v x* (I v); I (v, w) = (m (v - c x w), I_c w + c x f_lin)
            tx, ty, tz = _cross(cx, cy, cz, aax, aay, aaz)
            fax, fay, faz = m * (alx - tx), m * (aly - ty), m * (alz - tz)
            gx, gy, gz = _cross(cx, cy, cz, fax, fay, faz)
            nax = I00 * aax + I01 * aay + I02 * aaz + gx
            nay = I10 * aax + I11 * aay + I12 * aaz + gy
            naz = I20 * aax + I21 * aay + I22 * aaz + gz
            tx, ty, tz = _cross(cx, cy, cz, vax, vay, vaz)
            fvx, fvy, fvz = m * (vlx - tx), m * (vly - ty), m * (vlz - tz)
            gx, gy, gz = _cross(cx, cy, cz, fvx, fvy, fvz)
            nvx = I00 * vax + I01 * vay + I02 * vaz + gx
            nvy = I10 * vax + I11 * vay + I12 * vaz + gy
            nvz = I20 * vax + I21 * vay + I22 * vaz + gz
            # v x* (f, n) = (w x f, w x n + v x f)
            ex, ey, ez = _cross(vax, vay, vaz, fvx, fvy, fvz)
            hx, hy, hz = _cross(vax, vay, vaz, nvx, nvy, nvz)
            jx, jy, jz = _cross(vlx, vly, vlz, fvx, fvy, fvz)
            _set3(W, rk + _F, n, fax + ex, fay + ey, faz + ez)
            _set3(W, rk + _F + 3, n, nax + hx + jx, nay + hy + jy, naz + hz + jz)
    for i in range(nq - 1, -1, -1):
        ri = i * REC
        rk = (i + 1) * REC
        wx, wy, wz = axes[i, 0], axes[i, 1], axes[i, 2]
        arm = armature[i]
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        for n in range(nb):
            g0, g1, g2 = _get3(W, rk + _F + 3, n)
            W[U((ri + _TAU) * NB + n)] = wx * g0 + wy * g1 + wz * g2 + arm * W[U((ri + _QDD) * NB + n)]
        if i > 0:
            # f_parent += X f: (A f, A n + p x (A f))
            for n in range(nb):
                a0, a1, a2 = _get3(W, ri + _ROT, n)
                a3, a4, a5 = _get3(W, ri + _ROT + 3, n)
                a6, a7, a8 = _get3(W, ri + _ROT + 6, n)
                f0, f1, f2 = _get3(W, rk + _F, n)
                g0, g1, g2 = _get3(W, rk + _F + 3, n)
                flx = a0 * f0 + a1 * f1 + a2 * f2
                fly = a3 * f0 + a4 * f1 + a5 * f2
                flz = a6 * f0 + a7 * f1 + a8 * f2
                nlx = a0 * g0 + a1 * g1 + a2 * g2
                nly = a3 * g0 + a4 * g1 + a5 * g2
                nlz = a6 * g0 + a7 * g1 + a8 * g2
                qx, qy, qz = _cross(px, py, pz, flx, fly, flz)
                b0, b1, b2 = _get3(W, ri + _F, n)
                _set3(W, ri + _F, n, b0 + flx, b1 + fly, b2 + flz)
                b0, b1, b2 = _get3(W, ri + _F + 3, n)
                _set3(W, ri + _F + 3, n, b0 + (nlx + qx), b1 + (nly + qy), b2 + (nlz + qz))


@_jit
def _load_block(W, M, b0, nb, row):  # type: ignore[no-untyped-def]
    """Rows ``row`` of the first nq records <- the (nb, nq) slice of M starting at configuration b0."""
    nq = M.shape[1]
    for i in range(nq):
        o = (i * REC + row) * NB
        for n in range(nb):
            W[U(o + n)] = M[b0 + n, i]


@_jit
def violations_kernel(  # type: ignore[no-untyped-def]
    Q, Qd, Qdd, mode, out, chain, geo, dyn
):
    """The checker's questions for a batch, block by block, into ``out`` (B,) bool.

    mode: 0 collisions only; 1 position limits, collisions and torques; 2 torque violations only;
    3 position limits only.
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
    limits = mode == 1 or mode == 3
    collisions = mode <= 1
    torques = mode == 1 or mode == 2
    ns = s_joint.shape[0]
    W = np.zeros((nq + 1) * REC * NB)
    X = np.empty(3 * (ns + cl_joint.shape[0]) * NB)
    PB = np.empty(12 * NB)
    d2 = np.empty(NB)
    inside = np.empty(NB, np.bool_)
    hit = np.empty(NB, np.bool_)
    for b0 in range(0, B, NB):
        nb = min(NB, B - b0)
        _load_block(W, Q, b0, nb, _Q)
        for n in range(nb):
            hit[n] = False
        if limits:
            for kk in range(limited.shape[0]):
                j = limited[kk]
                lo, hi = lower[j], upper[j]
                o = (j * REC + _Q) * NB
                for n in range(nb):
                    q = W[U(o + n)]
                    hit[n] = hit[n] | (q < lo) | (q > hi)
        if collisions or torques:
            _block_fk(W, nq, nb, Rp, pp, M1, M2)
        if collisions:
            _block_points(W, nb, s_joint, s_local, X, 0)
            _block_points(W, nb, cl_joint, cl_local, X, ns)
            _block_self(nb, X, ns, cp_a, cp_b, cp_r2, np_a, np_b, np_r2, d2, hit)
            _block_obstacles(nb, X, ns, moving, o_reach, cl_members, cl_r2, oR, op, oh, inside, hit)
            if has_payload:
                _block_payload(
                    W, nb, X, ns, tcp_joint, pl_R, pl_p, pl_h, pl_h_grown, pl_clusters, o_reach_payload,
                    margin, PB, d2, cl_bound, cl_members, cl_r2, oR, op, oh, inside, hit,
                )  # fmt: skip
        if torques:
            _load_block(W, Qd, b0, nb, _QD)
            _load_block(W, Qdd, b0, nb, _QDD)
            _block_rnea(W, nq, nb, pp, axes, mass, lever, inertia, armature, gravity)
            for i in range(nq):
                tm = tau_max[i]
                o = (i * REC + _TAU) * NB
                for n in range(nb):
                    hit[n] = hit[n] | (abs(W[U(o + n)]) > tm)
        for n in range(nb):
            out[b0 + n] = hit[n]


@_jit
def torques_kernel(Q, Qd, Qdd, out, chain, dyn):  # type: ignore[no-untyped-def]
    """Joint torques (B, nq) into ``out``."""
    Rp, pp, M1, M2 = chain
    axes, mass, lever, inertia, armature, gravity, tau_max, limited, lower, upper = dyn
    B, nq = Q.shape
    W = np.zeros((nq + 1) * REC * NB)
    for b0 in range(0, B, NB):
        nb = min(NB, B - b0)
        _load_block(W, Q, b0, nb, _Q)
        _load_block(W, Qd, b0, nb, _QD)
        _load_block(W, Qdd, b0, nb, _QDD)
        _block_fk(W, nq, nb, Rp, pp, M1, M2)
        _block_rnea(W, nq, nb, pp, axes, mass, lever, inertia, armature, gravity)
        for i in range(nq):
            o = (i * REC + _TAU) * NB
            for n in range(nb):
                out[b0 + n, i] = W[U(o + n)]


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

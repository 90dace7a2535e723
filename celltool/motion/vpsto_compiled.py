"""Compiled part of VP-STO's exact duration (numba, cached machine code).

:func:`duration_kernel` is the element-wise part of :func:`celltool.motion.vpsto.exact_duration`: from
the node moments, segment slopes and node slopes of a population of splines (three small matrix
products that stay in numpy) it finds each candidate's velocity and acceleration peaks and the shortest
duration within the limits. In numpy these are a dozen whole-array operations on (P, N, nq) arrays of a
few hundred numbers, about 0.3 ms per population in interpreter and temporary-array overhead; here
they are one loop. The arithmetic is the numpy formula's, operation for operation (IEEE, no fast-math,
no fused multiply-add), and maxima are exact in any order, so the durations are the same bit for bit
(tests/test_vpsto.py compares them on random populations).

Compiled once per machine and cached next to this module (``cache=True``; numba's cache directory rules
apply, e.g. ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def duration_kernel(
    M: np.ndarray,
    b: np.ndarray,
    slopes: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    h: float,
    floor: float,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled (its results are tested against the numpy formula)
    """Shortest durations ``out`` (P,) of rest-to-rest splines within the limits.

    Args:
        M: (P, N + 1, nq) node second derivatives ``x''(s_n)``.
        b: (P, N, nq) slopes at the start of each segment ``x'(s_n^+)``.
        slopes: (P, N + 1, nq) slopes at the nodes.
        v, a: (nq,) velocity and acceleration limits (inf: no limit).
        h: segment length 1 / N in phase.
        floor: the shortest duration [s].
        out: (P,) written.
    """
    P, n_nodes, nq = M.shape
    two_h = 2.0 * h
    for p in range(P):
        t = 0.0
        for j in range(nq):
            vel = 0.0
            acc = 0.0
            for n in range(n_nodes):
                s = abs(slopes[p, n, j])
                if s > vel:
                    vel = s
                m = abs(M[p, n, j])
                if m > acc:
                    acc = m
            for n in range(n_nodes - 1):
                m0 = M[p, n, j]
                m1 = M[p, n + 1, j]
                if m0 * m1 < 0.0:  # x'' changes sign inside the segment: x' peaks there
                    u = h * m0 / (m0 - m1)
                    peak = abs(b[p, n, j] + m0 * u + (m1 - m0) * (u * u) / two_h)
                    if peak > vel:
                        vel = peak
            if math.isfinite(v[j]):
                tv = vel / v[j]
                if tv > t:
                    t = tv
            if math.isfinite(a[j]):
                ta = math.sqrt(acc / a[j])
                if ta > t:
                    t = ta
        out[p] = t if t > floor else floor

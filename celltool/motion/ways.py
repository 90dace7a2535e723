"""Endless rotation: the 2^nq ways between two configurations and their end values.

The joints of a celltool robot rotate without end. Inverse kinematics returns joint values wrapped to
[-pi, pi); a motion may turn each joint by at most one full turn, so joint i reaches the end value
``q_e,i`` (mod 2 pi) in two *ways*: in the positive direction by the increment

    d_plus_i  = (q_e,i - q_s,i) mod 2 pi      in [0, 2 pi)

or in the negative direction by ``d_minus_i = d_plus_i - 2 pi`` in [-2 pi, 0). An edge (q_s, q_e) has
``2^nq`` ways; way ``k`` (0 <= k < 2^nq) moves joint ``i`` in the negative direction when bit ``i`` of
``k`` is set (joint 0 is the least significant bit), and ends at ``q_s + delta(k)``, which is congruent to
``q_e`` modulo 2 pi. This is the paper's ``Extend`` (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025).

``q_s`` may be unwrapped (the end value of an earlier motion); only ``q_e`` modulo 2 pi matters.

Pruning (applied by :func:`extend` and :func:`n_ways`):

- A joint whose end value equals its start value modulo 2 pi (``d_plus < eps`` or ``d_minus > -eps``)
  keeps only its (near-)zero increment: a full turn is never faster and never needed.
- A joint with finite position limits keeps only the ways that end inside ``[q_lower, q_upper]`` (with a
  tolerance of ``eps``). Limits narrower than 2 pi leave at most one way.

Rows are always returned in ascending way index ``k`` (deterministic).
"""

from __future__ import annotations

from functools import cache

import numpy as np

TWO_PI = 2.0 * np.pi
MAX_NQ = 16  #: the largest joint count a way table is built for (2^16 rows)


def wrap(x: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi): ``((x + pi) mod 2 pi) - pi``, elementwise [rad]."""
    return np.mod(np.asarray(x, dtype=float) + np.pi, TWO_PI) - np.pi


@cache
def _way_table(nq: int) -> np.ndarray:
    k = np.arange(2**nq, dtype=np.int64)[:, None]
    table = ((k >> np.arange(nq, dtype=np.int64)[None, :]) & 1).astype(bool)
    table.setflags(write=False)
    return table


def way_table(nq: int) -> np.ndarray:
    """The bit table of the ways of ``nq`` joints.

    Args:
        nq: number of joints (0 <= nq <= 16).

    Returns:
        (2^nq, nq) read-only bool array; row ``k``, column ``i`` is True when way ``k`` moves joint ``i``
        in the negative direction (bit ``i`` of ``k``).
    """
    if not 0 <= int(nq) <= MAX_NQ:
        raise ValueError(f"way table for nq={nq}: nq must be between 0 and {MAX_NQ}")
    return _way_table(int(nq))


def increments(qs: np.ndarray, qe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative increments from ``qs`` to ``qe`` (mod 2 pi), per joint.

    Args:
        qs: (..., nq) start joint values [rad], possibly unwrapped.
        qe: (..., nq) end joint values [rad]; broadcast against ``qs``.

    Returns:
        ``(d_plus, d_minus)``, each of the broadcast shape: ``d_plus`` in [0, 2 pi) and
        ``d_minus = d_plus - 2 pi`` in [-2 pi, 0) [rad].
    """
    d_plus = np.mod(np.asarray(qe, dtype=float) - np.asarray(qs, dtype=float), TWO_PI)
    # np.mod may round a tiny negative difference up to exactly 2 pi; keep the half-open interval.
    d_plus = np.where(d_plus >= TWO_PI, 0.0, d_plus)
    return d_plus, d_plus - TWO_PI


def _limits(nq: int, bound: np.ndarray | None, default: float, what: str) -> np.ndarray:
    if bound is None:
        return np.full(nq, default)
    arr = np.asarray(bound, dtype=float)
    if arr.shape != (nq,):
        raise ValueError(f"{what} must have shape ({nq},), got {arr.shape}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{what} contains NaN")
    return arr


def allowed_directions(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
    eps: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which direction each joint may take after pruning (see the module docstring).

    Args:
        qs: (..., nq) start joint values [rad].
        qe: (..., nq) end joint values [rad].
        q_lower: (nq,) lower position limits [rad] (-inf for endless joints), or None (all endless).
        q_upper: (nq,) upper position limits [rad] (inf for endless joints), or None.
        eps: tolerance [rad] for "no motion" and for the limits.

    Returns:
        ``(d_plus, d_minus, allowed)``: the increments (..., nq) and a bool array (..., nq, 2) whose
        ``[..., i, 0]`` is True when the positive way of joint i is kept and ``[..., i, 1]`` when the
        negative way is kept.
    """
    qs = np.asarray(qs, dtype=float)
    qe = np.asarray(qe, dtype=float)
    nq = np.broadcast_shapes(qs.shape, qe.shape)[-1] if qs.ndim or qe.ndim else 0
    lo = _limits(nq, q_lower, -np.inf, "q_lower")
    hi = _limits(nq, q_upper, np.inf, "q_upper")
    d_plus, d_minus = increments(qs, qe)
    still_plus = d_plus < eps
    still_minus = d_minus > -eps
    end_plus = qs + d_plus
    end_minus = qs + d_minus
    # A joint that does not move (mod 2 pi) keeps only its zero increment, on whichever side it lies.
    ok_plus = (end_plus >= lo - eps) & (end_plus <= hi + eps) & ~still_minus
    ok_minus = (end_minus >= lo - eps) & (end_minus <= hi + eps) & ~still_plus
    return d_plus, d_minus, np.stack([ok_plus, ok_minus], axis=-1)


def extend(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
    eps: float = 1e-9,
    *,
    return_index: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """End values of every kept way from ``qs`` to ``qe`` (the paper's ``Extend``).

    Args:
        qs: (nq,) start joint values [rad], possibly unwrapped.
        qe: (nq,) end joint values [rad] (any representative modulo 2 pi).
        q_lower: (nq,) lower position limits [rad], -inf for endless joints; None means all endless.
        q_upper: (nq,) upper position limits [rad], inf for endless joints; None means all endless.
        eps: tolerance [rad]: a joint with ``|wrap(qe - qs)| < eps`` keeps only its zero increment, and a
            limit is met when the end value lies within ``eps`` of it.
        return_index: also return the way index ``k`` of every row.

    Returns:
        (K, nq) end values ``qs + delta(k)`` [rad], one row per kept way, in ascending way index ``k``
        (bit ``i`` of ``k`` set = joint ``i`` moves in the negative direction). Without pruning K = 2^nq;
        K = 0 when a limited joint cannot reach ``qe`` within its limits. With ``return_index``, the pair
        ``(ends, k)`` with ``k`` a (K,) int array.
    """
    qs = np.asarray(qs, dtype=float)
    qe = np.asarray(qe, dtype=float)
    if qs.ndim != 1 or qe.shape != qs.shape:
        raise ValueError(f"extend needs two (nq,) configurations, got shapes {qs.shape} and {qe.shape}")
    nq = qs.shape[0]
    d_plus, d_minus, allowed = allowed_directions(qs, qe, q_lower, q_upper, eps)
    table = way_table(nq)
    cols = np.arange(nq)
    keep = np.all(allowed[cols[None, :], table.astype(np.intp)], axis=1)
    index = np.flatnonzero(keep)
    bits = table[index]
    ends = qs[None, :] + np.where(bits, d_minus[None, :], d_plus[None, :])
    if return_index:
        return ends, index
    return ends


def extend_many(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
    eps: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`extend` from one start to many end configurations at once.

    Args:
        qs: (nq,) start joint values [rad].
        qe: (m, nq) end joint values [rad], e.g. the IK solutions of the next task pose.
        q_lower, q_upper, eps: as in :func:`extend`.

    Returns:
        ``(ends, source, way)``: (K, nq) end values, (K,) index of the row of ``qe`` each came from and
        (K,) way index; rows ordered by source, then way index.
    """
    qs = np.asarray(qs, dtype=float)
    qe = np.atleast_2d(np.asarray(qe, dtype=float))
    if qs.ndim != 1 or qe.ndim != 2 or qe.shape[1] != qs.shape[0]:
        raise ValueError(f"extend_many needs qs (nq,) and qe (m, nq), got {qs.shape} and {qe.shape}")
    nq = qs.shape[0]
    d_plus, d_minus, allowed = allowed_directions(qs[None, :], qe, q_lower, q_upper, eps)
    table = way_table(nq)
    cols = np.arange(nq)
    # keep[m, k]: every joint of way k is allowed for end configuration m.
    keep = np.all(allowed[:, cols[None, :], table.astype(np.intp)], axis=2)
    source, way = np.nonzero(keep)
    bits = table[way]
    ends = qs[None, :] + np.where(bits, d_minus[source], d_plus[source])
    return ends, source.astype(np.intp), way.astype(np.intp)


def n_ways(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
    eps: float = 1e-9,
) -> np.ndarray | int:
    """Number of kept ways from ``qs`` to ``qe`` (the row count of :func:`extend`), without building them.

    Args:
        qs: (..., nq) start joint values [rad].
        qe: (..., nq) end joint values [rad]; broadcast against ``qs``.
        q_lower, q_upper, eps: as in :func:`extend`.

    Returns:
        The product over joints of the number of kept directions (0, 1 or 2): an int for single
        configurations, else an int array of the broadcast leading shape.
    """
    _, _, allowed = allowed_directions(qs, qe, q_lower, q_upper, eps)
    count = np.prod(allowed.sum(axis=-1), axis=-1)
    return int(count) if np.ndim(count) == 0 else count.astype(np.int64)

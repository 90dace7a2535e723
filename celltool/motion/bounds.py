"""Exact minimum-time lower bounds of rest-to-rest joint moves, and the paper's A* heuristic.

Each joint is an independent double integrator with ``|qd_j| <= v_j`` and ``|qdd_j| <= a_j``. Moving
joint j by ``D_j = |dq_j|`` from rest to rest takes at least

    T_j(D) = D / v_j + v_j / a_j      if D >= v_j^2 / a_j   (trapezoid: accelerate, cruise, brake)
    T_j(D) = 2 sqrt(D / a_j)          otherwise             (triangle)

(``a_j = inf`` gives ``D / v_j``; ``v_j = inf`` gives ``2 sqrt(D / a_j)``). The synchronized minimum
``T* = max_j T_j(D_j)`` is exact and reachable: every other joint runs a slower trapezoid that ends at the
same time (:class:`celltool.motion.trajectory.SynchronizedTrapezoid`). Obstacles and torque limits only add
constraints, so ``T*`` stays a lower bound of every valid motion; a planner's edge cost is never below it.

With endless joints the ways of an edge are independent per joint and ``T_j`` is increasing, so the
minimum of ``T*`` over the 2^nq ways is ``max_j T_j(|wrap(dq_j)|)``: :func:`min_time_over_ways` needs
no enumeration. The paper's A* heuristic ``h = max_i |dq_i| / v_i`` minimized over the ways
(:func:`astar_heuristic`) is never larger than ``T*``, so ``T*`` is the tighter admissible bound.

Every function broadcasts over leading axes, e.g. start configurations (n, 1, nq) against end
configurations (1, m, nq) give (n, m) bounds for a whole layer pair of an IK graph at once.
"""

from __future__ import annotations

import numpy as np

from celltool.motion.ways import allowed_directions, wrap


def _positive_limits(x: np.ndarray | float, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if np.any(np.isnan(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{what} limits must be positive (inf allowed), got {arr.tolist()}")
    return arr


def joint_min_time(D: np.ndarray | float, v: np.ndarray | float, a: np.ndarray | float) -> np.ndarray:
    """Minimum rest-to-rest time of single joints (trapezoid or triangle profile).

    Args:
        D: (...) distances to travel [rad], >= 0 (the absolute increments).
        v: velocity limits [rad/s], > 0, inf allowed; broadcast against ``D`` (e.g. (nq,)).
        a: acceleration limits [rad/s^2], > 0, inf allowed; broadcast against ``D``.

    Returns:
        (...) minimum durations [s] of the broadcast shape (0 where ``D == 0`` or where both limits are
        infinite; inf where ``D`` is inf, i.e. a joint with no admissible way).
    """
    D = np.abs(np.asarray(D, dtype=float))
    v = _positive_limits(v, "velocity")
    a = _positive_limits(a, "acceleration")
    D, v, a = np.broadcast_arrays(D, v, a)
    with np.errstate(divide="ignore", invalid="ignore"):
        # The distance over which a joint reaches v_j and brakes again; 0 when a is infinite.
        d_switch = np.where(np.isfinite(v), v * v / a, np.inf)
        trap = D / v + np.where(np.isfinite(v), v / a, 0.0)
        tri = 2.0 * np.sqrt(D / a)
        out = np.where(D >= d_switch, trap, tri)
    out = np.where(np.isinf(D), np.inf, out)
    return np.where(D == 0.0, 0.0, out)


def min_time(dq: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray | float:
    """Exact synchronized minimum time ``T* = max_j T_j(|dq_j|)`` of rest-to-rest moves.

    Args:
        dq: (..., nq) joint increments [rad] (signs are ignored).
        v: (nq,) velocity limits [rad/s] (inf allowed).
        a: (nq,) acceleration limits [rad/s^2] (inf allowed).

    Returns:
        (...) minimum durations [s]; a float for a single (nq,) move.
    """
    t = joint_min_time(np.abs(np.asarray(dq, dtype=float)), v, a)
    out = t.max(axis=-1) if t.shape[-1] else np.zeros(t.shape[:-1])
    return float(out) if np.ndim(out) == 0 else out


def velocity_bound(dq: np.ndarray, v: np.ndarray) -> np.ndarray | float:
    """The velocity-only bound ``max_i |dq_i| / v_i`` of one way (the paper's A* heuristic term).

    Args:
        dq: (..., nq) joint increments of a way [rad].
        v: (nq,) velocity limits [rad/s] (inf allowed: that joint adds nothing).

    Returns:
        (...) lower bounds [s]; a float for a single move.
    """
    v = _positive_limits(v, "velocity")
    t = np.abs(np.asarray(dq, dtype=float)) / v
    out = t.max(axis=-1) if t.shape[-1] else np.zeros(t.shape[:-1])
    return float(out) if np.ndim(out) == 0 else out


def _shortest_distances(
    qs: np.ndarray,
    qe: np.ndarray,
    q_lower: np.ndarray | None,
    q_upper: np.ndarray | None,
) -> np.ndarray:
    """Per joint, the smallest |increment| over the kept ways (inf where a limited joint has none)."""
    qs = np.asarray(qs, dtype=float)
    qe = np.asarray(qe, dtype=float)
    if q_lower is None and q_upper is None:
        return np.abs(wrap(qe - qs))
    d_plus, d_minus, allowed = allowed_directions(qs, qe, q_lower, q_upper)
    return np.minimum(
        np.where(allowed[..., 0], d_plus, np.inf),
        np.where(allowed[..., 1], -d_minus, np.inf),
    )


def astar_heuristic(
    qs: np.ndarray,
    qe: np.ndarray,
    v: np.ndarray,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
) -> np.ndarray | float:
    """The paper's A* heuristic minimized over the ways: ``max_i |wrap(qe_i - qs_i)| / v_i``.

    Args:
        qs: (..., nq) start joint values [rad], possibly unwrapped.
        qe: (..., nq) end joint values [rad]; broadcast against ``qs``.
        v: (nq,) velocity limits [rad/s].
        q_lower, q_upper: optional (nq,) position limits [rad]; with them only the ways that end inside
            the limits count (inf when there is none).

    Returns:
        (...) heuristic values [s] (a float for a single pair); never larger than
        :func:`min_time_over_ways`.
    """
    return velocity_bound(_shortest_distances(qs, qe, q_lower, q_upper), v)


def min_time_over_ways(
    qs: np.ndarray,
    qe: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
) -> np.ndarray | float:
    """The minimum over the 2^nq ways of the exact bound: ``max_j T_j(|wrap(qe_j - qs_j)|)``.

    Args:
        qs: (..., nq) start joint values [rad], possibly unwrapped.
        qe: (..., nq) end joint values [rad]; broadcast against ``qs``.
        v: (nq,) velocity limits [rad/s].
        a: (nq,) acceleration limits [rad/s^2].
        q_lower, q_upper: optional (nq,) position limits [rad]; with them only the ways that end inside
            the limits count (inf when there is none).

    Returns:
        (...) lower bounds [s] of any rest-to-rest motion between the two configurations modulo 2 pi
        (a float for a single pair).
    """
    return min_time(_shortest_distances(qs, qe, q_lower, q_upper), v, a)

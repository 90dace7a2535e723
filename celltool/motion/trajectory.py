"""Timed joint trajectories: the protocol every planner returns, and its building blocks.

A :class:`Trajectory` is a joint motion over ``[0, duration]`` seconds that can be sampled at many times
at once: ``sample(t)`` with ``t`` of shape (n,) returns positions [rad], velocities [rad/s] and
accelerations [rad/s^2], each (n, nq). Joint values are unwrapped (an endless joint that turns by more
than pi shows it). Times outside ``[0, duration]`` are clipped to it.

Implementations here:

- :class:`SplineTrajectory`: the clamped cubic spline in time that VP-STO optimizes (knots at ``n T / N``,
  prescribed end velocities).
- :class:`SynchronizedTrapezoid`: the exact minimum-time rest-to-rest motion under per-joint velocity
  and acceleration limits (every joint a trapezoid or triangle ending together); it realizes the bound
  of :func:`celltool.motion.bounds.min_time`.
- :class:`PiecewiseTrajectory`: segments concatenated in time (a whole palletization sequence).

TOPP-RA retimed paths (:mod:`celltool.motion.retime`) implement the same protocol.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Trajectory(Protocol):
    """A timed joint motion over ``[0, duration]``.

    Attributes:
        duration: total time [s].
        nq: number of joints.
    """

    @property
    def duration(self) -> float: ...

    @property
    def nq(self) -> int: ...

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations at times ``t``.

        Args:
            t: (n,) times [s]; values outside ``[0, duration]`` are clipped.

        Returns:
            ``(q, qd, qdd)``, each (n, nq), in rad, rad/s and rad/s^2.
        """
        ...


def _times(t: np.ndarray | float, duration: float) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(t, dtype=float))
    if arr.ndim != 1:
        raise ValueError(f"sample times must be a 1-D array, got shape {arr.shape}")
    if np.any(np.isnan(arr)):
        raise ValueError("sample times contain NaN")
    return np.clip(arr, 0.0, duration)


class SplineTrajectory:
    """A clamped cubic spline in time through equally spaced nodes (the VP-STO trajectory).

    The nodes ``y_0 .. y_N`` are reached at the knot times ``t_n = n T / N``; the spline is C2 with the
    prescribed end velocities ``qd0`` and ``qdT`` (zero for rest to rest) and, among all such C2 curves,
    has the least integrated squared acceleration.

    Args:
        nodes: (N + 1, nq) joint values at the knots [rad], ends included (N >= 1).
        T: duration [s], > 0.
        qd0: (nq,) velocity at t = 0 [rad/s]; None means zero.
        qdT: (nq,) velocity at t = T [rad/s]; None means zero.

    Attributes:
        nodes: (N + 1, nq) knot values [rad] (read-only).
        T: duration [s] (also ``duration``).
        knot_times: (N + 1,) knot times ``n T / N`` [s].
    """

    def __init__(
        self,
        nodes: np.ndarray,
        T: float,
        qd0: np.ndarray | None = None,
        qdT: np.ndarray | None = None,
    ) -> None:
        from scipy.interpolate import CubicSpline

        nodes = np.array(nodes, dtype=float)
        if nodes.ndim != 2 or nodes.shape[0] < 2:
            raise ValueError(f"spline nodes must have shape (N + 1, nq) with N >= 1, got {nodes.shape}")
        if not np.all(np.isfinite(nodes)):
            raise ValueError("spline nodes must be finite")
        T = float(T)
        if not np.isfinite(T) or T <= 0.0:
            raise ValueError(f"spline duration must be positive and finite, got {T}")
        nq = nodes.shape[1]
        qd0 = np.zeros(nq) if qd0 is None else np.asarray(qd0, dtype=float).reshape(nq)
        qdT = np.zeros(nq) if qdT is None else np.asarray(qdT, dtype=float).reshape(nq)
        nodes.setflags(write=False)
        self.nodes = nodes
        self.T = T
        self.qd0 = qd0
        self.qdT = qdT
        self.knot_times = np.linspace(0.0, T, nodes.shape[0])
        self._spline = CubicSpline(self.knot_times, nodes, axis=0, bc_type=((1, qd0), (1, qdT)))

    @property
    def duration(self) -> float:
        """Duration [s]."""
        return self.T

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.nodes.shape[1])

    @property
    def via_points(self) -> np.ndarray:
        """(N - 1, nq) interior nodes [rad] (the free variables of VP-STO)."""
        return self.nodes[1:-1]

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations at times ``t`` (see :class:`Trajectory`)."""
        tt = _times(t, self.T)
        return self._spline(tt), self._spline(tt, 1), self._spline(tt, 2)


class SynchronizedTrapezoid:
    """The time-optimal rest-to-rest motion under box velocity and acceleration limits.

    Every joint follows a trapezoidal (or triangular) velocity profile with its full acceleration
    ``a_j`` and ends at the common time ``T`` (default: the exact minimum ``T*``). A joint that needs
    less time cruises at the lower speed ``v_c = (a T - sqrt(a^2 T^2 - 4 a D)) / 2``. Joints with
    infinite acceleration move at constant speed ``D / T`` (their acceleration is an impulse at the ends,
    reported as 0).

    Args:
        q0: (nq,) start [rad].
        q1: (nq,) end [rad].
        v: (nq,) velocity limits [rad/s] (inf allowed).
        a: (nq,) acceleration limits [rad/s^2] (inf allowed).
        T: duration [s]; None means the minimum ``T*``. Must not be below ``T*``.
    """

    def __init__(
        self,
        q0: np.ndarray,
        q1: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        T: float | None = None,
    ) -> None:
        from celltool.motion.bounds import min_time

        self.q0 = np.asarray(q0, dtype=float).copy()
        self.q1 = np.asarray(q1, dtype=float).copy()
        if self.q0.ndim != 1 or self.q1.shape != self.q0.shape:
            raise ValueError(
                f"trapezoid needs two (nq,) configurations, got {self.q0.shape}, {self.q1.shape}"
            )
        dq = self.q1 - self.q0
        t_min = float(min_time(dq, v, a))
        T = t_min if T is None else float(T)
        if T < t_min * (1.0 - 1e-12) - 1e-15:
            raise ValueError(f"trapezoid duration {T} s is below the minimum {t_min} s")
        self.T = T
        D = np.abs(dq)
        self._sign = np.sign(dq)
        self._D = D
        a = np.broadcast_to(np.asarray(a, dtype=float), D.shape)
        finite = np.isfinite(a)
        if T <= 0.0:  # nothing moves
            self._vc = np.zeros_like(D)
            self._ta = np.zeros_like(D)
            self._a = np.zeros_like(D)
            return
        a_f = np.where(finite, a, 1.0)
        root = np.sqrt(np.maximum(a_f * a_f * T * T - 4.0 * a_f * D, 0.0))
        # v_c = (a T - root) / 2, written without cancellation for small D.
        vc_acc = 2.0 * a_f * D / (a_f * T + root)
        self._vc = np.where(finite, vc_acc, D / T)
        self._ta = np.where(finite, vc_acc / a_f, 0.0)
        self._a = np.where(finite, a_f, 0.0)

    @property
    def duration(self) -> float:
        """Duration [s]."""
        return self.T

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.q0.shape[0])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations at times ``t`` (see :class:`Trajectory`)."""
        tt = _times(t, self.T)[:, None]
        ta, vc, a, T = self._ta[None, :], self._vc[None, :], self._a[None, :], self.T
        rise = tt < ta
        fall = tt > T - ta
        tb = T - tt
        s = np.where(
            rise, 0.5 * a * tt**2, np.where(fall, self._D - 0.5 * a * tb**2, 0.5 * a * ta**2 + vc * (tt - ta))
        )
        sd = np.where(rise, a * tt, np.where(fall, a * tb, vc))
        sdd = np.where(rise, a, np.where(fall, -a, 0.0))
        sign = self._sign[None, :]
        return self.q0[None, :] + sign * s, sign * sd, sign * sdd


class PiecewiseTrajectory:
    """Trajectories concatenated in time: segment k runs over ``[start_k, start_k + duration_k]``.

    Consecutive segments must meet: the end position of one is the start position of the next (within
    1e-6 rad). At a shared boundary time, :meth:`sample` uses the later segment.

    Args:
        segments: the segment trajectories, in order (at least one), all with the same ``nq``.

    Attributes:
        segments: the segment trajectories.
        segment_durations: (n_segments,) durations [s].
        segment_starts: (n_segments,) start times [s].
    """

    def __init__(self, segments: Sequence[Trajectory]) -> None:
        self.segments = list(segments)
        if not self.segments:
            raise ValueError("a piecewise trajectory needs at least one segment")
        nqs = {int(s.nq) for s in self.segments}
        if len(nqs) != 1:
            raise ValueError(f"segments have different joint counts {sorted(nqs)}")
        self.segment_durations = np.array([float(s.duration) for s in self.segments])
        self.segment_starts = np.concatenate([[0.0], np.cumsum(self.segment_durations)[:-1]])
        for k in range(len(self.segments) - 1):
            end = self.segments[k].sample(np.array([self.segment_durations[k]]))[0][0]
            start = self.segments[k + 1].sample(np.array([0.0]))[0][0]
            gap = float(np.max(np.abs(end - start)))
            if gap > 1e-6:
                raise ValueError(f"segment {k + 1} starts {gap:.3g} rad away from where segment {k} ends")

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return float(self.segment_durations.sum())

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.segments[0].nq)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations at times ``t`` (see :class:`Trajectory`)."""
        tt = _times(t, self.duration)
        seg = np.clip(np.searchsorted(self.segment_starts, tt, side="right") - 1, 0, len(self.segments) - 1)
        q = np.empty((tt.shape[0], self.nq))
        qd = np.empty_like(q)
        qdd = np.empty_like(q)
        for k in np.unique(seg):
            rows = seg == k
            q[rows], qd[rows], qdd[rows] = self.segments[k].sample(tt[rows] - self.segment_starts[k])
        return q, qd, qdd

    def sample_uniform(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sample every segment at a step of at most ``dt``, including every segment boundary exactly.

        Segment k contributes ``ceil(duration_k / dt)`` equal steps; a boundary is sampled once, as the
        first point of the later segment; the last point is the end of the last segment.

        Args:
            dt: the largest time step [s], > 0.

        Returns:
            ``(t, q, qd, qdd, segment_start)``: (n,) non-decreasing times [s]; (n, nq) positions,
            velocities, accelerations; (n_segments,) int index into ``t`` of the first sample of every
            segment.
        """
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"sample step dt must be positive, got {dt}")
        ts, qs, qds, qdds, first = [], [], [], [], []
        count = 0
        last = len(self.segments) - 1
        for k, (seg, dur, start) in enumerate(
            zip(self.segments, self.segment_durations, self.segment_starts, strict=True)
        ):
            n = max(1, int(np.ceil(dur / dt - 1e-9)))
            local = np.linspace(0.0, dur, n + 1)
            if k < last:
                local = local[:-1]
            q, qd, qdd = seg.sample(local)
            first.append(count)
            count += local.shape[0]
            ts.append(start + local)
            qs.append(q)
            qds.append(qd)
            qdds.append(qdd)
        return (
            np.concatenate(ts),
            np.concatenate(qs),
            np.concatenate(qds),
            np.concatenate(qdds),
            np.asarray(first, dtype=np.intp),
        )

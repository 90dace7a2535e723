"""An example third-party celltool plugin: the ``straight-line`` planner.

Registered through the entry point group ``celltool`` (see this package's pyproject.toml)::

    [project.entry-points.celltool]
    example_straight_line = "celltool_example_plugin"

For each task pose ``i`` the planner takes one inverse kinematics solution from ``context.ik(i)``
(the first one for the first pose, then the one nearest to the previous configuration, with endless
joints unwrapped to the nearest turn) and moves between consecutive configurations in straight
joint-space lines. Each line is timed time-optimally *along the line*: with the path parameter
``s`` in [0, 1], ``q(s) = q_s + s dq``, the joint limits become ``|s'| <= V = min_j v_j/|dq_j|`` and
``|s''| <= A = min_j a_j/|dq_j|``, and the segment duration is the exact rest-to-rest minimum time of
``s``, :func:`celltool.motion.bounds.min_time` of the one-dimensional move (1, V, A). That is never
below the synchronized bound ``min_time(dq, v, a)`` of the free per-joint motion (reported in
``stats["lower_bound_s"]``).

It ignores obstacles and torque limits: it shows the plugin API, it is not a planner to trust.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from celltool import MotionProblem, MotionResult, Options, PlanContext, Register, Status, hookimpl

__version__ = "0.1.0"


class StraightLineOptions(Options):
    """Options of the ``straight-line`` planner.

    Attributes:
        unwrap: move endless joints (no position limits) to the nearest turn of each IK solution,
            so no joint turns by more than half a turn per segment.
    """

    unwrap: bool = Field(True, description="unwrap endless joints to the nearest turn")


class LineTrajectory:
    """Straight joint-space lines, each run with a trapezoidal (or triangular) profile of ``s``.

    Args:
        waypoints: (n_p, nq) joint values [rad] at the task poses.
        durations: (n_p - 1,) segment durations [s].
        s_velocity: (n_p - 1,) velocity limits V of the path parameter [1/s].
        s_acceleration: (n_p - 1,) acceleration limits A of the path parameter [1/s^2].
    """

    def __init__(
        self, waypoints: np.ndarray, durations: np.ndarray, s_velocity: np.ndarray, s_acceleration: np.ndarray
    ) -> None:
        self.waypoints = np.asarray(waypoints, dtype=float)
        self.durations = np.asarray(durations, dtype=float)
        self.V = np.asarray(s_velocity, dtype=float)
        self.A = np.asarray(s_acceleration, dtype=float)
        self.starts = np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return float(self.starts[-1])

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.waypoints.shape[1])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [rad], velocities [rad/s], accelerations [rad/s^2] at times ``t`` (n,), each (n, nq)."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        if self.durations.size == 0:
            q = np.repeat(self.waypoints[:1], t.size, axis=0)
            return q, np.zeros_like(q), np.zeros_like(q)
        k = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, self.durations.size - 1)
        tau = t - self.starts[k]
        T, A = self.durations[k], self.A[k]
        # Cruise speed vc of the profile that covers s = 0..1 in exactly T (it never exceeds V) and
        # acceleration time ta = vc / A; without an acceleration limit the profile is a constant speed.
        finite = np.isfinite(A) & (T > 0)
        Af = np.where(finite, A, 0.0)
        disc = np.maximum(Af * Af * T * T - 4.0 * Af, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            vc = np.where(
                finite, (Af * T - np.sqrt(disc)) / 2.0, np.where(T > 0, 1.0 / np.where(T > 0, T, 1.0), 0.0)
            )
            ta = np.where(finite, vc / np.where(finite, Af, 1.0), 0.0)
        A = np.where(finite, A, 0.0)
        s = np.where(
            tau < ta,
            0.5 * A * tau**2,
            np.where(tau <= T - ta, vc * (tau - ta / 2.0), 1.0 - 0.5 * A * np.maximum(T - tau, 0.0) ** 2),
        )
        sd = np.where(tau < ta, A * tau, np.where(tau <= T - ta, vc, A * np.maximum(T - tau, 0.0)))
        sdd = np.where(tau < ta, A, np.where(tau <= T - ta, 0.0, -A))
        dq = self.waypoints[k + 1] - self.waypoints[k]
        q = self.waypoints[k] + s[:, None] * dq
        return q, sd[:, None] * dq, sdd[:, None] * dq


def _nearest(candidates: np.ndarray, previous: np.ndarray, endless: np.ndarray, unwrap: bool) -> np.ndarray:
    """The candidate (row of (k, nq)) nearest to ``previous``, endless joints moved to the nearest turn."""
    c = np.array(candidates, dtype=float)
    if unwrap:
        shifted = previous + np.angle(np.exp(1j * (c - previous)))
        c = np.where(endless, shifted, c)
    return c[int(np.argmin(np.linalg.norm(c - previous, axis=1)))]


class StraightLinePlanner:
    """Straight joint-space lines between one IK solution per task pose (see the module docstring)."""

    name = "straight-line"
    version = __version__
    Options = StraightLineOptions

    def plan(self, problem: MotionProblem, options: Options, *, context: PlanContext) -> MotionResult:
        """Plan through every task pose of ``problem.scene``; no IK solution for a pose is no motion.

        The IK solutions come from the context the host passes (``context.ik(i)``: cached, filtered for
        collisions and static torques, drawn from the plan seed), so the plan is deterministic in it.
        """
        if not isinstance(options, StraightLineOptions):
            raise TypeError(f"straight-line needs StraightLineOptions, not {type(options).__name__}")
        from celltool.motion.bounds import min_time

        robot = problem.robot
        v, a = np.asarray(robot.v_max, dtype=float), np.asarray(robot.a_max, dtype=float)
        endless = ~np.isfinite(np.asarray(robot.q_lower)) & ~np.isfinite(np.asarray(robot.q_upper))
        waypoints = []
        for i in range(problem.scene.n_poses):
            solutions = np.asarray(context.ik(i), dtype=float).reshape(-1, robot.nq)
            if solutions.shape[0] == 0:
                return MotionResult.no_solution(f"no inverse kinematics solution for task pose {i}", pose=i)
            if not waypoints:
                waypoints.append(solutions[0])
            else:
                waypoints.append(_nearest(solutions, waypoints[-1], endless, options.unwrap))
        Q = np.array(waypoints)
        dq = np.abs(np.diff(Q, axis=0))  # (n_seg, nq)
        with np.errstate(divide="ignore"):
            V = np.min(np.where(dq > 0, v / dq, np.inf), axis=1, initial=np.inf)
            A = np.min(np.where(dq > 0, a / dq, np.inf), axis=1, initial=np.inf)
        moving = np.isfinite(V) | np.isfinite(A)
        durations = np.zeros(len(dq))
        for k in np.flatnonzero(moving):
            durations[k] = float(np.asarray(min_time(np.ones(1), V[k : k + 1], A[k : k + 1])).item())
        bound = np.asarray(min_time(dq, v, a), dtype=float).reshape(-1)
        trajectory = LineTrajectory(Q, durations, V, A)
        return MotionResult(
            status=Status.OK,
            cost=float(durations.sum()),
            segments=durations.tolist(),
            waypoints=Q,
            trajectory=trajectory,
            stats={"lower_bound_s": float(bound.sum()), "segments": int(len(durations))},
        )


@hookimpl
def celltool_register_planners(register: Register) -> None:
    """Register the ``straight-line`` planner."""
    register(StraightLinePlanner)

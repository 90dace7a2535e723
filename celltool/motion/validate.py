"""Dense, independent validation of a finished trajectory.

:func:`validate_trajectory` samples a timed trajectory at fine, equal time steps and checks every sample
against the robot's limits and the environment:

* joint velocities ``|qd_j| <= v_max_j`` and accelerations ``|qdd_j| <= a_max_j``;
* joint torques from inverse dynamics (pinocchio's RNEA with the carried box's inertia at the TCP,
  :meth:`celltool.motion.check.BatchChecker.reference_torques`: one ``rneaInParallel`` call for all
  samples) ``|tau_j| <= tau_max_j``;
* position limits of finite-limit joints;
* collisions, with the pinocchio/coal reference geometry of the checker
  (:meth:`celltool.motion.check.BatchChecker.reference_collisions_parallel`: one
  ``computeCollisionsInParallel`` call for all samples, the same answers as ``computeCollisions`` per
  sample), not the compiled checker's geometry: the validator is meant to be an independent check of
  what the planners produced with the compiled one.

A small relative tolerance ``tol`` absorbs rounding: a ratio up to ``1 + tol`` passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Default smallest number of samples, and the default largest time step [s].
DEFAULT_MIN_SAMPLES = 2000
DEFAULT_DT = 1e-3


@dataclass(frozen=True)
class ValidationReport:
    """The outcome of :func:`validate_trajectory`.

    Attributes:
        ok: True when no sample breaks a limit or collides.
        n_samples: number of samples checked (ends included).
        max_velocity_ratio: max over samples and joints of ``|qd_j| / v_max_j`` (joints with finite limits).
        max_acceleration_ratio: the same for ``|qdd_j| / a_max_j``.
        max_torque_ratio: the same for ``|tau_j| / tau_max_j`` (with the payload).
        n_collisions: samples in collision (coal reference).
        n_torque: samples with a torque above its limit (beyond the tolerance).
        n_position: samples outside the position limits of a finite-limit joint.
        first_violation_time: time [s] of the first sample that breaks anything, or None.
        message: one line summing up the result.
    """

    ok: bool
    n_samples: int
    max_velocity_ratio: float
    max_acceleration_ratio: float
    max_torque_ratio: float
    n_collisions: int
    n_torque: int
    n_position: int
    first_violation_time: float | None
    message: str


def _sample_times(duration: float, dt: float | None, n: int | None) -> np.ndarray:
    if not math.isfinite(duration) or duration < 0.0:
        raise ValueError(f"trajectory duration must be finite and >= 0 s, got {duration}")
    if n is not None:
        if int(n) < 2:
            raise ValueError(f"validation needs at least 2 samples, got n={n}")
        count = int(n)
    elif dt is not None:
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"validation time step dt must be positive, got {dt}")
        count = int(math.ceil(duration / dt - 1e-9)) + 1
    else:
        count = max(DEFAULT_MIN_SAMPLES, int(math.ceil(duration / DEFAULT_DT - 1e-9)) + 1)
    return np.linspace(0.0, duration, max(count, 2))


def _ratio(values: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """|values| / limits per sample and joint; 0 where the limit is infinite."""
    finite = np.isfinite(limits)
    out = np.zeros_like(values)
    out[:, finite] = np.abs(values[:, finite]) / limits[finite]
    return out


def validate_trajectory(
    trajectory: Any,
    checker: Any,
    *,
    dt: float | None = None,
    n: int | None = None,
    tol: float = 1e-6,
) -> ValidationReport:
    """Check a timed trajectory densely against limits, torques and collisions.

    Args:
        trajectory: a :class:`celltool.motion.trajectory.Trajectory` (``duration``, ``sample(t)``).
        checker: the :class:`celltool.motion.check.BatchChecker` of the robot, obstacles and payload.
        dt: sample step [s]; ``n``: number of samples (ends included). With neither, at least
            2000 samples and at most 1 ms apart.
        tol: relative tolerance on the velocity, acceleration and torque ratios (and, in rad, on the
            position limits).

    Returns:
        A :class:`ValidationReport`.
    """
    robot = checker.robot
    t = _sample_times(float(trajectory.duration), dt, n)
    q, qd, qdd = (np.asarray(x, dtype=float) for x in trajectory.sample(t))
    nq = checker.nq
    if q.shape != (len(t), nq) or qd.shape != q.shape or qdd.shape != q.shape:
        raise ValueError(f"trajectory samples must have shape ({len(t)}, {nq}), got {q.shape}")
    bad = ~np.all(np.isfinite(q) & np.isfinite(qd) & np.isfinite(qdd), axis=1)

    v_ratio = _ratio(qd, np.asarray(robot.v_max, dtype=float))
    a_ratio = _ratio(qdd, np.asarray(robot.a_max, dtype=float))

    # pinocchio's own RNEA and coal's collision checks, each over the whole trajectory in one batched
    # call (the same numbers and answers as one call per sample; never the compiled checker)
    tau = checker.reference_torques(q, qd, qdd)
    tau_ratio = _ratio(tau, np.asarray(robot.tau_max, dtype=float))

    lower = np.asarray(robot.q_lower, dtype=float)
    upper = np.asarray(robot.q_upper, dtype=float)
    out_of_range = np.any((q < lower - tol) | (q > upper + tol), axis=1)
    collides = checker.reference_collisions_parallel(q)

    limit = 1.0 + tol
    torque_bad = np.any(tau_ratio > limit, axis=1)
    kin_bad = np.any(v_ratio > limit, axis=1) | np.any(a_ratio > limit, axis=1)
    any_bad = bad | kin_bad | torque_bad | out_of_range | collides
    first = float(t[np.argmax(any_bad)]) if any_bad.any() else None

    vmax = float(v_ratio.max(initial=0.0))
    amax = float(a_ratio.max(initial=0.0))
    taumax = float(tau_ratio.max(initial=0.0))
    problems = []
    if bad.any():
        problems.append(f"{int(bad.sum())} non-finite samples")
    if vmax > limit:
        problems.append(f"velocity at {vmax:.4f} x its limit")
    if amax > limit:
        problems.append(f"acceleration at {amax:.4f} x its limit")
    if torque_bad.any():
        problems.append(f"torque at {taumax:.4f} x its limit in {int(torque_bad.sum())} samples")
    if out_of_range.any():
        problems.append(f"{int(out_of_range.sum())} samples outside the position limits")
    if collides.any():
        problems.append(f"{int(collides.sum())} samples in collision")
    ok = not problems
    if ok:
        message = f"valid: {len(t)} samples over {trajectory.duration:.4f} s"
    else:
        message = "invalid: " + "; ".join(problems) + f" (first at t = {first:.4f} s)"
    return ValidationReport(
        ok=ok,
        n_samples=len(t),
        max_velocity_ratio=vmax,
        max_acceleration_ratio=amax,
        max_torque_ratio=taumax,
        n_collisions=int(collides.sum()),
        n_torque=int(torque_bad.sum()),
        n_position=int(out_of_range.sum()),
        first_violation_time=first,
        message=message,
    )

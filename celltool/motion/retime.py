"""Time-optimal retiming of joint paths with TOPP-RA (velocity, acceleration and torque limits).

:func:`retime` turns a geometric joint path (waypoints, e.g. from AIT*) into the fastest rest-to-rest
motion along it that respects per-joint velocity, acceleration and torque limits, with the TOPP-RA
algorithm (Pham & Pham, IEEE T-RO 2018; the ``toppra`` library, MIT):

1. the path is cleaned: repeated waypoints are dropped and the rest parameterized by chord length
   ``s`` [rad, Euclidean in joint space];
2. a cubic spline ``q(s)`` through the waypoints (``toppra.SplineInterpolator``, not-a-knot) is the
   geometric path; a polyline would have zero curvature between corners and unbounded acceleration at
   them, so it is never used;
3. TOPP-RA computes the largest path velocity ``sd(s)`` on an explicit grid of ``gridpoints`` points
   with the joint velocity and acceleration constraints and, with ``use_torque``, the joint torque
   constraint (inverse dynamics = pinocchio RNEA with the payload's inertia at the TCP, interpolation
   discretization, which holds the torque limit between gridpoints far better than collocation);
4. the time parameterization is piecewise constant path acceleration between gridpoints
   (``ParametrizeConstAccel``), rest to rest (``sd = 0`` at both ends).

The result is ``None`` when the path cannot be timed within the limits (for example a payload too heavy
to hold somewhere along the path).

The spline can stray from the straight segments between waypoints that a path planner checked. Use
:func:`retime_checked` to re-check the timed motion densely and refine the path where it collides.

Infinite limits are replaced by ``UNLIMITED`` (TOPP-RA needs finite bounds). ``toppra`` is imported
lazily, and without matplotlib (:func:`import_toppra`): ``toppra.algorithm`` imports ``matplotlib.pyplot``
at import time for its plotting helpers only, 0.6-0.8 s of CPU (up to 2 s of wall time) per process.
"""

from __future__ import annotations

import importlib
import math
import sys
import threading
from functools import lru_cache
from types import ModuleType
from typing import Any

import numpy as np
from pydantic import Field

from celltool.api import Options

#: Stand-in for an infinite velocity [rad/s], acceleration [rad/s^2] or torque [N m] limit.
UNLIMITED = 1e4
#: Waypoints closer than this [rad] to the previous one are dropped.
DUPLICATE_TOL = 1e-9
#: Relative shrink of the limits given to TOPP-RA's first solve (absorbs its solver rounding).
LIMIT_PRESCALE = 2e-7
#: A joint limit that was exceeded is tightened to (1 - LIMIT_SAFETY) / ratio of itself.
LIMIT_SAFETY = 1e-5


#: The modules ``toppra`` imports only for its plotting helpers (``toppra.algorithm`` unconditionally).
TOPPRA_PLOT_MODULES = ("matplotlib", "matplotlib.pyplot")
#: Held while the stand-ins of :data:`TOPPRA_PLOT_MODULES` are in ``sys.modules`` (threads may plan).
_IMPORT_LOCK = threading.RLock()


class _DeferredModule(ModuleType):
    """Stands in for a module that is not imported yet: an attribute read imports the real module
    (``importlib.import_module(name)``) and is forwarded to it.

    A read while the stand-ins are still in ``sys.modules`` (another thread waits for
    :func:`import_toppra` to finish; the importing thread itself, if toppra used ``plt`` at import
    time) removes them first, so the real modules are imported, as without stand-ins.
    """

    def __getattr__(self, attribute: str) -> Any:
        if attribute.startswith("__"):
            raise AttributeError(attribute)
        with _IMPORT_LOCK:
            for name in TOPPRA_PLOT_MODULES:
                if isinstance(sys.modules.get(name), _DeferredModule):
                    del sys.modules[name]
            module = importlib.import_module(self.__name__)
        return getattr(module, attribute)


def import_toppra() -> ModuleType:
    """``import toppra`` without importing matplotlib.

    ``toppra.algorithm`` runs ``import matplotlib.pyplot as plt`` at import time, and uses ``plt`` only
    in its plotting helpers (``compute_feasible_sets(..., plot)``-style methods celltool never calls).
    While toppra is imported, ``matplotlib`` and ``matplotlib.pyplot`` (those not imported yet) are
    :class:`_DeferredModule` stand-ins in ``sys.modules``; they are removed right after, so a later
    ``import matplotlib`` is the real one, and toppra's ``plt`` imports the real ``matplotlib.pyplot``
    the first time a plotting helper uses it. TOPP-RA's numbers are untouched (nothing of matplotlib
    runs).

    Returns:
        The ``toppra`` module (the one already imported, if any).
    """
    module = sys.modules.get("toppra")
    if module is not None:
        return module
    with _IMPORT_LOCK:
        stand_ins = {name: _DeferredModule(name) for name in TOPPRA_PLOT_MODULES if name not in sys.modules}
        parent, child = TOPPRA_PLOT_MODULES
        if parent in stand_ins and child in stand_ins:  # ``import a.b as c`` reads ``b`` from ``a``
            stand_ins[parent].pyplot = stand_ins[child]  # type: ignore[attr-defined]
        sys.modules.update(stand_ins)
        try:
            import toppra
        finally:
            for name, stand_in in stand_ins.items():
                if sys.modules.get(name) is stand_in:
                    del sys.modules[name]
    return toppra


class RetimeOptions(Options):
    """Settings of TOPP-RA retiming.

    Attributes:
        gridpoints: number of equally spaced TOPP-RA gridpoints along the path, to which the waypoints
            are added (>= 100; at 500 and more the torque
            limits held between gridpoints to about 1e-6 in the tests).
        use_torque: add the joint torque constraint (inverse dynamics with the payload).
        check_dt: time step [s] of the dense collision re-check in :func:`retime_checked`.
        max_refinements: how often :func:`retime_checked` refines the path near a collision and
            retimes before it gives up.
        verify_limits: check the timed motion densely against the velocity, acceleration and torque
            limits and solve again with tightened limits where it overshoots between gridpoints.
        max_limit_passes: TOPP-RA solves allowed for that (the result is None if the last one still
            overshoots).
    """

    gridpoints: int = Field(default=500, ge=100, le=100_000)
    use_torque: bool = True
    check_dt: float = Field(default=1e-3, gt=0.0, le=0.1)
    max_refinements: int = Field(default=6, ge=0, le=50)
    verify_limits: bool = True
    max_limit_passes: int = Field(default=4, ge=1, le=20)


def clean_path(path: Any) -> tuple[np.ndarray, np.ndarray]:
    """Drop repeated waypoints and parameterize the rest by chord length.

    Args:
        path: (m, nq) waypoints [rad].

    Returns:
        ``(waypoints (k, nq), s (k,))`` with ``s`` the cumulative Euclidean joint-space distance [rad],
        strictly increasing from 0 (k >= 1).
    """
    P = np.asarray(path, dtype=float)
    if P.ndim != 2 or P.shape[0] < 1 or P.shape[1] < 1:
        raise ValueError(f"a path must have shape (m, nq) with m >= 1, got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("a path must contain finite joint values")
    keep = [0]
    for k in range(1, len(P)):
        if np.linalg.norm(P[k] - P[keep[-1]]) > DUPLICATE_TOL:
            keep.append(k)
    W = P[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
    return W, s


def _limits(values: Any, nq: int, what: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(values, dtype=float), (nq,)).copy()
    if np.any(np.isnan(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{what} limits must be positive (inf allowed), got {arr.tolist()}")
    return np.where(np.isfinite(arr), arr, UNLIMITED)


class RetimedTrajectory:
    """A TOPP-RA timed path (implements :class:`celltool.motion.trajectory.Trajectory`).

    Between gridpoints ``s_i`` the path acceleration ``u_i`` is constant, so with ``tau = t - t_i``:
    ``s = s_i + sd_i tau + u_i tau^2 / 2`` and ``q = q(s)``, ``qd = q'(s) sd``,
    ``qdd = q''(s) sd^2 + q'(s) u``.

    Attributes:
        waypoints: (k, nq) cleaned waypoints [rad]; ``s_waypoints`` (k,) their chord-length positions.
        gridpoints: (N + 1,) path positions of the TOPP-RA grid; ``sd`` (N + 1,) path velocities there.
        times: (N + 1,) times [s] at which the gridpoints are reached.
        duration: total duration [s].
    """

    def __init__(
        self, path: Any, waypoints: np.ndarray, s_waypoints: np.ndarray, gridpoints: Any, sd: Any
    ) -> None:
        self._path = path
        self.waypoints = waypoints
        self.s_waypoints = s_waypoints
        self.gridpoints = np.asarray(gridpoints, dtype=float)
        self.sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
        ds = np.diff(self.gridpoints)
        x = self.sd * self.sd
        self._u = 0.5 * (x[1:] - x[:-1]) / ds
        dt = 2.0 * ds / (self.sd[:-1] + self.sd[1:])
        self.times = np.concatenate([[0.0], np.cumsum(dt)])

    @classmethod
    def at_rest(cls, q: np.ndarray) -> RetimedTrajectory:
        """The zero-duration motion that stays at ``q`` (nq,) (the retiming of a path of one point)."""
        obj = cls.__new__(cls)
        obj._path = None
        obj.waypoints = np.asarray(q, dtype=float).reshape(1, -1)
        obj.s_waypoints = np.zeros(1)
        obj.gridpoints = np.zeros(1)
        obj.sd = np.zeros(1)
        obj._u = np.zeros(0)
        obj.times = np.zeros(1)
        return obj

    @property
    def duration(self) -> float:
        """Duration [s]."""
        return float(self.times[-1])

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.waypoints.shape[1])

    def path_state(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Path position ``s``, velocity ``sd`` and acceleration ``sdd`` at times ``t`` (n,) [s] (clipped)."""
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        if self._path is None:
            z = np.zeros_like(tt)
            return z, z, z
        i = np.clip(np.searchsorted(self.times, tt, side="right") - 1, 0, len(self._u) - 1)
        tau = tt - self.times[i]
        u = self._u[i]
        s = self.gridpoints[i] + self.sd[i] * tau + 0.5 * u * tau * tau
        s = np.clip(s, self.gridpoints[0], self.gridpoints[-1])
        return s, self.sd[i] + u * tau, u

    def sample(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [rad], velocities [rad/s] and accelerations [rad/s^2] at times ``t``, each (n, nq)."""
        s, sd, sdd = self.path_state(t)
        if self._path is None:
            q = np.repeat(self.waypoints, len(s), axis=0)
            return q, np.zeros_like(q), np.zeros_like(q)
        q = self._path.eval(s)
        dq = self._path.evald(s)
        ddq = self._path.evaldd(s)
        return q, dq * sd[:, None], ddq * (sd * sd)[:, None] + dq * sdd[:, None]


def retime(
    path: Any,
    robot: Any,
    payload: Any = None,
    options: RetimeOptions | None = None,
    *,
    velocity: Any = None,
    acceleration: Any = None,
    torque: Any = None,
) -> RetimedTrajectory | None:
    """Time a joint path rest to rest with TOPP-RA.

    Args:
        path: (m, nq) waypoints [rad] (repeated rows are dropped).
        robot: a RobotModel (``model``, ``v_max``, ``a_max``, ``tau_max``, ``payload_model``).
        payload: the carried :class:`celltool.geometry.Payload`, or None.
        options: :class:`RetimeOptions` (defaults if None).
        velocity: (nq,) velocity limits [rad/s]; default ``robot.v_max``.
        acceleration: (nq,) acceleration limits [rad/s^2]; default ``robot.a_max``.
        torque: (nq,) torque limits [N m]; default ``robot.tau_max``.

    Returns:
        The timed trajectory, or None when TOPP-RA finds the path not retimable within the limits.
    """
    options = options or RetimeOptions()
    W, s = clean_path(path)
    nq = W.shape[1]
    if nq != int(robot.model.nq):
        raise ValueError(f"path has {nq} joints, the robot {robot.model.nq}")
    if len(W) == 1:
        return RetimedTrajectory.at_rest(W[0])
    v = _limits(robot.v_max if velocity is None else velocity, nq, "velocity")
    a = _limits(robot.a_max if acceleration is None else acceleration, nq, "acceleration")
    tau = _limits(robot.tau_max if torque is None else torque, nq, "torque") if options.use_torque else None
    model = robot.model if payload is None else robot.payload_model(payload)

    toppra = import_toppra()

    spline = toppra.SplineInterpolator(s, W)
    # TOPP-RA enforces the limits at the gridpoints; between them the constant path acceleration can
    # overshoot slightly (measured: velocity and torque 2e-4, acceleration 1 % on random paths). Check
    # densely and, where a limit is exceeded, solve again with that joint's limit tightened.
    # The first solve uses the limits shrunk by LIMIT_PRESCALE, which absorbs TOPP-RA's solver rounding
    # (about 3e-8 relative), so straight segments pass in one solve.
    scale = 1.0 - LIMIT_PRESCALE if options.verify_limits else 1.0
    v_use, a_use = v * scale, a * scale
    tau_use = None if tau is None else tau * scale
    for _ in range(options.max_limit_passes):
        traj = _toppra(spline, W, s, v_use, a_use, tau_use, model, options.gridpoints)
        if traj is None or not options.verify_limits:
            return traj
        ratios = _limit_ratios(traj, v, a, tau, model)
        if not any(np.any(r > 1.0) for r in ratios):
            return traj
        v_use, a_use = (_tighten(x, r) for x, r in zip((v_use, a_use), ratios[:2], strict=True))
        if tau_use is not None:
            tau_use = _tighten(tau_use, ratios[2])
    return None


def _tighten(limit: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Limits (nq,) of the joints whose peak ``ratio`` exceeds 1 scaled by ``(1 - LIMIT_SAFETY) / ratio``."""
    over = ratio > 1.0
    out = limit.copy()
    out[over] = limit[over] * (1.0 - LIMIT_SAFETY) / ratio[over]
    return out


def _toppra(
    spline: Any,
    W: np.ndarray,
    s: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    tau: np.ndarray | None,
    model: Any,
    gridpoints: int,
) -> RetimedTrajectory | None:
    """One TOPP-RA solve along ``spline`` with the given limits (torque skipped when ``tau`` is None)."""
    algo = import_toppra().algorithm

    constraints = list(_limit_constraints(tuple(v.tolist()), tuple(a.tolist())))
    if tau is not None:
        constraints.append(_torque_constraint(model, tau))
    grid = _grid(s, gridpoints)
    grid[0], grid[-1] = spline.path_interval  # exact ends, or toppra rejects the grid
    instance = algo.TOPPRA(constraints, spline, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    out = instance.compute_trajectory(0.0, 0.0)
    if out is None:
        return None
    sd = np.asarray(instance.problem_data.sd_vec, dtype=float)
    if not np.all(np.isfinite(sd)) or np.any(sd[:-1] + sd[1:] <= 0.0):
        return None
    traj = RetimedTrajectory(spline, W, s, grid, sd)
    return traj if math.isfinite(traj.duration) else None


def _grid(s: np.ndarray, gridpoints: int) -> np.ndarray:
    """Equally spaced gridpoints plus every waypoint's path position.

    The spline's second derivative has kinks at the waypoints, where the joint accelerations peak, so
    the waypoints are gridpoints: TOPP-RA enforces the limits exactly there.
    """
    grid = np.union1d(np.linspace(s[0], s[-1], gridpoints), s)
    keep = np.concatenate([[True], np.diff(grid) > 1e-9 * max(s[-1], 1.0)])
    grid = grid[keep]
    grid[-1] = s[-1]
    return grid


def _limit_ratios(
    traj: RetimedTrajectory, v: np.ndarray, a: np.ndarray, tau: np.ndarray | None, model: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-joint peak ratios (nq,) of |qd| / v, |qdd| / a and |tau| / tau_max along the whole motion.

    Samples: both one-sided ends and 7 interior points of every interval between gridpoints (the path
    acceleration jumps at gridpoints; within an interval the motion is smooth).
    """
    frac = np.linspace(0.0, 1.0, 9)
    frac[-1] = 1.0 - 1e-9  # the left end value at the next gridpoint
    dt = np.diff(traj.times)
    t = (traj.times[:-1, None] + dt[:, None] * frac[None, :]).reshape(-1)
    q, qd, qdd = traj.sample(t)
    rv = np.max(np.abs(qd), axis=0) / v
    ra = np.max(np.abs(qdd), axis=0) / a
    rt = np.zeros_like(rv) if tau is None else np.max(np.abs(_rnea_batch(model, q, qd, qdd)), axis=0) / tau
    return rv, ra, rt


def _torque_constraint(model: Any, tau: np.ndarray) -> Any:
    """TOPP-RA joint torque constraint ``|tau(s, sd, sdd)| <= tau`` for ``model`` (interpolation scheme).

    Along the path the inverse dynamics are ``tau = a(s) sdd + b(s) sd^2 + c(s)`` with
    ``c = rnea(q, 0, 0)`` (gravity), ``a = rnea(q, 0, q') - c`` and ``b = rnea(q, q', q'') - c``
    (rigid-body dynamics are quadratic in the velocity). The three terms are computed for all gridpoints
    at once with ``pin.rneaInParallel`` (toppra's own constraint calls RNEA three times per gridpoint
    from Python).
    """
    constraint: Any = import_toppra().constraint

    class _BatchedJointTorque(constraint.LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.dof = len(tau)
            self.identical = True
            self.set_discretization_type(constraint.DiscretizationType.Interpolation)
            self._format_string = "    Joint torque limit (pinocchio RNEA, batched)\n"

        def compute_constraint_params(
            self, path: Any, gridpoints: np.ndarray, *args: Any, **kwargs: Any
        ) -> Any:
            if path.dof != self.dof:
                raise ValueError(f"torque constraint has {self.dof} joints, the path {path.dof}")
            q = np.asarray(path.eval(gridpoints), dtype=float)
            dq = np.asarray(path.evald(gridpoints), dtype=float)
            ddq = np.asarray(path.evaldd(gridpoints), dtype=float)
            zero = np.zeros_like(q)
            c = _rnea_batch(model, q, zero, zero)
            a = _rnea_batch(model, q, zero, dq) - c
            b = _rnea_batch(model, q, dq, ddq) - c
            n = self.dof
            F = np.vstack([np.eye(n), -np.eye(n)])
            g = np.concatenate([tau, tau])
            return constraint.canlinear_colloc_to_interpolate(
                a, b, c, F, g, None, None, gridpoints, identical=True
            )

    return _BatchedJointTorque()


def _rnea_batch(model: Any, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """RNEA torques (n, nq) for rows of ``q``, ``qd``, ``qdd`` (n, nq) in one batched pinocchio call."""
    import pinocchio as pin

    pool = _pool_for(model)
    return np.asarray(
        pin.rneaInParallel(
            1, pool, np.ascontiguousarray(q).T, np.ascontiguousarray(qd).T, np.ascontiguousarray(qdd).T
        )
    ).T


_POOLS: dict[int, tuple[Any, Any]] = {}


def _pool_for(model: Any) -> Any:
    """A one-thread ModelPool of ``model``, kept while the model lives (pools copy their model)."""
    import pinocchio as pin

    entry = _POOLS.get(id(model))
    if entry is None or entry[0] is not model:
        if len(_POOLS) > 64:
            _POOLS.clear()
        entry = (model, pin.ModelPool(model, 1))
        _POOLS[id(model)] = entry
    return entry[1]


@lru_cache(maxsize=256)
def _limit_constraints(v: tuple[float, ...], a: tuple[float, ...]) -> tuple[Any, Any]:
    """Velocity and acceleration constraints (toppra builds a description string in each constructor,
    which costs milliseconds, so they are kept per limit set; they hold no path state)."""
    constraint: Any = import_toppra().constraint

    vv, aa = np.array(v), np.array(a)
    return (
        constraint.JointVelocityConstraint(np.stack([-vv, vv], axis=1)),
        constraint.JointAccelerationConstraint(np.stack([-aa, aa], axis=1)),
    )


def retime_checked(
    path: Any,
    robot: Any,
    checker: Any,
    payload: Any = None,
    options: RetimeOptions | None = None,
    *,
    velocity: Any = None,
    acceleration: Any = None,
) -> RetimedTrajectory | None:
    """Retime a collision-free path and make sure the timed motion is collision-free too.

    The timed motion is sampled every ``options.check_dt`` seconds (at least 200 samples) and checked
    with ``checker.collisions`` and ``checker.position_violations``. On a hit, the straight segments of
    the path around each hit get their midpoints inserted (the path planner checked those segments, so
    the spline is pulled back towards them) and the path is retimed, at most ``options.max_refinements``
    times.

    Args:
        path: (m, nq) waypoints [rad] whose straight segments are collision-free.
        robot: the RobotModel.
        checker: a :class:`celltool.motion.check.BatchChecker` for the robot, obstacles and payload.
        payload: the carried box for the torque limits; default ``checker.payload``.
        options: :class:`RetimeOptions`.
        velocity, acceleration: limits, as in :func:`retime`.

    Returns:
        The timed trajectory, or None when it cannot be timed or still collides after the refinements.
    """
    options = options or RetimeOptions()
    payload = checker.payload if payload is None else payload
    W, _ = clean_path(path)
    for _attempt in range(options.max_refinements + 1):
        traj = retime(W, robot, payload, options, velocity=velocity, acceleration=acceleration)
        if traj is None:
            return None
        n = max(200, int(math.ceil(traj.duration / options.check_dt)) + 1)
        t = np.linspace(0.0, traj.duration, n)
        q = traj.sample(t)[0]
        bad = checker.collisions(q) | checker.position_violations(q)
        if not bad.any():
            return traj
        s_hit = traj.path_state(t[bad])[0]
        seg = np.clip(np.searchsorted(traj.s_waypoints, s_hit, side="right") - 1, 0, len(W) - 2)
        refine = np.unique(np.concatenate([seg - 1, seg, seg + 1]))
        refine = refine[(refine >= 0) & (refine < len(W) - 1)]
        mids = 0.5 * (W[refine] + W[refine + 1])
        W = np.insert(W, refine + 1, mids, axis=0)
    return None

"""Batched numerical inverse kinematics: damped least squares from many initial configurations.

celltool needs every inverse kinematics solution of a task pose (the nodes of the IK graph), not one.
:class:`InverseKinematics` runs a damped-least-squares (DLS) Newton iteration from ``n_seeds`` random
initial configurations per pose, for all seeds, all alternative frames of a pose (e.g. both yaws of a box
symmetric under a half turn) and, with :meth:`InverseKinematics.solve_many`, all poses of a task at once:
one stacked (B, nq) problem evaluated with the batched kinematics of
:class:`celltool.motion.kinematics.SerialChain`, where converged rows drop out of the batch.

Error and step. For a desired TCP pose (R_d, p_d) and the current one (R, p), both in the world frame,
the error is ``e = (p_d - p, log3(R_d R^T)) in R^6`` (metres, radians). With the world-aligned tip
Jacobian J = [J_v; J_w], ``de/dq = -[J_v; Jr^-1(phi) J_w] = -J_e`` (Jr the right Jacobian of SO(3) at
``phi = log3(R_d R^T)``), and the step is the damped Newton step

    dq = J_e^T (J_e J_e^T + lambda I)^-1 e

scaled down when a joint would move by more than ``max_step`` radians, then wrapped to [-pi, pi).

Success. A row is a solution when ``||e||_2 < tol`` (default 1e-4): the TCP position is then within
0.1 mm and the orientation within 1e-4 rad (0.006 degrees) of the desired pose. Rows keep iterating
(quadratic convergence: one or two more steps) until ``||e||_2 < tol * 1e-4``, so that solutions close
to a singular configuration still agree in joint space and merge. A seed whose error has not fallen by
10 % within ``patience`` iterations is given up (it is heading for a solution family the pose does not
have, where DLS settles at a least-squares residual). Every returned solution
is re-verified by forward kinematics against the same tolerance. The full 6D error is used for every
robot: a 5-axis robot can reach only some orientations of a position, so a pose it cannot reach exactly
yields no solution (an empty result), never an approximate one.

Post-processing. Solutions are wrapped to [-pi, pi) per joint; a joint with finite position limits
must have a representative ``q + 2 pi k`` inside its limits (otherwise the solution is dropped; the ways
of :mod:`celltool.motion.ways` then choose that representative). Duplicates
(``max_k |wrap(q_i,k - q_j,k)| < dedup_tol``) are merged, keeping the lower residual, and the result is
sorted lexicographically, so the output is deterministic for a given generator state. Dropping
colliding or statically torque-infeasible solutions is the caller's job (it knows the scene).

Backends. The iteration and the verification run in compiled code by default
(:mod:`celltool.motion.ik_compiled`: every row on its own from its seed to its exit, the same formulas and
exit rules); ``backend="numpy"`` runs the vectorized numpy iteration described above, the reference the
compiled kernel is tested against. The environment variable ``CELLTOOL_IK`` (``compiled`` or ``numpy``)
selects the backend of solvers created without one. Both give the same solutions to rounding (see
:mod:`celltool.motion.ik_compiled` for the rare exception), and the backend is part of
:meth:`InverseKinematics.cache_description` so that cached sets of the two never mix.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from pydantic import Field

from celltool.api import Options
from celltool.motion.ways import wrap

IK_VERSION = "1"  #: bumped whenever the solver's output for given inputs changes (part of cache keys)
#: The IK implementations: the compiled kernel (one row at a time, scalar code) and the numpy reference.
BACKENDS = ("compiled", "numpy")
#: The backend of a solver created without one (``CELLTOOL_IK``, ``compiled`` or ``numpy``, overrides it).
DEFAULT_BACKEND = "compiled"
TWO_PI = 2.0 * np.pi
POLISH_FACTOR = 1e-4  #: rows keep iterating until their error is below tol * POLISH_FACTOR


class IKOptions(Options):
    """Settings of the batched DLS inverse kinematics.

    Attributes:
        n_seeds: random initial configurations per pose (per alternative frame).
        max_iter: the most DLS iterations.
        tol: success threshold on the 6D error ``||(dp [m], dtheta [rad])||_2``.
        damping: lambda of the damped least-squares step (regularizes singular configurations).
        max_step: the largest change of any joint in one iteration [rad]; longer steps are scaled down.
        patience: a seed whose error has not fallen by 10 % within this many iterations is given up
            (it is heading for an unreachable solution family); 0 disables the test.
        dedup_tol: two solutions are one when every joint differs by less than this (mod 2 pi) [rad].
    """

    n_seeds: int = Field(default=48, ge=1, le=100_000)
    max_iter: int = Field(default=100, ge=1, le=100_000)
    tol: float = Field(default=1e-4, gt=0.0, le=1e-1)
    damping: float = Field(default=1e-6, ge=0.0, le=1.0)
    max_step: float = Field(default=1.0, gt=0.0, le=2 * np.pi)
    patience: int = Field(default=20, ge=0)
    dedup_tol: float = Field(default=1e-3, gt=0.0, lt=np.pi)


@dataclass(frozen=True)
class IKRobot:
    """The least a robot needs for inverse kinematics (a :class:`celltool.robot.RobotModel` has it all).

    Attributes:
        model: pinocchio Model, a serial chain of 1-coordinate revolute joints.
        tcp_frame_id: pinocchio frame index of the tool centre point.
        q_lower: (nq,) lower position limits [rad], -inf for endless joints.
        q_upper: (nq,) upper position limits [rad], inf for endless joints.
        key: a content key of the robot (used in cache descriptions).
        chain: the robot's :class:`celltool.motion.kinematics.SerialChain`, when it is built without a
            model (:meth:`SerialChain.from_placements`; then ``model`` may be None and ``tcp_frame_id``
            is not used); None: built from ``model`` and ``tcp_frame_id``.
    """

    model: Any
    tcp_frame_id: int
    q_lower: np.ndarray
    q_upper: np.ndarray
    key: str = ""
    chain: Any = None

    @property
    def nq(self) -> int:
        return int(self.chain.nq if self.chain is not None else self.model.nq)


@dataclass
class IKResult:
    """Solutions of one pose with their figures.

    Attributes:
        solutions: (k, nq) distinct solutions wrapped to [-pi, pi) [rad], sorted lexicographically.
        residuals: (k,) 6D error norms of the solutions.
        position_error: (k,) TCP position errors [m].
        orientation_error: (k,) TCP orientation errors [rad].
        converged_seeds: how many seeds (over all alternative frames) converged.
        seeds: how many seeds were run.
        iterations: DLS iterations run for the batch the pose was part of.
        alternative: (k,) index of the alternative frame each solution reaches.
        batch_row_iterations: problem-iterations (rows times iterations) of the whole batch.
    """

    solutions: np.ndarray
    residuals: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    converged_seeds: int
    seeds: int
    iterations: int
    alternative: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    batch_row_iterations: int = 0


def default_backend() -> str:
    """The IK backend of this process: ``CELLTOOL_IK`` when set, else :data:`DEFAULT_BACKEND`.

    Raises:
        celltool.errors.UsageError: ``CELLTOOL_IK`` names no backend (an input boundary: the user's
            environment).
    """
    backend = os.environ.get("CELLTOOL_IK", "").strip() or DEFAULT_BACKEND
    if backend not in BACKENDS:
        from celltool.errors import UsageError

        raise UsageError(
            f"unknown IK backend {backend!r} in CELLTOOL_IK; choose one of {', '.join(BACKENDS)}"
        )
    return backend


def _skew(v: np.ndarray) -> np.ndarray:
    """(B, 3) -> (B, 3, 3) cross-product matrices."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices (the SO(3) logarithm), robust near 0 and pi.

    Args:
        R: (B, 3, 3) rotation matrices.

    Returns:
        (B, 3) rotation vectors ``theta * axis`` with theta in [0, pi] [rad].
    """
    s = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    sn = np.linalg.norm(s, axis=-1)
    theta = np.arctan2(sn, c)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(sn > 1e-12, theta / sn, 1.0)
    phi = s * factor[:, None]
    near_pi = c < -0.99
    if np.any(near_pi):
        # theta close to pi: sin is small; take the axis from R + R^T = 2 (cos I + (1 - cos) a a^T).
        Rn = R[near_pi]
        cn = c[near_pi]
        aat = (0.5 * (Rn + Rn.transpose(0, 2, 1)) - cn[:, None, None] * np.eye(3)) / (1.0 - cn)[:, None, None]
        col = np.argmax(np.diagonal(aat, axis1=1, axis2=2), axis=1)
        rows = np.arange(Rn.shape[0])
        axis = aat[rows, :, col] / np.sqrt(np.maximum(aat[rows, col, col], 1e-300))[:, None]
        sign = np.where(np.einsum("bi,bi->b", axis, s[near_pi]) < 0.0, -1.0, 1.0)
        phi[near_pi] = axis * (sign * theta[near_pi])[:, None]
    return phi


def _jr_inv(phi: np.ndarray) -> np.ndarray:
    """(B, 3) rotation vectors -> (B, 3, 3) inverse right Jacobians of SO(3)."""
    theta = np.linalg.norm(phi, axis=-1)
    half = 0.5 * theta
    with np.errstate(divide="ignore", invalid="ignore"):
        big = 1.0 / theta**2 - np.cos(half) / (2.0 * theta * np.sin(half))
    coef = np.where(theta < 1e-4, 1.0 / 12.0 + theta**2 / 720.0, big)
    S = _skew(phi)
    return np.eye(3) + 0.5 * S + coef[:, None, None] * (S @ S)


def _row_norms(x: np.ndarray) -> np.ndarray:
    """The 2-norms of the rows of x (B, k): ``np.linalg.norm(x, axis=1)``'s arithmetic, without its
    argument handling (it runs three times per pose)."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def _as_frames(frames: Any, what: str = "frames") -> np.ndarray:
    """Validate one pose given as a 4x4 matrix or a list of alternative 4x4 matrices -> (m, 4, 4).

    The result is read-only and memoized by content (:func:`_rigid_frames`): a run solves the same few
    task poses for thousands of robots.
    """
    arr = np.asarray(frames, dtype=float)
    if arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or arr.shape[0] < 1:
        raise ValueError(f"{what}: expected a 4x4 pose or a list of 4x4 poses, got shape {arr.shape}")
    return _rigid_frames(np.ascontiguousarray(arr).tobytes(), arr.shape[0], what)


@lru_cache(maxsize=1024)
def _rigid_frames(data: bytes, m: int, what: str) -> np.ndarray:
    """The (m, 4, 4) frames of ``data`` once checked to be finite rigid transforms (read-only)."""
    arr = np.frombuffer(data, dtype=float).reshape(m, 4, 4)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: pose contains non-finite values")
    R = arr[:, :3, :3]
    ortho = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero(
        (ortho > 1e-6) | (det < 0.0) | np.any(np.abs(arr[:, 3] - [0, 0, 0, 1]) > 1e-9, axis=1)
    )
    if bad.size:
        raise ValueError(
            f"{what}: alternative {int(bad[0])} is not a rigid transform (rotation not orthonormal)"
        )
    return arr


class InverseKinematics:
    """Batched damped-least-squares IK of one robot (see the module docstring).

    Args:
        robot: a :class:`celltool.robot.RobotModel`, or anything with ``model`` (pinocchio Model of a
            serial revolute chain), ``tcp_frame_id``, ``q_lower``/``q_upper`` (optional: endless when
            missing) and ``key`` (optional), e.g. :class:`IKRobot` (whose ``chain``, when given, is used
            instead of ``model``).
        options: :class:`IKOptions` (defaults when None).
        backend: ``"compiled"`` (:mod:`celltool.motion.ik_compiled`) or ``"numpy"`` (the reference);
            None: :func:`default_backend` (``CELLTOOL_IK``, else :data:`DEFAULT_BACKEND`).
    """

    def __init__(self, robot: Any, options: IKOptions | None = None, backend: str | None = None) -> None:
        from celltool.motion.kinematics import SerialChain

        backend = default_backend() if backend is None else str(backend)
        if backend not in BACKENDS:
            raise ValueError(f"unknown IK backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        self.backend = backend
        self.robot = robot
        self.options = options if options is not None else IKOptions()
        chain = getattr(robot, "chain", None)
        self.chain = chain if chain is not None else SerialChain(robot.model, int(robot.tcp_frame_id))
        self._tables: tuple[Any, ...] | None = None
        self.nq = int(self.chain.nq)
        lo = getattr(robot, "q_lower", None)
        hi = getattr(robot, "q_upper", None)
        self.q_lower = (
            np.full(self.nq, -np.inf) if lo is None else np.asarray(lo, dtype=float).reshape(self.nq)
        )
        self.q_upper = (
            np.full(self.nq, np.inf) if hi is None else np.asarray(hi, dtype=float).reshape(self.nq)
        )
        self._endless = not (np.isfinite(self.q_lower).any() or np.isfinite(self.q_upper).any())
        # Seed boxes: within the limits, one turn wide.
        lo_s = np.where(
            np.isfinite(self.q_lower),
            self.q_lower,
            np.where(np.isfinite(self.q_upper), self.q_upper - TWO_PI, -np.pi),
        )
        self._seed_lo = lo_s
        self._seed_hi = np.minimum(np.where(np.isfinite(self.q_upper), self.q_upper, np.inf), lo_s + TWO_PI)

    # ------------------------------------------------------------------ description
    def cache_description(self, frames: Any, seed: int) -> dict[str, Any]:
        """The content description of an IK set (for :mod:`celltool.cache` keys).

        Args:
            frames: the pose (4x4 or list of alternative 4x4 poses).
            seed: the user's seed the generator was derived from.
        """
        key = getattr(self.robot, "key", "") or getattr(self.robot, "description", "")
        return {
            "kind": "ik",
            "version": IK_VERSION,
            "robot": key,
            "frames": _as_frames(frames).tolist(),
            "options": self.options.model_dump(mode="json"),
            "backend": self.backend,
            "seed": int(seed),
        }

    # ------------------------------------------------------------------ core
    def _error(
        self, Q: np.ndarray, Rd: np.ndarray, pd: np.ndarray, *, jacobian: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """6D errors (B, 6) and, if asked, the error Jacobians J_e (B, 6, nq) with de/dq = -J_e."""
        if jacobian:
            R, p, J = self.chain.tip_jacobian(Q)
        else:
            R, p = self.chain.tip(Q)
            J = None
        phi = log3(Rd @ R.transpose(0, 2, 1))
        e = np.concatenate([pd - p, phi], axis=1)
        if J is None:
            return e, None
        Je = np.empty_like(J)
        Je[:, :3] = J[:, :3]
        Je[:, 3:] = _jr_inv(phi) @ J[:, 3:]
        return e, Je

    def _kernel_tables(self) -> tuple[Any, ...]:
        if self._tables is None:
            from celltool.motion.ik_compiled import chain_tables

            self._tables = chain_tables(self.chain)
        return self._tables

    def _verify(self, Q: np.ndarray, Rd: np.ndarray, pd: np.ndarray) -> np.ndarray:
        """The 6D errors (B, 6) of the rows Q by forward kinematics (the backend's)."""
        if self.backend == "numpy":
            return self._error(Q, Rd, pd, jacobian=False)[0]
        from celltool.motion.ik_compiled import error_kernel

        e = np.empty((Q.shape[0], 6))
        if Q.shape[0]:
            error_kernel(np.ascontiguousarray(Q, dtype=float), Rd, pd, e, self._kernel_tables())
        return e

    def _iterate(self, Q0: np.ndarray, Rd: np.ndarray, pd: np.ndarray) -> tuple[np.ndarray, int, int]:
        """Run DLS on all rows (the backend's); every row stops by the exit rules of the module docstring.

        Returns:
            (Q, iterations, row_iterations): the final rows, the iterations run (the most steps of any
            row) and the steps of all rows (the problem-iterations).
        """
        if self.backend == "numpy":
            return self._iterate_numpy(Q0, Rd, pd)
        from celltool.motion.ik_compiled import dls_kernel

        opts = self.options
        Q = np.array(Q0, dtype=float, order="C")
        steps = np.zeros(Q.shape[0], dtype=np.int64)
        if Q.shape[0]:
            patience = opts.patience if opts.patience > 0 else opts.max_iter + 1
            settings = (
                int(opts.max_iter),
                int(patience),
                float(opts.tol),
                float(opts.tol * POLISH_FACTOR),
                float(opts.damping),
                float(opts.max_step),
            )
            dls_kernel(Q, Rd, pd, steps, self._kernel_tables(), settings)
        return Q, int(steps.max(initial=0)), int(steps.sum())

    def _iterate_numpy(self, Q0: np.ndarray, Rd: np.ndarray, pd: np.ndarray) -> tuple[np.ndarray, int, int]:
        """The numpy reference of :meth:`_iterate`: all rows at once; converged rows leave the batch."""
        opts = self.options
        Q = wrap(Q0)
        # Working copies of the rows still iterating; compacted only when some rows finish.
        idx = np.arange(Q.shape[0])
        Qa, Rda, pda = Q.copy(), Rd, pd
        best = np.full(Q.shape[0], np.inf)  # best squared error of each working row
        since = np.zeros(Q.shape[0], dtype=np.int64)  # iterations since it last improved by 10 %
        patience = opts.patience if opts.patience > 0 else opts.max_iter + 1
        eye = opts.damping * np.eye(6)
        # Rows iterate past the acceptance tolerance down to a polishing one (one or two more Newton
        # steps), so that solutions near singular wrists agree in joint space and deduplicate.
        polish = opts.tol * POLISH_FACTOR
        it = 0
        rows = 0
        while it < opts.max_iter and idx.size:
            e, Je = self._error(Qa, Rda, pda, jacobian=True)
            assert Je is not None
            err2 = np.einsum("bi,bi->b", e, e)
            improved = err2 < 0.81 * best  # the error norm fell by 10 %
            best = np.where(improved, err2, best)
            since = np.where(improved, 0, since + 1)
            # Rows leave when polished, or when stalled above the tolerance (an unreachable family).
            moving = (err2 >= polish * polish) & ((since < patience) | (err2 < opts.tol * opts.tol))
            if not moving.all():
                Q[idx[~moving]] = Qa[~moving]
                keep = moving
                idx, Qa, Rda, pda, e, Je = idx[keep], Qa[keep], Rda[keep], pda[keep], e[keep], Je[keep]
                best, since = best[keep], since[keep]
                if not idx.size:
                    break
            JeT = Je.transpose(0, 2, 1)
            A = Je @ JeT + eye
            dq = (JeT @ np.linalg.solve(A, e[:, :, None]))[:, :, 0]
            biggest = np.abs(dq).max(axis=1)
            scale = np.minimum(1.0, opts.max_step / np.maximum(biggest, 1e-300))
            Qa = wrap(Qa + dq * scale[:, None])
            it += 1
            rows += int(idx.size)
        Q[idx] = Qa
        return Q, it, rows

    def _seeds(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self._seed_lo, self._seed_hi, size=(n, self.nq))

    def _within_limits(self, Q: np.ndarray) -> np.ndarray:
        """(B,) True when every joint has a representative q + 2 pi k inside its limits."""
        lo, hi = self.q_lower, self.q_upper
        if self._endless:  # every representative is inside (the rows are finite: they converged)
            return np.ones(Q.shape[0], dtype=bool)
        finite_lo = np.isfinite(lo)
        only_hi = ~finite_lo & np.isfinite(hi)
        lo0 = np.where(finite_lo, lo, 0.0)
        hi0 = np.where(only_hi, hi, 0.0)
        rep = np.where(finite_lo, lo0 + np.mod(Q - lo0, TWO_PI), Q)
        rep = np.where(only_hi, hi0 - np.mod(hi0 - Q, TWO_PI), rep)
        ok = (rep >= lo - 1e-12) & (rep <= hi + 1e-12)
        return np.all(ok, axis=1)

    def _dedupe(self, Q: np.ndarray) -> np.ndarray:
        """(n,) mask of the rows of Q (sorted by residual) kept by the greedy deduplication: a row is
        dropped when an earlier kept row k is within ``dedup_tol`` (``max_j |wrap(Q[k, j] - Q[i, j])|``).
        The compiled backend runs :func:`celltool.motion.ik_compiled.dedupe_kernel` (the same decisions)."""
        tol = self.options.dedup_tol
        if self.backend != "numpy":
            from celltool.motion.ik_compiled import dedupe

            return dedupe(Q, tol, kept_first=True)
        taken = np.zeros(Q.shape[0], dtype=bool)
        keep = np.zeros(Q.shape[0], dtype=bool)
        if Q.shape[0]:
            dist = np.abs(wrap(Q[:, None, :] - Q[None, :, :])).max(axis=2)  # (n, n)
            for i in range(Q.shape[0]):  # n <= seeds x alternatives; not a per-iteration loop
                if not taken[i]:
                    keep[i] = True
                    taken |= dist[i] < tol
        return keep

    def _postprocess(
        self, Q: np.ndarray, e: np.ndarray, alt: np.ndarray, seeds: int, iterations: int
    ) -> IKResult:
        """Verify, filter, deduplicate and sort the rows of one pose."""
        opts = self.options
        res = _row_norms(e)
        converged = int(np.count_nonzero(res < opts.tol))
        good = res < opts.tol
        if converged:
            good &= self._within_limits(Q)
        Q, e, res, alt = Q[good], e[good], res[good], alt[good]
        order = np.argsort(res, kind="stable")
        Q, e, res, alt = Q[order], e[order], res[order], alt[order]
        keep = self._dedupe(Q)
        Q, e, res, alt = Q[keep], e[keep], res[keep], alt[keep]
        order = np.lexsort(Q.T[::-1]) if Q.shape[0] else np.zeros(0, dtype=np.intp)
        return IKResult(
            solutions=Q[order],
            residuals=res[order],
            position_error=_row_norms(e[order, :3]),
            orientation_error=_row_norms(e[order, 3:]),
            converged_seeds=converged,
            seeds=seeds,
            iterations=iterations,
            alternative=alt[order],
        )

    def solve_many_detailed(
        self,
        poses: Sequence[Any],
        rng: np.random.Generator | Sequence[np.random.Generator],
        q_init: Sequence[np.ndarray | None] | None = None,
    ) -> list[IKResult]:
        """Solve many poses in one batch, with figures per pose.

        Args:
            poses: one entry per pose: a 4x4 TCP pose (world frame) or a list of alternative 4x4 poses.
            rng: one generator for all poses (drawn in pose order), or one generator per pose (then each
                pose's seeds do not depend on the other poses).
            q_init: optional extra initial configurations per pose, each (m, nq) [rad] or None (e.g. the
                solutions of a neighbouring pose); they are tried in addition to the random seeds.

        Returns:
            One :class:`IKResult` per pose.
        """
        frames = [_as_frames(p, f"pose {i}") for i, p in enumerate(poses)]
        if isinstance(rng, np.random.Generator):
            rngs: list[np.random.Generator] = [rng] * len(frames)
        else:
            rngs = list(rng)
            if len(rngs) != len(frames):
                raise ValueError(f"got {len(rngs)} generators for {len(frames)} poses")
        inits = list(q_init) if q_init is not None else [None] * len(frames)
        if len(inits) != len(frames):
            raise ValueError(f"got {len(inits)} initial configuration sets for {len(frames)} poses")
        Q0s, Rds, pds, owner, alts = [], [], [], [], []
        for i, (F, g, extra) in enumerate(zip(frames, rngs, inits, strict=True)):
            S = self._seeds(g, self.options.n_seeds)
            if extra is not None:
                E = np.atleast_2d(np.asarray(extra, dtype=float))
                if E.ndim != 2 or E.shape[1] != self.nq:
                    raise ValueError(f"q_init of pose {i} must have shape (m, {self.nq}), got {E.shape}")
                S = np.vstack([S, E])
            m = F.shape[0]
            Q0s.append(np.tile(S, (m, 1)))
            Rds.append(np.repeat(F[:, :3, :3], S.shape[0], axis=0))
            pds.append(np.repeat(F[:, :3, 3], S.shape[0], axis=0))
            owner.append(np.full(m * S.shape[0], i))
            alts.append(np.repeat(np.arange(m), S.shape[0]))
        if not frames:
            return []
        Q0 = np.vstack(Q0s)
        Rd = np.ascontiguousarray(np.concatenate(Rds))
        pd = np.ascontiguousarray(np.concatenate(pds))
        own = np.concatenate(owner)
        alt = np.concatenate(alts)
        Q, iterations, row_iterations = self._iterate(Q0, Rd, pd)
        e = self._verify(Q, Rd, pd)  # verification by forward kinematics
        out = []
        for i in range(len(frames)):
            rows = own == i
            result = self._postprocess(Q[rows], e[rows], alt[rows], int(rows.sum()), iterations)
            result.batch_row_iterations = row_iterations
            out.append(result)
        return out

    def solve_detailed(
        self, frames: Any, rng: np.random.Generator, q_init: np.ndarray | None = None
    ) -> IKResult:
        """Solve one pose, with figures (see :meth:`solve`)."""
        return self.solve_many_detailed([frames], [rng], [q_init])[0]

    def solve(self, frames: Any, rng: np.random.Generator, q_init: np.ndarray | None = None) -> np.ndarray:
        """All distinct IK solutions of one pose.

        Args:
            frames: the desired TCP pose, a 4x4 matrix in the world (robot base) frame, or a list of
                alternative 4x4 poses (solutions of any of them count).
            rng: the generator the random initial configurations are drawn from.
            q_init: optional (m, nq) extra initial configurations [rad].

        Returns:
            (k, nq) solutions wrapped to [-pi, pi) [rad], deduplicated, verified by forward kinematics,
            sorted lexicographically; (0, nq) when the pose is unreachable.
        """
        return self.solve_detailed(frames, rng, q_init).solutions

    def solve_many(
        self,
        poses: Sequence[Any],
        rng: np.random.Generator | Sequence[np.random.Generator],
        q_init: Sequence[np.ndarray | None] | None = None,
    ) -> list[np.ndarray]:
        """:meth:`solve` for all poses of a task in one batch (see :meth:`solve_many_detailed`)."""
        return [r.solutions for r in self.solve_many_detailed(poses, rng, q_init)]

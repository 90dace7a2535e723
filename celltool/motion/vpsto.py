"""VP-STO: via-point-based stochastic trajectory optimization, batched in numpy.

This module rebuilds VP-STO from its paper: J. Jankowski, L. Brudermüller, N. Hawes, S. Calinon,
"VP-STO: Via-point-based Stochastic Trajectory Optimization for Reactive Robot Behavior", ICRA 2023
(arXiv 2210.04067). It follows the paper's description; no code of the reference implementation is used.

Representation. A rest-to-rest motion from ``q0`` to ``qT`` is a clamped cubic spline through ``N + 1``
equally spaced nodes ``y_0 = q0, y_1 .. y_{N-1}, y_N = qT`` in the phase ``s = t / T`` in [0, 1], with
end slopes ``m_0 = T qd0`` and ``m_N = T qdT`` (zero here). The spline, its first and its second
derivative at fixed phases are linear in ``w = (y_0 .. y_N, m_0, m_N)``; the maps are precomputed once per
``(N, n_eval)`` (:func:`spline_maps`), so a whole population is evaluated by three matrix products:
``q = x(s)``, ``qd = x'(s) / T``, ``qdd = x''(s) / T^2``.

Duration. For a rest-to-rest spline the shape ``x`` does not depend on ``T``, and the smallest ``T``
that keeps every joint within its velocity and acceleration limits has a closed form
(:func:`exact_duration`): ``x''`` is piecewise linear, so its extrema are at the nodes; ``x'`` is
piecewise quadratic, so its extrema are at the nodes or where ``x''`` changes sign inside a segment.
Hence ``T = max_j max(max|x'_j| / v_j, sqrt(max|x''_j| / a_j))``, exact, at every time (not only at the
evaluation points), including both ends. Every trajectory VP-STO returns therefore lasts at least the
exact lower bound :func:`celltool.motion.bounds.min_time` and respects the velocity and acceleration
limits everywhere.

Search. The interior via-points ``p`` are searched by CMA-ES (pycma, ``cma.CMAEvolutionStrategy``) in
whitened coordinates ``p = mu + L x`` of the smoothness prior: ``mu`` is the minimum-acceleration path
between the ends and ``L L^T = (Phi''_p^T Phi''_p / n_eval)^-1`` (the same for every joint). The search
starts at ``x = 0`` (the prior mean) or at a warm start with step size ``sigma_init``. Each candidate costs
``T + 100 n_c``, where ``n_c`` counts the evaluation points (``n_eval`` phases, ends included) at which the
supplied ``violations`` function reports a violation (collision, torque or position limit). The whole
population is checked in one call of ``violations`` with ``pop_size * n_eval`` rows.

Feasibility. A candidate with ``n_c = 0`` on the coarse grid may still pass through a thin obstacle
between two evaluation points. The shortest coarse-feasible candidate found since the last check is
therefore re-checked at ``dense_factor * n_eval`` phases (every ``dense_every`` iterations, at every
iteration of a feasibility run, and when the run ends) before it becomes the best feasible one. When the
dense check fails, the candidate's cost gets the penalty of its dense violations (scaled to the coarse
grid; CMA-ES sees it when the candidate is from the population being told), so the search moves away.
Only densely verified candidates make a result ``valid``.

Step size. The default ``sigma_init = 0.5`` spreads the via-points by only a few hundredths of a radian
(the prior standard deviation is 0.02-0.07 rad): a local refinement, right for free space and warm
starts. To get around obstacles at the one-radian scale, use ``sigma_init`` of about 10-30.

BLAS threads. The per-iteration matrices are tiny, and multi-threaded BLAS only adds overhead: on a busy
machine it slowed CMA-ES down more than tenfold at 8 via-points. :func:`optimize` therefore limits
numpy's OpenBLAS to ``blas_threads`` threads (default 1) while it runs and restores the previous count
afterwards (:func:`blas_thread_limit`; no environment variable is touched). Where numpy uses another
BLAS, set ``OPENBLAS_NUM_THREADS=1`` / ``OMP_NUM_THREADS=1`` / ``MKL_NUM_THREADS=1`` in the environment
of the process before numpy is imported.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from pydantic import Field, model_validator

from celltool.api import Options
from celltool.motion.blas import blas_thread_limit, blas_threads  # noqa: F401 (re-exported)
from celltool.motion.trajectory import SplineTrajectory, Trajectory

T_FLOOR = 1e-3  #: the shortest duration VP-STO returns [s] (a move of (nearly) zero length)
VPSTO_VERSION = "1"  #: bumped whenever the optimizer's output for given inputs changes (part of cache keys)

Violations = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``violations(Q, Qd, Qdd) -> (B,) bool``: True where a configuration is invalid. Q, Qd, Qdd are (B, nq)
positions [rad], velocities [rad/s] and accelerations [rad/s^2]."""


class VPSTOOptions(Options):
    """Settings of one VP-STO run.

    Attributes:
        n_via: number of spline segments N; the free via-points are the N - 1 interior nodes.
        n_eval: evaluation points per candidate (phases ``linspace(0, 1, n_eval)``, ends included) at
            which constraint violations are counted.
        pop_size: CMA-ES population size (candidates per iteration).
        max_iter: the most CMA-ES iterations.
        sigma_init: initial CMA-ES step size in whitened coordinates. 0.5 is a local search (via-points
            move by a few hundredths of a radian); use 10-30 near obstacles.
        tolfun: CMA-ES stops when the cost values of recent iterations differ by less than this [s].
        tolfunhist: CMA-ES stops when the best cost of each of the last ``10 + 30 dim / pop_size``
            iterations varies by less than this [s] (0: off). Near obstacles some candidates of every
            population violate constraints, so ``tolfun`` never triggers; this stops the run once the
            best stops improving (measured: the same durations in about half the iterations).
        cma_active: use active covariance adaptation (negative updates from the worst candidates).
        stop_at_first_feasible: stop as soon as a candidate passes the dense check (feasibility runs).
        dense_factor: the dense re-check uses ``dense_factor * n_eval`` phases.
        dense_every: iterations between dense re-checks of the best new coarse-feasible candidate
            (1: every iteration; the last candidate is always checked when the run ends, and with
            ``stop_at_first_feasible`` every iteration is checked).
        violation_weight: cost per violating evaluation point [s] (the paper's 100).
        blas_threads: numpy's OpenBLAS threads during the run (restored afterwards); None leaves the
            count alone. It changes speed, never results.
    """

    n_via: int = Field(default=5, ge=2, le=64)
    n_eval: int = Field(default=100, ge=2, le=100_000)
    pop_size: int = Field(default=25, ge=2, le=10_000)
    max_iter: int = Field(default=1000, ge=1)
    sigma_init: float = Field(default=0.5, gt=0.0, le=1e3)
    tolfun: float = Field(default=1e-6, ge=0.0, le=1e3)
    tolfunhist: float = Field(default=1e-4, ge=0.0, le=1e3)
    cma_active: bool = True
    stop_at_first_feasible: bool = False
    dense_factor: int = Field(default=10, ge=1, le=1000)
    dense_every: int = Field(default=10, ge=1)
    violation_weight: float = Field(default=100.0, gt=0.0, le=1e9)
    blas_threads: int | None = Field(default=1, ge=1)

    @model_validator(mode="after")
    def _enough_points(self) -> VPSTOOptions:
        if self.n_eval < self.n_via + 1:
            raise ValueError(f"n_eval ({self.n_eval}) must be at least n_via + 1 ({self.n_via + 1})")
        return self


@dataclass(frozen=True)
class SplineMaps:
    """Linear maps of the clamped cubic spline with ``n_via`` equal segments on s in [0, 1].

    All maps act on ``w = (y_0 .. y_N, m_0, m_N)`` (length N + 3), column form: for ``W`` of shape
    (..., N + 3, nq), ``phi @ W`` is (..., n_eval, nq).

    Attributes:
        n_via: N, the number of segments.
        n_eval: number of phases.
        s: (n_eval,) phases ``linspace(0, 1, n_eval)``.
        phi: (n_eval, N + 3) map to x(s).
        dphi: (n_eval, N + 3) map to x'(s) (derivative in s).
        ddphi: (n_eval, N + 3) map to x''(s).
        moments: (N + 1, N + 3) map to the node second derivatives ``M_n = x''(s_n)``.
        seg_slopes: (N, N + 3) map to ``b_n = x'(s_n^+)``, the slope at the start of segment n.
        node_slopes: (N + 1, N + 3) map to ``x'(s_n)`` at every node.
        prior_mean: (N - 1, 4) map from ``(y_0, y_N, m_0, m_N)`` to the minimum-acceleration interior
            nodes (the prior mean over ``n_eval`` phases).
        prior_chol: (N - 1, N - 1) lower Cholesky factor L of the prior covariance
            ``(Phi''_p^T Phi''_p / n_eval)^-1`` of the interior nodes.
    """

    n_via: int
    n_eval: int
    s: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    ddphi: np.ndarray
    moments: np.ndarray
    seg_slopes: np.ndarray
    node_slopes: np.ndarray
    prior_mean: np.ndarray
    prior_chol: np.ndarray


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def _node_maps(N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Node maps of N equal segments: (E (N+1, N+3), M (N+1, N+3), b (N, N+3), x' at nodes (N+1, N+3))."""
    h = 1.0 / N
    nw = N + 3
    iy = np.arange(N + 1)
    im0, imN = N + 1, N + 2
    # Moment equations A M = B w of the clamped spline.
    A = np.zeros((N + 1, N + 1))
    B = np.zeros((N + 1, nw))
    A[0, 0], A[0, 1] = 2.0, 1.0
    B[0, 0], B[0, 1], B[0, im0] = -6.0 / h**2, 6.0 / h**2, -6.0 / h
    for n in range(1, N):
        A[n, n - 1 : n + 2] = (1.0, 4.0, 1.0)
        B[n, n - 1 : n + 2] = np.array([1.0, -2.0, 1.0]) * 6.0 / h**2
    A[N, N - 1], A[N, N] = 1.0, 2.0
    B[N, N - 1], B[N, N], B[N, imN] = 6.0 / h**2, -6.0 / h**2, 6.0 / h
    Gm = np.linalg.solve(A, B)
    E = np.zeros((N + 1, nw))
    E[iy, iy] = 1.0
    Gb = (E[1:] - E[:-1]) / h - h * (2.0 * Gm[:-1] + Gm[1:]) / 6.0
    Gd = np.vstack([Gb, Gb[-1] + 0.5 * h * (Gm[-2] + Gm[-1])])
    return _readonly(E), _readonly(Gm), _readonly(Gb), _readonly(Gd)


@lru_cache(maxsize=64)
def spline_maps(n_via: int, n_eval: int) -> SplineMaps:
    """The precomputed linear maps of the VP-STO spline (cached per ``(n_via, n_eval)``).

    Args:
        n_via: number of segments N >= 1.
        n_eval: number of phases, at least N + 1 (so that the prior is defined).

    Returns:
        The :class:`SplineMaps` (read-only arrays).
    """
    N = int(n_via)
    K = int(n_eval)
    if N < 1 or K < N + 1:
        raise ValueError(f"spline maps need n_via >= 1 and n_eval >= n_via + 1, got {n_via}, {n_eval}")
    h = 1.0 / N
    im0, imN = N + 1, N + 2
    E, Gm, Gb, Gd = _node_maps(N)

    s = np.linspace(0.0, 1.0, K)
    seg = np.minimum((s / h).astype(np.intp), N - 1)
    u = (s - seg * h)[:, None]
    dM = Gm[seg + 1] - Gm[seg]
    phi = E[seg] + u * Gb[seg] + 0.5 * u**2 * Gm[seg] + u**3 / (6.0 * h) * dM
    dphi = Gb[seg] + u * Gm[seg] + u**2 / (2.0 * h) * dM
    ddphi = Gm[seg] + (u / h) * dM

    if N >= 2:
        inner = np.arange(1, N)
        bound = np.array([0, N, im0, imN])
        P = ddphi[:, inner]
        PtP = P.T @ P
        prior_mean = -np.linalg.solve(PtP, P.T @ ddphi[:, bound])
        cov = np.linalg.inv(PtP / K)
        prior_chol = np.linalg.cholesky(0.5 * (cov + cov.T))
    else:
        prior_mean = np.zeros((0, 4))
        prior_chol = np.zeros((0, 0))
    return SplineMaps(
        n_via=N,
        n_eval=K,
        s=_readonly(s),
        phi=_readonly(phi),
        dphi=_readonly(dphi),
        ddphi=_readonly(ddphi),
        moments=Gm,
        seg_slopes=Gb,
        node_slopes=Gd,
        prior_mean=_readonly(prior_mean),
        prior_chol=_readonly(prior_chol),
    )


def exact_duration(
    W: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, *, floor: float = T_FLOOR
) -> np.ndarray:
    """The smallest duration that keeps rest-to-rest splines within velocity and acceleration limits.

    Exact over the whole spline (not only at sample points): acceleration extrema are at the nodes,
    velocity extrema at the nodes or at the sign changes of the second derivative inside a segment.
    The node maps are applied in numpy, the peaks are found by a compiled loop
    (:func:`celltool.motion.vpsto_compiled.duration_kernel`).

    Args:
        W: (P, N + 3, nq) spline coefficients ``(y_0 .. y_N, m_0, m_N)`` per candidate and joint, with
            ``m_0 = m_N = 0`` (rest to rest).
        v_max: (nq,) velocity limits [rad/s] (inf allowed).
        a_max: (nq,) acceleration limits [rad/s^2] (inf allowed).
        floor: the shortest duration returned [s].

    Returns:
        (P,) durations T [s].
    """
    from celltool.motion.vpsto_compiled import duration_kernel

    W = np.asarray(W, dtype=float)
    N = W.shape[-2] - 3
    _, Gm, Gb, Gd = _node_maps(N)
    out = np.empty(W.shape[0])
    duration_kernel(
        Gm @ W,  # (P, N+1, nq) node moments
        Gb @ W,  # (P, N, nq) segment start slopes
        Gd @ W,  # (P, N+1, nq) node slopes
        np.asarray(v_max, dtype=float),
        np.asarray(a_max, dtype=float),
        1.0 / N,
        float(floor),
        out,
    )
    return out


@dataclass
class VPSTOResult:
    """The outcome of one VP-STO run.

    Attributes:
        T: duration [s] of the returned trajectory.
        cost: its cost ``T + violation_weight * n_c`` [s].
        n_c: number of violating evaluation points of the returned trajectory (0 when valid).
        valid: True when a candidate with ``n_c == 0`` that also passed the dense re-check was found;
            the returned trajectory is then the shortest such candidate.
        trajectory: the best trajectory (the best valid one when ``valid``, else the lowest-cost one).
        via_points: (n_via - 1, nq) its interior nodes [rad].
        iterations: CMA-ES iterations run.
        evaluations: candidates evaluated (the initial mean included).
        dense_checks: dense re-checks run.
        stop_reason: why the run ended: ``max_iter``, ``feasible`` (``stop_at_first_feasible``),
            ``lower_bound`` (a valid candidate as short as the exact bound, e.g. a zero move), or pycma's
            termination criteria (e.g. ``tolfun``).
        timing: wall-clock seconds spent in CMA-ES ask/tell (``cma``), in candidate evaluation including
            the ``violations`` calls (``evaluate``) and in the dense re-checks (``dense``).
    """

    T: float
    cost: float
    n_c: int
    valid: bool
    trajectory: SplineTrajectory
    via_points: np.ndarray
    iterations: int
    evaluations: int
    dense_checks: int = 0
    stop_reason: str = ""
    timing: dict[str, float] = field(default_factory=dict)


def _vector(x: Any, nq: int | None, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or (nq is not None and arr.shape[0] != nq):
        want = f"({nq},)" if nq is not None else "(nq,)"
        raise ValueError(f"{what} must have shape {want}, got {arr.shape}")
    return arr


class _Problem:
    """Evaluation of whole populations of interior via-points (internal)."""

    def __init__(
        self,
        q0: np.ndarray,
        qT: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        violations: Violations,
        opts: VPSTOOptions,
    ) -> None:
        self.q0, self.qT, self.v, self.a = q0, qT, v, a
        self.violations = violations
        self.opts = opts
        self.nq = q0.shape[0]
        self.N = opts.n_via
        self.maps = spline_maps(opts.n_via, opts.n_eval)
        self.dense = spline_maps(opts.n_via, opts.n_eval * opts.dense_factor)
        wb = np.zeros((4, self.nq))
        wb[0], wb[1] = q0, qT
        self.mu = self.maps.prior_mean @ wb  # (N-1, nq)
        self.L = np.asarray(self.maps.prior_chol)
        # Work arrays reused across iterations (one set per population size and phase count), so an
        # iteration allocates nothing of the size of its population.
        self._buffers: dict[tuple[str, int, int], np.ndarray] = {}

    def _buffer(self, kind: str, P: int, K: int, shape: tuple[int, ...]) -> np.ndarray:
        buf = self._buffers.get((kind, P, K))
        if buf is None:
            buf = self._buffers[(kind, P, K)] = np.zeros(shape)
        return buf

    def via(self, X: np.ndarray) -> np.ndarray:
        """(P, dim) whitened coordinates -> (P, N-1, nq) interior nodes."""
        Xr = X.reshape(X.shape[0], self.N - 1, self.nq)
        return self.mu[None] + np.matmul(self.L, Xr)

    def whiten(self, p: np.ndarray) -> np.ndarray:
        """(N-1, nq) interior nodes -> (dim,) whitened coordinates."""
        from scipy.linalg import solve_triangular

        return solve_triangular(self.L, p - self.mu, lower=True).reshape(-1)

    def coefficients(self, p: np.ndarray) -> np.ndarray:
        """(P, N-1, nq) interior nodes -> (P, N+3, nq) spline coefficients, rest to rest.

        The array is a work array, overwritten by the next call with the same population size.
        """
        W = self._buffer("W", p.shape[0], 0, (p.shape[0], self.N + 3, self.nq))
        W[:, 0] = self.q0
        W[:, 1 : self.N] = p
        W[:, self.N] = self.qT
        return W

    def count(self, W: np.ndarray, T: np.ndarray, maps: SplineMaps) -> np.ndarray:
        """Violating points per candidate at the phases of ``maps``: one ``violations`` call."""
        P, K = W.shape[0], maps.n_eval
        inv_t = (1.0 / T)[:, None, None]
        shape = (P, K, self.nq)
        Q = np.matmul(maps.phi, W, out=self._buffer("Q", P, K, shape))
        Qd = np.matmul(maps.dphi, W, out=self._buffer("Qd", P, K, shape))
        Qd *= inv_t
        Qdd = np.matmul(maps.ddphi, W, out=self._buffer("Qdd", P, K, shape))
        Qdd *= inv_t**2
        bad = np.asarray(
            self.violations(
                Q.reshape(P * K, self.nq), Qd.reshape(P * K, self.nq), Qdd.reshape(P * K, self.nq)
            )
        )
        if bad.shape != (P * K,):
            raise ValueError(f"violations() must return a ({P * K},) bool array, got shape {bad.shape}")
        return bad.astype(bool).reshape(P, K).sum(axis=1)

    def evaluate(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, N-1, nq) interior nodes -> coefficients W, durations T (P,), coarse counts n_c (P,)."""
        W = self.coefficients(p)
        T = exact_duration(W, self.v, self.a)
        return W, T, self.count(W, T, self.maps)

    def dense_count(self, W: np.ndarray, T: float) -> int:
        """Violating points of one candidate (N+3, nq) at the dense phases."""
        return int(self.count(W[None], np.array([T]), self.dense)[0])


class _Tracker:
    """Best candidates of a run (internal).

    Three kinds: the shortest densely verified candidate (``feas_*``), the lowest-cost candidate that
    violates constraints (``bad_*``, the answer when nothing is valid), and the shortest coarse-feasible
    candidate not verified yet (``pending``), which :meth:`verify` re-checks at the dense phases.
    """

    def __init__(self, prob: _Problem, opts: VPSTOOptions) -> None:
        self.prob = prob
        self.opts = opts
        self.feas_T = math.inf
        self.feas_W: np.ndarray | None = None
        self.bad_cost = math.inf
        self.bad_T = math.inf
        self.bad_nc = 0
        self.bad_W: np.ndarray | None = None
        self.pending: tuple[float, np.ndarray, int, int] | None = None  # (T, W, iteration, row)
        self.iteration = -1
        self.dense_checks = 0
        self.timing = {"cma": 0.0, "evaluate": 0.0, "dense": 0.0}

    def _bad(self, cost: float, T: float, n_c: int, W: np.ndarray) -> None:
        if cost < self.bad_cost:
            self.bad_cost, self.bad_T, self.bad_nc, self.bad_W = cost, T, n_c, W.copy()

    def consider(self, X: np.ndarray, iteration: int) -> np.ndarray:
        """Evaluate a population (P, dim); returns its costs (P,)."""
        t0 = time.perf_counter()
        W, T, n_c = self.prob.evaluate(self.prob.via(X))
        cost = T + self.opts.violation_weight * n_c
        self.timing["evaluate"] += time.perf_counter() - t0
        self.iteration = iteration
        bad = np.flatnonzero(n_c > 0)
        if bad.size:
            j = int(bad[np.argmin(cost[bad])])
            self._bad(float(cost[j]), float(T[j]), int(n_c[j]), W[j])
        good = np.flatnonzero(n_c == 0)
        if good.size:
            i = int(good[np.argmin(T[good])])
            limit = min(self.feas_T, self.pending[0] if self.pending is not None else math.inf)
            if T[i] < limit:
                self.pending = (float(T[i]), W[i].copy(), iteration, i)
        return cost

    def pending_below(self, t: float) -> bool:
        """True when the pending candidate is at most ``t`` long."""
        return self.pending is not None and self.pending[0] <= t

    def verify(self, cost: np.ndarray | None) -> bool:
        """Dense re-check of the pending candidate; True when a verified feasible candidate exists.

        A candidate that fails gets the penalty of its dense violations (scaled to the coarse grid), in
        ``cost`` too when it belongs to the population being told.
        """
        if self.pending is not None:
            T, W, iteration, row = self.pending
            self.pending = None
            t0 = time.perf_counter()
            n_dense = self.prob.dense_count(W, T)
            self.timing["dense"] += time.perf_counter() - t0
            self.dense_checks += 1
            if n_dense == 0:
                self.feas_T, self.feas_W = T, W
            else:
                n_c = max(1, math.ceil(n_dense / self.opts.dense_factor))
                penalized = T + self.opts.violation_weight * n_c
                self._bad(penalized, T, n_c, W)
                if cost is not None and iteration == self.iteration:
                    cost[row] = penalized
        return self.feas_W is not None


def optimize(
    q0: np.ndarray,
    qT: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    violations: Violations,
    options: VPSTOOptions | None = None,
    rng: np.random.Generator | None = None,
    warm_start: np.ndarray | Trajectory | None = None,
) -> VPSTOResult:
    """Find a short valid rest-to-rest motion from ``q0`` to ``qT`` with VP-STO.

    Args:
        q0: (nq,) start configuration [rad] (unwrapped values are fine).
        qT: (nq,) end configuration [rad] (the end value of the chosen way; not wrapped here).
        v_max: (nq,) velocity limits [rad/s] (inf allowed).
        a_max: (nq,) acceleration limits [rad/s^2] (inf allowed).
        violations: ``violations(Q, Qd, Qdd) -> (B,) bool`` for (B, nq) arrays, True where a point is
            invalid (collision, torque, position limit). Called once per iteration with
            ``B = pop_size * n_eval`` and once per dense re-check with ``B = dense_factor * n_eval``.
            The arrays are work arrays reused by the next call: copy them to keep them.
        options: :class:`VPSTOOptions` (defaults when None).
        rng: the generator all randomness comes from (required for reproducible runs; a fresh
            unseeded one when None).
        warm_start: initial interior via-points, either an (n_via - 1, nq) array [rad] or a trajectory from
            ``q0`` to ``qT`` (it is sampled at the knot times ``n T / n_via``); None starts at the prior mean.

    Returns:
        The :class:`VPSTOResult`. Not finding a valid motion is ``valid == False``, never an exception.
        The same inputs and generator state give the same result.
    """
    opts = options if options is not None else VPSTOOptions()
    with blas_thread_limit(opts.blas_threads):
        return _optimize(q0, qT, v_max, a_max, violations, opts, rng, warm_start)


def _optimize(
    q0: np.ndarray,
    qT: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    violations: Violations,
    opts: VPSTOOptions,
    rng: np.random.Generator | None,
    warm_start: np.ndarray | Trajectory | None,
) -> VPSTOResult:
    from celltool.motion.cmaes import strategy_without_archive

    q0 = _vector(q0, None, "q0")
    nq = q0.shape[0]
    qT = _vector(qT, nq, "qT")
    v = _vector(v_max, nq, "v_max")
    a = _vector(a_max, nq, "a_max")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(qT))):
        raise ValueError("q0 and qT must be finite")
    if np.any(np.isnan(v)) or np.any(v <= 0) or np.any(np.isnan(a)) or np.any(a <= 0):
        raise ValueError(
            f"velocity and acceleration limits must be positive, got {v.tolist()} and {a.tolist()}"
        )
    if not callable(violations):
        raise TypeError("violations must be a callable violations(Q, Qd, Qdd) -> bool array")
    rng = rng if rng is not None else np.random.default_rng()
    prob = _Problem(q0, qT, v, a, violations, opts)
    N = opts.n_via
    dim = (N - 1) * nq

    if warm_start is None:
        x0 = np.zeros(dim)
    elif isinstance(warm_start, np.ndarray) or isinstance(warm_start, list | tuple):
        p_init = np.asarray(warm_start, dtype=float)
        if p_init.shape != (N - 1, nq):
            raise ValueError(f"warm_start via-points must have shape ({N - 1}, {nq}), got {p_init.shape}")
        x0 = prob.whiten(p_init)
    else:
        times = np.linspace(0.0, float(warm_start.duration), N + 1)[1:-1]
        x0 = prob.whiten(np.asarray(warm_start.sample(times)[0], dtype=float))
    if not np.all(np.isfinite(x0)):
        raise ValueError("warm_start must be finite")

    # No spline can be faster than the exact bound (or the floor): a verified candidate there is optimal.
    from celltool.motion.bounds import min_time

    t_lower = max(float(min_time(qT - q0, v, a)), T_FLOOR) * (1.0 + 1e-9)
    track = _Tracker(prob, opts)
    cost = track.consider(x0[None], iteration=0)
    evaluations = 1
    iterations = 0
    stop_reason = "max_iter"
    if (opts.stop_at_first_feasible or track.pending_below(t_lower)) and track.verify(cost):
        stop_reason = "feasible" if opts.stop_at_first_feasible else "lower_bound"
    else:
        seed_rng = np.random.default_rng(rng.integers(0, 2**63 - 1))

        def randn(*shape: int) -> np.ndarray:
            return seed_rng.standard_normal(shape)

        t0 = time.perf_counter()
        es = strategy_without_archive(
            x0,
            opts.sigma_init,
            {
                "popsize": opts.pop_size,
                "maxiter": opts.max_iter,
                "tolfun": opts.tolfun,
                "tolfunhist": opts.tolfunhist if opts.tolfunhist > 0 else 1e-12,
                "CMA_active": opts.cma_active,
                "CMA_diagonal": False,
                "randn": randn,
                "seed": np.nan,
                "verb_disp": 0,
                "verb_log": 0,
                "verbose": -9,
            },
        )
        track.timing["cma"] += time.perf_counter() - t0
        while iterations < opts.max_iter:
            t0 = time.perf_counter()
            X = np.asarray(es.ask())
            track.timing["cma"] += time.perf_counter() - t0
            iterations += 1
            evaluations += X.shape[0]
            cost = track.consider(X, iteration=iterations)
            found = False
            at_bound = track.pending_below(t_lower)
            if opts.stop_at_first_feasible or at_bound or iterations % opts.dense_every == 0:
                found = track.verify(cost)
            t0 = time.perf_counter()
            es.tell(list(X), cost.tolist(), check_points=False)  # see strategy_without_archive
            track.timing["cma"] += time.perf_counter() - t0
            if opts.stop_at_first_feasible and found:
                stop_reason = "feasible"
                break
            if track.feas_T <= t_lower:
                stop_reason = "lower_bound"
                break
            stop = es.stop()
            if stop:
                stop_reason = ",".join(sorted(str(k) for k in stop))
                break
    track.verify(None)

    W_out: np.ndarray | None
    if track.feas_W is not None:
        T_out, W_out, n_c_out, cost_out = track.feas_T, track.feas_W, 0, track.feas_T
    else:
        T_out, W_out, n_c_out, cost_out = track.bad_T, track.bad_W, track.bad_nc, track.bad_cost
    if W_out is None or not math.isfinite(T_out):  # unreachable: every candidate has a finite duration
        raise RuntimeError("VP-STO produced no finite candidate")
    nodes = W_out[: N + 1]
    return VPSTOResult(
        T=T_out,
        cost=cost_out,
        n_c=n_c_out,
        valid=track.feas_W is not None,
        trajectory=SplineTrajectory(nodes, T_out),
        via_points=nodes[1:-1].copy(),
        iterations=iterations,
        evaluations=evaluations,
        dense_checks=track.dense_checks,
        stop_reason=stop_reason,
        timing=track.timing,
    )

"""Trade-off metrics of a motion-level planner variant against the near-optimal reference.

The source paper (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025, section 2) compares a fast variant ``ĝ`` of
the motion level with the near-optimal ``g*`` over a population of inputs (x = composition, θ = scene).
Costs ``g`` are motion durations [s] (inf when no motion was found), times ``t`` are planning wall times
[s]. The estimators:

- optimality ``O = mean((ĝ - g*) / g*)`` over the samples where both are finite; negative terms (the
  reference is only near-optimal) are kept, never clipped;
- time gain ``T = mean((t* - t̂) / t*)`` over all samples;
- robustness ``R = #{ĝ < inf and g* < inf} / #{g* < inf}``;
- consistency ``C = mean over samples of var(ĝ) / mean(ĝ)`` (ddof = 1) of the finite costs of M runs
  at fixed (x, θ) with different seeds; samples with fewer than 2 finite runs are skipped and failed
  runs counted apart. V/E carries the unit of the cost [s]; ``std / mean`` is reported beside it;
- the gap to the physical limit ``mean(g / LB_seq - 1)``, where ``LB_seq`` is the exact rest-to-rest
  minimum time over the plan's own IK graph (a lower bound for any motion through those IK nodes).

Every one of O, T, R and C is a ratio of sums over the samples (``sum(a_i) / sum(b_i)``: O the relative
excesses over the samples both solved, T the savings over all samples, R the samples both solved over
those the reference solved, C the per-sample ``var / mean`` over the samples with two finite runs), so
:func:`bootstrap_intervals` gives all four a percentile bootstrap interval from one resampling of the
samples (with replacement), drawn from a generator the caller derives from the user's seed.

The pure functions (:func:`optimality`, :func:`time_gain`, :func:`robustness`, :func:`consistency`,
:func:`physical_gap`) take plain arrays. Studies, which plan a population of samples with the reference
and the variants and apply these estimators, live in :mod:`celltool.study`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from celltool.errors import UsageError

# ---------------------------------------------------------------------------------------- estimators


@dataclass(frozen=True)
class Metric:
    """One metric value with the sample counts behind it.

    Attributes:
        value: the estimate (nan when no sample qualifies).
        n: samples that entered the estimate.
        n_total: samples considered (for robustness: samples with a finite reference cost).
    """

    value: float
    n: int
    n_total: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (nan stays a float; the CLI prints it as null)."""
        return {"value": float(self.value), "n": int(self.n), "n_total": int(self.n_total)}


@dataclass(frozen=True)
class Consistency:
    """The consistency of a planner over repeated runs.

    Attributes:
        value: mean over the used samples of ``var / mean`` (ddof = 1) of the finite costs [s]; nan when
            no sample has 2 finite runs.
        std_over_mean: mean over the same samples of ``std / mean`` (ddof = 1), dimensionless.
        n_samples: samples used (at least 2 finite runs).
        n_skipped: samples skipped (fewer than 2 finite runs).
        n_runs: runs over all samples.
        n_failed: runs without a motion (infinite cost) over all samples.
    """

    value: float
    std_over_mean: float
    n_samples: int
    n_skipped: int
    n_runs: int
    n_failed: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "value": float(self.value),
            "std_over_mean": float(self.std_over_mean),
            "n_samples": int(self.n_samples),
            "n_skipped": int(self.n_skipped),
            "n_runs": int(self.n_runs),
            "n_failed": int(self.n_failed),
        }


def _costs(values: Any, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if np.isnan(arr).any():
        raise UsageError(f"{what} contains nan (use inf for a missing motion)")
    if (arr <= 0).any():
        raise UsageError(f"{what} must be positive durations [s] (inf for a missing motion)")
    return arr


def _pair(a: Any, b: Any, what_a: str, what_b: str) -> tuple[np.ndarray, np.ndarray]:
    x, y = _costs(a, what_a), _costs(b, what_b)
    if x.shape != y.shape:
        raise UsageError(f"{what_a} has {x.size} samples but {what_b} has {y.size}")
    return x, y


def _optimality_terms(ref: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample ``(ĝ - g*) / g*`` (0 where not both finite) and whether both are finite."""
    both = np.isfinite(ref) & np.isfinite(var)
    terms = np.zeros(ref.shape)
    terms[both] = (var[both] - ref[both]) / ref[both]
    return terms, both


def _consistency_terms(runs: Sequence[Any]) -> tuple[list[float], list[float], np.ndarray, int, int, int]:
    """Per sample ``var / mean`` and ``std / mean`` of the finite runs (nan where fewer than 2), and counts.

    Returns:
        ``ratios``, ``cvs`` (one per sample, nan for a skipped sample), ``used`` (bool per sample),
        ``skipped``, ``total`` runs and ``failed`` runs.
    """
    ratios: list[float] = []
    cvs: list[float] = []
    skipped = failed = total = 0
    for i, r in enumerate(runs):
        costs = _costs(r, f"runs of sample {i}")
        finite = costs[np.isfinite(costs)]
        total += int(costs.size)
        failed += int(costs.size - finite.size)
        if finite.size < 2:
            skipped += 1
            ratios.append(math.nan)
            cvs.append(math.nan)
            continue
        mean = float(np.mean(finite))
        var = float(np.var(finite, ddof=1))
        ratios.append(var / mean)
        cvs.append(math.sqrt(var) / mean)
    used = ~np.isnan(np.asarray(ratios, dtype=float))
    return ratios, cvs, used, skipped, total, failed


def optimality(g_ref: Any, g_var: Any) -> Metric:
    """Optimality ``O = mean((ĝ - g*) / g*)`` over samples where both costs are finite.

    Args:
        g_ref: (n,) reference costs g* [s], inf without a motion.
        g_var: (n,) variant costs ĝ [s], inf without a motion.

    Returns:
        The mean relative excess (negative when the variant beats the reference), ``n`` = samples with
        both finite, ``n_total`` = n.
    """
    ref, var = _pair(g_ref, g_var, "reference costs", "variant costs")
    terms, both = _optimality_terms(ref, var)
    n = int(both.sum())
    value = float(np.mean(terms[both])) if n else math.nan
    return Metric(value, n, int(ref.size))


def time_gain(t_ref: Any, t_var: Any) -> Metric:
    """Time gain ``T = mean((t* - t̂) / t*)`` over all samples.

    Args:
        t_ref: (n,) reference planning wall times t* [s], positive and finite.
        t_var: (n,) variant planning wall times t̂ [s], positive and finite.

    Returns:
        The mean relative saving (1 = free, 0 = as slow as the reference, negative = slower).
    """
    ref, var = _pair(t_ref, t_var, "reference times", "variant times")
    if not (np.isfinite(ref).all() and np.isfinite(var).all()):
        raise UsageError("planning times must be finite")
    n = int(ref.size)
    value = float(np.mean((ref - var) / ref)) if n else math.nan
    return Metric(value, n, n)


def robustness(g_ref: Any, g_var: Any) -> Metric:
    """Robustness ``R = #{ĝ < inf and g* < inf} / #{g* < inf}``.

    Args:
        g_ref: (n,) reference costs [s], inf without a motion.
        g_var: (n,) variant costs [s], inf without a motion.

    Returns:
        The fraction in [0, 1]; ``n`` = samples with both finite, ``n_total`` = samples with a finite
        reference (nan when there is none).
    """
    ref, var = _pair(g_ref, g_var, "reference costs", "variant costs")
    solved = np.isfinite(ref)
    both = solved & np.isfinite(var)
    n_total = int(solved.sum())
    return Metric(float(both.sum()) / n_total if n_total else math.nan, int(both.sum()), n_total)


def consistency(runs: Sequence[Any]) -> Consistency:
    """Consistency ``C = mean over samples of var / mean`` of repeated runs at fixed (x, θ).

    Args:
        runs: one (M_i,) array per sample: the costs [s] of the repeated runs (inf for a failed run).

    Returns:
        :class:`Consistency` with ``var / mean`` [s] and ``std / mean`` (ddof = 1) averaged over the
        samples with at least 2 finite runs; the others are counted in ``n_skipped``, failed runs in
        ``n_failed``.
    """
    ratios, cvs, used, skipped, total, failed = _consistency_terms(runs)
    n = int(used.sum())
    value = float(np.mean(np.asarray(ratios)[used])) if n else math.nan
    cv = float(np.mean(np.asarray(cvs)[used])) if n else math.nan
    return Consistency(value, cv, n, skipped, total, failed)


def physical_gap(g: Any, lower_bounds: Any) -> Metric:
    """The gap to the physical limit ``mean(g / LB_seq - 1)`` over samples with both finite.

    Args:
        g: (n,) costs [s], inf without a motion.
        lower_bounds: (n,) lower bounds LB_seq [s] (inf or nan when not available).

    Returns:
        The mean relative gap (>= 0 for motions that respect the velocity and acceleration limits).
    """
    cost = _costs(g, "costs")
    lb = np.asarray(lower_bounds, dtype=float).reshape(-1)
    if lb.shape != cost.shape:
        raise UsageError(f"costs have {cost.size} samples but lower bounds have {lb.size}")
    use = np.isfinite(cost) & np.isfinite(lb) & (lb > 0)
    n = int(use.sum())
    return Metric(float(np.mean(cost[use] / lb[use] - 1.0)) if n else math.nan, n, int(cost.size))


# ---------------------------------------------------------------------------------------- intervals

#: Bootstrap resamples of the intervals (the percentiles of 2,000 resamples move by about 0.1 % of
#: the interval's width between generators).
BOOTSTRAP_RESAMPLES = 2000
#: The coverage of the intervals.
BOOTSTRAP_LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    """A percentile bootstrap confidence interval.

    Attributes:
        low: the lower end ((1 - level) / 2 quantile of the resampled estimates); nan when undefined.
        high: the upper end ((1 + level) / 2 quantile).
        level: the coverage (0.95).
        n_resamples: resamples drawn; resamples in which the estimate is undefined (no sample
            qualifies, e.g. no sample both solved) are left out of the quantiles.
    """

    low: float
    high: float
    level: float
    n_resamples: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "low": float(self.low),
            "high": float(self.high),
            "level": float(self.level),
            "n_resamples": int(self.n_resamples),
        }


def bootstrap_intervals(
    g_ref: Any,
    g_var: Any,
    t_ref: Any,
    t_var: Any,
    runs: Sequence[Any] | None = None,
    *,
    use: Any = None,
    timed: Any = None,
    rng: np.random.Generator,
    n_resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = BOOTSTRAP_LEVEL,
) -> dict[str, Interval]:
    """Percentile bootstrap intervals of O, T, R and (with ``runs``) C from one resampling of the samples.

    Each resample draws n sample indices with replacement (one ``rng.integers`` call for all
    resamples) and recomputes every metric over the same drawn samples, so the intervals of one variant
    come from the same resamples. The estimators are those of :func:`optimality`, :func:`time_gain`,
    :func:`robustness` and :func:`consistency`, as ratios of per-sample sums.

    Args:
        g_ref, g_var: (n,) reference and variant costs [s] (inf without a motion).
        t_ref, t_var: (n,) planning wall times [s].
        runs: one array of repeated costs per sample (the same n samples), or None (no C).
        use: (n,) bool, the samples that enter O, T and R (default all; a study leaves out samples
            whose plans raised). Resampling is over all n samples, so C and the others share draws.
        timed: (n,) bool, the samples that enter T (default ``use``); times of other samples are not read.
        rng: the generator (derive it from the user's seed: the intervals are then reproducible).
        n_resamples: resamples (>= 1).
        level: coverage in (0, 1).

    Returns:
        ``{"O": Interval, "T": ..., "R": ..., "C": ...}`` (``"C"`` only with ``runs``).
    """
    ref, var = _pair(g_ref, g_var, "reference costs", "variant costs")
    n = int(ref.size)
    use_ = np.ones(n, dtype=bool) if use is None else np.asarray(use, dtype=bool).reshape(-1)
    timed_ = use_ if timed is None else np.asarray(timed, dtype=bool).reshape(-1)
    t_r = np.asarray(t_ref, dtype=float).reshape(-1)
    t_v = np.asarray(t_var, dtype=float).reshape(-1)
    if not (t_r.shape == t_v.shape == use_.shape == timed_.shape == ref.shape):
        raise UsageError(f"costs have {n} samples but times or masks have another length")
    tr, tv = _pair(np.where(timed_, t_r, 1.0), np.where(timed_, t_v, 1.0), "reference times", "variant times")
    if not 0 < n_resamples == int(n_resamples) or not 0.0 < level < 1.0:
        raise UsageError(f"bootstrap needs n_resamples >= 1 and 0 < level < 1, not {n_resamples}, {level}")
    terms, both = _optimality_terms(ref, var)
    both &= use_
    parts: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "O": (np.where(both, terms, 0.0), both.astype(float)),
        "T": (np.where(timed_, (tr - tv) / tr, 0.0), timed_.astype(float)),
        "R": (both.astype(float), (np.isfinite(ref) & use_).astype(float)),
    }
    if runs is not None:
        if len(runs) != ref.size:
            raise UsageError(f"costs have {ref.size} samples but runs have {len(runs)}")
        ratios, _, used, *_ = _consistency_terms(runs)
        parts["C"] = (np.where(used, np.nan_to_num(np.asarray(ratios, dtype=float)), 0.0), used.astype(float))
    if n == 0:
        return {k: Interval(math.nan, math.nan, level, int(n_resamples)) for k in parts}
    idx = rng.integers(0, n, size=(int(n_resamples), n))
    quantiles = [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
    out: dict[str, Interval] = {}
    for key, (num, den) in parts.items():
        a = num[idx].sum(axis=1)
        b = den[idx].sum(axis=1)
        ok = b > 0
        if not ok.any():
            out[key] = Interval(math.nan, math.nan, level, int(n_resamples))
            continue
        low, high = np.quantile(a[ok] / b[ok], quantiles)
        out[key] = Interval(float(low), float(high), level, int(n_resamples))
    return out

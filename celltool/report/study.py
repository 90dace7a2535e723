"""Figures and the Table 1 of a planner study (``celltool metrics --out``).

The study's plans are read back from the result file (each plan's ``stats["study"]`` holds its sample and
repeat); the metrics are recomputed with the estimators of :mod:`celltool.metrics` over the samples whose
reference and variant runs are all stored (an interrupted study reports on what it finished):

- :func:`metrics_figure`: O, T, R, C per variant with their sample counts, the paper's values beside
  ours when the study compares the paper's planners;
- :func:`scatter_figure`: per sample, variant cost against reference cost (repeat 0);
- :func:`times_figure`: planning wall-time distributions per planner on a log axis;
- :func:`consistency_figure`: per sample, ``var / mean`` of the repeated runs and their spread.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.report.model import DPI, FigureItem, Section, Table
from celltool.report.plotting import (
    BOUNDARY_COLOUR,
    LIMIT_COLOUR,
    MIN_FONT_PT,
    colour,
    finite,
    fitted_suptitle,
    fmt,
    new_figure,
    text_width_px,
    wrap_to_width,
)
from celltool.report.source import Source

#: The paper's Table 1 (de Mathelin, Hartl-Nesic, Kugi, IFAC 2025): metrics against the near-optimal
#: reference, by celltool planner name. C of A* was not measured (None).
PAPER_TABLE1: dict[str, dict[str, float | None]] = {
    "astar": {"T": 0.161, "O": 0.00, "R": 0.996, "C": None},
    "spline": {"T": 0.998, "O": 0.17, "R": 0.952, "C": 0.020},
    "ompl10": {"T": 0.999, "O": 0.30, "R": 0.968, "C": 0.159},
}
#: The paper's column titles.
PAPER_NAMES = {"astar": "A*", "spline": "Spline", "ompl10": "OMPL-10"}
PAPER_REFERENCE = "near-optimal"
#: The paper's protocol: O, T, R over 250 samples run once; C over 100 samples run 20 times; 40
#: environments (20 simple, 20 complex); 5- and 6-DoF compositions; up to 4 boxes.
PAPER_PROTOCOL = {"samples": 250, "repeats": 20, "environments": 40, "max_boxes": 4}
METRICS = ("O", "T", "R", "C")
METRIC_NAMES = {"O": "optimality", "T": "time gain", "R": "robustness", "C": "consistency V/E [s]"}


@dataclass
class StudyData:
    """The plans of a study as arrays.

    Attributes:
        reference: the reference's name.
        variants: the variants' names, in the study's order (``PLANNER[@KEY=VALUE]...``).
        repeats: runs per sample and variant for the consistency (0: none).
        n_samples: samples of the study.
        names: a label per sample.
        cost, time, lower_bound: (variant, repeat) -> (n_samples,) arrays (nan where not stored).
        used: (n_samples,) samples whose every plan is stored (the metrics use these).
        metrics: variant -> {"O", "T", "R": Metric, "C": Consistency | None, "gap": Metric,
            "intervals": {key: Interval}, "errors": int, "runs": int, "errors_first": [str]}.
        reference_gap: ``g / LB_seq - 1`` of the reference.
        notes: what is missing.
        planners: the planner of every variant name (the reference included).
        errors: (variant, repeat) -> (n_samples,) bool arrays: the plans that raised.
        reports: variant -> its :class:`celltool.study.MetricsReport` over the used samples (the source
            of ``metrics``; empty without metrics).
    """

    reference: str
    variants: list[str]
    repeats: int
    n_samples: int
    names: list[str]
    cost: dict[tuple[str, int], np.ndarray]
    time: dict[tuple[str, int], np.ndarray]
    lower_bound: dict[tuple[str, int], np.ndarray]
    used: np.ndarray
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    reference_gap: Any = None
    notes: list[str] = field(default_factory=list)
    planners: dict[str, str] = field(default_factory=dict)
    errors: dict[tuple[str, int], np.ndarray] = field(default_factory=dict)
    reports: dict[str, Any] = field(default_factory=dict)

    def runs(self, planner: str) -> np.ndarray:
        """(n_samples, max(1, repeats)) costs of a variant's runs (nan where not stored)."""
        m = max(1, self.repeats)
        return np.stack(
            [self.cost.get((planner, r), np.full(self.n_samples, math.nan)) for r in range(m)], axis=1
        )


def study_data(source: Source) -> StudyData:
    """The study's plans as arrays and its metrics recomputed from them with the study's own
    :func:`celltool.study.summarize` (the same errors rule and the same seeded intervals as
    ``celltool metrics``), over the samples whose every plan is stored."""
    from celltool.errors import ResultFileError
    from celltool.study import ConsistencyScope, outcome_from_record, summarize

    rf = source.results
    request = rf.attrs.get("request") or {}
    notes: list[str] = []
    outcomes = []
    compositions: dict[int, str] = {}
    for rec in rf.plans:
        try:
            outcome = outcome_from_record(rec)
        except ResultFileError as exc:
            notes.append(f"{exc}: left out")
            continue
        outcomes.append(outcome)
        comp = rec.stats["study"].get("composition")
        if comp:
            compositions[outcome.sample] = str(comp)
    reference = str(request.get("reference") or PAPER_REFERENCE)
    variants = [str(v) for v in request.get("variants") or []]
    if not variants:
        variants = sorted({o.variant for o in outcomes} - {reference})
    planners = {o.variant: o.planner for o in outcomes}
    planners.update({str(k): str(v) for k, v in (request.get("planners") or {}).items()})
    repeats = int(request.get("repeats") or 0)
    n = int(request.get("n_samples") or 0)
    n = max(n, 1 + max((o.sample for o in outcomes), default=-1))
    names = [f"{i}: {compositions[i]}" if i in compositions else f"sample {i}" for i in range(n)]
    cost: dict[tuple[str, int], np.ndarray] = {}
    time: dict[tuple[str, int], np.ndarray] = {}
    lb: dict[tuple[str, int], np.ndarray] = {}
    errors: dict[tuple[str, int], np.ndarray] = {}
    for o in outcomes:
        key = (o.variant, o.repeat)
        for store in (cost, time, lb):
            store.setdefault(key, np.full(n, math.nan))
        errors.setdefault(key, np.zeros(n, dtype=bool))
        cost[key][o.sample] = o.cost
        time[key][o.sample] = o.wall_time_s
        lb[key][o.sample] = o.lower_bound
        errors[key][o.sample] = o.raised
    if rf.incomplete:
        notes.append(f"{len(rf.incomplete)} plan(s) were interrupted while written and are left out")
    stored_scope = request.get("consistency_scope") or {}
    scope = ConsistencyScope(
        None if stored_scope.get("samples") is None else tuple(int(i) for i in stored_scope["samples"]),
        None if stored_scope.get("variants") is None else tuple(str(v) for v in stored_scope["variants"]),
    )

    def expected(i: int) -> set[tuple[str, int]]:
        """The plans sample ``i`` must have: the reference once, each variant as the scope says."""
        return {(reference, 0)} | {(v, r) for v in variants for r in range(scope.runs(v, i, repeats))}

    missing = np.full(n, math.nan)
    used = np.array(
        [all(not np.isnan(cost.get(k, missing)[i]) for k in expected(i)) for i in range(n)], dtype=bool
    )
    data = StudyData(
        reference,
        variants,
        repeats,
        n,
        names,
        cost,
        time,
        lb,
        used,
        notes=notes,
        planners=planners,
        errors=errors,
    )
    if n and not used.all():
        notes.append(
            f"{int((~used).sum())} of {n} samples lack a stored plan: the metrics use the "
            f"{int(used.sum())} complete ones (continue the study with --resume)"
        )
    if not used.any():
        notes.append("no sample has every planner's run stored: no metrics")
        return data
    position = np.cumsum(used) - 1
    kept = [
        dataclasses.replace(o, sample=int(position[o.sample]))
        for o in outcomes
        if used[o.sample] and (o.variant, o.repeat) in expected(o.sample)
    ]
    if scope.samples is not None:
        scope = ConsistencyScope(tuple(int(position[i]) for i in scope.samples if used[i]), scope.variants)
    ref_summary, reports = summarize(
        kept,
        int(used.sum()),
        reference,
        variants,
        repeats,
        seed=int(request.get("seed") or 0),
        planners=planners,
        scope=scope,
    )
    g_ref = cost[(reference, 0)][used]
    if not np.isfinite(g_ref).any():
        notes.append(
            f"the reference {reference!r} solved no sample: optimality and robustness are undefined "
            "(shown as '-')"
        )
    if ref_summary.n_errors:
        notes.append(f"the reference raised on {ref_summary.n_errors} sample(s): left out of O, T and R")
    data.reference_gap = ref_summary.physical_gap
    data.reports = dict(reports)
    for v in variants:
        r = reports[v]
        data.metrics[v] = {
            "O": r.optimality,
            "R": r.robustness,
            "T": r.time_gain,
            "gap": r.summary.physical_gap,
            "C": r.consistency,
            "intervals": r.intervals,
            "errors": r.summary.n_errors,
            "runs": r.summary.n_runs,
            "errors_first": list(r.summary.errors_first),
        }
        if r.summary.n_errors:
            notes.append(
                f"{v}: {r.summary.n_errors} of {r.summary.n_runs} runs raised (counted apart from 'no "
                f"solution', left out of the metrics); first: {' | '.join(r.summary.errors_first)}"
            )
    return data


def paper_comparison(data: StudyData, request: dict[str, Any]) -> tuple[bool, list[str]]:
    """Whether the paper's Table 1 is shown beside ours, and how the study's protocol departs from it.

    The paper's figures are shown when the study compares the paper's planners (reference
    ``near-optimal``, variants among ``astar``, ``spline``, ``ompl10``); the differences in protocol (sample
    and repeat counts, environments, boxes) are listed so the comparison is read for what it is.
    """
    if data.planners.get(data.reference, data.reference) != PAPER_REFERENCE or not data.variants:
        return False, []
    if not all(_paper_name(data, v) in PAPER_TABLE1 for v in data.variants):
        return False, []
    diffs = []
    if int(data.used.sum()) != PAPER_PROTOCOL["samples"]:
        diffs.append(f"{int(data.used.sum())} samples (the paper: {PAPER_PROTOCOL['samples']})")
    if data.repeats != PAPER_PROTOCOL["repeats"]:
        diffs.append(f"{data.repeats} runs per sample for C (the paper: 20 runs of 100 samples)")
    env = request.get("environments")
    if env is not None and int(env) != PAPER_PROTOCOL["environments"]:
        diffs.append(f"{env} environments (the paper: 40, 20 simple and 20 complex)")
    boxes = request.get("boxes")
    if boxes is not None and int(boxes) > PAPER_PROTOCOL["max_boxes"]:
        diffs.append(f"{boxes} boxes per scene (the paper: at most 4)")
    return True, diffs


def _paper_name(data: StudyData, variant: str) -> str:
    """The paper planner a variant is compared with: its planner (``spline@sort=min-time`` -> ``spline``)."""
    return data.planners.get(variant, variant)


def _interval(entry: dict[str, Any], key: str) -> tuple[float, float]:
    """The 95 % interval of a metric, (nan, nan) when there is none."""
    ci = (entry.get("intervals") or {}).get(key)
    if ci is None or entry.get(key) is None:
        return math.nan, math.nan
    return float(ci.low), float(ci.high)


def _metric_value(entry: dict[str, Any], key: str) -> tuple[float, str]:
    m = entry.get(key)
    if m is None:
        return math.nan, "-"
    if key == "C":
        return float(m.value), f"{m.n_samples}/{m.n_samples + m.n_skipped}"
    return float(m.value), f"{m.n}/{m.n_total}"


#: Font sizes of the study figures [pt]: panel titles, and everything small (counts, category ticks,
#: legends), which is never below :data:`MIN_FONT_PT`.
TITLE_PT = 9.0
SMALL_PT = MIN_FONT_PT
#: Narrowest slot of one category (variant, planner) on a bar or box axis [in].
MIN_SLOT_IN = 0.6


def _slot_in(fig: Any, names: list[str]) -> float:
    """The width [in] one category needs so that its name, broken after its ``@``, is never wider than
    its slot: the widest option (``PLANNER@`` or ``KEY=VALUE``) plus a margin, at least
    :data:`MIN_SLOT_IN`."""
    pieces = [p + "@" for n in names for p in n.split("@")] or [""]
    widest = max(text_width_px(fig, p, SMALL_PT) for p in pieces)
    return max(MIN_SLOT_IN, (widest + 12.0) / DPI)


def _category_ticks(ax: Any, names: list[str], slot_px: float) -> None:
    """Horizontal category tick labels at 0, 1, ..., each name broken after its ``@`` to fit ``slot_px``."""
    fig = ax.figure
    labels = [wrap_to_width(fig, n, SMALL_PT, slot_px - 8.0, sep="@") for n in names]
    ax.set_xticks(np.arange(len(names)), labels, fontsize=SMALL_PT)


def _legend_below(fig: Any, handles: list[Any], labels: list[str]) -> Any:
    """The figure's legend below its axes (never over the data), in as many columns as fit its width."""
    width_px = fig.get_figwidth() * DPI
    entry = [text_width_px(fig, t, SMALL_PT) + 45.0 for t in labels]  # handle, gap and padding
    ncols = max(1, len(labels))
    while ncols > 1 and sum(sorted(entry)[-ncols:]) > 0.94 * width_px:
        ncols -= 1
    return fig.legend(handles, labels, fontsize=SMALL_PT, loc="outside lower center", ncols=ncols)


def metrics_figure(data: StudyData, show_paper: bool) -> FigureItem:
    """O, T, R, C per variant (bars with their 95 % whiskers, sample counts beyond the whisker) with the
    paper's values as diamonds beside the bars.

    Each variant has the slot ``[i - 0.5, i + 0.5]`` of its panel: the bar (and, with the paper shown,
    the diamond to its right) lies inside it, so the last diamond stays clear of the panel's frame. The
    panels sit in a row, or in a 2 x 2 grid for more than 3 variants; the figure widens so that every
    variant's name fits its slot (broken after its ``@``).
    """
    n = len(data.variants)
    fig = new_figure(10.0, 3.4)
    rows, cols = (2, 2) if n > 3 else (1, 4)
    slot = _slot_in(fig, list(data.variants))
    fig.set_size_inches(max(10.0, cols * (0.8 + n * slot)), 3.4 * rows)
    axes = fig.subplots(rows, cols).reshape(-1)
    values: dict[str, dict[str, float]] = {k: {} for k in METRICS}
    intervals: dict[str, dict[str, tuple[float, float]]] = {k: {} for k in METRICS}
    paper: dict[str, dict[str, float]] = {k: {} for k in METRICS}
    bar_x, bar_w = (-0.14, 0.44) if show_paper else (0.0, 0.6)  # offsets within the slot
    for ax, key in zip(axes, METRICS, strict=True):
        shown = [0.0]
        for i, v in enumerate(data.variants):
            val, count = _metric_value(data.metrics.get(v, {}), key)
            values[key][v] = val
            h = 0.0 if math.isnan(val) else val
            ax.bar([i + bar_x], [h], bar_w, color=colour(i), gid="metric")
            low, high = _interval(data.metrics.get(v, {}), key)
            intervals[key][v] = (low, high)
            ends = [h]
            if math.isfinite(low) and not math.isnan(val):
                ax.errorbar(
                    [i + bar_x],
                    [val],
                    yerr=[[val - low], [high - val]],
                    color="#222222",
                    capsize=4,
                    lw=1.2,
                    zorder=3,
                    gid="interval",
                )
                ends += [low, high]
            shown += ends
            below = h < 0
            ax.annotate(  # beyond the whisker's end, so that it never covers the whisker
                count if not math.isnan(val) else "n/a",
                (i + bar_x, min(ends) if below else max(ends)),
                textcoords="offset points",
                xytext=(0, -3 if below else 3),
                ha="center",
                va="top" if below else "bottom",
                fontsize=SMALL_PT,
                gid="count",
            )
            pv = PAPER_TABLE1.get(_paper_name(data, v), {}).get(key) if show_paper else None
            if pv is not None:
                paper[key][v] = float(pv)
                shown.append(float(pv))
                ax.plot([i + 0.24], [pv], marker="D", ms=6, color="black", ls="none", zorder=3, gid="paper")
        ax.axhline(0.0, color="#333333", lw=0.6)
        top, bottom = max(shown), min(shown)
        span = max(top - bottom, 1e-3)
        ax.set_ylim(min(0.0, bottom) - 0.16 * span, top + 0.2 * span)  # room for the counts
        ax.set_xlim(-0.5, n - 0.5)
        if key == "R":
            ax.axhline(1.0, color=LIMIT_COLOUR, lw=0.8, ls="--")
        ax.set_title(f"{key}: {METRIC_NAMES[key]}", fontsize=TITLE_PT)
        ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    fig.draw_without_rendering()  # the panels' widths, for the names' slots
    for ax in axes:
        _category_ticks(ax, list(data.variants), ax.get_window_extent().width / max(n, 1))
    if show_paper:
        (marker,) = axes[-1].plot([], [], marker="D", ms=6, color="black", ls="none")
        _legend_below(fig, [marker], ["the paper (Table 1)"])
    fitted_suptitle(
        fig,
        f"metrics against the reference {data.reference} ({int(data.used.sum())} samples); "
        "numbers beyond the bars: samples used / considered",
    )
    return FigureItem(
        id="study-metrics",
        title="optimality, time gain, robustness and consistency per variant",
        caption=(
            "The paper's four metrics per variant: O = mean (ĝ − g*)/g* over samples both solved (best 0), "
            "T = mean (t* − t̂)/t* (best 1), R = share of the reference's solved samples the variant "
            "solves (best 1), C = mean over samples of var/mean of the repeated runs [s] (best 0). "
            "Counts beyond the bars and whiskers: samples in the estimate / samples considered. Whiskers: 95 % "
            "percentile bootstrap intervals over the samples (seeded from the study's seed)."
            + (" Black diamonds, right of each bar: the paper's Table 1." if show_paper else "")
        ),
        figure=fig,
        data={"values": values, "intervals": intervals, "paper": paper, "variants": list(data.variants)},
    )


def table1(data: StudyData, show_paper: bool) -> Table:
    """The paper's Table 1 layout (metrics as rows, variants as columns), ours and, when shown, the paper's."""
    header = ["metric"]
    for v in data.variants:
        header.append(v)
        if show_paper:
            paper = _paper_name(data, v)
            header.append(f"{PAPER_NAMES.get(paper, paper)} (paper)")
    rows = []
    for key in ("T", "O", "R", "C"):
        row = [METRIC_NAMES[key]]
        for v in data.variants:
            entry = data.metrics.get(v, {})
            val, count = _metric_value(entry, key)
            digits = 5 if key == "C" else 3
            low, high = _interval(entry, key)
            ci = f" [{fmt(low, digits)}, {fmt(high, digits)}]" if math.isfinite(low) else ""
            row.append("n/a" if math.isnan(val) and count == "-" else f"{fmt(val, digits)}{ci} ({count})")
            if show_paper:
                pv = PAPER_TABLE1.get(_paper_name(data, v), {}).get(key)
                row.append("n/a" if pv is None else f"{pv:.3f}")
        rows.append(row)
    extra = [("std/E (dimensionless)", "C", "std_over_mean"), ("g/LB_seq − 1", "gap", "value")]
    for title, key, attr in extra:
        row = [title]
        for v in data.variants:
            m = data.metrics.get(v, {}).get(key)
            row.append("-" if m is None else fmt(getattr(m, attr), 3))
            if show_paper:
                row.append("-")
        rows.append(row)
    row = ["failed runs (C)"]
    for v in data.variants:
        c = data.metrics.get(v, {}).get("C")
        row.append("-" if c is None else f"{c.n_failed}/{c.n_runs}")
        if show_paper:
            row.append("-")
    rows.append(row)
    row = ["errors (the planner raised)"]
    for v in data.variants:
        entry = data.metrics.get(v, {})
        row.append(f"{entry.get('errors', 0)}/{entry.get('runs', 0)}")
        if show_paper:
            row.append("-")
    rows.append(row)
    return Table(
        id="study-table1",
        caption=(
            f"Table 1: metrics against {data.reference} with their 95 % bootstrap intervals [low, high]; in "
            "brackets the samples used / considered; errors are plans that raised, not 'no solution'"
            + ("; the paper's values beside ours" if show_paper else "")
        ),
        header=header,
        rows=rows,
    )


def scatter_figure(data: StudyData) -> FigureItem:
    """Per sample, each variant's cost (repeat 0) against the reference's; failures on the top edge."""
    fig = new_figure(5.6, 5.0)
    ax = fig.subplots()
    ref = data.cost[(data.reference, 0)]
    points: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    failed: dict[str, np.ndarray] = {}
    all_vals = [finite(ref)]
    for v in data.variants:
        all_vals.append(finite(data.cost.get((v, 0), np.zeros(0))))
    vals = np.concatenate(all_vals) if all_vals else np.zeros(0)
    a, b = (float(vals.min()), float(vals.max())) if vals.size else (0.0, 1.0)
    span = max(b - a, 0.05 * abs(b), 1e-3)
    lo, hi = a - 0.06 * span, b + 0.06 * span  # margins of the span: no marker on the frame
    for i, v in enumerate(data.variants):
        var = data.cost.get((v, 0), np.full(data.n_samples, math.nan))
        ok = data.used & np.isfinite(ref) & np.isfinite(var)
        raised = data.errors.get((v, 0), np.zeros(data.n_samples, dtype=bool))
        fail = data.used & np.isfinite(ref) & np.isinf(var) & ~raised  # an error is not "no motion"
        points[v] = (ref[ok], var[ok])
        failed[v] = ref[fail]
        ax.plot(ref[ok], var[ok], marker="o", ls="none", ms=5, color=colour(i), label=v, gid=f"cost-{v}")
        if fail.any():
            ax.plot(
                ref[fail],
                np.full(int(fail.sum()), hi),
                marker="x",
                ls="none",
                ms=7,
                color=colour(i),
                gid=f"failed-{v}",
            )
    ax.plot([lo, hi], [lo, hi], color="#333333", lw=0.8, ls="--", label="ĝ = g*")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi + 0.04 * span)
    ax.set_xlabel(f"reference cost g* [s] ({data.reference})")
    ax.set_ylabel("variant cost ĝ [s]")
    ax.grid(True, lw=0.3, alpha=0.6)
    _legend_below(fig, *ax.get_legend_handles_labels())  # above the diagonal is where slow variants lie
    ax.set_title("per sample: variant against reference (run 0); × on top: no motion", fontsize=TITLE_PT)
    n_ref_failed = int((data.used & np.isinf(ref)).sum())
    return FigureItem(
        id="study-scatter",
        title="variant cost against reference cost per sample",
        caption=(
            "Every sample's motion duration of each variant (run 0) against the reference's; above the "
            "dashed diagonal the variant is slower. Crosses on the top edge: the variant found no motion "
            "(plans that raised are not drawn)."
            + (
                f" {n_ref_failed} sample(s) the reference did not solve are not drawn."
                if n_ref_failed
                else ""
            )
        ),
        figure=fig,
        data={"points": points, "failed": failed},
    )


def times_figure(data: StudyData) -> FigureItem:
    """Planning wall times of every run per planner (box plot and points) on a log axis."""
    planners = [data.reference, *data.variants]
    samples: dict[str, np.ndarray] = {}
    for p in planners:
        arrs = [a for (name, _r), a in data.time.items() if name == p]
        t = np.concatenate(arrs) if arrs else np.zeros(0)
        samples[p] = t[np.isfinite(t) & (t > 0)]
    present = [p for p in planners if samples[p].size]
    fig = new_figure(6.5, 3.8)
    slot = _slot_in(fig, present)
    fig.set_size_inches(max(6.5, 1.0 + len(present) * slot), 3.8)
    ax = fig.subplots()
    rng = np.random.default_rng(0)  # jitter of the points only (drawing, not data)
    if present:
        ax.boxplot(
            [samples[p] for p in present],
            positions=np.arange(len(present)),
            widths=0.5,
            showfliers=False,
            medianprops={"color": "#222222", "lw": 1.5},  # not a variant's colour
        )
    # the variants in their colours of the other figures, the reference in grey
    colours = {data.reference: BOUNDARY_COLOUR} | {v: colour(i) for i, v in enumerate(data.variants)}
    for i, p in enumerate(present):
        jitter = rng.uniform(-0.15, 0.15, samples[p].size)
        ax.plot(
            i + jitter, samples[p], marker="o", ms=3, ls="none", alpha=0.6, color=colours[p], gid=f"times-{p}"
        )
    ax.set_yscale("log")
    ax.set_xlim(-0.5, len(present) - 0.5)
    ax.set_ylabel("planning wall time [s]")
    ax.grid(True, axis="y", which="both", lw=0.3, alpha=0.5)
    ax.set_title("planning time per plan (all runs), log scale", fontsize=TITLE_PT)
    fig.draw_without_rendering()  # the axes' width, for the names' slots
    _category_ticks(ax, present, ax.get_window_extent().width / max(len(present), 1))
    return FigureItem(
        id="study-times",
        title="planning-time distributions on a log axis",
        caption=(
            "Planning wall time of every stored run per planner (box: quartiles and median; whiskers: 1.5 "
            "IQR; points: the runs) on a logarithmic axis."
        ),
        figure=fig,
        data={"times": samples},
    )


def consistency_figure(data: StudyData) -> FigureItem:
    """Per sample: var/mean of each variant's repeated runs, and each run's cost over the sample's mean."""
    fig = new_figure(9.0, 3.8)
    left, right = fig.subplots(1, 2)
    per_sample: dict[str, np.ndarray] = {}
    width = 0.8 / max(len(data.variants), 1)
    idx = np.flatnonzero(data.used)
    for i, v in enumerate(data.variants):
        runs = data.runs(v)[idx]
        ve = np.full(len(idx), math.nan)
        for k, row in enumerate(runs):
            fin = row[np.isfinite(row)]
            if fin.size >= 2:
                ve[k] = float(np.var(fin, ddof=1) / np.mean(fin))
                rel = fin / np.mean(fin)
                right.plot(
                    np.full(fin.size, k + (i - (len(data.variants) - 1) / 2) * width),
                    rel,
                    marker="o",
                    ms=3,
                    ls="none",
                    color=colour(i),
                    alpha=0.7,
                    gid=f"runs-{v}",
                )
        per_sample[v] = ve
        left.bar(
            np.arange(len(idx)) + (i - (len(data.variants) - 1) / 2) * width,
            np.nan_to_num(ve),
            width,
            color=colour(i),
            label=v,
            gid=f"consistency-{v}",
        )
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    def sample_number(x: float, _pos: Any) -> str:
        k = int(round(x))
        return str(int(idx[k])) if abs(x - k) < 1e-6 and 0 <= k < len(idx) else ""

    for ax in (left, right):
        ax.set_xlim(-0.5, len(idx) - 0.5)
        # integer positions, as many as fit the axis at the tick font (a few of 100 samples are named)
        ax.xaxis.set_major_locator(MaxNLocator(nbins="auto", integer=True, min_n_ticks=1))
        ax.xaxis.set_major_formatter(FuncFormatter(sample_number))
        ax.tick_params(axis="x", labelsize=SMALL_PT)
        ax.set_xlabel("sample")
        ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    left.set_ylabel("var / mean [s]")
    left.set_title("consistency per sample (0 = identical runs)", fontsize=TITLE_PT)
    right.axhline(1.0, color="#333333", lw=0.6)
    right.set_ylabel("run cost / sample mean")
    right.set_title(f"the {data.repeats} runs of every sample", fontsize=TITLE_PT)
    _legend_below(fig, *left.get_legend_handles_labels())  # bars and points share the variants' colours
    return FigureItem(
        id="study-consistency",
        title="consistency per sample",
        caption=(
            "Left: var/mean [s] (ddof 1) of each variant's finite repeated runs per sample, the terms C "
            "averages (empty: fewer than 2 finite runs). Right: each run's cost over the sample's mean."
        ),
        figure=fig,
        data={"per_sample": per_sample, "samples": idx},
    )


def study_sections(source: Source) -> list[Section]:
    """The study part of a report: settings, Table 1 and the four study figures."""
    data = study_data(source)
    request = source.results.attrs.get("request") or {}
    show_paper, diffs = paper_comparison(data, request)
    sec = Section(
        id="study", title=f"planner study: {', '.join(data.variants) or '?'} against {data.reference}"
    )
    sec.notes.extend(data.notes)
    settings = [
        ["reference", data.reference],
        ["variants", ", ".join(data.variants)],
        ["samples", f"{data.n_samples} ({int(data.used.sum())} complete)"],
        ["repeats (C)", str(data.repeats)],
        ["seed", str(request.get("seed", "-"))],
        ["compositions", ", ".join(request.get("compositions") or []) or "-"],
        [
            "scenes",
            f"{request['environments']} generated environments ({request.get('scenario')}, "
            f"{request.get('boxes') or 'default'} boxes)"
            if request.get("environments") is not None
            else str(request.get("population", "-")),
        ],
        ["plans stored", str(len(source.results.plans))],
    ]
    sec.tables.append(Table(id="study-settings", caption="the study", header=["", ""], rows=settings))
    if not data.metrics:
        sec.notes.append("the file holds no complete sample: the metrics figures are left out")
        return [sec]
    if show_paper:
        sec.notes.append(
            "The paper's Table 1 is shown beside ours (same planners)."
            + (" This study departs from the paper's protocol: " + "; ".join(diffs) + "." if diffs else "")
        )
    sec.tables.append(table1(data, show_paper))
    ref_solved = np.isfinite(data.cost[(data.reference, 0)][data.used])
    sec.figures.append(metrics_figure(data, show_paper))
    if ref_solved.any():
        sec.figures.append(scatter_figure(data))
    else:
        sec.notes.append("no sample solved by the reference: the cost scatter is left out")
    sec.figures.append(times_figure(data))
    if data.repeats >= 2:
        sec.figures.append(consistency_figure(data))
    else:
        sec.notes.append("the study ran no repeats (--repeats 0): consistency was not measured")
    return [sec]

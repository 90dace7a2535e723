"""Figures of a sampling optimizer's run (``celltool optimize``): the best cost against the plans made.

- :func:`progress_figure`: the best cost found against the number of plans made (every planned proposal
  as a dot), with the exact optimum (``celltool optimize --optimum``) as a line and its 1 % band;
- the funnel of every proposal through the screening (the elimination's :func:`funnel_figure`), and the
  top K table and rendered robots as for an elimination.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from celltool.report.elimination import TOP_RENDERED, funnel_figure, top_figure
from celltool.report.model import FigureItem, Section, Table
from celltool.report.plotting import LIMIT_COLOUR, colour, fmt, new_figure
from celltool.report.source import Source, as_dict, as_float


def progress_figure(cost: np.ndarray, planned: np.ndarray, optimum: float, optimizer: str) -> FigureItem:
    """Best cost so far [s] against plans made; each plan's own cost as a dot; the optimum as a line."""
    costs = np.asarray(cost, dtype=float)[np.asarray(planned, dtype=bool)]
    n = np.arange(1, len(costs) + 1)
    finite = np.where(np.isfinite(costs), costs, np.inf)
    best = np.minimum.accumulate(finite) if len(finite) else finite
    fig = new_figure(7.5, 3.6)
    ax = fig.subplots()
    ok = np.isfinite(costs)
    ax.plot(n[ok], costs[ok], "o", ms=3, color="#9aaabb", label="cost of each plan", gid="plan-costs")
    shown = np.isfinite(best)
    ax.step(
        n[shown], best[shown], where="post", color=colour(0), lw=1.8, label="best so far", gid="best-so-far"
    )
    if math.isfinite(optimum):
        ax.axhline(optimum, color=LIMIT_COLOUR, lw=1.0, label=f"exact optimum {optimum:.4f} s", gid="optimum")
        ax.axhspan(optimum, optimum * 1.01, color=LIMIT_COLOUR, alpha=0.12, label="within 1 %")
    ax.set_xlabel("plans made")
    ax.set_ylabel("motion duration [s]")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(fontsize=7, loc="upper right")
    if ok.any():
        lo = min(float(costs[ok].min()), optimum if math.isfinite(optimum) else math.inf)
        ax.set_ylim(lo * 0.97, float(np.quantile(costs[ok], 0.9)) * 1.05 + 1e-9)
    fig.suptitle(f"{optimizer}: the best cost against the plans made", fontsize=10)
    first_1pct = (
        int(n[np.argmax(best <= optimum * 1.01)])
        if math.isfinite(optimum) and (best <= optimum * 1.01).any()
        else None
    )
    return FigureItem(
        id="optimization-progress",
        title="the best cost against the plans made",
        caption=(
            "The best motion duration found (line) after each plan (x: plans made, the budget's unit); the dots "
            "are every plan's own cost. Proposals that the criteria rejected, or whose lower bound could not "
            "beat the best, cost no plan and do not appear. "
            + (
                f"The red line is the exact optimum given to the run, the band 1 % above it"
                f"{'' if first_1pct is None else f' (reached within 1 % after {first_1pct} plans)'}."
                if math.isfinite(optimum)
                else "No exact optimum was given (celltool optimize --optimum)."
            )
        ),
        figure=fig,
        data={"plans": n, "cost": costs, "best": best, "optimum": optimum, "within_1pct_after": first_1pct},
    )


def optimization_sections(source: Source, resolver: Any, *, render: bool = True) -> list[Section]:
    """The optimization part of a report: settings, best cost against plans, funnel, the top K."""
    from celltool.optimize import read_search

    data = read_search(source.path)
    a = data.optimization
    optimizer = str(a.get("optimizer", "?"))
    sec = Section(id="optimization", title=f"{optimizer} with {a.get('planner', '?')}")
    ev = data.evaluated
    space = data.space or {}
    optimum = as_float(a.get("optimum"))
    n_planned = int(np.count_nonzero(ev["stage"] == len(a.get("chain") or []) - 1)) if ev else 0
    settings = [
        ["status", f"{a.get('status', '-')}{'' if a.get('complete') else ' (not complete)'}"],
        ["optimizer", f"{optimizer} v{a.get('optimizer_version', '-')}: {as_dict(a.get('options'))}"],
        [
            "planner",
            f"{a.get('planner', '-')} v{a.get('planner_version', '-')} {a.get('planner_overrides') or ''}",
        ],
        ["budget", f"{a.get('budget', '-')} plans ({n_planned} made)"],
        [
            "proposals",
            f"{len(set(np.asarray(ev.get('rank', [])).tolist()))} in "
            f"{int(ev['batch'].max()) + 1 if len(ev.get('batch', [])) else 0} batches",
        ],
        ["seed", str(a.get("seed", "-"))],
        [
            "design space",
            f"{space.get('count', '?')} compositions (≤ {space.get('max_modules', '?')} modules, "
            f"{space.get('min_motors', '?')}–{space.get('max_motors', '?')} motors), range {space.get('range', '-')}",
        ],
        ["exact optimum", "-" if not math.isfinite(optimum) else f"{optimum:.4f} s"],
    ]
    sec.tables.append(
        Table(id="optimization-settings", caption="the optimization", header=["", ""], rows=settings)
    )
    planned = ev["stage"] == len(a.get("chain") or []) - 1 if ev else np.zeros(0, dtype=bool)
    if planned.any():
        sec.figures.append(progress_figure(ev["cost"], planned, optimum, optimizer))
    else:
        sec.notes.append("no proposal was planned: the best-cost figure is left out")
    if data.funnel:
        sec.figures.append(funnel_figure(data.funnel))
    plans = source.results.plans
    rows: list[list[str]] = []
    items: list[tuple[str, Any, Any]] = []  # (title, robot, q) of top_figure
    for i, rec in enumerate(plans):
        meta = as_dict(rec.stats.get("optimization"))
        comp = str(meta.get("composition", "?"))
        gap = rec.cost / optimum - 1 if math.isfinite(optimum) else math.nan
        rows.append(
            [
                str(meta.get("top_rank", i + 1)),
                comp,
                str(meta.get("rank", "-")),
                fmt(rec.cost, 4),
                fmt(as_float(meta.get("lower_bound")), 4),
                "-" if math.isnan(gap) else f"{100 * gap:+.2f} %",
                "-" if rec.seed is None else str(rec.seed),
            ]
        )
        if render and len(items) < TOP_RENDERED:
            pi = resolver.plan_inputs(i)
            if pi.robot is not None:
                items.append(
                    (f"#{meta.get('top_rank', i + 1)} {comp}\n{fmt(rec.cost, 3)} s", pi.robot, rec.q)
                )
            else:
                sec.notes.extend(pi.notes)
    if rows:
        sec.tables.append(
            Table(
                id="optimization-top-table",
                caption="the top K compositions found, best first",
                header=[
                    "top",
                    "composition",
                    "space rank",
                    "cost [s]",
                    "LB_seq [s]",
                    "from the optimum",
                    "plan seed",
                ],
                rows=rows,
            )
        )
    scene, why = resolver.stored_scene()
    if items and scene is not None:
        sec.figures.append(top_figure(items, scene))
    elif items:
        sec.notes.append(f"the top compositions cannot be rendered: {why}")
    return [sec]

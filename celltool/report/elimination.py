"""Figures of a hierarchical elimination (``celltool eliminate``): funnel, cost against bound, the top K.

- :func:`funnel_figure`: compositions entering and leaving each stage of the chain, and the CPU time each
  stage spent;
- :func:`bound_figure`: every planned composition's motion duration against its lower bound LB_seq, with
  the pruning threshold (the K-th best cost found: a composition whose bound is above it cannot enter the
  top K, so the branch-and-bound never plans it) and the bounds of the pruned compositions;
- :func:`top_figure`: the best compositions' robots rendered in the scene with their TCP paths.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from celltool.report.model import DPI, FigureItem, Section, Table
from celltool.report.plotting import (
    LIMIT_COLOUR,
    MIN_FONT_PT,
    colour,
    fitted_suptitle,
    fmt,
    new_figure,
    wrap_to_width,
)
from celltool.report.source import ERROR_MESSAGES, EliminationData, Source, as_dict, as_float

#: Largest number of top compositions rendered.
TOP_RENDERED = 6
#: Size of each rendered top composition [px].
TOP_PX = (320, 240)


def funnel_errors(funnel: list[dict[str, Any]], ev: dict[str, np.ndarray] | None) -> np.ndarray:
    """Plans that raised, per funnel stage.

    The stages' ``errors`` when the file records them; else (files written before the funnel counted
    errors) the evaluated rows whose ``reason`` starts with ``"error: "``, at the plan stage (the last).
    """
    errors = np.array([as_float(s.get("errors"), math.nan) for s in funnel])
    if errors.size and np.isnan(errors).all():
        errors[:] = 0.0
        if ev is not None and "error" in ev:
            errors[-1] = float(np.count_nonzero(ev["error"]))
    return np.nan_to_num(errors)


def funnel_figure(funnel: list[dict[str, Any]], errors: Any = None) -> FigureItem:
    """Counts in and out of every stage (log axis), the plans that raised, and the CPU time per stage.

    Args:
        funnel: the stages (``stage``, ``in``, ``out``, ``cpu_s``).
        errors: plans that raised per stage (see :func:`funnel_errors`; default none), drawn apart
            from the compositions that found no solution.
    """
    stages = [str(s.get("stage", f"stage {i}")) for i, s in enumerate(funnel)]
    n_in = np.array([as_float(s.get("in"), 0.0) for s in funnel])
    n_out = np.array([as_float(s.get("out"), 0.0) for s in funnel])
    cpu = np.array([as_float(s.get("cpu_s"), 0.0) for s in funnel])
    err = np.zeros(len(funnel)) if errors is None else np.asarray(errors, dtype=float).reshape(-1)
    fig = new_figure(10.0, 1.6 + 0.5 * max(len(stages), 2))
    left, right = fig.subplots(1, 2, width_ratios=[1.6, 1.0], sharey=True)
    y = np.arange(len(stages))[::-1]
    left.barh(y, np.maximum(n_in, 0.8), 0.7, color="#c9d6e3", label="in", gid="funnel-in")
    left.barh(y, np.maximum(n_out, 0.8), 0.45, color=colour(0), label="out", gid="funnel-out")
    if (err > 0).any():
        raised = err > 0
        left.barh(
            y[raised] - 0.3,
            err[raised],
            0.16,
            color=LIMIT_COLOUR,
            label="planner raised",
            gid="funnel-errors",
        )
    for yi, a, b, e in zip(y, n_in, n_out, err, strict=True):
        share = f" ({100 * b / a:.3g} %)" if a > 0 else ""
        left.text(
            max(a, 1.0) * 1.15, yi, f"{int(a):,} → {int(b):,}{share}", va="center", fontsize=MIN_FONT_PT
        )
        if e > 0:
            left.text(
                max(a, 1.0) * 1.15,
                yi - 0.3,
                f"{int(e):,} raised (not counted as no solution)",
                va="center",
                fontsize=MIN_FONT_PT,
                color=LIMIT_COLOUR,
            )
    left.set_xscale("log")
    top = max(float(n_in.max()) if n_in.size else 1.0, 1.0)
    left.set_xlim(0.8, top * 30)
    left.set_yticks(y, stages, fontsize=9)
    left.set_xlabel("compositions (log)")
    left.legend(fontsize=MIN_FONT_PT, loc="lower right")
    left.grid(True, axis="x", which="both", lw=0.3, alpha=0.5)
    right.barh(y, cpu, 0.6, color=colour(1), gid="funnel-cpu")
    for yi, c in zip(y, cpu, strict=True):
        right.text(c, yi, f" {_duration(c)}", va="center", fontsize=MIN_FONT_PT)
    right.set_xlabel("CPU time [s]")
    right.set_xlim(0, max(float(cpu.max()) if cpu.size else 1.0, 1e-3) * 1.45)
    right.grid(True, axis="x", lw=0.3, alpha=0.5)
    fitted_suptitle(fig, "the elimination funnel: compositions per stage and the CPU time spent")
    return FigureItem(
        id="elimination-funnel",
        title="the elimination funnel",
        caption=(
            "Left: compositions entering (light) and leaving (dark) each stage of the elimination chain, on "
            "a logarithmic axis, with the share kept; in red, the plans that raised an error (they left "
            'the stage without being a "no solution"). Right: the CPU time each stage spent over all its '
            "compositions."
        ),
        figure=fig,
        data={"stages": stages, "in": n_in, "out": n_out, "cpu_s": cpu, "errors": err},
    )


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.2f} h"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.3g} s"


def pruning_threshold(cost: np.ndarray, top_k: int) -> float:
    """The K-th best finite cost (inf when fewer than K compositions have a motion)."""
    fin = np.sort(cost[np.isfinite(cost)])
    k = max(int(top_k), 1)
    return float(fin[k - 1]) if fin.size >= k else math.inf


#: Most points drawn per series of the cost/bound figure (more are thinned evenly in cost order).
MAX_POINTS = 20000


def _thin(index: np.ndarray, key: np.ndarray) -> np.ndarray:
    """At most :data:`MAX_POINTS` of ``index``, evenly spaced in the order of ``key`` (extremes kept)."""
    if index.size <= MAX_POINTS:
        return index
    ordered = index[np.argsort(key[index], kind="stable")]
    return ordered[np.linspace(0, ordered.size - 1, MAX_POINTS).round().astype(int)]


def bound_figure(ev: dict[str, np.ndarray], top_k: int) -> FigureItem:
    """Cost against LB_seq of every planned composition, the pruning threshold and the pruned bounds."""
    cost = np.asarray(ev["cost"], dtype=float)
    lb = np.asarray(ev["lower_bound"], dtype=float)
    pruned = np.asarray(ev.get("pruned", np.zeros(cost.size, dtype=bool)), dtype=bool)
    planned = ~pruned & ~np.isnan(cost)
    solved = planned & np.isfinite(cost) & np.isfinite(lb)
    error = np.asarray(ev.get("error", np.zeros(cost.size, dtype=bool)), dtype=bool)
    no_motion = planned & np.isinf(cost) & np.isfinite(lb) & ~error
    raised = planned & np.isinf(cost) & np.isfinite(lb) & error
    pruned_lb = lb[pruned & np.isfinite(lb)]
    threshold = pruning_threshold(cost[planned], top_k)
    order = np.argsort(np.where(np.isfinite(cost) & planned, cost, np.inf), kind="stable")
    top = order[: max(int(top_k), 1)]
    top = top[np.isfinite(cost[top])]
    drawn_solved = _thin(np.flatnonzero(solved), cost)
    sorted_pruned = np.sort(pruned_lb)
    drawn_pruned = sorted_pruned[_thin(np.arange(sorted_pruned.size), sorted_pruned)]
    fig = new_figure(6.6, 5.6)
    ax = fig.subplots()
    thr = [threshold] if math.isfinite(threshold) else []
    xs = np.concatenate([lb[solved], lb[no_motion], lb[raised], pruned_lb, thr])
    ys = np.concatenate([cost[solved], thr])
    x_lo, x_hi = (0.92 * float(xs.min()), 1.08 * float(xs.max())) if xs.size else (0.0, 1.0)
    y_lo, y_hi = (0.92 * float(ys.min()), 1.08 * float(ys.max())) if ys.size else (x_lo, x_hi)
    lo, hi = y_lo, y_hi  # the edges where the pruned bounds and the failed plans are drawn
    ax.plot(
        lb[drawn_solved],
        cost[drawn_solved],
        marker="o",
        ms=3.5,
        ls="none",
        color=colour(0),
        alpha=0.7,
        label=f"planned ({int(solved.sum())})",
        gid="planned",
    )
    if top.size:
        ax.plot(
            lb[top],
            cost[top],
            marker="*",
            ms=10,
            ls="none",
            color=colour(3),
            label=f"top {top.size}",
            gid="top",
        )
    if no_motion.any():
        ax.plot(
            lb[no_motion],
            np.full(int(no_motion.sum()), hi),
            marker="x",
            ms=6,
            ls="none",
            color="#555555",
            label=f"no motion ({int(no_motion.sum())})",
            gid="no-motion",
        )
    if raised.any():
        ax.plot(
            lb[raised],
            np.full(int(raised.sum()), hi),
            marker="X",
            ms=7,
            ls="none",
            color=LIMIT_COLOUR,
            label=f"planner raised ({int(raised.sum())})",
            gid="error",
        )
    if pruned_lb.size:
        ax.plot(
            drawn_pruned,
            np.full(drawn_pruned.size, lo + 0.012 * (hi - lo)),
            marker="|",
            ms=12,
            ls="none",
            color=colour(1),
            label=f"pruned, never planned ({pruned_lb.size}): their bound",
            gid="pruned",
        )
    d_lo, d_hi = min(x_lo, y_lo), max(x_hi, y_hi)
    ax.plot([d_lo, d_hi], [d_lo, d_hi], color="#333333", lw=0.8, ls="--", label="cost = bound")
    if math.isfinite(threshold):
        ax.axvline(threshold, color=LIMIT_COLOUR, lw=1.0, ls="-.", gid="threshold")
        ax.axhline(
            threshold,
            color=LIMIT_COLOUR,
            lw=1.0,
            ls="-.",
            gid="threshold",
            label=f"pruning threshold {threshold:.3f} s",
        )
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi * 1.02)
    ax.set_xlabel("lower bound LB_seq [s]")
    ax.set_ylabel("motion duration [s]")
    ax.grid(True, lw=0.3, alpha=0.6)
    fig.legend(*ax.get_legend_handles_labels(), fontsize=MIN_FONT_PT, loc="outside lower center", ncol=3)
    ax.set_title("cost against lower bound of every planned composition", fontsize=9)
    return FigureItem(
        id="elimination-bound",
        title="cost against lower bound with the pruning threshold",
        caption=(
            "Every planned composition's motion duration against its lower bound LB_seq (the exact "
            "rest-to-rest minimum through its IK graph; no point lies below the dashed diagonal). The "
            f"dash-dotted lines mark the pruning threshold, the {int(top_k)}-th best cost found: a "
            "composition whose bound lies right of it cannot enter the top K, so the branch-and-bound does "
            "not plan it (ticks on the bottom edge: the bounds of the pruned compositions). Crosses on the "
            "top edge: planned without a motion; red crosses: the planner raised an error."
        ),
        figure=fig,
        data={
            "lower_bound": lb[solved],
            "cost": cost[solved],
            "threshold": threshold,
            "pruned_lower_bound": pruned_lb,
            "n_no_motion": int(no_motion.sum()),
            "n_errors": int(raised.sum()),
            "drawn": int(drawn_solved.size),
        },
    )


def top_figure(items: list[tuple[str, Any, Any]], scene: Any) -> FigureItem:
    """The top compositions rendered in the scene, each at the start of its motion with its TCP path.

    Each design's path is drawn over its picture as an opaque line in the design's own colour (the
    palette's i-th), so the designs are told apart at a glance and no path fades with the picture size.

    Args:
        items: (title, robot, q (n, nq) or None) per composition, best first.
        scene: the scene.
    """
    from celltool.report.plan import draw_path_over, render_cell

    n = len(items)
    cols = min(3, n)
    rows = int(math.ceil(n / cols))
    fig = new_figure(max(3.4 * cols, TOP_MIN_WIDTH), 3.1 * rows + 0.3)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
    images, colours = [], []
    panel_px = fig.get_figwidth() * DPI / cols * 0.95
    for i, (ax, (title, robot, q)) in enumerate(zip(axes, items, strict=False)):
        if q is not None and len(q):
            Q = np.asarray(q, dtype=float)
            tcp = np.asarray(robot.fk(Q)).reshape(-1, 4, 4)[:, :3, 3]
            q0 = Q[0]
        else:
            tcp, q0 = np.zeros((0, 3)), np.zeros(robot.nq)
        img, uv = render_cell(scene, robot, q0, tcp, width=TOP_PX[0], height=TOP_PX[1])
        images.append(img)
        colours.append(colour(i))
        ax.imshow(img)
        if len(uv):
            draw_path_over(ax, uv, np.zeros(len(uv), dtype=int), [colour(i)])
        ax.set_xlim(-0.5, img.shape[1] - 0.5)
        ax.set_ylim(img.shape[0] - 0.5, -0.5)
        ax.set_title(wrap_to_width(fig, title, TOP_TITLE_PT, panel_px, sep="-"), fontsize=TOP_TITLE_PT)
        ax.set_axis_off()
    for ax in axes[n:]:
        ax.set_axis_off()
    fitted_suptitle(fig, "the best compositions in the scene (robot at the start, TCP path)")
    return FigureItem(
        id="elimination-top",
        title="the top compositions rendered in the scene",
        caption=(
            "The best compositions found, best first, each rendered in the cell at the start of its motion "
            "with its TCP path drawn over the picture (one colour per composition); titles: rank, "
            "composition, motion duration."
        ),
        figure=fig,
        data={"titles": [it[0] for it in items], "images": images, "colours": colours},
    )


#: Smallest width of the top-compositions figure [in] (one design still gets its whole title).
TOP_MIN_WIDTH = 4.6
#: Font size of each rendered composition's title [pt].
TOP_TITLE_PT = 9.0


def error_note(data: EliminationData) -> str | None:
    """The page's sentence on the plans that raised (None when none did)."""
    ev = data.evaluated or {}
    if "error" not in ev:
        return None
    n_err = int(np.count_nonzero(ev["error"]))
    if not n_err:
        return None
    cost = ev["cost"]
    pruned = ev.get("pruned", np.zeros(cost.size, dtype=bool))
    n_none = int(np.count_nonzero(np.isinf(cost) & ~pruned)) - n_err
    first = "; ".join(repr(m) for m in data.error_messages[:ERROR_MESSAGES])
    return (
        f"{n_err:,} plan(s) raised an error in the planner: they are counted apart from the {n_none:,} "
        f"that found no solution (not as designs without a motion). First message(s): {first}"
    )


def elimination_sections(source: Source, resolver: Any, *, render: bool = True) -> list[Section]:
    """The elimination part of a report: settings, funnel, cost/bound, the top K and the consistency."""
    data: EliminationData = source.elimination or EliminationData(problems=["no elimination data"])
    a = data.attrs
    sec = Section(id="elimination", title=f"hierarchical elimination with {a.get('planner', '?')}")
    sec.notes.extend(data.problems)
    space = data.space or {}
    raw_chain = a.get("chain")
    chain: list[Any] = raw_chain if isinstance(raw_chain, list) else []
    settings = [
        ["status", f"{a.get('status', '-')}{'' if a.get('complete') else ' (not complete)'}"],
        ["planner", f"{a.get('planner', '-')} v{a.get('planner_version', '-')}"],
        ["planner overrides", str(a.get("planner_overrides") or {})],
        ["chain", " → ".join(str(c.get("name")) for c in chain if isinstance(c, dict)) or "-"],
        ["top K", str(a.get("top_k", "-"))],
        ["exhaustive", str(a.get("exhaustive", "-"))],
        ["seed", str(a.get("seed", "-"))],
        [
            "design space",
            f"{space.get('count', '?')} compositions (≤ {space.get('max_modules', '?')} modules, "
            f"{space.get('min_motors', '?')}–{space.get('max_motors', '?')} motors), range "
            f"{space.get('range') or '-'}, sample {space.get('sample') or '-'}, "
            f"library {space.get('library') or 'shipped'}",
        ],
        ["evaluated", str(data.n_evaluated)],
    ]
    sec.tables.append(
        Table(id="elimination-settings", caption="the elimination", header=["", ""], rows=settings)
    )
    ev = data.evaluated
    if data.funnel:
        f = funnel_figure(data.funnel, funnel_errors(data.funnel, ev))
        sec.figures.append(f)
        sec.tables.append(
            Table(
                id="elimination-funnel-table",
                caption=(
                    "compositions per stage and CPU time; raised: plans whose planner raised an error "
                    '(left the stage, but not as a "no solution")'
                ),
                header=["stage", "in", "out", "raised", "kept", "CPU [s]"],
                rows=[
                    [
                        s,
                        f"{int(i):,}",
                        f"{int(o):,}",
                        f"{int(e):,}",
                        f"{100 * o / i:.3g} %" if i else "-",
                        fmt(c, 2),
                    ]
                    for s, i, o, e, c in zip(
                        f.data["stages"],
                        f.data["in"],
                        f.data["out"],
                        f.data["errors"],
                        f.data["cpu_s"],
                        strict=True,
                    )
                ],
            )
        )
    note = error_note(data)
    if note:
        sec.notes.append(note)
    top_k = int(a.get("top_k") or max(len(source.results.plans), 1))
    if ev and "cost" in ev and "lower_bound" in ev:
        planned = ~np.asarray(ev.get("pruned", np.zeros(len(ev["cost"]), dtype=bool))) & ~np.isnan(ev["cost"])
        if (planned & np.isfinite(ev["lower_bound"])).any():
            sec.figures.append(bound_figure(ev, top_k))
        else:
            sec.notes.append(
                "no composition was planned with a lower bound: the cost/bound figure is left out"
            )
    plans = source.results.plans
    if not plans:
        sec.notes.append("the file holds no top-K plans: the rendered top compositions are left out")
        return [sec]
    rows: list[list[str]] = []
    items: list[tuple[str, Any, Any]] = []
    for i, rec in enumerate(plans):
        meta = as_dict(rec.stats.get("elimination"))
        comp = str(meta.get("composition", "?"))
        lbv = as_float(meta.get("lower_bound"))
        rows.append(
            [
                str(meta.get("top_rank", i + 1)),
                comp,
                str(meta.get("rank", "-")),
                fmt(rec.cost, 4),
                fmt(lbv, 4),
                fmt(rec.cost / lbv, 3) if math.isfinite(lbv) and lbv > 0 else "-",
                "-" if rec.seed is None else str(rec.seed),
            ]
        )
        if len(items) < TOP_RENDERED:
            pi = resolver.plan_inputs(i)
            if pi.robot is not None:
                items.append(
                    (
                        f"#{meta.get('top_rank', i + 1)} {comp}\n{fmt(rec.cost, 3)} s",
                        pi.robot,
                        rec.q,
                    )
                )
            else:
                sec.notes.extend(pi.notes)
    sec.tables.append(
        Table(
            id="elimination-top-table",
            caption="the top K compositions, best first",
            header=["top", "composition", "space rank", "cost [s]", "LB_seq [s]", "cost / LB", "plan seed"],
            rows=rows,
        )
    )
    scene, why = resolver.stored_scene()
    if scene is None:
        sec.notes.append(f"the top compositions cannot be rendered: {why}")
    elif render and items:
        sec.figures.append(top_figure(items, scene))
    if data.consistency:
        sec.tables.append(
            Table(
                id="elimination-consistency",
                caption="consistency of the best compositions: repeated plans with different seeds",
                header=["composition", "runs", "costs [s]", "var/mean [s]"],
                rows=[
                    [
                        str(c.get("composition", "?")),
                        str(len(c.get("costs") or [])),
                        ", ".join(fmt(x, 3) for x in c.get("costs") or []),
                        fmt(c.get("value"), 5),
                    ]
                    for c in data.consistency
                ],
            )
        )
    return [sec]

"""matplotlib helpers: headless (Agg) figures without pyplot's global state, PNG encoding, formatting.

matplotlib is imported here only, and this module only by ``celltool report`` (never at celltool's
start-up).
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from celltool.report.model import DPI

#: Colours of the planners/variants and segments (matplotlib's tab10, fixed order).
PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
#: Line colour of limits and thresholds.
LIMIT_COLOUR = "#c0392b"
#: Colour of the segment boundaries.
BOUNDARY_COLOUR = "#555555"
#: Smallest font size of any text in a figure [pt]: 8 pt is 11 px at :data:`DPI` (the figures are shown
#: at their pixel size, so smaller text is hard to read on a screen).
MIN_FONT_PT = 8.0


def new_figure(width: float, height: float) -> Any:
    """A matplotlib Figure of ``width`` x ``height`` inches on its own Agg canvas (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Any) -> bytes:
    """The figure as PNG bytes, exactly ``figsize * DPI`` pixels (no tight cropping)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor="white")
    return buf.getvalue()


def font_px(size_pt: float) -> float:
    """A font size in pixels at the figures' resolution (``size_pt * DPI / 72``)."""
    return float(size_pt) * DPI / 72.0


def text_width_px(fig: Any, text: str, fontsize: float) -> float:
    """Width [px] of one line of ``text`` at ``fontsize`` on the figure's canvas."""
    from matplotlib.font_manager import FontProperties

    renderer = fig.canvas.get_renderer()
    w, _, _ = renderer.get_text_width_height_descent(text, FontProperties(size=fontsize), ismath=False)
    return float(w)


def wrap_to_width(fig: Any, text: str, fontsize: float, max_px: float, sep: str = " ") -> str:
    """``text`` with line breaks at ``sep`` so that no line is wider than ``max_px`` (when possible).

    Each line of ``text`` is wrapped on its own; with ``sep="-"`` (module names of a composition) the
    dash stays at the end of the broken line. A word wider than ``max_px`` stays whole on its line.
    """
    out: list[str] = []
    for line in text.split("\n"):
        words = line.split(sep)
        glue = " " if sep == " " else sep
        current = words[0]
        for w in words[1:]:
            trial = current + glue + w
            if text_width_px(fig, trial, fontsize) <= max_px:
                current = trial
            else:
                out.append(current if sep == " " else current + sep)
                current = w
        out.append(current)
    return "\n".join(out)


def fitted_suptitle(fig: Any, text: str, fontsize: float = 10.0) -> Any:
    """The figure's title, wrapped at spaces to fit within the figure's width (with a small margin)."""
    width_px = fig.get_figwidth() * DPI
    return fig.suptitle(wrap_to_width(fig, text, fontsize, 0.94 * width_px), fontsize=fontsize)


def place_labels(
    ax: Any, xy: Any, texts: list[str], *, fontsize: float = 9.0, gid: str = "label"
) -> list[Any]:
    """Annotate the points ``xy`` (data coordinates) with ``texts`` so that no two labels overlap.

    Each label tries offsets around its point (up-right first, then the other diagonals and farther
    out) and takes the first whose box overlaps no label placed before it (and lies inside the axes);
    when none is free it keeps the first offset. The figure's layout is computed before (the labels are
    left out of it), so the boxes measured here are those of the saved picture.

    Returns:
        The annotations, in the order of ``texts``.
    """
    fig = ax.figure
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    axes_box = ax.get_window_extent(renderer)
    steps = [(4, 4), (4, -14), (-14, 4), (-14, -14), (10, -4), (-20, -4), (-4, 12), (-4, -22)]
    offsets = [(dx * r, dy * r) for r in (1.0, 1.8, 2.6) for dx, dy in steps]
    placed: list[Any] = []
    out = []
    for (x, y), text in zip(np.asarray(xy, dtype=float), texts, strict=True):
        for off in offsets:
            ann = ax.annotate(
                text, (x, y), textcoords="offset points", xytext=off, fontsize=fontsize, gid=gid
            )
            ann.set_in_layout(False)
            box = ann.get_window_extent(renderer)
            inside = (
                axes_box.x0 <= box.x0
                and box.x1 <= axes_box.x1
                and axes_box.y0 <= box.y0
                and box.y1 <= axes_box.y1
            )
            if inside and not any(box.overlaps(b) for b in placed):
                break
            ann.remove()
        else:  # no free place: the first one
            ann = ax.annotate(
                text, (x, y), textcoords="offset points", xytext=offsets[0], fontsize=fontsize, gid=gid
            )
            ann.set_in_layout(False)
        placed.append(ann.get_window_extent(renderer))
        out.append(ann)
    return out


def colour(i: int) -> str:
    """The i-th palette colour (cycling)."""
    return PALETTE[int(i) % len(PALETTE)]


def fmt(x: Any, digits: int = 3) -> str:
    """A number for tables: ``-`` for None/nan, ``inf`` for infinity."""
    if x is None:
        return "-"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}f}"


def finite(a: Any) -> np.ndarray:
    """The finite entries of ``a`` (1-D float array)."""
    arr = np.asarray(a, dtype=float).reshape(-1)
    return arr[np.isfinite(arr)]

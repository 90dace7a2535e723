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

"""The parts of a report: figures, tables, notes and sections, independent of how they are written.

A :class:`Report` is built by :func:`celltool.report.build_report` and written by
:func:`celltool.report.document.write_report`. Figures are matplotlib ``Figure`` objects (Agg canvas,
never pyplot), so the plotted data stays inspectable: :attr:`FigureItem.data` holds the arrays each
builder plotted, and :attr:`FigureItem.figure` the artists.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: Resolution of every figure [dots per inch]; a figure of ``figsize`` (w, h) inches is (w*DPI, h*DPI) px.
DPI = 100


@dataclass
class FigureItem:
    """One figure of a report.

    Attributes:
        id: the figure's id, unique in the report (also the PNG file name with ``--png``).
        title: a short title (the ``alt`` text of the image).
        caption: what the figure shows and how to read it.
        figure: the matplotlib Figure.
        data: the plotted data (arrays and numbers), for checks and for readers of the report object.
    """

    id: str
    title: str
    caption: str
    figure: Any
    data: dict[str, Any] = field(default_factory=dict)

    @property
    def size_px(self) -> tuple[int, int]:
        """(width, height) of the PNG in pixels."""
        w, h = self.figure.get_size_inches()
        return int(round(w * DPI)), int(round(h * DPI))


@dataclass
class Table:
    """A table of text cells (already formatted).

    Attributes:
        id: unique id in the report.
        caption: what the table shows.
        header: column titles.
        rows: rows of cells, each as long as ``header``.
    """

    id: str
    caption: str
    header: list[str]
    rows: list[list[str]]


@dataclass
class Section:
    """A titled part of a report: notes (plain sentences), tables and figures, in that order."""

    id: str
    title: str
    notes: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[FigureItem] = field(default_factory=list)


@dataclass
class Report:
    """A whole report.

    Attributes:
        title: the page title.
        kind: ``"plan"``, ``"metrics"`` or ``"elimination"``.
        source: the result file reported on.
        provenance: (label, value) rows: what produced the results and the report.
        plugins: the components recorded in the file (``{kind, name, version, origin, plugin}``).
        sections: the report's sections in order.
    """

    title: str
    kind: str
    source: str
    provenance: list[tuple[str, str]]
    plugins: list[dict[str, Any]]
    sections: list[Section]

    @property
    def figures(self) -> list[FigureItem]:
        """Every figure of the report, in order."""
        return [f for s in self.sections for f in s.figures]

    def figure(self, fig_id: str) -> FigureItem:
        """The figure with this id.

        Raises:
            KeyError: no such figure.
        """
        for f in self.figures:
            if f.id == fig_id:
                return f
        raise KeyError(fig_id)

    @property
    def tables(self) -> list[Table]:
        """Every table of the report, in order."""
        return [t for s in self.sections for t in s.tables]

    @property
    def notes(self) -> list[str]:
        """Every note of the report, in order."""
        return [n for s in self.sections for n in s.notes]

"""The self-contained HTML page of a report, and the PNG files of its figures.

Every figure is embedded as ``<img id="ID" alt="TITLE" src="data:image/png;base64,...">`` inside
``<figure id="fig-ID">``; the style sheet is inline; the page loads nothing (no script, no font, no
network) and opens from disk. Files are written atomically (celltool.fileio: a temporary file renamed into place) and
never over an existing file unless ``force``.
"""

from __future__ import annotations

import base64
from html import escape
from pathlib import Path

from celltool.errors import ResultFileError, UsageError
from celltool.report.model import FigureItem, Report, Section, Table
from celltool.report.plotting import png_bytes

STYLE = """
body { font-family: system-ui, -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 1080px; padding: 1.2em 1.6em 3em; color: #1d2430; line-height: 1.4; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; border-bottom: 1px solid #d8dde4;
     padding-bottom: 0.2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.88em; }
th, td { border: 1px solid #d8dde4; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f1f4f8; } caption { caption-side: top; text-align: left; color: #4a5566;
     font-size: 0.95em; padding-bottom: 0.3em; width: max-content; max-width: 60em; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #e3e7ec; }
figcaption { color: #4a5566; font-size: 0.9em; margin-top: 0.3em; }
p.note { background: #fff8e6; border-left: 3px solid #e0a800; padding: 0.35em 0.7em; margin: 0.4em 0; }
nav ul { columns: 2; font-size: 0.9em; } code { font-size: 0.9em; }
"""


def _table_html(t: Table) -> str:
    head = "".join(f"<th>{escape(h)}</th>" for h in t.header) if any(t.header) else ""
    rows = "".join("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in row) + "</tr>" for row in t.rows)
    return (
        f'<table id="{escape(t.id)}"><caption>{escape(t.caption)}</caption>'
        + (f"<thead><tr>{head}</tr></thead>" if head else "")
        + f"<tbody>{rows}</tbody></table>"
    )


def _figure_html(f: FigureItem, png: bytes) -> str:
    w, h = f.size_px
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure id="fig-{escape(f.id)}"><img id="{escape(f.id)}" alt="{escape(f.title)}" width="{w}" '
        f'height="{h}" src="data:image/png;base64,{data}">'
        f"<figcaption>{escape(f.caption)}</figcaption></figure>"
    )


def _section_html(s: Section, pngs: dict[str, bytes]) -> str:
    parts = [f'<section id="{escape(s.id)}"><h2>{escape(s.title)}</h2>']
    parts += [f'<p class="note">{escape(n)}</p>' for n in s.notes]
    parts += [_table_html(t) for t in s.tables]
    parts += [_figure_html(f, pngs[f.id]) for f in s.figures]
    parts.append("</section>")
    return "\n".join(parts)


def render_pngs(report: Report) -> dict[str, bytes]:
    """Every figure of the report as PNG bytes, by figure id."""
    return {f.id: png_bytes(f.figure) for f in report.figures}


def to_html(report: Report, pngs: dict[str, bytes] | None = None) -> str:
    """The report as one self-contained HTML page."""
    pngs = render_pngs(report) if pngs is None else pngs
    prov = Table(
        id="provenance-table",
        caption="what produced the results and this report",
        header=["", ""],
        rows=[[k, v] for k, v in report.provenance],
    )
    plugins = Table(
        id="plugins-table",
        caption="components recorded in the result file",
        header=["kind", "name", "version", "origin", "plugin"],
        rows=[
            [str(p.get(k, "")) for k in ("kind", "name", "version", "origin", "plugin")]
            for p in report.plugins
        ],
    )
    toc = "".join(f'<li><a href="#{escape(s.id)}">{escape(s.title)}</a></li>' for s in report.sections)
    body = [
        f"<header><h1>{escape(report.title)}</h1><p>{escape(report.kind)} result file "
        f"<code>{escape(report.source)}</code></p></header>",
        f'<nav><ul><li><a href="#provenance">provenance</a></li>{toc}</ul></nav>',
        *[_section_html(s, pngs) for s in report.sections],
        '<section id="provenance"><h2>provenance</h2>',
        _table_html(prov),
        _table_html(plugins) if report.plugins else "<p>The file records no components.</p>",
        "</section>",
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{escape(report.title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def _atomic_write(path: Path, data: bytes, *, force: bool, what: str) -> None:
    from celltool.fileio import atomic_output

    with atomic_output(path, force=force, what=what) as tmp:
        tmp.write_bytes(data)


def check_outputs(
    html: Path | None,
    png_dir: Path | None,
    figure_ids: list[str] | None,
    force: bool,
    inputs: list[Path] | None = None,
) -> None:
    """Refuse existing outputs (without ``force``) and outputs that cannot be created, before any work.

    Raises:
        UsageError: an output exists and ``force`` is False, is an input, or cannot be created; the PNG
            directory is a file.
    """
    from celltool.fileio import check_output

    if html is not None:
        check_output(html, force=force, what="report file", inputs=list(inputs or []))
    if png_dir is not None:
        if png_dir.exists() and not png_dir.is_dir():
            raise UsageError(f"--png {png_dir} is a file, not a directory")
        if png_dir.is_dir():
            for fid in figure_ids or []:
                check_output(png_dir / f"{fid}.png", force=force, what="figure file")


def write_report(
    report: Report, html: Path | None, *, png_dir: Path | None = None, force: bool = False
) -> list[Path]:
    """Write the HTML page (when ``html``) and, with ``png_dir``, every figure as ``<id>.png``.

    Returns:
        The files written.

    Raises:
        UsageError: an output exists and ``force`` is False.
        ResultFileError: an output cannot be written (one line naming it).
    """
    ids = [f.id for f in report.figures]
    check_outputs(html, png_dir, ids, force)
    pngs = render_pngs(report)
    written: list[Path] = []
    try:
        if png_dir is not None:
            png_dir.mkdir(parents=True, exist_ok=True)
            for fid in ids:
                p = png_dir / f"{fid}.png"
                _atomic_write(p, pngs[fid], force=force, what="figure file")
                written.append(p)
        if html is not None:
            _atomic_write(html, to_html(report, pngs).encode("utf-8"), force=force, what="report file")
            written.append(html)
    except OSError as exc:
        raise ResultFileError(f"cannot write the report: {exc}") from None
    return written

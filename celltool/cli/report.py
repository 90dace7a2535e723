"""``celltool report``: a self-contained HTML report (and PNG figures) of any celltool result file.

Plans: joint motion against the limits, margins, segments against their exact lower bound, the scene with
the TCP path. Studies (``celltool metrics --out``): the paper's Table 1 and its figures. Eliminations
(``celltool eliminate``): the funnel, cost against lower bound, the top K rendered. See docs/report.md.

Exit codes: 2 for a bad command line or an existing output without ``--force``, 7 for a file that is not
a readable celltool result file (or of an unknown schema or kind).
"""

from __future__ import annotations

from pathlib import Path

import typer

from celltool.cli.common import get_state, info


def report_command(
    ctx: typer.Context,
    path: Path = typer.Argument(..., help="A celltool result file (plan, metrics study or elimination)."),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="The HTML file to write (default: FILE with the suffix .html)."
    ),
    png: Path | None = typer.Option(None, "--png", help="Also write every figure as DIR/<figure id>.png."),
    plan: int | None = typer.Option(
        None,
        "--plan",
        help="Add the plan figures of stored plan N (default: every plan of a plan file, the best of an "
        "elimination, none of a study).",
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite existing report and figure files."),
) -> None:
    """Write an HTML report with figures of a plan, a planner study or an elimination result file."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from celltool.report import build_report, default_output
    from celltool.report.document import check_outputs, write_report

    state = get_state(ctx)
    html = out if out is not None else default_output(path)
    check_outputs(html, png, None, force, inputs=[path])  # fail before the work when the page exists
    if png is not None:
        _check_png_directory(png)
    report = build_report(path, plan=plan)
    written = write_report(report, html, png_dir=png, force=force)
    n_fig = len(report.figures)
    info(state, f"celltool: report: wrote {html} ({n_fig} figures)")
    if png is not None:
        info(state, f"celltool: report: {len(written) - 1} PNG figures in {png}")
    for note in report.notes:
        info(state, f"celltool: report: note: {note}")


def _check_png_directory(png: Path) -> None:
    """Refuse, before the work, a ``--png`` directory that cannot be created or written (the figures are
    written after every figure is drawn).

    Raises:
        UsageError: the directory, or the nearest existing folder above it, is not writable.
    """
    from celltool.errors import UsageError
    from celltool.fileio import check_output, display

    existing = png
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent
    try:
        check_output(existing / ".celltool-figure.png", force=True, what="figure")
    except UsageError:
        raise UsageError(
            f"--png {display(png)}: cannot write the figures there (directory {display(existing)} is not "
            "writable)"
        ) from None


def register(app: typer.Typer) -> None:
    """Add ``celltool report`` to the application."""
    app.command("report")(report_command)

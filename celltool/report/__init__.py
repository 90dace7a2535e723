"""Reports of result files: figures and tables of plans, planner studies and eliminations.

:func:`build_report` reads a result file (:mod:`celltool.report.source` finds its kind) and builds a
:class:`~celltool.report.model.Report` of sections with matplotlib figures (Agg, no pyplot) and tables;
:func:`celltool.report.document.write_report` writes it as one self-contained HTML page (figures embedded
as base64 PNG) and, optionally, every figure as a PNG file. ``celltool report`` is the command line; see
docs/report.md.

matplotlib is imported only by the figure builders, i.e. only when a report is made.
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
from datetime import UTC, datetime
from pathlib import Path

from celltool.errors import UsageError
from celltool.report.model import FigureItem, Report, Section, Table
from celltool.report.source import Source, as_dict, load_source

__all__ = ["FigureItem", "Report", "Section", "Table", "build_report", "load_source"]


def _machine_here() -> str:
    return (
        f"{platform.node() or '?'} ({platform.system()} {platform.release()}, {platform.machine()}, "
        f"{os.cpu_count() or '?'} CPUs, Python {platform.python_version()})"
    )


def provenance(source: Source, command: str | None = None) -> list[tuple[str, str]]:
    """(label, value) rows: what produced the result file, then what produced the report."""
    from celltool import __version__

    a = source.results.attrs
    request = as_dict(a.get("request"))
    machine = a.get("machine") or request.get("machine")
    rows = [
        ("result file", str(source.path)),
        ("kind", source.kind),
        ("command", str(a.get("command", "-"))),
        ("celltool version", str(a.get("celltool_version", "-"))),
        ("schema version", str(a.get("schema_version", "-"))),
        ("created", str(a.get("created", "-"))),
        ("machine", str(machine) if machine else "not recorded in the result file"),
        ("report command", command or shlex.join(["celltool", *sys.argv[1:]])),
        ("report made with", f"celltool {__version__}"),
        ("report created", datetime.now(UTC).isoformat(timespec="seconds")),
        ("report machine", _machine_here()),
    ]
    if source.results.incomplete:
        rows.append(("interrupted plans", ", ".join(source.results.incomplete)))
    return rows


def build_report(
    path: str | os.PathLike[str],
    *,
    plan: int | None = None,
    render: bool = True,
    command: str | None = None,
) -> Report:
    """The report of a result file.

    Args:
        path: a celltool result file (plan, metrics study or elimination).
        plan: index of a stored plan whose plan figures are added (plan files: the plan reported; default
            every plan of a plan file, none of a study, the best of an elimination).
        render: draw the MuJoCo scene pictures (offscreen; ``MUJOCO_GL=egl`` by default).
        command: the report's command line for the provenance (default ``sys.argv``).

    Raises:
        ResultFileError: not a readable celltool result file, an unknown schema version or kind.
        UsageError: ``plan`` out of range.
    """
    from celltool.report.inputs import InputResolver
    from celltool.report.plan import plan_section

    source = load_source(Path(path))
    rf = source.results
    n = len(rf.plans)
    if plan is not None and not 0 <= plan < n:
        raise UsageError(f"--plan {plan} is out of range: {source.path} holds {n} complete plan(s)")
    resolver = InputResolver(source)
    sections: list[Section] = []
    if source.kind == "metrics":
        from celltool.report.study import study_sections

        sections += study_sections(source)
        chosen = [] if plan is None else [plan]
        title = f"celltool study report: {source.path.name}"
    elif source.kind == "elimination":
        from celltool.report.elimination import elimination_sections

        sections += elimination_sections(source, resolver, render=render)
        chosen = [plan] if plan is not None else ([0] if n else [])
        title = f"celltool elimination report: {source.path.name}"
    elif source.kind == "optimization":
        from celltool.report.optimize import optimization_sections

        sections += optimization_sections(source, resolver, render=render)
        chosen = [plan] if plan is not None else ([0] if n else [])
        title = f"celltool optimization report: {source.path.name}"
    else:
        chosen = [plan] if plan is not None else list(range(n))
        title = f"celltool plan report: {source.path.name}"
        if not n:
            sec = Section(id="plans", title="plans")
            sec.notes.append(
                f"{source.path} holds no complete plan"
                + (f" ({len(rf.incomplete)} interrupted while written)" if rf.incomplete else "")
                + ": nothing to plot"
            )
            sections.append(sec)
    for i in chosen:
        inputs = resolver.plan_inputs(i)
        sections.append(plan_section(inputs, f"plan-{rf.plans[i].name}", render=render))
    return Report(
        title=title,
        kind=source.kind,
        source=str(source.path),
        provenance=provenance(source, command),
        plugins=[p for p in (rf.attrs.get("plugins") or []) if isinstance(p, dict)],
        sections=sections,
    )


def default_output(path: Path) -> Path:
    """Where ``celltool report FILE`` writes without ``-o``: ``FILE`` with the suffix ``.html``."""
    return Path(path).with_suffix(".html")

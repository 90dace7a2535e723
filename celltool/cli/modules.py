"""``celltool modules list|show``: the module library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from celltool.cli.common import echo_json

ModulesOpt = Annotated[
    Path | None,
    typer.Option(
        "--modules", help="Alternative library: a celltool module folder/JSON or a Timor modules.json."
    ),
]
EndlessOpt = Annotated[
    bool, typer.Option("--endless", help="Treat the revolute joints of a Timor library as endless.")
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON on stdout.")]


def modules_list(modules: ModulesOpt = None, endless: EndlessOpt = False, as_json: JsonOpt = False) -> None:
    """List the modules of the library: id, kind, motors, mass [kg], connectors and name."""
    from celltool.robot.modules import ModuleLibrary

    lib = ModuleLibrary.load(modules, endless=endless)
    rows = [m.summary() for m in lib]
    if as_json:
        echo_json(rows)
        return
    table = [("ID", "KIND", "MOTORS", "MASS", "IN", "OUT", "NAME")]
    table += [
        (r["id"], r["kind"], str(r["motors"]), f"{r['mass']:.3f}", r["in"], r["out"], r["name"]) for r in rows
    ]
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    for row in table:
        typer.echo("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())


def modules_show(
    module_id: Annotated[str, typer.Argument(help="The module id.")],
    modules: ModulesOpt = None,
    endless: EndlessOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Show one module: its summary and joint limits, or (with --json) its full source JSON."""
    from celltool.robot.modules import ModuleLibrary

    lib = ModuleLibrary.load(modules, endless=endless)
    m = lib[module_id]
    if as_json:
        echo_json({**m.summary(), "data": m.data})
        return
    for k, v in m.summary().items():
        typer.echo(f"{k:8s} {v}")
    for b in m.bodies:
        typer.echo(f"body     {b.id}: {b.mass:.3f} kg, {len(b.capsules)} collision capsules")
    for j in m.joints:
        typer.echo(
            f"joint    {j.id}: {j.type}, position [{j.lower:g}, {j.upper:g}] rad, velocity {j.velocity:g} rad/s, "
            f"acceleration {j.acceleration:g} rad/s^2, torque {j.torque:g} N m"
        )


def register(app: typer.Typer) -> None:
    """Add the ``modules`` command group to ``app``."""
    group = typer.Typer(help="The module library: list modules, show one.", no_args_is_help=True)
    group.command("list")(modules_list)
    group.command("show")(modules_show)
    app.add_typer(group, name="modules")

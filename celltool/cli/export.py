"""``celltool export``: a robot as URDF or MJCF."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from celltool.errors import UsageError


def export_command(
    output: Annotated[Path, typer.Option("-o", "--output", help="The file to write.")],
    fmt: Annotated[str, typer.Option("--format", help="urdf or mjcf.")] = "urdf",
    composition: Annotated[
        str | None,
        typer.Option("--composition", help="Module ids joined by '-' (default: the 6-axis default)."),
    ] = None,
    robot: Annotated[
        Path | None, typer.Option("--robot", help="A URDF robot loaded as a fixed design.")
    ] = None,
    modules: Annotated[
        Path | None,
        typer.Option("--modules", help="Alternative library (celltool folder/JSON or Timor modules.json)."),
    ] = None,
    endless: Annotated[bool, typer.Option("--endless", help="Treat revolute joints as endless.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output file.")] = False,
) -> None:
    """Write the robot of a composition (or URDF robot) as URDF or MJCF."""
    from celltool.fileio import check_output, write_text
    from celltool.robot import resolve_robot
    from celltool.robot.export import to_mjcf, to_urdf

    fmt = fmt.lower()
    if fmt not in ("urdf", "mjcf"):
        raise UsageError(f"unknown export format {fmt!r} (urdf or mjcf)")
    inputs = (robot, modules)
    check_output(output, force=force, inputs=inputs)
    r = resolve_robot(composition=composition, robot=robot, modules=modules, endless=endless)
    text = to_urdf(r) if fmt == "urdf" else to_mjcf(r, name=r.name)
    write_text(output, text, force=force, inputs=inputs)


def register(app: typer.Typer) -> None:
    """Add the ``export`` command to ``app``."""
    app.command("export")(export_command)

"""``celltool plugins``: list every registered planner, optimizer and scenario."""

from __future__ import annotations

from typing import Annotated

import typer

from celltool.cli.common import echo_json, get_pm, get_state


def plugins_command(
    ctx: typer.Context,
    as_json: Annotated[
        bool,
        typer.Option("--json", help="Print a JSON list of {kind, name, version, origin, plugin} on stdout."),
    ] = False,
) -> None:
    """List the registered planners, optimizers and scenarios with their versions and origins.

    The origin is "builtin" for celltool's own plugins and "<distribution> <version>" for plugins
    installed from other packages. Plugins that failed to load are reported on stderr, as warnings
    naming them.
    """
    state = get_state(ctx)
    pm = get_pm(state)
    components = pm.components()
    if as_json:
        echo_json([c.as_dict() for c in components])
    else:
        rows = [("KIND", "NAME", "VERSION", "ORIGIN", "PLUGIN")]
        rows += [(c.kind, c.name, c.version, c.origin, c.plugin) for c in components]
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        for row in rows:
            typer.echo("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
        if not components:
            typer.echo("(no components registered)")


def register(app: typer.Typer) -> None:
    """Add the ``plugins`` command to ``app``."""
    app.command("plugins")(plugins_command)

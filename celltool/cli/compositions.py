"""``celltool compositions count|sample``: the design space of compositions."""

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
MaxModulesOpt = Annotated[
    int, typer.Option("--max-modules", help="At most this many modules, base and tool included.")
]
MaxMotorsOpt = Annotated[
    int, typer.Option("--max-motors", help="At most this many motors (actuated joints).")
]
MinMotorsOpt = Annotated[int, typer.Option("--min-motors", help="At least this many motors.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON on stdout.")]


def _space(modules: Path | None, endless: bool, max_modules: int, max_motors: int, min_motors: int):
    from celltool.robot.modules import ModuleLibrary
    from celltool.robot.space import DesignSpace

    lib = ModuleLibrary.load(modules, endless=endless)
    return DesignSpace(lib, max_modules=max_modules, max_motors=max_motors, min_motors=min_motors)


def compositions_count(
    modules: ModulesOpt = None,
    endless: EndlessOpt = False,
    max_modules: MaxModulesOpt = 10,
    max_motors: MaxMotorsOpt = 6,
    min_motors: MinMotorsOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """Print the exact number of valid compositions (computed, not enumerated)."""
    space = _space(modules, endless, max_modules, max_motors, min_motors)
    n = space.count()
    if as_json:
        echo_json(
            {"count": n, "max_modules": max_modules, "max_motors": max_motors, "min_motors": min_motors}
        )
    else:
        typer.echo(str(n))


def compositions_sample(
    n: Annotated[int, typer.Option("--n", help="How many compositions (distinct, uniform).")] = 10,
    seed: Annotated[int, typer.Option("--seed", help="Random seed: the same seed gives the same list.")] = 0,
    modules: ModulesOpt = None,
    endless: EndlessOpt = False,
    max_modules: MaxModulesOpt = 10,
    max_motors: MaxMotorsOpt = 6,
    min_motors: MinMotorsOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """Print N compositions drawn uniformly without replacement (one per line, or a JSON list)."""
    from celltool.hashing import derive_rng

    space = _space(modules, endless, max_modules, max_motors, min_motors)
    rng = derive_rng(seed, "compositions-sample")
    texts = [c.text for c in space.sample(n, rng)]
    if as_json:
        echo_json(texts)
    else:
        for t in texts:
            typer.echo(t)


def register(app: typer.Typer) -> None:
    """Add the ``compositions`` command group to ``app``."""
    group = typer.Typer(help="The design space: count compositions, sample some.", no_args_is_help=True)
    group.command("count")(compositions_count)
    group.command("sample")(compositions_sample)
    app.add_typer(group, name="compositions")

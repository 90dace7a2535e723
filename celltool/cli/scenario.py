"""``celltool scenario``: generate, inspect and draw palletization scenes, and build scene populations.

Every command that takes a scene accepts a scene file or ``SCENARIO:KIND`` (e.g. ``palletization:complex``)
with ``--seed``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from celltool.cli.common import echo_json, get_pm, get_state, info
from celltool.errors import UsageError

SceneArg = Annotated[
    str, typer.Argument(help="A scene file, or SCENARIO:KIND (e.g. palletization:complex) with --seed.")
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Seed of a generated scene (SCENARIO:KIND).")]
BoxesOpt = Annotated[
    int | None, typer.Option("--boxes", help="Number of boxes of a generated scene (1-4; default: drawn).")
]


ForceOpt = Annotated[bool, typer.Option("--force", help="Replace an existing output file.")]


def generate_command(
    ctx: typer.Context,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed: the same seed gives the same scene file, byte for byte.")
    ],
    kind: Annotated[
        str, typer.Option("--kind", help="simple (no obstacles) or complex (pillars and walls).")
    ] = "simple",
    boxes: BoxesOpt = None,
    scenario: Annotated[str, typer.Option("--scenario", help="The scenario plugin.")] = "palletization",
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Scene file to write (default: print the JSON on stdout)."),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """Generate a random scene and write it as a scene file."""
    from celltool.fileio import check_output, write_text
    from celltool.scenarios import resolve_scene

    state = get_state(ctx)
    if output is not None:
        check_output(output, force=force, what="scene file")
    scene = resolve_scene(f"{scenario}:{kind}", seed=seed, boxes=boxes, pm=get_pm(state))
    if output is None:
        sys.stdout.write(scene.to_json())
        return
    write_text(output, scene.to_json(), force=force, what="scene file")
    info(
        state,
        f"wrote {output} ({scene.kind}, {len(scene.boxes)} boxes, {scene.n_poses} task poses, key {scene.key})",
    )


def show_command(
    ctx: typer.Context,
    scene_spec: SceneArg,
    seed: SeedOpt = None,
    boxes: BoxesOpt = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the scene's JSON (and its key) instead.")
    ] = False,
) -> None:
    """Print a readable summary of a scene: obstacles, boxes, task poses, segments and any problems."""
    from celltool.scenarios import resolve_scene

    state = get_state(ctx)
    scene = resolve_scene(scene_spec, seed=seed, boxes=boxes, pm=get_pm(state))
    if as_json:
        echo_json({"key": scene.key, "problems": scene.check(), "scene": scene.to_dict()})
    else:
        typer.echo(scene.summary())


def _parse_q(text: str | None) -> Any:
    if text is None:
        return None
    import numpy as np

    try:
        return np.array([float(v) for v in text.replace(",", " ").split()], dtype=float)
    except ValueError:
        raise UsageError(f"--q must be joint angles in rad separated by commas, not {text!r}") from None


def render_command(
    ctx: typer.Context,
    scene_spec: SceneArg,
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG file to write.")],
    seed: SeedOpt = None,
    boxes: BoxesOpt = None,
    composition: Annotated[
        str | None,
        typer.Option("--composition", help="Draw the robot of this composition (module ids joined by '-')."),
    ] = None,
    robot: Annotated[Path | None, typer.Option("--robot", help="Draw this URDF robot.")] = None,
    modules: Annotated[
        Path | None, typer.Option("--modules", help="Alternative module library for --composition.")
    ] = None,
    q: Annotated[
        str | None, typer.Option("--q", help="Robot joint angles [rad], comma-separated (default: zeros).")
    ] = None,
    width: Annotated[int, typer.Option("--width", help="Picture width [pixels].")] = 640,
    height: Annotated[int, typer.Option("--height", help="Picture height [pixels].")] = 480,
    azimuth: Annotated[
        float | None, typer.Option("--azimuth", help="Direction of view [deg] (default: automatic).")
    ] = None,
    elevation: Annotated[
        float, typer.Option("--elevation", help="Camera elevation [deg], negative looks down.")
    ] = -35.0,
    frames: Annotated[bool, typer.Option("--frames/--no-frames", help="Draw the task frames.")] = True,
    force: ForceOpt = False,
) -> None:
    """Draw the cell offscreen (MuJoCo) as a PNG picture, with the robot when a composition is given."""
    from celltool.fileio import atomic_output, check_output
    from celltool.render import auto_camera, render_scene, save_png
    from celltool.scenarios import resolve_scene

    state = get_state(ctx)
    inputs = (scene_spec, robot, modules)
    check_output(output, force=force, what="picture", inputs=inputs)
    if width < 16 or height < 16 or width > 8192 or height > 8192:
        raise UsageError("--width and --height must be 16 to 8192 pixels")
    scene = resolve_scene(scene_spec, seed=seed, boxes=boxes, pm=get_pm(state))
    model = None
    if composition is not None or robot is not None:
        from celltool.robot import resolve_robot

        model = resolve_robot(composition=composition, robot=robot, modules=modules)
    elif modules is not None:
        raise UsageError("--modules needs a --composition of its module ids")
    camera = auto_camera(scene, azimuth=azimuth, elevation=elevation)
    img = render_scene(
        scene, model, _parse_q(q), width=width, height=height, camera=camera, show_frames=frames
    )
    with atomic_output(output, force=force, what="picture", inputs=inputs) as tmp:
        save_png(img, tmp)
    info(state, f"wrote {output} ({width}x{height})")


def population_command(
    ctx: typer.Context,
    seed: Annotated[
        int, typer.Option("--seed", help="Population seed: each scene gets its own seed derived from it.")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Population file to write (JSON).")],
    environments: Annotated[
        int,
        typer.Option(
            "--environments", "-n", help="Number of scenes: the first half simple, the rest complex."
        ),
    ] = 40,
    boxes: BoxesOpt = None,
    scenario: Annotated[str, typer.Option("--scenario", help="The scenario plugin.")] = "palletization",
    force: ForceOpt = False,
) -> None:
    """Generate a population of scenes, half simple and half complex (as in the paper's study)."""
    from celltool.fileio import check_output, write_text
    from celltool.scenarios import build_population

    state = get_state(ctx)
    check_output(output, force=force, what="population file")
    population = build_population(environments, seed, boxes=boxes, scenario=scenario, pm=get_pm(state))
    write_text(
        output, json.dumps(population, indent=1, sort_keys=True) + "\n", force=force, what="population file"
    )
    kinds = [e["kind"] for e in population["scenes"]]
    info(
        state,
        f"wrote {output}: {len(kinds)} scenes ({kinds.count('simple')} simple, {kinds.count('complex')} complex)",
    )


def register(app: typer.Typer) -> None:
    """Add the ``scenario`` command group to ``app``."""
    group = typer.Typer(
        name="scenario",
        help="Generate, inspect and draw palletization scenes; build scene populations.",
        no_args_is_help=True,
    )
    group.command("generate")(generate_command)
    group.command("show")(show_command)
    group.command("render")(render_command)
    group.command("population")(population_command)
    app.add_typer(group, name="scenario")

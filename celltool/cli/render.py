"""``celltool render``: the motion of a result file as an animated GIF (offscreen MuJoCo).

The robot is rebuilt from the robot description stored in the file (the modules of a composition, or the
URDF text), the scene from the stored scene; the carried box is drawn at the TCP on the segments that
carry it. Set ``MUJOCO_GL=egl`` (or ``osmesa``) on a machine without a display.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from celltool.cli.common import get_state, info
from celltool.errors import ResultFileError, UsageError

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np


def robot_from_description(description: dict[str, Any]) -> Any:
    """Rebuild a :class:`celltool.robot.model.RobotModel` from its stored description.

    Args:
        description: ``RobotModel.description``: ``{"kind": "composition", "composition", "modules"}`` or
            ``{"kind": "urdf", "urdf", "tcp_frame", "endless", "acceleration"}``.

    Raises:
        ResultFileError: the description is incomplete or cannot be built.
    """
    from celltool.errors import CelltoolError
    from celltool.robot import build_robot, load_urdf_robot
    from celltool.robot.composition import Composition
    from celltool.robot.modules import ModuleLibrary

    kind = description.get("kind")
    try:
        with tempfile.TemporaryDirectory(prefix="celltool-render-") as tmp:
            if kind == "composition":
                modules = description.get("modules")
                text = description.get("composition")
                if not isinstance(modules, dict) or not isinstance(text, str):
                    raise ResultFileError("the stored robot description lacks its composition or modules")
                lib_file = Path(tmp) / "modules.json"
                lib_file.write_text(json.dumps({"modules": list(modules.values())}), encoding="utf-8")
                library = ModuleLibrary.load(lib_file)
                robot = build_robot(Composition.parse(text, library), library)
            elif kind == "urdf":
                urdf = description.get("urdf")
                if not isinstance(urdf, str):
                    raise ResultFileError("the stored robot description lacks its URDF text")
                path = Path(tmp) / "robot.urdf"
                path.write_text(urdf, encoding="utf-8")
                robot = load_urdf_robot(
                    path,
                    endless=bool(description.get("endless", False)),
                    tcp_frame=description.get("tcp_frame"),
                    acceleration=description.get("acceleration"),
                )
            else:
                raise ResultFileError(f"unknown stored robot kind {kind!r}")
    except ResultFileError:
        raise
    except CelltoolError as exc:
        raise ResultFileError(f"cannot rebuild the stored robot: {exc.message}") from None
    return robot


def carried_per_sample(scene: Any, n_samples: int, segment_start: np.ndarray) -> list[int | None]:
    """The box carried at each trajectory sample (None when the gripper is empty).

    Args:
        scene: the :class:`celltool.scene.Scene`.
        n_samples: number of samples.
        segment_start: (n_seg,) index of the first sample of every segment.
    """
    import numpy as np

    idx = np.arange(n_samples)
    seg = np.clip(np.searchsorted(np.asarray(segment_start), idx, side="right") - 1, 0, scene.n_segments - 1)
    return [scene.carried_box(int(k)) for k in seg]


def render_command(
    ctx: typer.Context,
    path: Path = typer.Argument(..., help="A result file written by 'celltool plan --out'."),
    out: Path = typer.Option(..., "--out", "-o", help="The GIF file to write."),
    plan: int | None = typer.Option(None, "--plan", help="Index of the plan in the file (default 0)."),
    rank: int | None = typer.Option(
        None,
        "--rank",
        help="Elimination and optimization files: the motion of the K-th best composition (1 = the best).",
    ),
    fps: float = typer.Option(20.0, "--fps", help="Frames per second."),
    width: int = typer.Option(480, "--width", help="Picture width [pixels]."),
    height: int = typer.Option(360, "--height", help="Picture height [pixels]."),
    force: bool = typer.Option(False, "--force", help="Replace an existing output file."),
) -> None:
    """Render the motion of a result file as an animated GIF."""
    from celltool.fileio import atomic_output, check_output, display
    from celltool.render import render_motion, save_gif
    from celltool.results import read_results
    from celltool.scene import Scene

    state = get_state(ctx)
    check_output(out, force=force, what="animation", inputs=(path,))
    if out.suffix.lower() != ".gif":
        raise UsageError(
            f"render writes an animated GIF: name the output *.gif, not {display(out)} "
            "(a still picture of the cell: 'celltool scenario render SCENE --composition C --q Q -o x.png')"
        )
    if not (math.isfinite(fps) and 0 < fps <= 100) or not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise UsageError("--fps must be in (0, 100] and --width/--height 16 to 4096 pixels")
    from celltool.elimination.summary import is_elimination_file, plan_robot
    from celltool.optimize import is_search_file, search_plan_robot

    rf = read_results(path)
    search = is_search_file(path)
    elimination = is_elimination_file(path) or search
    if rank is not None:
        if not elimination:
            raise UsageError(
                f"--rank applies to elimination and optimization result files; {path} is not one (use --plan)"
            )
        if plan is not None:
            raise UsageError(
                f"--rank {rank} and --plan {plan} both choose the plan: give one of them "
                f"(--rank K is the plan of the K-th best composition, --plan K-1)"
            )
        if not 1 <= rank <= len(rf.plans):
            raise UsageError(f"--rank {rank} is out of range: {path} holds {len(rf.plans)} top plan(s)")
        plan = rank - 1
    plan = 0 if plan is None else plan
    if not rf.plans:
        raise ResultFileError(f"{path} holds no complete plan")
    if not 0 <= plan < len(rf.plans):
        raise UsageError(f"--plan {plan} is out of range: {path} holds {len(rf.plans)} plan(s)")
    record = rf.plans[plan]
    t, q, segment_start = record.t, record.q, record.segment_start
    if not record.has_trajectory or t is None or q is None or segment_start is None:
        raise ResultFileError(f"plan {record.name} of {path} has no trajectory (status: {record.status})")
    if "scene" not in rf.inputs or ("robot" not in rf.inputs and not elimination):
        raise ResultFileError(f"{path} lacks the stored scene or robot")
    try:
        scene = Scene.from_dict(rf.inputs["scene"], source=str(path))
    except Exception as exc:  # a SceneError or a malformed dict
        raise ResultFileError(f"the stored scene of {path} is invalid: {exc}") from None
    if search:
        robot = search_plan_robot(path, record)
    else:
        robot = plan_robot(path, record) if elimination else robot_from_description(rf.inputs["robot"])
    if robot.nq != q.shape[1]:
        raise ResultFileError(f"the stored robot has {robot.nq} joints, the trajectory {q.shape[1]}")
    carried = carried_per_sample(scene, len(t), segment_start)
    frames = render_motion(scene, robot, t, q, carried, fps=fps, width=width, height=height)
    with atomic_output(out, force=force, what="animation", inputs=(path,)) as tmp:
        save_gif(frames, tmp, fps=fps)
    info(state, f"wrote {out} ({len(frames)} frames, {t[-1]:.2f} s of motion)")


def register(app: typer.Typer) -> None:
    """Add ``celltool render`` to the application."""
    app.command("render")(render_command)

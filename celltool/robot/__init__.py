"""Modular robots: module library, compositions, design space, robot models, export and import.

``resolve_robot`` is what every command calls to get the robot it plans for.
"""

from __future__ import annotations

from pathlib import Path

from celltool.errors import UsageError
from celltool.robot.composition import DEFAULT_MAX_MODULES, DEFAULT_MAX_MOTORS, Composition
from celltool.robot.model import MODEL_VERSION, RobotModel, chain_from_modules
from celltool.robot.modules import Module, ModuleLibrary
from celltool.robot.space import DesignSpace
from celltool.robot.urdf import load_urdf_robot

#: the default 6-axis arm: yaw, shoulder pitch, 0.45 m upper arm, elbow pitch, 0.45 m reducing forearm,
#: roll-pitch-roll wrist, vacuum gripper
DEFAULT_COMPOSITION = "base-ml-mla-l45-mma-r45-ms-msa-ms-vac"
#: the default 5-axis palletizer: yaw, three pitches (shoulder, elbow, wrist), tool roll
DEFAULT_COMPOSITION_5AXIS = "base-ml-mla-l45-mma-r45-s15-msa-ms-vac"


def build_robot(composition: Composition | str, library: ModuleLibrary | None = None) -> RobotModel:
    """Build the robot model of a composition.

    Args:
        composition: a :class:`Composition` or its text (module ids joined by ``-``).
        library: the module library (default: the shipped one; ignored for a Composition object).

    Raises:
        CompositionError: invalid composition text.
    """
    if isinstance(composition, str):
        library = library if library is not None else ModuleLibrary.load()
        composition = Composition.parse(composition, library)
    mods = composition.modules
    seen: dict[str, Module] = {}
    for m in mods:
        seen.setdefault(m.id, m)
    description = {
        "model_version": MODEL_VERSION,
        "kind": "composition",
        "composition": composition.text,
        "modules": {mid: m.data for mid, m in seen.items()},
    }
    # a library read from files can be re-read in another process; an in-memory one cannot
    src = composition.library.source
    rebuild = (
        (_rebuild_composition, (composition.text, src, bool(composition.library.endless))) if src else None
    )
    return RobotModel(chain_from_modules(mods, composition.text), description, rebuild)


def resolve_robot(
    composition: str | None = None,
    robot: str | Path | None = None,
    modules: str | Path | None = None,
    endless: bool = False,
) -> RobotModel:
    """The robot a command plans for.

    Args:
        composition: composition text, or None.
        robot: a URDF file loaded as a fixed design, or None.
        modules: an alternative module library (a celltool library folder or JSON file, or a Timor
            ``modules.json``, detected by content), or None for the shipped library.
        endless: treat the revolute joints of a Timor library or URDF robot as endless.

    With nothing given, builds :data:`DEFAULT_COMPOSITION` from the shipped library.

    Raises:
        UsageError: both a composition and a robot file were given, or a library without composition.
        CompositionError, ModuleLibraryError, RobotFileError: bad input, named in the message.
    """
    if robot is not None:
        if composition is not None or modules is not None:
            raise UsageError("give either --robot or --composition/--modules, not both")
        return load_urdf_robot(robot, endless=endless)
    if composition is None:
        if modules is not None:
            raise UsageError("an alternative module library needs a --composition of its module ids")
        composition = DEFAULT_COMPOSITION
    library = ModuleLibrary.load(modules, endless=endless)
    return build_robot(Composition.parse(composition, library), library)


def _rebuild_composition(text: str, source: str, endless: bool) -> RobotModel:
    """Rebuild a composition's robot in another process (pickling; see :meth:`RobotModel.__reduce__`)."""
    library = ModuleLibrary.load(source, endless=bool(endless))
    return build_robot(Composition.parse(str(text), library), library)


__all__ = [
    "DEFAULT_COMPOSITION",
    "DEFAULT_COMPOSITION_5AXIS",
    "DEFAULT_MAX_MODULES",
    "DEFAULT_MAX_MOTORS",
    "Composition",
    "DesignSpace",
    "Module",
    "ModuleLibrary",
    "RobotModel",
    "build_robot",
    "load_urdf_robot",
    "resolve_robot",
]

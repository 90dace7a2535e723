"""The robot and scene of a stored plan, rebuilt from what the result file holds.

- plan files: ``/inputs/robot`` (the robot description) and ``/inputs/scene``;
- study files (``celltool metrics``): the plan's ``stats["study"]`` names the composition; the scene is
  regenerated from the request (``--environments N --seed S``: the same population, matched by the scene's
  content key) or read from the population file when it still exists;
- elimination files: the plan's ``stats["elimination"]["composition"]`` with the design space's module
  library (``/inputs/space``), and ``/inputs/scene``.

Whatever cannot be rebuilt is left None with a note saying why; nothing here raises for it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from celltool.errors import CelltoolError
from celltool.report.plan import PlanInputs
from celltool.report.source import Source, as_dict


def _scene_from_dict(d: Any, source: str) -> tuple[Any, str | None]:
    from celltool.scene import Scene

    try:
        return Scene.from_dict(d, source=source), None
    except Exception as exc:  # a SceneError or a malformed dict
        return None, f"the stored scene is invalid ({exc})"


class InputResolver:
    """Rebuilds robots and scenes for the plans of one file (each robot and population built once)."""

    def __init__(self, source: Source) -> None:
        self.source = source
        self._robots: dict[tuple[str, str | None], tuple[Any, str | None]] = {}
        self._population: dict[str, Any] | None = None
        self._population_note: str | None = None

    # ---------------------------------------------------------------- robots
    def stored_robot(self) -> tuple[Any, str | None]:
        desc = self.source.results.inputs.get("robot")
        if not isinstance(desc, dict):
            return None, "the file holds no robot description (/inputs/robot)"
        key = ("<stored>", None)
        if key not in self._robots:
            from celltool.cli.render import robot_from_description

            try:
                self._robots[key] = (robot_from_description(desc), None)
            except CelltoolError as exc:
                self._robots[key] = (None, exc.message)
        return self._robots[key]

    def composition_robot(self, composition: str, modules: str | None) -> tuple[Any, str | None]:
        key = (composition, modules)
        if key not in self._robots:
            from celltool.robot import resolve_robot

            try:
                self._robots[key] = (resolve_robot(composition=composition, modules=modules), None)
            except CelltoolError as exc:
                self._robots[key] = (None, f"cannot rebuild the robot {composition!r}: {exc.message}")
        return self._robots[key]

    # ---------------------------------------------------------------- scenes
    def stored_scene(self) -> tuple[Any, str | None]:
        d = self.source.results.inputs.get("scene")
        if d is None:
            return None, "the file holds no scene (/inputs/scene)"
        return _scene_from_dict(d, str(self.source.path))

    def study_scene(self, scene_key: str | None) -> tuple[Any, str | None]:
        if scene_key is None:
            return None, "the plan does not name its scene"
        if self._population is None:
            self._population = self._build_population()
        scene = self._population.get(scene_key)
        if scene is None:
            return None, self._population_note or "the study's scene could not be regenerated"
        return scene, None

    def _build_population(self) -> dict[str, Any]:
        request = self.source.results.attrs.get("request") or {}
        scenes: list[Any] = []
        try:
            if request.get("environments") is not None:
                from celltool.scenarios import build_population
                from celltool.scene import Scene

                data = build_population(
                    int(request["environments"]),
                    int(request.get("seed", 0)),
                    boxes=request.get("boxes"),
                    scenario=request.get("scenario") or "palletization",
                )
                scenes = [Scene.from_dict(e["scene"], source=f"scene {e['index']}") for e in data["scenes"]]
            elif request.get("population") is not None:
                from celltool.scenarios import load_population

                path = Path(str(request["population"]))
                if not path.is_file():
                    self._population_note = f"the study's population file {path} no longer exists"
                    return {}
                scenes = load_population(path)
            else:
                self._population_note = "the study's request does not say how its scenes were made"
        except CelltoolError as exc:
            self._population_note = f"the study's scenes cannot be regenerated: {exc.message}"
        except (KeyError, TypeError, ValueError) as exc:
            self._population_note = f"the study's request is malformed: {exc}"
        out = {s.key: s for s in scenes}
        if scenes and self._population_note is None:
            self._population_note = "no regenerated scene matches the plan's scene key"
        return out

    # ---------------------------------------------------------------- plans
    def plan_inputs(self, index: int) -> PlanInputs:
        """The record ``index`` of the file with its robot and scene."""
        rf = self.source.results
        record = rf.plans[index]
        notes: list[str] = []
        kind = self.source.kind
        if kind == "metrics":
            study = as_dict(record.stats.get("study"))
            label = (
                f"plan {record.name}: {record.planner}, sample {study.get('sample', '?')}"
                f" repeat {study.get('repeat', '?')}"
            )
            request = rf.attrs.get("request") or {}
            comp = study.get("composition")
            if isinstance(comp, str):
                robot, why = self.composition_robot(comp, request.get("modules"))
            else:
                robot, why = None, "the plan does not name its composition"
            scene, why_scene = self.study_scene(study.get("scene_key"))
        elif kind in ("elimination", "optimization"):
            meta = as_dict(record.stats.get(kind))
            comp = meta.get("composition")
            label = f"top {meta.get('top_rank', index + 1)}: {comp or record.name}"
            space = self.source.elimination.space if self.source.elimination else None
            if kind == "optimization":
                space = as_dict(self.source.results.inputs.get("space"))
            library = space.get("library") if isinstance(space, dict) else None
            if isinstance(comp, str):
                robot, why = self.composition_robot(comp, library)
            else:
                robot, why = None, "the plan does not name its composition"
            scene, why_scene = self.stored_scene()
        else:
            label = f"plan {record.name}"
            robot, why = self.stored_robot()
            scene, why_scene = self.stored_scene()
        if why:
            notes.append(f"robot: {why}")
        if why_scene:
            notes.append(f"scene: {why_scene}")
        return PlanInputs(record=record, label=label, robot=robot, scene=scene, notes=notes)

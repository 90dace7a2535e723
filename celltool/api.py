"""The contracts between the celltool host and its plugins.

A registered component is a class with a ``name`` (kebab-case), a ``version`` (bumped whenever its
outputs change: it is part of every cache key) and an ``Options`` model (pydantic, unknown keys are
errors). Planners, optimizers and scenarios are registered through the hooks in
:mod:`celltool.hookspecs`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from celltool.errors import OptionsError

if TYPE_CHECKING:  # pragma: no cover
    from celltool.robot.model import RobotModel
    from celltool.scene import Scene


class Options(BaseModel):
    """Base of every component's options: frozen, and unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def parse_options(cls: type[Options], values: Mapping[str, Any] | None, *, component: str = "") -> Options:
    """Validate ``values`` into ``cls``; any problem becomes one :class:`OptionsError` line."""
    try:
        return cls.model_validate(dict(values or {}))
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first.get("loc", ())) or "?"
        where = f" for {component}" if component else ""
        if first.get("type") == "extra_forbidden":
            known = ", ".join(sorted(cls.model_fields)) or "none"
            raise OptionsError(f"unknown option {loc!r}{where} (known: {known})") from None
        raise OptionsError(f"bad option {loc!r}{where}: {first.get('msg', 'invalid')}") from None


class Status(StrEnum):
    """Outcome of a motion-level plan."""

    OK = "ok"  #: a valid motion through every task pose was found
    NO_SOLUTION = "no solution"  #: no motion was found (an unreachable pose, or no valid connection)


@dataclass(frozen=True)
class MotionProblem:
    """One motion-level problem: a robot design ``x`` and the fixed parameters ``theta`` (the scene)."""

    robot: RobotModel
    scene: Scene


@dataclass
class MotionResult:
    """What a planner returns.

    Attributes:
        status: OK, or NO_SOLUTION (then ``cost`` is inf).
        cost: total motion duration g [s]: the sum of the segment durations; inf when no motion.
        segments: duration of each segment between consecutive task poses [s] (n_p - 1 values when OK).
        waypoints: (n_p, nq) joint values at the task poses [rad], unwrapped (the end of one segment is
            the start of the next), or None.
        trajectory: the timed motion, or None (see :class:`celltool.motion.trajectory.Trajectory`).
        stats: planner figures: ``visited_nodes``, ``evaluated_edges``, ``vpsto_runs``, ... (JSON-able).
        message: a human-readable reason when no motion was found.
    """

    status: Status
    cost: float
    segments: list[float] = field(default_factory=list)
    waypoints: np.ndarray | None = None
    trajectory: Any = None
    stats: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    @classmethod
    def no_solution(cls, message: str, **stats: Any) -> MotionResult:
        return cls(status=Status.NO_SOLUTION, cost=math.inf, message=message, stats=dict(stats))

    @property
    def ok(self) -> bool:
        return self.status is Status.OK


@runtime_checkable
class Planner(Protocol):
    """A motion-level planner: g(x, theta).

    ``plan`` never raises for "no motion": it returns ``MotionResult.no_solution(...)``.
    ``context`` is a :class:`celltool.planning.context.PlanContext` (cached IK sets and edge evaluations,
    batched checkers per segment, progress events).
    """

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]

    def plan(
        self, problem: MotionProblem, options: Any, *, rng: np.random.Generator, context: Any
    ) -> MotionResult: ...


@runtime_checkable
class Scenario(Protocol):
    """A generator of fixed parameters theta: ``generate`` is pure and deterministic in (options, seed)."""

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]

    def generate(self, options: Any, seed: int) -> Scene: ...


@runtime_checkable
class Optimizer(Protocol):
    """A high-level optimizer over a design space of compositions."""

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]

    def optimize(
        self,
        space: Any,
        scene: Any,
        evaluate: Any,
        options: Any,
        *,
        executor: Any,
        rng: np.random.Generator,
        context: Any,
    ) -> Any: ...


COMPONENT_KINDS = ("planner", "optimizer", "scenario")


def check_component(kind: str, component: Any) -> None:
    """Raise TypeError unless ``component`` (a class) fulfils the contract of ``kind``."""
    method = {"planner": "plan", "optimizer": "optimize", "scenario": "generate"}[kind]
    name = getattr(component, "name", None)
    if not isinstance(name, str) or not name or name != name.lower() or " " in name:
        raise TypeError(f"{kind} {component!r} needs a kebab-case string 'name'")
    if not isinstance(getattr(component, "version", None), str):
        raise TypeError(f"{kind} {name!r} needs a string 'version'")
    opts = getattr(component, "Options", None)
    if not (isinstance(opts, type) and issubclass(opts, BaseModel)):
        raise TypeError(f"{kind} {name!r} needs an 'Options' pydantic model (subclass celltool.Options)")
    if not callable(getattr(component, method, None)):
        raise TypeError(f"{kind} {name!r} needs a '{method}' method")

"""The contracts between the celltool host and its plugins.

A registered component is a class with a ``name`` (kebab-case), a ``version`` (bumped whenever its
outputs change: it is part of every cache key) and an ``Options`` model (pydantic, unknown keys are
errors). Planners, optimizers and scenarios are registered through the hooks in
:mod:`celltool.hookspecs`; the kinds are the table :data:`celltool.components.KINDS`.

Randomness (the one rule): a planner draws every random number from its plan context. The context's
``seed`` is the plan seed (``celltool plan --seed``); the context derives one generator per job from
it and the job's content (IK sets, edge evaluations), and ``context.rng(label, ...)`` gives a
planner's own stochastic parts theirs. There is no other generator: the same problem, options and
seed give the same plan, whatever the evaluation order, worker count or cache state.

pydantic is imported here because :class:`Options` is a pydantic model; ``import celltool`` alone does
not import this module (its names are loaded on first use).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, ValidationError

from celltool.components import COMPONENT_KINDS, check_component
from celltool.errors import OptionsError

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    import numpy as np

    from celltool.elimination.criteria import Candidate, Setup, Verdict
    from celltool.evaluate import EvalJob, Outcome
    from celltool.motion.trajectory import Trajectory
    from celltool.optimize import OptimizationResult, OptimizerContext
    from celltool.parallel.base import Executor
    from celltool.planning.context import PlanContext
    from celltool.robot.model import RobotModel
    from celltool.robot.space import DesignSpace
    from celltool.scene import Scene


class Options(BaseModel):
    """Base of every component's options: frozen, unknown keys are errors, and a float option must be
    finite (NaN and infinities are refused) unless its field opts in with ``Field(allow_inf_nan=True)``;
    give ranges with ``Field(gt=..., ge=..., le=...)``."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


#: The type of a component's options in the protocols below (any :class:`Options` subclass).
ComponentOptions = Options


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
        trajectory: the timed motion (a :class:`celltool.Trajectory`), or None.
        stats: planner figures: ``visited_nodes``, ``evaluated_edges``, ``vpsto_runs``, ... (JSON-able).
        message: a human-readable reason when no motion was found.
    """

    status: Status
    cost: float
    segments: list[float] = field(default_factory=list)
    waypoints: np.ndarray | None = None
    trajectory: Trajectory | None = None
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

    ``plan(problem, options, *, context)``:

    - ``problem``: the robot and the scene (also ``context.problem``);
    - ``options``: an instance of the planner's ``Options`` (the host validates them first);
    - ``context``: the :class:`celltool.PlanContext` the host built for this plan: the plan seed, the
      cache, the plugin manager, cached IK sets (``context.ik(i)``), batched checkers per segment,
      cached edge evaluations and the random generators (see the module docstring: randomness comes
      from the context only).

    ``plan`` never raises for "no motion": it returns ``MotionResult.no_solution(...)`` (or
    ``context.no_solution(...)``). Bad arguments are ``ValueError``/``TypeError``; anything a plan
    raises is reported as a failure of the planner's plugin.

    A planner that computes in other processes (``ompl10``'s AIT* worker) reports their CPU time in
    ``stats["child_cpu_s"]`` [s]; the hosts add it to the plan's CPU time (studies, eliminations,
    optimizations), which otherwise counts the planning process only.
    """

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]

    def plan(
        self, problem: MotionProblem, options: ComponentOptions, *, context: PlanContext
    ) -> MotionResult: ...


@runtime_checkable
class Scenario(Protocol):
    """A generator of fixed parameters theta: ``generate`` is pure and deterministic in (options, seed)."""

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]

    def generate(self, options: ComponentOptions, seed: int) -> Scene: ...


@runtime_checkable
class Criterion(Protocol):
    """An elimination criterion (see :mod:`celltool.elimination.criteria`).

    Constructed once per worker process with its validated options and the run's ``Setup``; ``check``
    answers one ``Verdict`` (pass/fail and a one-line reason) per ``Candidate`` of a block, and may leave
    results in ``Candidate.data`` for later criteria. ``cost`` documents what it costs per composition;
    ``needs_model`` is False when it works from module data alone (it then sees whole blocks).
    """

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]
    cost: ClassVar[str]
    needs_model: ClassVar[bool]

    def __init__(self, options: ComponentOptions, setup: Setup) -> None: ...

    def check(self, candidates: Sequence[Candidate]) -> list[Verdict]: ...


@runtime_checkable
class Optimizer(Protocol):
    """A high-level optimizer over a design space of compositions (see :mod:`celltool.optimize`).

    ``optimize`` gets the design space, the scene, the evaluation service (one ``EvalJob`` -> one
    ``Outcome``, never raising for a design that fails), its validated options, an executor, a generator
    derived from the user's seed and the run's :class:`celltool.optimize.OptimizerContext`, and returns an
    :class:`celltool.optimize.OptimizationResult`.
    """

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[Options]]

    def optimize(
        self,
        space: DesignSpace,
        scene: Scene,
        evaluate: Callable[[EvalJob], Outcome],
        options: ComponentOptions,
        *,
        executor: Executor,
        rng: np.random.Generator,
        context: OptimizerContext,
    ) -> OptimizationResult: ...


__all__ = [
    "COMPONENT_KINDS",
    "ComponentOptions",
    "Criterion",
    "MotionProblem",
    "MotionResult",
    "Optimizer",
    "Options",
    "Planner",
    "Scenario",
    "Status",
    "check_component",
    "parse_options",
]

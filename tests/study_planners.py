"""Cheap planner plugins for study tests (``CELLTOOL_LOAD_PLUGINS=study_planners``), where the planner
itself is not the point.

- ``toy``: no motion planning at all. Each segment takes ``scale * (1 + noise * u)`` seconds with ``u``
  drawn from the plan context's generator, so a plan depends on its plan seed only, as a real planner's
  does; ``fail`` is the chance of "no solution", ``sleep`` makes each plan last that long (for the
  kill -9 test), ``raise_rate`` the chance that the planner raises.
- ``broken``: always raises (as ``ompl10`` did on every Dask worker, issue 21).
"""

from __future__ import annotations

import time

from celltool import MotionResult, Options, hookimpl
from celltool.api import Status


class ToyOptions(Options):
    """``scale`` [s] per segment, relative ``noise``, ``fail`` and ``raise_rate`` chances, ``sleep`` [s]."""

    scale: float = 1.0
    noise: float = 0.1
    fail: float = 0.0
    raise_rate: float = 0.0
    sleep: float = 0.0


class ToyPlanner:
    name = "toy"
    version = "1"
    Options = ToyOptions

    def plan(self, problem, options, *, context) -> MotionResult:
        rng = context.rng(self.name)
        if options.sleep:
            time.sleep(options.sleep)
        if rng.uniform() < options.raise_rate:
            raise RuntimeError(f"toy failure at seed {context.seed}")
        if rng.uniform() < options.fail:
            return MotionResult.no_solution("the toy planner gave up")
        n = max(1, problem.scene.n_poses - 1)
        segments = [float(options.scale * (1.0 + options.noise * u)) for u in rng.uniform(size=n)]
        return MotionResult(status=Status.OK, cost=sum(segments), segments=segments, stats={"toy": True})


class BrokenOptions(Options):
    """No options."""


class BrokenPlanner:
    name = "broken"
    version = "1"
    Options = BrokenOptions

    def plan(self, problem, options, *, context) -> MotionResult:
        raise RuntimeError("daemonic processes are not allowed to have children")


@hookimpl
def celltool_register_planners(register) -> None:
    register(ToyPlanner)
    register(BrokenPlanner)

"""A test planner plugin for the elimination (``CELLTOOL_LOAD_PLUGINS=elimination_planners``, with this
directory on ``PYTHONPATH``): ``bound-stub`` costs a survivor's exact lower bound LB_seq times a factor in
[1, 1.25) drawn from its composition text, so the bound prunes, deterministically and at the cost of one
lower bound (the IK sets come from the criteria through the cache). Its options are ``spline``'s (the
criteria solve the IK with them) plus:

- ``sleep`` [s]: the wall time each plan lasts at least: it sleeps for what its own work left (a
  planning-bound run of plans of one length that costs little CPU);
- ``fail``: the fraction of compositions (by their text's hash) for which the planner raises.
"""

from __future__ import annotations

import time

from celltool_plugins.planner_spline import SplineOptions

import celltool
from celltool.api import MotionResult, Status
from celltool.hashing import content_hash


class StubOptions(SplineOptions):
    """``spline``'s options, plus ``sleep`` [s], the least wall time of a plan, and the ``fail`` fraction."""

    sleep: float = 0.0
    fail: float = 0.0


def unit(text: str) -> float:
    """A number in [0, 1) drawn from ``text`` (deterministic)."""
    return int(content_hash(text)[:8], 16) / 16**8


class BoundStub:
    """LB_seq times a factor in [1, 1.25): a planner whose costs sit just above the exact bound."""

    name = "bound-stub"
    version = "1"
    Options = StubOptions

    def plan(self, problem, options, *, context) -> MotionResult:
        from celltool.planning.bounds import sequence_lower_bound

        start = time.perf_counter()
        text = str(problem.robot.name)  # the composition text
        if unit(text) < options.fail:
            raise RuntimeError(f"stub failure for {text}")
        lb = float(sequence_lower_bound(context, options))
        n_seg = max(1, len(problem.scene.poses) - 1)
        cost = lb * (1.0 + 0.25 * unit(text + "/cost"))
        time.sleep(max(0.0, options.sleep - (time.perf_counter() - start)))
        return MotionResult(status=Status.OK, cost=cost, segments=[cost / n_seg] * n_seg)


@celltool.hookimpl
def celltool_register_planners(register):
    register(BoundStub)

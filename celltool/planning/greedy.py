"""The greedy planner body: the spline and OMPL-10 variants (the paper's Algorithm 2).

:func:`plan_greedy` walks the task poses from one start configuration, taking for each segment the
first candidate end configuration (nearest first, :func:`order_candidates`) that ``connect`` joins;
the walk itself is :func:`celltool.planning.search.greedy_search`. :class:`GreedyOptions` are the
options the two planners share.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field

from celltool.api import MotionResult, Options
from celltool.motion.ik import IKOptions
from celltool.planning.search import greedy_search

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import EdgeEvaluation, PlanContext


#: ``connect(k, qs, q_end) -> EdgeEvaluation | None``: a valid connection of segment k, or None.
Connect = Callable[[int, np.ndarray, np.ndarray], "EdgeEvaluation | None"]


def order_candidates(
    qs: np.ndarray, ends: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, metric: str = "euclidean"
) -> np.ndarray:
    """The paper's ``SortDistance``: indices of the candidate end values, nearest first.

    Args:
        qs: (nq,) start [rad].
        ends: (K, nq) candidate end values [rad].
        v_max, a_max: (nq,) limits [rad/s, rad/s^2] (used by ``"min-time"``).
        metric: ``"euclidean"`` (``||q_end - qs||_2``, the default) or ``"min-time"`` (the exact
            rest-to-rest minimum time of the way).

    Returns:
        (K,) indices into ``ends``, ascending distance (stable: ties keep the input order).
    """
    from celltool.motion.bounds import min_time

    d = np.asarray(ends, dtype=float) - np.asarray(qs, dtype=float)[None, :]
    if metric == "euclidean":
        dist = np.linalg.norm(d, axis=1)
    elif metric == "min-time":
        dist = np.atleast_1d(np.asarray(min_time(d, v_max, a_max), dtype=float))
    else:
        raise ValueError(f"unknown sort metric {metric!r} (known: euclidean, min-time)")
    return np.argsort(dist, kind="stable")


#: Failed candidates after which a greedy planner gives a segment up (:attr:`GreedyOptions.failure_budget`).
DEFAULT_FAILURE_BUDGET = 32


class GreedyOptions(Options):
    """Options shared by the greedy planners (``spline`` and ``ompl10``).

    Attributes:
        ik: IK settings (None: the plan context's).
        sort: the SortDistance metric: ``euclidean`` (the default) or ``min-time``.
        max_candidates: try at most this many candidates per segment (None: all, as in the paper).
        max_nodes: use at most this many IK nodes per task pose (None: all).
        failure_budget: give a segment up (no motion) once this many of its candidates failed to
            connect (None: try every candidate, as in the paper). A failed candidate costs a whole
            feasibility run (``spline``: stage 1) or time limit (``ompl10``), so this bounds the work a
            hopeless segment costs; a segment that connects within the budget is unaffected.
    """

    ik: IKOptions | None = None
    sort: Literal["euclidean", "min-time"] = "euclidean"
    max_candidates: int | None = Field(None, ge=1)
    max_nodes: int | None = Field(None, ge=1)
    failure_budget: int | None = Field(DEFAULT_FAILURE_BUDGET, ge=1)

    def search_arguments(self) -> dict[str, Any]:
        """The keyword arguments of :func:`plan_greedy` these options set."""
        return {
            "ik_options": self.ik,
            "sort": self.sort,
            "max_candidates": self.max_candidates,
            "max_nodes": self.max_nodes,
            "failure_budget": self.failure_budget,
        }


def plan_greedy(
    context: PlanContext,
    connect: Connect,
    *,
    ik_options: IKOptions | None = None,
    sort: str = "euclidean",
    max_candidates: int | None = None,
    max_nodes: int | None = None,
    failure_budget: int | None = None,
) -> MotionResult:
    """The greedy motion of the spline and OMPL-10 variants (the paper's Algorithm 2).

    Start at the IK node of the first task pose with the smallest Euclidean norm. For every next pose,
    the candidates are the end values of every way to every IK node of that pose
    (:func:`celltool.motion.ways.extend_many`), sorted by ``sort`` (:func:`order_candidates`); the first
    candidate that ``connect`` connects (and whose trajectory passes the dense validator,
    :meth:`PlanContext.accept`) is taken and becomes the next start (unwrapped). A pose with no
    connecting candidate ends the plan with NO_SOLUTION.

    Args:
        context: the :class:`celltool.planning.context.PlanContext`.
        connect: the connection (see :data:`Connect`).
        ik_options: :class:`celltool.motion.ik.IKOptions`, or None for the context's.
        sort: ``"euclidean"`` or ``"min-time"``.
        max_candidates: try at most this many candidates per segment (None: all, as in the paper).
        max_nodes: use at most this many IK nodes per task pose, the first in the solver's order (None:
            all), as :func:`plan_ik_graph` does.
        failure_budget: give a segment up once this many of its candidates failed to connect (None:
            try them all).

    Returns:
        A :class:`celltool.api.MotionResult`; stats: ``candidates`` (per segment, the number available),
        ``tried`` (per segment, the number tried), ``failure_budget``, ``ik_solutions``, ...
    """
    from celltool.motion.ways import extend_many

    robot = context.robot
    scene = context.scene
    lo = np.asarray(robot.q_lower, dtype=float)
    hi = np.asarray(robot.q_upper, dtype=float)
    v = np.asarray(robot.v_max, dtype=float)
    a = np.asarray(robot.a_max, dtype=float)
    stats: dict[str, Any] = {"candidates": [], "tried": [], "sort": sort, "failure_budget": failure_budget}
    if scene.n_poses < 2:
        return context.no_solution("a motion needs at least two task poses", stats)

    def nodes(i: int) -> np.ndarray:
        Q = context.ik(i, ik_options)
        return Q if max_nodes is None else Q[: int(max_nodes)]

    Q0 = nodes(0)
    if Q0.shape[0] == 0:
        return context.no_solution(f"no valid IK solution for task pose {scene.poses[0].name}", stats)
    start = Q0[int(np.argmin(np.linalg.norm(Q0, axis=1)))].copy()
    state = {"q": start.copy()}
    failures = [0, 0]  # failed candidates of the current segment; 1 when its budget cut the list
    picks: list[tuple[Any, np.ndarray]] = []
    unreachable: list[str] = []

    def candidates(k: int) -> Iterable[np.ndarray]:
        Qn = nodes(k + 1)
        if Qn.shape[0] == 0:
            unreachable.append(scene.poses[k + 1].name)
            stats["candidates"].append(0)
            return []
        ends, _, _ = extend_many(state["q"], Qn, lo, hi)
        order = order_candidates(state["q"], ends, v, a, sort)
        stats["candidates"].append(int(order.shape[0]))
        if max_candidates is not None:
            order = order[: int(max_candidates)]
        failures[:] = [0, 0]
        return within_budget([ends[j] for j in order])

    def within_budget(cands: list[np.ndarray]) -> Iterator[np.ndarray]:
        for cand in cands:
            if failure_budget is not None and failures[0] >= failure_budget:
                failures[1] = 1
                return
            yield cand

    def do_connect(k: int, q_end: np.ndarray) -> Any:
        ev = connect(k, state["q"], q_end)
        if ev is None or not ev.valid or not context.accept(k, ev):
            failures[0] += 1
            return None
        return ev

    def advance(k: int, q_end: np.ndarray, ev: Any) -> None:
        picks.append((ev, state["q"].copy()))
        state["q"] = np.asarray(q_end, dtype=float).copy()

    steps, complete = greedy_search(scene.n_segments, candidates, do_connect, advance)
    stats["tried"] = [s.tried for s in steps]
    if not complete:
        k = len(steps) - 1
        if unreachable:
            return context.no_solution(f"no valid IK solution for task pose {unreachable[-1]}", stats)
        budget = f" (gave up after {failures[0]} failed candidates: failure_budget)" if failures[1] else ""
        return context.no_solution(
            f"no candidate of segment {k} ({scene.poses[k].name} -> {scene.poses[k + 1].name}) connects"
            + budget,
            stats,
        )
    return context.result(picks, start, stats)

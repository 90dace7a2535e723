"""The greedy planner body: the spline and OMPL-10 variants (the paper's Algorithm 2).

:func:`plan_greedy` walks the task poses from one start configuration, taking for each segment the
first candidate end configuration (nearest first, :func:`order_candidates`) that ``connect`` joins
(the paper's construction, ``preset=paper``), or the best of the first few connected ones in the order
of their exact lower bounds (``preset=best``). :class:`GreedyOptions` are the options the two planners
share.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from celltool.api import MotionResult
from celltool.motion.ik import IKOptions
from celltool.motion.retime import RetimeOptions
from celltool.planning.context import DIRECT_RESOLUTION
from celltool.planning.presets import PresetOptions

if TYPE_CHECKING:  # pragma: no cover
    from celltool.planning.context import EdgeEvaluation, PlanContext


#: ``connect(k, qs, q_end) -> EdgeEvaluation | None``: a valid connection of segment k, or None.
Connect = Callable[[int, np.ndarray, np.ndarray], "EdgeEvaluation | None"]


#: Failed candidates after which a greedy planner gives a segment up (:attr:`GreedyOptions.failure_budget`).
DEFAULT_FAILURE_BUDGET = 32
#: The SortDistance orders of the greedy planners (:attr:`GreedyOptions.sort`).
SORTS = ("euclidean", "min-time", "lookahead")


def candidate_keys(
    qs: np.ndarray,
    ends: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    metric: str = "euclidean",
    ahead: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Sort keys and lower bounds of the candidate end values of one segment.

    Args:
        qs: (nq,) start [rad].
        ends: (K, nq) candidate end values [rad].
        v_max, a_max: (nq,) limits [rad/s, rad/s^2].
        metric: ``"euclidean"`` (``||q_end - qs||_2``, the paper's), ``"min-time"`` (the way's exact
            rest-to-rest minimum time ``T*``) or ``"lookahead"`` (``T*`` plus ``ahead``, the exact lower
            bound of the rest of the motion from the candidate's IK node).
        ahead: (K,) the lower bound of the rest of the motion from each candidate [s] (``"lookahead"``;
            None: zeros).

    Returns:
        ``(keys, bounds)``, each (K,): the sort key, and a lower bound of the candidate's value (its
        connection's duration, plus ``ahead`` with ``"lookahead"``).
    """
    from celltool.motion.bounds import min_time

    d = np.asarray(ends, dtype=float) - np.asarray(qs, dtype=float)[None, :]
    tstar = np.atleast_1d(np.asarray(min_time(d, v_max, a_max), dtype=float))
    if metric == "lookahead":
        bounds = tstar + (np.zeros_like(tstar) if ahead is None else np.asarray(ahead, dtype=float))
        return bounds, bounds
    if metric == "min-time":
        return tstar, tstar
    if metric == "euclidean":
        return np.linalg.norm(d, axis=1), tstar
    raise ValueError(f"unknown sort metric {metric!r} (known: {', '.join(SORTS)})")


def order_candidates(
    qs: np.ndarray, ends: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, metric: str = "euclidean"
) -> np.ndarray:
    """The paper's ``SortDistance``: indices of the candidate end values, nearest first.

    Args:
        qs: (nq,) start [rad].
        ends: (K, nq) candidate end values [rad].
        v_max, a_max: (nq,) limits [rad/s, rad/s^2] (used by ``"min-time"``).
        metric: ``"euclidean"`` (``||q_end - qs||_2``) or ``"min-time"`` (the exact rest-to-rest minimum
            time of the way); see :func:`candidate_keys`.

    Returns:
        (K,) indices into ``ends``, ascending distance (stable: ties keep the input order).
    """
    keys, _ = candidate_keys(qs, ends, v_max, a_max, metric)
    return np.argsort(keys, kind="stable")


class GreedyOptions(PresetOptions):
    """Options shared by the greedy planners (``spline`` and ``ompl10``).

    The options left at None are decided by the ``preset`` (``best``, the default, or ``paper``, the
    source paper's Algorithm 2: minimal-norm start, Euclidean order, first connection).

    Attributes:
        preset: ``best`` or ``paper``.
        ik: IK settings (None: the plan context's).
        sort: the SortDistance order: ``euclidean`` (the paper's), ``min-time`` (the way's exact minimum
            time ``T*``) or ``lookahead`` (``T*`` plus the exact lower bound of the rest of the motion
            from the candidate's IK node, a backward dynamic program over the IK graph as for A*).
            None: the preset's (``best``: ``lookahead``; ``paper``: ``euclidean``).
        start: the start configuration at the first task pose: ``min-norm`` (the paper's) or
            ``lookahead`` (the IK node with the smallest lower bound of the whole motion; ties by norm).
            None: the preset's (``best``: ``lookahead``; ``paper``: ``min-norm``).
        best_of: connect up to this many candidates per segment and keep the best (the shortest, plus the
            lower bound of the rest with ``sort=lookahead``); a candidate whose lower bound cannot beat
            the best found is skipped. 1 takes the first connection (the paper's). None: the preset's (1 in
            both: on the embedded default plan ``best_of=3`` saved 2 % of the cost for 2.2 times the CPU).
        bound: try the way's time-optimal trapezoid (at its exact minimum time ``T*``) before the
            planner's own connection; when it is valid nothing is shorter. None: the preset's.
        direct: try the way's direct joint-space path timed by TOPP-RA. None: the preset's.
        retime: TOPP-RA settings of the direct path.
        direct_resolution: largest joint-space distance between the checked samples of the direct path
            [rad].
        max_candidates: try at most this many candidates per segment (None: all, as in the paper).
        max_nodes: use at most this many IK nodes per task pose (None: all).
        failure_budget: give a segment up (no motion) once this many of its candidates failed to
            connect (None: try every candidate, as in the paper). A failed candidate costs a whole
            feasibility run (``spline``: stage 1) or time limit (``ompl10``), so this bounds the work a
            hopeless segment costs; a segment that connects within the budget is unaffected.
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "best": {"sort": "lookahead", "start": "lookahead", "best_of": 1, "bound": True, "direct": True},
        "paper": {"sort": "euclidean", "start": "min-norm", "best_of": 1, "bound": False, "direct": False},
    }

    ik: IKOptions | None = None
    sort: Literal["euclidean", "min-time", "lookahead"] | None = None
    start: Literal["min-norm", "lookahead"] | None = None
    best_of: int | None = Field(None, ge=1)
    bound: bool | None = None
    direct: bool | None = None
    retime: RetimeOptions = RetimeOptions()
    direct_resolution: float = Field(default=DIRECT_RESOLUTION, gt=0.0, le=0.5)
    max_candidates: int | None = Field(None, ge=1)
    max_nodes: int | None = Field(None, ge=1)
    failure_budget: int | None = Field(DEFAULT_FAILURE_BUDGET, ge=1)

    def search_arguments(self) -> dict[str, Any]:
        """The keyword arguments of :func:`plan_greedy` these options set."""
        return {
            "ik_options": self.ik,
            "sort": self.setting("sort"),
            "start": self.setting("start"),
            "best_of": self.setting("best_of"),
            "max_candidates": self.max_candidates,
            "max_nodes": self.max_nodes,
            "failure_budget": self.failure_budget,
        }

    def shared_connections(self, context: PlanContext) -> list[Callable[[int, np.ndarray, np.ndarray], Any]]:
        """The connections every greedy planner tries before its own, cheapest first (``bound``,
        ``direct``), as ``make(k, qs, q_end) -> EdgeEvaluation``."""
        out: list[Callable[[int, np.ndarray, np.ndarray], Any]] = []
        if self.setting("bound"):
            out.append(context.bound_edge)
        if self.setting("direct"):
            out.append(
                lambda k, qs, q_end: context.direct_edge(k, qs, q_end, self.retime, self.direct_resolution)
            )
        return out


def plan_greedy(
    context: PlanContext,
    connect: Connect,
    *,
    ik_options: IKOptions | None = None,
    sort: str = "euclidean",
    start: str = "min-norm",
    best_of: int = 1,
    max_candidates: int | None = None,
    max_nodes: int | None = None,
    failure_budget: int | None = None,
) -> MotionResult:
    """The greedy motion of the spline and OMPL-10 variants (the paper's Algorithm 2, and its best form).

    Start at the IK node of the first task pose with the smallest Euclidean norm (``start="min-norm"``)
    or with the smallest lower bound of the whole motion (``"lookahead"``). For every next pose, the
    candidates are the end values of every way to every IK node of that pose
    (:func:`celltool.motion.ways.extend_many`), sorted by ``sort`` (:func:`candidate_keys`); they are
    connected in that order (a connection counts when ``connect`` returns a valid evaluation that passes
    the dense validator, :meth:`PlanContext.accept`) until ``best_of`` connected; the best connected one
    (shortest; with ``"lookahead"`` shortest plus the lower bound of the rest) is taken and becomes the
    next start (unwrapped). A candidate whose lower bound is no better than the best found is skipped.
    With ``best_of=1`` this is the paper's first connection. A pose with no connecting candidate ends the
    plan with NO_SOLUTION.

    Args:
        context: the :class:`celltool.planning.context.PlanContext`.
        connect: the connection (see :data:`Connect`).
        ik_options: :class:`celltool.motion.ik.IKOptions`, or None for the context's.
        sort: ``"euclidean"``, ``"min-time"`` or ``"lookahead"``.
        start: ``"min-norm"`` or ``"lookahead"``.
        best_of: connect up to this many candidates per segment and keep the best.
        max_candidates: try at most this many candidates per segment (None: all, as in the paper).
        max_nodes: use at most this many IK nodes per task pose, the first in the solver's order (None:
            all), as :func:`plan_ik_graph` does.
        failure_budget: give a segment up once this many of its candidates failed to connect (None:
            try them all); after a connection, stop trying further candidates instead.

    Returns:
        A :class:`celltool.api.MotionResult`; stats: ``candidates`` (per segment, the number available),
        ``tried`` (per segment, the number tried), ``connected`` (per segment, the number connected),
        ``connection`` (per segment, how the chosen motion was found: the evaluation's
        ``extra["connection"]`` or its stage label), ``failure_budget``,
        ``ik_solutions``, ...
    """
    from celltool.motion.ways import extend_many
    from celltool.planning.search import backward_heuristic, layer_lower_bounds

    robot = context.robot
    scene = context.scene
    lo = np.asarray(robot.q_lower, dtype=float)
    hi = np.asarray(robot.q_upper, dtype=float)
    v = np.asarray(robot.v_max, dtype=float)
    a = np.asarray(robot.a_max, dtype=float)
    stats: dict[str, Any] = {
        "candidates": [],
        "tried": [],
        "connected": [],
        "sort": sort,
        "start": start,
        "best_of": int(best_of),
        "failure_budget": failure_budget,
    }
    if scene.n_poses < 2:
        return context.no_solution("a motion needs at least two task poses", stats)
    if sort not in SORTS:
        raise ValueError(f"unknown sort metric {sort!r} (known: {', '.join(SORTS)})")
    if start not in ("min-norm", "lookahead"):
        raise ValueError(f"unknown start {start!r} (known: min-norm, lookahead)")

    def nodes(i: int) -> np.ndarray:
        Q = context.ik(i, ik_options)
        return Q if max_nodes is None else Q[: int(max_nodes)]

    Q0 = nodes(0)
    if Q0.shape[0] == 0:
        return context.no_solution(f"no valid IK solution for task pose {scene.poses[0].name}", stats)
    H: list[np.ndarray] | None = None
    if "lookahead" in (sort, start):
        layers = [Q0] + [nodes(i) for i in range(1, scene.n_poses)]
        if any(Q.shape[0] == 0 for Q in layers):
            i = next(i for i, Q in enumerate(layers) if Q.shape[0] == 0)
            return context.no_solution(f"no valid IK solution for task pose {scene.poses[i].name}", stats)
        lbs = [
            layer_lower_bounds(layers[i], layers[i + 1], v, a, context.endless, "min-time")
            for i in range(scene.n_poses - 1)
        ]
        H = backward_heuristic(lbs)
    norms = np.linalg.norm(Q0, axis=1)
    if start == "lookahead" and H is not None:
        first = int(np.lexsort((norms, H[0]))[0])
    else:
        first = int(np.argmin(norms))
    q = Q0[first].copy()
    begin = q.copy()
    picks: list[tuple[Any, np.ndarray]] = []
    for k in range(scene.n_segments):
        Qn = nodes(k + 1)
        if Qn.shape[0] == 0:
            stats["candidates"].append(0)
            return context.no_solution(f"no valid IK solution for task pose {scene.poses[k + 1].name}", stats)
        ends, source, _ = extend_many(q, Qn, lo, hi)
        ahead = H[k + 1][source] if (H is not None and sort == "lookahead") else np.zeros(ends.shape[0])
        keys, bounds = candidate_keys(q, ends, v, a, sort, ahead)
        order = np.argsort(keys, kind="stable")
        stats["candidates"].append(int(order.shape[0]))
        if max_candidates is not None:
            order = order[: int(max_candidates)]
        best: tuple[float, int, Any] | None = None
        tried = connected = failures = 0
        cut = False
        for j in order:
            if best is not None and (connected >= best_of or failures >= (failure_budget or math.inf)):
                break
            if best is None and failure_budget is not None and failures >= failure_budget:
                cut = True
                break
            if best is not None and bounds[j] >= best[0]:
                continue
            tried += 1
            ev = connect(k, q, ends[j])
            if ev is None or not ev.valid or not context.accept(k, ev):
                failures += 1
                continue
            connected += 1
            value = float(ev.T) + float(ahead[j])
            if best is None or value < best[0]:
                best = (value, int(j), ev)
        stats["tried"].append(tried)
        stats["connected"].append(connected)
        if best is None:
            budget = f" (gave up after {failures} failed candidates: failure_budget)" if cut else ""
            return context.no_solution(
                f"no candidate of segment {k} ({scene.poses[k].name} -> {scene.poses[k + 1].name}) connects"
                + budget,
                stats,
            )
        picks.append((best[2], q.copy()))
        q = np.asarray(ends[best[1]], dtype=float).copy()
    stats["connection"] = [str(ev.extra.get("connection", ev.stage)) for ev, _ in picks]
    return context.result(picks, begin, stats)

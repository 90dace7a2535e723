"""AIT* (OMPL 1.7) finds collision-free joint paths, reproducibly per seed, within its limits."""

from __future__ import annotations

import numpy as np
import pytest
from motion_fixtures import UR5Robot

from celltool.api import parse_options
from celltool.errors import OptionsError, UsageError
from celltool.geometry import Box, pose_from_xyz_rpy
from celltool.motion.aitstar import (
    AITOptions,
    densify,
    path_length,
    plan_path,
    reduce_vertices,
    segments_free,
    shortcut_path,
    state_bounds,
)
from celltool.motion.check import BatchChecker

Q_A = np.array([0.3, -1.9, 1.4, -1.1, -1.57, 0.0])
Q_B = np.array([1.9, -1.3, 0.9, -1.4, -1.57, 0.8])
FLOOR = Box("floor", (3.0, 3.0, 0.1), pose_from_xyz_rpy((0.0, 0.0, -0.05)), "floor")


@pytest.fixture(scope="module")
def blocked() -> BatchChecker:
    """The UR5 with a block where the TCP passes halfway along the straight joint-space line."""
    robot = UR5Robot()
    tcp = robot.fk(0.5 * (Q_A + Q_B))[:3, 3]
    block = Box("block", (0.15, 0.15, 0.15), pose_from_xyz_rpy(tcp))
    return BatchChecker(robot, [FLOOR, block])


def _dense(path: np.ndarray, step: float = 0.01) -> np.ndarray:
    rows = []
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        rows.append(np.linspace(a, b, n))
    return np.concatenate(rows)


#: AIT*'s first exact solution, as it is (celltool's ompl10 before version 2).
FIRST = AITOptions(budget="time", time_limit=20.0, stop_at_first_solution=True, simplify=False)


@pytest.fixture(scope="module")
def first(blocked: BatchChecker):
    return plan_path(Q_A, Q_B, blocked, FIRST, seed=3)


def test_path_goes_around_the_obstacle(blocked: BatchChecker, first) -> None:
    assert blocked.reference_collisions(np.linspace(Q_A, Q_B, 200)).any()  # the straight line is blocked
    assert first.solved and first.exact
    path = first.path
    np.testing.assert_allclose(path[0], Q_A, atol=1e-12)
    np.testing.assert_allclose(path[-1], Q_B, atol=1e-12)
    assert len(path) >= 3
    assert not blocked.reference_collisions(_dense(path)).any()
    assert first.cost == pytest.approx(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    assert first.cost > np.linalg.norm(Q_B - Q_A)
    assert first.stopped_by == "first-solution" and first.connection == "ait-first"
    assert first.first_cost == pytest.approx(first.cost) and not first.improved and not first.simplified
    low, high = state_bounds(Q_A, Q_B, blocked.robot.q_lower, blocked.robot.q_upper)
    assert np.all(path >= low - 1e-12) and np.all(path <= high + 1e-12)


def test_same_seed_same_path(blocked: BatchChecker, first) -> None:
    again = plan_path(Q_A, Q_B, blocked, FIRST, seed=3)
    np.testing.assert_array_equal(again.path, first.path)
    assert again.iterations == first.iterations
    spawned = plan_path(Q_A, Q_B, blocked, FIRST.model_copy(update={"start_method": "spawn"}), seed=3)
    np.testing.assert_array_equal(spawned.path, first.path)
    other = plan_path(Q_A, Q_B, blocked, FIRST, seed=4)
    assert other.exact
    assert other.path.shape != first.path.shape or not np.array_equal(other.path, first.path)


def test_time_and_iteration_budgets(blocked: BatchChecker) -> None:
    timed = plan_path(Q_A, Q_B, blocked, AITOptions(budget="time", time_limit=1.0), seed=3)
    assert timed.exact and timed.stopped_by == "time"
    assert 0.9 <= timed.time_s <= 2.5  # it searched until the limit and stopped there
    counted = AITOptions(iterations=300, simplify=False)
    budget = plan_path(Q_A, Q_B, blocked, counted, seed=3)
    assert 300 <= budget.iterations <= 301 and budget.stopped_by == "iterations"
    # The whole budget improves on the first solution, reproducibly.
    assert budget.exact and budget.first_iteration >= 1
    assert budget.cost <= budget.first_cost
    assert budget.connection == ("ait-improved" if budget.cost < budget.first_cost else "ait-first")
    again = plan_path(Q_A, Q_B, blocked, counted, seed=3)
    np.testing.assert_array_equal(again.path, budget.path)
    capped = plan_path(Q_A, Q_B, blocked, AITOptions(iterations=300, max_iterations=40), seed=3)
    assert 40 <= capped.iterations <= 41 and capped.stopped_by == "max-iterations"


class _SlowChecker:
    """``blocked`` with every validity check waiting 2 ms without using CPU (as on a loaded machine)."""

    def __init__(self, checker: BatchChecker) -> None:
        self.checker = checker
        self.nq = checker.nq
        self._q_lower, self._q_upper = checker._q_lower, checker._q_upper
        self.calls = 0

    def is_valid(self, q) -> bool:
        import time

        self.calls += 1
        time.sleep(0.002)
        return self.checker.is_valid(q)


def test_the_safety_limit_counts_the_search_cpu_not_the_wall_clock(blocked: BatchChecker) -> None:
    slow = _SlowChecker(blocked)
    options = AITOptions(iterations=300, simplify=False, in_process=True, safety_time_limit=1.0)
    done = plan_path(Q_A, Q_B, slow, options, seed=3)
    assert slow.calls > 500 and done.time_s > 1.0  # more than a second of wall time, little CPU
    assert done.stopped_by == "iterations" and 300 <= done.iterations <= 301
    # a limit below the CPU the iterations need stops the query, flagged
    stopped = plan_path(
        Q_A, Q_B, blocked, options.model_copy(update={"iterations": 10**6, "safety_time_limit": 0.2}), seed=3
    )
    assert stopped.stopped_by == "safety-time-limit" and stopped.iterations < 10**6
    assert stopped.cpu_s >= 0.2


def test_simplified_path_is_shorter_and_still_free(blocked: BatchChecker, first) -> None:
    options = FIRST.model_copy(update={"simplify": True})
    simple = plan_path(Q_A, Q_B, blocked, options, seed=3)
    assert simple.exact and simple.simplified
    np.testing.assert_array_equal(simple.raw_path, first.path)  # the same search, then shortened
    assert simple.cost < first.cost and simple.raw_cost == pytest.approx(first.cost)
    np.testing.assert_allclose(simple.path[[0, -1]], np.stack([Q_A, Q_B]), atol=1e-12)
    assert not blocked.reference_collisions(_dense(simple.path, 0.002)).any()
    again = plan_path(Q_A, Q_B, blocked, options, seed=3)
    np.testing.assert_array_equal(again.path, simple.path)


def test_shortcutting_is_deterministic_and_keeps_the_path_free(blocked: BatchChecker, first) -> None:
    # A detour through the free space around the block: many redundant waypoints.
    detour = _dense(first.path, 0.05)
    short = shortcut_path(detour, blocked, np.random.default_rng(7), 0.005, attempts=50)
    again = shortcut_path(detour, blocked, np.random.default_rng(7), 0.005, attempts=50)
    np.testing.assert_array_equal(short, again)
    assert len(short) < len(detour)
    assert path_length(short) <= path_length(detour) + 1e-12
    np.testing.assert_array_equal(short[[0, -1]], detour[[0, -1]])
    assert segments_free(blocked, short[:-1], short[1:], 0.005).all()
    assert not blocked.reference_collisions(_dense(short, 0.002)).any()
    # A straight run collapses to its ends.
    line = densify(Q_A, Q_B, 0.1)
    assert len(line) > 10
    free_space = BatchChecker(blocked.robot, [FLOOR])
    np.testing.assert_array_equal(reduce_vertices(line, free_space, 0.005), line[[0, -1]])
    free = segments_free(blocked, np.stack([Q_A, Q_A]), np.stack([Q_A + 0.01, Q_B]), 0.005)
    np.testing.assert_array_equal(free, [True, False])


def test_free_space_gives_the_straight_line_and_stops_there() -> None:
    """The straight segment is the shortest path there is: the search ends as soon as it has it, with
    the path the whole budget would keep, instead of growing its graph to the end of the budget."""
    checker = BatchChecker(UR5Robot(), [FLOOR])
    for budget in (AITOptions(in_process=True, iterations=200), AITOptions(budget="time", time_limit=30.0)):
        result = plan_path(Q_A, Q_B, checker, budget, seed=1)
        assert result.exact and result.stopped_by == "straight-line"
        np.testing.assert_array_equal(result.path, np.stack([Q_A, Q_B]))
        assert result.cost == np.linalg.norm(Q_B - Q_A) and result.first_cost == result.cost
        assert result.iterations < 20 and result.first_iteration <= result.iterations
        assert result.connection == "ait-first" and not result.improved


def test_a_detour_is_not_taken_for_the_straight_line(blocked: BatchChecker) -> None:
    """Around an obstacle every solution has more than two states: the budget runs to its end."""
    result = plan_path(Q_A, Q_B, blocked, AITOptions(iterations=150, simplify=False), seed=3)
    assert result.exact and result.stopped_by == "iterations" and len(result.path) >= 3


def test_invalid_ends_and_bad_input(blocked: BatchChecker) -> None:
    inside = Q_A.copy()
    inside[2] = 3.5  # beyond the elbow's position limit
    result = plan_path(inside, Q_B, blocked, AITOptions(in_process=True), seed=1)
    assert not result.solved and result.path is None and result.cost == np.inf
    assert result.stopped_by == "invalid-ends" and result.connection == ""
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        plan_path(Q_A[:5], Q_B, blocked)
    with pytest.raises(OptionsError, match="time_limit"):
        parse_options(AITOptions, {"time_limit": -1})
    with pytest.raises(OptionsError, match="budget"):
        parse_options(AITOptions, {"budget": "forever"})
    with pytest.raises(OptionsError, match="iterations"):
        parse_options(AITOptions, {"iterations": 0})


def test_unpicklable_robot_is_reported() -> None:
    robot = UR5Robot()
    robot.unpicklable = lambda: None  # a lambda cannot travel to a worker process
    checker = BatchChecker(robot, [FLOOR])
    with pytest.raises(UsageError, match="in_process=True"):
        plan_path(Q_A, Q_B, checker, AITOptions(), seed=1)

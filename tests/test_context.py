"""The plan context: cached IK sets, per-segment checkers, order-independent cached edge evaluations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from celltool.api import MotionProblem
from celltool.cache import open_cache
from celltool.hashing import content_hash
from celltool.motion.ik import IKOptions
from celltool.motion.trajectory import SplineTrajectory, SynchronizedTrapezoid
from celltool.motion.vpsto import VPSTOOptions
from celltool.planning.context import EdgeEvaluation, OffsetTrajectory, PlanContext, dedupe_wrapped, key_array
from celltool.robot import DEFAULT_COMPOSITION, resolve_robot
from celltool.scenarios import resolve_scene

VP = VPSTOOptions(n_via=4, n_eval=30, pop_size=8, max_iter=10, sigma_init=2.0)
IK = IKOptions(n_seeds=16)


@pytest.fixture(scope="module")
def problem() -> MotionProblem:
    scene = resolve_scene("palletization:simple", seed=3, boxes=1)
    return MotionProblem(robot=resolve_robot(DEFAULT_COMPOSITION), scene=scene)


def test_key_array_rounds_so_equal_nodes_hash_equal() -> None:
    q = np.array([0.1, -0.0, 1.0 / 3.0])
    assert content_hash(key_array(q)) == content_hash(key_array(q + 1e-12))
    assert content_hash(key_array(q)) != content_hash(key_array(q + 1e-6))
    assert key_array(np.array([-0.0]))[0] == 0.0


def test_dedupe_wrapped_keeps_first_representative() -> None:
    Q = np.array([[0.0, 1.0], [2 * np.pi, 1.0 + 1e-5], [0.5, 1.0], [-np.pi, 0.0], [np.pi - 1e-6, 0.0]])
    out = dedupe_wrapped(Q)
    np.testing.assert_allclose(out, Q[[0, 2, 3]])


def test_offset_trajectory_shifts_positions_only() -> None:
    base = SynchronizedTrapezoid(
        np.zeros(2), np.array([1.0, -0.5]), np.array([1.0, 1.0]), np.array([2.0, 2.0])
    )
    off = OffsetTrajectory(base, np.array([2 * np.pi, 0.0]))
    t = np.linspace(0.0, base.duration, 7)
    q0, v0, a0 = base.sample(t)
    q1, v1, a1 = off.sample(t)
    np.testing.assert_allclose(q1 - q0, np.tile([2 * np.pi, 0.0], (7, 1)))
    np.testing.assert_array_equal(v1, v0)
    np.testing.assert_array_equal(a1, a0)
    assert off.duration == base.duration and off.nq == 2


def test_ik_nodes_reach_the_pose_and_avoid_the_environment(problem: MotionProblem, tmp_path) -> None:
    ctx = PlanContext(problem, cache=None, seed=5, ik_options=IK)
    Q = ctx.ik(0)
    assert Q.ndim == 2 and Q.shape[1] == problem.robot.nq and Q.shape[0] >= 1
    assert np.all(Q >= -np.pi) and np.all(Q < np.pi)
    frames = problem.scene.poses[0].frames
    for q in Q:
        T = problem.robot.fk(q)
        err = min(np.abs(T - F).max() for F in frames)
        assert err < 1e-3
    zero = np.zeros_like(Q)
    for k in ctx.adjacent_segments(0):
        assert not ctx.checker(k).violations(Q, zero, zero).any()
    assert ctx.stats["ik_raw"][0] >= ctx.stats["ik_solutions"][0] == Q.shape[0]


def test_ik_and_edges_are_served_from_the_cache(problem: MotionProblem, tmp_path) -> None:
    cache = open_cache(tmp_path / "cache")
    ctx = PlanContext(problem, cache=cache, seed=5, ik_options=IK)
    Q0, Q1 = ctx.ik(0), ctx.ik(1)
    ev = ctx.vpsto_edge(0, Q0[0], Q1[0], VP, stage="test", planner="test/1")
    assert ctx.stats["cache_misses"] == 3 and ctx.stats["cache_hits"] == 0 and ctx.stats["vpsto_runs"] == 1
    again = PlanContext(problem, cache=cache, seed=5, ik_options=IK)
    np.testing.assert_array_equal(again.ik(0), Q0)
    ev2 = again.vpsto_edge(0, Q0[0], Q1[0] + 1e-12, VP, stage="test", planner="test/1")
    assert (
        again.stats["cache_hits"] == 2 and again.stats["cache_misses"] == 0 and again.stats["vpsto_runs"] == 0
    )
    assert ev2.T == ev.T and ev2.valid == ev.valid
    # Another seed is another key.
    other = PlanContext(problem, cache=cache, seed=6, ik_options=IK)
    other.ik(0)
    assert other.stats["cache_misses"] == 1
    cache.close()


def test_edge_results_do_not_depend_on_evaluation_order(problem: MotionProblem) -> None:
    a = PlanContext(problem, cache=None, seed=11, ik_options=IK)
    Q0, Q1 = a.ik(0), a.ik(1)
    pairs = [(Q0[i % len(Q0)], Q1[j % len(Q1)]) for i, j in ((0, 0), (0, 1), (1, 0))]
    first = [a.vpsto_edge(0, qs, qe, VP, stage="test", planner="test/1").cost for qs, qe in pairs]
    b = PlanContext(problem, cache=None, seed=11, ik_options=IK)
    second = [b.vpsto_edge(0, qs, qe, VP, stage="test", planner="test/1").cost for qs, qe in reversed(pairs)]
    assert first == list(reversed(second))
    assert b.stats["vpsto_runs"] == len({content_hash([key_array(p[0]), key_array(p[1])]) for p in pairs})


def test_accept_rejects_a_colliding_trajectory(problem: MotionProblem) -> None:
    ctx = PlanContext(problem, cache=None, seed=5, ik_options=IK)
    q0 = ctx.ik(0)[0]
    robot = problem.robot
    # Swing the shoulder pitch (joint 1) by up to a full turn: somewhere the arm goes through the floor.
    checker = ctx.checker(0)
    for delta in (np.pi / 2, -np.pi / 2, np.pi, -np.pi):
        q1 = q0.copy()
        q1[1] += delta
        traj = SynchronizedTrapezoid(q0, q1, robot.v_max, robot.a_max)
        q = traj.sample(np.linspace(0.0, traj.duration, 400))[0]
        if checker.collisions(q).any():
            break
    else:  # pragma: no cover - the scene always has a floor below the arm
        pytest.fail("no colliding swing found")
    ev = EdgeEvaluation(T=traj.duration, cost=traj.duration, n_c=0, valid=True, trajectory=traj)
    assert ctx.accept(0, ev) is False
    assert ev.valid is False and math.isinf(ev.T) and "dense validation failed" in ev.message
    # A slow motion that stays nearly put is accepted.
    rest = SplineTrajectory(np.stack([q0, q0 + 1e-3]), 2.0)
    ok = EdgeEvaluation(T=rest.duration, cost=rest.duration, n_c=0, valid=True, trajectory=rest)
    assert ctx.accept(0, ok) is True and ok.valid

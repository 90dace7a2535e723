"""The ``ompl10`` planner: the direct joint-space path first, AIT* only where it collides, reproducibly.

Small custom cells with the 6-axis default composition: free space (no obstacle at all) or one block where
the TCP passes halfway along the straight joint-space line between the two task poses. AIT* gets a short
iteration budget (the deterministic budget, reproducible on any machine).
"""

from __future__ import annotations

import numpy as np
import pytest
from celltool_plugins.planner_ompl10 import OMPL10Options, OMPL10Planner

from celltool.api import MotionProblem, Status
from celltool.geometry import Box, pose_from_xyz_rpy
from celltool.motion.aitstar import AITOptions, densify
from celltool.motion.bounds import joint_min_time, min_time
from celltool.motion.ik import IKOptions
from celltool.motion.validate import validate_trajectory
from celltool.planning.context import PlanContext
from celltool.robot import resolve_robot
from celltool.scene import CarriedBox, Scene, TaskPose

#: Start and end configurations: the base turns by 2.4 rad, the other joints move a little, so the base
#: is the slowest joint in both its velocity and its acceleration phase.
Q_A = np.array([0.2, -0.6, 1.2, 0.1, 0.8, 0.0])
Q_B = Q_A + np.array([2.4, 0.15, -0.2, 0.1, -0.1, 0.3])
IK = IKOptions(n_seeds=16)
AIT = AITOptions(iterations=400)


@pytest.fixture(scope="module")
def robot():
    return resolve_robot()


def _cell(robot, obstacles: list[Box]) -> Scene:
    """A one-segment cell: carry a light box from the TCP frame of Q_A to that of Q_B."""
    fa, fb = robot.fk(Q_A), robot.fk(Q_B)
    box = CarriedBox(size=(0.1, 0.1, 0.1), mass=0.5, pick_pose=fa, place_pose=fb, name="box 1")
    poses = [TaskPose("pick 1", "pick", 0, (fa,)), TaskPose("place 1", "place", 0, (fb,))]
    return Scene("ompl10-test", "custom", obstacles, [box], poses)


def _plan(robot, scene: Scene, options: OMPL10Options, seed: int = 3):
    problem = MotionProblem(robot=robot, scene=scene)
    ctx = PlanContext(problem, cache=None, seed=seed)
    result = OMPL10Planner().plan(problem, options, context=ctx)
    return result, ctx


@pytest.fixture(scope="module")
def blocked(robot) -> Scene:
    tcp = robot.fk(0.5 * (Q_A + Q_B))[:3, 3]
    return _cell(robot, [Box("block", (0.12, 0.12, 0.12), pose_from_xyz_rpy(tcp), "obstacle")])


@pytest.fixture(scope="module")
def blocked_plan(robot, blocked):
    return _plan(robot, blocked, OMPL10Options(preset="paper", ik=IK, ait=AIT))


def test_free_space_takes_the_direct_path_at_the_minimum_time(robot) -> None:
    result, ctx = _plan(robot, _cell(robot, []), OMPL10Options(preset="paper", ik=IK, ait=AIT))
    assert result.status is Status.OK, result.message
    assert result.stats["connection"] == ["direct"]
    assert result.stats["ait_iterations"] == []  # AIT* was never called
    assert result.stats["direct_used"] == 1 and result.stats["tried"] == [1]
    dq = result.waypoints[1] - result.waypoints[0]
    v, a = np.asarray(robot.v_max), np.asarray(robot.a_max)
    # On a straight line the motion can reach the exact bound T* when one joint binds both the velocity
    # and the acceleration phase (here the base): the fastest line then is that joint's trapezoid.
    assert np.argmax(np.abs(dq) / v) == np.argmax(np.abs(dq) / a) == np.argmax(joint_min_time(dq, v, a))
    t_star = min_time(dq, v, a)
    assert result.segments[0] >= t_star * (1.0 - 1e-9)
    assert result.segments[0] == pytest.approx(t_star, rel=0.01)
    report = validate_trajectory(result.trajectory, ctx.checker(0))
    assert report.ok, report.message
    # The motion is the straight line: every sample lies on the segment between its ends.
    q = result.trajectory.sample(np.linspace(0.0, result.cost, 200))[0]
    s = (q - result.waypoints[0]) @ dq / (dq @ dq)
    np.testing.assert_allclose(q, result.waypoints[0] + s[:, None] * dq[None, :], atol=1e-9)
    # The best preset tries the time-optimal trapezoid first: in free space it is valid, at exactly T*.
    best, ctx = _plan(robot, _cell(robot, []), OMPL10Options(ik=IK, ait=AIT))
    assert best.ok and best.stats["connection"] == ["bound"] and best.stats["direct_tried"] == 0
    t_best = min_time(best.waypoints[1] - best.waypoints[0], v, a)
    assert best.segments[0] == pytest.approx(t_best, rel=1e-12) and best.cost <= result.cost
    assert validate_trajectory(best.trajectory, ctx.checker(0)).ok


def test_a_blocked_direct_path_goes_to_ait_and_passes_the_validator(robot, blocked_plan) -> None:
    result, ctx = blocked_plan
    assert result.status is Status.OK, result.message
    checker = ctx.checker(0)
    start, end = result.waypoints
    assert checker.reference_collisions(densify(start, end, 0.005)).any()  # the direct path collides
    assert result.stats["tried"] == [1]  # AIT* connected the same candidate
    assert result.stats["connection"][0] in ("ait-first", "ait-improved")
    assert result.stats["direct_tried"] == 1 and result.stats["direct_used"] == 0
    assert result.stats["ait_iterations"] == [AIT.iterations]
    assert result.stats["ait_stopped_by"] == ["iterations"]
    report = validate_trajectory(result.trajectory, checker)
    assert report.ok, report.message
    assert report.n_collisions == 0
    # Going around the block takes longer than the exact bound of the way, and TOPP-RA kept the limits.
    assert result.cost > min_time(end - start, robot.v_max, robot.a_max)
    assert report.max_velocity_ratio <= 1.0 + 1e-6 and report.max_torque_ratio <= 1.0 + 1e-6


def test_the_ait_worker_s_cpu_is_reported_and_counted_in_the_plan_s_cpu(
    robot, blocked, blocked_plan, monkeypatch
) -> None:
    """AIT* searches in a worker process, whose CPU time ``process_time`` of the planning process misses:
    the planner reports it (``child_cpu_s``) and the host adds it to the plan's CPU."""
    from celltool.evaluate import EvalJob, RobotSpec, child_cpu, evaluate
    from celltool.robot import DEFAULT_COMPOSITION

    result, _ = blocked_plan
    assert result.stats["child_cpu_s"] > 0.0
    # in the planning process itself there is no worker to count
    inside, _ = _plan(
        robot, blocked, OMPL10Options(preset="paper", ik=IK, ait=AIT.model_copy(update={"in_process": True}))
    )
    assert inside.ok and inside.stats["child_cpu_s"] == 0.0
    # the host's plan CPU includes it: a plan whose helpers report 1000 s costs over 1000 s
    from celltool.scenarios import resolve_scene

    real = OMPL10Planner.plan

    def with_helpers(self, problem, options, *, context):
        out = real(self, problem, options, context=context)
        out.stats["child_cpu_s"] = 1000.0
        return out

    monkeypatch.setattr(OMPL10Planner, "plan", with_helpers)
    job = EvalJob(
        robot=RobotSpec(composition=DEFAULT_COMPOSITION),
        scene=resolve_scene("palletization:simple", seed=3, boxes=1).to_dict(),
        planner="ompl10",
        options={"ik": {"n_seeds": 16}, "max_nodes": 2, "ait": {"iterations": 200}},
        seed=3,
    )
    outcome = evaluate(job)
    assert outcome.stats["child_cpu_s"] == 1000.0 and outcome.cpu_s >= 1000.0
    assert child_cpu({"child_cpu_s": 2.5}) == 2.5
    assert child_cpu({}) == 0.0 and child_cpu({"child_cpu_s": float("nan")}) == 0.0
    assert child_cpu({"child_cpu_s": "x"}) == 0.0 and child_cpu({"child_cpu_s": -1.0}) == 0.0


def test_the_same_seed_gives_the_same_plan(robot, blocked, blocked_plan) -> None:
    first, _ = blocked_plan
    again, _ = _plan(robot, blocked, OMPL10Options(preset="paper", ik=IK, ait=AIT))
    assert again.cost == first.cost
    assert again.segments == first.segments
    assert again.stats["connection"] == first.stats["connection"]
    t = np.linspace(0.0, first.cost, 300)
    for x, y in zip(first.trajectory.sample(t), again.trajectory.sample(t), strict=True):
        np.testing.assert_array_equal(x, y)
    other, _ = _plan(robot, blocked, OMPL10Options(preset="paper", ik=IK, ait=AIT), seed=4)
    assert other.ok and other.cost != first.cost


def test_the_former_behaviour_is_reachable_by_options(robot, blocked, blocked_plan) -> None:
    """``direct=false``, AIT*'s first solution, no simplification: the planner's version-1 behaviour."""
    old = OMPL10Options(
        preset="paper",
        ik=IK,
        direct=False,
        ait=AITOptions(iterations=AIT.iterations, stop_at_first_solution=True, simplify=False),
    )
    result, ctx = _plan(robot, blocked, old)
    assert result.ok, result.message
    assert result.stats["connection"] == ["ait-first"] and result.stats["simplified"] == [False]
    assert result.stats["direct_tried"] == 0
    assert result.stats["ait_stopped_by"] == ["first-solution"]
    assert result.stats["ait_iterations"][0] < AIT.iterations
    assert validate_trajectory(result.trajectory, ctx.checker(0)).ok
    new, _ = blocked_plan
    assert new.cost < result.cost  # the whole budget and the shortcuts give a faster motion

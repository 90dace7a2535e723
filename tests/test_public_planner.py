"""A planner plugin written from the public names only, planned with through the real ``celltool plan``.

The plugin below imports nothing of celltool but ``celltool``, ``celltool.api`` and
``celltool.hookspecs`` (checked), gets its IK nodes and its random numbers from the plan context the
host passes, returns a trajectory of its own implementing ``celltool.Trajectory``, and assembles the
result with the context's ``EdgeEvaluation`` / ``result``.
"""

from __future__ import annotations

import ast
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from celltool.results import read_results
from celltool.robot import DEFAULT_COMPOSITION, resolve_robot

PLUGIN = '''
"""rest-to-rest: straight joint-space lines between IK nodes, each timed time-optimally along the line."""

from __future__ import annotations

import numpy as np

from celltool import EdgeEvaluation, MotionProblem, MotionResult, Options, PlanContext, hookimpl
from celltool.api import Status
from celltool.hookspecs import Register


class RestToRestOptions(Options):
    """``speed``: fraction of the joint velocity and acceleration limits used (0, 1]."""

    speed: float = 1.0


class LineMotion:
    """A rest-to-rest straight line from q0 to q1 (implements celltool.Trajectory)."""

    def __init__(self, q0: np.ndarray, q1: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        self.q0 = np.asarray(q0, dtype=float)
        self.dq = np.asarray(q1, dtype=float) - self.q0
        moving = np.abs(self.dq) > 0
        self.V = float(np.min(v[moving] / np.abs(self.dq[moving]))) if moving.any() else np.inf
        self.A = float(np.min(a[moving] / np.abs(self.dq[moving]))) if moving.any() else np.inf
        if not moving.any():
            self._T, self._tb = 0.0, 0.0
        elif self.V * self.V / self.A >= 1.0:  # triangular profile in the path parameter s
            self._tb = float(np.sqrt(1.0 / self.A))
            self.V = self.A * self._tb
            self._T = 2.0 * self._tb
        else:
            self._tb = self.V / self.A
            self._T = 1.0 / self.V + self.V / self.A

    @property
    def duration(self) -> float:
        return self._T

    @property
    def nq(self) -> int:
        return int(self.q0.shape[0])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.clip(np.asarray(t, dtype=float), 0.0, self._T)
        if self._T == 0.0:
            s, sd, sdd = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        else:
            A, V, tb, T = self.A, self.V, self._tb, self._T
            up, down = t < tb, t > T - tb
            s = np.where(up, 0.5 * A * t**2, np.where(down, 1.0 - 0.5 * A * (T - t) ** 2, 0.5 * A * tb**2 + V * (t - tb)))
            sd = np.where(up, A * t, np.where(down, A * (T - t), V))
            sdd = np.where(up, A, np.where(down, -A, 0.0))
        return (
            self.q0[None, :] + s[:, None] * self.dq[None, :],
            sd[:, None] * self.dq[None, :],
            sdd[:, None] * self.dq[None, :],
        )


class RestToRestPlanner:
    name = "rest-to-rest"
    version = "1"
    Options = RestToRestOptions

    def plan(self, problem: MotionProblem, options: Options, *, context: PlanContext) -> MotionResult:
        if not isinstance(options, RestToRestOptions):
            raise TypeError("rest-to-rest needs its RestToRestOptions")
        robot = problem.robot
        v = np.asarray(robot.v_max, dtype=float) * options.speed
        a = np.asarray(robot.a_max, dtype=float) * options.speed
        nodes = [context.ik(i) for i in range(problem.scene.n_poses)]
        for i, Q in enumerate(nodes):
            if Q.shape[0] == 0:
                return context.no_solution(f"task pose {i} has no IK node", {"planner": self.name})
        # the start node is drawn from the context's generator: the plan seed decides it
        start = nodes[0][int(context.rng(self.name, "start").integers(nodes[0].shape[0]))]
        q = start
        segments = []
        for Q in nodes[1:]:
            q_next = Q[int(np.argmin(np.linalg.norm(Q - q, axis=1)))]
            line = LineMotion(q, q_next, v, a)
            ev = EdgeEvaluation(T=line.duration, cost=line.duration, n_c=0, valid=True, trajectory=line, stage="line")
            segments.append((ev, q))
            q = q_next
        result = context.result(segments, start, {"planner": self.name, "plan_seed": context.seed})
        assert result.status is Status.OK
        return result


@hookimpl
def celltool_register_planners(register: Register) -> None:
    register(RestToRestPlanner)
'''

SCENE = ["--scenario", "palletization:simple", "--seed", "3", "--boxes", "2"]


@pytest.fixture
def public_planner(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "plugin"
    folder.mkdir()
    path = folder / "public_planner.py"
    path.write_text(textwrap.dedent(PLUGIN), encoding="utf-8")
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "public_planner")
    return path


def test_the_plugin_uses_only_the_public_names(public_planner: Path) -> None:
    tree = ast.parse(public_planner.read_text(encoding="utf-8"))
    used = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    used |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert {m for m in used if m.startswith("celltool")} == {"celltool", "celltool.api", "celltool.hookspecs"}


def _line_time(dq: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    moving = np.abs(dq) > 0
    V = float(np.min(v[moving] / np.abs(dq[moving])))
    A = float(np.min(a[moving] / np.abs(dq[moving])))
    return 2.0 * math.sqrt(1.0 / A) if V * V / A >= 1.0 else 1.0 / V + V / A


def test_a_public_planner_plans_through_celltool_plan(run_cli, public_planner, tmp_path: Path) -> None:
    listed = run_cli(["plugins", "--json"])
    assert listed.code == 0, listed.err
    entry = [c for c in json.loads(listed.out) if c["name"] == "rest-to-rest"]
    assert entry == [
        {"kind": "planner", "name": "rest-to-rest", "version": "1", "origin": "module public_planner",
         "plugin": "public_planner"}
    ]  # fmt: skip

    out = tmp_path / "plan.h5"
    args = ["plan", *SCENE, "--planner", "rest-to-rest", "-o", "speed=0.5", "--json"]
    first = run_cli([*args, "--out", str(out)])
    assert first.code == 0, first.err
    summary = json.loads(first.out)
    assert summary["status"] == "ok" and summary["planner"] == "rest-to-rest"
    # the planner ran with the context the host built: its seed is the plan seed
    assert summary["stats"]["plan_seed"] == 3 and summary["seed"] == 3
    assert len(summary["segments"]) == 3
    assert summary["cost"] == pytest.approx(sum(summary["segments"]), rel=1e-12)

    plan = read_results(out).plans[0]
    robot = resolve_robot(DEFAULT_COMPOSITION)
    v, a = 0.5 * np.asarray(robot.v_max), 0.5 * np.asarray(robot.a_max)
    expected = [_line_time(plan.waypoints[k + 1] - plan.waypoints[k], v, a) for k in range(3)]
    np.testing.assert_allclose(plan.segments, expected, rtol=1e-9)
    # the stored trajectory is the planner's own lines: it starts and ends at rest at the waypoints
    np.testing.assert_allclose(plan.q[0], plan.waypoints[0], atol=1e-9)
    np.testing.assert_allclose(plan.q[-1], plan.waypoints[-1], atol=1e-9)
    assert np.all(np.abs(plan.qd) <= v * (1 + 1e-9))

    again = run_cli(args)
    assert again.code == 0, again.err
    assert json.loads(again.out)["cost"] == summary["cost"]  # same seed, same plan


def test_an_unknown_option_of_the_public_planner_is_a_usage_error(run_cli, public_planner) -> None:
    res = run_cli(["plan", *SCENE, "--planner", "rest-to-rest", "-o", "sped=0.5"])
    assert res.code == 2
    assert "unknown option 'sped'" in res.err and "speed" in res.err

"""HDF5 result files: round trip, provenance, refusal to overwrite, corrupt files, a writer killed."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import textwrap
from datetime import datetime
from pathlib import Path

import h5py
import numpy as np
import pytest

import celltool
from celltool.api import MotionResult, Status
from celltool.errors import ResultFileError, UsageError
from celltool.results import SCHEMA_VERSION, PlanRecord, ResultWriter, read_results, sample_trajectory

TESTS_DIR = Path(__file__).resolve().parent
SCENE = {"obstacles": [{"name": "floor", "size": [5.0, 5.0, 0.05]}], "poses": [{"name": "pick 1"}]}
ROBOT = {"composition": "base-j1-l1-j2-tool", "modules": ["base", "j1"]}
REQUEST = {"planner": "spline", "seed": 7, "scenario": "palletization:simple"}


class SineTrajectory:
    """q_j(t) = sin(t + j): a smooth analytic motion with nq joints over [0, duration]."""

    def __init__(self, duration: float, nq: int = 3) -> None:
        self.duration = duration
        self.nq = nq

    def sample(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)[:, None] + np.arange(self.nq)
        return np.sin(t), np.cos(t), -np.sin(t)


def make_record(i: int, n: int = 50, nq: int = 3) -> PlanRecord:
    t = np.linspace(0.0, 1.0 + i, n)
    q = np.outer(t, np.arange(1.0, nq + 1)) + i
    return PlanRecord(
        planner="spline",
        planner_version="1.2",
        options={"iterations": 100 + i, "tol": 1e-6},
        seed=i,
        status="ok",
        cost=1.0 + i,
        wall_time_s=0.5 * i,
        stats={"vpsto_runs": i, "visited_nodes": [1, 2]},
        message="",
        segments=np.array([0.25, 0.75 + i]),
        waypoints=np.arange(3.0 * nq).reshape(3, nq) + i,
        t=t,
        q=q,
        qd=np.gradient(q, axis=0),
        qdd=np.zeros_like(q),
        segment_start=np.array([0, n // 4]),
    )


def assert_same(a: PlanRecord, b: PlanRecord) -> None:
    for key in ("planner", "planner_version", "options", "seed", "status", "wall_time_s", "stats", "message"):
        assert getattr(a, key) == getattr(b, key), key
    assert a.cost == b.cost or (math.isinf(a.cost) and math.isinf(b.cost))
    for key in ("segments", "waypoints", "t", "q", "qd", "qdd", "segment_start"):
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            np.testing.assert_allclose(x, y, rtol=0, atol=0, err_msg=key)


def test_round_trip_with_provenance(tmp_path):
    path = tmp_path / "run.h5"
    failed = PlanRecord(
        planner="astar",
        planner_version="3",
        status="no solution",
        cost=math.inf,
        message="pose 2 unreachable",
    )
    provenance = [
        {
            "kind": "planner",
            "name": "spline",
            "version": "1.2",
            "origin": "builtin",
            "plugin": "planner_spline",
        }
    ]
    with ResultWriter(
        path,
        command=["celltool", "plan", "--seed", "7", "-o", "run 1.h5"],
        request=REQUEST,
        plugins=provenance,
    ) as out:
        out.write_inputs(scene=SCENE, robot=ROBOT)
        names = [out.add_plan(make_record(0)), out.add_plan(failed), out.add_plan(make_record(2))]
    assert names == ["0000", "0001", "0002"]

    result = read_results(path)
    assert result.schema_version == SCHEMA_VERSION
    assert result.attrs["celltool_version"] == celltool.__version__
    assert result.attrs["command"] == "celltool plan --seed 7 -o 'run 1.h5'"
    assert result.attrs["request"] == REQUEST
    assert result.attrs["plugins"] == provenance
    assert datetime.fromisoformat(result.attrs["created"]).tzinfo is not None
    assert result.inputs == {"scene": SCENE, "robot": ROBOT}
    assert [p.name for p in result.plans] == names and result.incomplete == []
    assert_same(result.plans[0], make_record(0))
    assert_same(result.plans[1], failed)
    assert_same(result.plans[2], make_record(2))
    assert result.plans[1].seed is None and not result.plans[1].has_trajectory

    # the layout is the documented one, readable with plain h5py
    with h5py.File(path, "r") as f:
        assert f["plans/0000/trajectory/q"].shape == (50, 3)
        assert f["plans/0000"].attrs["planner"] == "spline"
        assert json.loads(f["inputs/scene"][()]) == SCENE


def test_existing_file_is_not_overwritten_unless_asked(tmp_path):
    path = tmp_path / "run.h5"
    with ResultWriter(path, command="celltool plan", request=REQUEST) as out:
        out.add_plan(make_record(0))
    with (
        pytest.raises(UsageError, match="exists"),
        ResultWriter(path, command="celltool plan", request=REQUEST),
    ):
        pass
    assert len(read_results(path).plans) == 1
    with ResultWriter(path, command="celltool plan", request={}, overwrite=True) as out:
        out.add_plan(make_record(5))
    plans = read_results(path).plans
    assert len(plans) == 1 and plans[0].seed == 5


def test_unreadable_files_raise_one_line_errors(tmp_path):
    with pytest.raises(ResultFileError, match="does not exist"):
        read_results(tmp_path / "absent.h5")
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4)
    with pytest.raises(ResultFileError, match="not a readable HDF5 file") as info:
        read_results(garbage)
    assert "\n" not in str(info.value).strip()
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    with pytest.raises(ResultFileError, match="not a celltool result file"):
        read_results(foreign)
    future = tmp_path / "future.h5"
    with ResultWriter(future, command="x", request={}):
        pass
    with h5py.File(future, "a") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(ResultFileError, match=f"schema version {SCHEMA_VERSION + 1}"):
        read_results(future)
    broken = tmp_path / "broken.h5"
    with ResultWriter(broken, command="x", request={}) as out:
        out.add_plan(make_record(0))
    with h5py.File(broken, "a") as f:
        del f["plans/0000/segments"]
    with pytest.raises(ResultFileError, match="corrupt"):
        read_results(broken)


def test_incomplete_record_is_skipped(tmp_path):
    path = tmp_path / "run.h5"
    with ResultWriter(path, command="x", request={}) as out:
        out.add_plan(make_record(0))
    with h5py.File(path, "a") as f:  # what a writer killed inside add_plan can leave
        f["plans"].create_group("0001").attrs["planner"] = "spline"
    result = read_results(path)
    assert [p.name for p in result.plans] == ["0000"] and result.incomplete == ["0001"]


def test_sample_trajectory_grid_starts_each_segment():
    traj = SineTrajectory(duration=2.5)
    t, q, qd, qdd, starts = sample_trajectory(traj, [1.0, 0.3, 1.2], dt=0.1)
    np.testing.assert_allclose(t[starts], [0.0, 1.0, 1.3], atol=1e-12)
    assert t[0] == 0.0 and t[-1] == 2.5 and np.all(np.diff(t) > 0) and np.diff(t).max() <= 0.1 + 1e-12
    expected = np.sin(t[:, None] + np.arange(3))
    np.testing.assert_allclose(q, expected, atol=1e-12)
    np.testing.assert_allclose(qd, np.cos(t[:, None] + np.arange(3)), atol=1e-12)
    assert q.shape == qd.shape == qdd.shape == (len(t), 3)


def test_record_from_motion_result():
    result = MotionResult(
        status=Status.OK,
        cost=2.0,
        segments=[0.5, 1.5],
        waypoints=np.zeros((3, 3)),
        trajectory=SineTrajectory(duration=2.0),
        stats={"evaluated_edges": np.int64(12)},
    )
    record = PlanRecord.from_result(
        result, planner="spline", planner_version="1", options={"b": 1}, seed=3, dt=0.05
    )
    assert (record.status, record.cost, record.stats, record.seed) == ("ok", 2.0, {"evaluated_edges": 12}, 3)
    np.testing.assert_allclose(record.t[record.segment_start], [0.0, 0.5])
    none = PlanRecord.from_result(MotionResult.no_solution("unreachable"), planner="a", planner_version="1")
    assert none.status == "no solution" and math.isinf(none.cost) and none.t is None


WRITER_SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, sys.argv[2])
    from test_results import make_record
    from celltool.results import ResultWriter

    with ResultWriter(sys.argv[1], command="celltool plan", request={"test": "sigkill"}) as out:
        out.write_inputs(scene={"poses": []}, robot={"composition": "x"})
        i = 0
        while True:
            out.add_plan(make_record(i, n=20000, nq=6))
            print(i, flush=True)
            i += 1
    """
)


@pytest.mark.parametrize("kill_after", [3, 8])
def test_writer_killed_with_sigkill_leaves_readable_file(tmp_path, kill_after):
    path = tmp_path / "killed.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(path), str(TESTS_DIR)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        finished = -1
        while finished < kill_after - 1:
            line = proc.stdout.readline()
            assert line, "writer process ended early"
            finished = int(line)
        proc.send_signal(signal.SIGKILL)  # most likely while the next record is being written
    finally:
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    result = read_results(path)
    assert len(result.plans) >= kill_after
    for plan in result.plans:
        assert_same(plan, make_record(int(plan.name), n=20000, nq=6))
    assert result.inputs["robot"] == {"composition": "x"}

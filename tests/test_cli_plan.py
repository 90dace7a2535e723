"""``celltool plan``, ``show`` and ``render`` through the real command line boundary."""

from __future__ import annotations

import dataclasses
import json
import math

import h5py
import numpy as np
import pytest
from celltool_plugins.planner_spline import SplinePlanner

from celltool.errors import ExitCode, OptionsError
from celltool.overrides import parse_overrides, parse_value, planner_options
from celltool.results import read_results
from celltool.scenarios import resolve_scene
from celltool.scene import build_task_poses

#: Reduced spline settings (see docs/planners.md) so one plan takes a few seconds.
QUICK = [
    "-o", "ik.n_seeds=16",
    "-o", "max_nodes=3",
    "-o", "stage1.n_eval=30",
    "-o", "stage1.pop_size=12",
    "-o", "stage1.max_iter=15",
    "-o", "stage2.n_eval=30",
    "-o", "stage2.pop_size=12",
    "-o", "stage2.max_iter=20",
]  # fmt: skip
SCENE = ["--scenario", "palletization:simple", "--seed", "3", "--boxes", "1"]


def test_parse_value_reads_json_or_keeps_the_string() -> None:
    assert parse_value("3") == 3
    assert parse_value("0.5") == 0.5
    assert parse_value("true") is True
    assert parse_value("null") is None
    assert parse_value("[1, 2]") == [1, 2]
    assert parse_value("min-time") == "min-time"


def test_overrides_nest_dotted_keys_and_keep_nested_defaults() -> None:
    over = parse_overrides(["stage2.max_iter=300", "sort=min-time"], SplinePlanner.Options, "spline")
    assert over == {"stage2": {"max_iter": 300}, "sort": "min-time"}
    opts = planner_options(SplinePlanner, ["stage2.max_iter=300", "ik.n_seeds=8"])
    assert opts.stage2.max_iter == 300
    # The other stage-2 values keep the planner's defaults, not VP-STO's generic ones.
    assert opts.stage2.pop_size == SplinePlanner.Options().stage2.pop_size
    assert opts.stage1 == SplinePlanner.Options().stage1
    assert opts.ik.n_seeds == 8
    with pytest.raises(OptionsError, match=r"unknown option 'stage2.bogus'.*stage2.max_iter"):
        parse_overrides(["stage2.bogus=1"], SplinePlanner.Options, "spline")
    with pytest.raises(OptionsError, match=r"unknown option 'bogus'.*stage1"):
        parse_overrides(["bogus=1"], SplinePlanner.Options, "spline")
    with pytest.raises(OptionsError, match="KEY=VALUE"):
        parse_overrides(["max_nodes"], SplinePlanner.Options, "spline")
    with pytest.raises(OptionsError, match="max_nodes"):
        planner_options(SplinePlanner, ["max_nodes=0"])


def test_plan_json_out_show_and_a_cached_repeat(run_cli, tmp_path) -> None:
    out = tmp_path / "run.h5"
    first = run_cli(["plan", *SCENE, "--planner", "spline", *QUICK, "--out", str(out), "--json"])
    assert first.code == 0, first.err
    data = json.loads(first.out)
    for key in ("status", "cost", "segments", "wall_time_s", "cache", "out", "stats"):
        assert key in data
    assert data["status"] == "ok"
    assert len(data["segments"]) == 1
    assert data["cost"] == pytest.approx(sum(data["segments"]), rel=1e-12)
    assert data["cache"]["misses"] > 0 and data["out"] == str(out)

    rf = read_results(out)
    assert rf.inputs["scene"]["boxes"] and rf.inputs["robot"]["kind"] == "composition"
    (rec,) = rf.plans
    assert rec.planner == "spline" and rec.status == "ok"
    assert rec.options["stage2"]["max_iter"] == 20 and rec.options["max_nodes"] == 3
    assert rec.cost == pytest.approx(data["cost"], rel=1e-12)
    # Uniform samples, the segment boundaries and the end included, consistent with the segments.
    assert rec.t[0] == 0.0 and rec.t[-1] == pytest.approx(rec.cost, rel=1e-12)
    assert np.all(np.diff(rec.t) > 0) and np.max(np.diff(rec.t)) <= 0.01 + 1e-12
    assert rec.q.shape == rec.qd.shape == rec.qdd.shape == (len(rec.t), 6)
    np.testing.assert_allclose(rec.q[0], rec.waypoints[0], atol=1e-9)
    np.testing.assert_allclose(rec.q[-1], rec.waypoints[-1], atol=1e-6)
    # Velocities are the derivative of the positions.
    dq = np.gradient(rec.q, rec.t, axis=0)
    assert np.max(np.abs(dq[1:-1] - rec.qd[1:-1])) < 0.05

    again = run_cli(["plan", *SCENE, "--planner", "spline", *QUICK, "--json"])
    assert again.code == 0, again.err
    data2 = json.loads(again.out)
    assert data2["cache"]["hits"] > 0 and data2["cache"]["misses"] == 0
    assert data2["cost"] == data["cost"] and data2["segments"] == data["segments"]

    shown = run_cli(["show", str(out)])
    assert shown.code == 0, shown.err
    assert "spline" in shown.out and "ok" in shown.out and f"{data['cost']:.4f}" in shown.out
    shown_json = json.loads(run_cli(["show", str(out), "--json"]).out)
    assert shown_json["plans"][0]["segments"] == data["segments"]
    assert shown_json["scene"]["boxes"] == 1

    table = run_cli(["plan", *SCENE, "--planner", "spline", *QUICK])
    assert table.code == 0
    assert "pick 1" in table.out and "place 1" in table.out and "total cost" in table.out
    assert "0 misses" in table.out  # served from the cache again

    # The file is never overwritten by accident.
    clash = run_cli(["plan", *SCENE, "--planner", "spline", *QUICK, "--out", str(out)])
    assert clash.code == ExitCode.USAGE and "exists" in clash.err and len(clash.err_lines) == 1


def test_render_writes_a_gif(run_cli, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "egl")
    out = tmp_path / "run.h5"
    assert run_cli(["plan", *SCENE, "--planner", "spline", *QUICK, "--out", str(out)]).code == 0
    gif = tmp_path / "motion.gif"
    res = run_cli(["render", str(out), "-o", str(gif), "--fps", "4", "--width", "64", "--height", "48"])
    assert res.code == 0, res.err
    from PIL import Image

    with Image.open(gif) as im:
        assert im.size == (64, 48)
        assert im.n_frames >= 2


def test_an_unreachable_pose_exits_with_no_solution(run_cli, tmp_path) -> None:
    scene = resolve_scene("palletization:simple", seed=3, boxes=1)
    box = scene.boxes[0]
    place = np.array(box.place_pose)
    place[0, 3] += 5.0  # 5 m further out: beyond the reach of the arm
    boxes = [dataclasses.replace(box, place_pose=place)]
    poses = build_task_poses(boxes, scene.clearance)
    path = tmp_path / "far.json"
    dataclasses.replace(scene, boxes=boxes, poses=poses).save(path)
    out = tmp_path / "far.h5"
    res = run_cli(
        ["plan", "--scene", str(path), "--planner", "astar", "-o", "max_nodes=2", "--out", str(out), "--json"]
    )
    assert res.code == ExitCode.NO_SOLUTION == 3
    data = json.loads(res.out)
    assert data["status"] == "no solution" and data["cost"] is None and data["segments"] == []
    assert "place 1" in data["message"]
    (rec,) = read_results(out).plans
    assert rec.status == "no solution" and math.isinf(rec.cost) and not rec.has_trajectory


@pytest.mark.parametrize(
    ("args", "code", "needle"),
    [
        (["plan", *SCENE, "--planner", "nope"], ExitCode.USAGE, "nope"),
        (["plan", *SCENE, "-o", "bogus=1"], ExitCode.USAGE, "known:"),
        (["plan", *SCENE, "-o", "stage2.bogus=1"], ExitCode.USAGE, "stage2.max_iter"),
        (["plan", *SCENE, "--planner", "astar", "-o", "heuristic=fast"], ExitCode.USAGE, "heuristic"),
        (["plan", "--scenario", "palletization:simple"], ExitCode.USAGE, "--seed"),
        (["plan", "--scene", "missing.json"], ExitCode.INPUT, "missing.json"),
    ],
)
def test_bad_input_is_one_line_and_an_exit_code(run_cli, args, code, needle) -> None:
    res = run_cli(args)
    assert res.code == code, res.err
    assert len(res.err_lines) == 1 and needle in res.err
    assert "Traceback" not in res.err


def test_show_and_render_reject_bad_files(run_cli, tmp_path) -> None:
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an hdf5 file")
    for args in (["show", str(junk)], ["render", str(junk), "-o", str(tmp_path / "x.gif")]):
        res = run_cli(args)
        assert res.code == ExitCode.RESULTS and len(res.err_lines) == 1 and "junk.h5" in res.err
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.attrs["format"] = "something-else"
    res = run_cli(["show", str(foreign)])
    assert res.code == ExitCode.RESULTS and "not a celltool result file" in res.err


def test_show_summarizes_a_study_file_per_variant(run_cli, tmp_path) -> None:
    from report_fixtures import write_study_file

    path = tmp_path / "study.h5"
    write_study_file(path)  # 3 samples; spline has one run without a motion
    shown = run_cli(["show", str(path)])
    assert shown.code == 0, shown.err
    assert "samples     3 (3 generated environments); 3 of them with plans stored" in shown.out
    cells = {}
    for line in shown.out.splitlines():
        parts = [p.strip() for p in line.split("│")]
        if len(parts) == 7:  # a row of the per-variant table
            cells[parts[1]] = parts[2:6]
    assert cells["near-optimal"] == ["3", "3", "3.0000", "-"]  # the fixture records no CPU times
    assert cells["spline"] == ["6", "5", "3.0000", "-"] and cells["ompl10"] == ["6", "6", "3.3000", "-"]
    got = json.loads(run_cli(["show", str(path), "--json"]).out)["study"]
    by = {r["variant"]: r for r in got["by_variant"]}
    assert [r["variant"] for r in got["by_variant"]] == ["near-optimal", "spline", "ompl10"]
    assert (by["near-optimal"]["plans"], by["near-optimal"]["motions"]) == (3, 3)
    assert (by["spline"]["plans"], by["spline"]["motions"]) == (6, 5)
    assert by["spline"]["median_cost"] == pytest.approx(3.0)  # of 2.2, 2.4, 3.3, 3.0, 4.4
    assert by["ompl10"]["median_cost"] == pytest.approx(3.3)  # of 2.5, 2.0, 3.0, 3.6, 4.8, 4.0
    assert got["samples_planned"] == 3 and got["repeats"] == 2
    assert "plan 0000" not in shown.out and "--plans lists every plan" in shown.out
    listed = run_cli(["show", str(path), "--plans"])
    assert listed.code == 0 and "plan 0000" in listed.out and "plan 0014" in listed.out


def test_show_gives_a_studys_metrics_over_its_complete_samples(run_cli, tmp_path) -> None:
    """A running study (one plan of sample 1 not stored yet): O, T, R and C over samples 0 and 2, with
    the study's estimators; the finished study: over all three."""
    from report_fixtures import STUDY_REF, STUDY_REF_T, STUDY_VAR, STUDY_VAR_T, write_study_file

    from celltool.metrics import consistency, optimality, robustness, time_gain

    partial = tmp_path / "running.h5"
    write_study_file(partial, leave_out=frozenset({(1, "ompl10", 1)}))
    shown = run_cli(["show", str(partial)])
    assert shown.code == 0, shown.err
    assert "over the 2 of 3 samples with every plan stored so far" in shown.out
    got = json.loads(run_cli(["show", str(partial), "--json"]).out)["study"]["metrics"]
    assert (got["samples"], got["complete_samples"], got["complete"]) == (3, 2, [0, 2])
    by = {r["variant"]: r for r in got["variants"]}
    assert list(by) == ["spline", "ompl10"]
    used = [0, 2]
    for name in ("spline", "ompl10"):
        runs = STUDY_VAR[name][used]
        want_o = optimality(STUDY_REF[used], runs[:, 0]).value
        want_r = robustness(STUDY_REF[used], runs[:, 0]).value
        want_t = time_gain(STUDY_REF_T[used], STUDY_VAR_T[name][used]).value
        want_c = consistency(list(runs)).value
        row = by[name]
        assert row["optimality"]["value"] == pytest.approx(want_o, rel=1e-12)
        assert row["robustness"]["value"] == pytest.approx(want_r, rel=1e-12)
        assert row["time_gain"]["value"] == pytest.approx(want_t, rel=1e-12)
        assert row["consistency"]["value"] == pytest.approx(want_c, rel=1e-12)
        assert row["optimality"]["n_total"] == 2
        ci = row["optimality"]["interval"]
        assert (
            ci["low"] <= row["optimality"]["value"] + 1e-12
            and ci["high"] >= row["optimality"]["value"] - 1e-12
        )
    # spline has no motion on sample 2: O over one sample, R counts the miss
    assert by["spline"]["optimality"]["n"] == 1 and by["spline"]["robustness"]["value"] == pytest.approx(0.5)
    assert got["notes"] and "1 of 3 samples lack a stored plan" in got["notes"][0]
    # the intervals are seeded by the study's seed: the same figures twice
    again = json.loads(run_cli(["show", str(partial), "--json"]).out)["study"]["metrics"]
    assert again == got

    full = tmp_path / "done.h5"
    write_study_file(full)
    done = json.loads(run_cli(["show", str(full), "--json"]).out)["study"]["metrics"]
    assert done["complete_samples"] == 3 and done["notes"] == []
    spline = {r["variant"]: r for r in done["variants"]}["spline"]
    assert spline["consistency"]["value"] == pytest.approx(consistency(list(STUDY_VAR["spline"])).value)
    assert "over the 3 of 3 samples with every plan stored" in run_cli(["show", str(full)]).out

    started = tmp_path / "started.h5"
    write_study_file(started, leave_out=frozenset((s, "spline", 1) for s in range(3)))
    none = run_cli(["show", str(started)])
    assert none.code == 0 and "metrics     none yet: no sample has every plan of the study stored" in none.out
    assert json.loads(run_cli(["show", str(started), "--json"]).out)["study"]["metrics"]["variants"] == []

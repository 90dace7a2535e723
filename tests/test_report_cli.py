"""`celltool report` on files written by the real commands: a small `celltool metrics --out` study (which
names the report command at its end) and a small `celltool plan --out`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_fixtures import population_file, study_flags
from test_metrics import OPTIONS, SEED
from test_report import check_figures, lines

from celltool.report import build_report
from celltool.robot import DEFAULT_COMPOSITION_5AXIS


@pytest.mark.slow
def test_report_of_a_real_metrics_study(run_cli, tmp_path) -> None:
    population = population_file(tmp_path)
    out = tmp_path / "study.h5"
    res = run_cli(
        [
            "metrics",
            "--population",
            str(population),
            "--seed",
            str(SEED),
            "--compositions",
            DEFAULT_COMPOSITION_5AXIS,
            "--variants",
            "spline",
            *study_flags(OPTIONS),
            "--out",
            str(out),
        ]
    )
    assert res.code == 0, res.err
    assert res.err_lines[-1] == f"celltool: report: celltool report {out} -o {tmp_path / 'study.html'}"
    r = run_cli(["report", str(out), "-o", str(tmp_path / "study.html"), "--plan", "1"])
    assert r.code == 0, r.err
    report = build_report(out, plan=1)
    check_figures(tmp_path / "study.html", report)
    ids = {f.id for f in report.figures}
    assert {"study-metrics", "study-times", "plan-0001-q", "plan-0001-tau"} <= ids
    data = json.loads(run_cli(["show", str(out), "--json"]).out)
    costs = {p["planner"]: p["cost"] for p in data["plans"]}
    o = report.figure("study-metrics").data["values"]["O"]["spline"]
    assert o == pytest.approx((costs["spline"] - costs["near-optimal"]) / costs["near-optimal"], abs=1e-12)
    # the plan's scene is regenerated from the population file: torques carry the box
    assert not any("scene:" in n for n in report.notes)


@pytest.mark.slow
def test_report_of_a_real_plan(run_cli, tmp_path) -> None:
    out = tmp_path / "plan.h5"
    res = run_cli(
        [
            "--no-cache",
            "plan",
            "--scenario",
            "palletization:simple",
            "--seed",
            "3",
            "--boxes",
            "1",
            "--planner",
            "spline",
            "-o",
            "ik.n_seeds=16",
            "-o",
            "max_nodes=2",
            "-o",
            "stage1.max_iter=10",
            "-o",
            "stage2.max_iter=30",
            "--out",
            str(out),
        ]
    )
    assert res.code == 0, res.err
    r = run_cli(["report", str(out), "--png", str(tmp_path / "png")])
    assert r.code == 0, r.err
    report = build_report(out)
    check_figures(tmp_path / "plan.html", report)
    data = json.loads(run_cli(["show", str(out), "--json"]).out)
    seg = report.figure("plan-0000-segments").data
    np.testing.assert_allclose(seg["durations"], data["plans"][0]["segments"])
    assert np.all(seg["durations"] >= seg["lower_bounds"] * (1 - 1e-6))  # no motion beats the bound
    qd = report.figure("plan-0000-qd")
    assert len(lines(qd.figure, "segment-boundary")) == 0  # one box, two poses: one segment
    assert (tmp_path / "png" / "plan-0000-scene.png").stat().st_size > 1000

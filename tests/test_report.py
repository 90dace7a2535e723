"""`celltool report`: HTML reports of plan, study and elimination result files.

Each kind is built from a small file (see report_fixtures.py) and checked for its figures (embedded PNG
data of the expected size with non-blank pixels) and for plotted data that matches the file.
"""

from __future__ import annotations

import base64
import io
import json
import math
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image
from report_fixtures import (
    ELIM_FUNNEL,
    SMALL,
    SMALL_B,
    STRETCH,
    STUDY_REF,
    STUDY_REF_T,
    STUDY_VAR,
    STUDY_VAR_T,
    WAYPOINTS,
    write_elimination_file,
    write_plan_file,
    write_study_file,
)

from celltool.report import build_report


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: dict[str, dict[str, str]] = {}
        self.tables: list[str] = []
        self.links: list[str] = []
        self.scripts = 0
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "img":
            self.images[a["id"]] = a
        elif tag == "table":
            self.tables.append(a.get("id", ""))
        elif tag in ("link", "script", "iframe"):
            self.scripts += 1
        if "href" in a:
            self.links.append(a["href"])

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def parse_page(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return page


def decode(img: dict[str, str]) -> np.ndarray:
    prefix = "data:image/png;base64,"
    assert img["src"].startswith(prefix)
    data = base64.b64decode(img["src"][len(prefix) :], validate=True)
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def check_figures(path: Path, report) -> _Page:
    """Every figure of the report is in the page as a PNG of its size with non-blank pixels."""
    page = parse_page(path)
    assert page.scripts == 0
    assert all(h.startswith("#") for h in page.links)  # nothing loaded from anywhere
    assert set(page.images) == {f.id for f in report.figures}
    for f in report.figures:
        img = page.images[f.id]
        assert img["alt"] == f.title
        pixels = decode(img)
        w, h = f.size_px
        assert pixels.shape == (h, w, 3)
        non_white = np.any(pixels < 245, axis=-1).mean()
        assert non_white > 0.01, f"{f.id} is blank"
        assert pixels.std() > 5.0
    return page


def lines(fig, gid: str) -> list:
    return [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid]


# ---------------------------------------------------------------------------------------- plans


@pytest.fixture(scope="module")
def plan_report(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    robot, scene, rec = write_plan_file(d / "plan.h5")
    report = build_report(d / "plan.h5", command="celltool report plan.h5")
    return d, robot, scene, rec, report


def test_plan_report_figures_and_html(plan_report, run_cli) -> None:
    d, robot, scene, rec, report = plan_report
    ids = [f.id for f in report.figures]
    assert ids == [f"plan-0000-{k}" for k in ("q", "qd", "qdd", "tau", "margin", "segments", "scene")]
    out = d / "report.html"
    r = run_cli(["report", str(d / "plan.h5"), "-o", str(out), "--png", str(d / "png")])
    assert r.code == 0, r.err
    page = check_figures(out, report)
    text = " ".join(page.text)
    for word in (
        "celltool plan --scenario palletization:simple",
        "celltool version",
        "spline",
        "report machine",
        "created",
    ):
        assert word in text
    assert "plugins-table" in page.tables
    for f in report.figures:
        png = np.asarray(Image.open(d / "png" / f"{f.id}.png").convert("RGB"))
        assert png.shape[:2] == f.size_px[::-1]


def test_plan_joint_figures_match_the_file_and_the_robot(plan_report) -> None:
    d, robot, scene, rec, report = plan_report
    nq = robot.nq
    n_seg = len(rec.segments)
    boundary_t = rec.t[rec.segment_start[1:]]
    for key, limit in (("qd", robot.v_max), ("qdd", robot.a_max), ("tau", robot.tau_max)):
        item = report.figure(f"plan-0000-{key}")
        fig = item.figure
        assert len(fig.axes) == nq
        for j, ax in enumerate(fig.axes):
            b = [ln for ln in ax.get_lines() if ln.get_gid() == "segment-boundary"]
            assert len(b) == n_seg - 1
            np.testing.assert_allclose(sorted(ln.get_xdata()[0] for ln in b), boundary_t)
            lim = sorted(ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_gid() == "limit")
            np.testing.assert_allclose(lim, [-limit[j], limit[j]])
        values = np.concatenate([ln.get_ydata() for ln in lines(fig, "value")])
        assert values.size == nq * len(rec.t)
    q_item = report.figure("plan-0000-q")
    np.testing.assert_allclose(np.stack([ln.get_ydata() for ln in lines(q_item.figure, "value")], 1), rec.q)
    # endless joints: no position limit drawn
    assert np.all(~np.isfinite(robot.q_lower)) and not lines(q_item.figure, "limit")
    # carried segments shaded: pick -> place
    assert len(q_item.data["carried"]) == sum(scene.carried_box(k) is not None for k in range(n_seg))


def test_plan_torques_are_rnea_with_the_carried_payload(plan_report) -> None:
    import pinocchio as pin

    d, robot, scene, rec, report = plan_report
    tau = report.figure("plan-0000-tau").data["values"]
    seg = np.clip(np.searchsorted(rec.segment_start, np.arange(len(rec.t)), side="right") - 1, 0, None)
    for i in (0, 5, rec.segment_start[1] + 3, len(rec.t) - 2):
        payload = scene.payload(int(seg[i]))
        model = robot.model if payload is None else robot.payload_model(payload)
        expected = pin.rnea(model, model.createData(), rec.q[i], rec.qd[i], rec.qdd[i])
        np.testing.assert_allclose(tau[i], expected, rtol=1e-9, atol=1e-9)
    # the box adds load on the carried segment: compare with the empty arm
    k = next(k for k in range(len(rec.segments)) if scene.carried_box(k) is not None)
    i = int(rec.segment_start[k]) + 2
    empty = pin.rnea(robot.model, robot.model.createData(), rec.q[i], rec.qd[i], rec.qdd[i])
    assert np.abs(tau[i] - empty).max() > 0.1


def test_plan_margins_and_segment_bounds(plan_report) -> None:
    from celltool.motion.bounds import min_time

    d, robot, scene, rec, report = plan_report
    seg = report.figure("plan-0000-segments")
    expected_lb = [
        min_time(b - a, robot.v_max, robot.a_max) for a, b in zip(WAYPOINTS[:-1], WAYPOINTS[1:], strict=True)
    ]
    np.testing.assert_allclose(seg.data["lower_bounds"], expected_lb, rtol=1e-9)
    np.testing.assert_allclose(seg.data["durations"] / seg.data["lower_bounds"], STRETCH, rtol=1e-9)
    bars = [p.get_height() for ax in seg.figure.axes for p in ax.patches if p.get_gid() == "duration"]
    np.testing.assert_allclose(bars, rec.segments)
    margin = report.figure("plan-0000-margin")
    # a synchronized trapezoid accelerates every moving joint at its full limit, and cruises below v_max
    np.testing.assert_allclose(margin.data["peaks"]["qdd"], 1.0, atol=1e-9)
    assert np.all(margin.data["peaks"]["qd"] < 1.0)
    assert np.all(margin.data["peaks"]["qd"] > 0.3)
    limit_lines = lines(margin.figure, "limit")
    line_panels = [ax for ax in margin.figure.axes if any(ln.get_gid() == "ratio" for ln in ax.get_lines())]
    assert [ax.get_ylabel() for ax in line_panels] == ["velocity", "torque"]  # endless joints: no position
    assert len(limit_lines) == len(line_panels) and all(ln.get_ydata()[0] == 1.0 for ln in limit_lines)
    # the acceleration: one strip per joint, coloured by the very ratios (time along x)
    (strips,) = [c for ax in margin.figure.axes for c in ax.collections if c.get_gid() == "ratio-strips"]
    np.testing.assert_allclose(
        np.asarray(strips.get_array()).reshape(robot.nq, -1).T, margin.data["ratios"]["qdd"]
    )


def test_plan_scene_figure_draws_the_tcp_path(plan_report) -> None:
    d, robot, scene, rec, report = plan_report
    item = report.figure("plan-0000-scene")
    np.testing.assert_allclose(item.data["tcp"], robot.fk(rec.q)[:, :3, 3])
    path = lines(item.figure, "tcp-path")
    assert len(path) == len(rec.segments)
    assert sum(len(ln.get_xdata()) for ln in path) == len(rec.t)
    (poses,) = lines(item.figure, "task-pose")
    np.testing.assert_allclose(poses.get_xydata(), [p.position[:2] for p in scene.poses])
    # one label per place: the two picks on the conveyor share "0, 2"
    labels = sorted(t.get_text() for ax in item.figure.axes for t in ax.texts if t.get_gid() == "pose-label")
    assert labels == ["0, 2", "1", "3"]
    # the path over the picture: one line per segment, at the TCP's projection (inside the picture)
    over = lines(item.figure, "tcp-path-picture")
    assert len(over) == len(rec.segments)
    uv = item.data["pixels"]
    assert uv.shape == (len(rec.t), 2) and np.isfinite(uv).all()
    assert (uv[:, 0] > 0).all() and (uv[:, 0] < 480).all() and (uv[:, 1] > 0).all() and (uv[:, 1] < 360).all()
    img = item.data["image"]
    assert img.shape == (360, 480, 3) and img.std() > 10


def test_plan_without_trajectory_says_so(tmp_path, run_cli) -> None:
    write_plan_file(tmp_path / "empty.h5", trajectory=False)
    r = run_cli(["report", str(tmp_path / "empty.h5"), "-o", str(tmp_path / "r.html")])
    assert r.code == 0, r.err
    assert "has no trajectory" in r.err
    page = parse_page(tmp_path / "r.html")
    assert not page.images
    assert "has no trajectory" in " ".join(page.text)


# ---------------------------------------------------------------------------------------- studies


@pytest.fixture(scope="module")
def study_report(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    write_study_file(d / "study.h5")
    return d, build_report(d / "study.h5")


def test_study_report_metrics_match_the_file(study_report, run_cli) -> None:
    d, report = study_report
    assert [f.id for f in report.figures] == [
        "study-metrics",
        "study-scatter",
        "study-times",
        "study-consistency",
    ]
    r = run_cli(["report", str(d / "study.h5"), "-o", str(d / "s.html")])
    assert r.code == 0, r.err
    check_figures(d / "s.html", report)
    values = report.figure("study-metrics").data["values"]
    ref = STUDY_REF
    for v, runs in STUDY_VAR.items():
        g = runs[:, 0]
        both = np.isfinite(g)
        assert values["O"][v] == pytest.approx(np.mean((g[both] - ref[both]) / ref[both]), abs=1e-12)
        assert values["T"][v] == pytest.approx(
            np.mean((STUDY_REF_T - STUDY_VAR_T[v]) / STUDY_REF_T), abs=1e-12
        )
        assert values["R"][v] == pytest.approx(both.sum() / 3, abs=1e-12)
        ratios = [
            np.var(r[np.isfinite(r)], ddof=1) / np.mean(r[np.isfinite(r)])
            for r in runs
            if np.isfinite(r).sum() >= 2
        ]
        assert values["C"][v] == pytest.approx(np.mean(ratios), rel=1e-12)
    bars = [
        p.get_height()
        for p in report.figure("study-metrics").figure.axes[0].patches
        if p.get_gid() == "metric"
    ]
    np.testing.assert_allclose(bars, [values["O"]["spline"], values["O"]["ompl10"]])


def test_study_table_has_the_papers_figures_beside_ours(study_report) -> None:
    d, report = study_report
    table = next(t for t in report.tables if t.id == "study-table1")
    assert table.header == ["metric", "spline", "Spline (paper)", "ompl10", "OMPL-10 (paper)"]
    rows = {r[0]: r for r in table.rows}
    assert rows["time gain"][2] == "0.998" and rows["optimality"][4] == "0.300"
    assert rows["robustness"][1].endswith("(2/3)")  # counts beside ours
    paper = report.figure("study-metrics").data["paper"]
    assert paper["C"] == {"spline": 0.020, "ompl10": 0.159}
    assert any("departs from the paper's protocol" in n for n in report.notes)


def test_study_scatter_times_and_consistency(study_report) -> None:
    d, report = study_report
    sc = report.figure("study-scatter")
    x, y = sc.data["points"]["spline"]
    np.testing.assert_allclose(x, STUDY_REF[:2])
    np.testing.assert_allclose(y, STUDY_VAR["spline"][:2, 0])
    np.testing.assert_allclose(sc.data["failed"]["spline"], [4.0])  # spline failed on sample 2
    times = report.figure("study-times")
    assert times.figure.axes[0].get_yscale() == "log"
    assert times.data["times"]["near-optimal"].size == 3 and times.data["times"]["spline"].size == 6
    cons = report.figure("study-consistency").data["per_sample"]
    runs = STUDY_VAR["ompl10"]
    np.testing.assert_allclose(cons["ompl10"], np.var(runs, axis=1, ddof=1) / runs.mean(axis=1))
    assert math.isnan(cons["spline"][2])  # one finite run only


def test_study_without_a_solved_sample_reports_what_is_missing(tmp_path, run_cli) -> None:
    write_study_file(tmp_path / "none.h5", ref_costs=np.full(3, math.inf))
    r = run_cli(["report", str(tmp_path / "none.h5"), "-o", str(tmp_path / "n.html")])
    assert r.code == 0, r.err
    assert "solved no sample" in r.err
    page = parse_page(tmp_path / "n.html")
    assert "study-scatter" not in page.images and "study-metrics" in page.images


def test_study_plan_figures_with_plan_option(tmp_path) -> None:
    write_study_file(tmp_path / "s.h5")
    report = build_report(tmp_path / "s.h5", plan=1, render=False)
    sec = report.sections[-1]
    assert sec.id == "plan-0001"
    assert any("no trajectory" in n for n in sec.notes)


# ---------------------------------------------------------------------------------------- eliminations


@pytest.fixture(scope="module")
def elimination_report(tmp_path_factory):
    d = tmp_path_factory.mktemp("elim")
    rows = write_elimination_file(d / "elim.h5")
    return d, rows, build_report(d / "elim.h5")


def test_elimination_report_figures(elimination_report, run_cli) -> None:
    d, rows, report = elimination_report
    ids = [f.id for f in report.figures]
    assert ids[:3] == ["elimination-funnel", "elimination-bound", "elimination-top"]
    assert "plan-0000-tau" in ids  # the best composition's plan figures
    r = run_cli(["report", str(d / "elim.h5"), "-o", str(d / "e.html")])
    assert r.code == 0, r.err
    page = check_figures(d / "e.html", report)
    for t in ("elimination-funnel-table", "elimination-top-table", "elimination-consistency"):
        assert t in page.tables


def test_elimination_funnel_and_bound_match_the_file(elimination_report) -> None:
    d, rows, report = elimination_report
    funnel = report.figure("elimination-funnel")
    assert funnel.data["stages"] == [s["stage"] for s in ELIM_FUNNEL]
    widths_in = [p.get_width() for ax in funnel.figure.axes for p in ax.patches if p.get_gid() == "funnel-in"]
    np.testing.assert_allclose(widths_in, [s["in"] for s in ELIM_FUNNEL])
    np.testing.assert_allclose(funnel.data["cpu_s"], [s["cpu_s"] for s in ELIM_FUNNEL])
    bound = report.figure("elimination-bound")
    solved = ~rows["pruned"] & np.isfinite(rows["cost"])
    np.testing.assert_allclose(np.sort(bound.data["cost"]), np.sort(rows["cost"][solved]))
    second = rows["cost"][5]
    assert second > rows["cost"][3]
    assert bound.data["threshold"] == pytest.approx(second)  # the 2nd best cost (top K = 2)
    np.testing.assert_allclose(bound.data["pruned_lower_bound"], rows["lower_bound"][8:10])
    assert np.all(bound.data["pruned_lower_bound"] > bound.data["threshold"])
    assert bound.data["n_no_motion"] == 1
    thr = lines(bound.figure, "threshold")
    assert len(thr) == 2
    vertical = [ln for ln in thr if np.allclose(ln.get_xdata(), second)]
    horizontal = [ln for ln in thr if np.allclose(ln.get_ydata(), second)]
    assert len(vertical) == 1 and len(horizontal) == 1
    (planned,) = lines(bound.figure, "planned")
    assert len(planned.get_xdata()) == int(solved.sum())


def test_elimination_top_k_rendered(elimination_report) -> None:
    d, rows, report = elimination_report
    top = report.figure("elimination-top")
    assert [t.split("\n")[0] for t in top.data["titles"]] == [f"#1 {SMALL}", f"#2 {SMALL_B}"]
    for img in top.data["images"]:
        assert img.shape == (240, 320, 3) and img.std() > 10
    table = next(t for t in report.tables if t.id == "elimination-top-table")
    assert [r[1] for r in table.rows] == [SMALL, SMALL_B]


def test_elimination_without_funnel_says_so(tmp_path) -> None:
    write_elimination_file(tmp_path / "e.h5", with_funnel=False)
    report = build_report(tmp_path / "e.h5", render=False)
    assert "elimination-funnel" not in [f.id for f in report.figures]
    assert any("no /elimination/funnel" in n for n in report.notes)


# ---------------------------------------------------------------------------------------- bad input


def test_not_a_result_file_is_exit_7(tmp_path, run_cli) -> None:
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.create_dataset("x", data=[1, 2, 3])
    r = run_cli(["report", str(tmp_path / "other.h5"), "-o", str(tmp_path / "o.html")])
    assert r.code == 7
    assert len(r.err_lines) == 1 and "not a celltool result file" in r.err
    (tmp_path / "text.h5").write_text("not hdf5")
    r = run_cli(["report", str(tmp_path / "text.h5"), "-o", str(tmp_path / "o.html")])
    assert r.code == 7 and len(r.err_lines) == 1
    assert not (tmp_path / "o.html").exists()


def test_unknown_schema_and_kind_are_one_line(tmp_path, run_cli) -> None:
    write_study_file(tmp_path / "a.h5")
    with h5py.File(tmp_path / "a.h5", "a") as f:
        f.attrs["schema_version"] = 99
    r = run_cli(["report", str(tmp_path / "a.h5"), "-o", str(tmp_path / "a.html")])
    assert r.code == 7 and len(r.err_lines) == 1 and "schema version 99" in r.err
    write_study_file(tmp_path / "b.h5")
    with h5py.File(tmp_path / "b.h5", "a") as f:
        f.attrs["kind"] = "hologram"
    r = run_cli(["report", str(tmp_path / "b.h5"), "-o", str(tmp_path / "b.html")])
    assert r.code == 7 and len(r.err_lines) == 1 and "'hologram'" in r.err


def test_existing_outputs_need_force(tmp_path, run_cli) -> None:
    write_study_file(tmp_path / "s.h5")
    html = tmp_path / "s.html"
    html.write_text("keep me")
    r = run_cli(["report", str(tmp_path / "s.h5")])  # default output: s.html beside the file
    assert r.code == 2 and "exists" in r.err and html.read_text() == "keep me"
    (tmp_path / "png").mkdir()
    (tmp_path / "png" / "study-times.png").write_text("keep")
    r = run_cli(
        ["report", str(tmp_path / "s.h5"), "-o", str(tmp_path / "t.html"), "--png", str(tmp_path / "png")]
    )
    assert r.code == 2 and "study-times.png exists" in r.err and not (tmp_path / "t.html").exists()
    r = run_cli(["report", str(tmp_path / "s.h5"), "--force", "--png", str(tmp_path / "png")])
    assert r.code == 0, r.err
    assert html.read_text().startswith("<!DOCTYPE html>")
    assert (tmp_path / "png" / "study-times.png").read_bytes()[:4] == b"\x89PNG"
    r = run_cli(["report", str(tmp_path / "s.h5"), "--plan", "99", "-o", str(tmp_path / "u.html")])
    assert r.code == 2 and "out of range" in r.err


@pytest.mark.parametrize("args", [["--help"], ["plugins"], ["report", "--help"]], ids=" ".join)
def test_startup_does_not_import_matplotlib(args: list[str]) -> None:
    code = (
        "import contextlib, io, json, sys; from celltool.cli.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n    rc = main(json.loads(sys.argv[1]))\n"
        "print(rc, 'matplotlib' in sys.modules, 'celltool.report' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code, json.dumps(args)], capture_output=True, text=True)
    assert proc.stdout.split() == ["0", "False", "False"], proc.stderr


def test_interrupted_elimination_shows_the_committed_rows(tmp_path) -> None:
    rows = write_elimination_file(tmp_path / "e.h5")
    with h5py.File(tmp_path / "e.h5", "a") as f:
        g = f["elimination"]
        g.attrs["complete"] = False
        g.attrs["status"] = "interrupted"
        g.create_dataset("commits", data=np.array([[0, 0, 4, 2], [0, 1, 7, 3]], dtype=np.int64))
    report = build_report(tmp_path / "e.h5", render=False)
    bound = report.figure("elimination-bound")
    committed = ~rows["pruned"][:7] & np.isfinite(rows["cost"][:7])
    np.testing.assert_allclose(np.sort(bound.data["cost"]), np.sort(rows["cost"][:7][committed]))
    assert bound.data["pruned_lower_bound"].size == 0
    assert any("did not complete" in n for n in report.notes)
    assert any("only the 7 committed rows" in n for n in report.notes)


def test_bound_figure_thins_large_eliminations_keeping_the_extremes() -> None:
    from celltool.report.elimination import MAX_POINTS, bound_figure

    rng = np.random.default_rng(5)
    n = 3 * MAX_POINTS
    lb = rng.uniform(1.0, 3.0, n)
    cost = lb * rng.uniform(1.0, 1.6, n)
    pruned = np.zeros(n, dtype=bool)
    pruned[: n // 3] = True
    cost[pruned] = np.nan
    item = bound_figure({"cost": cost, "lower_bound": lb, "pruned": pruned}, top_k=10)
    assert item.data["cost"].size == n - n // 3  # the data: every planned composition
    (planned,) = lines(item.figure, "planned")
    y = np.asarray(planned.get_ydata())
    assert y.size == MAX_POINTS
    assert y.min() == np.nanmin(cost) and y.max() == np.nanmax(cost)
    assert item.data["threshold"] == pytest.approx(np.sort(cost[~pruned])[9])
    (ticks,) = lines(item.figure, "pruned")
    assert len(ticks.get_xdata()) == n // 3  # below the cap: every pruned bound is drawn

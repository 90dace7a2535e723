"""The report's figures are readable: geometry measured from matplotlib's renderer, no image snapshots.

Every check draws the figure (``draw_without_rendering``: the layout of the saved PNG) and compares
window extents in pixels at the figure's dpi: titles inside the figure, legends off the curves, joint
names beside their axes, task-pose labels apart, fonts of at least :data:`MIN_PX` pixels, and the
designs' TCP paths in distinct opaque colours; in the study figures, the paper's diamonds and the
interval whiskers inside their panels and clear of the counts, tick labels apart, legends beside the axes.
A plan that raised is counted apart from "no solution".
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.text import Text
from report_fixtures import (
    SMALL,
    motion_record,
    small_robot,
    small_scene,
    write_elimination_file,
    write_plan_file,
    write_study_file,
)
from test_report import parse_page

from celltool.report import build_report

#: Smallest readable text [px] (8 pt at 100 dpi is 11.1 px; 7 pt, 9.7 px, is too small on a screen).
MIN_PX = 11.0


def drawn(fig):
    fig.draw_without_rendering()
    return fig.canvas.get_renderer()


def texts(fig) -> list[Text]:
    """Every drawn, non-empty text of the figure (titles, labels, ticks, legends, annotations); the axis
    texts of axes switched off (pictures) and the labels of ticks outside the axis's view are not drawn."""
    hidden = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if not ax.axison:
                hidden |= {id(t) for t in axis.findobj(Text)}
                continue
            lo, hi = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - 1e-9 * (hi - lo) <= tick.get_loc() <= hi + 1e-9 * (hi - lo):
                    hidden |= {id(tick.label1), id(tick.label2)}
    return [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip() and id(t) not in hidden]


def figure_box(fig):
    from matplotlib.transforms import Bbox

    w, h = fig.get_size_inches() * fig.dpi
    return Bbox([[0, 0], [w, h]])


def inside(box, outer, tol: float = 1.0) -> bool:
    return (
        box.x0 >= outer.x0 - tol
        and box.x1 <= outer.x1 + tol
        and box.y0 >= outer.y0 - tol
        and box.y1 <= outer.y1 + tol
    )


@pytest.fixture(scope="module")
def plan_figures(tmp_path_factory):
    d = tmp_path_factory.mktemp("readable-plan")
    robot, scene, rec = write_plan_file(d / "plan.h5")
    return robot, scene, rec, build_report(d / "plan.h5")


@pytest.fixture(scope="module")
def elimination_figures(tmp_path_factory):
    d = tmp_path_factory.mktemp("readable-elim")
    write_elimination_file(d / "elim.h5")
    return build_report(d / "elim.h5", render=False)  # the rendered figures are checked on their own


@pytest.fixture(scope="module")
def study_figures(tmp_path_factory):
    d = tmp_path_factory.mktemp("readable-study")
    write_study_file(d / "study.h5")
    return build_report(d / "study.h5", render=False)


# ------------------------------------------------------------------------------------ fonts and titles


def test_every_text_is_readable_and_inside_its_figure(
    plan_figures, elimination_figures, study_figures
) -> None:
    figures = [*plan_figures[3].figures, *elimination_figures.figures, *study_figures.figures]
    assert len(figures) == 7 + 2 + 6 + 4
    for item in figures:
        fig = item.figure
        renderer = drawn(fig)
        outer = figure_box(fig)
        for t in texts(fig):
            px = t.get_fontsize() * fig.dpi / 72.0
            assert px >= MIN_PX, f"{item.id}: {t.get_text()!r} is {px:.1f} px"
            if t.get_in_layout():
                assert inside(t.get_window_extent(renderer), outer), f"{item.id}: {t.get_text()!r} is clipped"


def top_items(n: int):
    robot = small_robot(SMALL)
    rec = motion_record(robot)
    return [(f"#{i + 1} {SMALL}-with-a-longer-name-{i}\n{rec.cost:.3f} s", robot, rec.q) for i in range(n)]


def flat_picture(scene, robot, q0, points, *, width: int, height: int, camera=None):
    """A stand-in for the MuJoCo picture (the layout does not depend on it; test_report renders it): grey,
    with the points spread over it."""
    n = len(points)
    uv = np.stack([np.linspace(20, width - 20, n), height / 2 + 40 * np.sin(np.linspace(0, 3, n))], axis=1)
    return np.full((height, width, 3), 120, dtype=np.uint8), uv


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_best_designs_titles_fit_and_paths_are_distinct_and_opaque(n: int, monkeypatch) -> None:
    import celltool.report.plan
    from celltool.report.elimination import TOP_PX, top_figure

    monkeypatch.setattr(celltool.report.plan, "render_cell", flat_picture)
    item = top_figure(top_items(n), small_scene(1))
    assert all(img.shape == (TOP_PX[1], TOP_PX[0], 3) for img in item.data["images"])
    fig = item.figure
    renderer = drawn(fig)
    outer = figure_box(fig)
    title = fig.get_suptitle()
    assert title.replace("\n", " ") == "the best compositions in the scene (robot at the start, TCP path)"
    for t in texts(fig):
        assert inside(t.get_window_extent(renderer), outer), f"{n} designs: {t.get_text()!r} is clipped"
    paths = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == "tcp-path-picture"]
    assert len(paths) == n  # one per design (its motion is one colour)
    rgba = [to_rgba(ln.get_color(), ln.get_alpha()) for ln in paths]
    assert all(c[3] >= 0.9 for c in rgba)  # opaque
    assert all(ln.get_linewidth() >= 1.5 for ln in paths)
    for a, b in itertools.combinations(rgba, 2):
        assert np.abs(np.subtract(a[:3], b[:3])).sum() > 0.3  # distinct colours
    for ax, ln in zip(fig.axes, paths, strict=False):
        assert ln.axes is ax  # each design's path over its own picture


# ------------------------------------------------------------------------------------ plan figures


def test_margin_legend_does_not_cover_the_curves_near_the_limit() -> None:
    from celltool.report.plan import margin_figure

    t = np.linspace(0.0, 3.0, 301)
    # joint 1 reaches its limit at the right end, where a legend in the upper right corner would sit
    R = np.stack([np.clip(t / 2.9, 0, 1), 0.5 + 0.5 * np.sin(4 * t) ** 2, 0.3 * np.ones_like(t)], axis=1)
    ratios = {"qd": R, "qdd": R[:, ::-1], "tau": 0.9 * R}
    item = margin_figure("m", t, ratios, [0, 150], joint_names=["yaw", "shoulder", "elbow"])
    fig = item.figure
    renderer = drawn(fig)
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    for legend in legends:
        box = legend.get_window_extent(renderer)
        assert inside(box, figure_box(fig))
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), "the legend lies over an axes"
            for ln in ax.get_lines():
                if ln.get_gid() != "ratio":
                    continue
                xy = ax.transData.transform(ln.get_xydata())
                near = xy[np.asarray(ln.get_ydata()) > 0.9]
                assert not box.count_contains(near), "the legend covers the curve near 1.0"
    assert [t.get_text() for t in legends[0].get_texts()] == ["yaw", "shoulder", "elbow"]


@pytest.mark.parametrize("key", ["q", "tau"])
def test_joint_names_are_readable_and_beside_their_axes(plan_figures, key: str) -> None:
    robot, scene, rec, report = plan_figures
    fig = report.figure(f"plan-0000-{key}").figure
    renderer = drawn(fig)
    for ax, name in zip(fig.axes, robot.joint_names, strict=True):
        (label,) = [t for t in texts(fig) if name in t.get_text()]
        assert label.get_fontsize() * fig.dpi / 72.0 >= MIN_PX
        box = label.get_window_extent(renderer)
        assert not box.overlaps(ax.get_window_extent(renderer)), f"{name} lies over its axes (and limits)"


def test_task_pose_labels_do_not_overlap(plan_figures) -> None:
    robot, scene, rec, report = plan_figures
    fig = report.figure("plan-0000-scene").figure
    renderer = drawn(fig)
    top = fig.axes[1]
    labels = [t for t in top.texts if t.get_text().strip()]
    numbers = sorted(int(n) for t in labels for n in t.get_text().split(","))
    assert numbers == list(range(scene.n_poses))  # every pose named once
    boxes = [t.get_window_extent(renderer) for t in labels]
    for a, b in itertools.combinations(boxes, 2):
        assert not a.overlaps(b)
    for box in boxes:
        assert inside(box, top.get_window_extent(renderer))


def test_projection_puts_the_camera_target_at_the_picture_centre() -> None:
    import mujoco as mj

    from celltool.render import _Stage, auto_camera
    from celltool.report.plan import project_points

    scene, robot = small_scene(1), small_robot(SMALL)
    view = auto_camera(scene)
    stage = _Stage(scene, robot, 320, 240, motion=False, show_frames=False)
    try:
        cam = mj.MjvCamera()
        cam.type = mj.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.lookat
        cam.distance, cam.azimuth, cam.elevation = view.distance, view.azimuth, view.elevation
        stage.renderer.update_scene(stage.data, camera=cam)
        scn = stage.renderer.scene
        gl = mj.mjv_averageCamera(scn.camera[0], scn.camera[1])
        behind = np.asarray(gl.pos) - np.asarray(gl.forward)
        uv = project_points(gl, np.stack([np.asarray(view.lookat), behind]), 320, 240)
    finally:
        stage.close()
    np.testing.assert_allclose(uv[0], [159.5, 119.5], atol=1e-3)
    assert np.isnan(uv[1]).all()


# ------------------------------------------------------------------------------------ study figures

#: Study variants, named ones included: the longest tick labels a study gives its figures.
STUDY_VARIANTS = [
    "astar",
    "spline",
    "ompl10",
    "spline@stage2.max_iter=80@sort=min-time",
    "ompl10@ait.time_limit=10",
]


def synthetic_study(variants: list[str], n_samples: int = 3, repeats: int = 2):
    """The StudyData of ``variants`` against near-optimal, read by the report from plan records held in
    memory (seeded costs 0 to 30 % above the reference's; no file, no planner)."""
    from types import SimpleNamespace

    from celltool.report.study import study_data
    from celltool.results import PlanRecord

    rng = np.random.default_rng(0)
    planners = {v: v.split("@")[0] for v in variants}
    request = {
        "command": "metrics",
        "reference": "near-optimal",
        "variants": variants,
        "planners": planners,
        "repeats": repeats,
        "n_samples": n_samples,
        "seed": 1,
    }
    plans = []
    for s in range(n_samples):
        g = 2.0 + s % 3
        study = {"sample": s, "composition": SMALL, "lower_bound": 0.8 * g}
        plans.append(PlanRecord("near-optimal", "1", cost=g, wall_time_s=10.0, stats={"study": {**study}}))
        for i, v in enumerate(variants):
            for r in range(repeats):
                cost = g * (1.0 + 0.05 * i + 0.1 * rng.random())
                stats = {"study": {**study, "repeat": r, "variant": v}}
                plans.append(PlanRecord(planners[v], "1", cost=cost, wall_time_s=1.0 + i, stats=stats))
    source = SimpleNamespace(results=SimpleNamespace(attrs={"request": request}, plans=plans, incomplete=[]))
    return study_data(source)


def marker_boxes(line) -> list:
    """Pixel boxes of a line's drawn markers (the marker's own path at its size, with its edge)."""
    from matplotlib.markers import MarkerStyle
    from matplotlib.transforms import Affine2D, Bbox

    dpi = line.figure.dpi
    style = MarkerStyle(line.get_marker())
    size = Affine2D().scale(line.get_markersize() * dpi / 72.0)
    ext = style.get_path().transformed(style.get_transform() + size).get_extents()
    pad = line.get_markeredgewidth() * dpi / 72.0 / 2
    xy = line.axes.transData.transform(np.asarray(line.get_xydata(), dtype=float).reshape(-1, 2))
    return [Bbox([[x + ext.x0 - pad, y + ext.y0 - pad], [x + ext.x1 + pad, y + ext.y1 + pad]]) for x, y in xy]


def has_markers(line) -> bool:
    return line.get_marker() not in (None, "None", "none", "", " ") and len(line.get_xydata())


def whisker_boxes(ax) -> list:
    """Pixel boxes of the interval whiskers (vertical segments, widened by their line width)."""
    from matplotlib.transforms import Bbox

    out = []
    for coll in ax.collections:
        if coll.get_gid() != "interval":
            continue
        half = max(coll.get_linewidths()) * ax.figure.dpi / 72.0 / 2
        for seg in coll.get_segments():
            (x0, y0), (x1, y1) = ax.transData.transform(seg)
            out.append(Bbox([[min(x0, x1) - half, min(y0, y1)], [max(x0, x1) + half, max(y0, y1)]]))
    return out


@pytest.mark.parametrize("n", [1, 3, 5])
def test_study_diamonds_whiskers_and_counts_lie_inside_their_panels(n: int) -> None:
    """The paper's diamonds and every marker sit inside their panel, clear of its frame; the whiskers are
    inside, drawn over the bars and covered by no count; the counts are inside their panel."""
    from celltool.report.study import metrics_figure

    data = synthetic_study(STUDY_VARIANTS[:n])
    item = metrics_figure(data, show_paper=True)
    fig = item.figure
    renderer = drawn(fig)
    n_paper = n_whiskers = 0
    for ax in fig.axes:
        frame = ax.get_window_extent(renderer)
        counts = [t.get_window_extent(renderer) for t in ax.texts if t.get_text().strip()]
        assert len(counts) == n
        for box in counts:
            assert inside(box, frame, tol=0.0), f"{ax.get_title()}: a count crosses the frame"
        diamonds = [b for ln in ax.get_lines() if ln.get_gid() == "paper" for b in marker_boxes(ln)]
        n_paper += len(diamonds)
        for ln in ax.get_lines():
            if has_markers(ln):
                for box in marker_boxes(ln):
                    assert inside(box.padded(2.0), frame, tol=0.0), f"{ax.get_title()}: a marker on the frame"
        whiskers = whisker_boxes(ax)
        n_whiskers += len(whiskers)
        bars = [p for p in ax.patches if p.get_gid() == "metric"]
        for coll in ax.collections:
            if coll.get_gid() == "interval":
                assert coll.get_zorder() > max(p.get_zorder() for p in bars)
        for box in whiskers:
            assert inside(box, frame, tol=0.0)
            assert not any(box.overlaps(c) for c in counts), f"{ax.get_title()}: a count covers a whisker"
        for d in diamonds:
            assert not any(d.overlaps(c) for c in counts), f"{ax.get_title()}: a count covers a diamond"
    # the paper's C of A* was not measured: one diamond less in C when astar is a variant
    assert n_paper == 4 * n - 1
    assert n_whiskers == 4 * n


def test_study_tick_labels_are_apart_for_long_names_and_many_samples() -> None:
    from celltool.report.study import consistency_figure, metrics_figure, times_figure

    data = synthetic_study(STUDY_VARIANTS, n_samples=40)
    items = [metrics_figure(data, show_paper=True), times_figure(data), consistency_figure(data)]
    for item in items:
        fig = item.figure
        renderer = drawn(fig)
        outer = figure_box(fig)
        shown = {id(t) for t in texts(fig)}
        for ax in fig.axes:
            labels = [t for t in ax.get_xticklabels() if id(t) in shown]
            assert len(labels) >= min(5, len(data.variants))
            boxes = [t.get_window_extent(renderer) for t in labels]
            for box in boxes:
                assert inside(box, outer)
            for a, b in itertools.combinations(boxes, 2):
                assert not a.overlaps(b), f"{item.id}: tick labels overlap"
    names = [t.get_text().replace("\n", "") for t in items[0].figure.axes[0].get_xticklabels()]
    assert names == STUDY_VARIANTS  # every variant named in full (wrapped, not cut)


def test_study_consistency_ticks_name_samples_only() -> None:
    from celltool.report.study import consistency_figure

    fig = consistency_figure(synthetic_study(["spline"], n_samples=1)).figure
    drawn(fig)
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        locs = [x for x in ax.get_xticks() if lo <= x <= hi]
        assert locs == [0.0]  # one sample: one tick, no marks between samples
        assert [t.get_text() for t in ax.get_xticklabels() if lo <= t.get_position()[0] <= hi] == ["0"]


def test_study_legends_lie_beside_the_axes(study_figures) -> None:
    for item in study_figures.figures:
        fig = item.figure
        renderer = drawn(fig)
        legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        for legend in legends:
            box = legend.get_window_extent(renderer)
            assert inside(box, figure_box(fig))
            for ax in fig.axes:
                assert not box.overlaps(ax.get_window_extent(renderer)), f"{item.id}: a legend over an axes"
    has_legend = {
        i.id
        for i in study_figures.figures
        if i.figure.legends or any(ax.get_legend() for ax in i.figure.axes)
    }
    assert has_legend == {"study-metrics", "study-scatter", "study-consistency"}


# ------------------------------------------------------------------------------------ errors


def test_plans_that_raised_are_counted_apart_from_no_solution(tmp_path, run_cli) -> None:
    rows = write_elimination_file(tmp_path / "e.h5", top_k=0, error_rows=(4, 6))  # no plans: nothing rendered
    report = build_report(tmp_path / "e.h5", render=False)
    funnel = report.figure("elimination-funnel")
    np.testing.assert_array_equal(funnel.data["errors"], [0, 0, 0, 2])  # the plan stage
    red = [p.get_width() for ax in funnel.figure.axes for p in ax.patches if p.get_gid() == "funnel-errors"]
    assert red == [2]
    table = next(t for t in report.tables if t.id == "elimination-funnel-table")
    assert table.header[3] == "raised" and [r[3] for r in table.rows] == ["0", "0", "0", "2"]
    bound = report.figure("elimination-bound")
    assert bound.data["n_errors"] == 2 and bound.data["n_no_motion"] == 1  # row 7 found no solution
    (note,) = [n for n in report.notes if "raised" in n]
    assert "2 plan(s) raised" in note and "apart from the 1 that found no solution" in note
    assert "'RuntimeError: planner exploded on row 4'" in note
    assert np.isinf(rows["cost"][[4, 6]]).all()
    r = run_cli(["report", str(tmp_path / "e.h5"), "-o", str(tmp_path / "e.html")])
    assert r.code == 0, r.err
    text = " ".join(parse_page(tmp_path / "e.html").text)
    assert "2 plan(s) raised an error" in text and "planner exploded on row 6" in text


def test_funnel_errors_recorded_by_the_run_are_used() -> None:
    from celltool.report.elimination import funnel_errors

    funnel = [
        {"stage": "a", "in": 5, "out": 4, "errors": 0},
        {"stage": "plan", "in": 4, "out": 1, "errors": 2},
    ]
    np.testing.assert_array_equal(funnel_errors(funnel, None), [0, 2])
    old = [{k: v for k, v in s.items() if k != "errors"} for s in funnel]
    np.testing.assert_array_equal(funnel_errors(old, {"error": np.array([True, False, True, True])}), [0, 3])
    np.testing.assert_array_equal(funnel_errors(old, None), [0, 0])

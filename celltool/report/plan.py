"""Figures of one plan: joint motion against the limits, margins, segments against their lower bound, scene.

Every builder takes plain arrays (and the robot/scene when there are any) and returns a
:class:`celltool.report.model.FigureItem` whose ``data`` holds what was plotted:

- :func:`joint_figure`: q, qd, qdd or torque per joint over time, the limits as horizontal lines (artist
  gid ``"limit"``), segment boundaries as vertical lines (gid ``"segment-boundary"``), carried segments
  shaded;
- :func:`margin_figure`: per quantity, ``|x_j(t)| / limit_j`` of every joint (1 = at the limit): lines,
  and for the acceleration one coloured strip per joint (gid ``"ratio-strips"``);
- :func:`segment_figure`: per segment the duration against the exact rest-to-rest minimum time over the
  ways between the segment's end configurations (:func:`celltool.motion.bounds.min_time_over_ways`);
- :func:`scene_figure`: the cell rendered offscreen (MuJoCo) with the robot at the start of the motion and
  the TCP path drawn over the picture (:func:`render_cell` projects it with the renderer's camera), beside
  a top view of the path in the cell with the task poses labelled apart.

Torques are inverse dynamics (pinocchio RNEA, batched per segment) with the box carried on the segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from celltool.report.model import FigureItem, Section, Table
from celltool.report.plotting import (
    BOUNDARY_COLOUR,
    LIMIT_COLOUR,
    MIN_FONT_PT,
    colour,
    fitted_suptitle,
    fmt,
    new_figure,
    place_labels,
)

#: Quantities of :func:`joint_figure`: key -> (title, unit).
QUANTITIES: dict[str, tuple[str, str]] = {
    "q": ("joint angle", "rad"),
    "qd": ("joint velocity", "rad/s"),
    "qdd": ("joint acceleration", "rad/s²"),
    "tau": ("joint torque", "N m"),
}
#: Size of the rendered cell picture [px].
SCENE_PX = (480, 360)


@dataclass
class PlanInputs:
    """What the figures of one plan use.

    Attributes:
        record: the :class:`celltool.results.PlanRecord`.
        label: how the report names the plan (e.g. ``"plan 0000"``).
        robot: the :class:`celltool.robot.model.RobotModel`, or None when it cannot be rebuilt.
        scene: the :class:`celltool.scene.Scene`, or None when the file does not hold it.
        notes: what is missing, one sentence each.
    """

    record: Any
    label: str
    robot: Any = None
    scene: Any = None
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------ arrays


def sample_segments(n_samples: int, segment_start: Any, n_segments: int) -> np.ndarray:
    """(n_samples,) segment index of every trajectory sample (the last sample belongs to the last one)."""
    starts = np.asarray(segment_start, dtype=np.int64).reshape(-1)
    idx = np.arange(int(n_samples))
    seg = np.searchsorted(starts, idx, side="right") - 1
    return np.clip(seg, 0, max(int(n_segments) - 1, 0))


def joint_torques(robot: Any, scene: Any, q: Any, qd: Any, qdd: Any, segment_start: Any) -> np.ndarray:
    """Inverse-dynamics joint torques (n, nq) [N m] along a sampled trajectory.

    Each segment's samples are one batched RNEA call (``pin.rneaInParallel``) on the robot model with the
    box carried on that segment (``scene.payload(k)``); without a scene no payload is counted.
    """
    import pinocchio as pin

    Q = np.ascontiguousarray(np.asarray(q, dtype=float))
    Qd = np.ascontiguousarray(np.asarray(qd, dtype=float))
    Qdd = np.ascontiguousarray(np.asarray(qdd, dtype=float))
    n, nq = Q.shape
    tau = np.zeros((n, nq))
    n_seg = max(len(np.asarray(segment_start).reshape(-1)), 1)
    if scene is not None:
        n_seg = max(min(n_seg, scene.n_segments), 1)
    seg = sample_segments(n, segment_start, n_seg)
    for k in np.unique(seg):
        rows = np.flatnonzero(seg == k)
        payload = scene.payload(int(k)) if scene is not None and k < scene.n_segments else None
        model = robot.model if payload is None else robot.payload_model(payload)
        pool = pin.ModelPool(model, 1)
        out = pin.rneaInParallel(1, pool, Q[rows].T.copy(), Qd[rows].T.copy(), Qdd[rows].T.copy())
        tau[rows] = np.asarray(out).reshape(nq, -1).T
    return tau


def segment_lower_bounds(robot: Any, waypoints: Any) -> np.ndarray:
    """(n_seg,) exact rest-to-rest minimum time [s] of every segment over the ways between its end
    configurations (velocity and acceleration limits; position limits of finite joints)."""
    from celltool.motion.bounds import min_time_over_ways

    W = np.asarray(waypoints, dtype=float)
    lo = np.asarray(robot.q_lower, dtype=float)
    hi = np.asarray(robot.q_upper, dtype=float)
    limited = np.isfinite(lo).any() or np.isfinite(hi).any()
    return np.asarray(
        min_time_over_ways(
            W[:-1], W[1:], robot.v_max, robot.a_max, lo if limited else None, hi if limited else None
        ),
        dtype=float,
    ).reshape(-1)


def _limits(robot: Any, key: str, nq: int) -> tuple[np.ndarray, np.ndarray]:
    if robot is None:
        return np.full(nq, -np.inf), np.full(nq, np.inf)
    if key == "q":
        return np.asarray(robot.q_lower, dtype=float), np.asarray(robot.q_upper, dtype=float)
    hi = np.asarray({"qd": robot.v_max, "qdd": robot.a_max, "tau": robot.tau_max}[key], dtype=float)
    return -hi, hi


def _carried_spans(scene: Any, t: np.ndarray, starts: np.ndarray) -> list[tuple[float, float]]:
    if scene is None:
        return []
    bounds = list(t[starts]) + [float(t[-1])]
    spans = []
    for k in range(min(len(starts), scene.n_segments)):
        if scene.carried_box(k) is not None:
            spans.append((float(bounds[k]), float(bounds[k + 1])))
    return spans


def _boundary_times(t: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Times of the interior segment boundaries (the start of every segment but the first)."""
    s = np.asarray(starts, dtype=np.int64).reshape(-1)
    return np.asarray(t, dtype=float)[s[1:]] if s.size > 1 else np.zeros(0)


# ------------------------------------------------------------------------------------------ figures


def _joint_name(joint_names: list[str] | None, j: int) -> str:
    return joint_names[j] if joint_names and j < len(joint_names) else f"joint {j + 1}"


def joint_figure(
    fig_id: str,
    key: str,
    t: Any,
    values: Any,
    segment_start: Any,
    *,
    lower: Any = None,
    upper: Any = None,
    joint_names: list[str] | None = None,
    carried: list[tuple[float, float]] | None = None,
    label: str = "",
) -> FigureItem:
    """One quantity per joint over time, with its limits and the segment boundaries.

    Args:
        fig_id: the figure id.
        key: ``"q"``, ``"qd"``, ``"qdd"`` or ``"tau"`` (see :data:`QUANTITIES`).
        t: (n,) sample times [s].
        values: (n, nq) the quantity.
        segment_start: (n_seg,) index of every segment's first sample.
        lower, upper: (nq,) limits (inf entries are not drawn); None: no limits.
        joint_names: names for the axis labels.
        carried: (start, end) times of the segments that carry a box (shaded).
        label: the plan's name for the title.
    """
    title, unit = QUANTITIES[key]
    t = np.asarray(t, dtype=float)
    V = np.asarray(values, dtype=float)
    nq = V.shape[1]
    lo = np.full(nq, -np.inf) if lower is None else np.asarray(lower, dtype=float)
    hi = np.full(nq, np.inf) if upper is None else np.asarray(upper, dtype=float)
    boundaries = _boundary_times(t, np.asarray(segment_start))
    fig = new_figure(9.0, 0.55 + 1.25 * nq)
    axes = fig.subplots(nq, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        for a, b in carried or []:
            ax.axvspan(a, b, color="#f3e3cf", lw=0, zorder=0)
        ax.plot(t, V[:, j], color=colour(j), lw=1.2, gid="value")
        for x in boundaries:
            ax.axvline(x, color=BOUNDARY_COLOUR, lw=0.8, ls=":", gid="segment-boundary")
        for y in (lo[j], hi[j]):
            if math.isfinite(y):
                ax.axhline(y, color=LIMIT_COLOUR, lw=1.0, ls="--", gid="limit")
        endless = key == "q" and not (math.isfinite(lo[j]) or math.isfinite(hi[j]))
        # the joint's name beside its axes (never over the curve or the limit lines)
        ax.set_ylabel(
            _joint_name(joint_names, j) + ("\n(endless)" if endless else ""),
            rotation=0,
            ha="right",
            va="center",
            fontsize=9,
            labelpad=6,
        )
        ax.grid(True, lw=0.3, alpha=0.6)
    axes[-1].set_xlabel("time [s]")
    fitted_suptitle(fig, f"{title} [{unit}] per joint{' — ' + label if label else ''}")
    return FigureItem(
        id=fig_id,
        title=f"{title} per joint over time",
        caption=(
            f"{title.capitalize()} [{unit}] of every joint over time. Dashed red lines: the robot's limits"
            f"{' (endless joints have no position limit)' if key == 'q' else ''}; dotted vertical lines: "
            "segment boundaries (task poses); shaded: segments that carry a box."
        ),
        figure=fig,
        data={
            "t": t,
            "values": V,
            "lower": lo,
            "upper": hi,
            "boundaries": boundaries,
            "carried": list(carried or []),
        },
    )


def margin_ratios(robot: Any, q: Any, qd: Any, qdd: Any, tau: Any | None) -> dict[str, np.ndarray]:
    """``|x| / limit`` per quantity, (n, nq) each (0 where the limit is infinite).

    Positions use the distance from the middle of the range over half the range (1 at either limit), for
    joints with finite limits only (endless joints: 0).
    """
    out: dict[str, np.ndarray] = {}
    Q = np.asarray(q, dtype=float)
    lo, hi = np.asarray(robot.q_lower, dtype=float), np.asarray(robot.q_upper, dtype=float)
    limited = np.isfinite(lo) & np.isfinite(hi)
    if limited.any():
        mid = np.where(limited, 0.5 * (np.nan_to_num(lo) + np.nan_to_num(hi)), 0.0)
        half = np.where(limited, 0.5 * (np.nan_to_num(hi) - np.nan_to_num(lo)), np.inf)
        out["q"] = np.where(limited, np.abs(Q - mid) / half, 0.0)
    for key, x, lim in (("qd", qd, robot.v_max), ("qdd", qdd, robot.a_max), ("tau", tau, robot.tau_max)):
        if x is None:
            continue
        L = np.asarray(lim, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[key] = np.where(np.isfinite(L), np.abs(np.asarray(x, dtype=float)) / L, 0.0)
    return out


def margin_figure(
    fig_id: str,
    t: Any,
    ratios: dict[str, np.ndarray],
    segment_start: Any,
    *,
    label: str = "",
    joint_names: list[str] | None = None,
) -> FigureItem:
    """Per quantity, the ratio of every joint's |value| to its limit over time (1 = at the limit).

    Positions, velocities and torques are one line per joint (the legend beside the axes, never over
    the curves); the acceleration, which switches between its limits many times per segment, is one
    strip per joint coloured by the ratio (dark red: at or beyond the limit).
    """
    t = np.asarray(t, dtype=float)
    keys = [k for k in ("q", "qd", "qdd", "tau") if k in ratios]
    boundaries = _boundary_times(t, np.asarray(segment_start))
    nq = next(iter(ratios.values())).shape[1] if ratios else 0
    fig = new_figure(10.0, 0.8 + 1.7 * len(keys))
    axes = fig.subplots(len(keys), 1, sharex=True, squeeze=False)[:, 0]
    peaks: dict[str, np.ndarray] = {}
    mesh = None
    for ax, key in zip(axes, keys, strict=True):
        R = ratios[key]
        peaks[key] = R.max(axis=0) if R.size else np.zeros(0)
        if key in STRIP_QUANTITIES and R.size:
            mesh = _ratio_strips(ax, t, R, joint_names)
        else:
            for j in range(R.shape[1]):
                ax.plot(t, R[:, j], color=colour(j), lw=1.2, label=_joint_name(joint_names, j), gid="ratio")
            ax.axhline(1.0, color=LIMIT_COLOUR, lw=1.0, ls="--", gid="limit")
            top = float(np.nanmax(R)) if R.size else 1.0
            ax.set_ylim(0.0, max(1.08, 1.05 * top))
            ax.grid(True, lw=0.3, alpha=0.6)
        for x in boundaries:
            ax.axvline(x, color=BOUNDARY_COLOUR, lw=0.8, ls=":", gid="segment-boundary")
        ax.set_ylabel(QUANTITIES[key][0].replace("joint ", ""), fontsize=9)
    handles = [ln for ax in axes for ln in ax.get_lines() if ln.get_gid() == "ratio"][:nq]
    if handles:
        fig.legend(handles=handles, title="joint", loc="outside right upper", fontsize=MIN_FONT_PT + 1)
    if mesh is not None:
        strip_ax = axes[keys.index(next(k for k in keys if k in STRIP_QUANTITIES))]
        bar = fig.colorbar(mesh, ax=strip_ax, extend="max", pad=0.01, aspect=12)
        bar.set_label("|value| / limit", fontsize=MIN_FONT_PT + 1)
    axes[-1].set_xlabel("time [s]")
    fitted_suptitle(fig, f"margin to the limits: |value| / limit{' — ' + label if label else ''}")
    return FigureItem(
        id=fig_id,
        title="ratio to the limits over time",
        caption=(
            "How close the motion runs to each limit: |value| / limit per joint (1, the dashed line, is at "
            "the limit). Positions (finite-limit joints only): distance from the middle of the range over "
            "half the range. Acceleration: one strip per joint, coloured by the ratio (dark red at the "
            "limit), since it switches between its limits too often to read as lines."
        ),
        figure=fig,
        data={"t": t, "ratios": ratios, "peaks": peaks, "boundaries": boundaries},
    )


#: Quantities of :func:`margin_figure` drawn as one coloured strip per joint instead of lines.
STRIP_QUANTITIES = ("qdd",)


def _ratio_strips(ax: Any, t: np.ndarray, R: np.ndarray, joint_names: list[str] | None) -> Any:
    """One horizontal strip per joint (top: the first), coloured by ``R`` (n, nq) over ``t``."""
    from matplotlib import colormaps

    cmap = colormaps["YlOrRd"].with_extremes(over="#5c0011")
    mid = 0.5 * (t[1:] + t[:-1]) if t.size > 1 else t
    edges = np.concatenate([[t[0]], mid, [t[-1]]]) if t.size > 1 else np.array([t[0] - 0.5, t[0] + 0.5])
    nq = R.shape[1]
    mesh = ax.pcolormesh(
        edges, np.arange(nq + 1) - 0.5, R.T, cmap=cmap, vmin=0.0, vmax=1.0, shading="flat", gid="ratio-strips"
    )
    ax.set_ylim(nq - 0.5, -0.5)
    ax.set_yticks(np.arange(nq), [str(j + 1) for j in range(nq)], fontsize=MIN_FONT_PT)
    for j in range(1, nq):
        ax.axhline(j - 0.5, color="white", lw=1.0)
    return mesh


def segment_figure(
    fig_id: str, durations: Any, lower_bounds: Any, pose_names: list[str] | None = None, *, label: str = ""
) -> FigureItem:
    """Per segment, its duration beside its exact lower bound, with the ratio written above."""
    d = np.asarray(durations, dtype=float).reshape(-1)
    lb = np.asarray(lower_bounds, dtype=float).reshape(-1)
    n = d.size
    fig = new_figure(max(5.0, 1.0 + 0.9 * n), 3.6)
    ax = fig.subplots()
    x = np.arange(n)
    w = 0.38
    ax.bar(x - w / 2, d, w, color=colour(0), label="duration", gid="duration")
    ax.bar(x + w / 2, lb, w, color="#9aa5b1", label="exact lower bound", gid="lower-bound")
    for i in range(n):
        if math.isfinite(d[i]) and math.isfinite(lb[i]) and lb[i] > 0:
            ax.text(
                x[i], max(d[i], lb[i]) * 1.02, f"×{d[i] / lb[i]:.2f}", ha="center", va="bottom", fontsize=9
            )
    names = [
        f"{k}: {pose_names[k]}→{pose_names[k + 1]}" if pose_names and k + 1 < len(pose_names) else str(k)
        for k in range(n)
    ]
    ax.set_xticks(
        x, names, fontsize=MIN_FONT_PT + 1, rotation=20 if n > 4 else 0, ha="right" if n > 4 else "center"
    )
    ax.set_ylabel("time [s]")
    top = np.nanmax(np.concatenate([d[np.isfinite(d)], lb[np.isfinite(lb)], [0.1]]))
    ax.set_ylim(0, 1.15 * top)
    fig.legend(fontsize=MIN_FONT_PT + 1, loc="outside lower center", ncol=2)  # below: never over a bar
    ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    fitted_suptitle(fig, f"segment duration against its lower bound{' — ' + label if label else ''}")
    return FigureItem(
        id=fig_id,
        title="segment durations against their exact lower bound",
        caption=(
            "Each segment's duration beside the exact rest-to-rest minimum time between its end "
            "configurations (velocity and acceleration limits, best of the ways of the endless joints; "
            "no obstacle or torque is in the bound). ×r above the bars: duration over bound."
        ),
        figure=fig,
        data={"durations": d, "lower_bounds": lb},
    )


def render_cell(
    scene: Any, robot: Any, q0: Any, points: Any, *, width: int, height: int, camera: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """The cell rendered offscreen with the robot at ``q0``, and where ``points`` fall in the picture.

    The path is not drawn into the 3-D scene (thin geoms fade to a dotted trace at a few hundred
    pixels): the figures draw it over the picture as matplotlib lines at the projected positions, so it
    keeps its width, colour and opacity at any picture size.

    Args:
        scene, robot: what to draw.
        q0: (nq,) the robot's configuration.
        points: (n, 3) positions [m] to project (e.g. the TCP path).
        width, height: picture size [px].
        camera: a :class:`celltool.render.CameraView` (default: the automatic one).

    Returns:
        (height, width, 3) uint8 RGB image, and (n, 2) pixel coordinates (column, row) of the points in
        ``imshow``'s convention (NaN for points behind the camera).
    """
    from celltool.render import _Stage, auto_camera

    stage = _Stage(scene, robot, width, height, motion=False, show_frames=True)
    try:
        mj = stage.mj
        stage.set_q(q0)
        mj.mj_kinematics(stage.model, stage.data)
        view = camera or auto_camera(scene)
        cam = mj.MjvCamera()
        cam.type = mj.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.lookat
        cam.distance = view.distance
        cam.azimuth = view.azimuth
        cam.elevation = view.elevation
        stage.renderer.update_scene(stage.data, camera=cam, scene_option=stage.option)
        scn = stage.renderer.scene
        gl = mj.mjv_averageCamera(scn.camera[0], scn.camera[1])  # the mono view OpenGL renders
        uv = project_points(gl, points, width, height)
        return np.array(stage.renderer.render(), dtype=np.uint8), uv
    finally:
        stage.close()


def project_points(gl: Any, points: Any, width: int, height: int) -> np.ndarray:
    """(n, 2) pixel coordinates (column, row; pixel centres at integers) of world ``points`` (n, 3) in
    the perspective picture of the MuJoCo OpenGL camera ``gl`` (an ``mjvGLCamera``); NaN behind it."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    pos, fwd, up = (np.asarray(v, dtype=float) for v in (gl.pos, gl.forward, gl.up))
    right = np.cross(fwd, up)
    d = P - pos
    z = d @ fwd
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d @ right) * gl.frustum_near / z
        y = (d @ up) * gl.frustum_near / z
    bottom, top = float(gl.frustum_bottom), float(gl.frustum_top)
    half = float(gl.frustum_width) or 0.5 * width / height * (top - bottom)  # 0: from the aspect ratio
    left = float(gl.frustum_center) - half
    uv = np.stack([(x - left) / (2 * half) * width - 0.5, (top - y) / (top - bottom) * height - 0.5], axis=-1)
    uv[z <= 0] = np.nan
    return uv


def draw_path_over(ax: Any, uv: np.ndarray, seg: Any, colours: list[str], *, lw: float = 2.2) -> list[Any]:
    """The projected path ``uv`` over a picture in ``ax``: one opaque line per segment, in ``colours[k]``
    (a white casing under it keeps it visible on dark and light parts of the picture)."""
    S = np.asarray(seg, dtype=np.int64).reshape(-1)
    out = []
    for k in np.unique(S):
        rows = np.flatnonzero(S == k)
        if rows.size and rows[-1] + 1 < len(S):
            rows = np.append(rows, rows[-1] + 1)  # joined to the next segment's first point
        ax.plot(uv[rows, 0], uv[rows, 1], color="white", lw=lw + 1.6, alpha=0.8, solid_capstyle="round")
        (line,) = ax.plot(
            uv[rows, 0],
            uv[rows, 1],
            color=colours[int(k) % len(colours)],
            lw=lw,
            solid_capstyle="round",
            gid="tcp-path-picture",
        )
        out.append(line)
    return out


def _footprint(box: Any) -> np.ndarray:
    T = np.asarray(box.pose, dtype=float)
    h = 0.5 * np.asarray(box.size, dtype=float)
    c = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]], dtype=float) * h
    return (c @ T[:3, :3].T + T[:3, 3])[:, :2]


def scene_figure(
    fig_id: str, scene: Any, robot: Any, t: Any, q: Any, segment_start: Any, *, label: str = ""
) -> FigureItem:
    """The cell picture with the TCP path (MuJoCo, offscreen) beside a top view of the path in the cell."""
    from matplotlib.patches import Polygon

    from celltool.render import COLOURS

    Q = np.asarray(q, dtype=float)
    tcp = np.asarray(robot.fk(Q)).reshape(-1, 4, 4)[:, :3, 3]  # batched forward kinematics
    seg = sample_segments(len(Q), segment_start, max(scene.n_segments, 1))
    img, uv = render_cell(scene, robot, Q[0], tcp, width=SCENE_PX[0], height=SCENE_PX[1])
    fig = new_figure(10.0, 4.8)
    left, right = fig.subplots(1, 2, width_ratios=[1.3, 1.0])
    left.imshow(img)
    n_seg = int(seg.max()) + 1 if len(seg) else 0
    draw_path_over(left, uv, seg, [colour(k) for k in range(max(n_seg, 1))])
    left.set_xlim(-0.5, img.shape[1] - 0.5)
    left.set_ylim(img.shape[0] - 0.5, -0.5)
    left.set_axis_off()
    left.set_title("the cell, robot at the start, TCP path", fontsize=9)
    for o in scene.obstacles:
        if o.kind == "floor":
            continue
        rgba = COLOURS.get(o.kind, COLOURS["obstacle"])
        edge = "#333333" if o.kind != "obstacle" else "black"
        right.add_patch(Polygon(_footprint(o), closed=True, fc=rgba, ec=edge, lw=0.6, zorder=1))
    for b in scene.boxes:
        right.add_patch(
            Polygon(_footprint(b.box_at("place")), closed=True, fc=COLOURS["target"], ec="#5a3a1a", lw=0.5)
        )
    for k in range(n_seg):
        rows = np.flatnonzero(seg == k)
        carried = scene.carried_box(k) is not None if k < scene.n_segments else False
        right.plot(
            tcp[rows, 0],
            tcp[rows, 1],
            color=colour(k),
            lw=2.0 if carried else 1.4,
            ls="-" if carried else "--",
            label=f"segment {k}{' (carrying)' if carried else ''}",
            gid="tcp-path",
        )
    xy = np.array([p.position[:2] for p in scene.poses], dtype=float).reshape(-1, 2)
    right.plot(xy[:, 0], xy[:, 1], marker="o", ms=4, ls="none", color="black", gid="task-pose")
    right.plot([0.0], [0.0], marker="^", ms=8, color="#555555", gid="robot-base")
    right.set_aspect("equal", adjustable="datalim")
    right.set_xlabel("x [m]")
    right.set_ylabel("y [m]")
    right.grid(True, lw=0.3, alpha=0.6)
    right.legend(
        fontsize=MIN_FONT_PT, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=min(3, max(n_seg, 1))
    )
    right.set_title("top view: TCP path, task poses (numbered), base (triangle)", fontsize=9)
    fitted_suptitle(fig, f"scene and TCP path{' — ' + label if label else ''}")
    groups = pose_groups(xy)
    place_labels(
        right, [xy[g[0]] for g in groups], [", ".join(map(str, g)) for g in groups], gid="pose-label"
    )
    return FigureItem(
        id=fig_id,
        title="the scene with the TCP path",
        caption=(
            "Left: the cell rendered offscreen with the robot at the start of the motion and the TCP path "
            "drawn over the picture (one colour per segment). Right: the same path from above, with the "
            "conveyor, pallet, obstacles, the pallet targets and the numbered task poses (poses at the "
            "same place share one label, e.g. every pick on the conveyor); solid where a box is carried."
        ),
        figure=fig,
        data={"tcp": tcp, "segment": seg, "image": img, "pixels": uv, "pose_groups": groups},
    )


def pose_groups(xy: Any, tol: float = 0.01) -> list[list[int]]:
    """Indices of the task poses grouped by place in the top view (within ``tol`` [m]), in pose order."""
    P = np.asarray(xy, dtype=float).reshape(-1, 2)
    groups: list[list[int]] = []
    for i in range(len(P)):
        for g in groups:
            if np.linalg.norm(P[g[0]] - P[i]) <= tol:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


# ------------------------------------------------------------------------------------------ section


def plan_section(inputs: PlanInputs, prefix: str, *, render: bool = True) -> Section:
    """The section of one plan: a summary table and every plan figure the stored data allows.

    Args:
        inputs: the plan and what it needs.
        prefix: the figure id prefix (e.g. ``"plan-0000"``).
        render: draw the MuJoCo scene picture (needs an offscreen OpenGL; MUJOCO_GL=egl).
    """
    r = inputs.record
    robot, scene = inputs.robot, inputs.scene
    sec = Section(id=prefix, title=f"{inputs.label}: {r.planner} v{r.planner_version}")
    sec.notes.extend(inputs.notes)
    rows = [
        ["planner", f"{r.planner} v{r.planner_version}"],
        ["status", r.status + (f" ({r.message})" if r.message else "")],
        ["cost", f"{fmt(r.cost, 4)} s"],
        ["segments", ", ".join(fmt(s, 4) for s in r.segments) or "-"],
        ["seed", "-" if r.seed is None else str(r.seed)],
        ["planning wall time", f"{fmt(r.wall_time_s, 2)} s"],
        ["robot", "-" if robot is None else f"{robot.name} ({robot.nq} joints)"],
        ["trajectory", f"{len(r.t)} samples" if r.has_trajectory else "none"],
    ]
    sec.tables.append(Table(id=f"{prefix}-summary", caption="the plan", header=["", ""], rows=rows))
    if not r.has_trajectory:
        sec.notes.append(
            f"{inputs.label} has no trajectory (status {r.status!r}"
            + (f": {r.message}" if r.message else "")
            + "): no motion figures."
        )
        return sec
    t, q, qd, qdd = (np.asarray(a, dtype=float) for a in (r.t, r.q, r.qd, r.qdd))
    starts = np.asarray(r.segment_start, dtype=np.int64).reshape(-1)
    nq = q.shape[1]
    if robot is not None and robot.nq != nq:
        sec.notes.append(
            f"the rebuilt robot has {robot.nq} joints but the trajectory {nq}: limits and torques left out"
        )
        robot = None
    carried = _carried_spans(scene, t, starts)
    names = None if robot is None else list(robot.joint_names)
    tau = None
    if robot is not None:
        tau = joint_torques(robot, scene, q, qd, qdd, starts)
        if scene is None:
            sec.notes.append("the file holds no scene: torques are computed without the carried boxes")
    series = {"q": q, "qd": qd, "qdd": qdd, "tau": tau}
    for key in ("q", "qd", "qdd", "tau"):
        values = series[key]
        if values is None:
            sec.notes.append("no robot model: joint torques and limits are left out")
            continue
        lo, hi = _limits(robot, key, nq)
        sec.figures.append(
            joint_figure(
                f"{prefix}-{key}",
                key,
                t,
                values,
                starts,
                lower=lo,
                upper=hi,
                joint_names=names,
                carried=carried,
                label=inputs.label,
            )
        )
    if robot is not None:
        ratios = margin_ratios(robot, q, qd, qdd, tau)
        item = margin_figure(f"{prefix}-margin", t, ratios, starts, label=inputs.label, joint_names=names)
        sec.figures.append(item)
        header = ["joint", *[f"peak {QUANTITIES[k][0].replace('joint ', '')}" for k in item.data["peaks"]]]
        peak_rows = [
            [_joint_name(names, j), *[fmt(item.data["peaks"][k][j], 3) for k in item.data["peaks"]]]
            for j in range(nq)
        ]
        sec.tables.append(
            Table(
                id=f"{prefix}-peaks",
                caption="largest |value| / limit of every joint over the motion (1 = at the limit)",
                header=header,
                rows=peak_rows,
            )
        )
    W = r.waypoints
    if robot is None:
        pass
    elif W is None or len(W) != len(r.segments) + 1:
        sec.notes.append(
            "the plan stores no waypoints for its segments: the segment lower bounds are left out"
        )
    else:
        lbs = segment_lower_bounds(robot, W)
        pose_names = None if scene is None else [p.name for p in scene.poses]
        sec.figures.append(
            segment_figure(f"{prefix}-segments", r.segments, lbs, pose_names, label=inputs.label)
        )
    if scene is None or robot is None:
        sec.notes.append("the scene picture needs the stored scene and robot: left out")
    elif render:
        sec.figures.append(scene_figure(f"{prefix}-scene", scene, robot, t, q, starts, label=inputs.label))
    return sec

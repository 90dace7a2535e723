"""Small result files of every kind for the report tests, written with the real writer (plan and study)
and, for eliminations, with h5py exactly per the elimination result-file layout.

Trajectories are physically consistent: each segment is the synchronized trapezoid between two
waypoints, stretched to ``STRETCH`` times its exact minimum time, on a 3-axis composition.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from celltool.results import PlanRecord, ResultWriter, sample_trajectory

#: A small 3-axis composition of the shipped library (yaw, shoulder, elbow).
SMALL = "base-ml-mla-l45-mma-r30-vac"
#: A second small composition for the elimination's top K.
SMALL_B = "base-ml-mla-l45-mma-r45-vac"
#: Each synthetic segment lasts STRETCH times its exact minimum time.
STRETCH = 1.25
#: The waypoints of the synthetic motion (4 task poses, 3 segments) [rad].
WAYPOINTS = np.array([[0.0, -0.4, 0.8], [1.2, -0.9, 1.4], [0.3, -0.2, 0.5], [2.0, -1.0, 1.6]])


def small_robot(composition: str = SMALL) -> Any:
    from celltool.robot import build_robot

    return build_robot(composition)


def small_scene(boxes: int = 2, seed: int = 3) -> Any:
    from celltool_plugins.scenario_palletization import PalletizationScenario

    return PalletizationScenario().generate(PalletizationScenario.Options(kind="simple", boxes=boxes), seed)


def motion_record(
    robot: Any, *, waypoints: np.ndarray = WAYPOINTS, planner: str = "spline", **extra: Any
) -> PlanRecord:
    """A plan record of the synchronized trapezoids through ``waypoints``, each STRETCH x its minimum."""
    from celltool.motion.bounds import min_time
    from celltool.motion.trajectory import PiecewiseTrajectory, SynchronizedTrapezoid

    parts = []
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        t_min = float(min_time(b - a, robot.v_max, robot.a_max))
        parts.append(SynchronizedTrapezoid(a, b, robot.v_max, robot.a_max, T=STRETCH * t_min))
    traj = PiecewiseTrajectory(parts)
    segments = np.array([p.duration for p in parts])
    t, q, qd, qdd, starts = sample_trajectory(traj, segments, dt=0.01)
    fields = {
        "planner": planner,
        "planner_version": "1.0",
        "options": {"max_nodes": 3},
        "seed": 3,
        "status": "ok",
        "cost": float(segments.sum()),
        "wall_time_s": 1.5,
        "stats": {},
        "segments": segments,
        "waypoints": waypoints,
        "t": t,
        "q": q,
        "qd": qd,
        "qdd": qdd,
        "segment_start": starts,
    }
    fields.update(extra)
    return PlanRecord(**fields)


def write_plan_file(path: Path, *, trajectory: bool = True) -> tuple[Any, Any, PlanRecord]:
    robot = small_robot()
    scene = small_scene()
    rec = motion_record(robot)
    if not trajectory:
        rec = PlanRecord(
            planner="spline",
            planner_version="1.0",
            status="no solution",
            cost=math.inf,
            message="no collision-free connection between pose 1 and pose 2",
            segments=np.zeros(0),
        )
    with ResultWriter(
        path,
        command="celltool plan --scenario palletization:simple --seed 3 --boxes 2",
        request={"command": "plan", "planner": "spline", "seed": 3},
        plugins=[
            {
                "kind": "planner",
                "name": "spline",
                "version": "1.0",
                "origin": "builtin",
                "plugin": "celltool_plugins.planner_spline",
            }
        ],
    ) as w:
        w.write_inputs(scene=scene.to_dict(), robot=robot.description)
        w.add_plan(rec)
    return robot, scene, rec


# ------------------------------------------------------------------------------------ studies

#: Synthetic study: reference and variant costs [s] (inf: no motion) and wall times [s] per sample.
STUDY_REF = np.array([2.0, 3.0, 4.0])
STUDY_VAR = {
    "spline": np.array([[2.2, 2.4], [3.3, 3.0], [math.inf, 4.4]]),  # (sample, repeat)
    "ompl10": np.array([[2.5, 2.0], [3.0, 3.6], [4.8, 4.0]]),
}
STUDY_REF_T = np.array([10.0, 20.0, 40.0])
STUDY_VAR_T = {"spline": np.array([1.0, 2.0, 4.0]), "ompl10": np.array([5.0, 10.0, 20.0])}


def write_study_file(
    path: Path, *, ref_costs: np.ndarray = STUDY_REF, leave_out: frozenset[tuple[int, str, int]] = frozenset()
) -> None:
    """The synthetic study of 3 samples; ``leave_out`` names (sample, variant, repeat) plans not stored
    (a study still running)."""
    request = {
        "command": "metrics",
        "environments": 3,
        "scenario": "palletization",
        "boxes": 1,
        "seed": 1,
        "compositions": [SMALL],
        "modules": None,
        "reference": "near-optimal",
        "variants": ["spline", "ompl10"],
        "repeats": 2,
        "options": {},
        "n_samples": 3,
    }
    with ResultWriter(
        path, command="celltool metrics --environments 3 --seed 1 --boxes 1 --repeats 2", request=request
    ) as w:
        for s in range(3):
            study = {
                "sample": s,
                "sample_key": f"k{s}",
                "scene_key": f"scene{s}",
                "composition": SMALL,
                "lower_bound": 0.8 * float(STUDY_REF[s]),
            }
            w.add_plan(
                PlanRecord(
                    planner="near-optimal",
                    planner_version="1",
                    cost=float(ref_costs[s]),
                    wall_time_s=float(STUDY_REF_T[s]),
                    stats={"study": {**study, "repeat": 0}},
                    status="ok" if math.isfinite(ref_costs[s]) else "no solution",
                )
            )
            for v, runs in STUDY_VAR.items():
                for r in range(2):
                    if (s, v, r) in leave_out:
                        continue
                    w.add_plan(
                        PlanRecord(
                            planner=v,
                            planner_version="1",
                            cost=float(runs[s, r]),
                            wall_time_s=float(STUDY_VAR_T[v][s]) * (1 + 0.1 * r),
                            stats={"study": {**study, "repeat": r}},
                            status="ok" if math.isfinite(runs[s, r]) else "no solution",
                        )
                    )


# ------------------------------------------------------------------------------------ eliminations

#: Synthetic elimination: 10 compositions through a 3-stage chain and the planner.
ELIM_CHAIN = [
    {"name": "motors", "version": "1", "options": {"min": 3}, "cost": 1e-6},
    {"name": "reach", "version": "1", "options": {}, "cost": 1e-4},
    {"name": "bound", "version": "1", "options": {}, "cost": 1e-2},
    {"name": "planner", "version": "1", "options": {}, "cost": 1.0},
]
ELIM_FUNNEL = [
    {"stage": "motors", "in": 10, "out": 8, "cpu_s": 0.001},
    {"stage": "reach", "in": 8, "out": 7, "cpu_s": 0.02},
    {"stage": "bound", "in": 7, "out": 5, "cpu_s": 0.5},
    {"stage": "planner", "in": 5, "out": 4, "cpu_s": 12.0},
]


def elimination_rows(c_a: float, c_b: float) -> dict[str, np.ndarray]:
    """10 evaluated compositions: two motors too few (rows 0, 1), one out of reach (2), five planned
    (3..7; row 3 the best with cost ``c_a``, row 5 the second with ``c_b``, row 7 without motion) and two
    pruned by the bound (8, 9)."""
    n = 10
    passed = np.zeros(n, dtype=bool)
    pruned = np.zeros(n, dtype=bool)
    stage = np.array([0, 0, 1, 3, 3, 3, 3, 3, 2, 2], dtype=np.int16)
    cost = np.full(n, math.nan)
    lb = np.full(n, math.nan)
    cost[3:8] = [c_a, c_b + 0.3, c_b, c_b + 0.8, math.inf]
    lb[3:8] = [0.8 * c_a, 0.85 * (c_b + 0.3), 0.8 * c_b, 0.9 * (c_b + 0.8), 0.8 * c_a]
    passed[3:7] = True
    pruned[8:10] = True
    lb[8:10] = [c_b + 0.2, c_b + 0.6]
    comps = [f"base-c{i}-vac" for i in range(n)]
    comps[3], comps[5] = SMALL, SMALL_B
    return {
        "rank": np.arange(100, 100 + n, dtype=np.int64),
        "composition": np.array(comps, dtype=object),
        "n_motors": np.array([2, 2, 3, 3, 3, 3, 3, 3, 3, 3], dtype=np.int8),
        "stage": stage,
        "passed": passed,
        "pruned": pruned,
        "reason": np.array(
            ["" if passed[i] else ("pruned" if pruned[i] else "rejected") for i in range(n)], dtype=object
        ),
        "lower_bound": lb,
        "cost": cost,
        "cpu_s": np.linspace(0.001, 3.0, n),
        "seed": np.where(np.isnan(cost), -1, np.arange(n)).astype(np.int64),
    }


def write_elimination_file(
    path: Path, *, top_k: int = 2, with_funnel: bool = True, error_rows: tuple[int, ...] = ()
) -> dict[str, np.ndarray]:
    """An elimination result file; its top K are SMALL (row 3) and SMALL_B (row 5, slower waypoints).

    ``error_rows``: planned rows (of 3..7, not the top K) whose planner raised, written as the elimination
    writes them (no cost, ``reason`` "error: RuntimeError: planner exploded on row I"); the funnel, as in
    files written before it counted errors, has no ``errors``.
    """
    best = motion_record(small_robot(SMALL))
    second = motion_record(small_robot(SMALL_B), waypoints=1.15 * WAYPOINTS)
    rows = elimination_rows(best.cost, second.cost)
    for i in error_rows:
        rows["cost"][i] = math.inf
        rows["passed"][i] = False
        rows["reason"][i] = f"error: RuntimeError: planner exploded on row {i}"
    scene = small_scene()
    with ResultWriter(
        path, command="celltool eliminate --max-modules 6", request={"command": "eliminate"}, plugins=[]
    ) as w:
        w.write_inputs(scene=scene.to_dict())
        for top, (rec, comp, row) in enumerate([(best, SMALL, 3), (second, SMALL_B, 5)][:top_k]):
            rec.stats = {
                "elimination": {
                    "top_rank": top + 1,
                    "composition": comp,
                    "rank": int(rows["rank"][row]),
                    "lower_bound": float(rows["lower_bound"][row]),
                }
            }
            w.add_plan(rec)
    with h5py.File(path, "a") as f:
        f.attrs["kind"] = "elimination"
        space = {
            "library": None,
            "library_key": "x",
            "max_modules": 6,
            "max_motors": 3,
            "min_motors": 3,
            "count": 10,
            "range": [0, 10],
            "sample": None,
        }
        f["inputs"].create_dataset("space", data=json.dumps(space))
        g = f.create_group("elimination")
        g.attrs.update(
            {
                "planner": "spline",
                "planner_version": "1.0",
                "planner_overrides": "{}",
                "chain": json.dumps(ELIM_CHAIN),
                "top_k": top_k,
                "exhaustive": False,
                "seed": 7,
                "status": "ok",
            }
        )
        ev = g.create_group("evaluated")
        for name, arr in rows.items():
            if arr.dtype == object:
                ev.create_dataset(
                    name,
                    data=arr.astype(str).tolist(),
                    dtype=h5py.string_dtype(),
                    maxshape=(None,),
                    chunks=True,
                )
            else:
                ev.create_dataset(name, data=arr, maxshape=(None,), chunks=True)
        if with_funnel:
            g.create_dataset("funnel", data=json.dumps(ELIM_FUNNEL))
        g.create_dataset(
            "consistency",
            data=json.dumps(
                [{"composition": SMALL, "costs": [2.0, 2.1, 2.05], "seeds": [1, 2, 3], "value": 0.0012}]
            ),
        )
        g.attrs["complete"] = True
    return rows

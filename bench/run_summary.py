"""Summarize a long run (a Table 2 elimination or a Table 1 study) into one JSON file under ``bench/results/``.

A long run is ``celltool eliminate`` of the whole design space on one 4-box palletization scene (Table
2), or a ``celltool metrics`` study of a population (Table 1), started once and continued with
``--resume`` after every stop (a session's end, a reboot). The kind is read from the result file.

**A study** (``celltool metrics --out s.h5 --json > s.json``): the summary holds the command, commit,
machine and invocations (as below), the reference and variants with their planners and options, the
scope of the consistency, the reference summary, every variant's O, T, R, C and g/LB-1 with their 95 %
intervals and counts (from the final ``--json`` output, ``--json-out``), and per sample the scene, the
composition and each variant's cost, wall and CPU time of run 0 (the costs of the repeats too).

**An elimination**: this script reads what such a run leaves behind and writes the summary the docs'
Table 2 is made from:

- the result file (``--result run.h5``): the request, the funnel and CPU per stage, the top K, the
  consistency, the scene JSON, and every survivor of the screening (rank, composition, lower bound,
  cost, seed; ``pruned`` for those the bound skipped);
- the run's log (``--log run.log``): one ``=== start <UTC time> ...`` / ``=== end <UTC time> rc=N`` pair
  (or ``<UTC time> start ...`` / ``<UTC time> end rc=N``) per invocation, each followed by the
  ``/usr/bin/time -v`` figures of that invocation (wall, user and system CPU of the process and its
  workers); an invocation killed before its end line is closed by the last timestamp of the heartbeat
  file (``--heartbeat``, a line starting with the UTC time at regular intervals while the run lives);
- the final ``--json`` output of the run when it finished (``--json-out``), for ``plans_wasted`` and
  ``plan_occupancy``, which only the finishing invocation measures.

It also estimates the wall time on W workers (``--estimate-workers 64``) from the measured per-stage CPU:
screening is blocks of 500 ranks, one job each, so its CPU divides by W; the planning phase is simulated
as the elimination runs it, the decided survivors started in (lower bound, rank) order on W slots with
their measured plan CPU (list scheduling, which is what the speculative window does when no finished
plan proves the next survivor prunable), plus the re-plans of the top K (served from the cache) and the
consistency plans, divided by W.

    python bench/run_summary.py --result t2-simple-spline.h5 --log t2-simple-spline.log \\
        --heartbeat t2-simple-spline.heartbeat --json-out t2-simple-spline.json --commit bdf78cb \\
        --command "celltool eliminate --scenario palletization:simple --seed 0 --boxes 4 --top 20 ..." \\
        --out bench/results/table2/simple-spline.json

``--markdown`` prints the Table 2 (or Table 1) rows of the given summary files instead.
"""

from __future__ import annotations

import argparse
import datetime as dt
import heapq
import json
import math
import os
import platform
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np


def _utc(text: str) -> dt.datetime:
    return dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=dt.UTC)


def _clock(text: str) -> float:
    """Seconds of a ``/usr/bin/time`` elapsed field, ``h:mm:ss`` or ``m:ss.ss``."""
    parts = [float(p) for p in text.strip().split(":")]
    seconds = 0.0
    for p in parts:
        seconds = seconds * 60 + p
    return seconds


def invocations(log: Path, heartbeat: Path | None) -> list[dict[str, Any]]:
    """The invocations of a run from its log (and heartbeat for one that was killed)."""
    beats = []
    if heartbeat is not None and heartbeat.exists():
        # a heartbeat line is a UTC time, optionally followed by other fields (the load average)
        beats = [_utc(line.split()[0]) for line in heartbeat.read_text().splitlines() if line.strip()]
    out: list[dict[str, Any]] = []
    cur: dict[str, Any] | None = None
    for line in log.read_text(errors="replace").splitlines():
        m = re.match(r"=== start (\S+)(.*)", line) or re.match(r"(\d{4}-\S+Z) start(.*)", line)
        if m:
            if cur is not None:
                out.append(cur)
            cur = {"start": m.group(1), "end": None, "rc": None, "note": m.group(2).strip()}
            continue
        if cur is None:
            continue
        m = re.match(r"=== end (\S+) rc=(-?\d+)", line) or re.match(r"(\d{4}-\S+Z) end rc=(-?\d+)", line)
        if m:
            cur["end"], cur["rc"] = m.group(1), int(m.group(2))
            continue
        m = re.match(r"\s*(User time|System time) \(seconds\): ([\d.]+)", line)
        if m:
            cur["user_s" if m.group(1) == "User time" else "sys_s"] = float(m.group(2))
        m = re.match(r"\s*Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", line)
        if m:
            cur["wall_s"] = _clock(m.group(1))
    if cur is not None:
        out.append(cur)
    for i, inv in enumerate(out):
        start = _utc(inv["start"])
        if inv["end"] is None:
            # killed: the last heartbeat before the next invocation's start closes it
            stop = _utc(out[i + 1]["start"]) if i + 1 < len(out) else None
            last = [b for b in beats if b >= start and (stop is None or b < stop)]
            if last:
                inv["end"] = last[-1].strftime("%Y-%m-%dT%H:%M:%SZ")
                inv["end_from"] = "heartbeat (the invocation was killed)"
        if "wall_s" not in inv and inv["end"] is not None:
            inv["wall_s"] = (_utc(inv["end"]) - start).total_seconds()
    return out


def machine() -> dict[str, Any]:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return {"cores": os.cpu_count(), "cpu_model": model, "memory_gib": mem, "system": platform.platform()}


def survivors(path: Path) -> list[dict[str, Any]]:
    """Every composition that passed the screening: planned (cost) or pruned by the bound."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["elimination/evaluated"]
        stage = np.asarray(g["stage"][...])
        names = [c["name"] for c in json.loads(f["elimination"].attrs["chain"])]
        # rows of the bound stage (pruned) and of the plan stage after it are the survivors
        sel = np.flatnonzero(stage >= names.index("bound"))
        cols = {
            k: np.asarray(g[k][...])[sel]
            for k in (
                "rank",
                "composition",
                "lower_bound",
                "cost",
                "seed",
                "pruned",
                "cpu_s",
                "t_start",
                "t_end",
                "passed",
            )
        }
    order = np.lexsort((cols["rank"], cols["lower_bound"]))
    rows = []
    for i in order:
        comp = cols["composition"][i]
        rows.append(
            {
                "rank": int(cols["rank"][i]),
                "composition": comp.decode() if isinstance(comp, bytes) else str(comp),
                "lower_bound": float(cols["lower_bound"][i]),
                "cost": float(cols["cost"][i]) if math.isfinite(cols["cost"][i]) else None,
                "seed": int(cols["seed"][i]),
                "pruned": bool(cols["pruned"][i]),
                "cpu_s": float(cols["cpu_s"][i]),
                "t_end": float(cols["t_end"][i]) if math.isfinite(cols["t_end"][i]) else None,
            }
        )
    return rows


def estimate(summary: dict[str, Any], rows: list[dict[str, Any]], workers: int) -> dict[str, Any]:
    """Wall-time estimate of the run on ``workers`` workers from its measured per-stage CPU."""
    funnel = summary["funnel"]
    screen_cpu = sum(s["cpu_s"] for s in funnel if not s["stage"].startswith("plan:"))
    plan_stage = [s for s in funnel if s["stage"].startswith("plan:")]
    planned = [r for r in rows if not r["pruned"]]
    # a planned row's cpu_s is its screening CPU plus its plan's; the plan stage CPU of the funnel is
    # the plans' alone, so scale the rows' CPU to it
    total_plan = plan_stage[0]["cpu_s"] if plan_stage else 0.0
    raw = [r["cpu_s"] for r in planned]
    scale = total_plan / sum(raw) if raw and sum(raw) > 0 else 1.0
    durations = [c * scale for c in raw]
    slots = [0.0] * workers
    heapq.heapify(slots)
    makespan = 0.0
    for d in durations:  # (lower bound, rank) order, as the rows are sorted
        t = heapq.heappop(slots) + d
        makespan = max(makespan, t)
        heapq.heappush(slots, t)
    mean_plan = total_plan / len(planned) if planned else 0.0
    tail = summary["consistency_plans"] * mean_plan / workers
    return {
        "workers": workers,
        "screening_h": screen_cpu / workers / 3600,
        "planning_h": makespan / 3600,
        "consistency_h": tail / 3600,
        "total_h": (screen_cpu / workers + makespan + tail) / 3600,
        "mean_plan_cpu_s": mean_plan,
        "note": "screening CPU / W; planning: the decided plans list-scheduled on W slots in (LB, rank) "
        "order with their measured CPU; top-K re-plans are cache hits; consistency plans at the mean "
        "plan CPU / W",
    }


def _run_info(args: argparse.Namespace) -> dict[str, Any]:
    runs = invocations(Path(args.log), Path(args.heartbeat) if args.heartbeat else None)
    return {
        "command": args.command,
        "commit": args.commit,
        "machine": machine(),
        "invocations": runs,
        "wall_s": sum(r.get("wall_s", 0.0) for r in runs),
        "process_cpu_s": (
            sum(r.get("user_s", 0.0) + r.get("sys_s", 0.0) for r in runs)
            if runs and all("user_s" in r for r in runs)
            else None
        ),
    }


def summarize_study(args: argparse.Namespace) -> dict[str, Any]:
    """The summary of a finished study from its final ``--json`` output (which holds every plan)."""
    if not args.json_out or not Path(args.json_out).exists():
        raise SystemExit("a study summary needs the --json output of the finishing invocation (--json-out)")
    data = json.loads(Path(args.json_out).read_text())
    names = [data["reference"], *data["variants"]]
    plans: dict[tuple[int, str, int], dict[str, Any]] = {
        (p["sample"], p["variant"], p["repeat"]): p for p in data["plans"]
    }
    samples = []
    for s in data["samples"]:
        i = s["index"]
        row: dict[str, Any] = {k: s[k] for k in ("index", "name", "composition", "scene_key")}
        for v in names:
            p0 = plans.get((i, v, 0))
            if p0 is None:
                continue
            runs = sorted((r, p) for (j, name, r), p in plans.items() if j == i and name == v)
            row[v] = {
                "status": p0["status"],
                "cost": p0["cost"],
                "wall_s": p0["wall_time_s"],
                "cpu_s": p0["cpu_time_s"],
                "lower_bound": p0["lower_bound"],
                "plan_seed": p0["plan_seed"],
                "repeat_costs": [p["cost"] for _, p in runs] if len(runs) > 1 else None,
            }
        samples.append(row)
    cpu = sum(p["cpu_time_s"] or 0.0 for p in data["plans"])
    return {
        "kind": "study",
        **_run_info(args),
        "plan_cpu_s": cpu,
        "core_hours": cpu / 3600,
        "seed": data["seed"],
        "repeats": data["repeats"],
        "consistency_scope": data.get("consistency_scope"),
        "reference": data["reference"],
        "variants": data["variants"],
        "planners": data["planners"],
        "population": {k: data[k] for k in ("population", "environments", "boxes", "scenario") if k in data},
        "reference_summary": data["reference_summary"],
        "reports": data["reports"],
        "errors": data["errors"],
        "samples": samples,
    }


def summarize(args: argparse.Namespace) -> dict[str, Any]:
    import subprocess

    import h5py

    with h5py.File(args.result, "r") as f:
        is_elimination = "elimination" in f
    if not is_elimination:
        return summarize_study(args)

    show = json.loads(
        subprocess.run(
            [str(Path(sys.executable).with_name("celltool")), "-q", "show", str(args.result), "--json"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    )
    final = (
        json.loads(Path(args.json_out).read_text()) if args.json_out and Path(args.json_out).exists() else {}
    )
    with h5py.File(args.result, "r") as f:
        scene = json.loads(f["inputs/scene"][()])
        space = json.loads(f["inputs/space"][()])
        top_k = int(f["elimination"].attrs["top_k"])
    rows = survivors(Path(args.result))
    summary: dict[str, Any] = {
        "kind": "elimination",
        **_run_info(args),
        "complete": show.get("complete"),
        "status": show.get("status"),
        "stage_cpu_s": {s["stage"]: s["cpu_s"] for s in show["funnel"]},
        "cpu_s": sum(s["cpu_s"] for s in show["funnel"]),
        "core_hours": sum(s["cpu_s"] for s in show["funnel"]) / 3600,
        "funnel": show["funnel"],
        "top": show["top"],
        "best": final.get("best") or (show["top"][0] if show["top"] else None),
        "planner": show["planner"],
        "planner_overrides": show["planner_overrides"],
        "consistency": show.get("consistency"),
        "consistency_value": final.get("consistency_value"),
        "planned": show.get("planned"),
        "pruned_by_bound": show.get("pruned_by_bound"),
        "plans_wasted": final.get("plans_wasted"),
        "plan_occupancy": final.get("plan_occupancy"),
        "top_k": top_k,
        "space": space,
        "scene": scene,
        "survivors": rows,
    }
    summary.update(consistency_cost(summary, rows))
    summary["estimate"] = estimate(summary, rows, args.estimate_workers)
    return summary


def consistency_cost(summary: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The consistency phase's CPU (recorded per re-plan by celltool after effed09) or, for a file that
    does not record it, its wall time: from the last plan's end to the end of a run of one invocation."""
    entries = summary.get("consistency") or []
    out: dict[str, Any] = {"consistency_plans": sum(len(c.get("costs") or []) for c in entries)}
    if entries and all("cpu_s" in c for c in entries):
        cpu = float(sum(sum(c["cpu_s"]) for c in entries))
        out["consistency_cpu_s"] = cpu
        out["core_hours_with_consistency"] = (summary["cpu_s"] + cpu) / 3600
        return out
    out["consistency_cpu_s"] = None
    runs = summary.get("invocations") or []
    ends = [r["t_end"] for r in rows if r["t_end"] is not None]
    if entries and len(runs) == 1 and runs[0].get("wall_s") and ends:
        out["consistency_wall_s"] = float(runs[0]["wall_s"] - max(ends))
    return out


def _interval(metric: dict[str, Any] | None) -> str:
    if not metric or metric.get("value") is None:
        return "-"
    ci = metric.get("interval") or {}
    low, high = ci.get("low"), ci.get("high")
    band = "" if low is None or high is None else f" [{low:.3f}, {high:.3f}]"
    return f"{metric['value']:.3f}{band}"


def markdown_study(s: dict[str, Any]) -> str:
    """Table 1 rows (one per variant) of a study summary: T, O, R, C with their 95 % intervals."""
    lines = [
        "| variant | T | O | R | C | g/LB-1 | n(O) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for v in s["variants"]:
        r = s["reports"][v]
        gap = (r.get("summary") or {}).get("physical_gap") or {}
        o = r["optimality"]
        lines.append(
            f"| {v} | {_interval(r['time_gain'])} | {_interval(o)} | {_interval(r['robustness'])} | "
            f"{_interval(r.get('consistency'))} | "
            f"{'-' if gap.get('value') is None else format(gap['value'], '.3f')} | {o.get('n')}/{o.get('n_total')} |"
        )
    return "\n".join(lines)


def markdown(paths: list[str]) -> str:
    studies = [json.loads(Path(p).read_text()) for p in paths]
    if all(s.get("kind") == "study" for s in studies):
        return "\n\n".join(markdown_study(s) for s in studies)
    lines = [
        "| scene | planner | best composition | cost [s] | survivors | planned | core-h | wall [h] | est. 64 workers [h] | C |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in studies:
        best = s["best"] or {}
        c = s.get("consistency_value")
        lines.append(
            f"| {s['scene']['name']} | {s['planner']} | `{best.get('composition', '-')}` | "
            f"{best.get('cost', float('nan')):.3f} | {len(s['survivors'])} | {s['planned']} | "
            f"{s['core_hours']:.2f} | {s['wall_s'] / 3600:.2f} | {s['estimate']['total_h']:.2f} | "
            f"{'-' if c is None else f'{c:.4f}'} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--result", help="the run's HDF5 result file")
    ap.add_argument("--log", help="the run's log (start/end lines and /usr/bin/time -v figures)")
    ap.add_argument("--heartbeat", default=None, help="UTC times written every 30 s while the run lived")
    ap.add_argument("--json-out", default=None, help="the --json output of the finishing invocation")
    ap.add_argument("--commit", help="the git commit the run was made with")
    ap.add_argument(
        "--command", help="the exact command (each invocation adds --resume once the file exists)"
    )
    ap.add_argument("--estimate-workers", type=int, default=64)
    ap.add_argument(
        "--out", default=None, help="write the summary here (refuses to overwrite without --force)"
    )
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--markdown", nargs="+", default=None, help="print the Table 2 rows of these summaries")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(args.markdown))
        return
    if not (args.result and args.log and args.commit and args.command):
        ap.error("--result, --log, --commit and --command are needed")
    summary = summarize(args)
    text = json.dumps(summary, indent=1, allow_nan=False, default=str)
    if args.out:
        out = Path(args.out)
        if out.exists() and not args.force:
            ap.error(f"{out} exists (use --force)")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()

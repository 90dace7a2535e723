"""Summaries of elimination result files (``celltool show``) and the robot of a stored plan."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: How an evaluated row whose plan raised starts its ``reason`` (an error, not "no solution").


def is_elimination_file(path: str | Path) -> bool:
    """Whether ``path`` is an HDF5 result file with root attribute ``kind = "elimination"``."""
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return f.attrs.get("kind") == "elimination"
    except OSError:
        return False


def top_entry(record: Any, group: str) -> dict[str, Any]:
    """The summary of one kept plan (``celltool show``'s top table): its place in the top, rank,
    composition, lower bound (from the record's ``stats[group]``: ``"elimination"`` or
    ``"optimization"``, the result file's kind), cost and seed."""
    meta = (record.stats or {}).get(group, {})
    return {
        "top_rank": meta.get("top_rank"),
        "rank": meta.get("rank"),
        "composition": meta.get("composition"),
        "cost": float(record.cost),
        "lower_bound": meta.get("lower_bound"),
        "seed": record.seed,
    }


def summarize_elimination(path: str | Path) -> dict[str, Any]:
    """The JSON-able summary of an elimination result file.

    Raises:
        ResultFileError: the file is not a readable elimination result file.
    """
    from celltool.elimination.store import ERROR_PREFIX, read_elimination
    from celltool.errors import ResultFileError

    # the numbers of every row; the reason strings only where a plan may have raised (below)
    ef = read_elimination(path, columns=("rank", "stage", "cpu_s", "pruned", "passed", "cost"))
    ev = ef.evaluated
    el = ef.elimination
    chain = el.get("chain") or []
    if not isinstance(chain, list) or not all(isinstance(c, dict) for c in chain):
        raise ResultFileError(f"{path} is damaged: its elimination chain is not a list of stages")
    names = [c.get("name", "?") for c in chain]
    per_stage = []
    stage = ev["stage"]
    for s, name in enumerate(names):
        per_stage.append(
            {
                "stage": name,
                "rows": int(np.count_nonzero(stage == s)),
                "cpu_s": float(ev["cpu_s"][stage == s].sum()),
            }
        )
    reasons, criteria_errors = _error_reasons(path, stage, len(names))
    errors = [str(r)[len(ERROR_PREFIX) :] for r in reasons if str(r).startswith(ERROR_PREFIX)]
    top = [
        {**top_entry(rec, "elimination"), "samples": 0 if rec.t is None else int(len(rec.t))}
        for rec in ef.plans
    ]
    return {
        "path": str(path),
        "kind": "elimination",
        "celltool_version": ef.attrs.get("celltool_version"),
        "created": ef.attrs.get("created"),
        "command": ef.attrs.get("command"),
        "status": el.get("status"),
        "complete": bool(el.get("complete", False)),
        "planner": el.get("planner"),
        "planner_overrides": el.get("planner_overrides"),
        "seed": el.get("seed"),
        "space": ef.space,
        "scene": {
            "name": ef.scene.get("name"),
            "boxes": len(ef.scene.get("boxes", [])),
            "poses": len(ef.scene.get("poses", [])),
            "obstacles": len(ef.scene.get("obstacles", [])),
        },
        "evaluated": int(len(ev["rank"])),
        "planned": int(np.count_nonzero(stage == len(names) - 1)) if names else 0,
        "pruned_by_bound": int(np.count_nonzero(ev["pruned"])),
        "passed": int(np.count_nonzero(ev["passed"])),
        # plans that raised ("error: ..."), and compositions a criterion rejected by raising ("error in ...")
        "errors": len(errors),
        "errors_first": list(dict.fromkeys(errors))[:5],
        "criteria_errors": criteria_errors,
        "funnel": ef.funnel,
        "rows_per_stage": per_stage,
        "top": top,
        "consistency": ef.consistency,
        "progress": None if el.get("complete", False) else _progress(path, ef, len(names) - 1),
    }


def _progress(path: str | Path, ef: Any, planner_stage: int) -> dict[str, Any]:
    """Where an unfinished elimination stands: its plans so far (count, CPU), the best cost and the
    current k-th best (the pruning threshold), and how many of the stored survivors are still undecided
    and how many of them have a lower bound that does not prune them against that threshold: an upper
    bound on the plans left, since the k-th best can only fall (more survivors can come while the
    screening has not covered the space; the consistency runs come after)."""
    from celltool.elimination.run import BOUND_SLACK
    from celltool.elimination.store import _h5py

    ev = ef.evaluated
    el = ef.elimination
    planned = ev["stage"] == planner_stage
    costs = ev["cost"][planned]
    cpu = ev["cpu_s"][planned]
    k = int(el.get("top_k") or 0)
    finite = np.sort(costs[np.isfinite(costs)])
    kth = float(finite[k - 1]) if k and len(finite) >= k else math.inf
    decided = ev["rank"][planned | ev["pruned"]]
    best: dict[str, Any] | None = None
    with _h5py().File(path, "r") as f:
        g = f["elimination"]
        surv_rank = g["survivors/rank"][:] if "survivors/rank" in g else np.zeros(0, dtype=np.int64)
        surv_lb = g["survivors/lower_bound"][:] if "survivors/lower_bound" in g else np.zeros(0)
        if len(finite):
            rows = np.flatnonzero(planned)
            i = int(rows[np.argmin(np.where(np.isfinite(costs), costs, np.inf))])
            text = g["evaluated/composition"][i]
            best = {
                "rank": int(ev["rank"][i]),
                "composition": text.decode("utf-8").rstrip("\x00") if isinstance(text, bytes) else str(text),
                "cost": float(ev["cost"][i]),
            }
    undecided = ~np.isin(surv_rank, decided)
    left = undecided & ~(surv_lb - BOUND_SLACK > kth)
    space = ef.space or {}
    rng = space.get("range")
    # the compositions this run screens: its range of ranks, its sample, or the whole space
    count = (rng[1] - rng[0]) if rng else space.get("sample") or space.get("count")
    return {
        "plans": int(planned.sum()),
        "plan_cpu_s": float(cpu.sum()),
        "median_plan_cpu_s": float(np.median(cpu)) if len(cpu) else None,
        "best": best,
        "top_k": k,
        "kth_best": kth,
        # the rows are the screened compositions but the undecided survivors, whose rows come when decided
        "screened": int(len(ev["rank"]) + undecided.sum()),
        "space": None if count is None else int(count),
        "survivors": int(len(surv_rank)),
        "undecided": int(undecided.sum()),
        "to_plan_at_most": int(left.sum()),
    }


def _error_reasons(path: str | Path, stage: np.ndarray, n_stages: int) -> tuple[list[str], int]:
    """The reasons of the planned rows (where a plan may have raised) and the number of compositions a
    criterion rejected by raising: from the per-block counts ``/elimination/stage_errors`` where the file
    has them (its committed blocks), else by reading every row's reason (a file of an older celltool)."""
    import h5py

    from celltool.elimination.store import COLUMNS, read_columns

    with h5py.File(path, "r") as f:
        ev = f["elimination/evaluated"]
        planned = np.flatnonzero(stage == n_stages - 1) if n_stages else np.zeros(0, dtype=np.int64)
        if "stage_errors" in f["elimination"]:
            reasons = read_columns(ev, {"reason": COLUMNS["reason"]}, rows=planned)["reason"]
            return [str(r) for r in reasons], int(np.asarray(f["elimination/stage_errors"][...]).sum())
        every = read_columns(ev, {"reason": COLUMNS["reason"]})["reason"]
    return [str(r) for r in every[planned]], int(sum(1 for r in every if str(r).startswith("error in ")))


def plan_robot(path: str | Path, record: Any) -> Any:
    """The robot of a plan stored in an elimination file (its composition, the file's module library).

    Raises:
        ResultFileError: the plan does not name its composition.
    """
    from celltool.elimination.store import read_elimination
    from celltool.errors import ResultFileError
    from celltool.robot import resolve_robot

    meta = (record.stats or {}).get("elimination", {})
    comp = meta.get("composition")
    if not comp:
        raise ResultFileError(f"plan {record.name} of {path} does not name its composition")
    space = read_elimination(path, columns=()).space
    return resolve_robot(composition=str(comp), modules=space.get("library"))

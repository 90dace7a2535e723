"""`celltool report` on a file written by a real small `celltool eliminate` run."""

from __future__ import annotations

import numpy as np
import pytest
from test_report import check_figures, lines

from celltool.report import build_report
from celltool.report.elimination import TOP_RENDERED
from celltool.robot import DEFAULT_COMPOSITION, DesignSpace

CHEAP = [
    "max_nodes=3",
    "stage1.n_eval=30",
    "stage1.pop_size=12",
    "stage1.max_iter=15",
    "stage2.n_eval=30",
    "stage2.pop_size=12",
    "stage2.max_iter=20",
]


@pytest.mark.slow
def test_report_of_a_real_elimination(run_cli, tmp_path) -> None:
    import h5py

    c = DesignSpace(min_motors=4).rank(DEFAULT_COMPOSITION)
    out = tmp_path / "elim.h5"
    args = ["--no-cache", "eliminate", "--scenario", "palletization:simple", "--seed", "0", "--boxes", "1"]
    args += ["--range", f"{c - 20}:{c + 20}", "--top", "3", "--out", str(out)]
    for o in CHEAP:
        args += ["-o", o]
    res = run_cli(args)
    assert res.code == 0, res.err
    r = run_cli(["report", str(out), "-o", str(tmp_path / "elim.html")])
    assert r.code == 0, r.err
    report = build_report(out)
    check_figures(tmp_path / "elim.html", report)
    with h5py.File(out, "r") as f:
        g = f["elimination"]
        cost = np.asarray(g["evaluated/cost"][()])
        pruned = np.asarray(g["evaluated/pruned"][()])
        lb = np.asarray(g["evaluated/lower_bound"][()])
        top_k = int(g.attrs["top_k"])
        n_plans = len(f["plans"])
    funnel = report.figure("elimination-funnel").data
    assert funnel["in"][0] == len(cost)  # every evaluated composition entered the first stage
    bound = report.figure("elimination-bound")
    planned = ~pruned & np.isfinite(cost) & np.isfinite(lb)
    assert bound.data["cost"].size == int(planned.sum()) > 0
    assert np.all(bound.data["cost"] >= bound.data["lower_bound"] * (1 - 1e-6))  # no motion beats LB_seq
    best = np.sort(cost[~pruned & np.isfinite(cost)])
    assert bound.data["threshold"] == pytest.approx(best[min(top_k, best.size) - 1])
    assert len(lines(bound.figure, "threshold")) == 2
    top = report.figure("elimination-top")
    assert n_plans == min(top_k, int((~pruned & np.isfinite(cost)).sum()))
    assert len(top.data["images"]) == min(n_plans, TOP_RENDERED)
    assert "plan-0000-tau" in {f.id for f in report.figures}

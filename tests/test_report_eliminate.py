"""`celltool report` on a file written by a real small `celltool eliminate` run."""

from __future__ import annotations

import numpy as np
import pytest
from elimination_fixtures import eliminate_args
from test_report import check_figures, lines

from celltool.report import build_report
from celltool.report.elimination import TOP_RENDERED


@pytest.mark.slow
def test_report_of_a_real_elimination(run_cli, tmp_path) -> None:
    import h5py

    out = tmp_path / "elim.h5"
    res = run_cli(["--no-cache", *eliminate_args(20, "--top", "3", "--out", str(out))])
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

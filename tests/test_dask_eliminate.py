"""``celltool eliminate`` on a real Dask LocalCluster (2 worker processes): the same result as the local
pool (the elimination's tiny subspace: 80 compositions around the default arm, one-box simple scene,
reduced spline settings)."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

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
HALF = 40


def _args(*extra: str) -> list[str]:
    c = DesignSpace(min_motors=4).rank(DEFAULT_COMPOSITION)
    out = ["eliminate", "--scenario", "palletization:simple", "--seed", "0", "--boxes", "1"]
    out += ["--range", f"{c - HALF}:{c + HALF}", "--top", "2", "--json", "--block", "20"]
    for o in CHEAP:
        out += ["-o", o]
    return out + list(extra)


def _run(args: list[str], cache: Path) -> tuple[int, str, str]:
    from celltool.cli.main import run

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run(["--cache-dir", str(cache), *args])
    return code, out.getvalue(), err.getvalue()


def _strip(obj: dict) -> dict:
    """The result without CPU times (which legitimately differ)."""
    return {
        "status": obj["status"],
        "top": obj["top"],
        "funnel": [{k: v for k, v in s.items() if k != "cpu_s"} for s in obj["funnel"]],
        "evaluated": obj["evaluated"],
        "planned": obj["planned"],
        "pruned_by_bound": obj["pruned_by_bound"],
    }


def test_eliminate_on_a_local_dask_cluster_gives_the_local_pool_result(tmp_path) -> None:
    """Each run on its own fresh cache: the numbers are computed, not shared."""
    code, out, err = _run(_args(), tmp_path / "c1")
    assert code == 0, err
    local = json.loads(out)
    code, out, err = _run(_args("--dask-local", "2"), tmp_path / "c2")
    assert code == 0, err
    dask = json.loads(out)
    assert _strip(local) == _strip(dask)
    assert dask["top"], "the subspace has plannable compositions"

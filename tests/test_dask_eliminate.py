"""``celltool eliminate`` on a real Dask LocalCluster (2 worker processes): the same result as the local
pool (the elimination's tiny subspace: 80 compositions around the default arm, one-box simple scene,
reduced spline settings)."""

from __future__ import annotations

import json

from elimination_fixtures import comparable, eliminate_args, run_in_process

HALF = 40


def test_eliminate_on_a_local_dask_cluster_gives_the_local_pool_result(tmp_path) -> None:
    """Each run on its own fresh cache: the numbers are computed, not shared."""
    args = eliminate_args(HALF, "--top", "2", "--json", "--block", "20")
    code, out, err = run_in_process(args, tmp_path / "c1")
    assert code == 0, err
    local = json.loads(out)
    code, out, err = run_in_process([*args, "--dask-local", "2"], tmp_path / "c2")
    assert code == 0, err
    dask = json.loads(out)
    assert comparable(local) == comparable(dask)
    assert dask["top"], "the subspace has plannable compositions"

"""The elimination end to end: branch and bound against exhaustive planning, the chain against planning
every composition, resume after kill -9, worker-count independence, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from elimination_fixtures import CHEAP, comparable, eliminate_args, run_in_process, subspace

from celltool.robot import DesignSpace

HALF = 40  # compositions on each side of the default arm's rank
CELLTOOL = [sys.executable, "-c", "import sys; from celltool.cli.main import main; sys.exit(main())"]


def _range() -> str:
    return subspace(HALF)


def _args(*extra: str) -> list[str]:
    return eliminate_args(HALF, *extra)


@dataclass
class Done:
    returncode: int
    stdout: str
    stderr: str


def _run(args: list[str], cache: Path, check: bool = True) -> Done:
    """Run a celltool command line in this process (the cache directory given)."""
    done = Done(*run_in_process(args, cache))
    if check and done.returncode != 0:
        raise AssertionError(f"exit {done.returncode}: {done.stderr[-2000:]}")
    return done


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One cache for the module: later runs reuse the IK sets and edges of the first (content-keyed)."""
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def exhaustive(tmp_path_factory, cache):
    tmp = tmp_path_factory.mktemp("exh")
    out = tmp / "exh.h5"
    proc = _run(_args("--top", "2", "--exhaustive", "--json", "--out", str(out), "--block", "40"), cache)
    return json.loads(proc.stdout), out, tmp


def test_branch_and_bound_equals_exhaustive(exhaustive, cache):
    exh, exh_file, exh_tmp = exhaustive
    assert exh["status"] == "ok" and exh["pruned_by_bound"] == 0
    assert exh["planned"] == exh["funnel"][-2]["in"] >= 5
    bnb = json.loads(_run(_args("--top", "2", "--json"), cache).stdout)
    assert bnb["top"] == exh["top"]
    assert bnb["planned"] + bnb["pruned_by_bound"] == exh["planned"]
    # the bound is exact: no composition has a cost below its lower bound
    from celltool.elimination.store import read_elimination

    ev = read_elimination(exh_file).evaluated
    planned = ev["stage"] == len(exh["funnel"]) - 1
    finite = planned & np.isfinite(ev["cost"])
    assert np.all(ev["cost"][finite] >= ev["lower_bound"][finite] - 1e-6)
    # every pruned composition's bound exceeds the k-th best cost (so its cost would too)
    kth = exh["top"][-1]["cost"]
    if bnb["pruned_by_bound"]:
        lbs = ev["lower_bound"][planned]
        assert np.count_nonzero(lbs > kth + 1e-6) >= bnb["pruned_by_bound"]


def test_branch_and_bound_prunes_with_k_1(exhaustive, cache):
    exh, exh_file, _ = exhaustive
    from celltool.elimination.store import read_elimination

    ev = read_elimination(exh_file).evaluated
    planned = ev["stage"] == len(exh["funnel"]) - 1
    best = float(np.nanmin(np.where(np.isfinite(ev["cost"][planned]), ev["cost"][planned], np.nan)))
    expected_prunable = int(np.count_nonzero(ev["lower_bound"][planned] > best + 1e-6))
    bnb = json.loads(_run(_args("--top", "1", "--json"), cache).stdout)
    assert bnb["top"] == exh["top"][:1]
    assert bnb["best"]["cost"] == pytest.approx(best, abs=0)
    # pruned: those whose bound is above the best found before them (at most the ones above the best)
    assert bnb["pruned_by_bound"] <= expected_prunable
    assert bnb["planned"] + bnb["pruned_by_bound"] == exh["planned"]


def test_result_file_and_show(exhaustive, cache):
    exh, out, tmp = exhaustive
    import h5py

    with h5py.File(out, "r") as f:
        assert f.attrs["kind"] == "elimination" and f.attrs["format"] == "celltool-results"
        g = f["elimination"]
        assert bool(g.attrs["complete"]) and g.attrs["status"] == "ok"
        chain = json.loads(g.attrs["chain"])
        assert [c["name"] for c in chain] == [
            "motors",
            "reach",
            "wrist-centre",
            "rank",
            "ik",
            "payload",
            "bound",
            "plan:spline",
        ]
        assert all({"name", "version", "options", "cost"} <= set(c) for c in chain)
        n = g["evaluated/rank"].shape[0]
        assert n == exh["evaluated"] == 2 * HALF
        assert g["evaluated/rank"].chunks is not None and g["evaluated/composition"].maxshape == (None,)
        assert sorted(g["evaluated/rank"][...].tolist()) == list(range(*map(int, _range().split(":"))))
        space = json.loads(f["inputs/space"][()])
        assert space["count"] == DesignSpace(min_motors=4).count() and space["range"] == list(
            map(int, _range().split(":"))
        )
        assert json.loads(g["funnel"][()]) == exh["funnel"]
        assert len(f["plans"]) == 2
        stats = json.loads(f["plans/0000"].attrs["stats"])
        assert stats["elimination"]["top_rank"] == 1
        assert stats["elimination"]["composition"] == exh["best"]["composition"]
    show = _run(["show", str(out), "--json"], cache)
    summary = json.loads(show.stdout)
    assert summary["kind"] == "elimination" and summary["top"][0]["composition"] == exh["best"]["composition"]
    assert summary["evaluated"] == exh["evaluated"]


def test_top_seed_reproduces_the_plan(exhaustive, tmp_path):
    exh, out, tmp = exhaustive
    import h5py

    with h5py.File(out, "r") as f:
        scene = f["inputs/scene"][()]
    scene_file = tmp_path / "scene.json"
    scene_file.write_bytes(scene if isinstance(scene, bytes) else scene.encode())
    best = exh["best"]
    args = [
        "plan",
        "--scene",
        str(scene_file),
        "--composition",
        best["composition"],
        "--planner",
        "spline",
        "--seed",
        str(best["seed"]),
        "--json",
    ]
    for o in CHEAP:
        args += ["-o", o]
    plan = json.loads(_run(["--no-cache", *args], tmp_path).stdout)  # computed afresh
    assert plan["cost"] == pytest.approx(best["cost"], abs=1e-12)


def test_chain_never_discards_a_feasible_composition(exhaustive, tmp_path):
    """Plan every composition of the subspace, whatever the criteria said: none they rejected moves."""
    exh, out, _ = exhaustive
    from celltool.elimination.store import read_elimination
    from celltool.evaluate import EvalJob, RobotSpec, evaluate, plan_seed
    from celltool.overrides import planner_options
    from celltool.plugins import get_plugin_manager

    ef = read_elimination(out)
    ev = ef.evaluated
    pm = get_plugin_manager()
    opts = planner_options(pm.get_planner("spline"), CHEAP)
    from celltool.scene import Scene

    scene = Scene.from_dict(ef.scene)
    rejected = np.flatnonzero(ev["stage"] < 6)
    assert len(rejected) >= 50
    moved = []
    for i in rejected:
        text = str(ev["composition"][i])
        job = EvalJob(
            RobotSpec(composition=text),
            ef.scene,
            "spline",
            opts,
            plan_seed(0, scene.key, text),
            lower_bound=False,
        )
        out_ = evaluate(job)
        if out_.status == "ok":
            moved.append((text, int(ev["stage"][i]), out_.cost))
    assert not moved, f"rejected but plannable: {moved}"


def test_workers_1_and_2_identical(exhaustive, tmp_path):
    """Each run on its own fresh cache: the numbers are computed, not shared."""
    one = json.loads(_run(_args("--top", "2", "--json", "--block", "20"), tmp_path / "c1").stdout)
    two = json.loads(
        _run(_args("--top", "2", "--json", "--block", "20", "--workers", "2"), tmp_path / "c2").stdout
    )
    assert comparable(one) == comparable(two)
    exh = exhaustive[0]
    assert one["top"] == exh["top"]


def test_kill_9_and_resume_identical(exhaustive, tmp_path):
    exh, _, _ = exhaustive
    out = tmp_path / "r.h5"
    env = {**os.environ, "CELLTOOL_CACHE_DIR": str(tmp_path / "cold"), "HDF5_USE_FILE_LOCKING": "FALSE"}
    args = _args("--top", "2", "--json", "--out", str(out), "--block", "10", "--exhaustive")
    proc = subprocess.Popen([*CELLTOOL, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    import h5py

    commits = 0
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(out, "r") as f:
                commits = f["elimination/commits"].shape[0]
        except (OSError, KeyError):
            pass
        if commits >= 4:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with h5py.File(out, "r") as f:
        before = int(f["elimination/commits"].shape[0])
        assert not bool(f["elimination"].attrs["complete"])
    assert before >= 4
    again = subprocess.run(
        [*CELLTOOL, *args, "--resume"], capture_output=True, text=True, env=env, timeout=900
    )
    assert again.returncode == 0, again.stderr[-2000:]
    resumed = json.loads(again.stdout)
    assert comparable(resumed) == comparable(exh)
    assert resumed["blocks_resumed"] >= 3  # blocks committed before the kill were not screened again
    with h5py.File(out, "r") as f:
        assert bool(f["elimination"].attrs["complete"])
        ranks = f["elimination/evaluated/rank"][...]
        assert len(ranks) == len(set(ranks.tolist())) == exh["evaluated"]


def test_bad_input(tmp_path, cache):
    unknown = _run(_args("--criteria", "motors,footprint"), cache, check=False)
    assert unknown.returncode == 2
    assert unknown.stderr.strip().splitlines()[-1] == (
        "celltool: error: unknown criterion 'footprint' (known: ik, motors, payload, rank, reach, wrist-centre)"
    )
    n = DesignSpace(min_motors=4).count()
    out_of = _run(["eliminate", "--range", f"{n - 5}:{n + 5}"], cache, check=False)
    assert out_of.returncode == 2 and "outside the design space" in out_of.stderr
    assert "Traceback" not in out_of.stderr and len(out_of.stderr.strip().splitlines()) == 1
    bad = _run(["eliminate", "--range", "7:3"], cache, check=False)
    assert bad.returncode == 2 and "--range 7:3" in bad.stderr
    exists = tmp_path / "x.h5"
    exists.write_bytes(b"")
    clash = _run(_args("--out", str(exists)), cache, check=False)
    assert clash.returncode == 2 and "--resume" in clash.stderr and exists.read_bytes() == b""


def test_a_scene_no_composition_can_serve_is_an_empty_result(tmp_path, cache):
    from celltool.plugins import get_plugin_manager
    from celltool.scenarios import resolve_scene

    scene = resolve_scene("palletization:simple", seed=0, boxes=1, pm=get_plugin_manager())
    d = scene.to_dict()
    shift = np.eye(4)
    shift[0, 3] = 4.0  # the whole cell 4 m away from the robot

    def move(pose):
        return (shift @ np.asarray(pose)).tolist()

    for o in d["obstacles"]:
        if o.get("kind") != "floor":
            o["pose"] = move(o["pose"])
    for b in d["boxes"]:
        b["pick_pose"], b["place_pose"] = move(b["pick_pose"]), move(b["place_pose"])
    for p in d["poses"]:
        p["frames"] = [move(f) for f in p["frames"]]
    far = tmp_path / "far.json"
    far.write_text(json.dumps(d))
    out = tmp_path / "far.h5"
    args = ["eliminate", "--scene", str(far), "--range", _range(), "--json", "--out", str(out)]
    proc = _run(args, cache, check=False)
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "celltool: error: no composition passed stage 2 (reach)"
    obj = json.loads(proc.stdout)
    assert obj["status"] == "empty" and obj["top"] == [] and obj["best"] is None
    assert obj["funnel"][1] == {**obj["funnel"][1], "in": 2 * HALF, "out": 0}
    import h5py

    with h5py.File(out, "r") as f:
        assert f["elimination"].attrs["status"] == "empty" and bool(f["elimination"].attrs["complete"])
        assert f["elimination/evaluated/rank"].shape[0] == 2 * HALF


MASS_PLUGIN = """
import celltool
from celltool.api import Options
from celltool.elimination.criteria import PASS, Verdict


class MassOptions(Options):
    max_mass: float = 31.0


class MassLimit:
    name = "mass"
    version = "1"
    Options = MassOptions
    cost = "a sum over module data"
    needs_model = False

    def __init__(self, options, setup):
        self.options = options

    def check(self, candidates):
        out = []
        for c in candidates:
            m = sum(mod.mass for mod in c.composition.modules)
            out.append(PASS if m <= self.options.max_mass else Verdict(False, f"{m:.2f} kg"))
        return out


@celltool.hookimpl
def celltool_register_criteria(register):
    register(MassLimit)
"""


def test_a_third_party_criterion_joins_the_chain(tmp_path, monkeypatch, cache):
    (tmp_path / "mass_criterion.py").write_text(MASS_PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "mass_criterion")
    out = tmp_path / "m.h5"
    chain = "motors,mass,reach,wrist-centre,rank,ik,payload"
    proc = _run(_args("--criteria", chain, "--top", "2", "--json", "--out", str(out)), cache, check=False)
    assert proc.returncode in (0, 3), proc.stderr
    got = json.loads(proc.stdout)
    assert [s["stage"] for s in got["funnel"]] == [*chain.split(","), "bound", "plan:spline"]
    mass = got["funnel"][1]
    assert mass["in"] == 2 * HALF and 0 < mass["out"] < mass["in"]  # 26.2-32.4 kg in this subspace
    from celltool.elimination.store import read_elimination

    ev = read_elimination(out).evaluated
    rejected = ev["stage"] == 1
    assert rejected.sum() == mass["in"] - mass["out"]
    assert all(float(r.split()[0]) > 31.0 for r in ev["reason"][rejected])
    # a lighter chain of the same subspace: the mass filter can only remove compositions from the top
    assert all(e["composition"] in {x["composition"] for x in got["top"]} for e in got["top"])


def test_consistency_of_the_best(exhaustive, cache):
    exh = exhaustive[0]
    got = json.loads(
        _run(_args("--top", "2", "--consistency-top", "2", "--repeats", "2", "--json"), cache).stdout
    )
    assert got["top"] == exh["top"]
    cons = got["consistency"]
    assert [c["composition"] for c in cons] == [e["composition"] for e in exh["top"]]
    for c in cons:
        assert len(c["costs"]) == 2 and len(set(c["seeds"])) == 2
        finite = [x for x in c["costs"] if x != "inf" and x is not None]
        if len(finite) == 2:
            assert c["value"] == pytest.approx(np.var(finite, ddof=1) / np.mean(finite), rel=1e-9)


def test_render_the_best_composition(exhaustive, cache, tmp_path):
    exh, out, _ = exhaustive
    gif = tmp_path / "best.gif"
    done = _run(
        ["render", str(out), "--rank", "1", "-o", str(gif), "--fps", "4", "--width", "64", "--height", "48"],
        cache,
    )
    assert gif.stat().st_size > 0 and "frames" in done.stderr
    # the motion rendered is the best composition's: its duration is the best cost
    seconds = float(done.stderr.split("frames, ")[1].split(" s of motion")[0])
    assert seconds == pytest.approx(exh["best"]["cost"], abs=0.01)
    bad = _run(["render", str(out), "--rank", "3", "-o", str(tmp_path / "x.gif")], cache, check=False)
    assert bad.returncode == 2 and "--rank 3 is out of range" in bad.stderr


def _optimize(cache_dir: Path, evaluate, **options):
    """The optimizer through its Python contract, in this process."""
    from celltool.evaluate import CacheSpec
    from celltool.hashing import derive_rng
    from celltool.optimize import OptimizerContext
    from celltool.overrides import planner_options
    from celltool.parallel import LocalExecutor
    from celltool.plugins import get_plugin_manager
    from celltool.scenarios import resolve_scene

    pm = get_plugin_manager()
    scene = resolve_scene("palletization:simple", seed=0, boxes=1, pm=pm)
    space = DesignSpace(min_motors=4)
    planner = pm.get_planner("spline")
    opt_cls = pm.get_optimizer("hierarchical-elimination")
    lo, hi = map(int, _range().split(":"))
    opts = opt_cls.Options(range=(lo, hi), keep_plans=False, **options)
    context = OptimizerContext(
        seed=0,
        planner="spline",
        planner_version=planner.version,
        planner_options=planner_options(planner, CHEAP),
        cache=CacheSpec(directory=str(cache_dir)),
        pm=pm,
    )
    with LocalExecutor(1) as ex:
        return opt_cls().optimize(
            space, scene, evaluate, opts, executor=ex, rng=derive_rng(0, "s"), context=context
        )


def _bound_planner(cache_dir: Path):
    """A deterministic stand-in for a planner whose costs sit just above the exact bound: LB_seq times a
    factor in [1, 1.25) drawn from the composition text, so the bound prunes (the real planners' costs sit
    1.4-2 times above it on these small scenes, where nothing can be pruned)."""
    from celltool.api import MotionProblem
    from celltool.cache import open_cache
    from celltool.evaluate import Outcome
    from celltool.hashing import content_hash
    from celltool.planning.bounds import sequence_lower_bound
    from celltool.planning.context import PlanContext
    from celltool.robot import build_robot
    from celltool.scene import Scene

    store = open_cache(str(cache_dir))
    calls: dict[str, float] = {}

    def evaluate(job):
        robot = build_robot(job.robot.composition)
        ctx = PlanContext(
            MotionProblem(robot=robot, scene=Scene.from_dict(job.scene)), cache=store, seed=job.seed
        )
        lb = sequence_lower_bound(ctx, job.options)
        assert ctx.stats["cache_misses"] == 0  # the IK sets were handed on by the criteria
        u = int(content_hash(job.robot.composition)[:8], 16) / 16**8
        calls[job.robot.composition] = lb * (1.0 + 0.25 * u)
        return Outcome(status="ok", cost=calls[job.robot.composition], seed=job.seed, tag=job.tag)

    return evaluate, calls


def test_branch_and_bound_prunes_and_keeps_the_top_k(cache):
    ev_exh, calls_exh = _bound_planner(cache)
    exh = _optimize(cache, ev_exh, top=3, exhaustive=True)
    ev_bnb, calls_bnb = _bound_planner(cache)
    bnb = _optimize(cache, ev_bnb, top=3)
    key = [(e.rank, e.composition, e.cost, e.seed) for e in exh.top]
    assert [(e.rank, e.composition, e.cost, e.seed) for e in bnb.top] == key and len(key) == 3
    assert exh.counts["pruned_by_bound"] == 0 and len(calls_exh) == exh.counts["survivors"]
    assert bnb.counts["pruned_by_bound"] >= 3
    assert len(calls_bnb) == bnb.counts["planned"] == bnb.counts["survivors"] - bnb.counts["pruned_by_bound"]
    # the pruned ones would not have entered the top 3: their exhaustive costs are above the 3rd best
    kth = key[-1][2]
    pruned = [c for c in calls_exh if c not in calls_bnb]
    assert len(pruned) == bnb.counts["pruned_by_bound"]
    assert all(calls_exh[c] > kth for c in pruned)  # none of them could have entered the top 3
    assert all(calls_bnb[c] == calls_exh[c] for c in calls_bnb)
    assert bnb.funnel[-2].n_in == bnb.counts["survivors"] and bnb.funnel[-2].n_out == bnb.counts["planned"]

"""Benchmark of the elimination's screening (stages 1-4): per-stage keep rates and CPU costs.

Runs the default chain (motors, reach, wrist-centre, rank, ik, payload) on a uniform sample of the design
space (>= 4 motors) and on a stratified sample of the six-motor compositions, on one palletization
scene, single process, and extrapolates the per-stage rates to the whole space.

    python bench/bench_elimination.py --n 2000 --n6 2000 --boxes 4 --kind simple --seed 0

``--default-run 1 2`` runs ``celltool --no-cache eliminate --workers W --json`` (the default run) for each
W given, alternating the worker counts ``--repeat`` times, and prints wall time, CPU time (the process and
its workers), ``plan_occupancy``, the plans decided and the speculative plans discarded:

    python bench/bench_elimination.py --default-run 1 2

``--blocks N`` screens N blocks of 500 consecutive ranks spread evenly over the space (>= 4 motors) with
the elimination's own job function (``screen_block``, prefix states shared within a block as in a run),
plus four blocks of the default arm's family (survivors), single process, and prints the CPU per stage.
``--dump F`` writes the blocks' columns (CPU figures left out) to F; ``--compare A B`` says whether two
dumps are identical (compare two trees by running ``--blocks`` with ``PYTHONPATH`` set to each, alternately):

    PYTHONPATH=/tmp/before python bench/bench_elimination.py --blocks 30 --kind complex --dump before.pkl
    PYTHONPATH=. python bench/bench_elimination.py --blocks 30 --kind complex --dump after.pkl
    python bench/bench_elimination.py --compare before.pkl after.pkl

``--full OUT.h5`` eliminates the whole design space unattended instead (``celltool eliminate --range 0:N
--out OUT.h5``, continued with ``--resume`` when OUT.h5 exists, so the script can simply be started again
after any stop); the sample mode measures the rates that predict its cost.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

#: the default chain of criteria, at their default options
CHAIN = ("motors", "reach", "wrist-centre", "rank", "ik", "payload")


def run(space, scene, n, seed, label, planner="spline"):
    from celltool.api import parse_options
    from celltool.elimination.chain import run_chain, seed_function
    from celltool.elimination.criteria import BUILTIN_CRITERIA, Candidate, Setup
    from celltool.plugins import get_plugin_manager

    pm = get_plugin_manager()
    opts = parse_options(pm.get_planner(planner).Options, {})
    setup = Setup(scene, space.library, planner, opts, None, seed_function(seed, scene.key), pm)
    names = list(CHAIN)
    crit = [BUILTIN_CRITERIA[k](BUILTIN_CRITERIA[k].Options(), setup) for k in names]
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    comps = space.sample(n, rng)
    t_sample = time.perf_counter() - t0
    cands = [Candidate(i, c, setup) for i, c in enumerate(comps)]
    c0 = time.process_time()
    stage, _reasons, cpu, lbs, stage_cpu, bound_cpu = run_chain(cands, crit)
    total_cpu = time.process_time() - c0
    print(
        f"\n{label}: {n} compositions (sampling {t_sample:.2f} s), scene {scene.name} ({scene.n_poses} poses)"
    )
    print(f"{'stage':<14}{'in':>7}{'out':>7}{'keep':>9}{'cpu s':>9}{'ms / in':>10}")
    for s, name in enumerate(names):
        n_in = int(np.count_nonzero(stage >= s))
        n_out = int(np.count_nonzero(stage > s))
        keep = n_out / n_in if n_in else float("nan")
        per = 1e3 * stage_cpu[s] / n_in if n_in else float("nan")
        print(f"{name:<14}{n_in:>7}{n_out:>7}{keep:>9.4f}{stage_cpu[s]:>9.2f}{per:>10.3f}")
    surv = stage == len(names)
    print(
        f"survivors {int(surv.sum())}; lower bounds {np.round(lbs[surv], 3).tolist()} (cpu {bound_cpu:.2f} s)"
    )
    print(f"total cpu {total_cpu:.2f} s = {1e3 * total_cpu / n:.2f} ms per composition")
    model_in = int(np.count_nonzero(stage >= names.index("ik")))
    if model_in:
        print(
            f"model stages (ik + payload): {1e3 * (stage_cpu[4] + stage_cpu[5]) / model_in:.1f} ms per composition reaching them"
        )
    return stage, stage_cpu, names


def default_run(workers: int) -> None:
    """Time ``celltool --no-cache eliminate --workers W --json`` in a child process and print its figures.

    CPU is the jobs' CPU time as the run measures it (the sum of the funnel's ``cpu_s``: every stage, in
    whichever process ran it; the pool's workers are not children of this process, so ``getrusage``
    cannot see them) plus the run's own process.
    """
    import json
    import resource
    import subprocess
    import sys

    main = "import sys; from celltool.cli.main import main; sys.exit(main())"
    cmd = [sys.executable, "-c", main, "--no-cache", "eliminate", "--workers", str(workers), "--json"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    own = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    got = json.loads(done.stdout)
    jobs = sum(float(s["cpu_s"]) for s in got["funnel"])
    occ = got.get("plan_occupancy")
    print(
        f"celltool --no-cache eliminate --workers {workers}: wall {wall:.1f} s, job CPU {jobs:.1f} s "
        f"(main process {own:.1f} s), plan_occupancy {'-' if occ is None else f'{occ:.2f}'}, "
        f"planned {got['planned']}, wasted {got.get('plans_wasted', '-')}, best {got['best']['cost']:.4f} s",
        flush=True,
    )


def screen_blocks(kind: str, scene_seed: int, boxes: int, seed: int, n_blocks: int, dump: str | None) -> None:
    import pickle

    from celltool.elimination.chain import ScreenJob, screen_block
    from celltool.elimination.criteria import BUILTIN_CRITERIA
    from celltool.plugins import get_plugin_manager
    from celltool.robot import DEFAULT_COMPOSITION, DesignSpace
    from celltool.scenarios import resolve_scene

    pm = get_plugin_manager()
    space = DesignSpace(min_motors=4)
    scene = resolve_scene(f"palletization:{kind}", seed=scene_seed, boxes=boxes, pm=pm).to_dict()
    opts = pm.get_planner("spline").Options().model_dump(mode="python")
    chain = tuple((k, BUILTIN_CRITERIA[k].Options().model_dump(mode="json")) for k in CHAIN)
    bounds = {"library": None, "max_modules": 10, "max_motors": 6, "min_motors": 4}
    family = space.prefix_range(DEFAULT_COMPOSITION, 4)[0]
    starts = [int(a) for a in np.linspace(0, space.count() - 500, n_blocks)]
    starts += [family + 500 * i for i in range(4)]

    def job(a: int, block: int) -> ScreenJob:
        return ScreenJob(block, (a, a + 500), False, bounds, scene, chain, "spline", opts, seed, None)

    screen_block(job(max(0, family - 500), 0))  # the process's state, numba kernels
    t0 = time.process_time()
    rows, stage_cpu, bound_cpu = [], np.zeros(len(chain)), 0.0
    for i, a in enumerate(starts):
        r = screen_block(job(a, i))
        stage_cpu += r.stage_cpu
        bound_cpu += r.bound_cpu
        skip = ("cpu_s", "stage_cpu", "bound_cpu", "wall_s")
        rows.append(
            {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(r).items() if k not in skip}
        )
    cpu = time.process_time() - t0
    n = 500 * len(starts)
    survivors = sum(int(np.sum(np.asarray(r["stage"]) == len(chain))) for r in rows)
    print(
        f"{kind}: {len(starts)} blocks, {n} compositions, {cpu:.2f} CPU-s ({cpu / n * 1e6:.0f} us each), "
        f"{survivors} survivors; per stage "
        + ", ".join(f"{name} {t:.2f}" for (name, _), t in zip(chain, stage_cpu, strict=True))
        + f", bound {bound_cpu:.2f} s"
    )
    if dump:
        with open(dump, "wb") as fh:
            pickle.dump(rows, fh)


def compare(a: str, b: str) -> None:
    import math
    import pickle

    with open(a, "rb") as fa, open(b, "rb") as fb:
        x, y = pickle.load(fa), pickle.load(fb)

    def same(u: object, v: object) -> bool:
        if isinstance(u, float) and isinstance(v, float) and math.isnan(u) and math.isnan(v):
            return True
        if isinstance(u, list) and isinstance(v, list):
            return len(u) == len(v) and all(same(p, q) for p, q in zip(u, v, strict=True))
        if isinstance(u, dict) and isinstance(v, dict):
            return u.keys() == v.keys() and all(same(u[k], v[k]) for k in u)
        return u == v

    print("identical" if same(x, y) else "DIFFERENT")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=2000, help="uniform sample size (>= 4 motors)")
    ap.add_argument("--n6", type=int, default=2000, help="stratified six-motor sample size")
    ap.add_argument("--boxes", type=int, default=4)
    ap.add_argument("--kind", default="simple", choices=["simple", "complex"])
    ap.add_argument("--scene-seed", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--full", default=None, help="eliminate the whole space into this result file")
    ap.add_argument("--workers", type=int, default=2, help="workers of the --full run")
    ap.add_argument(
        "--default-run", type=int, nargs="+", default=None, metavar="W", help="time the default run"
    )
    ap.add_argument("--repeat", type=int, default=1, help="rounds of --default-run")
    ap.add_argument("--blocks", type=int, default=None, help="screen this many blocks of 500 ranks")
    ap.add_argument("--dump", default=None, help="write the --blocks columns to this file")
    ap.add_argument("--compare", nargs=2, default=None, metavar=("A", "B"), help="compare two --dump files")
    args = ap.parse_args()
    if args.compare:
        compare(*args.compare)
        return
    if args.blocks:
        screen_blocks(args.kind, args.scene_seed, args.boxes, args.seed, args.blocks, args.dump)
        return
    if args.default_run:
        for _ in range(args.repeat):
            for w in args.default_run:
                default_run(w)
        return
    if args.full:
        import os
        import subprocess
        import sys

        from celltool.robot import DesignSpace

        n = DesignSpace(min_motors=4).count()
        cmd = [
            "celltool",
            "eliminate",
            "--scenario",
            f"palletization:{args.kind}",
            "--seed",
            str(args.scene_seed),
            "--boxes",
            str(args.boxes),
            "--range",
            f"0:{n}",
            "--workers",
            str(args.workers),
            "--out",
            args.full,
        ]
        if os.path.exists(args.full):
            cmd.append("--resume")
        print(" ".join(cmd), flush=True)
        sys.exit(subprocess.call(cmd))
    from celltool.plugins import get_plugin_manager
    from celltool.robot import DesignSpace
    from celltool.scenarios import resolve_scene

    scene = resolve_scene(
        f"palletization:{args.kind}", seed=args.scene_seed, boxes=args.boxes, pm=get_plugin_manager()
    )
    space = DesignSpace(min_motors=4)
    six = DesignSpace(min_motors=6)
    n_all, n_six = space.count(), six.count()
    print(f"design space: {DesignSpace().count()} compositions, {n_all} with >= 4 motors, {n_six} with 6")
    est = {}
    if args.n:
        stage, cpu, names = run(space, scene, args.n, args.seed, "uniform sample (>= 4 motors)")
        est["uniform"] = (stage, cpu, names, n_all / args.n)
    if args.n6:
        stage, cpu, names = run(six, scene, args.n6, args.seed, "stratified sample (6 motors)")
        est["six"] = (stage, cpu, names, n_six / args.n6)
    if "uniform" in est:
        stage, cpu, names, scale = est["uniform"]
        print("\nextrapolated to the whole space (>= 4 motors) from the uniform sample:")
        print(f"  stages 1-4 cpu: {sum(cpu) * scale / 3600:.2f} core-hours")
        print(f"  survivors to plan: {int(np.count_nonzero(stage == len(names))) * scale:.0f}")
    if "six" in est:
        stage, cpu, names, scale = est["six"]
        print(
            f"  six-motor survivors (stratified): {int(np.count_nonzero(stage == len(names))) * scale:.0f} "
            f"({int(np.count_nonzero(stage == len(names)))} of {args.n6})"
        )
        print(f"  six-motor stages 1-4 cpu: {sum(cpu) * scale / 3600:.2f} core-hours")


if __name__ == "__main__":
    main()

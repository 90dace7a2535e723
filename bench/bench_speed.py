"""Benchmark of the planner speed figures, the compiled checker against the numpy reference path.

Run: ``python bench/bench_speed.py [--baseline DIR] [--skip plan,fail,graph]``

Three figures, each measured for both checker backends alternately in this one run (ratios: reference
time / default time):

1. ``plan``: CPU seconds (user + system, of the child process) of the default ``celltool --no-cache plan``
   (the embedded complex scene, seed 5, 4 boxes, the 6-axis default composition, ``spline``), with
   ``CELLTOOL_CHECKER=numpy -o failure_budget=null`` (reference) and with the defaults. With
   ``--baseline DIR`` (the source tree of an earlier celltool, e.g. from ``git archive``; a
   ``celltool_plugins`` link to its ``plugins`` folder is made if missing) the same command also runs on
   that tree (``PYTHONPATH=DIR``), the real "before".
2. ``fail`` (with ``--fail-composition C``): the CPU of a composition that fails in the planner (a
   segment that no candidate connects) against the default composition that succeeds, same scene;
   ``--fail-variants`` picks ``reference``, ``default`` or both, ``--repeat`` the runs of each pair
   (alternating). The reference tries every candidate with the numpy checker, about 1.7 s each, so a
   failing segment of a thousand candidates costs it about half an hour. The target is fail / success
   <= 1.5 with the defaults; ``base-ml-mma-l45-mla-mla-r45-msa-ms-vac`` fails on the default scene (segment
   2 is given up after 32 failed candidates): ``--fail-composition base-ml-mma-l45-mla-mla-r45-msa-ms-vac
   --fail-variants default --repeat 2 --skip plan,hopeless,graph``. ``hopeless``: the CPU of one failed
   stage-1 run (a candidate whose end configuration collides, so no VP-STO candidate is feasible), the
   price of every failed candidate of a hopeless segment, and what 384 of them (a 6-axis segment) and
   ``failure_budget`` of them cost.
3. ``graph``: ``near-optimal`` at its default settings on the 2-box benchmark scene of
   ``bench_planners.py`` (complex, seed 2, 2 boxes) is too slow to run twice here (hours), so this times
   a fixed sample of its edge ways (the same VP-STO runs, ``GRAPH_VPSTO_DEFAULTS``, between IK nodes of
   consecutive poses) with both backends and extrapolates: the planner's time is the sum of its way runs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def celltool_plan(args: list[str], env: dict[str, str], tree: str | None = None) -> tuple[float, dict]:
    """CPU seconds of one ``celltool --no-cache plan --json ARGS`` child and its JSON answer."""
    env = {**os.environ, **env}
    if tree is not None:
        env["PYTHONPATH"] = tree
    code = "import sys; from celltool.cli.main import main; sys.argv[0] = 'celltool'; main()"
    t0 = child_cpu()
    proc = subprocess.run(
        [sys.executable, "-c", code, "--no-cache", "plan", "--json", *args],
        cwd=tree or "/",  # `python -c` puts the working directory first on sys.path
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    cpu = child_cpu() - t0
    try:
        answer = json.loads(proc.stdout)
    except json.JSONDecodeError:
        answer = {"status": f"exit {proc.returncode}: {proc.stderr.strip()[-200:]}", "cost": float("nan")}
    return cpu, answer


REFERENCE = ({"CELLTOOL_CHECKER": "numpy"}, ["-o", "failure_budget=null"])
DEFAULT = ({"CELLTOOL_CHECKER": "compiled"}, [])


def bench_plan(baseline: str | None, repeat: int) -> None:
    print("\n== default `celltool --no-cache plan` (complex scene seed 5, 4 boxes, 6-axis, spline)")
    variants = [("reference (numpy checker, no budget)", REFERENCE, None), ("default", DEFAULT, None)]
    if baseline:
        variants.insert(0, ("baseline tree", ({}, []), baseline))
    cpu: dict[str, list[float]] = {v[0]: [] for v in variants}
    for _ in range(repeat):
        for label, (env, extra), tree in variants:  # alternate
            t, ans = celltool_plan(extra, env, tree)
            cpu[label].append(t)
            print(f"  {label:<38} CPU {t:7.1f} s   cost {ans.get('cost')}  {ans.get('status')}", flush=True)
    best = {k: min(v) for k, v in cpu.items()}
    for label in best:
        print(f"  best {label:<33} {best[label]:7.1f} s   ratio {best[label] / best['default']:.2f}x")


def bench_fail(composition: str, variants: list[str], repeat: int) -> None:
    print(f"\n== a composition that fails ({composition}) vs the default composition, default scene")
    chosen = {"reference": REFERENCE, "default": DEFAULT}
    cpu: dict[tuple[str, str], list[float]] = {}
    for label in variants:
        env, extra = chosen[label]
        for _ in range(repeat):
            for what, comp in (("succeeds", None), ("fails", composition)):  # alternate
                args = extra + ([] if comp is None else ["-c", comp])
                t, ans = celltool_plan(args, env)
                cpu.setdefault((label, what), []).append(t)
                tried = ans.get("stats", {}).get("tried")
                print(
                    f"  {label:<10} {what:<9} CPU {t:7.1f} s  {ans.get('status')}  tried {tried}", flush=True
                )
        fails, succeeds = cpu[(label, "fails")], cpu[(label, "succeeds")]
        print(
            f"  {label:<10} fails / succeeds: best {min(fails) / min(succeeds):.2f}x, "
            f"mean {np.mean(fails) / np.mean(succeeds):.2f}x"
        )


def timed_edge(problem, seed: int, backend: str, k: int, qs, qe, opts, stage: str, planner: str):
    """One VP-STO edge run in a fresh plan context with the checker ``backend``: (edge, CPU seconds)."""
    from celltool.motion import check
    from celltool.planning.context import PlanContext

    old = check.DEFAULT_BACKEND
    check.DEFAULT_BACKEND = backend
    try:
        ctx = PlanContext(problem, cache=None, seed=seed)
        t0 = time.process_time()
        ev = ctx.vpsto_edge(k, qs, qe, opts, stage=stage, planner=planner)
        return ev, time.process_time() - t0
    finally:
        check.DEFAULT_BACKEND = old


def bench_hopeless(runs: int) -> None:
    """CPU of failed stage-1 runs (the price of every failed candidate of a hopeless segment)."""
    from celltool_plugins.planner_spline import STAGE1

    from celltool.api import MotionProblem
    from celltool.planning.context import PlanContext
    from celltool.planning.greedy import DEFAULT_FAILURE_BUDGET
    from celltool.robot import resolve_robot
    from celltool.scenarios import resolve_scene

    scene = resolve_scene("palletization:complex", seed=5, boxes=4)
    robot = resolve_robot()
    problem = MotionProblem(robot=robot, scene=scene)
    ctx = PlanContext(problem, cache=None, seed=5)
    k = 0
    qs = ctx.ik(0)[0]
    rng = np.random.default_rng(0)
    Q = rng.uniform(-np.pi, np.pi, (2000, robot.nq))
    targets = Q[ctx.checker(k).collisions(Q)][:runs]  # colliding ends: no candidate can be feasible
    cpu = {"numpy": 0.0, "compiled": 0.0}
    for i, qe in enumerate(targets):
        for backend in ("numpy", "compiled"):  # alternate
            ev, t = timed_edge(problem, 5, backend, k, qs, qe, STAGE1, "feasibility", f"bench/{i}")
            cpu[backend] += t
            assert not ev.valid
    print(
        f"\n== failed stage-1 runs (hopeless candidates, segment {k} of the default plan), {runs} per backend"
    )
    for backend, t in cpu.items():
        per = t / max(len(targets), 1)
        print(
            f"  {backend:<9} {per:6.2f} s CPU per failed candidate: a hopeless segment of 384 candidates "
            f"{384 * per:7.1f} s, with failure_budget {DEFAULT_FAILURE_BUDGET}: {DEFAULT_FAILURE_BUDGET * per:6.1f} s"
        )


def bench_graph(n_ways: int) -> None:
    from celltool.api import MotionProblem
    from celltool.motion.vpsto import VPSTOOptions
    from celltool.motion.ways import extend_many
    from celltool.planning.context import PlanContext
    from celltool.planning.ik_graph import GRAPH_EDGE_LABEL, GRAPH_VPSTO_DEFAULTS
    from celltool.robot import resolve_robot
    from celltool.scenarios import resolve_scene

    scene = resolve_scene("palletization:complex", seed=2, boxes=2)
    robot = resolve_robot()
    problem = MotionProblem(robot=robot, scene=scene)
    opts = VPSTOOptions(**GRAPH_VPSTO_DEFAULTS)
    print(
        f"\n== near-optimal edge ways at the default settings ({scene.name}, 2 boxes, seed 2): "
        f"{n_ways} VP-STO way runs per backend"
    )
    ctx0 = PlanContext(problem, cache=None, seed=2)
    rng = np.random.default_rng(0)
    jobs = []
    for k in range(scene.n_segments):
        Qa, Qb = ctx0.ik(k), ctx0.ik(k + 1)
        if len(Qa) == 0 or len(Qb) == 0:
            continue
        ends, _, _ = extend_many(Qa[0], Qb, robot.q_lower, robot.q_upper)
        jobs.append((k, Qa[0], ends[rng.integers(len(ends))]))
    jobs = [jobs[i % len(jobs)] for i in range(n_ways)]
    cpu = {"numpy": 0.0, "compiled": 0.0}
    for i, (k, qs, qe) in enumerate(jobs):
        T = {}
        for backend in ("numpy", "compiled"):  # alternate
            ev, t = timed_edge(problem, 2, backend, k, qs, qe, opts, "graph", GRAPH_EDGE_LABEL)
            cpu[backend] += t
            T[backend] = ev.T
        print(f"  way {i}: segment {k}, T numpy {T['numpy']:.4f} compiled {T['compiled']:.4f}", flush=True)
    ratio = cpu["numpy"] / cpu["compiled"]
    print(
        f"  CPU per way run: numpy {cpu['numpy'] / n_ways:.2f} s, compiled {cpu['compiled'] / n_ways:.2f} s; "
        f"ratio {ratio:.2f}x (extrapolated near-optimal speed-up)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="source tree of an earlier celltool to time as well")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each plan per variant (plan, fail)")
    ap.add_argument("--fail-composition", default=None, help="a composition that fails in the planner")
    ap.add_argument(
        "--fail-variants",
        default="reference,default",
        help="comma-separated variants of the fail figure: reference, default",
    )
    ap.add_argument("--hopeless", type=int, default=4, help="failed stage-1 runs per backend")
    ap.add_argument("--ways", type=int, default=6, help="near-optimal way runs per backend")
    ap.add_argument("--skip", default="", help="comma-separated figures to skip: plan, fail, hopeless, graph")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    variants = [v for v in args.fail_variants.split(",") if v]
    unknown = sorted(set(variants) - {"reference", "default"})
    if unknown:
        ap.error(f"unknown --fail-variants {','.join(unknown)} (known: reference, default)")
    if args.baseline:
        link = Path(args.baseline) / "celltool_plugins"
        if not link.exists():
            link.symlink_to(Path(args.baseline).resolve() / "plugins")
    print(f"load: {os.getloadavg()}; one thread per process (OPENBLAS_NUM_THREADS=1)")
    if "plan" not in skip:
        bench_plan(args.baseline, args.repeat)
    if "fail" not in skip and args.fail_composition:
        bench_fail(args.fail_composition, variants, args.repeat)
    if "hopeless" not in skip:
        bench_hopeless(args.hopeless)
    if "graph" not in skip:
        bench_graph(args.ways)


if __name__ == "__main__":
    main()

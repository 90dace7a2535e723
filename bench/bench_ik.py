"""Benchmark of the batched IK: both backends per pose, and the elimination's ik stage per composition.

Run: ``python bench/bench_ik.py [--poses 20] [--seeds 48] [--stage 3000]``

Robots: the UR5 of example-robot-data (``tool0``) and, when the module library loads, celltool's default
6-axis composition. Poses are forward kinematics of random configurations. For each robot and each
backend (``compiled``, the default, and the ``numpy`` reference) it prints

* one pose at a time (``solve``) and all poses in one batch (``solve_many``): milliseconds per pose,
  microseconds per problem-iteration (one DLS step of one seed), seeds converged, distinct solutions;
* for the numpy backend, the serial way: the same DLS iteration run one seed at a time (a Python loop
  over seeds), in microseconds per problem-iteration, and the ratio to the batched solver.

``--stage N``: the elimination's ik stage on the 4-box simple palletization scene of seed 5, as in
``celltool eliminate --scenario palletization:simple --seed 5 --boxes 4 --min-motors 6 --sample N``: the
compositions of a uniform sample of N that pass stages 2-4 go through the ik criterion with each backend,
alternating (CPU milliseconds per composition entering the stage, verdicts compared), then once more
with a cache written by a ``spline`` setup and read by an ``ompl10`` one (the second planner's CPU as a
share of the first's).

Times are CPU seconds of this process (robust on a shared machine; BLAS runs one thread), with wall
time next to the per-pose figures. The process is pinned to one CPU core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from celltool.motion.ik import BACKENDS, IKOptions, IKRobot, InverseKinematics  # noqa: E402


def robots():
    import pinocchio as pin
    from motion_fixtures import ur5_urdf_path

    model = pin.buildModelFromUrdf(str(ur5_urdf_path()))
    yield (
        "UR5 (example-robot-data)",
        IKRobot(
            model, model.getFrameId("tool0"), model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
        ),
    )
    try:
        from celltool.robot import resolve_robot

        robot = resolve_robot()
    except Exception as exc:  # the module library is optional for this benchmark
        print(f"(default composition skipped: {exc})")
        return
    yield f"default composition {robot.name}", robot


def poses(ik: InverseKinematics, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    Q = rng.uniform(-np.pi, np.pi, size=(n, ik.nq))
    return list(ik.chain.tip_pose(Q))


def serial_us_per_problem_iteration(ik: InverseKinematics, T: np.ndarray, n_seeds: int) -> float:
    """The same DLS iteration, one seed at a time (the serial way)."""
    rng = np.random.default_rng(0)
    Rd, pd = T[None, :3, :3], T[None, :3, 3]
    total_rows = 0
    c0 = time.process_time()
    for _ in range(n_seeds):
        _, _, rows = ik._iterate(ik._seeds(rng, 1), Rd, pd)
        total_rows += rows
    return 1e6 * (time.process_time() - c0) / max(total_rows, 1)


def per_pose(robot, opts: IKOptions, n_poses: int) -> None:
    """One robot: both backends, one pose per call and all poses in one batch."""
    for backend in BACKENDS:
        ik = InverseKinematics(robot, opts, backend=backend)
        rng = np.random.default_rng(1)
        P = poses(ik, n_poses, rng)
        ik.solve(P[0], np.random.default_rng(0))  # warm-up (loads the compiled kernels)
        c0, t0 = time.process_time(), time.perf_counter()
        single = [ik.solve_detailed(T, np.random.default_rng(i)) for i, T in enumerate(P)]
        t_single, c_single = time.perf_counter() - t0, time.process_time() - c0
        rows_single = sum(r.batch_row_iterations for r in single)
        c0, t0 = time.process_time(), time.perf_counter()
        many = ik.solve_many_detailed(P, [np.random.default_rng(i) for i in range(len(P))])
        t_many, c_many = time.perf_counter() - t0, time.process_time() - c0
        rows_many = many[0].batch_row_iterations
        conv = np.mean([r.converged_seeds / r.seeds for r in single])
        n_sol = [r.solutions.shape[0] for r in single]
        us_single = 1e6 * c_single / rows_single
        us_many = 1e6 * c_many / rows_many
        print(
            f"  [{backend}] seeds converged: {100 * conv:.1f} %; solutions per pose: median "
            f"{int(np.median(n_sol))}, min {min(n_sol)}, max {max(n_sol)}; "
            f"{rows_single / (len(P) * opts.n_seeds):.1f} iterations per seed"
        )
        print(
            f"  [{backend}] solve (one pose per call): {1e3 * c_single / len(P):.3f} ms CPU per pose "
            f"({1e3 * t_single / len(P):.3f} ms wall), {us_single:.2f} us CPU per problem-iteration"
        )
        print(
            f"  [{backend}] solve_many (all poses in one batch): {1e3 * c_many / len(P):.3f} ms CPU per pose "
            f"({1e3 * t_many / len(P):.3f} ms wall), {us_many:.2f} us CPU per problem-iteration"
        )
        if backend == "numpy":
            us_serial = serial_us_per_problem_iteration(ik, P[0], opts.n_seeds)
            print(
                f"  [numpy] serial (one seed per call, same iteration): {us_serial:.1f} us CPU per "
                f"problem-iteration (serial / solve_many = {us_serial / us_many:.1f}x)"
            )


def stage(n_sample: int, rounds: int = 2) -> None:
    """The elimination's ik stage per composition entering it, per backend, and from a shared cache."""
    import tempfile

    from celltool.api import parse_options
    from celltool.cache import open_cache
    from celltool.elimination.chain import run_chain, seed_function
    from celltool.elimination.criteria import BUILTIN_CRITERIA, Candidate, Setup
    from celltool.elimination.run import sample_ranks
    from celltool.plugins import get_plugin_manager
    from celltool.robot import DesignSpace
    from celltool.scenarios import resolve_scene

    pm = get_plugin_manager()
    scene = resolve_scene("palletization:simple", seed=5, boxes=4, pm=pm)
    space = DesignSpace(min_motors=6)

    def setup_of(planner: str, cache=None) -> Setup:
        opts = parse_options(pm.get_planner(planner).Options, {})
        return Setup(scene, space.library, planner, opts, cache, seed_function(5, scene.key), pm)

    def criteria(setup: Setup, names: tuple[str, ...]) -> list:
        return [BUILTIN_CRITERIA[n](BUILTIN_CRITERIA[n].Options(), setup) for n in names]

    setup = setup_of("spline")
    ranks = sample_ranks(space.count(), n_sample, np.random.default_rng(5))
    cands = [Candidate(int(r), space.unrank(int(r)), setup) for r in ranks]
    stage_, *_ = run_chain(cands, criteria(setup, ("reach", "wrist-centre", "rank")), lower_bound=False)
    entering = [c.rank for c, s in zip(cands, stage_, strict=True) if s == 3]
    print(f"\nik stage: {n_sample} sampled six-motor compositions, {len(entering)} enter the ik stage")

    def run(setup: Setup) -> tuple[float, list[bool]]:
        crit = criteria(setup, ("ik",))[0]
        todo = [Candidate(r, space.unrank(r), setup) for r in entering]
        c0 = time.process_time()
        verdicts = crit.check(todo)
        return time.process_time() - c0, [v.passed for v in verdicts]

    warm = Candidate(entering[0], space.unrank(entering[0]), setup)
    for backend in BACKENDS:  # load the kernels before timing
        os.environ["CELLTOOL_IK"] = backend
        criteria(setup, ("ik",))[0].check([warm])
    got: dict[str, list[float]] = {b: [] for b in BACKENDS}
    passed: dict[str, list[bool]] = {}
    for _ in range(rounds):
        for backend in BACKENDS:
            os.environ["CELLTOOL_IK"] = backend
            dt, passed[backend] = run(setup_of("spline"))
            got[backend].append(dt)
    for backend in BACKENDS:
        per = [1e3 * t / len(entering) for t in got[backend]]
        print(
            f"  [{backend}] {', '.join(f'{p:.2f}' for p in per)} ms CPU per composition entering "
            f"({sum(passed[backend])} pass)"
        )
    same = passed["numpy"] == passed["compiled"]
    ratio = np.mean(got["numpy"]) / np.mean(got["compiled"])
    print(f"  numpy / compiled: {ratio:.1f}x; the same verdicts: {same}")
    os.environ["CELLTOOL_IK"] = "compiled"
    with tempfile.TemporaryDirectory() as tmp:
        cache = open_cache(tmp)
        first, p1 = run(setup_of("spline", cache))
        second, p2 = run(setup_of("ompl10", cache))
        cache.close()
    print(
        f"  shared screening: spline {1e3 * first / len(entering):.2f} ms per composition (writes the cache), "
        f"then ompl10 {1e3 * second / len(entering):.3f} ms ({100 * second / first:.1f} % of the first; "
        f"the same verdicts: {p1 == p2})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=48)
    ap.add_argument("--stage", type=int, default=0, help="sample size of the ik stage measurement (0: skip)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    opts = IKOptions(n_seeds=args.seeds)
    print(f"IK benchmark (one core): {args.poses} random reachable poses, {args.seeds} seeds each")
    for name, robot in robots():
        print(f"\n{name} (nq = {robot.model.nq})")
        per_pose(robot, opts, args.poses)
    if args.stage:
        stage(args.stage)


if __name__ == "__main__":
    main()

"""Benchmark of the batched IK: both backends per pose, and the elimination's ik stage per composition.

Run: ``python bench/bench_ik.py [--poses 20] [--seeds 48] [--stage 4000 [--scenario simple,complex]
[--rounds 2] [--backends compiled,numpy]] [--no-poses]``

Robots: the UR5 of example-robot-data (``tool0``) and, when the module library loads, celltool's default
6-axis composition. Poses are forward kinematics of random configurations. For each robot and each
backend (``compiled``, the default, and the ``numpy`` reference) it prints

* one pose at a time (``solve``, the IK of one pose with 48 seeds) and all poses in one batch
  (``solve_many``): milliseconds per pose, microseconds per problem-iteration (one DLS step of one seed),
  seeds converged, distinct solutions;
* for the numpy backend, the serial way: the same DLS iteration run one seed at a time (a Python loop
  over seeds), in microseconds per problem-iteration, and the ratio to the batched solver.

``--stage N``: the elimination's ik stage on the 4-box palletization scenes of seed 0 (``--scenario``,
default both kinds), as in ``celltool eliminate --scenario palletization:KIND --seed 0 --boxes 4 --sample
N``: the compositions of that uniform sample that pass stages 2-4 (carrying what those stages handed on)
go through the ik criterion with each backend, alternating for ``--rounds`` rounds. It prints the CPU
milliseconds per composition entering the stage (everything the stage does: the IK pose by pose, the
robot model and checkers where every pose has solutions, the collision tests), the verdicts and a digest
of the IK sets and collision verdicts (equal digests: bit-identical results); the IK of one task pose as
the stage solves it (its alternative frames x 48 seeds: milliseconds per pose, microseconds per
problem-iteration); then the stage once more with a cache written by a ``spline`` setup and read by an
``ompl10`` one (the second planner's CPU as a share of the first's).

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


def stage(kind: str, n_sample: int, rounds: int = 2, backends: tuple[str, ...] = BACKENDS) -> None:
    """The elimination's ik stage per composition entering it, per backend, and from a shared cache.

    The compositions are those of ``celltool eliminate --scenario palletization:KIND --seed 0 --boxes 4
    --sample N`` (the CLI's design space and sample) that pass stages 2-4; each round hands the ik
    criterion fresh candidates that carry what the earlier stages stored (as the chain does).
    """
    import hashlib
    import tempfile

    import celltool.elimination.criteria as criteria_module
    from celltool.api import parse_options
    from celltool.cache import open_cache
    from celltool.elimination.chain import run_chain, seed_function
    from celltool.elimination.criteria import BUILTIN_CRITERIA, Candidate, Setup
    from celltool.elimination.run import sample_ranks
    from celltool.hashing import derive_rng
    from celltool.plugins import get_plugin_manager
    from celltool.robot import DesignSpace
    from celltool.scenarios import resolve_scene

    pm = get_plugin_manager()
    seed = 0
    scene = resolve_scene(f"palletization:{kind}", seed=seed, boxes=4, pm=pm)
    # the CLI's default space (--max-modules 10 --max-motors 6 --min-motors 4)
    space = DesignSpace(min_motors=4)

    def setup_of(planner: str, cache=None) -> Setup:
        opts = parse_options(pm.get_planner(planner).Options, {})
        return Setup(scene, space.library, planner, opts, cache, seed_function(seed, scene.key), pm)

    def criteria(setup: Setup, names: tuple[str, ...]) -> list:
        return [BUILTIN_CRITERIA[n](BUILTIN_CRITERIA[n].Options(), setup) for n in names]

    ranks = sample_ranks(space.count(), n_sample, derive_rng(seed, "elimination", "sample"))
    raw_solutions = criteria_module._raw_solutions

    def entering(setup: Setup) -> list[Candidate]:
        """The candidates that pass stages 2-4, with what those stages handed on (untimed)."""
        cands = [Candidate(int(r), space.unrank(int(r)), setup) for r in ranks]
        stage_, *_ = run_chain(cands, criteria(setup, ("reach", "wrist-centre", "rank")), lower_bound=False)
        return [c for c, s in zip(cands, stage_, strict=True) if s == 3]

    def run(setup: Setup) -> tuple[float, list[bool], str, int]:
        """CPU seconds of the ik criterion on the entering candidates, verdicts, the digest of the IK sets
        of every pose solved (in order) and of the collision verdicts handed on, the poses solved."""
        crit = criteria(setup, ("ik",))[0]
        todo = entering(setup)
        digest = hashlib.sha1()
        solved = [0]

        def recorded(solver, c, i):  # the criterion's own function, its outputs recorded
            Q = raw_solutions(solver, c, i)
            digest.update(np.ascontiguousarray(Q).tobytes())
            solved[0] += 1
            return Q

        criteria_module._raw_solutions = recorded
        try:
            c0 = time.process_time()
            verdicts = crit.check(todo)
            dt = time.process_time() - c0
        finally:
            criteria_module._raw_solutions = raw_solutions
        for c in todo:
            for _, free in c.data["ik_raw"]:
                digest.update(free.tobytes())
        return dt, [v.passed for v in verdicts], digest.hexdigest()[:12], solved[0]

    n_in = len(entering(setup_of("spline")))
    print(
        f"\nik stage, palletization:{kind} seed {seed}, 4 boxes: {n_sample} sampled compositions, "
        f"{n_in} enter the ik stage"
    )
    for backend in backends:  # load the kernels before timing
        os.environ["CELLTOOL_IK"] = backend
        criteria(setup_of("spline"), ("ik",))[0].check(entering(setup_of("spline"))[:1])
    got: dict[str, list[float]] = {b: [] for b in backends}
    passed: dict[str, list[bool]] = {}
    digests: dict[str, str] = {}
    for _ in range(rounds):
        for backend in backends:
            os.environ["CELLTOOL_IK"] = backend
            dt, passed[backend], digests[backend], n_poses = run(setup_of("spline"))
            got[backend].append(dt)
    for backend in backends:
        per = [1e3 * t / n_in for t in got[backend]]
        print(
            f"  [{backend}] {', '.join(f'{p:.2f}' for p in per)} ms CPU per composition entering "
            f"({sum(passed[backend])} pass, {n_poses} poses solved; digest {digests[backend]})"
        )
    if len(backends) == 2:
        same = passed["numpy"] == passed["compiled"]
        ratio = np.mean(got["numpy"]) / np.mean(got["compiled"])
        print(f"  numpy / compiled: {ratio:.1f}x; the same verdicts: {same}")
    pose_ms(setup_of("spline"), entering(setup_of("spline")))
    os.environ["CELLTOOL_IK"] = "compiled"
    with tempfile.TemporaryDirectory() as tmp:
        cache = open_cache(tmp)
        first, p1, *_ = run(setup_of("spline", cache))
        second, p2, *_ = run(setup_of("ompl10", cache))
        cache.close()
    print(
        f"  shared screening: spline {1e3 * first / n_in:.2f} ms per composition (writes the cache), "
        f"then ompl10 {1e3 * second / n_in:.3f} ms ({100 * second / first:.1f} % of the first; "
        f"the same verdicts: {p1 == p2})"
    )


def pose_ms(setup, cands, rounds: int = 3) -> None:
    """The IK of one task pose (its alternative frames x 48 seeds) as the ik stage solves it, compiled:
    the first task pose of every entering composition, CPU milliseconds per pose (the best of ``rounds``)
    and per problem-iteration."""
    from celltool.elimination.criteria import kinematic_robot
    from celltool.planning.context import ik_rng

    os.environ["CELLTOOL_IK"] = "compiled"
    solvers = [InverseKinematics(kinematic_robot(c), IKOptions()) for c in cands]
    frames = [np.asarray(f, dtype=float) for f in setup.scene.poses[0].frames]
    best, rows = np.inf, 0
    for _ in range(rounds):
        rows = 0
        c0 = time.process_time()
        for c, ik in zip(cands, solvers, strict=True):
            rows += ik.solve_detailed(frames, ik_rng(c.seed, frames)).batch_row_iterations
        best = min(best, time.process_time() - c0)
    print(
        f"  IK of one task pose ({len(frames)} frames x 48 seeds, compiled): {1e3 * best / len(cands):.3f} ms "
        f"CPU per pose, {1e6 * best / max(rows, 1):.2f} us per problem-iteration, "
        f"{rows / (len(cands) * len(frames) * 48):.1f} iterations per seed"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=48)
    ap.add_argument("--stage", type=int, default=0, help="sample size of the ik stage measurement (0: skip)")
    ap.add_argument(
        "--scenario",
        default="simple,complex",
        help="palletization kinds of the ik stage measurement, comma-separated",
    )
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of the ik stage measurement")
    ap.add_argument("--backends", default=",".join(BACKENDS), help="IK backends of the ik stage measurement")
    ap.add_argument("--no-poses", action="store_true", help="skip the per-pose measurement of random poses")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    opts = IKOptions(n_seeds=args.seeds)
    print(f"IK benchmark (one core): {args.poses} random reachable poses, {args.seeds} seeds each")
    if not args.no_poses:
        for name, robot in robots():
            print(f"\n{name} (nq = {robot.model.nq})")
            per_pose(robot, opts, args.poses)
    if args.stage:
        for kind in args.scenario.split(","):
            stage(kind.strip(), args.stage, args.rounds, tuple(args.backends.split(",")))


if __name__ == "__main__":
    main()

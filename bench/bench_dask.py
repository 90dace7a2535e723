"""Benchmark of the Dask executor against the local process pool.

Run: ``nice -n 10 python bench/bench_dask.py [--part overhead|scaling|estimate|all] [--jobs N]``
(prints figures; asserts nothing).

- ``overhead``: cost per task on trivial jobs (a job that returns its argument): the local pool with 2
  processes against a 2-worker LocalCluster, one job per Dask task and chunks of 4, 16 and 64; the
  round-trip latency of one task (window 1); the efficiency on 10 ms jobs; and the chunk size that keeps
  the overhead under 5 % for a given job cost.
- ``scaling``: a fixed small workload of real evaluation jobs (plans of the 5-axis default composition in
  one-box palletization scenes, reduced planner settings) on the local pool with 1 and 2 workers and on a
  2-worker LocalCluster; checks that every run gives the same costs.
- ``estimate``: 64 workers at the measured per-plan and per-task figures: jobs in flight, client memory,
  the result rate the client must write, and the client's share of one core.
"""

from __future__ import annotations

import argparse
import math
import os
import pickle
import sys
import time
from collections.abc import Callable
from typing import Any

from celltool.parallel import LocalExecutor
from celltool.parallel.dask import DaskExecutor


def identity(x: Any) -> Any:
    return x


def sleep_10ms(x: Any) -> Any:
    time.sleep(0.01)
    return x


def _timed(fn: Callable[[], Any]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _best(fn: Callable[[], Any], repeats: int = 3) -> float:
    return min(_timed(fn) for _ in range(repeats))


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bench_separate_scheduler(jobs: list[int]) -> dict[str, float]:
    """A ``dask scheduler`` and ``dask worker --nworkers 2`` in their own processes, as on a cluster: the
    client's own CPU per task (what limits a client feeding many workers)."""
    import signal
    import subprocess
    from pathlib import Path

    bindir = Path(sys.executable).parent
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]),
    }
    quiet = {
        "stdout": subprocess.DEVNULL,
        "stderr": subprocess.DEVNULL,
        "start_new_session": True,
        "env": env,
    }
    scheduler = subprocess.Popen(
        [str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        **quiet,
    )
    workers = subprocess.Popen(
        [str(bindir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "2", "--no-dashboard"],
        **quiet,
    )
    figures: dict[str, float] = {}
    try:
        ex = None
        deadline = time.monotonic() + 60
        while ex is None:
            try:
                ex = DaskExecutor(address, connect_timeout=2)
            except Exception:
                if time.monotonic() > deadline:
                    raise
        with ex:
            ex.client.wait_for_workers(2, timeout=120)
            ex.map(identity, jobs[:50])
            cpu0, t0 = time.process_time(), time.perf_counter()
            ex.map(identity, jobs)
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
        figures["remote_client_cpu"] = cpu / len(jobs)
        figures["remote"] = wall / len(jobs)
        print(
            f"separate scheduler + 2 workers  trivial jobs {wall / len(jobs) * 1e6:9.1f} us/job, "
            f"client CPU {cpu / len(jobs) * 1e6:7.1f} us/task"
        )
    finally:
        for proc in (workers, scheduler):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)
    return figures


def bench_overhead(n_jobs: int) -> dict[str, float]:
    jobs = list(range(n_jobs))
    figures: dict[str, float] = {}
    with LocalExecutor(2) as pool:
        pool.map(identity, jobs[:50])  # start the processes
        t = _best(lambda: pool.map(identity, jobs))
        figures["local"] = t / n_jobs
        print(f"local pool, 2 processes     trivial jobs  {t / n_jobs * 1e6:9.1f} us/job  ({n_jobs} jobs)")
    start = time.perf_counter()
    with DaskExecutor(local_workers=2, dashboard=False) as ex:
        print(f"LocalCluster of 2 workers   start-up      {time.perf_counter() - start:9.2f} s")
        ex.map(identity, jobs[:50])
        n_seq = min(300, n_jobs)
        t = _best(lambda: list(ex.imap(identity, jobs[:n_seq], window=1)))
        figures["latency"] = t / n_seq
        print(f"dask, window 1              round trip    {t / n_seq * 1e3:9.2f} ms/task")
        cpu0 = time.process_time()
        t = _timed(lambda: ex.map(identity, jobs))
        cpu = time.process_time() - cpu0
        t = min(t, _best(lambda: ex.map(identity, jobs), 2))
        figures["dask"] = t / n_jobs
        figures["client_cpu"] = cpu / n_jobs
        print(f"dask, 1 job per task        trivial jobs  {t / n_jobs * 1e6:9.1f} us/job  (window 8)")
        print(
            f"dask, client process CPU    per task      {cpu / n_jobs * 1e6:9.1f} us  "
            "(client and the LocalCluster's scheduler)"
        )
    for chunk in (4, 16, 64):
        with DaskExecutor(local_workers=2, chunksize=chunk, dashboard=False) as ex:
            ex.map(identity, jobs[:50])
            t = _best(lambda ex=ex: ex.map(identity, jobs))
            figures[f"dask_chunk{chunk}"] = t / n_jobs
            print(f"dask, {chunk:2d} jobs per task       trivial jobs  {t / n_jobs * 1e6:9.1f} us/job")
    figures.update(bench_separate_scheduler(jobs))
    n_sleep = 200
    ideal = n_sleep * 0.01 / 2
    with LocalExecutor(2) as pool:
        pool.map(identity, jobs[:50])
        t_local = _best(lambda: pool.map(sleep_10ms, jobs[:n_sleep]), 2)
    with DaskExecutor(local_workers=2, dashboard=False) as ex:
        ex.map(identity, jobs[:50])
        t_dask = _best(lambda: ex.map(sleep_10ms, jobs[:n_sleep]), 2)
    print(
        f"10 ms jobs, 2 workers       efficiency    local pool {ideal / t_local:5.1%}, "
        f"dask 1 job/task {ideal / t_dask:5.1%}"
    )
    h = figures["dask"] * 2  # busy time of the 2 workers lost per task
    print(f"overhead per Dask task (2 workers busy)   {h * 1e3:9.2f} ms")
    for cost in (0.001, 0.01, 0.1, 1.0):
        chunk = max(1, math.ceil(h / (0.05 * cost)))
        print(f"  job of {cost * 1e3:6.1f} ms: chunk >= {chunk:5d} for < 5 % overhead")
    return figures


# ---------------------------------------------------------------------------------- real jobs

#: Reduced near-optimal settings (docs/planners.md, "Settings for tests and quick studies").
REDUCED = {
    "ik": {"n_seeds": 16},
    "max_nodes": 2,
    "vpsto": {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 30},
}


def eval_jobs(n_plans: int) -> list[Any]:
    """Plans of the 5-axis default composition in one-box simple scenes (one scene per plan)."""
    from celltool.evaluate import EvalJob, RobotSpec, plan_seed
    from celltool.robot import DEFAULT_COMPOSITION_5AXIS
    from celltool.scenarios import resolve_scene

    jobs = []
    for s in range(n_plans):
        scene = resolve_scene("palletization:simple", seed=100 + s, boxes=1)
        jobs.append(
            EvalJob(
                robot=RobotSpec(composition=DEFAULT_COMPOSITION_5AXIS),
                scene=scene.to_dict(),
                planner="near-optimal",
                options=REDUCED,
                seed=plan_seed(7, "bench", s),
                cache=None,
                tag=s,
            )
        )
    return jobs


def bench_scaling(n_plans: int) -> dict[str, float]:
    from celltool.evaluate import evaluate, init_worker

    jobs = eval_jobs(n_plans)
    warm = eval_jobs(2)
    runs: dict[str, tuple[float, list[Any], float]] = {}

    def run(label: str, make: Callable[[], Any]) -> None:
        with make() as ex:
            ex.map(evaluate, warm)  # every worker builds its state: imports, models, checkers
            start = time.perf_counter()
            out = ex.map(evaluate, jobs)
            wall = time.perf_counter() - start
        cpu = sum(o.cpu_s for o in out)
        runs[label] = (wall, [(o.status, o.cost, o.segments, o.lower_bound) for o in out], cpu)
        print(
            f"{label:26s} {wall:7.2f} s wall  {wall / len(jobs):6.2f} s/plan  "
            f"{cpu / len(jobs):6.2f} s CPU/plan  ({len(jobs)} plans)"
        )

    run("local pool, 1 worker", lambda: LocalExecutor(1, initializer=init_worker))
    run("local pool, 2 workers", lambda: LocalExecutor(2, initializer=init_worker))
    run(
        "LocalCluster, 2 workers",
        lambda: DaskExecutor(local_workers=2, initializer=init_worker, dashboard=False),
    )
    t1, r1, _ = runs["local pool, 1 worker"]
    t2, r2, _ = runs["local pool, 2 workers"]
    td, rd, _ = runs["LocalCluster, 2 workers"]
    print(f"speed-up 1 -> 2 local workers             {t1 / t2:5.2f}x")
    print(f"LocalCluster against the 2-process pool   {td / t2 - 1:+6.1%} wall time")
    print(f"identical outcomes in the three runs: {r1 == r2 == rd}")
    payload = len(pickle.dumps(jobs[0]))
    outcome = len(pickle.dumps(evaluate(jobs[0])))
    print(f"pickled job {payload} bytes, pickled outcome {outcome} bytes")
    return {"plan_s": t1 / len(jobs), "job_bytes": float(payload), "outcome_bytes": float(outcome)}


# ---------------------------------------------------------------------------------- 64 workers


def simulate(
    workers: int, task_s: float, window: int, client_s: float, latency_s: float, n_tasks: int, seed: int = 0
) -> tuple[float, float]:
    """Discrete-event model of the streaming loop: ``workers`` slots, task durations lognormal around
    ``task_s`` (sigma 0.5), a client that spends ``client_s`` per result (gather, bookkeeping, writing,
    submitting the next task) one result at a time, ``latency_s`` from submission to the start on a free
    worker and from the end back to the client. Returns (worker utilisation, client busy fraction)."""
    import heapq

    import numpy as np

    rng = np.random.default_rng(seed)
    durations = task_s * rng.lognormal(-0.125, 0.5, n_tasks)
    free_workers = workers
    events: list[tuple[float, int, int]] = []  # (time, kind 0=arrive at scheduler 1=finish, task)
    client_free_at = 0.0
    client_busy = 0.0
    busy = 0.0
    submitted = 0

    def submit(now: float) -> None:
        nonlocal submitted
        heapq.heappush(events, (now + latency_s, 0, submitted))
        submitted += 1

    for _ in range(min(window, n_tasks)):
        submit(0.0)
    waiting: list[int] = []
    end = 0.0
    while events:
        t, kind, task = heapq.heappop(events)
        if kind == 0:
            waiting.append(task)
        else:
            free_workers += 1
            # the result reaches the client, which handles results one at a time
            start = max(client_free_at, t + latency_s)
            client_free_at = start + client_s
            client_busy += client_s
            end = max(end, client_free_at)
            if submitted < n_tasks:
                submit(client_free_at)
        while waiting and free_workers:
            task = waiting.pop(0)
            free_workers -= 1
            busy += durations[task]
            heapq.heappush(events, (t + durations[task], 1, task))
    return busy / (workers * end), client_busy / end


def estimate(client_s: float, latency_s: float, job_bytes: float, outcome_bytes: float) -> None:
    workers = 64
    window = 4 * workers
    print(
        f"64 workers, window {window} tasks, client {client_s * 1e3:.2f} ms per result, latency {latency_s * 1e3:.1f} ms"
    )
    print(
        f"  client memory for the jobs in flight: {window * (job_bytes + outcome_bytes) / 1e6:.2f} MB "
        f"({job_bytes / 1e3:.1f} kB job + {outcome_bytes / 1e3:.1f} kB outcome, plus Dask's few kB per future)"
    )
    cases = [
        ("spline plan, paper rate per composition", 0.5),
        ("spline plan, celltool default settings", 1.14),
        ("near-optimal plan, reduced settings", 2.0),
        ("cheap-stage block of 1000 compositions", 1.0),
        ("cheap stage, one composition per task", 0.001),
    ]
    for label, task_s in cases:
        use, client = simulate(workers, task_s, window, client_s, latency_s, n_tasks=20 * window)
        print(
            f"  {label:42s} {task_s:7.3f} s/task: {workers / task_s:8.1f} results/s, "
            f"workers busy {use:6.1%}, client busy {client:6.1%}"
        )


def bench_writing(n_rows: int = 200_000, block: int = 1024) -> float:
    """Rows per second the client appends to columnar resizable HDF5 datasets in blocks."""
    import tempfile

    import h5py
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        with h5py.File(f"{tmp}/rows.h5", "w") as f:
            g = f.create_group("evaluated")
            cols = {
                "rank": g.create_dataset("rank", (0,), "i8", maxshape=(None,), chunks=(block,)),
                "cost": g.create_dataset("cost", (0,), "f8", maxshape=(None,), chunks=(block,)),
                "cpu_s": g.create_dataset("cpu_s", (0,), "f8", maxshape=(None,), chunks=(block,)),
                "composition": g.create_dataset(
                    "composition", (0,), h5py.string_dtype(), maxshape=(None,), chunks=(block,)
                ),
            }
            for b in range(0, n_rows, block):
                n = min(block, n_rows - b)
                for name, ds in cols.items():
                    ds.resize((b + n,))
                    if name == "composition":
                        ds[b:] = np.array([f"base-r45-e90-l30-mm-{i}" for i in range(b, b + n)], dtype=object)
                    else:
                        ds[b:] = np.arange(b, b + n)
                f.flush()
        rate = n_rows / (time.perf_counter() - start)
    print(f"result rows appended to HDF5 in blocks of {block}: {rate:,.0f} rows/s")
    return rate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--part", default="all", choices=["overhead", "scaling", "estimate", "all"])
    parser.add_argument("--jobs", type=int, default=2000, help="trivial jobs for the overhead part")
    parser.add_argument("--plans", type=int, default=8, help="real plans for the scaling part")
    args = parser.parse_args(argv)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    over = bench_overhead(args.jobs) if args.part in ("overhead", "all") else {}
    real = bench_scaling(args.plans) if args.part in ("scaling", "all") else {}
    if args.part in ("estimate", "all"):
        bench_writing()
        estimate(
            over.get("remote_client_cpu", over.get("client_cpu", 2e-3)),
            over.get("latency", 5e-3),
            real.get("job_bytes", 3e3),
            real.get("outcome_bytes", 1e3),
        )


if __name__ == "__main__":
    main()

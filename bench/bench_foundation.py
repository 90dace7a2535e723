"""Benchmark of the host machinery: cache, result files, plugin manager and CLI start-up.

Run: ``python bench/bench_foundation.py`` (prints figures; asserts nothing). Uses a temporary directory.
"""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from celltool.cache import open_cache
from celltool.plugins import get_plugin_manager
from celltool.results import PlanRecord, ResultWriter, read_results


def _per_call(fn, n: int) -> float:
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - start) / n


def _writer(directory: str, worker: int, n: int) -> None:
    with open_cache(directory) as cache:
        for i in range(n):
            cache.set("bench", {"w": worker, "i": i}, np.full(6, float(i)))


def bench_cache(root: Path) -> None:
    small = np.arange(12.0).reshape(2, 6)  # an IK set
    large = np.zeros((20_000, 6))  # a sampled trajectory (~1 MB)
    with open_cache(root / "cache") as cache:
        n = 2000
        t_set = _per_call(lambda i: cache.set("ik", {"pose": i}, small), n)
        t_hit = _per_call(lambda i: cache.get("ik", {"pose": i}), n)
        t_miss = _per_call(lambda i: cache.get("ik", {"absent": i}), n)
        t_set_large = _per_call(lambda i: cache.set("plan", {"plan": i}, large), 50)
        t_get_large = _per_call(lambda i: cache.get("plan", {"plan": i}), 50)
    print(f"cache set, small value        {t_set * 1e6:8.1f} us")
    print(f"cache get, hit, small value   {t_hit * 1e6:8.1f} us")
    print(f"cache get, miss               {t_miss * 1e6:8.1f} us")
    print(f"cache set, 0.96 MB array      {t_set_large * 1e3:8.2f} ms")
    print(f"cache get, 0.96 MB array      {t_get_large * 1e3:8.2f} ms")

    workers, per_worker = 4, 500
    ctx = multiprocessing.get_context("spawn")
    start = time.perf_counter()
    procs = [ctx.Process(target=_writer, args=(str(root / "shared"), w, per_worker)) for w in range(workers)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    elapsed = time.perf_counter() - start
    print(
        f"cache, 4 processes x {per_worker} sets   {workers * per_worker / elapsed:8.0f} sets/s (incl. start-up)"
    )


def bench_results(root: Path) -> None:
    n, nq = 1000, 6
    t = np.linspace(0.0, 10.0, n)
    record = PlanRecord(
        planner="spline",
        planner_version="1",
        segments=np.full(7, 10.0 / 7),
        waypoints=np.zeros((8, nq)),
        t=t,
        q=np.zeros((n, nq)),
        qd=np.zeros((n, nq)),
        qdd=np.zeros((n, nq)),
        segment_start=np.arange(7) * (n // 7),
        cost=10.0,
    )
    path = root / "bench.h5"
    with ResultWriter(path, command="bench", request={}) as out:
        out.write_inputs(scene={"poses": []}, robot={"composition": "x"})
        t_add = _per_call(lambda i: out.add_plan(record), 100)
    start = time.perf_counter()
    result = read_results(path)
    t_read = time.perf_counter() - start
    print(f"result file add_plan ({n} samples x {nq})   {t_add * 1e3:8.2f} ms")
    print(f"result file read, {len(result.plans)} plans      {t_read * 1e3:8.1f} ms")


def bench_startup() -> None:
    start = time.perf_counter()
    pm = get_plugin_manager(entry_points=True)
    pm.components()
    print(f"plugin manager + registries   {(time.perf_counter() - start) * 1e3:8.1f} ms (in a warm process)")
    script = Path(sys.executable).parent / "celltool"
    for args in (["--version"], ["plugins", "--json"]):
        runs = []
        for _ in range(5):
            start = time.perf_counter()
            subprocess.run([str(script), *args], check=True, capture_output=True)
            runs.append(time.perf_counter() - start)
        print(f"celltool {' '.join(args):<16} {min(runs) * 1e3:8.0f} ms (best of 5, new process)")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        bench_cache(root)
        bench_results(root)
    bench_startup()


if __name__ == "__main__":
    main()

"""Benchmark of the default plan's CPU outside the checker kernel, for source trees side by side.

Run: ``python bench/bench_overhead.py [--repeat 3] NAME=PYTHONPATH [NAME=PYTHONPATH ...]``

e.g. ``python bench/bench_overhead.py base=/tmp/old:/tmp/old-plugins new=.`` (a tree made with
``git archive``; its ``plugins`` folder must be importable as ``celltool_plugins``, e.g. through a
directory holding a ``celltool_plugins`` link to it). Each tree runs the default
``celltool --no-cache plan --json`` (the embedded complex scene, seed 5, 4 boxes, the 6-axis default
composition, ``spline``) in a child process, the trees alternating, ``--repeat`` times. The child times
``BatchChecker._run_kernel`` (the compiled checker) with ``time.process_time`` and prints the process's
CPU (user + system), the kernel's and the rest, and the plan's cost and segment durations, which must
be the same for every tree when the trees differ only in speed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CHILD = """
import contextlib, io, json, resource, sys, time
from celltool.motion import check
kernel = check.BatchChecker._run_kernel
spent = [0.0]
def timed(self, *args):
    t0 = time.process_time()
    try:
        return kernel(self, *args)
    finally:
        spent[0] += time.process_time() - t0
check.BatchChecker._run_kernel = timed
from celltool.cli.main import run
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    run(["--no-cache", "plan", "--json"])
answer = json.loads(buf.getvalue())
r = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"cpu": r.ru_utime + r.ru_stime, "kernel": spent[0], "cost": answer["cost"],
                  "segments": answer["segments"]}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", help="NAME=PYTHONPATH of a source tree")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    trees = dict(t.split("=", 1) for t in args.trees)
    rows: dict[str, list[dict]] = {name: [] for name in trees}
    for _ in range(args.repeat):
        for name, path in trees.items():
            tree_path = os.pathsep.join(os.path.abspath(p) for p in path.split(os.pathsep))
            env = {**os.environ, "PYTHONPATH": tree_path, "OPENBLAS_NUM_THREADS": "1"}
            proc = subprocess.run(
                [sys.executable, "-c", CHILD], cwd="/", env=env, capture_output=True, text=True, check=True
            )
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            rows[name].append(row)
            print(
                f"{name}: CPU {row['cpu']:.2f} s, kernel {row['kernel']:.2f} s, rest {row['cpu'] - row['kernel']:.2f} s,"
                f" cost {row['cost']!r}",
                flush=True,
            )
    for name, runs in rows.items():
        rest = [r["cpu"] - r["kernel"] for r in runs]
        same = all(r["segments"] == runs[0]["segments"] for r in runs)
        print(
            f"{name}: {len(runs)} runs, CPU mean {statistics.mean(r['cpu'] for r in runs):.2f} s,"
            f" kernel {statistics.mean(r['kernel'] for r in runs):.2f} s, rest mean {statistics.mean(rest):.2f} s"
            f" (min {min(rest):.2f}), segments identical across runs: {same}"
        )
    first = next(iter(rows.values()))[0]["segments"]
    print("all trees give the same segments:", all(r["segments"] == first for v in rows.values() for r in v))


if __name__ == "__main__":
    main()

"""Start-up cost of the light commands: wall time and the heavy modules they import.

Runs each command a few times in a fresh interpreter (the way a user runs it) and prints the median
and the best wall time, the median CPU time (user + system; less sensitive to a busy machine than the
wall time), and which of the heavy libraries ended up in ``sys.modules``.

    python bench/bench_startup.py [--repeats 7]

No timing is asserted anywhere: the figures are for docs/performance.md and for comparing changes
(target: ``celltool --help`` <= 0.25 s wall on an idle machine).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

HEAVY = ("pinocchio", "coal", "mujoco", "ompl", "toppra", "cma", "scipy", "rich", "pydantic", "numpy", "h5py")

COMMANDS = {
    "import celltool": None,
    "celltool --help": ["--help"],
    "celltool plugins": ["plugins"],
    "celltool modules list": ["modules", "list"],
}

RUNNER = """
import sys, json
args = json.loads(sys.argv[1])
if args is None:
    import celltool
    code = 0
else:
    from celltool.cli.main import main
    import contextlib, io
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
heavy = json.loads(sys.argv[2])
print(json.dumps({"code": code, "loaded": [m for m in heavy if m in sys.modules]}), file=sys.stderr)
"""


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(args: list[str] | None) -> tuple[float, float, dict]:
    env = dict(os.environ, CELLTOOL_DISABLE_PLUGIN_AUTOLOAD="1")
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER, json.dumps(args), json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    wall = time.perf_counter() - t0
    report = json.loads(proc.stderr.strip().splitlines()[-1])
    return wall, _children_cpu() - cpu0, report


def run_cli(args: list[str]) -> float:
    """The installed ``celltool`` script itself (console entry point), stdout discarded."""
    exe = os.path.join(os.path.dirname(sys.executable), "celltool")
    t0 = time.perf_counter()
    subprocess.run([exe, *args], capture_output=True, check=False)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    ns = parser.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}")
    print(f"{'command':<24} {'wall median s':>13} {'best s':>8} {'cpu median s':>12}  heavy modules imported")
    for label, args in COMMANDS.items():
        walls, cpus = [], []
        loaded: list[str] = []
        for _ in range(ns.repeats):
            wall, cpu, report = run_once(args)
            walls.append(wall)
            cpus.append(cpu)
            loaded = report["loaded"]
        print(
            f"{label:<24} {statistics.median(walls):13.3f} {min(walls):8.3f} {statistics.median(cpus):12.3f}"
            f"  {', '.join(loaded) or '-'}"
        )
    walls = [run_cli(["--help"]) for _ in range(ns.repeats)]
    print(f"{'celltool --help (script)':<24} {statistics.median(walls):13.3f} {min(walls):8.3f}")


if __name__ == "__main__":
    main()

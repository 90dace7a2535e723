"""Benchmark of the design space's ranking: ``unrank`` and ``rank`` per call on random ranks.

Run: ``/work/venv/bin/python bench/bench_space.py [--n 5000]``. Prints figures (CPU time per call on the
space with at least 4 motors, the default bounds); asserts only that ``rank`` inverts ``unrank``.
Compare two trees by running it with ``PYTHONPATH`` set to each, alternately.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from celltool.robot import DesignSpace


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000)
    args = ap.parse_args()
    space = DesignSpace(min_motors=4)
    ranks = np.random.default_rng(0).integers(0, space.count(), args.n)
    space.unrank(0)  # the counting tables
    t = time.process_time()
    comps = [space.unrank(int(r)) for r in ranks]
    t_unrank = time.process_time() - t
    t = time.process_time()
    back = [space.rank(c) for c in comps]
    t_rank = time.process_time() - t
    if back != [int(r) for r in ranks]:
        raise SystemExit("rank does not invert unrank")
    print(
        f"{args.n} random ranks of {space.count():,}: unrank {t_unrank / args.n * 1e6:.1f} us, "
        f"rank {t_rank / args.n * 1e6:.1f} us per call"
    )


if __name__ == "__main__":
    main()

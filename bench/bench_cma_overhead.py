"""pycma's cost per CMA-ES iteration against a plain numpy CMA-ES iteration (the overhead a lean one could save).

VP-STO's CMA-ES runs (24 dimensions: 4 interior via-points of a 6-axis arm; populations 25 and 50) spend
1.5-2.5 ms per iteration in pycma's ask, tell and stop. This prints that figure next to the cost of a
minimal numpy iteration with the same kind of work (sampling through the eigenbasis, ranking, mean,
evolution paths, rank-one + rank-mu update with negative weights, cumulative step-size adaptation and an
eigendecomposition every iteration). The minimal iteration is NOT pycma's algorithm bit for bit; it only
bounds from below what a reimplementation of pycma's arithmetic (docs/performance.md) could cost.

    python bench/bench_cma_overhead.py [--iterations 300] [--repeat 2]

CPU time (``time.process_time``), both measured alternately in one process. No timing is asserted.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from celltool.motion.cmaes import strategy_without_archive

DIM = 24


def pycma_iteration(pop: int, iterations: int) -> float:
    """CPU seconds per iteration of celltool's pycma strategy (ask, tell, stop) on a sphere."""
    rng = np.random.default_rng(0)
    es = strategy_without_archive(
        np.zeros(DIM),
        1.0,
        {
            "popsize": pop,
            "maxiter": iterations,
            "tolfun": 0.0,
            "tolfunhist": 1e-12,
            "tolx": 0.0,
            "CMA_active": True,
            "CMA_diagonal": False,
            "randn": lambda *shape: rng.standard_normal(shape),
            "seed": np.nan,
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
        },
    )
    t0 = time.process_time()
    for _ in range(iterations):
        X = np.asarray(es.ask())
        f = np.sum((X - 1.0) ** 2, axis=1) + 1.0
        es.tell(list(X), f.tolist(), check_points=False)
        es.stop()
    return (time.process_time() - t0) / iterations


def minimal_iteration(pop: int, iterations: int) -> float:
    """CPU seconds per iteration of a plain numpy CMA-ES (active, CSA, eigendecomposition each time)."""
    rng = np.random.default_rng(0)
    n = DIM
    mean, C, sigma = np.zeros(n), np.eye(n), 1.0
    pc, ps = np.zeros(n), np.zeros(n)
    mu = pop // 2
    w = np.log((pop + 1) / 2) - np.log(np.arange(1, pop + 1))
    w[:mu] /= w[:mu].sum()
    w[mu:] /= -2.0 * w[mu:].sum()
    mueff = 1.0 / np.sum(w[:mu] ** 2)
    cc, cs = 4.0 / (n + 4), (mueff + 2) / (n + mueff + 5)
    c1 = 2.0 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    D, B = np.linalg.eigh(C)
    t0 = time.process_time()
    for _ in range(iterations):
        Y = rng.standard_normal((pop, n)) @ (B * np.sqrt(D)).T
        X = mean + sigma * Y
        f = np.sum((X - 1.0) ** 2, axis=1) + 1.0
        Ys = Y[np.argsort(f)]
        step = w[:mu] @ Ys[:mu]
        mean = mean + sigma * step
        ps = (1 - cs) * ps + np.sqrt(cs * (2 - cs) * mueff) * (B @ ((B.T @ step) / np.sqrt(D)))
        pc = (1 - cc) * pc + np.sqrt(cc * (2 - cc) * mueff) * step
        C = (1 - c1 - cmu * w.sum()) * C + c1 * np.outer(pc, pc) + cmu * (Ys.T * w) @ Ys
        sigma *= np.exp(cs / 2 * (np.linalg.norm(ps) / np.sqrt(n) - 1))
        D, B = np.linalg.eigh(C)
        D = np.maximum(D, 1e-20)
        _ = np.ptp(f), np.median(f)  # termination-style bookkeeping
    return (time.process_time() - t0) / iterations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    for pop in (25, 50):
        for _ in range(args.repeat):
            a = pycma_iteration(pop, args.iterations)
            b = minimal_iteration(pop, args.iterations)
            print(
                f"population {pop}: pycma {1e3 * a:.2f} ms/iteration, minimal numpy {1e3 * b:.2f} ms/iteration"
            )


if __name__ == "__main__":
    main()

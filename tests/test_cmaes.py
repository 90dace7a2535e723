"""pycma imported without its optional plotting and statistics imports (celltool.motion.cmaes)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np

import celltool
from celltool.motion.cmaes import import_cma, strategy_without_archive

#: The fresh interpreters import this celltool.
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(celltool.__file__)))


def _fresh(code: str) -> dict:
    """Run ``code`` in a fresh interpreter (pycma not imported yet); it prints one JSON object."""
    path = os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH", "")) if p)
    proc = subprocess.run(
        [sys.executable, "-W", "error", "-c", textwrap.dedent(code)],
        env={**os.environ, "PYTHONPATH": path},
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_import_leaves_sys_modules_as_it_was_but_for_pycma():
    out = _fresh(
        """
        import json, sys
        import numpy
        before = dict(sys.modules)
        from celltool.motion.cmaes import import_cma, strategy_without_archive
        cma = import_cma()
        changed = [k for k, v in before.items() if sys.modules.get(k, 0) is not v]
        added = sorted(set(sys.modules) - set(before))
        nones = [k for k, v in sys.modules.items() if v is None and before.get(k, 0) is not None]
        import scipy.stats, matplotlib.pyplot  # both still importable afterwards
        print(json.dumps({"changed": changed, "added": added, "nones": nones,
                          "same": import_cma() is cma, "tau": scipy.stats.kendalltau.__module__}))
        """
    )
    assert out["changed"] == [] and out["nones"] == []
    assert out["same"]
    assert "cma" in out["added"] and "cma.evolution_strategy" in out["added"]
    hidden = [m for m in out["added"] if m.split(".")[0] == "matplotlib" or m.startswith("scipy.stats")]
    assert hidden == []
    assert out["tau"].startswith("scipy.stats")


def test_modules_already_imported_are_not_hidden():
    out = _fresh(
        """
        import json, sys
        import scipy.stats
        from celltool.motion.cmaes import import_cma, strategy_without_archive
        cma = import_cma()
        import cma.fitness_models as fm
        print(json.dumps({"tau": fm._kendalltau.__module__, "stats": sys.modules["scipy.stats"] is scipy.stats}))
        """
    )
    assert out["stats"] and out["tau"].startswith("scipy.stats")


def test_pycma_runs_the_same_as_a_plain_import():
    """The evolution strategy of the helper's pycma gives the numbers of an ordinary ``import cma``."""
    code = """
        import json
        import numpy as np
        {imp}
        rng = np.random.default_rng(3)
        es = cma.CMAEvolutionStrategy(np.full(12, 2.0), 0.7, {{"popsize": 10, "randn": lambda *s: rng.standard_normal(s),
                                       "seed": np.nan, "verbose": -9, "CMA_active": True}})
        for _ in range(60):
            X = es.ask()
            es.tell(X, [float(np.sum(np.asarray(x) ** 2) + np.sum(np.abs(x))) for x in X])
        print(json.dumps({{"mean": es.mean.tolist(), "sigma": es.sigma}}))
    """
    plain = _fresh(code.format(imp="import cma"))
    helper = _fresh(code.format(imp="from celltool.motion.cmaes import import_cma; cma = import_cma()"))
    assert plain == helper
    assert np.linalg.norm(helper["mean"]) < 0.5  # it optimized


def test_import_cma_in_this_process_returns_the_module():
    cma = import_cma()
    assert cma is sys.modules["cma"]
    assert hasattr(cma, "CMAEvolutionStrategy")


def _lockstep(pop_size: int, sigma: float, iterations: int, seed: int) -> int:
    """Run a plain pycma strategy and :func:`strategy_without_archive` side by side; assert equal states."""
    cma = import_cma()
    dim = 24  # VP-STO's 4 interior via-points of a 6-axis arm
    streams = [np.random.default_rng(seed), np.random.default_rng(seed)]
    x0 = np.random.default_rng(seed + 1).standard_normal(dim)
    target = np.random.default_rng(seed + 2).uniform(-3.0, 3.0, dim)

    def options(rng: np.random.Generator) -> dict:
        return {
            "popsize": pop_size,
            "maxiter": iterations,
            "tolfun": 1e-6,
            "tolfunhist": 1e-4,
            "CMA_active": True,
            "CMA_diagonal": False,
            "randn": lambda *shape: rng.standard_normal(shape),
            "seed": np.nan,
            "verb_disp": 0,
            "verb_log": 0,
            "verbose": -9,
        }

    def cost(X: np.ndarray) -> np.ndarray:
        # A VP-STO-like landscape: a duration-like smooth term plus a large penalty per "violation".
        d = X - target
        smooth = np.sqrt(1.0 + np.sum(d * d, axis=1))
        return smooth + 100.0 * np.sum(np.abs(X[:, :6]) > 2.5, axis=1)

    plain = cma.CMAEvolutionStrategy(x0, sigma, options(streams[0]))
    lean = strategy_without_archive(x0, sigma, options(streams[1]))
    assert len(lean.sent_solutions) == 0
    done = 0
    while not plain.stop() and done < iterations:
        X, Y = np.asarray(plain.ask()), np.asarray(lean.ask())
        np.testing.assert_array_equal(X, Y)
        f = cost(X).tolist()
        plain.tell(list(X), f)
        lean.tell(list(Y), f, check_points=False)
        assert plain.sigma == lean.sigma
        np.testing.assert_array_equal(plain.mean, lean.mean)
        np.testing.assert_array_equal(plain.sm.C, lean.sm.C)
        assert sorted(lean.stop()) == sorted(plain.stop())
        done += 1
    assert len(lean.sent_solutions) == 0
    return done


def test_strategy_without_archive_runs_bit_for_bit_as_pycmas_default():
    # VP-STO's stage-1 (population 25, sigma 15) and stage-2 (population 50, sigma 1) settings.
    assert _lockstep(25, 15.0, 200, seed=0) > 50
    assert _lockstep(50, 1.0, 300, seed=1) > 50


def test_strategy_without_archive_leaves_pycmas_switch_alone():
    cma = import_cma()
    before = cma.evolution_strategy.archive_sent_solutions
    es = strategy_without_archive(np.zeros(4), 0.5, {"verbose": -9, "seed": 1})
    assert cma.evolution_strategy.archive_sent_solutions == before
    es.ask()
    assert len(es.sent_solutions) == 0
    plain = cma.CMAEvolutionStrategy(np.zeros(4), 0.5, {"verbose": -9, "seed": 1, "popsize": 6})
    plain.ask()
    assert len(plain.sent_solutions) == 6  # other strategies archive as usual


def test_strategy_without_archive_still_handles_injected_solutions():
    # The injection scan is skipped only while nothing was injected: with es.inject the lean strategy
    # still runs in lockstep with pycma's default one (the injected solution is recognized in tell).
    cma = import_cma()
    rngs = [np.random.default_rng(3), np.random.default_rng(3)]
    opts = [
        {"popsize": 10, "verbose": -9, "seed": np.nan, "randn": lambda *s, r=r: r.standard_normal(s)}
        for r in rngs
    ]
    plain = cma.CMAEvolutionStrategy(np.zeros(5), 0.5, opts[0])
    lean = strategy_without_archive(np.zeros(5), 0.5, opts[1])
    for it in range(6):
        if it in (1, 3):
            for es in (plain, lean):
                es.inject([np.full(5, 0.1 * it)], force=True)
        X, Y = np.asarray(plain.ask()), np.asarray(lean.ask())
        np.testing.assert_array_equal(X, Y)
        f = np.sum((X - 1.0) ** 2, axis=1).tolist()
        if it in (1, 3):  # the injected solution is archived: tell takes pycma's own scan
            assert len(lean._injected_solutions_archive) == len(plain._injected_solutions_archive) == 1
        plain.tell(list(X), f)
        lean.tell(list(Y), f, check_points=False)
        np.testing.assert_array_equal(plain.mean, lean.mean)
        np.testing.assert_array_equal(plain.sm.C, lean.sm.C)
        assert plain.sigma == lean.sigma

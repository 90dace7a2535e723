"""pycma imported without its optional plotting and statistics imports (celltool.motion.cmaes)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np

import celltool
from celltool.motion.cmaes import import_cma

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
        from celltool.motion.cmaes import import_cma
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
        from celltool.motion.cmaes import import_cma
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

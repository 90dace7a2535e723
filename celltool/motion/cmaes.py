"""pycma as celltool uses it: without its optional plotting and statistics imports, without its archive.

``import cma`` (pycma 3-4) also imports ``matplotlib.pyplot`` (for ``cma.plot`` and ``cma.s``) and
``scipy.stats`` (for the Kendall tau of the surrogate models in ``cma.fitness_models``), each inside a
``try: ... except ImportError`` with a fallback. celltool uses neither: it only runs
``cma.CMAEvolutionStrategy`` through ask and tell. The two imports cost 0.8-1 s of CPU in every
process that plans (3-4 % of the default plan), so :func:`import_cma` imports pycma while
those two modules are unimportable and then puts ``sys.modules`` back as it was. pycma then takes its own
fallbacks (``cma.plot`` is unavailable and the surrogate models use pycma's own Kendall tau); the
evolution strategy is the same code with the same numbers. Modules already imported are never hidden, and
importing matplotlib or scipy.stats later works as usual.

:func:`strategy_without_archive` builds an evolution strategy that skips pycma's per-solution archive,
which celltool's unbounded, untransformed search does not need, and that skips pycma's per-solution scan
for injected solutions while none was injected (same numbers, less bookkeeping).
"""

from __future__ import annotations

import sys
import threading
import warnings
from types import ModuleType
from typing import Any

#: Optional imports of pycma that celltool does not need, each as the chain of modules to hide: the
#: first one of a chain that is not imported yet is made unimportable while pycma is imported.
OPTIONAL_IMPORTS: tuple[tuple[str, ...], ...] = (("matplotlib", "matplotlib.pyplot"), ("scipy.stats",))

#: Held while pycma's module-wide archive switch is turned off for one new strategy (threads may plan).
_SWITCH = threading.Lock()


def import_cma() -> ModuleType:
    """``import cma`` without pycma's optional ``matplotlib.pyplot`` and ``scipy.stats`` imports.

    Returns:
        The ``cma`` module (the one already imported, if any).

    ``sys.modules`` is left as it was except for the modules pycma itself imported; the warning pycma
    gives for the missing matplotlib is not shown.
    """
    module = sys.modules.get("cma")
    if module is not None:
        return module
    hidden = []
    for chain in OPTIONAL_IMPORTS:
        name = next((n for n in chain if n not in sys.modules), None)
        if name is not None:
            hidden.append(name)
    try:
        for name in hidden:
            sys.modules[name] = None  # type: ignore[assignment]  # makes ``import name`` raise ImportError
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import cma
    finally:
        for name in hidden:
            if sys.modules.get(name, False) is None:
                del sys.modules[name]
    return cma


def strategy_without_archive(x0: Any, sigma0: float, options: dict[str, Any]) -> Any:
    """A ``cma.CMAEvolutionStrategy`` that does not archive the solutions it sends out.

    By default pycma keeps every solution ``ask`` returns in a dictionary keyed by a hash of its bytes
    (``sent_solutions``) so that ``tell`` can look up its genotype instead of inverting the
    genotype-phenotype map; with a population of 25-50 that bookkeeping (about 250 hashes and dictionary
    operations per iteration) is about a sixth of the time of ask and tell. Without bounds, scaling or integer
    variables (celltool's case) the genotype is the solution itself, so the archive buys nothing: this
    builds the strategy with pycma's documented module switch
    ``cma.evolution_strategy.archive_sent_solutions`` off (for this instance only; the switch is put back
    at once). Tell it with ``es.tell(X, f, check_points=False)``: the genotype is then the solution as
    sent, exactly what the archive would have returned (the archive path never repairs the solutions of
    the current iteration either), so the run gives the same numbers bit for bit.
    """
    cma = import_cma()
    module = cma.evolution_strategy
    with _SWITCH:
        previous = module.archive_sent_solutions
        module.archive_sent_solutions = False
        try:
            es = cma.CMAEvolutionStrategy(x0, sigma0, options)
        finally:
            module.archive_sent_solutions = previous
    _skip_empty_injection_scan(es)
    return es


def _skip_empty_injection_scan(es: Any) -> None:
    """Let ``tell`` skip pycma's scan for injected solutions while none was injected.

    Every ``tell`` calls ``_clean_injected_solutions_archive(pop)``, which looks each solution of the
    population up (a hash of its bytes) in the archive of solutions given to ``es.inject`` and then
    drops stale entries. With that archive empty (celltool never injects) every lookup misses and the
    method returns ``[]`` with no other effect; it cost 0.2-0.4 ms per iteration at populations 25-50,
    a tenth of ``tell``. The instance's method is replaced by one that returns ``[]`` at once while the
    archive is empty and calls pycma's own otherwise, so the numbers are the same bit for bit.
    """
    scan = getattr(es, "_clean_injected_solutions_archive", None)
    archive = getattr(es, "_injected_solutions_archive", None)
    if scan is None or archive is None:  # another pycma 4 layout: keep its own code
        return

    def scan_if_injected(pop: Any) -> list[int]:
        return scan(pop) if len(archive) else []

    es._clean_injected_solutions_archive = scan_if_injected

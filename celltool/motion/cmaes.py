"""pycma without its optional plotting and statistics imports.

``import cma`` (pycma 3-4) also imports ``matplotlib.pyplot`` (for ``cma.plot`` and ``cma.s``) and
``scipy.stats`` (for the Kendall tau of the surrogate models in ``cma.fitness_models``), each inside a
``try: ... except ImportError`` with a fallback. celltool uses neither: it only runs
``cma.CMAEvolutionStrategy`` through ask and tell. The two imports cost more than a second of CPU in every
process that plans (about a tenth of a whole default plan), so :func:`import_cma` imports pycma while
those two modules are unimportable and then puts ``sys.modules`` back as it was. pycma then takes its own
fallbacks (``cma.plot`` is unavailable and the surrogate models use pycma's own Kendall tau); the
evolution strategy is the same code with the same numbers. Modules already imported are never hidden, and
importing matplotlib or scipy.stats later works as usual.
"""

from __future__ import annotations

import sys
import warnings
from types import ModuleType

#: Optional imports of pycma that celltool does not need, each as the chain of modules to hide: the
#: first one of a chain that is not imported yet is made unimportable while pycma is imported.
OPTIONAL_IMPORTS: tuple[tuple[str, ...], ...] = (("matplotlib", "matplotlib.pyplot"), ("scipy.stats",))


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

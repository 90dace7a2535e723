"""celltool: robot work cell design by bilevel optimization.

The facade plugin authors import. A planner plugin needs nothing else than these names and
:mod:`celltool.hookspecs`:

- ``hookimpl``: the marker of hook implementations; ``Register``: the ``register`` callable's type;
- the contracts of :mod:`celltool.api`: ``Planner``, ``Scenario``, ``Optimizer``, ``Options``,
  ``parse_options``, ``MotionProblem``, ``MotionResult``, ``Status``;
- the plan context a planner receives and its result types: ``PlanContext``, ``EdgeEvaluation``
  (:mod:`celltool.planning.context`), and the ``Trajectory`` protocol
  (:mod:`celltool.motion.trajectory`) a ``MotionResult`` and an ``EdgeEvaluation`` carry;
- ``CelltoolError``, ``ExitCode``.

``import celltool`` imports only pluggy: every other name is imported on first use (so ``celltool
--help`` and registering plugins stay cheap). One thing happens at import time: on x86-64 the
environment variable ``OPENBLAS_CORETYPE`` gets the default :data:`BLAS_KERNEL` (``Haswell``) unless
it is set. OpenBLAS picks its matrix kernels by the CPU it runs on, and kernels round matrix
products differently, so VP-STO, whose iterations multiply matrices, would plan differently on
machines of different CPU generations with the same seed (measured: the default plan's paper preset
gives three different costs under the ``Haswell``, ``Sandybridge`` and ``Nehalem`` kernels of one
machine). With one kernel everywhere the same seed gives the same plan on any x86-64 machine with
AVX2, and the processes celltool starts inherit it. OpenBLAS reads the variable when numpy loads it, so
import celltool before numpy in your own programs, and give the workers of a Dask cluster that you
start yourself the variable in their environment (docs/cluster.md).
"""

from __future__ import annotations

import importlib
import os
import platform
from typing import TYPE_CHECKING, Any

import pluggy

from celltool.errors import CelltoolError, ExitCode

# (pluggy and celltool.errors do not load numpy: the default below is in place before anything does)
#: The OpenBLAS kernel set celltool asks for on x86-64 (``OPENBLAS_CORETYPE``; a value in the
#: environment wins): AVX2 and FMA, present on x86-64 CPUs since 2013. Older CPUs need
#: ``OPENBLAS_CORETYPE=Sandybridge`` (their plans then differ in the last digits).
BLAS_KERNEL = "Haswell"
if platform.machine().lower() in ("x86_64", "amd64"):
    os.environ.setdefault("OPENBLAS_CORETYPE", BLAS_KERNEL)

if TYPE_CHECKING:  # pragma: no cover
    from celltool.api import (
        MotionProblem,
        MotionResult,
        Optimizer,
        Options,
        Planner,
        Scenario,
        Status,
        parse_options,
    )
    from celltool.hookspecs import Register
    from celltool.motion.trajectory import Trajectory
    from celltool.planning.context import EdgeEvaluation, PlanContext

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("celltool")

#: name -> the module that defines it (imported on first access).
_LAZY: dict[str, str] = {
    "MotionProblem": "celltool.api",
    "MotionResult": "celltool.api",
    "Optimizer": "celltool.api",
    "Options": "celltool.api",
    "Planner": "celltool.api",
    "Scenario": "celltool.api",
    "Status": "celltool.api",
    "parse_options": "celltool.api",
    "Register": "celltool.hookspecs",
    "Trajectory": "celltool.motion.trajectory",
    "EdgeEvaluation": "celltool.planning.context",
    "PlanContext": "celltool.planning.context",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'celltool' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "CelltoolError",
    "EdgeEvaluation",
    "ExitCode",
    "MotionProblem",
    "MotionResult",
    "Optimizer",
    "Options",
    "PlanContext",
    "Planner",
    "Register",
    "Scenario",
    "Status",
    "Trajectory",
    "__version__",
    "hookimpl",
    "parse_options",
]

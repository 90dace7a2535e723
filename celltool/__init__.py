"""celltool: robot work cell design by bilevel optimization.

The facade plugins import: ``hookimpl`` and the contracts of :mod:`celltool.api`.
Nothing runs at import time.
"""

from __future__ import annotations

import pluggy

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
from celltool.errors import CelltoolError, ExitCode

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("celltool")

__all__ = [
    "CelltoolError",
    "ExitCode",
    "MotionProblem",
    "MotionResult",
    "Optimizer",
    "Options",
    "Planner",
    "Scenario",
    "Status",
    "__version__",
    "hookimpl",
    "parse_options",
]

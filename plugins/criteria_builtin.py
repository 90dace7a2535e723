"""The built-in elimination criteria: ``motors``, ``reach``, ``wrist-centre``, ``rank``, ``ik``, ``payload``
(their code and documentation are in :mod:`celltool.elimination.criteria`)."""

from __future__ import annotations

from typing import Any

import celltool
from celltool.elimination.criteria import BUILTIN_CRITERIA


@celltool.hookimpl
def celltool_register_criteria(register: Any) -> None:
    """Register the built-in criteria, in chain order."""
    for cls in BUILTIN_CRITERIA.values():
        register(cls)

"""Looking elimination criteria up by name: the built-in ones and those plugins register."""

from __future__ import annotations

from typing import Any

from celltool.errors import UsageError


def criterion_classes(pm: Any = None) -> dict[str, type]:
    """Every known criterion class by name (built-in first, then the plugins' in registration order)."""
    from celltool.elimination.criteria import BUILTIN_CRITERIA

    out = dict(BUILTIN_CRITERIA)
    if pm is not None:
        getter = getattr(pm, "criteria", None)
        if callable(getter):
            out.update(getter())
    return out


def criterion_class(name: str, pm: Any = None) -> type:
    """The criterion called ``name``.

    Raises:
        UsageError: no criterion has that name (the message lists the known ones).
    """
    known = criterion_classes(pm)
    if name not in known:
        raise UsageError(f"unknown criterion {name!r} (known: {', '.join(sorted(known))})")
    return known[name]

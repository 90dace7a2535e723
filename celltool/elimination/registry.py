"""Looking elimination criteria up by name: the built-in ones and those plugins register."""

from __future__ import annotations

from typing import Any

from celltool.errors import UsageError


def criterion_classes(pm: Any = None) -> dict[str, Any]:
    """Every known criterion class by name (built-in first, then the plugins' in registration order)."""
    from celltool.elimination.criteria import BUILTIN_CRITERIA

    if pm is None:
        return dict(BUILTIN_CRITERIA)
    out: dict[str, Any] = {}
    for info in pm.components("criterion"):
        out[info.name] = info.cls
    return out


def criterion_class(name: str, pm: Any = None) -> Any:
    """The criterion called ``name``.

    Raises:
        UsageError: no criterion has that name (the message lists the known ones).
    """
    known = criterion_classes(pm)
    if name not in known:
        raise UsageError(f"unknown criterion {name!r} (known: {', '.join(sorted(known))})")
    cls = known[name]
    if not isinstance(getattr(cls, "cost", None), str) or not isinstance(
        getattr(cls, "needs_model", None), bool
    ):
        raise UsageError(f"criterion {name!r} needs a string 'cost' and a bool 'needs_model'")
    return cls

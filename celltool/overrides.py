"""Component option overrides: ``-o KEY=VALUE`` items parsed into validated options.

Every command that takes ``-o`` uses these functions (``plan``, ``metrics``, and the commands of the
upper level): one syntax, one set of messages.

- ``-o KEY=VALUE``: ``VALUE`` is JSON when it parses (numbers, booleans, null, lists, objects), else
  the string; dotted keys address nested option models (``-o stage2.max_iter=300``);
- ``-o PLANNER.KEY=VALUE`` where a command runs several planners (:func:`split_planner_options`).

Every key is checked against the options model, so a misspelled key is an
:class:`~celltool.errors.OptionsError` naming the known keys (exit code 2).
"""

from __future__ import annotations

import json
import typing
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from celltool.api import Options, parse_options
from celltool.errors import OptionsError

if TYPE_CHECKING:  # pragma: no cover
    from celltool.api import Planner


def parse_value(text: str) -> Any:
    """A ``-o`` value: JSON when it parses (numbers, booleans, null, lists, objects), else the string."""
    from celltool.fileio import JSONDepthError, loads_json

    try:
        return loads_json(text)
    except json.JSONDecodeError:
        return text
    except JSONDepthError as exc:
        raise OptionsError(f"option value {text[:40]!r}...: {exc}") from None


def _model_of(annotation: Any) -> Any:
    """The pydantic model class inside a field annotation (``Model`` or ``Model | None``), or None."""
    from pydantic import BaseModel

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def parse_overrides(
    items: Sequence[str] | None, options_cls: type[Options], component: str
) -> dict[str, Any]:
    """Parse ``-o KEY=VALUE`` items into a nested dict, checking every key against the options model.

    Dotted keys address nested option models: ``stage2.max_iter=300`` sets ``max_iter`` of the
    ``stage2`` VP-STO settings.

    Raises:
        OptionsError: a malformed item or an unknown key (the message names the known keys).
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise OptionsError(f"option {item!r} for {component} must be KEY=VALUE")
        parts = key.split(".")
        model = options_cls
        node = out
        for depth, part in enumerate(parts):
            fields = getattr(model, "model_fields", None)
            if fields is None or part not in fields:
                prefix = ".".join(parts[:depth])
                known = (
                    ", ".join((f"{prefix}." if prefix else "") + k for k in sorted(fields or {})) or "none"
                )
                raise OptionsError(f"unknown option {key!r} for {component} (known: {known})")
            if depth == len(parts) - 1:
                node[part] = parse_value(raw.strip())
            else:
                model = _model_of(fields[part].annotation)
                child = node.setdefault(part, {})
                if not isinstance(child, dict):
                    raise OptionsError(
                        f"option {key!r} for {component} conflicts with {'.'.join(parts[: depth + 1])!r}"
                    )
                node = child
    return out


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in, nested dicts merged key by key (``over`` wins)."""
    merged = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(merged.get(k), dict | type(None)):
            merged[k] = merge(merged.get(k) or {}, v)
        else:
            merged[k] = v
    return merged


def planner_options(planner_cls: type[Planner], items: Sequence[str] | None) -> Options:
    """The validated options of a planner: its defaults with the ``-o`` overrides merged in.

    Nested defaults are kept: ``-o stage2.max_iter=300`` changes only that value of ``stage2``.
    """
    component = f"planner {planner_cls.name!r}"
    overrides = parse_overrides(items, planner_cls.Options, component)
    defaults = planner_cls.Options().model_dump(mode="python")
    return parse_options(planner_cls.Options, merge(defaults, overrides), component=component)


def split_planner_options(items: Sequence[str] | None, planners: Sequence[str]) -> dict[str, list[str]]:
    """Group ``-o PLANNER.KEY=VALUE`` items by planner: ``{planner: ["KEY=VALUE", ...]}``.

    Raises:
        OptionsError: an item without a planner prefix, or for a planner that is not in the study.
    """
    out: dict[str, list[str]] = {p: [] for p in planners}
    for item in items or []:
        key, sep, _ = item.partition("=")
        planner, dot, rest = key.partition(".")
        if not sep or not dot or not planner.strip() or not rest.strip():
            raise OptionsError(f"option {item!r} must be PLANNER.KEY=VALUE, e.g. near-optimal.max_nodes=2")
        planner = planner.strip()
        if planner not in out:
            raise OptionsError(
                f"option {item!r} is for planner {planner!r}, which is not in the study "
                f"(planners: {', '.join(planners)})"
            )
        out[planner].append(item.strip()[len(planner) + 1 :])
    return out

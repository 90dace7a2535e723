"""The component kinds of celltool: the one table every registry, hook and check is built from.

A *component* is a class a plugin registers: a planner, an optimizer, a scenario. Each kind is one
:class:`ComponentKind` entry in :data:`KINDS`:

- ``hook``: the registration hook plugins implement (``celltool_register_<plural>(register)``); its
  specification in :mod:`celltool.hookspecs` is generated from this table;
- ``method``: the method every component of the kind must have (``plan``, ``optimize``, ...);
- ``protocol``: the name of its :mod:`celltool.api` protocol (for messages and docs);
- ``summary``: one line for the hook's documentation.

The plugin manager keeps one registry per entry (``pm.get_component(kind, name)``,
``pm.components(kind)``). Adding a kind is adding one entry here and its protocol in
:mod:`celltool.api`.

This module imports nothing outside the standard library, so registering plugins stays cheap.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ComponentKind:
    """One kind of component.

    Attributes:
        kind: its name, e.g. ``"planner"``.
        plural: e.g. ``"planners"`` (the hook is ``celltool_register_<plural>``).
        method: the method a component of this kind must have.
        protocol: the :mod:`celltool.api` protocol it implements.
        summary: what the kind is, one line.
        keywords: the keyword-only arguments the host passes to ``method`` (a component's method
            must accept them and may require no other keyword-only argument).
    """

    kind: str
    plural: str
    method: str
    protocol: str
    summary: str
    keywords: tuple[str, ...] = ()

    @property
    def hook(self) -> str:
        """The registration hook's name: ``celltool_register_<plural>``."""
        return f"celltool_register_{self.plural}"


#: Every component kind, by name. Registration order of kinds follows this order.
KINDS: dict[str, ComponentKind] = {
    k.kind: k
    for k in (
        ComponentKind(
            kind="planner",
            plural="planners",
            method="plan",
            protocol="Planner",
            summary="motion-level planners: g(x, theta) for one design",
            keywords=("context",),
        ),
        ComponentKind(
            kind="optimizer",
            plural="optimizers",
            method="optimize",
            protocol="Optimizer",
            summary="high-level design optimizers over a design space",
            keywords=("executor", "rng", "context"),
        ),
        ComponentKind(
            kind="scenario",
            plural="scenarios",
            method="generate",
            protocol="Scenario",
            summary="scenario generators: scenes with task poses (theta)",
        ),
        ComponentKind(
            kind="criterion",
            plural="criteria",
            method="check",
            protocol="Criterion",
            summary="elimination criteria: pass/fail of compositions with a reason, cheapest first",
        ),
    )
}

#: The kind names, in table order.
COMPONENT_KINDS: tuple[str, ...] = tuple(KINDS)


def kind_of(kind: str) -> ComponentKind:
    """The table entry of ``kind`` (ValueError for an unknown kind)."""
    try:
        return KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown component kind {kind!r} (known: {', '.join(KINDS)})") from None


def check_component(kind: str, component: object) -> None:
    """Raise TypeError unless ``component`` (a class) fulfils the contract of ``kind``.

    The contract: a kebab-case string ``name``, a string ``version``, an ``Options`` pydantic model
    (a subclass of :class:`celltool.Options`) and a callable ``<method>`` (see :data:`KINDS`).
    """
    entry = kind_of(kind)
    name = getattr(component, "name", None)
    if not isinstance(name, str) or not name or name != name.lower() or " " in name:
        raise TypeError(f"{kind} {component!r} needs a kebab-case string 'name'")
    if not isinstance(getattr(component, "version", None), str):
        raise TypeError(f"{kind} {name!r} needs a string 'version'")
    from pydantic import BaseModel

    opts = getattr(component, "Options", None)
    if not (isinstance(opts, type) and issubclass(opts, BaseModel)):
        raise TypeError(f"{kind} {name!r} needs an 'Options' pydantic model (subclass celltool.Options)")
    method = getattr(component, entry.method, None)
    if not callable(method):
        raise TypeError(f"{kind} {name!r} needs a '{entry.method}' method")
    _check_keywords(kind, name, entry, method)


def _check_keywords(kind: str, name: str, entry: ComponentKind, method: object) -> None:
    """The method accepts the host's keyword arguments and requires no other keyword-only one."""
    import inspect

    try:
        params = inspect.signature(method).parameters  # type: ignore[arg-type]
    except (TypeError, ValueError):  # pragma: no cover - a builtin or C callable: nothing to check
        return
    var_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    missing = [k for k in entry.keywords if k not in params and not var_kw]
    extra = [
        p.name
        for p in params.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
        and p.default is inspect.Parameter.empty
        and p.name not in entry.keywords
    ]
    if missing or extra:
        expected = ", ".join(entry.keywords) or "none"
        what = f"does not accept {', '.join(missing)}" if missing else f"requires {', '.join(extra)}"
        raise TypeError(
            f"{kind} {name!r}: {entry.method}() {what}; the host passes the keyword arguments {expected} "
            f"(see celltool.api.{entry.protocol})"
        )

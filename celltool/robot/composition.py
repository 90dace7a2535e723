"""Compositions: chains of module ids from base to tool.

The text form is the module ids joined by ``-``, base first, tool last, e.g.
``base-ml-mla-l45-mma-r45-ms-msa-ms-vac``. It is accepted by every command that takes a composition.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from celltool.errors import CompositionError, ModuleLibraryError
from celltool.robot.modules import Module, ModuleLibrary

DEFAULT_MAX_MODULES = 10  #: at most this many modules, base and tool included (the paper's bound)
DEFAULT_MAX_MOTORS = 6  #: at most this many actuated joints (the paper's bound)


@dataclass(frozen=True)
class Composition:
    """A valid chain of modules, base first, tool last.

    Attributes:
        modules: the modules in chain order.
        library: the library they come from.
    """

    modules: tuple[Module, ...]
    library: ModuleLibrary

    @cached_property
    def ids(self) -> tuple[str, ...]:
        return tuple(m.id for m in self.modules)

    @property
    def text(self) -> str:
        """The composition string: module ids joined by ``-``."""
        return "-".join(self.ids)

    @property
    def n_motors(self) -> int:
        return sum(m.n_motors for m in self.modules)

    def __str__(self) -> str:
        return self.text

    @classmethod
    def parse(
        cls,
        text: str,
        library: ModuleLibrary,
        *,
        max_modules: int = DEFAULT_MAX_MODULES,
        max_motors: int = DEFAULT_MAX_MOTORS,
    ) -> Composition:
        """Parse and validate a composition string.

        Raises:
            CompositionError: one message naming the offending module and its position (1-based).
        """
        if not isinstance(text, str) or not text.strip():
            raise CompositionError("empty composition: give module ids joined by '-', base first, tool last")
        ids = [t.strip() for t in text.strip().split("-")]
        return cls.from_ids(ids, library, max_modules=max_modules, max_motors=max_motors)

    @classmethod
    def from_ids(
        cls,
        ids: list[str] | tuple[str, ...],
        library: ModuleLibrary,
        *,
        max_modules: int = DEFAULT_MAX_MODULES,
        max_motors: int = DEFAULT_MAX_MOTORS,
    ) -> Composition:
        """Validate a sequence of module ids (see :meth:`parse`)."""
        modules = []
        for pos, mid in enumerate(ids, start=1):
            if not mid:
                raise CompositionError(f"composition {'-'.join(ids)!r}: empty module id at position {pos}")
            try:
                modules.append(library[mid])
            except ModuleLibraryError:
                raise CompositionError(
                    f"composition {'-'.join(ids)!r}: unknown module {mid!r} at position {pos} "
                    f"(known: {', '.join(library.ids())})"
                ) from None
        check_modules(modules, max_modules=max_modules, max_motors=max_motors)
        return cls(tuple(modules), library)


def check_modules(modules: list[Module], *, max_modules: int, max_motors: int) -> None:
    """Raise :class:`CompositionError` unless ``modules`` form a valid composition.

    Rules: base first, tool last, no base or tool in between, consecutive connectors fit (type, size,
    gender), only buildable joints, at most ``max_modules`` modules and ``max_motors`` motors.
    """
    text = "-".join(m.id for m in modules)
    where = f"composition {text!r}"
    if len(modules) < 2:
        raise CompositionError(f"{where}: needs at least a base and a tool")
    if not modules[0].is_base:
        raise CompositionError(f"{where}: module {modules[0].id!r} at position 1 is not a base")
    if not modules[-1].is_tool:
        raise CompositionError(f"{where}: module {modules[-1].id!r} at position {len(modules)} is not a tool")
    for pos, m in enumerate(modules[1:-1], start=2):
        if m.is_base or m.is_tool:
            raise CompositionError(
                f"{where}: {m.kind} {m.id!r} at position {pos} may only be at the chain's end"
            )
    for pos, m in enumerate(modules, start=1):
        if not m.supported:
            bad = next(j for j in m.joints if j.type not in ("revolute", "continuous", "fixed"))
            raise CompositionError(
                f"{where}: module {m.id!r} at position {pos} has a {bad.type} joint; celltool robots have revolute joints only"
            )
    for pos, (a, b) in enumerate(zip(modules[:-1], modules[1:], strict=True), start=2):
        if not a.out.fits(b.inp):
            raise CompositionError(
                f"{where}: module {b.id!r} at position {pos} does not fit on {a.id!r} "
                f"(connector {b.inp.describe()} on {a.out.describe()})"
            )
    if len(modules) > max_modules:
        raise CompositionError(f"{where}: {len(modules)} modules, at most {max_modules} allowed")
    motors = 0
    for pos, m in enumerate(modules, start=1):
        motors += m.n_motors
        if motors > max_motors:
            raise CompositionError(
                f"{where}: module {m.id!r} at position {pos} is motor {motors}, at most {max_motors} motors allowed"
            )

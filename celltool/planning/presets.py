"""Planner presets: named sets of option values, ``-o preset=paper`` or the default ``preset=best``.

Every built-in planner keeps the source paper's construction one switch away (de Mathelin,
Hartl-Nesic, Kugi, IFAC 2025: Euclidean SortDistance, the first connection taken, VP-STO-only edges for
the reference), while its defaults are the best constructions measured. An option that a preset decides
defaults to ``None`` in the options model, meaning "as the preset says"; :meth:`PresetOptions.setting`
resolves it. An option given explicitly always wins over the preset, so ``-o preset=paper -o
sort=min-time`` is the paper's construction with the min-time order, and the explicit values of a preset
(``-o sort=euclidean -o best_of=1 ...``) plan exactly what the preset plans.

The options a plan was made with are recorded as given (``None`` where the preset decided, with the
preset's name), so a result file's request reproduces the plan.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from celltool.api import Options

#: The preset names: ``best`` (the default) and ``paper`` (the source paper's construction).
PresetName = Literal["best", "paper"]


class PresetOptions(Options):
    """Options with presets (see the module docstring).

    Attributes:
        preset: ``best`` (the default: the best construction measured) or ``paper`` (the paper's).

    Subclasses set ``PRESETS``: per preset name, the value of every option whose field defaults to None.
    """

    preset: PresetName = "best"

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"best": {}, "paper": {}}

    def setting(self, name: str) -> Any:
        """The effective value of option ``name``: the explicit value, else the preset's."""
        value = getattr(self, name)
        if value is not None:
            return value
        return self.PRESETS[self.preset][name]

    def settings(self) -> dict[str, Any]:
        """Every preset-decided option with its effective value (for statistics and reports)."""
        return {name: self.setting(name) for name in self.PRESETS[self.preset]}

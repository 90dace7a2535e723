"""Command-line helpers the tests share: planner options written as ``-o`` flags, population files."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def option_flags(options: Mapping[str, Any], prefix: str = "") -> list[str]:
    """``-oPREFIXKEY=VALUE`` per option (JSON values); a nested model's values as ``KEY.SUB=VALUE``."""
    out: list[str] = []
    for key, value in options.items():
        if isinstance(value, Mapping):
            out += [f"-o{prefix}{key}.{k}={json.dumps(v)}" for k, v in value.items()]
        else:
            out.append(f"-o{prefix}{key}={json.dumps(value)}")
    return out


def study_flags(per_planner: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The ``-o PLANNER.KEY=VALUE`` flags of a study's options per planner."""
    return [flag for planner, opts in per_planner.items() for flag in option_flags(opts, f"{planner}.")]


def population_file(directory: Path, seed: int = 5, boxes: int = 1) -> Path:
    """A population file of one generated scene (``build_population(1, seed, boxes=boxes)``)."""
    from celltool.scenarios import build_population

    path = directory / "population.json"
    path.write_text(json.dumps(build_population(1, seed, boxes=boxes)), encoding="utf-8")
    return path

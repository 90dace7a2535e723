"""Module library and composition validity."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from celltool.errors import CompositionError, ModuleLibraryError
from celltool.robot import DEFAULT_COMPOSITION, DEFAULT_COMPOSITION_5AXIS, Composition, ModuleLibrary


@pytest.fixture(scope="module")
def lib() -> ModuleLibrary:
    return ModuleLibrary.load()


def test_default_library_contents(lib: ModuleLibrary) -> None:
    kinds = {m.id: m.kind for m in lib}
    assert [m.id for m in lib.bases()] == ["base"]
    assert [m.id for m in lib.tools()] == ["vac"]
    motors = [m for m in lib if m.kind == "motor"]
    assert {m.id for m in motors} == {"ml", "mla", "mm", "mma", "ms", "msa"}
    assert {kinds[i] for i in ("l15", "l30", "l45")} == {"link"} and kinds["e90"] == "elbow"
    for m in motors:
        (j,) = m.joints
        assert j.type == "continuous" and j.endless and math.isinf(j.lower) and math.isinf(j.upper)
        assert j.torque > 0 and j.velocity > 0 and j.acceleration > 0
    torque = {m.id: m.joints[0].torque for m in motors}
    assert torque["ml"] > torque["mm"] > torque["ms"]
    assert 2.0 <= lib["vac"].mass <= 5.0


def test_every_number_has_a_source(lib: ModuleLibrary) -> None:
    for m in lib:
        d = m.data
        assert d.get("assumed") is True or d.get("source")
        for b in d["bodies"]:
            assert b["inertial"].get("assumed") is True or b["inertial"].get("source")
        for j in d["joints"]:
            assert j["limits"].get("assumed") is True or j["limits"].get("source")


def test_base_geometry_stays_above_the_floor(lib: ModuleLibrary) -> None:
    for cap in lib["base"].bodies[0].capsules:
        assert min(cap.a[2], cap.b[2]) - cap.radius > 0.0


def _write(tmp_path: Path, d: dict) -> Path:
    folder = tmp_path / "lib"
    folder.mkdir(exist_ok=True)
    (folder / f"{d['id']}.json").write_text(json.dumps(d))
    return folder


def test_missing_provenance_is_an_error(tmp_path: Path) -> None:
    d = json.loads((Path(ModuleLibrary.load().source) / "l30.json").read_text())
    del d["bodies"][0]["inertial"]["assumed"]
    del d["bodies"][0]["inertial"]["source"]
    with pytest.raises(
        ModuleLibraryError, match=r"module 'l30' body 'tube' inertial: numbers need a 'source'"
    ):
        ModuleLibrary.load(_write(tmp_path, d))


def test_malformed_module_files(tmp_path: Path) -> None:
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ModuleLibraryError, match="bad.json.*not valid JSON"):
        ModuleLibrary.load(tmp_path / "bad.json")
    with pytest.raises(ModuleLibraryError, match="does not exist"):
        ModuleLibrary.load(tmp_path / "nothing")
    d = json.loads((Path(ModuleLibrary.load().source) / "ms.json").read_text())
    d["joints"][0]["limits"]["torque"] = -1
    with pytest.raises(ModuleLibraryError, match="module 'ms' joint 'joint': torque limit must be positive"):
        ModuleLibrary.load(_write(tmp_path, d))


def test_defaults_parse(lib: ModuleLibrary) -> None:
    c6 = Composition.parse(DEFAULT_COMPOSITION, lib)
    c5 = Composition.parse(DEFAULT_COMPOSITION_5AXIS, lib)
    assert c6.n_motors == 6 and c5.n_motors == 5
    assert c6.text == DEFAULT_COMPOSITION


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("base-ml-xyz-vac", r"unknown module 'xyz' at position 3"),
        (
            "base-ml-ms-vac",
            r"module 'ms' at position 3 does not fit on 'ml' \(connector atro:small:f on atro:large:m\)",
        ),
        (
            "base-ml-ml-ml-ml-ml-ml-mm-r30-vac",
            r"module 'mm' at position 8 is motor 7, at most 6 motors allowed",
        ),
        ("base-l15-l15-l15-l15-l15-l15-l15-l15-r30-vac", r"11 modules, at most 10 allowed"),
        ("ml-r30-vac", r"module 'ml' at position 1 is not a base"),
        ("base-ml-r30", r"module 'r30' at position 3 is not a tool"),
        ("base-ml-base-r30-vac", r"base 'base' at position 3 may only be at the chain's end"),
        ("", r"empty composition"),
    ],
)
def test_invalid_compositions_give_one_clear_error(lib: ModuleLibrary, text: str, message: str) -> None:
    with pytest.raises(CompositionError, match=message) as info:
        Composition.parse(text, lib)
    assert "\n" not in info.value.message


def test_bounds_are_configurable(lib: ModuleLibrary) -> None:
    with pytest.raises(CompositionError, match="at most 5 motors"):
        Composition.parse(DEFAULT_COMPOSITION, lib, max_motors=5)
    with pytest.raises(CompositionError, match="at most 9 allowed"):
        Composition.parse(DEFAULT_COMPOSITION, lib, max_modules=9)
    assert Composition.parse(DEFAULT_COMPOSITION_5AXIS, lib, max_motors=5).n_motors == 5

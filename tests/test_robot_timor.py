"""Timor/CoBRA module databases as alternative libraries."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from celltool.errors import CompositionError, ModuleLibraryError
from celltool.robot import Composition, DesignSpace, ModuleLibrary, build_robot, resolve_robot
from celltool.robot.meshes import capsule_from_points, read_mesh_vertices

TIMOR = Path(__file__).resolve().parent / "data" / "timor"
IMPROV = TIMOR / "IMPROV" / "modules.json"
PRIMITIVES = TIMOR / "geometric_primitive_modules" / "modules.json"


def test_improv_gives_its_16_modules_with_masses() -> None:
    lib = ModuleLibrary.load(IMPROV)
    assert len(lib) == 16
    names = {m.name: m for m in lib}
    for pb in ("PB21", "PB22", "PB24"):
        assert names[pb].mass == pytest.approx(3.9) and names[pb].n_motors == 2
        assert {j.torque for j in names[pb].joints} == {75.504}
    assert names["PB23"].mass == pytest.approx(1.9) and {j.torque for j in names["PB23"].joints} == {40.0}
    links = [m for m in lib if m.name.startswith("L")]
    assert len(links) == 11
    assert min(m.mass for m in links) == pytest.approx(0.15) and max(m.mass for m in links) == pytest.approx(
        1.62
    )
    assert [m.id for m in lib.bases()] == ["1"]
    j = names["PB21"].joints[0]
    assert (j.lower, j.upper, j.velocity, j.acceleration) == (-2.9671, 2.9671, 1.2566, 2.618)
    assert j.armature == pytest.approx(160.0**2 * 5.23e-05)


def test_endless_option_and_folder_detection() -> None:
    lib = ModuleLibrary.load(IMPROV.parent, endless=True)
    assert len(lib) == 16
    r = resolve_robot("1-21-4-22-5-23-12", modules=IMPROV, endless=True)
    assert r.nq == 6 and np.all(np.isinf(r.q_lower))
    finite = resolve_robot("1-21-4-22-5-23-12", modules=IMPROV)
    np.testing.assert_allclose(finite.q_upper, 2.9671)
    assert finite.key != r.key
    q = np.random.default_rng(0).uniform(-2.9, 2.9, 6)
    np.testing.assert_allclose(finite.fk(q), r.fk(q), atol=1e-12)


def test_primitives_and_unsupported_joints() -> None:
    lib = ModuleLibrary.load(PRIMITIVES)
    assert len(lib) == 10
    masses = {m.id: m.mass for m in lib}
    assert masses["i_15"] == pytest.approx(0.396, abs=1e-3) and masses["i_45"] == pytest.approx(
        1.188, abs=1e-3
    )
    with pytest.raises(CompositionError, match="module 'J1' at position 2 has a prismatic joint"):
        Composition.parse("base-J1-eef", lib)
    space = DesignSpace(lib, max_modules=5)
    assert all("J1" not in c.ids for c in space)
    r = build_robot(Composition.parse("base-J2-i_30-J2-l_15-J2-eef", lib))
    assert r.nq == 3 and r.tau_max.tolist() == [1000.0] * 3 and math.isinf(r.a_max[0])


def test_mesh_capsule_contains_every_vertex() -> None:
    V = read_mesh_vertices(TIMOR / "IMPROV" / "STLfiles" / "convexDecompose" / "L1.stl.wrl")
    assert V.shape[1] == 3 and len(V) > 10
    a, b, r = capsule_from_points(V)
    ab = b - a
    t = np.clip(((V - a) @ ab) / max(ab @ ab, 1e-18), 0, 1)
    d = np.linalg.norm(V - (a + t[:, None] * ab), axis=1)
    assert np.all(d <= r + 1e-9)
    assert r < 0.5 * np.ptp(V, axis=0).max() + 1e-9  # tighter than a bounding sphere along the long axis


def test_malformed_timor_database(tmp_path: Path) -> None:
    d = json.loads(PRIMITIVES.read_text())
    d["modules"][0]["bodies"][0]["connectors"] = []
    f = tmp_path / "modules.json"
    f.write_text(json.dumps(d))
    with pytest.raises(ModuleLibraryError, match=r"\('J1'\): celltool modules need exactly 2 connectors"):
        ModuleLibrary.load(f)
    shutil.copy(IMPROV, tmp_path / "modules.json")  # without its mesh files
    with pytest.raises(ModuleLibraryError, match="cannot read mesh file"):
        ModuleLibrary.load(tmp_path / "modules.json")

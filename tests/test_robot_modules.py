"""Module library and composition validity."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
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


def _surface(vis, n: int = 32) -> np.ndarray:
    """Points on the surface of a visual shape (rims, faces and sides), in the body frame."""
    k, p = vis.kind, vis.params
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[np.cos(th), np.sin(th), np.zeros(n)]
    pts = []
    if k in ("cylinder", "capsule"):
        r, half = p["radius"], p["length"] / 2
        for z in np.linspace(-half, half, 9):
            pts.append(r * ring + [0, 0, z])
        for z in (-half, half):
            for rr in np.linspace(0.0, r, 5):
                if k == "cylinder":
                    pts.append(rr * ring + [0, 0, z])
                else:  # the hemispherical caps
                    zz = np.sqrt(max(r * r - rr * rr, 0.0))
                    pts.append(rr * ring + [0, 0, z + np.sign(z) * zz])
    elif k == "sphere":
        u = np.random.default_rng(0).normal(size=(500, 3))
        pts.append(p["radius"] * u / np.linalg.norm(u, axis=1, keepdims=True))
    else:  # box: a grid on each face
        h = np.asarray(p["size"]) / 2
        g = np.linspace(-1, 1, 9)
        A, B = (x.ravel() for x in np.meshgrid(g, g))
        for ax in range(3):
            o = [i for i in range(3) if i != ax]
            for sgn in (-1, 1):
                P = np.zeros((A.size, 3))
                P[:, ax], P[:, o[0]], P[:, o[1]] = sgn * h[ax], A * h[o[0]], B * h[o[1]]
                pts.append(P)
    P = np.vstack(pts)
    return P @ vis.pose[:3, :3].T + vis.pose[:3, 3]


def _outside(P: np.ndarray, caps: list[tuple[np.ndarray, np.ndarray, float]]) -> np.ndarray:
    """How far each point lies outside the union of capsules (<= 0: inside) [m]."""
    best = np.full(len(P), np.inf)
    for a, b, r in caps:
        ab = b - a
        L2 = float(ab @ ab)
        t = np.clip((P - a) @ ab / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(P))
        best = np.minimum(best, np.linalg.norm(P - (a + t[:, None] * ab), axis=1) - r)
    return best


def _rz(q: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(q), -np.sin(q)], [np.sin(q), np.cos(q)]]
    return T


def test_every_part_lies_inside_the_collision_geometry(lib: ModuleLibrary) -> None:
    """Every visual shape of every module (the physical parts, the suction cup of the tool included) is
    inside the module's collision capsules, at any angle of the module's own joints."""
    rng = np.random.default_rng(7)
    for m in lib:
        for q in [np.zeros(len(m.joints)), *rng.uniform(-np.pi, np.pi, (6, len(m.joints)))]:
            T = [np.eye(4)]
            for k, j in enumerate(m.joints):
                T.append(
                    T[-1] @ j.pose_parent @ (_rz(q[k]) if j.type != "fixed" else np.eye(4)) @ j.pose_child
                )
            caps = [
                (Tb[:3, :3] @ np.array(c.a) + Tb[:3, 3], Tb[:3, :3] @ np.array(c.b) + Tb[:3, 3], c.radius)
                for Tb, b in zip(T, m.bodies, strict=True)
                for c in b.capsules
            ]
            for Tb, b in zip(T, m.bodies, strict=True):
                for i, vis in enumerate(b.visuals):
                    P = _surface(vis) @ Tb[:3, :3].T + Tb[:3, 3]
                    out = float(_outside(P, caps).max())
                    assert out <= 1e-6, (
                        f"{m.id} body {b.id} visual[{i}] ({vis.kind}) is {out * 1e3:.1f} mm outside"
                    )


def test_the_tool_reaches_only_a_little_beyond_the_tcp(lib: ModuleLibrary) -> None:
    """The cup's collision geometry ends within TOOL_OVERHANG beyond the TCP along the tool axis: a box
    TOOL_OVERHANG below the TCP (default clearance 0.02 m) is touched by nothing at a pick pose."""
    from celltool.robot.modules import TOOL_OVERHANG

    for m in lib.tools():
        tcp = m.out.pose
        axis, origin = tcp[:3, 2], tcp[:3, 3]
        body = m.bodies[-1]
        reach = max(
            max(float((np.array(p) - origin) @ axis) for p in (c.a, c.b)) + c.radius for c in body.capsules
        )
        assert 0.0 < reach <= TOOL_OVERHANG + 1e-4
        assert reach < 0.02  # the default task pose clearance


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

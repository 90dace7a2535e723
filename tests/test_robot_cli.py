"""The modules, compositions and export commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from celltool.robot import DEFAULT_COMPOSITION, DesignSpace, ModuleLibrary, build_robot

TIMOR = Path(__file__).resolve().parent / "data" / "timor"


def test_compositions_count(run_cli) -> None:
    res = run_cli(["compositions", "count"])
    assert res.code == 0
    assert int(res.out.strip()) == DesignSpace().count()
    res = run_cli(["compositions", "count", "--max-modules", "5", "--max-motors", "2", "--json"])
    assert json.loads(res.out)["count"] == DesignSpace(max_modules=5, max_motors=2).count()


def test_compositions_sample_is_deterministic(run_cli) -> None:
    a = run_cli(["compositions", "sample", "--n", "3", "--seed", "1", "--json"])
    b = run_cli(["compositions", "sample", "--n", "3", "--seed", "1", "--json"])
    c = run_cli(["compositions", "sample", "--n", "3", "--seed", "2", "--json"])
    assert a.code == 0 and a.out == b.out and a.out != c.out
    texts = json.loads(a.out)
    assert len(texts) == 3 and len(set(texts)) == 3
    lib = ModuleLibrary.load()
    for t in texts:
        assert build_robot(t, lib).name == t


def test_modules_list_and_show(run_cli) -> None:
    res = run_cli(["modules", "list", "--json"])
    assert res.code == 0
    assert {m["id"] for m in json.loads(res.out)} == set(ModuleLibrary.load().ids())
    res = run_cli(["modules", "show", "mla", "--json"])
    assert json.loads(res.out)["data"]["joints"][0]["limits"]["torque"] == 330.0
    res = run_cli(["modules", "list", "--modules", str(TIMOR / "IMPROV" / "modules.json")])
    assert res.code == 0 and "PB23" in res.out
    res = run_cli(["modules", "show", "nope"])
    assert (
        res.code != 0 and res.err_lines == [res.err_lines[0]] and "unknown module 'nope'" in res.err_lines[0]
    )


def test_export(run_cli, tmp_path: Path) -> None:
    import mujoco

    out = tmp_path / "robot.xml"
    res = run_cli(["export", "--composition", DEFAULT_COMPOSITION, "--format", "mjcf", "-o", str(out)])
    assert res.code == 0
    m = mujoco.MjModel.from_xml_string(out.read_text())
    assert m.nq == 6
    urdf = tmp_path / "robot.urdf"
    assert run_cli(["export", "--format", "urdf", "-o", str(urdf)]).code == 0
    assert urdf.read_text().count('type="continuous"') == 6
    bad = run_cli(
        ["export", "--composition", "base-ml-ms-vac", "--format", "urdf", "-o", str(tmp_path / "bad.urdf")]
    )
    assert bad.code == 2 and len(bad.err_lines) == 1 and "does not fit on 'ml'" in bad.err_lines[0]
    bad = run_cli(["export", "--format", "step", "-o", str(urdf)])
    assert bad.code == 2 and "unknown export format 'step'" in bad.err_lines[0]
    np.testing.assert_allclose(
        m.body_mass.sum(), sum(i.mass for i in build_robot(DEFAULT_COMPOSITION).model.inertias[1:])
    )

"""Bad input through the real command line: one clear line, a documented exit code, nothing changed.

Every case runs ``celltool ARGS`` through the error boundary (in process; a few in a subprocess, where
the byte-level argv matters) and asserts: the exit code; exactly one ``celltool: error:`` line on
stderr that names the culprit; no traceback; and that every file of the work folder (the inputs and any
existing output) is byte-identical afterwards, with no new (partial) file. Property tests feed random
mutations of a valid scene file, module library and option set and assert: never exit 1, never a
traceback.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from celltool.errors import ExitCode

ROOT = Path(__file__).resolve().parent.parent
MODULES = ROOT / "data" / "modules"
TIMOR = ROOT / "tests" / "data" / "timor" / "geometric_primitive_modules" / "modules.json"
SMALL = "base-ml-mla-l45-mma-r45-ms-msa-ms-vac"

URDF = """<robot name="two">
  <link name="base"><inertial><mass value="2"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial>
    <collision><geometry><cylinder radius="0.05" length="0.1"/></geometry></collision></link>
  <link name="arm"><inertial><mass value="{mass}"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.04" length="0.4"/></geometry></collision>
  </link>
  <link name="tool"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit effort="{effort}" velocity="{velocity}"/></joint>
  <joint name="j2" type="revolute"><parent link="arm"/><child link="tool"/><origin xyz="0 0 0.4"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="50" velocity="2"/></joint>
</robot>
"""


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def assets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Valid inputs built once: a 1-box scene, a result file, a study-like result file."""
    from celltool.results import PlanRecord, ResultWriter
    from celltool.scenarios import resolve_scene

    folder = tmp_path_factory.mktemp("assets")
    scene = resolve_scene("palletization:simple", seed=1, boxes=1)
    (folder / "scene.json").write_text(scene.to_json(), encoding="utf-8")
    t = np.linspace(0.0, 1.0, 11)
    q = np.zeros((11, 6))
    record = PlanRecord(
        planner="spline",
        planner_version="1",
        cost=1.0,
        segments=np.array([1.0]),
        t=t,
        q=q,
        qd=q,
        qdd=q,
        segment_start=np.array([0]),
    )
    with ResultWriter(folder / "run.h5", command="celltool plan", request={"scene": "scene.json"}) as w:
        w.write_inputs(scene=scene.to_dict(), robot={"kind": "composition", "composition": SMALL})
        w.add_plan(record)
    study = {"command": "metrics", "compositions": [SMALL, "base-ml-mla-l45-mma-r45-s15-msa-ms-vac"]}
    with ResultWriter(folder / "study.h5", command="celltool metrics", request=study) as w:
        w.write_inputs(scene=scene.to_dict())
        w.add_plan(record)
    top = dataclasses.replace(record, stats={"elimination": {"composition": SMALL, "top_rank": 1, "rank": 0}})
    elimination_file(folder / "elim.h5", scene, top, ["no solution", "error: RuntimeError: boom", ""])
    elimination_file(folder / "badchain.h5", scene, top, [""])
    with h5py.File(folder / "badchain.h5", "a") as f:
        f["elimination"].attrs["chain"] = '[{"name": "motors"'  # cut short: not JSON
    return {"folder": folder, "scene": scene}


def elimination_file(path: Path, scene: Any, record: Any, reasons: list[str]) -> None:
    """A finished elimination result file of one plan stage with one evaluated row per reason (an empty
    reason: the row passed) and ``record`` as its top plan."""
    from celltool.elimination.store import EliminationStore

    n = len(reasons)
    store = EliminationStore(path)
    store.create(
        command="celltool eliminate",
        request={"command": "eliminate"},
        plugins=[],
        scene=scene.to_dict(),
        space={"library": None, "max_modules": 10, "max_motors": 6, "min_motors": 4, "count": n},
        attrs={"planner": "spline", "planner_version": "1", "chain": [{"name": "plan:spline"}], "seed": 0},
        n_criteria=1,
    )
    passed = np.array([not r for r in reasons])
    rows = {
        "rank": np.arange(n),
        "composition": [SMALL] * n,
        "n_motors": np.full(n, 5),
        "stage": np.zeros(n, dtype=int),
        "passed": passed,
        "pruned": np.zeros(n, dtype=bool),
        "reason": reasons,
        "lower_bound": np.ones(n),
        "cost": np.where(passed, 1.0, np.inf),
        "cpu_s": np.zeros(n),
        "seed": np.zeros(n, dtype=int),
        "t_start": np.full(n, np.nan),
        "t_end": np.full(n, np.nan),
    }
    store.commit(0, 0, rows=rows)
    store.finish(funnel=[], consistency=[], records=[record], status="ok")


@pytest.fixture
def work(tmp_path: Path, assets: dict[str, Any]) -> Path:
    """A work folder with valid inputs and one existing output (``taken.*``)."""
    w = tmp_path / "work"
    w.mkdir()
    for name in ("scene.json", "run.h5", "study.h5", "elim.h5", "badchain.h5"):
        shutil.copy(assets["folder"] / name, w / name)
    shutil.copytree(MODULES, w / "lib")
    shutil.copy(TIMOR, w / "timor.json")
    (w / "robot.urdf").write_text(URDF.format(mass=1, effort=40, velocity=2), encoding="utf-8")
    for suffix in ("json", "h5", "gif", "png", "urdf"):
        (w / f"taken.{suffix}").write_bytes(b"precious results\n")
    (w / "adir").mkdir()
    (w / "adir" / "keep.txt").write_text("x")
    (w / "afile").write_text("not a directory\n")
    return w


# ------------------------------------------------------------------------------------------------
# mutations of the valid inputs (each returns nothing; the folder is snapshotted after it)


def _edit_json(path: Path, change: Callable[[Any], None]) -> None:
    data = json.loads(path.read_text(encoding="utf-8"))
    change(data)
    path.write_text(json.dumps(data, indent=2), encoding="utf-8")  # NaN/Infinity written as JS literals


def _module(name: str, change: Callable[[dict], None]) -> Callable[[Path], None]:
    return lambda w: _edit_json(w / "lib" / f"{name}.json", change)


def _timor(change: Callable[[list], None]) -> Callable[[Path], None]:
    def apply(w: Path) -> None:
        def edit(d: dict) -> None:
            mods = {m["header"]["ID"]: m for m in d["modules"]}
            change(mods)

        _edit_json(w / "timor.json", edit)

    return apply


def _urdf(**values: Any) -> Callable[[Path], None]:
    def apply(w: Path) -> None:
        args = {"mass": 1, "effort": 40, "velocity": 2, **values}
        (w / "robot.urdf").write_text(URDF.format(**args), encoding="utf-8")

    return apply


def _scene(change: Callable[[dict], None]) -> Callable[[Path], None]:
    return lambda w: _edit_json(w / "scene.json", change)


def _nested(path: str, depth: int = 5000) -> Callable[[Path], None]:
    return lambda w: (w / path).write_text("[" * depth + "]" * depth, encoding="utf-8")


def _population(entry: dict, top: dict | None = None) -> Callable[[Path], None]:
    def apply(w: Path) -> None:
        data = {"format": "celltool-scene-population", "version": 1, "scenes": [entry], **(top or {})}
        (w / "pop.json").write_text(json.dumps(data), encoding="utf-8")

    return apply


def _no_base(w: Path) -> None:
    shutil.copytree(w / "lib", w / "nobase")
    (w / "nobase" / "base.json").unlink()


def _read_only(w: Path) -> None:
    (w / "ro").mkdir()
    (w / "ro").chmod(0o555)


def _set(d: dict, path: str, value: Any) -> None:
    keys = path.split("/")
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d[k]
    d[int(keys[-1]) if isinstance(d, list) else keys[-1]] = value


@dataclass
class Case:
    id: str
    args: list[str]
    code: int
    culprit: list[str]  #: substrings the error line must hold (file, module, field, option...)
    setup: Callable[[Path], None] | None = None
    env: dict[str, str] = field(default_factory=dict)


NAN, INF = math.nan, math.inf
#: a cheap elimination and a cheap study (every case fails before their work)
E = ["eliminate", "--scenario", "palletization:simple", "--seed", "0", "--boxes", "1", "--range", "0:2"]
M = ["metrics", "--environments", "1", "--seed", "1", "--boxes", "1", "--variants", "spline"]
#: malformed scheduler addresses and what the error line says about each
BAD_ADDRESSES = [
    ("garbage", "the port is missing"),
    ("tcp://127.0.0.1", "the port is missing"),
    ("tcp://127.0.0.1:notaport", "from 1 to 65535"),
    ("inproc://x", "not inproc://"),
    ("tcp://h:99999", "from 1 to 65535"),
]
Q = ["-o", "ik.n_seeds=4"]  # never reached: every case fails before planning

CASES = [
    # outputs: refused without --force, inputs never overwritten, checked before any work
    Case("export-exists", ["export", "-o", "{w}/taken.urdf"], 2, ["taken.urdf", "exists", "--force"]),
    Case("generate-exists", ["scenario", "generate", "--seed", "1", "-o", "{w}/taken.json"], 2, ["exists"]),
    Case(
        "scenario-render-exists",
        ["scenario", "render", "{w}/scene.json", "-o", "{w}/taken.png"],
        2,
        ["exists"],
    ),
    Case(
        "population-exists",
        ["scenario", "population", "--seed", "1", "-n", "2", "-o", "{w}/taken.json"],
        2,
        ["taken.json", "exists"],
    ),
    Case(
        "plan-out-exists", ["plan", "--scene", "{w}/scene.json", *Q, "--out", "{w}/taken.h5"], 2, ["exists"]
    ),
    Case(
        "metrics-out-exists",
        ["metrics", "--population", "{w}/pop.json", "--variants", "spline", "--out", "{w}/taken.h5"],
        2,
        ["taken.h5", "exists"],
        _population({"spec": "palletization:simple", "seed": 3}),
    ),
    Case("render-onto-its-input", ["render", "{w}/run.h5", "-o", "{w}/run.h5"], 2, ["run.h5", "input"]),
    Case("render-onto-input-force", ["render", "{w}/run.h5", "-o", "{w}/run.h5", "--force"], 2, ["input"]),
    Case("render-existing-gif", ["render", "{w}/run.h5", "-o", "{w}/taken.gif"], 2, ["taken.gif", "exists"]),
    Case("render-png", ["render", "{w}/run.h5", "-o", "{w}/x.png"], 2, ["x.png", "GIF"]),
    Case("render-to-directory", ["render", "{w}/run.h5", "-o", "{w}/adir"], 2, ["adir", "directory"]),
    Case("render-read-only", ["render", "{w}/run.h5", "-o", "{ro}/x.gif"], 2, ["not writable"], _read_only),
    Case("export-to-directory", ["export", "-o", "{w}/adir"], 2, ["adir", "directory"]),
    Case("export-missing-dir", ["export", "-o", "{w}/nowhere/r.urdf"], 2, ["nowhere", "does not exist"]),
    Case(
        "generate-read-only",
        ["scenario", "generate", "--seed", "1", "-o", "{ro}/s.json"],
        2,
        ["not writable"],
        _read_only,
    ),
    Case(
        "plan-out-missing-dir",
        ["plan", "--scene", "{w}/scene.json", "--out", "{w}/no/r.h5"],
        2,
        ["does not exist"],
    ),
    Case("plan-out-directory", ["plan", "--scene", "{w}/scene.json", "--out", "{w}/adir"], 2, ["directory"]),
    Case("render-fps-nan", ["render", "{w}/run.h5", "-o", "{w}/m.gif", "--fps", "nan"], 2, ["--fps"]),
    # numbers of a celltool module library (exit 4, naming file, module, field)
    Case(
        "module-nan-mass",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["ms.json", "'ms'", "mass", "NaN"],
        _module("ms", lambda d: _set(d, "bodies/0/inertial/mass", NAN)),
    ),
    Case(
        "module-negative-mass",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["vac.json", "'vac'", "mass"],
        _module("vac", lambda d: _set(d, "bodies/0/inertial/mass", -2.5)),
    ),
    Case(
        "module-nan-velocity",
        ["export", "--composition", SMALL, "--modules", "{w}/lib", "-o", "{w}/r.urdf"],
        4,
        ["ml.json", "'ml'", "velocity"],
        _module("ml", lambda d: _set(d, "joints/0/limits/velocity", NAN)),
    ),
    Case(
        "module-negative-torque",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["mm.json", "torque"],
        _module("mm", lambda d: _set(d, "joints/0/limits/torque", -10)),
    ),
    Case(
        "module-infinite-radius",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["l45.json", "radius"],
        _module("l45", lambda d: _set(d, "bodies/0/collision/0/radius", INF)),
    ),
    Case(
        "module-nan-rotor-inertia",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["ms.json", "rotor_inertia"],
        _module("ms", lambda d: _set(d, "joints/0/rotor_inertia", NAN)),
    ),
    Case(
        "module-body-is-a-list",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["e90.json"],
        _module("e90", lambda d: _set(d, "bodies/0/visual", [[1, 2]])),
    ),
    Case(
        "module-deep-json",
        ["modules", "list", "--modules", "{w}/lib"],
        4,
        ["zz.json", "nested"],
        _nested("lib/zz.json"),
    ),
    # numbers of a Timor database
    Case(
        "timor-nan-mass",
        ["modules", "list", "--modules", "{w}/timor.json"],
        4,
        ["timor.json", "'J2'", "mass", "NaN"],
        _timor(lambda m: _set(m["J2"], "bodies/0/mass", NAN)),
    ),
    Case(
        "timor-negative-mass",
        ["modules", "list", "--modules", "{w}/timor.json"],
        4,
        ["'base'", "mass"],
        _timor(lambda m: _set(m["base"], "bodies/0/mass", -1.0)),
    ),
    Case(
        "timor-nan-velocity",
        ["modules", "list", "--modules", "{w}/timor.json"],
        4,
        ["'J2'", "velocity"],
        _timor(lambda m: _set(m["J2"], "joints/0/limits/velocity", NAN)),
    ),
    Case(
        "timor-negative-effort",
        ["modules", "list", "--modules", "{w}/timor.json"],
        4,
        ["'J2'", "peakTorque"],
        _timor(lambda m: _set(m["J2"], "joints/0/limits/peakTorque", -5.0)),
    ),
    Case(
        "timor-body-not-an-object",
        ["modules", "list", "--modules", "{w}/timor.json"],
        4,
        ["timor.json", "module"],
        _timor(lambda m: _set(m["l_15"], "bodies/0", 7)),
    ),
    # numbers of a URDF
    Case(
        "urdf-nan-velocity",
        ["export", "--robot", "{w}/robot.urdf", "-o", "{w}/r.urdf"],
        4,
        ["robot.urdf", "'j1'", "velocity"],
        _urdf(velocity="nan"),
    ),
    Case(
        "urdf-negative-effort",
        ["export", "--robot", "{w}/robot.urdf", "-o", "{w}/r.urdf"],
        4,
        ["'j1'", "effort"],
        _urdf(effort=-3),
    ),
    Case(
        "urdf-nan-mass",
        ["export", "--robot", "{w}/robot.urdf", "-o", "{w}/r.urdf"],
        4,
        ["'arm'", "value"],
        _urdf(mass="NaN"),
    ),
    Case(
        "urdf-negative-mass",
        ["export", "--robot", "{w}/robot.urdf", "-o", "{w}/r.urdf"],
        4,
        ["'arm'", "value"],
        _urdf(mass=-1),
    ),
    # numbers of a scene file and nested JSON
    Case(
        "scene-nan-mass",
        ["scenario", "show", "{w}/scene.json"],
        4,
        ["scene.json", "boxes[0].mass"],
        _scene(lambda d: _set(d, "boxes/0/mass", NAN)),
    ),
    Case(
        "scene-negative-size",
        ["scenario", "show", "{w}/scene.json"],
        4,
        ["boxes[0].size"],
        _scene(lambda d: _set(d, "boxes/0/size/1", -0.2)),
    ),
    Case(
        "scene-infinite-pose",
        ["scenario", "show", "{w}/scene.json"],
        4,
        ["obstacles[0].pose"],
        _scene(lambda d: _set(d, "obstacles/0/pose/0/3", INF)),
    ),
    Case(
        "scene-huge-size",
        ["scenario", "show", "{w}/scene.json"],
        4,
        ["obstacles[0].size[0]", "within"],
        _scene(lambda d: _set(d, "obstacles/0/size/0", 1e300)),
    ),
    Case(
        "plan-out-then-cache-file",
        ["--cache-dir", "{w}/afile", "plan", "--scene", "{w}/scene.json", "--out", "{w}/new.h5"],
        6,
        ["afile"],
    ),
    Case(
        "urdf-thin-capsule",
        ["export", "--robot", "{w}/robot.urdf", "-o", "{w}/r.urdf"],
        4,
        ["too thin"],
        lambda w: (w / "robot.urdf").write_text(
            URDF.format(mass=1, effort=40, velocity=2).replace(
                'radius="0.04" length="0.4"', 'radius="1e-9" length="1"'
            )
        ),
    ),
    Case(
        "scene-deep-json",
        ["scenario", "show", "{w}/scene.json"],
        4,
        ["scene.json", "nested"],
        _nested("scene.json"),
    ),
    Case(
        "plan-deep-scene",
        ["plan", "--scene", "{w}/scene.json"],
        4,
        ["scene.json", "nested"],
        _nested("scene.json", 100),
    ),
    Case(
        "population-deep-json",
        ["metrics", "--population", "{w}/pop.json", "--variants", "spline"],
        4,
        ["pop.json", "nested"],
        _nested("pop.json"),
    ),
    Case(
        "population-bad-boxes",
        ["metrics", "--population", "{w}/pop.json", "--variants", "spline"],
        4,
        ["pop.json", "boxes"],
        _population({"spec": "palletization:simple", "seed": 3}, {"boxes": "two"}),
    ),
    Case(
        "population-entry-too-many-boxes",
        ["metrics", "--population", "{w}/pop.json", "--variants", "spline"],
        4,
        ["pop.json", "scenes[0]", "boxes"],
        _population({"spec": "palletization:simple", "seed": 3, "boxes": 9}),
    ),
    # options (exit 2, naming the option)
    Case(
        "opt-sigma-inf",
        ["plan", "--scene", "{w}/scene.json", "-o", "stage2.sigma_init=Infinity"],
        2,
        ["stage2.sigma_init", "finite"],
    ),
    Case(
        "opt-damping-inf",
        ["plan", "--scene", "{w}/scene.json", "-o", "ik.damping=Infinity"],
        2,
        ["ik.damping", "finite"],
    ),
    Case(
        "opt-violation-weight-inf",
        ["plan", "--scene", "{w}/scene.json", "-o", "stage2.violation_weight=Infinity"],
        2,
        ["stage2.violation_weight"],
    ),
    Case(
        "opt-sigma-nan",
        ["plan", "--scene", "{w}/scene.json", "-o", "stage1.sigma_init=NaN"],
        2,
        ["stage1.sigma_init"],
    ),
    Case(
        "opt-damping-negative",
        ["plan", "--scene", "{w}/scene.json", "-o", "ik.damping=-1"],
        2,
        ["ik.damping"],
    ),
    Case(
        "opt-damping-huge", ["plan", "--scene", "{w}/scene.json", "-o", "ik.damping=1e400"], 2, ["ik.damping"]
    ),
    Case(
        "opt-astar-vpsto-inf",
        ["plan", "--scene", "{w}/scene.json", "-p", "astar", "-o", "vpsto.sigma_init=-Infinity"],
        2,
        ["vpsto.sigma_init"],
    ),
    Case(
        "opt-deep-value",
        ["plan", "--scene", "{w}/scene.json", "-o", "max_nodes=" + "[" * 3000],
        2,
        ["option value", "nested"],
    ),
    Case(
        "metrics-opt-inf",
        [
            "metrics",
            "--environments",
            "2",
            "--seed",
            "1",
            "--variants",
            "spline",
            "-o",
            "spline.stage2.sigma_init=Infinity",
        ],
        2,
        ["stage2.sigma_init"],
    ),
    Case(
        "scenario-too-many-boxes",
        ["plan", "--scenario", "palletization:simple", "--seed", "1", "--boxes", "9"],
        2,
        ["boxes"],
    ),
    # seeds and sizes
    Case("seed-negative", ["scenario", "generate", "--seed", "-1"], 2, ["-1", "seed"]),
    Case("seed-too-large", ["scenario", "generate", "--seed", str(2**64)], 2, [str(2**64), "2**63-1"]),
    Case("plan-seed-too-large", ["plan", "--scene", "{w}/scene.json", "--seed", str(2**70)], 2, ["seed"]),
    Case(
        "population-seed-too-large",
        ["scenario", "population", "--seed", str(2**63), "-o", "{w}/p.json"],
        2,
        ["seed"],
    ),
    Case(
        "count-max-modules",
        ["compositions", "count", "--max-modules", "600"],
        2,
        ["max_modules", "100", "600"],
    ),
    Case("sample-max-modules", ["compositions", "sample", "--max-modules", "600"], 2, ["max_modules", "100"]),
    # cache directories (exit 6 where the cache is used)
    Case(
        "cache-dir-is-file-info",
        ["--cache-dir", "{w}/afile", "cache", "info"],
        6,
        ["afile", "not a directory"],
    ),
    Case("cache-dir-is-file-clear", ["--cache-dir", "{w}/afile", "cache", "clear"], 6, ["afile"]),
    Case(
        "cache-dir-is-file-plan",
        ["--cache-dir", "{w}/afile", "plan", "--scene", "{w}/scene.json"],
        6,
        ["afile"],
    ),
    Case(
        "cache-env-is-file-plan",
        ["plan", "--scene", "{w}/scene.json"],
        6,
        ["afile"],
        env={"CELLTOOL_CACHE_DIR": "{w}/afile"},
    ),
    # result files
    Case("show-not-hdf5", ["show", "{w}/taken.h5"], 7, ["taken.h5"]),
    Case("render-not-hdf5", ["render", "{w}/taken.h5", "-o", "{w}/m.gif"], 7, ["taken.h5"]),
    Case("show-chain-not-json", ["show", "{w}/badchain.h5"], 7, ["badchain.h5", "JSON"]),
    Case("show-json-chain-not-json", ["show", "--json", "{w}/badchain.h5"], 7, ["badchain.h5", "JSON"]),
    Case(
        "render-rank-chain-not-json",
        ["render", "{w}/badchain.h5", "--rank", "1", "-o", "{w}/m.gif"],
        7,
        ["badchain.h5", "JSON"],
    ),
    Case(
        "render-rank-and-plan",
        ["render", "{w}/elim.h5", "--rank", "1", "--plan", "2", "-o", "{w}/m.gif"],
        2,
        ["--rank 1", "--plan 2", "give one"],
    ),
    Case(
        "report-png-read-only",
        ["report", "{w}/run.h5", "-o", "{w}/r.html", "--png", "{ro}/figures"],
        2,
        ["--png", "not writable"],
        _read_only,
    ),
    # Dask engine options: checked at once, before the scene and the space are built
    *[
        Case(f"eliminate-scheduler-{n}", [*E, "--scheduler", address], 2, [repr(address), reason])
        for n, (address, reason) in enumerate(BAD_ADDRESSES)
    ],
    Case("metrics-scheduler-garbage", [*M, "--scheduler", "garbage"], 2, ["'garbage'", "port is missing"]),
    Case("metrics-scheduler-inproc", [*M, "--scheduler", "inproc://x"], 2, ["inproc://"]),
    Case("eliminate-scheduler-env", E, 2, ["'tcp://h:99999'"], env={"CELLTOOL_SCHEDULER": "tcp://h:99999"}),
    Case(
        "eliminate-tls-unconfigured",
        [*E, "--scheduler", "tls://127.0.0.1:1"],
        2,
        ["tls://127.0.0.1:1", "TLS"],
    ),
    # an unreachable scheduler (exit 8) leaves an existing result (--force) untouched and no new file
    *[
        Case(
            f"{cmd[0]}-unreachable-{'force' if force else 'new'}",
            [
                *cmd,
                "--scheduler",
                "tcp://127.0.0.1:1",
                "--out",
                f"{{w}}/{name}",
                *(["--force"] if force else []),
            ],
            8,
            ["cannot reach the Dask scheduler at tcp://127.0.0.1:1"],
            env={"CELLTOOL_CONNECT_TIMEOUT": "2"},
        )
        for cmd in (E, M)
        for force, name in ((True, "taken.h5"), (False, "new.h5"))
    ],
    # elimination options
    Case(
        "eliminate-criteria-twice", [*E, "--criteria", "motors,reach,reach"], 2, ["'reach'", "more than once"]
    ),
    Case(
        "eliminate-consistency-no-repeats",
        [*E, "--consistency-top", "3"],
        2,
        ["--consistency-top 3", "--repeats"],
    ),
    Case("eliminate-repeats-no-top", [*E, "--repeats", "3"], 2, ["--repeats 3", "--consistency-top"]),
    Case("eliminate-sample-zero", [*E[:-2], "--sample", "0"], 2, ["--sample 0", "1 to 3834048"]),
    Case("eliminate-scenario-no-seed", ["eliminate", "--scenario", "palletization:simple"], 2, ["--seed"]),
    Case(
        "eliminate-library-no-base",
        [*E, "--modules", "{w}/nobase"],
        4,
        ["nobase", "no base module"],
        _no_base,
    ),
    Case(
        "count-library-no-base",
        ["compositions", "count", "--modules", "{w}/nobase"],
        4,
        ["no base"],
        _no_base,
    ),
]


def _fill(text: str, w: Path) -> str:
    return text.replace("{w}", str(w)).replace("{ro}", "/proc" if os.geteuid() == 0 else str(w / "ro"))


def _check_error(res: Any, case: Case, w: Path) -> None:
    assert res.code == case.code, (case.id, res.code, res.err)
    assert "Traceback" not in res.err and "internal error" not in res.err, res.err
    lines = [line for line in res.err_lines if line.strip()]
    assert len(lines) == 1, (case.id, res.err)
    line = lines[0]
    assert line.startswith("celltool: error: "), line
    for part in case.culprit:
        assert _fill(part, w) in line, (case.id, part, line)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, work: Path, run_cli: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    if case.setup is not None:
        case.setup(work)
    for key, value in case.env.items():
        monkeypatch.setenv(key, _fill(value, work))
    before = _snapshot(work)
    res = run_cli([_fill(a, work) for a in case.args])
    _check_error(res, case, work)
    assert _snapshot(work) == before  # inputs and existing outputs byte-identical, no partial file


def test_at_least_forty_kinds() -> None:
    assert len({c.id for c in CASES}) == len(CASES) >= 40


# ------------------------------------------------------------------------------------------------
# cases that need a subprocess or a look beyond the exit code


def _celltool(args: list[bytes | str], env: dict[str, str] | None = None, cwd: Path | None = None) -> Any:
    exe = Path(sys.executable).with_name("celltool")
    full_env = {**os.environ, "CELLTOOL_DISABLE_PLUGIN_AUTOLOAD": "1", **(env or {})}
    return subprocess.run(
        [os.fsencode(exe), *[os.fsencode(a) if isinstance(a, str) else a for a in args]],
        capture_output=True,
        env=full_env,
        cwd=cwd,
        timeout=300,
    )


@pytest.mark.parametrize(
    "args",
    [
        [b"scenario", b"generate", b"--seed", b"1", b"-o", b"sc\xff\xfe.json"],
        [b"export", b"-o", b"r\xff.urdf"],
        [b"plan", b"--scene", b"scene.json", b"-o", b"max_nodes=1", b"--out", b"run\xff.h5"],
    ],
    ids=["generate", "export", "plan"],
)
def test_non_utf8_output_path(args: list[bytes], work: Path) -> None:
    before = _snapshot(work)
    res = _celltool(args, cwd=work)
    err = res.stderr.decode("utf-8", "replace")
    assert res.returncode == ExitCode.USAGE, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "not valid UTF-8" in err and "\\xff" in err
    assert _snapshot(work) == before


def test_subprocess_overwrite_refused_and_cache_file(work: Path) -> None:
    res = _celltool(["render", "run.h5", "-o", "run.h5"], cwd=work)
    assert (
        res.returncode == ExitCode.USAGE and b"also an input" in res.stderr and b"Traceback" not in res.stderr
    )
    # a cache path that is a regular file matters only where the cache is used, never with --no-cache
    for args in (["modules", "list"], ["plugins"], ["--no-cache", "scenario", "show", "scene.json"]):
        res = _celltool(["--cache-dir", "afile", *args], cwd=work)
        assert res.returncode == 0, res.stderr
    res = _celltool(["plan", "--scene", "scene.json"], cwd=work, env={"CELLTOOL_CACHE_DIR": "afile"})
    assert res.returncode == ExitCode.CACHE and res.stderr.count(b"\n") == 1


def test_forced_outputs_replace_atomically(work: Path, run_cli: Any) -> None:
    res = run_cli(
        ["scenario", "generate", "--seed", "2", "--boxes", "1", "-o", str(work / "taken.json"), "--force"]
    )
    assert res.code == 0, res.err
    assert json.loads((work / "taken.json").read_text())["format"] == "celltool-scene"
    res = run_cli(["export", "-o", str(work / "taken.urdf"), "--force"])
    assert res.code == 0 and (work / "taken.urdf").read_text().startswith("<")
    assert not [p for p in work.iterdir() if ".part" in p.name]  # no temporary file left


def test_result_file_race_loser_fails_at_the_start(work: Path) -> None:
    """Two writers for one --out: the second fails at once (exclusive creation), also with overwrite
    while the first is still writing (the lock); the first keeps its file."""
    from celltool.errors import ResultFileError, UsageError
    from celltool.results import PlanRecord, ResultWriter, read_results

    path = work / "race.h5"
    first = ResultWriter(path, command="a", request={})
    first.create()
    with pytest.raises(UsageError, match="exists"):
        ResultWriter(path, command="b", request={}).create()
    with pytest.raises(ResultFileError, match="being written by another celltool run"):
        ResultWriter(path, command="b", request={}, overwrite=True).create()
    first.add_plan(PlanRecord(planner="p", planner_version="1", cost=2.0, segments=np.array([2.0])))
    first.close()
    assert [r.cost for r in read_results(path).plans] == [2.0]
    # once the first has finished, --force may replace it
    with ResultWriter(path, command="c", request={}, overwrite=True) as w:
        w.add_plan(PlanRecord(planner="p", planner_version="1", cost=3.0, segments=np.array([3.0])))
    assert [r.cost for r in read_results(path).plans] == [3.0]


def test_abandoned_result_file_is_removed(work: Path) -> None:
    from celltool.results import ResultWriter

    w = ResultWriter(work / "empty.h5", command="a", request={})
    w.create()
    w.abandon()
    assert not (work / "empty.h5").exists()


def test_plugin_import_calling_sys_exit_is_a_failed_plugin(
    tmp_path: Path, run_cli: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "exiting_plugin.py").write_text("import sys\nsys.exit(3)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "exiting_plugin")
    res = run_cli(["plugins"])
    assert res.code == 0
    warning = [line for line in res.err.splitlines() if "exiting_plugin" in line]
    assert len(warning) == 1 and "failed to load" in warning[0] and "sys.exit(3)" in warning[0]
    assert "spline" in res.out and "palletization" in res.out  # the rest keeps working


def test_show_names_the_compositions_of_a_study(work: Path, run_cli: Any) -> None:
    res = run_cli(["show", str(work / "study.h5")])
    assert res.code == 0
    line = next(line for line in res.out.splitlines() if line.startswith("robot"))
    assert "?" not in line and "2 compositions" in line and SMALL in line
    res = run_cli(["show", str(work / "run.h5")])
    assert next(line for line in res.out.splitlines() if line.startswith("robot")).split()[-1] == SMALL


def test_help_shows_plain_flags(run_cli: Any) -> None:
    for args in (["--help"], ["plan", "--help"], ["render", "--help"], ["scenario", "generate", "--help"]):
        res = run_cli(args)
        assert res.code == 0 and "<bool>" not in res.out, args
    assert "--force" in run_cli(["render", "--help"]).out


def test_population_entry_uses_the_files_boxes(tmp_path: Path) -> None:
    from celltool.scenarios import load_population

    path = tmp_path / "pop.json"
    entries = [{"spec": "palletization:simple", "seed": s} for s in (3, 4, 5)]
    entries.append({"spec": "palletization:complex", "seed": 6, "boxes": 2})
    path.write_text(
        json.dumps({"format": "celltool-scene-population", "version": 1, "boxes": 1, "scenes": entries})
    )
    assert [len(s.boxes) for s in load_population(path)] == [1, 1, 1, 2]
    data = json.loads(path.read_text())
    data["boxes"] = None  # null: the scenario draws the number from the seed, as when generated
    path.write_text(json.dumps(data))
    from celltool.scenarios import resolve_scene

    drawn = [len(resolve_scene("palletization:simple", seed=s).boxes) for s in (3, 4, 5)]
    assert [len(s.boxes) for s in load_population(path)][:3] == drawn


def test_empty_cache_dir_variable_is_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    import platformdirs

    from celltool.cache import default_cache_dir

    monkeypatch.setenv("CELLTOOL_CACHE_DIR", "")
    assert default_cache_dir() == Path(platformdirs.user_cache_dir("celltool", appauthor=False))


def test_seed_bounds_are_checked_in_one_place() -> None:
    from celltool.errors import UsageError
    from celltool.hashing import MAX_SEED, check_seed, derive_rng

    assert check_seed(0) == 0 and check_seed(MAX_SEED) == MAX_SEED
    a = derive_rng(MAX_SEED, "x").random()
    assert a == derive_rng(MAX_SEED, "x").random() and a != derive_rng(MAX_SEED - 1, "x").random()
    for bad in (-1, MAX_SEED + 1, 2**64, 1.5, True):
        with pytest.raises(UsageError, match="seed"):
            check_seed(bad)


# ------------------------------------------------------------------------------------------------
# a damaged cache database


QUICK = [
    "-o", "ik.n_seeds=8", "-o", "max_nodes=2",
    "-o", "stage1.n_eval=20", "-o", "stage1.pop_size=8", "-o", "stage1.max_iter=8",
    "-o", "stage2.n_eval=20", "-o", "stage2.pop_size=8", "-o", "stage2.max_iter=8",
]  # fmt: skip


def test_damaged_cache_is_reported_once_and_cache_clear_recovers(work: Path, run_cli: Any) -> None:
    cache = work / "cache"
    plan = ["--cache-dir", str(cache), "plan", "--scene", str(work / "scene.json"), *QUICK, "--json"]
    first = run_cli(plan)
    assert first.code == 0, first.err
    cost = json.loads(first.out)["cost"]
    db = cache / "cache.db"
    data = bytearray(db.read_bytes())
    data[4096:] = bytes([0x5A]) * (len(data) - 4096)  # every page after the header
    db.write_bytes(bytes(data))
    damaged = run_cli(plan)
    assert damaged.code == 0, damaged.err  # the run goes on without the cache
    warnings = [line for line in damaged.err.splitlines() if "damaged" in line]
    assert len(warnings) == 1 and "celltool cache clear" in warnings[0], damaged.err
    assert "Traceback" not in damaged.err and "removed" not in damaged.err
    assert json.loads(damaged.out)["cost"] == pytest.approx(cost, rel=1e-9)
    info = run_cli(["--cache-dir", str(cache), "cache", "info"])
    assert info.code in (0, ExitCode.CACHE) and "Traceback" not in info.err
    clear = run_cli(["--cache-dir", str(cache), "cache", "clear"])
    assert clear.code == 0, clear.err
    assert "damaged" in clear.err and "rebuilt" in clear.out
    again = run_cli(plan)
    assert again.code == 0 and "damaged" not in again.err and "warning" not in again.err
    assert json.loads(again.out)["cost"] == pytest.approx(cost, rel=1e-9)
    info = run_cli(["--cache-dir", str(cache), "cache", "info", "--json"])
    assert info.code == 0 and json.loads(info.out)["entries"] > 0


def test_damage_found_while_reading_is_reported_once(tmp_path: Path) -> None:
    import sqlite3

    from celltool.cache import MISSING, CacheWarning, open_cache

    cache = open_cache(tmp_path / "c")
    cache.set("ik", {"k": 1}, 5)

    class Broken:
        def get(self, *a: Any, **k: Any) -> Any:
            raise sqlite3.DatabaseError("database disk image is malformed")

        set = delete = get

        def close(self) -> None:
            pass

    cache._store.close()
    cache._store = Broken()
    with pytest.warns(CacheWarning) as caught:
        for _ in range(3):
            assert cache.get("ik", {"k": 1}) is MISSING
            cache.set("ik", {"k": 2}, 1)
    assert len(caught) == 1 and "damaged" in str(caught[0].message)
    assert not cache.enabled and cache.stats.misses == 3


# ------------------------------------------------------------------------------------------------
# property tests: random mutations never end in exit 1 or a traceback

_VALUES = st.one_of(
    st.sampled_from(
        [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, -1e308, 1, -7, True, None, "x", "", [], {}]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.lists(st.floats(allow_nan=True), max_size=5),
    st.text(max_size=5),
)
_PROPERTY = settings(
    max_examples=25, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


def _mutate(data: Any, draw: Any) -> Any:
    paths = [p for p in _paths(data) if p]
    path = draw(st.sampled_from(paths))
    node = data
    for k in path[:-1]:
        node = node[k]
    if draw(st.booleans()) and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = draw(_VALUES)
    return data


def _assert_clean(res: Any, allowed: tuple[int, ...]) -> None:
    assert res.code != ExitCode.FAILURE, res.err
    assert res.code in allowed, (res.code, res.err)
    assert "Traceback" not in res.err and "internal error" not in res.err, res.err
    if res.code != 0:
        errors = [line for line in res.err_lines if line.startswith("celltool: error:")]
        assert len(errors) == 1, res.err


@_PROPERTY
@given(data=st.data())
def test_mutated_scene_files(data: Any, assets: dict[str, Any], tmp_path: Path, run_cli: Any) -> None:
    scene = json.loads((assets["folder"] / "scene.json").read_text())
    path = tmp_path / "mutated.json"
    path.write_text(json.dumps(_mutate(scene, data.draw)), encoding="utf-8")
    _assert_clean(run_cli(["scenario", "show", str(path), "--json"]), (0, ExitCode.INPUT))


@_PROPERTY
@given(data=st.data(), name=st.sampled_from(["ms", "msa", "ml", "vac", "base", "l45", "e90"]))
def test_mutated_module_libraries(
    data: Any, name: str, tmp_path_factory: pytest.TempPathFactory, run_cli: Any
) -> None:
    lib = tmp_path_factory.mktemp("lib")
    for f in MODULES.glob("*.json"):
        shutil.copy(f, lib / f.name)
    module = json.loads((lib / f"{name}.json").read_text())
    (lib / f"{name}.json").write_text(json.dumps(_mutate(module, data.draw)), encoding="utf-8")
    out = lib / "robot.urdf"
    res = run_cli(["export", "--composition", SMALL, "--modules", str(lib), "-o", str(out)])
    _assert_clean(res, (0, ExitCode.USAGE, ExitCode.INPUT))


@_PROPERTY
@given(
    planner=st.sampled_from(["spline", "astar", "near-optimal", "ompl10"]),
    key=st.sampled_from(
        [
            "ik.damping",
            "ik.tol",
            "ik.n_seeds",
            "ik.max_step",
            "max_nodes",
            "max_candidates",
            "sort",
            "stage1.sigma_init",
            "stage2.violation_weight",
            "stage2.n_eval",
            "stage2.n_via",
            "vpsto.tolfun",
            "vpsto.pop_size",
            "ait.time_limit",
            "retime.check_dt",
            "prune_ways",
            "lazy",
            "heuristic",
            "bogus",
            "stage2",
        ]
    ),
    value=st.one_of(
        st.sampled_from(
            ["Infinity", "-Infinity", "NaN", "1e400", "-1", "0", "null", "true", '"x"', "[]", "{}", "1e-300"]
        ),
        st.floats(allow_nan=True).map(repr),
        st.integers(min_value=-(2**70), max_value=2**70).map(str),
        st.text(max_size=4),
    ),
)
def test_mutated_option_sets(planner: str, key: str, value: str) -> None:
    """Every override either validates into finite, in-range options or is one OptionsError (exit 2)."""
    from celltool.errors import OptionsError
    from celltool.overrides import planner_options
    from celltool.plugins import get_plugin_manager

    cls = get_plugin_manager(entry_points=False).get_planner(planner)
    try:
        options = planner_options(cls, [f"{key}={value}"])
    except OptionsError as exc:
        assert exc.exit_code == ExitCode.USAGE and "\n" not in exc.message
        return
    dumped = json.dumps(options.model_dump(mode="json"), allow_nan=False)  # every float finite
    assert dumped


def test_show_counts_plan_errors_apart_from_no_solution(work: Path, run_cli: Any) -> None:
    """The file's rows: one 'no solution', one plan that raised ('error: ...'), one that passed."""
    res = run_cli(["show", "--json", f"{work}/elim.h5"])
    assert res.code == 0, res.err
    summary = json.loads(res.out)
    assert summary["errors"] == 1
    assert summary["errors_first"] == ["RuntimeError: boom"]
    text = run_cli(["show", f"{work}/elim.h5"])
    assert text.code == 0, text.err
    assert "errors      1 plan(s) raised (counted apart from 'no solution'): RuntimeError: boom" in text.out


@pytest.mark.parametrize("command", ["eliminate", "plan"])
def test_help_and_behaviour_agree_on_the_seed(command: str, run_cli: Any) -> None:
    """The help once said '--seed' defaults to 0 while '--scenario' without a seed is refused."""
    help_text = " ".join(run_cli([command, "--help"]).out.split())
    assert "needed with --scenario" in help_text
    refused = run_cli([command, "--scenario", "palletization:simple"])
    assert refused.code == 2 and "needs a seed (--seed)" in refused.err


def test_resume_on_an_unreachable_scheduler_leaves_the_file_as_it_was(
    tmp_path: Path, run_cli: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--resume cuts what came after the last commit; it does so only once the executor is up."""
    out = tmp_path / "e.h5"
    args = [*E[:-2], "--range", "0:1", "--criteria", "motors", "--out", str(out)]
    first = run_cli(args)
    assert first.code == 3, first.err  # the one composition has no motion: the file is still written
    before = out.read_bytes()
    monkeypatch.setenv("CELLTOOL_CONNECT_TIMEOUT", "2")
    res = run_cli([*args, "--resume", "--scheduler", "tcp://127.0.0.1:1"])
    assert res.code == 8, res.err
    assert len(res.err_lines) == 1
    assert res.err_lines[0].startswith(
        "celltool: error: cannot reach the Dask scheduler at tcp://127.0.0.1:1"
    )
    assert out.read_bytes() == before

"""``celltool scenario``: generate, show, render, population, and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from celltool.errors import ExitCode
from celltool.scenarios import load_population
from celltool.scene import Scene


def test_generate_is_byte_identical_for_a_seed(run_cli, tmp_path: Path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for p in (a, b):
        r = run_cli(
            ["scenario", "generate", "--kind", "complex", "--seed", "7", "--boxes", "3", "-o", str(p)]
        )
        assert r.code == 0, r.err
        assert f"wrote {p}" in r.err
    assert a.read_bytes() == b.read_bytes()
    scene = Scene.load(a)
    assert scene.kind == "complex" and scene.seed == 7 and len(scene.boxes) == 3
    assert any(o.kind == "obstacle" for o in scene.obstacles)
    r = run_cli(["scenario", "generate", "--kind", "complex", "--seed", "7", "--boxes", "3"])
    assert r.code == 0 and r.out == a.read_text(encoding="utf-8")  # without -o: the file on stdout
    r = run_cli(["scenario", "generate", "--kind", "complex", "--seed", "8", "--boxes", "3"])
    assert r.out != a.read_text(encoding="utf-8")


def test_show_a_file_and_a_generated_scene(run_cli, tmp_path: Path):
    p = tmp_path / "s.json"
    assert run_cli(["scenario", "generate", "--seed", "3", "--boxes", "2", "-o", str(p)]).code == 0
    r = run_cli(["scenario", "show", str(p)])
    assert r.code == 0
    assert "palletization-simple-3" in r.out and "pick 1" in r.out and "place 2" in r.out
    g = run_cli(["scenario", "show", "palletization:simple", "--seed", "3", "--boxes", "2"])
    assert g.code == 0 and g.out == r.out
    j = run_cli(["scenario", "show", str(p), "--json"])
    data = json.loads(j.out)
    assert data["key"] == Scene.load(p).key and data["problems"] == []
    assert Scene.from_dict(data["scene"]) == Scene.load(p)


def test_render_writes_a_picture(run_cli, tmp_path: Path):
    from PIL import Image

    out = tmp_path / "cell.png"
    r = run_cli(
        [
            "scenario",
            "render",
            "palletization:complex",
            "--seed",
            "4",
            "-o",
            str(out),
            "--width",
            "96",
            "--height",
            "72",
        ]
    )
    assert r.code == 0, r.err
    with Image.open(out) as im:
        img = np.asarray(im.convert("RGB"))
    assert img.shape == (72, 96, 3) and img.std() > 20
    with_robot = tmp_path / "robot.png"
    r = run_cli(
        [
            "scenario", "render", "palletization:complex", "--seed", "4", "-o", str(with_robot),
            "--width", "96", "--height", "72", "--composition", "base-ml-mla-l45-mma-r45-ms-msa-ms-vac",
            "--q", "0,-0.6,0.3,0,0,0",
        ]
    )  # fmt: skip
    assert r.code == 0, r.err
    with Image.open(with_robot) as im:
        assert not np.array_equal(np.asarray(im.convert("RGB")), img)


def test_population_half_simple_half_complex(run_cli, tmp_path: Path):
    p = tmp_path / "population.json"
    r = run_cli(["scenario", "population", "--environments", "4", "--seed", "5", "-o", str(p)])
    assert r.code == 0, r.err
    assert "4 scenes (2 simple, 2 complex)" in r.err
    data = json.loads(p.read_text(encoding="utf-8"))
    assert [e["kind"] for e in data["scenes"]] == ["simple", "simple", "complex", "complex"]
    scenes = load_population(p)
    assert [s.kind for s in scenes] == ["simple", "simple", "complex", "complex"]
    again = tmp_path / "again.json"
    assert (
        run_cli(["scenario", "population", "--environments", "4", "--seed", "5", "-o", str(again)]).code == 0
    )
    assert again.read_bytes() == p.read_bytes()
    # a scene of the population regenerates alone from its spec and seed
    e = data["scenes"][2]
    r = run_cli(["scenario", "generate", "--kind", "complex", "--seed", str(e["seed"])])
    assert Scene.from_dict(json.loads(r.out)).key == e["key"]


def _one_line_error(r, code: int, text: str) -> None:
    assert r.code == code, (r.code, r.err)
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("celltool: error: "), r.err
    assert text in lines[0], lines[0]
    assert "Traceback" not in r.err


def test_errors_are_one_line(run_cli, tmp_path: Path):
    _one_line_error(
        run_cli(["scenario", "show", "palletization:complex"]), ExitCode.USAGE, "needs a seed (--seed)"
    )
    _one_line_error(
        run_cli(["scenario", "show", "nope.json"]), ExitCode.INPUT, "scene file 'nope.json' does not exist"
    )
    _one_line_error(
        run_cli(["scenario", "show", "nope"]), ExitCode.INPUT, "neither a scene file nor SCENARIO:KIND"
    )
    _one_line_error(
        run_cli(["scenario", "generate", "--seed", "1", "--kind", "hard"]),
        ExitCode.USAGE,
        "bad option 'kind'",
    )
    _one_line_error(
        run_cli(["scenario", "generate", "--seed", "1", "--boxes", "9"]), ExitCode.USAGE, "'boxes'"
    )
    _one_line_error(
        run_cli(["scenario", "show", "other:simple", "--seed", "1"]),
        ExitCode.USAGE,
        "unknown scenario 'other'",
    )
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json", encoding="utf-8")
    _one_line_error(run_cli(["scenario", "show", str(bad)]), ExitCode.INPUT, "bad.json: not valid JSON")
    d = json.loads(run_cli(["scenario", "generate", "--seed", "2", "--boxes", "2"]).out)
    d["poses"][3]["frames"][0][0][0] = 3.0
    bad.write_text(json.dumps(d), encoding="utf-8")
    _one_line_error(
        run_cli(["scenario", "render", str(bad), "-o", str(tmp_path / "x.png")]),
        ExitCode.INPUT,
        "bad.json: poses[3].frames[0] is not a rigid transform",
    )
    _one_line_error(
        run_cli(
            [
                "scenario",
                "render",
                "palletization:simple",
                "--seed",
                "1",
                "-o",
                str(tmp_path / "x.png"),
                "--q",
                "a",
            ]
        ),
        ExitCode.USAGE,
        "--q must be joint angles",
    )

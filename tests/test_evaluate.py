"""The evaluation service: one plan anywhere, one seed rule, plugin failures named."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import pytest
from cli_fixtures import option_flags, population_file, study_flags

from celltool.evaluate import EvalJob, Outcome, RobotSpec, evaluate, plan_seed
from celltool.robot import DEFAULT_COMPOSITION_5AXIS

IK = {"n_seeds": 16}
STAGE1 = {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 10, "stop_at_first_feasible": True}
STAGE2 = {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 20, "sigma_init": 0.5}
SPLINE = {"ik": IK, "max_nodes": 2, "stage1": STAGE1, "stage2": STAGE2}
VP = {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 30}
NEAR = {"ik": IK, "vpsto": VP, "max_nodes": 2}


@pytest.fixture(scope="module")
def scene():
    from celltool.scenarios import resolve_scene

    return resolve_scene("palletization:simple", seed=3, boxes=1)


def _job(scene, **over) -> EvalJob:
    fields = {
        "robot": RobotSpec(composition=DEFAULT_COMPOSITION_5AXIS),
        "scene": scene.to_dict(),
        "planner": "spline",
        "options": SPLINE,
        "seed": 7,
    }
    fields.update(over)
    return EvalJob(**fields)


def test_an_evaluation_reports_cost_bound_times_and_its_seed(scene) -> None:
    first = evaluate(_job(scene, keep_trajectory=True, tag={"i": 3}))
    assert isinstance(first, Outcome) and first.ok
    assert first.cost == pytest.approx(sum(first.segments), rel=1e-12)
    assert len(first.segments) == scene.n_segments
    # no motion beats the exact minimum time through its own IK graph
    assert 0 < first.lower_bound <= first.cost + 1e-9
    assert first.seed == 7 and first.tag == {"i": 3} and first.planner == "spline"
    assert first.wall_s > 0 and first.cpu_s > 0
    assert first.record is not None and first.record.seed == 7
    assert first.record.t is not None and first.record.t[-1] == pytest.approx(first.cost, abs=1e-9)
    # the same job gives the same numbers; another seed another plan
    again = evaluate(_job(scene, lower_bound=False))
    assert (again.cost, again.segments) == (first.cost, first.segments)
    assert math.isnan(again.lower_bound) and again.record is None
    assert json.loads(json.dumps(first.as_dict()))["seed"] == 7


def test_plan_seeds_depend_on_the_user_seed_and_the_content_only() -> None:
    a = plan_seed(11, "scene", "base-x", "spline", 0)
    assert a == plan_seed(11, "scene", "base-x", "spline", 0)
    assert 0 <= a < 2**63 - 1
    assert (
        len({a, plan_seed(12, "scene", "base-x", "spline", 0), plan_seed(11, "scene", "base-x", "spline", 1)})
        == 3
    )


def test_a_study_plan_is_reproduced_exactly_by_celltool_plan_with_its_recorded_seed(
    run_cli, scene, tmp_path: Path
) -> None:
    population = population_file(tmp_path)
    res = run_cli(
        [
            "--quiet",
            "metrics",
            "--population",
            str(population),
            "--seed",
            "11",
            "--compositions",
            DEFAULT_COMPOSITION_5AXIS,
            "--variants",
            "spline",
            *study_flags({"near-optimal": NEAR, "spline": SPLINE}),
            "--json",
        ]
    )
    assert res.code == 0, res.err
    study = json.loads(res.out)
    plan = next(p for p in study["plans"] if p["planner"] == "spline")
    assert plan["status"] == "ok"
    from celltool.scenarios import load_population

    scene_file = tmp_path / "scene.json"
    load_population(population)[0].save(scene_file)
    alone = run_cli(
        [
            "--no-cache",
            "plan",
            "--scene",
            str(scene_file),
            "--composition",
            DEFAULT_COMPOSITION_5AXIS,
            "--planner",
            "spline",
            "--seed",
            str(plan["plan_seed"]),
            *option_flags(SPLINE),
            "--json",
        ]
    )
    assert alone.code == 0, alone.err
    again = json.loads(alone.out)
    assert again["cost"] == plan["cost"] and again["segments"] == plan["segments"]
    assert again["lower_bound"] == plan["lower_bound"]


RAISING = """
    from celltool import Options, hookimpl

    class RaiserOptions(Options):
        pass

    class Raiser:
        name = "raiser"
        version = "1"
        Options = RaiserOptions

        def plan(self, problem, options, *, context):
            raise ZeroDivisionError("the plugin's own bug")

    @hookimpl
    def celltool_register_planners(register):
        register(Raiser)
"""


@pytest.fixture
def raising_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An installed distribution 'celltool-raiser' whose planner raises inside plan()."""
    site = tmp_path / "site"
    info = site / "celltool_raiser-0.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: celltool-raiser\nVersion: 0.3\n")
    (info / "entry_points.txt").write_text("[celltool]\nraiser = raiser_plugin\n")
    (site / "raiser_plugin.py").write_text(textwrap.dedent(RAISING))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.delenv("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD")
    return site


def test_a_planner_plugin_that_raises_is_named_with_its_distribution(run_cli, raising_plugin) -> None:
    res = run_cli(
        ["plan", "--scenario", "palletization:simple", "--seed", "3", "--boxes", "1", "-p", "raiser"]
    )
    assert res.code == 5, res.err
    lines = [line for line in res.err_lines if line.strip()]
    assert len(lines) == 1, res.err
    assert "'raiser'" in lines[0] and "celltool-raiser 0.3" in lines[0] and "ZeroDivisionError" in lines[0]
    assert "Traceback" not in res.err


def test_inside_a_run_a_raising_planner_is_an_error_outcome(raising_plugin, scene) -> None:
    outcome = evaluate(_job(scene, planner="raiser", options={}))
    assert outcome.status == "error" and math.isinf(outcome.cost)
    assert "celltool-raiser 0.3" in outcome.message and "the plugin's own bug" in outcome.message

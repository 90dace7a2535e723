"""Planner trade-off metrics: the estimators on hand-made numbers, a tiny study, the executor, the CLI.

The study uses two simple scenes with one box each, the 5-axis default composition, the near-optimal
reference and the spline variant at reduced settings (as in tests/test_planners.py), with 2 repeats.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from cli_fixtures import population_file, study_flags

from celltool.errors import UsageError
from celltool.metrics import (
    consistency,
    optimality,
    physical_gap,
    robustness,
    time_gain,
)
from celltool.parallel import LocalExecutor
from celltool.robot import DEFAULT_COMPOSITION_5AXIS
from celltool.study import Sample, run_study

INF = math.inf

IK = {"n_seeds": 16}
VP = {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 30}
STAGE1 = {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 10, "stop_at_first_feasible": True}
STAGE2 = {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 20, "sigma_init": 0.5}
OPTIONS = {
    "near-optimal": {"ik": IK, "vpsto": VP, "max_nodes": 2},
    "spline": {"ik": IK, "max_nodes": 2, "stage1": STAGE1, "stage2": STAGE2},
}
SEED = 11


# ------------------------------------------------------------------------------------ estimators


def test_optimality_keeps_negative_terms_and_ignores_infinite_pairs() -> None:
    m = optimality([2.0, 4.0, INF, 5.0], [3.0, 3.0, 2.0, INF])
    # (3 - 2) / 2 = 0.5 and (3 - 4) / 4 = -0.25: the variant beating the reference counts negatively
    assert m.value == pytest.approx((0.5 - 0.25) / 2, abs=1e-12)
    assert (m.n, m.n_total) == (2, 4)
    assert optimality([1.0, 2.0], [0.5, 1.0]).value == pytest.approx(-0.5, abs=1e-12)
    none = optimality([INF], [1.0])
    assert math.isnan(none.value) and none.n == 0


def test_robustness_counts_only_samples_the_reference_solved() -> None:
    m = robustness([2.0, 4.0, INF, 5.0], [3.0, 3.0, 2.0, INF])
    assert m.value == pytest.approx(2 / 3, abs=1e-12)
    assert (m.n, m.n_total) == (2, 3)
    assert robustness([1.0, 1.0], [INF, INF]).value == 0.0
    unsolved = robustness([INF, INF], [1.0, 1.0])
    assert math.isnan(unsolved.value) and unsolved.n_total == 0


def test_time_gain_is_the_mean_relative_saving_over_all_samples() -> None:
    m = time_gain([10.0, 4.0], [1.0, 5.0])
    assert m.value == pytest.approx((0.9 - 0.25) / 2, abs=1e-12)
    assert (m.n, m.n_total) == (2, 2)
    with pytest.raises(UsageError, match="finite"):
        time_gain([1.0, INF], [1.0, 1.0])


def test_consistency_uses_ddof_one_and_skips_samples_with_fewer_than_two_finite_runs() -> None:
    runs = [np.array([1.0, 2.0, 3.0]), np.array([2.0, INF, 2.5]), np.array([INF, 3.0]), np.array([4.0])]
    c = consistency(runs)
    # sample 0: mean 2, var (ddof 1) 1; sample 1: finite [2, 2.5], mean 2.25, var 0.125
    assert c.value == pytest.approx((1.0 / 2.0 + 0.125 / 2.25) / 2, abs=1e-12)
    assert c.std_over_mean == pytest.approx((1.0 / 2.0 + math.sqrt(0.125) / 2.25) / 2, abs=1e-12)
    assert (c.n_samples, c.n_skipped, c.n_runs, c.n_failed) == (2, 2, 9, 2)
    # ddof = 0 would give var 2/3 for sample 0: make sure that is not what is computed
    assert consistency([[1.0, 2.0, 3.0]]).value == pytest.approx(0.5, abs=1e-12)
    empty = consistency([[INF, INF], [1.0]])
    assert math.isnan(empty.value) and empty.n_samples == 0 and empty.n_skipped == 2


def test_physical_gap_uses_samples_with_a_finite_cost_and_bound() -> None:
    m = physical_gap([2.0, INF, 3.0, 1.5], [1.0, 1.0, math.nan, 1.0])
    assert m.value == pytest.approx((1.0 + 0.5) / 2, abs=1e-12)
    assert (m.n, m.n_total) == (2, 4)


@pytest.mark.parametrize(
    ("ref", "var", "match"),
    [
        ([1.0, math.nan], [1.0, 1.0], "nan"),
        ([1.0, -2.0], [1.0, 1.0], "positive"),
        ([1.0, 2.0], [1.0], "2 samples"),
    ],
)
def test_bad_cost_arrays_are_usage_errors(ref, var, match) -> None:
    with pytest.raises(UsageError, match=match):
        optimality(ref, var)


# ------------------------------------------------------------------------------------ executor


def test_local_executor_returns_results_in_job_order() -> None:
    jobs = [float(x) for x in range(11)]
    seen: list[int] = []
    with LocalExecutor(2, chunksize=3) as ex:
        out = ex.map(math.sqrt, jobs, on_result=lambda i, _: seen.append(i))
        assert out == [math.sqrt(x) for x in jobs]
        assert sorted(seen) == list(range(11))
        with pytest.raises(ValueError):
            ex.map(math.sqrt, [1.0, -1.0, 4.0])
    assert LocalExecutor(1).map(math.sqrt, jobs) == out


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_local_executor_rejects_bad_worker_counts(workers) -> None:
    with pytest.raises(UsageError, match="workers"):
        LocalExecutor(workers)


# ------------------------------------------------------------------------------------ study


@pytest.fixture(scope="module")
def samples():
    from celltool.scenarios import resolve_scene

    return [
        Sample(
            resolve_scene("palletization:simple", seed=s, boxes=1), DEFAULT_COMPOSITION_5AXIS, name=f"s{s}"
        )
        for s in (3, 4)
    ]


@pytest.fixture(scope="module")
def study(samples):
    return run_study(samples, "near-optimal", ["spline"], planner_options=OPTIONS, seed=SEED, repeats=2)


def test_study_counts_and_metrics_match_the_estimators(study) -> None:
    assert len(study.outcomes) == 2 * (1 + 2)
    report = study.reports["spline"]
    g_ref, g_var = study.costs("near-optimal"), study.costs("spline")
    assert report.optimality == optimality(g_ref, g_var)
    assert report.robustness == robustness(g_ref, g_var)
    assert 0.0 <= report.robustness.value <= 1.0
    assert report.robustness.n_total == int(np.isfinite(g_ref).sum())
    assert report.optimality.n_total == 2 and report.time_gain.n == 2
    assert report.consistency is not None
    assert report.consistency.n_runs == 4
    assert report.consistency.n_samples + report.consistency.n_skipped == 2
    runs = [np.array([study.costs("spline", 0)[i], study.costs("spline", 1)[i]]) for i in range(2)]
    assert report.consistency == consistency(runs)
    # the repeats are different seeds: not the same motion twice
    assert not np.array_equal(study.costs("spline", 0), study.costs("spline", 1))
    # no motion beats the exact minimum-time bound of its own IK graph
    for o in study.outcomes:
        if math.isfinite(o.cost):
            assert o.lower_bound <= o.cost + 1e-9
    d = study.as_dict()
    assert d["reports"]["spline"]["robustness"]["value"] == report.robustness.value
    assert [p["planner"] for p in d["plans"]] == [o.planner for o in study.outcomes]


def test_study_numbers_do_not_depend_on_the_worker_count(samples, study) -> None:
    with LocalExecutor(2) as ex:
        again = run_study(
            samples, "near-optimal", ["spline"], planner_options=OPTIONS, seed=SEED, repeats=2, executor=ex
        )
    for a, b in zip(study.outcomes, again.outcomes, strict=True):
        assert (a.sample, a.planner, a.repeat, a.plan_seed) == (b.sample, b.planner, b.repeat, b.plan_seed)
        assert a.cost == b.cost and a.segments == b.segments
        assert a.lower_bound == b.lower_bound
    assert again.reports["spline"].optimality == study.reports["spline"].optimality


def test_a_plan_run_alone_reproduces_its_study_result(samples, study) -> None:
    from celltool.plugins import get_plugin_manager
    from celltool.study import resolve_options, run_plan_job, study_jobs

    options = resolve_options(["near-optimal", "spline"], OPTIONS, get_plugin_manager())
    jobs = study_jobs(samples, "near-optimal", ["spline"], options, seed=SEED, repeats=2)
    last = jobs[-1]  # sample 1, spline, repeat 1: run first and alone instead of last
    alone = run_plan_job(last)
    ref = next(
        o for o in study.outcomes if (o.sample, o.planner, o.repeat) == (last.sample, "spline", last.repeat)
    )
    assert (alone.cost, alone.segments, alone.plan_seed) == (ref.cost, ref.segments, ref.plan_seed)
    other_seed = run_plan_job(dataclasses.replace(last, seed=SEED + 1))
    assert other_seed.plan_seed != ref.plan_seed


def test_study_rejects_bad_settings(samples) -> None:
    with pytest.raises(UsageError, match="repeats"):
        run_study(samples, "near-optimal", ["spline"], repeats=1)
    with pytest.raises(UsageError, match="reference"):
        run_study(samples, "near-optimal", ["near-optimal"])
    with pytest.raises(UsageError, match="unknown planner"):
        run_study(samples, "near-optimal", ["no-such-planner"])
    with pytest.raises(UsageError, match="not in the study"):
        run_study(samples, "near-optimal", ["spline"], planner_options={"astar": {}})
    with pytest.raises(UsageError, match="at least one sample"):
        run_study([], "near-optimal", ["spline"])


# ------------------------------------------------------------------------------------ CLI


def test_cli_metrics_json_and_result_file(run_cli, tmp_path) -> None:
    from celltool.results import read_results

    population = population_file(tmp_path)
    out = tmp_path / "study.h5"
    res = run_cli(
        [
            "--quiet",
            "metrics",
            "--population",
            str(population),
            "--seed",
            str(SEED),
            "--compositions",
            DEFAULT_COMPOSITION_5AXIS,
            "--variants",
            "spline",
            *study_flags(OPTIONS),
            "--out",
            str(out),
            "--json",
        ]
    )
    assert res.code == 0, res.err
    data = json.loads(res.out)
    assert data["reference"] == "near-optimal" and data["variants"] == ["spline"]
    report = data["reports"]["spline"]
    assert report["consistency"] is None
    assert report["robustness"]["n_total"] == data["reference_summary"]["n_solved"]
    assert report["time_gain"]["n"] == 1 and report["optimality"]["n_total"] == 1
    assert len(data["plans"]) == 2 and len(data["samples"]) == 1
    stored = read_results(out)
    assert len(stored.plans) == 2
    costs = sorted(p.cost for p in stored.plans)
    assert costs == pytest.approx(sorted(p["cost"] for p in data["plans"]), rel=1e-12)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--environments", "1", "--seed", "1", "-o", "foo.x=1"], "not in the study"),
        (["--environments", "1", "--seed", "1", "-o", "spline.bogus=1"], "unknown option 'bogus'"),
        (["--environments", "1", "--seed", "1", "--repeats", "1"], "repeats"),
        (["--environments", "1"], "seed"),
        ([], "--population"),
        (["--environments", "1", "--seed", "1", "--compositions", "base-nope"], "nope"),
        (["--environments", "1", "--seed", "1", "--workers", "0"], "workers"),
    ],
)
def test_cli_metrics_bad_input_is_one_line(run_cli, args, match) -> None:
    res = run_cli(["metrics", *args])
    assert res.code == 2
    lines = [line for line in res.err_lines if line.strip()]
    assert len(lines) == 1 and match in lines[0], res.err

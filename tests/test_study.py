"""Studies beyond the estimators: named variants, errors counted apart, bootstrap intervals, resume.

The planners here are the cheap ones of tests/study_planners.py (``toy``: segment times drawn from the
plan seed; ``broken``: always raises), loaded with ``CELLTOOL_LOAD_PLUGINS``: what is tested is the study
machinery, not a planner. A toy study of 2 samples takes well under a second in-process; the resume tests
run celltool in subprocesses (an injected exit after commit k, and one real kill -9).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from celltool.metrics import bootstrap_intervals, optimality, robustness, time_gain
from celltool.robot import DEFAULT_COMPOSITION_5AXIS

TESTS = Path(__file__).resolve().parent
PLUGIN = "study_planners"
#: 2 samples (2 one-box scenes x the 5-axis composition); 2 x (1 + 2 x 2) = 10 plans
STUDY = [
    "metrics",
    "--environments",
    "2",
    "--seed",
    "1",
    "--boxes",
    "1",
    "--compositions",
    DEFAULT_COMPOSITION_5AXIS,
    "--reference",
    "toy@noise=0",
    "--variants",
    "toy,toy@scale=1.2@noise=0.3",
    "--repeats",
    "2",
]
N_JOBS = 10


@pytest.fixture
def toy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The toy planners for in-process runs (tests/ is on sys.path)."""
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", PLUGIN)


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CELLTOOL_")}
    env.update(
        PYTHONPATH=os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")]),
        CELLTOOL_LOAD_PLUGINS=PLUGIN,
        CELLTOOL_DISABLE_PLUGIN_AUTOLOAD="1",
        CELLTOOL_CACHE_DIR=str(tmp_path / "cache"),
        **extra,
    )
    return env


#: ``celltool`` in a fresh interpreter
CELLTOOL = [sys.executable, "-c", "import sys; from celltool.cli.main import main; sys.exit(main())"]


def _celltool(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([*CELLTOOL, "--quiet", *args], env=env, capture_output=True, text=True, timeout=300)


def _numbers(data: dict) -> dict:
    """A study's JSON without what depends on the machine's load (CPU and wall times, T) or the file name."""
    data = json.loads(json.dumps(data))
    data.pop("out", None)
    for plan in data["plans"]:
        plan.pop("wall_time_s")
        plan.pop("cpu_time_s")
    for summary in [data["reference_summary"], *(r["summary"] for r in data["reports"].values())]:
        summary.pop("mean_wall_time_s")
    for report in data["reports"].values():
        report.pop("time_gain")
    return data


def _stored(path: Path) -> dict[tuple[int, str, int], tuple]:
    """Every plan of a study file by (sample, variant, repeat): all but its CPU and wall times."""
    from celltool.results import read_results

    out = {}
    for rec in read_results(path).plans:
        study = dict(rec.stats["study"])
        study.pop("cpu_time_s")
        key = (study["sample"], study["variant"], study["repeat"])
        assert key not in out, f"{key} stored twice"
        out[key] = (
            rec.planner,
            rec.status,
            rec.cost,
            tuple(rec.segments),
            rec.seed,
            rec.message,
            json.dumps(study),
        )
    return out


# ------------------------------------------------------------------------------------ intervals


def _synthetic(n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    g_ref = rng.uniform(2.0, 4.0, n)
    g_var = g_ref * (1.0 + rng.normal(0.1, 0.05, n))
    g_var[rng.uniform(size=n) < 0.1] = math.inf
    t_ref = rng.uniform(5.0, 10.0, n)
    t_var = t_ref * rng.uniform(0.05, 0.3, n)
    runs = [c * (1.0 + rng.normal(0.0, 0.05, 3)) for c in g_ref]
    return g_ref, g_var, t_ref, t_var, runs


def test_bootstrap_intervals_are_seeded_contain_the_estimate_and_shrink_with_more_samples() -> None:
    from celltool.hashing import derive_rng
    from celltool.metrics import consistency

    widths = {}
    for n in (20, 320):
        g_ref, g_var, t_ref, t_var, runs = _synthetic(n, 7)
        ci = bootstrap_intervals(g_ref, g_var, t_ref, t_var, runs, rng=derive_rng(3, "bootstrap"))
        again = bootstrap_intervals(g_ref, g_var, t_ref, t_var, runs, rng=derive_rng(3, "bootstrap"))
        other = bootstrap_intervals(g_ref, g_var, t_ref, t_var, runs, rng=derive_rng(4, "bootstrap"))
        assert ci == again and ci != other
        point = {
            "O": optimality(g_ref, g_var).value,
            "T": time_gain(t_ref, t_var).value,
            "R": robustness(g_ref, g_var).value,
            "C": consistency(runs).value,
        }
        for key, value in point.items():
            assert ci[key].low < value < ci[key].high, (n, key, ci[key], value)
            assert ci[key].level == 0.95 and ci[key].n_resamples == 2000
        widths[n] = {k: ci[k].high - ci[k].low for k in point}
    for key in ("O", "T", "R", "C"):
        # 16 times the samples: about a quarter of the width (1/sqrt(16))
        assert widths[320][key] < 0.45 * widths[20][key], (key, widths)


def test_bootstrap_leaves_out_the_samples_it_is_told_to() -> None:
    from celltool.hashing import derive_rng

    g_ref, g_var, t_ref, t_var, _ = _synthetic(30, 8)
    use = np.ones(30, dtype=bool)
    use[:10] = False
    t_ref[:10] = -1.0  # never read
    masked = bootstrap_intervals(g_ref, g_var, t_ref, t_var, use=use, rng=derive_rng(0, "b"))
    assert masked["O"].low < optimality(g_ref[use], g_var[use]).value < masked["O"].high
    assert masked["T"].low < time_gain(t_ref[use], t_var[use]).value < masked["T"].high
    none = bootstrap_intervals([math.inf], [1.0], [1.0], [1.0], rng=derive_rng(0, "b"))
    assert math.isnan(none["O"].low) and math.isnan(none["R"].high)


# ------------------------------------------------------------------------------------ variants


def test_variant_options_are_the_planners_then_the_studys_then_the_variants(make_pm) -> None:
    import study_planners

    from celltool.study import parse_variant, resolve_options

    pm = make_pm((PLUGIN, study_planners))
    v = parse_variant(" toy @ scale=3 @noise=0.5")
    assert (v.name, v.planner, v.overrides) == ("toy@scale=3@noise=0.5", "toy", ("scale=3", "noise=0.5"))
    opts = resolve_options(["toy", v, "toy@fail=0.25"], {"toy": {"scale": 2.0, "sleep": 0.01}}, pm)
    assert (opts["toy"].scale, opts["toy"].sleep, opts["toy"].noise) == (2.0, 0.01, 0.1)
    assert (opts[v.name].scale, opts[v.name].noise, opts[v.name].sleep) == (3.0, 0.5, 0.01)
    assert (opts["toy@fail=0.25"].fail, opts["toy@fail=0.25"].scale) == (0.25, 2.0)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--variants", "spline@nope=1"], "unknown option 'nope' for variant 'spline@nope=1'"),
        (["--variants", "nosuch@x=1"], "nosuch"),
        (["--variants", "spline@"], "option '' must be KEY=VALUE"),
        (["--variants", "@x=1"], "PLANNER[@KEY=VALUE]"),
        (["--variants", "spline@max_nodes=0"], "max_nodes"),
        (["--reference", "near-optimal@vpsto.bogus=2"], "unknown option 'vpsto.bogus'"),
        (["--variants", "spline,spline"], "given twice"),
        (["--reference", "toy", "--variants", "toy@scale=1"], "the same planner and options as 'toy'"),
        (["--reference", "toy", "--variants", "toy@scale=2,toy@scale=2.0"], "the same planner and options"),
    ],
)
def test_bad_variants_are_one_line_and_exit_2_before_any_work(run_cli, toy, tmp_path, args, match) -> None:
    out = tmp_path / "s.h5"
    res = run_cli(["metrics", "--environments", "1", "--seed", "1", *args, "--out", str(out)])
    assert res.code == 2, res.err
    lines = [line for line in res.err_lines if line.strip()]
    assert len(lines) == 1 and match in lines[0], res.err
    assert not out.exists()


def test_named_variants_round_trip_through_metrics_and_report(run_cli, toy, tmp_path) -> None:
    from celltool.report import build_report

    out = tmp_path / "s.h5"
    res = run_cli([*STUDY, "-o", "toy.scale=2", "--out", str(out), "--json"])
    assert res.code == 0, res.err
    data = json.loads(res.out)
    names = ["toy", "toy@scale=1.2@noise=0.3"]
    assert data["reference"] == "toy@noise=0" and data["variants"] == names
    assert data["planners"] == {"toy@noise=0": "toy", "toy": "toy", "toy@scale=1.2@noise=0.3": "toy"}
    assert [p["variant"] for p in data["plans"]] == ["toy@noise=0", "toy", "toy", names[1], names[1]] * 2
    assert {p["planner"] for p in data["plans"]} == {"toy"}
    ref = {p["sample"]: p["cost"] for p in data["plans"] if p["variant"] == "toy@noise=0"}
    scaled = {p["sample"]: p["cost"] for p in data["plans"] if p["variant"] == names[1] and p["repeat"] == 0}
    # the study's -o toy.scale=2 for every toy variant, the variant's own scale=1.2 over it
    assert ref == {0: 2.0, 1: 2.0}
    assert all(1.2 <= c <= 1.2 * 1.3 for c in scaled.values())
    rep = data["reports"][names[1]]
    o = np.mean([(scaled[s] - ref[s]) / ref[s] for s in (0, 1)])
    assert rep["optimality"]["value"] == pytest.approx(o, abs=1e-12)
    assert rep["optimality"]["interval"]["low"] <= o <= rep["optimality"]["interval"]["high"]
    assert rep["errors"] == 0 and rep["planner"] == "toy"
    stored = _stored(out)
    assert len(stored) == N_JOBS and {k[1] for k in stored} == {"toy@noise=0", *names}
    # the report: the same names, the same metrics and the same seeded intervals
    assert run_cli(["report", str(out), "-o", str(tmp_path / "s.html")]).code == 0
    report = build_report(out)
    fig = report.figure("study-metrics").data
    assert fig["variants"] == names
    for name in names:
        for key, metric in (("O", "optimality"), ("R", "robustness"), ("C", "consistency")):
            assert fig["values"][key][name] == pytest.approx(
                data["reports"][name][metric]["value"], abs=1e-12
            )
            ci = data["reports"][name][metric]["interval"]
            assert fig["intervals"][key][name] == pytest.approx((ci["low"], ci["high"]), abs=1e-12)
    table = next(t for t in report.tables if t.id == "study-table1")
    assert table.header[1:] == names


# ------------------------------------------------------------------------------------ errors


def test_a_planner_that_raises_is_counted_apart_and_exits_9(run_cli, toy, tmp_path) -> None:
    from celltool.errors import ExitCode
    from celltool.report import build_report

    out = tmp_path / "s.h5"
    args = [*STUDY[:-4], "--variants", "toy,broken,toy@raise_rate=0.5", "--repeats", "2"]
    res = run_cli([*args, "--out", str(out), "--json"])
    assert res.code == ExitCode.PLAN_ERROR == 9
    last = res.err_lines[-1]
    assert "plans raised (broken 4" in last and "daemonic processes are not allowed" in last
    data = json.loads(res.out)  # every result is still printed and written
    broken = data["reports"]["broken"]
    assert broken["errors"] == 4 and broken["summary"]["runs"] == 4
    assert broken["errors_first"] == [
        "planner 'broken' of plugin 'study_planners' (module study_planners) raised RuntimeError: "
        "daemonic processes are not allowed to have children"
    ]
    # no sample is left to judge it on: R is undefined, not 0
    assert broken["robustness"]["value"] is None and broken["robustness"]["n_total"] == 0
    assert data["reports"]["toy"]["errors"] == 0 and data["reports"]["toy"]["robustness"]["value"] == 1.0
    flaky = data["reports"]["toy@raise_rate=0.5"]
    raised = [p for p in data["plans"] if p["variant"] == "toy@raise_rate=0.5" and p["status"] == "error"]
    assert 0 < flaky["errors"] == len(raised) < 4
    run0 = [p for p in data["plans"] if p["variant"] == "toy@raise_rate=0.5" and p["repeat"] == 0]
    assert flaky["robustness"]["n_total"] == sum(p["status"] != "error" for p in run0)
    assert data["errors"] == 4 + len(raised)
    assert sum(1 for k in _stored(out) if k[1] == "broken") == 4  # errors are stored as plans too
    report = build_report(out)
    assert report.figure("study-scatter").data["failed"]["broken"].size == 0  # raised, not "no motion"
    table = next(t for t in report.tables if t.id == "study-table1")
    row = next(r for r in table.rows if r[0].startswith("errors"))
    assert row[1:] == ["0/4", "4/4", f"{len(raised)}/4"]
    text = run_cli(args).out  # the table
    assert "errors" in text and "4/4" in text and "4 raised" in text


# ------------------------------------------------------------------------------------ resume


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> tuple[Path, dict]:
    d = tmp_path_factory.mktemp("whole")
    res = _celltool([*STUDY, "--out", str(d / "whole.h5"), "--json"], _env(d))
    assert res.returncode == 0, res.stderr
    return d / "whole.h5", _numbers(json.loads(res.stdout))


@pytest.mark.parametrize("k", [1, 4, 9])
def test_a_study_stopped_after_commit_k_and_resumed_equals_an_uninterrupted_one(
    run_cli, toy, tmp_path, uninterrupted, k
) -> None:
    whole, numbers = uninterrupted
    out = tmp_path / "s.h5"
    stopped = _celltool([*STUDY, "--out", str(out)], _env(tmp_path, CELLTOOL_TEST_EXIT_AFTER_COMMITS=str(k)))
    assert stopped.returncode == 86, stopped.stderr
    assert len(_stored(out)) == k
    if k == 1:
        refused = run_cli([*STUDY, "--out", str(out)])
        assert refused.code == 2 and "continue it with --resume" in refused.err
    resumed = run_cli([*STUDY, "--out", str(out), "--resume", "--json"])
    assert resumed.code == 0, resumed.err
    assert f"{len(numbers['plans'])} plans, {k} already in {out}" in resumed.err
    assert _numbers(json.loads(resumed.out)) == numbers
    assert _stored(out) == _stored(whole)


def test_a_study_killed_with_sigkill_resumes_to_the_same_numbers(
    run_cli, toy, tmp_path, uninterrupted
) -> None:
    from celltool.results import read_results

    whole, numbers = uninterrupted
    out = tmp_path / "s.h5"
    # the same study with plans that last 0.3 s each (sleep changes no number: the seeds do not
    # depend on the options, only on the variant names)
    slow = [*STUDY, "-o", "toy.sleep=0.3"]
    proc = subprocess.Popen(
        [*CELLTOOL, "--quiet", *slow, "--out", str(out)],
        env=_env(tmp_path),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        n = 0
        while n < 3 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
            try:
                n = len(read_results(out).plans)
            except Exception:  # the writer is in the middle of a record: look again
                n = 0
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert 3 <= len(read_results(out).plans) < N_JOBS
    resumed = run_cli([*slow, "--out", str(out), "--resume", "--json"])
    assert resumed.code == 0, resumed.err
    assert _numbers(json.loads(resumed.out)) == numbers
    assert _stored(out) == _stored(whole)


def test_resume_of_a_finished_study_changes_nothing_and_another_study_is_refused(
    run_cli, toy, tmp_path, uninterrupted
) -> None:
    import hashlib
    import shutil

    whole, numbers = uninterrupted
    out = tmp_path / "s.h5"
    shutil.copy(whole, out)
    digest = hashlib.sha256(out.read_bytes()).hexdigest()
    res = run_cli([*STUDY, "--out", str(out), "--resume", "--json"])
    assert res.code == 0, res.err
    assert _numbers(json.loads(res.out)) == numbers
    assert hashlib.sha256(out.read_bytes()).hexdigest() == digest
    others = [
        (["--seed", "2"], "seed"),
        (["--variants", "toy"], "variants"),
        (["--repeats", "3"], "repeats"),
        (["-o", "toy.scale=2"], "options"),
        (["--environments", "3"], "environments"),
    ]
    for change, what in others:
        args = list(STUDY)
        for i in range(0, len(change), 2):
            if change[i] in args:
                args[args.index(change[i]) + 1] = change[i + 1]
            else:
                args += change[i : i + 2]
        res = run_cli([*args, "--out", str(out), "--resume"])
        lines = [line for line in res.err_lines if line.strip()]
        assert res.code == 2 and len(lines) == 1 and "holds another study" in lines[0] and what in lines[0], (
            res.err
        )
    assert hashlib.sha256(out.read_bytes()).hexdigest() == digest
    res = run_cli([*STUDY, "--out", str(tmp_path / "none.h5"), "--resume"])
    assert res.code == 2 and "does not exist" in res.err
    res = run_cli([*STUDY, "--out", str(out), "--resume", "--force"])
    assert res.code == 2 and "either --resume or --force" in res.err


def test_a_concurrent_resume_is_refused_with_the_lock_message(run_cli, toy, tmp_path, uninterrupted) -> None:
    import shutil

    from celltool.results import ResultWriter

    whole, _ = uninterrupted
    out = tmp_path / "s.h5"
    shutil.copy(whole, out)
    first = ResultWriter(out, command="celltool metrics", request={})
    first.reopen()  # another run is writing the file
    try:
        res = run_cli([*STUDY, "--out", str(out), "--resume"])
    finally:
        first.close()
    lines = [line for line in res.err_lines if line.strip()]
    assert res.code == 7 and len(lines) == 1 and "being written by another celltool run" in lines[0], res.err
    assert run_cli([*STUDY, "--out", str(out), "--resume"]).code == 0  # once it has finished


def test_reopen_drops_a_plan_cut_off_while_written_and_keeps_the_rest(tmp_path) -> None:
    import h5py

    from celltool.results import PlanRecord, ResultWriter, read_results

    path = tmp_path / "r.h5"
    with ResultWriter(path, command="a", request={}) as w:
        for cost in (1.0, 2.0):
            w.add_plan(PlanRecord(planner="p", planner_version="1", cost=cost, segments=np.array([cost])))
    with h5py.File(path, "a") as f:  # what a kill inside add_plan leaves: a group without "complete"
        f["plans"].create_group("0002").attrs["cost"] = 9.0
    assert read_results(path).incomplete == ["0002"]
    again = ResultWriter(path, command="a", request={})
    assert again.reopen() == ["0002"]
    again.add_plan(PlanRecord(planner="p", planner_version="1", cost=3.0, segments=np.array([3.0])))
    again.close()
    rf = read_results(path)
    assert [r.cost for r in rf.plans] == [1.0, 2.0, 3.0] and rf.incomplete == []


def test_a_planner_raising_on_every_dask_worker_is_counted_as_errors_not_as_no_motion(
    run_cli, toy, tmp_path, monkeypatch
) -> None:
    """Issue 21: ompl10 raised on every Dask worker and the study said R = 0.000 with exit 0."""
    pytest.importorskip("distributed")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    args = [*STUDY[:-4], "--variants", "toy,broken", "--repeats", "0", "--json"]
    local = run_cli(args)
    dask = run_cli([*args, "--dask-local", "2"])
    assert local.code == dask.code == 9, dask.err
    a, b = json.loads(local.out), json.loads(dask.out)
    assert b["reports"]["broken"]["errors"] == 2 and b["reports"]["broken"]["robustness"]["value"] is None
    assert "daemonic" in dask.err_lines[-1]
    assert _numbers(a)["plans"] == _numbers(b)["plans"]
    assert a["reports"]["toy"]["optimality"] == b["reports"]["toy"]["optimality"]


# ------------------------------------------------------------------------------------ consistency scope

#: 4 samples (4 one-box scenes x the 5-axis composition), C over a seeded 2 of them, only for ``toy``
SCOPED = [
    *STUDY[:2],
    "4",
    *STUDY[3:-1],
    "3",
    "--consistency-samples",
    "2",
    "--consistency-variants",
    "toy",
]


def test_a_consistency_scope_repeats_only_its_samples_and_variants(run_cli, toy, tmp_path) -> None:
    from celltool.metrics import consistency
    from celltool.report import build_report
    from celltool.study import consistency_scope

    out = tmp_path / "s.h5"
    res = run_cli([*SCOPED, "--out", str(out), "--json"])
    assert res.code == 0, res.err
    data = json.loads(res.out)
    subset = data["consistency_scope"]["samples"]
    assert data["consistency_scope"]["variants"] == ["toy"]
    assert len(subset) == 2 and subset == sorted(set(subset)) and all(0 <= i < 4 for i in subset)
    assert tuple(subset) == consistency_scope(4, ["toy"], n_consistency=2, seed=1).samples
    assert consistency_scope(4, ["toy"], n_consistency="1:3").samples == (1, 2)
    assert consistency_scope(4, ["toy"], n_consistency="0:4").is_full  # every sample: the full scope
    runs = {(p["sample"], p["variant"]): [] for p in data["plans"]}
    for p in data["plans"]:
        runs[(p["sample"], p["variant"])].append(p)
    for (sample, variant), plans in runs.items():
        want = 3 if variant == "toy" and sample in subset else 1
        assert sorted(p["repeat"] for p in plans) == list(range(want)), (sample, variant)
    assert len(data["plans"]) == 4 * 3 + 2 * 2  # every pair once, 2 more runs of toy on 2 samples
    # C of toy over the subset's 3 runs each; the other variant has none; O, T, R over all 4 samples
    toy_c = data["reports"]["toy"]["consistency"]
    expect = consistency([[p["cost"] for p in runs[(i, "toy")]] for i in subset])
    assert toy_c["value"] == pytest.approx(expect.value, rel=1e-12) and toy_c["n_samples"] == 2
    other = data["reports"]["toy@scale=1.2@noise=0.3"]
    assert other["consistency"] is None and other["optimality"]["n"] == 4
    # the plans of a full-scope study are a superset: the same seeds give the same costs
    full = run_cli([*SCOPED[:-4], "--json"])
    full_costs = {(p["sample"], p["variant"], p["repeat"]): p["cost"] for p in json.loads(full.out)["plans"]}
    assert all(full_costs[(p["sample"], p["variant"], p["repeat"])] == p["cost"] for p in data["plans"])
    # the report recomputes the same C from the file
    fig = build_report(out).figure("study-metrics").data
    assert fig["values"]["C"]["toy"] == pytest.approx(toy_c["value"], abs=1e-12)
    # resume of the finished file changes nothing; another scope is another study
    assert run_cli([*SCOPED, "--out", str(out), "--resume"]).code == 0
    other_scope = run_cli([*SCOPED[:-1], "toy@scale=1.2@noise=0.3", "--out", str(out), "--resume"])
    assert other_scope.code == 2 and "consistency_scope" in other_scope.err


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--consistency-samples", "5"], "between 1 and the 4 samples"),
        (["--consistency-samples", "0"], "between 1 and the 4 samples"),
        (["--consistency-samples", "x"], "between 1 and the 4 samples"),
        (["--consistency-samples", "3:5"], "A:B must be a range within the 4 samples"),
        (["--consistency-samples", "2:2"], "A:B must be a range within the 4 samples"),
        (["--consistency-variants", "spline"], "--consistency-variants: spline not among the variants"),
        (["--consistency-variants", "toy,toy"], "names a variant twice"),
    ],
)
def test_a_bad_consistency_scope_is_one_line_and_exit_2(run_cli, toy, tmp_path, args, match) -> None:
    out = tmp_path / "s.h5"
    res = run_cli([*SCOPED[:-4], *args, "--out", str(out)])
    assert res.code == 2, res.err
    lines = [line for line in res.err_lines if line.strip()]
    assert len(lines) == 1 and match in lines[0], res.err
    assert not out.exists()
    no_repeats = run_cli([*SCOPED[:-6], "--consistency-samples", "2"])
    assert no_repeats.code == 2 and "need --repeats" in no_repeats.err

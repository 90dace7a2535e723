"""The plugin framework: built-ins, entry points, blocking, hook validation, duplicates, broken plugins."""

from __future__ import annotations

import json
import math
import textwrap
import types
import warnings
from pathlib import Path

import numpy as np
import pytest

import celltool
from celltool import Options, hookimpl
from celltool.errors import ExitCode, PluginError, UnknownComponentError
from celltool.plugins import DEFAULT_PLUGINS, PluginLoadWarning, get_plugin_manager


def planner_class(name: str, version: str = "1.0") -> type:
    class _Opts(Options):
        pass

    def plan(self, problem, options, *, context):  # pragma: no cover - never planned here
        raise AssertionError

    return type(f"Planner_{name}", (), {"name": name, "version": version, "Options": _Opts, "plan": plan})


class PluginObject(types.SimpleNamespace):
    """A plugin object with the given hook functions (hashable, as pluggy needs its plugins)."""

    __hash__ = object.__hash__


def planner_plugin(*names: str) -> PluginObject:
    """A plugin object registering one planner per name."""

    @hookimpl
    def celltool_register_planners(register):
        for name in names:
            register(planner_class(name))

    return PluginObject(celltool_register_planners=celltool_register_planners)


def write_distribution(
    site: Path, dist: str, version: str, entry_points: dict[str, str], modules: dict[str, str]
):
    """An installed-looking distribution in ``site`` (a dist-info folder with entry points, and modules)."""
    info = site / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = ["[celltool]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for module, source in modules.items():
        (site / f"{module}.py").write_text(textwrap.dedent(source))


GOOD_PLUGIN = """
    from celltool import Options, hookimpl

    class GoodOptions(Options):
        pass

    class GoodPlanner:
        name = "{name}"
        version = "2.1"
        Options = GoodOptions

        def plan(self, problem, options, *, context):
            raise NotImplementedError("registration test only")

    @hookimpl
    def celltool_register_planners(register):
        register(GoodPlanner)
"""


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    """A site directory with a distribution 'celltool-fake' holding a good and a broken entry point."""
    site = tmp_path / "site"
    write_distribution(
        site,
        "celltool-fake",
        "1.4",
        {"fake_good": "fake_good_plugin", "fake_broken": "fake_broken_plugin"},
        {
            "fake_good_plugin": GOOD_PLUGIN.format(name="fake-planner"),
            "fake_broken_plugin": "raise RuntimeError('this plugin is broken on purpose')\n",
        },
    )
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.delenv("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD")
    return site


def test_default_plugins_are_the_agreed_modules():
    assert DEFAULT_PLUGINS == (
        "celltool_plugins.planner_near_optimal",
        "celltool_plugins.planner_astar",
        "celltool_plugins.planner_spline",
        "celltool_plugins.planner_ompl10",
        "celltool_plugins.scenario_palletization",
        "celltool_plugins.optimizer_elimination",
        "celltool_plugins.optimizer_evolution",
        "celltool_plugins.optimizer_tpe",
        "celltool_plugins.criteria_builtin",
        "celltool_plugins.reporter_rich",
    )


def test_builtins_register_with_builtin_origin():
    pm = get_plugin_manager(entry_points=False, load=[], disable=[])
    assert pm.get_plugin("reporter_rich") is not None
    for info in pm.plugin_infos():
        assert info.origin == "builtin"
        assert info.module == f"celltool_plugins.{info.name}"
    for component in pm.components():
        assert component.origin == "builtin"
        assert pm.get_component(component.kind, component.name) is component.cls


def test_failing_builtin_is_reported_and_the_rest_keeps_working(tmp_path, monkeypatch):
    (tmp_path / "needs_missing_dep.py").write_text("import a_dependency_that_is_not_installed\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.warns(
        PluginLoadWarning, match=r"'needs_missing_dep' \(builtin\) failed to load.*ModuleNotFound"
    ):
        pm = get_plugin_manager(entry_points=False, load=[], disable=[], builtins=("needs_missing_dep",))
    assert [f.name for f in pm.failures] == ["needs_missing_dep"]
    # a listed built-in that does not exist at all is a failure too, never skipped quietly
    with pytest.warns(PluginLoadWarning, match=r"'no_such_plugin' \(builtin\) failed to load"):
        pm = get_plugin_manager(entry_points=False, load=[], disable=[], builtins=("no_such_plugin",))
    assert [f.name for f in pm.failures] == ["no_such_plugin"]


def test_misspelled_hook_fails_loudly(make_pm):
    @hookimpl
    def celltool_register_planer(register):  # missing "n"
        pass

    with pytest.raises(
        PluginError, match=r"plugin 'typo'.*unknown hook 'celltool_register_planer'.*did you mean"
    ):
        make_pm(("typo", PluginObject(celltool_register_planer=celltool_register_planer)))


def test_unmarked_misspelled_hook_is_caught_too(make_pm):
    plugin = types.ModuleType("unmarked_plugin")
    exec("def celltool_session_stat(session):\n    pass\n", plugin.__dict__)
    with pytest.raises(PluginError, match="unknown hook 'celltool_session_stat'.*'celltool_session_start'"):
        make_pm(("unmarked", plugin))


def test_hook_with_unknown_argument_is_rejected(make_pm):
    @hookimpl
    def celltool_register_planners(register, extra):
        pass

    with pytest.raises(PluginError, match="plugin 'badargs'"):
        make_pm(("badargs", PluginObject(celltool_register_planners=celltool_register_planners)))


def test_duplicate_component_names_name_both_origins(make_pm):
    pm = make_pm(("first_plugin", planner_plugin("dup", "solo")), ("second_plugin", planner_plugin("dup")))
    with pytest.raises(PluginError) as info:
        pm.get_planner("solo")
    message = str(info.value)
    assert "duplicate planner name 'dup'" in message
    assert "first_plugin" in message and "second_plugin" in message


def test_duplicate_plugin_name_is_an_error(make_pm):
    with pytest.raises(PluginError, match="plugin name 'same'.*already used by plugin 'same'"):
        make_pm(("same", planner_plugin("a")), ("same", planner_plugin("b")))


def test_invalid_component_is_rejected(make_pm):
    bad = type("Bad", (), {"name": "Bad Name", "version": "1", "Options": Options, "plan": lambda self: None})

    @hookimpl
    def celltool_register_planners(register):
        register(bad)

    pm = make_pm(("badcomp", PluginObject(celltool_register_planners=celltool_register_planners)))
    with pytest.raises(PluginError, match="plugin 'badcomp'.*invalid planner.*kebab-case"):
        pm.components()


def test_unknown_component_lists_known_names(make_pm):
    pm = make_pm(("p", planner_plugin("beta", "alpha")))
    with pytest.raises(UnknownComponentError, match=r"unknown planner 'gamma' \(known: alpha, beta\)"):
        pm.get_planner("gamma")
    with pytest.raises(UnknownComponentError, match=r"unknown scenario 'x' \(known: none\)"):
        pm.get_scenario("x")
    assert [(c.kind, c.name, c.version, c.plugin) for c in pm.components()] == [
        ("planner", "alpha", "1.0", "p"),
        ("planner", "beta", "1.0", "p"),
    ]


def test_registries_follow_later_registration(make_pm):
    pm = make_pm(("p", planner_plugin("alpha")))
    assert [c.name for c in pm.components("planner")] == ["alpha"]
    pm.add_plugin(planner_plugin("beta"), "q")
    assert [c.name for c in pm.components("planner")] == ["alpha", "beta"]


def test_disable_blocks_builtins_by_short_or_full_name(monkeypatch):
    monkeypatch.setenv("CELLTOOL_DISABLE_PLUGINS", " reporter_rich , celltool_plugins.scenario_palletization")
    pm = get_plugin_manager(entry_points=False, load=[])
    assert pm.get_plugin("reporter_rich") is None and pm.is_blocked("reporter_rich")
    assert pm.get_plugin("scenario_palletization") is None
    assert all(c.plugin not in ("reporter_rich", "scenario_palletization") for c in pm.components())


def test_entry_point_plugins_load_with_distribution_origin_and_broken_one_is_reported(third_party):
    with pytest.warns(PluginLoadWarning, match=r"plugin 'fake_broken' \(celltool-fake 1.4\) failed to load"):
        pm = get_plugin_manager(load=[], disable=[], builtins=())
    info = pm.component_info("planner", "fake-planner")
    assert (info.version, info.origin, info.plugin) == ("2.1", "celltool-fake 1.4", "fake_good")
    assert pm.plugin_info("fake_good").distribution == "celltool-fake"
    assert [(f.name, f.origin) for f in pm.failures] == [("fake_broken", "celltool-fake 1.4")]
    assert "this plugin is broken on purpose" in pm.failures[0].message


def test_disabled_entry_point_is_never_imported(third_party):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pm = get_plugin_manager(load=[], disable=["fake_broken"], builtins=())
    assert pm.failures == []
    assert pm.get_planner("fake-planner").version == "2.1"


def test_autoload_switch_and_argument(third_party, monkeypatch):
    assert get_plugin_manager(entry_points=False, load=[], disable=[]).get_plugin("fake_good") is None
    monkeypatch.setenv("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert get_plugin_manager(load=[], disable=[]).get_plugin("fake_good") is None


def test_cli_lists_third_party_and_reports_broken_plugin(third_party, run_cli):
    result = run_cli(["plugins", "--json"])
    assert result.code == 0, result.err
    rows = json.loads(result.out)
    assert {
        "kind": "planner",
        "name": "fake-planner",
        "version": "2.1",
        "origin": "celltool-fake 1.4",
    }.items() <= next(r for r in rows if r["name"] == "fake-planner").items()
    assert "fake_broken" in result.err and "Traceback" not in result.err
    # other commands keep working
    assert run_cli(["cache", "info", "--json"]).code == 0


def test_cli_duplicate_names_exit_with_plugin_code(tmp_path, monkeypatch, run_cli):
    (tmp_path / "dup_a.py").write_text(textwrap.dedent(GOOD_PLUGIN.format(name="twin")))
    (tmp_path / "dup_b.py").write_text(textwrap.dedent(GOOD_PLUGIN.format(name="twin")))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "dup_a,dup_b")
    result = run_cli(["plugins"])
    assert result.code == ExitCode.PLUGIN
    lines = result.err_lines
    assert len(lines) == 1
    assert "duplicate planner name 'twin'" in lines[0] and "dup_a" in lines[0] and "dup_b" in lines[0]
    assert run_cli(["cache", "info"]).code == 0  # registries are only built when needed


def test_load_plugins_variable_and_plugin_commands(tmp_path, monkeypatch, run_cli):
    (tmp_path / "hello_plugin.py").write_text(
        textwrap.dedent(
            """
            import typer
            from celltool import hookimpl

            @hookimpl
            def celltool_register_commands(app):
                @app.command("hello")
                def hello(name: str = "cell") -> None:
                    '''Say hello.'''
                    typer.echo(f"hello {name}")
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "hello_plugin, not_a_module_anywhere")
    result = run_cli(["hello", "--name", "robot"])
    assert (result.code, result.out) == (0, "hello robot\n")
    assert "plugin 'not_a_module_anywhere' (module not_a_module_anywhere) failed to load" in result.err


def test_event_hooks_reach_plugins_in_order(make_pm, monkeypatch):
    from celltool.cli import common

    events: list[tuple[str, dict]] = []
    recorder = PluginObject(
        celltool_session_start=hookimpl(lambda session: events.append(("start", session))),
        celltool_job_start=hookimpl(lambda job: events.append(("job_start", job))),
        celltool_job_finish=hookimpl(lambda job: events.append(("job_finish", job))),
        celltool_session_finish=hookimpl(lambda summary: events.append(("finish", summary))),
    )
    pm = make_pm(("recorder", recorder))
    monkeypatch.setattr(common, "get_pm", lambda state=None: pm)
    state = common.AppState(quiet=True)
    with common.session(state, "plan", total=2) as run:
        for i, (status, cost) in enumerate([("ok", 1.5), ("no solution", float("inf"))]):
            run.job_start(f"job{i}", i)
            run.job_finish(f"job{i}", i, status=status, cost=cost, wall_time_s=0.25, cache_hits=3)
    kinds = [k for k, _ in events]
    assert kinds == ["start", "job_start", "job_finish", "job_start", "job_finish", "finish"]
    assert events[0][1] == {"command": "plan", "total": 2, "progress": False, "quiet": True}
    assert events[2][1] == {
        "name": "job0",
        "index": 0,
        "status": "ok",
        "cost": 1.5,
        "wall_time_s": 0.25,
        "cache_hits": 3,
    }
    summary = events[-1][1]
    assert (summary["jobs"], summary["ok"], summary["interrupted"], summary["error"]) == (2, 1, False, None)

    events.clear()
    with pytest.raises(KeyboardInterrupt), common.session(state, "plan") as run:
        raise KeyboardInterrupt
    assert events[-1][0] == "finish" and events[-1][1]["interrupted"] is True


def test_rich_reporter_plain_lines_when_asked_and_silent_otherwise(capsys):
    from celltool_plugins import reporter_rich

    def run_session(progress: bool) -> str:
        reporter_rich.celltool_session_start(
            {"command": "metrics", "total": 2, "progress": progress, "quiet": False}
        )
        reporter_rich.celltool_job_start({"name": "a", "index": 0})
        reporter_rich.celltool_job_finish(
            {"name": "a", "index": 0, "status": "ok", "cost": 2.5, "wall_time_s": 0.5}
        )
        reporter_rich.celltool_job_finish(
            {"name": "b", "index": 1, "status": "no solution", "cost": float("inf"), "wall_time_s": 0.1}
        )
        reporter_rich.celltool_session_finish({"command": "metrics", "jobs": 2, "ok": 1, "wall_time_s": 0.6})
        captured = capsys.readouterr()
        assert captured.out == ""
        return captured.err

    err = run_session(progress=True)  # stderr is captured, so not a terminal: plain lines
    assert err.splitlines() == [
        "[1/2] a: ok, 2.500 s in 0.50 s",
        "[2/2] b: no solution, no motion in 0.10 s",
        "metrics: 2 jobs, 1 ok, in 0.60 s",
    ]
    assert run_session(progress=False) == ""


def test_show_progress_rules(monkeypatch):
    from celltool.cli.common import AppState

    assert AppState(progress=True).show_progress
    assert not AppState(progress=True, quiet=True).show_progress
    assert not AppState().show_progress  # stderr is captured by pytest: not a terminal
    monkeypatch.setenv("CELLTOOL_PROGRESS", "1")
    assert AppState().show_progress


def test_facade_exports_hookimpl_for_plugins():
    assert celltool.hookimpl.project_name == "celltool"


# --- the example third-party plugin package (tests/example_plugin), used in-process -----------------


@pytest.fixture
def example_plugin(monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent / "example_plugin"))
    import celltool_example_plugin

    return celltool_example_plugin


class _Robot:
    nq = 2
    v_max = np.array([1.0, 2.0])
    a_max = np.array([4.0, 1.0])
    q_lower = np.array([-np.inf, -3.0])
    q_upper = np.array([np.inf, 3.0])


class _Context:
    def __init__(self, sets):
        self.sets = sets

    def ik(self, i):
        return self.sets[i]


def _line_time(dq, v, a):
    """Rest-to-rest minimum time along the straight line s in [0, 1], written out independently."""
    V = min(vj / abs(d) for vj, d in zip(v, dq, strict=True) if d != 0)
    A = min(aj / abs(d) for aj, d in zip(a, dq, strict=True) if d != 0)
    return 1.0 / V + V / A if V * V / A <= 1.0 else 2.0 * math.sqrt(1.0 / A)


def test_example_straight_line_planner(example_plugin, make_pm):
    pm = make_pm(("example_straight_line", example_plugin))
    planner_cls = pm.get_planner("straight-line")
    sets = [
        np.array([[0.1, 0.0]]),
        np.array([[3.0, 2.5], [0.2 + 2 * np.pi - 0.05, 1.0]]),  # 2nd is nearer once joint 0 is unwrapped
        np.array([[-2.9, -1.0]]),
    ]
    scene = types.SimpleNamespace(n_poses=3)
    problem = types.SimpleNamespace(robot=_Robot(), scene=scene)
    result = planner_cls().plan(problem, planner_cls.Options(), context=_Context(sets))
    assert result.ok
    expected_q = np.array([[0.1, 0.0], [0.15, 1.0], [-2.9, -1.0]])
    expected_q[2, 0] = 0.15 + np.angle(np.exp(1j * (-2.9 - 0.15)))  # nearest turn of an endless joint
    np.testing.assert_allclose(result.waypoints, expected_q, atol=1e-12)
    times = [_line_time(expected_q[k + 1] - expected_q[k], _Robot.v_max, _Robot.a_max) for k in range(2)]
    np.testing.assert_allclose(result.segments, times, rtol=1e-12)
    assert result.cost == pytest.approx(sum(times), rel=1e-12)
    assert result.stats["lower_bound_s"] <= result.cost + 1e-12

    traj = result.trajectory
    t = np.linspace(0.0, traj.duration, 4001)
    q, qd, qdd = traj.sample(t)
    np.testing.assert_allclose(q[[0, -1]], expected_q[[0, -1]], atol=1e-9)
    np.testing.assert_allclose(traj.sample(np.array([times[0]]))[0][0], expected_q[1], atol=1e-9)
    assert np.all(np.abs(qd) <= _Robot.v_max * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= _Robot.a_max * (1 + 1e-9))
    # velocities integrate to the positions (the profile is consistent)
    np.testing.assert_allclose(np.diff(q, axis=0), (qd[1:] + qd[:-1]) / 2 * np.diff(t)[:, None], atol=2e-6)
    np.testing.assert_allclose(np.abs(qd[[0, -1]]), 0.0, atol=1e-9)

    empty = _Context([sets[0], np.zeros((0, 2)), sets[2]])
    failed = planner_cls().plan(problem, planner_cls.Options(), context=empty)
    assert not failed.ok and math.isinf(failed.cost) and "task pose 1" in failed.message


def test_rich_reporter_draws_a_progress_bar_on_a_terminal(capsys, monkeypatch):
    from celltool_plugins import reporter_rich

    monkeypatch.setenv("TTY_COMPATIBLE", "1")  # rich treats the captured stderr as a terminal
    monkeypatch.setenv("TERM", "xterm")
    reporter_rich.celltool_session_start({"command": "metrics", "total": 3, "progress": True, "quiet": False})
    for i in range(3):
        reporter_rich.celltool_job_start({"name": f"job{i}", "index": i})
        reporter_rich.celltool_job_finish(
            {"name": f"job{i}", "index": i, "status": "ok", "cost": 1.0, "wall_time_s": 0.1}
        )
    reporter_rich.celltool_session_finish({"command": "metrics", "jobs": 3, "ok": 3, "wall_time_s": 0.3})
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "3/3" in captured.err and "job2: ok, 1.000 s" in captured.err
    assert captured.err.rstrip().endswith("metrics: 3 jobs, 3 ok, in 0.30 s")
    assert "[1/3]" not in captured.err  # no plain per-job lines on a terminal

"""The layering of celltool's packages, read from the source: no import cycles, and who may import whom.

Imports are read with ``ast`` from every module of ``celltool/`` (function-level imports included:
a lazy import is still a dependency); imports under ``if TYPE_CHECKING:`` are type annotations only
and do not count. The rules are those of docs/ARCHITECTURE.md ("Layers").
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import typing
from pathlib import Path

import pytest

import celltool

ROOT = Path(celltool.__file__).resolve().parent
PLUGINS = ROOT.parent / "plugins"


def _module_name(path: Path, root: Path, package: str) -> tuple[str, bool]:
    parts = list(path.relative_to(root).with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join([package, *parts]), is_pkg


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(path: Path, name: str, is_pkg: bool) -> set[str]:
    """Every module ``path`` imports (absolute names; ``from a import b`` gives ``a`` and ``a.b``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for inner in node.body:
                skip.update(id(n) for n in ast.walk(inner))
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            out.add(module)
            out.update(f"{module}.{alias.name}" for alias in node.names)
    return out


def _graph(root: Path, package: str) -> dict[str, set[str]]:
    modules = {}
    for path in sorted(root.rglob("*.py")):
        name, is_pkg = _module_name(path, root, package)
        modules[name] = (path, is_pkg)
    return {name: _imports(path, name, is_pkg) for name, (path, is_pkg) in modules.items()}


GRAPH = _graph(ROOT, "celltool")
PLUGIN_GRAPH = _graph(PLUGINS, "celltool_plugins")


def _internal(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    return {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _importers(graph: dict[str, set[str]], prefix: str) -> set[str]:
    """Modules of ``graph`` that import ``prefix`` or one of its submodules."""
    return {m for m, deps in graph.items() if any(d == prefix or d.startswith(prefix + ".") for d in deps)}


def test_the_import_reader_sees_lazy_imports_and_skips_type_checking_ones(tmp_path: Path) -> None:
    source = tmp_path / "pkg" / "mod.py"
    source.parent.mkdir()
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from pkg import hidden\n"
        "def f():\n    from pkg.lazy import thing\n    from . import sibling\n"
    )
    found = _imports(source, "pkg.mod", False)
    assert {"pkg.lazy", "pkg.lazy.thing", "pkg.sibling"} <= found
    assert "pkg.hidden" not in found
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_inside_celltool() -> None:
    assert _cycles(_internal(GRAPH)) == []


#: The layers of docs/ARCHITECTURE.md: a module may import modules of its own layer or below.
LAYERS: dict[str, int] = {
    "celltool": 0,
    "celltool.errors": 0,
    "celltool.hashing": 0,
    "celltool.fileio": 0,
    "celltool.components": 0,
    "celltool.geometry": 0,
    "celltool.api": 1,
    "celltool.hookspecs": 1,
    "celltool.scene": 1,
    "celltool.robot": 1,
    "celltool.cache": 1,
    "celltool.results": 1,
    "celltool.motion": 2,
    "celltool.plugins": 3,
    "celltool.overrides": 3,
    "celltool.planning": 4,
    "celltool.scenarios": 5,
    "celltool.evaluate": 5,
    "celltool.parallel": 5,
    "celltool.study": 5,
    "celltool.metrics": 5,
    "celltool.render": 5,
    "celltool.optimize": 5,
    "celltool.elimination": 5,
    "celltool.cli": 6,
    "celltool.report": 6,
}


def _layer(module: str) -> int:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in LAYERS and (n > 1 or len(parts) == 1):
            return LAYERS[prefix]
    raise KeyError(f"{module} has no layer in LAYERS (add it, and to docs/ARCHITECTURE.md)")


def test_every_module_imports_only_its_layer_or_below() -> None:
    internal = _internal(GRAPH)
    upward = sorted((m, d) for m, deps in internal.items() for d in deps if _layer(d) > _layer(m))
    assert upward == []


def test_the_motion_core_imports_no_upper_layer() -> None:
    motion = {m: deps for m, deps in GRAPH.items() if m.startswith("celltool.motion")}
    upper = (
        "celltool.planning",
        "celltool.cli",
        "celltool.plugins",
        "celltool.scenarios",
        "celltool.evaluate",
        "celltool.study",
        "celltool.parallel",
        "celltool_plugins",
    )
    for prefix in upper:
        assert not _importers(motion, prefix), f"the motion core imports {prefix}"


def test_the_planning_layer_imports_no_command_nor_service_layer() -> None:
    planning = {m: deps for m, deps in GRAPH.items() if m.startswith("celltool.planning")}
    for prefix in (
        "celltool.cli",
        "celltool.scenarios",
        "celltool.evaluate",
        "celltool.study",
        "celltool_plugins",
    ):
        assert not _importers(planning, prefix), f"celltool.planning imports {prefix}"


def test_scenes_are_data() -> None:
    for module in ("celltool.scene", "celltool.geometry"):
        deps = GRAPH[module]
        for prefix in ("celltool.plugins", "celltool.api", "celltool.scenarios", "celltool.cli"):
            assert not any(d == prefix or d.startswith(prefix + ".") for d in deps), (module, prefix)


def test_only_the_command_line_imports_typer_and_only_it_and_the_reporter_import_rich() -> None:
    both = {**GRAPH, **PLUGIN_GRAPH}
    assert {m for m in _importers(both, "typer") if not m.startswith("celltool.cli")} == set()
    rich = {m for m in _importers(both, "rich") if not m.startswith("celltool.cli")}
    assert rich == {"celltool_plugins.reporter_rich"}
    assert not _importers(both, "typer._click") and not _importers(both, "click")


def test_every_registration_hook_comes_from_the_one_table_of_component_kinds() -> None:
    from celltool import api, hookspecs
    from celltool.components import KINDS, check_component

    registration = {
        n for n in vars(hookspecs) if n.startswith("celltool_register_") and n != "celltool_register_commands"
    }
    assert registration == {kind.hook for kind in KINDS.values()}
    for kind in KINDS.values():
        spec = getattr(hookspecs, kind.hook)
        assert spec.celltool_spec is not None and "register" in spec.__doc__
        protocol = getattr(api, kind.protocol)
        assert callable(getattr(protocol, kind.method))
    with pytest.raises(ValueError, match="unknown component kind"):
        check_component("criterion-x", object)


def test_a_planner_with_the_old_rng_argument_is_rejected_at_registration() -> None:
    from celltool import Options as BaseOptions
    from celltool.components import check_component

    class Old:
        name = "old"
        version = "1"
        Options = type("OldOptions", (BaseOptions,), {})

        def plan(self, problem, options, *, rng, context):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(
        TypeError, match=r"plan\(\) requires rng; the host passes the keyword arguments context"
    ):
        check_component("planner", Old)

    class Blind:
        name = "blind"
        version = "1"
        Options = type("BlindOptions", (BaseOptions,), {})

        def plan(self, problem, options):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(TypeError, match=r"does not accept context"):
        check_component("planner", Blind)


# --------------------------------------------------------------------------------------------------------------
# typed contract


def _contains_any(tp: object) -> bool:
    if tp is typing.Any:
        return True
    return any(_contains_any(arg) for arg in typing.get_args(tp))


def _hints(func: object) -> dict[str, object]:
    """The evaluated annotations, with the names the contract imports under TYPE_CHECKING."""
    import numpy as np

    from celltool import EdgeEvaluation, PlanContext, Trajectory
    from celltool.robot.model import RobotModel
    from celltool.scene import Scene

    names: dict[str, object] = {
        "np": np,
        "PlanContext": PlanContext,
        "EdgeEvaluation": EdgeEvaluation,
        "Trajectory": Trajectory,
        "RobotModel": RobotModel,
        "Scene": Scene,
    }
    try:  # the optimizer contract's types, once they exist
        import celltool.optimize as optimize

        names.update(vars(optimize))
    except ImportError:
        pass
    try:
        import celltool.evaluate as evaluate
        import celltool.parallel as parallel
        from celltool.robot.space import DesignSpace

        names.update({"EvalJob": evaluate.EvalJob, "Outcome": evaluate.Outcome, "DesignSpace": DesignSpace})
        names.update({"Executor": parallel.Executor})
    except ImportError:  # pragma: no cover
        pass
    return typing.get_type_hints(func, localns=names)


def test_planner_plan_is_typed_without_any() -> None:
    from celltool import MotionProblem, MotionResult, Options, PlanContext
    from celltool.api import Planner

    hints = _hints(Planner.plan)
    assert set(hints) == {"problem", "options", "context", "return"}
    assert hints["problem"] is MotionProblem and hints["options"] is Options
    assert hints["context"] is PlanContext and hints["return"] is MotionResult
    assert not any(_contains_any(tp) for tp in hints.values())


def test_optimizer_optimize_is_typed_without_any() -> None:
    from celltool.api import Optimizer

    hints = _hints(Optimizer.optimize)
    assert not any(_contains_any(tp) for tp in hints.values()), hints


def test_the_public_names_a_plugin_author_needs_are_exported() -> None:
    from celltool.motion.trajectory import Trajectory
    from celltool.planning.context import EdgeEvaluation, PlanContext

    assert celltool.PlanContext is PlanContext and celltool.EdgeEvaluation is EdgeEvaluation
    assert celltool.Trajectory is Trajectory
    for name in celltool.__all__:
        assert getattr(celltool, name) is not None
    with pytest.raises(AttributeError):
        celltool.NoSuchName  # noqa: B018


# --------------------------------------------------------------------------------------------------------------
# fast start: what the light commands import

HEAVY = ("pinocchio", "coal", "mujoco", "ompl", "toppra", "cma", "scipy")

RUNNER = """
import contextlib, io, json, sys
args = json.loads(sys.argv[1])
if args is None:
    import celltool
    code = 0
else:
    from celltool.cli.main import main
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
print(json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""


def _imported_by(args: list[str] | None) -> tuple[int, set[str]]:
    env = dict(os.environ)
    env.pop("CELLTOOL_LOAD_PLUGINS", None)
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER, json.dumps(args)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=120,
    )
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    return int(report["code"]), set(report["modules"])


def _top(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_import_celltool_imports_only_pluggy() -> None:
    code, modules = _imported_by(None)
    top = _top(modules)
    assert code == 0
    assert not top & {"rich", "pydantic", "numpy", "typer", *HEAVY}
    assert "pluggy" in top


def test_help_imports_neither_numpy_nor_pydantic_nor_the_planners() -> None:
    code, modules = _imported_by(["--help"])
    assert code == 0
    assert not _top(modules) & {"numpy", "pydantic", "rich", *HEAVY}
    assert not {
        m
        for m in modules
        if m.startswith(("celltool.motion", "celltool.planning", "celltool_plugins.planner"))
    }


def test_a_plan_without_a_result_file_imports_neither_h5py_nor_pycmas_optional_modules() -> None:
    # The paper preset: VP-STO only. The default preset also times direct paths with TOPP-RA, which
    # celltool imports without matplotlib too (celltool.motion.retime.import_toppra).
    quick = [
        "-opreset=paper",
        "-oik.n_seeds=16",
        "-omax_nodes=3",
        "-ostage1.n_eval=30",
        "-ostage1.pop_size=12",
    ]
    quick += ["-ostage1.max_iter=15", "-ostage2.n_eval=30", "-ostage2.pop_size=12", "-ostage2.max_iter=20"]
    scene = ["--scenario", "palletization:simple", "--seed", "3", "--boxes", "1"]
    code, modules = _imported_by(["--no-cache", "plan", *scene, "--planner", "spline", *quick, "--json"])
    assert code == 0
    assert "cma" in modules and "celltool.motion.vpsto" in modules  # it planned with VP-STO
    assert not _top(modules) & {"h5py", "matplotlib"}
    assert "scipy.stats" not in modules and "celltool.results" not in modules


def test_the_lazy_builtins_table_lists_exactly_the_hooks_of_those_modules() -> None:
    import importlib
    import inspect

    from celltool.plugins import DEFAULT_PLUGINS, LAZY_BUILTINS

    assert set(LAZY_BUILTINS) <= set(DEFAULT_PLUGINS)
    for module, hooks in LAZY_BUILTINS.items():
        mod = importlib.import_module(module)
        found = {n for n, f in vars(mod).items() if n.startswith("celltool_") and inspect.isfunction(f)}
        assert found == set(hooks), module


def test_a_lazy_builtin_that_fails_to_import_is_skipped_with_a_warning(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from celltool import plugins

    monkeypatch.setitem(
        plugins.LAZY_BUILTINS, "celltool_plugins.no_such_planner", ("celltool_register_planners",)
    )
    pm = plugins.get_plugin_manager(
        entry_points=False,
        load=[],
        disable=[],
        builtins=("celltool_plugins.no_such_planner", "celltool_plugins.planner_spline"),
    )
    assert pm.failures == []  # nothing is imported before a planner is needed
    with pytest.warns(plugins.PluginLoadWarning, match="no_such_planner"):
        assert pm.get_planner("spline").name == "spline"
    assert [f.name for f in pm.failures] == ["no_such_planner"]
    assert [c.name for c in pm.components("planner")] == ["spline"]


@pytest.mark.parametrize("args", [["--help"], ["plugins"], ["modules", "list"]], ids=" ".join)
def test_light_commands_import_no_heavy_library(args: list[str]) -> None:
    code, modules = _imported_by(args)
    assert code == 0
    top = _top(modules)
    assert not top & set(HEAVY), sorted(top & set(HEAVY))
    assert "rich" not in top  # the help is plain text; only progress displays and tables use rich
    if args == ["plugins"]:  # listing the planners registers them: their modules are imported
        assert "celltool_plugins.planner_spline" in modules


def test_a_usage_error_raised_inside_a_plugin_is_a_plugin_error(make_pm) -> None:
    import types

    from celltool import hookimpl
    from celltool.errors import ExitCode, PluginError, UsageError

    @hookimpl
    def celltool_register_planners(register):
        raise UsageError("a check inside the plugin failed")

    plugin = types.ModuleType("sloppy_plugin")
    plugin.celltool_register_planners = celltool_register_planners  # type: ignore[attr-defined]
    pm = make_pm(("sloppy", plugin))
    with pytest.raises(
        PluginError, match="plugin 'sloppy'.*celltool_register_planners: a check inside"
    ) as info:
        pm.get_planner("spline")
    assert info.value.exit_code == ExitCode.PLUGIN

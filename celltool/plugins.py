"""The plugin manager: built-in and third-party plugins, and the component registries.

Plugins are loaded in this order:

1. the built-ins listed in :data:`DEFAULT_PLUGINS` (origin ``"builtin"``);
2. third-party plugins from the entry point group ``celltool`` of installed distributions
   (origin ``"<distribution> <version>"``), unless entry points are switched off;
3. extra plugin modules named in ``CELLTOOL_LOAD_PLUGINS`` or the ``load`` argument
   (origin ``"module <dotted.name>"``).

Plugin names (what ``CELLTOOL_DISABLE_PLUGINS`` and ``celltool plugins`` speak of):

- a built-in plugin is named by the last part of its module path, e.g. ``planner_spline`` for
  ``celltool_plugins.planner_spline`` (the full module path is accepted as well when disabling);
- a third-party plugin is named by its entry point name, the left-hand side of
  ``[project.entry-points.celltool] NAME = "module"``;
- an extra plugin from ``CELLTOOL_LOAD_PLUGINS`` is named by its dotted module path.

Environment variables (comma-separated lists, spaces ignored):

- ``CELLTOOL_DISABLE_PLUGINS``: plugin names never imported nor registered (blocked);
- ``CELLTOOL_LOAD_PLUGINS``: importable module paths registered as extra plugins;
- ``CELLTOOL_DISABLE_PLUGIN_AUTOLOAD=1``: do not load entry point plugins at all.

The built-in planners and the scenario are imported the first time one of their hooks is called
(:data:`LAZY_BUILTINS`), so commands that need none of them start without importing the motion core.

A plugin (built-in, third-party or extra) that fails to import is skipped with a
:class:`PluginLoadWarning` naming it; everything else keeps working and ``pm.failures`` lists it
(``celltool plugins`` shows it). Misspelled hooks, hooks with
unknown arguments, components that break their contract and two components of one kind with one
name are :class:`~celltool.errors.PluginError` naming the plugins involved.

Registries are built on first use (``get_planner``, ``components``...), so commands that need no
component (``cache info``, ``--help``) keep working when a plugin registers a conflicting name.
"""

from __future__ import annotations

import difflib
import functools
import importlib
import importlib.metadata
import inspect
import os
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import pluggy

from celltool import hookspecs
from celltool.components import COMPONENT_KINDS, KINDS, check_component, kind_of
from celltool.errors import CelltoolError, PluginError, UnknownComponentError

if TYPE_CHECKING:  # pragma: no cover
    import typer

    from celltool.api import Optimizer, Planner, Scenario

#: Built-in plugin modules, registered first, in this order.
DEFAULT_PLUGINS: tuple[str, ...] = (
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

#: The hooks of the built-in plugins that are imported on first use: such a plugin is registered as a
#: :class:`LazyPlugin` and imported the first time one of these hooks is called, so the commands that
#: need no planner or scenario (``celltool --help``, ``modules list``) do not import the planners' option
#: models (numpy, pydantic, the motion core). ``tests/test_architecture.py`` checks this table against
#: the modules.
LAZY_BUILTINS: dict[str, tuple[str, ...]] = {
    "celltool_plugins.planner_near_optimal": ("celltool_register_planners",),
    "celltool_plugins.planner_astar": ("celltool_register_planners",),
    "celltool_plugins.planner_spline": ("celltool_register_planners",),
    "celltool_plugins.planner_ompl10": ("celltool_register_planners",),
    "celltool_plugins.scenario_palletization": ("celltool_register_scenarios",),
    "celltool_plugins.optimizer_elimination": ("celltool_register_optimizers",),
    "celltool_plugins.optimizer_evolution": ("celltool_register_optimizers",),
    "celltool_plugins.optimizer_tpe": ("celltool_register_optimizers",),
    "celltool_plugins.criteria_builtin": ("celltool_register_criteria",),
}

#: Entry point group of third-party plugins: ``[project.entry-points.celltool]``.
ENTRY_POINT_GROUP = "celltool"

ENV_LOAD = "CELLTOOL_LOAD_PLUGINS"
ENV_DISABLE = "CELLTOOL_DISABLE_PLUGINS"
ENV_NO_AUTOLOAD = "CELLTOOL_DISABLE_PLUGIN_AUTOLOAD"


class PluginLoadWarning(UserWarning):
    """A plugin failed to import and was skipped."""


@dataclass(frozen=True)
class PluginInfo:
    """Where a registered plugin came from.

    Attributes:
        name: the plugin name (see the module docstring).
        module: the dotted module path of the plugin object (or its type for non-modules).
        origin: ``"builtin"``, ``"<distribution> <version>"`` for entry points, or
            ``"module <dotted.name>"`` for extra and programmatically added plugins.
        distribution: the distribution name of an entry point plugin, else None.
    """

    name: str
    module: str
    origin: str
    distribution: str | None = None

    def describe(self) -> str:
        return f"plugin {self.name!r} ({self.origin})"


@dataclass(frozen=True)
class PluginFailure:
    """A plugin that could not be imported: its name, origin and the one-line reason."""

    name: str
    origin: str
    message: str


@dataclass(frozen=True)
class ComponentInfo:
    """One registered component.

    Attributes:
        kind: ``"planner"``, ``"optimizer"`` or ``"scenario"``.
        name: the component's name (kebab-case).
        version: the component's version string.
        origin: the origin of the plugin that registered it (see :class:`PluginInfo`).
        plugin: the name of that plugin.
        cls: the registered class.
    """

    kind: str
    name: str
    version: str
    origin: str
    plugin: str
    cls: type

    def as_dict(self) -> dict[str, str]:
        """JSON-able description: ``kind``, ``name``, ``version``, ``origin``, ``plugin``."""
        return {
            "kind": self.kind,
            "name": self.name,
            "version": self.version,
            "origin": self.origin,
            "plugin": self.plugin,
        }


def _split_names(value: str | None) -> list[str]:
    return [part.strip() for part in (value or "").split(",") if part.strip()]


def _module_of(plugin: Any) -> str:
    if isinstance(plugin, LazyPlugin):
        return plugin.module_name
    if inspect.ismodule(plugin):
        return plugin.__name__
    return f"{type(plugin).__module__}.{type(plugin).__qualname__}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class LazyPlugin:
    """A plugin module imported the first time one of its hooks is called.

    It has one forwarding function per hook in ``hooks`` (with the hook specification's arguments), so
    pluggy registers and calls it like the module itself; the first call imports the module. A module
    that fails to import is reported through ``on_failure`` once, and its hooks then do nothing.

    Args:
        module: the dotted module path.
        hooks: the hook names the module implements.
        on_failure: called with the import exception.
    """

    def __init__(
        self, module: str, hooks: Iterable[str], on_failure: Callable[[BaseException], None]
    ) -> None:
        self.module_name = module
        self._module: Any = None
        self._failed = False
        self._on_failure = on_failure
        for hook in hooks:
            setattr(self, hook, self._forwarder(hook))

    def __repr__(self) -> str:
        return f"<LazyPlugin {self.module_name}{'' if self._module is None else ' (imported)'}>"

    def load(self) -> Any:
        """The module (imported on first use), or None when it failed to import."""
        if self._module is None and not self._failed:
            try:
                self._module = importlib.import_module(self.module_name)
            except Exception as exc:
                self._failed = True
                self._on_failure(exc)
        return self._module

    def _forwarder(self, hook: str) -> Callable[..., Any]:
        spec = getattr(hookspecs, hook)
        names = tuple(inspect.signature(spec).parameters)

        def forward(*args: Any) -> Any:
            module = self.load()
            if module is None:
                return None
            function = getattr(module, hook)
            given = dict(zip(names, args, strict=True))
            return function(**{k: given[k] for k in inspect.signature(function).parameters})

        functools.update_wrapper(forward, spec)
        return forward


class PluginManager(pluggy.PluginManager):
    """celltool's pluggy plugin manager with component registries.

    Build one with :func:`get_plugin_manager`. Call hooks with ``pm.hook.<hook name>(...)``.
    """

    def __init__(self) -> None:
        super().__init__("celltool")
        self.add_hookspecs(hookspecs)
        self._infos: dict[str, PluginInfo] = {}
        self._registries: dict[str, dict[str, ComponentInfo]] | None = None
        #: Plugins that failed to import and were skipped.
        self.failures: list[PluginFailure] = []

    # -- registration of plugins ---------------------------------------------------------------

    def parse_hookimpl_opts(self, plugin: Any, name: str) -> Any:
        """Also take unmarked functions named ``celltool_*`` as hook implementations.

        This makes a misspelled hook name an error at :meth:`check_pending` instead of a function
        that is silently never called.
        """
        opts = super().parse_hookimpl_opts(plugin, name)
        if opts is None and name.startswith("celltool_"):
            attr = inspect.getattr_static(plugin, name, None)
            if inspect.isfunction(attr) or inspect.ismethod(getattr(plugin, name, None)):
                return {}
        return opts

    def add_plugin(
        self, plugin: Any, name: str, *, origin: str | None = None, distribution: str | None = None
    ) -> bool:
        """Register ``plugin`` (a module or object with hook functions) under ``name``.

        Args:
            plugin: the plugin object.
            name: its plugin name.
            origin: where it came from (default ``"module <its module>"``).
            distribution: the distribution name of an entry point plugin.

        Returns:
            False when ``name`` is blocked (disabled), True when registered.

        Raises:
            PluginError: the name is taken, or a hook has arguments its specification does not
                know.
        """
        if self.is_blocked(name):
            return False
        try:
            hash(plugin)
        except TypeError:
            raise PluginError(
                f"plugin {name!r} is a {type(plugin).__name__}, which is not hashable; "
                "a plugin is a module, a class or a hashable object (pluggy keeps plugins in sets)"
            ) from None
        info = PluginInfo(
            name=name,
            module=_module_of(plugin),
            origin=origin or f"module {_module_of(plugin)}",
            distribution=distribution,
        )
        if name in self._infos or self.get_plugin(name) is not None:
            other = self._infos.get(name)
            where = other.describe() if other else f"plugin {name!r}"
            raise PluginError(f"plugin name {name!r} from {info.origin} is already used by {where}")
        if self.is_registered(plugin):
            other = self._infos.get(self.get_name(plugin) or "")
            where = other.describe() if other else "another plugin"
            raise PluginError(f"plugin {name!r} ({info.origin}) is the same object as {where}")
        try:
            self.register(plugin, name=name)
        except pluggy.PluginValidationError as exc:
            raise PluginError(f"{info.describe()}: {exc}") from None
        self._infos[name] = info
        self._registries = None
        return True

    def plugin_info(self, name: str) -> PluginInfo:
        """Where the plugin ``name`` came from (KeyError when not registered through celltool)."""
        return self._infos[name]

    def plugin_infos(self) -> list[PluginInfo]:
        """Every registered plugin, in registration order."""
        return list(self._infos.values())

    def check_pending(self) -> None:
        """Fail on hook implementations that match no hook specification (a misspelled hook).

        Raises:
            PluginError: naming the plugin, the unknown hook and the closest known hook names.
        """
        known = sorted(n for n in vars(hookspecs) if n.startswith("celltool_"))
        for hook_name in sorted(vars(self.hook)):
            if hook_name.startswith("_"):
                continue
            caller = getattr(self.hook, hook_name)
            if caller.has_spec():
                continue
            for impl in caller.get_hookimpls():
                if impl.optionalhook:
                    continue
                info = self._infos.get(impl.plugin_name)
                who = info.describe() if info else f"plugin {impl.plugin_name!r}"
                close = difflib.get_close_matches(hook_name, known, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else f" (known hooks: {', '.join(known)})"
                raise PluginError(f"{who} implements unknown hook {hook_name!r}{hint}")

    # -- component registries ------------------------------------------------------------------

    def _build_registries(self) -> dict[str, dict[str, ComponentInfo]]:
        """One registry per component kind of :data:`celltool.components.KINDS`.

        Each plugin's registration hook is called through pluggy (a hook caller restricted to that
        plugin), so the registered components are attributed to the plugin that registered them.
        """
        registries: dict[str, dict[str, ComponentInfo]] = {kind: {} for kind in KINDS}
        for entry in KINDS.values():
            registry = registries[entry.kind]

            def arguments(
                info: PluginInfo, kind: str = entry.kind, into: dict[str, ComponentInfo] = registry
            ) -> dict[str, Any]:
                return {"register": self._make_register(kind, info, into)}

            self._call_each(entry.hook, arguments)
        return registries

    def _call_each(self, hook_name: str, arguments: Callable[[PluginInfo], dict[str, Any]]) -> None:
        """Call hook ``hook_name`` of each plugin in registration order, through pluggy.

        Each call goes through a pluggy hook caller restricted to one plugin, so what a plugin does
        (the components it registers, an exception it raises) is attributed to it.

        Raises:
            PluginError: a plugin's hook raised, naming the plugin (whatever it raised: a usage error
                raised inside a plugin is a plugin failure, exit code 5, not the user's mistake).
        """
        plugins = [plugin for _, plugin in self.list_name_plugin()]
        for impl in getattr(self.hook, hook_name).get_hookimpls():
            info = self._infos.get(impl.plugin_name) or PluginInfo(
                name=impl.plugin_name,
                module=_module_of(impl.plugin),
                origin=f"module {_module_of(impl.plugin)}",
            )
            only_this = self.subset_hook_caller(
                hook_name, remove_plugins=[p for p in plugins if p is not impl.plugin]
            )
            try:
                only_this(**arguments(info))
            except PluginError:
                raise
            except Exception as exc:  # a CelltoolError raised by a plugin is its failure, not the user's
                message = exc.message if isinstance(exc, CelltoolError) else _one_line(exc)
                raise PluginError(f"{info.describe()} failed in {hook_name}: {message}") from exc

    def _make_register(
        self, kind: str, info: PluginInfo, registry: dict[str, ComponentInfo]
    ) -> Callable[[type], None]:
        def register(component: type) -> None:
            try:
                check_component(kind, component)
            except TypeError as exc:
                raise PluginError(f"{info.describe()} registered an invalid {kind}: {exc}") from None
            name = component.name  # type: ignore[attr-defined]
            if name in registry:
                first = registry[name]
                first_info = self._infos.get(first.plugin)
                first_desc = first_info.describe() if first_info else f"plugin {first.plugin!r}"
                raise PluginError(
                    f"duplicate {kind} name {name!r}: registered by {first_desc} and by {info.describe()}"
                )
            registry[name] = ComponentInfo(
                kind=kind,
                name=name,
                version=component.version,  # type: ignore[attr-defined]
                origin=info.origin,
                plugin=info.name,
                cls=component,
            )

        return register

    def _registry(self, kind: str) -> dict[str, ComponentInfo]:
        if self._registries is None:
            self._registries = self._build_registries()
        return self._registries[kind]

    def get_component(self, kind: str, name: str) -> type:
        """The class registered as ``kind`` under ``name``.

        Raises:
            UnknownComponentError: ``unknown planner 'x' (known: a, b)``.
        """
        kind_of(kind)
        registry = self._registry(kind)
        if name not in registry:
            known = ", ".join(sorted(registry)) or "none"
            raise UnknownComponentError(f"unknown {kind} {name!r} (known: {known})")
        return registry[name].cls

    def get_planner(self, name: str) -> type[Planner]:
        """The planner class registered under ``name`` (UnknownComponentError otherwise)."""
        return cast("type[Planner]", self.get_component("planner", name))

    def get_optimizer(self, name: str) -> type[Optimizer]:
        """The optimizer class registered under ``name`` (UnknownComponentError otherwise)."""
        return cast("type[Optimizer]", self.get_component("optimizer", name))

    def get_scenario(self, name: str) -> type[Scenario]:
        """The scenario class registered under ``name`` (UnknownComponentError otherwise)."""
        return cast("type[Scenario]", self.get_component("scenario", name))

    def component_info(self, kind: str, name: str) -> ComponentInfo:
        """The registry entry of one component (UnknownComponentError when not registered)."""
        self.get_component(kind, name)
        return self._registry(kind)[name]

    def register_commands(self, app: typer.Typer) -> None:
        """Call every plugin's ``celltool_register_commands(app)``, naming the plugin on failure."""
        self._call_each("celltool_register_commands", lambda info: {"app": app})

    def components(self, kind: str | None = None) -> list[ComponentInfo]:
        """Every registered component (of ``kind``, if given), by kind then name."""
        kinds = COMPONENT_KINDS if kind is None else (kind,)
        return [self._registry(k)[n] for k in kinds for n in sorted(self._registry(k))]

    def provenance(self) -> list[dict[str, str]]:
        """``kind``, ``name``, ``version``, ``origin``, ``plugin`` of every component (for result files)."""
        return [c.as_dict() for c in self.components()]

    # -- loading ------------------------------------------------------------------------------

    def _record_failure(self, name: str, origin: str, exc: BaseException) -> None:
        text = f"its import called sys.exit({exc.code!r})" if isinstance(exc, SystemExit) else _one_line(exc)
        failure = PluginFailure(name=name, origin=origin, message=text)
        self.failures.append(failure)
        warnings.warn(
            f"plugin {name!r} ({origin}) failed to load and is skipped: {failure.message}",
            PluginLoadWarning,
            stacklevel=3,
        )

    def load_builtins(self, modules: Iterable[str] = DEFAULT_PLUGINS) -> None:
        """Import and register the built-in plugin modules.

        A built-in that fails to import is reported like a third-party one (a PluginLoadWarning and
        an entry in ``failures``), so the commands that do not need it keep working.
        """
        for module in modules:
            name = module.rsplit(".", 1)[-1]
            if self.is_blocked(name) or self.is_blocked(module):
                continue
            if module in LAZY_BUILTINS:

                def failed(exc: BaseException, name: str = name) -> None:
                    self._record_failure(name, "builtin", exc)

                self.add_plugin(LazyPlugin(module, LAZY_BUILTINS[module], failed), name, origin="builtin")
                continue
            try:
                plugin = importlib.import_module(module)
            except (Exception, SystemExit) as exc:  # an import that calls sys.exit failed to load too
                self._record_failure(name, "builtin", exc)
                continue
            self.add_plugin(plugin, name, origin="builtin")

    def load_entry_points(self, group: str = ENTRY_POINT_GROUP) -> None:
        """Import and register every entry point plugin of ``group``; import failures are skipped."""
        entry_points = importlib.metadata.entry_points(group=group)
        for ep in sorted(entry_points, key=lambda e: e.name):
            dist = getattr(ep, "dist", None)
            dist_name = dist.metadata["Name"] if dist is not None else None
            origin = f"{dist_name} {dist.version}" if dist is not None else f"entry point {ep.value}"
            if self.is_blocked(ep.name):
                continue
            try:
                plugin = ep.load()
            except (Exception, SystemExit) as exc:  # an import that calls sys.exit failed to load too
                self._record_failure(ep.name, origin, exc)
                continue
            self.add_plugin(plugin, ep.name, origin=origin, distribution=dist_name)

    def load_modules(self, modules: Iterable[str]) -> None:
        """Import and register extra plugin modules by dotted path; import failures are skipped."""
        for module in modules:
            if self.is_blocked(module):
                continue
            origin = f"module {module}"
            try:
                plugin = importlib.import_module(module)
            except (Exception, SystemExit) as exc:  # an import that calls sys.exit failed to load too
                self._record_failure(module, origin, exc)
                continue
            self.add_plugin(plugin, module, origin=origin)


def get_plugin_manager(
    *,
    entry_points: bool = True,
    load: Sequence[str] | None = None,
    disable: Sequence[str] | None = None,
    builtins: Sequence[str] = DEFAULT_PLUGINS,
) -> PluginManager:
    """Build a plugin manager with the built-in, entry point and extra plugins, and check its hooks.

    Args:
        entry_points: load third-party plugins from the entry point group ``celltool``; also off
            when the environment has ``CELLTOOL_DISABLE_PLUGIN_AUTOLOAD=1``.
        load: extra plugin modules (dotted paths); None reads ``CELLTOOL_LOAD_PLUGINS``.
        disable: plugin names to block; None reads ``CELLTOOL_DISABLE_PLUGINS``.
        builtins: the built-in plugin modules (default :data:`DEFAULT_PLUGINS`).

    Returns:
        The plugin manager; its registries are built on first use.

    Raises:
        PluginError: a plugin name used twice, a hook with unknown arguments, or a misspelled hook.
    """
    pm = PluginManager()
    for name in _split_names(os.environ.get(ENV_DISABLE)) if disable is None else disable:
        pm.set_blocked(name)
    pm.load_builtins(builtins)
    if entry_points and os.environ.get(ENV_NO_AUTOLOAD, "").strip() not in ("1", "true", "yes"):
        pm.load_entry_points()
    pm.load_modules(_split_names(os.environ.get(ENV_LOAD)) if load is None else load)
    pm.check_pending()
    return pm

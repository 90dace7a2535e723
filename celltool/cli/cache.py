"""``celltool cache info|clear``: inspect and empty the disk cache."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer

from celltool.cache import Cache, CacheWarning, check_namespace, open_cache, rebuild_cache
from celltool.cli.common import echo_json, get_state
from celltool.errors import UsageError

cache_app = typer.Typer(
    name="cache",
    help="Inspect and empty the disk cache (IK sets, edge evaluations).",
    no_args_is_help=True,
)

CacheDirOption = Annotated[
    Path | None,
    typer.Option("--cache-dir", help="Cache directory (overrides the global --cache-dir)."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print JSON on stdout.")]
NamespaceOption = Annotated[
    str | None, typer.Option("--namespace", "-n", help="Only this namespace (ik or edge).")
]


def _open(ctx: typer.Context, cache_dir: Path | None) -> Cache:
    state = get_state(ctx)
    return open_cache(cache_dir if cache_dir is not None else state.cache_dir, tolerate_damage=False)


def _check(namespace: str | None) -> str | None:
    if namespace is None:
        return None
    try:
        return check_namespace(namespace)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _size(n: int) -> str:
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{n} B"  # pragma: no cover


@cache_app.command("info")
def info_command(
    ctx: typer.Context,
    namespace: NamespaceOption = None,
    as_json: JsonOption = False,
    cache_dir: CacheDirOption = None,
) -> None:
    """Show the cache directory, its size and the entries per namespace."""
    namespace = _check(namespace)
    with _open(ctx, cache_dir) as cache:
        info = cache.info()
    data = info.as_dict()
    if namespace is not None:
        data["namespaces"] = {namespace: info.namespaces.get(namespace, 0)}
        data["entries"] = data["namespaces"][namespace]
    if as_json:
        echo_json(data)
        return
    typer.echo(f"directory: {data['directory']}")
    typer.echo(f"size:      {_size(data['size_bytes'])}")
    typer.echo(f"entries:   {data['entries']} (cache format {data['format']})")
    for ns, count in data["namespaces"].items():
        typer.echo(f"  {ns}: {count}")
    if data["stale"] and namespace is None:
        typer.echo(
            f"stale:     {data['stale']} entries of other cache formats ('celltool cache clear' removes them)"
        )


@cache_app.command("clear")
def clear_command(
    ctx: typer.Context,
    namespace: NamespaceOption = None,
    as_json: JsonOption = False,
    cache_dir: CacheDirOption = None,
) -> None:
    """Remove every cache entry, or those of one namespace.

    A damaged cache database is rebuilt: its files are removed (nothing else in the directory) and a
    new, empty cache is created, whatever the namespace.
    """
    namespace = _check(namespace)
    state = get_state(ctx)
    with warnings.catch_warnings():  # a damaged database is reported below, once
        warnings.simplefilter("ignore", CacheWarning)
        cache = open_cache(cache_dir if cache_dir is not None else state.cache_dir)
        try:
            removed = cache.clear(namespace)
            directory = cache.directory
            damaged = cache.damaged
        finally:
            cache.close()
    rebuilt = False
    if damaged is not None:
        sys.stderr.write(
            f"celltool: the cache database in {directory} is damaged ({damaged}): "
            "removing its files and starting an empty cache\n"
        )
        directory, files = rebuild_cache(directory)
        removed, rebuilt = 0, True
    if as_json:
        echo_json(
            {"directory": str(directory), "namespace": namespace, "removed": removed, "rebuilt": rebuilt}
        )
        return
    if rebuilt:
        typer.echo(f"rebuilt the cache in {directory}: removed {files} damaged store files; it is empty now")
        return
    what = f"namespace {namespace!r}" if namespace else "all namespaces"
    typer.echo(f"removed {removed} entries ({what}) from {directory}")


def register(app: typer.Typer) -> None:
    """Add the ``cache`` command group to ``app``."""
    app.add_typer(cache_app, name="cache")

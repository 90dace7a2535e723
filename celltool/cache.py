"""The content-addressed disk cache (IK sets, edge evaluations).

Entries are addressed by a *namespace* (what kind of value: ``"ik"``, ``"edge"``)
and a *key*: a description object (dicts, lists, numbers, strings, numpy arrays; see
:mod:`celltool.hashing`) hashed with :func:`celltool.hashing.content_hash`. The stored key is
``"<namespace>/v<CACHE_FORMAT>/<hash>"``, so bumping :data:`CACHE_FORMAT` invalidates every entry
and ``clear(namespace)`` can remove one namespace. Values are any picklable object (numpy arrays,
dataclasses).

The store is a :class:`diskcache.Cache` (SQLite plus files), safe for many processes at once.
An entry that cannot be read back (a corrupt value file, a value whose class no longer exists)
counts as a miss: it is deleted and a :class:`CacheWarning` says so. A damaged database (SQLite
reports it malformed, or not a database) is reported once per cache object, with the fix (``celltool
cache clear``), and the cache is not used for the rest of the run: every get misses, every set is
skipped. :func:`rebuild_cache` (what ``celltool cache clear`` does with a damaged database) removes
the store's files and starts a new, empty one.

Location: the ``directory`` argument, else ``CELLTOOL_CACHE_DIR`` (an empty value counts as unset),
else the user cache directory of platformdirs (``~/.cache/celltool`` on Linux). Nothing is created
until :func:`open_cache`. A location that exists and is not a directory is a :class:`CacheError`
(exit code 6) when a command opens the cache; commands that do not use the cache, and every command
with ``--no-cache``, never look at it.
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from celltool.errors import CacheError
from celltool.hashing import content_hash

#: Version of the key and value layout; part of every key (bump to invalidate all entries).
CACHE_FORMAT = 1

#: Default size limit of the store [bytes]; beyond it the least recently stored entries go.
DEFAULT_SIZE_LIMIT = 4 * 2**30

ENV_CACHE_DIR = "CELLTOOL_CACHE_DIR"

_NAMESPACE_RE = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")


class CacheWarning(UserWarning):
    """A cache entry could not be read (it is treated as a miss) or written (it is skipped)."""


def is_damage(exc: BaseException) -> bool:
    """Whether ``exc`` says the SQLite database itself is damaged (corrupt, or not a database), as
    opposed to a passing condition (locked, busy) or one bad entry."""
    if not isinstance(exc, sqlite3.DatabaseError):
        return False
    name = getattr(exc, "sqlite_errorname", "")
    if name:
        return name in ("SQLITE_CORRUPT", "SQLITE_NOTADB")
    return not isinstance(exc, sqlite3.OperationalError)


def damage_message(directory: Path | None, exc: BaseException, *, skipped: bool = True) -> str:
    """The one line that reports a damaged cache database and its fix."""
    also = "; the cache is not used" if skipped else ""
    return f"the cache database in {directory} is damaged ({exc}){also} (run 'celltool cache clear' to rebuild it)"


class _Missing:
    """The type of :data:`MISSING`."""

    _instance: _Missing | None = None

    def __new__(cls) -> _Missing:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "MISSING"

    def __bool__(self) -> bool:
        return False

    def __reduce__(self) -> str:
        return "MISSING"


#: Returned by :meth:`Cache.get` on a miss (``None`` is a valid cached value).
MISSING: Any = _Missing()


def default_cache_dir() -> Path:
    """``CELLTOOL_CACHE_DIR`` if set, else the platform's user cache directory for celltool."""
    env = os.environ.get(ENV_CACHE_DIR, "").strip()
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("celltool", appauthor=False))


def check_namespace(namespace: str) -> str:
    """Return ``namespace`` if valid: lowercase letters, digits, ``_ . -``, starting alphanumeric."""
    if not isinstance(namespace, str) or not _NAMESPACE_RE.match(namespace):
        raise ValueError(
            f"invalid cache namespace {namespace!r} (use lowercase letters, digits, '_', '.', '-')"
        )
    return namespace


def make_key(namespace: str, key: Any) -> str:
    """The stored key of ``key`` in ``namespace``: ``"<namespace>/v<CACHE_FORMAT>/<content hash>"``."""
    return f"{check_namespace(namespace)}/v{CACHE_FORMAT}/{content_hash(key)}"


@dataclass
class CacheStats:
    """Counters of one :class:`Cache` object in this process.

    Attributes:
        hits: gets that returned a stored value.
        misses: gets that returned MISSING (absent, disabled, refresh, or unreadable).
        writes: values stored.
        errors: entries that could not be read or written.
    """

    hits: int = 0
    misses: int = 0
    writes: int = 0
    errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"hits": self.hits, "misses": self.misses, "writes": self.writes, "errors": self.errors}


@dataclass(frozen=True)
class CacheInfo:
    """What :meth:`Cache.info` reports.

    Attributes:
        directory: the cache directory (None for a disabled cache).
        size_bytes: disk space used by the store [bytes].
        entries: number of entries of the current format.
        namespaces: entries of the current format per namespace.
        stale: entries of another cache format (never read; removed by ``clear()``).
        format: the current cache format version.
    """

    directory: Path | None
    size_bytes: int
    entries: int
    namespaces: dict[str, int] = field(default_factory=dict)
    stale: int = 0
    format: int = CACHE_FORMAT

    def as_dict(self) -> dict[str, Any]:
        return {
            "directory": None if self.directory is None else str(self.directory),
            "size_bytes": self.size_bytes,
            "entries": self.entries,
            "namespaces": dict(sorted(self.namespaces.items())),
            "stale": self.stale,
            "format": self.format,
        }


class Cache:
    """A namespaced, content-addressed store. Build one with :func:`open_cache`.

    Args:
        store: the opened :class:`diskcache.Cache`, or None for a disabled cache.
        directory: its directory.
        refresh: every get misses and every set overwrites (recompute and store anew).
    """

    def __init__(self, store: Any, directory: Path | None, *, refresh: bool = False) -> None:
        self._store = store
        self.directory = directory
        self.refresh = refresh
        self.stats = CacheStats()
        self.damaged: str | None = None  #: why the database was found damaged (then it is not used)

    def _damaged(self, exc: BaseException) -> None:
        """Stop using a damaged database, reporting it once."""
        self.stats.errors += 1
        if self.damaged is None:
            self.damaged = str(exc)
            warnings.warn(damage_message(self.directory, exc), CacheWarning, stacklevel=3)
        store, self._store = self._store, None
        if store is not None:
            try:
                store.close()
            except Exception:  # a damaged store may fail to close; nothing is lost
                pass

    @property
    def enabled(self) -> bool:
        """False for a disabled cache (``--no-cache``): gets miss and sets store nothing."""
        return self._store is not None

    def get(self, namespace: str, key: Any) -> Any:
        """The value stored for ``key`` in ``namespace``, or :data:`MISSING`.

        An unreadable entry is deleted, counted as a miss and reported with a CacheWarning.
        """
        stored_key = make_key(namespace, key)
        if self._store is None or self.refresh:
            self.stats.misses += 1
            return MISSING
        try:
            value = self._store.get(stored_key, default=MISSING, retry=True)
        except Exception as exc:  # damaged database, corrupt value file, unpicklable class, ...
            self.stats.misses += 1
            if is_damage(exc):
                self._damaged(exc)
                return MISSING
            self.stats.errors += 1
            removed = self._discard(stored_key)
            warnings.warn(
                f"unreadable cache entry {stored_key} in {self.directory} is ignored"
                f"{' and removed' if removed else ' (it could not be removed)'}: "
                f"{type(exc).__name__}: {exc}",
                CacheWarning,
                stacklevel=2,
            )
            return MISSING
        if value is MISSING:
            self.stats.misses += 1
        else:
            self.stats.hits += 1
        return value

    def _discard(self, stored_key: str) -> bool:
        """Delete an unreadable entry; whether it is gone."""
        try:
            self._store.delete(stored_key, retry=True)
        except Exception as exc:  # the row itself may be unreadable
            if is_damage(exc):
                self._damaged(exc)
            return False
        return True

    def set(self, namespace: str, key: Any, value: Any) -> None:
        """Store ``value`` for ``key`` in ``namespace`` (overwriting). A failed write only warns."""
        stored_key = make_key(namespace, key)
        if self._store is None:
            return
        try:
            self._store.set(stored_key, value, retry=True)
        except Exception as exc:  # disk full, read-only directory, unpicklable value
            if is_damage(exc):
                self._damaged(exc)
                return
            self.stats.errors += 1
            warnings.warn(
                f"cache entry {stored_key} not stored in {self.directory}: {type(exc).__name__}: {exc}",
                CacheWarning,
                stacklevel=2,
            )
            return
        self.stats.writes += 1

    def get_or_compute(self, namespace: str, key: Any, compute: Callable[[], Any]) -> Any:
        """The cached value for ``key``, or ``compute()`` stored and returned on a miss."""
        value = self.get(namespace, key)
        if value is MISSING:
            value = compute()
            self.set(namespace, key, value)
        return value

    def __contains__(self, item: tuple[str, Any]) -> bool:
        namespace, key = item
        if self._store is None:
            return False
        try:
            return make_key(namespace, key) in self._store
        except Exception as exc:
            if not is_damage(exc):
                raise
            self._damaged(exc)
            return False

    def info(self) -> CacheInfo:
        """Entries per namespace, stale entries, disk size and directory."""
        if self._store is None:
            return CacheInfo(directory=None, size_bytes=0, entries=0)
        namespaces: dict[str, int] = {}
        stale = 0
        current = f"v{CACHE_FORMAT}"
        try:
            for stored_key in self._store.iterkeys():
                parts = str(stored_key).split("/")
                if len(parts) == 3 and parts[1] == current:
                    namespaces[parts[0]] = namespaces.get(parts[0], 0) + 1
                else:
                    stale += 1
            volume = int(self._store.volume())
        except Exception as exc:
            if is_damage(exc):
                raise CacheError(damage_message(self.directory, exc, skipped=False)) from None
            raise
        return CacheInfo(
            directory=self.directory,
            size_bytes=volume,
            entries=sum(namespaces.values()),
            namespaces=namespaces,
            stale=stale,
        )

    def clear(self, namespace: str | None = None) -> int:
        """Remove every entry (of every format), or those of one namespace; returns the count."""
        if self._store is None:
            return 0
        try:
            if namespace is None:
                return int(self._store.clear(retry=True))
            prefix = f"{check_namespace(namespace)}/"
            removed = 0
            for stored_key in list(self._store.iterkeys()):
                if str(stored_key).startswith(prefix) and self._store.delete(stored_key, retry=True):
                    removed += 1
            return removed
        except Exception as exc:  # a damaged database: reported, see ``damaged``
            if not is_damage(exc):
                raise
            self._damaged(exc)
            return 0

    def close(self) -> None:
        """Close the store's database connections (the cache can be reopened later)."""
        if self._store is not None:
            try:
                self._store.close()
            except Exception as exc:
                if not is_damage(exc):
                    raise

    def __enter__(self) -> Cache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "disabled" if self._store is None else str(self.directory)
        return f"Cache({state}, refresh={self.refresh})"


def open_cache(
    directory: str | os.PathLike[str] | None = None,
    *,
    enabled: bool = True,
    refresh: bool = False,
    size_limit: int = DEFAULT_SIZE_LIMIT,
    tolerate_damage: bool = True,
) -> Cache:
    """Open (creating it if needed) the cache in ``directory``.

    Args:
        directory: the cache directory; None means ``CELLTOOL_CACHE_DIR`` or the user cache dir.
        enabled: False gives a disabled cache (every get misses, set stores nothing, no disk use).
        refresh: gets miss and sets overwrite: recompute everything and store the new values.
        size_limit: size limit of the store [bytes].
        tolerate_damage: a damaged database gives a cache that is not used (reported once, see the
            module docstring); False makes it a CacheError.

    Raises:
        CacheError: the directory cannot be created or opened (or is damaged, without
            ``tolerate_damage``).
    """
    if not enabled:
        return Cache(None, None, refresh=refresh)
    path = cache_path(directory)
    import diskcache

    try:
        path.mkdir(parents=True, exist_ok=True)
        store = diskcache.Cache(str(path), size_limit=size_limit, eviction_policy="least-recently-stored")
    except Exception as exc:
        if is_damage(exc):
            if not tolerate_damage:
                raise CacheError(damage_message(path, exc, skipped=False)) from None
            cache = Cache(None, path, refresh=refresh)
            cache._damaged(exc)
            return cache
        raise CacheError(
            f"cannot open cache directory {path}: {type(exc).__name__}: {exc} "
            "(remove it, or choose another with --cache-dir or CELLTOOL_CACHE_DIR, or use --no-cache)"
        ) from None
    return Cache(store, path, refresh=refresh)


def cache_path(directory: str | os.PathLike[str] | None = None) -> Path:
    """The cache directory ``directory`` (or the default) names, checked.

    Raises:
        CacheError: it exists and is not a directory.
    """
    text = "" if directory is None else os.fspath(directory)
    path = Path(text).expanduser() if str(text).strip() else default_cache_dir()
    if path.exists() and not path.is_dir():
        raise CacheError(
            f"cache directory {path} is not a directory (remove the file, or choose another with "
            "--cache-dir or CELLTOOL_CACHE_DIR, or use --no-cache)"
        )
    return path


#: The files and folders of a diskcache store inside the cache directory (the database with its
#: journal files, and the value files in two-hex-digit folders).
_STORE_FILE_RE = re.compile(r"^(cache\.db(-wal|-shm|-journal)?|[0-9a-f]{2})$")


def rebuild_cache(directory: str | os.PathLike[str] | None = None) -> tuple[Path, int]:
    """Remove the store's files in the cache directory (nothing else in it) and create a new, empty
    store: the recovery from a damaged database.

    Returns:
        ``(directory, number of files and folders removed)``.

    Raises:
        CacheError: the directory is not usable, or the files cannot be removed.
    """
    path = cache_path(directory)
    removed = 0
    if path.is_dir():
        for item in sorted(path.iterdir()):
            if not _STORE_FILE_RE.match(item.name):
                continue
            try:
                if item.is_dir() and not item.is_symlink():
                    shutil.rmtree(item)
                else:
                    item.unlink()
            except OSError as exc:
                raise CacheError(
                    f"cannot remove {item} from the cache directory: {exc.strerror or exc}"
                ) from None
            removed += 1
    open_cache(path, tolerate_damage=False).close()
    return path, removed

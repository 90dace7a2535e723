"""The disk cache: hits and misses, namespaces, refresh, corrupt entries, many processes at once."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from celltool import cache as cache_module
from celltool.cache import MISSING, CacheWarning, default_cache_dir, make_key, open_cache
from celltool.errors import CacheError, ExitCode
from celltool.hashing import content_hash


@dataclass(frozen=True)
class IKSet:
    """A value like the ones the motion core caches."""

    solutions: np.ndarray
    pose_name: str


POSE = {"robot": "k1", "pose": np.eye(4), "ik": {"restarts": 8, "tol": 1e-9}, "seed": 3}


def test_miss_then_hit_with_counters(cache_dir):
    cache = open_cache(cache_dir)
    assert cache.get("ik", POSE) is MISSING
    value = IKSet(np.arange(12.0).reshape(2, 6), "pick 1")
    cache.set("ik", POSE, value)
    again = cache.get("ik", dict(reversed(list(POSE.items()))))  # the same description, other dict order
    assert again.pose_name == "pick 1"
    np.testing.assert_array_equal(again.solutions, value.solutions)
    assert cache.stats.as_dict() == {"hits": 1, "misses": 1, "writes": 1, "errors": 0}
    assert ("ik", POSE) in cache and ("edge", POSE) not in cache
    cache.close()


def test_none_is_a_value_and_namespaces_are_separate(cache_dir):
    with open_cache(cache_dir) as cache:
        cache.set("edge", {"k": 1}, None)
        assert cache.get("edge", {"k": 1}) is None
        assert cache.get("plan", {"k": 1}) is MISSING
        assert make_key("edge", {"k": 1}) == f"edge/v{cache_module.CACHE_FORMAT}/{content_hash({'k': 1})}"
        with pytest.raises(ValueError, match="invalid cache namespace"):
            cache.get("Edge/x", {"k": 1})


def test_persists_across_openings(cache_dir):
    with open_cache(cache_dir) as cache:
        cache.set("plan", {"job": 1}, {"cost": 3.25})
    with open_cache(cache_dir) as cache:
        assert cache.get("plan", {"job": 1}) == {"cost": 3.25}


def test_get_or_compute_computes_once(cache_dir):
    calls = []

    def compute():
        calls.append(1)
        return np.full(3, 0.5)

    with open_cache(cache_dir) as cache:
        first = cache.get_or_compute("edge", {"a": 1}, compute)
        second = cache.get_or_compute("edge", {"a": 1}, compute)
    np.testing.assert_array_equal(first, second)
    assert len(calls) == 1


def test_disabled_cache_stores_nothing(cache_dir):
    cache = open_cache(cache_dir / "unused", enabled=False)
    cache.set("ik", POSE, 1)
    assert cache.get("ik", POSE) is MISSING
    assert not cache.enabled and cache.stats.misses == 1 and cache.stats.writes == 0
    assert cache.info().entries == 0 and cache.clear() == 0
    assert not (cache_dir / "unused").exists()


def test_refresh_misses_and_overwrites(cache_dir):
    with open_cache(cache_dir) as cache:
        cache.set("plan", {"j": 1}, "old")
    with open_cache(cache_dir, refresh=True) as cache:
        assert cache.get("plan", {"j": 1}) is MISSING
        assert cache.get_or_compute("plan", {"j": 1}, lambda: "new") == "new"
    with open_cache(cache_dir) as cache:
        assert cache.get("plan", {"j": 1}) == "new"


def test_format_version_invalidates(cache_dir, monkeypatch):
    with open_cache(cache_dir) as cache:
        cache.set("ik", POSE, "v1 value")
    monkeypatch.setattr(cache_module, "CACHE_FORMAT", cache_module.CACHE_FORMAT + 1)
    with open_cache(cache_dir) as cache:
        assert cache.get("ik", POSE) is MISSING
        info = cache.info()
        assert (info.entries, info.stale) == (0, 1)
        assert cache.clear() == 1 and cache.info().stale == 0


def test_info_and_clear_per_namespace(cache_dir):
    with open_cache(cache_dir) as cache:
        for i in range(3):
            cache.set("ik", {"i": i}, i)
        cache.set("edge", {"i": 0}, np.zeros(100_000))  # large: stored in a value file
        info = cache.info()
        assert info.namespaces == {"ik": 3, "edge": 1} and info.entries == 4
        assert info.directory == cache_dir and info.size_bytes >= 800_000
        assert cache.clear("ik") == 3
        assert cache.info().namespaces == {"edge": 1}
        assert cache.clear() == 1 and cache.info().entries == 0


def test_corrupt_database_row_is_a_miss_with_warning(cache_dir):
    with open_cache(cache_dir) as cache:
        cache.set("ik", POSE, IKSet(np.ones((1, 6)), "p"))
        cache.set("ik", {"other": 1}, "intact")
    db = sqlite3.connect(cache_dir / "cache.db")
    with db:
        n = db.execute(
            "UPDATE Cache SET value = ? WHERE key = ?", (b"\x80\x05garbage", make_key("ik", POSE))
        ).rowcount
    db.close()
    assert n == 1
    with open_cache(cache_dir) as cache:
        with pytest.warns(CacheWarning, match="unreadable cache entry ik/"):
            assert cache.get("ik", POSE) is MISSING
        assert cache.stats.errors == 1 and cache.stats.misses == 1
        assert ("ik", POSE) not in cache  # removed, so the next run recomputes and stores it
        assert cache.get("ik", {"other": 1}) == "intact"


def test_corrupt_value_file_is_a_miss_with_warning(cache_dir):
    big = np.arange(50_000.0)
    with open_cache(cache_dir) as cache:
        cache.set("edge", {"big": 1}, big)
    files = [p for p in cache_dir.rglob("*.val")]
    assert len(files) == 1
    files[0].write_bytes(files[0].read_bytes()[:1000])  # truncated, as by a full disk
    with open_cache(cache_dir) as cache:
        with pytest.warns(CacheWarning):
            assert cache.get("edge", {"big": 1}) is MISSING
        cache.set("edge", {"big": 1}, big)
        np.testing.assert_array_equal(cache.get("edge", {"big": 1}), big)


def test_unusable_directory_is_a_cache_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(CacheError, match="cannot open cache directory"):
        open_cache(blocker / "cache")


def test_default_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("CELLTOOL_CACHE_DIR", str(tmp_path / "env"))
    assert default_cache_dir() == tmp_path / "env"
    monkeypatch.delenv("CELLTOOL_CACHE_DIR")
    assert default_cache_dir().name == "celltool"


def _writer(directory: str, worker: int, n_shared: int, n_private: int) -> int:
    """One process: writes shared keys (values depend only on the key) and its own keys; reads back."""
    with open_cache(directory) as cache:
        for i in range(n_shared):
            cache.set("shared", {"i": i}, np.full(8, float(i)))
        for i in range(n_private):
            cache.set(
                "private", {"worker": worker, "i": i}, {"worker": worker, "i": i, "data": np.arange(i + 1.0)}
            )
        bad = 0
        for i in range(n_shared):
            value = cache.get("shared", {"i": i})
            bad += value is MISSING or not np.array_equal(value, np.full(8, float(i)))
        return bad + cache.stats.errors


def test_four_processes_write_concurrently_without_loss(cache_dir):
    n_shared, n_private, workers = 60, 40, 4
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers) as pool:
        results = pool.starmap(_writer, [(str(cache_dir), w, n_shared, n_private) for w in range(workers)])
    assert results == [0] * workers
    with open_cache(cache_dir) as cache:
        assert cache.info().namespaces == {"shared": n_shared, "private": workers * n_private}
        for w in range(workers):
            for i in range(n_private):
                value = cache.get("private", {"worker": w, "i": i})
                assert value["worker"] == w and value["i"] == i
                np.testing.assert_array_equal(value["data"], np.arange(i + 1.0))
        assert cache.stats.errors == 0 and cache.stats.misses == 0


def test_cli_cache_info_and_clear(cache_dir, run_cli):
    with open_cache(cache_dir) as cache:
        cache.set("ik", {"a": 1}, 1)
        cache.set("ik", {"a": 2}, 2)
        cache.set("plan", {"a": 1}, 3)
    result = run_cli(["--cache-dir", str(cache_dir), "cache", "info", "--json"])
    assert result.code == 0, result.err
    data = json.loads(result.out)
    assert data["namespaces"] == {"ik": 2, "plan": 1} and data["directory"] == str(cache_dir)
    result = run_cli(["cache", "clear", "--namespace", "ik", "--json", "--cache-dir", str(cache_dir)])
    assert json.loads(result.out)["removed"] == 2
    result = run_cli(["cache", "info", "--cache-dir", str(cache_dir)])
    assert "plan: 1" in result.out and "ik:" not in result.out
    result = run_cli(["cache", "clear", "--namespace", "Bad Name", "--cache-dir", str(cache_dir)])
    assert result.code == ExitCode.USAGE and result.err_lines[0].startswith(
        "celltool: error: invalid cache namespace"
    )


def test_cli_cache_dir_from_environment(cache_dir, monkeypatch, run_cli):
    monkeypatch.setenv("CELLTOOL_CACHE_DIR", str(cache_dir / "from-env"))
    result = run_cli(["cache", "info", "--json"])
    assert json.loads(result.out)["directory"] == str(cache_dir / "from-env")
    assert Path(cache_dir / "from-env" / "cache.db").exists()


def test_garbage_database_is_a_cache_error(cache_dir, run_cli):
    (cache_dir / "cache.db").write_bytes(bytes(range(256)) * 16)
    with pytest.raises(CacheError, match="file is not a database"):
        open_cache(cache_dir, tolerate_damage=False)
    with pytest.warns(CacheWarning, match="is damaged .*celltool cache clear") as caught:
        cache = open_cache(cache_dir)  # a run goes on without the cache, told once how to fix it
    assert len(caught) == 1 and not cache.enabled and cache.damaged
    assert cache.get("ik", {"k": 1}) is MISSING
    result = run_cli(["--cache-dir", str(cache_dir), "cache", "info"])
    assert result.code == ExitCode.CACHE
    assert len(result.err_lines) == 1 and "is damaged" in result.err_lines[0]
    assert "celltool cache clear" in result.err_lines[0]

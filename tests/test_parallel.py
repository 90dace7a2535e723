"""Executors: the streaming protocol, bounded memory, job order, engine selection, no orphan workers."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import pytest

from celltool.errors import UsageError
from celltool.parallel import Executor, LocalExecutor, make_executor


def _square(x: int) -> int:
    return x * x


def _pid(_: object) -> int:
    return os.getpid()


def test_local_executor_is_an_executor() -> None:
    assert isinstance(LocalExecutor(1), Executor)
    assert LocalExecutor(2).describe() == {"engine": "local", "workers": 2, "start_method": "forkserver"}


@pytest.mark.parametrize("workers", [1, 2])
def test_imap_yields_every_index_once_with_its_result(workers: int) -> None:
    with LocalExecutor(workers) as ex:
        got = list(ex.imap(_square, (i for i in range(37)), window=3))
    assert sorted(i for i, _ in got) == list(range(37))
    assert all(value == i * i for i, value in got)


def test_imap_streams_100000_jobs_with_bounded_memory_and_bounded_lookahead() -> None:
    """Jobs are drawn only as slots free up, and the caller's memory does not grow with the job count."""
    drawn = [0]
    window, chunk = 8, 50

    def jobs():
        for i in range(100_000):
            drawn[0] += 1
            yield i

    ahead = 0
    total = 0
    count = 0
    tracemalloc.start()
    try:
        with LocalExecutor(2) as ex:
            for index, value in ex.imap(_square, jobs(), window=window * chunk, chunksize=chunk):
                count += 1
                total += value - index * index
                ahead = max(ahead, drawn[0] - count)
                if count == 1_000:
                    _, early_peak = tracemalloc.get_traced_memory()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert count == 100_000 and total == 0
    # never more than the window (plus the chunk being filled) drawn ahead of what was consumed
    assert ahead <= window * chunk + chunk
    # the peak after 100,000 jobs is that of the first 1,000 plus a small constant: nothing accumulates
    assert peak < early_peak + 2_000_000, (early_peak, peak)


def test_map_keeps_job_order_and_calls_back_for_each() -> None:
    seen: list[int] = []
    with LocalExecutor(2, chunksize=4) as ex:
        assert ex.map(_square, list(range(21)), on_result=lambda i, _: seen.append(i)) == [
            i * i for i in range(21)
        ]
    assert sorted(seen) == list(range(21))


def test_an_exception_in_a_job_propagates() -> None:
    with LocalExecutor(2) as ex, pytest.raises(ValueError):
        list(ex.imap(math.sqrt, [1.0, -1.0, 4.0]))


def test_initializer_runs_in_every_worker_and_once_in_process(tmp_path: Path) -> None:
    marker = tmp_path / "init"
    ex = LocalExecutor(1, initializer=_touch, initargs=(str(marker),))
    assert ex.map(_square, [1, 2]) == [1, 4]
    assert ex.map(_square, [3]) == [9]
    assert marker.read_text().count("x") == 1


def _touch(path: str) -> None:
    with open(path, "a", encoding="utf-8") as f:
        f.write("x")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"workers": 2, "scheduler": "tcp://127.0.0.1:1"}, "--workers"),
        ({"scheduler": "tcp://127.0.0.1:1", "dask_local": 2}, "either"),
        ({"dask_local": 0}, "positive"),
        ({"workers": 0}, "workers"),
    ],
)
def test_make_executor_refuses_conflicting_engines(kwargs, match) -> None:
    with pytest.raises(UsageError, match=match):
        make_executor(**kwargs)


def test_make_executor_names_the_environment_scheduler_in_conflicts(monkeypatch) -> None:
    monkeypatch.setenv("CELLTOOL_SCHEDULER", "tcp://127.0.0.1:1")
    with pytest.raises(UsageError, match="CELLTOOL_SCHEDULER"):
        make_executor(2)
    monkeypatch.setenv("CELLTOOL_SCHEDULER", "  ")
    assert isinstance(make_executor(2), LocalExecutor)


# ------------------------------------------------------------------------------------ no orphans


def _run_tree(tmp_path: Path, body: str) -> subprocess.Popen[str]:
    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent(body), encoding="utf-8")
    return subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _group(pgid: int) -> list[str]:
    out = subprocess.run(["ps", "-o", "pid=,stat=,args=", "-g", str(pgid)], capture_output=True, text=True)
    return [line for line in out.stdout.splitlines() if line.strip() and " Z" not in line]


def _wait_empty(pgid: int, seconds: float) -> list[str]:
    deadline = time.monotonic() + seconds
    left = _group(pgid)
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = _group(pgid)
    return left


def test_workers_exit_when_the_owner_is_killed(tmp_path: Path) -> None:
    proc = _run_tree(
        tmp_path,
        """
        from time import sleep as nap

        from celltool.parallel import LocalExecutor

        if __name__ == "__main__":
            with LocalExecutor(2) as ex:
                for i, _ in ex.imap(nap, range(100)):
                    print(i, flush=True)
        """,
    )
    assert proc.stdout is not None
    proc.stdout.readline()  # the pool runs
    assert len(_group(proc.pid)) >= 3  # the owner, its workers (and the forkserver)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert _wait_empty(proc.pid, 10) == []


def _celltool(tmp_path: Path, args: list[str]) -> subprocess.Popen[str]:
    """``celltool ARGS`` in a new session (its own process group), with a cache under ``tmp_path``."""
    env = dict(os.environ, CELLTOOL_CACHE_DIR=str(tmp_path / "cache"))
    return subprocess.Popen(
        [sys.executable, "-c", "import sys; from celltool.cli.main import main; sys.exit(main())", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=env,
    )


def _metrics_run(tmp_path: Path, out: Path) -> subprocess.Popen[str]:
    args = ["metrics", "--environments", "2", "--seed", "1", "--boxes", "1", "--workers", "2"]
    return _celltool(tmp_path, [*args, "-o", "near-optimal.max_nodes=2", "--out", str(out)])


def _wait_for_workers(pgid: int, n: int = 4, seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while len(_group(pgid)) < n and time.monotonic() < deadline:
        time.sleep(0.2)
    assert len(_group(pgid)) >= n, _group(pgid)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_metrics_run_leaves_no_process_behind(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "study.h5"
    proc = _metrics_run(tmp_path, out)
    _wait_for_workers(proc.pid)
    time.sleep(1.0)
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=30)
    assert _wait_empty(proc.pid, 10) == []
    if sig == signal.SIGTERM:
        assert proc.returncode == 130
        assert "Traceback" not in err
        last = [line for line in err.splitlines() if line.strip()][-1]
        if last == "celltool: interrupted":
            assert not out.exists()  # stopped before its first plan: no empty result file is left
        else:
            assert last.startswith("celltool: interrupted; the ") and last.endswith(
                f"finished so far are in {out}"
            )
            from celltool.results import read_results

            assert len(read_results(out).plans) >= 1  # the file is valid, with what was finished
    else:
        assert proc.returncode == -signal.SIGKILL


def test_ctrl_c_says_interrupted_and_exits_130(tmp_path: Path) -> None:
    # near-optimal at its default settings plans for minutes, so the signal always falls inside planning
    args = ["--no-cache", "plan", "--scenario", "palletization:simple", "--seed", "3", "--boxes", "1"]
    proc = _celltool(tmp_path, [*args, "--planner", "near-optimal"])
    time.sleep(3.0)  # after the imports, inside planning
    try:
        proc.send_signal(signal.SIGINT)
        # the interrupt acts once compiled code in progress returns (a kernel compiling on first use, an
        # LP): on a loaded machine that took more than 30 s once
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130
    assert [line for line in err.splitlines() if line.strip()][-1] == "celltool: interrupted"
    assert "Traceback" not in err

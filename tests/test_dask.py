"""The Dask executor on a real LocalCluster of 2 worker processes, with trivial picklable jobs.

The job functions live at module level so that the worker processes import them from this module.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import signal
import socket
import time

import pytest

from celltool.errors import ClusterError, ExitCode, UsageError
from celltool.parallel.dask import DaskExecutor, _ClosingHeartbeatFilter, check_address

ENV_INIT = "CELLTOOL_TEST_DASK_INIT"


def set_env(value: str) -> None:
    os.environ[ENV_INIT] = value


def square(x: int) -> int:
    return x * x


def slow_square(x: int) -> int:
    time.sleep(0.05)
    return x * x


def where(x: int) -> tuple[int, int, str | None]:
    return x, os.getpid(), os.environ.get(ENV_INIT)


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError(f"job {x} is broken")
    time.sleep(0.02)
    return x


def bad_option(x: int) -> int:
    raise UsageError(f"option {x} is out of range")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_until(predicate, deadline_s: float = 30.0) -> bool:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def _n_tasks(dask_scheduler) -> int:  # runs on the scheduler
    return len(dask_scheduler.tasks)


@pytest.fixture(scope="module")
def executor():
    with DaskExecutor(local_workers=2, initializer=set_env, initargs=("ready",)) as ex:
        yield ex


def test_map_returns_results_in_job_order_and_calls_on_result_for_every_job(executor) -> None:
    seen: list[tuple[int, int]] = []
    out = executor.map(slow_square, range(17), on_result=lambda i, r: seen.append((i, r)))
    assert out == [i * i for i in range(17)]
    assert sorted(seen) == [(i, i * i) for i in range(17)]
    assert executor.map(square, []) == []


def test_imap_yields_every_index_once_and_keeps_the_window_bounded(executor) -> None:
    drawn = 0

    def jobs():
        nonlocal drawn
        for i in range(40):
            drawn += 1
            yield i

    window = 3
    got = []
    for index, value in executor.imap(slow_square, jobs(), window=window):
        # the next job is drawn only after a result came back: never more than `window` in flight
        assert drawn - len(got) <= window
        got.append((index, value))
    assert sorted(got) == [(i, i * i) for i in range(40)]
    assert drawn == 40


def test_the_default_window_follows_the_worker_count(executor) -> None:
    drawn = 0

    def jobs():
        nonlocal drawn
        for i in range(30):
            drawn += 1
            yield i

    it = executor.imap(slow_square, jobs())
    first, _ = next(it)
    assert drawn == 4 * executor.workers == 8
    assert sorted([first] + [i for i, _ in it]) == list(range(30))


def test_every_worker_process_ran_the_initializer(executor) -> None:
    out = executor.map(where, range(12))
    assert [x for x, _, _ in out] == list(range(12))
    assert {env for _, _, env in out} == {"ready"}
    pids = set(executor.worker_pids().values())
    assert len(pids) == 2 and os.getpid() not in pids
    assert {pid for _, pid, _ in out} <= pids


def test_an_exception_in_the_job_function_propagates_and_cancels_the_rest(executor) -> None:
    with pytest.raises(ValueError, match="job 3 is broken"):
        executor.map(fail_on_three, range(20))
    # nothing of that run is left on the scheduler, and the executor still works
    assert _wait_until(lambda: executor.client.run_on_scheduler(_n_tasks) == 0)
    assert executor.map(square, range(5)) == [0, 1, 4, 9, 16]


def test_a_celltool_error_of_a_job_comes_back_with_its_class_and_exit_code(executor) -> None:
    with pytest.raises(UsageError, match="option 0 is out of range") as info:
        executor.map(bad_option, range(1))
    assert info.value.exit_code == ExitCode.USAGE


def test_closing_the_stream_early_cancels_the_jobs_in_flight(executor) -> None:
    it = executor.imap(slow_square, range(100), window=6)
    first = next(it)
    assert first[1] == first[0] ** 2
    it.close()
    assert _wait_until(lambda: executor.client.run_on_scheduler(_n_tasks) == 0)


def test_chunks_give_the_same_results_in_the_same_order() -> None:
    with DaskExecutor(local_workers=2, chunksize=4, dashboard=False) as ex:
        got = list(ex.imap(square, range(23)))
        assert sorted(got) == [(i, i * i) for i in range(23)]
        assert ex.map(square, range(9)) == [i * i for i in range(9)]
        assert ex.describe()["chunksize"] == 4
        assert ex.dashboard_link is None and ex.describe()["dashboard"] is None


def test_describe_names_the_engine_workers_and_scheduler(executor) -> None:
    d = executor.describe()
    assert d["engine"] == "dask" and d["workers"] == 2 and d["local_cluster"] is True
    assert d["address"].startswith("tcp://127.0.0.1:")
    if importlib.util.find_spec("bokeh") is None:  # the dashboard needs bokeh (the extra 'cluster')
        assert d["dashboard"] is None
    else:
        assert d["dashboard"].startswith("http://127.0.0.1:") and d["dashboard"].endswith("/status")


def test_a_second_client_connects_to_the_running_scheduler(executor) -> None:
    with DaskExecutor(executor.address, connect_timeout=10) as other:
        assert other.workers == 2
        assert other.map(square, range(6)) == [0, 1, 4, 9, 16, 25]
        assert other.describe()["local_cluster"] is False


def test_a_killed_worker_costs_only_its_jobs() -> None:
    """SIGKILL one worker process mid-run: its jobs run again elsewhere and every result is there."""
    with DaskExecutor(local_workers=2, initializer=set_env, initargs=("ready",), dashboard=False) as ex:
        victim = next(iter(ex.worker_pids().values()))
        out: dict[int, tuple[int, int, str | None]] = {}
        for n, (index, value) in enumerate(ex.imap(slow_where, range(40))):
            out[index] = value
            if n == 3:
                os.kill(victim, signal.SIGKILL)
        assert sorted(out) == list(range(40))
        assert all(out[i][0] == i for i in out)
        # the restarted worker ran the initializer too
        assert {env for _, _, env in out.values()} == {"ready"}
        assert victim not in ex.worker_pids().values()


def slow_where(x: int) -> tuple[int, int, str | None]:
    time.sleep(0.05)
    return where(x)


def test_an_unreachable_scheduler_is_a_cluster_error() -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ClusterError, match="cannot reach the Dask scheduler at " + address) as info:
        DaskExecutor(address, connect_timeout=1)
    assert info.value.exit_code == ExitCode.CLUSTER == 8


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"address": "tcp://127.0.0.1:1", "local_workers": 2}, "not both"),
        ({}, "scheduler address"),
        ({"local_workers": 0}, "between 1 and"),
        ({"local_workers": True}, "between 1 and"),
        ({"address": "http://example.org"}, "tcp://HOST:PORT"),
        ({"address": "  "}, "empty"),
        ({"local_workers": 1, "chunksize": 0}, "chunk size"),
        ({"local_workers": 1, "connect_timeout": -1}, "connect timeout"),
        ({"local_workers": 1, "connect_timeout": "soon"}, "connect timeout"),
    ],
)
def test_bad_arguments_are_usage_errors(kwargs, match) -> None:
    with pytest.raises(UsageError, match=match):
        DaskExecutor(**kwargs)


@pytest.mark.parametrize(
    ("address", "expected"),
    [
        ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        (" TCP://host:1 ", "tcp://host:1"),
        ("tcp://[::1]:8786", "tcp://[::1]:8786"),
        ("ws://host:8786", "ws://host:8786"),
    ],
)
def test_scheduler_addresses_are_normalized(address, expected) -> None:
    assert check_address(address) == expected


@pytest.mark.parametrize(
    ("address", "match"),
    [
        ("garbage", "port is missing"),
        ("tcp://127.0.0.1", "port is missing"),
        ("tcp://127.0.0.1:notaport", "from 1 to 65535"),
        ("tcp://h:99999", "from 1 to 65535"),
        ("tcp://h:0", "from 1 to 65535"),
        ("inproc://x", "not inproc://"),
        ("tcp://:8786", "a host and a port"),
        ("tcp://h:8786/path", "a host and a port"),
        ("tls://127.0.0.1:1", "no TLS settings"),
    ],
)
def test_malformed_scheduler_addresses_are_usage_errors_at_once(address, match) -> None:
    with pytest.raises(UsageError, match=match):
        check_address(address)
    with pytest.raises(UsageError, match=match):
        DaskExecutor(address)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_closing_stops_the_cluster_whatever_the_connect_timeout() -> None:
    """Stopping a LocalCluster takes seconds (workers first, then the scheduler); bounded by a short
    connect timeout, the stop was cut short and the workers outlived the scheduler (each printing a
    heartbeat traceback when the process ended)."""
    ex = DaskExecutor(local_workers=1, connect_timeout=0.01, dashboard=False)
    cluster = ex._cluster
    pids = list(ex.worker_pids().values())
    ex.close()
    assert cluster.status.name == "closed"
    assert _wait_until(lambda: not any(_alive(pid) for pid in pids), 10.0)


def _heartbeat_filters() -> int:  # runs in a worker
    return sum(
        isinstance(f, _ClosingHeartbeatFilter) for f in logging.getLogger("distributed.worker").filters
    )


def test_a_heartbeat_that_fails_while_a_worker_stops_is_not_printed(executor) -> None:
    """A worker marks itself closing, stops its heartbeat timer and closes its connections: a heartbeat
    still on its way then fails with about 30 lines of traceback (the worker's own stop, not a fault)."""
    from distributed.core import Status

    assert set(executor.client.run(_heartbeat_filters).values()) == {1}

    class Worker:
        status = Status.closing

    worker = Worker()
    keep = _ClosingHeartbeatFilter(worker).filter

    def record(message: str) -> logging.LogRecord:
        return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, message, None, None)

    heartbeat = record("Failed to communicate with scheduler during heartbeat.")
    assert not keep(heartbeat)
    assert keep(record("Compute Failed"))  # other errors of a stopping worker stay
    worker.status = Status.running
    assert keep(heartbeat)  # a running worker that loses its scheduler says so


def test_a_bad_window_is_a_usage_error(executor) -> None:
    with pytest.raises(ValueError, match="window"):
        executor.imap(square, range(3), window=0)


def _profiling() -> bool:
    import dask

    return bool(dask.config.get("distributed.worker.profile.enabled"))


def test_local_workers_run_without_the_statistical_profiler(executor) -> None:
    assert set(executor.client.run(_profiling).values()) == {False}


@pytest.mark.slow
def test_a_separate_scheduler_and_workers_run_jobs_and_a_dead_scheduler_is_a_cluster_error(tmp_path) -> None:
    """``dask scheduler`` and ``dask worker --nthreads 1 --nworkers 2`` as a user starts them; the scheduler
    killed mid-run stops the stream with a ClusterError instead of a hang."""
    import subprocess
    import sys
    from pathlib import Path

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    here = str(Path(__file__).parent)  # the job functions of this module, on every side
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([here, os.environ.get("PYTHONPATH", "")])}
    bindir = Path(sys.executable).parent
    scheduler = subprocess.Popen(
        [str(bindir / "dask"), "scheduler", "--port", str(port), "--no-dashboard", "--host", "127.0.0.1"],
        stderr=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    workers = None
    try:
        ex = None
        deadline = time.monotonic() + 60
        while ex is None:
            try:
                ex = DaskExecutor(address, connect_timeout=2)
            except ClusterError:
                if time.monotonic() > deadline:
                    raise
        workers = subprocess.Popen(
            [str(bindir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "2", "--no-dashboard"],
            stderr=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            env={**env, "CELLTOOL_CACHE_DIR": str(tmp_path / "worker-cache")},
            start_new_session=True,
        )
        with ex:
            ex.client.wait_for_workers(2, timeout=90)
            assert ex.map(square, range(10)) == [i * i for i in range(10)]
            assert ex.describe()["workers"] == 2
            with pytest.raises(ClusterError, match="cancelled|lost"):
                for n, _ in enumerate(ex.imap(slow_square, range(200))):
                    if n == 3:
                        os.kill(scheduler.pid, signal.SIGKILL)
    finally:
        for proc in (scheduler, workers):
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)


def _sigint_ignored() -> bool:
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_local_cluster_workers_leave_ctrl_c_to_the_client(executor) -> None:
    # Ctrl-C reaches the whole process group; the client stops the run and the cluster
    assert set(executor.client.run(_sigint_ignored).values()) == {True}


def test_jobs_carry_the_client_cache_directory_only_on_this_machine(executor) -> None:
    from celltool.parallel import LocalExecutor, worker_cache_directory

    assert worker_cache_directory(LocalExecutor(2), "/data/cache") == "/data/cache"
    assert worker_cache_directory(executor, "/data/cache") == "/data/cache"  # a LocalCluster
    with DaskExecutor(executor.address) as remote:
        assert worker_cache_directory(remote, "/data/cache") is None
        assert worker_cache_directory(remote, None) is None


def test_a_bad_connect_timeout_in_the_environment_names_the_variable(monkeypatch) -> None:
    monkeypatch.setenv("CELLTOOL_CONNECT_TIMEOUT", "soon")
    with pytest.raises(UsageError, match=r"connect timeout \(CELLTOOL_CONNECT_TIMEOUT\) must be"):
        DaskExecutor("tcp://127.0.0.1:1")

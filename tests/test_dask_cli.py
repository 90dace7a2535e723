"""``celltool metrics`` on a real Dask LocalCluster (2 worker processes): the same numbers as the local pool,
also when a worker process is killed during the run; an unreachable scheduler is one line and exit code 8.

The study is tiny: one one-box scene, the 5-axis default composition, the near-optimal reference and the
spline and ompl10 variants with 2 repeats (5 plans) at reduced planner settings; ompl10 connects every
segment with AIT*, whose queries run in processes of their own (the Dask workers are daemonic).
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from cli_fixtures import population_file, study_flags

from celltool.parallel.dask import DaskExecutor
from celltool.robot import DEFAULT_COMPOSITION_5AXIS

SEED = 11
OPTIONS = {
    "near-optimal": {
        "ik": {"n_seeds": 16},
        "max_nodes": 2,
        "vpsto": {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 20},
    },
    "spline": {
        "ik": {"n_seeds": 16},
        "max_nodes": 2,
        "stage1": {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 10},
        "stage2": {"n_via": 4, "n_eval": 30, "pop_size": 12, "max_iter": 20},
    },
    # every connection through AIT* (no direct path), which runs each query in a process of its own:
    # inside a Dask worker, a daemonic process
    "ompl10": {"direct": False, "ik": {"n_seeds": 16}, "max_nodes": 2, "ait": {"iterations": 300}},
}
VARIANTS = ("spline", "ompl10")
N_PLANS = 1 + 2 * len(VARIANTS)
# the metrics that depend on costs only (the time gain T compares wall times, which vary run to run)
COST_METRICS = ("optimality", "robustness", "consistency")


@pytest.fixture(scope="module")
def population(tmp_path_factory) -> str:
    return str(population_file(tmp_path_factory.mktemp("population")))


def _args(population: str, *engine: str, out: str | None = None) -> list[str]:
    args = [
        "--quiet",
        "metrics",
        "--population",
        population,
        "--seed",
        str(SEED),
        "--compositions",
        DEFAULT_COMPOSITION_5AXIS,
        "--variants",
        ",".join(VARIANTS),
        "--repeats",
        "2",
        *study_flags(OPTIONS),
        *engine,
        "--json",
    ]
    return args + (["--out", out] if out else [])


def _plans(data: dict) -> dict[tuple, tuple]:
    return {
        (p["sample"], p["planner"], p["repeat"]): (
            p["status"],
            p["cost"],
            p["segments"],
            p["plan_seed"],
            p["lower_bound"],
        )
        for p in data["plans"]
    }


@pytest.fixture(scope="module")
def baseline(population, tmp_path_factory) -> dict:
    """The study on the local pool in the calling process (--workers 1)."""
    import contextlib
    import io

    from celltool.cli.main import main

    buf = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(buf):
        # module scope runs before the per-test isolation: isolate by hand
        mp.setenv("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD", "1")
        mp.setenv("CELLTOOL_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        for name in ("CELLTOOL_LOAD_PLUGINS", "CELLTOOL_DISABLE_PLUGINS", "CELLTOOL_SCHEDULER"):
            mp.delenv(name, raising=False)
        code = main(_args(population, "--workers", "1"))
    assert code == 0
    data = json.loads(buf.getvalue())
    assert len(data["plans"]) == N_PLANS
    assert {p["planner"] for p in data["plans"] if p["status"] == "ok"} >= set(VARIANTS)
    return data


def _same_numbers(a: dict, b: dict) -> None:
    assert _plans(a) == _plans(b)
    for variant in VARIANTS:
        for name in COST_METRICS:
            assert a["reports"][variant][name] == b["reports"][variant][name]
        assert (
            a["reports"][variant]["summary"]["physical_gap"]
            == b["reports"][variant]["summary"]["physical_gap"]
        )


def test_metrics_on_a_local_dask_cluster_gives_the_local_pool_numbers(
    run_cli, population, baseline, tmp_path
):
    from celltool.results import read_results

    out = tmp_path / "study.h5"
    res = run_cli(_args(population, "--dask-local", "2", out=str(out)))
    assert res.code == 0, res.err
    data = json.loads(res.out)
    _same_numbers(baseline, data)
    stored = read_results(out)
    assert sorted(p.cost for p in stored.plans) == pytest.approx(
        sorted(p["cost"] for p in baseline["plans"]), rel=1e-12
    )


def test_a_worker_killed_during_the_run_changes_nothing(run_cli, population, baseline, tmp_path, monkeypatch):
    """SIGKILL the worker process running a plan right after the first plan came back."""
    from celltool.results import read_results

    imap = DaskExecutor._imap
    killed: list[int] = []

    def killing_imap(self, fn, jobs, window, size):
        for n, item in enumerate(imap(self, fn, jobs, window, size)):
            if n == 0:
                busy = [w for w, keys in self.client.processing().items() if keys]
                assert busy, "no plan in flight to lose"
                pid = self.worker_pids()[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            yield item

    monkeypatch.setattr(DaskExecutor, "_imap", killing_imap)
    out = tmp_path / "study.h5"
    res = run_cli(_args(population, "--dask-local", "2", out=str(out)))
    assert res.code == 0, res.err
    assert len(killed) == 1
    assert "Traceback" not in res.err
    _same_numbers(baseline, json.loads(res.out))
    stored = read_results(out)
    assert len(stored.plans) == N_PLANS
    assert sorted(p.cost for p in stored.plans) == pytest.approx(
        sorted(p["cost"] for p in baseline["plans"]), rel=1e-12
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_unreachable_scheduler_is_one_line_and_exit_code_8(population, tmp_path):
    """A subprocess, so that a hang would fail the test instead of blocking the suite."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    out = tmp_path / "never.h5"
    env = {**os.environ, "CELLTOOL_CONNECT_TIMEOUT": "2"}
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from celltool.cli.main import main; sys.exit(main())",
            *_args(population, "--scheduler", address, out=str(out)),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 8, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"celltool: error: cannot reach the Dask scheduler at {address} within 2 s")
    assert proc.stdout == ""
    assert not out.exists()


def test_the_scheduler_comes_from_the_environment(run_cli, population, monkeypatch):
    address = f"tcp://127.0.0.1:{_free_port()}"
    monkeypatch.setenv("CELLTOOL_SCHEDULER", address)
    monkeypatch.setenv("CELLTOOL_CONNECT_TIMEOUT", "1")
    res = run_cli(_args(population))
    assert res.code == 8
    assert len(res.err_lines) == 1
    assert res.err_lines[0].startswith(
        f"celltool: error: cannot reach the Dask scheduler at {address} within 1 s"
    )


@pytest.mark.parametrize(
    ("engine", "match"),
    [
        (["--scheduler", "http://example.org"], "not of the form tcp://HOST:PORT"),
        (["--dask-local", "0"], "--dask-local"),
        (["--dask-local", "2", "--workers", "2"], "--workers"),
    ],
)
def test_bad_engine_options_are_usage_errors(run_cli, population, engine, match):
    res = run_cli(_args(population, *engine))
    assert res.code == 2
    assert len(res.err_lines) == 1 and match in res.err_lines[0]


def _group(pgid: int) -> list[str]:
    out = subprocess.run(["ps", "-o", "pid=,stat=,args=", "-g", str(pgid)], capture_output=True, text=True)
    return [line for line in out.stdout.splitlines() if line.strip() and " Z" not in line]


def _wait(predicate, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.2)
    return predicate()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL, signal.SIGINT])
def test_a_stopped_client_leaves_a_valid_result_file_and_no_worker_behind(population, tmp_path, sig):
    out = tmp_path / "study.h5"
    # the client pauses after its first commit: the signal comes before the first plan or during the
    # pause, never after the study finished (a loaded machine could otherwise finish it first)
    env = {
        **os.environ,
        "CELLTOOL_CACHE_DIR": str(tmp_path / "cache"),
        "CELLTOOL_FAULT_PAUSE_AFTER_COMMIT": "1",
    }
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from celltool.cli.main import main; sys.exit(main())",
            *_args(population, "--dask-local", "2", out=str(out))[1:],  # not --quiet: wait for the start line
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=env,
    )
    assert proc.stderr is not None
    first = proc.stderr.readline()  # printed once the cluster is up, before the first plan
    assert first.startswith(
        f"celltool: metrics: 1 samples, {N_PLANS} plans, 2 worker(s) on Dask at tcp://"
    ), first
    # the client, its 2 worker processes and multiprocessing's resource tracker
    assert len(_group(proc.pid)) >= 4, _group(proc.pid)
    time.sleep(1.0)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C in a terminal: the client and its worker processes
    else:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert _wait(lambda: _group(proc.pid) == [], 20), _group(proc.pid)
    if sig != signal.SIGKILL:
        assert proc.returncode == 130, err
        assert "Traceback" not in err
        last = [line for line in err.splitlines() if line.strip()][-1]
        if out.exists():  # stopped after a plan was written: the file is readable, with what finished
            from celltool.results import read_results

            assert last.startswith("celltool: interrupted; the ") and str(out) in last
            read_results(out)
        else:  # stopped before the first plan: no empty result file is left
            assert last == "celltool: interrupted"
    else:
        assert proc.returncode == -signal.SIGKILL


def test_short_dask_sessions_end_without_a_traceback_or_a_dead_dashboard_link(tmp_path):
    """Two short eliminations on a LocalCluster, with a connect timeout far below the seconds a cluster
    takes to stop: the stop was bounded by it, so on a loaded machine (about 1 run in 8) the workers
    outlived the scheduler and printed a heartbeat traceback. The dashboard link is printed only when
    bokeh, which serves it, is installed."""
    has_bokeh = importlib.util.find_spec("bokeh") is not None
    env = {**os.environ, "CELLTOOL_CACHE_DIR": str(tmp_path / "cache"), "CELLTOOL_CONNECT_TIMEOUT": "0.05"}
    args = [
        "eliminate",
        "--scenario",
        "palletization:simple",
        "--seed",
        "0",
        "--boxes",
        "1",
        "--range",
        "0:1",
    ]
    for _ in range(2):
        proc = subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from celltool.cli.main import main; sys.exit(main())",
                *args,
                "--criteria",
                "motors",
                "--dask-local",
                "1",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert proc.returncode == 3, proc.stderr  # the one composition has no motion: exit 3, a clean end
        assert "Traceback" not in proc.stderr and "heartbeat" not in proc.stderr, proc.stderr
        lines = proc.stderr.splitlines()
        assert all(line.startswith("celltool: ") for line in lines), proc.stderr
        assert any(line.startswith("celltool: eliminate: dashboard http") for line in lines) == has_bokeh


def test_tls_with_settings_to_an_unreachable_scheduler_is_exit_code_8(
    run_cli, population, tmp_path, monkeypatch
):
    """With Dask's TLS settings a tls:// address is tried (exit 8 when nothing answers); without them it
    is a usage error at once (tests/test_bad_input.py)."""
    import dask

    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-subj",
            "/CN=localhost",
            "-keyout",
            str(tmp_path / "key.pem"),
            "-out",
            str(tmp_path / "cert.pem"),
        ],
        check=True,
        capture_output=True,
    )
    tls = {
        "distributed.comm.tls.ca-file": str(tmp_path / "cert.pem"),
        "distributed.comm.tls.client.cert": str(tmp_path / "cert.pem"),
        "distributed.comm.tls.client.key": str(tmp_path / "key.pem"),
    }
    monkeypatch.setenv("CELLTOOL_CONNECT_TIMEOUT", "1")
    with dask.config.set(tls):
        res = run_cli(_args(population, "--scheduler", "tls://127.0.0.1:1"))
    assert res.code == 8, res.err
    assert len(res.err_lines) == 1
    assert res.err_lines[0].startswith(
        "celltool: error: cannot reach the Dask scheduler at tls://127.0.0.1:1"
    )

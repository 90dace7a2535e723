"""A Dask distributed executor: the streaming executor protocol on many cores and many machines.

:class:`DaskExecutor` runs celltool jobs on a Dask ``distributed`` cluster behind the same protocol as
the local pool (:class:`celltool.parallel.LocalExecutor`):

- :meth:`DaskExecutor.imap` draws jobs lazily from an iterable, keeps at most ``window`` of them in
  flight (default ``4 * workers``, re-read from the scheduler as workers join or leave) and yields
  ``(job index, result)`` as each finishes, so the client's memory does not grow with the number of jobs;
- :meth:`DaskExecutor.map` returns the results in job order on top of it.

Two ways to get a cluster:

- ``DaskExecutor(local_workers=N)`` starts a :class:`distributed.LocalCluster` of N worker processes on
  this machine (one thread each), for trying the cluster path without a cluster;
- ``DaskExecutor("tcp://HOST:8786")`` connects to a running scheduler (``dask scheduler``, or a
  dask-jobqueue cluster) within ``connect_timeout`` seconds, or raises
  :class:`celltool.errors.ClusterError` (exit code 8).

Worker state: every worker process keeps its own robot models, collision checkers and plugin manager
(the evaluation service caches them per process). The ``initializer`` runs once in every worker process
through a :class:`distributed.diagnostics.plugin.WorkerPlugin`, also in workers that join later or are
restarted after a crash. Jobs run one at a time per worker process (a process-wide lock), so a worker
started with more than one thread stays correct; start workers with ``--nthreads 1``.

Faults: a worker that dies (killed, out of memory) loses only the jobs it was running; the scheduler runs
them again on other workers (up to ``distributed.scheduler.allowed-failures`` times, 3 by default, after
which the job is reported as a :class:`~celltool.errors.ClusterError`). An exception raised by the job
function itself is a bug (job-level failures are outcomes, not exceptions): it propagates to the caller
with its remote traceback and the jobs still in flight are cancelled.

Determinism: the executor hands out no random numbers; each job carries its seed, so results do not
depend on the number of workers, the machine a job runs on, or a job being run again after a crash.

This module imports ``distributed``; :func:`celltool.parallel.make_executor` imports it only when a
Dask executor is asked for.
"""

from __future__ import annotations

import functools
import itertools
import logging
import os
import signal
import threading
import time
import uuid
import weakref
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

import dask
import distributed
from distributed.diagnostics.plugin import WorkerPlugin

from celltool.errors import ClusterError, UsageError
from celltool.parallel.base import check_window, default_window, ordered_map

J = TypeVar("J")
R = TypeVar("R")

#: Default bound on connecting to a scheduler or starting a LocalCluster [s].
DEFAULT_CONNECT_TIMEOUT = 5.0
#: Environment variable overriding :data:`DEFAULT_CONNECT_TIMEOUT` (seconds).
ENV_CONNECT_TIMEOUT = "CELLTOOL_CONNECT_TIMEOUT"
#: Bound on starting a LocalCluster and its worker processes (they import the motion core) [s].
LOCAL_START_TIMEOUT = 120.0
#: Bound on stopping a LocalCluster: its nannies stop their worker processes one by one, then the
#: scheduler stops [s]. About 2 s on an idle machine, several times that on a loaded one; a stop cut
#: short leaves the workers running after the scheduler, and each prints a heartbeat traceback.
LOCAL_STOP_TIMEOUT = 60.0

#: Largest accepted number of LocalCluster workers.
MAX_LOCAL_WORKERS = 256

#: Seconds between two reads of the worker count while jobs stream (the default window follows it).
_REFRESH_S = 1.0

#: One celltool job at a time per worker process, whatever the worker's thread count.
_JOB_LOCK = threading.Lock()


def _run(fn: Callable[[Any], Any], job: Any) -> Any:
    """Run one job inside a worker process (serialized per process)."""
    with _JOB_LOCK:
        return fn(job)


def _run_chunk(fn: Callable[[Any], Any], chunk: list[Any]) -> list[Any]:
    """Run a chunk of jobs inside a worker process (serialized per process)."""
    with _JOB_LOCK:
        return [fn(job) for job in chunk]


def _has_bokeh() -> bool:
    """Whether bokeh, which Dask's dashboard needs, is installed in this process's environment."""
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def _worker_pid() -> int:
    return os.getpid()


class _ClosingHeartbeatFilter(logging.Filter):
    """Drops the "Failed to communicate with scheduler during heartbeat" error (about 30 lines with its
    traceback) of a worker that is stopping: a heartbeat still on its way when the worker closes its
    connections fails, which is part of stopping, not a fault. While the worker runs, the error stays."""

    STOPPING = ("stopping", "stopped", "closing", "closing_gracefully", "closed", "failed")

    def __init__(self, worker: Any) -> None:
        super().__init__()
        self._worker = weakref.ref(worker)

    def filter(self, record: logging.LogRecord) -> bool:
        if "during heartbeat" not in str(record.msg):
            return True
        worker = self._worker()
        status = getattr(getattr(worker, "status", None), "name", "")
        return worker is not None and status not in self.STOPPING


class CelltoolInitializer(WorkerPlugin):  # type: ignore[misc]
    """Run ``initializer(*initargs)`` once in every worker process, also in workers that join later or
    are restarted after a crash (the scheduler keeps the plugin and hands it to every new worker).

    With ``ignore_interrupt`` (the worker processes of a LocalCluster this executor started) the worker
    ignores SIGINT: Ctrl-C in a terminal reaches the whole process group, and the client decides what
    happens to the run (it stops the cluster), as with the local pool.
    """

    name = "celltool-initializer"

    def __init__(
        self,
        initializer: Callable[..., Any] | None,
        initargs: tuple[Any, ...] = (),
        *,
        ignore_interrupt: bool = False,
    ) -> None:
        self.initializer = initializer
        self.initargs = tuple(initargs)
        self.ignore_interrupt = ignore_interrupt

    def setup(self, worker: Any) -> None:
        if self.ignore_interrupt and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        if self.ignore_interrupt:
            logging.getLogger("distributed.worker").addFilter(_ClosingHeartbeatFilter(worker))
        if self.initializer is not None:
            self.initializer(*self.initargs)


#: Transports celltool connects over (Dask's built-in ones that reach another machine by HOST:PORT).
SCHEMES = ("tcp", "tls", "ws", "wss")
#: Transports that need Dask's TLS settings (``distributed.comm.tls.*``).
_TLS_SCHEMES = ("tls", "wss")


def check_address(address: str) -> str:
    """The scheduler address ``address`` in Dask's form ``SCHEME://HOST:PORT``, checked at once.

    ``HOST:PORT`` means ``tcp://HOST:PORT``; IPv6 hosts go in brackets (``tcp://[::1]:8786``). A TLS
    address (``tls://``, ``wss://``) needs Dask's TLS settings (``distributed.comm.tls.ca-file``, the
    client certificate and key, e.g. through ``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``).

    Raises:
        UsageError: an empty or malformed address, another transport (``inproc://`` reaches only this
            process), a port outside 1-65535, or TLS without its settings.
    """
    from urllib.parse import urlsplit

    text = address.strip()
    if not text:
        raise UsageError("the scheduler address is empty (expected tcp://HOST:PORT)")
    if "://" not in text:
        text = "tcp://" + text
    scheme = text.partition("://")[0].lower()

    def malformed(reason: str) -> UsageError:
        form = f"{scheme}://HOST:PORT" if scheme in SCHEMES else "tcp://HOST:PORT"
        return UsageError(f"scheduler address {address!r} is not of the form {form}: {reason}")

    if scheme not in SCHEMES:
        raise malformed(f"celltool connects over {', '.join(SCHEMES)}, not {scheme}://")
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = -1
    if not parts.hostname or parts.path or parts.query or parts.fragment or parts.username:
        raise malformed("give a host and a port, nothing else")
    if port is None:
        raise malformed("the port is missing")
    if not 1 <= port <= 65535:
        raise malformed("the port must be a number from 1 to 65535")
    if scheme in _TLS_SCHEMES and not _tls_configured():
        raise UsageError(
            f"scheduler address {address!r} uses TLS, but Dask has no TLS settings for the client "
            "(distributed.comm.tls.ca-file, client.cert and client.key; see docs/cluster.md)"
        )
    return f"{scheme}://{parts.netloc}"


def _tls_configured() -> bool:
    """Whether Dask's configuration gives the client a TLS context (``distributed.Security``)."""
    try:
        args = distributed.Security().get_connection_args("client")
    except Exception:  # unreadable certificate files: the connection would fail the same way
        return False
    return args.get("ssl_context") is not None


class DaskExecutor:
    """The executor protocol on a Dask distributed cluster.

    Args:
        address: the scheduler (``tcp://HOST:8786``; ``HOST:PORT`` means tcp); None starts a LocalCluster
            of ``local_workers`` processes on this machine.
        local_workers: worker processes of the LocalCluster (with ``address=None``); 1 thread each.
        initializer: a picklable function run as ``initializer(*initargs)`` once in every worker process
            (warms the worker state: plugin manager, robot models, checkers).
        initargs: its arguments.
        connect_timeout: bound on connecting to the scheduler [s] (default ``CELLTOOL_CONNECT_TIMEOUT``,
            else 5 s). A LocalCluster gets :data:`LOCAL_START_TIMEOUT` to start.
        chunksize: jobs sent in one Dask task (default 1). Cheap work is batched by the caller (a job is
            a block of compositions); a larger chunk only pays off for jobs of a few milliseconds.
        dashboard: serve the LocalCluster's dashboard on a free port when bokeh is installed (its link is
            :attr:`dashboard_link`).

    Raises:
        UsageError: both or neither of address and local_workers, or values out of range.
        ClusterError: the scheduler cannot be reached within ``connect_timeout``, or the LocalCluster
            does not start.
    """

    engine = "dask"

    def __init__(
        self,
        address: str | None = None,
        *,
        local_workers: int | None = None,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple[Any, ...] = (),
        connect_timeout: float | None = None,
        chunksize: int = 1,
        dashboard: bool = True,
    ) -> None:
        if address is not None and local_workers is not None:
            raise UsageError("give either a scheduler address or a number of local Dask workers, not both")
        if address is None and local_workers is None:
            raise UsageError("give a scheduler address (tcp://HOST:PORT) or a number of local Dask workers")
        if local_workers is not None and (
            isinstance(local_workers, bool)
            or not isinstance(local_workers, int)
            or not 1 <= local_workers <= MAX_LOCAL_WORKERS
        ):
            raise UsageError(
                f"the number of local Dask workers must be an integer between 1 and {MAX_LOCAL_WORKERS}, "
                f"not {local_workers!r}"
            )
        if isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1:
            raise UsageError(f"the chunk size must be a positive integer, not {chunksize!r}")
        given: Any = connect_timeout
        source = ""
        if given is None:
            given = os.environ.get(ENV_CONNECT_TIMEOUT, "").strip() or DEFAULT_CONNECT_TIMEOUT
            source = f" ({ENV_CONNECT_TIMEOUT})" if os.environ.get(ENV_CONNECT_TIMEOUT, "").strip() else ""
        try:
            timeout = float(given)
        except (TypeError, ValueError):
            timeout = float("nan")
        if not timeout > 0 or timeout == float("inf"):
            raise UsageError(
                f"the connect timeout{source} must be a positive number of seconds, not {given!r}"
            )
        self.address = None if address is None else check_address(address)
        self.local_workers = local_workers
        self.chunksize = chunksize
        self.connect_timeout = timeout
        # the dashboard needs bokeh where the scheduler runs: here for a LocalCluster, asked of a
        # remote scheduler once connected (it serves a "please install bokeh" page without it)
        dashboard = dashboard and _has_bokeh()
        self._dashboard = dashboard
        self._cluster: Any = None
        self._client: Any = None
        self._run_ids = itertools.count()
        self._token = uuid.uuid4().hex[:8]
        self._distributed = distributed
        if self.address is None:
            self._start_local(int(local_workers or 1), dashboard)
        else:
            self._connect(self.address)
            self._dashboard = self._scheduler_has_bokeh()
        if initializer is not None or self.local_workers is not None:
            plugin = CelltoolInitializer(
                initializer, tuple(initargs), ignore_interrupt=self.local_workers is not None
            )
            try:
                self.client.register_plugin(plugin)
            except BaseException:
                self.close()
                raise
        self.workers = self._count_workers() or (local_workers or 1)
        self._counted_at = time.monotonic()

    # ------------------------------------------------------------------ cluster life

    def _new_local_cluster(self, n: int, dashboard: bool, wait: float) -> Any:
        return self._distributed.LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            # a free port: the scheduler's HTTP server (dashboard or not) never collides with another
            dashboard_address=":0",
            scheduler_kwargs=None if dashboard else {"dashboard": False},
            scheduler_port=0,
            silence_logs=logging.ERROR,
            timeout=wait,
        )

    def _start_local(self, n: int, dashboard: bool) -> None:
        distributed = self._distributed
        wait = max(self.connect_timeout, LOCAL_START_TIMEOUT)
        from distributed.deploy.spec import SpecCluster

        before = set(SpecCluster._instances)
        try:
            # no statistical profiler in the workers: it samples every thread's stack every 10 ms and
            # costs a planner a fifth of its CPU time on a loaded machine (the nannies hand this
            # configuration to every worker process, restarted ones too)
            with dask.config.set({"distributed.worker.profile.enabled": False}):
                self._cluster = self._new_local_cluster(n, dashboard, wait)
            self._client = distributed.Client(self._cluster, set_as_default=False, timeout=wait)
            self._client.wait_for_workers(n, timeout=wait)
        except KeyboardInterrupt:
            # Ctrl-C or SIGTERM while the cluster starts: stop what has started, then let it through
            self.close()
            self._close_half_started(before)
            raise
        except Exception as exc:
            self.close()
            self._close_half_started(before)
            raise ClusterError(f"the local Dask cluster of {n} worker(s) did not start: {exc}") from exc
        self.address = self._cluster.scheduler_address

    @staticmethod
    def _close_half_started(before: set[Any]) -> None:
        """Close a LocalCluster whose constructor was interrupted (it never reached this executor), so
        that distributed's exit handler does not fail on it."""
        from distributed.deploy.spec import SpecCluster

        for cluster in set(SpecCluster._instances) - before:
            try:
                cluster.close(timeout=10)
            except BaseException:  # a cluster stopped half-way cannot always close cleanly
                pass
            SpecCluster._instances.discard(cluster)

    def _connect(self, address: str) -> None:
        distributed = self._distributed
        try:
            self._client = distributed.Client(address, timeout=self.connect_timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ClusterError(
                f"cannot reach the Dask scheduler at {address} within {self.connect_timeout:g} s ({detail})"
            ) from exc

    @property
    def client(self) -> Any:
        """The :class:`distributed.Client` (for diagnostics, e.g. ``client.run``)."""
        if self._client is None:
            raise ClusterError("the Dask executor is closed")
        return self._client

    @property
    def dashboard_link(self) -> str | None:
        """The scheduler's dashboard URL, or None when the scheduler serves none (bokeh is missing where
        it runs, or it was started without a dashboard)."""
        if self._client is None or not self._dashboard:
            return None
        try:
            link = self._client.dashboard_link
        except Exception:
            return None
        return str(link) if link else None

    def _scheduler_has_bokeh(self) -> bool:
        """Whether the connected scheduler can serve the dashboard (bokeh is importable there); True
        when the scheduler does not say (it may refuse to run functions)."""
        try:
            return bool(self.client.run_on_scheduler(_has_bokeh))
        except Exception:
            return True

    def _count_workers(self) -> int:
        """Worker processes known to the scheduler now (0 on an empty cluster)."""
        try:
            return len(self.client.nthreads())
        except (OSError, TimeoutError):
            return 0

    def worker_pids(self) -> dict[str, int]:
        """``{worker address: process id}`` of every worker (for diagnostics and fault tests)."""
        return {str(k): int(v) for k, v in self.client.run(_worker_pid).items()}

    def close(self) -> None:
        """Cancel what is left, disconnect, and stop the LocalCluster if this executor started one.

        The client goes first (the scheduler forgets its jobs), then the LocalCluster, which stops its
        workers before its scheduler, within :data:`LOCAL_STOP_TIMEOUT` (bounded by the connect timeout,
        the stop was cut short and workers outlived the scheduler). A worker stopped while a heartbeat
        is on its way closes that connection itself; :class:`CelltoolInitializer` keeps the failure of
        such a heartbeat out of the output.
        """
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            try:
                client.close(timeout=self.connect_timeout if cluster is None else LOCAL_STOP_TIMEOUT)
            except Exception:  # closing a client whose scheduler is gone
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=LOCAL_STOP_TIMEOUT)
            except Exception:
                pass

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # a forgotten executor must not leave worker processes behind
        if getattr(self, "_client", None) is not None or getattr(self, "_cluster", None) is not None:
            try:
                self.close()
            except Exception:
                pass

    def describe(self) -> dict[str, Any]:
        """``{"engine": "dask", "workers": n, "scheduler": address, ...}`` for result files and logs."""
        n = self._count_workers() if self._client is not None else self.workers
        return {
            "engine": "dask",
            "workers": n or self.workers,
            "address": self.address,
            "local_cluster": self.local_workers is not None,
            "local_workers": self.local_workers,
            "dashboard": self.dashboard_link,
            "chunksize": self.chunksize,
            "distributed_version": str(getattr(self._distributed, "__version__", "")),
        }

    # ------------------------------------------------------------------ jobs

    def _window(self, window: int | None, size: int) -> int:
        if window is not None:
            return window
        now = time.monotonic()
        if now - self._counted_at >= _REFRESH_S:
            self.workers = self._count_workers() or self.workers
            self._counted_at = now
        return default_window(self.workers) * size

    def imap(
        self,
        fn: Callable[[J], R],
        jobs: Iterable[J],
        *,
        window: int | None = None,
        chunksize: int | None = None,
    ) -> Iterator[tuple[int, R]]:
        """Yield ``(job index, fn(job))`` in completion order.

        Args:
            fn: a module-level (picklable) function of one job, importable on the workers.
            jobs: the picklable jobs, drawn lazily.
            window: most jobs in flight (default: 4 tasks per worker, following the worker count).
            chunksize: jobs per Dask task for this call (default: the executor's ``chunksize``).

        An exception raised by ``fn`` propagates (the jobs in flight are cancelled); so does closing the
        generator early. A job lost on more workers than the scheduler allows raises
        :class:`~celltool.errors.ClusterError`.
        """
        if window is not None:
            check_window(window, self.workers)
        if chunksize is not None and (
            isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1
        ):
            raise UsageError(f"the chunk size must be a positive integer, not {chunksize!r}")
        return self._imap(fn, jobs, window, chunksize or self.chunksize)

    def _imap(
        self, fn: Callable[[J], R], jobs: Iterable[J], window: int | None, size: int
    ) -> Iterator[tuple[int, R]]:
        distributed = self._distributed
        client = self.client
        name = getattr(fn, "__name__", "job").replace("-", "_")
        prefix = f"celltool_{name}-{self._token}{next(self._run_ids)}"
        source = enumerate(jobs)
        # results are gathered on the client's event loop as they finish (no round trip per result)
        pending = distributed.as_completed(loop=client.loop, with_results=True, raise_errors=False)
        starts: dict[Any, int] = {}
        in_flight = 0
        exhausted = False
        run_one = functools.partial(_run, fn)
        run_chunk = functools.partial(_run_chunk, fn)

        def refill() -> None:
            """Draw jobs up to the window and submit them in one call (one scheduler message)."""
            nonlocal in_flight, exhausted
            chunks: list[list[tuple[int, Any]]] = []
            limit = self._window(window, size)
            while not exhausted and in_flight < limit:
                chunk = list(itertools.islice(source, size))
                if not chunk:
                    exhausted = True
                    break
                chunks.append(chunk)
                in_flight += len(chunk)
            if not chunks:
                return
            keys = [f"{prefix}-{chunk[0][0]}" for chunk in chunks]
            try:
                if size == 1:
                    futures = client.map(run_one, [c[0][1] for c in chunks], key=keys, pure=False)
                else:
                    futures = client.map(
                        run_chunk, [[job for _, job in c] for c in chunks], key=keys, pure=False
                    )
            except (RuntimeError, OSError, TimeoutError) as exc:
                # the scheduler unpickles every task: it needs the same celltool installation
                detail = " ".join(str(exc).split()[:12])
                raise ClusterError(
                    f"the Dask scheduler at {self.address} did not take the jobs ({detail}); run the "
                    "scheduler and the workers in an environment with the same celltool and plugins"
                ) from exc
            for chunk, future in zip(chunks, futures, strict=True):
                starts[future] = chunk[0][0]
            pending.update(futures)

        try:
            refill()
            while starts:
                # every result that is back, then one submission for the freed slots
                for future, value in pending.next_batch(block=True):
                    start = starts[future]
                    try:
                        if future.status != "finished":
                            future.result()  # raises the job's exception with its remote traceback
                    except distributed.KilledWorker as exc:
                        raise ClusterError(
                            f"job {start} was lost with every worker that ran it ({exc}); "
                            "does it crash or exhaust the memory of its worker?"
                        ) from exc
                    except distributed.client.FutureCancelledError as exc:
                        raise ClusterError(f"job {start} was cancelled by the Dask cluster ({exc})") from exc
                    del starts[future], future
                    values = [value] if size == 1 else value
                    for offset, item in enumerate(values):
                        in_flight -= 1
                        yield start + offset, item
                refill()
        finally:
            if starts:
                try:
                    client.cancel(list(starts), force=True)
                except Exception:  # the client may be closing already
                    pass
                starts.clear()
            pending.clear()

    def map(
        self,
        fn: Callable[[J], R],
        jobs: Iterable[J],
        *,
        on_result: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        """Run ``fn(job)`` for every job; return the results in job order.

        ``on_result(index, result)`` is called in the calling process as each job finishes (completion
        order), for progress display and incremental writing.
        """
        return ordered_map(self, fn, jobs, on_result=on_result)

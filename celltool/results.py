"""HDF5 result files: a writer that keeps every finished record on disk, and a reader.

Layout (schema version :data:`SCHEMA_VERSION`; units SI: s, rad, rad/s, rad/s^2)::

    /                         attrs: format="celltool-results", schema_version, celltool_version,
                                     command (the command line), request (JSON), plugins (JSON list of
                                     {kind, name, version, origin, plugin}), created (ISO 8601, UTC)
    /inputs/scene             scalar string dataset: the scene JSON
    /inputs/robot             scalar string dataset: the robot description JSON
    /plans/0000, /plans/0001  one group per plan, attrs: planner, planner_version, options (JSON),
                                     seed (int, -1 when none), status, cost [s], wall_time_s [s],
                                     stats (JSON), message, complete (True, written last)
        segments              (n_seg,) segment durations [s]
        waypoints             (n_p, nq) joint values at the task poses [rad] (absent when none)
        trajectory/t          (n,) sample times [s], from 0
        trajectory/q          (n, nq) joint angles [rad]
        trajectory/qd         (n, nq) joint velocities [rad/s]
        trajectory/qdd        (n, nq) joint accelerations [rad/s^2]
        trajectory/segment_start  (n_seg,) index into t of each segment's first sample

Durability: the writer opens, writes and closes the file for every call, and ``add_plan`` returns
only after the record is complete and the file closed. A process killed later (even with SIGKILL)
leaves a readable file with every record added before; a record being written at the moment of the
kill lacks its ``complete`` flag and is skipped by the reader (listed in ``ResultFile.incomplete``).

An existing file is never overwritten unless ``overwrite=True``, so no results are lost by accident.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import ResultFileError, UsageError
from celltool.fileio import check_output, display, exists_message
from celltool.hashing import canonical_json

#: The result file schema version written; the reader accepts this version only.
SCHEMA_VERSION = 1

#: The ``format`` root attribute that marks a celltool result file.
FORMAT_NAME = "celltool-results"

_TRAJECTORY_FIELDS = ("t", "q", "qd", "qdd", "segment_start")

#: Testing hook of every writer that commits to a result file (eliminations, optimizations, studies): with
#: ``CELLTOOL_FAULT_PAUSE_AFTER_COMMIT=k`` the process sleeps right after its k-th commit, so that a test can
#: signal or kill it at a known point, never after the run finished.
ENV_PAUSE_AFTER_COMMIT = "CELLTOOL_FAULT_PAUSE_AFTER_COMMIT"


def pause_after_commit(commits: int) -> None:
    """The injected pause (tests only): sleep for good when ``commits`` is the k of
    :data:`ENV_PAUSE_AFTER_COMMIT`; return at once otherwise."""
    raw = os.environ.get(ENV_PAUSE_AFTER_COMMIT, "").strip()
    if raw.isdigit() and commits == int(raw):
        import time

        while True:  # the test signals or kills the process
            time.sleep(60)


@dataclass
class PlanRecord:
    """One plan as stored in a result file.

    Attributes:
        planner: planner name.
        planner_version: planner version.
        options: the planner options (JSON-able dict).
        seed: the seed the plan was made with, or None.
        status: a :class:`celltool.api.Status` value (``"ok"``, ``"no solution"``).
        cost: total motion duration [s] (inf without a motion).
        wall_time_s: planning wall time [s].
        stats: planner figures (JSON-able dict).
        message: why no motion was found, or "".
        segments: (n_seg,) segment durations [s].
        waypoints: (n_p, nq) joint values at the task poses [rad], or None.
        t: (n,) sample times [s], or None without a trajectory.
        q: (n, nq) joint angles [rad], or None.
        qd: (n, nq) joint velocities [rad/s], or None.
        qdd: (n, nq) joint accelerations [rad/s^2], or None.
        segment_start: (n_seg,) index into ``t`` of each segment's first sample, or None.
        name: the group name in the file (``"0003"``), set by the writer and the reader.
    """

    planner: str
    planner_version: str
    options: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    status: str = "ok"
    cost: float = math.inf
    wall_time_s: float = 0.0
    stats: dict[str, Any] = field(default_factory=dict)
    message: str = ""
    segments: np.ndarray = field(default_factory=lambda: np.zeros(0))
    waypoints: np.ndarray | None = None
    t: np.ndarray | None = None
    q: np.ndarray | None = None
    qd: np.ndarray | None = None
    qdd: np.ndarray | None = None
    segment_start: np.ndarray | None = None
    name: str = ""

    @property
    def has_trajectory(self) -> bool:
        return self.t is not None

    @classmethod
    def from_result(
        cls,
        result: Any,
        *,
        planner: str,
        planner_version: str,
        options: Any = None,
        seed: int | None = None,
        wall_time_s: float = 0.0,
        dt: float = 0.01,
    ) -> PlanRecord:
        """A record of a :class:`celltool.api.MotionResult`, its trajectory sampled every <= ``dt``.

        Args:
            result: the planner's MotionResult.
            planner: planner name.
            planner_version: planner version.
            options: the planner options (an Options model or a dict).
            seed: the seed of the plan.
            wall_time_s: planning wall time [s].
            dt: largest sampling step of the trajectory [s].
        """
        status = getattr(result.status, "value", result.status)
        segments = np.asarray(result.segments, dtype=float).reshape(-1)
        record = cls(
            planner=planner,
            planner_version=planner_version,
            options=json.loads(canonical_json(options if options is not None else {})),
            seed=seed,
            status=str(status),
            cost=float(result.cost),
            wall_time_s=float(wall_time_s),
            stats=json.loads(canonical_json(result.stats or {})),
            message=str(result.message or ""),
            segments=segments,
            waypoints=None if result.waypoints is None else np.asarray(result.waypoints, dtype=float),
        )
        if result.trajectory is not None:
            record.t, record.q, record.qd, record.qdd, record.segment_start = sample_trajectory(
                result.trajectory, segments, dt=dt
            )
        return record


def sample_trajectory(
    trajectory: Any, segments: Sequence[float] | np.ndarray, *, dt: float = 0.01
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample a trajectory on a grid that starts every segment exactly at its start time.

    Args:
        trajectory: an object with ``duration`` [s] and ``sample(t) -> (q, qd, qdd)``, each
            (len(t), nq).
        segments: (n_seg,) segment durations [s]; their sum should equal the duration. Empty means
            one segment spanning the whole trajectory.
        dt: largest step between samples [s] (> 0).

    Returns:
        ``t`` (n,), ``q``, ``qd``, ``qdd`` (n, nq), and ``segment_start`` (n_seg,) indices into t.
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    duration = float(trajectory.duration)
    durations = np.asarray(segments, dtype=float).reshape(-1)
    if durations.size == 0 or not np.all(np.isfinite(durations)):
        durations = np.array([duration])
    bounds = np.concatenate([[0.0], np.cumsum(durations)])
    bounds[-1] = duration
    pieces = []
    starts = []
    count = 0
    for k in range(durations.size):
        t0, t1 = bounds[k], max(bounds[k + 1], bounds[k])
        n = max(1, int(math.ceil((t1 - t0) / dt)))
        pieces.append(t0 + (t1 - t0) * np.arange(n) / n)
        starts.append(count)
        count += n
    pieces.append(np.array([duration]))
    t = np.concatenate(pieces)
    q, qd, qdd = (np.asarray(a, dtype=float) for a in trajectory.sample(t))
    return t, q, qd, qdd, np.asarray(starts, dtype=np.int64)


@dataclass
class ResultFile:
    """The contents of a result file.

    Attributes:
        path: the file.
        attrs: the root attributes (``request`` and ``plugins`` decoded from JSON).
        inputs: ``{"scene": dict, "robot": dict}`` (each present when written).
        plans: the complete plan records, in order.
        incomplete: names of plan groups whose writing was interrupted (skipped).
    """

    path: Path
    attrs: dict[str, Any]
    inputs: dict[str, Any]
    plans: list[PlanRecord]
    incomplete: list[str] = field(default_factory=list)

    @property
    def schema_version(self) -> int:
        return int(self.attrs["schema_version"])


def _h5py() -> Any:
    import h5py

    return h5py


class ResultWriter:
    """Writes a result file record by record; use it as a context manager.

    Args:
        path: the HDF5 file to create.
        command: the command line (a string, or argv as a list that is shell-quoted).
        request: the resolved request (JSON-able dict) the results answer.
        plugins: component provenance (e.g. ``pm.provenance()``), stored as JSON.
        overwrite: replace an existing file; without it an existing file is an error.
        make_parents: create missing parent directories (the command line never does: a missing
            directory there is a typo).

    Raises:
        UsageError: ``path`` exists and ``overwrite`` is False.
        ResultFileError: the file cannot be created.

    Example::

        with ResultWriter("run.h5", command=sys.argv, request=req) as out:
            out.write_inputs(scene=scene.to_dict(), robot=robot.description)
            out.add_plan(PlanRecord.from_result(result, planner="spline", planner_version="1"))
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        command: str | Sequence[str],
        request: Mapping[str, Any],
        plugins: Sequence[Mapping[str, Any]] | None = None,
        overwrite: bool = False,
        make_parents: bool = False,
    ) -> None:
        self.path = Path(path)
        self.command = command if isinstance(command, str) else shlex.join(str(c) for c in command)
        self.request_json = canonical_json(dict(request))
        self.plugins_json = canonical_json([dict(p) for p in plugins or []])
        self.overwrite = overwrite
        self._make_parents = make_parents
        self._count = 0
        self._created = False
        self._lock_fd: int | None = None
        self._created_new = False

    def __enter__(self) -> ResultWriter:
        self.create()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the file (the lock that keeps another run from writing to it); idempotent."""
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def __del__(self) -> None:
        self.close()

    def abandon(self) -> None:
        """Remove the file again if this writer created it new and stored no plan in it (a run that
        failed or was interrupted before its first plan); then release it."""
        if self._created and self._count == 0 and self._created_new:
            with contextlib.suppress(OSError):
                self.path.unlink()
        self.close()

    def _lock(self) -> None:
        """Create (or, with ``overwrite``, take over) the file and hold a lock on it for this writer.

        Without ``overwrite`` the file is created with O_EXCL: of two runs racing for one name exactly
        one gets it, the other fails at once. The lock (``flock``, released when the process ends, also
        on SIGKILL) keeps a second run with ``overwrite`` from truncating a file another run is still
        writing: taking over needs an exclusive lock, a writer holds a shared one while it runs (so
        HDF5 readers, which take shared locks, can still read the finished records).
        """
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
            self._created_new = True
        except FileExistsError:
            if not self.overwrite:
                raise UsageError(exists_message(self.path, "result file")) from None
            try:
                fd = os.open(self.path, os.O_RDWR)
            except OSError as exc:
                raise ResultFileError(f"cannot create result file {display(self.path)}: {exc}") from None
        except OSError as exc:
            raise ResultFileError(f"cannot create result file {display(self.path)}: {exc}") from None
        self._take_lock(fd)

    def _take_over(self) -> None:
        """Open the existing file (nothing in it changes) and take the writer lock on it, or fail at once."""
        try:
            fd = os.open(self.path, os.O_RDWR)
        except OSError as exc:
            raise ResultFileError(f"cannot open result file {display(self.path)}: {exc}") from None
        self._take_lock(fd)

    def _take_lock(self, fd: int) -> None:
        """Hold ``fd`` and take the exclusive writer lock on it, or fail at once (another run has it)."""
        self._lock_fd = fd
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: the O_EXCL creation is the only guard
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.close()
            raise ResultFileError(
                f"result file {display(self.path)} is being written by another celltool run; "
                "choose another name or wait for it to finish"
            ) from None

    @classmethod
    def open_existing(cls, path: str | os.PathLike[str]) -> ResultWriter:
        """A writer for an existing result file, for a resumed run (``--resume``), without changing it.

        Unlike :meth:`reopen` (a writer built for a request, continuing the file it names), this reads the
        file's own command, request and plugins.

        The returned writer holds the same lock as one that created the file: a run writing the file
        (new or resumed) makes this fail at once, and while the returned writer is open, any other
        ``--resume`` or ``--force`` of the file fails. Release it with :meth:`close`.

        Raises:
            ResultFileError: the file cannot be opened, or another run is writing it.
        """
        writer = cls(path, command="", request={})
        writer._take_over()
        try:
            with _h5py().File(writer.path, "r", locking=False) as f:
                writer.command = attr_text(f.attrs.get("command", ""))
                writer.request_json = attr_text(f.attrs.get("request", "{}"))
                writer.plugins_json = attr_text(f.attrs.get("plugins", "[]"))
        except OSError as exc:
            writer.close()
            raise ResultFileError(f"cannot read result file {display(writer.path)}: {exc}") from None
        writer._share_lock()
        writer._created = True
        return writer

    def _share_lock(self) -> None:
        if self._lock_fd is None:
            return
        try:
            import fcntl

            fcntl.flock(self._lock_fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except (ImportError, OSError):  # pragma: no cover - keep the exclusive lock
            pass

    def create(self) -> None:
        """Create the file with its root attributes (done by ``with``; idempotent).

        Call it before any work so that an output that cannot be written fails at once: the path is
        checked (:func:`celltool.fileio.check_output`) and the file is created and locked for this writer.

        Raises:
            UsageError: the path exists without ``overwrite``, is a directory, is not valid UTF-8, or its
                directory is missing or not writable.
            ResultFileError: the file cannot be created, or another run is writing it.
        """
        if self._created:
            return
        if self._make_parents:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        check_output(self.path, force=self.overwrite, what="result file")
        from celltool import __version__

        h5py = _h5py()
        self._lock()
        try:
            # truncates the file this writer holds (same inode); the writer's own lock guards it
            with h5py.File(self.path, "w", locking=False) as f:
                f.attrs["format"] = FORMAT_NAME
                f.attrs["schema_version"] = SCHEMA_VERSION
                f.attrs["celltool_version"] = __version__
                f.attrs["command"] = self.command
                f.attrs["request"] = self.request_json
                f.attrs["plugins"] = self.plugins_json
                f.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
                f.create_group("inputs")
                f.create_group("plans")
        except OSError as exc:
            self.close()
            raise ResultFileError(f"cannot create result file {display(self.path)}: {exc}") from None
        self._share_lock()
        self._created = True

    def reopen(self) -> list[str]:
        """Continue writing an existing result file (``--resume``): take it over as :meth:`create` does
        (so a second run on the same file fails at once with the lock message), keep what it holds.

        Plan groups whose writing was interrupted (no ``complete`` flag: the run was killed inside
        :meth:`add_plan`) are removed, so the reader and the next :meth:`add_plan` see only finished
        records; a file with none is not written to at all.

        Returns:
            The names of the interrupted plan groups that were removed.

        Raises:
            UsageError: the file does not exist.
            ResultFileError: the file cannot be opened, or another run is writing it.
        """
        if self._created:
            return []
        if not self.path.is_file():
            raise UsageError(f"result file {display(self.path)} does not exist (nothing to resume)")
        self._take_over()  # an existing file is taken over (not truncated) under the exclusive lock
        h5py = _h5py()
        try:
            with h5py.File(self.path, "r", locking=False) as f:
                plans = f.get("plans", {})
                broken = [
                    name for name in sorted(plans) if not bool(plans[name].attrs.get("complete", False))
                ]
            if broken:
                with h5py.File(self.path, "a", locking=False) as f:
                    for name in broken:
                        del f["plans"][name]
        except OSError as exc:
            self.close()
            raise ResultFileError(f"cannot continue result file {display(self.path)}: {exc}") from None
        self._share_lock()
        self._created = True
        return broken

    def _open(self) -> Any:
        self.create()
        try:
            return _h5py().File(self.path, "a", locking=False)
        except OSError as exc:
            raise ResultFileError(f"cannot write result file {self.path}: {exc}") from None

    def write_inputs(
        self, *, scene: Mapping[str, Any] | None = None, robot: Mapping[str, Any] | None = None
    ) -> None:
        """Store the scene and robot descriptions (JSON-able dicts) under ``/inputs``."""
        with self._open() as f:
            inputs = f.require_group("inputs")
            for key, value in (("scene", scene), ("robot", robot)):
                if value is None:
                    continue
                if key in inputs:
                    del inputs[key]
                inputs.create_dataset(key, data=canonical_json(dict(value)))

    def add_plan(self, record: PlanRecord) -> str:
        """Append one plan record; it is complete on disk when this returns.

        Returns:
            The group name (``"0000"``, ``"0001"``...).
        """
        with self._open() as f:
            plans = f.require_group("plans")
            index = len(plans)
            while f"{index:04d}" in plans:
                index += 1
            name = f"{index:04d}"
            g = plans.create_group(name)
            _write_record(g, record)
            g.attrs["complete"] = True
            f.flush()
        record.name = name
        self._count += 1
        return name


def _write_record(g: Any, r: PlanRecord) -> None:
    g.attrs["planner"] = r.planner
    g.attrs["planner_version"] = r.planner_version
    g.attrs["options"] = canonical_json(r.options)
    g.attrs["seed"] = -1 if r.seed is None else int(r.seed)
    g.attrs["status"] = str(r.status)
    g.attrs["cost"] = float(r.cost)
    g.attrs["wall_time_s"] = float(r.wall_time_s)
    g.attrs["stats"] = canonical_json(r.stats)
    g.attrs["message"] = r.message
    g.create_dataset("segments", data=np.asarray(r.segments, dtype=float).reshape(-1))
    if r.waypoints is not None:
        g.create_dataset("waypoints", data=np.asarray(r.waypoints, dtype=float))
    if r.t is not None:
        traj = g.create_group("trajectory")
        n = len(r.t)
        for key in ("t", "q", "qd", "qdd"):
            value = getattr(r, key)
            if value is None:
                raise ValueError(f"plan record has t but no {key}")
            arr = np.asarray(value, dtype=float)
            if arr.shape[0] != n:
                raise ValueError(f"trajectory/{key} has {arr.shape[0]} samples, t has {n}")
            traj.create_dataset(key, data=arr, compression="gzip" if arr.size > 1024 else None)
        starts = r.segment_start if r.segment_start is not None else np.zeros(1, dtype=np.int64)
        traj.create_dataset("segment_start", data=np.asarray(starts, dtype=np.int64))


def attr_text(value: Any) -> str:
    """An HDF5 string attribute or scalar dataset value as text (bytes decoded as UTF-8)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray) and value.shape == ():
        return attr_text(value[()])
    return str(value)


def _read_record(name: str, g: Any) -> PlanRecord:
    a = g.attrs
    seed = int(a["seed"])
    record = PlanRecord(
        planner=attr_text(a["planner"]),
        planner_version=attr_text(a["planner_version"]),
        options=json.loads(attr_text(a["options"])),
        seed=None if seed < 0 else seed,
        status=attr_text(a["status"]),
        cost=float(a["cost"]),
        wall_time_s=float(a["wall_time_s"]),
        stats=json.loads(attr_text(a["stats"])),
        message=attr_text(a["message"]),
        segments=np.asarray(g["segments"][()], dtype=float),
        waypoints=np.asarray(g["waypoints"][()], dtype=float) if "waypoints" in g else None,
        name=name,
    )
    if "trajectory" in g:
        traj = g["trajectory"]
        for key in _TRAJECTORY_FIELDS:
            setattr(record, key, np.asarray(traj[key][()]))
    return record


def read_results(path: str | os.PathLike[str]) -> ResultFile:
    """Read a result file written by :class:`ResultWriter`.

    Raises:
        ResultFileError: the file is missing, unreadable, corrupt, not a celltool result file, or of
            an unknown schema version (one line naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise ResultFileError(f"result file {path} does not exist")
    h5py = _h5py()
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ResultFileError(f"cannot read result file {path}: not a readable HDF5 file ({exc})") from None
    try:
        with f:
            if attr_text(f.attrs.get("format", "")) != FORMAT_NAME:
                raise ResultFileError(
                    f"{path} is not a celltool result file (no format={FORMAT_NAME!r} attribute)"
                )
            version = int(f.attrs.get("schema_version", -1))
            if version != SCHEMA_VERSION:
                raise ResultFileError(
                    f"result file {path} has schema version {version}; this celltool reads version {SCHEMA_VERSION}"
                )
            attrs: dict[str, Any] = {}
            for key, value in f.attrs.items():
                attrs[key] = value.item() if isinstance(value, np.generic) else value
                if isinstance(attrs[key], bytes):
                    attrs[key] = attrs[key].decode("utf-8")
            for key in ("request", "plugins"):
                if key in attrs:
                    attrs[key] = json.loads(attr_text(attrs[key]))
            inputs = {}
            if "inputs" in f:
                for key in f["inputs"]:
                    inputs[key] = json.loads(attr_text(f["inputs"][key][()]))
            plans: list[PlanRecord] = []
            incomplete: list[str] = []
            for name in sorted(f.get("plans", {})):
                g = f["plans"][name]
                if not bool(g.attrs.get("complete", False)):
                    incomplete.append(name)
                    continue
                plans.append(_read_record(name, g))
    except ResultFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ResultFileError(f"result file {path} is corrupt: {type(exc).__name__}: {exc}") from None
    return ResultFile(path=path, attrs=attrs, inputs=inputs, plans=plans, incomplete=incomplete)

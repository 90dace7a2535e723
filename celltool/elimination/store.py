"""The elimination result file (``kind = "elimination"``; the layout is in docs/elimination.md).

Columns of ``/elimination/evaluated`` are chunked, resizable datasets appended a block (or a plan) at a
time. Every append opens, writes, flushes and closes the file, then records a commit
(``/elimination/commits``: phase, index, rows and survivors written so far); a run resumed after any stop
(even SIGKILL) truncates the columns to the last commit and carries on from there, so a half-written
block is recomputed and nothing committed is. :meth:`EliminationStore.resume` reads what was committed
into a :class:`ResumeState` (a fresh run starts from ``ResumeState()``, the empty state); it takes the
same writer lock as a new run (:meth:`celltool.results.ResultWriter.open_existing`), so a second writer of the
file is refused at once, and it leaves a complete file untouched, byte for byte.

Fault injection (tests only): with ``CELLTOOL_FAULT_EXIT_AFTER_COMMIT=k`` in the environment, the process
ends with ``os._exit(FAULT_EXIT_STATUS)`` right after its k-th commit, as a crash at that point would; with
``CELLTOOL_FAULT_PAUSE_AFTER_COMMIT=k`` it sleeps there (:func:`celltool.results.pause_after_commit`), so
that a test can kill it with a real SIGKILL at a known point (no race with the run's end).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import ResultFileError
from celltool.hashing import canonical_json

GROUP = "elimination"
CHUNK = 4096
#: the start of an evaluated row's ``reason`` when its plan raised (an error, never "no solution")
ERROR_PREFIX = "error: "

#: the columns of /elimination/evaluated: name -> numpy dtype ("str": variable-length UTF-8; "cat": a
#: string column stored as int32 codes into the table of its distinct values, ``<column>_values`` beside
#: it in the same group, in order of first appearance; files of celltool 0.x before it hold ``reason``
#: as "str", and are read and resumed in that layout)
COLUMNS: dict[str, Any] = {
    "rank": np.int64,
    "composition": "str",
    "n_motors": np.int8,
    "stage": np.int16,
    "passed": np.bool_,
    "pruned": np.bool_,
    "reason": "cat",
    "lower_bound": np.float64,
    "cost": np.float64,
    "cpu_s": np.float64,
    "seed": np.int64,
    "t_start": np.float64,
    "t_end": np.float64,
}
#: columns a file written before they existed lacks (read back as NaN)
OPTIONAL_COLUMNS = frozenset({"t_start", "t_end"})
#: the columns a resumed run reads back for every row (numbers only: a run over millions stays small)
RESUME_COLUMNS = {k: COLUMNS[k] for k in ("rank", "stage", "cost", "cpu_s")}
#: the columns a resumed run reads back for the planned rows (few)
PLAN_COLUMNS = {k: COLUMNS[k] for k in ("rank", "cost", "cpu_s", "reason", "t_start", "t_end")}
#: survivors of the criteria, waiting for the bound and the planner (the run's own bookkeeping)
SURVIVOR_COLUMNS: dict[str, Any] = {
    "rank": np.int64,
    "composition": "str",
    "n_motors": np.int8,
    "lower_bound": np.float64,
    "cpu_s": np.float64,
    "seed": np.int64,
}
#: the consistency runs finished so far (``/elimination/repeats``, one row per re-plan, committed as each
#: finishes, so that ``--resume`` keeps them): the composition's rank, the repeat, the cost (inf: no
#: motion), the plan seed and its CPU time
REPEAT_COLUMNS: dict[str, Any] = {
    "rank": np.int64,
    "rep": np.int32,
    "cost": np.float64,
    "seed": np.int64,
    "cpu_s": np.float64,
}
#: commit phases: a screened block, one planned survivor (index: its position in (LB_seq, rank) order),
#: the rows of the survivors pruned by the bound, one consistency run (a row of ``repeats``)
PHASE_BLOCK, PHASE_PLAN, PHASE_PRUNED, PHASE_REPEAT = 0, 1, 2, 3
#: the environment variable of the fault injection (see the module docstring)
ENV_FAULT = "CELLTOOL_FAULT_EXIT_AFTER_COMMIT"
#: the exit status of an injected fault (no celltool exit code uses it)
FAULT_EXIT_STATUS = 86


def _h5py() -> Any:
    import h5py

    return h5py


#: the suffix of a "cat" column's table of distinct values (a dataset of the same group)
VALUES_SUFFIX = "_values"
#: gzip level of the numeric and code columns (byte-shuffled first): a full-space run's millions of
#: rejected rows are mostly NaN costs and repeated stages, which compress many times over
COMPRESSION = 4


def _dtype(kind: Any, width: int | None = None) -> Any:
    if kind == "str":
        return _h5py().string_dtype("utf-8", length=width)
    return np.dtype(np.int32) if kind == "cat" else np.dtype(kind)


def _columns_group(
    parent: Any, name: str, spec: Mapping[str, Any], widths: Mapping[str, int] | None = None
) -> None:
    """Create group ``name`` of ``parent`` with one empty, resizable, chunked dataset per column (the
    numeric and code columns compressed), and the empty table of values of every "cat" column.

    ``widths`` gives "str" columns a fixed width in UTF-8 bytes (the composition column: the design
    space's :meth:`celltool.robot.DesignSpace.text_width`): such a column is stored in place and
    compressed like the numbers (a few bytes per row), where a variable-length one costs a pointer and
    a heap object per row (about 70 bytes for a 40-character composition, uncompressed)."""
    widths = widths or {}
    group = parent.create_group(name)
    for column, kind in spec.items():
        width = widths.get(column) if kind == "str" else None
        packed = (
            {}
            if kind == "str" and width is None
            else {"compression": "gzip", "compression_opts": COMPRESSION, "shuffle": True}
        )
        group.create_dataset(
            column, shape=(0,), maxshape=(None,), dtype=_dtype(kind, width), chunks=(CHUNK,), **packed
        )
        if kind == "cat":
            group.create_dataset(
                column + VALUES_SUFFIX, shape=(0,), maxshape=(None,), dtype=_dtype("str"), chunks=(1024,)
            )


def _fixed_width(ds: Any, data: Sequence[Any]) -> np.ndarray:
    """``data`` as the UTF-8 bytes of the fixed-width string dataset ``ds``.

    Raises:
        ValueError: a value is longer than the field (the width was computed for another space).
    """
    width = ds.dtype.itemsize
    encoded = [str(v).encode("utf-8") for v in data]
    longest = max((len(b) for b in encoded), default=0)
    if longest > width:
        raise ValueError(f"a value of {longest} bytes does not fit the {width}-byte column {ds.name}")
    return np.asarray(encoded, dtype=f"S{width}").astype(ds.dtype)


def is_coded(ds: Any) -> bool:
    """Whether a string column's dataset holds "cat" codes (else the strings themselves)."""
    return ds.dtype.kind in ("i", "u")


def category_values(group: Any, name: str) -> np.ndarray:
    """The table of distinct values of the "cat" column ``name`` of ``group`` (an object array)."""
    return np.asarray(group[name + VALUES_SUFFIX].asstr()[...], dtype=object)


def _used_values(group: Any, name: str) -> int:
    """How many values of the "cat" column's table its rows use: codes are given in order of first
    appearance, so the rows written so far use exactly the first ``max(code) + 1``."""
    ds = group[name]
    top = -1
    for a in range(0, ds.shape[0], 1 << 20):
        chunk = np.asarray(ds[a : a + (1 << 20)])
        if chunk.size:
            top = max(top, int(chunk.max()))
    return top + 1


def _append_row(ds: Any, row: Any) -> None:
    """Append one row to the 2-D resizable dataset ``ds``."""
    ds.resize((ds.shape[0] + 1, ds.shape[1]))
    ds[-1] = row


@dataclass(frozen=True)
class PlanResult:
    """The outcome of one planned survivor as a row records it.

    Attributes:
        cost: the plan's cost [s] (inf: no motion, or the planner raised).
        cpu_s: CPU time of the composition (screening and plan) [s].
        reason: "" for a motion, the planner's message, or ``"error: ..."`` when it raised.
        t_start, t_end: wall-clock seconds since the start of the run that planned it.
    """

    cost: float
    cpu_s: float
    reason: str = ""
    t_start: float = math.nan
    t_end: float = math.nan

    @property
    def error(self) -> bool:
        """Whether the planner raised (the row's reason starts with ``"error: "``)."""
        return self.reason.startswith(ERROR_PREFIX)


@dataclass
class ResumeState:
    """What a run of the file committed so far; ``ResumeState()`` is the empty state of a fresh run.

    Attributes:
        blocks: the screening blocks committed.
        rows: numeric columns of every committed row (``RESUME_COLUMNS``), for the funnel counts.
        survivors: the criteria's survivors committed (``SURVIVOR_COLUMNS``).
        stage_cpu: (blocks, criteria + 1) CPU time per criterion and of the bounds [s], or None.
        stage_errors: (criteria,) compositions each criterion rejected because it raised.
        plans: rank -> :class:`PlanResult` of every planned survivor, in commit order (the first ones
            of the (LB_seq, rank) order: plans are committed in that order).
        pruned_written: the rows of the survivors pruned by the bound are written (planning is over).
        complete: the file is finished (then nothing is truncated or written).
        status: the stored status; consistency: the stored consistency results (of a complete file).
        repeats: (rank, repeat) -> ``{"cost", "seed", "cpu_s"}`` of every consistency run committed.
    """

    blocks: set[int] = field(default_factory=set)
    rows: dict[str, np.ndarray] = field(default_factory=dict)
    survivors: dict[str, np.ndarray] = field(default_factory=dict)
    stage_cpu: np.ndarray | None = None
    stage_errors: np.ndarray | None = None
    plans: dict[int, PlanResult] = field(default_factory=dict)
    pruned_written: bool = False
    complete: bool = False
    status: str = "interrupted"
    consistency: list[dict[str, Any]] = field(default_factory=list)
    repeats: dict[tuple[int, int], dict[str, float]] = field(default_factory=dict)


class EliminationStore:
    """Writes (and, on resume, reopens) one elimination result file.

    Args:
        path: the HDF5 file.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer: Any = None
        self._commits = 0
        #: per "cat" dataset (its HDF5 path): value -> code, as in the file (loaded at the first append)
        self._codes: dict[str, dict[str, int]] = {}
        fault = os.environ.get(ENV_FAULT, "").strip()
        self._fault_after = int(fault) if fault.isdigit() else 0

    def _open(self, mode: str = "a") -> Any:
        # Writes go through HDF5 without its own file lock: the result writer that created the file
        # holds celltool's lock on it for the whole run (another run cannot take the file over), and
        # HDF5's exclusive lock would conflict with it.
        try:
            return (
                _h5py().File(self.path, mode, locking=False) if mode != "r" else _h5py().File(self.path, mode)
            )
        except OSError as exc:
            raise ResultFileError(f"cannot open result file {self.path}: {exc}") from None

    # ------------------------------------------------------------------ creation
    def create(
        self,
        *,
        command: str | Sequence[str],
        request: Mapping[str, Any],
        plugins: Sequence[Mapping[str, Any]],
        scene: Mapping[str, Any],
        space: Mapping[str, Any],
        attrs: Mapping[str, Any],
        n_criteria: int,
        text_width: int | None = None,
        overwrite: bool = False,
    ) -> None:
        """Create the file: root attributes, inputs, the ``/elimination`` group and empty columns.

        ``text_width``: the design space's :meth:`celltool.robot.DesignSpace.text_width`; the
        composition columns are then fixed-width and compressed (None: variable-length strings)."""
        with self._create_file(
            kind=GROUP,
            columns=COLUMNS,
            commit_width=4,
            n_stages=n_criteria,
            command=command,
            request=request,
            plugins=plugins,
            scene=scene,
            space=space,
            attrs=attrs,
            text_width=text_width,
            overwrite=overwrite,
        ) as g:
            _columns_group(g, "survivors", SURVIVOR_COLUMNS, _text_widths(text_width))
            _stage_errors_dataset(g, n_criteria - 1)

    @contextmanager
    def _create_file(
        self,
        *,
        kind: str,
        columns: Mapping[str, Any],
        commit_width: int,
        n_stages: int,
        command: str | Sequence[str],
        request: Mapping[str, Any],
        plugins: Sequence[Mapping[str, Any]],
        scene: Mapping[str, Any],
        space: Mapping[str, Any],
        attrs: Mapping[str, Any],
        overwrite: bool,
        text_width: int | None = None,
    ) -> Iterator[Any]:
        """Create a result file of root ``kind`` whose group (also named ``kind``) holds the ``attrs``,
        an interrupted status, the empty ``evaluated`` columns of ``columns``, the ``commits`` records
        (``commit_width`` integers each) and the ``stage_cpu`` rows (``n_stages`` each); yields the
        group (the file open) for a subclass's own datasets. Shared by the elimination's and the
        sampling optimizers' (celltool.optimize.SearchStore) files."""
        from celltool.results import ResultWriter

        writer = ResultWriter(
            self.path, command=command, request=request, plugins=plugins, overwrite=overwrite
        )
        writer.create()
        writer.write_inputs(scene=scene)
        self._writer = writer
        with self._open() as f:
            f.attrs["kind"] = kind
            f["inputs"].create_dataset("space", data=canonical_json(dict(space)))
            g = f.create_group(kind)
            for k, v in attrs.items():
                g.attrs[k] = canonical_json(v) if isinstance(v, (dict, list)) else v
            g.attrs["status"] = "interrupted"
            g.attrs["complete"] = False
            _columns_group(g, "evaluated", columns, _text_widths(text_width))
            g.create_dataset(
                "commits",
                shape=(0, commit_width),
                maxshape=(None, commit_width),
                dtype=np.int64,
                chunks=(1024, commit_width),
            )
            g.create_dataset(
                "stage_cpu",
                shape=(0, n_stages),
                maxshape=(None, n_stages),
                dtype=np.float64,
                chunks=(1024, n_stages),
            )
            yield g

    def request(self) -> dict[str, Any]:
        """The stored request (root attribute ``request``)."""
        with self._open("r") as f:
            return json.loads(f.attrs["request"])

    # ------------------------------------------------------------------ appending
    def _append(self, group: Any, columns: Mapping[str, Any], spec: Mapping[str, Any]) -> int:
        n = None
        for name in spec:
            data = columns[name]
            ds = group[name]
            m = len(data)
            if n is None:
                n = m
            elif m != n:
                raise ValueError(f"column {name!r} has {m} rows, expected {n}")
            old = ds.shape[0]
            ds.resize((old + m,))
            if not m:
                continue
            if spec[name] == "cat" and is_coded(ds):
                ds[old:] = self._encode(group, name, data)
            elif spec[name] == "str" and ds.dtype.kind == "S":
                ds[old:] = _fixed_width(ds, data)
            elif spec[name] in ("str", "cat"):
                ds[old:] = np.asarray(data, dtype=object)
            else:
                ds[old:] = np.asarray(data)
        return int(group[next(iter(spec))].shape[0])

    def _encode(self, group: Any, name: str, data: Sequence[str]) -> np.ndarray:
        """The codes of ``data`` in the "cat" column ``name``; new values are appended to its table."""
        ds = group[name]
        codes_of = self._codes.get(ds.name)
        if codes_of is None:
            codes_of = {str(v): i for i, v in enumerate(category_values(group, name))}
            self._codes[ds.name] = codes_of
        codes = np.empty(len(data), dtype=np.int32)
        new: list[str] = []
        for i, value in enumerate(data):
            text = str(value)
            code = codes_of.get(text)
            if code is None:
                code = codes_of[text] = len(codes_of)
                new.append(text)
            codes[i] = code
        if new:
            table = group[name + VALUES_SUFFIX]
            start = table.shape[0]
            table.resize((start + len(new),))
            table[start:] = np.asarray(new, dtype=object)
        return codes

    def commit(
        self,
        phase: int,
        index: int,
        rows: Mapping[str, Any] | None = None,
        survivors: Mapping[str, Any] | None = None,
        stage_cpu: Sequence[float] | None = None,
        stage_errors: Sequence[int] | None = None,
        repeats: Mapping[str, Any] | None = None,
    ) -> None:
        """Append rows (and survivors, a block's per-criterion CPU times and error counts, consistency
        runs), then the commit record."""
        with self._open() as f:
            g = f[GROUP]
            if repeats is not None:
                if "repeats" not in g:
                    _columns_group(g, "repeats", REPEAT_COLUMNS)
                self._append(g["repeats"], repeats, REPEAT_COLUMNS)
            n_rows = (
                self._append(g["evaluated"], rows, COLUMNS)
                if rows is not None
                else g["evaluated/rank"].shape[0]
            )
            n_surv = (
                self._append(g["survivors"], survivors, SURVIVOR_COLUMNS)
                if survivors is not None
                else g["survivors/rank"].shape[0]
            )
            if stage_errors is not None:
                _append_row(g["stage_errors"], np.asarray(stage_errors, dtype=np.int64))
            self._record_commit(f, g, stage_cpu, (phase, index, n_rows, n_surv))
        self._after_commit()

    def _after_commit(self) -> None:
        """Count a commit; the injected faults of the tests (module docstring) act here."""
        from celltool.results import pause_after_commit

        self._commits += 1
        if self._commits == self._fault_after:
            os._exit(FAULT_EXIT_STATUS)  # the injected crash, right after the commit (tests only)
        pause_after_commit(self._commits)

    @staticmethod
    def _record_commit(f: Any, group: Any, stage_cpu: Any, record: Sequence[int]) -> None:
        """Append a row of stage CPU times (if any) and the commit ``record`` to ``group``, then flush
        the file ``f``: the end of every commit (shared with celltool.optimize.SearchStore)."""
        if stage_cpu is not None:
            _append_row(group["stage_cpu"], np.asarray(stage_cpu, dtype=float))
        _append_row(group["commits"], record)
        f.flush()

    # ------------------------------------------------------------------ resume
    def take_over(self) -> None:
        """Take the writer lock of an existing file for ``--resume`` (nothing in it changes).

        Raises:
            ResultFileError: another run writes the file (new or resumed), or it cannot be opened.
        """
        from celltool.results import ResultWriter

        if self._writer is None:
            self._writer = ResultWriter.open_existing(self.path)

    def resume(self) -> ResumeState:
        """Return what was committed (after :meth:`take_over`, which it calls if needed).

        A complete file is only read (not a byte of it changes); otherwise everything written after the
        last commit is truncated and the outputs of the end (funnel, consistency, top plans) removed.

        Raises:
            ResultFileError: another run writes the file (the writer lock), or it is not an elimination
                result file.
        """
        self.take_over()
        try:
            with self._open("r") as f:
                complete = bool(self._group(f).attrs.get("complete", False))
            return self._read_complete() if complete else self._truncate()
        except BaseException:
            self.close()
            raise

    def _group(self, f: Any) -> Any:
        if GROUP not in f or "commits" not in f[GROUP]:
            raise ResultFileError(f"{self.path} is not an elimination result file (no /{GROUP}/commits)")
        return f[GROUP]

    @staticmethod
    def _state(g: Any, commits: np.ndarray, **extra: Any) -> ResumeState:
        rows = read_columns(g["evaluated"], RESUME_COLUMNS)
        planned = np.flatnonzero(~np.isnan(rows["cost"]))
        plan_rows = read_columns(g["evaluated"], PLAN_COLUMNS, planned)
        plans = {
            int(plan_rows["rank"][i]): PlanResult(
                float(plan_rows["cost"][i]),
                float(plan_rows["cpu_s"][i]),
                str(plan_rows["reason"][i]),
                float(plan_rows["t_start"][i]),
                float(plan_rows["t_end"][i]),
            )
            for i in range(len(planned))
        }
        repeats: dict[tuple[int, int], dict[str, float]] = {}
        if "repeats" in g:
            rep = read_columns(g["repeats"], REPEAT_COLUMNS)
            for i in range(len(rep["rank"])):
                repeats[(int(rep["rank"][i]), int(rep["rep"][i]))] = {
                    "cost": float(rep["cost"][i]),
                    "seed": int(rep["seed"][i]),
                    "cpu_s": float(rep["cpu_s"][i]),
                }
        return ResumeState(
            repeats=repeats,
            blocks={int(i) for p, i, _, _ in commits if p == PHASE_BLOCK},
            rows=rows,
            survivors=read_columns(g["survivors"], SURVIVOR_COLUMNS),
            stage_cpu=np.asarray(g["stage_cpu"][...]),
            stage_errors=(np.asarray(g["stage_errors"][...]).sum(axis=0) if "stage_errors" in g else None),
            plans=plans,
            pruned_written=bool(np.any(commits[:, 0] == PHASE_PRUNED)),
            **extra,
        )

    def _read_complete(self) -> ResumeState:
        with self._open("r") as f:
            g = self._group(f)
            commits = np.asarray(g["commits"][...]).reshape(-1, 4)
            consistency = json.loads(g["consistency"][()]) if "consistency" in g else []
            status = str(g.attrs.get("status", "ok"))
            return self._state(g, commits, complete=True, status=status, consistency=consistency)

    def _truncate(self) -> ResumeState:
        with self._open() as f:
            g = self._group(f)
            commits = np.asarray(g["commits"][...]).reshape(-1, 4)
            n_rows = int(commits[-1, 2]) if len(commits) else 0
            n_surv = int(commits[-1, 3]) if len(commits) else 0
            n_blocks = int(np.count_nonzero(commits[:, 0] == PHASE_BLOCK))
            ev = g["evaluated"]
            for name in COLUMNS:
                if name not in ev and name in OPTIONAL_COLUMNS:  # an older celltool's file: NaN so far
                    ev.create_dataset(
                        name, data=np.full(ev["rank"].shape[0], math.nan), maxshape=(None,), chunks=(CHUNK,)
                    )
                ev[name].resize((n_rows,))
            for name, kind in COLUMNS.items():
                # values first seen in rows after the last commit go too: the table is then the one an
                # uninterrupted run has at this commit
                if kind == "cat" and is_coded(ev[name]):
                    ev[name + VALUES_SUFFIX].resize((_used_values(ev, name),))
            self._codes.clear()
            for name in SURVIVOR_COLUMNS:
                g["survivors"][name].resize((n_surv,))
            g["stage_cpu"].resize((n_blocks, g["stage_cpu"].shape[1]))
            if "stage_errors" not in g:  # a file of an older celltool: no criterion raised in it
                _stage_errors_dataset(g, g["stage_cpu"].shape[1] - 1, n_blocks)
            g["stage_errors"].resize((n_blocks, g["stage_errors"].shape[1]))
            if "repeats" in g:  # one row per consistency commit
                n_repeats = int(np.count_nonzero(commits[:, 0] == PHASE_REPEAT))
                for name in REPEAT_COLUMNS:
                    g["repeats"][name].resize((n_repeats,))
            for name in ("funnel", "consistency"):
                if name in g:
                    del g[name]
            if "plans" in f:
                for name in list(f["plans"]):
                    del f["plans"][name]
            g.attrs["complete"] = False
            g.attrs["status"] = "interrupted"
            out = self._state(g, commits)
            f.flush()
        return out

    # ------------------------------------------------------------------ the end
    def finish(
        self,
        *,
        funnel: list[dict[str, Any]],
        consistency: list[dict[str, Any]],
        records: Sequence[Any],
        status: str,
    ) -> None:
        """Write the funnel, the consistency results, the top plans (best first), the status, and last
        the ``complete`` flag."""
        from celltool.results import _write_record

        with self._open() as f:
            g = f[GROUP]
            for name, value in (("funnel", funnel), ("consistency", consistency)):
                if name in g:
                    del g[name]
                g.create_dataset(name, data=canonical_json(value))
            plans = f.require_group("plans")
            for i, rec in enumerate(records):
                name = f"{i:04d}"
                if name in plans:
                    del plans[name]
                pg = plans.create_group(name)
                _write_record(pg, rec)
                pg.attrs["complete"] = True
            g.attrs["status"] = status
            f.flush()
            g.attrs["complete"] = True
            f.flush()
        self.close()

    def close(self) -> None:
        """Release the lock on the file held since :meth:`create` (idempotent)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()


def _text_widths(text_width: int | None) -> dict[str, int]:
    """The fixed widths of a result file's string columns: the composition's, when known."""
    return {} if text_width is None else {"composition": int(text_width)}


def _stage_errors_dataset(g: Any, n_criteria: int, n_blocks: int = 0) -> None:
    """``/elimination/stage_errors``: (blocks, criteria) compositions each criterion rejected by raising."""
    g.create_dataset(
        "stage_errors",
        data=np.zeros((n_blocks, n_criteria), dtype=np.int64),
        # a chain without criteria (the plan stage alone) has no columns: leave that axis unbounded, as h5py
        # refuses a chunk wider than a fixed axis of size 0
        maxshape=(None, n_criteria if n_criteria else None),
        chunks=(1024, max(1, n_criteria)),
    )


def read_columns(
    group: Any, spec: Mapping[str, Any], rows: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """The columns of ``group`` as numpy arrays (strings decoded), all rows or the sorted ``rows``.

    A column of :data:`OPTIONAL_COLUMNS` that the file lacks (written by an older celltool) reads as NaN.
    """
    out: dict[str, np.ndarray] = {}
    n = group[next(iter(spec))].shape[0] if rows is None else len(rows)
    for name, kind in spec.items():
        if name not in group and name in OPTIONAL_COLUMNS:
            out[name] = np.full(n, math.nan)
            continue
        text = kind in ("str", "cat")
        codes = kind == "cat" and is_coded(group[name])
        ds = group[name].asstr() if text and not codes else group[name]
        if rows is None:
            data = ds[...]
        else:
            data = ds[np.asarray(rows, dtype=np.int64)] if len(rows) else ds[0:0]
        if codes:
            out[name] = category_values(group, name)[np.asarray(data, dtype=np.int64)]
        else:
            out[name] = np.asarray(data, dtype=object) if text else np.asarray(data)
    return out


@dataclass
class EliminationFile:
    """An elimination result file as read back (:func:`read_elimination`)."""

    path: Path
    attrs: dict[str, Any]
    elimination: dict[str, Any]
    scene: dict[str, Any]
    space: dict[str, Any]
    evaluated: dict[str, np.ndarray]
    funnel: list[dict[str, Any]]
    consistency: list[dict[str, Any]]
    plans: list[Any]


def read_elimination(path: str | Path, columns: Sequence[str] | None = None) -> EliminationFile:
    """Read an elimination result file.

    Args:
        path: the file.
        columns: the columns of ``/elimination/evaluated`` to read (default: all of them). A full-space
            run holds millions of rows, most of their bytes in the composition and reason strings: a
            reader that needs the numbers only (or nothing of the rows) reads much less.

    Raises:
        ResultFileError: not a readable celltool elimination file.
    """
    from celltool.results import read_results

    base = read_results(path)
    try:
        with _h5py().File(path, "r") as f:
            if f.attrs.get("kind") != "elimination" or GROUP not in f:
                raise ResultFileError(f"{path} is not an elimination result file")
            g = f[GROUP]
            el = {}
            for k, v in g.attrs.items():
                if k in ("chain", "planner_overrides") and isinstance(v, str):
                    v = json.loads(v)
                el[k] = v.item() if hasattr(v, "item") else v
            funnel = json.loads(g["funnel"][()]) if "funnel" in g else []
            consistency = json.loads(g["consistency"][()]) if "consistency" in g else []
            space = json.loads(f["inputs/space"][()])
            spec = COLUMNS if columns is None else {k: COLUMNS[k] for k in columns}
            evaluated = read_columns(g["evaluated"], spec) if spec else {}
    except OSError as exc:
        raise ResultFileError(f"cannot read result file {path}: {exc}") from None
    except KeyError as exc:
        raise ResultFileError(f"{path}: missing {exc}") from None
    except json.JSONDecodeError as exc:
        raise ResultFileError(f"{path} is damaged: a stored JSON value is not valid JSON ({exc})") from None
    return EliminationFile(
        path=Path(path),
        attrs=base.attrs,
        elimination=el,
        scene=base.inputs.get("scene", {}),
        space=space,
        evaluated=evaluated,
        funnel=funnel,
        consistency=consistency,
        plans=base.plans,
    )

"""The elimination result file (``kind = "elimination"``; the layout is in docs/elimination.md).

Columns of ``/elimination/evaluated`` are chunked, resizable datasets appended a block at a time. Every
append opens, writes, flushes and closes the file, then records a commit (``/elimination/commits``:
phase, index, rows and survivors written so far); a run resumed after any stop (even SIGKILL) truncates
the columns to the last commit and carries on from there, so a half-written block is recomputed and
nothing committed is.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import ResultFileError
from celltool.hashing import canonical_json

GROUP = "elimination"
CHUNK = 4096

#: the columns of /elimination/evaluated: name -> numpy dtype ("str": variable-length UTF-8)
COLUMNS: dict[str, Any] = {
    "rank": np.int64,
    "composition": "str",
    "n_motors": np.int8,
    "stage": np.int16,
    "passed": np.bool_,
    "pruned": np.bool_,
    "reason": "str",
    "lower_bound": np.float64,
    "cost": np.float64,
    "cpu_s": np.float64,
    "seed": np.int64,
}
#: the columns a resumed run reads back (numbers only: a run over millions of rows stays small)
RESUME_COLUMNS = {k: COLUMNS[k] for k in ("rank", "stage", "cost", "cpu_s")}
#: survivors of the criteria, waiting for the bound and the planner (the run's own bookkeeping)
SURVIVOR_COLUMNS: dict[str, Any] = {
    "rank": np.int64,
    "composition": "str",
    "n_motors": np.int8,
    "lower_bound": np.float64,
    "cpu_s": np.float64,
    "seed": np.int64,
}
PHASE_BLOCK, PHASE_WAVE, PHASE_PRUNED = 0, 1, 2


def _h5py() -> Any:
    import h5py

    return h5py


def _dtype(kind: Any) -> Any:
    return _h5py().string_dtype("utf-8") if kind == "str" else np.dtype(kind)


@dataclass
class Committed:
    """What a previous run of the same file committed (for ``--resume``)."""

    blocks: set[int] = field(default_factory=set)
    waves: int = 0
    pruned_written: bool = False
    rows: dict[str, np.ndarray] = field(default_factory=dict)
    survivors: dict[str, np.ndarray] = field(default_factory=dict)
    stage_cpu: np.ndarray | None = None


class EliminationStore:
    """Writes (and, on resume, reopens) one elimination result file.

    Args:
        path: the HDF5 file.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer: Any = None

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
        overwrite: bool = False,
    ) -> None:
        """Create the file: root attributes, inputs, the ``/elimination`` group and empty columns."""
        from celltool.results import ResultWriter

        writer = ResultWriter(
            self.path, command=command, request=request, plugins=plugins, overwrite=overwrite
        )
        writer.create()
        writer.write_inputs(scene=scene)
        self._writer = writer
        with self._open() as f:
            f.attrs["kind"] = "elimination"
            f["inputs"].create_dataset("space", data=canonical_json(dict(space)))
            g = f.create_group(GROUP)
            for k, v in attrs.items():
                g.attrs[k] = canonical_json(v) if isinstance(v, (dict, list)) else v
            g.attrs["status"] = "interrupted"
            g.attrs["complete"] = False
            ev = g.create_group("evaluated")
            for name, kind in COLUMNS.items():
                ev.create_dataset(name, shape=(0,), maxshape=(None,), dtype=_dtype(kind), chunks=(CHUNK,))
            sv = g.create_group("survivors")
            for name, kind in SURVIVOR_COLUMNS.items():
                sv.create_dataset(name, shape=(0,), maxshape=(None,), dtype=_dtype(kind), chunks=(CHUNK,))
            g.create_dataset("commits", shape=(0, 4), maxshape=(None, 4), dtype=np.int64, chunks=(1024, 4))
            g.create_dataset(
                "stage_cpu",
                shape=(0, n_criteria),
                maxshape=(None, n_criteria),
                dtype=np.float64,
                chunks=(1024, n_criteria),
            )

    def request(self) -> dict[str, Any]:
        """The stored request (root attribute ``request``)."""
        with self._open("r") as f:
            return json.loads(f.attrs["request"])

    # ------------------------------------------------------------------ appending
    @staticmethod
    def _append(group: Any, columns: Mapping[str, Any], spec: Mapping[str, Any]) -> int:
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
            if m:
                ds[old:] = np.asarray(data, dtype=object) if spec[name] == "str" else np.asarray(data)
        return int(group[next(iter(spec))].shape[0])

    def commit(
        self,
        phase: int,
        index: int,
        rows: Mapping[str, Any] | None = None,
        survivors: Mapping[str, Any] | None = None,
        stage_cpu: Sequence[float] | None = None,
    ) -> None:
        """Append rows (and survivors, and a block's per-criterion CPU times), then the commit record."""
        with self._open() as f:
            g = f[GROUP]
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
            if stage_cpu is not None:
                ds = g["stage_cpu"]
                ds.resize((ds.shape[0] + 1, ds.shape[1]))
                ds[-1] = np.asarray(stage_cpu, dtype=float)
            c = g["commits"]
            c.resize((c.shape[0] + 1, 4))
            c[-1] = (phase, index, n_rows, n_surv)
            f.flush()

    # ------------------------------------------------------------------ resume
    def committed(self) -> Committed:
        """Truncate everything written after the last commit and return what was committed."""
        with self._open() as f:
            if GROUP not in f or "commits" not in f[GROUP]:
                raise ResultFileError(f"{self.path} is not an elimination result file (no /{GROUP}/commits)")
            g = f[GROUP]
            commits = np.asarray(g["commits"][...]).reshape(-1, 4)
            n_rows = int(commits[-1, 2]) if len(commits) else 0
            n_surv = int(commits[-1, 3]) if len(commits) else 0
            n_blocks = int(np.count_nonzero(commits[:, 0] == PHASE_BLOCK)) if len(commits) else 0
            for name in COLUMNS:
                g["evaluated"][name].resize((n_rows,))
            for name in SURVIVOR_COLUMNS:
                g["survivors"][name].resize((n_surv,))
            g["stage_cpu"].resize((n_blocks, g["stage_cpu"].shape[1]))
            for name in ("funnel", "consistency"):
                if name in g:
                    del g[name]
            if "plans" in f:
                for name in list(f["plans"]):
                    del f["plans"][name]
            g.attrs["complete"] = False
            g.attrs["status"] = "interrupted"
            out = Committed(
                blocks={int(i) for p, i, _, _ in commits if p == PHASE_BLOCK},
                waves=int(np.count_nonzero(commits[:, 0] == PHASE_WAVE)) if len(commits) else 0,
                pruned_written=bool(np.any(commits[:, 0] == PHASE_PRUNED)) if len(commits) else False,
                rows=read_columns(g["evaluated"], RESUME_COLUMNS),
                survivors=read_columns(g["survivors"], SURVIVOR_COLUMNS),
                stage_cpu=np.asarray(g["stage_cpu"][...]),
            )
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


def read_columns(group: Any, spec: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The columns of ``group`` as numpy arrays (strings decoded)."""
    out: dict[str, np.ndarray] = {}
    for name, kind in spec.items():
        ds = group[name]
        if kind == "str":
            out[name] = np.asarray(ds.asstr()[...], dtype=object)
        else:
            out[name] = np.asarray(ds[...])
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


def read_elimination(path: str | Path) -> EliminationFile:
    """Read an elimination result file.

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
            evaluated = read_columns(g["evaluated"], COLUMNS)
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

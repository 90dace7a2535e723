"""Reading a result file for a report: its kind, its plans and, for eliminations, the columnar results.

Kinds (the root attribute ``kind``; files written before it existed are recognised by their request):

- ``"plan"``: ``celltool plan --out`` (one plan, the scene and the robot under ``/inputs``);
- ``"metrics"``: ``celltool metrics --out`` (every plan of a study; each plan's stats hold ``study``);
- ``"elimination"``: ``celltool eliminate`` (``/elimination`` with the evaluated compositions, the funnel
  and the consistency; the top K as plans), see docs/report.md and docs/elimination.md;
- ``"optimization"``: ``celltool optimize`` (``/optimization`` with every proposal; the top K as plans),
  see docs/optimize.md (read by :func:`celltool.optimize.read_search`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from celltool.errors import ResultFileError
from celltool.results import ResultFile, attr_text, read_results

#: The kinds of result file a report knows.
KINDS = ("plan", "metrics", "elimination", "optimization")

#: Columns of ``/elimination/evaluated`` and their kinds (Contract of the elimination result file).
EVALUATED_COLUMNS: dict[str, str] = {
    "rank": "int",
    "composition": "str",
    "n_motors": "int",
    "stage": "int",
    "passed": "bool",
    "pruned": "bool",
    "reason": "str",
    "lower_bound": "float",
    "cost": "float",
    "cpu_s": "float",
    "seed": "int",
}

#: How many distinct error messages a report quotes.
ERROR_MESSAGES = 5
#: Rows of the ``reason`` column read at a time when looking for errors (memory bound).
REASON_CHUNK = 1 << 18


@dataclass
class EliminationData:
    """The ``/elimination`` part of an elimination result file.

    Attributes:
        attrs: planner, planner_version, planner_overrides (dict), chain (list of dicts), top_k,
            exhaustive, seed, status, complete (whatever of them the file holds).
        space: the design space description (``/inputs/space``), or None.
        evaluated: column name -> (n,) array of the numeric columns (the text columns ``composition``
            and ``reason`` are not read: the top K's names come with their plans), or None; plus
            ``error`` (bool): the row's plan raised (its ``reason`` starts with :data:`celltool.elimination.store.ERROR_PREFIX`).
        error_messages: the first (at most :data:`ERROR_MESSAGES`) distinct messages of the plans that
            raised, in row order, without the prefix.
        funnel: ``[{"stage", "in", "out", "cpu_s"}, ...]``, or None.
        consistency: ``[{"composition", "costs", "seeds", "value"}, ...]``, or None.
        problems: what is missing or unreadable, one sentence each.
    """

    attrs: dict[str, Any] = field(default_factory=dict)
    space: dict[str, Any] | None = None
    evaluated: dict[str, np.ndarray] | None = None
    funnel: list[dict[str, Any]] | None = None
    consistency: list[dict[str, Any]] | None = None
    error_messages: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def n_evaluated(self) -> int:
        if not self.evaluated:
            return 0
        return int(len(next(iter(self.evaluated.values()))))


@dataclass
class Source:
    """A result file read for a report.

    Attributes:
        path: the file.
        results: the file as :func:`celltool.results.read_results` reads it (root attributes, inputs,
            complete plans).
        kind: one of :data:`KINDS`.
        elimination: the elimination part (elimination files only).
    """

    path: Path
    results: ResultFile
    kind: str
    elimination: EliminationData | None = None


def detect_kind(rf: ResultFile, has_elimination_group: bool) -> str:
    """The kind of a result file: its ``kind`` attribute, else what its request and contents say.

    Raises:
        ResultFileError: a ``kind`` this celltool does not know.
    """
    kind = rf.attrs.get("kind")
    if kind is not None:
        kind = attr_text(kind)
        if kind not in KINDS:
            raise ResultFileError(
                f"result file {rf.path} is of kind {kind!r}, which this celltool cannot report on "
                f"(known: {', '.join(KINDS)})"
            )
        return kind
    request = rf.attrs.get("request")
    command = request.get("command") if isinstance(request, dict) else None
    if has_elimination_group or command in ("eliminate", "elimination"):
        return "elimination"
    if command == "metrics" or any("study" in p.stats for p in rf.plans):
        return "metrics"
    return "plan"


def _json_attr(attrs: Any, key: str, problems: list[str]) -> Any:
    if key not in attrs:
        return None
    raw = attrs[key]
    if isinstance(raw, bytes | str | np.ndarray):
        try:
            return json.loads(attr_text(raw))
        except (json.JSONDecodeError, TypeError):
            problems.append(f"the elimination attribute {key!r} is not valid JSON")
            return None
    return raw


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode("utf-8")
    return value


def _column(ds: Any, kind: str) -> np.ndarray:
    if kind == "str":
        data = ds.asstr()[()] if ds.dtype.kind in ("O", "S") else ds[()]
        return np.asarray(data, dtype=object).reshape(-1)
    if kind == "bool":
        return np.asarray(ds[()], dtype=bool).reshape(-1)
    if kind == "int":
        return np.asarray(ds[()], dtype=np.int64).reshape(-1)
    return np.asarray(ds[()], dtype=float).reshape(-1)


def _error_rows(ds: Any, candidates: np.ndarray, n: int) -> tuple[np.ndarray, list[str]]:
    """Which rows' ``reason`` starts with :data:`celltool.elimination.store.ERROR_PREFIX`, and the first distinct messages.

    Only the ``candidates`` (rows planned without a finite cost: an error is never anything else) are
    looked at, read :data:`REASON_CHUNK` rows at a time, so a table of millions of rows costs little.
    """
    from celltool.elimination.store import ERROR_PREFIX, category_values, is_coded

    error = np.zeros(n, dtype=bool)
    messages: list[str] = []
    prefix = ERROR_PREFIX.encode()
    # the reasons are codes into the table of their distinct values beside them (else the strings)
    values = category_values(ds.parent, ds.name.rsplit("/", 1)[-1]) if is_coded(ds) else None
    for a in range(0, n, REASON_CHUNK):
        idx = candidates[(candidates >= a) & (candidates < a + REASON_CHUNK)]
        if not idx.size:
            continue
        chunk = ds[a : min(a + REASON_CHUNK, n)]
        if values is not None:
            chunk = values[np.asarray(chunk, dtype=np.int64)]
        for i in idx:
            raw = chunk[i - a]
            text = raw if isinstance(raw, bytes) else str(raw).encode()
            if text.startswith(prefix):
                error[i] = True
                msg = text[len(prefix) :].decode("utf-8", "replace")
                if len(messages) < ERROR_MESSAGES and msg not in messages:
                    messages.append(msg)
    return error, messages


def read_elimination(path: Path) -> EliminationData:
    """The ``/elimination`` group and ``/inputs/space`` of an elimination result file.

    Missing or malformed parts are listed in :attr:`EliminationData.problems` (the report says what is
    missing); nothing here raises for them.
    """
    import h5py

    out = EliminationData()
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ResultFileError(f"cannot read result file {path}: {exc}") from None
    with f:
        if "inputs" in f and "space" in f["inputs"]:
            try:
                space = json.loads(attr_text(f["inputs"]["space"][()]))
                out.space = space if isinstance(space, dict) else None
            except (json.JSONDecodeError, TypeError, ValueError):
                out.problems.append("the stored design space (/inputs/space) is not valid JSON")
        if "elimination" not in f:
            out.problems.append("the file has no /elimination group (no elimination results)")
            return out
        g = f["elimination"]
        attrs: dict[str, Any] = {}
        for key, value in g.attrs.items():
            attrs[key] = _plain(value)
        for key in ("planner_overrides", "chain"):
            attrs[key] = _json_attr(g.attrs, key, out.problems)
        out.attrs = attrs
        if not bool(attrs.get("complete", False)):
            out.problems.append(
                f"the elimination did not complete (status {attrs.get('status', 'unknown')!r}): "
                "the figures show what was evaluated before it stopped"
            )
        if "evaluated" in g:
            ev = g["evaluated"]
            cols: dict[str, np.ndarray] = {}
            for name, kind in EVALUATED_COLUMNS.items():
                if kind == "str":
                    continue  # the figures need the numbers only; millions of strings would fill memory
                if name not in ev:
                    out.problems.append(f"/elimination/evaluated has no column {name!r}")
                    continue
                try:
                    cols[name] = _column(ev[name], kind)
                except (TypeError, ValueError, OSError) as exc:
                    out.problems.append(f"/elimination/evaluated/{name} is unreadable ({exc})")
            lengths = {len(v) for v in cols.values()}
            if len(lengths) > 1:
                out.problems.append(
                    "the columns of /elimination/evaluated have different lengths "
                    f"({', '.join(f'{k} {len(v)}' for k, v in cols.items())}); they are cut to the shortest"
                )
                n = min(lengths)
                cols = {k: v[:n] for k, v in cols.items()}
            if not bool(attrs.get("complete", False)) and "commits" in g and cols:
                # an interrupted run: rows after the last commit may be half written
                commits = np.asarray(g["commits"][()]).reshape(-1, 4)
                n_rows = int(commits[-1, 2]) if len(commits) else 0
                if n_rows < min(len(v) for v in cols.values()):
                    out.problems.append(
                        f"only the {n_rows} committed rows of /elimination/evaluated are shown"
                    )
                    cols = {k: v[:n_rows] for k, v in cols.items()}
            if cols and "reason" in ev and "cost" in cols:
                n = min(len(v) for v in cols.values())
                unsolved = ~np.isfinite(cols["cost"][:n]) & ~np.isnan(cols["cost"][:n])
                if "pruned" in cols:
                    unsolved &= ~cols["pruned"][:n]
                try:
                    cols["error"], out.error_messages = _error_rows(ev["reason"], np.flatnonzero(unsolved), n)
                except (TypeError, ValueError, OSError) as exc:
                    out.problems.append(f"/elimination/evaluated/reason is unreadable ({exc})")
            out.evaluated = cols
        else:
            out.problems.append("the file has no /elimination/evaluated table")
        for key in ("funnel", "consistency"):
            if key not in g:
                if key == "funnel":
                    out.problems.append("the file has no /elimination/funnel")
                continue
            try:
                value = json.loads(attr_text(g[key][()]))
            except (json.JSONDecodeError, TypeError, ValueError):
                out.problems.append(f"/elimination/{key} is not valid JSON")
                continue
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                out.problems.append(f"/elimination/{key} is not a list of objects")
                continue
            setattr(out, key, value)
    return out


def load_source(path: str | Path) -> Source:
    """Read a result file for a report.

    Raises:
        ResultFileError: not a readable celltool result file, an unknown schema version or kind.
    """
    import h5py

    path = Path(path)
    rf = read_results(path)
    try:
        with h5py.File(path, "r") as f:
            has_elim = "elimination" in f
    except OSError as exc:  # pragma: no cover - read_results opened it a moment ago
        raise ResultFileError(f"cannot read result file {path}: {exc}") from None
    kind = detect_kind(rf, has_elim)
    elimination = read_elimination(path) if kind == "elimination" else None
    return Source(path=path, results=rf, kind=kind, elimination=elimination)


def as_float(value: Any, default: float = math.nan) -> float:
    """``float(value)``, or ``default`` for None and values that are not numbers."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


def as_dict(value: Any) -> dict[str, Any]:
    """``value`` when it is a dict, else an empty dict (for optional JSON objects of a file)."""
    return value if isinstance(value, dict) else {}

"""Long elimination runs a user can trust, through the real CLI, with the ``bound-stub`` test planner
(tests/elimination_planners.py: LB_seq times a factor in [1, 1.25), so the bound prunes; no VP-STO):

- a crash right after every commit of a run, then ``--resume``, gives the uninterrupted run's file;
- ``--resume`` of a complete file changes nothing; a ``--resume`` while another run writes is refused;
- the speculative branch and bound writes the same file for 1, 2 and 8 workers and on a Dask
  LocalCluster, equals ``--exhaustive``, and keeps 8 workers busy (plan occupancy);
- plans that raise are counted apart, summarised and end the run with exit code 9;
- a design space too large for int64 ranks is a usage error; ``--progress`` shows with ``--json``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from elimination_fixtures import run_in_process, subspace

from celltool.elimination.store import COLUMNS, VALUES_SUFFIX, read_columns

HERE = Path(__file__).parent
HALF = 40  # 80 compositions around the default arm: 16 survivors on the one-box scene
CELLTOOL = [sys.executable, "-c", "import sys; from celltool.cli.main import main; sys.exit(main())"]
#: what differs between runs of the same elimination: CPU and wall-clock figures, the command line
TIMES = {"cpu_s", "t_start", "t_end", "wall_time_s", "created", "command"}


def _args(out: Path, *extra: str, sleep: float = 0.2, block: int = 20) -> list[str]:
    """``eliminate`` of :data:`HALF` compositions on each side of the default arm with ``bound-stub``
    (sleeping ``sleep`` seconds per plan: long enough for plans to overlap on several workers), in
    screening blocks of ``block``."""
    return [
        "eliminate",
        "--scenario",
        "palletization:simple",
        "--seed",
        "0",
        "--boxes",
        "1",
        "--range",
        subspace(HALF),
        "--planner",
        "bound-stub",
        "-o",
        "max_nodes=3",
        "-o",
        f"sleep={sleep}",
        "--top",
        "2",
        "--block",
        str(block),
        "--json",
        "--out",
        str(out),
        *extra,
    ]


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """One cache for the module: the IK sets of the first run serve the others (content-keyed)."""
    return tmp_path_factory.mktemp("stub-cache")


@pytest.fixture
def stub(monkeypatch, cache) -> dict[str, str]:
    """The test planner plugin for this process and for subprocesses; returns the subprocess env."""
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "elimination_planners")
    path = os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    monkeypatch.setenv("PYTHONPATH", path)
    monkeypatch.setenv("CELLTOOL_CACHE_DIR", str(cache))
    return {**os.environ, "HDF5_USE_FILE_LOCKING": "FALSE"}


def _sub(args: list[str], env: dict[str, str], **extra_env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CELLTOOL, *args], capture_output=True, text=True, env={**env, **extra_env}, timeout=900
    )


def contents(path: Path) -> dict[str, object]:
    """Every dataset and attribute of a result file, CPU and wall-clock figures left out."""
    out: dict[str, object] = {}

    def strip(value: object) -> object:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in TIMES}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    def text(value: object) -> object:
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, str) and value[:1] in "[{":
            try:
                return strip(json.loads(value))
            except ValueError:
                pass
        return value.tolist() if isinstance(value, np.ndarray) else value

    def visit(name: str, obj: object) -> None:
        for key, value in obj.attrs.items():
            if key not in TIMES:
                out[f"{name}@{key}"] = text(value)
        if isinstance(obj, h5py.Dataset) and name.rsplit("/", 1)[-1] not in TIMES | {"stage_cpu"}:
            view = obj.asstr() if h5py.check_string_dtype(obj.dtype) else obj
            out[name] = text(view[()] if obj.shape == () else np.asarray(view[...]))

    with h5py.File(path, "r") as f:
        visit("/", f)
        f.visititems(visit)
    # repr: NaN compares equal to NaN in text (nan is "not planned" and "no time" in the columns)
    return {k: repr(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache) -> tuple[Path, dict]:
    """The uninterrupted run (1 worker)."""
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    env = {
        **os.environ,
        "CELLTOOL_LOAD_PLUGINS": "elimination_planners",
        "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
        "CELLTOOL_CACHE_DIR": str(cache),
    }
    done = _sub(_args(out), env)
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout)
    assert got["planned"] >= 2 and got["pruned_by_bound"] >= 5  # the bound decides something
    return out, got


def test_a_crash_after_every_commit_then_resume_gives_the_uninterrupted_file(reference, stub, tmp_path):
    ref, ref_json = reference
    with h5py.File(ref, "r") as f:
        phases = f["elimination/commits"][:, 0].tolist()
    assert phases.count(0) == 4 and phases.count(1) == ref_json["planned"] and phases[-1] == 2
    expected = contents(ref)
    for k in range(1, len(phases) + 1):
        out = tmp_path / f"crash{k}.h5"
        crashed = _sub(_args(out), stub, CELLTOOL_FAULT_EXIT_AFTER_COMMIT=str(k))
        assert crashed.returncode == 86, (k, crashed.stderr[-2000:])
        with h5py.File(out, "r") as f:
            assert f["elimination/commits"].shape[0] == k and not f["elimination"].attrs["complete"]
        code, stdout, err = run_in_process([*_args(out), "--resume"], stub["CELLTOOL_CACHE_DIR"])
        assert code == 0, (k, err[-2000:])
        resumed = json.loads(stdout)
        assert resumed["top"] == ref_json["top"] and resumed["blocks_resumed"] == min(k, 4)
        assert contents(out) == expected, f"the file resumed after commit {k} differs"


def test_show_of_a_stopped_run_says_where_it_stands(reference, stub, tmp_path):
    """``celltool show`` of a run stopped in its planning phase: its plans so far, the best cost and the
    current k-th best, and an upper bound on the plans left that the resumed run does not exceed."""
    ref, ref_json = reference
    done = json.loads(_sub(["show", str(ref), "--json"], stub).stdout)
    assert done["complete"] and done["progress"] is None
    out = tmp_path / "stopped.h5"
    crashed = _sub(_args(out, sleep=0.0), stub, CELLTOOL_FAULT_EXIT_AFTER_COMMIT="6")  # 4 blocks, 2 plans
    assert crashed.returncode == 86, crashed.stderr[-2000:]
    shown = _sub(["show", str(out), "--json"], stub)
    assert shown.returncode == 0, shown.stderr[-2000:]
    progress = json.loads(shown.stdout)["progress"]
    with h5py.File(out, "r") as f:
        ev = read_columns(f["elimination/evaluated"], {k: COLUMNS[k] for k in ("rank", "cost", "stage")})
        lb = f["elimination/survivors/lower_bound"][:]
        n_surv = f["elimination/survivors/rank"].shape[0]
        n_stages = len(json.loads(f["elimination"].attrs["chain"]))
    planned = ev["stage"] == n_stages - 1
    costs = np.sort(ev["cost"][planned])
    assert progress["plans"] == 2 == int(planned.sum())
    assert progress["best"]["cost"] == costs[0] and progress["kth_best"] == costs[1]  # --top 2
    best_row = int(np.flatnonzero(planned)[np.argmin(ev["cost"][planned])])
    assert progress["best"]["rank"] == int(ev["rank"][best_row])
    with h5py.File(out, "r") as f:
        assert progress["best"]["composition"] == f["elimination/evaluated/composition"].asstr()[best_row]
    assert progress["survivors"] == n_surv and progress["undecided"] == n_surv - 2
    assert progress["screened"] == progress["space"] == 2 * HALF  # every composition of the range
    assert progress["to_plan_at_most"] == int(np.sum(lb - 1e-6 <= costs[1])) - 2
    # the resumed run plans no more than that
    assert ref_json["planned"] - 2 <= progress["to_plan_at_most"] < progress["undecided"]
    text = _sub(["show", str(out)], stub).stdout
    assert "so far      2 plans" in text and f"at most {progress['to_plan_at_most']} of them to plan" in text
    assert "the 2nd best" in text


def test_consistency_runs_are_committed_one_by_one_and_kept_by_resume(stub, tmp_path):
    """With ``--consistency-top 2 --repeats 2`` every re-plan is a commit (phase 3, a row of
    /elimination/repeats); a crash after any of them, then ``--resume``, plans only the rest and gives
    the uninterrupted run's file and consistency."""
    extra = ("--consistency-top", "2", "--repeats", "2")
    ref = tmp_path / "ref.h5"
    done = _sub(_args(ref, *extra, sleep=0.0), stub)
    assert done.returncode == 0, done.stderr[-2000:]
    ref_json = json.loads(done.stdout)
    assert len(ref_json["consistency"]) == 2
    with h5py.File(ref, "r") as f:
        phases = f["elimination/commits"][:, 0].tolist()
        rows = read_columns(f["elimination/repeats"], {"rank": np.int64, "rep": np.int32})
    assert phases[-4:] == [3, 3, 3, 3] and phases.count(3) == 4
    assert sorted(zip(rows["rank"].tolist(), rows["rep"].tolist(), strict=True)) == sorted(
        (c["rank"], r) for c in ref_json["consistency"] for r in range(2)
    )
    expected = contents(ref)
    first = phases.index(3)
    for k in range(first, len(phases) + 1):  # the last plan or pruned commit, then every repeat
        out = tmp_path / f"crash{k}.h5"
        crashed = _sub(_args(out, *extra, sleep=0.0), stub, CELLTOOL_FAULT_EXIT_AFTER_COMMIT=str(k))
        assert crashed.returncode == 86, (k, crashed.stderr[-2000:])
        code, stdout, err = run_in_process(
            [*_args(out, *extra, sleep=0.0), "--resume"], stub["CELLTOOL_CACHE_DIR"]
        )
        assert code == 0, (k, err[-2000:])
        resumed = json.loads(stdout)
        assert resumed["repeats_resumed"] == max(0, k - first)  # the re-plans made before the crash
        strip = [{key: v for key, v in c.items() if key != "cpu_s"} for c in resumed["consistency"]]
        assert strip == [{key: v for key, v in c.items() if key != "cpu_s"} for c in ref_json["consistency"]]
        got = contents(out)
        assert got == expected, f"the file resumed after commit {k} differs"


def _cut_commits(path: Path, k: int) -> None:
    """As a crash in the middle of the commit after the k-th leaves a file: rows (and reason values)
    written after the k-th commit, its record not."""
    with h5py.File(path, "a") as f:
        g = f["elimination"]
        g["commits"].resize((k, g["commits"].shape[1]))
        for name in ("funnel", "consistency"):
            if name in g:
                del g[name]
        g.attrs["complete"] = False
        g.attrs["status"] = "interrupted"


def _to_string_reasons(path: Path) -> None:
    """Rewrite the file's reasons in the layout of files before the coded column: one string per row."""
    with h5py.File(path, "a") as f:
        ev = f["elimination/evaluated"]
        text = read_columns(ev, {"reason": COLUMNS["reason"]})["reason"]
        del ev["reason"], ev["reason" + VALUES_SUFFIX]
        ev.create_dataset(
            "reason", data=text.tolist(), dtype=h5py.string_dtype("utf-8"), maxshape=(None,), chunks=(4096,)
        )


def test_reasons_are_coded_and_rows_written_after_the_last_commit_are_dropped(reference, stub, tmp_path):
    ref, ref_json = reference
    with h5py.File(ref, "r") as f:
        ev = f["elimination/evaluated"]
        codes = ev["reason"][...]
        values = ev["reason" + VALUES_SUFFIX].asstr()[...]
        commits = f["elimination/commits"][...]
        assert codes.dtype == np.int32 and ev["cost"].compression == "gzip"
        # every distinct reason once, in order of first appearance
        assert len(set(values.tolist())) == len(values) == codes.max() + 1 < len(codes)
        assert [int(c) for c in dict.fromkeys(codes.tolist())] == list(range(len(values)))
        assert any(v.startswith("lower bound") for v in values) and "" in values.tolist()
    expected = contents(ref)
    # a crash inside the commit of the second block: its rows and its new reason values are in the file
    first_blocks = int(np.flatnonzero(commits[:, 0] == 0)[0]) + 1
    out = tmp_path / "cut.h5"
    shutil.copy(ref, out)
    _cut_commits(out, first_blocks)
    code, stdout, err = run_in_process([*_args(out), "--resume"], stub["CELLTOOL_CACHE_DIR"])
    assert code == 0, err[-2000:]
    assert json.loads(stdout)["top"] == ref_json["top"]
    assert contents(out) == expected


def _resume_from_half(old: Path, ref: Path, ref_json: dict, stub: dict[str, str]) -> None:
    """Cut ``old`` (a copy of ``ref`` in another layout) back to half of ``ref``'s commits, resume it, and
    check that the resumed run finds ``ref``'s top plans."""
    with h5py.File(ref, "r") as f:
        n_commits = f["elimination/commits"].shape[0]
    _cut_commits(old, n_commits // 2)
    code, stdout, err = run_in_process([*_args(old), "--resume"], stub["CELLTOOL_CACHE_DIR"])
    assert code == 0, err[-2000:]
    assert json.loads(stdout)["top"] == ref_json["top"]


def test_a_file_with_string_reasons_is_read_and_resumed_in_its_layout(reference, stub, tmp_path):
    from celltool.elimination.store import read_elimination

    ref, ref_json = reference
    old = tmp_path / "old.h5"
    shutil.copy(ref, old)
    _to_string_reasons(old)
    want = read_elimination(ref).evaluated
    got = read_elimination(old).evaluated
    assert got["reason"].tolist() == want["reason"].tolist()
    # the report's own reader: the same rows and errors from both layouts
    from celltool.report.source import read_elimination as report_rows

    a, b = report_rows(ref), report_rows(old)
    assert a.problems == b.problems and a.error_messages == b.error_messages
    assert sorted(a.evaluated) == sorted(b.evaluated) and "error" in a.evaluated
    for name in a.evaluated:
        np.testing.assert_array_equal(a.evaluated[name], b.evaluated[name])
    _resume_from_half(old, ref, ref_json, stub)
    with h5py.File(old, "r") as f:
        assert f["elimination/evaluated/reason"].dtype.kind == "O"
        assert "reason" + VALUES_SUFFIX not in f["elimination/evaluated"]
    again = read_elimination(old).evaluated
    for name in ("rank", "stage", "reason", "seed", "composition"):
        assert again[name].tolist() == want[name].tolist(), name
    for name in ("lower_bound", "cost"):
        np.testing.assert_array_equal(again[name], want[name])


def _to_variable_compositions(path: Path) -> None:
    """Rewrite the file's compositions in the layout of files before the fixed-width column: one
    variable-length string per row, uncompressed, in ``evaluated`` and ``survivors``."""
    with h5py.File(path, "a") as f:
        for group in ("evaluated", "survivors"):
            g = f["elimination"][group]
            text = g["composition"].asstr()[...].tolist()
            del g["composition"]
            g.create_dataset(
                "composition", data=text, dtype=h5py.string_dtype("utf-8"), maxshape=(None,), chunks=(4096,)
            )


def test_compositions_are_fixed_width_compressed_and_name_their_rank(reference):
    from celltool.robot import DesignSpace

    ref, _ = reference
    with h5py.File(ref, "r") as f:
        space = json.loads(f["inputs/space"][()])
        ds = DesignSpace(
            max_modules=space["max_modules"], max_motors=space["max_motors"], min_motors=space["min_motors"]
        )
        assert ds.text_width() == 40  # base (4) + tool (3) + 8 interior places of 3, 9 separators
        for group in ("evaluated", "survivors"):
            col = f["elimination"][group]["composition"]
            assert col.dtype.kind == "S" and col.dtype.itemsize == ds.text_width(), group
            assert col.compression == "gzip", group
            names = col.asstr()[...]
            ranks = f["elimination"][group]["rank"][...]
            assert len(names) == len(ranks) > 0
            assert names.tolist() == [ds.unrank(int(r)).text for r in ranks], group


def test_fixed_width_refuses_a_composition_longer_than_its_field(tmp_path):
    from celltool.elimination.store import _columns_group, _fixed_width

    with h5py.File(tmp_path / "w.h5", "w") as f:
        _columns_group(f, "rows", {"composition": "str"}, {"composition": 8})
        col = f["rows/composition"]
        assert _fixed_width(col, ["base-vac", "é-vac"]).tolist() == [b"base-vac", "é-vac".encode()]
        with pytest.raises(ValueError, match="9 bytes does not fit the 8-byte column"):
            _fixed_width(col, ["base-mvac"])


def test_a_file_with_variable_length_compositions_is_read_and_resumed_in_its_layout(
    reference, stub, tmp_path
):
    from celltool.elimination.store import read_elimination

    ref, ref_json = reference
    old = tmp_path / "old.h5"
    shutil.copy(ref, old)
    _to_variable_compositions(old)
    want = read_elimination(ref).evaluated
    assert read_elimination(old).evaluated["composition"].tolist() == want["composition"].tolist()
    _resume_from_half(old, ref, ref_json, stub)
    with h5py.File(old, "r") as f:
        for group in ("evaluated", "survivors"):
            assert f["elimination"][group]["composition"].dtype.kind == "O", group
    again = read_elimination(old).evaluated
    for name in ("rank", "stage", "reason", "seed", "composition"):
        assert again[name].tolist() == want[name].tolist(), name


def test_resume_of_a_complete_file_changes_nothing(reference, stub, tmp_path):
    ref, ref_json = reference
    out = tmp_path / "done.h5"
    shutil.copy(ref, out)
    before = out.read_bytes()
    code, stdout, err = run_in_process([*_args(out), "--resume"], stub["CELLTOOL_CACHE_DIR"])
    assert code == 0, err
    assert out.read_bytes() == before
    assert f"{out} is complete; nothing to resume" in err
    got = json.loads(stdout)
    for key in ("top", "planned", "pruned_by_bound", "survivors", "evaluated", "consistency"):
        assert got[key] == ref_json[key]
    assert [{**s, "cpu_s": 0} for s in got["funnel"]] == [{**s, "cpu_s": 0} for s in ref_json["funnel"]]


def test_a_resume_while_another_run_writes_the_file_is_refused(stub, tmp_path):
    out = tmp_path / "busy.h5"
    # a run that plans for a long time (the stub sleeps 60 s per plan): it holds the file meanwhile
    proc = subprocess.Popen(
        [*CELLTOOL, *_args(out, sleep=60)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=stub
    )
    try:
        deadline = time.time() + 600
        commits = 0
        while time.time() < deadline and proc.poll() is None and commits < 4:
            try:
                with h5py.File(out, "r", locking=False) as f:
                    commits = f["elimination/commits"].shape[0]
            except (OSError, KeyError):
                pass
            time.sleep(0.1)
        assert proc.poll() is None and commits == 4, "the run should be planning now"
        before = out.read_bytes()
        code, _, err = run_in_process([*_args(out, sleep=60), "--resume"], stub["CELLTOOL_CACHE_DIR"])
        assert code == 7, err
        assert err.strip().splitlines()[-1] == (
            f"celltool: error: result file {out} is being written by another celltool run; "
            "choose another name or wait for it to finish"
        )
        assert out.read_bytes() == before
    finally:
        proc.kill()
        proc.wait()


def test_same_file_for_1_2_8_workers_and_dask_and_equal_to_exhaustive(reference, stub, tmp_path):
    ref, ref_json = reference
    expected = contents(ref)
    for flags in (["--workers", "2"], ["--workers", "8"], ["--dask-local", "2"]):
        out = tmp_path / f"w{'-'.join(flags)}.h5"
        done = _sub(_args(out, *flags), stub)
        assert done.returncode == 0, (flags, done.stderr[-2000:])
        got = json.loads(done.stdout)
        assert contents(out) == expected, flags
        assert got["plan_window"] == int(flags[1])
        # the first `window` plans start before any result: those beyond the reference's are wasted
        assert got["plans_wasted"] >= min(int(flags[1]), ref_json["survivors"]) - ref_json["planned"]
    exh = tmp_path / "exh.h5"
    done = _sub(_args(exh, "--exhaustive", "--workers", "2"), stub)
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout)
    assert got["top"] == ref_json["top"] and got["pruned_by_bound"] == 0
    assert got["planned"] == ref_json["planned"] + ref_json["pruned_by_bound"]


def test_eight_workers_stay_busy_while_planning(stub, tmp_path):
    """Occupancy is structural: the scheduler keeps min(workers, undecided) plans submitted; the stub
    makes every plan last 8 s (sleeping, no CPU), so the client's own work between results and the
    spread of the workers' own work (the robot model, the bound) are small beside it, and 16 survivors
    make two rounds of 8. Blocks of 10 start all 8 worker processes during the screening."""
    out = tmp_path / "busy.h5"
    done = _sub(_args(out, "--workers", "8", "--exhaustive", sleep=8.0, block=10), stub)
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout)
    assert got["planned"] == got["survivors"] >= 16
    assert got["plan_occupancy"] >= 0.9
    with h5py.File(out, "r") as f:
        ev = f["elimination/evaluated"]
        planned = ev["stage"][...] == len(got["funnel"]) - 1
        t0, t1 = ev["t_start"][...][planned], ev["t_end"][...][planned]
    assert np.all(np.isfinite(t0)) and np.all(t1 >= t0 + 8.0)
    # from the file: at every plan's start, the plans in flight (itself included)
    starts = np.sort(t0)
    in_flight = [int(np.count_nonzero((t0 <= s) & (t1 > s))) for s in starts]
    assert max(in_flight) == 8


def test_plans_that_raise_are_counted_apart_and_end_with_exit_9(stub, tmp_path):
    out = tmp_path / "err.h5"
    code, stdout, err = run_in_process(
        _args(out, "--exhaustive", "-o", "fail=0.4"), stub["CELLTOOL_CACHE_DIR"]
    )
    assert code == 9, err
    got = json.loads(stdout)
    plan = got["funnel"][-1]
    assert 0 < got["errors"] == plan["errors"] < plan["in"]
    assert plan["out"] == plan["in"] - plan["errors"]  # the stub finds a motion whenever it does not raise
    assert got["errors_first"] and all("stub failure for base-" in m for m in got["errors_first"])
    assert len(got["errors_first"]) == min(5, got["errors"])
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"celltool: error: {got['errors']} of {got['planned']} plans raised")
    assert got["errors_first"][0] in last and "Traceback" not in err
    with h5py.File(out, "r") as f:
        assert bool(f["elimination"].attrs["complete"])
        reasons = read_columns(f["elimination/evaluated"], {"reason": COLUMNS["reason"]})["reason"]
        assert sum(r.startswith("error: ") for r in reasons) == got["errors"]
        assert len(f["plans"]) == 2
    from celltool.report.source import read_elimination as report_rows

    rows = report_rows(out)
    assert int(rows.evaluated["error"].sum()) == got["errors"]
    assert rows.error_messages and all("stub failure for base-" in m for m in rows.error_messages)
    shown = json.loads(run_in_process(["show", str(out), "--json"], stub["CELLTOOL_CACHE_DIR"])[1])
    assert shown["errors"] == got["errors"] and shown["criteria_errors"] == 0


def test_a_design_space_too_large_for_the_result_file_is_a_usage_error(tmp_path):
    out = tmp_path / "huge.h5"
    code, stdout, err = run_in_process(
        ["eliminate", "--max-modules", "30", "--sample", "10", "--out", str(out)], tmp_path
    )
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "2^63 - 1" in lines[0] and "--max-modules" in lines[0]
    assert not out.exists()


def test_a_sample_of_a_large_space_is_drawn_deterministically():
    from celltool.elimination.run import MAX_SPACE, sample_ranks
    from celltool.hashing import derive_rng

    a = sample_ranks(MAX_SPACE, 10, derive_rng(0, "s"))
    assert a == sample_ranks(MAX_SPACE, 10, derive_rng(0, "s")) and len(set(a)) == 10
    assert all(0 <= r < MAX_SPACE for r in a) and max(a) > 2**62  # spread over the whole space


def test_progress_shows_with_json(reference, stub, tmp_path):
    out = tmp_path / "p.h5"
    shutil.copy(reference[0], out)
    code, stdout, err = run_in_process(["--progress", *_args(out), "--resume"], stub["CELLTOOL_CACHE_DIR"])
    assert code == 0, err
    assert json.loads(stdout)["top"] == reference[1]["top"]
    assert "celltool: eliminate: screened 80/80" in err


BOOM_PLUGIN = """
import celltool
from celltool.api import Options
from celltool.elimination.criteria import PASS


class BoomOptions(Options):
    pass


class Boom:
    name = "boom"
    version = "1"
    Options = BoomOptions
    cost = "nothing: it raises for odd ranks"
    needs_model = False

    def __init__(self, options, setup):
        pass

    def check(self, candidates):
        if any(c.rank % 2 for c in candidates):
            raise ValueError("odd rank")
        return [PASS for _ in candidates]


@celltool.hookimpl
def celltool_register_criteria(register):
    register(Boom)
"""


def test_a_criterion_that_raises_is_counted_in_its_stage(stub, tmp_path, monkeypatch):
    (tmp_path / "boom_criterion.py").write_text(BOOM_PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("CELLTOOL_LOAD_PLUGINS", "elimination_planners,boom_criterion")
    chain = "motors,reach,wrist-centre,rank,ik,payload,boom"
    out = tmp_path / "boom.h5"
    code, stdout, err = run_in_process(_args(out, "--criteria", chain), stub["CELLTOOL_CACHE_DIR"])
    assert code == 0, err
    got = json.loads(stdout)
    boom = got["funnel"][6]
    assert boom["stage"] == "boom" and 0 < boom["errors"] == boom["in"] - boom["out"] < boom["in"]
    assert got["criteria_errors"] == boom["errors"] and got["errors"] == 0
    assert (
        f"{boom['errors']} compositions were rejected because a criterion raised (boom {boom['errors']}"
        in err
    )
    with h5py.File(out, "r") as f:
        ev = f["elimination/evaluated"]
        odd = ev["rank"][...] % 2 == 1
        rejected = ev["stage"][...] == 6
        assert np.all(odd[rejected]) and rejected.sum() == boom["errors"]
        reasons = read_columns(ev, {"reason": COLUMNS["reason"]})["reason"]
        assert all(r.startswith("error in boom: ValueError: odd rank") for r in reasons[rejected])
    # show counts them from the per-block counts, without reading every row's reason; a file without
    # those counts (an older celltool's) from the reasons: the same number
    from celltool.elimination.summary import summarize_elimination

    shown = summarize_elimination(out)
    assert shown["criteria_errors"] == boom["errors"] and shown["errors"] == 0
    old = tmp_path / "old.h5"
    shutil.copy(out, old)
    with h5py.File(old, "a") as f:
        del f["elimination/stage_errors"]
    assert summarize_elimination(old)["criteria_errors"] == boom["errors"]


def test_a_crash_while_speculative_plans_are_in_flight_resumes_to_the_same_file(reference, stub, tmp_path):
    """8 workers start 8 plans at once; the crash comes right after the first plan is committed (commit
    5), the resume runs on 2 workers: the uninterrupted 1-worker run's file all the same."""
    ref, ref_json = reference
    out = tmp_path / "spec.h5"
    crashed = _sub(_args(out, "--workers", "8"), stub, CELLTOOL_FAULT_EXIT_AFTER_COMMIT="5")
    assert crashed.returncode == 86, crashed.stderr[-2000:]
    done = _sub([*_args(out, "--workers", "2"), "--resume"], stub)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout)["plans_resumed"] == 1
    assert contents(out) == contents(ref)

"""``celltool optimize`` and the sampling optimizers (``evolution``, ``tpe``, a third-party one).

The end-to-end runs search the 36 compositions below the default arm's first six modules (a whole prefix
subtree of the space with >= 4 motors) on the one-box simple scene of seed 0 with cheap planner settings;
``eliminate --exhaustive`` over the same ranks gives the exact optimum to compare with.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from elimination_fixtures import cheap_flags, run_in_process

from celltool.robot import DEFAULT_COMPOSITION, Composition, DesignSpace

CELLTOOL = [sys.executable, "-c", "import sys; from celltool.cli.main import main; sys.exit(main())"]


def _subtree(k: int) -> tuple[int, int]:
    """The rank range of the compositions sharing the default arm's first ``k`` modules (>= 4 motors)."""
    return DesignSpace(min_motors=4).prefix_range(DEFAULT_COMPOSITION, k)


SMALL = _subtree(6)  # 36 compositions: 8 of them pass the criteria on the one-box scene
SCENE = ["--scenario", "palletization:simple", "--seed", "0", "--boxes", "1"]


def _optimize(*extra: str) -> list[str]:
    return ["optimize", *SCENE, "--range", f"{SMALL[0]}:{SMALL[1]}", *cheap_flags(), *extra]


def _run(args: list[str], cache: Path) -> dict:
    code, out, err = run_in_process(args, cache)
    assert code == 0, err[-2000:]
    return json.loads(out)


def _same(obj: dict) -> dict:
    """What must not vary between runs: everything but CPU times and resume counters."""
    drop = {"batches_resumed", "funnel"}
    out = {k: v for k, v in obj.items() if k not in drop}
    out["funnel"] = [{k: v for k, v in s.items() if k != "cpu_s"} for s in obj["funnel"]]
    return out


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def exact(cache):
    """``eliminate --exhaustive`` over the same 36 compositions: the exact optimum."""
    args = ["eliminate", *SCENE, "--range", f"{SMALL[0]}:{SMALL[1]}", *cheap_flags(), "--exhaustive"]
    return _run([*args, "--top", "1", "--json"], cache)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache):
    """An evolution run with a result file (budget 4, batches of 4), the file's summary and report."""
    out = tmp_path_factory.mktemp("ref") / "opt.h5"
    obj = _run(_optimize("--budget", "4", "--batch", "4", "--top", "2", "--json", "--out", str(out)), cache)
    return obj, out


# ---------------------------------------------------------------------------- proposals and operators


def _valid(space: DesignSpace, lo: int, hi: int, rank: int) -> None:
    comp = space.unrank(rank)
    again = Composition.parse(
        comp.text, space.library, max_modules=space.max_modules, max_motors=space.max_motors
    )
    assert again.modules[0].is_base and again.modules[-1].is_tool
    assert space.min_motors <= again.n_motors <= space.max_motors
    assert lo <= space.rank(again) < hi


@pytest.mark.parametrize("name", ["evolution", "tpe"])
@pytest.mark.parametrize("where", ["subtree", "space"])
def test_every_proposal_is_a_valid_new_composition_of_the_space(name, where):
    """Ask and tell (scores drawn at random) for 6 batches: every proposal is a composition of the space
    within the bounds and the range, none proposed twice."""
    from celltool.api import parse_options
    from celltool.optimize import CompositionGrammar, Trial
    from celltool.plugins import get_plugin_manager

    if where == "space":  # other bounds, the whole space
        space = DesignSpace(min_motors=5, max_modules=9)
        lo, hi = 0, space.count()
    else:  # the 1,600 compositions below the default arm's first five modules
        space = DesignSpace(min_motors=4)
        lo, hi = _subtree(5)
    cls = get_plugin_manager().get_optimizer(name)
    start = {"initial": 8} if name == "evolution" else {"n_startup": 8}
    opts = parse_options(cls.Options, {"range": (lo, hi), **start}, component=name)
    grammar = CompositionGrammar(space, lo, hi)
    module = sys.modules[cls.__module__]
    proposer = (module.EvolutionProposer if name == "evolution" else module.TPEProposer)(
        grammar, opts, np.random.default_rng(3), 6
    )
    rng = np.random.default_rng(4)
    seen: dict[int, Trial] = {}
    for b in range(6):
        ranks = proposer.ask(8, seen)
        assert len(ranks) == 8 and len(set(ranks)) == 8 and not set(ranks) & set(seen)
        trials = []
        for r in ranks:
            _valid(space, lo, hi, r)
            cost = float(rng.uniform(1, 3))
            trials.append(Trial(r, space.unrank(r).text, 6, b, 7, True, True, False, "", 1.0, cost, 1, 0.0))
            seen[r] = trials[-1]
        proposer.tell(trials)


def test_evolution_parents_are_the_best_of_every_trial_told():
    """The parents kept incrementally equal the first ``population`` of every trial told sorted by the
    population order, batch after batch (planned, deferred survivors planned later, rejected at every
    stage, ties in score broken by rank)."""
    from celltool.api import parse_options
    from celltool.optimize import CompositionGrammar, Trial
    from celltool.plugins import get_plugin_manager

    space = DesignSpace(min_motors=4)
    lo, hi = _subtree(5)
    cls = get_plugin_manager().get_optimizer("evolution")
    opts = parse_options(cls.Options, {"range": (lo, hi), "population": 7}, component="evolution")
    module = sys.modules[cls.__module__]
    n_crit = 6
    proposer = module.EvolutionProposer(
        CompositionGrammar(space, lo, hi), opts, np.random.default_rng(0), n_crit
    )
    rng = np.random.default_rng(5)
    ranks = rng.permutation(np.arange(lo, hi))[:400].tolist()
    deferred: list[int] = []
    for b in range(20):
        trials = []
        for r in ranks[b * 20 : (b + 1) * 20]:
            kind = int(rng.integers(4))
            stage = int(rng.integers(1, n_crit)) if kind == 0 else n_crit
            planned, passed = kind >= 2, kind == 3
            cost = float(rng.choice([2.0, 2.5, rng.uniform(1, 3)])) if passed else math.inf
            trials.append(
                Trial(r, space.unrank(r).text, 6, b, stage, planned, passed, False, "", 1.5, cost, 1, 0.0)
            )
            if kind == 1:
                deferred.append(r)
        for r in deferred[: int(rng.integers(3))]:  # deferred survivors planned in a later batch
            trials.append(
                Trial(
                    r,
                    space.unrank(r).text,
                    6,
                    b,
                    n_crit,
                    True,
                    bool(rng.integers(2)),
                    False,
                    "",
                    1.5,
                    float(rng.uniform(1, 3)),
                    1,
                    0.0,
                )
            )
            deferred.remove(r)
        proposer.tell(trials)
        prior = proposer.prior()
        brute = sorted(proposer.latest.values(), key=lambda t: proposer._key(t, prior))
        assert proposer.parents() == [t.rank for t in brute[:7]]


@pytest.mark.parametrize("op", ["insert", "delete", "swap", "replace"])
def test_variation_operators_keep_base_first_tool_last_and_fit(op):
    from celltool_plugins.optimizer_evolution import mutate

    from celltool.optimize import CompositionGrammar

    space = DesignSpace(min_motors=4)
    grammar = CompositionGrammar(space)
    rng = np.random.default_rng(0)
    parent = list(Composition.parse(DEFAULT_COMPOSITION, space.library).ids)
    changed = 0
    for _ in range(200):
        child = mutate(parent, op, grammar, rng)
        assert child[0] == "base" and space.library[child[-1]].is_tool
        assert all(not space.library[m].is_tool and not space.library[m].is_base for m in child[1:-1])
        if op in ("insert", "delete"):
            assert len(child) in (len(parent), len(parent) + (1 if op == "insert" else -1))
        if op != "swap":  # a swap may put modules next to each other that do not fit
            assert all(grammar.fits(a, b) for a, b in zip(child[:-1], child[1:], strict=True))
        changed += child != parent
    assert changed >= 150


# ---------------------------------------------------------------------------- end to end


def test_budget_screening_and_the_file(reference, exact):
    """Plans never exceed the budget; only proposals that passed every criterion are planned; a survivor
    left unplanned had a bound that could not beat the best so far (or no budget was left); the file holds
    every proposal with its batch and the best so far, and the top plans."""
    obj, out = reference
    from celltool.optimize import read_search, trials_from_rows

    assert obj["status"] == "ok" and obj["planned"] <= 4
    sf = read_search(out)
    ev = sf.evaluated
    n_crit = 6
    assert len(set(ev["rank"].tolist())) == obj["evaluated"]
    assert set(ev["batch"].tolist()) == set(range(obj["batches"]))
    assert np.all(np.diff(ev["batch"]) >= 0)
    planned = ev["stage"] == n_crit + 1
    assert int(planned.sum()) == obj["planned"]
    assert np.all(np.isnan(ev["cost"][~planned])) and np.all(ev["seed"][ev["stage"] < n_crit] == -1)
    trials = trials_from_rows(ev, n_crit + 1)
    best = np.inf
    first: dict = {}
    for t in trials:
        if t.pruned:
            assert t.stage == n_crit and (t.lower_bound >= best - 1e-6 or "budget" in t.reason)
        if t.deferred:
            assert t.stage == n_crit and np.isfinite(t.lower_bound) and t.rank not in first
        if t.rank in first:  # a survivor evolution deferred, planned in a later batch: its second row
            earlier = first[t.rank]
            assert earlier.deferred and t.planned and t.batch > earlier.batch and t.seed == earlier.seed
        first.setdefault(t.rank, t)
        if t.passed:
            best = min(best, t.cost)
    assert len(ev["rank"]) == obj["evaluated"] + sum(
        1 for t in first.values() if t.deferred and t.rank in {u.rank for u in trials if u.planned}
    )
    assert ev["best"][-1] == pytest.approx(obj["best"]["cost"])
    assert obj["best"]["cost"] >= exact["best"]["cost"] - 1e-9
    assert obj["best_so_far"][-1][1] == pytest.approx(obj["best"]["cost"])
    assert len(sf.plans) == len(obj["top"]) <= 2
    # compositions in fields of the space's text width (compressed), naming their ranks
    import h5py

    space = DesignSpace(min_motors=4)
    assert [space.rank(c) for c in ev["composition"]] == ev["rank"].tolist()
    with h5py.File(out, "r") as f:
        col = f["optimization/evaluated/composition"]
        assert col.dtype.itemsize == space.text_width() and col.compression == "gzip"


def test_full_budget_finds_the_exact_optimum(cache, exact):
    """With a budget as large as the subtree's survivors, both optimizers end at the elimination's optimum
    (same plan seeds, same costs): the bound only skips plans that cannot beat the best."""
    for name in ("evolution", "tpe"):
        obj = _run(_optimize("--optimizer", name, "--budget", "8", "--json"), cache)
        assert obj["best"]["composition"] == exact["best"]["composition"], name
        assert obj["best"]["cost"] == pytest.approx(exact["best"]["cost"], abs=1e-12)
        assert obj["best"]["seed"] == exact["best"]["seed"]


def test_workers_1_and_2_identical(tmp_path, reference):
    """Each run on its own fresh cache (nothing shared): identical proposals, plans and results."""
    args = _optimize("--budget", "4", "--batch", "4", "--top", "2", "--json")
    one = _run(args, tmp_path / "c1")
    two = _run([*args, "--workers", "2"], tmp_path / "c2")
    assert _same(one) == _same(two)
    ref = reference[0]
    assert _same(one) == {**_same(ref), "out": None}


def test_kill_9_and_resume_identical(tmp_path, reference):
    """A real SIGKILL after the first batch's commit (the run pauses there, so the kill cannot race the
    run's end), then --resume: the uninterrupted run's result."""
    out = tmp_path / "r.h5"
    env = {
        **os.environ,
        "CELLTOOL_CACHE_DIR": str(tmp_path / "cold"),
        "HDF5_USE_FILE_LOCKING": "FALSE",
        "CELLTOOL_FAULT_PAUSE_AFTER_COMMIT": "1",
    }
    args = _optimize("--budget", "4", "--batch", "4", "--top", "2", "--json", "--out", str(out))
    proc = subprocess.Popen([*CELLTOOL, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    import h5py

    commits = 0
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(out, "r") as f:
                commits = f["optimization/commits"].shape[0]
        except (OSError, KeyError):
            pass
        if commits >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else "ended"
    assert commits == 1
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    del env["CELLTOOL_FAULT_PAUSE_AFTER_COMMIT"]
    with h5py.File(out, "r") as f:
        assert not f["optimization"].attrs["complete"]
    done = subprocess.run(
        [*CELLTOOL, *args, "--resume"], capture_output=True, text=True, env=env, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout)
    assert got["batches_resumed"] >= 1
    assert _same(got) == {**_same(reference[0]), "out": str(out)}


def test_resume_of_a_complete_file_changes_nothing(reference, tmp_path, cache, monkeypatch):
    """--resume of a finished file: read only (byte for byte the same), no screening and no plan (both
    raise here; one worker runs in this process), the first run's result."""
    import celltool.elimination.chain
    import celltool.evaluate

    def no_work(*_args, **_kwargs):
        raise AssertionError("a complete file is resumed without any work")

    monkeypatch.setattr(celltool.evaluate, "evaluate", no_work)
    monkeypatch.setattr(celltool.elimination.chain, "screen_block", no_work)
    obj, out = reference
    done = tmp_path / "done.h5"
    done.write_bytes(Path(out).read_bytes())
    before = done.read_bytes()
    args = _optimize("--budget", "4", "--batch", "4", "--top", "2", "--json", "--out", str(done), "--resume")
    code, stdout, err = run_in_process(args, cache)
    assert code == 0, err[-2000:]
    assert done.read_bytes() == before
    assert f"{done} is complete; nothing to resume (it is not changed)" in err
    got = json.loads(stdout)
    assert got["batches_resumed"] == got["batches"] == obj["batches"]
    assert {**got, "batches_resumed": 0, "out": None} == {**obj, "batches_resumed": 0, "out": None}


def _file_rows(path: Path) -> dict:
    """An optimization file's rows, funnel, best and top plans without the CPU and wall-clock columns."""
    from celltool.optimize import read_search

    sf = read_search(path)

    def plain(v):  # NaN -> None, so that equal rows compare equal
        return [None if isinstance(x, float) and np.isnan(x) else x for x in np.asarray(v).tolist()]

    rows = {k: plain(v) for k, v in sf.evaluated.items() if k != "cpu_s"}
    plans = [(p.cost, p.seed, p.stats.get("optimization")) for p in sf.plans]
    return {
        "rows": rows,
        "funnel": [{k: v for k, v in s.items() if k != "cpu_s"} for s in sf.funnel],
        "best": sf.best,
        "plans": plans,
    }


def test_dask_local_2_gives_the_local_pool_file(reference, tmp_path, cache):
    """A 2-worker LocalCluster: the same result and file rows as the local pool. The reference's cache
    keeps it cheap (the IK sets are read, not recomputed; the orchestration (batches, seeds, the order
    of the rows) is what differs between the engines; test_dask_eliminate.py computes on a cold one)."""
    obj, out = reference
    dask = tmp_path / "dask.h5"
    args = _optimize("--budget", "4", "--batch", "4", "--top", "2", "--json", "--out", str(dask))
    got = _run([*args, "--dask-local", "2"], cache)
    assert _same(got) == {**_same(obj), "out": str(dask)}
    assert _file_rows(dask) == _file_rows(out)
    assert len(set(_file_rows(dask)["rows"]["rank"])) == obj["evaluated"] and obj["planned"] >= 1


def test_show_render_report(reference, tmp_path, cache):
    obj, out = reference
    from celltool.report import build_report

    code, stdout, err = run_in_process(["show", str(out), "--json"], cache)
    assert code == 0, err
    s = json.loads(stdout)
    assert s["kind"] == "optimization" and s["optimizer"] == "evolution"
    assert s["evaluated"] == obj["evaluated"] and s["planned"] == obj["planned"]
    assert s["top"][0]["composition"] == obj["best"]["composition"]
    code, stdout, err = run_in_process(["show", str(out)], cache)
    assert code == 0 and obj["best"]["composition"] in stdout
    gif = tmp_path / "best.gif"
    code, _, err = run_in_process(
        ["render", str(out), "--rank", "1", "-o", str(gif), "--fps", "4", "--width", "64", "--height", "48"],
        cache,
    )
    assert code == 0 and gif.stat().st_size > 0, err
    report = build_report(out, render=False)
    fig = report.figure("optimization-progress")
    assert list(fig.data["plans"]) == list(range(1, obj["planned"] + 1))
    assert fig.data["best"][-1] == pytest.approx(obj["best"]["cost"])
    top = build_report(out).figure("elimination-top")  # rendered, as `celltool report` does by default
    assert top.data["titles"][0].startswith(f"#1 {obj['best']['composition']}")


def test_report_draws_the_given_optimum(tmp_path, cache, exact):
    """--optimum FILE (an elimination file) stores the exact optimum; the report draws it as a line."""
    elim = tmp_path / "exact.h5"
    args = ["eliminate", *SCENE, "--range", f"{SMALL[0]}:{SMALL[1]}", *cheap_flags(), "--exhaustive"]
    _run([*args, "--top", "1", "--json", "--out", str(elim)], cache)
    out = tmp_path / "opt.h5"
    obj = _run(
        _optimize("--optimizer", "tpe", "--budget", "2", "--json", "--out", str(out), "--optimum", str(elim)),
        cache,
    )
    assert obj["optimum"] == pytest.approx(exact["best"]["cost"])
    from celltool.report import build_report

    fig = build_report(out, render=False).figure("optimization-progress")
    assert fig.data["optimum"] == pytest.approx(exact["best"]["cost"])
    assert any(line.get_gid() == "optimum" for line in fig.figure.axes[0].lines)


# ---------------------------------------------------------------------------- plugins and bad input

RANDOM_PLUGIN = """
    import celltool
    from pydantic import create_model
    from celltool.api import Options
    from celltool.optimize import CompositionGrammar, run_search, search_fields

    RandomOptions = create_model("RandomOptions", __base__=Options, **search_fields())

    class Proposer:
        def __init__(self, grammar, rng):
            self.grammar, self.rng = grammar, rng
        def ask(self, n, seen):
            out = []
            while len(out) < n and len(seen) + len(out) < self.grammar.size:
                r = self.grammar.random_rank(self.rng)
                if r not in seen and r not in out:
                    out.append(r)
            return out
        def tell(self, trials):
            pass

    class RandomSearch:
        name = "random-search"
        version = "0.1"
        Options = RandomOptions
        def optimize(self, space, scene, evaluate, options, *, executor, rng, context):
            lo, hi = options.range or (0, space.count())
            g = CompositionGrammar(space, lo, hi)
            return run_search(space, scene, evaluate, options, executor=executor, context=context,
                              proposer=Proposer(g, rng), grammar=g, name=self.name)

    @celltool.hookimpl
    def celltool_register_optimizers(register):
        register(RandomSearch)
"""


def test_a_third_party_optimizer_runs_through_celltool_optimize(tmp_path, monkeypatch, cache):
    from test_plugins import write_distribution

    site = tmp_path / "site"
    write_distribution(
        site,
        "celltool-random",
        "0.1",
        {"random_search": "random_search_plugin"},
        {"random_search_plugin": RANDOM_PLUGIN},
    )
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.delenv("CELLTOOL_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    code, stdout, err = run_in_process(["plugins", "--json"], cache)
    assert code == 0 and any(p["name"] == "random-search" for p in json.loads(stdout)), err
    obj = _run(_optimize("--optimizer", "random-search", "--budget", "2", "--batch", "6", "--json"), cache)
    assert obj["optimizer"] == "random-search" and obj["status"] == "ok" and obj["planned"] <= 2
    space = DesignSpace(min_motors=4)
    assert SMALL[0] <= space.rank(obj["best"]["composition"]) < SMALL[1]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--optimizer", "no-such"], "unknown optimizer 'no-such'"),
        (["--budget", "0"], "--budget must be at least 1"),
        (["--optimizer", "evolution", "-O", "n_startup=4"], "unknown option 'n_startup'"),
        (["--optimizer", "tpe", "-O", "population=4"], "unknown option 'population'"),
        (["--optimizer", "hierarchical-elimination"], "not a sampling optimizer"),
        (["-O", "budget=3"], "by its own option"),
        (["--optimum", "-1"], "--optimum must be"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(extra, needle, tmp_path):
    code, out, err = run_in_process(_optimize(*extra), tmp_path)
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert code == 2, err
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err
    assert out == ""


def test_resume_of_another_run_is_refused(reference, tmp_path, cache):
    _, out = reference
    copy = tmp_path / "copy.h5"
    copy.write_bytes(Path(out).read_bytes())
    code, _, err = run_in_process(
        _optimize("--budget", "5", "--batch", "4", "--top", "2", "--out", str(copy), "--resume"), cache
    )
    assert code == 2 and "holds another run" in err


def test_optuna_is_imported_only_when_a_tpe_search_starts():
    """Registering the built-in optimizers (celltool plugins, --help) does not import optuna."""
    code = textwrap.dedent(
        """
        import sys
        import celltool_plugins.optimizer_evolution, celltool_plugins.optimizer_tpe
        print("optuna" in sys.modules)
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_evolution_plan_order_bound_plans_the_lowest_lower_bound_first():
    """``plan_order=bound`` chooses the waiting survivors in ascending (LB_seq, rank) whatever their planned
    neighbours cost, and ranks them so as parents; ``neighbours`` (the default) follows the neighbours."""
    from celltool.api import parse_options
    from celltool.optimize import CompositionGrammar, Trial
    from celltool.plugins import get_plugin_manager

    space = DesignSpace(min_motors=4)
    lo, hi = _subtree(5)
    cls = get_plugin_manager().get_optimizer("evolution")
    module = sys.modules[cls.__module__]
    grammar = CompositionGrammar(space, lo, hi)
    n_crit = 6

    def proposer(order: str):
        opts = parse_options(
            cls.Options, {"range": (lo, hi), "plan_order": order, "plans_per_batch": 2}, component="evolution"
        )
        return module.EvolutionProposer(grammar, opts, np.random.default_rng(0), n_crit)

    def trial(r: int, planned: bool, cost: float, lb: float) -> Trial:
        return Trial(r, space.unrank(r).text, 6, 0, n_crit, planned, planned, False, "", lb, cost, 1, 0.0)

    fast = lo  # a fast plan with two waiting neighbours; a slow plan far from every waiting survivor
    near = module.neighbours(grammar.ids(fast), grammar)[:2]
    close = {fast, *near}
    for r in near:
        close.update(module.neighbours(grammar.ids(r), grammar))
    others = [r for r in range(lo, hi) if r not in close]
    far, slow = others[:2], others[-1]
    assert len(near) == 2 and slow not in far
    waiting = [
        trial(near[0], False, math.inf, 3.0),
        trial(near[1], False, math.inf, 2.5),
        trial(far[0], False, math.inf, 1.0),
        trial(far[1], False, math.inf, 1.2),
    ]
    for order in ("bound", "neighbours"):
        p = proposer(order)
        p.tell([trial(fast, True, 1.5, 1.0), trial(slow, True, 9.0, 1.0), *waiting])
        chosen = p.select(waiting, budget_left=5)
        if order == "bound":
            assert chosen == [far[0], far[1]]  # LB 1.0 then 1.2
            assert p.parents()[2:4] == [far[0], far[1]]  # after the two planned, by LB
        else:
            assert chosen == [near[1], near[0]]  # estimate 1.5 (planned neighbour), ties by LB


def test_evolution_screen_first_defers_every_plan_until_that_many_proposals():
    """``screen_first=N`` plans nothing before N proposals are told, then plans as usual; N above
    ``max_proposals`` waits for ``max_proposals`` only (the search would otherwise never plan)."""
    from celltool.api import parse_options
    from celltool.optimize import CompositionGrammar, Trial
    from celltool.plugins import get_plugin_manager

    space = DesignSpace(min_motors=4)
    lo, hi = _subtree(5)
    cls = get_plugin_manager().get_optimizer("evolution")
    module = sys.modules[cls.__module__]
    n_crit = 6

    def trial(r: int, stage: int, lb: float) -> Trial:
        return Trial(r, space.unrank(r).text, 6, 0, stage, False, False, False, "", lb, math.inf, 1, 0.0)

    for screen_first, max_proposals, waits_for in ((10, 0, 10), (10, 4, 4)):
        opts = parse_options(
            cls.Options,
            {
                "range": (lo, hi),
                "plan_order": "bound",
                "screen_first": screen_first,
                "max_proposals": max_proposals,
            },
            component="evolution",
        )
        p = module.EvolutionProposer(
            CompositionGrammar(space, lo, hi), opts, np.random.default_rng(0), n_crit
        )
        told = []
        for r in range(lo, lo + waits_for):
            survivor = trial(r, n_crit, 2.0 + (r - lo) / 10)
            p.tell([survivor if r % 2 == 0 else trial(r, 2, math.nan)])
            told.append(survivor)
            waiting = [t for t in told if (t.rank % 2 == 0)]
            chosen = p.select(waiting, budget_left=3)
            if r < lo + waits_for - 1:
                assert chosen == []
            else:
                assert chosen == [waiting[0].rank]  # the lowest bound

"""The built-in optimizer ``tpe``: a model-based search with optuna's Tree-structured Parzen Estimator.

A composition is sampled module by module, define-by-run: after the modules chosen so far (the base,
and the prefix every composition of ``--range`` shares), the next one is a categorical parameter named
by its position, the open connector and the motors so far (``m<position>:<connector>:<motors>``), whose
choices are the modules that fit that connector and still allow a completion within the space's motor
and length bounds (:meth:`CompositionGrammar.choices <celltool.optimize.CompositionGrammar.choices>`); a
tool ends the chain. So every sample is a composition of the space, and TPE models, per position,
connector and motor count, which modules led to fast designs. A sample outside ``--range`` (only
possible when the range is not a whole prefix subtree) is told to the study as infeasible at once and
costs nothing; a repeat of an earlier proposal is dropped (told as failed). After ``tries`` samples
without a new composition (TPE concentrates on what it found good), a uniform draw of an unseen one is
enqueued as the next trial, so the model learns from it too. The proposals go to the driver
(:func:`celltool.optimize.run_search`) and are told their score (the plan's cost, LB_seq for a survivor
left unplanned, a penalty by how early the screening rejected it).

Why optuna: a well-kept library (regular releases, wide use) with an ask/tell interface, define-by-run
conditional categorical spaces (the composition grammar is a tree), a batch mode (``constant_liar``:
pending proposals count as bad guesses, so a batch spreads out) and samplers that are deterministic in
their seed. The sampler's seed is drawn from the optimizer's generator (the user's seed).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import Field, create_model

import celltool
from celltool.api import ComponentOptions, Options

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from celltool.evaluate import EvalJob, Outcome
    from celltool.optimize import CompositionGrammar, OptimizationResult, OptimizerContext, Trial
    from celltool.parallel.base import Executor
    from celltool.robot.space import DesignSpace
    from celltool.scene import Scene


def _search_fields() -> dict[str, Any]:
    from celltool.optimize import search_fields

    return search_fields()


TPEOptions = create_model(
    "TPEOptions",
    __base__=Options,
    __doc__="""Options of ``tpe`` (the shared search options, docs/optimize.md, and):

    Attributes:
        n_startup: trials sampled at random before the model takes over (optuna's n_startup_trials).
        n_ei_candidates: candidates scored by expected improvement per parameter.
        multivariate: model the parameters jointly (with ``group``: per branch of the tree); off by default,
            as the independent TPE costs far less per trial.
        tries: samples per proposal (repeated or outside the range: free) before a uniform draw instead.
    """,
    n_startup=(int, Field(default=16, ge=1, le=100_000)),
    n_ei_candidates=(int, Field(default=24, ge=1, le=10_000)),
    multivariate=(bool, False),
    tries=(int, Field(default=3, ge=1, le=1_000_000)),
    **_search_fields(),
)


def _connector(grammar: CompositionGrammar, module: str) -> str:
    c = grammar.library[module].out
    return f"{c.type}{'x'.join(str(s) for s in c.size)}{c.gender}"


class TPEProposer:
    """The ask/tell core of ``tpe`` (see the module docstring)."""

    def __init__(self, grammar: CompositionGrammar, options: Any, rng: np.random.Generator, n_criteria: int):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.grammar = grammar
        self.options = options
        self.rng = rng
        self.n_criteria = n_criteria
        self.infeasible = infeasible_value(n_criteria)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # multivariate/group are marked experimental
            sampler = optuna.samplers.TPESampler(
                seed=int(rng.integers(0, 2**31 - 1)),
                n_startup_trials=int(options.n_startup),
                n_ei_candidates=int(options.n_ei_candidates),
                multivariate=bool(options.multivariate),
                group=bool(options.multivariate),
                constant_liar=True,
            )
            self.study = optuna.create_study(direction="minimize", sampler=sampler)
        self.pending: dict[int, Any] = {}  # rank -> its optuna trial, until told

    def _sample(self, trial: Any) -> list[str]:
        g = self.grammar
        ids = list(g.prefix)
        if not ids:
            bases = [m.id for m in g.library.bases()]
            ids = [trial.suggest_categorical("base", bases)] if len(bases) > 1 else bases
        motors = sum(g.library[m].n_motors for m in ids)
        while not g.library[ids[-1]].is_tool:
            choices = g.choices(ids)
            if not choices:
                break
            name = f"m{len(ids)}:{_connector(g, ids[-1])}:{motors}"
            ids.append(trial.suggest_categorical(name, choices))
            motors += g.library[ids[-1]].n_motors
        return ids

    def _params(self, ids: Sequence[str]) -> dict[str, str]:
        """The study's parameters of the composition ``ids`` (the names :meth:`_sample` gives them)."""
        g = self.grammar
        n = len(g.prefix)
        params = {} if n else {"base": ids[0]}
        n = max(n, 1)
        motors = sum(g.library[m].n_motors for m in ids[:n])
        for pos in range(n, len(ids)):
            params[f"m{pos}:{_connector(g, ids[pos - 1])}:{motors}"] = ids[pos]
            motors += g.library[ids[pos]].n_motors
        return params

    def ask(self, n: int, seen: Mapping[int, Trial]) -> list[int]:
        out: list[int] = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            while len(out) < n and len(seen) + len(self.pending) < self.grammar.size:
                for _ in range(int(self.options.tries)):
                    trial = self.study.ask()
                    r = self.grammar.rank_of(self._sample(trial))
                    if r is None:
                        self.study.tell(trial, self.infeasible)
                    elif r in seen:
                        self.study.tell(trial, state=_fail())
                    elif r in self.pending:
                        self.study.tell(trial, state=_fail())
                    else:
                        break
                else:  # the model keeps proposing what it has: a uniform draw, told to the study as a trial
                    r = self._uniform(seen)
                    if r is None:
                        break
                    self.study.enqueue_trial(self._params(self.grammar.ids(r)))
                    trial = self.study.ask()
                    self._sample(trial)
                self.pending[r] = trial
                out.append(r)
        return out

    def _uniform(self, seen: Mapping[int, Trial]) -> int | None:
        g = self.grammar
        for _ in range(1000):
            r = g.random_rank(self.rng)
            if r not in seen and r not in self.pending:
                return r
        return next((r for r in range(g.lo, g.hi) if r not in seen and r not in self.pending), None)

    def tell(self, trials: Sequence[Trial]) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for t in trials:
                trial = self.pending.pop(t.rank)
                value = t.score(self.n_criteria)
                self.study.tell(trial, value if math.isfinite(value) else self.infeasible)


def infeasible_value(n_criteria: int) -> float:
    """The value told for a sample outside the space: worse than any screened proposal."""
    from celltool.optimize import PENALTY

    return PENALTY + 100.0 * (n_criteria + 2)


def _fail() -> Any:
    import optuna

    return optuna.trial.TrialState.FAIL


class TPE:
    """A model-based search with optuna's TPE sampler, ask/tell (see the module)."""

    name: ClassVar[str] = "tpe"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = TPEOptions

    def optimize(
        self,
        space: DesignSpace,
        scene: Scene,
        evaluate: Callable[[EvalJob], Outcome],
        options: ComponentOptions,
        *,
        executor: Executor,
        rng: np.random.Generator,
        context: OptimizerContext,
    ) -> OptimizationResult:
        from celltool.optimize import sample_search

        return sample_search(
            TPEProposer,
            space,
            scene,
            evaluate,
            options,
            executor=executor,
            rng=rng,
            context=context,
            name=self.name,
        )


@celltool.hookimpl
def celltool_register_optimizers(register: Any) -> None:
    """Register ``tpe``."""
    register(TPE)

"""The built-in optimizer ``evolution``: a steady-state evolutionary search over compositions.

The population is the best ``population`` compositions proposed so far (by :meth:`Trial.score
<celltool.optimize.Trial.score>`: the plan's cost, LB_seq for a survivor left unplanned, a penalty by
how early the screening rejected it). Each batch starts with ``initial`` uniform draws from the design
space (the first batches), then holds children: a parent chosen by a tournament of ``tournament``
members, changed by one variation operator that respects the composition grammar (docs/optimize.md):

- **insert** an interior module that fits between two neighbours;
- **delete** an interior module whose neighbours fit each other;
- **swap** two interior modules;
- **replace** an interior module by another that fits both neighbours, or the tool by another tool.

The base stays first and the tool last; a child must be a composition of the space (motor count within
``--min-motors`` and ``--max-motors``, at most ``--max-modules`` modules, inside ``--range``) that was
never proposed, else another operator and parent are tried (after ``tries`` failures, a uniform draw).
The screening decides what a child costs: one the criteria reject costs its screening only, and only a
survivor whose LB_seq can beat the best cost is planned (:func:`celltool.optimize.run_search`).
"""

from __future__ import annotations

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

OPERATORS = ("insert", "delete", "swap", "replace")


def _search_fields() -> dict[str, Any]:
    from celltool.optimize import search_fields

    return search_fields()


EvolutionOptions = create_model(
    "EvolutionOptions",
    __base__=Options,
    __doc__="""Options of ``evolution`` (the shared search options, docs/optimize.md, and):

    Attributes:
        population: the parents: the best this many proposals so far.
        initial: uniform draws before any child (at least one batch of them).
        tournament: members of a parent's tournament (1: uniform parent).
        operators: the variation operators to draw from, uniformly.
        tries: children tried per proposal before a uniform draw instead.
    """,
    population=(int, Field(default=12, ge=1, le=10_000)),
    initial=(int, Field(default=16, ge=1, le=100_000)),
    tournament=(int, Field(default=3, ge=1, le=100)),
    operators=(tuple[str, ...], OPERATORS),
    tries=(int, Field(default=50, ge=1, le=100_000)),
    **_search_fields(),
)


def mutate(ids: Sequence[str], op: str, grammar: CompositionGrammar, rng: np.random.Generator) -> list[str]:
    """``ids`` changed by the operator ``op`` at random positions (the result fits module to module
    where the operator placed something; :meth:`CompositionGrammar.rank_of` decides the rest)."""
    ids = list(ids)
    keep = max(1, len(grammar.prefix))  # the base, and the prefix every composition of the range shares
    inner = list(range(keep, len(ids) - 1))  # interior positions that may change
    if op == "insert":
        p = int(rng.integers(keep, len(ids)))  # insert before position p (the tool at the latest)
        cands = [m for m in grammar.interior if grammar.fits(ids[p - 1], m) and grammar.fits(m, ids[p])]
        if cands:
            ids.insert(p, cands[int(rng.integers(len(cands)))])
    elif op == "delete":
        ok = [p for p in inner if grammar.fits(ids[p - 1], ids[p + 1])]
        if ok:
            del ids[ok[int(rng.integers(len(ok)))]]
    elif op == "swap" and len(inner) >= 2:
        i, j = rng.choice(len(inner), size=2, replace=False)
        ids[inner[i]], ids[inner[j]] = ids[inner[j]], ids[inner[i]]
    elif op == "replace":
        p = int(rng.integers(keep, len(ids)))
        pool = grammar.tools if p == len(ids) - 1 else grammar.interior
        nxt = ids[p + 1] if p + 1 < len(ids) else None
        cands = [
            m
            for m in pool
            if m != ids[p] and grammar.fits(ids[p - 1], m) and (nxt is None or grammar.fits(m, nxt))
        ]
        if cands:
            ids[p] = cands[int(rng.integers(len(cands)))]
    return ids


class EvolutionProposer:
    """The ask/tell core of ``evolution`` (see the module docstring)."""

    def __init__(self, grammar: CompositionGrammar, options: Any, rng: np.random.Generator, n_criteria: int):
        self.grammar = grammar
        self.options = options
        self.rng = rng
        self.n_criteria = n_criteria
        self.scored: list[tuple[float, int]] = []  # (score, rank) of every proposal told

    def _uniform(self, taken: set[int]) -> int | None:
        g = self.grammar
        for _ in range(max(64, int(self.options.tries))):
            r = g.random_rank(self.rng)
            if r not in taken:
                return r
        free = (r for r in range(g.lo, g.hi) if r not in taken)  # a nearly exhausted small range
        return next(free, None)

    def _child(self, parents: list[int], taken: set[int]) -> int | None:
        o, g = self.options, self.grammar
        for _ in range(int(o.tries)):
            k = min(int(o.tournament), len(parents))
            picks = self.rng.choice(len(parents), size=k, replace=False)
            parent = parents[int(min(picks))]  # parents are sorted best first
            op = o.operators[int(self.rng.integers(len(o.operators)))]
            r = g.rank_of(mutate(g.ids(parent), op, g, self.rng))
            if r is not None and r not in taken:
                return r
        return self._uniform(taken)

    def ask(self, n: int, seen: Mapping[int, Trial]) -> list[int]:
        taken = set(seen)
        out: list[int] = []
        parents = [r for _, r in sorted(self.scored)[: int(self.options.population)]]
        for _ in range(n):
            r = (
                self._uniform(taken)
                if len(seen) < int(self.options.initial) or not parents
                else self._child(parents, taken)
            )
            if r is None:
                break
            taken.add(r)
            out.append(r)
        return out

    def tell(self, trials: Sequence[Trial]) -> None:
        self.scored += [(t.score(self.n_criteria), t.rank) for t in trials]


class Evolution:
    """A steady-state evolutionary search over compositions (see the module)."""

    name: ClassVar[str] = "evolution"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[Options]] = EvolutionOptions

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

        o: Any = options
        unknown = set(o.operators) - set(OPERATORS)
        if unknown or not o.operators:
            from celltool.errors import OptionsError

            raise OptionsError(f"evolution: operators must be some of {', '.join(OPERATORS)}")
        return sample_search(
            EvolutionProposer,
            space,
            scene,
            evaluate,
            o,
            executor=executor,
            rng=rng,
            context=context,
            name=self.name,
        )


@celltool.hookimpl
def celltool_register_optimizers(register: Any) -> None:
    """Register ``evolution``."""
    register(Evolution)

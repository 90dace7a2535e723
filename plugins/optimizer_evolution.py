"""The built-in optimizer ``evolution``: a steady-state evolutionary search over compositions.

Each batch starts with ``initial`` uniform draws from the design space (the first batches), then holds
children: a parent chosen by a tournament of ``tournament`` members of the population, changed by one
variation operator that respects the composition grammar (docs/optimize.md):

- **insert** an interior module that fits between two neighbours;
- **delete** an interior module whose neighbours fit each other;
- **swap** two interior modules;
- **replace** an interior module by another that fits both neighbours, or the tool by another tool.

The base stays first and the tool last; a child must be a composition of the space (motor count within
``--min-motors`` and ``--max-motors``, at most ``--max-modules`` modules, inside ``--range``) that was
never proposed, else another operator and parent are tried (after ``tries`` failures, a uniform draw).

Screening is cheap beside a plan, so children are screened freely and **plans are chosen**
(:meth:`EvolutionProposer.select`, the driver's ``select``): the survivors not planned yet wait in a pool,
and each batch plans at most ``plans_per_batch`` of them, those expected cheapest: a survivor's estimate
is the median cost of its planned *neighbours* (the compositions one variation away), or, when none of
them is planned, the median cost planned so far; ties go to the lower LB_seq. Costs are local in the
composition grammar (on the benchmark subspaces the median cost of a composition's neighbours ranks
costs with Spearman 0.41-0.48, LB_seq with -0.15-0.15), so the plans go where planned neighbours were
fast, and a survivor far from any plan is planned when nothing near a fast one is left. The population
(``population`` members) is, best first: the planned by cost, the survivors not planned by their
estimate, then the rest by :meth:`Trial.score <celltool.optimize.Trial.score>` (how far the screening got).
A proposal the criteria reject costs its screening only, and only a survivor whose LB_seq can beat the
best cost is planned (:func:`celltool.optimize.run_search`).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, Literal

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
        population: the parents: the best this many proposals so far (see the module).
        initial: uniform draws before any child (at least one batch of them).
        tournament: members of a parent's tournament (1: uniform parent).
        operators: the variation operators to draw from, uniformly.
        tries: children tried per proposal before a uniform draw instead.
        plans_per_batch: survivors planned per batch at most (the others wait, see the module).
        plan_order: how waiting survivors are ranked, for plans and as parents: ``neighbours`` (the
            median cost of their planned neighbours, see the module) or ``bound`` (their LB_seq: the
            elimination's branch-and-bound order, restricted to the survivors found so far).
        screen_first: proposals screened before the first plan (at most ``max_proposals``): the search
            first explores by screening alone, so that with ``plan_order=bound`` its first plans go to
            the lowest bounds among many survivors, not to the first survivors found.
    """,
    population=(int, Field(default=12, ge=1, le=10_000)),
    initial=(int, Field(default=16, ge=1, le=100_000)),
    tournament=(int, Field(default=3, ge=1, le=100)),
    operators=(tuple[str, ...], OPERATORS),
    tries=(int, Field(default=50, ge=1, le=100_000)),
    plans_per_batch=(int, Field(default=1, ge=1, le=10_000)),
    plan_order=(Literal["neighbours", "bound"], "neighbours"),
    screen_first=(int, Field(default=0, ge=0, le=100_000_000)),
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


def neighbours(ids: Sequence[str], grammar: CompositionGrammar) -> list[int]:
    """The ranks of every composition of the grammar one variation away from ``ids`` (each operator at
    every position, with every module that fits), ascending, ``ids`` itself excluded."""
    ids = list(ids)
    keep = max(1, len(grammar.prefix))
    out: set[int] = set()

    def add(child: list[str]) -> None:
        r = grammar.rank_of(child)
        if r is not None:
            out.add(r)

    for p in range(keep, len(ids)):
        for m in grammar.interior:
            if grammar.fits(ids[p - 1], m) and grammar.fits(m, ids[p]):
                add([*ids[:p], m, *ids[p:]])
        pool = grammar.tools if p == len(ids) - 1 else grammar.interior
        nxt = ids[p + 1] if p + 1 < len(ids) else None
        for m in pool:
            if m != ids[p] and grammar.fits(ids[p - 1], m) and (nxt is None or grammar.fits(m, nxt)):
                add([*ids[:p], m, *ids[p + 1 :]])
    for p in range(keep, len(ids) - 1):
        if grammar.fits(ids[p - 1], ids[p + 1]):
            add([*ids[:p], *ids[p + 1 :]])
        for q in range(p + 1, len(ids) - 1):
            if ids[p] != ids[q]:
                child = list(ids)
                child[p], child[q] = child[q], child[p]
                add(child)
    out.discard(grammar.rank_of(ids))  # type: ignore[arg-type]
    return sorted(out)


class EvolutionProposer:
    """The ask/tell/select core of ``evolution`` (see the module docstring)."""

    def __init__(self, grammar: CompositionGrammar, options: Any, rng: np.random.Generator, n_criteria: int):
        self.grammar = grammar
        self.options = options
        self.rng = rng
        self.n_criteria = n_criteria
        self.latest: dict[int, Trial] = {}  # rank -> the latest trial told
        self._neighbours: dict[int, list[int]] = {}
        # The population order's first two classes (planned with a motion, survivors not planned) are
        # few and their keys change with the plans; the third (everything else: rejected by a criterion,
        # planned without a motion) is most trials once the search runs long, its keys never change and
        # no trial leaves it: only its best `population` can be parents, kept in a bounded heap of
        # (-score, -rank), so a batch costs O(population) instead of sorting every trial told.
        self._front: dict[int, Trial] = {}
        self._rest: list[tuple[float, int]] = []

    def neighbours(self, rank: int) -> list[int]:
        """:func:`neighbours` of the composition at ``rank`` (memoized)."""
        got = self._neighbours.get(rank)
        if got is None:
            got = self._neighbours[rank] = neighbours(self.grammar.ids(rank), self.grammar)
        return got

    def prior(self) -> float:
        """The median cost planned so far (inf before any plan with a motion)."""
        costs = [t.cost for t in self.latest.values() if t.passed]
        return float(np.median(costs)) if costs else math.inf

    def estimate(self, rank: int, prior: float, lower_bound: float = math.nan) -> float:
        """The cost expected of a survivor not planned: the median cost of its planned neighbours, or
        ``prior`` when none is planned (``plan_order=bound``: its ``lower_bound``)."""
        if self.options.plan_order == "bound":
            return float(lower_bound)
        costs = [t.cost for r in self.neighbours(rank) if (t := self.latest.get(r)) is not None and t.passed]
        return float(np.median(costs)) if costs else prior

    def _class(self, t: Trial) -> int:
        """The trial's class in the population order: 0 planned with a motion, 1 a survivor not planned,
        2 the rest (rejected by a criterion, planned without a motion; final)."""
        if t.passed:
            return 0
        return 1 if not t.planned and t.stage >= self.n_criteria else 2

    def _key(self, t: Trial, prior: float) -> tuple[int, float, float, int]:
        """Population order (see the module): planned by cost, survivors by estimate, the rest by score."""
        c = self._class(t)
        if c == 0:
            return (0, float(t.cost), 0.0, t.rank)
        if c == 1:
            return (1, self.estimate(t.rank, prior, t.lower_bound), t.lower_bound, t.rank)
        return (2, t.score(self.n_criteria), 0.0, t.rank)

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

    def parents(self) -> list[int]:
        """The ``population`` best trials told, in population order (the first classes sorted by their
        keys, then the kept best of the third class): the trials told sorted by :meth:`_key`, cut."""
        prior = self.prior()
        front = sorted(self._front.values(), key=lambda t: self._key(t, prior))
        rest = [r for _, r in sorted((-ns, -nr) for ns, nr in self._rest)]
        return ([t.rank for t in front] + rest)[: int(self.options.population)]

    def ask(self, n: int, seen: Mapping[int, Trial]) -> list[int]:
        taken = set(seen)
        out: list[int] = []
        parents = self.parents()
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

    def select(self, candidates: Sequence[Trial], budget_left: int) -> list[int]:
        """The ``plans_per_batch`` candidates of lowest (estimate, LB_seq, rank); the others wait (all of
        them until ``screen_first`` proposals are screened)."""
        from celltool.optimize import proposal_limit

        wait = min(int(self.options.screen_first), proposal_limit(self.options), self.grammar.size)
        if len(self.latest) < wait:
            return []
        prior = self.prior()
        keyed = sorted(
            (self.estimate(t.rank, prior, t.lower_bound), t.lower_bound, t.rank) for t in candidates
        )
        return [r for _, _, r in keyed[: min(int(self.options.plans_per_batch), budget_left)]]

    def tell(self, trials: Sequence[Trial]) -> None:
        size = int(self.options.population)
        for t in trials:
            prev = self.latest.get(t.rank)
            self.latest[t.rank] = t
            if self._class(t) < 2:
                self._front[t.rank] = t
                continue
            self._front.pop(t.rank, None)
            if prev is not None and self._class(prev) == 2:
                continue  # in the heap (or beaten by it) already: class 2 is final
            item = (-t.score(self.n_criteria), -t.rank)
            if len(self._rest) < size:
                heapq.heappush(self._rest, item)
            elif item > self._rest[0]:
                heapq.heapreplace(self._rest, item)


class Evolution:
    """A steady-state evolutionary search over compositions (see the module)."""

    name: ClassVar[str] = "evolution"
    version: ClassVar[str] = "2"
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

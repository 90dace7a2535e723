"""The design space: every valid composition of a library within bounds, counted, enumerated and
addressed by index without enumerating.

A composition is ``base - interior... - tool``. Counting is dynamic programming over the open
connector state: ``W[c][n][k]`` = number of ways to finish a chain whose open connector is ``c`` using
at most ``n`` more interior modules and at most ``k`` more motors. The fixed order is: by base (library
order), then, recursively, "stop here with tool t" (tools in library order) before "continue with
interior module m" (interior modules in library order). Index ``i`` in ``[0, count)`` maps to one
composition and back (a bijection), so work can be split, addressed and resumed by index.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache

import numpy as np

from celltool.errors import CompositionError, ModuleLibraryError, UsageError
from celltool.robot.composition import DEFAULT_MAX_MODULES, DEFAULT_MAX_MOTORS, Composition
from celltool.robot.modules import Connector, Module, ModuleLibrary


def _key(c: Connector) -> tuple[str, tuple, str]:
    return (c.type, tuple(c.size), c.gender)


#: The largest ``max_modules`` (and ``max_motors``) of a design space: far beyond any real arm (the
#: paper's bound is 10), and small enough for the counting recursion.
MAX_SPACE_MODULES = 100


class DesignSpace:
    """All valid compositions of ``library`` with at most ``max_modules`` modules (base and tool
    included) and at most ``max_motors`` motors (actuated joints).

    Args:
        library: the module library (default: the shipped one).
        max_modules: bound on the chain length, >= 2.
        max_motors: bound on the number of actuated joints, >= 0.
        min_motors: optional lower bound on the number of motors (e.g. 4 or 5 for real arms).
    """

    def __init__(
        self,
        library: ModuleLibrary | None = None,
        *,
        max_modules: int = DEFAULT_MAX_MODULES,
        max_motors: int = DEFAULT_MAX_MOTORS,
        min_motors: int = 0,
    ) -> None:
        if not 2 <= max_modules <= MAX_SPACE_MODULES:
            raise UsageError(
                f"max_modules must be from 2 (a base and a tool) to {MAX_SPACE_MODULES}, got {max_modules}"
            )
        if not 0 <= min_motors <= max_motors <= MAX_SPACE_MODULES:
            raise UsageError(
                f"need 0 <= min_motors <= max_motors <= {MAX_SPACE_MODULES}, got {min_motors} and {max_motors}"
            )
        self.library = library if library is not None else ModuleLibrary.load()
        self.max_modules = int(max_modules)
        self.max_motors = int(max_motors)
        self.min_motors = int(min_motors)
        self._bases = self.library.bases()
        self._tools = self.library.tools()
        for kind, found in (("base", self._bases), ("tool", self._tools)):
            if not found:
                raise ModuleLibraryError(
                    f"module library {self.library.source or self.library.name} has no {kind} module "
                    f"(kind '{kind}'): every composition starts with a base and ends with a tool"
                )
        self._interior = self.library.interior()
        # open-connector key after each module, by module id (ranking reads it millions of times)
        self._out_key: dict[str, tuple] = {m.id: _key(m.out) for m in [*self._bases, *self._interior]}
        # successors of an open connector: interior modules and tools that fit on it
        self._next_interior: dict[tuple, list[Module]] = {}
        self._next_tool: dict[tuple, list[Module]] = {}
        outs = {self._out_key[m.id]: m.out for m in [*self._bases, *self._interior]}
        for k, c in outs.items():
            self._next_interior[k] = [m for m in self._interior if c.fits(m.inp)]
            self._next_tool[k] = [m for m in self._tools if c.fits(m.inp)]
        self._ways = lru_cache(maxsize=None)(self._ways_uncached)

    def describe(self) -> dict:
        """JSON-able description (library modules and bounds) for cache keys and result files."""
        return {
            "library": [m.data for m in self.library],
            "max_modules": self.max_modules,
            "max_motors": self.max_motors,
            "min_motors": self.min_motors,
        }

    # ---------------------------------------------------------------- counting
    def _ways_uncached(self, conn: tuple, n: int, k: int, used: int) -> int:
        """Completions from open connector ``conn`` with <= n interior modules, <= k motors left;
        ``used`` motors so far (for ``min_motors``)."""
        total = 0
        for t in self._next_tool.get(conn, []):
            if t.n_motors <= k and used + t.n_motors >= self.min_motors:
                total += 1
        if n > 0:
            for m in self._next_interior.get(conn, []):
                if m.n_motors <= k:
                    total += self._ways(
                        self._out_key[m.id], n - 1, k - m.n_motors, min(used + m.n_motors, self.min_motors)
                    )
        return total

    def _base_count(self, b: Module) -> int:
        if b.n_motors > self.max_motors:
            return 0
        return self._ways(
            self._out_key[b.id],
            self.max_modules - 2,
            self.max_motors - b.n_motors,
            min(b.n_motors, self.min_motors),
        )

    def text_width(self) -> int:
        """The most UTF-8 bytes a composition string of the space can take (module ids joined by ``-``):
        the longest base and tool ids, the longest interior id for each of the ``max_modules - 2`` other
        places, and the separators. Result files store compositions in fields of this width."""

        def longest(mods: list[Module]) -> int:
            return max((len(m.id.encode("utf-8")) for m in mods), default=0)

        interior = self.max_modules - 2
        return longest(self._bases) + longest(self._tools) + interior * longest(self._interior) + interior + 1

    def count(self) -> int:
        """The exact number of compositions (no enumeration)."""
        return sum(self._base_count(b) for b in self._bases)

    def __len__(self) -> int:
        return self.count()

    # ---------------------------------------------------------------- index <-> composition
    def unrank(self, index: int) -> Composition:
        """The composition at ``index`` (0-based) of the fixed order."""
        total = self.count()
        if not 0 <= index < total:
            raise UsageError(f"composition index {index} out of range [0, {total})")
        i = int(index)
        for b in self._bases:
            c = self._base_count(b)
            if i < c:
                chain = [b]
                conn, n, k, used = (
                    self._out_key[b.id],
                    self.max_modules - 2,
                    self.max_motors - b.n_motors,
                    min(b.n_motors, self.min_motors),
                )
                while True:
                    done = False
                    for t in self._next_tool.get(conn, []):
                        if t.n_motors <= k and used + t.n_motors >= self.min_motors:
                            if i == 0:
                                chain.append(t)
                                done = True
                                break
                            i -= 1
                    if done:
                        break
                    for m in self._next_interior.get(conn, []) if n > 0 else []:
                        if m.n_motors > k:
                            continue
                        nxt = (
                            self._out_key[m.id],
                            n - 1,
                            k - m.n_motors,
                            min(used + m.n_motors, self.min_motors),
                        )
                        w = self._ways(*nxt)
                        if i < w:
                            chain.append(m)
                            conn, n, k, used = nxt
                            break
                        i -= w
                    else:  # pragma: no cover - guarded by the counts
                        raise AssertionError("design space ranking is inconsistent")
                return Composition(tuple(chain), self.library)
            i -= c
        raise AssertionError("design space ranking is inconsistent")  # pragma: no cover

    def rank(self, composition: Composition | str) -> int:
        """The index of ``composition`` in the fixed order (inverse of :meth:`unrank`).

        Raises:
            CompositionError: the composition is invalid or outside this space's bounds.
        """
        if isinstance(composition, str):
            composition = Composition.parse(
                composition, self.library, max_modules=self.max_modules, max_motors=self.max_motors
            )
        mods = list(composition.modules)
        text = composition.text
        if len(mods) > self.max_modules or composition.n_motors > self.max_motors:
            raise CompositionError(f"composition {text!r} is outside the design space bounds")
        if composition.n_motors < self.min_motors:
            raise CompositionError(f"composition {text!r} has fewer than {self.min_motors} motors")
        base = mods[0]
        try:
            bi = [m.id for m in self._bases].index(base.id)
        except ValueError:
            raise CompositionError(f"composition {text!r}: {base.id!r} is not a base of this space") from None
        index = sum(self._base_count(b) for b in self._bases[:bi])
        conn, n, k, used = (
            self._out_key[base.id],
            self.max_modules - 2,
            self.max_motors - base.n_motors,
            min(base.n_motors, self.min_motors),
        )
        for pos, m in enumerate(mods[1:], start=2):
            tools = [
                t
                for t in self._next_tool.get(conn, [])
                if t.n_motors <= k and used + t.n_motors >= self.min_motors
            ]
            if pos == len(mods):
                ids = [t.id for t in tools]
                if m.id not in ids:
                    raise CompositionError(f"composition {text!r}: tool {m.id!r} is not in this space")
                return index + ids.index(m.id)
            index += len(tools)
            for cand in self._next_interior.get(conn, []) if n > 0 else []:
                if cand.n_motors > k:
                    continue
                nxt = (
                    self._out_key[cand.id],
                    n - 1,
                    k - cand.n_motors,
                    min(used + cand.n_motors, self.min_motors),
                )
                if cand.id == m.id:
                    conn, n, k, used = nxt
                    break
                index += self._ways(*nxt)
            else:
                raise CompositionError(
                    f"composition {text!r}: module {m.id!r} at position {pos} is not in this space"
                )
        raise CompositionError(f"composition {text!r} does not end with a tool")  # pragma: no cover

    def prefix_range(self, composition: Composition | str, k: int) -> tuple[int, int]:
        """The ranks ``[lo, hi)`` of the compositions that share ``composition``'s first ``k`` modules.

        The fixed order is depth first over module positions, so they are contiguous; two binary searches
        over :meth:`unrank` find the ends (a subtree of the design space, e.g. for ``--range``).
        """
        c = self.rank(composition)
        prefix = self.unrank(c).ids[:k]

        def inside(r: int) -> bool:
            return self.unrank(r).ids[:k] == prefix

        lo, hi = 0, c
        while lo < hi:
            m = (lo + hi) // 2
            lo, hi = (lo, m) if inside(m) else (m + 1, hi)
        first = lo
        lo, hi = c, self.count()
        while lo < hi:
            m = (lo + hi) // 2
            lo, hi = (m + 1, hi) if inside(m) else (lo, m)
        return first, lo

    # ---------------------------------------------------------------- streaming and sampling
    def __iter__(self) -> Iterator[Composition]:
        """Every composition in the fixed order, streamed (constant memory per step)."""
        return self.iter_range(0, None)

    def iter_range(self, start: int = 0, stop: int | None = None) -> Iterator[Composition]:
        """Compositions with indices ``start <= i < stop`` in order (resume or split work by index)."""
        total = self.count()
        stop = total if stop is None else min(int(stop), total)
        if start >= stop:
            return
        for b in self._bases:
            # depth-first walk in the fixed order, skipping whole subtrees before ``start``
            yield from self._walk(
                [b],
                self._out_key[b.id],
                self.max_modules - 2,
                self.max_motors - b.n_motors,
                min(b.n_motors, self.min_motors),
                [0],
                start,
                stop,
            )

    def _walk(self, chain, conn, n, k, used, pos, start, stop):
        for t in self._next_tool.get(conn, []):
            if t.n_motors <= k and used + t.n_motors >= self.min_motors:
                if pos[0] >= stop:
                    return
                if pos[0] >= start:
                    yield Composition((*chain, t), self.library)
                pos[0] += 1
        if n == 0:
            return
        for m in self._next_interior.get(conn, []):
            if m.n_motors > k:
                continue
            nxt = (self._out_key[m.id], n - 1, k - m.n_motors, min(used + m.n_motors, self.min_motors))
            w = self._ways(*nxt)
            if pos[0] >= stop:
                return
            if pos[0] + w <= start:
                pos[0] += w
                continue
            chain.append(m)
            yield from self._walk(chain, *nxt, pos, start, stop)
            chain.pop()

    def sample(self, n: int, rng: np.random.Generator) -> list[Composition]:
        """``n`` distinct compositions drawn uniformly without replacement (in draw order).

        Raises:
            UsageError: ``n`` is negative or larger than the space.
        """
        total = self.count()
        if not 0 <= n <= total:
            raise UsageError(f"cannot sample {n} compositions from a space of {total}")
        picked: list[int] = []
        seen: set[int] = set()
        while len(picked) < n:  # rejection of repeats: cheap since n << total in practice
            draws = (
                rng.integers(0, total, size=n - len(picked)).tolist()
                if total <= 2**62
                else [_randbelow(rng, total) for _ in range(n - len(picked))]
            )
            for i in draws:
                if i not in seen:
                    seen.add(i)
                    picked.append(i)
                    if len(picked) == n:
                        break
        return [self.unrank(i) for i in picked]


def _randbelow(rng: np.random.Generator, total: int) -> int:
    """A uniform integer in [0, total) for spaces beyond numpy's int64 range (rejection sampling)."""
    bits = total.bit_length()
    nbytes = (bits + 7) // 8
    while True:
        value = int.from_bytes(rng.bytes(nbytes), "big") >> (8 * nbytes - bits)
        if value < total:
            return value

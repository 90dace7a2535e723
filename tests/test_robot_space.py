"""Design space: exact count, streaming order, index bijection, sampling."""

from __future__ import annotations

import itertools
from math import comb

import numpy as np
import pytest

from celltool.errors import CompositionError, UsageError
from celltool.robot import DesignSpace, ModuleLibrary
from celltool.robot.composition import check_modules


@pytest.fixture(scope="module")
def lib() -> ModuleLibrary:
    return ModuleLibrary.load()


def brute_force(lib: ModuleLibrary, max_modules: int, max_motors: int) -> list[str]:
    """Every valid chain, by trying every sequence of modules (no design-space logic)."""
    found = []
    mods = list(lib)
    for n in range(2, max_modules + 1):
        for seq in itertools.product(mods, repeat=n):
            try:
                check_modules(list(seq), max_modules=max_modules, max_motors=max_motors)
            except CompositionError:
                continue
            found.append("-".join(m.id for m in seq))
    return found


SUBSET = ("base", "ml", "mla", "l30", "e90", "r30", "ms", "s15", "vac")


@pytest.mark.parametrize(
    ("max_modules", "max_motors", "subset"), [(4, 1, False), (5, 2, False), (6, 3, True)]
)
def test_count_equals_brute_enumeration(
    lib: ModuleLibrary, max_modules: int, max_motors: int, subset: bool
) -> None:
    if subset:  # a smaller library keeps the brute force fast at a longer chain bound
        lib = ModuleLibrary([lib[i] for i in SUBSET], name="subset")
    space = DesignSpace(lib, max_modules=max_modules, max_motors=max_motors)
    brute = brute_force(lib, max_modules, max_motors)
    listed = [c.text for c in space]
    assert space.count() == len(brute) == len(listed)
    assert sorted(listed) == sorted(brute)
    assert len(set(listed)) == len(listed)


def test_default_count_matches_the_closed_form(lib: ModuleLibrary) -> None:
    # default library: base, then large-flange modules (4 motors, 4 passive), one of 2 reducing links,
    # small-flange modules (2 motors, 1 passive), the tool; at most 8 interior modules, 6 motors
    expected = 0
    for a in range(0, 8):
        for b in range(0, 8 - a):
            for k1 in range(0, a + 1):
                for k2 in range(0, b + 1):
                    if k1 + k2 <= 6:
                        expected += 2 * comb(a, k1) * 4**k1 * 4 ** (a - k1) * comb(b, k2) * 2**k2
    space = DesignSpace(lib)
    assert space.count() == expected
    assert 1e6 <= expected <= 1e7


def test_index_bijection_round_trips(lib: ModuleLibrary) -> None:
    space = DesignSpace(lib)
    n = space.count()
    rng = np.random.default_rng(5)
    indices = [0, 1, n // 2, n - 2, n - 1, *rng.integers(0, n, 200).tolist()]
    for i in indices:
        c = space.unrank(i)
        assert space.rank(c) == i
        assert space.rank(c.text) == i
    with pytest.raises(UsageError, match="out of range"):
        space.unrank(n)


def test_streaming_order_matches_indices(lib: ModuleLibrary) -> None:
    space = DesignSpace(lib, max_modules=6, max_motors=3)
    allc = [c.text for c in space]
    assert [space.unrank(i).text for i in range(len(allc))] == allc
    assert [c.text for c in space.iter_range(37, 120)] == allc[37:120]
    assert [c.text for c in space.iter_range(len(allc) - 3)] == allc[-3:]


def test_min_motors(lib: ModuleLibrary) -> None:
    space = DesignSpace(lib, max_modules=6, max_motors=3, min_motors=2)
    full = DesignSpace(lib, max_modules=6, max_motors=3)
    assert space.count() == sum(1 for c in full if c.n_motors >= 2)
    assert all(c.n_motors >= 2 for c in space)
    for i in (0, space.count() - 1):
        assert space.rank(space.unrank(i)) == i


def test_sample_is_uniform_without_replacement_and_deterministic(lib: ModuleLibrary) -> None:
    space = DesignSpace(lib, max_modules=5, max_motors=2)
    n = space.count()
    a = [c.text for c in space.sample(n, np.random.default_rng(3))]
    assert sorted(a) == sorted(c.text for c in space)
    b1 = [c.text for c in DesignSpace(lib).sample(20, np.random.default_rng(7))]
    b2 = [c.text for c in DesignSpace(lib).sample(20, np.random.default_rng(7))]
    assert b1 == b2 and len(set(b1)) == 20
    with pytest.raises(UsageError):
        space.sample(n + 1, np.random.default_rng(0))


def test_prefix_range_holds_exactly_the_compositions_of_the_prefix() -> None:
    from celltool.robot import DEFAULT_COMPOSITION

    space = DesignSpace(min_motors=4)
    for k in (5, 6, 7):
        lo, hi = space.prefix_range(DEFAULT_COMPOSITION, k)
        prefix = space.unrank(space.rank(DEFAULT_COMPOSITION)).ids[:k]
        assert lo < hi
        assert all(space.unrank(r).ids[:k] == prefix for r in range(lo, min(hi, lo + 400)))
        assert space.unrank(hi - 1).ids[:k] == prefix
        assert lo == 0 or space.unrank(lo - 1).ids[:k] != prefix
        assert hi == space.count() or space.unrank(hi).ids[:k] != prefix

"""Endless rotation: the ways of an edge, their end values and pruning."""

from __future__ import annotations

import numpy as np
import pytest

from celltool.motion import ways

TWO_PI = 2.0 * np.pi


def test_way_table_bits_match_way_index() -> None:
    table = ways.way_table(4)
    assert table.shape == (16, 4)
    for k in range(16):
        assert [bool((k >> i) & 1) for i in range(4)] == table[k].tolist()
    with pytest.raises(ValueError):
        table[0, 0] = True  # read-only


def test_increments_ranges_and_congruence() -> None:
    rng = np.random.default_rng(3)
    qs = rng.uniform(-10, 10, size=(200, 6))
    qe = rng.uniform(-np.pi, np.pi, size=(200, 6))
    dp, dm = ways.increments(qs, qe)
    assert np.all((dp >= 0) & (dp < TWO_PI))
    assert np.all((dm >= -TWO_PI) & (dm < 0))
    np.testing.assert_allclose(dp - dm, TWO_PI)
    np.testing.assert_allclose(ways.wrap(qs + dp - qe), 0.0, atol=1e-12)


def test_extend_full_set_has_two_to_nq_congruent_rows_in_way_order() -> None:
    rng = np.random.default_rng(5)
    qs = rng.uniform(-7, 7, size=6)
    qe = rng.uniform(-np.pi, np.pi, size=6)
    ends, k = ways.extend(qs, qe, return_index=True)
    assert ends.shape == (64, 6)
    np.testing.assert_array_equal(k, np.arange(64))
    delta = ends - qs
    assert np.all(np.abs(delta) < TWO_PI)
    np.testing.assert_allclose(np.abs(ways.wrap(ends - qe)), 0.0, atol=1e-12)
    table = ways.way_table(6)
    # bit set <=> negative increment
    np.testing.assert_array_equal(delta < 0, table)
    assert len({tuple(np.round(r, 9)) for r in ends}) == 64


def test_extend_keeps_only_zero_increment_for_joints_that_do_not_move() -> None:
    qs = np.array([0.3, 1.0, -2.0])
    qe = np.array([0.3 + TWO_PI, 2.0, -2.0 - 1e-12])  # joint 0 and 2: no motion mod 2 pi
    ends = ways.extend(qs, qe)
    assert ends.shape == (2, 3)
    np.testing.assert_allclose(ends[:, 0], 0.3, atol=1e-9)
    np.testing.assert_allclose(ends[:, 2], -2.0, atol=1e-9)
    np.testing.assert_allclose(sorted(ends[:, 1]), [2.0 - TWO_PI, 2.0])
    assert ways.n_ways(qs, qe) == 2


def test_extend_respects_finite_limits() -> None:
    qs = np.array([0.0, 0.5, 1.0])
    qe = np.array([1.0, -0.5, 3.0])
    lo = np.array([-np.inf, -np.radians(170), -np.pi])
    hi = np.array([np.inf, np.radians(170), np.pi])
    ends = ways.extend(qs, qe, lo, hi)
    # joint 1 (limits narrower than 2 pi) and joint 2 (both ways, one leaves [-pi, pi]) keep one way each
    assert ends.shape == (2, 3)
    np.testing.assert_allclose(ends[:, 1], -0.5)
    np.testing.assert_allclose(ends[:, 2], 3.0)
    assert np.all((ends >= lo) & (ends <= hi))
    # an end value outside the limits leaves no way at all
    empty = ways.extend(qs, np.array([1.0, np.radians(175), 3.0]), lo, hi)
    assert empty.shape == (0, 3)
    assert ways.n_ways(qs, np.array([1.0, np.radians(175), 3.0]), lo, hi) == 0


def test_extend_many_concatenates_extend() -> None:
    rng = np.random.default_rng(9)
    qs = rng.uniform(-3, 3, size=4)
    qe = rng.uniform(-3, 3, size=(5, 4))
    qe[2, 1] = qs[1]  # one joint that does not move
    ends, source, way = ways.extend_many(qs, qe)
    parts = [ways.extend(qs, q, return_index=True) for q in qe]
    np.testing.assert_allclose(ends, np.vstack([p[0] for p in parts]))
    np.testing.assert_array_equal(way, np.concatenate([p[1] for p in parts]))
    np.testing.assert_array_equal(source, np.repeat(np.arange(5), [len(p[1]) for p in parts]))
    np.testing.assert_array_equal(ways.n_ways(qs[None], qe), [len(p[1]) for p in parts])


def test_bad_shapes_raise_usage_errors() -> None:
    with pytest.raises(ValueError, match="extend"):
        ways.extend(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="q_lower"):
        ways.extend(np.zeros(3), np.ones(3), q_lower=np.zeros(2))
    with pytest.raises(ValueError):
        ways.way_table(40)

"""Canonical JSON and content hashes: stable across dict orders, numeric types and processes."""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from enum import Enum
from pathlib import PurePosixPath

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from celltool.hashing import HASH_PREFIX_LEN, canonical_json, content_hash, derive_rng, seed_from

DESCRIPTION = {
    "robot": {"modules": ["base", "j1", "l2", "j2", "tool"], "endless": True},
    "pose": [[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, -0.25], [0.0, 0.0, 1.0, 0.75], [0.0, 0.0, 0.0, 1.0]],
    "planner": {"name": "spline", "version": "1", "options": {"iterations": 100, "tol": 1e-6}},
    "seed": 7,
}


def test_canonical_form_sorted_compact_utf8():
    text = canonical_json({"b": 1, "a": [1.5, "x"], "ü": None})
    assert text == '{"a":[1.5,"x"],"b":1,"ü":null}'
    expected = hashlib.sha256(text.encode("utf-8")).hexdigest()[:HASH_PREFIX_LEN]
    assert content_hash({"ü": None, "a": [1.5, "x"], "b": 1}) == expected
    assert len(expected) == 32


def test_numbers_normalised():
    assert canonical_json(-0.0) == canonical_json(0.0) == "0.0"
    assert canonical_json([math.inf, -math.inf, math.nan]) == '["inf","-inf","nan"]'
    assert canonical_json(np.float64(0.1)) == canonical_json(0.1) == "0.1"
    assert canonical_json(np.int32(3)) == "3"
    assert canonical_json(np.arange(3.0)) == canonical_json([0.0, 1.0, 2.0])
    assert canonical_json((1, 2)) == canonical_json([1, 2])
    # floats keep their shortest round-trip repr: 1e-6 and 1.0000000000000002 stay distinct
    assert content_hash(1.0) != content_hash(1.0 + 2**-52)


def test_enums_paths_and_errors():
    class Kind(Enum):
        PICK = "pick"

    assert canonical_json({"k": Kind.PICK, "p": PurePosixPath("a/b")}) == '{"k":"pick","p":"a/b"}'
    with pytest.raises(TypeError, match="string keys"):
        canonical_json({1: "x"})
    with pytest.raises(TypeError, match="cannot put a object"):
        canonical_json(object())


def test_dict_order_does_not_matter():
    reordered = {k: DESCRIPTION[k] for k in reversed(list(DESCRIPTION))}
    reordered["planner"] = {"options": {"tol": 1e-6, "iterations": 100}, "version": "1", "name": "spline"}
    assert content_hash(reordered) == content_hash(DESCRIPTION)
    changed = json.loads(json.dumps(DESCRIPTION))
    changed["seed"] = 8
    assert content_hash(changed) != content_hash(DESCRIPTION)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.text(max_size=6), json_values, max_size=6), st.randoms(use_true_random=False))
def test_hash_invariant_under_key_order(mapping, rnd):
    keys = list(mapping)
    rnd.shuffle(keys)
    shuffled = {k: mapping[k] for k in keys}
    assert content_hash(shuffled) == content_hash(mapping)
    # the canonical text is valid JSON that round-trips to an equal canonical text
    assert canonical_json(json.loads(canonical_json(mapping))) == canonical_json(mapping)


def test_hash_stable_across_processes():
    """Other interpreters (with other hash seeds, so other set/dict internals) give the same hash."""
    code = (
        "import json, sys; from celltool.hashing import content_hash, seed_from; "
        "d = json.loads(sys.argv[1]); print(content_hash(d), seed_from(7, d))"
    )
    here = f"{content_hash(DESCRIPTION)} {seed_from(7, DESCRIPTION)}"
    for hash_seed in ("1", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=hash_seed)
        out = subprocess.run(
            [sys.executable, "-c", code, json.dumps(DESCRIPTION)],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        assert out.stdout.split() == here.split()


def test_derived_generators_reproducible_and_distinct():
    a = derive_rng(7, "job", 1).random(5)
    b = derive_rng(7, "job", 1).random(5)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, derive_rng(7, "job", 2).random(5))
    assert not np.allclose(a, derive_rng(8, "job", 1).random(5))
    assert 0 <= seed_from("x") < 2**64

"""Canonical JSON and content hashes.

Cache keys and result provenance are hashes of canonical JSON of *descriptions* (module JSON,
composition, scene, pose, component name and version, options, seed), never of pickled objects, so
they are stable across processes, Python versions and dict orders.

Canonical form: keys sorted, no whitespace, UTF-8, floats as their shortest round-trip repr
(``repr(float)``), numpy scalars and arrays converted to Python numbers and nested lists, tuples as
lists, ``-0.0`` normalised to ``0.0``, non-finite floats as the strings ``"inf"``, ``"-inf"``, ``"nan"``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections.abc import Mapping
from enum import Enum
from pathlib import PurePath
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

HASH_PREFIX_LEN = 32  #: hex characters kept of the SHA-256 digest (128 bits)


def _normalise(obj: Any) -> Any:
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, Enum):
        return _normalise(obj.value)
    # numpy values exist only once numpy is imported: no need to import it here (a fast start)
    np = sys.modules.get("numpy")
    if isinstance(obj, int) or (np is not None and isinstance(obj, np.integer)):
        return int(obj)
    if isinstance(obj, float) or (np is not None and isinstance(obj, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return 0.0 if x == 0.0 else x
    if np is not None and isinstance(obj, np.ndarray):
        return _normalise(obj.tolist())
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"canonical JSON needs string keys, got {type(k).__name__}: {k!r}")
            out[k] = _normalise(v)
        return out
    if isinstance(obj, list | tuple):
        return [_normalise(v) for v in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    if hasattr(obj, "model_dump"):  # pydantic models
        return _normalise(obj.model_dump(mode="json"))
    if hasattr(obj, "to_dict"):
        return _normalise(obj.to_dict())
    raise TypeError(f"cannot put a {type(obj).__name__} into canonical JSON")


def canonical_json(obj: Any) -> str:
    """The canonical JSON text of ``obj`` (see the module docstring)."""
    return json.dumps(
        _normalise(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    )


def content_hash(obj: Any) -> str:
    """SHA-256 of the canonical JSON of ``obj``, as 32 hex characters."""
    return hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()[:HASH_PREFIX_LEN]


def seed_from(*parts: Any) -> int:
    """A 64-bit integer seed derived from the canonical JSON of ``parts`` (user seed, job content key...)."""
    return int(hashlib.sha256(canonical_json(list(parts)).encode("utf-8")).hexdigest()[:16], 16)


#: The largest seed celltool accepts (seeds are stored as signed 64-bit integers in result files).
MAX_SEED = 2**63 - 1


def check_seed(seed: Any, what: str = "seed") -> int:
    """``seed`` as an int if it is a valid seed: an integer from 0 to :data:`MAX_SEED`.

    Every seed a user gives goes through here (:func:`derive_rng` calls it), so an out-of-range seed is
    refused instead of being silently reduced to another one.

    Raises:
        UsageError: not an integer, negative, or above :data:`MAX_SEED`.
    """
    from celltool.errors import UsageError

    np = sys.modules.get("numpy")  # a numpy integer exists only once numpy is imported
    if isinstance(seed, bool) or not (
        isinstance(seed, int) or (np is not None and isinstance(seed, np.integer))
    ):
        raise UsageError(f"{what} must be an integer from 0 to 2**63-1, not {seed!r}")
    value = int(seed)
    if not 0 <= value <= MAX_SEED:
        raise UsageError(f"{what} {value} is out of range: seeds are integers from 0 to 2**63-1 ({MAX_SEED})")
    return value


def derive_rng(seed: int, *key: Any) -> np.random.Generator:
    """A generator for one job, derived from the user's ``seed`` and the job's content ``key``.

    The same seed and key give the same stream in any process, whatever the worker count or order.

    Raises:
        UsageError: ``seed`` is not an integer from 0 to :data:`MAX_SEED` (see :func:`check_seed`).
    """
    import numpy as np

    return np.random.default_rng(np.random.SeedSequence([check_seed(seed), seed_from(*key)]))

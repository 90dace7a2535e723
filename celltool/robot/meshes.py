"""Mesh vertices (STL, VRML, COLLADA) and the capsule that contains them, for collision geometry."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from celltool.errors import InputError


def read_mesh_vertices(path: str | Path) -> np.ndarray:
    """The vertices (n, 3) of a mesh file [file units].

    Supports binary and ASCII STL, VRML (every ``point [ ... ]`` list) and COLLADA (``.dae``: the
    ``float_array`` of each position source).

    Raises:
        InputError: the file is missing, of an unknown type, or holds no vertices.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError:
        raise InputError(f"cannot read mesh file {str(p)!r}") from None
    suffix = p.suffix.lower()
    if suffix == ".stl":
        V = _stl(raw)
    elif suffix in (".wrl", ".vrml"):
        V = _points_blocks(raw.decode("utf-8", "replace"), r"point\s*\[([^\]]*)\]")
    elif suffix == ".dae":
        text = raw.decode("utf-8", "replace")
        blocks = re.findall(
            r"<float_array[^>]*id=\"[^\"]*position[^\"]*\"[^>]*>([^<]*)</float_array>", text, re.I
        )
        V = (
            np.array([float(x) for b in blocks for x in b.split()]).reshape(-1, 3)
            if blocks
            else np.zeros((0, 3))
        )
    else:
        raise InputError(f"mesh file {str(p)!r}: unsupported type {suffix!r} (STL, VRML or COLLADA)")
    if V.size == 0 or not np.all(np.isfinite(V)):
        raise InputError(f"mesh file {str(p)!r} holds no readable vertices")
    return V


def _stl(raw: bytes) -> np.ndarray:
    if len(raw) >= 84:
        n = int.from_bytes(raw[80:84], "little")
        if 84 + 50 * n == len(raw):
            rec = np.frombuffer(
                raw, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), count=n, offset=84
            )
            return rec["v"].reshape(-1, 3).astype(float)
    text = raw.decode("utf-8", "replace")
    return np.array(re.findall(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text), dtype=float).reshape(-1, 3)


def _points_blocks(text: str, pattern: str) -> np.ndarray:
    nums = [float(x) for block in re.findall(pattern, text) for x in re.split(r"[\s,]+", block.strip()) if x]
    return np.array(nums).reshape(-1, 3) if nums else np.zeros((0, 3))


def capsule_from_points(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The capsule along the principal axis of the points that contains every point.

    Args:
        V: (n, 3) points.

    Returns:
        (a (3,), b (3,), radius): segment end points and radius. The radius is the largest distance of
        a point from the principal axis; the segment is as short as containment allows.
    """
    V = np.asarray(V, dtype=float)
    c = V.mean(axis=0)
    X = V - c
    if len(V) >= 2 and np.ptp(X, axis=0).max() > 0:
        _, _, vt = np.linalg.svd(X, full_matrices=False)
        u = vt[0]
    else:
        u = np.array([0.0, 0.0, 1.0])
    t = X @ u
    d = np.linalg.norm(X - t[:, None] * u, axis=1)
    r = max(float(d.max()), 1e-6)
    slack = np.sqrt(np.maximum(r * r - d * d, 0.0))
    t_hi = float(np.max(t - slack))
    t_lo = float(np.min(t + slack))
    if t_lo > t_hi:  # all points fit in one sphere of radius r around some axis point
        mid = 0.5 * (t_lo + t_hi)
        r = float(math.sqrt(np.max((t - mid) ** 2 + d * d)))
        t_lo = t_hi = mid
    return c + t_lo * u, c + t_hi * u, r

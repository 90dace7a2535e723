"""numpy's BLAS thread pool: read and limit the thread count of the OpenBLAS bundled with numpy.

Batched numerical loops on small matrices (VP-STO's per-iteration linear algebra) lose time to a
multi-threaded BLAS on a busy machine; :func:`blas_thread_limit` caps the pool while a block runs and
restores it afterwards, without touching the environment. Where numpy uses another BLAS, both
functions are no-ops (set ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` instead).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def _numpy_openblas_libs() -> tuple[Any, ...]:
    """The OpenBLAS libraries bundled with numpy, loaded (none when numpy uses another BLAS)."""
    import ctypes
    import glob
    import os

    import numpy

    root = os.path.dirname(os.path.abspath(numpy.__file__))
    paths = sorted(glob.glob(os.path.join(root, os.pardir, "numpy.libs", "*openblas*")))
    paths += sorted(glob.glob(os.path.join(root, ".dylibs", "*openblas*")))
    libs = []
    for path in paths:
        try:
            libs.append(ctypes.CDLL(path))
        except OSError:
            continue
    return tuple(libs)


def openblas_kernel() -> str | None:
    """The name of the kernel set numpy's bundled OpenBLAS runs (``"Haswell"``, ``"SkylakeX"``, ...), or
    None when it cannot be found. The kernel decides the rounding of matrix products, so two machines
    give the same VP-STO numbers only with the same kernel (see :data:`celltool.BLAS_KERNEL`)."""
    import ctypes

    for lib in _numpy_openblas_libs():
        for name in (
            "scipy_openblas_get_corename64_",
            "scipy_openblas_get_corename",
            "openblas_get_corename",
        ):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                fn.argtypes = []
                raw = fn()
                return None if raw is None else raw.decode("ascii", "replace").strip()
    return None


@lru_cache(maxsize=1)
def _numpy_openblas() -> tuple[Any, Any] | None:
    """The (get, set) thread-count functions of the OpenBLAS bundled with numpy, or None."""
    import ctypes

    for lib in _numpy_openblas_libs():
        for pattern in (
            "scipy_openblas_{}_num_threads64_",
            "scipy_openblas_{}_num_threads",
            "openblas_{}_num_threads",
        ):
            get = getattr(lib, pattern.format("get"), None)
            put = getattr(lib, pattern.format("set"), None)
            if get is not None and put is not None:
                get.restype = ctypes.c_int
                get.argtypes = []
                put.restype = None
                put.argtypes = [ctypes.c_int]
                return get, put
    return None


def blas_threads() -> int | None:
    """The current thread count of numpy's bundled OpenBLAS, or None when it cannot be found."""
    lib = _numpy_openblas()
    return None if lib is None else int(lib[0]())


@contextmanager
def blas_thread_limit(n: int | None) -> Iterator[None]:
    """Run a block with numpy's bundled OpenBLAS limited to ``n`` threads, then restore the count.

    A no-op when ``n`` is None or numpy uses another BLAS. The limit is process-wide while the block
    runs (BLAS has one thread pool per process).
    """
    lib = _numpy_openblas() if n is not None else None
    if lib is None or n is None:
        yield
        return
    get, put = lib
    old = int(get())
    if old == n:
        yield
        return
    put(int(n))
    try:
        yield
    finally:
        put(old)

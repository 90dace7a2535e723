"""Benchmark: the size of an elimination result file's rows in the current layout.

    python bench/bench_result_size.py RUN.h5 [--out /tmp/rows.h5]

Reads ``/elimination/evaluated`` of ``RUN.h5`` (either layout: reasons as one string per row, or coded)
block by block with :func:`celltool.elimination.store.read_columns`, appends the rows to a new file through
the store's own writer (:class:`celltool.elimination.store.EliminationStore`: coded reasons, compositions
in compressed fields of the design space's text width, compressed numeric columns) and prints the two
file sizes and the storage of every column of the new one. Only the rows are copied; the new file is
scratch and is removed unless ``--out`` names it.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    import h5py

    from celltool.elimination.store import (
        COLUMNS,
        EliminationStore,
        _columns_group,
        _text_widths,
        read_columns,
    )
    from celltool.robot import DesignSpace, ModuleLibrary

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--block", type=int, default=1 << 18)
    args = ap.parse_args()
    dst = args.out or Path(tempfile.mkdtemp()) / "rows.h5"
    if dst.exists():
        raise SystemExit(f"{dst} exists")
    t0 = time.process_time()
    with h5py.File(args.run, "r") as f, h5py.File(dst, "w") as g:
        ev = f["elimination/evaluated"]
        n = int(ev["rank"].shape[0])
        space = json.loads(f["inputs/space"][()])
        width = DesignSpace(
            ModuleLibrary.load(space.get("library")),
            max_modules=space["max_modules"],
            max_motors=space["max_motors"],
            min_motors=space["min_motors"],
        ).text_width()
        group = g.create_group("elimination")
        _columns_group(group, "evaluated", COLUMNS, _text_widths(width))
        store = EliminationStore(dst)
        for a in range(0, n, args.block):
            rows = read_columns(ev, COLUMNS, np.arange(a, min(n, a + args.block)))
            store._append(group["evaluated"], rows, COLUMNS)
    print(
        f"rows {n:,}: {args.run} {os.path.getsize(args.run) / 1e6:.1f} MB, rewritten {os.path.getsize(dst) / 1e6:.1f} MB "
        f"({time.process_time() - t0:.1f} CPU-s)"
    )
    with h5py.File(dst, "r") as g:
        ev = g["elimination/evaluated"]
        for name in ev:
            ds = ev[name]
            note = " (pointers; the strings are in the file's heap)" if ds.dtype.kind == "O" else ""
            print(
                f"  {name:16s} {str(ds.dtype):8s} {ds.shape[0]:>10,} rows {ds.id.get_storage_size() / 1e6:8.2f} MB{note}"
            )
    if args.out is None:
        dst.unlink()


if __name__ == "__main__":
    main()

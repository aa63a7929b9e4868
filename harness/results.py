"""Results as structured numpy arrays (fmpy's convention: ``time`` [s] first, then the
modelDescription's names; other tables too) and CSV files in fmpy's format.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["structured", "rows_table", "write_csv"]


def structured(columns, first="time"):
    """Structured array, shape (n,), from columns {name: 1-D array of length n} (or pairs), field
    ``first`` first; float, int and bool kept, other types as str."""
    items = list(columns.items()) if isinstance(columns, dict) else list(columns)
    if not items:
        raise ValueError("columns must name at least one column, got none")
    names = [str(k) for k, _ in items]
    if len(set(names)) != len(names):
        raise ValueError(f"column names must be unique, got {names}")
    arrays = [np.asarray(v) for _, v in items]
    lengths = {a.shape for a in arrays}
    if any(a.ndim != 1 for a in arrays) or len(lengths) != 1:
        raise ValueError(f"columns must be 1-D arrays of one length, got shapes "
                         f"{dict(zip(names, [a.shape for a in arrays]))}")
    order = sorted(range(len(names)), key=lambda i: names[i] != first)
    arrays = [a if a.dtype.kind in "biuf" else a.astype(str) for a in arrays]
    out = np.empty(arrays[0].shape[0], dtype=[(names[i], arrays[i].dtype) for i in order])
    for i in order:
        out[names[i]] = arrays[i]
    return out


def rows_table(rows, first, keys=None, text=()):
    """Structured array of a list of dicts: columns `keys` (default: every key, in order of first
    appearance); a missing cell is NaN, or "" for the columns named in `text`."""
    keys = list(dict.fromkeys(k for r in rows for k in r)) if keys is None else list(keys)
    return structured({k: [r.get(k, "" if k in text else math.nan) for r in rows] for k in keys}, first=first)


def write_csv(path, result):
    """Write a structured array in fmpy's CSV format (``time`` first; ``fmpy.util.write_csv``, or for
    text cells the same format with commas as ';' and newlines as spaces); returns its Path."""
    from fmpy.util import write_csv as fmpy_write_csv

    names = list(result.dtype.names or ())
    if not names:
        raise ValueError("result must be a structured array with named fields")
    if "time" in names:
        names = ["time"] + [n for n in names if n != "time"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if all(result.dtype[n].kind in "biuf" for n in names):
        fmpy_write_csv(path, result[names])
        return path
    with path.open("w", encoding="utf-8") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in result[names].tolist():
            f.write(",".join(str(v).replace(",", ";").replace("\n", " ") for v in row) + "\n")
    return path

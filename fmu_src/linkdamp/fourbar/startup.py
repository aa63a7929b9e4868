"""Start-up tables of the reduced four-bar, computed once at build time and shipped with the code.

Building a ReducedFourBarModel computes, from its parameters alone, a few tables that take most of its
construction time (about 30 of 45 ms on a 2-core machine): omega of Eq. (9) at the OMEGA_GRID crank angles
(one generalized eigenproblem each), the kinetostatic axial forces' trigonometric interpolant
(2 AXIAL_SAMPLES kinetostatic solutions), the Ritz basis with its condensation's mean modes and the
outputs' tensors of the basis. An FMU is
instantiated with the same (default) parameters again and again, so `build/build.py` computes these
tables for the FMU's default parameters with the code it bundles and writes them beside this module
(TABLES_NAME, an .npz of float64 arrays, bit for bit the computed ones); ReducedFourBarModel takes a table
from there when its key matches and computes it otherwise (``startup_tables=False`` always computes).

The key of a table is its name and every input it is computed from: each field of FourBarParameters (numbers
by their exact float value, float.hex), the axial-force source and, for the basis and the output tensors, its
size, angles, modes per angle, tolerance and whether it is rotated to its mean modes (condensed; the
condensation's frequency only splits the rotated basis), and FORMAT. Any other parameter set (one value changed in its
last bit) finds no table and computes its own; a missing or unreadable file is no table at all. Where no
file was written (the source tree, an installed package) every model computes its tables.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np

#: The tables' file, beside this module in an FMU's resources (build/build.py writes it there).
TABLES_NAME = "startup_tables.npz"
#: The tables' format; changed whenever what a table holds or how its key is made changes.
FORMAT = 1

_tables: dict | None = None   # the file's tables, read once per process and copy of the code ({}: none)


def _value(v) -> str:
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return repr(v)
    if isinstance(v, (int, float, np.integer, np.floating)):
        x = float(v)
        return x.hex() if math.isfinite(x) else repr(x)
    return repr(v)


def key(name: str, params, **options) -> str:
    """The key of table `name` computed from `params` (a FourBarParameters) and `options` (the other inputs,
    keyword name: value): a SHA-256 of all of them and FORMAT."""
    parts = [f"format={FORMAT}", f"table={name}"]
    parts += [f"{f.name}={_value(getattr(params, f.name))}" for f in dataclasses.fields(params)]
    parts += [f"{k}={_value(v)}" for k, v in sorted(options.items())]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def tables_path() -> Path:
    return Path(__file__).with_name(TABLES_NAME)


def _load() -> dict:
    global _tables
    if _tables is None:
        try:
            with np.load(tables_path(), allow_pickle=False) as f:
                _tables = {k: np.array(f[k], dtype=np.float64) for k in f.files}
        except Exception:   # none written (the source tree), or unreadable: no tables
            _tables = {}
    return _tables


def lookup(table_key: str) -> np.ndarray | None:
    """A copy of the table of `table_key` (key()), or None where there is none."""
    hit = _load().get(table_key)
    return None if hit is None else hit.copy()


def table(table_key: str, compute, fits, use: bool = True) -> np.ndarray:
    """The table of `table_key`: the start-up table where there is one (use true) and fits(array) holds of it,
    else compute() (recorded: computed())."""
    hit = lookup(table_key) if use else None
    if hit is None or not fits(hit):
        hit = compute()
        computed(table_key, hit)
    return hit


def reset() -> None:
    """Forget the tables read (the next lookup reads the file again)."""
    global _tables
    _tables = None


_recorded: list[dict] = []   # the open recordings (record())


def computed(table_key: str, table: np.ndarray) -> None:
    """A table a model has just computed (not looked up): kept by every open recording."""
    for rec in _recorded:
        rec[table_key] = np.array(table, dtype=np.float64)


class record:
    """with record() as tables: every table computed inside the block, {key: array} (build/build.py writes
    those of the FMU's reference run, its default parameters)."""

    def __enter__(self) -> dict:
        self.tables = {}
        _recorded.append(self.tables)
        return self.tables

    def __exit__(self, *exc):
        for i, tables in enumerate(_recorded):   # this recording's own dict (by identity: nested ones may be equal)
            if tables is self.tables:
                del _recorded[i]
                break
        return False


def write(path, tables: dict) -> None:
    """Write {key: array} to `path` (a file name or a binary file object; .npz, float64, no pickles)."""
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in tables.items()}
    if hasattr(path, "write"):
        np.savez(path, **arrays)
    else:
        with open(path, "wb") as f:
            np.savez(f, **arrays)

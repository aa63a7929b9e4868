"""Copies of a built FMU with files of its zip replaced or edited (test helper)."""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Callable, Mapping

__all__ = ["patched_fmu"]


def patched_fmu(src: Path, dst: Path, edits: Mapping[str, Callable[[bytes], bytes] | bytes | None]) -> Path:
    """Write dst: src with the archive members of `edits` changed.

    A callable receives the member's bytes (b"" for a new member) and returns the new ones; bytes
    replace the member; None removes it.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        names = zin.namelist()
        for info in zin.infolist():
            edit = edits.get(info.filename, ...)
            if edit is ...:
                zout.writestr(info, zin.read(info))
            elif edit is not None:
                zout.writestr(info, edit(zin.read(info)) if callable(edit) else edit)
        for name, edit in edits.items():
            if name not in names and edit is not None:
                zout.writestr(name, edit(b"") if callable(edit) else edit)
    return dst

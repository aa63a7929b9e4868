"""Pack LinkageDrive.ssp (``SystemStructure.ssd``, under ``resources/`` its FMUs and ``ssp/parameters/``)
from the repository's ssp/ folder and the built FMUs, only if the sources and then the archive
validate (:mod:`harness.ssp.validate`):  python build/pack_ssp.py --fmu-dir build/fmus --out build/LinkageDrive.ssp
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import zipfile
from pathlib import Path

from .read import SSD_NAME, read_system
from .validate import system_problems, validate_ssp

ROOT = Path(__file__).resolve().parents[2]
SSP_DIR = ROOT / "ssp"
DEFAULT_FMU_DIR = ROOT / "build" / "fmus"
DEFAULT_OUT = ROOT / "build" / "LinkageDrive.ssp"
_EPOCH = (1980, 1, 1, 0, 0, 0)  # fixed zip timestamps: the same inputs give the same bytes


class SspPackError(RuntimeError):
    """The sources or the packed archive do not validate; ``problems`` lists why."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("cannot pack the SSP:\n  " + "\n  ".join(self.problems))


def ssv_files(ssp_dir: str | os.PathLike = SSP_DIR) -> list[Path]:
    """The parameter sets to pack, sorted by name."""
    return sorted((Path(ssp_dir) / "parameters").glob("*.ssv"))


def pack_problems(fmu_dir: str | os.PathLike, ssp_dir: str | os.PathLike = SSP_DIR) -> list[str]:
    """Everything that stops ``pack_ssp``: source problems, then missing FMUs and mismatches."""
    ssd = Path(ssp_dir) / SSD_NAME
    if not ssd.is_file():
        return [f"{ssd.name} not found in the ssp folder {ssp_dir}"]

    def fmu_of(c):
        fmu = Path(fmu_dir) / Path(c.source).name
        if not c.source.startswith("resources/"):
            return f"source must be resources/<name>.fmu, got {c.source!r}"
        return fmu if fmu.is_file() else f"{fmu.name} not found in the FMU folder {fmu_dir}"
    return system_problems(ssd, ssv_files(ssp_dir), fmu_of)


def pack_ssp(fmu_dir: str | os.PathLike, out_path: str | os.PathLike,
             ssp_dir: str | os.PathLike = SSP_DIR) -> Path:
    """Validate ssp/ against the FMUs in ``fmu_dir``, write the .ssp to ``out_path`` atomically and
    validate it; returns the path, or raises SspPackError listing every problem (nothing written)."""
    problems = pack_problems(fmu_dir, ssp_dir)
    if problems:
        raise SspPackError(problems)
    system = read_system(Path(ssp_dir) / SSD_NAME)
    members = [(SSD_NAME, Path(ssp_dir) / SSD_NAME)]
    members += sorted((c.source, Path(fmu_dir) / Path(c.source).name) for c in system.components.values())
    members += [(f"resources/{p.name}", p) for p in ssv_files(ssp_dir)]

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".ssp", dir=out_path.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for arcname, source in members:
                info = zipfile.ZipInfo(arcname, date_time=_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, source.read_bytes())
        problems = validate_ssp(tmp)
        if problems:
            raise SspPackError(problems)
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out_path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="Pack the LinkageDrive SSP (SystemStructure.ssd, FMUs and SSVs under resources/).",
        epilog="example: python build/pack_ssp.py --fmu-dir build/fmus --out build/LinkageDrive.ssp")
    parser.add_argument("--fmu-dir", default=DEFAULT_FMU_DIR, help="folder with DcMotor.fmu and ElasticLinkage.fmu")
    parser.add_argument("--out", default=DEFAULT_OUT, help="the .ssp to write")
    parser.add_argument("--ssp-dir", default=SSP_DIR, help="folder with SystemStructure.ssd and parameters/")
    args = parser.parse_args(argv)
    try:
        path = pack_ssp(args.fmu_dir, args.out, args.ssp_dir)
    except SspPackError as exc:
        print(exc, file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Build the linkdamp FMUs (FMI 2.0 co-simulation, pythonfmu) into build/fmus/.

    python build/build.py [--out DIR] [--only NAME ...] [--keep-pythonfmu-binary]

For every table in linkdamp_fmi.tables.TABLES (ElasticLinkage,
DampedCantilever, DcMotor):

1. `pythonfmu build -f fmu_src/slaves/<Model>.py fmu_src/linkdamp
   fmu_src/slaves/linkdamp_fmi fmu_src/slaves/requirements.txt
   --handle-state --serialize-state`: the slave script, the physics package and
   the FMI glue, identical in every FMU, and the host requirements.
2. The reference result: the default experiment run by the slave's Python
   code (build/reference.py) -> documentation/<Model>_ref.csv.
3. Repack: modelDescription.xml rewritten from the table (build/mdpatch.py),
   documentation/index.html (build/fmudoc.py), and pythonfmu's binaries
   replaced by ours (build/native.py, build/export/README.md):
   binaries/linux64/<Model>.so = the loader (build/export/fmi2_loader.c, plain
   C, loads into any FMI host), binaries/linux64/linkdamp_pybridge.so = the
   Python bridge (build/export/pyfmi2_bridge.c), resources/linkdamp_python.txt
   = the Python of this build, which the loader starts in a host without
   Python (override: LINKDAMP_FMU_PYTHON). pythonfmu's binary reads freed
   memory at process exit and needs a Python host; its win64 DLL is removed
   (no win64 binary is shipped). And the compiled step of the reduced four-bar
   (fmu_src/linkdamp/fourbar/_reduced_kernel.c, linkdamp.fourbar.kernel) as
   resources/linkdamp/fourbar/_reduced_kernel-<hash>.so in every FMU (the
   package stays identical in all of them): the FMU needs no compiler at run time.
   Where the model's reference run (step 2) computed start-up tables of its default
   model (linkdamp.fourbar.startup: omega's grid, the axial forces' interpolant, the
   Ritz basis, the outputs' tensors), they go beside that module as
   resources/linkdamp/fourbar/startup_tables.npz: an instance with the default
   parameters takes them instead of computing them again (the same bits).
4. Validation: fmpy.validation.validate_fmu must report nothing and
   fmu-manipulation-toolbox's `fmutool -check` no error; otherwise the build
   fails (exit status 1) and says why.
5. The SSP: ssp/SystemStructure.ssd with DcMotor.fmu and ElasticLinkage.fmu
   packed into build/LinkageDrive.ssp (build/pack_ssp.py; validated), unless
   --no-ssp or only some models are built.
"""
from __future__ import annotations

import argparse
import importlib.util
import io
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SRC = ROOT / "fmu_src"
SLAVES = SRC / "slaves"
PHYSICS = SRC / "linkdamp"
GLUE = SLAVES / "linkdamp_fmi"
REQUIREMENTS = SLAVES / "requirements.txt"
DEFAULT_OUT = HERE / "fmus"
DEFAULT_SSP = HERE / "LinkageDrive.ssp"

# linkdamp, linkdamp_fmi and harness are installed packages; the build helpers beside this script
# (fmudoc, mdpatch, native, reference) are found because Python puts a script's folder first on its path.
import fmudoc
import mdpatch
import native
import reference
from harness.ssp.pack import SspPackError, pack_ssp
from linkdamp.fourbar import startup
from linkdamp.fourbar.kernel import compile_library

BRIDGE_NOTE = ("binaries/linux64 holds the linkdamp binaries, compiled at build time in place of "
               "pythonfmu 0.7.0's (whose exit-time destructor reads freed memory and can abort a finished "
               "process, and which loads only into a process that already runs Python): "
               f"<model>.so, a plain C loader that loads into any FMI 2.0 host, and {native.BRIDGE_NAME}, "
               "the bridge to the Python slave. They have no exit-time code, report Python exceptions "
               "as fmi2Error with their message, and always forward warning and error messages to the "
               "logger. There is no win64 binary: the FMU runs on Linux x86-64 only.")
ORIGINAL_NOTE = ("binaries/linux64 holds pythonfmu 0.7.0's original binary (built with "
                 "--keep-pythonfmu-binary): it can abort the process at exit with exit code 134 "
                 "(use-after-free in finalizePythonInterpreter) and reports errors as fmi2Fatal.")


def mdpatch_guid(md) -> str:
    """The guid attribute of a modelDescription.xml (bytes or str)."""
    import xml.etree.ElementTree as ET

    return ET.fromstring(md).attrib["guid"]


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


def pythonfmu_build(script: Path, dest: Path) -> Path:
    """Step 1: the FMU as pythonfmu writes it."""
    cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), str(PHYSICS), str(GLUE),
           str(REQUIREMENTS), "--handle-state", "--serialize-state", "-d", str(dest)]
    run = subprocess.run(cmd, cwd=dest, capture_output=True, text=True)
    fmu = dest / f"{script.stem}.fmu"
    if run.returncode != 0 or not fmu.is_file():
        raise BuildError(f"pythonfmu build of {script.name} failed:\n{run.stdout}\n{run.stderr}")
    return fmu


def repack(generated: Path, out: Path, table, binary: "native.Binaries | None", ref_csv: str,
           record: str | None = None, kernel: Path | None = None, tables: dict | None = None) -> None:
    """Step 3: new modelDescription, documentation and (unless None) our binaries and Python record; the
    start-up tables of its default model (`tables`, {key: array} of linkdamp.fourbar.startup) beside that
    module, where there are any."""
    model = table.model_name
    with zipfile.ZipFile(generated) as zin:
        md = mdpatch.model_description(table, zin.read("modelDescription.xml"))
        replaced = {"modelDescription.xml", f"documentation/index.html", f"documentation/{model}_ref.csv"}
        if binary is not None:
            replaced |= {f"binaries/linux64/{model}.so", f"binaries/win64/{model}.dll"}
            if f"binaries/linux64/{model}.so" not in zin.namelist():
                raise BuildError(f"{generated.name} has no binaries/linux64/{model}.so to replace")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".fmu.part")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            zout.writestr("modelDescription.xml", md)
            for info in zin.infolist():
                if info.filename not in replaced:
                    zout.writestr(info, zin.read(info))
            if binary is not None:
                zout.write(binary.loader, f"binaries/linux64/{model}.so")
                zout.write(binary.bridge, f"binaries/linux64/{native.BRIDGE_NAME}")
                zout.writestr(f"resources/{native.RECORD_NAME}", record or native.python_record())
                zout.writestr(f"resources/{native.GUID_NAME}", mdpatch_guid(md) + "\n")
            if kernel is not None:
                zout.write(kernel, f"resources/linkdamp/fourbar/{kernel.name}")
            if tables:
                buf = io.BytesIO()
                startup.write(buf, tables)
                zout.writestr(f"resources/linkdamp/fourbar/{startup.TABLES_NAME}", buf.getvalue())
            note = BRIDGE_NOTE if binary is not None else ORIGINAL_NOTE
            zout.writestr("documentation/index.html", fmudoc.index_html(table, note))
            zout.writestr(f"documentation/{model}_ref.csv", ref_csv)
        tmp.replace(out)


def validate(fmu: Path) -> list[str]:
    """Step 4: problems reported by fmpy and by fmu-manipulation-toolbox (empty: valid)."""
    from fmpy.validation import validate_fmu

    problems = [f"fmpy: {p}" for p in validate_fmu(str(fmu))]
    run = subprocess.run([sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmutool", "-input", str(fmu),
                          "-check"], capture_output=True, text=True)
    if run.returncode != 0:
        errors = [line for line in run.stdout.splitlines() if "ERROR" in line or "CRITICAL" in line]
        problems += [f"fmutool -check (exit {run.returncode}): {line}" for line in errors or [run.stderr]]
    return problems


def _load_slave(script: Path):
    """The slave script as a module (it is bundled into the FMU, not installed)."""
    spec = importlib.util.spec_from_file_location(script.stem, script)
    module = sys.modules[script.stem] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_model(table, out_dir: Path, work: Path, binary: "native.Binaries | None", record: str | None = None,
                kernel: Path | None = None) -> Path:
    model = table.model_name
    script = SLAVES / f"{model}.py"
    if not script.is_file():
        raise BuildError(f"no slave script {script.relative_to(ROOT)} for table {model}")
    dest = work / model
    dest.mkdir()
    generated = pythonfmu_build(script, dest)
    slave_class = getattr(_load_slave(script), model)
    with startup.record() as tables:   # the tables its default model computes (linkdamp.fourbar.startup)
        ref_csv = reference.to_csv(reference.simulate_slave(slave_class, table))
    out = out_dir / f"{model}.fmu"
    repack(generated, out, table, binary, ref_csv, record, kernel, tables)
    problems = validate(out)
    if problems:
        raise BuildError(f"{out.name} is not valid:\n  " + "\n  ".join(problems))
    return out


def build(out_dir: Path = DEFAULT_OUT, only: list[str] | None = None,
          keep_pythonfmu_binary: bool = False) -> list[Path]:
    """Build the FMUs into out_dir; returns their paths. Raises BuildError."""
    from linkdamp_fmi.tables import TABLES

    names = list(TABLES) if not only else only
    unknown = sorted(set(names) - set(TABLES))
    if unknown:
        raise BuildError(f"unknown model(s) {unknown}; known: {sorted(TABLES)}")
    out_dir = Path(out_dir).resolve()
    built = []
    with tempfile.TemporaryDirectory(prefix="linkdamp_build_") as tmp:
        work = Path(tmp)
        binary = record = None
        if not keep_pythonfmu_binary:
            try:
                binary = native.build_bridge(work / "bridge")
                record = native.python_record()
            except native.BridgeBuildError as e:
                raise BuildError(f"cannot build the FMU binary: {e}") from e
        try:
            kernel = compile_library(work / "kernel")
        except RuntimeError as e:
            raise BuildError(f"cannot compile the reduced four-bar's kernel: {e}") from e
        for name in names:
            built.append(build_model(TABLES[name], out_dir, work, binary, record, kernel))
            print(f"built and validated {built[-1]}")
    return built


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default build/fmus)")
    parser.add_argument("--only", nargs="+", metavar="MODEL", help="build only these models")
    parser.add_argument("--ssp", type=Path, default=DEFAULT_SSP,
                        help="where to pack the motor-linkage .ssp (default build/LinkageDrive.ssp)")
    parser.add_argument("--no-ssp", action="store_true", help="do not pack the .ssp")
    parser.add_argument("--keep-pythonfmu-binary", action="store_true",
                        help="ship pythonfmu's original linux64 binary (has the exit-time use-after-free; "
                             "for diagnosis only)")
    args = parser.parse_args(argv)
    try:
        build(args.out, args.only, args.keep_pythonfmu_binary)
        if not args.no_ssp and not args.only:
            print(f"packed and validated {pack_ssp(args.out, args.ssp)}")
    except (BuildError, SspPackError) as e:
        print(f"build/build.py: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

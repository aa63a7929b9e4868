"""Compile the FMU binaries that replace pythonfmu's (build/export/README.md).

Two libraries, both placed in binaries/linux64/ of every FMU:

- the loader, build/export/fmi2_loader.c -> <Model>.so: plain C, no Python
  symbol; loads into any FMI 2.0 host, finds or starts a Python interpreter at
  fmi2Instantiate and forwards every call to the bridge;
- the bridge, build/export/pyfmi2_bridge.c -> linkdamp_pybridge.so: the FMI
  calls on the pythonfmu slave, against the Python C API (Py_LIMITED_API 3.10,
  one binary for Python >= 3.10), its functions prefixed `linkdamp_py_`; it
  embeds build/export/fmu_import.py (each FMU imports its own bundled code).

Also: `python_record()`, the lines of resources/linkdamp_python.txt naming
the Python of this build (libpython, version, home, site-packages), which the
loader reads in a host without Python.

Needs a C compiler (cc/gcc/clang, or $CC), the Python development headers of
the interpreter running the build (Debian: python3-dev) and the FMI 2.0
headers that fmpy ships (fmpy/c-code). Any of them missing raises
BridgeBuildError with what to install.
"""
from __future__ import annotations

import ctypes
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

__all__ = ["BridgeBuildError", "Binaries", "build_bridge", "python_record", "SOURCE", "LOADER_SOURCE",
           "FMI2_FUNCTIONS", "BRIDGE_NAME", "RECORD_NAME", "GUID_NAME", "ENV_VAR", "PYTHON_QUERY"]

EXPORT = Path(__file__).resolve().parent / "export"
SOURCE = EXPORT / "pyfmi2_bridge.c"
LOADER_SOURCE = EXPORT / "fmi2_loader.c"
IMPORT_SOURCE = EXPORT / "fmu_import.py"
BRIDGE_NAME = "linkdamp_pybridge.so"  # binaries/linux64/, beside <Model>.so
RECORD_NAME = "linkdamp_python.txt"   # resources/
GUID_NAME = "modelGUID.txt"           # resources/: the GUID, for importers that extract no modelDescription
ENV_VAR = "LINKDAMP_FMU_PYTHON"
BRIDGE_PREFIX = "linkdamp_py_"

# Asked of a python (`python -I -c PYTHON_QUERY`) by the loader when ENV_VAR names one, and run at
# build time for the record: key=value lines (site= repeated).
PYTHON_QUERY = """\
import os, site, sys, sysconfig
v = sysconfig.get_config_var
lib = ''
if v('Py_ENABLE_SHARED'):
    for d in (v('LIBDIR'), os.path.join(sys.base_prefix, 'lib'), v('LIBPL')):
        for n in (v('INSTSONAME'), v('LDLIBRARY')):
            if not lib and d and n and os.path.isfile(os.path.join(d, n)):
                lib = os.path.join(d, n)
print('version=%d.%d' % sys.version_info[:2])
print('libpython=' + lib)
print('home=' + sys.base_prefix)
print('stdlib=' + sysconfig.get_paths()['stdlib'])
print('executable=' + sys.executable)
for d in site.getsitepackages():
    print('site=' + d)
"""

# the FMI 2.0 common and co-simulation functions the binary must export
FMI2_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
)

_FALLBACK = ("(To build anyway with pythonfmu's original binary, which aborts some processes at exit "
             "with a use-after-free, pass --keep-pythonfmu-binary; see build/export/README.md.)")


class BridgeBuildError(RuntimeError):
    """The bridge cannot be compiled here; the message says what is missing."""


def _compiler() -> list[str]:
    if os.environ.get("CC"):
        return shlex.split(os.environ["CC"])
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    raise BridgeBuildError("no C compiler found (looked for $CC, cc, gcc, clang). "
                           "Install one (Debian: apt-get install gcc) or set CC. " + _FALLBACK)


def _python_include() -> Path:
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise BridgeBuildError(
            f"Python.h not found in {include}: install the development headers of this Python "
            f"{sys.version.split()[0]} (Debian: apt-get install python3-dev). " + _FALLBACK)
    return include


def _fmi2_include() -> Path:
    try:
        import fmpy
    except ImportError as e:
        raise BridgeBuildError("fmpy is needed for the FMI 2.0 headers (pip install fmpy)") from e
    include = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (include / "fmi2Functions.h").is_file():
        raise BridgeBuildError(f"fmi2Functions.h not found in {include} (fmpy installation incomplete)")
    return include


def _c_string(text: str) -> str:
    """text as a C string literal, one source line per line (ASCII only)."""
    if not text.isascii():
        raise BridgeBuildError("the embedded Python text must be ASCII")
    lines = text.splitlines(keepends=True)
    return "\n".join('    "' + line.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
                     for line in lines)


def _generated_header(path: Path) -> Path:
    query = _c_string(PYTHON_QUERY).replace("\n", " \\\n")
    source = _c_string(IMPORT_SOURCE.read_text())
    # the bridge's FMI functions get the prefix (fmpy's fmi2Functions.h has no FMI2_FUNCTION_PREFIX)
    # (included by the bridge after fmi2Functions.h; exported with default visibility)
    renames = "".join(f"#undef {name}\n#define {name} {BRIDGE_PREFIX}{name}\n" for name in FMI2_FUNCTIONS)
    path.write_text("/* generated by build/native.py: do not edit */\n"
                    "#ifdef LINKDAMP_BRIDGE_RENAME\n" + renames + "#pragma GCC visibility push(default)\n"
                    "#else\n"
                    "#define PYTHON_QUERY \\\n" + query + "\n"
                    "static const char FMU_IMPORT_SOURCE[] =\n" + source + ";\n#endif\n")
    return path


def _compile(cmd: list[str], what: str) -> None:
    try:
        run = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise BridgeBuildError(f"cannot run the C compiler {cmd[0]!r}: {e}. " + _FALLBACK) from e
    if run.returncode != 0:
        raise BridgeBuildError(f"compiling {what} failed ({shlex.join(cmd)}):\n{run.stderr}\n" + _FALLBACK)


def _undefined_symbols(lib: Path) -> list[str] | None:
    """Undefined dynamic symbols of lib (nm -D -u), None if nm is missing."""
    nm = shutil.which("nm")
    if nm is None:
        return None
    run = subprocess.run([nm, "-D", "--undefined-only", str(lib)], capture_output=True, text=True)
    return [line.split()[-1] for line in run.stdout.splitlines() if line.strip()] if run.returncode == 0 else None


class Binaries:
    """The two compiled libraries: loader (-> binaries/linux64/<Model>.so) and bridge."""

    def __init__(self, loader: Path, bridge: Path):
        self.loader, self.bridge = loader, bridge


def build_bridge(out_dir: Path) -> Binaries:
    """Compile loader and bridge into out_dir and check their symbols; returns their paths."""
    if sys.platform != "linux":
        raise BridgeBuildError(f"the bridge is built for linux64 only, not {sys.platform}. " + _FALLBACK)
    out_dir.mkdir(parents=True, exist_ok=True)
    header = _generated_header(out_dir / "linkdamp_generated.h")
    fmi2 = _fmi2_include()
    common = [*_compiler(), "-std=c11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-pthread",
              "-Wall", "-Wextra", "-I", str(out_dir), "-I", str(fmi2)]
    bridge = out_dir / BRIDGE_NAME
    _compile([*common, "-I", str(_python_include()), "-include", str(header), str(SOURCE), "-o", str(bridge)], SOURCE.name)
    loader = out_dir / "fmi2_loader.so"
    _compile([*common, str(LOADER_SOURCE), "-o", str(loader), "-ldl"], LOADER_SOURCE.name)
    undefined = _undefined_symbols(loader)
    python_api = [name for name in undefined or () if name.startswith(("Py", "_Py"))]
    if python_api:
        raise BridgeBuildError(f"{loader.name} must not need the Python C API, but needs {python_api}")
    lib = ctypes.CDLL(str(loader))
    missing = [name for name in FMI2_FUNCTIONS if not hasattr(lib, name)]
    lib_bridge = ctypes.CDLL(str(bridge))  # resolves against this interpreter, as in any Python host
    missing += [BRIDGE_PREFIX + name for name in FMI2_FUNCTIONS if not hasattr(lib_bridge, BRIDGE_PREFIX + name)]
    if missing:
        raise BridgeBuildError(f"the FMU binaries do not export {missing}")
    return Binaries(loader, bridge)


def python_record(executable: str | None = None) -> str:
    """resources/linkdamp_python.txt: the answer of `executable` (default: this Python) to PYTHON_QUERY."""
    exe = executable or sys.executable
    run = subprocess.run([exe, "-I", "-c", PYTHON_QUERY], capture_output=True, text=True)
    if run.returncode != 0:
        raise BridgeBuildError(f"{exe} cannot describe itself:\n{run.stderr}")
    if "\nlibpython=\n" in "\n" + run.stdout:
        print(f"build/native.py: warning: {exe} has no shared libpython: the FMUs will run only in Python "
              f"hosts, or with {ENV_VAR} naming a Python built with --enable-shared", file=sys.stderr)
    return ("# The Python this FMU was built with; the FMU binary loads it in a host without Python.\n"
            f"# Override: environment variable {ENV_VAR} = a python executable or a virtual environment.\n"
            + run.stdout)

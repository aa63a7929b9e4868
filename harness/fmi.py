"""The one FMU driver of the harness and the tests: an FMI 2.0 co-simulation instance on fmpy.

:func:`fmu_path` finds a built FMU; :class:`Archive` is an FMU extracted once per process;
:class:`Instance` is one instance (fmpy's ``FMU2Slave``) with its own logger, every call checked
(:class:`FmiError` with the FMU's log of that call), values by name, and the FMU state saved,
restored, serialized and freed. The decisions behind it: docs/fmi.md (Driving an FMU).
"""
from __future__ import annotations

import atexit
import collections
import ctypes
import shutil
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

__all__ = ["PROJECT_ROOT", "DEFAULT_FMU_DIR", "FmuMissingError", "FmiError", "Archive", "Instance",
           "fmu_path", "display_path", "STATUS_NAMES", "OK", "WARNING", "DISCARD", "ERROR", "FATAL"]

PROJECT_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FMU_DIR = PROJECT_ROOT / "build" / "fmus"  # where build/build.py writes the FMUs
BUILD_HINT = "build the FMUs first: python build/build.py"

STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
_MAX_LOG = 1000  # log messages kept per instance
_LEAKED: list = []  # callbacks of instances left alive after fmi2Fatal (the FMU may still call them)
#: modelDescription type -> (fmpy ctype name, FMI function suffix, conversion to the C value)
_TYPES = {"Real": ("fmi2Real", "Real", float), "Integer": ("fmi2Integer", "Integer", int),
          "Enumeration": ("fmi2Integer", "Integer", int), "Boolean": ("fmi2Boolean", "Boolean", bool),
          "String": ("fmi2String", "String", lambda x: str(x).encode("utf-8"))}


def status_name(status: int) -> str:
    return STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"illegal status {status}"


class FmuMissingError(FileNotFoundError):
    """The FMU file does not exist (the build has not run)."""


class FmiError(RuntimeError):
    """An FMI call did not return fmi2OK (or was refused before the call: ``status`` None).

    Attributes component, call, status, messages (the FMU's log during that call), time [s], fmu.
    """

    def __init__(self, component: str, call: str, status: int | None, messages: Sequence[str] = (),
                 time: float | None = None, detail: str = "", fmu: str = ""):
        self.component, self.call, self.status, self.fmu = component, call, status, fmu
        self.messages, self.time = list(messages), time
        where = f" at t = {time!r} s" if time is not None else ""
        what = status_name(status) if status is not None else "refused before the call"
        text = f"component {component!r}{f' ({fmu})' if fmu else ''}: {call}{where} returned {what}"
        if detail:
            text += f": {detail}"
        text += ("\nFMU log:\n  " + "\n  ".join(self.messages)) if self.messages else " (the FMU logged nothing)"
        super().__init__(text)


def display_path(path) -> str:
    """A path for messages: relative to the working directory or the project root, else its name."""
    p = Path(path).resolve()
    for base in (Path.cwd().resolve(), PROJECT_ROOT):
        try:
            return p.relative_to(base).as_posix()
        except ValueError:
            pass
    return p.name


def fmu_path(name, fmu_dir=None) -> Path:
    """``<name>.fmu`` in fmu_dir (default build/fmus), or ``name`` itself if it is a .fmu file;
    FmuMissingError, with the build command, when the file is missing."""
    p = Path(name)
    if p.suffix == ".fmu" and p.is_file():
        return p
    folder = Path(fmu_dir) if fmu_dir is not None else DEFAULT_FMU_DIR
    path = folder / (p.name if p.suffix == ".fmu" else f"{name}.fmu")
    if not path.is_file():
        raise FmuMissingError(f"{display_path(path)} not found: {BUILD_HINT}")
    return path


_ARCHIVES: dict[tuple, "Archive"] = {}


@atexit.register
def _remove_extracted():
    for archive in _ARCHIVES.values():
        shutil.rmtree(archive.tmp, ignore_errors=True)
    _ARCHIVES.clear()


class Archive:
    """An FMU extracted once per process (keyed by path, size and mtime): path, unzip folder,
    modelDescription, variables by name."""

    def __init__(self, path: Path, tmp: str, unzipdir: str, model_description):
        self.path, self.tmp, self.unzipdir, self.model_description = path, tmp, unzipdir, model_description
        self.variables = {v.name: v for v in model_description.modelVariables}

    @classmethod
    def load(cls, fmu) -> "Archive":
        """The extracted FMU of a path, an FMU name in build/fmus, or an Archive (returned as is)."""
        from fmpy import extract, read_model_description

        if isinstance(fmu, Archive):
            return fmu
        path = fmu_path(fmu).resolve()
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns)
        if key not in _ARCHIVES:
            md = read_model_description(str(path), validate=False)
            if md.coSimulation is None:
                raise ValueError(f"{path.name} is not a co-simulation FMU")
            if not md.fmiVersion.startswith("2."):
                raise ValueError(f"{path.name}: FMI {md.fmiVersion}; this driver runs FMI 2.0 only")
            tmp = tempfile.mkdtemp(prefix="linkdamp_fmu_")
            _ARCHIVES[key] = cls(path, tmp, str(extract(str(path), unzipdir=tmp)), md)
        return _ARCHIVES[key]

    def start_values(self) -> dict:
        """{name: start value} of every variable with one (float, int or bool as declared)."""
        return {v.name: str(v.start).lower() in ("true", "1") if v.type == "Boolean" else
                _TYPES[v.type][2](v.start) if v.type in ("Real", "Integer", "Enumeration") else v.start
                for v in self.model_description.modelVariables if v.start is not None}


class _HotCalls:
    """The FMI functions of a master's every step (fmi2DoStep, fmi2SetReal, fmi2GetReal) as ctypes
    functions of the FMU's library: called directly, without fmpy's per-call Python layers
    (FMU2Slave's method and _call); their status is checked by the caller as :meth:`Instance.call`
    checks it. Their own function objects (``dll[name]``), so that fmpy's are left as they are.

    ``do_step(component, t, h, noSetFMUStatePriorToCurrentPoint)`` converts its arguments (its C
    signature); ``set_real`` and ``get_real`` take arguments already made C values, ``reals(vr, values)``
    (the same at every call of a reader or writer: no conversion per call)."""

    def __init__(self, dll, component):
        from fmpy.fmi2 import fmi2Boolean, fmi2Component, fmi2Real, fmi2Status

        def function(name, *argtypes):
            f = dll[name]
            if argtypes:
                f.argtypes = argtypes
            f.restype = fmi2Status
            return f

        self._component = fmi2Component(component)
        self.do_step = function("fmi2DoStep", fmi2Component, fmi2Real, fmi2Real, fmi2Boolean)
        self.set_real = function("fmi2SetReal")
        self.get_real = function("fmi2GetReal")

    def reals(self, vr, values) -> tuple:
        """The arguments of set_real or get_real: (fmi2Component, vr array, its length as size_t, values array)."""
        return self._component, vr, ctypes.c_size_t(len(vr)), values


class Instance:
    """One co-simulation instance of an FMU, instantiated on construction (a context manager).

    fmu : path, FMU name in build/fmus, or Archive
    name : str  Instance name (also the component name in error messages)
    logging_on : bool  fmi2Instantiate(loggingOn) and fmi2SetDebugLogging for all categories
    strict : bool  Raise FmiError for a status other than fmi2OK (True), or return it (False)
    allow_warnings : bool  With strict, let fmi2Warning pass

    ``messages`` holds (status, category, text) of the last messages logged (the FMUs double '%'
    in their text, the logger undoubles it); ``fmu`` is the underlying ``fmpy.fmi2.FMU2Slave``.
    """

    def __init__(self, fmu, name: str = "instance", *, logging_on: bool = False, strict: bool = True,
                 allow_warnings: bool = False):
        from fmpy import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CoSimulation)

        self.archive = Archive.load(fmu)
        self.name, self.strict, self.allow_warnings = name, strict, allow_warnings
        self.variables = self.archive.variables
        self.messages: collections.deque[tuple[int, str, str]] = collections.deque(maxlen=_MAX_LOG)
        self._n_logged = 0
        self.state = "new"  # new, instantiated, initialization, step, failed, fatal, freed

        def logger(env, instance_name, status, category, message):
            text = message.decode("utf-8", errors="replace").replace("%%", "%") if message else ""
            self.messages.append((status, category.decode("utf-8", errors="replace") if category else "", text))
            self._n_logged += 1

        self._callbacks = fmi2CallbackFunctions()  # kept alive as long as the instance
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        md = self.archive.model_description
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.archive.unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.callbacks = self._callbacks
        resources = Path(self.archive.unzipdir, "resources").as_uri()
        component = self.fmu.fmi2Instantiate(name.encode(), fmi2CoSimulation, md.guid.encode(),
                                             resources.encode(), ctypes.byref(self._callbacks), 0,
                                             1 if logging_on else 0)
        if not component:
            self.state = "failed"
            messages = self.log_since(0)
            self.fmu.freeLibrary()
            raise self.error("fmi2Instantiate", None, messages, detail="returned NULL (no instance)")
        self.fmu.component = component
        self._hot = _HotCalls(self.fmu.dll, component)
        self.state = "instantiated"
        if logging_on:
            self.call("fmi2SetDebugLogging", 1, 0, None)

    def __enter__(self) -> "Instance":
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # -- checked calls
    def error(self, call: str, status: int | None, messages: Sequence[str] = (), time: float | None = None,
              detail: str = "") -> FmiError:
        return FmiError(self.name, call, status, messages, time, detail, fmu=self.archive.path.name)

    def log_since(self, mark: int) -> list[str]:
        """The messages logged since the count `mark`, as "[status][category] text"."""
        n = min(self._n_logged - mark, len(self.messages))
        return [f"[{status_name(s)}][{c}] {t}" for s, c, t in list(self.messages)[len(self.messages) - n:]] \
            if n > 0 else []

    def errors(self) -> list[str]:
        """Texts of the messages logged with status fmi2Error or worse."""
        return [text for status, _, text in self.messages if status >= ERROR]

    def call(self, function, *args, time: float | None = None, detail: str = "") -> int:
        """Call an FMI function: a name ("fmi2DoStep", given the instance's component first) or a
        callable (e.g. ``inst.fmu.reset``). Returns the status; raises FmiError if strict and the
        status is not fmi2OK (nor a tolerated warning)."""
        from fmpy.fmi1 import FMICallException

        name = function if isinstance(function, str) else getattr(function, "__name__", str(function))
        if self.state == "fatal":
            raise self.error(name, None, time=time,
                             detail="the instance returned fmi2Fatal earlier: no further call is allowed")
        mark = self._n_logged
        try:
            if isinstance(function, str):
                status = getattr(self.fmu, function)(self.fmu.component, *args)
            else:
                status = function(*args)
            status = status if isinstance(status, int) else OK
        except FMICallException as exc:
            status = int(exc.status)
        return self._checked(name, status, mark, time, detail)

    def _hot_call(self, name: str, function, args: tuple, time: float | None, detail: str = "") -> int:
        """`name` through the library's own ctypes `function` on C arguments `args` (_HotCalls), its status
        checked as :meth:`call` checks it; after fmi2Fatal :meth:`call` refuses it, with the reason."""
        if self.state == "fatal":
            return self.call(name, time=time)
        mark = self._n_logged
        status = function(*args)
        return OK if status == OK else self._checked(name, status, mark, time, detail)

    def _checked(self, name: str, status: int, mark: int, time: float | None, detail: str) -> int:
        """The status of the call `name` made after the log count `mark`: returned, or FmiError (with
        the messages logged since mark) if strict and not fmi2OK (nor a tolerated warning)."""
        if status >= FATAL:
            self.state = "fatal"
        if status == OK or (status == WARNING and self.allow_warnings) or not self.strict:
            return status
        raise self.error(name, status, self.log_since(mark), time, detail)

    def _transition(self, call, new_state, time=None) -> int:
        status = self.call(call, time=time)
        self.state = new_state if status <= WARNING else self.state
        return status

    # -- lifecycle
    def setup(self, start_time: float = 0.0, stop_time: float | None = None) -> int:
        """fmi2SetupExperiment (no tolerance; stop time if given)."""
        return self.call("fmi2SetupExperiment", 0, 0.0, float(start_time), stop_time is not None,
                         0.0 if stop_time is None else float(stop_time), time=start_time)

    def enter_initialization(self, time: float | None = None) -> int:
        return self._transition("fmi2EnterInitializationMode", "initialization", time)

    def exit_initialization(self, time: float | None = None) -> int:
        return self._transition("fmi2ExitInitializationMode", "step", time)

    def initialize(self, start_time: float = 0.0, stop_time: float | None = None, **values) -> int:
        """Setup, enter initialization mode, set values by name, exit; the worst status."""
        status = self.setup(start_time, stop_time)
        status = max(status, self.enter_initialization(start_time))
        status = max(status, self.set(values, time=start_time))
        return max(status, self.exit_initialization(start_time))

    def step(self, t: float, h: float) -> int:
        """fmi2DoStep from t over h [s] (noSetFMUStatePriorToCurrentPoint = true)."""
        t, h = float(t), float(h)
        return self._hot_call("fmi2DoStep", self._hot.do_step, (self._hot._component, t, h, 1), t)

    def reset(self) -> int:
        return self._transition("fmi2Reset", "instantiated")

    def close(self, any_fatal: bool = False):
        """Terminate (if running) and free the instance and its library. Nothing after an fmi2Fatal
        of this instance or, with any_fatal, of another one of the same simulation."""
        if self.state == "freed":
            return
        if self.state == "fatal" or any_fatal:
            _LEAKED.append(self._callbacks)  # the FMU keeps pointers to them
            return
        if self.state != "failed":
            if self.state in ("initialization", "step"):
                try:
                    self.fmu.fmi2Terminate(self.fmu.component)
                except Exception:
                    pass
            try:
                self.fmu.fmi2FreeInstance(self.fmu.component)
            finally:
                self.fmu.freeLibrary()
        self.state = "freed"

    # -- values by name
    def variable(self, name: str):
        v = self.variables.get(name)
        if v is None:
            raise self.error("set/get", None, detail=f"{self.archive.path.name} has no variable {name!r}")
        return v

    def _scalar(self, name, call, detail):
        """(variable, C type, FMI type name, conversion) of one variable, or FmiError."""
        import fmpy.fmi2

        v = self.variable(name)
        if v.type not in _TYPES or (call == "get" and v.type == "String"):
            raise self.error(call, None, detail=f"{detail}: unsupported type {v.type}")
        ctype, kind, convert = _TYPES[v.type]
        return v, getattr(fmpy.fmi2, ctype), kind, convert

    def set(self, values: Mapping[str, object] | None = None, *, time: float | None = None, **kw) -> int:
        """Set variables by name (one FMI call each, so that an error names it); the worst status."""
        from fmpy.fmi2 import fmi2ValueReference

        status = OK
        for name, value in {**(values or {}), **kw}.items():
            detail = f"setting {name} = {value!r}"
            v, ctype, kind, convert = self._scalar(name, "set", detail)
            if kind == "Real" and (isinstance(value, bool) or not hasattr(value, "__float__")):
                raise self.error("fmi2SetReal", None, detail=f"{detail}: not a number")
            if kind == "Integer" and (isinstance(value, bool) or int(value) != value):
                raise self.error("fmi2SetInteger", None, detail=f"{detail}: not an integer")
            status = max(status, self.call(f"fmi2Set{kind}", (fmi2ValueReference * 1)(v.valueReference), 1,
                                           (ctype * 1)(convert(value)), time=time, detail=detail))
        return status

    def get_value(self, name: str, time: float | None = None):
        """Value of one variable (float, int or bool as declared)."""
        from fmpy.fmi2 import fmi2ValueReference

        detail = f"reading {name}"
        v, ctype, kind, convert = self._scalar(name, "get", detail)
        out = (ctype * 1)()
        status = self.call(f"fmi2Get{kind}", (fmi2ValueReference * 1)(v.valueReference), 1, out, time=time,
                           detail=detail)
        if status > WARNING:
            raise self.error(f"fmi2Get{kind}", status, time=time, detail=detail)
        return convert(out[0])

    def get(self, *names, time: float | None = None):
        """Values by name: one value for one name, else a list."""
        values = [self.get_value(n, time) for n in names]
        return values[0] if len(values) == 1 else values

    def _reals(self, names: Sequence[str], call: str):
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        for n in names:
            if self.variable(n).type != "Real":
                raise self.error(call, None, detail=f"{n} is not a Real variable")
        vr = (fmi2ValueReference * len(names))(*(self.variable(n).valueReference for n in names))
        return vr, (fmi2Real * len(names))()

    def real_reader(self, names: Sequence[str]):
        """A function(time=None) returning the Real variables `names` as a list (one fmi2GetReal)."""
        vr, out = self._reals(names, "fmi2GetReal")
        detail = "reading " + ", ".join(names)
        get_real, args = self._hot.get_real, self._hot.reals(vr, out)

        def read(time=None):
            self._hot_call("fmi2GetReal", get_real, args, time, detail)
            return out[:]
        return read

    def real_writer(self, names: Sequence[str]):
        """A function(values, time=None) setting the Real variables `names` (one fmi2SetReal)."""
        vr, buf = self._reals(names, "fmi2SetReal")
        detail = "setting " + ", ".join(names)
        set_real, args = self._hot.set_real, self._hot.reals(vr, buf)

        def write(values, time=None):
            buf[:] = list(map(float, values))
            return self._hot_call("fmi2SetReal", set_real, args, time, detail)
        return write

    # -- FMU state
    def get_state(self):
        """fmi2GetFMUstate: an opaque handle of the current state (free it with free_state)."""
        from fmpy.fmi2 import fmi2FMUstate

        state = fmi2FMUstate()
        self.call("fmi2GetFMUstate", ctypes.byref(state))
        return state

    def set_state(self, state) -> int:
        """fmi2SetFMUstate: return to a state saved by get_state (rollback)."""
        return self.call("fmi2SetFMUstate", state)

    def free_state(self, state) -> int:
        return self.call("fmi2FreeFMUstate", ctypes.byref(state))

    def serialize_state(self, state) -> bytes:
        """The state as bytes (fmi2SerializeFMUstate), to restore in another instance of the same FMU."""
        return bytes(self.fmu.serializeFMUstate(state))

    def deserialize_state(self, data: bytes):
        """A state handle from serialize_state's bytes (free it with free_state)."""
        return self.fmu.deSerializeFMUstate(bytes(data))

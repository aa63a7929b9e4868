"""How the bridge imports an FMU's Python code: each FMU runs its own bundled copy.

Compiled into pyfmi2_bridge.c (build/native.py embeds this text) and run once
per process as the module `_linkdamp_fmu_import_1`, shared by every FMU
binary of ours in the process.

An FMU's resources/ hold the slave module and the packages it bundles
(linkdamp, linkdamp_fmi, pythonfmu). They must not be imported into the
process's shared `sys.modules` under their plain names: a second FMU (another
version, or another model bundling another `linkdamp`) would then silently
run the first one's code, and so would a host that has imported its own
`linkdamp`. So `load` imports them with everything of those top-level names
set aside:

1. under a lock, the `sys.modules` entries of the FMU's top-level names
   (every module and package in resources/, and the slave module) are taken
   out, and resources/ is put first on `sys.path`;
2. the slave module is imported, which imports the bundled packages afresh;
3. the modules so imported are collected, removed from `sys.modules`, and the
   entries set aside are put back, `sys.path` too.

The collected modules keep working (their functions hold their own globals);
the slave's class is cached per GUID and content of resources/, so that all
instances of one FMU share it and two different FMUs never do. The slave
object is constructed with the FMU's modules back in place (construction may
import, e.g. `import linkdamp` in linkdamp_fmi.base). The bundled code must
not import its own packages at call time (after construction): that would
find the host's or nothing. The requirements of resources/requirements.txt
(numpy, scipy) are imported first, from the running interpreter, and a
missing one is named with that interpreter.
"""
import hashlib
import importlib
import os
import re
import sys
import threading

_lock = threading.RLock()
_loaded = {}  # (guid, digest of resources/) -> _Code


def _digest(resources):
    h = hashlib.sha256()
    for root, dirs, files in os.walk(resources):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            path = os.path.join(root, name)
            h.update(os.path.relpath(path, resources).encode("utf-8", "surrogateescape") + b"\0")
            with open(path, "rb") as f:
                h.update(f.read())
            h.update(b"\0")
    return h.hexdigest()


def _top_level(resources, module):
    names = {module}
    for entry in os.listdir(resources):
        path = os.path.join(resources, entry)
        if entry.endswith(".py"):
            names.add(entry[:-3])
        elif os.path.isdir(path) and os.path.isfile(os.path.join(path, "__init__.py")):
            names.add(entry)
    return frozenset(names)


def _take(names):
    return {k: sys.modules.pop(k) for k in [k for k in sys.modules if k.partition(".")[0] in names]}


def _enter(names, modules, resources):
    saved = (_take(names), list(sys.path))
    sys.modules.update(modules)
    sys.path.insert(0, resources)
    importlib.invalidate_caches()
    return saved


def _leave(names, saved):
    own = _take(names)
    sys.modules.update(saved[0])
    sys.path[:] = saved[1]
    return own


def _check_requirements(resources):
    path = os.path.join(resources, "requirements.txt")
    if not os.path.isfile(path):
        return
    with open(path, encoding="utf-8") as f:
        lines = [line.strip() for line in f]
    for line in lines:
        name = re.split(r"[<>=!~;\[\s]", line, maxsplit=1)[0] if line and not line.startswith("#") else ""
        if not name:
            continue
        try:
            importlib.import_module(name.replace("-", "_").lower())
        except ImportError as e:
            raise ImportError(
                f"the FMU needs the Python package {name} ({line} in resources/requirements.txt), which "
                f"the Python running it cannot import: {e}. That Python: {sys.version.split()[0]}, "
                f"executable {sys.executable}, prefix {sys.prefix}. Install {name} there, or set "
                f"LINKDAMP_FMU_PYTHON to a python (or virtual environment) that has numpy and scipy") from None


def _slave_class(module, name):
    base = sys.modules["pythonfmu.fmi2slave"].Fmi2Slave
    best, best_depth, tie = None, -1, False
    for value in list(vars(module).values()):
        if not isinstance(value, type) or value is base or not issubclass(value, base):
            continue
        if getattr(value, "__abstractmethods__", ()):
            continue
        depth = len(value.__mro__)
        if depth > best_depth:
            best, best_depth, tie = value, depth, False
        elif depth == best_depth:
            tie = True
    if best is None:
        raise TypeError(f"module '{name}' defines no concrete Fmi2Slave subclass")
    if tie:
        raise TypeError(f"module '{name}' defines several Fmi2Slave subclasses of equal depth")
    return best


class _Code:
    """One FMU's slave class and its own modules."""

    def __init__(self, names, modules, cls):
        self.names, self.modules, self.cls = names, modules, cls

    def create(self, resources, kwargs):
        with _lock:
            saved = _enter(self.names, self.modules, resources)
            try:
                return self.cls(**kwargs)
            finally:
                self.modules = _leave(self.names, saved)


def load(resources, module, guid):
    """The _Code of the FMU whose resources/ folder is `resources` (slave module `module`)."""
    with _lock:
        key = (guid, _digest(resources))
        code = _loaded.get(key)
        if code is None:
            _check_requirements(resources)
            names = _top_level(resources, module)
            saved = _enter(names, {}, resources)
            try:
                cls = _slave_class(importlib.import_module(module), module)
            finally:
                modules = _leave(names, saved)
            code = _loaded[key] = _Code(names, modules, cls)
        return code

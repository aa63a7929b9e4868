"""Run a .ssp in libcosim (the Open Simulation Platform's fixed-step Jacobi master), a cross-check of ours."""
from __future__ import annotations

import math
import os
import zipfile

from .read import SystemModel, apply_parameter_set, read_ssv, read_system
from .validate import range_problems


class LibcosimError(RuntimeError):
    """libcosim refused the system or a step failed."""


def _libcosim_last_error() -> str:
    from ctypes import c_char_p
    from libcosimpy._internal import libcosimc, wrap_function

    try:
        msg = wrap_function(libcosimc(), "cosim_last_error_message", c_char_p, [])()
        return msg.decode(errors="replace") if msg else "(no message)"
    except Exception as exc:  # the message is a courtesy; never mask the failure
        return f"(could not read libcosim's last error: {exc})"


def _ns(seconds: float, what: str) -> int:
    n = round(seconds * 1e9)
    if not math.isclose(n * 1e-9, seconds, rel_tol=1e-12, abs_tol=1e-15):
        raise ValueError(f"{what} must be a whole number of nanoseconds [s], got {seconds!r}")
    return n


def _drive(execution, system: SystemModel, observe, parameter_set, n_steps, step_size):
    """Run the execution: (array, None) or (None, problem), not a raise (the caller deletes the execution first)."""
    import numpy as np
    from libcosimpy.CosimEnums import CosimVariableType as T
    from libcosimpy.CosimObserver import CosimObserver

    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    variables = {f"{name}.{v.name.decode()}": (index, v.reference, v.type)
                 for name, index in slaves.items() for v in execution.slave_variables(index)}

    setters = {T.REAL.value: execution.real_initial_value, T.INTEGER.value: execution.integer_initial_value,
               T.BOOLEAN.value: execution.boolean_initial_value, T.STRING.value: execution.string_initial_value}
    for qualified, p in (parameter_set or {}).items():
        if qualified not in variables:
            return None, f"parameter {qualified!r}: no such variable in the libcosim slaves"
        index, ref, vtype = variables[qualified]
        if not setters[vtype](index, ref, p.value):
            return None, f"parameter {qualified!r}: libcosim refused the value {p.value!r}: {_libcosim_last_error()}"

    by_slave: dict[int, list[str]] = {}  # slave index → observed names
    for name in observe:
        if name not in variables:
            return None, f"observe: {name!r} is not a variable of the slaves {sorted(slaves)}"
        if variables[name][2] != T.REAL.value:
            return None, f"observe: {name!r} must be a Real variable"
        by_slave.setdefault(variables[name][0], []).append(name)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    rows = np.empty(n_steps, dtype=[("time", float)] + [(n, float) for n in observe])
    for k in range(n_steps):
        if not execution.step():
            return None, (f"libcosim step {k + 1} (t = {execution.status().current_time * 1e-9:g} s) failed: "
                          f"{_libcosim_last_error()}")
        if k == 0:
            problem = _check_bindings_applied(observer, system, variables, parameter_set)
            if problem:
                return None, problem
        t_k = rows["time"][k] = system.start_time + (k + 1) * step_size  # from the counter, never accumulated
        clock = execution.status().current_time * 1e-9
        if not math.isclose(clock, t_k, rel_tol=1e-12, abs_tol=1e-12):
            return None, f"libcosim's clock {clock!r} s left the grid t0 + k·h = {t_k!r} s"
        for index, names in by_slave.items():
            for name, value in zip(names, observer.last_real_values(index, [variables[n][1] for n in names])):
                rows[name][k] = value
    return rows, None


def _check_bindings_applied(observer, system, variables, parameter_set) -> str | None:
    """What the slaves hold after the first step against what the SSD and the parameter set ask for
    (libcosim only warns about a binding it cannot apply), connected inputs excepted."""
    from libcosimpy.CosimEnums import CosimVariableType as T

    expected = {**system.parameter_values(), **{q: p.value for q, p in (parameter_set or {}).items()}}
    connected = {k.end for k in system.connections}
    readers = {T.REAL.value: observer.last_real_values, T.INTEGER.value: observer.last_integer_values,
               T.BOOLEAN.value: observer.last_boolean_values, T.STRING.value: observer.last_string_values}
    for qualified, value in expected.items():
        if qualified in connected:
            continue
        if qualified not in variables:
            return f"binding {qualified!r}: no such variable in the FMU (libcosim ignored it)"
        index, ref, vtype = variables[qualified]
        got = readers[vtype](index, [ref])[0]
        if isinstance(got, bytes):
            got = got.decode()
        if got != value:
            return f"binding {qualified!r}: libcosim holds {got!r}, the SSP asks for {value!r}"
    return None


def libcosim_run(ssp_path, step_size: float | None = None, stop_time: float | None = None,
                 observe=("motor.speed", "linkage.crank_torque"), parameter_set=None):
    """Run a .ssp (or .ssd) in libcosim, a fixed-step Jacobi master (LibcosimError if it fails), step
    and stop time [s] by default the SSD's, a parameter set (``read_ssv`` or an .ssv path) laid over
    its bindings: the Real "component.variable" names of `observe` at t0 + k·h, k = 1 … n (libcosim
    initialises and takes the first step in one call), ``time`` first."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)  # libcosim's default is a debug flood
    ssp_path = os.fspath(ssp_path)
    system = read_system(ssp_path)
    if isinstance(parameter_set, (str, os.PathLike)):
        parameter_set = read_ssv(parameter_set)
    if parameter_set:
        apply_parameter_set(system, parameter_set)  # names must be component.variable of this system
    step_size, stop_time = system.experiment(step_size, stop_time)
    if not step_size > 0:
        raise ValueError(f"step_size must be > 0 [s], got {step_size!r}")
    if not stop_time > system.start_time:
        raise ValueError(f"stop_time must be > start time {system.start_time} [s], got {stop_time!r}")
    n_float = (stop_time - system.start_time) / step_size
    if not math.isclose(n_steps := round(n_float), n_float, rel_tol=1e-9):
        raise ValueError(f"stop_time - start time must be a whole number of steps of {step_size} s, "
                         f"got {stop_time - system.start_time} s")
    if zipfile.is_zipfile(ssp_path):
        problems = range_problems(ssp_path, apply_parameter_set(system, parameter_set or {}))
        if problems:
            raise LibcosimError("refused before starting libcosim: " + "; ".join(problems))
    try:
        execution = CosimExecution.from_ssp_file(ssp_path, step_size=_ns(step_size, "step_size"))
    except AssertionError:
        raise LibcosimError(f"libcosim could not load {ssp_path}: {_libcosim_last_error()}") from None
    try:
        rows, problem = _drive(execution, system, tuple(observe), parameter_set, n_steps, step_size)
    except Exception as exc:  # converted so no traceback keeps the execution alive
        rows, problem = None, f"{type(exc).__name__}: {exc}"
    # docs/fmi.md: delete the execution before any raise, or a model error segfaults the exit
    del execution
    if problem:
        raise LibcosimError(problem)
    return rows

"""Generic pythonfmu slave driven by a declarative variable table (variables.py).

A model slave is a thin subclass: it names its table and implements
`create_model` (parameters -> physics object), `advance` (one communication
step), `update_outputs` (copy outputs from the physics) and
`model_state`/`set_model_state` (the physics' internal state, numpy arrays
included). Everything else is here, once:

- registration of the pythonfmu variables from the table;
- the FMI call sequence (setupExperiment, initialization mode, stepping);
- refusal of bad input: parameters (and inputs) checked at
  exit_initialization_mode (and when an output is read in initialization
  mode), inputs and the communication step checked at every do_step. A refusal raises SlaveError
  whose message names the variable, the expected range and the value; the
  FMU's binary (build/export) reports it as fmi2Error and logs the message.
  The state is left as it was before the refused call (rollback), and after
  fmi2Reset the instance starts anew;
- refusal of a state that diverges: after initialization and after every
  step each Real output must be finite and within its declared min/max (the
  strains' validity range, tables.STRAIN_LIMIT); otherwise the step is
  refused (rolled back) with a message naming the output, its range, its
  value and the inputs held over the step. A failure of the numerics (an
  iteration that does not converge, a non-finite state: StepDiscarded) is
  rolled back the same way and returned as fmi2Discard (do_step returns
  False, the message logged says to retry with a smaller step). numpy's floating-point warnings are silenced inside the step: the
  failure is reported through the FMU's log, not the host's stderr;
- the FMU state: all table variables, the FMI mode and clock, the input
  derivatives set for the next step, and the physics' state, JSON-serializable (ndarrays as tagged lists) so that
  fmi2SerializeFMUstate works. The physics' state must include whatever can
  change a result bit (the exponential integrator's cache of exponentials has
  none: a cached exponential gives exactly the result of a recomputed one; the
  reduced linkage's exponential reuse across steps, exponential_reuse_tolerance,
  does change results, so ElasticLinkage's state carries its kept key). A state is checked whole
  (`check_model_state` for the physics) before any of it is applied;
- input derivatives (fmi2SetRealInputDerivatives, order 1) of the inputs that
  declare `derivative_max`, for the next doStep only;
- warnings: after a step, each cause that `step_warnings` names (a state where
  the model's assumptions stop holding, e.g. a strain beyond the range its
  laws were fitted on) is logged once per instance (until fmi2Reset) with
  status fmi2Warning. The step itself returns fmi2OK: its result is still the
  model's, and a master that stops at any status but fmi2OK (harness.master by
  default) should not stop because the model is used outside its data;
- time: t_k is always the communicationPoint argument; the FMU never sums
  step sizes.
"""
from __future__ import annotations

import copy
import keyword
import math
import operator
import sys
from typing import Any, ClassVar

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Slave, Integer, Real
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

from .variables import ModelTable, Variable

__all__ = ["SlaveError", "StepDiscarded", "TableSlave", "encode_state", "decode_state"]

STATE_FORMAT = 2  # 2: input_derivatives and the linkage's input history
_MODES = ("instantiated", "initialization", "step", "terminated")

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "continuous": Fmi2Variability.continuous,
                "discrete": Fmi2Variability.discrete}
_INITIAL = {"exact": Fmi2Initial.exact, "calculated": Fmi2Initial.calculated, "": None}
_PYTHONFMU_TYPE = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_PYTHON_TYPE = {"Real": float, "Integer": int, "Boolean": bool}
_PLACEHOLDER = {"Real": 0.0, "Integer": 0, "Boolean": False}


class SlaveError(Exception):
    """A refused FMI call; the message names the variable, the expected range and the value."""


class StepDiscarded(SlaveError):
    """A step the numerics could not take (iteration not converged, non-finite state) although the
    inputs are valid: the step is rolled back and reported as fmi2Discard, so that a master may
    retry it with a smaller communication step (FMI 2.0, 4.2.2)."""


def encode_state(obj: Any) -> Any:
    """Deep copy of obj made of JSON types: ndarrays become {"__ndarray__": list, dtype, shape}."""
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {str(k): encode_state(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [encode_state(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"cannot put a {type(obj).__name__} into an FMU state")


def decode_state(obj: Any) -> Any:
    """Inverse of encode_state."""
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            return np.array(obj["__ndarray__"], dtype=np.dtype(obj["dtype"])).reshape(obj["shape"])
        return {k: decode_state(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode_state(v) for v in obj]
    return obj


def _finite_number(value, what: str) -> float:
    """value as a float if it is a finite int or float (not a bool); ValueError naming `what` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _finite_array(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    """value as a float ndarray of this shape with finite entries; ValueError naming `what` otherwise."""
    if not isinstance(value, (np.ndarray, list)):
        raise ValueError(f"{what} must be an array of shape {shape}, got {type(value).__name__}")
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be an array of numbers of shape {shape}") from None
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got NaN or infinite entries")
    return a


def _bounds(v: Variable) -> tuple[Variable, float, float]:
    """(v, lo, hi): a float value with lo <= value <= hi is in v's range (v.in_range: finite, within
    min/max); lo, hi are the largest finite floats where v has no min/max, so that NaN and infinities
    fail the comparison. Any other value (not a float, or outside) is left to v.in_range."""
    if v.type != "Real":
        return v, math.inf, -math.inf  # never true: Integer and Boolean values go to v.in_range
    big = sys.float_info.max
    return v, -big if v.min is None else float(v.min), big if v.max is None else float(v.max)


def _values_of(names: tuple[str, ...]):
    """A function slave -> the tuple of these attributes' values (operator.attrgetter: one call)."""
    if len(names) > 1:
        return operator.attrgetter(*names)
    return lambda slave: tuple(getattr(slave, name) for name in names)


def _all_within(bounds: tuple[tuple[Variable, float, float], ...]):
    """A function slave -> True if each variable of `bounds` ((v, lo, hi) of _bounds) holds a float with
    lo <= value <= hi, which passes every check of that value, so that none is needed one by one; False: a
    value of another type or outside (NaN too), each to be checked. One expression written for these
    variables (as collections.namedtuple writes its class): a loop over them costs several times more per
    step. Names that are no plain attribute names, or bounds without an exact repr: always False."""
    if not all(v.name.isidentifier() and not keyword.iskeyword(v.name) and float(repr(lo)) == lo
               and float(repr(hi)) == hi for v, lo, hi in bounds):
        return lambda slave: False
    terms = " and ".join(f"type(s.{v.name}) is float and {lo!r} <= s.{v.name} <= {hi!r}" for v, lo, hi in bounds)
    namespace: dict = {}
    exec(f"def all_within(s):\n    return {terms or 'True'}\n", {"float": float, "type": type, "inf": math.inf},
         namespace)
    return namespace["all_within"]


def _quietly(function):
    """function(*args) with numpy's floating-point warnings silenced (the step's failures are reported
    through the FMU's log, not as RuntimeWarnings on the host's stderr). numpy >= 2: errstate as a
    decorator (a context variable set per call: re-entrant and per thread); older numpy: a new errstate
    context per call."""
    quiet = dict(over="ignore", invalid="ignore", divide="ignore", under="ignore")
    if int(np.__version__.split(".")[0]) >= 2:
        return np.errstate(**quiet)(function)

    def quietly(*args):
        with np.errstate(**quiet):
            return function(*args)
    return quietly


def _check_run_state(state, keys: set[str], n_dof: int, z_what: str, time: float | None) -> tuple[np.ndarray, float]:
    """The part every slave's physics state shares: `state` is a mapping holding `keys`, its z is
    finite of shape (2 n_dof,) (`z_what` names its entries) and its t [s] a finite number equal to
    the FMU clock `time` (None: not checked). Returns (z, t); ValueError naming what is wrong."""
    if not isinstance(state, dict):
        raise ValueError("the physics' state must be a mapping")
    missing = sorted(keys - set(state))
    if missing:
        raise ValueError(f"the physics' state lacks {missing}")
    z = _finite_array(state["z"], (2 * n_dof,), f"z (the {2 * n_dof} {z_what})")
    t = _finite_number(state["t"], "t")
    if time is not None and t != time:
        raise ValueError(f"the physics' time t = {t!r} s is not the FMU's time {time!r} s")
    return z, t


class TableSlave(Fmi2Slave):
    """pythonfmu slave whose variables, checks and state come from `table`."""

    table: ClassVar[ModelTable]
    #: read by the FMU's binary after a discarded step (fmi2GetBooleanStatus(fmi2Terminated)): our
    #: discarded steps leave the instance as it was, and a smaller step may succeed
    terminate_requested: ClassVar[bool] = False
    #: what fmi2SetRealInputDerivatives takes, for its refusal of another variable (a slave taking
    #: higher orders says so)
    input_derivatives_taken: ClassVar[str] = "the first derivative"
    #: outputs the slave class defines as properties (computed when read, e.g. after a step that left them to
    #: be computed), each holding its value in the attribute "_" + name, as set and as the rollback snapshot
    #: takes it (not computed for it: restored as it was)
    computed_outputs: ClassVar[tuple[str, ...]] = ()
    author = "linkdamp contributors"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        import linkdamp

        table = self.table
        self.version = linkdamp.__version__
        self.description = table.description
        t0, t1, dt = table.default_experiment
        self.default_experiment = DefaultExperiment(start_time=t0, stop_time=t1, step_size=dt)
        self._by_vr: dict[int, Variable] = {}
        self._inputs, self._outputs = table.inputs, table.outputs  # the table is fixed: once, not per step
        self._output_names = tuple(v.name for v in self._outputs)
        computed = self.computed_outputs
        for name in computed:
            if name not in self._output_names or not isinstance(getattr(type(self), name, None), property):
                raise TypeError(f"{table.model_name}: computed output {name} is no output with a property")
        # the rollback snapshot of every step (a computed output's value as held)
        self._output_values = _values_of(tuple("_" + n if n in computed else n for n in self._output_names))
        # (variable, lo, hi) of the Real outputs and of the inputs: the per-step range checks (_bounds)
        self._real_outputs = tuple(_bounds(v) for v in self._outputs if v.type == "Real")
        self._real_output_values = _values_of(tuple(v.name for v, _, _ in self._real_outputs))
        self._input_bounds = tuple(_bounds(v) for v in self._inputs)
        # the per-step checks of the outputs and inputs when every value passes (_all_within)
        self._outputs_within, self._inputs_within = _all_within(self._real_outputs), _all_within(self._input_bounds)
        self._get_lists: dict[tuple, tuple] = {}  # _get: (values of the names, an output or None, conversion)
        self._set_inputs: dict[tuple, tuple] = {}  # _set: (names, conversion) of lists of inputs only
        for v in table.variables:
            if v.name not in computed and hasattr(self, v.name):
                raise TypeError(f"{table.model_name}: variable {v.name} shadows an attribute of the slave")
            setattr(self, v.name, v.start if v.start is not None else _PLACEHOLDER[v.type])
            var = _PYTHONFMU_TYPE[v.type](
                v.name, causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                initial=_INITIAL[v.initial], description=v.description,
                getter=self._getter(v.name), setter=self._setter(v))
            self.register_variable(var)
            self._by_vr[var.value_reference] = v
        self._mode = "instantiated"
        self._start_time = float(t0)
        self._time: float | None = None
        self._steps = 0
        self._model = None
        self._model_params: dict | None = None
        self._dirty = True
        self._input_derivatives: dict[str, float] = {}  # for the next doStep only (FMI 2.0)
        self._warned: set[str] = set()  # causes of step_warnings already logged (a log matter, not state)

    # ---- hooks for the model slaves -------------------------------------
    def create_model(self, params: dict[str, Any]):
        """The physics object for these (range-checked) parameters; ValueError if inconsistent."""
        raise NotImplementedError

    def advance(self, t: float, h: float) -> None:
        """Advance the physics from t [s] by h [s] with the current inputs (already checked)."""
        raise NotImplementedError

    def update_outputs(self) -> None:
        """Copy the outputs from the physics object to the slave attributes."""
        raise NotImplementedError

    def model_state(self) -> dict[str, Any]:
        """The physics' complete internal state (ndarrays allowed)."""
        raise NotImplementedError

    def set_model_state(self, state: dict[str, Any]) -> None:
        """Restore what model_state (or check_model_state) returned; must not fail on such a state."""
        raise NotImplementedError

    def rollback_state(self) -> Any:
        """A snapshot of the physics' state before a step, which set_model_state restores if the step
        is refused: a deep copy of model_state() unless the slave knows a cheaper complete one."""
        return copy.deepcopy(self.model_state())

    def check_model_state(self, model, state: Any, time: float | None) -> dict[str, Any]:
        """`state` (decoded from an FMU state) checked against `model`, the physics object it is
        to be applied to, and the FMU clock `time` [s] (None before initialization): the
        normalized state (arrays converted) that set_model_state applies without failing.
        Raises ValueError naming what is wrong. Must not change the slave or `model`."""
        raise NotImplementedError

    def divergence_cause(self) -> str:
        """Why the state can have diverged with the current inputs (appended to the refusal), or ""."""
        return ""

    def step_warnings(self) -> list[tuple[str, str]]:
        """[(cause, message)] of the state after a step where the model's assumptions stop holding;
        each cause is logged once per instance (module docstring)."""
        return []

    def input_derivative(self, name: str) -> float | None:
        """The first derivative of input `name` set by fmi2SetRealInputDerivatives for the coming
        doStep [unit/s], or None (the master set none)."""
        return self._input_derivatives.get(name)

    @staticmethod
    def substep_count(h: float, max_step: float) -> int:
        """ceil(h / max_step), at least 1 (a step within 1e-12 of a whole number of max_step: that number)."""
        return max(1, math.ceil(h / max_step * (1.0 - 1e-12)))

    @staticmethod
    def substeps(t: float, h: float, max_step: float) -> list[tuple[float, float]]:
        """[(t_j, dt)]: substep_count(h, max_step) equal internal steps of [t, t + h], t_j = t + j dt (not summed)."""
        n = TableSlave.substep_count(h, max_step)
        dt = h / n
        return [(t + j * dt, dt) for j in range(n)]

    def integrate(self, integrator, z, t: float, h: float, inputs=None):
        """z advanced over [t, t + h] in the internal steps of `substeps` (internal_step [s]).

        Raises StepDiscarded (fmi2Discard: a smaller step may succeed) naming
        the failed internal step, the integrator's message, iteration_tolerance
        and internal_step.
        """
        for tj, dt in self.substeps(t, h, self.internal_step):
            step = integrator.step(z, tj, dt, inputs)
            if not step.converged:
                raise self.step_failed(tj, step)
            z = step.z
        return z

    def step_failed(self, t: float, step) -> StepDiscarded:
        """The StepDiscarded of `integrate` for the internal step from t [s] that did not converge (step:
        its StepResult)."""
        return StepDiscarded(f"the integrator failed in the internal step from t = {t!r} s: "
                             f"{step.message} (iteration_tolerance = {self.iteration_tolerance!r}, "
                             f"internal_step = {self.internal_step!r} s)")

    @property
    def model(self):
        """The physics object (None before initialization)."""
        return self._model

    # ---- variable access ------------------------------------------------
    def _getter(self, name: str):
        return lambda: getattr(self, name)

    def _setter(self, v: Variable):
        def set_value(value):
            if v.causality == "output":
                raise SlaveError(f"output {v.name} cannot be set")
            if v.causality == "parameter" and self._mode not in ("instantiated", "initialization"):
                raise SlaveError(f"parameter {v.name} is fixed: it can be set only before "
                                 f"fmi2ExitInitializationMode (got {value!r})")
            setattr(self, v.name, _PYTHON_TYPE[v.type](value))
            if v.causality == "parameter":
                self._dirty = True
        return set_value

    def _variables(self, vrs, kind: str) -> list[Variable]:
        found = []
        for vr in vrs:
            v = self._by_vr.get(vr)
            if v is None or v.type != kind:
                raise SlaveError(f"valueReference {vr} is not a {kind} variable of {self.table.model_name}")
            found.append(v)
        return found

    def _get(self, vrs, kind):
        # the names of a valueReference list read before (a master reads the same lists every step)
        key = (kind, *vrs)
        found = self._get_lists.get(key)
        if found is None:
            variables = self._variables(vrs, kind)  # refuses an unknown reference: nothing kept
            outputs = [v for v in variables if v.causality == "output"]
            found = (_values_of(tuple(v.name for v in variables)), outputs[0] if outputs else None,
                     _PYTHON_TYPE[kind])
            if len(self._get_lists) < 64:
                self._get_lists[key] = found
        values, output, convert = found
        if output is not None and self._mode != "step":
            if self._mode == "instantiated":
                raise SlaveError(f"output {output.name} is calculated from the parameters at "
                                 f"initialization: it can be read from fmi2EnterInitializationMode on "
                                 f"(mode {self._mode})")
            if self._mode == "initialization" and self._dirty:
                self._prepare()  # initial unknowns are computed from the parameters set so far
        return list(map(convert, values(self)))

    def _set(self, vrs, values, kind):
        """All values or none: every one is checked (reference, causality, mode, type) before
        any is written."""
        key = (kind, *vrs)
        inputs = self._set_inputs.get(key)
        if inputs is not None and len(values) == len(inputs[0]):
            # a list of inputs set before (a master sets the same list every step): only the
            # values' conversion can fail, and then the general checks below name the value
            try:
                converted = list(map(inputs[1], values))
            except (TypeError, ValueError, OverflowError):
                pass
            else:
                vars(self).update(zip(inputs[0], converted))   # plain instance attributes
                return
        variables = self._variables(vrs, kind)
        if inputs is None and len(self._set_inputs) < 64 and all(v.causality == "input" for v in variables):
            self._set_inputs[key] = (tuple(v.name for v in variables), _PYTHON_TYPE[kind])
        if len(values) != len(variables):
            raise SlaveError(f"{len(variables)} valueReferences but {len(values)} values")
        convert = _PYTHON_TYPE[kind]
        checked = []
        for v, value in zip(variables, values):
            if v.causality == "output":
                raise SlaveError(f"output {v.name} cannot be set (nothing of this call was set)")
            if v.causality == "parameter" and self._mode not in ("instantiated", "initialization"):
                raise SlaveError(f"parameter {v.name} is fixed: it can be set only before "
                                 f"fmi2ExitInitializationMode (got {value!r}; nothing of this call was set)")
            try:
                checked.append((v, convert(value)))
            except (TypeError, ValueError, OverflowError):
                raise SlaveError(f"{v.causality} {v.name} must be {v.range_text()}, got {value!r} "
                                 f"(nothing of this call was set)") from None
        for v, value in checked:
            setattr(self, v.name, value)
            if v.causality == "parameter":
                self._dirty = True

    def accept_input_derivatives(self, vrs, orders, values):
        """fmi2SetRealInputDerivatives for a slave whose table declares derivative_max on some
        input (its set_real_input_derivatives calls this; the FMU's binary refuses the call for a
        slave without that method): the first derivative, for the next doStep only (cleared when
        a doStep is taken; a refused or discarded doStep leaves it set, as the step never
        happened). All or nothing."""
        if self._mode not in ("initialization", "step"):
            raise SlaveError(f"fmi2SetRealInputDerivatives in {self._mode} mode: allowed in "
                             f"initialization mode and between steps")
        if not (len(vrs) == len(orders) == len(values)):
            raise SlaveError(f"{len(vrs)} valueReferences, {len(orders)} orders, {len(values)} values")
        accepted = [v.name for v in self.table.inputs if v.derivative_max is not None]
        checked = {}
        for vr, order, value in zip(vrs, orders, values):
            v = self._by_vr.get(vr)
            if v is None or v.causality != "input" or v.derivative_max is None:
                name = f"{v.causality} {v.name}" if v is not None else "no variable"
                raise SlaveError(f"valueReference {vr} ({name}) takes no input derivative: "
                                 f"{self.table.model_name} accepts {self.input_derivatives_taken} of "
                                 f"{', '.join(accepted) or 'no input'} only")
            if isinstance(order, bool) or order != 1:
                raise SlaveError(f"input {v.name}: derivative order must be 1 (first derivative only), "
                                 f"got {order!r}")
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or abs(value) > v.derivative_max):
                raise SlaveError(v.derivative_refusal(value))
            checked[v.name] = float(value)
        self._input_derivatives.update(checked)

    def fmi_plain_names(self, call: str, vrs) -> tuple[str, ...] | None:
        """For the FMU's binary (build/export/pyfmi2_bridge.c): the attribute names that `call` of these
        valueReferences writes or reads without any check, which the binary may then set or read itself
        (as floats), or None (it calls `call`). "set_real": a list of Real inputs only (set_real converts
        each value with float and writes it, whatever the mode); "get_real": a list of Real variables, read
        so only in step mode (get_real returns float of each; the binary checks _mode == "step")."""
        if getattr(type(self), call, None) is not getattr(TableSlave, call, None):
            return None   # a subclass's own set_real or get_real: always called
        try:
            variables = self._variables(vrs, "Real")
        except SlaveError:
            return None
        if call == "set_real" and all(v.causality == "input" for v in variables):
            return tuple(v.name for v in variables)
        if call == "get_real":
            return tuple(v.name for v in variables)
        return None

    def get_real(self, vrs):
        return self._get(vrs, "Real")

    def get_integer(self, vrs):
        return self._get(vrs, "Integer")

    def get_boolean(self, vrs):
        return self._get(vrs, "Boolean")

    def get_string(self, vrs):
        raise SlaveError(f"{self.table.model_name} has no String variables")

    def set_real(self, vrs, values):
        self._set(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        raise SlaveError(f"{self.table.model_name} has no String variables")

    # ---- FMI call sequence ----------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self._mode != "instantiated":
            raise SlaveError(f"fmi2SetupExperiment must precede initialization (mode {self._mode})")
        if not math.isfinite(start_time):
            raise SlaveError(f"startTime must be finite [s], got {start_time!r}")
        if stop_time is not None and not stop_time >= start_time:
            raise SlaveError(f"stopTime must be >= startTime = {start_time!r} [s], got {stop_time!r}")
        self._start_time = float(start_time)

    def enter_initialization_mode(self):
        if self._mode != "instantiated":
            raise SlaveError(f"fmi2EnterInitializationMode after {self._mode} mode; call fmi2Reset first")
        self._mode = "initialization"

    def exit_initialization_mode(self):
        if self._mode != "initialization":
            raise SlaveError(f"fmi2ExitInitializationMode outside initialization mode (mode {self._mode})")
        self._prepare()
        self._mode = "step"
        self._time = self._start_time
        self._steps = 0

    def terminate(self):
        self._mode = "terminated"

    def _parameters(self) -> dict[str, Any]:
        return {v.name: getattr(self, v.name) for v in self.table.parameters}

    def _prepare(self):
        """Check the parameters, (re)build the physics and compute the initial outputs."""
        params = self._parameters()
        for v in self.table.parameters:
            if not v.in_range(params[v.name]):
                raise SlaveError(v.refusal(params[v.name]))
        for v in self.table.inputs:  # knowns of the initialization too
            if not v.in_range(getattr(self, v.name)):
                raise SlaveError(f"{v.refusal(getattr(self, v.name))} at initialization")
        try:
            model = self.create_model(params)
        except ValueError as e:
            raise SlaveError(f"parameters refused: {e}") from e
        except Exception as e:
            raise SlaveError(f"initialization failed: {type(e).__name__}: {e}") from e
        self._model, self._model_params = model, params
        self.update_outputs()
        self._check_outputs(f"initialization at t = {self._start_time!r} s")
        self._dirty = False

    def _check_outputs(self, when: str | float):
        """Refuse a non-finite output, or one outside its declared min/max (the model's validity range);
        when: the text naming the moment, or the time t [s] (the text "t = <t> s", formatted only then)."""
        if self._outputs_within(self):
            return
        for (v, lo, hi), value in zip(self._real_outputs, self._real_output_values(self)):
            if not (type(value) is float and lo <= value <= hi) and not v.in_range(value):
                cause = self.divergence_cause() if self._model is not None else ""
                when = when if isinstance(when, str) else f"t = {when!r} s"
                raise SlaveError(f"the state diverged or left the range where the model holds: "
                                 f"{v.refusal(value)} at {when}" + (f"; {cause}" if cause else ""))

    def _inputs_text(self) -> str:
        return ", ".join(f"{v.name} = {getattr(self, v.name)!r}" + (f" [{v.unit}]" if v.unit else "")
                         for v in self.table.inputs)

    @_quietly
    def _advance_quietly(self, t: float, h: float) -> None:
        """advance and update_outputs, numpy's floating-point warnings silenced (overflow etc. inside
        a diverging step: do_step reports it through the log, not as RuntimeWarnings on stderr)."""
        self.advance(t, h)
        self.update_outputs()

    def do_step(self, current_time, step_size):
        if self._mode != "step":
            raise SlaveError(f"fmi2DoStep in {self._mode} mode: call fmi2ExitInitializationMode first")
        if not (math.isfinite(step_size) and step_size > 0):
            raise SlaveError(f"communicationStepSize must be > 0 and finite [s], got {step_size!r}")
        if not math.isfinite(current_time):
            raise SlaveError(f"currentCommunicationPoint must be finite [s], got {current_time!r}")
        if current_time != self._time and not math.isclose(current_time, self._time, rel_tol=1e-9,
                                                           abs_tol=1e-9 * step_size):
            raise SlaveError(f"currentCommunicationPoint must be the end of the previous step, "
                             f"{self._time!r} [s], got {current_time!r}")
        for v, lo, hi in () if self._inputs_within(self) else self._input_bounds:
            value = getattr(self, v.name)
            if not (type(value) is float and lo <= value <= hi) and not v.in_range(value):
                raise SlaveError(f"{v.refusal(value)} at t = {current_time!r} s")
        before = (self.rollback_state(), self._output_values(self))
        try:
            self._advance_quietly(current_time, step_size)
            self._check_outputs(current_time + step_size)
        except Exception as e:
            self.set_model_state(before[0])  # rollback: a refused step changes nothing
            for name, value in zip(self._output_names, before[1]):
                setattr(self, name, value)
            what = str(e) if isinstance(e, SlaveError) else (
                f"step from t = {current_time!r} s by {step_size!r} s failed: {type(e).__name__}: {e}")
            inputs = f" (inputs held over the step: {self._inputs_text()})" if self.table.inputs else ""
            if isinstance(e, StepDiscarded):
                # the instance is intact: fmi2Discard, and the master may retry with a smaller step
                self.log(f"fmi2DoStep discarded: {what}{inputs}. The FMU is unchanged at t = "
                         f"{current_time!r} s (fmi2LastSuccessfulTime); retry from there with a smaller "
                         f"communication step (the internal steps are min(h, internal_step) long) or a "
                         f"larger iteration_tolerance", status=Fmi2Status.discard)
                return False
            raise SlaveError(what + inputs) from e
        self._time = current_time + step_size
        self._steps += 1
        self._input_derivatives.clear()  # they applied to this step only
        self.log_step_warnings()
        return True

    def log_step_warnings(self) -> None:
        """Log each cause of step_warnings not logged before (fmi2Warning, once per instance), at the
        step's end time: do_step's last part, for a slave's own path of a step taken."""
        for cause, text in self.step_warnings():
            if cause not in self._warned:
                self._warned.add(cause)
                self.log(f"{text} at t = {self._time!r} s (warned once)", status=Fmi2Status.warning)

    # ---- FMU state --------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "format": STATE_FORMAT,
            "model": self.table.model_name,
            "mode": self._mode,
            "start_time": self._start_time,
            "time": self._time,
            "steps": self._steps,
            "dirty": self._dirty,
            "values": {v.name: getattr(self, v.name) for v in self.table.variables},
            "input_derivatives": dict(self._input_derivatives),
            "model_state": encode_state(self.model_state()) if self._model is not None else None,
        }

    def _set_fmu_state(self, state: dict[str, Any]):
        """Apply an FMU state whole or not at all: everything is checked first (format, mode,
        clock, every value against its type and, once initialized, its range, the physics'
        state against the model it is applied to); a refused state leaves the instance as it was."""
        name = self.table.model_name
        try:
            checked = self._checked_fmu_state(state)
        except (SlaveError, ValueError, TypeError, KeyError) as e:
            raise SlaveError(f"fmi2SetFMUstate refused, the instance is unchanged: not a valid FMU state "
                             f"of {name} (format {STATE_FORMAT}): {e}") from None
        values, model, params, model_state = checked
        # commit: nothing below can fail for a checked state
        for v in self.table.variables:
            setattr(self, v.name, values[v.name])
        self._model, self._model_params = model, params
        if model is not None:
            self.set_model_state(model_state)
        self._mode = state["mode"]
        self._start_time = float(state["start_time"])
        self._time = None if state["time"] is None else float(state["time"])
        self._steps = state["steps"]
        self._dirty = state["dirty"]
        self._input_derivatives = dict(state["input_derivatives"])

    def _checked_fmu_state(self, state):
        """(values, model, params, model_state) of a state, checked; raises naming the first problem."""
        if not (isinstance(state, dict) and state.get("model") == self.table.model_name
                and state.get("format") == STATE_FORMAT):
            raise SlaveError("wrong model or format")
        missing = sorted({"mode", "start_time", "time", "steps", "dirty", "values", "input_derivatives",
                          "model_state"} - set(state))
        if missing:
            raise SlaveError(f"missing entries {missing}")
        mode = state["mode"]
        if mode not in _MODES:
            raise SlaveError(f"mode must be one of {list(_MODES)}, got {mode!r}")
        _finite_number(state["start_time"], "start_time")
        time = state["time"]
        if time is not None:
            _finite_number(time, "time")
        if mode == "step" and time is None:
            raise SlaveError("time must be a finite number in step mode, got None")
        steps = state["steps"]
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise SlaveError(f"steps must be an integer >= 0, got {steps!r}")
        if not isinstance(state["dirty"], bool):
            raise SlaveError(f"dirty must be a Boolean, got {state['dirty']!r}")
        raw = state["values"]
        if not isinstance(raw, dict) or set(raw) != {v.name for v in self.table.variables}:
            raise SlaveError("values must hold exactly the variables of the model")
        initialized = state["model_state"] is not None
        values = {}
        for v in self.table.variables:
            value = raw[v.name]
            if v.type == "Boolean":
                ok = isinstance(value, bool)
            elif v.type == "Integer":
                ok = isinstance(value, int) and not isinstance(value, bool)
            else:
                ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            # inputs and parameters may hold any value of their type until they are checked (at
            # doStep, at fmi2ExitInitializationMode); once initialized, parameters and outputs were
            if ok and initialized and not state["dirty"] and v.causality != "input":
                ok = v.in_range(value)
            if not ok:
                raise SlaveError(f"value of {v.causality} {v.name} must be {v.range_text()}, got {value!r}")
            values[v.name] = _PYTHON_TYPE[v.type](value)
        derivatives = state["input_derivatives"]
        if not isinstance(derivatives, dict):
            raise SlaveError("input_derivatives must be a mapping")
        for key, value in derivatives.items():
            v = next((v for v in self.table.inputs if v.name == key), None)
            if v is None or v.derivative_max is None:
                raise SlaveError(f"input_derivatives: {key!r} takes no input derivative")
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or abs(value) > v.derivative_max):
                raise SlaveError(v.derivative_refusal(value))
        if mode in ("step", "terminated") and not initialized and time is not None:
            raise SlaveError(f"the physics' state is missing in {mode} mode")
        if initialized and state["dirty"]:
            if mode not in ("instantiated", "initialization"):
                raise SlaveError(f"parameters changed after initialization (dirty) in {mode} mode")
            # parameters were set after the physics was built: it is rebuilt from them when needed
            # (an output read, fmi2ExitInitializationMode), as it would have been without the state
            initialized = False
        if not initialized:
            return values, None, None, None
        params = {v.name: values[v.name] for v in self.table.parameters}
        for v in self.table.parameters:
            if not v.in_range(params[v.name]):
                raise SlaveError(f"value of {v.refusal(params[v.name])}")
        if self._model is not None and params == self._model_params:
            model = self._model
        else:
            try:
                model = self.create_model(params)
            except ValueError as e:
                raise SlaveError(f"parameters refused: {e}") from None
        model_state = self.check_model_state(model, decode_state(state["model_state"]),
                                             None if time is None else float(time))
        return values, model, params, model_state

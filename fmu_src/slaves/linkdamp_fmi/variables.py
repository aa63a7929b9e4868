"""The declarative variable table of an FMU: one row per FMI variable.

The slave (base.py) registers its pythonfmu variables from it, the build
(build/mdpatch.py) writes units, types, ranges and the model structure of
modelDescription.xml from it, the documentation's interface table is printed
from it, and the tests read it. Pure data: no pythonfmu import.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

__all__ = ["Variable", "ModelTable", "UNITS", "QUANTITY_OF_UNIT", "real", "integer", "boolean"]

# unit name -> (SI base-unit exponents, display units {name: factor})
UNITS: dict[str, tuple[dict[str, int], dict[str, float]]] = {
    "1": ({}, {}),
    "s": ({"s": 1}, {"ms": 1e3}),
    "m": ({"m": 1}, {"mm": 1e3}),
    "rad": ({"rad": 1}, {"deg": 180.0 / math.pi}),
    "rad/s": ({"rad": 1, "s": -1}, {"rpm": 30.0 / math.pi}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {}),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, {}),
    "A": ({"A": 1}, {}),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, {}),
    "H": ({"kg": 1, "m": 2, "s": -2, "A": -2}, {"mH": 1e3}),
    "N.m/A": ({"kg": 1, "m": 2, "s": -2, "A": -1}, {}),
    "kg": ({"kg": 1}, {}),
    "kg.m2": ({"kg": 1, "m": 2}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, {"GPa": 1e-9}),
    "kg/m3": ({"kg": 1, "m": -3}, {}),
    "Hz": ({"s": -1}, {"kHz": 1e-3}),
}

# default declaredType (quantity) of a Real variable with this unit
QUANTITY_OF_UNIT: dict[str, str] = {
    "1": "Dimensionless",
    "s": "Time",
    "m": "Length",
    "rad": "Angle",
    "rad/s": "AngularVelocity",
    "N": "Force",
    "N.m": "Torque",
    "V": "Voltage",
    "A": "Current",
    "Ohm": "Resistance",
    "H": "Inductance",
    "N.m/A": "TorqueConstant",
    "kg": "Mass",
    "kg.m2": "MomentOfInertia",
    "N.m.s/rad": "RotationalDampingCoefficient",
    "Pa": "Pressure",
    "kg/m3": "Density",
    "Hz": "Frequency",
}

CAUSALITIES = ("parameter", "input", "output")
TYPES = ("Real", "Integer", "Boolean")


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable.

    name : str  FMI name, also the slave attribute
    causality : str  "parameter", "input" or "output"
    type : str  "Real", "Integer" or "Boolean"
    start : float | int | bool | None  Start value (parameters, inputs); None for outputs
    unit : str | None  Unit (Real only), a key of UNITS
    description : str  One line; the unit is declared separately
    min, max : float | int | None  Inclusive range, checked by the slave
    quantity : str | None  declaredType; default QUANTITY_OF_UNIT[unit]
    depends : tuple[str, ...]  Outputs: inputs with direct feedthrough (empty: none)
    initial_depends : tuple[str, ...] | None  Outputs: the knowns (parameters, inputs)
        their initial value depends on; None: all of them
    derivative_max : float | None  Real inputs: the slave accepts the input's first time
        derivative (fmi2SetRealInputDerivatives, order 1) with |value| <= derivative_max
        [unit/s]; None: no derivatives (canInterpolateInputs follows from it)
    """

    name: str
    causality: str
    type: str = "Real"
    start: float | int | bool | None = None
    unit: str | None = None
    description: str = ""
    min: float | int | None = None
    max: float | int | None = None
    quantity: str | None = None
    depends: tuple[str, ...] = ()
    initial_depends: tuple[str, ...] | None = None
    derivative_max: float | None = None

    def __post_init__(self):
        if self.causality not in CAUSALITIES:
            raise ValueError(f"{self.name}: causality must be one of {CAUSALITIES}, got {self.causality!r}")
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type must be one of {TYPES}, got {self.type!r}")
        if self.type == "Real" and self.unit not in UNITS:
            raise ValueError(f"{self.name}: unit must be one of {sorted(UNITS)}, got {self.unit!r}")
        if self.type != "Real" and self.unit is not None:
            raise ValueError(f"{self.name}: only Real variables have a unit")
        if not self.description:
            raise ValueError(f"{self.name}: a description is required")
        if self.causality == "output":
            if self.start is not None:
                raise ValueError(f"{self.name}: outputs are calculated and have no start value")
        else:
            if self.start is None:
                raise ValueError(f"{self.name}: parameters and inputs need a start value")
            if not self.in_range(self.start):
                raise ValueError(f"{self.name}: start {self.start!r} outside {self.range_text()}")
        if self.causality != "output" and (self.depends or self.initial_depends is not None):
            raise ValueError(f"{self.name}: dependencies are declared on outputs only")
        if self.derivative_max is not None and not (
                self.causality == "input" and self.type == "Real" and self.derivative_max > 0):
            raise ValueError(f"{self.name}: derivative_max > 0 is declared on Real inputs only")

    @property
    def variability(self) -> str:
        """FMI variability: fixed parameters, continuous Real and discrete Integer/Boolean signals."""
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    @property
    def initial(self) -> str:
        """FMI initial: exact for parameters, calculated for outputs; none for inputs."""
        return {"parameter": "exact", "output": "calculated"}.get(self.causality, "")

    @property
    def declared_type(self) -> str | None:
        if self.type != "Real":
            return None
        return self.quantity or QUANTITY_OF_UNIT[self.unit]

    def in_range(self, value) -> bool:
        """True if value is a finite number of the right type within [min, max]."""
        if self.type == "Boolean":
            return isinstance(value, (bool, int))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.type == "Integer" and int(value) != value:
            return False
        if not math.isfinite(value):
            return False
        if self.min is not None and value < self.min:
            return False
        if self.max is not None and value > self.max:
            return False
        return True

    def range_text(self) -> str:
        """The expected range as text, e.g. "in [1e-06, 1000.0] [Ohm]" or "finite [V]" (NaN is never in range)."""
        unit = f" [{self.unit}]" if self.unit else ""
        if self.type == "Boolean":
            return "a Boolean"
        kind = "an integer " if self.type == "Integer" else ""
        if self.min is not None and self.max is not None:
            return f"{kind}in [{self.min!r}, {self.max!r}]{unit}"
        if self.min is not None:
            return f"{kind}>= {self.min!r}{unit}"
        if self.max is not None:
            return f"{kind}<= {self.max!r}{unit}"
        return f"{kind or 'finite'}{unit}".strip()

    def derivative_unit(self) -> str:
        """Unit of the first time derivative, e.g. "rad/s2" for "rad/s", "V/s" for "V" (text only)."""
        if self.unit in (None, "1"):
            return "1/s"
        return f"{self.unit[:-2]}/s2" if self.unit.endswith("/s") else f"{self.unit}/s"

    def derivative_refusal(self, value) -> str:
        """Message for a refused first derivative: names the input, the range and the value."""
        bound = self.derivative_max
        return (f"first derivative of input {self.name} must be in [{-bound!r}, {bound!r}] "
                f"[{self.derivative_unit()}], got {value!r}")

    def refusal(self, value) -> str:
        """Message for a refused value: names the variable, the expected range and the value."""
        what = {"parameter": "parameter", "input": "input", "output": "output"}[self.causality]
        return f"{what} {self.name} must be {self.range_text()}, got {value!r}"


def real(name, causality, start=None, unit="1", description="", **kw) -> Variable:
    return Variable(name, causality, "Real", start, unit, description, **kw)


def integer(name, causality, start=None, description="", **kw) -> Variable:
    return Variable(name, causality, "Integer", start, None, description, **kw)


def boolean(name, causality, start=None, description="", **kw) -> Variable:
    return Variable(name, causality, "Boolean", start, None, description, **kw)


@dataclass(frozen=True)
class ModelTable:
    """Everything the build, the docs and the tests need to know about one FMU.

    model_name : str  Class name = modelIdentifier = FMU file stem
    description : str  One paragraph
    variables : tuple[Variable, ...]  In value-reference order
    default_experiment : tuple[float, float, float]  (start [s], stop [s], step [s])
    equations : tuple[str, ...]  Plain-text equations for the documentation
    assumptions : tuple[str, ...]  For the documentation
    notes : tuple[str, ...]  Further documentation paragraphs (parameter sources, ...)
    """

    model_name: str
    description: str
    variables: tuple[Variable, ...]
    default_experiment: tuple[float, float, float]
    equations: tuple[str, ...] = ()
    assumptions: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self):
        names = [v.name for v in self.variables]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"{self.model_name}: duplicate variable names {sorted(dup)}")
        inputs = {v.name for v in self.variables if v.causality == "input"}
        knowns = inputs | {v.name for v in self.variables if v.causality == "parameter"}
        for v in self.variables:
            if not set(v.depends) <= inputs:
                raise ValueError(f"{self.model_name}.{v.name}: depends on non-inputs "
                                 f"{sorted(set(v.depends) - inputs)}")
            if v.initial_depends is not None and not set(v.initial_depends) <= knowns:
                raise ValueError(f"{self.model_name}.{v.name}: initial_depends on unknown names "
                                 f"{sorted(set(v.initial_depends) - knowns)}")
        start, stop, step = self.default_experiment
        if not (stop > start and step > 0):
            raise ValueError(f"{self.model_name}: default experiment needs stop > start and step > 0")

    def __getitem__(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def of(self, causality: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality == causality)

    @property
    def can_interpolate_inputs(self) -> bool:
        """True if some input accepts its first derivative (capability flag canInterpolateInputs)."""
        return any(v.derivative_max is not None for v in self.inputs)

    @cached_property  # the table is frozen: built once, not on every call
    def parameters(self) -> tuple[Variable, ...]:
        return self.of("parameter")

    @cached_property  # the table is frozen: built once, not on every call
    def inputs(self) -> tuple[Variable, ...]:
        return self.of("input")

    @cached_property  # the table is frozen: built once, not on every call
    def outputs(self) -> tuple[Variable, ...]:
        return self.of("output")

    def defaults(self) -> dict[str, float | int | bool]:
        """Start values of parameters and inputs."""
        return {v.name: v.start for v in self.variables if v.causality != "output"}

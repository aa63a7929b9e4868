"""Read the LinkageDrive SSP (SSP 1.0, lxml): ``read_system`` (an .ssd or .ssp), ``read_ssv``,
``apply_parameter_set``. Bindings in the SSD name FMU variables; parameter sets name them
``component.variable`` and take precedence (ssp/README.md).
"""
from __future__ import annotations

import dataclasses
import math
import os
import zipfile
from dataclasses import dataclass, field

from lxml import etree

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "ldm": "urn:linkdamp:ssp:master",
}
SSD_NAME = "SystemStructure.ssd"
MASTER_ANNOTATION = "com.linkdamp.master"
OSP_ANNOTATION = "com.opensimulationplatform"
ALGORITHMS = ("Jacobi", "GaussSeidel")
BASE_UNIT_EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
VALUE_TYPES = ("Real", "Integer", "Boolean", "String")


class SspFormatError(ValueError):
    """An SSD or SSV that parses as XML but breaks an SSP (or our) rule."""


@dataclass(frozen=True)
class Parameter:
    """One parameter value: ``value`` is float, int, bool or str per ``type``."""
    name: str
    type: str
    value: float | int | bool | str
    unit: str | None = None


@dataclass(frozen=True)
class Connector:
    name: str
    kind: str  # input, output, parameter, calculatedParameter, inout
    type: str | None  # Real, Integer, Boolean, String or None (from the FMU)
    unit: str | None = None


@dataclass(frozen=True)
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    @property
    def start(self) -> str:
        return f"{self.start_element}.{self.start_connector}"

    @property
    def end(self) -> str:
        return f"{self.end_element}.{self.end_connector}"


@dataclass(frozen=True)
class Component:
    """``source`` relative to the SSD; ``parameters``: FMU variable name → Parameter (a later binding wins)."""
    name: str
    source: str
    connectors: tuple[Connector, ...] = ()
    parameters: dict[str, Parameter] = field(default_factory=dict)

    def connector(self, name: str) -> Connector:
        found = [c for c in self.connectors if c.name == name]
        if not found:
            raise KeyError(f"component {self.name!r} has no connector {name!r}")
        return found[0]


@dataclass(frozen=True)
class MasterSettings:
    """The ``com.linkdamp.master`` annotation: step [s], "Jacobi" or "GaussSeidel", stepping order."""
    step_size: float
    algorithm: str
    order: tuple[str, ...]


@dataclass(frozen=True)
class SystemModel:
    """What a master needs from the SSD; units: name → {base unit: exponent, "factor", "offset"},
    osp_step_size [s]: the OSP annotation's step (libcosim)."""
    name: str
    system_name: str
    components: dict[str, Component]
    connections: tuple[Connection, ...]
    units: dict[str, dict[str, float]]
    start_time: float
    stop_time: float | None
    master: MasterSettings | None
    osp_step_size: float | None = None

    def experiment(self, step_size: float | None = None, stop_time: float | None = None) -> tuple[float, float]:
        """(step [s], stop time [s]): those given, else the master annotation's and DefaultExperiment's."""
        if step_size is None:
            if self.master is None:
                raise ValueError("step_size: the SSD has no com.linkdamp.master annotation; pass the step [s]")
            step_size = self.master.step_size
        if stop_time is None and self.stop_time is None:
            raise ValueError("stop_time: the SSD's DefaultExperiment has no stopTime; pass stop_time [s]")
        return step_size, self.stop_time if stop_time is None else stop_time

    def parameter_values(self) -> dict[str, float | int | bool | str]:
        """All bound values by hierarchical name ``component.variable``."""
        return {f"{c.name}.{p.name}": p.value for c in self.components.values() for p in c.parameters.values()}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _parse_value(type_: str, text: str | None, where: str):
    if text is None:
        raise SspFormatError(f"{where}: {type_} without a value attribute")
    try:
        if type_ == "Boolean":
            return {"true": True, "1": True, "false": False, "0": False}[text.strip()]
        return {"Real": float, "Integer": int}.get(type_, str)(text)
    except (ValueError, KeyError):
        raise SspFormatError(f"{where}: {type_} value must be an xs:{type_.lower()}, got {text!r}") from None


def _parameter_set(element: etree._Element) -> dict[str, Parameter]:
    """Parameters of one ssv:ParameterSet element, in document order."""
    result: dict[str, Parameter] = {}
    set_name = element.get("name")
    for p in element.findall("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        typed = [c for c in p if isinstance(c.tag, str) and etree.QName(c).localname in VALUE_TYPES]
        if not typed:
            raise SspFormatError(f"parameter set {set_name!r}: parameter {name!r} needs one of {VALUE_TYPES}")
        t = etree.QName(typed[0]).localname
        value = _parse_value(t, typed[0].get("value"), f"parameter set {set_name!r}, {name!r}")
        result[name] = Parameter(name, t, value, typed[0].get("unit"))
    return result


def _units(parent: etree._Element | None, path: str) -> dict[str, dict[str, float]]:
    units = {}
    for u in parent.findall(path, NS) if parent is not None else ():
        base = u.find("ssc:BaseUnit", NS)
        units[u.get("name")] = {**{k: int(base.get(k, 0)) for k in BASE_UNIT_EXPONENTS},
                                "factor": float(base.get("factor", 1.0)), "offset": float(base.get("offset", 0.0))}
    return units


def _load_root(path: str | os.PathLike, member: str | None = None) -> etree._Element:
    """The root element of a file, of a zip's member (default the SSD), or of the file member beside path."""
    path = os.fspath(path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            return etree.fromstring(zf.read(member or SSD_NAME))
    return etree.parse(os.path.join(os.path.dirname(path), member) if member else path).getroot()


def _master_settings(annotations: list[etree._Element]) -> tuple[MasterSettings | None, float | None]:
    master = osp = None
    for a in annotations:
        if a.get("type") == MASTER_ANNOTATION:
            m = a.find("ldm:Master", NS)
            if m is None:
                raise SspFormatError(f"annotation {MASTER_ANNOTATION}: needs an ldm:Master element")
            algorithm = m.get("algorithm")
            if algorithm not in ALGORITHMS:
                raise SspFormatError(
                    f"annotation {MASTER_ANNOTATION}: algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
            step = _parse_value("Real", m.get("stepSize"), f"annotation {MASTER_ANNOTATION}, stepSize")
            if not step > 0 or not math.isfinite(step):
                raise SspFormatError(f"annotation {MASTER_ANNOTATION}: stepSize must be > 0 [s], got {step}")
            master = MasterSettings(step, algorithm, tuple((m.get("order") or "").split()))
        elif a.get("type") == OSP_ANNOTATION:
            f = a.find("osp:Algorithm/osp:FixedStepAlgorithm", NS)
            if f is not None:
                osp = _parse_value("Real", f.get("baseStepSize"), f"annotation {OSP_ANNOTATION}, baseStepSize")
    return master, osp


def read_system(path: str | os.PathLike) -> SystemModel:
    """The SystemModel of a ``SystemStructure.ssd`` or of a ``.ssp`` (parsing only: validation is
    :mod:`.validate`); a binding's ``source`` is read from the .ssp or next to the .ssd."""
    root = _load_root(path)
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SspFormatError(f"{os.fspath(path)}: root must be ssd:SystemStructureDescription, got {root.tag}")
    system = root.find("ssd:System", NS)
    if system is None:
        raise SspFormatError(f"{os.fspath(path)}: no ssd:System")
    if system.find("ssd:Elements/ssd:System", NS) is not None:
        raise SspFormatError("nested systems are not supported by our masters")

    components = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        connectors = []
        for k in c.findall("ssd:Connectors/ssd:Connector", NS):
            typed = [e for e in k if isinstance(e.tag, str) and e.tag.startswith(f"{{{NS['ssc']}}}")
                     and etree.QName(e).localname in VALUE_TYPES + ("Enumeration", "Binary")]
            t = etree.QName(typed[0]).localname if typed else None
            connectors.append(Connector(k.get("name"), k.get("kind"), t,
                                        typed[0].get("unit") if typed else None))
        parameters: dict[str, Parameter] = {}
        for b in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            prefix = b.get("prefix") or ""
            if b.get("source") is not None:
                sets = [_load_root(path, b.get("source"))]
            else:
                sets = b.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
            for s in sets:
                for name, p in _parameter_set(s).items():
                    if prefix and not name.startswith(prefix):
                        continue  # SSP: names outside the prefix do not apply
                    local = name[len(prefix):]
                    parameters[local] = dataclasses.replace(p, name=local)
        components[c.get("name")] = Component(c.get("name"), c.get("source"), tuple(connectors), parameters)

    connections = []
    for k in system.findall("ssd:Connections/ssd:Connection", NS):
        if k.get("startElement") is None or k.get("endElement") is None:
            raise SspFormatError(
                f"connection {k.get('startConnector')} → {k.get('endConnector')}: "
                "connections to system connectors are not supported (libcosim rejects them)")
        connections.append(Connection(k.get("startElement"), k.get("startConnector"),
                                      k.get("endElement"), k.get("endConnector")))

    experiment = root.find("ssd:DefaultExperiment", NS)
    annotations = []
    start, stop = 0.0, None
    if experiment is not None:
        start = float(experiment.get("startTime", 0.0))
        stop = float(experiment.get("stopTime")) if experiment.get("stopTime") is not None else None
        annotations += experiment.findall("ssd:Annotations/ssc:Annotation", NS)
    annotations += root.findall("ssd:Annotations/ssc:Annotation", NS)
    master, osp = _master_settings(annotations)

    return SystemModel(root.get("name"), system.get("name"), components, tuple(connections),
                       _units(root, "ssd:Units/ssc:Unit"), start, stop, master, osp)


def read_ssv(path: str | os.PathLike, member: str | None = None) -> dict[str, Parameter]:
    """Parameters (name → Parameter, in document order) of an ``.ssv`` file or of a .ssp's ``member``."""
    root = _load_root(path, member)
    if root.tag != _q("ssv", "ParameterSet"):
        raise SspFormatError(f"{os.fspath(path)}: root must be ssv:ParameterSet, got {root.tag}")
    return _parameter_set(root)


def read_ssv_units(path: str | os.PathLike, member: str | None = None) -> dict[str, dict[str, float]]:
    """Unit definitions of an ``.ssv`` (name → base-unit exponents)."""
    return _units(_load_root(path, member), "ssv:Units/ssc:Unit")


def split_name(qualified: str) -> tuple[str, str]:
    """"linkage.rocker_height" → ("linkage", "rocker_height") (first dot)."""
    component, dot, variable = qualified.partition(".")
    if not dot or not component or not variable:
        raise SspFormatError(
            f"parameter name must be 'component.variable' (e.g. 'linkage.rocker_height'), got {qualified!r}")
    return component, variable


def apply_parameter_set(system: SystemModel, parameter_set: dict[str, Parameter]) -> SystemModel:
    """A copy of ``system`` with ``parameter_set`` (``component.variable`` names) laid over the
    components' bindings; SspFormatError for a component not in the system."""
    updates: dict[str, dict[str, Parameter]] = {}
    for qualified, p in parameter_set.items():
        component, variable = split_name(qualified)
        if component not in system.components:
            raise SspFormatError(
                f"parameter {qualified!r}: component must be one of {sorted(system.components)}, got {component!r}")
        updates.setdefault(component, {})[variable] = dataclasses.replace(p, name=variable)
    return dataclasses.replace(system, components={
        name: dataclasses.replace(c, parameters={**c.parameters, **updates.get(name, {})})
        for name, c in system.components.items()})


"""Validation of the SSP sources and of a packed .ssp, each check a list of problems: the SSP 1.0
schemas fmpy ships, our rules (units, names, the master annotation, the prefixes libcosim reads
literally) and the interface against the FMUs' modelDescriptions.
"""
from __future__ import annotations

import io
import math
import os
import zipfile
from pathlib import Path

from lxml import etree

from .read import (BASE_UNIT_EXPONENTS, MASTER_ANNOTATION, NS, SSD_NAME, SspFormatError, SystemModel,
                   _load_root, _parameter_set, _q, _units, apply_parameter_set, read_ssv, read_system, split_name)


def schema_dir() -> str:
    """Folder of the SSP 1.0 XSDs that fmpy ships (fmpy/ssp/schema)."""
    import fmpy.ssp

    return os.path.join(os.path.dirname(fmpy.ssp.__file__), "schema")


_SCHEMAS: dict[str, etree.XMLSchema] = {}
_SCHEMA_FILES = {"ssd": "SystemStructureDescription.xsd", "ssv": "SystemStructureParameterValues.xsd"}


def schema_problems(root: etree._Element, kind: str, where: str = "") -> list[str]:
    """Problems of an SSD or SSV element (kind "ssd" / "ssv") against the SSP 1.0 schemas, with an
    SSD's inline parameter sets (which its schema skips)."""
    if kind not in _SCHEMA_FILES:
        raise ValueError(f"kind must be one of {sorted(_SCHEMA_FILES)}, got {kind!r}")
    if kind not in _SCHEMAS:
        _SCHEMAS[kind] = etree.XMLSchema(file=os.path.join(schema_dir(), _SCHEMA_FILES[kind]))
    schema = _SCHEMAS[kind]
    problems = [] if schema.validate(etree.ElementTree(root)) else [
        f"{where}line {e.line}: {e.message}" for e in schema.error_log]
    if kind == "ssd":
        for ps in root.iter(_q("ssv", "ParameterSet")):
            copy = etree.fromstring(etree.tostring(ps))
            problems += schema_problems(copy, "ssv", f"{where}inline parameter set {ps.get('name')!r} "
                                                     f"(SSD line {ps.sourceline}): ")
    return problems


def prefix_problems(root: etree._Element, where: str = "") -> list[str]:
    """The SSP namespaces must use the prefixes ssd, ssc, ssv, osp (libcosim reads them literally)."""
    expected = {uri: prefix for prefix, uri in NS.items()}
    return [f"{where}line {e.sourceline}: {etree.QName(e).localname} must use the prefix "
            f"{expected[etree.QName(e).namespace]!r} (libcosim reads prefixes literally), got {e.prefix!r}"
            for e in root.iter() if isinstance(e.tag, str) and etree.QName(e).namespace in expected
            and e.prefix != expected[etree.QName(e).namespace]]


def _unit_problems(used: list[tuple[str, str | None]], defined, where: str) -> list[str]:
    return [f"{where}{what}: unit {unit!r} is not defined in the file's Units"
            for what, unit in used if unit is not None and unit not in defined]


def source_problems(ssd_path, ssv_paths=()) -> list[str]:
    """Schema, prefix, unit and naming problems of the SSD and SSV sources (units defined, set names
    unique, SSV names of the system, the master annotation and its order, the OSP step equal)."""
    ssd_root = _load_root(ssd_path)
    problems = schema_problems(ssd_root, "ssd", "SSD ") + prefix_problems(ssd_root, "SSD ")
    if problems:
        return problems
    try:
        system = read_system(ssd_path)
    except SspFormatError as exc:
        return [f"SSD: {exc}"]
    used = [(f"{c.name}.{k.name}", k.unit) for c in system.components.values() for k in c.connectors]
    used += [(f"{c.name}.{p.name}", p.unit) for c in system.components.values() for p in c.parameters.values()]
    problems += _unit_problems(used, system.units, "SSD ")
    if system.master is None:
        problems.append(f"SSD: no {MASTER_ANNOTATION} annotation (communication step and algorithm)")
    else:
        if system.master.algorithm == "GaussSeidel" and sorted(system.master.order) != sorted(system.components):
            problems.append(f"SSD: annotation {MASTER_ANNOTATION}: order must list each component once "
                            f"{sorted(system.components)}, got {list(system.master.order)}")
        if system.osp_step_size is not None and not math.isclose(system.osp_step_size, system.master.step_size):
            problems.append(f"SSD: OSP baseStepSize {system.osp_step_size} s differs from the "
                            f"{MASTER_ANNOTATION} stepSize {system.master.step_size} s")
    set_names = [ps.get("name") for ps in ssd_root.iter(_q("ssv", "ParameterSet"))]
    for path in ssv_paths:
        where = f"{os.path.basename(os.fspath(path))}: "
        root = _load_root(path)
        found = schema_problems(root, "ssv", where) + prefix_problems(root, where)
        problems += found
        if found:
            continue
        set_names.append(root.get("name"))
        params = _parameter_set(root)
        problems += _unit_problems([(n, p.unit) for n, p in params.items()], _units(root, "ssv:Units/ssc:Unit"),
                                   where)
        try:
            apply_parameter_set(system, params)
        except SspFormatError as exc:
            problems.append(f"{where}{exc}")
    duplicates = sorted({n for n in set_names if set_names.count(n) > 1})
    if duplicates:
        problems.append(f"parameter set names must be unique, repeated: {duplicates}")
    return problems


def _fmu_unit(model_description, variable):
    """(unit name, {base unit: exponent, "factor", "offset"} or None) of an FMU variable."""
    unit = variable.unit
    if unit is None and variable.declaredType is not None:
        unit = variable.declaredType.unit
    base = None
    for u in model_description.unitDefinitions:
        if u.name == unit and u.baseUnit is not None:
            b = u.baseUnit
            base = {**{k: int(getattr(b, k)) for k in BASE_UNIT_EXPONENTS},
                    "factor": float(b.factor), "offset": float(b.offset)}
    return unit, base


def _type_unit_problems(where, type_, unit, md, v, units) -> list[str]:
    """A connector's or binding's type and unit against the FMU variable v (type None: not declared)."""
    out = [] if type_ is None or type_ == v.type else [f"{where}: type {type_} but the FMU's is {v.type}"]
    if unit is not None:
        fmu_unit, base = _fmu_unit(md, v)
        if unit != fmu_unit and (base is None or units.get(unit) != base):
            out.append(f"{where}: unit {unit!r} but the FMU's is {fmu_unit!r}")
    return out


def interface_problems(system: SystemModel, model_descriptions: dict, parameter_sets=None) -> list[str]:
    """Problems of the SSD and parameter sets ({label: read_ssv}) against the modelDescriptions
    ({component: fmpy ModelDescription}): connector kinds, types and units, connections output →
    input, bindings of non-constant parameters or inputs."""
    problems = []
    variables = {name: {v.name: v for v in md.modelVariables} for name, md in model_descriptions.items()}

    def variable(where, component, name, type_, unit):
        v = variables[component].get(name)
        if v is None:
            problems.append(f"{where}: no such variable in {system.components[component].source}")
        else:
            problems.extend(_type_unit_problems(where, type_, unit, model_descriptions[component], v, system.units))
        return v

    for c in system.components.values():
        if c.name not in model_descriptions:
            problems.append(f"component {c.name!r}: no modelDescription for {c.source}")
            continue
        for k in c.connectors:
            v = variable(f"connector {c.name}.{k.name}", c.name, k.name, k.type, k.unit)
            if v is not None and k.kind in ("input", "output", "parameter", "calculatedParameter") \
                    and v.causality != k.kind:
                problems.append(f"connector {c.name}.{k.name}: kind {k.kind!r} but the FMU's causality is "
                                f"{v.causality!r}")
    for k in system.connections:
        for element, connector, kind in ((k.start_element, k.start_connector, "output"),
                                         (k.end_element, k.end_connector, "input")):
            c = system.components.get(element)
            if c is None:
                problems.append(f"connection {k.start} → {k.end}: no component {element!r}")
                continue
            try:
                if c.connector(connector).kind != kind:
                    problems.append(f"connection {k.start} → {k.end}: {element}.{connector} must be an {kind}")
            except KeyError as exc:
                problems.append(f"connection {k.start} → {k.end}: {exc.args[0]}")
    bindings = [(f"{c.name}.{p.name}", p, "SSD") for c in system.components.values()
                for p in c.parameters.values()]
    for label, ps in (parameter_sets or {}).items():
        bindings += [(n, p, label) for n, p in ps.items()]
    for qualified, p, origin in bindings:
        component, name = split_name(qualified)
        if component in model_descriptions:
            v = variable(f"{origin} binding {qualified}", component, name, p.type, p.unit)
            if v is not None and (v.causality not in ("parameter", "input") or v.variability == "constant"):
                problems.append(f"{origin} binding {qualified}: must bind a parameter or input that is not "
                                f"constant, got causality {v.causality!r}, variability {v.variability!r}")
    return problems


def system_problems(ssd, ssvs, fmu_of) -> list[str]:
    """Problems of an SSD and its SSVs, then of their interface (fmu_of(component) -> FMU Path or why not)."""
    from fmpy import read_model_description

    problems = source_problems(ssd, ssvs)
    if problems:
        return problems
    system = read_system(ssd)
    mds = {}
    for c in system.components.values():
        fmu = fmu_of(c)
        if isinstance(fmu, str):
            problems.append(f"component {c.name!r}: {fmu}")
        else:
            mds[c.name] = read_model_description(str(fmu), validate=False)
    sets = {f"resources/{os.path.basename(p)}": read_ssv(p) for p in ssvs}
    return problems + interface_problems(system, mds, sets)


def validate_ssp(ssp_path) -> list[str]:
    """All problems of a packed .ssp: its SSD and resources/*.ssv as sources and against its FMUs."""
    import tempfile

    ssp_path = os.fspath(ssp_path)
    if not zipfile.is_zipfile(ssp_path):
        return [f"{ssp_path}: not a zip archive"]
    with zipfile.ZipFile(ssp_path) as zf, tempfile.TemporaryDirectory() as tmp:
        names = zf.namelist()
        if SSD_NAME not in names:
            return [f"{SSD_NAME} must be at the root of the .ssp, found {names}"]
        zf.extractall(tmp)
        ssvs = sorted(os.path.join(tmp, n) for n in names if n.startswith("resources/") and n.endswith(".ssv"))
        return system_problems(os.path.join(tmp, SSD_NAME), ssvs,
                               lambda c: Path(tmp, c.source) if c.source in names
                               else f"{c.source} is not in the .ssp")


def range_problems(ssp_path, system: SystemModel) -> list[str]:
    """Bound values outside the FMUs' min/max (checked before libcosim, which aborts on a refusal)."""
    from fmpy import read_model_description

    problems = []
    with zipfile.ZipFile(ssp_path) as zf:
        for c in system.components.values():
            with zf.open(c.source) as fmu:
                md = read_model_description(io.BytesIO(fmu.read()), validate=False)
            declared = {v.name: v for v in md.modelVariables}
            for p in c.parameters.values():
                v = declared.get(p.name)
                if v is None or p.type not in ("Real", "Integer"):
                    continue
                if not (-math.inf if v.min is None else float(v.min)) <= float(p.value) \
                        <= (math.inf if v.max is None else float(v.max)):
                    problems.append(f"{c.name}.{p.name} must be in [{v.min}, {v.max}] [{_fmu_unit(md, v)[0] or '1'}],"
                                    f" got {p.value!r}")
    return problems

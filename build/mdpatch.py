"""Write modelDescription.xml from an FMU's declarative variable table.

pythonfmu 0.7 writes no units, types, ranges, output dependencies or
InitialUnknowns. `model_description` keeps what only pythonfmu knows (guid,
generation data, CoSimulation flags, log categories, value references) from
the file it generated, checks that its variables are the table's, and writes
everything else from the table (linkdamp_fmi.variables.ModelTable).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

__all__ = ["model_description", "MdPatchError"]


class MdPatchError(RuntimeError):
    """pythonfmu's modelDescription and the table disagree."""


_CO_SIMULATION = {  # attributes forced on <CoSimulation>
    "needsExecutionTool": "true",  # the host's Python (see resources/requirements.txt)
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",  # per table below: true if an input declares derivative_max
    "maxOutputDerivativeOrder": "0",  # per table below: tables.OUTPUT_DERIVATIVE_ORDERS
    "canRunAsynchronuously": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
    "providesDirectionalDerivative": "false",
}


def _number(value) -> str:
    """Shortest text that reads back as the same double (or int)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def _check_generated(table, generated: ET.Element) -> None:
    svs = generated.find("ModelVariables").findall("ScalarVariable")
    names = [sv.get("name") for sv in svs]
    expected = [v.name for v in table.variables]
    if names != expected:
        raise MdPatchError(f"{table.model_name}: pythonfmu wrote variables {names}, the table has {expected}")
    for position, (sv, v) in enumerate(zip(svs, table.variables)):
        if int(sv.get("valueReference")) != position:
            raise MdPatchError(f"{table.model_name}.{v.name}: valueReference {sv.get('valueReference')}, "
                               f"expected {position}")
        typed = sv[0]
        if typed.tag != v.type:
            raise MdPatchError(f"{table.model_name}.{v.name}: pythonfmu type {typed.tag}, table {v.type}")
        if v.start is not None:
            got = typed.get("start")
            ok = (got is not None and (
                got.lower() == str(v.start).lower() if v.type == "Boolean"
                else math.isclose(float(got), v.start, rel_tol=1e-15, abs_tol=0.0)))
            if not ok:
                raise MdPatchError(f"{table.model_name}.{v.name}: the slave starts at {got}, "
                                   f"the table at {v.start!r}")


def model_description(table, generated_xml: bytes) -> bytes:
    """The modelDescription.xml (UTF-8 bytes) of the FMU described by table.

    table : linkdamp_fmi.variables.ModelTable
    generated_xml : bytes  The modelDescription.xml pythonfmu wrote
    """
    from linkdamp_fmi.tables import OUTPUT_DERIVATIVE_ORDERS
    from linkdamp_fmi.variables import UNITS

    generated = ET.fromstring(generated_xml)
    _check_generated(table, generated)

    root = ET.Element("fmiModelDescription")
    for key in ("fmiVersion", "modelName", "guid", "description", "author", "version", "license",
                "generationTool", "generationDateAndTime", "variableNamingConvention"):
        if generated.get(key) is not None:
            root.set(key, generated.get(key))
    root.set("description", table.description)
    root.set("generationTool", f"{generated.get('generationTool')} + linkdamp build/mdpatch.py")
    root.set("numberOfEventIndicators", "0")

    cs = ET.SubElement(root, "CoSimulation", dict(generated.find("CoSimulation").attrib))
    for key, value in _CO_SIMULATION.items():
        cs.set(key, value)
    if table.can_interpolate_inputs:  # fmi2SetRealInputDerivatives (order 1; ElasticLinkage also 2 to 5)
        cs.set("canInterpolateInputs", "true")
    orders = OUTPUT_DERIVATIVE_ORDERS.get(table.model_name, ())
    if orders:  # fmi2GetRealOutputDerivatives (the slave's get_real_output_derivatives)
        cs.set("maxOutputDerivativeOrder", str(max(orders)))

    reals = [v for v in table.variables if v.type == "Real"]
    units = list(dict.fromkeys(v.unit for v in reals))
    unit_defs = ET.SubElement(root, "UnitDefinitions")
    for name in units:
        exponents, display = UNITS[name]
        unit = ET.SubElement(unit_defs, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})
        for dname, factor in display.items():
            ET.SubElement(unit, "DisplayUnit", name=dname, factor=_number(factor))

    types = ET.SubElement(root, "TypeDefinitions")
    declared = {}
    for v in reals:
        if v.declared_type in declared and declared[v.declared_type] != v.unit:
            raise MdPatchError(f"{table.model_name}: declaredType {v.declared_type} used with units "
                               f"{declared[v.declared_type]} and {v.unit}")
        declared.setdefault(v.declared_type, v.unit)
    for name, unit in declared.items():
        st = ET.SubElement(types, "SimpleType", name=name)
        ET.SubElement(st, "Real", quantity=name, unit=unit)

    categories = generated.find("LogCategories")
    if categories is not None:
        root.append(categories)

    t0, t1, dt = table.default_experiment
    ET.SubElement(root, "DefaultExperiment", startTime=_number(t0), stopTime=_number(t1),
                  stepSize=_number(dt))

    variables = ET.SubElement(root, "ModelVariables")
    index = {}
    for position, v in enumerate(table.variables):
        index[v.name] = position + 1
        attrs = {"name": v.name, "valueReference": str(position), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(variables, "ScalarVariable", attrs)
        typed = {}
        if v.type == "Real":
            typed["declaredType"] = v.declared_type
            typed["unit"] = v.unit
        if v.start is not None:
            typed["start"] = _number(v.start)
        if v.type != "Boolean":
            if v.min is not None:
                typed["min"] = _number(v.min)
            if v.max is not None:
                typed["max"] = _number(v.max)
        ET.SubElement(sv, v.type, typed)

    structure = ET.SubElement(root, "ModelStructure")
    outputs = table.outputs
    if outputs:
        out_el = ET.SubElement(structure, "Outputs")
        for v in outputs:
            deps = " ".join(str(i) for i in sorted(index[d] for d in v.depends))
            ET.SubElement(out_el, "Unknown", index=str(index[v.name]), dependencies=deps)
        init_el = ET.SubElement(structure, "InitialUnknowns")
        for v in outputs:  # calculated outputs are the initial unknowns (no states, no calc. parameters)
            attrs = {"index": str(index[v.name])}
            if v.initial_depends is not None:
                attrs["dependencies"] = " ".join(str(i) for i in sorted(index[d] for d in v.initial_depends))
            ET.SubElement(init_el, "Unknown", attrs)

    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"

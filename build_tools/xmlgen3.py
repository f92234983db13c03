"""Generate the FMI 3.0 modelDescription.xml (Co-Simulation only) from a ModelTable.

Same variables, value references, units, start values and dependencies as the FMI 2.0
description (xmlgen.py); FMI 3.0 refers to variables by valueReference instead of index."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .tables import ModelTable, Variable
from .xmlgen import _fmt, add_common_sections

TYPE3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
SOURCES3 = ["fmi3_plumbing.c", "fmu_core.c", "rosenbrock.c", "model_vars.c"]


def _deps(t: ModelTable, v: Variable) -> str:
    names = v.dependencies if v.dependencies is not None else [v.name]
    return " ".join(str(t.by_name(n).vr) for n in sorted(names, key=lambda n: t.by_name(n).vr))


def model_description(t: ModelTable, version: str) -> bytes:
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0",
        "modelName": t.identifier,
        "instantiationToken": t.guid,
        "description": t.description,
        "version": version,
        "generationTool": "tmd-cvt build_tools",
        "variableNamingConvention": "structured",
    })
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": t.identifier,
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "providesDirectionalDerivatives": "true",
        "canHandleVariableCommunicationStepSize": "true",
        "hasEventMode": "false",
        "maxOutputDerivativeOrder": "0",
    })
    add_common_sections(root, t)

    mv = ET.SubElement(root, "ModelVariables")
    for v in t.variables:
        attrs = {"name": v.name, "valueReference": str(v.vr), "causality": v.causality,
                 "variability": v.variability}
        if v.description:
            attrs["description"] = v.description
        if v.initial:
            attrs["initial"] = v.initial
        if v.type == "Real" and v.unit:
            attrs["unit"] = v.unit
        if v.derivative_of:
            attrs["derivative"] = str(t.by_name(v.derivative_of).vr)
        if v.min is not None:
            attrs["min"] = _fmt(v.min, v.type)
        if v.max is not None:
            attrs["max"] = _fmt(v.max, v.type)
        needs_start = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
        if needs_start and v.start is not None:
            attrs["start"] = _fmt(v.start, v.type)
        ET.SubElement(mv, TYPE3[v.type], attrs)

    ms = ET.SubElement(root, "ModelStructure")
    for v in t.outputs:
        ET.SubElement(ms, "Output", {"valueReference": str(v.vr), "dependencies": _deps(t, v)})
    for v in t.derivatives:
        ET.SubElement(ms, "ContinuousStateDerivative",
                      {"valueReference": str(v.vr), "dependencies": _deps(t, v)})
    for v in t.variables:
        calc = v.initial in (None, "calculated", "approx")
        if (v.causality == "output" and calc) or v.causality == "calculatedParameter" or (
                v.derivative_of and calc):
            ET.SubElement(ms, "InitialUnknown", {"valueReference": str(v.vr)})
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")

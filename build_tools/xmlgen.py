"""Generate modelDescription.xml (FMI 2.0, ME + CS) from a ModelTable."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from .tables import ModelTable, Variable

# unit -> (factor, exponents of SI base units)
UNITS: dict[str, tuple[float, dict[str, int]]] = {
    "1": (1.0, {}),
    "s": (1.0, {"s": 1}),
    "m": (1.0, {"m": 1}),
    "m/s": (1.0, {"m": 1, "s": -1}),
    "m/s2": (1.0, {"m": 1, "s": -2}),
    "kg": (1.0, {"kg": 1}),
    "N": (1.0, {"kg": 1, "m": 1, "s": -2}),
    "N/m": (1.0, {"kg": 1, "s": -2}),
    "N.s/m": (1.0, {"kg": 1, "s": -1}),
    "N.s/(m.kg)": (1.0, {"s": -1}),
    "N.m.s": (1.0, {"kg": 1, "m": 2, "s": -1}),
    "kg.m2": (1.0, {"kg": 1, "m": 2}),
    "s/m": (1.0, {"s": 1, "m": -1}),
    "rad/s": (1.0, {"rad": 1, "s": -1}),
    "rpm": (2.0 * math.pi / 60.0, {"rad": 1, "s": -1}),
}

LOG_CATEGORIES = {
    "logStatusWarning": "Warnings (always reported)",
    "logStatusDiscard": "Discarded calls, e.g. a status that is not available (always "
                        "reported)",
    "logStatusError": "Errors (always reported)",
    "logSolver": "Internal solver statistics per doStep",
    "logAll": "Everything else",
}


def _fmt(x: float | int | bool, type_: str) -> str:
    if type_ == "Boolean":
        return "true" if x else "false"
    if type_ == "Integer":
        return str(int(x))
    return repr(float(x))


def _dependencies(t: ModelTable, v: Variable) -> str:
    names = v.dependencies if v.dependencies is not None else [v.name]
    return " ".join(str(t.by_name(n).index) for n in sorted(names, key=lambda n: t.by_name(n).vr))


def add_common_sections(root: ET.Element, t: ModelTable) -> None:
    """UnitDefinitions, LogCategories and DefaultExperiment: the same in FMI 2.0 and 3.0."""
    ud = ET.SubElement(root, "UnitDefinitions")
    for u in sorted({v.unit for v in t.variables if v.unit}):
        if u not in UNITS:
            raise ValueError(f"{t.identifier}: unit {u!r} has no definition in xmlgen.UNITS")
        factor, exps = UNITS[u]
        unit = ET.SubElement(ud, "Unit", {"name": u})
        attrs = {k: str(e) for k, e in exps.items()}
        if factor != 1.0:
            attrs["factor"] = repr(factor)
        ET.SubElement(unit, "BaseUnit", attrs)
    lc = ET.SubElement(root, "LogCategories")
    for name, desc in LOG_CATEGORIES.items():
        ET.SubElement(lc, "Category", {"name": name, "description": desc})
    ET.SubElement(root, "DefaultExperiment", {
        "startTime": "0.0", "stopTime": "10.0", "stepSize": "0.001"})


def model_description(t: ModelTable, version: str) -> bytes:
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": t.identifier,
        "guid": t.guid,
        "description": t.description,
        "version": version,
        "generationTool": "tmd-cvt build_tools",
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    })
    caps = {
        "modelIdentifier": t.identifier,
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "true",
    }
    sources = ["fmi2_plumbing.c", "fmu_core.c", "rosenbrock.c", "model_vars.c",
               *(p.name for p in t.source_paths)]
    me = ET.SubElement(root, "ModelExchange", caps)
    cs = ET.SubElement(root, "CoSimulation", {
        **caps,
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "true",
        "maxOutputDerivativeOrder": "0",
    })
    for el in (me, cs):
        sf = ET.SubElement(el, "SourceFiles")
        for s in sources:
            ET.SubElement(sf, "File", {"name": s})

    add_common_sections(root, t)

    mv = ET.SubElement(root, "ModelVariables")
    for v in t.variables:
        attrs = {"name": v.name, "valueReference": str(v.vr), "causality": v.causality,
                 "variability": v.variability}
        if v.description:
            attrs["description"] = v.description
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        ta: dict[str, str] = {}
        if v.type == "Real" and v.unit:
            ta["unit"] = v.unit
        if v.derivative_of:
            ta["derivative"] = str(t.by_name(v.derivative_of).index)
        if v.min is not None:
            ta["min"] = _fmt(v.min, v.type)
        if v.max is not None:
            ta["max"] = _fmt(v.max, v.type)
        needs_start = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
        if needs_start and v.start is not None:
            ta["start"] = _fmt(v.start, v.type)
        ET.SubElement(sv, v.type, ta)

    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for v in t.outputs:
        ET.SubElement(outs, "Unknown", {"index": str(v.index), "dependencies": _dependencies(t, v)})
    ders = ET.SubElement(ms, "Derivatives")
    for v in t.derivatives:
        ET.SubElement(ders, "Unknown", {"index": str(v.index), "dependencies": _dependencies(t, v)})
    # Initial unknowns: outputs and derivatives computed at initialization, calculated
    # parameters. No dependencies attribute: they may depend on every parameter.
    iu = ET.SubElement(ms, "InitialUnknowns")
    for v in t.variables:
        calc = v.initial in (None, "calculated", "approx")
        if (v.causality == "output" and calc) or v.causality == "calculatedParameter" or (
                v.derivative_of and calc):
            ET.SubElement(iu, "Unknown", {"index": str(v.index)})

    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")

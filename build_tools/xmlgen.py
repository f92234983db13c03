"""Generate modelDescription.xml from a ModelTable: FMI 2.0 and FMI 3.0, both ME + CS.

Both versions describe the same variables, value references, units, start values and
dependencies; what differs is listed once per version (:data:`FMI2`, :data:`FMI3`): the element that
carries a variable's attributes (FMI 2.0: a type child of ``ScalarVariable``; FMI 3.0: the
typed element itself), how other variables are referred to (FMI 2.0: 1-based index; FMI
3.0: valueReference), the ModelStructure element names and the interface elements.

Value references: FMI 2.0 uses the table's (time = 0, then table order). FMI 3.0 numbers
the variables by their 1-based position (time = 1; :attr:`Flavour.vr_offset`, matched by
VR3_OFFSET in fmi3_plumbing.c), so that every valueReference equals the variable's
FMI 2.0-style index: a ModelStructure dependency names the same variable whether an
importer reads it as a value reference (the standard) or as an index (OMSimulator 3.0).
See docs/compliance.md.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass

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


def _interfaces_fmi2(root: ET.Element, t: ModelTable, source_files: list[str]) -> None:
    caps = {
        "modelIdentifier": t.identifier,
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "true",
    }
    me = ET.SubElement(root, "ModelExchange", caps)
    cs = ET.SubElement(root, "CoSimulation", {
        **caps,
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "true",
        "maxOutputDerivativeOrder": "0",
    })
    for el in (me, cs):
        sf = ET.SubElement(el, "SourceFiles")
        for s in source_files:
            ET.SubElement(sf, "File", {"name": s})


def _interfaces_fmi3(root: ET.Element, t: ModelTable, source_files: list[str]) -> None:
    del source_files  # FMI 3.0 lists sources in sources/buildDescription.xml
    caps = {
        "modelIdentifier": t.identifier,
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "providesDirectionalDerivatives": "true",
    }
    ET.SubElement(root, "ModelExchange", {**caps, "needsCompletedIntegratorStep": "false"})
    ET.SubElement(root, "CoSimulation", {
        **caps,
        "canHandleVariableCommunicationStepSize": "true",
        "hasEventMode": "false",
        "maxOutputDerivativeOrder": "0",
    })


@dataclass(frozen=True)
class Flavour:
    """What one FMI version writes differently."""

    fmi_version: str
    token_attribute: str                 # attribute holding ModelTable.guid
    extra_root_attributes: dict[str, str]
    type_names: dict[str, str] | None    # None: attributes go on a ScalarVariable child
    reference: str                       # "index" or "valueReference"
    outputs: tuple[str | None, str]      # (group element or None, element per unknown)
    derivatives: tuple[str | None, str]
    initial_unknowns: tuple[str | None, str]
    interfaces: Callable[[ET.Element, ModelTable, list[str]], None]
    vr_offset: int = 0                   # added to the table's value references

    def vr(self, v: Variable) -> int:
        return v.vr + self.vr_offset

    def ref(self, v: Variable) -> str:
        return str(v.index if self.reference == "index" else self.vr(v))


FMI2 = Flavour("2.0", "guid", {"numberOfEventIndicators": "0"}, None, "index",
               ("Outputs", "Unknown"), ("Derivatives", "Unknown"),
               ("InitialUnknowns", "Unknown"), _interfaces_fmi2)
FMI3 = Flavour("3.0", "instantiationToken", {},
               {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}, "valueReference",
               (None, "Output"), (None, "ContinuousStateDerivative"),
               (None, "InitialUnknown"), _interfaces_fmi3, vr_offset=1)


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


def add_variable(mv: ET.Element, t: ModelTable, v: Variable, f: Flavour) -> None:
    """One variable: its attributes, then those of its type (unit, derivative, range, start)."""
    attrs = {"name": v.name, "valueReference": str(f.vr(v)), "causality": v.causality,
             "variability": v.variability}
    if v.description:
        attrs["description"] = v.description
    if v.initial:
        attrs["initial"] = v.initial
    ta: dict[str, str] = {}
    if v.type == "Real" and v.unit:
        ta["unit"] = v.unit
    if v.derivative_of:
        ta["derivative"] = f.ref(t.by_name(v.derivative_of))
    if v.nominal is not None:
        ta["nominal"] = _fmt(v.nominal, v.type)
    if v.min is not None:
        ta["min"] = _fmt(v.min, v.type)
    if v.max is not None:
        ta["max"] = _fmt(v.max, v.type)
    if v.settable_before_init and v.start is not None:
        ta["start"] = _fmt(v.start, v.type)
    if f.type_names is None:
        ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), v.type, ta)
    else:
        ET.SubElement(mv, f.type_names[v.type], {**attrs, **ta})


def _dependencies(t: ModelTable, v: Variable, f: Flavour) -> str:
    names = v.dependencies if v.dependencies is not None else [v.name]
    return " ".join(f.ref(t.by_name(n)) for n in sorted(names, key=lambda n: t.by_name(n).vr))


def _is_initial_unknown(v: Variable) -> bool:
    """Outputs and derivatives computed at initialization, calculated parameters. Listed
    without dependencies: they may depend on every parameter."""
    calc = v.initial in (None, "calculated", "approx")
    return (v.causality == "output" and calc) or v.causality == "calculatedParameter" or (
        bool(v.derivative_of) and calc)


def add_model_structure(root: ET.Element, t: ModelTable, f: Flavour) -> None:
    ms = ET.SubElement(root, "ModelStructure")
    sections = [(f.outputs, t.outputs, True), (f.derivatives, t.derivatives, True),
                (f.initial_unknowns, [v for v in t.variables if _is_initial_unknown(v)], False)]
    for (group, tag), unknowns, with_deps in sections:
        parent = ET.SubElement(ms, group) if group else ms
        for v in unknowns:
            attrs = {f.reference: f.ref(v)}
            if with_deps:
                attrs["dependencies"] = _dependencies(t, v, f)
            ET.SubElement(parent, tag, attrs)


def model_description(t: ModelTable, version: str, f: Flavour = FMI2,
                      source_files: list[str] | None = None) -> bytes:
    """modelDescription.xml of one model; source_files: the C files in sources/ to list
    (FMI 2.0 SourceFiles)."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": f.fmi_version,
        "modelName": t.identifier,
        f.token_attribute: t.guid,
        "description": t.description,
        "version": version,
        "generationTool": "tmd-cvt build_tools",
        "variableNamingConvention": "structured",
        **f.extra_root_attributes,
    })
    f.interfaces(root, t, source_files or [])
    add_common_sections(root, t)
    mv = ET.SubElement(root, "ModelVariables")
    for v in t.variables:
        add_variable(mv, t, v, f)
    add_model_structure(root, t, f)
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def build_description(t: ModelTable, source_files: list[str],
                      definitions: dict[str, str]) -> bytes:
    """sources/buildDescription.xml (the FMI 3.0 format; FMI 2.0.4 allows the same file):
    the C files to compile, in sources/, and the preprocessor definitions."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": t.identifier})
    sfs = ET.SubElement(bc, "SourceFileSet", {"language": "C99"})
    for s in source_files:
        ET.SubElement(sfs, "SourceFile", {"name": s})
    for name, value in definitions.items():
        ET.SubElement(sfs, "PreprocessorDefinition", {"name": name, "value": value})
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")

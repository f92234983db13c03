"""Write build/CoupledRig.ssp (SSP 1.0): MainStructure + TMDCVT, their two connections and
the parameter values of one paper setting (I = 7.2 kg at 220 rpm).

The parameters appear twice, from one dict: inline in the SSD (ParameterValues, read by
libcosim and other SSP tools) and as resources/CoupledRig.ssv (fmpy's simulate_ssp ignores
inline bindings and takes a parameter set file, with names "<component>.<variable>")."""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .package import _zip_write
from .tables import ModelTable

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
INERTANCE_KG = 7.2
SPEED_RPM = 220.0
# (from element, from connector) -> (to element, to connector)
CONNECTIONS = [(("structure", "a"), ("tmd", "base_acceleration")),
               (("tmd", "relative_force"), ("structure", "tmd_force"))]


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def ratio_for_inertance(tmd: ModelTable, inertance: float) -> float:
    """Inverse of eq 10 with the TMDCVT table's parameter values."""
    dp = float(tmd.by_name("pinion_diameter").start)
    i1, i2 = float(tmd.by_name("inertia_drive").start), float(tmd.by_name("inertia_driven").start)
    return math.sqrt((inertance * dp * dp - i1) / i2)


def parameters(tmd: ModelTable) -> dict[str, dict[str, float]]:
    return {"structure": {"speed_rpm": SPEED_RPM},
            "tmd": {"cvt_ratio": ratio_for_inertance(tmd, INERTANCE_KG)}}


def _parameter_set(parent: ET.Element, name: str, values: dict[str, float]) -> None:
    ps = ET.SubElement(parent, _q("ssv", "ParameterSet"), {"version": "1.0", "name": name})
    params = ET.SubElement(ps, _q("ssv", "Parameters"))
    for k, v in values.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": k})
        ET.SubElement(p, _q("ssv", "Real"), {"value": repr(v)})


def ssd(structure: ModelTable, tmd: ModelTable) -> bytes:
    for k, v in NS.items():
        ET.register_namespace(k, v)
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": "CoupledRig"})
    system = ET.SubElement(root, _q("ssd", "System"), {
        "name": "rig", "description": f"Brzeski et al. rig, eqs 12-13 split into two FMUs: "
                                      f"I = {INERTANCE_KG} kg at {SPEED_RPM:g} rpm"})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    params = parameters(tmd)
    for name, table in (("structure", structure), ("tmd", tmd)):
        comp = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": name, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{table.identifier}.fmu"})
        conns = ET.SubElement(comp, _q("ssd", "Connectors"))
        used = {c for (e, c), _ in CONNECTIONS if e == name} | {
            c for _, (e, c) in CONNECTIONS if e == name}
        if name == "structure":
            used |= {"x", "v"}
        for v in table.variables:
            if v.name in used:
                kind = "input" if v.causality == "input" else "output"
                c = ET.SubElement(conns, _q("ssd", "Connector"), {"name": v.name, "kind": kind})
                ET.SubElement(c, _q("ssc", "Real"), {"unit": v.unit} if v.unit else {})
        pb = ET.SubElement(ET.SubElement(comp, _q("ssd", "ParameterBindings")),
                           _q("ssd", "ParameterBinding"))
        _parameter_set(ET.SubElement(pb, _q("ssd", "ParameterValues")), name, params[name])
    cons = ET.SubElement(system, _q("ssd", "Connections"))
    for (a, ac), (b, bc) in CONNECTIONS:
        ET.SubElement(cons, _q("ssd", "Connection"), {
            "startElement": a, "startConnector": ac, "endElement": b, "endConnector": bc})
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0",
                                                         "stopTime": "10.0"})
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def ssv(tmd: ModelTable) -> bytes:
    for k, v in NS.items():
        ET.register_namespace(k, v)
    flat = {f"{c}.{k}": v for c, d in parameters(tmd).items() for k, v in d.items()}
    holder = ET.Element("holder")
    _parameter_set(holder, "CoupledRig", flat)
    root = holder[0]
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def write(models: list[ModelTable], fmu_dir: Path, out: Path) -> Path:
    by_id = {m.identifier: m for m in models}
    structure, tmd = by_id["MainStructure"], by_id["TMDCVT"]
    tmp = out.with_suffix(".ssp.tmp")
    entries = {"SystemStructure.ssd": ssd(structure, tmd),
               "resources/CoupledRig.ssv": ssv(tmd)}
    for t in (structure, tmd):
        entries[f"resources/{t.identifier}.fmu"] = (fmu_dir / f"{t.identifier}.fmu").read_bytes()
    with zipfile.ZipFile(tmp, "w") as z:
        for name in sorted(entries):
            _zip_write(z, name, entries[name])
    shutil.move(tmp, out)
    return out

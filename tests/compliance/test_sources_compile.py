"""sources/ of every FMU (FMI 2.0 and 3.0) rebuilds with `fmpy compile` alone: no FMI
standard header is shipped (the importer supplies them), sources/buildDescription.xml
lists what to compile, and the rebuilt binary simulates like the shipped one."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from compliance_common import FMI3_IDS, FMU_IDS, check, fmu_file
from fmpy import read_model_description, simulate_fmu
from fmpy.model_description import read_build_description

CASES = [(i, 2) for i in FMU_IDS] + [(i, 3) for i in FMI3_IDS]


@check("sources rebuild (fmpy compile)")
@pytest.mark.parametrize("ident,version", CASES)
def test_sources_rebuild_with_fmpy_compile(ident: str, version: int, tmp_path: Path) -> None:
    src = fmu_file(ident, version)
    stripped = tmp_path / f"{ident}.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(stripped, "w") as zout:
        names = zin.namelist()
        shipped = [n for n in names if n.startswith("sources/")]
        assert "sources/buildDescription.xml" in shipped
        standard = [n for n in shipped if Path(n).name.startswith(("fmi2", "fmi3")) and
                    n.endswith(".h")]
        assert not standard, f"standard headers shipped: {standard}"
        for n in names:
            if not n.startswith("binaries/"):
                zout.writestr(n, zin.read(n))
    (bc,) = read_build_description(str(stripped))  # validates against fmpy's FMI 3.0 XSD
    assert bc.modelIdentifier == ident
    listed = {f"sources/{f}" for f in bc.sourceFileSets[0].sourceFiles}
    assert listed == {n for n in shipped if n.endswith(".c")}
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", str(stripped)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    md = read_model_description(src)
    outputs = [v.name for v in md.modelVariables
               if v.causality == "output" and v.type in ("Real", "Float64")]
    opts = dict(stop_time=0.5, step_size=0.005, output=outputs)
    a = simulate_fmu(src, **opts)
    b = simulate_fmu(str(stripped), **opts)
    for n in outputs:
        assert np.allclose(a[n], b[n], rtol=1e-12, atol=1e-15), n

"""Static checks of every FMU: fmpy's validation and fmu-manipulation-toolbox's checker."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmpy import read_model_description
from fmpy.validation import validate_fmu


@check("fmpy validate")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_fmpy_validate(fmu: str) -> None:
    problems = validate_fmu(fmu_file(fmu))
    assert problems == [], problems


def fmutool() -> str:
    exe = Path(sys.executable).parent / "fmutool"
    found = str(exe) if exe.exists() else shutil.which("fmutool")
    assert found, ("fmutool not installed: pip install fmu-manipulation-toolbox "
                   "(pinned in pyproject.toml [test])")
    return found


def fmutool_check(path: str) -> str:
    proc = subprocess.run([fmutool(), "-input", path, "-check"], capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "ERROR" not in out.upper().replace("NO SEMANTIC ERROR", ""), out
    return out


@check("fmutool -check")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_fmutool_check(fmu: str) -> None:
    out = fmutool_check(fmu_file(fmu))
    version = read_model_description(fmu_file(fmu), validate=False).fmiVersion
    assert f"compliant with FMI-{version}" in out, out


# ---- the official XSDs (github:modelica/fmi-standard, tags v2.0.5 and v3.0.2) ---------------
# A bare git snapshot of the repository is found through FMI_STANDARD_GIT; skipped without.
XSD_TAGS = {2: "v2.0.5", 3: "v3.0.2"}


@pytest.fixture(scope="module")
def schemas(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    import os

    git = os.environ.get("FMI_STANDARD_GIT", "/work/.mirror/modelica+fmi-standard/repo")
    if not Path(git).is_dir():
        pytest.skip("FMI_STANDARD_GIT not set (a git snapshot of modelica/fmi-standard)")
    out = {}
    for version, tag in XSD_TAGS.items():
        d = tmp_path_factory.mktemp(f"xsd{version}")
        archive = subprocess.run(["git", f"--git-dir={git}", "archive", tag, "schema"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(d)], input=archive, check=True)
        out[version] = d / "schema"
    return out


@check("official XSD")
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_official_xsd(fmu: str, version: int, schemas: dict[int, Path]) -> None:
    """modelDescription.xml against fmi{2,3}ModelDescription.xsd; sources/buildDescription.xml
    (the FMI 3.0 format in both versions) against fmi3BuildDescription.xsd."""
    import zipfile

    from lxml import etree

    path = fmu_file(fmu, version)
    md_xsd = schemas[version] / f"fmi{version}ModelDescription.xsd"
    with zipfile.ZipFile(path) as z:
        docs = [(md_xsd, z.read("modelDescription.xml")),
                (schemas[3] / "fmi3BuildDescription.xsd", z.read("sources/buildDescription.xml"))]
    for xsd, xml in docs:
        schema = etree.XMLSchema(etree.parse(str(xsd)))
        assert schema.validate(etree.fromstring(xml)), (xsd.name, list(schema.error_log)[:5])

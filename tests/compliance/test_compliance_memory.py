"""Memory checks: the C harness (.ci/harness/fmu_harness.c) under valgrind memcheck against
the normal FMUs, and under ASan+UBSan against the sanitizer build (build_tools --sanitize),
plus the Python call-sequence suite run in a subprocess against the sanitizer build
(the asan_build fixture is in conftest.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmpy import read_model_description

from build_tools.package import fmi_header_dir, platform_dir, shared_lib_suffix
from pyfmu_wrapper import fmus

REPO = Path(__file__).resolve().parents[2]
HARNESS = REPO / ".ci" / "harness" / "fmu_harness.c"
CYCLES = 1000
SAN_FLAGS = ["-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-g",
             "-fno-omit-frame-pointer"]
SAN_ENV = {"ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:abort_on_error=0:exitcode=97",
           "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1:exitcode=98"}


def _tool(name: str) -> str:
    path = shutil.which(name)
    assert path, f"{name} is not installed (apt-get install {name})"
    return path


def _compile(out: Path, sanitize: bool) -> Path:
    cmd = [_tool("gcc"), "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
           *(SAN_FLAGS if sanitize else ["-O1", "-g"]), f"-I{fmi_header_dir()}",
           str(HARNESS), "-o", str(out), "-ldl", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def _unpack(fmu: Path, into: Path) -> tuple[Path, str]:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(into)
    guid = read_model_description(str(fmu), validate=False).guid
    md = read_model_description(str(fmu), validate=False)
    lib = into / "binaries" / platform_dir() / (md.coSimulation.modelIdentifier +
                                                shared_lib_suffix())
    return lib, guid


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _compile(tmp_path_factory.mktemp("harness") / "fmu_harness", sanitize=False)


@check("valgrind 1000 cycles")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_valgrind_memcheck(harness: Path, tmp_path: Path, fmu: str) -> None:
    lib, guid = _unpack(Path(fmu_file(fmu)), tmp_path)
    proc = subprocess.run([_tool("valgrind"), "-q", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect,possible",
                           "--error-exitcode=99", str(harness), str(lib), guid, str(CYCLES)],
                          capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert f"{CYCLES} cycles OK" in proc.stdout, out
    assert "==" not in proc.stderr, out  # -q: valgrind prints only on errors


@pytest.mark.slow
@check("ASan+UBSan harness")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_sanitizers_c_harness(asan_build: Path, tmp_path: Path, fmu: str) -> None:
    exe = _compile(tmp_path / "fmu_harness_asan", sanitize=True)
    lib, guid = _unpack(asan_build / "fmus-asan" / f"{fmu}.fmu", tmp_path / "fmu")
    proc = subprocess.run([str(exe), str(lib), guid, str(CYCLES)], capture_output=True,
                          text=True, timeout=300, env={**os.environ, **SAN_ENV})
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "runtime error" not in out and "AddressSanitizer" not in out, out


@pytest.mark.slow
@check("ASan+UBSan call sequence")
def test_sanitizers_python_call_sequence(asan_build: Path, tmp_path: Path) -> None:
    """The FMI 2.0 and FMI 3.0 call-sequence tests, in a subprocess against the ASan FMUs."""
    libasan = subprocess.run([_tool("gcc"), "-print-file-name=libasan.so"],
                             capture_output=True, text=True).stdout.strip()
    libubsan = subprocess.run([_tool("gcc"), "-print-file-name=libubsan.so"],
                              capture_output=True, text=True).stdout.strip()
    assert Path(libasan).exists(), libasan
    view = tmp_path / "build"
    view.mkdir()
    (view / "fmus").symlink_to(asan_build / "fmus-asan")
    env = {**os.environ, **SAN_ENV, "PYFMU_BUILD_DIR": str(view),
           "LD_PRELOAD": f"{libasan}:{libubsan}",
           # CPython itself is not leak-clean; memory errors still abort the run
           "ASAN_OPTIONS": "detect_leaks=0:halt_on_error=1:exitcode=97"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(Path(__file__).parent / "test_compliance_calls.py"),
                           str(Path(__file__).parent / "test_compliance_fmi3.py")],
                          capture_output=True, text=True, timeout=900, env=env, cwd=REPO)
    out = proc.stdout[-4000:] + proc.stderr[-4000:]
    assert proc.returncode == 0, out
    assert "passed" in proc.stdout and "failed" not in proc.stdout, out
    assert "AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr, out
    assert fmus.build_dir() != view

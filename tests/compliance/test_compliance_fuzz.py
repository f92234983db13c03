"""Seeded fuzzing under ASan+UBSan (the asan_build fixture of conftest.py): the C harness
.ci/harness/state_fuzz.c mutates real serialized FMU states (bit flips, interesting bytes,
doubles such as nan/inf/1e308/-1 and integers such as -1/0/1e6, truncation and extension)
and deserializes, sets, steps, reads and re-serializes each; it also runs random call
sequences and hands states of one model to another. One child process per FMU and mode,
each well under a minute. The hardening tests (test_compliance_hardening.py) and the
hypothesis call-sequence state machines (test_compliance_random.py, derandomized) run
against the same build in a Python child with the sanitizer runtime preloaded. Zero crashes, zero
sanitizer reports and zero fmi2OK/fmi3OK answers with a non-finite value are required."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmpy import read_model_description
from test_compliance_memory import SAN_ENV, SAN_FLAGS, _tool

from build_tools.package import fmi_header_dir, shared_lib_suffix

REPO = Path(__file__).resolve().parents[2]
FUZZER = REPO / ".ci" / "harness" / "state_fuzz.c"
MUTATIONS = 3000  # per FMU and FMI version
CALLS = 5000
SEED = 20240601
FMI3_IDS = tuple(i for i in FMU_IDS if Path(fmu_file(i, 3)).exists())
SUMMARY = re.compile(r"(\d+) iterations, (\d+) states accepted, (\d+) calls, (\d+) bad "
                     r"statuses, (\d+) non-finite OK values, (\d+) failed resets, rc (\d+)")


@pytest.fixture(scope="module")
def fuzzer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fuzz") / "state_fuzz"
    cmd = [_tool("gcc"), "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", *SAN_FLAGS,
           f"-I{fmi_header_dir()}", str(FUZZER), "-o", str(out), "-ldl", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def _target(asan_build: Path, fmu: str, fmi: int) -> tuple[str, str, str]:
    """(shared library, GUID / instantiation token, must-be-finite value references)."""
    path = asan_build / "fmus-asan" / ("fmi3" if fmi == 3 else "") / f"{fmu}.fmu"
    if not path.exists():
        pytest.skip(f"no FMI {fmi} variant of {fmu}")
    md = read_model_description(str(path), validate=False)
    lib = asan_build / ("lib3-asan" if fmi == 3 else "lib-asan") / (fmu + shared_lib_suffix())
    assert lib.exists(), lib
    # every Real must read as a finite number (no variable holds NaN as a marker)
    vrs = {v.valueReference for v in md.modelVariables if v.type in ("Real", "Float64")}
    token = md.guid if fmi == 2 else md.instantiationToken
    return str(lib), token, ",".join(map(str, sorted(vrs)))


def _run(fuzzer: Path, *args: str) -> str:
    proc = subprocess.run([str(fuzzer), *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **SAN_ENV})
    out = proc.stdout + proc.stderr[-4000:]
    assert "AddressSanitizer" not in out and "runtime error" not in out, out
    assert "LeakSanitizer" not in out, out
    assert proc.returncode == 0, out
    return proc.stdout


def _summary(out: str) -> tuple[int, ...]:
    """The fuzzer's summary line as integers (runs, accepted, calls, bad statuses, non-finite
    OKs, failed resets, return code)."""
    m = SUMMARY.search(out)
    assert m, out
    return tuple(map(int, m.groups()))


def _cases() -> list[tuple[str, int]]:
    return [(f, 2) for f in FMU_IDS] + [(f, 3) for f in FMI3_IDS]


@pytest.mark.slow
@check("ASan state mutation fuzz")
@pytest.mark.parametrize(("fmu", "fmi"), _cases())
def test_state_mutation_fuzz(fuzzer: Path, asan_build: Path, fmu: str, fmi: int) -> None:
    lib, token, vrs = _target(asan_build, fmu, fmi)
    out = _run(fuzzer, "states", str(fmi), lib, token, vrs, str(MUTATIONS), str(SEED))
    n, accepted, calls, bad, nonfinite, resets, rc = _summary(out)
    assert n == MUTATIONS and (bad, nonfinite, resets, rc) == (0, 0, 0, 0), out
    # the mutations must reach the model (not all rejected by the header check)
    assert 0 < accepted < MUTATIONS, out


@pytest.mark.slow
@check("ASan call sequence fuzz")
@pytest.mark.parametrize(("fmu", "fmi"), _cases())
def test_call_sequence_fuzz(fuzzer: Path, asan_build: Path, fmu: str, fmi: int) -> None:
    lib, token, vrs = _target(asan_build, fmu, fmi)
    out = _run(fuzzer, "calls", str(fmi), lib, token, vrs, str(CALLS), str(SEED))
    n, _, calls, bad, nonfinite, resets, rc = _summary(out)
    assert calls > CALLS and (bad, nonfinite, resets, rc) == (0, 0, 0, 0), out


@pytest.mark.slow
@check("ASan foreign FMU state")
@pytest.mark.parametrize(("fmu", "fmi"), _cases())
def test_foreign_state_under_asan(fuzzer: Path, asan_build: Path, fmu: str, fmi: int) -> None:
    ids = [f for f, v in _cases() if v == fmi]
    other = ids[(ids.index(fmu) + 1) % len(ids)]
    if other == fmu:
        pytest.skip("one FMU only")
    lib, token, vrs = _target(asan_build, fmu, fmi)
    lib_b, token_b, _ = _target(asan_build, other, fmi)
    out = _run(fuzzer, "foreign", str(fmi), lib, token, vrs, lib_b, token_b)
    assert "rc 0" in out, out


ASAN_MODULES = ("test_compliance_hardening.py", "test_compliance_random.py",
                "test_directional_time.py", "test_finite_values.py", "test_model_exchange.py")


@pytest.mark.slow
@check("ASan hardening + hypothesis")
def test_hardening_and_random_tests_under_asan(asan_build: Path, tmp_path: Path) -> None:
    """The hardening, random-sequence, directional-derivative, finite-value and Model Exchange
    tests in a Python child against the ASan FMUs."""
    libs = [subprocess.run([_tool("gcc"), f"-print-file-name={name}"], capture_output=True,
                           text=True).stdout.strip() for name in ("libasan.so", "libubsan.so")]
    assert all(Path(p).exists() for p in libs), libs
    view = tmp_path / "build"
    view.mkdir()
    (view / "fmus").symlink_to(asan_build / "fmus-asan")
    env = {**os.environ, **SAN_ENV, "PYFMU_BUILD_DIR": str(view), "LD_PRELOAD": ":".join(libs),
           # CPython itself is not leak-clean; memory errors still abort the run
           "ASAN_OPTIONS": "detect_leaks=0:halt_on_error=1:exitcode=97"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           *(str(Path(__file__).parent / name) for name in ASAN_MODULES)],
                          capture_output=True, text=True, timeout=1800, env=env, cwd=REPO)
    out = proc.stdout[-4000:] + proc.stderr[-4000:]
    assert proc.returncode == 0, out
    assert "passed" in proc.stdout and "failed" not in proc.stdout, out
    assert "AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr, out

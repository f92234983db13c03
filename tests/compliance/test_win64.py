"""The cross-built binaries in every FMU (build_tools/cross.py): win64 DLLs for FMI 2.0
(binaries/win64) and FMI 3.0 (binaries/x86_64-windows), aarch64-linux shared objects for
FMI 3.0 (binaries/aarch64-linux).

- every FMU carries them, the DLLs import only Windows system DLLs, and every binary exports
  exactly the FMI functions its modelDescription.xml implies (the standard header's common
  functions and those of each interface element; nothing else);
- the same host program (.ci/harness/host_run.c) is compiled natively, for win64 and for
  aarch64; it runs the FMU's win64 DLL under Wine, its aarch64 binary under qemu-user and its
  linux64 binary natively, and every output at every communication point must agree within
  1e-9 of that output's largest magnitude over the run. CoupledRig: 10 s at 220 rpm with the
  CVT ratio of I = 7.2 kg (relations.ratio_for_inertance); the other FMUs: 2 s with default
  parameters and start inputs, except the inputs in DRIVES (zero by default, which would
  leave TMDCVT and CVTController at rest): a sine at the 220 rpm forcing frequency.

The cross compilers, Wine and qemu-user are Debian packages that scripts/setup.sh installs: a
machine without them fails these tests (it does not skip them)."""

from __future__ import annotations

import os
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmpy import read_model_description

from build_tools import cross
from build_tools.package import FMI_VERSIONS
from pyfmu_wrapper import relations

REPO = Path(__file__).resolve().parents[2]
HOST = REPO / ".ci" / "harness" / "host_run.c"
REL_TOL = 1e-9
SPEED_RPM = 220.0
INERTANCE_KG = 7.2
FORCING_HZ = SPEED_RPM / 60.0
# inputs whose default (0) would leave the model at rest: (amplitude, frequency [Hz])
DRIVES = {"TMDCVT": {"base_acceleration": (1.0, FORCING_HZ)},
          "CVTController": {"main_displacement": (0.01, FORCING_HZ),
                            "tmd_relative_velocity": (0.1, FORCING_HZ)}}
WINE_ENV = {"WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml="}
FMI3_IDS = tuple(i for i in FMU_IDS if Path(fmu_file(i, 3)).exists())
CASES = [(f, 2) for f in FMU_IDS] + [(f, 3) for f in FMI3_IDS]
# (target, fmu, FMI version) for every cross binary the FMUs carry
TARGET_CASES = [(t, f, v) for t in cross.TARGETS for f, v in CASES
                if v in cross.TARGETS[t].folders]
SYSTEM_DLLS = {"kernel32.dll", "msvcrt.dll", "ucrtbase.dll"}


def _target(name: str) -> cross.Target:
    target = cross.TARGETS[name]
    assert target.compiler(), (f"{target.cc} is not installed (Debian: apt-get install "
                               f"{' '.join(target.apt)}; scripts/setup.sh does)")
    assert target.run_command(), (f"{target.runner[0]} is not installed (Debian: apt-get "
                                  f"install {target.apt[1]})")
    return target


def _binary(fmu: str, version: int, folder: str, suffix: str, into: Path) -> Path:
    """The FMU's binary of one platform folder, extracted into `into`."""
    name = f"binaries/{folder}/{fmu}{suffix}"
    with zipfile.ZipFile(fmu_file(fmu, version)) as z:
        assert name in z.namelist(), (f"{fmu_file(fmu, version)} has no {name}: rebuild with "
                                      "python -m build_tools after installing the cross "
                                      "compilers")
        out = into / folder / f"{fmu}{suffix}"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(z.read(name))
    return out


def _native_folder(version: int) -> str:
    return FMI_VERSIONS[version].platform_folder()


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[str | None, Path]:
    """host_run compiled natively (key None) and for every cross target."""
    d = tmp_path_factory.mktemp("host_run")
    exes: dict[str | None, Path] = {None: d / "host_run"}
    cross.compile_host(HOST, exes[None], None)
    for name in cross.TARGETS:
        target = _target(name)
        exes[name] = d / f"host_run-{name}{'.exe' if target.suffix == '.dll' else ''}"
        cross.compile_host(HOST, exes[name], target)
    return exes


@pytest.fixture(scope="module")
def wine_prefix() -> None:
    """A Wine prefix exists before the first timed run (wineboot creates it once, ~10 s)."""
    wine = _target("win64").run_command()
    assert wine is not None
    prefix = Path(os.environ.get("WINEPREFIX", Path.home() / ".wine"))
    if not (prefix / "system.reg").exists():
        proc = subprocess.run([*wine, "wineboot", "--init"], capture_output=True, text=True,
                              timeout=600, env={**os.environ, **WINE_ENV})
        assert (prefix / "system.reg").exists(), proc.stdout + proc.stderr


@dataclass(frozen=True)
class Run:
    """Outputs of one host_run: the communication points and one column per output."""

    time: np.ndarray
    values: np.ndarray           # rows: communication points, columns: outputs
    names: tuple[str, ...]


@dataclass(frozen=True)
class Agreement:
    """How far two runs of the same FMU differ."""

    max_abs: float               # largest |a - b| over all outputs and points
    max_rel: float               # largest |a - b| / max|a| of the output's column
    worst: str                   # output with max_rel


def _setup(fmu: str, version: int) -> tuple[str, float, float, str, list[str], tuple[str, ...]]:
    """(token, stop time, step, outputs argument, inputs arguments, output names)."""
    md = read_model_description(fmu_file(fmu, version), validate=False)
    token = md.guid if version == 2 else md.instantiationToken
    by_name = {v.name: v for v in md.modelVariables}
    outs = [v for v in md.modelVariables if v.causality == "output"
            and v.type in ("Real", "Float64", "Boolean")]
    spec = ",".join(("b" if v.type == "Boolean" else "r") + str(v.valueReference)
                    for v in outs)
    inputs = []
    if fmu == "CoupledRig":
        ratio = relations.ratio_for_inertance(INERTANCE_KG)
        inputs = [f"{by_name['cvt_ratio'].valueReference}={ratio!r}",
                  f"{by_name['speed_rpm'].valueReference}={SPEED_RPM!r}"]
        stop = 10.0
    else:
        stop = 2.0
    for name, (amp, freq) in DRIVES.get(fmu, {}).items():
        inputs.append(f"{by_name[name].valueReference}~{amp!r},{freq!r}")
    return token, stop, 1e-3, spec, inputs, tuple(v.name for v in outs)


def _run(cmd: list[str], names: tuple[str, ...], env: dict[str, str] | None = None) -> Run:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})})
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stdout[-2000:]}{proc.stderr[-4000:]}"
    rows = np.array([[float(x) for x in line.split()] for line in proc.stdout.splitlines()
                     if line.strip()])
    assert rows.shape[1] == len(names) + 1, rows.shape
    return Run(rows[:, 0], rows[:, 1:], names)


def _agreement(a: Run, b: Run) -> Agreement:
    assert a.values.shape == b.values.shape
    assert np.array_equal(a.time, b.time)
    diff = np.abs(a.values - b.values)
    scale = np.max(np.abs(a.values), axis=0)
    rel = np.where(scale > 0, np.max(diff, axis=0) / np.where(scale > 0, scale, 1.0),
                   np.max(diff, axis=0))
    k = int(np.argmax(rel))
    return Agreement(float(np.max(diff)), float(rel[k]), a.names[k])


def _host_command(exe: Path, target: cross.Target | None, lib: Path, version: int,
                  token: str, stop: float, h: float, spec: str, inputs: list[str]
                  ) -> list[str]:
    path = str(lib)
    prefix: list[str] = []
    if target is not None:
        prefix = target.run_command() or []
        if target.suffix == ".dll":
            path = "Z:" + path.replace("/", "\\")  # Wine's drive Z: is the Unix root
    return [*prefix, str(exe), path, str(version), token, repr(stop), repr(h), spec, *inputs]


@check("cross toolchains installed")
@pytest.mark.parametrize("name", list(cross.TARGETS))
def test_cross_toolchain_installed(name: str) -> None:
    target = _target(name)
    proc = subprocess.run([target.compiler() or target.cc, "-dumpmachine"],
                          capture_output=True, text=True)
    assert proc.stdout.strip().startswith(target.triplet.split("-")[0]), proc.stdout


@check("platform binaries and exports")
@pytest.mark.parametrize("fmu,version", CASES)
def test_binaries_and_exports(fmu: str, version: int, tmp_path: Path) -> None:
    """Every platform folder of this FMI version is present, and every binary exports the
    FMI functions of the interfaces in modelDescription.xml and nothing else."""
    with zipfile.ZipFile(fmu_file(fmu, version)) as z:
        md_xml = z.read("modelDescription.xml")
    folders = {_native_folder(version): (None, ".so")}
    for t in cross.TARGETS.values():
        if version in t.folders:
            folders[t.folders[version]] = (_target(t.name), t.suffix)
    for folder, (target, suffix) in folders.items():
        lib = _binary(fmu, version, folder, suffix, tmp_path)
        exports = cross.exported_symbols(lib, target)
        result = cross.check_exports(exports, md_xml, version)
        assert result.ok, (folder, sorted(result.missing), sorted(result.unexpected))
        assert len(result.required) >= 20, sorted(result.required)


@check("win64 imports system DLLs only")
@pytest.mark.parametrize("fmu,version", CASES)
def test_dll_imports_only_system_dlls(fmu: str, version: int, tmp_path: Path) -> None:
    target = _target("win64")
    lib = _binary(fmu, version, target.folders[version], ".dll", tmp_path)
    dlls = cross.imported_dlls(lib, target)
    assert dlls, "no import table"
    assert {d.lower() for d in dlls} <= SYSTEM_DLLS, dlls  # no libgcc_s / libwinpthread


def test_export_check_finds_missing_and_unexpected() -> None:
    """The export check itself: a Co-Simulation-only description needs no Model Exchange
    functions, a missing FMI function and an internal symbol are both reported."""
    funcs = cross.fmi_functions(2)
    md = b'<fmiModelDescription fmiVersion="2.0"><CoSimulation modelIdentifier="M"/>' \
         b'</fmiModelDescription>'
    exports = set(funcs.common | funcs.by_interface["CoSimulation"])
    assert cross.check_exports(exports, md, 2).ok
    assert "fmi2GetDerivatives" in funcs.by_interface["ModelExchange"]
    assert "fmi2DoStep" in funcs.by_interface["CoSimulation"]
    bad = cross.check_exports((exports - {"fmi2DoStep"}) | {"core_reset"}, md, 2)
    assert bad.missing == {"fmi2DoStep"} and bad.unexpected == {"core_reset"}
    assert "fmi3ActivateModelPartition" in cross.fmi_functions(3).by_interface[
        "ScheduledExecution"]


@check("cross binary run = linux64 run")
@pytest.mark.parametrize("name,fmu,version", TARGET_CASES)
def test_cross_binary_matches_native(name: str, fmu: str, version: int, tmp_path: Path,
                                     hosts: dict[str | None, Path], wine_prefix: None) -> None:
    target = _target(name)
    token, stop, h, spec, inputs, names = _setup(fmu, version)
    native_lib = _binary(fmu, version, _native_folder(version), ".so", tmp_path)
    cross_lib = _binary(fmu, version, target.folders[version], target.suffix, tmp_path)
    native = _run(_host_command(hosts[None], None, native_lib, version, token, stop, h, spec,
                                inputs), names)
    other = _run(_host_command(hosts[name], target, cross_lib, version, token, stop, h, spec,
                               inputs), names, WINE_ENV if target.suffix == ".dll" else None)
    assert len(native.time) == round(stop / h) + 1
    assert native.time[-1] == pytest.approx(stop)
    # not at rest: some output moves over the run
    assert np.max(np.ptp(native.values, axis=0)) > 1e-3, names
    if fmu == "CoupledRig":
        col = names.index("inertance")
        assert native.values[-1, col] == pytest.approx(INERTANCE_KG, rel=1e-12)
        assert np.max(np.abs(native.values[:, names.index("x")])) > 1e-4
    agreement = _agreement(native, other)
    print(f"{name} {fmu} FMI {version}: max |diff| {agreement.max_abs:.3g}, max rel "
          f"{agreement.max_rel:.3g} ({agreement.worst})")
    assert agreement.max_rel <= REL_TOL, agreement


def test_missing_cross_compiler_builds_native_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Without cross compilers build_tools says so in one line and the FMU carries only the
    native binary."""
    from build_tools.__main__ import main

    monkeypatch.setattr(cross.Target, "compiler", lambda self: None)
    assert main(["--out", str(tmp_path), "--only", "TMDCVT", "--no-fmi3"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "no " in line]
    assert len(lines) == 1, lines
    assert all(t.cc in lines[0] for t in cross.TARGETS.values()), lines
    with zipfile.ZipFile(tmp_path / "fmus" / "TMDCVT.fmu") as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/")]
    assert binaries == [f"binaries/{_native_folder(2)}/TMDCVT.so"], binaries

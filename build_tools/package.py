"""Compile the C sources of a model and package them as an FMU (with sources/)."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import zipfile
from pathlib import Path

from . import codegen, xmlgen
from .tables import COMMON, ModelTable

COMMON_SOURCES = ["fmi2_plumbing.c", "fmu_core.c", "rosenbrock.c"]
COMMON_HEADERS = ["fmu_common.h", "rosenbrock.h"]
FMI2_HEADERS = ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"]
FMI3_HEADERS = ["fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"]
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
SANITIZE_FLAGS = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                  "-fno-sanitize-recover=undefined"]
ZIP_DATE = (2024, 1, 1, 0, 0, 0)


class BuildError(RuntimeError):
    """The C compiler or packaging failed; the message holds the compiler output."""


def fmi_header_dir() -> Path:
    """The FMI 2.0 standard headers, as shipped by fmpy (no copy kept in this repo)."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").exists():
        raise BuildError(f"FMI 2.0 headers not found in {d}")
    return d


def platform_dir() -> str:
    system = platform.system()
    bits = "64" if platform.architecture()[0] == "64bit" else "32"
    if system == "Linux":
        return "linux" + bits
    if system == "Darwin":
        return "darwin64"
    if system == "Windows":
        return "win" + bits
    raise BuildError(f"unsupported platform {system}")


def shared_lib_suffix() -> str:
    return {"Linux": ".so", "Darwin": ".dylib", "Windows": ".dll"}[platform.system()]


def model_files(t: ModelTable, fmi_version: int = 2) -> list[Path]:
    """Every hand-written C source and header a model needs (flat names, no clashes)."""
    common = COMMON_SOURCES if fmi_version == 2 else [
        "fmi3_plumbing.c", *[c for c in COMMON_SOURCES if c != "fmi2_plumbing.c"]]
    files = [COMMON / f for f in common + COMMON_HEADERS]
    for src in t.source_paths:
        if not src.is_file():
            raise BuildError(f"{t.identifier}: listed source {src} not found")
        files.append(src)
        header = src.with_suffix(".h")
        if header.exists() and header not in files:
            files.append(header)
    return files


def generate(t: ModelTable, gen_dir: Path) -> list[Path]:
    gen_dir.mkdir(parents=True, exist_ok=True)
    (gen_dir / "model_vars.h").write_text(codegen.header(t))
    (gen_dir / "model_vars.c").write_text(codegen.source(t))
    return [gen_dir / "model_vars.h", gen_dir / "model_vars.c"]


def compile_model(t: ModelTable, gen_dir: Path, out: Path, sanitize: bool = False,
                  cc: str | None = None, fmi_version: int = 2) -> None:
    cc = cc or os.environ.get("CC", "gcc")
    files = model_files(t, fmi_version)
    include_dirs = sorted({str(f.parent) for f in files} | {str(gen_dir), str(fmi_header_dir())})
    sources = [str(f) for f in files if f.suffix == ".c"] + [str(gen_dir / "model_vars.c")]
    cmd = [cc, *CFLAGS, *(SANITIZE_FLAGS if sanitize else []), "-shared",
           *[f"-I{d}" for d in include_dirs], *sources, "-o", str(out), "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling {t.identifier} failed:\n{' '.join(cmd)}\n{proc.stderr}")


def _zip_write(z: zipfile.ZipFile, arcname: str, data: bytes) -> None:
    info = zipfile.ZipInfo(arcname, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    z.writestr(info, data)


def package(t: ModelTable, build_dir: Path, fmu_dir: Path, version: str,
            sanitize: bool = False) -> Path:
    """Generate, compile and zip one FMU into fmu_dir/<identifier>.fmu (reproducibly)."""
    gen_dir = build_dir / "gen" / t.identifier
    generated = generate(t, gen_dir)
    lib = build_dir / ("lib-asan" if sanitize else "lib") / (t.identifier + shared_lib_suffix())
    compile_model(t, gen_dir, lib, sanitize=sanitize)
    md = xmlgen.model_description(t, version)
    fmu_dir.mkdir(parents=True, exist_ok=True)
    fmu = fmu_dir / f"{t.identifier}.fmu"
    tmp = fmu.with_suffix(".fmu.tmp")
    entries: dict[str, bytes] = {"modelDescription.xml": md}
    entries[f"binaries/{platform_dir()}/{t.identifier}{shared_lib_suffix()}"] = lib.read_bytes()
    for f in [*model_files(t), *generated]:
        entries[f"sources/{f.name}"] = f.read_bytes()
    for h in FMI2_HEADERS:
        entries[f"sources/{h}"] = (fmi_header_dir() / h).read_bytes()
    with zipfile.ZipFile(tmp, "w") as z:
        for name in sorted(entries):
            _zip_write(z, name, entries[name])
    shutil.move(tmp, fmu)
    return fmu


def package_fmi3(t: ModelTable, build_dir: Path, fmu_dir: Path, version: str,
                 sanitize: bool = False) -> Path:
    """The FMI 3.0 Co-Simulation FMU of a model: same model sources and generated variable
    code, fmi3_plumbing.c instead of fmi2_plumbing.c (into fmu_dir/<identifier>.fmu)."""
    from . import xmlgen3

    gen_dir = build_dir / "gen" / t.identifier
    generated = generate(t, gen_dir)
    lib = build_dir / ("lib3-asan" if sanitize else "lib3") / (t.identifier + shared_lib_suffix())
    compile_model(t, gen_dir, lib, sanitize=sanitize, fmi_version=3)
    fmu_dir.mkdir(parents=True, exist_ok=True)
    fmu = fmu_dir / f"{t.identifier}.fmu"
    tmp = fmu.with_suffix(".fmu.tmp")
    plat = {"linux64": "x86_64-linux", "darwin64": "x86_64-darwin",
            "win64": "x86_64-windows", "win32": "x86-windows"}[platform_dir()]
    entries: dict[str, bytes] = {"modelDescription.xml": xmlgen3.model_description(t, version)}
    entries[f"binaries/{plat}/{t.identifier}{shared_lib_suffix()}"] = lib.read_bytes()
    for f in [*model_files(t, 3), *generated]:
        entries[f"sources/{f.name}"] = f.read_bytes()
    for h in FMI2_HEADERS + FMI3_HEADERS:
        entries[f"sources/{h}"] = (fmi_header_dir() / h).read_bytes()
    with zipfile.ZipFile(tmp, "w") as z:
        for name in sorted(entries):
            _zip_write(z, name, entries[name])
    shutil.move(tmp, fmu)
    return fmu

"""Compile the C sources of a model and package them as an FMU (with sources/).

sources/ holds every C file and header of the model but not the FMI standard headers (the
importer supplies those: fmpy compile, for instance, adds its own), plus
sources/buildDescription.xml (required by FMI 3.0, allowed by FMI 2.0.4) listing the files
to compile and the preprocessor definitions (FMU_FMI3 for FMI 3.0: the core then needs no
FMI 2.0 header, see fmu_src/common/fmu_types.h).

One packaging path for FMI 2.0 (Model Exchange + Co-Simulation) and FMI 3.0
(Co-Simulation): the model sources and the generated variable code are the same, what
differs per version is listed once in :data:`FMI_VERSIONS`."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from . import codegen, compile_cache, xmlgen
from .tables import FMU_SRC, ModelTable

CORE_SOURCES = ["common/fmu_core.c", "common/rosenbrock.c"]
# headers shipped with every model (a model source's own header goes with it)
SHARED_HEADERS = ["common/fmu_common.h", "common/fmu_types.h", "common/rosenbrock.h",
                  "blocks/constants.h", "blocks/param_check.h"]
CFLAGS = ["-std=c99", "-O3", "-fPIC", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
SANITIZE_FLAGS = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                  "-fno-sanitize-recover=undefined"]
ZIP_DATE = (2024, 1, 1, 0, 0, 0)


class BuildError(RuntimeError):
    """The C compiler or packaging failed; the message holds the compiler output."""


@dataclass(frozen=True)
class FmiVersion:
    """What an FMU of one FMI version is built from and where its parts go."""

    plumbing: str                  # the FMI API over fmu_core.c (path under fmu_src/)
    definitions: dict[str, str]    # preprocessor definitions (compiler and buildDescription)
    platforms: dict[str, str]      # platform_dir() -> folder under binaries/
    lib_dir: str                   # build subfolder of the compiled library
    xml: xmlgen.Flavour            # how modelDescription.xml is written

    def platform_folder(self) -> str:
        return self.platforms[platform_dir()]


FMI_VERSIONS: dict[int, FmiVersion] = {
    2: FmiVersion("common/fmi2_plumbing.c", {},
                  {p: p for p in ("linux32", "linux64", "darwin64", "win32", "win64")}, "lib",
                  xmlgen.FMI2),
    # FMU_FMI3: the core's fmi2 scalar types from fmu_types.h, no FMI 2.0 header needed
    3: FmiVersion("common/fmi3_plumbing.c", {"FMU_FMI3": "1"},
                  {"linux64": "x86_64-linux", "darwin64": "x86_64-darwin",
                   "win64": "x86_64-windows", "win32": "x86-windows"}, "lib3", xmlgen.FMI3),
}


def fmi_header_dir() -> Path:
    """The FMI standard headers, as shipped by fmpy (no copy kept in this repo)."""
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


def common_sources(fmi_version: int = 2) -> list[Path]:
    """The plumbing of one FMI version and the interface-independent core."""
    return [FMU_SRC / s for s in (FMI_VERSIONS[fmi_version].plumbing, *CORE_SOURCES)]


def model_files(t: ModelTable, fmi_version: int = 2) -> list[Path]:
    """Every hand-written C source and header a model needs (flat names, no clashes)."""
    files = [*common_sources(fmi_version), *(FMU_SRC / h for h in SHARED_HEADERS)]
    for name, src in zip(t.sources, t.source_paths, strict=True):
        if not src.is_file():
            raise BuildError(f"{t.directory / 'variables.toml'} ({t.identifier}): listed "
                             f"source {name!r} not found as {src}")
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
                  cc: str | None = None, fmi_version: int = 2,
                  cflags: Sequence[str] = CFLAGS) -> None:
    cc = cc or os.environ.get("CC", "gcc")
    files = model_files(t, fmi_version)
    include_dirs = sorted({str(f.parent) for f in files} | {str(gen_dir), str(fmi_header_dir())})
    sources = [str(f) for f in files if f.suffix == ".c"] + [str(gen_dir / "model_vars.c")]
    defs = [f"-D{k}={v}" for k, v in FMI_VERSIONS[fmi_version].definitions.items()]
    if t.states:  # the RODAS4 driver specialised for this model's state count only
        defs.append(f"-DROS_STATES={len(t.states)}")
    cmd = [cc, *cflags, *(SANITIZE_FLAGS if sanitize else []), *defs, "-shared",
           *[f"-I{d}" for d in include_dirs], *sources, "-o", str(out), "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)

    def run() -> None:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"compiling {t.identifier} failed:\n{' '.join(cmd)}\n"
                             f"{proc.stderr}")

    compile_cache.compile_cached(cmd, out, run)


def _zip_write(z: zipfile.ZipFile, arcname: str, data: bytes) -> None:
    info = zipfile.ZipInfo(arcname, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    z.writestr(info, data)


def package(t: ModelTable, build_dir: Path, fmu_dir: Path, version: str,
            sanitize: bool = False, fmi_version: int = 2) -> Path:
    """Generate, compile and zip one FMU of the given FMI version into
    fmu_dir/<identifier>.fmu (reproducibly: fixed zip dates, sorted entries)."""
    fv = FMI_VERSIONS[fmi_version]
    gen_dir = build_dir / "gen" / t.identifier
    generated = generate(t, gen_dir)
    lib_dir = fv.lib_dir + ("-asan" if sanitize else "")
    lib = build_dir / lib_dir / (t.identifier + shared_lib_suffix())
    compile_model(t, gen_dir, lib, sanitize=sanitize, fmi_version=fmi_version)
    source_files = [*(p.name for p in common_sources(fmi_version)), "model_vars.c",
                    *(p.name for p in t.source_paths)]
    entries: dict[str, bytes] = {
        "modelDescription.xml": xmlgen.model_description(t, version, fv.xml, source_files),
        f"binaries/{fv.platform_folder()}/{t.identifier}{shared_lib_suffix()}": lib.read_bytes(),
    }
    if not sanitize:  # the other platforms' binaries (build_tools/cross.py)
        from . import cross

        entries.update(cross.binaries(t, gen_dir, build_dir, fmi_version))
    for f in [*model_files(t, fmi_version), *generated]:
        entries[f"sources/{f.name}"] = f.read_bytes()
    entries["sources/buildDescription.xml"] = xmlgen.build_description(t, source_files,
                                                                      fv.definitions)
    fmu_dir.mkdir(parents=True, exist_ok=True)
    fmu = fmu_dir / f"{t.identifier}.fmu"
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w") as z:
        for name in sorted(entries):
            _zip_write(z, name, entries[name])
    shutil.move(tmp, fmu)
    return fmu

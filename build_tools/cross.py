"""Cross builds of the FMU binaries: the same C sources compiled for the platforms other than
the build machine's, so that one FMU carries binaries for several importers.

Targets (:data:`TARGETS`):

- ``win64``: ``x86_64-w64-mingw32-gcc`` (Debian: gcc-mingw-w64-x86-64) into
  ``binaries/win64/`` (FMI 2.0) and ``binaries/x86_64-windows/`` (FMI 3.0). libgcc is linked
  statically, so the DLL imports only Windows system DLLs (KERNEL32.dll, msvcrt.dll);
  ``__USE_MINGW_ANSI_STDIO=1`` gives the C99 printf family (``%zu`` in the messages);
  ``--no-insert-timestamp`` and ``--disable-auto-image-base`` (no base address hashed from
  the output path) keep the DLL byte-identical between builds.
- ``aarch64-linux``: ``aarch64-linux-gnu-gcc`` (Debian: gcc-aarch64-linux-gnu) into
  ``binaries/aarch64-linux/`` (FMI 3.0 only: FMI 2.0 defines no folder name for it).

A target whose compiler is not on PATH is left out (:func:`missing_line` says so in one
line). Each target also names how an executable built for it runs on this machine (Wine,
qemu-user), which the compliance tests use to run the binaries (tests/compliance/
test_win64.py), and :func:`check_exports` compares a binary's exported symbols with the FMI
functions its modelDescription.xml implies."""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from . import package
from .tables import ModelTable

# the FMI headers' sections, in order, and the interface element each belongs to
_SECTIONS = {2: [("Common Functions", None),
                 ("Functions for FMI2 for Model Exchange", "ModelExchange"),
                 ("Functions for FMI2 for Co-Simulation", "CoSimulation")],
             3: [("Common Functions", None),
                 ("Functions for Model Exchange", "ModelExchange"),
                 ("Functions for Co-Simulation", "CoSimulation"),
                 ("Functions for Scheduled Execution", "ScheduledExecution")]}
_HEADERS = {2: "fmi2Functions.h", 3: "fmi3Functions.h"}


@dataclass(frozen=True)
class Target:
    """A platform the FMU binaries are cross-compiled for."""

    name: str                    # short name (build subfolder, messages)
    triplet: str                 # GNU toolchain prefix
    folders: dict[int, str]      # FMI version -> folder under binaries/
    suffix: str                  # shared library suffix
    flags: tuple[str, ...]       # compiler flags added to package.CFLAGS
    exe_flags: tuple[str, ...]   # compiler flags of an executable (host harness)
    exe_libs: tuple[str, ...]    # libraries an executable links (besides -lm)
    runner: tuple[str, ...]      # command prefix that runs an executable of this target here
    apt: tuple[str, ...]         # Debian packages of the compiler and the runner

    @property
    def cc(self) -> str:
        return f"{self.triplet}-gcc"

    def compiler(self) -> str | None:
        """Path of the cross compiler, or None if it is not installed."""
        return shutil.which(self.cc)

    def run_command(self) -> list[str] | None:
        """Command prefix that runs this target's executables on this machine, or None."""
        exe = shutil.which(self.runner[0])
        if exe is None and self.runner[0] == "wine64":
            # Debian's wine64 installs the loader outside PATH; `wine` dispatches to it
            exe = shutil.which("/usr/lib/wine/wine64") or shutil.which("wine")
        return None if exe is None else [exe, *self.runner[1:]]


TARGETS: dict[str, Target] = {
    "win64": Target(
        "win64", "x86_64-w64-mingw32", {2: "win64", 3: "x86_64-windows"}, ".dll",
        ("-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-s", "-Wl,--no-insert-timestamp",
         "-Wl,--disable-auto-image-base"),
        ("-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-Wl,--no-insert-timestamp"), (),
        ("wine64",), ("gcc-mingw-w64-x86-64", "wine64")),
    "aarch64-linux": Target(
        "aarch64-linux", "aarch64-linux-gnu", {3: "aarch64-linux"}, ".so",
        ("-s",), (), ("-ldl",),
        ("qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"), ("gcc-aarch64-linux-gnu", "qemu-user")),
}
# cross compiler flags that do not apply to a PE target
_NOT_FOR_WINDOWS = {"-fPIC"}


def available() -> list[Target]:
    """The targets whose cross compiler is installed."""
    return [t for t in TARGETS.values() if t.compiler() is not None]


def missing_line() -> str | None:
    """One line naming the cross compilers that are missing (None if every one is there)."""
    missing = [t for t in TARGETS.values() if t.compiler() is None]
    if not missing:
        return None
    names = ", ".join(f"{t.cc} ({t.name})" for t in missing)
    pkgs = " ".join(t.apt[0] for t in missing)
    return (f"build_tools: no {names}: FMUs carry no binaries for "
            f"{', '.join(t.name for t in missing)} (Debian: apt-get install {pkgs})")


def _cflags(target: Target) -> tuple[str, ...]:
    base = package.CFLAGS
    if target.suffix == ".dll":
        base = [f for f in base if f not in _NOT_FOR_WINDOWS]
    return (*base, *target.flags)


def compile_model(t: ModelTable, gen_dir: Path, out: Path, target: Target,
                  fmi_version: int = 2) -> None:
    """Cross-compile one model's binary for target (BuildError with the compiler output)."""
    cc = target.compiler()
    if cc is None:
        raise package.BuildError(f"{target.cc} not found on PATH (Debian: apt-get install "
                                 f"{target.apt[0]})")
    package.compile_model(t, gen_dir, out, cc=cc, fmi_version=fmi_version,
                          cflags=_cflags(target))


def binaries(t: ModelTable, gen_dir: Path, build_dir: Path,
             fmi_version: int) -> dict[str, bytes]:
    """binaries/<folder>/<identifier><suffix> -> bytes for every available target that has a
    folder for this FMI version (gen_dir: the model's generated sources)."""
    entries: dict[str, bytes] = {}
    for target in available():
        folder = target.folders.get(fmi_version)
        if folder is None or folder == package.FMI_VERSIONS[fmi_version].platform_folder():
            continue  # no folder for this version, or the native build already fills it
        lib = (build_dir / f"{package.FMI_VERSIONS[fmi_version].lib_dir}-{target.name}"
               / f"{t.identifier}{target.suffix}")
        compile_model(t, gen_dir, lib, target, fmi_version)
        entries[f"binaries/{folder}/{t.identifier}{target.suffix}"] = lib.read_bytes()
    return entries


def compile_host(source: Path, out: Path, target: Target | None) -> None:
    """Compile a stand-alone host program (.ci/harness/host_run.c) with the FMI headers, for
    target or (None) natively."""
    if target is None:
        cc, flags, libs = shutil.which("gcc") or "gcc", (), ("-ldl",)
    else:
        found = target.compiler()
        if found is None:
            raise package.BuildError(f"{target.cc} not found on PATH")
        cc, flags, libs = found, target.exe_flags, target.exe_libs
    cmd = [cc, "-std=c99", "-O3", "-Wall", "-Wextra", "-Wpedantic", "-Werror", *flags,
           f"-I{package.fmi_header_dir()}", str(source), "-o", str(out), *libs, "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise package.BuildError(f"compiling {source.name} failed:\n{' '.join(cmd)}\n"
                                 f"{proc.stderr}")


# ---- what a binary exports and imports ----

def _objdump(target: Target | None) -> str:
    name = "objdump" if target is None else f"{target.triplet}-objdump"
    exe = shutil.which(name) or shutil.which("objdump")
    if exe is None:
        raise package.BuildError(f"{name} not found on PATH (Debian: binutils)")
    return exe


def _objdump_output(lib: Path, target: Target | None, flag: str) -> str:
    proc = subprocess.run([_objdump(target), flag, str(lib)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise package.BuildError(f"objdump {flag} {lib} failed: {proc.stderr.strip()}")
    return proc.stdout


def exported_symbols(lib: Path, target: Target | None = None) -> set[str]:
    """Names a shared library exports: the PE export table of a DLL, the defined dynamic
    symbols of an ELF shared object."""
    if lib.suffix == ".dll":
        text = _objdump_output(lib, target, "-p")
        table = text.split("[Ordinal/Name Pointer] Table", 1)
        if len(table) < 2:
            return set()
        names = set()
        for line in table[1].splitlines()[1:]:
            m = re.match(r"\s*\[\s*\d+\]\s+(\S+)", line)
            if not m:
                break
            names.add(m.group(1))
        return names
    text = _objdump_output(lib, target, "-T")
    # "<addr> g    DF .text  <size>  Base  name": defined (not *UND*) global symbols
    return {f[-1] for f in (line.split() for line in text.splitlines())
            if len(f) >= 6 and f[1] in ("g", "w") and f[3] != "*UND*"
            and not f[-1].startswith("_")}


def imported_dlls(lib: Path, target: Target | None = None) -> list[str]:
    """The DLLs a PE binary imports (DLL Name entries of objdump -p)."""
    return re.findall(r"DLL Name:\s*(\S+)", _objdump_output(lib, target, "-p"))


@dataclass(frozen=True)
class FmiFunctions:
    """The FMI functions of one version, by section of the standard header."""

    common: frozenset[str]
    by_interface: dict[str, frozenset[str]]   # interface element -> its functions

    @property
    def all(self) -> frozenset[str]:
        return self.common.union(*self.by_interface.values())


def fmi_functions(fmi_version: int) -> FmiFunctions:
    """The functions the FMI standard header of fmi_version declares, grouped by its
    section comments (common, Model Exchange, Co-Simulation, Scheduled Execution)."""
    text = (package.fmi_header_dir() / _HEADERS[fmi_version]).read_text()
    sections = _SECTIONS[fmi_version]
    # each section opens with its title on the line before the closing "*****/" of a banner;
    # the header has the banners twice (name macros, then declarations): the last one counts
    starts = []
    for title, _ in sections:
        banners = list(re.finditer(rf"^{re.escape(title)}\s*\n\*+/", text, re.M))
        if not banners:
            raise package.BuildError(f"no section {title!r} in {_HEADERS[fmi_version]}")
        starts.append(banners[-1].start())
    groups: list[frozenset[str]] = []
    for k, start in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else len(text)
        groups.append(frozenset(re.findall(rf"FMI{fmi_version}_Export\s+\w+TYPE\s+(\w+)\s*;",
                                           text[start:end])))
    if not groups[0]:
        raise package.BuildError(f"no functions found in {_HEADERS[fmi_version]}")
    return FmiFunctions(groups[0], {iface: g for (_, iface), g in zip(sections[1:], groups[1:],
                                                                     strict=True)})


@dataclass(frozen=True)
class ExportCheck:
    """Exported symbols of a binary against its modelDescription.xml."""

    required: frozenset[str]     # common functions + those of every interface declared
    missing: frozenset[str]      # required but not exported
    unexpected: frozenset[str]   # exported but no FMI function of that version

    @property
    def ok(self) -> bool:
        return not self.missing and not self.unexpected


def check_exports(exports: set[str], model_description: bytes, fmi_version: int
                  ) -> ExportCheck:
    """Every function of the common API and of each interface element (ModelExchange,
    CoSimulation, ScheduledExecution) in model_description must be exported; any other
    export must be an FMI function of that version."""
    root = ET.fromstring(model_description)
    funcs = fmi_functions(fmi_version)
    required = set(funcs.common)
    for iface, names in funcs.by_interface.items():
        if root.find(iface) is not None:
            required |= names
    return ExportCheck(frozenset(required), frozenset(required - exports),
                       frozenset(exports - funcs.all))

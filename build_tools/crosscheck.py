"""Export the FMUs in the layout of the public FMI cross-check repository
(github:modelica/fmi-cross-check, FMI-CROSS-CHECK-RULES.md, rules 4.1):

    fmus/2.0/{cs,me}/<platform>/<tool>/<version>/<model>/
        <model>.fmu         the FMU as built (one FMU serves both interface types)
        <model>_ref.opt     StartTime, StopTime, StepSize, RelTol (+ OutputIntervalLength)
        <model>_in.csv      input signals (every input of the model), linearly interpolated
        <model>_ref.csv     reference result: fmpy simulating the FMU with the .opt settings
        <model>_cc.sh       the FMI Compliance Checker command line (rule 9.1.2)
        <model>_cc.log      its log and <model>_cc.csv its result, where fmuCheck is given
                            (in the folder of the platform this machine runs)
        ReadMe.txt          what the files are and how they were made
    results/2.0/{cs,me}/<platform>/FMPy/<fmpy version>/<tool>/<version>/<model>/
        passed | failed     the import record (rule 9.2.3): fmpy re-simulates the exported
                            FMU from the exported files only and compares with _ref.csv
                            (fmpy.cross_check.validate_result)
        <model>_out.csv     that result (optional in rules 4.1, read by fmpy's validator)
        ReadMe.txt

The rules define FMI versions 1.0 and 2.0 only, so the FMI 3.0 variants are not exported.
Every CSV follows the rules' Appendix B (quoted names, time first, < 1 MB).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TOOL_NAME = "tmd-cvt"
PLATFORMS = ("c-code", "darwin64", "linux32", "linux64", "win32", "win64")
FMI_TYPES = {"cs": "CoSimulation", "me": "ModelExchange"}
MAX_CSV_BYTES = 1_000_000
MAX_REF_VARIABLES = 10       # the rules recommend at most 10 variables in _ref.csv
RIG_HZ = 205.0 / 60.0        # crank frequency of the inputs: near the rig's resonance


@dataclass(frozen=True)
class RefOptions:
    """The <model>_ref.opt of one interface type."""

    start_time: float
    stop_time: float
    step_size: float          # CS: communication step; ME: 0 (variable-step solver)
    rel_tol: float
    output_interval: float

    def text(self) -> str:
        return (f"StartTime, {self.start_time!r}\nStopTime, {self.stop_time!r}\n"
                f"StepSize, {self.step_size!r}\nRelTol, {self.rel_tol!r}\n"
                f"OutputIntervalLength, {self.output_interval!r}\n")


OPTIONS = {"cs": RefOptions(0.0, 10.0, 0.01, 1e-6, 0.01),
           "me": RefOptions(0.0, 10.0, 0.0, 1e-6, 0.01)}

Signal = Callable[[np.ndarray], np.ndarray]


def _ramp(a: float, b: float, t_end: float) -> Signal:
    return lambda t: a + (b - a) * np.clip(t / t_end, 0.0, 1.0)


def _sine(amplitude: float, hz: float) -> Signal:
    return lambda t: amplitude * np.sin(2.0 * math.pi * hz * t)


# input signals per model (an input not listed is held at its start value)
INPUTS: dict[str, dict[str, Signal]] = {
    "TMDCVT": {"cvt_ratio": _ramp(1.0, 1.6, 10.0), "base_acceleration": _sine(2.0, RIG_HZ)},
    "MainStructure": {"tmd_force": _sine(5.0, RIG_HZ)},
    "CoupledRig": {"cvt_ratio": _ramp(1.0, 1.6, 10.0)},
    "RigEffects": {"cvt_ratio": _ramp(1.0, 1.6, 10.0)},
    "CVTController": {"main_displacement": _sine(0.01, RIG_HZ)},
}


@dataclass(frozen=True)
class ModelExport:
    """One exported model directory and its import record."""

    model: str
    fmi_type: str               # "cs" or "me"
    platform: str
    directory: Path             # fmus/2.0/<type>/<platform>/<tool>/<version>/<model>
    result_directory: Path      # results/2.0/<type>/<platform>/FMPy/.../<model>
    inputs: tuple[str, ...]
    reference_variables: tuple[str, ...]
    reference_bytes: int
    compliance_errors: int | None   # [ERROR]/[FATAL] lines of fmuCheck; None: not run
    import_problem: str | None      # None: the import passed


@dataclass(frozen=True)
class CrossCheckExport:
    root: Path
    models: tuple[ModelExport, ...]


def _csv(path: Path, names: list[str], columns: list[np.ndarray]) -> int:
    lines = [",".join(f'"{n}"' for n in names)]
    for row in zip(*columns, strict=True):
        lines.append(",".join(repr(float(x)) for x in row))
    path.write_text("\n".join(lines) + "\n")
    size = path.stat().st_size
    if size >= MAX_CSV_BYTES:
        raise ValueError(f"{path.name}: {size} bytes, the cross-check rules allow < 1 MB")
    return size


def _platforms(fmu: Path) -> list[str]:
    with zipfile.ZipFile(fmu) as z:
        found = {n.split("/")[1] for n in z.namelist()
                 if n.startswith("binaries/") and n.count("/") >= 2}
    return [p for p in PLATFORMS if p in found]


def _input_table(md, opts: RefOptions) -> np.ndarray | None:
    """Every input of the model sampled at the output interval (structured array)."""
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    if not inputs:
        return None
    t = np.linspace(opts.start_time, opts.stop_time,
                    round((opts.stop_time - opts.start_time) / opts.output_interval) + 1)
    signals = INPUTS.get(md.modelName, {})
    table = np.zeros(len(t), dtype=[("time", float)] + [(v.name, float) for v in inputs])
    table["time"] = t
    for v in inputs:
        f = signals.get(v.name)
        table[v.name] = f(t) if f else float(v.start)
    return table


def _reference_variables(md) -> list[str]:
    outs = [v.name for v in md.modelVariables
            if v.causality == "output" and v.type in ("Real", "Boolean")]
    return outs[:MAX_REF_VARIABLES]


def on_grid(res: np.ndarray, opts: RefOptions) -> np.ndarray:
    """The rows of a result at the output grid, the last one of each time: fmpy adds rows
    at every event (CVTController's samples in Model Exchange), which would make
    _ref.csv larger than the rules allow."""
    t = res["time"]
    k = np.round((t - opts.start_time) / opts.output_interval)
    on = np.abs(t - (opts.start_time + k * opts.output_interval)) <= 1e-9 * max(
        1.0, abs(opts.stop_time))
    last = np.append(t[1:] != t[:-1], True)
    return res[on & last]


def simulate(fmu: Path, fmi_type: str, opts: RefOptions, inputs: np.ndarray | None,
             outputs: list[str]) -> np.ndarray:
    """fmpy simulation of the FMU with the .opt settings: CS with the communication step
    StepSize, ME with CVode at RelTol; the rows at OutputIntervalLength."""
    from fmpy import simulate_fmu

    kw: dict = dict(fmi_type=FMI_TYPES[fmi_type], start_time=opts.start_time,
                    stop_time=opts.stop_time, output=outputs, input=inputs)
    if fmi_type == "cs":
        kw["output_interval"] = opts.step_size
    else:
        kw.update(solver="CVode", relative_tolerance=opts.rel_tol,
                  output_interval=opts.output_interval)
    return on_grid(simulate_fmu(str(fmu), **kw), opts)


def _host_platform() -> str:
    from .package import platform_dir

    return platform_dir()


def _fmucheck_args(model: str, fmi_type: str, opts: RefOptions, has_inputs: bool) -> list[str]:
    """The FMI Compliance Checker arguments of rule 9.1.2, run in the model's folder."""
    h = opts.step_size if fmi_type == "cs" else 1e-4      # ME: forward Euler step
    return ["-k", fmi_type, "-s", repr(opts.stop_time), "-h", repr(h), "-n", "1000",
            "-l", "3", *(["-i", f"{model}_in.csv"] if has_inputs else []),
            "-o", f"{model}_cc.csv", "-e", f"{model}_cc.log", f"{model}.fmu"]


def _fmucheck(exe: str, d: Path, model: str, args: list[str]) -> int:
    """Run the FMI Compliance Checker in d; the number of [ERROR]/[FATAL] lines (it exits
    0 even when it reports errors)."""
    tmp = d / "_cc_unzip"
    tmp.mkdir()
    try:
        proc = subprocess.run([exe, "-t", str(tmp), *args], cwd=d, capture_output=True,
                              text=True, timeout=900)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    log = d / f"{model}_cc.log"
    text = proc.stdout + proc.stderr + (log.read_text() if log.exists() else "")
    return sum(1 for line in text.splitlines() if "[ERROR]" in line or "[FATAL]" in line)


def _readme(model: str, fmi_type: str, platform: str, description: str, opts: RefOptions,
            inputs: list[str], refs: list[str], cc_errors: int | None, version: str) -> str:
    import fmpy

    host = _host_platform()
    if cc_errors is not None:
        cc = f"run, {cc_errors} error(s): {model}_cc.sh, {model}_cc.log, {model}_cc.csv"
    elif platform != host:
        cc = (f"run on {host} only (the same FMU file, in the {host} folder); "
              f"{model}_cc.sh is the command")
    else:
        cc = f"not run by the export ({model}_cc.sh is the command)"
    how = (f"co-simulation with communication step {opts.step_size:g} s" if fmi_type == "cs"
           else f"model exchange with CVode, relative tolerance {opts.rel_tol:g}")
    return (f"{model} ({TOOL_NAME} {version}, FMI 2.0 {FMI_TYPES[fmi_type]})\n\n"
            f"{description}\n\n"
            f"{model}_ref.csv: FMPy {fmpy.__version__} on {host} simulating {model}.fmu by "
            f"{how}, "
            f"{opts.start_time:g} s to {opts.stop_time:g} s, results every "
            f"{opts.output_interval:g} s; variables: {', '.join(refs)}.\n"
            f"{model}_in.csv: " + (f"the inputs {', '.join(inputs)}, to be linearly "
                                   "interpolated." if inputs else "none (no inputs).") + "\n"
            f"Parameters: the start values of modelDescription.xml.\n"
            f"FMI Compliance Checker: {cc}.\n")


def export(fmu_dir: Path, out: Path, version: str, fmucheck: str | None = None,
           models: list[str] | None = None,
           options: dict[str, RefOptions] | None = None) -> CrossCheckExport:
    """Write the cross-check layout of the FMI 2.0 FMUs in fmu_dir (build/fmus) under out.

    fmucheck: path of the FMI Compliance Checker executable (its logs are written when
    given); models: identifiers to export (default: every FMU in fmu_dir); options: the
    _ref.opt per interface type (default :data:`OPTIONS`)."""
    import fmpy
    from fmpy import read_model_description
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import read_csv
    from fmpy.util import read_ref_opt_file

    options = options or OPTIONS
    fmus = sorted(fmu_dir.glob("*.fmu"))
    if models is not None:
        fmus = [f for f in fmus if f.stem in models]
        missing = set(models) - {f.stem for f in fmus}
        if missing:
            raise ValueError(f"models: no FMU {', '.join(sorted(missing))} in {fmu_dir}")
    if not fmus:
        raise ValueError(f"fmu_dir: no FMU in {fmu_dir}")
    done: list[ModelExport] = []
    for fmu in fmus:
        md = read_model_description(str(fmu))
        if md.fmiVersion != "2.0":
            raise ValueError(f"{fmu}: fmiVersion {md.fmiVersion}, the cross-check layout "
                             "takes FMI 2.0 here")
        model = fmu.stem
        refs = _reference_variables(md)
        for fmi_type, opts in options.items():
            for platform in _platforms(fmu):
                d = out / "fmus" / "2.0" / fmi_type / platform / TOOL_NAME / version / model
                if d.exists():
                    shutil.rmtree(d)
                d.mkdir(parents=True)
                shutil.copyfile(fmu, d / f"{model}.fmu")
                (d / f"{model}_ref.opt").write_text(opts.text())
                table = _input_table(md, opts)
                inputs = list(table.dtype.names[1:]) if table is not None else []
                if table is not None:
                    _csv(d / f"{model}_in.csv", ["time", *inputs],
                         [table[n] for n in table.dtype.names])
                res = simulate(d / f"{model}.fmu", fmi_type, opts, table, refs)
                size = _csv(d / f"{model}_ref.csv", ["time", *refs],
                            [res["time"], *(res[n] for n in refs)])
                args = _fmucheck_args(model, fmi_type, opts, table is not None)
                (d / f"{model}_cc.sh").write_text(
                    "#!/bin/sh\n# FMI Compliance Checker, run in this folder\n"
                    f"fmuCheck.{platform} " + " ".join(args) + "\n")
                cc = (_fmucheck(fmucheck, d, model, args)
                      if fmucheck and platform == _host_platform() else None)
                (d / "ReadMe.txt").write_text(_readme(model, fmi_type, platform,
                                                      md.description or "", opts, inputs,
                                                      refs, cc, version))
                # the import record: fmpy from the exported files only
                r = (out / "results" / "2.0" / fmi_type / platform / "FMPy" /
                     fmpy.__version__ / TOOL_NAME / version / model)
                if r.exists():
                    shutil.rmtree(r)
                r.mkdir(parents=True)
                opt = read_ref_opt_file(str(d / f"{model}_ref.opt"))
                got_opts = RefOptions(opt["StartTime"], opt["StopTime"], opt["StepSize"],
                                      opt["RelTol"], opt.get("OutputIntervalLength",
                                                             opts.output_interval))
                inp = read_csv(str(d / f"{model}_in.csv")) if inputs else None
                reference = read_csv(str(d / f"{model}_ref.csv"))
                try:
                    got = simulate(d / f"{model}.fmu", fmi_type, got_opts, inp,
                                   list(reference.dtype.names[1:]))
                    problem = validate_result(got, reference, got_opts.start_time,
                                              got_opts.stop_time)
                    _csv(r / f"{model}_out.csv", list(got.dtype.names),
                         [got[n] for n in got.dtype.names])
                except Exception as exc:  # a failed import is recorded, not raised
                    problem = f"simulation failed: {exc}"
                (r / ("failed" if problem else "passed")).write_text("")
                (r / "ReadMe.txt").write_text(
                    f"FMPy {fmpy.__version__} imported {model}.fmu ({FMI_TYPES[fmi_type]}) "
                    f"with {model}_ref.opt" + (f" and {model}_in.csv" if inputs else "") +
                    f" and compared the result with {model}_ref.csv "
                    "(fmpy.cross_check.validate_result): " + (problem or "passed") + "\n")
                done.append(ModelExport(model, fmi_type, platform, d, r, tuple(inputs),
                                        tuple(refs), size, cc, problem))
    return CrossCheckExport(out, tuple(done))

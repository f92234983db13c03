"""Third-party importers used by the compliance suite: libcosim (libcosimpy) running the
MainStructure + TMDCVT pair from its API or from build/CoupledRig.ssp, and the reference
steady-state amplitude of the same setting from CoupledRig (no co-simulation error)."""

from __future__ import annotations

import numpy as np

from pyfmu_wrapper import fmus

NS = 1_000_000_000


def libcosim_quiet() -> None:
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)


def _amplitude(t: np.ndarray, x: np.ndarray, window: float) -> float:
    sel = t >= t[-1] - window
    return float(0.5 * (x[sel].max() - x[sel].min()))


def libcosim_pair(structure_fmu: str, tmd_fmu: str, speed_rpm: float, cvt_ratio: float,
                  t_end: float, h: float, window: float) -> float:
    """Steady-state amplitude of x with libcosim's fixed-step Jacobi master (API)."""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    for path in (structure_fmu, tmd_fmu):
        if read_model_description(path, validate=False).fmiVersion.startswith("3"):
            raise ValueError(f"{path} is an FMI 3.0 FMU: libcosim supports FMI 1.0/2.0 only "
                             "(it returns a null slave and then crashes)")
    libcosim_quiet()
    ex = CosimExecution.from_step_size(step_size=int(round(h * NS)))
    s = ex.add_local_slave(CosimLocalSlave(fmu_path=structure_fmu, instance_name="structure"))
    d = ex.add_local_slave(CosimLocalSlave(fmu_path=tmd_fmu, instance_name="tmd"))
    for idx in (s, d):
        assert idx >= 0, "libcosim returned no slave"
    vs = {v.name.decode(): v.reference for v in ex.slave_variables(s)}
    vd = {v.name.decode(): v.reference for v in ex.slave_variables(d)}
    ex.connect_real_variables(s, vs["a"], d, vd["base_acceleration"])
    ex.connect_real_variables(d, vd["relative_force"], s, vs["tmd_force"])
    ex.real_initial_value(s, vs["speed_rpm"], speed_rpm)
    ex.real_initial_value(d, vd["cvt_ratio"], cvt_ratio)
    return _observe_x(ex, s, vs["x"], t_end, h, window)


def _observe_x(ex, s: int, vr_x: int, t_end: float, h: float,
               window: float) -> float:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    n = int(round(window / h))
    obs = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(obs)
    obs.start_time_series(s, vr_x, CosimVariableType.REAL)
    ex.simulate_until(int(round(t_end * NS)))
    total = int(round(t_end / h))
    step_numbers, times, values = obs.time_series_real_samples(
        s, vr_x, from_step=total - n + 1, sample_count=n)
    t = np.asarray(times, dtype=float) / NS
    return _amplitude(t, np.asarray(values, dtype=float), window)


def coupled_rig_amplitude(speed_rpm: float, cvt_ratio: float, t_end: float, window: float,
                          h: float = 1e-3) -> float:
    """Reference: CoupledRig (the exact coupling inside one FMU), plain doStep loop."""
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"speed_rpm": speed_rpm, "cvt_ratio": cvt_ratio})
        vr = inst.vr("x")
        n = int(round(t_end / h))
        keep = int(round(window / h))
        xs = np.empty(keep)
        for i in range(n):
            inst.fmu.doStep(i * h, h)
            if i >= n - keep:
                xs[i - (n - keep)] = inst.fmu.getReal([vr])[0]
        t = (np.arange(n - keep, n) + 1) * h
        return _amplitude(t, xs, window)


def libcosim_ssp(ssd_path: str, speed_rpm: float | None, t_end: float, h: float,
                 window: float) -> float:
    """Steady-state amplitude of structure.x with libcosim loading the SSP's .ssd."""
    from libcosimpy.CosimExecution import CosimExecution

    libcosim_quiet()
    ex = CosimExecution.from_ssp_file(ssd_path, step_size=int(round(h * NS)))
    s = ex.slave_index_from_instance_name("structure")
    assert s is not None, "libcosim did not create the structure component from the SSP"
    vs = {v.name.decode(): v.reference for v in ex.slave_variables(s)}
    if speed_rpm is not None:
        ex.real_initial_value(s, vs["speed_rpm"], speed_rpm)
    return _observe_x(ex, s, vs["x"], t_end, h, window)

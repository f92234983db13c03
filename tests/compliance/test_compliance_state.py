"""FMU state (get/set/free, serialize -> deserialize into a fresh instance -> bit-identical
replay) and many instances per process (interleaved and threaded) -> identical results."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from compliance_common import FMU_IDS, check, fmu_file

from pyfmu_wrapper import fmus

H = 1e-3
# fmpy's logger proxy keeps one global pointer to the last registered Python logger:
# keep every instance's callbacks alive so that pointer never dangles
_KEEP_ALIVE: list = []


def input_value(name: str, start: float, t: float) -> float:
    """A smooth input that keeps every input in its range and exercises the solver."""
    amp = {"cvt_ratio": 0.3, "base_acceleration": 2.0, "tmd_force": 40.0}.get(name, 0.0)
    return start + amp * math.sin(20.0 * t)


class Run:
    """One CS instance of an FMU in build/fmus with its inputs and outputs by name."""

    def __init__(self, fmu: str, x0: float = 0.0) -> None:
        self.inst = fmus.Instance(fmu_file(fmu), "CS")
        _KEEP_ALIVE.append(self.inst._callbacks)
        md = self.inst.info.md
        self.inputs = [(v.valueReference, v.name, float(v.start)) for v in md.modelVariables
                       if v.causality == "input" and v.type == "Real"]
        self.outputs = [v.valueReference for v in md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.states = [v.valueReference for v in md.modelVariables
                       if v.causality == "output" and v.initial == "exact"]
        self.inst.fmu.setupExperiment(startTime=0.0)
        if self.states:
            self.inst.fmu.setReal(self.states[:1], [x0])
        self.inst.fmu.enterInitializationMode()
        self.inst.fmu.exitInitializationMode()
        self.n = 0

    def step(self) -> list[float]:
        t = self.n * H
        for vr, name, start in self.inputs:
            self.inst.fmu.setReal([vr], [input_value(name, start, t)])
        self.inst.fmu.doStep(t, H)
        self.n += 1
        return self.inst.fmu.getReal(self.outputs)

    def run(self, n: int) -> np.ndarray:
        return np.array([self.step() for _ in range(n)])

    def free(self) -> None:
        self.inst.free()


@check("FMU state replay")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_serialized_state_replays_bit_identically(fmu: str) -> None:
    a = Run(fmu, x0=0.01)
    a.run(150)
    state = a.inst.fmu.getFMUstate()
    blob = a.inst.fmu.serializeFMUstate(state)
    n_at_state = a.n
    ref = a.run(200)
    # restore into the same instance from the in-memory state
    a.inst.fmu.setFMUstate(state)
    a.n = n_at_state
    again = a.run(200)
    a.inst.fmu.freeFMUstate(state)
    # a fresh instance that never ran: deserialize the bytes and replay
    b = Run(fmu)
    s2 = b.inst.fmu.deSerializeFMUstate(blob)
    b.inst.fmu.setFMUstate(s2)
    b.inst.fmu.freeFMUstate(s2)
    b.n = n_at_state
    replay = b.run(200)
    assert np.any(ref != ref[0]), "the outputs did not change: the replay would prove nothing"
    assert np.array_equal(ref.view(np.uint64), again.view(np.uint64))
    assert np.array_equal(ref.view(np.uint64), replay.view(np.uint64))
    # the serialized state is position independent: same bytes after a round trip
    s3 = b.inst.fmu.deSerializeFMUstate(blob)
    assert bytes(b.inst.fmu.serializeFMUstate(s3)) == bytes(blob)
    b.inst.fmu.freeFMUstate(s3)
    a.free()
    b.free()


@check("FMU state replay")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_corrupt_serialized_state_is_rejected(fmu: str) -> None:
    a = Run(fmu)
    blob = bytearray(a.inst.fmu.serializeFMUstate(a.inst.fmu.getFMUstate()))
    for bad in (bytes(blob[:-1]), bytes(len(blob)), bytes(b ^ 0xFF for b in blob[:8]) +
                bytes(blob[8:])):
        with pytest.raises(Exception, match="failed with status 3"):
            a.inst.fmu.deSerializeFMUstate(bad)
        assert a.inst.messages and a.inst.messages[-1][0] == "error"
    a.free()


N_INSTANCES = 100
N_STEPS = 60


def _single_runs(fmu: str) -> list[np.ndarray]:
    out = []
    for i in range(N_INSTANCES):
        r = Run(fmu, x0=1e-3 * i)
        out.append(r.run(N_STEPS))
        r.free()
    return out


@check("100 instances")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_100_instances_interleaved_and_threaded(fmu: str) -> None:
    ref = _single_runs(fmu)
    assert not np.array_equal(ref[0], ref[-1]), "instances must differ to detect mix-ups"
    # interleaved: all alive at once, one step of each in turn
    runs = [Run(fmu, x0=1e-3 * i) for i in range(N_INSTANCES)]
    res: list[list[list[float]]] = [[] for _ in runs]
    for _ in range(N_STEPS):
        for i, r in enumerate(runs):
            res[i].append(r.step())
    for r in runs:
        r.free()
    for i in range(N_INSTANCES):
        assert np.array_equal(np.array(res[i]), ref[i]), f"interleaved instance {i} differs"
    # threaded: 4 threads, each stepping its share of the instances interleaved
    runs = [Run(fmu, x0=1e-3 * i) for i in range(N_INSTANCES)]
    out: dict[int, np.ndarray] = {}
    errors: list[BaseException] = []

    def worker(idx: list[int]) -> None:
        try:
            acc = {i: [] for i in idx}
            for _ in range(N_STEPS):
                for i in idx:
                    acc[i].append(runs[i].step())
            for i in idx:
                out[i] = np.array(acc[i])
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(list(range(k, N_INSTANCES, 4)),))
               for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for r in runs:
        r.free()
    assert not errors, errors
    for i in range(N_INSTANCES):
        assert np.array_equal(out[i], ref[i]), f"threaded instance {i} differs"

"""Close an attitude loop around sloshgen's Co-Simulation FMU in FMPy (docs/fmu.md, 'Closing the loop').

    python examples/fmu_closed_loop.py path/to/model.fmu [--rate 10] [--kp 2200 5500 5500] [--kd 3500 8800 8800]

The FMU is the open-loop plant: inputs T_e (body axes), outputs the direction cosines C and the
states (omega). This loop is written from docs/control.md alone, not with sloshgen's controller:
every 1 / rate seconds the attitude error e = vee(R - R^T) / sqrt(1 + tr R) of R = C (target: the
inertial axes) and the body rates give the PD moment u = -(kp e + kd omega), held until the next
sample. It prints the attitude error and the rates at the end.
"""

from __future__ import annotations

import argparse
import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def attitude_error(C: np.ndarray) -> np.ndarray:
    """docs/control.md: twice the vector part of the error quaternion of R = C_target^T C."""
    R = C  # the target is the inertial axes
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return v / np.sqrt(max(1.0 + np.trace(R), 1e-12))


def fly(fmu: str, stop: float, step: float, rate: float, kp, kd) -> dict[str, np.ndarray]:
    """Co-simulate ``fmu`` to ``stop`` with communication step ``step``, the PD law at ``rate`` Hz
    (its period a whole number of steps); the times, states' omega and the attitude errors."""
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    where = extract(fmu)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="plant")
    per = int(round(1.0 / (rate * step)))
    cs = [vr[f"C[{r},{c}]"] for c in range(3) for r in range(3)]  # FMI structured names, column-major
    om = [vr[f"omega[{k}]"] for k in range(3)]
    te = [vr[f"T_e[{k}]"] for k in range(3)]
    out: dict[str, list] = {"t": [], "omega": [], "e": [], "u": []}
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        n = int(round(stop / step))
        u = np.zeros(3)
        for j in range(n + 1):
            t = j * step
            C = np.array(slave.getReal(cs)).reshape(3, 3, order="F")
            w = np.array(slave.getReal(om))
            e = attitude_error(C)
            if j % per == 0:  # a sample: the new command, held until the next
                u = -(np.asarray(kp) * e + np.asarray(kd) * w)
                slave.setReal(te, list(u))
            out["t"].append(t)
            out["omega"].append(w)
            out["e"].append(e)
            out["u"].append(u.copy())
            if j < n:
                slave.doStep(currentCommunicationPoint=t, communicationStepSize=step)
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(where, ignore_errors=True)
    return {k: np.array(v) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmu")
    ap.add_argument("--stop", type=float, default=40.0)
    ap.add_argument("--step", type=float, default=0.02)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--kp", type=float, nargs=3, default=[2200.0, 5500.0, 5500.0])
    ap.add_argument("--kd", type=float, nargs=3, default=[3500.0, 8800.0, 8800.0])
    a = ap.parse_args()
    res = fly(a.fmu, a.stop, a.step, a.rate, a.kp, a.kd)
    print(f"t = {res['t'][-1]:g} s: attitude error {np.degrees(res['e'][-1])} deg, rates "
          f"{np.degrees(res['omega'][-1])} deg/s")


if __name__ == "__main__":
    main()

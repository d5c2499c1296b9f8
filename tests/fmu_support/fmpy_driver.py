"""Drive an occufit FMU with FMPy (an independent FMI importer) for tests/fmu_*.rs.

  fmpy_driver.py validate X.fmu                   -> JSON list of validation problems
  fmpy_driver.py simulate X.fmu PULSE.csv DT      -> CSV of simulate_fmu's result (input table = the pulse)
  fmpy_driver.py slave X.fmu STEPS.json           -> JSON list of outputs, one per step
  fmpy_driver.py couple X.fmu MODEL.json PULSE.csv H [no-left-limit] -> JSON {time: [relative angles, deg]}
STEPS.json: {"start": t0, "steps": [{"t": t, "set": {name: value}, "der": {name: d}, "h": h}, ...]};
per step: set inputs (and input derivatives), read every output at t, then doStep(t, h) if h > 0.
couple: a controller FMU drives the body of tests/serve_support/protocol_client.py (the chain
with passive joints) by classical RK4 with steps of at most H onto the pulse's samples (PULSE.csv:
time_s, accel_x_mps2, accel_y_mps2); each stage sets the inputs at its time and reads the
torques (doStep moves the FMU to the next stage time; a stage at the same time re-evaluates);
the stage at a step's end with the input left_limit = 1 (the law's left limit: at tp the low
gains), unless `no-left-limit`.
"""
import json
import sys

import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu


def main():
    cmd, fmu = sys.argv[1], sys.argv[2]
    if cmd == "validate":
        print(json.dumps([str(p) for p in validate_fmu(fmu)]))
    elif cmd == "simulate":
        data = np.genfromtxt(sys.argv[3], delimiter=",", names=True)
        names = [n for n in data.dtype.names if n != "time_s"]
        sig = np.array([tuple(row) for row in data[["time_s"] + names]], dtype=[("time", float)] + [(n, float) for n in names])
        dt = float(sys.argv[4])
        res = simulate_fmu(fmu, start_time=float(sig["time"][0]), stop_time=float(sig["time"][-1]), output_interval=dt, input=sig)
        print(",".join(res.dtype.names))
        for row in res:
            print(",".join(repr(float(v)) for v in row))
    elif cmd == "slave":
        spec = json.load(open(sys.argv[3]))
        md = read_model_description(fmu)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        d = extract(fmu)
        s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
        s.instantiate()
        s.setupExperiment(startTime=spec["start"])
        s.enterInitializationMode()
        first = spec["steps"][0]["set"]
        s.setReal([vr[n] for n in first], list(first.values()))
        s.exitInitializationMode()
        out = []
        for st in spec["steps"]:
            if st["set"]:
                s.setReal([vr[n] for n in st["set"]], list(st["set"].values()))
            if st.get("der"):
                s.setRealInputDerivatives([vr[n] for n in st["der"]], [1] * len(st["der"]), list(st["der"].values()))
            vals = s.getReal([vr[n] for n in outputs])
            out.append(dict(zip(outputs, vals)))
            if st["h"] > 0:
                s.doStep(currentCommunicationPoint=st["t"], communicationStepSize=st["h"])
        s.terminate()
        s.freeInstance()
        print(json.dumps(out))
    elif cmd == "couple":
        left = not (len(sys.argv) > 6 and sys.argv[6] == "no-left-limit")
        print(json.dumps(couple(fmu, sys.argv[3], sys.argv[4], float(sys.argv[5]), left)))
    else:
        raise SystemExit(f"unknown command {cmd}")


def couple(fmu, model_path, pulse_path, h_max, left=True):
    import math
    import os

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "serve_support"))
    from protocol_client import Body, read_csv

    model = json.load(open(model_path))
    pulse = read_csv(pulse_path)
    plane = model["plane"]
    names = [s["name"] for s in model["segments"]]
    body = Body(model)
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(fmu)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    ts = pulse["time_s"]
    ah = [pulse["accel_x_mps2"][i] if plane == "sagittal" else -pulse["accel_y_mps2"][i] for i in range(len(ts))]
    s.instantiate()
    s.setupExperiment(startTime=ts[0])
    s.enterInitializationMode()
    s.exitInitializationMode()
    clock = [ts[0]]
    in_names = ["accel_x_mps2", "accel_y_mps2"] + [n + "_angle_rad" for n in names] + [n + "_rate_radps" for n in names]
    out_vrs = [vr[n + "_joint_torque_nm"] for n in names]

    def f(t, a_h, phi, w, end=False):
        if t > clock[0]:
            s.doStep(currentCommunicationPoint=clock[0], communicationStepSize=t - clock[0])
            clock[0] = t
        acc = [a_h, 0.0] if plane == "sagittal" else [0.0, -a_h]
        # left_limit: 1 for the stage at a step's end (the law's limit from before it, the low
        # gains at tp), 0 otherwise (docs/fmu.md).
        flag = [1.0 if (end and left) else 0.0]
        s.setReal([vr[n] for n in in_names] + [vr["left_limit"]], acc + list(phi) + list(w) + flag)
        return body.accel(phi, w, a_h, s.getReal(out_vrs))

    tp = model["controller"]["onset_s"] + model["controller"]["reaction_time_s"]
    knots = sorted(set(ts[1:]) | ({tp} if ts[0] < tp <= ts[-1] else set()))
    phi, w, t = list(body.phi0), [0.0, 0.0], ts[0]
    out = {repr(ts[0]): [0.0, 0.0]}
    seg = 0
    for b in knots:
        while seg + 1 < len(ts) - 1 and ts[seg + 1] <= t:
            seg += 1
        t0, t1 = ts[seg], ts[seg + 1]
        a_lin = lambda x: ah[seg] + (ah[seg + 1] - ah[seg]) * (x - t0) / (t1 - t0)
        n = max(1, math.ceil((b - t) / h_max - 1e-9))
        h = (b - t) / n
        for k in range(n):
            end = b if k == n - 1 else t + h
            hh = end - t
            tm = t + 0.5 * hh
            k1 = f(t, a_lin(t), phi, w)
            p2 = [phi[i] + 0.5 * hh * w[i] for i in range(2)]
            w2 = [w[i] + 0.5 * hh * k1[i] for i in range(2)]
            k2 = f(tm, a_lin(tm), p2, w2)
            p3 = [phi[i] + 0.5 * hh * w2[i] for i in range(2)]
            w3 = [w[i] + 0.5 * hh * k2[i] for i in range(2)]
            k3 = f(tm, a_lin(tm), p3, w3)
            p4 = [phi[i] + hh * w3[i] for i in range(2)]
            w4 = [w[i] + hh * k3[i] for i in range(2)]
            k4 = f(end, a_lin(end), p4, w4, end=True)
            phi = [phi[i] + hh / 6 * (w[i] + 2 * w2[i] + 2 * w3[i] + w4[i]) for i in range(2)]
            w = [w[i] + hh / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(2)]
            t = end
        out[repr(b)] = [math.degrees(phi[i] - body.phi0[i]) for i in range(2)]
    s.terminate()
    s.freeInstance()
    return out


if __name__ == "__main__":
    main()

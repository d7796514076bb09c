"""The two FMUs of a design, connected by a master loop of our own over FMPy's FMU2Slave, on a
road record that `hmas simulate` wrote; the run must reproduce hmas's own run of the same
sampled loop (sampled.csv) to 1e-9 of each signal's RMS (SPEC section 18).

Per tick k (SPEC section 18): controller get u -> vehicle set u and q -> vehicle get the
outputs -> controller set its sensors -> doStep both. A controller with road preview also has
the inputs road_ahead_1, road_ahead_2, set with its sensors from the record's columns of the
same names (the road ahead of the front axle at that tick). Also checks:
- fmpy.validation.validate_fmu finds no problem in either FMU;
- the controller refuses a communication step other than its tick;
- the vehicle steps exactly at any step: two half steps per tick give the same outputs.

usage: python fmu_cosim.py CONTROLLER.fmu VEHICLE.fmu ROAD.csv SAMPLED.csv
Prints one JSON line with what it measured; exits 1 with the reasons when a check fails.
"""

import json
import shutil
import sys

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu


def open_fmu(path, name):
    md = read_model_description(path)
    unzipped = extract(path)
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipped,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    refs = {v.name: v.valueReference for v in md.modelVariables}
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    return md, s, refs, ins, outs, unzipped


def main():
    ctrl_path, veh_path, road_path, sampled_path = sys.argv[1:5]
    failures = []
    for p in (ctrl_path, veh_path):
        problems = validate_fmu(p)
        if problems:
            failures.append(f"{p}: validate_fmu: {problems}")

    cmd, ctrl, cref, c_in, c_out, d1 = open_fmu(ctrl_path, "controller")
    vmd, veh, vref, v_in, v_out, d2 = open_fmu(veh_path, "vehicle")
    half_md, half, _, _, _, d3 = open_fmu(veh_path, "vehicle_half_steps")
    dt = float(cmd.defaultExperiment.stepSize)
    if cmd.coSimulation.canHandleVariableCommunicationStepSize:
        failures.append("the controller FMU claims a variable step")

    with open(road_path) as f:
        road_cols = f.readline().strip().split(",")
    road = np.loadtxt(road_path, delimiter=",", skiprows=1, ndmin=2)
    with open(sampled_path) as f:
        header = f.readline().strip().split(",")[1:]
    ref = np.loadtxt(sampled_path, delimiter=",", skiprows=1, ndmin=2)[:, 1:]

    u_refs = [cref[n] for n in c_out]
    sensors = [n for n in c_in if not n.startswith("road_ahead_")]
    ahead = [n for n in c_in if n.startswith("road_ahead_")]
    y_refs = [cref[n] for n in sensors]
    a_refs = [cref[n] for n in ahead]
    a_cols = [road_cols.index(n) for n in ahead]
    vu = [vref[n] for n in c_out]
    vq = [vref[f"road_q{i}"] for i in range(1, 5)]
    vo = [vref[n] for n in v_out]
    sensor_of = [v_out.index(n) for n in sensors]
    got = np.empty((len(road), len(c_out) + len(v_out)))
    half_out = np.empty((len(road), len(v_out)))
    for k, row in enumerate(road):
        t = k * dt
        q = list(row[1:5])
        u = ctrl.getReal(u_refs)
        veh.setReal(vu + vq, list(u) + q)
        o = veh.getReal(vo)
        ctrl.setReal(y_refs, [o[i] for i in sensor_of])
        if ahead:
            ctrl.setReal(a_refs, [float(row[j]) for j in a_cols])
        got[k, : len(u)] = u
        got[k, len(u):] = o
        half.setReal(vu + vq, list(u) + q)
        half_out[k] = half.getReal(vo)
        ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        veh.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        half.doStep(currentCommunicationPoint=t, communicationStepSize=dt / 2)
        half.doStep(currentCommunicationPoint=t + dt / 2, communicationStepSize=dt / 2)

    names = list(c_out) + list(v_out)
    if names != header:
        failures.append(f"signals differ: FMUs {names}, sampled.csv {header}")
    worst = 0.0
    worst_half = 0.0
    for j, n in enumerate(names):
        rms = float(np.sqrt(np.mean(ref[:, j] ** 2)))
        err = float(np.max(np.abs(got[:, j] - ref[:, j])))
        rel = err / rms if rms > 0 else err
        worst = max(worst, rel)
        if rel > 1e-9:
            failures.append(f"{n}: the FMUs differ from hmas by {rel:.3e} of its RMS {rms:.6e}")
        if j >= len(c_out):
            e2 = float(np.max(np.abs(half_out[:, j - len(c_out)] - ref[:, j])))
            worst_half = max(worst_half, e2 / rms if rms > 0 else e2)
    if worst_half > 1e-9:
        failures.append(f"two half steps per tick differ from one by {worst_half:.3e} of the RMS")

    # Any other step is refused by the controller.
    refused = False
    try:
        ctrl.doStep(currentCommunicationPoint=len(road) * dt, communicationStepSize=2 * dt)
    except Exception:
        refused = True
    if not refused:
        failures.append("the controller FMU accepted a step of twice its tick")

    for s in (ctrl, veh, half):
        try:
            s.terminate()
        except Exception:
            pass
        s.freeInstance()
    for d in (d1, d2, d3):
        shutil.rmtree(d, ignore_errors=True)

    print(json.dumps({
        "ticks": len(road),
        "road_inputs": ahead,
        "dt": dt,
        "worst_relative_to_rms": worst,
        "half_steps_worst_relative_to_rms": worst_half,
        "other_step_refused": refused,
        "failures": failures,
    }))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

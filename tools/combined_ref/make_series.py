"""Synthetic combined (braking + steering) volunteer series made with the 2.5D reference.

Run from the repository root:  target/pyenv/bin/python tools/combined_ref/make_series.py [mismatched] [matched]
(no argument: both)

(a) volunteer_data/seriesB-combined50-mismatched/: 22 trials (11 subjects x 2), a body that is
    NOT occufit's surrogate: three segments (lower torso L4/L5-T12, upper torso T12-C7/T1,
    head-neck) scaled by each subject's mass and height, the planar (thesis) controller with an
    imperfect internal model, passive joints in both planes, a soft tilted backrest, two lateral
    bolsters with a gap, a three-point belt with slack, a 20 ms neural delay and a 30 ms
    activation lag. The torso channels are the projections of the line from L4/L5 to C7/T1
    (p_2 - p_0), the head channels those of the head-neck axis. Ground truth:
    tools/combined_ref/series_truth/seriesB-combined50-mismatched.json.
(b) tests/fixtures/combined_matched/: 8 trials of the two-segment surrogate itself (coupled
    controller, perfect internal model, perceived feedforward, no block), noise 0.2 deg; truth
    in truth.json beside dataset.json (for a recovery test: Tr within 5 ms, gains within 10 %).

Both in data-format.md's layout (dataset.json + one CSV per trial, 100 Hz, -0.5 .. 2.5 s).
The simulation reads the acceleration back from the written CSV (noise and rounding included),
so the data are exactly the response to what the file says.
"""
from __future__ import annotations

import copy
import json
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import model as R  # noqa: E402
import make_cases as MC  # noqa: E402

ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
SERIES_B = os.path.join(ROOT, "volunteer_data", "seriesB-combined50-mismatched")
TRUTH_B = os.path.join(HERE, "series_truth", "seriesB-combined50-mismatched.json")
MATCHED = os.path.join(ROOT, "tests", "fixtures", "combined_matched")
GEN_TOL = dict(method="DOP853", rtol=1e-9, atol=1e-11, max_step=5e-3)      # data with 0.25 deg noise
MATCHED_TOL = dict(method="DOP853", rtol=1e-11, atol=1e-13, max_step=2e-3)  # recovery test: the reference itself
COLUMNS = ["time_s", "accel_x_g", "accel_y_g", "torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"]


def times():
    return np.round(np.arange(-0.5, 2.5 + 1e-9, 0.01), 2)


def pulse(rng, ax_g, ay_g, t_on, hold, noise_g, ramp_x=0.25, ramp_y=0.35, lag_y=0.02, release=0.3):
    """0 until t_on, raised-cosine ramps to -ax_g (braking) and ay_g (lateral, sign included),
    held for `hold` s from t_on, released over `release` s; white noise noise_g."""
    t = times()
    sx = MC._smooth_step((t - t_on) / ramp_x) * (1.0 - MC._smooth_step((t - t_on - hold) / release))
    sy = MC._smooth_step((t - t_on - lag_y) / ramp_y) * (1.0 - MC._smooth_step((t - t_on - hold + 0.05) / release))
    return t, -ax_g * sx + noise_g * rng.standard_normal(t.size), ay_g * sy + noise_g * rng.standard_normal(t.size)


def write_trial(path, t, axg, ayg, ang):
    with open(path, "w") as f:
        f.write(",".join(COLUMNS) + "\n")
        for i in range(len(t)):
            cells = [f"{t[i]:.2f}", f"{axg[i]:.4f}", f"{ayg[i]:.4f}"]
            for k in COLUMNS[3:]:
                v = ang[k][i]
                cells.append("" if not np.isfinite(v) else f"{v:.3f}")
            f.write(",".join(cells) + "\n")


def read_accel(path):
    """time_s, accel_x_g, accel_y_g of a trial CSV, in s and m/s^2 (what a reader sees)."""
    import csv
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    h = rows[0]
    it, ix, iy = h.index("time_s"), h.index("accel_x_g"), h.index("accel_y_g")
    t = np.array([float(r[it]) for r in rows[1:]])
    return t, np.array([float(r[ix]) for r in rows[1:]]) * R.G0, np.array([float(r[iy]) for r in rows[1:]]) * R.G0


def proj(v):
    """Projected pitch and roll (deg) of vectors v (... x 3)."""
    return np.degrees(np.arctan2(v[..., 0], v[..., 2])), np.degrees(np.arctan2(-v[..., 1], v[..., 2]))


# ------------------------------------------------------------------------------------------------
# (a) the mismatched combined series
# ------------------------------------------------------------------------------------------------

SUBJECTS = [  # id, sex, mass kg, height cm, age, tension level
    ("S01", "M", 78.0, 181, 27, "average"), ("S02", "M", 84.5, 178, 35, "tense"), ("S03", "F", 61.0, 166, 29, "slack"),
    ("S04", "M", 91.0, 185, 42, "average"), ("S05", "M", 72.5, 174, 24, "slack"), ("S06", "F", 66.0, 170, 38, "tense"),
    ("S07", "M", 80.0, 183, 31, "average"), ("S08", "M", 95.5, 188, 45, "tense"), ("S09", "F", 58.5, 162, 26, "average"),
    ("S10", "M", 76.0, 176, 33, "slack"), ("S11", "M", 87.0, 180, 51, "average")]
LEVEL = {"slack": 0.45, "average": 1.0, "tense": 1.6}
# base gains (1/s^2, 1/s) per segment of the 3-segment plant: lower torso, upper torso, head-neck
BASE_SAG = [(30.0, 8.0, 80.0, 15.0), (40.0, 9.0, 100.0, 16.0), (40.0, 6.0, 100.0, 15.0)]
BASE_LAT = [(35.0, 9.0, 90.0, 16.0), (45.0, 10.0, 110.0, 17.0), (45.0, 7.0, 110.0, 16.0)]


def body(mass_kg, height_m, rng):
    """The three-segment body of a subject (extensions.md's scaling rule from 77 kg, 1.75 m) and
    its blocks; per-subject variation of the passive and contact numbers."""
    fm, fl = mass_kg / 77.0, height_m / 1.75
    fj = fm * fl * fl

    def seg(name, m, l, c, js, jl, ja, pitch):
        return dict(name=name, mass_kg=round(m * fm, 4), length_m=round(l * fl, 4), com_m=round(c * fl, 4),
                    inertia_kgm2=dict(sagittal=round(js * fj, 5), lateral=round(jl * fj, 5), axial=round(ja * fj, 5)),
                    initial_angle_deg=dict(pitch=pitch, roll=0.0))

    p_lo = round(float(rng.uniform(-10.0, -4.0)), 1)
    p_up = round(float(rng.uniform(-24.0, -16.0)), 1)
    p_hd = round(float(rng.uniform(-14.0, -6.0)), 1)
    segs = [seg("lower_torso", 14.3, 0.17, 0.09, 0.12, 0.10, 0.12, p_lo),
            seg("upper_torso", 17.42, 0.23, 0.12, 0.20, 0.17, 0.17, p_up),
            seg("head", 7.60, 0.25, 0.14, 0.050, 0.045, 0.035, p_hd)]
    v = lambda x, s=0.2: round(float(x * math.exp(s * rng.standard_normal())), 3)  # noqa: E731
    passive = [dict(joint="lower_torso", plane="sagittal", stiffness_nm_per_rad=v(120.0), cubic_nm_per_rad3=300.0, damping_nms_per_rad=v(8.0)),
               dict(joint="lower_torso", plane="lateral", stiffness_nm_per_rad=v(160.0), cubic_nm_per_rad3=300.0, damping_nms_per_rad=v(10.0)),
               dict(joint="upper_torso", plane="sagittal", stiffness_nm_per_rad=v(150.0), damping_nms_per_rad=v(8.0)),
               dict(joint="upper_torso", plane="lateral", stiffness_nm_per_rad=v(180.0), damping_nms_per_rad=v(10.0)),
               dict(joint="head", stiffness_nm_per_rad=v(8.0), cubic_nm_per_rad3=20.0, damping_nms_per_rad=v(0.5))]
    contacts = [dict(name="backrest", segment="upper_torso", at_m=round(0.12 * fl, 4), offset_x_m=round(-0.10 * fl, 4), toward=[-1.0, 0.0, -0.2],
                     gap_m=0.005, stiffness_n_per_m=v(8000.0), damping_ns_per_m=300.0),
                dict(name="bolster_left", segment="upper_torso", at_m=round(0.05 * fl, 4), offset_y_m=round(0.17 * fl, 4), toward=[0.0, 1.0, 0.0],
                     gap_m=round(float(rng.uniform(0.01, 0.02)), 4), stiffness_n_per_m=v(12000.0), damping_ns_per_m=300.0),
                dict(name="bolster_right", segment="upper_torso", at_m=round(0.05 * fl, 4), offset_y_m=round(-0.17 * fl, 4), toward=[0.0, -1.0, 0.0],
                     gap_m=round(float(rng.uniform(0.01, 0.02)), 4), stiffness_n_per_m=v(12000.0), damping_ns_per_m=300.0)]
    belt = dict(segment="upper_torso", at_m=round(0.17 * fl, 4), offset_x_m=round(0.10 * fl, 4), offset_y_m=round(0.05 * fl, 4),
                anchor_m=[round(-0.20 * fl, 4), round(0.20 * fl, 4), round(0.55 * fl, 4)], stiffness_n_per_m=25000.0,
                damping_ns_per_m=400.0, slack_m=0.02)
    # the internal model: the same chain with mass, com and inertias off by up to ~10-15 %
    internal = []
    for s in segs:
        internal.append(dict(name=s["name"], mass_kg=round(s["mass_kg"] * float(rng.uniform(0.9, 1.1)), 4), length_m=s["length_m"],
                             com_m=round(s["com_m"] * float(rng.uniform(0.92, 1.08)), 4),
                             inertia_kgm2={k: round(x * float(rng.uniform(0.85, 1.15)), 5) for k, x in s["inertia_kgm2"].items()}))
    return segs, internal, passive, contacts, belt


def gains(level, rng, scale=1.0):
    out = {}
    for plane, base in (("sagittal", BASE_SAG), ("lateral", BASE_LAT)):
        out[plane] = [dict(zip(("kp_low", "kd_low", "kp_high", "kd_high"),
                               (round(float(x * f * math.exp(0.15 * rng.standard_normal())), 2)
                                for x, f in zip(g, (LEVEL[level] * scale, math.sqrt(LEVEL[level] * scale)) * 2))))
                      for g in base]
    return out


def outputs_3seg(sim):
    """torso channel = the line from L4/L5 to C7/T1 (p_2 - p_0), head channel = the head axis."""
    m = sim.m
    n = m.n
    q, _ = sim.states()
    out = {}
    torso = np.empty((len(q), 3))
    head = np.empty((len(q), 3))
    for i, qq in enumerate(q):
        U, _, _, _ = R.axes(qq, n)
        torso[i] = m.ch.l[0] * U[0] + m.ch.l[1] * U[1]
        head[i] = U[2]
    for name, v in (("torso", torso), ("head", head)):
        p, r = proj(v)
        out[f"{name}_pitch_deg"] = p - p[0]
        out[f"{name}_roll_deg"] = r - r[0]
    return out


def make_mismatched():
    rng = np.random.default_rng(20240611)
    os.makedirs(SERIES_B, exist_ok=True)
    trials, truth = [], []
    signs = [1.0] * 22
    for i in (4, 9, 13, 17, 20):
        signs[i] = -1.0            # 5 of 22 turn right
    given = set(rng.choice(22, size=12, replace=False).tolist())
    gaps = {6: "head_pitch_deg", 11: "torso_roll_deg", 18: "head_roll_deg"}
    peaks = {k: 0.0 for k in COLUMNS[3:]}
    t_all = time.time()
    ti = 0
    for sid, sex, mass, hcm, age, level in SUBJECTS:
        srng = np.random.default_rng(rng.integers(1 << 31))
        segs, internal, passive, contacts, belt = body(mass, hcm / 100.0, srng)
        tr_subject = float(srng.uniform(0.095, 0.23))
        delay = round(float(srng.uniform(0.017, 0.023)), 4)
        lag = round(float(srng.uniform(0.025, 0.035)), 4)
        g1 = gains(level, srng)
        for rep in (1, 2):
            tid = f"V{ti + 1:02d}"
            awareness = "unaware" if rep == 1 else "anticipated"
            # an anticipated repetition: a little tenser and quicker
            g = g1 if rep == 1 else gains(level, srng, scale=1.2)
            tr = round(min(0.25, max(0.08, tr_subject + (0.0 if rep == 1 else -0.015) + float(srng.normal(0.0, 0.008)))), 4)
            ax_g = 0.6 * float(srng.uniform(0.85, 1.15))
            ay_g = signs[ti] * 0.85 * float(srng.uniform(0.85, 1.15))
            t_on = round(float(srng.uniform(0.0, 0.12)), 3)
            hold = float(srng.uniform(1.85, 2.05))
            t, axg, ayg = pulse(srng, ax_g, ay_g, t_on, hold, 0.01)
            path = os.path.join(SERIES_B, f"{tid}.csv")
            write_trial(path, t, axg, ayg, {k: np.zeros_like(t) for k in COLUMNS[3:]})   # acceleration first
            t, ax, ay = read_accel(path)
            mf = {"plane": "combined", "gravity_mps2": 9.81, "segments": segs, "internal_segments": internal,
                  "controller": {"feedforward": "perceived", "reaction_time_s": tr, "internal_model": "planar", "gains": g,
                                 "neural_delay_s": delay, "activation": {"activation_tau_s": lag}},
                  "passive": passive, "contacts": contacts, "belt": belt,
                  "subject": {"mass_kg": mass, "height_m": hcm / 100.0}}
            onset = round(t_on, 2) if ti in given else None
            if onset is not None:
                mf["controller"]["onset_s"] = onset
            t1 = time.time()
            sim = R.simulate(mf, t, ax, ay, **GEN_TOL)
            clean = outputs_3seg(sim)
            wall = time.time() - t1
            noisy = {}
            for k, v in clean.items():
                drift = float(srng.normal(0.0, 0.12)) * (t - t[0]) + 0.1 * float(srng.normal()) * np.sin(2 * math.pi * (t - t[0]) / float(srng.uniform(2.0, 4.0)))
                noisy[k] = v + float(srng.uniform(0.2, 0.3)) * srng.standard_normal(t.size) + drift
                peaks[k] = max(peaks[k], float(np.max(np.abs(v))))
            if ti in gaps:
                k = gaps[ti]
                a = int(np.searchsorted(t, t_on + float(srng.uniform(0.3, 0.9))))
                noisy[k][a:a + int(srng.integers(5, 12))] = np.nan
            write_trial(path, t, axg, ayg, noisy)
            tr_entry = {"id": tid, "file": f"{tid}.csv", "subject": {"id": sid, "sex": sex, "mass_kg": mass, "height_cm": hcm, "age_y": age},
                        "awareness": awareness, "trial": rep}
            if onset is not None:
                tr_entry["onset_s"] = onset
            trials.append(tr_entry)
            truth.append({"id": tid, "subject": sid, "tension_level": level, "lateral_direction": "left" if ay_g > 0 else "right",
                          "pulse": {"peak_ax_g": -ax_g, "peak_ay_g": ay_g, "start_s": t_on, "hold_s": hold, "noise_g": 0.01},
                          "onset_used_s": sim.t0, "onset_source": sim.onset_source, "tp_s": sim.tp_s,
                          "gap": gaps.get(ti), "peak_abs_clean_deg": {k: float(np.max(np.abs(v))) for k, v in clean.items()},
                          "events": len(sim.events), "model": mf})
            print(f"{tid} {sid} {level:7s} {awareness:11s} Tr {tr:.3f} ay {ay_g:+.2f} g onset {sim.t0:.2f} ({sim.onset_source}) "
                  f"peaks " + ", ".join(f"{k[:-4]} {truth[-1]['peak_abs_clean_deg'][k]:.1f}" for k in clean) + f" events {len(sim.events)} [{wall:.1f} s]", flush=True)
            ti += 1
    ds = {"name": "series-B combined braking + steering 50 km/h (synthetic, 3-segment plant)", "maneuver": "combined", "speed_kmh": 50,
          "restraint": "three_point", "seat": "reference with lateral supports (series B)", "trials": trials}
    MC.write_json(os.path.join(SERIES_B, "dataset.json"), ds)
    os.makedirs(os.path.dirname(TRUTH_B), exist_ok=True)
    MC.write_json(TRUTH_B, {
        "dataset": "volunteer_data/seriesB-combined50-mismatched",
        "made_by": "tools/combined_ref/make_series.py (tools/combined_ref/model.py, DOP853 rtol 1e-9)",
        "plant": "3 segments (lower_torso L4/L5-T12, upper_torso T12-C7/T1, head-neck) scaled by each subject's mass and height "
                 "(extensions.md's rule from 77 kg, 1.75 m); planar (thesis) controller with an imperfect internal model; passive "
                 "joints per plane; tilted soft backrest and two lateral bolsters with a gap; three-point belt with 20 mm slack; "
                 "neural delay ~20 ms; one activation lag ~30 ms; one Tr per trial",
        "channels": "torso_* = projections of p_2 - p_0 (L4/L5 to C7/T1), head_* = projections of the head-neck axis u_3; "
                    "pitch = atan2(v_x, v_z), roll = atan2(-v_y, v_z), changes from the first sample, deg",
        "noise": "white 0.2-0.3 deg per channel and trial, a linear drift (N(0, 0.12) deg/s) and a slow sinusoid (0.1 deg scale)",
        "gains": "per subject: base gains x level (slack 0.45, average 1.0, tense 1.6; kd by sqrt(level)) x lognormal(0.15); the "
                 "anticipated repetition redraws them at 1.2 x level and has Tr 15 ms shorter",
        "trials": truth})
    print(f"series B combined: {time.time() - t_all:.0f} s; peak |clean| per channel: {peaks}")
    return peaks


# ------------------------------------------------------------------------------------------------
# (b) the matched series (the surrogate itself)
# ------------------------------------------------------------------------------------------------

def make_matched():
    rng = np.random.default_rng(777)
    os.makedirs(MATCHED, exist_ok=True)
    trials, truth = [], []
    peaks = {k: 0.0 for k in COLUMNS[3:]}
    t_all = time.time()
    for i in range(8):
        tid = f"V{i + 1:02d}"
        lg = lambda lo, hi: round(float(math.exp(rng.uniform(math.log(lo), math.log(hi)))), 2)  # noqa: E731
        g = {plane: [dict(kp_low=lg(15, 50), kd_low=lg(4, 10), kp_high=lg(60, 200), kd_high=lg(12, 30)) for _ in range(2)]
             for plane in ("sagittal", "lateral")}
        tr = round(float(rng.uniform(0.10, 0.20)), 3)
        mf = MC.base_model(2)
        mf["controller"]["gains"] = g
        mf["controller"]["reaction_time_s"] = tr
        ay_sign = -1.0 if i in (3, 6) else 1.0
        t_on = round(float(rng.uniform(0.0, 0.1)), 3)
        t, axg, ayg = pulse(rng, 0.6 * float(rng.uniform(0.85, 1.15)), ay_sign * 0.85 * float(rng.uniform(0.85, 1.15)), t_on,
                            float(rng.uniform(1.85, 2.05)), 0.005, ramp_x=0.10, ramp_y=0.12, lag_y=0.0)
        path = os.path.join(MATCHED, f"{tid}.csv")
        write_trial(path, t, axg, ayg, {k: np.zeros_like(t) for k in COLUMNS[3:]})
        t, ax, ay = read_accel(path)
        onset = round(t_on, 2) if i % 2 == 0 else None
        if onset is not None:
            mf["controller"]["onset_s"] = onset
        sim = R.simulate(mf, t, ax, ay, **MATCHED_TOL)
        cols = sim.outputs()
        noisy = {}
        for k in COLUMNS[3:]:
            peaks[k] = max(peaks[k], float(np.max(np.abs(cols[k]))))
            noisy[k] = cols[k] + 0.2 * rng.standard_normal(t.size)
        write_trial(path, t, axg, ayg, noisy)
        e = {"id": tid, "file": f"{tid}.csv", "subject": {"id": f"M{i + 1:02d}"}, "awareness": "unaware", "trial": 1}
        if onset is not None:
            e["onset_s"] = onset
        trials.append(e)
        truth.append({"id": tid, "reaction_time_s": tr, "gains": g, "onset_used_s": sim.t0, "onset_source": sim.onset_source,
                      "tp_s": sim.tp_s, "peak_abs_clean_deg": {k: float(np.max(np.abs(cols[k]))) for k in COLUMNS[3:]}, "model": mf})
        print(f"matched {tid}: Tr {tr:.3f} onset {sim.t0:.2f} ({sim.onset_source}) peaks "
              + ", ".join(f"{k[:-4]} {truth[-1]['peak_abs_clean_deg'][k]:.2f}" for k in COLUMNS[3:]), flush=True)
    MC.write_json(os.path.join(MATCHED, "dataset.json"), {
        "name": "combined matched (synthetic: the two-segment surrogate, coupled controller)", "maneuver": "combined",
        "speed_kmh": 50, "restraint": "none", "seat": "none (no block)", "trials": trials})
    MC.write_json(os.path.join(MATCHED, "truth.json"), {
        "made_by": "tools/combined_ref/make_series.py (tools/combined_ref/model.py, DOP853 rtol 1e-11)",
        "plant": "tools/combined_ref/make_cases.py base_model(2): model.md's 50th-percentile two-segment surrogate in 2.5D, coupled "
                 "controller, perfect internal model, perceived feedforward, one Tr, no block; gains drawn log-uniformly per trial "
                 "and plane (kp_low 15-50, kd_low 4-10, kp_high 60-200, kd_high 12-30), Tr uniform 0.10-0.20 s; pulses with fast ramps (0.10 s braking, 0.12 s lateral) for a clear pre-tp deflection",
        "noise_deg": 0.2, "recovery_tolerance": {"reaction_time_s": 0.005, "gain_relative": 0.10},
        "onset": "trials with onset_s in dataset.json used it; the others the detected onset (max(|a_x|, |a_y|) >= 0.05 g for 20 ms)",
        "trials": truth})
    print(f"matched: {time.time() - t_all:.0f} s; peak |clean| per channel: {peaks}")
    return peaks


if __name__ == "__main__":
    which = sys.argv[1:] or ["mismatched", "matched"]
    if "matched" in which:
        make_matched()
    if "mismatched" in which:
        make_mismatched()

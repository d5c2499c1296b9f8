"""Synthetic combined (braking + steering) volunteer series made with the 2.5D reference.

Run from the repository root:
    target/pyenv/bin/python tools/combined_ref/make_series.py [mismatched] [matched]   (no argument: both)
    target/pyenv/bin/python tools/combined_ref/make_series.py coupled3 OUT_DIR          (the private series, (c))
    target/pyenv/bin/python tools/combined_ref/make_series.py verify TRUTH.json V01,V13 (accuracy of those trials)
    target/pyenv/bin/python tools/combined_ref/make_series.py try B|C3 0,5,12            (some trials into /tmp, to try numbers)

(a) volunteer_data/seriesB-combined50-mismatched/: 22 trials (11 subjects x 2), a body that is
    NOT occufit's surrogate: three segments (lower torso L4/L5-T12, upper torso T12-C7/T1,
    head-neck) scaled by each subject's mass and height, the planar (thesis) controller with an
    imperfect internal model (masses 8-22 % too small), passive joints in both planes, a soft
    tilted backrest, two soft lateral bolsters with a gap, a three-point belt with slack, a 20 ms
    neural delay and a 30 ms activation lag (CFG_B). The torso channels are the projections of
    the line from L4/L5 to C7/T1 (p_2 - p_0), the head channels those of the head-neck axis.
    Clean peaks of the order of the thesis' combined maneuver (section 4.3.3: torso pitch 6-8.3
    deg, torso roll ~10 deg within the volunteer corridors). Ground truth:
    tools/combined_ref/series_truth/seriesB-combined50-mismatched.json.
(b) tests/fixtures/combined_matched/: 8 trials of the two-segment surrogate itself (coupled
    controller, perfect internal model, perceived feedforward, no block), noise 0.2 deg; truth
    in truth.json beside dataset.json (for a recovery test: Tr within 5 ms, gains within 10 %).
(c) only when asked (`coupled3 OUT_DIR`): a private series, not shipped (CFG_C3): the same kind of
    three-segment body with the coupled (2.5D computed-torque) controller, an internal model with
    masses 15-25 % too small and inertias 15-25 % off, passive joints, a backrest, a three-point
    belt and no bolsters; other subjects and seed; truth in OUT_DIR_truth.json.

All in data-format.md's layout (dataset.json + one CSV per trial, 100 Hz, -0.5 .. 2.5 s).
The simulation reads the acceleration back from the written CSV (noise and rounding included),
so the data are exactly the response to what the file says. In (a) and (c) the body first
settles for PRE_ROLL_S at zero acceleration before the first sample (with an imperfect internal
model the initial posture is not quite an equilibrium); the angles are changes from the first
sample. Everything is seeded: a rerun writes the same bytes.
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
SUBJECTS_C3 = [  # the private coupled series: other subjects
    ("P01", "M", 82.0, 179, 30, "average"), ("P02", "F", 63.5, 168, 25, "slack"), ("P03", "M", 74.0, 177, 41, "tense"),
    ("P04", "M", 89.5, 186, 36, "average"), ("P05", "F", 56.0, 160, 33, "average"), ("P06", "M", 70.0, 172, 22, "slack"),
    ("P07", "M", 93.0, 190, 48, "tense"), ("P08", "F", 68.5, 171, 29, "tense"), ("P09", "M", 79.5, 182, 39, "slack"),
    ("P10", "M", 85.0, 175, 55, "average"), ("P11", "F", 60.0, 164, 44, "average")]
LEVEL = {"slack": 0.45, "average": 1.0, "tense": 1.6}

# Series B (shipped): the planar (thesis) controller; gains (kp_low, kd_low, kp_high, kd_high in 1/s^2, 1/s) per
# segment of the 3-segment plant: lower torso, upper torso, head-neck. The frontal kp_high are of the order of the
# thesis' table 4.10 (combined maneuver: torso kp_high,f 10, head 25); the lateral ones are lower than its 84-107
# (here soft bolsters, passive joints and the belt carry part of the lateral load). Chosen, with the internal model's
# too small masses and the soft blocks, for clean peaks of the thesis' size (section 4.3.3).
CFG_B = dict(
    name="series B",
    seed=20240611,
    subjects=SUBJECTS,
    internal_model="planar",
    base_sag=[(14.0, 6.0, 12.0, 6.5), (16.0, 6.0, 14.0, 7.0), (10.0, 5.0, 20.0, 6.0)],
    base_lat=[(16.0, 6.5, 20.0, 8.0), (18.0, 7.0, 23.0, 9.0), (6.0, 4.0, 12.0, 4.5)],
    passive=dict(lo_sag=45.0, lo_lat=80.0, up_sag=50.0, up_lat=90.0, head=5.0),
    backrest=dict(k=8000.0, gap=0.003),
    bolsters=dict(k=4000.0, gap=(0.02, 0.035)),
    belt=dict(k=10000.0, slack=0.04),
    internal=dict(mass=(0.78, 0.92), com=(0.96, 1.04), inertia=(0.85, 1.15)),
    right=(4, 9, 13, 17, 20),
    gaps={6: "head_pitch_deg", 11: "torso_roll_deg", 18: "head_roll_deg"},
)
# The private series (not shipped): the coupled (2.5D computed-torque) controller, no bolsters.
CFG_C3 = dict(
    name="combined-coupled3",
    seed=20251207,
    subjects=SUBJECTS_C3,
    internal_model="coupled",
    base_sag=[(14.0, 6.0, 15.0, 7.0), (16.0, 6.0, 17.0, 7.5), (10.0, 5.0, 26.0, 7.0)],
    base_lat=[(16.0, 6.5, 28.0, 9.0), (18.0, 7.0, 32.0, 10.0), (7.0, 4.5, 16.0, 5.5)],
    passive=dict(lo_sag=60.0, lo_lat=70.0, up_sag=70.0, up_lat=80.0, head=5.0),
    backrest=dict(k=8000.0, gap=0.003),
    bolsters=None,
    belt=dict(k=10000.0, slack=0.04),
    internal=dict(mass=(0.75, 0.85), com=(0.96, 1.04), inertia=(0.75, 0.85), inertia_either_side=True),
    right=(1, 2, 5, 8, 9, 12, 14, 15, 18, 21),
    gaps={3: "head_roll_deg", 16: "torso_pitch_deg"},
)


PRE_ROLL_S = 1.5
T_PRE = np.round(np.arange(-PRE_ROLL_S, -1e-9, 0.01), 2)   # offsets of the settling samples before the first one


def body(cfg, mass_kg, height_m, rng):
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
    pc = cfg["passive"]
    passive = [dict(joint="lower_torso", plane="sagittal", stiffness_nm_per_rad=v(pc["lo_sag"] * fj), cubic_nm_per_rad3=300.0, damping_nms_per_rad=v(6.0)),
               dict(joint="lower_torso", plane="lateral", stiffness_nm_per_rad=v(pc["lo_lat"] * fj), cubic_nm_per_rad3=300.0, damping_nms_per_rad=v(8.0)),
               dict(joint="upper_torso", plane="sagittal", stiffness_nm_per_rad=v(pc["up_sag"] * fj), damping_nms_per_rad=v(6.0)),
               dict(joint="upper_torso", plane="lateral", stiffness_nm_per_rad=v(pc["up_lat"] * fj), damping_nms_per_rad=v(8.0)),
               dict(joint="head", stiffness_nm_per_rad=v(pc["head"]), cubic_nm_per_rad3=20.0, damping_nms_per_rad=v(1.0))]
    br = cfg["backrest"]
    contacts = [dict(name="backrest", segment="upper_torso", at_m=round(0.12 * fl, 4), offset_x_m=round(-0.10 * fl, 4), toward=[-1.0, 0.0, -0.2],
                     gap_m=br["gap"], stiffness_n_per_m=v(br["k"]), damping_ns_per_m=300.0)]
    bo = cfg["bolsters"]
    if bo is not None:
        for side, sy in (("left", 1.0), ("right", -1.0)):
            contacts.append(dict(name=f"bolster_{side}", segment="upper_torso", at_m=round(0.05 * fl, 4), offset_y_m=round(sy * 0.17 * fl, 4),
                                 toward=[0.0, sy, 0.0], gap_m=round(float(rng.uniform(*bo["gap"])), 4), stiffness_n_per_m=v(bo["k"]),
                                 damping_ns_per_m=250.0))
    bc = cfg["belt"]
    belt = dict(segment="upper_torso", at_m=round(0.17 * fl, 4), offset_x_m=round(0.10 * fl, 4), offset_y_m=round(0.05 * fl, 4),
                anchor_m=[round(-0.20 * fl, 4), round(0.20 * fl, 4), round(0.55 * fl, 4)], stiffness_n_per_m=bc["k"],
                damping_ns_per_m=400.0, slack_m=bc["slack"])
    # the internal model: the same chain with masses, centres of mass and inertias off
    ic = cfg["internal"]

    def inertia_factor():
        f = float(rng.uniform(*ic["inertia"]))
        if ic.get("inertia_either_side") and rng.uniform() < 0.5:
            f = 2.0 - f                      # 15-25 % too small or too large
        return f

    internal = []
    for s in segs:
        internal.append(dict(name=s["name"], mass_kg=round(s["mass_kg"] * float(rng.uniform(*ic["mass"])), 4), length_m=s["length_m"],
                             com_m=round(s["com_m"] * float(rng.uniform(*ic["com"])), 4),
                             inertia_kgm2={k: round(x * inertia_factor(), 5) for k, x in s["inertia_kgm2"].items()}))
    return segs, internal, passive, contacts, belt


def gains(cfg, level, rng, scale=1.0):
    out = {}
    for plane, base in (("sagittal", cfg["base_sag"]), ("lateral", cfg["base_lat"])):
        out[plane] = [dict(zip(("kp_low", "kd_low", "kp_high", "kd_high"),
                               (round(float(x * f * math.exp(0.15 * rng.standard_normal())), 2)
                                for x, f in zip(g, (LEVEL[level] * scale, math.sqrt(LEVEL[level] * scale)) * 2))))
                      for g in base]
    return out


def outputs_3seg(sim, i0=0):
    """torso channel = the line from L4/L5 to C7/T1 (p_2 - p_0), head channel = the head axis;
    samples from index i0 on, changes from sample i0."""
    m = sim.m
    n = m.n
    q, _ = sim.states()
    q = q[i0:]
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


def describe(cfg):
    """The truth file's text about the plant (from the configuration)."""
    bo, bc, ic = cfg["bolsters"], cfg["belt"], cfg["internal"]
    inert = (f"inertias x {ic['inertia'][0]:.2f}-{ic['inertia'][1]:.2f}" if not ic.get("inertia_either_side") else
             f"inertias {100 * (1 - ic['inertia'][1]):.0f}-{100 * (1 - ic['inertia'][0]):.0f} % too small or too large")
    return ("3 segments (lower_torso L4/L5-T12, upper_torso T12-C7/T1, head-neck) scaled by each subject's mass and height "
            f"(extensions.md's rule from 77 kg, 1.75 m); {cfg['internal_model']} controller with an imperfect internal model "
            f"(masses x {ic['mass'][0]:.2f}-{ic['mass'][1]:.2f}, centres of mass x {ic['com'][0]:.2f}-{ic['com'][1]:.2f}, {inert}); "
            f"passive joints per plane; tilted soft backrest ({cfg['backrest']['k'] / 1000:.0f} kN/m, {1000 * cfg['backrest']['gap']:.0f} mm gap); "
            + (f"two lateral bolsters ({bo['k'] / 1000:.0f} kN/m) with a {1000 * bo['gap'][0]:.0f}-{1000 * bo['gap'][1]:.0f} mm gap; " if bo else "no lateral bolsters; ")
            + f"three-point belt ({bc['k'] / 1000:.0f} kN/m) with {1000 * bc['slack']:.0f} mm slack; neural delay ~20 ms; one activation lag ~30 ms; one Tr per trial")


def make_mismatched(cfg=CFG_B, out_dir=SERIES_B, truth_path=TRUTH_B, only=None, tol=None, dataset_label="volunteer_data/seriesB-combined50-mismatched"):
    """A mismatched combined series. `only` (trial indices) simulates just those (the others get zero
    angles; every random draw is the same), for trying numbers out; write it elsewhere then."""
    tol = tol or GEN_TOL
    rng = np.random.default_rng(cfg["seed"])
    os.makedirs(out_dir, exist_ok=True)
    trials, truth = [], []
    signs = [1.0] * 22
    for i in cfg["right"]:
        signs[i] = -1.0            # these turn right
    given = set(rng.choice(22, size=12, replace=False).tolist())
    gaps = cfg["gaps"]
    peaks = {k: 0.0 for k in COLUMNS[3:]}
    t_all = time.time()
    ti = 0
    for sid, sex, mass, hcm, age, level in cfg["subjects"]:
        srng = np.random.default_rng(rng.integers(1 << 31))
        segs, internal, passive, contacts, belt = body(cfg, mass, hcm / 100.0, srng)
        tr_subject = float(srng.uniform(0.095, 0.23))
        delay = round(float(srng.uniform(0.017, 0.023)), 4)
        lag = round(float(srng.uniform(0.025, 0.035)), 4)
        g1 = gains(cfg, level, srng)
        for rep in (1, 2):
            tid = f"V{ti + 1:02d}"
            awareness = "unaware" if rep == 1 else "anticipated"
            # an anticipated repetition: a little tenser and quicker
            g = g1 if rep == 1 else gains(cfg, level, srng, scale=1.2)
            tr = round(min(0.25, max(0.08, tr_subject + (0.0 if rep == 1 else -0.015) + float(srng.normal(0.0, 0.008)))), 4)
            ax_g = 0.6 * float(srng.uniform(0.85, 1.15))
            ay_g = signs[ti] * 0.85 * float(srng.uniform(0.85, 1.15))
            t_on = round(float(srng.uniform(0.0, 0.12)), 3)
            hold = float(srng.uniform(1.85, 2.05))
            t, axg, ayg = pulse(srng, ax_g, ay_g, t_on, hold, 0.01)
            path = os.path.join(out_dir, f"{tid}.csv")
            write_trial(path, t, axg, ayg, {k: np.zeros_like(t) for k in COLUMNS[3:]})   # acceleration first
            t, ax, ay = read_accel(path)
            mf = {"plane": "combined", "gravity_mps2": 9.81, "segments": segs, "internal_segments": internal,
                  "controller": {"feedforward": "perceived", "reaction_time_s": tr, "internal_model": cfg["internal_model"], "gains": g,
                                 "neural_delay_s": delay, "activation": {"activation_tau_s": lag}},
                  "passive": passive, "contacts": contacts, "belt": belt,
                  "subject": {"mass_kg": mass, "height_m": hcm / 100.0}}
            onset = round(t_on, 2) if ti in given else None
            if onset is not None:
                mf["controller"]["onset_s"] = onset
            t1 = time.time()
            if only is None or ti in only:
                # the body settles for PRE_ROLL_S at zero acceleration before the recording starts (with an
                # imperfect internal model the initial posture is not quite an equilibrium)
                tx = np.concatenate([t[0] + T_PRE, t])
                zx = np.zeros(T_PRE.size)
                sim = R.simulate(mf, tx, np.concatenate([zx, ax]), np.concatenate([zx, ay]), **tol)
                clean = outputs_3seg(sim, T_PRE.size)
                t0, src, tp, nev = sim.t0, sim.onset_source, sim.tp_s, len(sim.events)
            else:
                clean = {k: np.zeros_like(t) for k in COLUMNS[3:]}
                t0, src, tp, nev = None, None, None, 0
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
            i_on = int(np.searchsorted(t, t_on))
            truth.append({"id": tid, "subject": sid, "tension_level": level, "lateral_direction": "left" if ay_g > 0 else "right",
                          "pulse": {"peak_ax_g": -ax_g, "peak_ay_g": ay_g, "start_s": t_on, "hold_s": hold, "noise_g": 0.01},
                          "onset_used_s": t0, "onset_source": src, "tp_s": tp,
                          "gap": gaps.get(ti), "peak_abs_clean_deg": {k: float(np.max(np.abs(v))) for k, v in clean.items()},
                          "clean_at_pulse_start_deg": {k: float(v[i_on]) for k, v in clean.items()},
                          "events": nev, "model": mf})
            if only is None or ti in only:
                print(f"{tid} {sid} {level:7s} {awareness:11s} Tr {tr:.3f} ay {ay_g:+.2f} g onset {t0:.2f} ({src}) "
                      f"peaks " + ", ".join(f"{k[:-4]} {truth[-1]['peak_abs_clean_deg'][k]:.1f}" for k in clean)
                      + " pre " + " ".join(f"{truth[-1]['clean_at_pulse_start_deg'][k]:+.2f}" for k in clean)
                      + f" events {nev} [{wall:.1f} s]", flush=True)
            ti += 1
    if cfg is CFG_B:
        ds = {"name": "series-B combined braking + steering 50 km/h (synthetic, 3-segment plant)", "maneuver": "combined", "speed_kmh": 50,
              "restraint": "three_point", "seat": "reference with lateral supports (series B)", "trials": trials}
    else:
        ds = {"name": f"{cfg['name']}: combined braking + steering 50 km/h (synthetic, 3-segment plant, {cfg['internal_model']} controller)",
              "maneuver": "combined", "speed_kmh": 50, "restraint": "three_point", "seat": "reference without lateral supports", "trials": trials}
    MC.write_json(os.path.join(out_dir, "dataset.json"), ds)
    os.makedirs(os.path.dirname(os.path.abspath(truth_path)), exist_ok=True)
    rtol = tol["rtol"]
    MC.write_json(truth_path, {
        "dataset": dataset_label,
        "made_by": f"tools/combined_ref/make_series.py (tools/combined_ref/model.py, {tol['method']} rtol {rtol:g})",
        "plant": describe(cfg),
        "channels": "torso_* = projections of p_2 - p_0 (L4/L5 to C7/T1), head_* = projections of the head-neck axis u_3; "
                    "pitch = atan2(v_x, v_z), roll = atan2(-v_y, v_z), changes from the first sample, deg",
        "noise": "white 0.2-0.3 deg per channel and trial, a linear drift (N(0, 0.12) deg/s) and a slow sinusoid (0.1 deg scale)",
        "gains": "per subject: base gains x level (slack 0.45, average 1.0, tense 1.6; kd by sqrt(level)) x lognormal(0.15); the "
                 "anticipated repetition redraws them at 1.2 x level and has Tr 15 ms shorter",
        "trials": truth})
    summary = {k: (min(x["peak_abs_clean_deg"][k] for x in truth), float(np.median([x["peak_abs_clean_deg"][k] for x in truth])),
                   max(x["peak_abs_clean_deg"][k] for x in truth)) for k in COLUMNS[3:]}
    print(f"{cfg['name']}: {time.time() - t_all:.0f} s; clean peaks (min, median, max) per channel: "
          + "; ".join(f"{k[:-4]} {a:.1f} {b:.1f} {c:.1f}" for k, (a, b, c) in summary.items()))
    return summary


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


def verify(truth_path, ids):
    """Re-simulate trials of a truth file (accelerations from the written CSVs) at GEN_TOL and at
    MATCHED_TOL (10x tighter): the largest difference of the clean channels, and the end values."""
    truth = json.load(open(truth_path))
    folder = truth["dataset"] if os.path.isabs(truth["dataset"]) else os.path.join(ROOT, truth["dataset"])
    for tr in truth["trials"]:
        if tr["id"] not in ids:
            continue
        t, ax, ay = read_accel(os.path.join(folder, f"{tr['id']}.csv"))
        tx = np.concatenate([t[0] + T_PRE, t])
        zx = np.zeros(T_PRE.size)
        res = []
        for tol in (GEN_TOL, MATCHED_TOL):
            t1 = time.time()
            sim = R.simulate(tr["model"], tx, np.concatenate([zx, ax]), np.concatenate([zx, ay]), **tol)
            res.append((outputs_3seg(sim, T_PRE.size), time.time() - t1))
        (a, wa), (b, wb) = res
        d = max(float(np.max(np.abs(a[k] - b[k]))) for k in a)
        same = all(abs(float(np.max(np.abs(a[k]))) - tr["peak_abs_clean_deg"][k]) < 1e-9 for k in a)
        print(f"{tr['id']}: |GEN_TOL - tight| max {d:.1e} deg; peaks as in the truth file: {same}; "
              f"end values " + " ".join(f"{a[k][-1]:+.2f}" for k in a) + f" deg [{wa:.0f} s, {wb:.0f} s]", flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    if args and args[0] == "coupled3":
        # the private series: make_series.py coupled3 OUT_DIR  (truth in OUT_DIR_truth.json)
        if len(args) != 2:
            raise SystemExit("usage: make_series.py coupled3 OUT_DIR")
        out = os.path.abspath(args[1].rstrip("/"))
        make_mismatched(CFG_C3, out, out + "_truth.json", dataset_label=out)
    elif args and args[0] == "verify":
        # make_series.py verify TRUTH.json V01,V13 : those trials again at GEN_TOL and at the reference tolerance
        verify(args[1], args[2].split(","))
    elif args and args[0] == "try":
        # make_series.py try B|C3 I,J,.. : simulate those trial indices (0-based) into /tmp, at rtol 1e-8
        cfg = {"B": CFG_B, "C3": CFG_C3}[args[1]]
        only = set(int(x) for x in args[2].split(",")) if len(args) > 2 else None
        d = f"/tmp/make_series_try_{args[1]}"
        make_mismatched(cfg, d, d + "_truth.json", only=only, tol=dict(method="DOP853", rtol=1e-8, atol=1e-10, max_step=5e-3), dataset_label=d)
    else:
        which = args or ["mismatched", "matched"]
        if "matched" in which:
            make_matched()
        if "mismatched" in which:
            make_mismatched()

"""Make the 2.5D fixture cases under tests/fixtures/combined/ with the reference in model.py.

Run from the repository root:
  target/pyenv/bin/python tools/combined_ref/make_cases.py [CASE ...]      (no CASE: all)
      writes model.json, pulse.csv, expected.csv, case.json per case; case.json records a
      convergence check against a run at a 10x tighter tolerance (and, for the reduce_* cases,
      the comparison with tools/ext_ref's planar model).
  target/pyenv/bin/python tools/combined_ref/make_cases.py --verify [CASE ...]
      recomputes four cases (default) and compares with the committed expected.csv, plus the
      quick self-checks; writes nothing; exit status 1 on a failure.

The pulse is re-read from the written CSV before simulating, so the reference sees exactly the
numbers a reader of pulse.csv sees.
"""
from __future__ import annotations

import copy
import importlib.util
import json
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import model as R  # noqa: E402

ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
OUT = os.path.join(ROOT, "tests", "fixtures", "combined")
TIGHT = dict(method="DOP853", rtol=1e-11, atol=1e-13, max_step=2e-3)
TIGHTER = dict(method="DOP853", rtol=1e-12, atol=1e-14, max_step=1e-3)
VERIFY_CASES = ["base_planar", "contacts", "belt", "all_coupled_n3"]

# ----------------------------------------------------------------------------------------------
# models
# ----------------------------------------------------------------------------------------------

GAINS_SAG = [dict(kp_low=30.0, kd_low=8.0, kp_high=80.0, kd_high=15.0), dict(kp_low=40.0, kd_low=6.0, kp_high=100.0, kd_high=15.0)]
GAINS_LAT = [dict(kp_low=35.0, kd_low=9.0, kp_high=90.0, kd_high=16.0), dict(kp_low=45.0, kd_low=7.0, kp_high=110.0, kd_high=16.0)]
GAINS3_SAG = [GAINS_SAG[0], dict(kp_low=50.0, kd_low=9.0, kp_high=120.0, kd_high=18.0), GAINS_SAG[1]]
GAINS3_LAT = [GAINS_LAT[0], dict(kp_low=55.0, kd_low=10.0, kp_high=130.0, kd_high=19.0), GAINS_LAT[1]]


def segments(n=2):
    """N = 2: model.md's 50th-percentile torso and head-neck (axial inertias: combined.md's
    defaults, written out). N = 3: torso, neck (C7/T1 to C1) and head (C1 up): the head-neck's
    7.6 kg split 1.1 + 6.5 kg, radii of gyration of the order of anthropometric tables."""
    torso = dict(name="torso", mass_kg=31.72, length_m=0.40, com_m=0.20,
                 inertia_kgm2=dict(sagittal=0.55, lateral=0.45, axial=0.30), initial_angle_deg=dict(pitch=-15.0, roll=0.0))
    if n == 2:
        head = dict(name="head", mass_kg=7.60, length_m=0.25, com_m=0.14,
                    inertia_kgm2=dict(sagittal=0.050, lateral=0.045, axial=0.035), initial_angle_deg=dict(pitch=-10.0, roll=0.0))
        return [torso, head]
    neck = dict(name="neck", mass_kg=1.10, length_m=0.10, com_m=0.05,
                inertia_kgm2=dict(sagittal=0.0025, lateral=0.0025, axial=0.0015), initial_angle_deg=dict(pitch=8.0, roll=0.0))
    head = dict(name="head", mass_kg=6.50, length_m=0.16, com_m=0.09,
                inertia_kgm2=dict(sagittal=0.036, lateral=0.031, axial=0.024), initial_angle_deg=dict(pitch=-10.0, roll=0.0))
    return [torso, neck, head]


def base_model(n=2, internal="coupled"):
    gs, gl = (GAINS_SAG, GAINS_LAT) if n == 2 else (GAINS3_SAG, GAINS3_LAT)
    return {"plane": "combined", "gravity_mps2": 9.81, "segments": segments(n),
            "controller": {"feedforward": "perceived", "reaction_time_s": 0.12, "internal_model": internal,
                           "gains": {"sagittal": copy.deepcopy(gs), "lateral": copy.deepcopy(gl)}}}


def mismatched_internal(mf):
    """An internal model off by 5-15 % in mass, centre of mass and inertia (combined format)."""
    out = []
    for i, s in enumerate(mf["segments"]):
        f = 1.12 if i == 0 else 0.9
        out.append(dict(name=s["name"], mass_kg=round(s["mass_kg"] * f, 4), length_m=s["length_m"],
                        com_m=round(s["com_m"] * (0.93 if i == 0 else 1.1), 4),
                        inertia_kgm2={k: round(v * (1.15 if k != "lateral" else 0.9), 5) for k, v in s["inertia_kgm2"].items()}))
    return out


def backrest_and_bolsters(gap_back=0.003, gap_bolster=0.01, tilted=False, seg="torso"):
    """A backrest behind the torso (0.30 m up, 0.10 m behind its axis) and two lateral bolsters
    at 0.25 m, 0.17 m either side (series B's seat)."""
    return [dict(name="backrest", segment=seg, at_m=0.30, offset_x_m=-0.10, toward=[-1.0, 0.0, -0.25] if tilted else [-1.0, 0.0, 0.0],
                 gap_m=gap_back, stiffness_n_per_m=20000.0, damping_ns_per_m=400.0),
            dict(name="bolster_left", segment=seg, at_m=0.25, offset_y_m=0.17, toward=[0.0, 1.0, 0.0],
                 gap_m=gap_bolster, stiffness_n_per_m=15000.0, damping_ns_per_m=300.0),
            dict(name="bolster_right", segment=seg, at_m=0.25, offset_y_m=-0.17, toward=[0.0, -1.0, 0.0],
                 gap_m=gap_bolster, stiffness_n_per_m=15000.0, damping_ns_per_m=300.0)]


def belt_block(seg="torso", slack=0.01, retraction=0.007):
    """A three-point belt's shoulder part for the driver of a left-hand-drive car: chest point
    0.38 m up, 0.10 m forward, 0.05 m to the left of the axis; D-ring 0.20 m behind, 0.20 m to
    the left and 0.55 m above L4/L5 (a lean to the right or forward pitch makes it taut)."""
    b = dict(segment=seg, at_m=0.38, offset_x_m=0.10, offset_y_m=0.05, anchor_m=[-0.20, 0.20, 0.55],
             stiffness_n_per_m=30000.0, damping_ns_per_m=500.0, slack_m=slack)
    if retraction:
        b["retraction_m"] = [[0.03, 0.0], [0.06, retraction]]
    return b


def passive_block(n=2):
    if n == 2:
        return [dict(joint="torso", plane="sagittal", stiffness_nm_per_rad=150.0, cubic_nm_per_rad3=400.0, damping_nms_per_rad=10.0),
                dict(joint="torso", plane="lateral", stiffness_nm_per_rad=200.0, cubic_nm_per_rad3=300.0, damping_nms_per_rad=12.0),
                dict(joint="head", stiffness_nm_per_rad=10.0, cubic_nm_per_rad3=30.0, damping_nms_per_rad=0.5)]
    return [dict(joint=0, plane="sagittal", stiffness_nm_per_rad=150.0, cubic_nm_per_rad3=400.0, damping_nms_per_rad=10.0),
            dict(joint="torso", plane="lateral", stiffness_nm_per_rad=200.0, cubic_nm_per_rad3=300.0, damping_nms_per_rad=12.0),
            dict(joint="neck", stiffness_nm_per_rad=8.0, cubic_nm_per_rad3=20.0, damping_nms_per_rad=0.4),
            dict(joint=2, plane="lateral", stiffness_nm_per_rad=6.0, damping_nms_per_rad=0.3)]


def all_blocks(n=2, internal="coupled"):
    m = base_model(n, internal)
    c = m["controller"]
    c["neural_delay_s"] = 0.02
    if n == 2:
        c["activation"] = {"excitation_tau_s": 0.01, "activation_tau_s": 0.025}
        c["reference_weights"] = [0.0, 0.4]
    else:
        c["activation"] = {"excitation_tau_s": 0.02}
        c["reference_weights"] = [0.0, 0.5, 0.3]
    m["passive"] = passive_block(n)
    m["contacts"] = backrest_and_bolsters(tilted=True)
    m["belt"] = belt_block()
    return m


# ----------------------------------------------------------------------------------------------
# pulses (100 Hz, -0.2 .. 2.3 s, 0.003 g noise)
# ----------------------------------------------------------------------------------------------

def _times(t0=-0.2, t_end=2.3):
    return np.round(np.arange(t0, t_end + 1e-9, 0.01), 2)


def _smooth_step(x):
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def pulse_combined(seed=1, ax_g=0.6, ay_g=0.85, t_on_x=0.005, t_on_y=0.025, ramp_x=0.25, ramp_y=0.35, end_x=1.95, end_y=1.9,
                   release=0.3, noise_g=0.003, sign_y=1.0):
    """Braking (a_x -> -ax_g) with a steady turn (a_y -> sign_y ay_g, to the left for +1), raised-
    cosine ramps, held ~2 s, released; the lateral load builds a little later and slower."""
    t = _times()
    rng = np.random.default_rng(seed)
    sx = _smooth_step((t - t_on_x) / ramp_x) * (1.0 - _smooth_step((t - end_x) / release))
    sy = _smooth_step((t - t_on_y) / ramp_y) * (1.0 - _smooth_step((t - end_y) / release))
    return t, -ax_g * sx + noise_g * rng.standard_normal(t.size), sign_y * ay_g * sy + noise_g * rng.standard_normal(t.size)


def pulse_lane_change(seed=2, ax_g=0.6, ay_g=0.85, t_on=0.01, period=2.0, noise_g=0.003):
    """Braking while changing lanes: a_y one smoothed sine period (left, then right), with
    braking held over it."""
    t = _times()
    rng = np.random.default_rng(seed)
    x = np.clip((t - t_on) / period, 0.0, 1.0)
    env = _smooth_step((t - t_on) / 0.15) * (1.0 - _smooth_step((t - t_on - period + 0.15) / 0.15))
    sx = _smooth_step((t - t_on) / 0.25) * (1.0 - _smooth_step((t - t_on - period) / 0.3))
    ay = ay_g * np.sin(2 * math.pi * x) * (0.3 + 0.7 * env) * np.where(x < 1.0, 1.0, 0.0)
    return t, -ax_g * sx + noise_g * rng.standard_normal(t.size), ay + noise_g * rng.standard_normal(t.size)


def write_pulse(path, t, axg, ayg):
    with open(path, "w") as f:
        f.write("time_s,accel_x_g,accel_y_g\n")
        for x, a, b in zip(t, axg, ayg):
            f.write(f"{x:.2f},{a:.6f},{b:.6f}\n")


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")


def onset_is_robust(t, a_abs):
    thr = R.ONSET_THRESHOLD_G * R.G0
    if np.any(np.abs(a_abs - thr) < 1e-4 * R.G0):
        return False
    base = R.detect_onset(t, a_abs)
    for hold in (0.015, 0.025):
        old = R.ONSET_HOLD_S
        R.ONSET_HOLD_S = hold
        try:
            if R.detect_onset(t, a_abs) != base:
                return False
        finally:
            R.ONSET_HOLD_S = old
    return True


# ----------------------------------------------------------------------------------------------
# cases
# ----------------------------------------------------------------------------------------------

def cases():
    C = {}

    def add(name, mf, pulse, tests, reduce=None):
        C[name] = dict(model=mf, pulse=pulse, tests=tests, reduce=reduce)

    add("base_coupled", base_model(2), pulse_combined(seed=1),
        "no block, coupled controller (the 2.5D internal model), perfect internal model, perceived feedforward, one Tr; "
        "after tp the loop is q'' = v")
    add("base_planar", base_model(2, "planar"), pulse_combined(seed=2),
        "no block, planar controller (superposed sagittal and lateral computed-torque laws); the coupling acts on the body")
    add("base_coupled_n3", base_model(3), pulse_combined(seed=3),
        "N = 3 (torso, neck, head; the neck gives its axial inertia, no default for that name), coupled controller, no block")
    m = base_model(3, "planar")
    add("base_planar_n3", m, pulse_combined(seed=4), "N = 3, planar controller, no block")

    m = base_model(2)
    m["internal_segments"] = mismatched_internal(m)
    add("mismatch_coupled", m, pulse_combined(seed=5), "mismatched internal model (internal_segments: mass, com and all three inertias off by 5-15 %), coupled")
    m = base_model(2, "planar")
    m["internal_segments"] = mismatched_internal(m)
    add("mismatch_planar", m, pulse_combined(seed=6), "mismatched internal model, planar controller (uses the internal J_sag and J_lat)")

    m = base_model(2)
    m["controller"]["feedforward"] = "delayed"
    add("delayed_ff_coupled", m, pulse_combined(seed=7), "feedforward delayed: a^_x(t) = a_x(t - Tr), a^_y(t) = a_y(t - Tr) from tp")
    m = base_model(2, "planar")
    m["controller"]["feedforward"] = "none"
    add("ff_none_planar", m, pulse_combined(seed=8), "feedforward none (pure feedback with gravity compensation), planar controller")

    m = base_model(2)
    m["controller"]["reaction_time_s"] = {"sagittal": 0.09, "lateral": 0.16}
    add("two_tr_coupled", m, pulse_combined(seed=9), "two reaction times: theta rows switch at t0 + 0.09 s, psi rows at t0 + 0.16 s")
    m = base_model(2, "planar")
    m["controller"]["reaction_time_s"] = {"sagittal": 0.15, "lateral": 0.10}
    m["controller"]["feedforward"] = "delayed"
    add("two_tr_delayed_planar", m, pulse_combined(seed=10),
        "two reaction times (lateral first) with delayed feedforward (each component delayed by its own Tr), planar controller")

    m = base_model(2)
    m["passive"] = [dict(joint="torso", plane="sagittal", stiffness_nm_per_rad=150.0, cubic_nm_per_rad3=400.0, damping_nms_per_rad=10.0),
                    dict(joint="head", plane="sagittal", stiffness_nm_per_rad=10.0, cubic_nm_per_rad3=30.0, damping_nms_per_rad=0.5)]
    add("passive_sagittal", m, pulse_combined(seed=11), "passive joints in the sagittal plane only (theta_k - theta_(k-1))")
    m = base_model(2)
    m["passive"] = [dict(joint="torso", plane="lateral", stiffness_nm_per_rad=200.0, cubic_nm_per_rad3=300.0, damping_nms_per_rad=12.0),
                    dict(joint=1, plane="lateral", stiffness_nm_per_rad=10.0, damping_nms_per_rad=0.5)]
    add("passive_lateral", m, pulse_combined(seed=12), "passive joints in the lateral plane only (psi_k - psi_(k-1)); head named by index")
    m = base_model(2, "planar")
    m["passive"] = passive_block(2)
    add("passive_both_planar", m, pulse_combined(seed=13),
        "passive: torso one entry per plane (different numbers), head one entry without plane (both planes, same numbers); planar controller")

    m = base_model(2)
    m["controller"]["feedforward"] = "none"
    m["contacts"] = backrest_and_bolsters(gap_back=0.003, gap_bolster=0.01)
    add("contacts", m, pulse_lane_change(seed=14),
        "backrest ([-1, 0, 0], gap 3 mm) and two lateral bolsters ([0, +-1, 0], gap 10 mm), damped; feedforward none and a "
        "lane change (left, then right) so the torso meets both bolsters and rebounds onto the backrest")
    m = base_model(2)
    m["belt"] = belt_block(slack=0.01, retraction=0.007)
    add("belt", m, pulse_combined(seed=15),
        "shoulder belt alone: 3D D-ring anchor, chest point with offset_x/offset_y, slack 10 mm, pretensioner 7 mm between 0.03 and "
        "0.06 s; belt_force_kN output")
    m = base_model(2)
    m["controller"]["neural_delay_s"] = 0.025
    add("delay", m, pulse_combined(seed=16), "neural delay 25 ms alone (the whole law on the state sensed at t - d)")
    m = base_model(2)
    m["controller"]["activation"] = {"activation_tau_s": 0.03}
    add("lag1", m, pulse_combined(seed=17), "one activation lag (30 ms) on the generalised torques")
    m = base_model(2, "planar")
    m["controller"]["activation"] = {"excitation_tau_s": 0.01, "activation_tau_s": 0.03}
    add("lag2_planar", m, pulse_combined(seed=18), "two lags in series (10 + 30 ms), planar controller")
    m = base_model(2)
    m["controller"]["reference_weights"] = [0.0, 0.6]
    add("refw", m, pulse_combined(seed=19), "head reference weight 0.6 in both planes (coordinate by coordinate)")

    m = base_model(2)
    m["segments"][0]["initial_angle_deg"]["roll"] = 4.0
    m["segments"][1]["initial_angle_deg"]["roll"] = -3.0
    add("initial_roll_planar", dict(m, controller=dict(m["controller"], internal_model="planar")), pulse_combined(seed=20),
        "non-zero initial roll (psi0: torso 4, head -3 deg) with the default pitch: the planar controller's gravity compensation is "
        "not the 2.5D one, so the body drifts from t_start (before the onset)")
    m = base_model(2)
    m["segments"][0]["initial_angle_deg"]["roll"] = 4.0
    m["segments"][1]["initial_angle_deg"]["roll"] = -3.0
    add("initial_roll_coupled", m, pulse_combined(seed=21), "non-zero initial roll, coupled controller: the initial posture is an equilibrium")

    add("lanechange_coupled", base_model(2), pulse_lane_change(seed=22), "braking while changing lanes (a_y reverses sign), coupled")
    add("lanechange_planar", base_model(2, "planar"), pulse_lane_change(seed=23), "braking while changing lanes, planar controller")

    m = all_blocks(2)
    add("all_coupled", m, pulse_combined(seed=24),
        "every block, coupled, N = 2: passive (per plane + both), tilted backrest + bolsters, belt with slack and retraction, "
        "delay 20 ms, two lags (10 + 25 ms), reference weight 0.4")
    m = all_blocks(2, "planar")
    m["internal_segments"] = mismatched_internal(m)
    m["controller"]["reaction_time_s"] = {"sagittal": 0.11, "lateral": 0.14}
    m["controller"]["feedforward"] = "delayed"
    add("all_planar", m, pulse_combined(seed=25, sign_y=-1.0),
        "every block, planar controller, N = 2, mismatched internal model, two Tr, delayed feedforward; a right turn (a_y < 0)")
    m = all_blocks(3)
    m["controller"]["onset_s"] = 0.0
    add("all_coupled_n3", m, pulse_combined(seed=26),
        "every block, coupled, N = 3 (one lag: excitation_tau_s alone, weights [0, 0.5, 0.3]); onset given (controller.onset_s 0.0)")
    m = all_blocks(3, "planar")
    m["internal_segments"] = mismatched_internal(m)
    add("all_planar_n3", m, pulse_lane_change(seed=27), "every block, planar controller, N = 3, mismatched internal model, lane change")

    # planar reductions (compared with tools/ext_ref in case.json)
    m = all_blocks(2)
    m["internal_segments"] = mismatched_internal(m)
    m["belt"]["anchor_m"][1] = 0.0
    m["belt"]["offset_y_m"] = 0.0
    t, axg, ayg = pulse_combined(seed=28)
    add("reduce_sagittal", m, (t, axg, np.zeros_like(ayg)),
        "a_y = 0 and roll0 = 0 with every block (belt in the mid-plane): roll stays 0 and pitch is tools/ext_ref's sagittal model",
        reduce="sagittal")
    m = all_blocks(2, "planar")
    for s in m["segments"]:
        s["initial_angle_deg"]["pitch"] = 0.0
    m["contacts"] = backrest_and_bolsters(tilted=False)   # an upright backrest: never touched while pitch stays 0
    m["belt"]["anchor_m"][0] = 0.0                        # the belt in the lateral plane x = 0
    m["belt"]["offset_x_m"] = 0.0
    t, axg, ayg = pulse_combined(seed=29)
    add("reduce_lateral", m, (t, np.zeros_like(axg), ayg),
        "a_x = 0 and pitch0 = 0 with every block (upright backrest, belt in the plane x = 0), planar controller: pitch stays 0 and roll is tools/ext_ref's lateral model",
        reduce="lateral")
    return C


def _load_ext():
    spec = importlib.util.spec_from_file_location("ext_ref_model", os.path.join(HERE, "..", "ext_ref", "model.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def angle_keys(cols):
    return [k for k in cols if k.endswith("_deg")]


def write_case(name, spec):
    d = os.path.join(OUT, name)
    os.makedirs(d, exist_ok=True)
    mf = spec["model"]
    t, axg, ayg = spec["pulse"]
    write_pulse(os.path.join(d, "pulse.csv"), t, axg, ayg)
    write_json(os.path.join(d, "model.json"), mf)
    t, ax, ay = R.read_pulse(os.path.join(d, "pulse.csv"))
    if mf["controller"].get("onset_s") is None and not onset_is_robust(t, np.maximum(np.abs(ax), np.abs(ay))):
        raise SystemExit(f"{name}: the detected onset is not robust to rounding; change the pulse")
    t1 = time.time()
    sim = R.simulate(mf, t, ax, ay, **TIGHT)
    cols = sim.outputs()
    wall = time.time() - t1
    keys = list(cols)
    with open(os.path.join(d, "expected.csv"), "w") as f:
        f.write(",".join(keys) + "\n")
        for i in range(len(t)):
            f.write(f"{cols['time_s'][i]:.6f}" + "".join(f",{cols[k][i]:.8f}" for k in keys[1:]) + "\n")
    c = mf["controller"]
    info = {
        "case": name,
        "tests": spec["tests"],
        "plane": "combined",
        "n_segments": len(mf["segments"]),
        "internal_model": c.get("internal_model", "coupled"),
        "feedforward": c.get("feedforward", "perceived"),
        "blocks": [k for k in ("passive", "contacts", "belt", "internal_segments") if k in mf]
        + [f"controller.{k}" for k in ("neural_delay_s", "activation", "reference_weights") if k in c],
        "onset_s": sim.t0, "onset_source": sim.onset_source, "tp_sagittal_s": sim.tp_s, "tp_lateral_s": sim.tp_l,
        "events": [dict(time_s=round(e[0], 9), element=e[1], branch=e[2]) for e in sim.events],
        "peak_abs_deg": {k: float(np.max(np.abs(cols[k]))) for k in angle_keys(cols)},
        "tolerance": {"angle_deg": 0.01, "belt_force_fraction_of_peak": 0.01},
        "reference": dict(TIGHT, tool="tools/combined_ref/model.py (scipy solve_ivp, knots + events + method of steps)",
                          wall_s=round(wall, 1), nfev=sim.nfev),
    }
    if "belt_force_kN" in cols:
        bf = cols["belt_force_kN"]
        info["peak_belt_force_kN"] = float(np.max(bf))
        info["peak_belt_force_time_s"] = float(t[int(np.argmax(bf))])
        info["belt_force_tolerance_kN"] = 0.01 * float(np.max(bf))
    c2 = R.simulate(mf, t, ax, ay, **TIGHTER).outputs()
    conv = {"against": dict(TIGHTER), "max_abs_angle_diff_deg": max(float(np.max(np.abs(c2[k] - cols[k]))) for k in angle_keys(cols))}
    if "belt_force_kN" in cols:
        conv["max_abs_belt_diff_kN"] = float(np.max(np.abs(c2["belt_force_kN"] - cols["belt_force_kN"])))
    info["convergence"] = conv
    if spec.get("reduce"):
        import selftest
        X = _load_ext()
        plane = spec["reduce"]
        pm = selftest.to_planar(mf, plane)
        p = X.simulate(pm, t, ax if plane == "sagittal" else -ay).outputs()
        word, other = ("pitch", "roll") if plane == "sagittal" else ("roll", "pitch")
        names = [s["name"] for s in mf["segments"]]
        red = {"planar_model": pm,
               "max_abs_diff_to_ext_ref_deg": max(float(np.max(np.abs(cols[f"{nm}_{word}_deg"] - p[f"{nm}_{word}_deg"]))) for nm in names),
               f"max_abs_{other}_deg": max(float(np.max(np.abs(cols[f"{nm}_{other}_deg"]))) for nm in names)}
        if "belt_force_kN" in cols:
            red["max_abs_belt_diff_to_ext_ref_kN"] = float(np.max(np.abs(cols["belt_force_kN"] - p["belt_force_kN"])))
        info["planar_reduction"] = red
    write_json(os.path.join(d, "case.json"), info)
    return info


def verify(names):
    import selftest
    fails = []
    allc = cases()
    for name in names or VERIFY_CASES:
        t1 = time.time()
        d = os.path.join(OUT, name)
        mf = R.load_model(os.path.join(d, "model.json"))
        if mf != json.loads(json.dumps(allc[name]["model"])):
            fails.append(f"{name}: model.json differs from the case definition")
        t, ax, ay = R.read_pulse(os.path.join(d, "pulse.csv"))
        cols = R.simulate(mf, t, ax, ay, **TIGHT).outputs()
        exp = np.genfromtxt(os.path.join(d, "expected.csv"), delimiter=",", names=True)
        if list(exp.dtype.names) != list(cols):
            fails.append(f"{name}: columns {exp.dtype.names} vs {list(cols)}")
            continue
        da = max(float(np.max(np.abs(exp[k] - cols[k]))) for k in cols if k != "time_s")
        print(f"verify {name}: max |recomputed - expected.csv| = {da:.1e}  [{time.time() - t1:.1f} s]", flush=True)
        if da > 2e-8:
            fails.append(f"{name}: recomputed values differ from expected.csv by {da:.2e}")
    w = selftest.check_derivatives()
    rel, nev = selftest.check_energy(gravity=True)
    print("verify self-checks: " + ", ".join(f"{k} {v:.1e}" for k, v in w.items()) + f"; energy drift {rel:.1e} over {nev} switches")
    if max(w["M"], w["vectors"], w["jac"]) > 1e-8 or w["b"] > 1e-5 or w["Q"] > 1e-6 or rel > 1e-9 or nev < 4:
        fails.append(f"self-checks: {w}, energy drift {rel:.2e}, {nev} switches")
    return fails


def main(argv):
    if "--verify" in argv:
        t1 = time.time()
        fails = verify([a for a in argv if not a.startswith("--")])
        for f in fails:
            print("FAIL", f)
        print(f"verify: {'FAILED' if fails else 'ok'} in {time.time() - t1:.0f} s")
        sys.exit(1 if fails else 0)
    names = [a for a in argv if not a.startswith("--")]
    os.makedirs(OUT, exist_ok=True)
    allc = cases()
    unknown = set(names) - set(allc)
    if unknown:
        raise SystemExit(f"unknown case(s): {sorted(unknown)}")
    for name, spec in allc.items():
        if names and name not in names:
            continue
        info = write_case(name, spec)
        red = info.get("planar_reduction", {})
        print(f"{name}: onset {info['onset_s']} ({info['onset_source']}), events {len(info['events'])}, "
              f"peaks {{{', '.join(f'{k}: {v:.2f}' for k, v in info['peak_abs_deg'].items())}}}, belt {info.get('peak_belt_force_kN')}, "
              f"wall {info['reference']['wall_s']} s, conv {info['convergence']['max_abs_angle_diff_deg']:.1e}"
              + (f", ext_ref {red['max_abs_diff_to_ext_ref_deg']:.1e}" if red else ""), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

"""Self-checks of the 2.5D reference (run: target/pyenv/bin/python tools/combined_ref/selftest.py).

1. M, b and Q_field against finite differences of the Lagrangian: T computed directly from the
   centre velocities c_k' and the body-frame angular velocities w_k (kinetic()), and V of the
   field (potential_field()); plus a second, vector-by-vector writing of M and b, and the
   contact/belt point Jacobians dP/dq against central differences.
2. Energy: no control, no vehicle acceleration, no damping (gravity on and off), undamped
   passive joints in both planes, backrest + bolsters + belt: kinetic + gravity + spring
   energies conserved through contact/belt onsets and releases.
3. Planar reductions against tools/ext_ref (the planar reference), with the same blocks:
   a_y = 0 and roll 0: pitch = the sagittal model, roll stays 0;
   a_x = 0 and pitch 0: roll = the lateral model, pitch stays 0;
   for both internal models (coupled and planar), with passive, contacts, belt, delay, lags,
   reference weights, a mismatched internal model and delayed feedforward.
"""
from __future__ import annotations

import copy
import importlib.util
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import model as R  # noqa: E402


def _load_ext():
    spec = importlib.util.spec_from_file_location("ext_ref_model", os.path.join(HERE, "..", "ext_ref", "model.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


X = _load_ext()

SEGS3 = [dict(name="lumbar", mass_kg=14.0, length_m=0.18, com_m=0.09, inertia_kgm2=dict(sagittal=0.12, lateral=0.10, axial=0.11)),
         dict(name="thorax", mass_kg=17.72, length_m=0.22, com_m=0.12, inertia_kgm2=dict(sagittal=0.20, lateral=0.16, axial=0.19)),
         dict(name="head", mass_kg=7.6, length_m=0.25, com_m=0.14, inertia_kgm2=dict(sagittal=0.05, lateral=0.045, axial=0.035))]


def check_derivatives(seed=7):
    """max |analytic - finite difference| of M, b, Q_field and dP/dq over random states."""
    rng = np.random.default_rng(seed)
    worst = dict(M=0.0, b=0.0, Q=0.0, vectors=0.0, jac=0.0)
    for trial in range(12):
        segs = [R.read_segment(s, "s") for s in SEGS3[: 2 + trial % 2]]
        ch = R.make_chain(segs)
        n = ch.n
        q = rng.uniform(-1.0, 1.0, 2 * n)
        qd = rng.uniform(-3.0, 3.0, 2 * n)
        ax, ay, g = rng.uniform(-8, 8), rng.uniform(-8, 8), 9.81
        M, b, Q = R.dynamics(ch, g, q, qd, ax, ay)
        # M by polarisation of T (exact for a quadratic form)
        E = np.eye(2 * n)
        T = lambda qq, vv: R.kinetic(ch, qq, vv)  # noqa: E731
        Mfd = np.array([[T(q, E[i] + E[j]) - T(q, E[i]) - T(q, E[j]) if i != j else 2 * T(q, E[i]) for j in range(2 * n)] for i in range(2 * n)])
        worst["M"] = max(worst["M"], float(np.max(np.abs(Mfd - M))))

        def mom(qq):   # p = dT/dq' (exact: M_fd(qq) qd)
            return np.array([(T(qq, qd + 1e-3 * E[i]) - T(qq, qd - 1e-3 * E[i])) / 2e-3 for i in range(2 * n)])

        h = 1e-5
        dpdt = (mom(q + h * qd) - mom(q - h * qd)) / (2 * h)       # (dM/dt) q' at q'' = 0
        dTdq = np.array([(T(q + h * E[i], qd) - T(q - h * E[i], qd)) / (2 * h) for i in range(2 * n)])
        worst["b"] = max(worst["b"], float(np.max(np.abs(dpdt - dTdq - b))))
        dVdq = np.array([(R.potential_field(ch, g, q + h * E[i], ax, ay) - R.potential_field(ch, g, q - h * E[i], ax, ay)) / (2 * h) for i in range(2 * n)])
        worst["Q"] = max(worst["Q"], float(np.max(np.abs(-dVdq - Q))))
        M2, b2 = R.mass_bias_vectors(ch, q, qd)
        worst["vectors"] = max(worst["vectors"], float(np.max(np.abs(M2 - M))), float(np.max(np.abs(b2 - b))))
        s = int(rng.integers(0, n))
        d, ox, oy = rng.uniform(0, 0.3), rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15)
        _, J = R.point(ch, q, s, d, ox, oy)
        for i in range(2 * n):
            fd = (R.point(ch, q + 1e-6 * E[i], s, d, ox, oy)[0] - R.point(ch, q - 1e-6 * E[i], s, d, ox, oy)[0]) / 2e-6
            worst["jac"] = max(worst["jac"], float(np.max(np.abs(fd - J[:, i]))))
    return worst


def check_field_sign():
    """A pure braking load on the upright chain pitches it forward; a load to the left leans it right."""
    ch = R.make_chain([R.read_segment(s, "s") for s in SEGS3[2:]])
    q = np.zeros(2)
    Q = R.field(ch, 0.0, q, -5.0, 0.0)
    Q2 = R.field(ch, 0.0, q, 0.0, 5.0)
    return Q[0] > 0 and abs(Q[1]) < 1e-15 and Q2[1] > 0 and abs(Q2[0]) < 1e-15


def base_combined(n=2):
    import make_cases as MC
    return MC.base_model(n)


def energy(m: R.Model, y, t, g):
    n2 = 2 * m.n
    q, qd = y[:n2], y[n2:2 * n2]
    T = R.kinetic(m.ch, q, qd)
    V = R.potential_field(m.ch, g, q, 0.0, 0.0)
    dr = m.rel(q) - m.rel0
    V += float(np.sum(0.5 * m.pk * dr ** 2 + 0.25 * m.pk3 * dr ** 4))
    for c in m.contacts:
        delta, _, _ = m.contact_state(c, q, qd)
        V += 0.5 * c["k"] * max(delta, 0.0) ** 2
    if m.belt is not None:
        eps, *_ = m.belt_state(q, qd, m.belt["r"](t))
        V += 0.5 * m.belt["k"] * max(eps, 0.0) ** 2
    return T, V


def check_energy(gravity=True, blocks=True):
    import make_cases as MC
    mf = MC.base_model(2)
    if blocks:
        mf["passive"] = [dict(joint="torso", plane="sagittal", stiffness_nm_per_rad=150.0, cubic_nm_per_rad3=400.0),
                         dict(joint="torso", plane="lateral", stiffness_nm_per_rad=200.0, cubic_nm_per_rad3=300.0),
                         dict(joint="head", stiffness_nm_per_rad=10.0, cubic_nm_per_rad3=30.0)]
        mf["contacts"] = [dict(c, damping_ns_per_m=0.0, gap_m=0.0) for c in MC.backrest_and_bolsters(gap_bolster=0.002)]
        b = MC.belt_block(slack=0.004, retraction=0.0)
        b["damping_ns_per_m"] = 0.0
        mf["belt"] = b
    t = np.round(np.arange(0.0, 1.0 + 1e-9, 0.01), 2)
    m = R.Model(mf)
    sim = R.Simulation(m, t, np.zeros_like(t), np.zeros_like(t), control=False, gravity_on=gravity,
                       qd0=np.array([1.5, -2.0, 1.2, -1.8])).run()
    g = m.g if gravity else 0.0
    TV = np.array([energy(m, y, tt, g) for tt, y in zip(sim.out_t, sim.out_y)])
    E = TV.sum(axis=1)
    return float(np.max(np.abs(E - E[0])) / TV[0, 0]), len(sim.events)


# ------------------------------------------------------------------------------------------------
# planar reductions
# ------------------------------------------------------------------------------------------------

def to_planar(mf, plane):
    """The ext_ref planar model file equivalent to a combined one restricted to a plane (no
    validation of the restriction: the caller keeps the other plane at rest)."""
    key = "sagittal" if plane == "sagittal" else "lateral"
    out = {"plane": plane, "gravity_mps2": mf.get("gravity_mps2", 9.81)}

    def seg(s, angles=True):
        I = s["inertia_kgm2"]
        d = dict(name=s["name"], mass_kg=s["mass_kg"], length_m=s["length_m"], com_m=s["com_m"], inertia_kgm2=I[key])
        if angles:
            a = s.get("initial_angle_deg", {})
            d["initial_angle_deg"] = a.get("pitch", R.DEFAULT_PITCH_DEG.get(s["name"], 0.0)) if plane == "sagittal" else a.get("roll", 0.0)
        return d

    out["segments"] = [seg(s) for s in mf["segments"]]
    if mf.get("internal_segments"):
        out["internal_segments"] = [seg(s, False) for s in mf["internal_segments"]]
    c = copy.deepcopy(mf["controller"])
    c["gains"] = c["gains"][key]
    if isinstance(c["reaction_time_s"], dict):
        c["reaction_time_s"] = c["reaction_time_s"][key]
    c.pop("internal_model", None)
    out["controller"] = c
    if mf.get("passive"):
        out["passive"] = [{k: v for k, v in p.items() if k != "plane"} for p in mf["passive"] if p.get("plane", plane) == plane]
    if mf.get("contacts"):
        cs = []
        for c in mf["contacts"]:
            nu = np.array(c["toward"], float)
            nu /= np.linalg.norm(nu)
            h, z = (nu[0], nu[2]) if plane == "sagittal" else (-nu[1], nu[2])
            if math.hypot(h, z) < 1e-12:
                continue   # a wall parallel to the plane never touches
            d = {k: v for k, v in c.items() if k not in ("toward", "offset_x_m", "offset_y_m", "offset_m")}
            d["toward_deg"] = math.degrees(math.atan2(z, h))
            d["offset_m"] = c.get("offset_x_m", c.get("offset_m", 0.0)) if plane == "sagittal" else -c.get("offset_y_m", 0.0)
            cs.append(d)
        out["contacts"] = cs
    if mf.get("belt"):
        b = {k: v for k, v in mf["belt"].items() if k not in ("offset_x_m", "offset_y_m", "offset_m")}
        A = mf["belt"]["anchor_m"]
        b["anchor_m"] = [A[0], A[2]] if plane == "sagittal" else [-A[1], A[2]]
        b["offset_m"] = mf["belt"].get("offset_x_m", mf["belt"].get("offset_m", 0.0)) if plane == "sagittal" else -mf["belt"].get("offset_y_m", 0.0)
        out["belt"] = b
    return out


def reduction_models():
    """(label, combined model, plane) pairs covering every block; the other plane rests."""
    import make_cases as MC
    out = []
    for ic in ("coupled", "planar"):
        m = MC.base_model(2)
        m["controller"]["internal_model"] = ic
        for s in m["segments"]:
            s["initial_angle_deg"] = {"pitch": s["initial_angle_deg"]["pitch"], "roll": 0.0}
        out.append((f"base/{ic}", m, "sagittal"))
        m0 = copy.deepcopy(m)
        for s in m0["segments"]:
            s["initial_angle_deg"] = {"pitch": 0.0, "roll": 0.0}
        out.append((f"base/{ic}", m0, "lateral"))
        # every block: sagittal
        m = MC.all_blocks(2)
        m["controller"]["internal_model"] = ic
        m["controller"]["feedforward"] = "delayed"
        m["internal_segments"] = MC.mismatched_internal(m)
        for s in m["segments"]:
            s["initial_angle_deg"]["roll"] = 0.0
        m["belt"]["anchor_m"][1] = 0.0
        m["belt"]["offset_y_m"] = 0.0
        out.append((f"all+mismatched+delayed/{ic}", m, "sagittal"))
        m = MC.all_blocks(3)
        m["controller"]["internal_model"] = ic
        m["controller"]["reaction_time_s"] = {"sagittal": 0.09, "lateral": 0.14}
        for s in m["segments"]:
            s["initial_angle_deg"] = {"pitch": 0.0, "roll": 0.0}
        m["contacts"] = MC.backrest_and_bolsters(tilted=False)     # the backrest never touches
        m["belt"]["anchor_m"][0] = 0.0                             # the belt in the lateral plane
        m["belt"]["offset_x_m"] = 0.0
        out.append((f"all N=3, two Tr/{ic}", m, "lateral"))
    return out


def check_reductions(verbose=True):
    import make_cases as MC
    t, axg, ayg = MC.pulse_combined(seed=5)
    res = {}
    for label, mf, plane in reduction_models():
        if plane == "sagittal":
            ax, ay = axg * R.G0, np.zeros_like(t)
            ah = ax
        else:
            ax, ay = np.zeros_like(t), ayg * R.G0
            ah = -ay
        t1 = time.time()
        c = R.simulate(mf, t, ax, ay).outputs()
        p = X.simulate(to_planar(mf, plane), t, ah).outputs()
        word, other = ("pitch", "roll") if plane == "sagittal" else ("roll", "pitch")
        names = [s["name"] for s in mf["segments"]]
        d = max(float(np.max(np.abs(c[f"{nm}_{word}_deg"] - p[f"{nm}_{word}_deg"]))) for nm in names)
        o = max(float(np.max(np.abs(c[f"{nm}_{other}_deg"]))) for nm in names)
        bd = float(np.max(np.abs(c["belt_force_kN"] - p["belt_force_kN"]))) if "belt_force_kN" in c else None
        peak = max(float(np.max(np.abs(p[f"{nm}_{word}_deg"]))) for nm in names)
        res[f"{plane} {label}"] = (d, o, bd, peak)
        if verbose:
            print(f"reduction {plane:8s} {label:34s}: |2.5D - ext_ref| {d:.1e} deg (peak {peak:.2f}), other plane {o:.1e} deg"
                  + (f", belt {bd:.1e} kN" if bd is not None else "") + f"  [{time.time() - t1:.0f} s]", flush=True)
    return res


if __name__ == "__main__":
    w = check_derivatives()
    print("finite differences of the Lagrangian (12 random states, N = 2 and 3): "
          + ", ".join(f"{k} {v:.1e}" for k, v in w.items()))
    print(f"field signs (braking pitches forward, a_y > 0 leans right): {check_field_sign()}")
    for grav in (False, True):
        rel, nev = check_energy(gravity=grav)
        print(f"energy (no control/field/damping, gravity {'on' if grav else 'off'}, passive + backrest + bolsters + belt, 1 s, "
              f"{nev} onsets/releases): max drift {rel:.1e} of the initial kinetic energy", flush=True)
    if "--quick" not in sys.argv:
        check_reductions()

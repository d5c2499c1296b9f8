"""Independent tight-tolerance reference of occufit's 2.5D ("plane": "combined") occupant model.

Written from /work/shared/spec/combined.md (the 2.5D terms), with model.md and extensions.md for
everything combined.md leaves to them. Its structure and conventions (model-file reading, pulse
reading, onset, knots, events, method of steps for the neural delay, output at the pulse sample
times) mirror tools/ext_ref/model.py; no occufit Rust code was read or reused.

Coordinates q = (theta_1..theta_N, psi_1..psi_N), R_k = Ry(theta_k) Rx(psi_k),
u_k = R_k e_z = (cos psi sin theta, -sin psi, cos psi cos theta), c_k = sum_j L_kj u_j.

The plant:       M(q) q'' + b(q, q') = Q_field(q, a) + E_act + Q_passive + Q_contacts + Q_belt
The controller:  E_cmd = M^ v + b^ - Q^_field(q_s, a^)  ("coupled", the 2.5D internal model), or
                 theta rows: model.md's sagittal law, psi rows: its lateral law ("planar");
                 (q_s, q_s') the state sensed at t - delay; v coordinate by coordinate from the
                 reference weights; gains and a^ components switched at tp_sag / tp_lat.
                 E_act = E_cmd through 0, 1 or 2 first-order lags (on the generalised torques;
                 the map to joint torques is constant and linear, so this is the same).

Derivation of M, b, Q_field (analytic; checked against finite differences of T and V in
selftest.py). With A_j = du_j/dtheta_j = (cps cth, 0, -cps sth), B_j = du_j/dpsi_j =
(-sps sth, -cps, -sps cth) and C_jl, G_j of model.md:
  translational T = 1/2 sum_jl C_jl u_j' . u_l'  ->  M_ab = C_jl D_a . D_b (D = A or B),
    inertial force = sum_l C_jl u_l'' . D_j, so b_trans = sum_l C_jl h_l . D_j with
    h_l = u_l'' at q'' = 0 = d2u/dth2 th'^2 + 2 d2u/dthdps th' ps' - u ps'^2;
  rotational T = 1/2 (J_lat ps'^2 + (J_sag cps^2 + J_ax sps^2) th'^2)  ->
    M_thth += J_sag cps^2 + J_ax sps^2, M_psps += J_lat,
    b_th += 2 (J_ax - J_sag) sps cps ps' th',  b_ps += -(J_ax - J_sag) sps cps th'^2;
  Q_field_th_j = G_j f . A_j, Q_field_ps_j = G_j f . B_j with f = (-a_x, -a_y, -g).

Units: SI and radians inside; angles out in degrees (projected pitch/roll changes).
"""
from __future__ import annotations

import bisect
import csv
import heapq
import json
import math

import numpy as np
from scipy.integrate import solve_ivp

G0 = 9.80665            # 1 g, the unit of the accel_*_g columns
ONSET_THRESHOLD_G = 0.05
ONSET_HOLD_S = 0.020
KNOT_MERGE_S = 1e-9
DEFAULT_PITCH_DEG = {"torso": -15.0, "head": -10.0}
DEFAULT_AXIAL_KGM2 = {"torso": 0.30, "head": 0.035}


class ModelError(ValueError):
    pass


# ----------------------------------------------------------------------------------------------
# inputs
# ----------------------------------------------------------------------------------------------

def read_pulse(path):
    """(t, a_x, a_y) in s and m/s^2 from a pulse CSV with time_s, accel_x_g, accel_y_g
    (1 g = 9.80665 m/s^2). A missing axis column is an error."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = [h.strip() for h in rows[0]]
    for c in ("time_s", "accel_x_g", "accel_y_g"):
        if c not in head:
            raise ModelError(f"{path}: column {c} missing (a combined pulse has time_s, accel_x_g, accel_y_g)")
    it, ix, iy = head.index("time_s"), head.index("accel_x_g"), head.index("accel_y_g")
    t = np.array([float(r[it]) for r in rows[1:]])
    ax = np.array([float(r[ix]) for r in rows[1:]]) * G0
    ay = np.array([float(r[iy]) for r in rows[1:]]) * G0
    return t, ax, ay


def detect_onset(t, a_abs):
    """model.md's rule on a magnitude signal: the first t_i with every sample in
    [t_i, t_i + 20 ms] at or above 0.05 g (here applied to max(|a_x|, |a_y|))."""
    thr = ONSET_THRESHOLD_G * G0
    n = len(t)
    for i in range(n):
        if a_abs[i] < thr:
            continue
        if t[i] + ONSET_HOLD_S > t[-1] + KNOT_MERGE_S:
            return None
        j, ok = i, True
        while j < n and t[j] <= t[i] + ONSET_HOLD_S + KNOT_MERGE_S:
            if a_abs[j] < thr:
                ok = False
                break
            j += 1
        if ok:
            return float(t[i])
    return None


class Linear:
    """Piecewise-linear function of time, held at its ends (pulse, retraction table)."""

    def __init__(self, ts, vs):
        self.ts = [float(x) for x in ts]
        self.vs = [float(x) for x in vs]

    def __call__(self, t):
        ts, vs = self.ts, self.vs
        if t <= ts[0]:
            return vs[0]
        if t >= ts[-1]:
            return vs[-1]
        i = bisect.bisect_right(ts, t) - 1
        return vs[i] + (vs[i + 1] - vs[i]) * (t - ts[i]) / (ts[i + 1] - ts[i])

    def piece(self, mid):
        """(value at mid, slope) of the linear piece containing `mid`."""
        ts, vs = self.ts, self.vs
        if mid <= ts[0] or mid >= ts[-1] or len(ts) < 2:
            return self(mid), 0.0
        i = bisect.bisect_right(ts, mid) - 1
        sl = (vs[i + 1] - vs[i]) / (ts[i + 1] - ts[i])
        return vs[i] + sl * (mid - ts[i]), sl


# ----------------------------------------------------------------------------------------------
# the 2.5D chain
# ----------------------------------------------------------------------------------------------

class Chain:
    """Mass, length, com and the three inertias of a chain; C, G of model.md."""

    def __init__(self, segs):
        n = self.n = len(segs)
        m = [s["mass_kg"] for s in segs]
        l = [s["length_m"] for s in segs]
        sc = [s["com_m"] for s in segs]

        def L(i, j):
            return l[j] if j < i else (sc[i] if j == i else 0.0)

        self.C = np.array([[sum(m[i] * L(i, j) * L(i, k) for i in range(max(j, k), n)) for k in range(n)] for j in range(n)])
        self.G = np.array([sum(m[i] * L(i, j) for i in range(j, n)) for j in range(n)])
        self.l = np.array(l, float)
        self.Jsag = np.array([s["J_sag"] for s in segs], float)
        self.Jlat = np.array([s["J_lat"] for s in segs], float)
        self.Jax = np.array([s["J_ax"] for s in segs], float)


def axes(q, n):
    """U (u_k), A (du/dtheta), B (du/dpsi), and the trig arrays, each N x 3."""
    th, ps = q[:n], q[n:2 * n]
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    z = np.zeros(n)
    U = np.column_stack((cp * st, -sp, cp * ct))
    A = np.column_stack((cp * ct, z, -cp * st))
    B = np.column_stack((-sp * st, -cp, -sp * ct))
    return U, A, B, (ct, st, cp, sp)


def dynamics(ch: Chain, g, q, qd, ax, ay):
    """M (2N x 2N), b (2N) and Q_field (2N) of the 2.5D chain, from closed-form dot products:
    A_j.A_l = cps_j cps_l cos(th_j - th_l), A_j.B_l = cps_j sps_l sin(th_j - th_l),
    B_j.B_l = sps_j sps_l cos(th_j - th_l) + cps_j cps_l."""
    n = ch.n
    th, ps = q[:n], q[n:2 * n]
    thd, psd = qd[:n], qd[n:2 * n]
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    dth = th[:, None] - th[None, :]
    cd, sd = np.cos(dth), np.sin(dth)
    C = ch.C
    M = np.empty((2 * n, 2 * n))
    cpc, spc = cp[:, None], sp[:, None]
    cc = cpc * cp
    M[:n, :n] = C * cc * cd
    M[:n, n:] = C * (cpc * sp) * sd
    M[n:, :n] = M[:n, n:].T
    M[n:, n:] = C * ((spc * sp) * cd + cc)
    M.flat[::2 * n + 1] += np.concatenate((ch.Jsag * cp * cp + ch.Jax * sp * sp, ch.Jlat))
    # h_l = d2u/dth2 th'^2 + 2 d2u/dthdps th' ps' - u ps'^2 (the u'' at q'' = 0), as 3 x N
    t2, tp2, p2 = thd * thd, 2.0 * thd * psd, psd * psd
    h = np.array([-cp * st * t2 - sp * ct * tp2 - cp * st * p2,
                  sp * p2,
                  -cp * ct * t2 + sp * st * tp2 - cp * ct * p2])
    H = h @ C.T                      # H[:, j] = sum_l C_jl h_l
    dJ = (ch.Jax - ch.Jsag) * sp * cp
    b = np.empty(2 * n)
    b[:n] = cp * ct * H[0] - cp * st * H[2] + 2.0 * dJ * psd * thd
    b[n:] = -sp * st * H[0] - cp * H[1] - sp * ct * H[2] - dJ * t2
    Q = np.empty(2 * n)
    Q[:n] = ch.G * cp * (g * st - ax * ct)
    Q[n:] = ch.G * (sp * (ax * st + g * ct) + ay * cp)
    return M, b, Q


def mass_bias(ch: Chain, q, qd):
    M, b, _ = dynamics(ch, 0.0, q, qd, 0.0, 0.0)
    return M, b


def field(ch: Chain, g, q, ax, ay):
    """Q_field of f = (-a_x, -a_y, -g) on every mass."""
    return dynamics(ch, g, q, np.zeros(2 * ch.n), ax, ay)[2]


def mass_bias_vectors(ch: Chain, q, qd):
    """The same M and b built literally from the vectors A, B and h (a second, slower writing
    used by the self-checks)."""
    n = ch.n
    U, A, B, (ct, st, cp, sp) = axes(q, n)
    C = ch.C
    M = np.empty((2 * n, 2 * n))
    M[:n, :n] = C * (A @ A.T)
    M[:n, n:] = C * (A @ B.T)
    M[n:, :n] = M[:n, n:].T
    M[n:, n:] = C * (B @ B.T)
    idx = np.arange(n)
    M[idx, idx] += ch.Jsag * cp * cp + ch.Jax * sp * sp
    M[n + idx, n + idx] += ch.Jlat
    thd, psd = qd[:n], qd[n:2 * n]
    z = np.zeros(n)
    Att = np.column_stack((-cp * st, z, -cp * ct))      # d2u/dtheta2
    Atp = np.column_stack((-sp * ct, z, sp * st))       # d2u/dtheta dpsi
    h = Att * (thd * thd)[:, None] + 2.0 * Atp * (thd * psd)[:, None] - U * (psd * psd)[:, None]
    H = C @ h
    dJ = (ch.Jax - ch.Jsag) * sp * cp
    b = np.empty(2 * n)
    b[:n] = np.sum(H * A, axis=1) + 2.0 * dJ * psd * thd
    b[n:] = np.sum(H * B, axis=1) - dJ * thd * thd
    return M, b


def kinetic(ch: Chain, q, qd):
    """T computed directly from c_k' and w_k (for the self-checks, independent of mass_bias)."""
    n = ch.n
    U, A, B, (ct, st, cp, sp) = axes(q, n)
    ud = A * qd[:n, None] + B * qd[n:, None]
    T = 0.0
    pk = np.zeros(3)
    for k in range(n):
        cd = pk + ch_s(ch, k) * ud[k]
        T += 0.5 * ch_m(ch, k) * cd @ cd
        pk = pk + ch.l[k] * ud[k]
        w = np.array([qd[n + k], qd[k] * cp[k], -qd[k] * sp[k]])
        T += 0.5 * (ch.Jlat[k] * w[0] ** 2 + ch.Jsag[k] * w[1] ** 2 + ch.Jax[k] * w[2] ** 2)
    return T


def ch_m(ch, k):
    return ch.segs[k]["mass_kg"]


def ch_s(ch, k):
    return ch.segs[k]["com_m"]


def potential_field(ch: Chain, g, q, ax, ay):
    """V with -dV/dq = Q_field for constant a: V = -sum m_k f . c_k (self-checks)."""
    n = ch.n
    U, _, _, _ = axes(q, n)
    f = np.array([-ax, -ay, -g])
    V, p = 0.0, np.zeros(3)
    for k in range(n):
        c = p + ch_s(ch, k) * U[k]
        V -= ch_m(ch, k) * f @ c
        p = p + ch.l[k] * U[k]
    return V


def make_chain(segs):
    ch = Chain(segs)
    ch.segs = segs
    return ch


def point(ch: Chain, q, s, d, ox, oy):
    """P = p_(s-1) + d u_s + R_s (ox, oy, 0) and dP/dq (3 x 2N) for a 0-based segment s."""
    n = ch.n
    U, A, B, (ct, st, cp, sp) = axes(q, n)
    P = np.zeros(3)
    J = np.zeros((3, 2 * n))
    for j in range(s):
        P += ch.l[j] * U[j]
        J[:, j] = ch.l[j] * A[j]
        J[:, n + j] = ch.l[j] * B[j]
    ex = np.array([ct[s], 0.0, -st[s]])                 # R e_x
    ey = np.array([sp[s] * st[s], cp[s], sp[s] * ct[s]])  # R e_y
    dex_dth = np.array([-st[s], 0.0, -ct[s]])
    dey_dth = np.array([sp[s] * ct[s], 0.0, -sp[s] * st[s]])
    P += d * U[s] + ox * ex + oy * ey
    J[:, s] = d * A[s] + ox * dex_dth + oy * dey_dth
    J[:, n + s] = d * B[s] + oy * U[s]                   # dR e_x/dpsi = 0, dR e_y/dpsi = u
    return P, J


def projected(q, n):
    """pitch_k = atan2(u_x, u_z), roll_k = atan2(-u_y, u_z) (radians)."""
    U, _, _, _ = axes(q, n)
    return np.arctan2(U[:, 0], U[:, 2]), np.arctan2(-U[:, 1], U[:, 2])


# planar chain of model.md (the "planar" controller's internal models)
def planar_terms(C, G, J, g, phi, w, a_h):
    d = phi[:, None] - phi[None, :]
    M = C * np.cos(d) + np.diag(J)
    b = (C * np.sin(d)) @ (w * w)
    Q = G * (g * np.sin(phi) - a_h * np.cos(phi))
    return M, b, Q


# ----------------------------------------------------------------------------------------------
# model-file reading
# ----------------------------------------------------------------------------------------------

def _num(x, what, lo=None, strict=False):
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
        raise ModelError(f"{what}: expected a finite number, got {x!r}")
    x = float(x)
    if lo is not None and (x < lo or (strict and x == lo)):
        raise ModelError(f"{what}: must be {'>' if strict else '>='} {lo}, got {x}")
    return x


def _seg_index(ref, names, what):
    if isinstance(ref, bool):
        raise ModelError(f"{what}: {ref!r} is not a segment")
    if isinstance(ref, int):
        if not 0 <= ref < len(names):
            raise ModelError(f"{what}: index {ref} out of range")
        return ref
    if ref not in names:
        raise ModelError(f"{what}: no segment named {ref!r}")
    return names.index(ref)


def read_segment(s, what, with_angles=True):
    if not isinstance(s, dict):
        raise ModelError(f"{what}: expected an object")
    name = s.get("name")
    if not isinstance(name, str) or not name:
        raise ModelError(f"{what}.name: expected a non-empty string")
    out = dict(name=name, mass_kg=_num(s.get("mass_kg"), f"{what}.mass_kg", 0.0, True),
               length_m=_num(s.get("length_m"), f"{what}.length_m", 0.0, True),
               com_m=_num(s.get("com_m"), f"{what}.com_m", 0.0))
    three = ("inertia_sagittal_kgm2", "inertia_lateral_kgm2", "inertia_axial_kgm2")
    if "inertia_kgm2" in s:
        if any(k in s for k in three):
            raise ModelError(f"{what}: inertia_kgm2 and inertia_*_kgm2 both given")
        I = s["inertia_kgm2"]
        if not isinstance(I, dict):
            raise ModelError(f"{what}.inertia_kgm2: a combined segment gives {{\"sagittal\", \"lateral\", \"axial\"}}, got {I!r}")
        bad = set(I) - {"sagittal", "lateral", "axial"}
        if bad:
            raise ModelError(f"{what}.inertia_kgm2: unknown key(s) {sorted(bad)}")
        sag, lat, ax = I.get("sagittal"), I.get("lateral"), I.get("axial")
        wsag, wlat, wax = (f"{what}.inertia_kgm2.{k}" for k in ("sagittal", "lateral", "axial"))
    else:
        sag, lat, ax = (s.get(k) for k in three)
        wsag, wlat, wax = (f"{what}.{k}" for k in three)
    if sag is None or lat is None:
        raise ModelError(f"{what}: sagittal and lateral inertias are required")
    if ax is None:
        if name not in DEFAULT_AXIAL_KGM2:
            raise ModelError(f"{wax}: required for a segment named {name!r} (defaults exist for torso and head only)")
        ax = DEFAULT_AXIAL_KGM2[name]
    out.update(J_sag=_num(sag, wsag, 0.0), J_lat=_num(lat, wlat, 0.0), J_ax=_num(ax, wax, 0.0))
    if with_angles:
        a = s.get("initial_angle_deg", {})
        if not isinstance(a, dict):
            raise ModelError(f"{what}.initial_angle_deg: a combined segment gives {{\"pitch\", \"roll\"}}, got {a!r}")
        bad = set(a) - {"pitch", "roll"}
        if bad:
            raise ModelError(f"{what}.initial_angle_deg: unknown key(s) {sorted(bad)}")
        out["pitch0"] = _num(a.get("pitch", DEFAULT_PITCH_DEG.get(name, 0.0)), f"{what}.initial_angle_deg.pitch")
        out["roll0"] = _num(a.get("roll", 0.0), f"{what}.initial_angle_deg.roll")
    return out


def _gain_list(x, n, what):
    if not isinstance(x, list) or len(x) != n:
        raise ModelError(f"{what}: expected a list of {n} gain sets (one per segment)")
    out = []
    for i, gset in enumerate(x):
        if not isinstance(gset, dict):
            raise ModelError(f"{what}[{i}]: expected an object")
        out.append([_num(gset.get(k), f"{what}[{i}].{k}", 0.0) for k in ("kp_low", "kd_low", "kp_high", "kd_high")])
    return np.array(out)


def _vec3(x, what):
    if not isinstance(x, list) or len(x) != 3:
        raise ModelError(f"{what}: expected [x, y, z] (three numbers)")
    return np.array([_num(v, f"{what}[{i}]") for i, v in enumerate(x)])


class Model:
    """A combined model file (dict) prepared for simulation."""

    def __init__(self, mf):
        self.mf = mf
        if mf.get("plane") != "combined":
            raise ModelError(f"plane: expected \"combined\", got {mf.get('plane')!r}")
        self.g = _num(mf.get("gravity_mps2", 9.81), "gravity_mps2")
        segs = mf.get("segments")
        if not isinstance(segs, list) or not segs:
            raise ModelError("segments: expected a non-empty list")
        self.segs = [read_segment(s, f"segments[{i}]") for i, s in enumerate(segs)]
        self.n = n = len(self.segs)
        self.names = [s["name"] for s in self.segs]
        if len(set(self.names)) != n:
            raise ModelError("segments: names must be unique")
        self.ch = make_chain(self.segs)
        if mf.get("internal_segments") is not None:
            isg = mf["internal_segments"]
            if not isinstance(isg, list) or len(isg) != n:
                raise ModelError(f"internal_segments: expected a list of {n} segments")
            self.isegs = [read_segment(s, f"internal_segments[{i}]", with_angles=False) for i, s in enumerate(isg)]
        else:
            self.isegs = self.segs
        self.ich = make_chain(self.isegs)
        self.q0 = np.radians([s["pitch0"] for s in self.segs] + [s["roll0"] for s in self.segs])

        ctrl = mf.get("controller")
        if not isinstance(ctrl, dict):
            raise ModelError("controller: expected an object")
        gains = ctrl.get("gains")
        if not isinstance(gains, dict) or set(gains) != {"sagittal", "lateral"}:
            raise ModelError("controller.gains: a combined model gives {\"sagittal\": [...], \"lateral\": [...]}")
        gs = _gain_list(gains["sagittal"], n, "controller.gains.sagittal")
        gl = _gain_list(gains["lateral"], n, "controller.gains.lateral")
        self.kp_low = np.concatenate((gs[:, 0], gl[:, 0]))
        self.kd_low = np.concatenate((gs[:, 1], gl[:, 1]))
        self.kp_high = np.concatenate((gs[:, 2], gl[:, 2]))
        self.kd_high = np.concatenate((gs[:, 3], gl[:, 3]))
        self.gain_sets = {}
        for hs in (False, True):
            for hl in (False, True):
                mask = np.concatenate((np.full(n, hs), np.full(n, hl)))
                self.gain_sets[(hs, hl)] = (np.where(mask, self.kp_high, self.kp_low), np.where(mask, self.kd_high, self.kd_low))
        tr = ctrl.get("reaction_time_s")
        if isinstance(tr, dict):
            if set(tr) != {"sagittal", "lateral"}:
                raise ModelError("controller.reaction_time_s: a number or {\"sagittal\": .., \"lateral\": ..}")
            self.Tr_s = _num(tr["sagittal"], "controller.reaction_time_s.sagittal", 0.0)
            self.Tr_l = _num(tr["lateral"], "controller.reaction_time_s.lateral", 0.0)
        else:
            self.Tr_s = self.Tr_l = _num(tr, "controller.reaction_time_s", 0.0)
        self.ff = ctrl.get("feedforward", "perceived")
        if self.ff not in ("perceived", "delayed", "none"):
            raise ModelError(f"controller.feedforward: perceived | delayed | none, got {self.ff!r}")
        self.internal = ctrl.get("internal_model", "coupled")
        if self.internal not in ("coupled", "planar"):
            raise ModelError(f"controller.internal_model: coupled | planar, got {self.internal!r}")
        self.onset_given = None if ctrl.get("onset_s") is None else _num(ctrl["onset_s"], "controller.onset_s")
        self.delay = _num(ctrl.get("neural_delay_s", 0.0) or 0.0, "controller.neural_delay_s", 0.0)
        act = ctrl.get("activation") or {}
        if not isinstance(act, dict) or set(act) - {"excitation_tau_s", "activation_tau_s"}:
            raise ModelError("controller.activation: {\"excitation_tau_s\", \"activation_tau_s\"}")
        self.lag_taus = [t for t in (_num(act.get(k, 0.0) or 0.0, f"controller.activation.{k}", 0.0)
                                     for k in ("excitation_tau_s", "activation_tau_s")) if t > 0.0]
        w = ctrl.get("reference_weights")
        if w is None:
            self.w = np.zeros(n)
        else:
            if not isinstance(w, list) or len(w) != n:
                raise ModelError(f"controller.reference_weights: expected {n} numbers")
            self.w = np.array([_num(x, f"controller.reference_weights[{i}]") for i, x in enumerate(w)])
            if self.w[0] != 0.0:
                raise ModelError("controller.reference_weights[0]: must be 0")
        # controlled coordinates' demand c_k0 = q_k0 - w_k q_(k-1)0, plane by plane
        self.c0 = self.ctrl_coord(self.q0)

        # passive joints: per coordinate (theta rows then psi rows)
        self.pk, self.pk3, self.pc = np.zeros(2 * n), np.zeros(2 * n), np.zeros(2 * n)
        seen = set()
        pas = mf.get("passive") or []
        if not isinstance(pas, list):
            raise ModelError("passive: expected a list")
        for i, p in enumerate(pas):
            k = _seg_index(p.get("joint"), self.names, f"passive[{i}].joint")
            pl = p.get("plane")
            if pl not in (None, "sagittal", "lateral"):
                raise ModelError(f"passive[{i}].plane: sagittal | lateral, got {pl!r}")
            planes = ["sagittal", "lateral"] if pl is None else [pl]
            for pp in planes:
                if (k, pp) in seen:
                    raise ModelError(f"passive[{i}]: joint {self.names[k]!r}, plane {pp} given twice")
                seen.add((k, pp))
                j = k if pp == "sagittal" else n + k
                self.pk[j] = _num(p.get("stiffness_nm_per_rad"), f"passive[{i}].stiffness_nm_per_rad", 0.0)
                self.pk3[j] = _num(p.get("cubic_nm_per_rad3", 0.0), f"passive[{i}].cubic_nm_per_rad3", 0.0)
                self.pc[j] = _num(p.get("damping_nms_per_rad", 0.0), f"passive[{i}].damping_nms_per_rad", 0.0)
        self.has_passive = bool(pas)
        self.rel0 = self.rel(self.q0)

        # contacts
        self.contacts = []
        for i, c in enumerate(mf.get("contacts") or []):
            w_ = f"contacts[{i}]"
            if "toward_deg" in c:
                raise ModelError(f"{w_}.toward_deg: a combined model gives toward: [x, y, z]")
            s = _seg_index(c.get("segment"), self.names, f"{w_}.segment")
            nu = _vec3(c.get("toward"), f"{w_}.toward")
            nn = float(np.linalg.norm(nu))
            if nn == 0.0:
                raise ModelError(f"{w_}.toward: the zero vector has no direction")
            d, ox, oy = self._offsets(c, w_)
            P0, _ = point(self.ch, self.q0, s, d, ox, oy)
            self.contacts.append(dict(name=c.get("name", f"contact{i}"), s=s, d=d, ox=ox, oy=oy, nu=nu / nn, P0=P0,
                                      gap=_num(c.get("gap_m", 0.0), f"{w_}.gap_m"),
                                      k=_num(c.get("stiffness_n_per_m"), f"{w_}.stiffness_n_per_m", 0.0),
                                      c=_num(c.get("damping_ns_per_m", 0.0), f"{w_}.damping_ns_per_m", 0.0)))
        # belt
        self.belt = None
        b = mf.get("belt")
        if b:
            s = _seg_index(b.get("segment"), self.names, "belt.segment")
            d, ox, oy = self._offsets(b, "belt")
            A = _vec3(b.get("anchor_m"), "belt.anchor_m")
            P0, _ = point(self.ch, self.q0, s, d, ox, oy)
            tab = b.get("retraction_m") or [[0.0, 0.0]]
            self.belt = dict(s=s, d=d, ox=ox, oy=oy, A=A, L0=float(np.linalg.norm(P0 - A)),
                             k=_num(b.get("stiffness_n_per_m"), "belt.stiffness_n_per_m", 0.0),
                             c=_num(b.get("damping_ns_per_m", 0.0), "belt.damping_ns_per_m", 0.0),
                             slack=_num(b.get("slack_m", 0.0), "belt.slack_m", 0.0),
                             r=Linear([x[0] for x in tab], [x[1] for x in tab]))

    @staticmethod
    def _offsets(c, w_):
        d = _num(c.get("at_m"), f"{w_}.at_m")
        if "offset_m" in c and "offset_x_m" in c:
            raise ModelError(f"{w_}: offset_m and offset_x_m both given (offset_m means offset_x_m)")
        ox = _num(c.get("offset_x_m", c.get("offset_m", 0.0)), f"{w_}.offset_x_m")
        oy = _num(c.get("offset_y_m", 0.0), f"{w_}.offset_y_m")
        return d, ox, oy

    # -- helpers on coordinate vectors (theta block, psi block) ----------------------------------
    def rel(self, q):
        """Relative joint angles, plane by plane: q_k - q_(k-1), segment 0's below being 0."""
        n = self.n
        r = q.copy()
        r[1:n] -= q[0:n - 1]
        r[n + 1:] -= q[n:2 * n - 1]
        return r

    def ctrl_coord(self, q):
        n = self.n
        c = q.copy()
        c[1:n] -= self.w[1:] * q[0:n - 1]
        c[n + 1:] -= self.w[1:] * q[n:2 * n - 1]
        return c

    # -- unilateral elements -------------------------------------------------------------------
    def contact_state(self, c, q, qd):
        P, J = point(self.ch, q, c["s"], c["d"], c["ox"], c["oy"])
        delta = c["nu"] @ (P - c["P0"]) - c["gap"]
        ddelta = c["nu"] @ (J @ qd)
        return delta, ddelta, J

    def belt_state(self, q, qd, r):
        b = self.belt
        P, J = point(self.ch, q, b["s"], b["d"], b["ox"], b["oy"])
        D = P - b["A"]
        L = float(np.linalg.norm(D))
        Ld = float(D @ (J @ qd)) / L
        eps = L - b["L0"] - b["slack"] + r
        return eps, Ld, L, D, J

    def belt_tension(self, q, qd, t):
        b = self.belt
        eps, Ld, *_ = self.belt_state(q, qd, b["r"](t))
        return max(0.0, b["k"] * eps + b["c"] * Ld) if eps > 0.0 else 0.0

    # -- controller ----------------------------------------------------------------------------
    def command(self, qs, qds, high_s, high_l, ahx, ahy):
        """Generalised control torques E_cmd (2N) for the sensed state (internal model only)."""
        n = self.n
        kp, kd = self.gain_sets[(bool(high_s), bool(high_l))]
        v = np.empty(2 * n)
        for o in (0, n):
            for k in range(n):
                i = o + k
                if k == 0:
                    v[i] = -kd[i] * qds[i] - kp[i] * (qs[i] - self.c0[i])
                else:
                    wk = self.w[k]
                    cc = qs[i] - wk * qs[i - 1]
                    dc = qds[i] - wk * qds[i - 1]
                    v[i] = wk * v[i - 1] - kd[i] * dc - kp[i] * (cc - self.c0[i])
        if self.internal == "coupled":
            M, b, Q = dynamics(self.ich, self.g, qs, qds, ahx, ahy)
            return M @ v + b - Q
        ic = self.ich
        E = np.empty(2 * n)
        M, b, Q = planar_terms(ic.C, ic.G, ic.Jsag, self.g, qs[:n], qds[:n], ahx)
        E[:n] = M @ v[:n] + b - Q
        M, b, Q = planar_terms(ic.C, ic.G, ic.Jlat, self.g, qs[n:], qds[n:], -ahy)
        E[n:] = M @ v[n:] + b - Q
        return E

    # -- plant ---------------------------------------------------------------------------------
    def generalised_forces(self, q, qd, r, modes):
        n = self.n
        Q = np.zeros(2 * n)
        if self.has_passive:
            dr = self.rel(q) - self.rel0
            drd = self.rel(qd)
            tau = -self.pk * dr - self.pk3 * dr ** 3 - self.pc * drd
            Q += tau
            Q[0:n - 1] -= tau[1:n]
            Q[n:2 * n - 1] -= tau[n + 1:]
        for i, c in enumerate(self.contacts):
            if modes is None or modes[i]:
                delta, ddelta, J = self.contact_state(c, q, qd)
                f = -(c["k"] * delta + c["c"] * ddelta)
                if modes is None:
                    f = -max(0.0, -f) if delta > 0.0 else 0.0
                Q += f * (c["nu"] @ J)
        if self.belt is not None and (modes is None or modes[-1]):
            b = self.belt
            eps, Ld, L, D, J = self.belt_state(q, qd, r)
            T = b["k"] * eps + b["c"] * Ld
            if modes is None:
                T = max(0.0, T) if eps > 0.0 else 0.0
            Q += (-T / L * D) @ J
        return Q


# ----------------------------------------------------------------------------------------------
# simulation
# ----------------------------------------------------------------------------------------------

class Simulation:
    def __init__(self, model: Model, t, ax, ay, method="DOP853", rtol=1e-11, atol=1e-13, max_step=2e-3, delay_shifts=2,
                 qd0=None, control=True, literal=False, field_on=True, gravity_on=True):
        self.m = model
        self.literal = literal
        self.qd0 = qd0
        self.control = control
        self.field_on = field_on        # False: no vehicle acceleration on the plant (tests only)
        self.gravity_on = gravity_on    # False: no gravity on the plant (tests only)
        self.t = np.asarray(t, float)
        self.px = Linear(self.t, ax)
        self.py = Linear(self.t, ay)
        self.t_start, self.t_end = float(self.t[0]), float(self.t[-1])
        self.method, self.rtol, self.atol, self.max_step = method, rtol, atol, max_step
        self.delay_shifts = delay_shifts
        if model.onset_given is not None:
            self.t0, self.onset_source = model.onset_given, "given"
        else:
            t0 = detect_onset(self.t, np.maximum(np.abs(ax), np.abs(ay)))
            self.t0, self.onset_source = (t0 if t0 is not None else math.inf), "detected"
        self.tp_s = self.t0 + model.Tr_s
        self.tp_l = self.t0 + model.Tr_l
        self.pieces_t, self.pieces, self.events = [], [], []
        self.nfev = 0

    def sensed(self, s):
        n2 = 2 * self.m.n
        if s <= self.t_start:
            return self.m.q0, np.zeros(n2)
        i = bisect.bisect_right(self.pieces_t, s) - 1
        a, b, sol = self.pieces[max(i, 0)]
        y = sol(min(s, b))
        return y[:n2], y[n2:2 * n2]

    def piece_setup(self, a, b):
        m = self.m
        mid = 0.5 * (a + b)
        hs, hl = mid >= self.tp_s, mid >= self.tp_l
        ax = self.px.piece(mid)
        ay = self.py.piece(mid)

        def hat(p, high, Tr):
            if not high or m.ff == "none":
                return (0.0, 0.0)
            if m.ff == "perceived":
                return p.piece(mid)
            return p.piece(mid - Tr)

        r = m.belt["r"].piece(mid) if m.belt else (0.0, 0.0)
        return dict(mid=mid, hs=hs, hl=hl, ax=ax, ay=ay, hx=hat(self.px, hs, m.Tr_s), hy=hat(self.py, hl, m.Tr_l), r=r)

    def rhs_factory(self, ps, modes):
        m = self.m
        n2 = 2 * m.n
        nl = len(m.lag_taus)
        mid = ps["mid"]
        (ax0, ax1), (ay0, ay1), (hx0, hx1), (hy0, hy1), (r0, r1) = ps["ax"], ps["ay"], ps["hx"], ps["hy"], ps["r"]
        hs, hl, d = ps["hs"], ps["hl"], m.delay
        fs = 1.0 if self.field_on else 0.0
        g = m.g if self.gravity_on else 0.0
        if self.literal:
            modes = None

        def rhs(t, y):
            self.nfev += 1
            q, qd = y[:n2], y[n2:2 * n2]
            dt = t - mid
            if d > 0.0:
                qs, qds = self.sensed(t - d)
            else:
                qs, qds = q, qd
            E_cmd = m.command(qs, qds, hs, hl, hx0 + hx1 * dt, hy0 + hy1 * dt) if self.control else np.zeros(n2)
            dy = np.empty_like(y)
            dy[:n2] = qd
            if nl == 0:
                E = E_cmd
            elif nl == 1:
                E = y[2 * n2:3 * n2]
                dy[2 * n2:3 * n2] = (E_cmd - E) / m.lag_taus[0]
            else:
                e = y[2 * n2:3 * n2]
                E = y[3 * n2:4 * n2]
                dy[2 * n2:3 * n2] = (E_cmd - e) / m.lag_taus[0]
                dy[3 * n2:4 * n2] = (e - E) / m.lag_taus[1]
            M, b, Qf = dynamics(m.ch, g, q, qd, fs * (ax0 + ax1 * dt), fs * (ay0 + ay1 * dt))
            rv = Qf - b + E \
                + m.generalised_forces(q, qd, r0 + r1 * dt, modes)
            dy[n2:2 * n2] = np.linalg.solve(M, rv)
            return dy

        return rhs

    def event_funcs(self, ps, modes):
        m = self.m
        n2 = 2 * m.n
        r0, r1 = ps["r"]
        mid = ps["mid"]
        evs = []
        for i, c in enumerate(m.contacts):
            def ev(t, y, c=c):
                delta, dd, _ = m.contact_state(c, y[:n2], y[n2:2 * n2])
                return min(delta, c["k"] * delta + c["c"] * dd)
            ev.terminal = True
            ev.direction = -1.0 if modes[i] else 1.0
            evs.append(ev)
        if m.belt is not None:
            b = m.belt

            def evb(t, y):
                eps, Ld, *_ = m.belt_state(y[:n2], y[n2:2 * n2], r0 + r1 * (t - mid))
                return min(eps, b["k"] * eps + b["c"] * Ld)
            evb.terminal = True
            evb.direction = -1.0 if modes[-1] else 1.0
            evs.append(evb)
        return evs

    def initial_modes(self, y, t):
        m = self.m
        n2 = 2 * m.n
        modes = []
        for c in m.contacts:
            delta, dd, _ = m.contact_state(c, y[:n2], y[n2:2 * n2])
            modes.append(bool(delta > 0.0 and c["k"] * delta + c["c"] * dd > 0.0))
        if m.belt is not None:
            b = m.belt
            eps, Ld, *_ = m.belt_state(y[:n2], y[n2:2 * n2], b["r"](t))
            modes.append(bool(eps > 0.0 and b["k"] * eps + b["c"] * Ld > 0.0))
        else:
            modes.append(False)
        return modes

    def knots(self):
        m = self.m
        lo, hi = self.t_start, self.t_end
        extra = [x for x in (self.tp_s, self.tp_l) if lo < x < hi]
        if m.ff == "delayed":
            extra += [x + m.Tr_s for x in self.t if x + m.Tr_s > self.tp_s]
            extra += [x + m.Tr_l for x in self.t if x + m.Tr_l > self.tp_l]
        if m.belt is not None:
            extra += m.belt["r"].ts
        return list(self.t), extra

    def run(self):
        m = self.m
        n2 = 2 * m.n
        nl = len(m.lag_taus)
        d = m.delay
        prim, extra = self.knots()
        sources = [self.t_start] + prim[1:] + [x for x in extra if self.t_start < x < self.t_end]
        heap = []

        def push(x):
            if self.t_start < x < self.t_end + KNOT_MERGE_S:
                heapq.heappush(heap, x)

        for x in prim[1:] + extra:
            push(x)
        if d > 0.0:
            for x in sources:
                for k in range(1, self.delay_shifts + 1):
                    push(x + k * d)
        y = np.zeros(2 * n2 + nl * n2)
        y[:n2] = m.q0
        if self.qd0 is not None:
            y[n2:2 * n2] = self.qd0
        ps0 = self.piece_setup(self.t_start, min(heap[0], self.t_start + (d if d > 0 else 1.0)))
        dt0 = self.t_start - ps0["mid"]
        E0 = m.command(m.q0, np.zeros(n2), ps0["hs"], ps0["hl"], ps0["hx"][0] + ps0["hx"][1] * dt0,
                       ps0["hy"][0] + ps0["hy"][1] * dt0) if self.control else np.zeros(n2)
        for L in range(nl):
            y[2 * n2 + L * n2:2 * n2 + (L + 1) * n2] = E0
        modes = self.initial_modes(y, self.t_start)
        out_t, out_y = [self.t_start], [y.copy()]
        t = self.t_start
        max_piece = d if d > 0.0 else math.inf
        while t < self.t_end - KNOT_MERGE_S:
            while heap and heap[0] <= t + KNOT_MERGE_S:
                heapq.heappop(heap)
            b = heap[0] if heap else self.t_end
            b = min(b, t + max_piece)
            ps = self.piece_setup(t, b)
            sol = solve_ivp(self.rhs_factory(ps, modes), (t, b), y, method=self.method, rtol=self.rtol, atol=self.atol,
                            max_step=self.max_step, dense_output=True,
                            events=None if self.literal else (self.event_funcs(ps, modes) or None))
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp failed on [{t}, {b}]: {sol.message}")
            te = sol.t[-1]
            y = sol.y[:, -1].copy()
            if te > t:
                self.pieces_t.append(t)
                self.pieces.append((t, te, sol.sol))
            if sol.status == 1:
                hit = [i for i, ev in enumerate(sol.t_events) if len(ev)]
                for i in hit:
                    j = i if i < len(m.contacts) else -1
                    modes[j] = not modes[j]
                    what = m.contacts[i]["name"] if i < len(m.contacts) else "belt"
                    self.events.append((float(te), what, "on" if modes[j] else "off"))
                if d > 0.0:
                    for k in range(1, self.delay_shifts + 1):
                        push(te + k * d)
            t = te
            out_t.append(t)
            out_y.append(y.copy())
        self.out_t = np.array(out_t)
        self.out_y = np.array(out_y)
        return self

    def at(self, times):
        res = []
        for x in times:
            i = int(np.argmin(np.abs(self.out_t - x)))
            if abs(self.out_t[i] - x) <= KNOT_MERGE_S:
                res.append(self.out_y[i])
            else:
                j = bisect.bisect_right(self.pieces_t, x) - 1
                res.append(self.pieces[j][2](x))
        return np.array(res)

    def outputs(self):
        """time_s, per segment <name>_pitch_deg, <name>_roll_deg (projected changes), belt_force_kN."""
        m = self.m
        n, n2 = m.n, 2 * m.n
        Y = self.at(self.t)
        P = np.empty((len(self.t), n))
        Rl = np.empty((len(self.t), n))
        for i, y in enumerate(Y):
            P[i], Rl[i] = projected(y[:n2], n)
        cols = {"time_s": self.t}
        for k in range(n):
            cols[f"{m.names[k]}_pitch_deg"] = np.degrees(P[:, k] - P[0, k])
            cols[f"{m.names[k]}_roll_deg"] = np.degrees(Rl[:, k] - Rl[0, k])
        if m.belt is not None:
            cols["belt_force_kN"] = np.array([m.belt_tension(y[:n2], y[n2:2 * n2], tt) / 1000.0 for tt, y in zip(self.t, Y)])
        return cols

    def states(self):
        """(q, q') at the pulse sample times (for generators that need other projections)."""
        n2 = 2 * self.m.n
        Y = self.at(self.t)
        return Y[:, :n2], Y[:, n2:2 * n2]


def simulate(mf, t, ax, ay, **kw):
    return Simulation(Model(mf), t, ax, ay, **kw).run()


def load_model(path):
    with open(path) as f:
        return json.load(f)

"""An independent client of `occufit serve`, written from docs/protocol.md and the specs
(model.md, extensions.md) only, standard library only: the check a third party would make.

    protocol_client.py --port P --model M.json --pulse PULSE.csv --sim SIM.csv --mode occupant
    protocol_client.py --port P --model M.json --pulse PULSE.csv --sim SIM.csv --mode controller [--h 0.0005] [--no-left-limit]

PULSE.csv: time_s, accel_x_mps2, accel_y_mps2. SIM.csv: `occufit simulate` of the same model
and pulse. Prints one JSON object: the largest differences from SIM.csv.

occupant: one `advance` per pulse sample; relative angles (`relative_deg`, named by
`ready.columns`) and `belt_force_kN` against SIM.csv.

controller: this script's own body (extensions.md: the chain of model.md plus the passive joints
of the model file; it has no contacts and no belt, so the model given must have none) integrated
by classical RK4 with steps of at most --h, onto every pulse sample and onto `ready.tp_s`; every
RK4 stage is one `step` (the stage at a step's end with exactly the time the next step starts
with, so that the accepted state replaces it, docs/protocol.md "Time"), and that stage with
`"side": "left"`, so that the step ending at `tp` integrates with the law before `tp` up to its
end (docs/protocol.md, "Coupling a body by Runge-Kutta"). `--no-left-limit` leaves the field out:
the step ending at `tp` then takes its last stage with the high gains.
"""
import argparse
import csv
import json
import math
import socket


class Session:
    def __init__(self, port, hello):
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.f = self.sock.makefile("rwb")
        self.ready = self.request(hello)
        assert self.ready["type"] == "ready", self.ready

    def request(self, msg):
        self.f.write((json.dumps(msg) + "\n").encode())
        self.f.flush()
        reply = json.loads(self.f.readline())
        if reply["type"] == "error":
            raise SystemExit(f"error {reply['code']} ({reply.get('field')}): {reply['message']}")
        return reply


def read_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def accel_fields(plane, a_h):
    # docs/protocol.md "Coordinates and signs": sagittal a_h = accel_x, lateral a_h = -accel_y.
    return {"accel_x_mps2": a_h, "accel_y_mps2": 0.0} if plane == "sagittal" else {"accel_x_mps2": 0.0, "accel_y_mps2": -a_h}


class Body:
    """model.md's chain (N = 2) with extensions.md's passive joints."""

    def __init__(self, model):
        seg = model["segments"]
        assert len(seg) == 2
        m = [s["mass_kg"] for s in seg]
        l = [s["length_m"] for s in seg]
        s_ = [s["com_m"] for s in seg]
        self.j = [s["inertia_kgm2"] for s in seg]
        self.g = model["gravity_mps2"]
        # C_jk = sum_(i >= max(j,k)) m_i L_ij L_ik, G_j = sum_(i >= j) m_i L_ij.
        self.c11 = m[0] * s_[0] ** 2 + m[1] * l[0] ** 2
        self.c12 = m[1] * l[0] * s_[1]
        self.c22 = m[1] * s_[1] ** 2
        self.g1 = m[0] * s_[0] + m[1] * l[0]
        self.g2 = m[1] * s_[1]
        self.phi0 = [math.radians(s["initial_angle_deg"]) for s in seg]
        names = [s["name"] for s in seg]
        self.springs = []
        for p in model.get("passive") or []:
            k = p["joint"] if isinstance(p["joint"], int) else names.index(p["joint"])
            self.springs.append((k, p["stiffness_nm_per_rad"], p.get("cubic_nm_per_rad3", 0.0), p.get("damping_nms_per_rad", 0.0)))
        assert not model.get("contacts") and not model.get("belt"), "this client's body has no contacts and no belt"

    def accel(self, phi, w, a_h, tau):
        p1, p2 = phi
        w1, w2 = w
        m11, m22 = self.c11 + self.j[0], self.c22 + self.j[1]
        m12 = self.c12 * math.cos(p1 - p2)
        b1 = self.c12 * math.sin(p1 - p2) * w2 * w2
        b2 = -self.c12 * math.sin(p1 - p2) * w1 * w1
        q1 = self.g1 * (self.g * math.sin(p1) - a_h * math.cos(p1))
        q2 = self.g2 * (self.g * math.sin(p2) - a_h * math.cos(p2))
        # Joint torques: tau_k on segment k, -tau_k on segment k-1 (E_1 = tau_1 - tau_2, E_2 = tau_2).
        t = list(tau)
        for k, kk, k3, c in self.springs:
            th = phi[k] - (phi[k - 1] if k > 0 else 0.0)
            th0 = self.phi0[k] - (self.phi0[k - 1] if k > 0 else 0.0)
            thd = w[k] - (w[k - 1] if k > 0 else 0.0)
            x = th - th0
            t[k] += -kk * x - k3 * x ** 3 - c * thd
        e1, e2 = t[0] - t[1], t[1]
        r1, r2 = q1 - b1 + e1, q2 - b2 + e2
        det = m11 * m22 - m12 * m12
        return [(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det]


def run_occupant(args, model, pulse, sim):
    s = Session(args.port, {"type": "hello", "version": 1, "mode": "occupant", "model": model})
    cols = s.ready["columns"]
    worst, worst_belt, peak = 0.0, 0.0, 0.0
    for i, t in enumerate(pulse["time_s"]):
        r = s.request(dict({"type": "advance", "t_s": t}, accel_x_mps2=pulse["accel_x_mps2"][i], accel_y_mps2=pulse["accel_y_mps2"][i]))
        assert r["type"] == "state" and r["t_s"] == t, r
        for c, v in zip(cols, r["relative_deg"]):
            worst = max(worst, abs(v - sim[c][i]))
        if "belt_force_kN" in sim:
            worst_belt = max(worst_belt, abs(r["belt_force_kN"] - sim["belt_force_kN"][i]))
            peak = max(peak, abs(sim["belt_force_kN"][i]))
    return {"max_deg": worst, "max_belt_kN": worst_belt, "peak_belt_kN": peak, "columns": cols}


def run_controller(args, model, pulse, sim):
    s = Session(args.port, {"type": "hello", "version": 1, "mode": "controller", "model": model})
    plane = s.ready["plane"]
    tp = s.ready["tp_s"]
    body = Body(model)
    ts = pulse["time_s"]
    ah_of = [pulse["accel_x_mps2"][i] if plane == "sagittal" else -pulse["accel_y_mps2"][i] for i in range(len(ts))]
    steps = [0]

    def f(t, a_h, phi, w, end=False):
        steps[0] += 1
        msg = dict({"type": "step", "t_s": t, "angles_rad": phi, "rates_radps": w}, **accel_fields(plane, a_h))
        if end and not args.no_left_limit:
            msg["side"] = "left"
        r = s.request(msg)
        if end and not args.no_left_limit and t == tp:
            assert r["gains"] == "low", r
        return body.accel(phi, w, a_h, r["joint_torques_nm"])

    knots = sorted(set(ts[1:]) | ({tp} if tp is not None and ts[0] < tp <= ts[-1] else set()))
    phi, w, t = list(body.phi0), [0.0, 0.0], ts[0]
    out = {ts[0]: [0.0, 0.0]}
    seg = 0
    for b in knots:
        while seg + 1 < len(ts) - 1 and ts[seg + 1] <= t:
            seg += 1
        t0, t1 = ts[seg], ts[seg + 1]
        a_lin = lambda x: ah_of[seg] + (ah_of[seg + 1] - ah_of[seg]) * (x - t0) / (t1 - t0)
        n = max(1, math.ceil((b - t) / args.h - 1e-9))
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
        out[b] = [math.degrees(phi[i] - body.phi0[i]) for i in range(2)]
    cols = [c for c in sim if c.endswith("_deg")]
    worst = 0.0
    for i, tt in enumerate(ts):
        for k, c in enumerate(cols):
            worst = max(worst, abs(out[tt][k] - sim[c][i]))
    return {"max_deg": worst, "steps": steps[0], "tp_s": tp}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--pulse", required=True)
    ap.add_argument("--sim", required=True)
    ap.add_argument("--mode", choices=["occupant", "controller"], required=True)
    ap.add_argument("--h", type=float, default=0.0005)
    ap.add_argument("--no-left-limit", action="store_true")
    args = ap.parse_args()
    model = json.load(open(args.model))
    pulse, sim = read_csv(args.pulse), read_csv(args.sim)
    res = run_occupant(args, model, pulse, sim) if args.mode == "occupant" else run_controller(args, model, pulse, sim)
    print(json.dumps(res))


if __name__ == "__main__":
    main()

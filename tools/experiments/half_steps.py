"""Would RK4 steps of two pulse-sample intervals keep the 2.5D every-block run within 0.01 deg?

A toy of the question, not occufit's model: one torso pitch coordinate (the example model's
torso inertia about L4/L5 and mass moment), a computed-torque-like controller on the state
sensed 20 ms late, low gains until tp = 0.1 s and high after, the 10 ms excitation and 40 ms
activation lags, a 0.6 g braking ramp sampled at 100 Hz with seeded noise (the shipped series'
pulses have a slope change at every sample). Schemes, each against the same integrator with
32 sub-steps per sample interval:

  knots   occufit's scheme: one RK4 step per sample interval (the samples are knots);
  naive   RK4 steps of two intervals, the midpoint sample inside the step;
  eff     the same, the midpoint stages taking the effective load (a0 + 6 a_mid + a1) / 8
          (RK4's weights then integrate a load linear on each half exactly);
  effexp  eff, and the lags integrated in closed form over the step for the command's
          quadratic through its stage values (the command depends on the state sensed 20 ms
          earlier only, so it is known over a step of at most the delay);
  knotsexp  occufit's steps with the lags in closed form.

Run: python3 tools/experiments/half_steps.py [noise_mps2]. Session 18 measured (max error, deg):
noise 0.05: knots 3.3e-4, knotsexp 6.0e-5, naive 1.4e-2, eff 1.3e-2, effexp 8.8e-4; noise 0.3:
knots 3.3e-4, naive 8.2e-2, eff 1.3e-2, effexp 1.4e-3; noise 0: effexp 8.9e-4 (what is left of
effexp's error does not come from the noise; a cubic for the command through the previous step's
midpoint value too was worse, 1.5e-3 and 8.0e-3: the command carries the load's kinks through
the perceived feedforward, so a cubic across a step boundary fits a kink). The half steps would halve
the evaluations, but effexp's error is near the planar blocks' 1e-3 deg, and the 2.5D model
must reproduce the planar one to round-off (issue 19), so the planar integrator (sim::ext) would
have to change with it and keep its 1e-3 deg against tools/ext_ref.
"""
import math
import random
import sys

random.seed(1)
DT = 0.01
NOISE = float(sys.argv[1]) if len(sys.argv) > 1 else 0.05
T = [-0.2 + i * DT for i in range(251)]
A = [-0.6 * 9.80665 * (0 if x <= 0 else min(x / 0.25, 1)) + random.gauss(0, NOISE) for x in T]
I, ML, G, TH0, D, TAU1, TAU2, TP = 1.82, 6.3, 9.81, -0.26, 0.02, 0.01, 0.04, 0.1


def a_lin(t):
    i = min(max(int(math.floor((t - T[0]) / DT + 1e-9)), 0), len(T) - 2)
    return A[i] + (A[i + 1] - A[i]) * (t - T[i]) / DT


def gains(t):
    return (30 * I, 8 * I) if t < TP else (80 * I, 15 * I)


def plant(q, w, a, e):
    return (ML * (-a * math.cos(q) + G * math.sin(q)) + e) / I


class Run:
    def __init__(self):
        self.recs = []

    def sensed(self, ts):
        """The cubic Hermite continuous extension of the stored steps at ts."""
        if not self.recs or ts <= self.recs[0][0]:
            return (TH0, 0.0)
        for r in reversed(self.recs):
            if r[0] <= ts + 1e-15:
                break
        t0, h, q0, w0, a0, q1, w1, a1 = r
        th = min(max((ts - t0) / h, 0), 1)
        h00, h10, h01, h11 = 2 * th**3 - 3 * th**2 + 1, th**3 - 2 * th**2 + th, -2 * th**3 + 3 * th**2, th**3 - th**2
        return (h00 * q0 + h10 * h * w0 + h01 * q1 + h11 * h * w1, h00 * w0 + h10 * h * a0 + h01 * w1 + h11 * h * a1)

    def command(self, t, a_hat):
        qs, ws = self.sensed(t - D)
        kp, kd = gains(t)
        return -kp * (qs - TH0) - kd * ws - ML * G * math.sin(qs) + ML * a_hat * math.cos(qs)


def run(mode, sub=1):
    r = Run()
    q, w = TH0, 0.0
    x1 = x2 = r.command(T[0], 0.0)
    step = DT / sub if mode in ("knots", "knotsexp") else 2 * DT
    t, out = T[0], {}
    while t < T[-1] - 1e-12:
        h = step
        if t < TP - 1e-9 and TP < t + h - 1e-9:
            h = TP - t
        h = min(h, T[-1] - t)
        tm, t1 = t + h / 2, t + h
        a0, am, a1 = a_lin(t), a_lin(tm), a_lin(t1)
        if mode in ("eff", "effexp") and abs(h - 2 * DT) < 1e-12:
            am = (a0 + 6 * am + a1) / 8
        perceived = lambda tt, aa: aa if tt >= TP else 0.0
        # A step ending on tp takes its last stage just before it (the low gains), as occufit's.
        t1e = t1 - 1e-13 if abs(t1 - TP) < 1e-12 else t1
        u = [r.command(t, perceived(t, a0)), r.command(tm, perceived(tm, am)), r.command(t1e, perceived(t1e, a1))]
        closed = mode in ("effexp", "knotsexp")
        if closed:
            c0, c2 = u[0], 2 * (u[2] - 2 * u[1] + u[0]) / h**2
            c1 = (u[2] - u[0]) / h - c2 * h
            p = lambda s: c0 + c1 * s + c2 * s * s - TAU1 * (c1 + 2 * c2 * s) + 2 * TAU1**2 * c2
            dp = lambda s: c1 + 2 * c2 * s - 2 * TAU1 * c2
            qf = lambda s: p(s) - TAU2 * dp(s) + TAU2**2 * 2 * c2
            c = x1 - p(0)
            k = c * TAU1 / (TAU1 - TAU2)
            dd = x2 - qf(0) - k
            lag1 = lambda s: p(s) + c * math.exp(-s / TAU1)
            lag2 = lambda s: qf(s) + k * math.exp(-s / TAU1) + dd * math.exp(-s / TAU2)
            e = [lag2(0), lag2(h / 2), lag2(h / 2), lag2(h)]

        def f(y, i):
            q, w, x1, x2 = y
            a = [a0, am, am, a1][i]
            if closed:
                return (w, plant(q, w, a, e[i]), 0.0, 0.0)
            return (w, plant(q, w, a, x2), (u[[0, 1, 1, 2][i]] - x1) / TAU1, (x1 - x2) / TAU2)

        y = (q, w, x1, x2)
        k1 = f(y, 0)
        k2 = f(tuple(y[j] + h / 2 * k1[j] for j in range(4)), 1)
        k3 = f(tuple(y[j] + h / 2 * k2[j] for j in range(4)), 2)
        k4 = f(tuple(y[j] + h * k3[j] for j in range(4)), 3)
        yn = tuple(y[j] + h / 6 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]) for j in range(4))
        if closed:
            yn = (yn[0], yn[1], lag1(h), lag2(h))
        r.recs.append((t, h, q, w, k1[1], yn[0], yn[1], plant(yn[0], yn[1], a1, yn[3])))
        q, w, x1, x2 = yn
        t = round(t1, 12)
        out[round(t, 9)] = q
    return out


ref = run("knots", 32)
for m in ["knots", "knotsexp", "naive", "eff", "effexp"]:
    o = run(m)
    err = max(abs(o[k] - ref[k]) for k in o if k in ref)
    print(f"{m:7} noise {NOISE} m/s^2: max error {math.degrees(err):.2e} deg")

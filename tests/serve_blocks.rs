//! `occufit serve` with every extension block (`occufit model --example`, both planes): the
//! occupant session reproduces `occufit simulate` (angles and belt force); a client coupling its
//! own body (occufit's plant types with passive joints, contacts and belt: the client's body in
//! controller mode) to the server's controller (delay, lags, reference weights) reproduces it too;
//! the time rule (repeated times re-evaluate) holds with the blocks.

mod common;
mod serve_support;

use common::ramp_pulse;
use nalgebra::SVector;
use occufit::model::body::{Body, Trig};
use occufit::modelfile::blocks::example_model;
use occufit::modelfile::ModelFile;
use occufit::serve::stepper::{controller_from_model, Accel, StepOptions};
use occufit::serve::ServeConfig;
use occufit::signal::{Plane, Pulse};
use occufit::sim::{simulate, SimOptions, Trace};
use serde_json::{json, Value};
use serve_support::{f64s, Client, TestServer};

fn hello(c: &mut Client, mode: &str, m: &ModelFile) -> Value {
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": mode, "model": serde_json::to_value(m).unwrap()}));
    assert_eq!(r["type"], "ready", "{r}");
    r
}

/// The example model with a given onset (as a fit file has it), the pulse's onset at 0.
fn example(plane: Plane) -> ModelFile {
    let mut m = example_model(plane);
    m.controller.onset_s = Some(0.0);
    m
}

/// A braking (sagittal) or lane-change-like (lateral, to the left: the body leans right) pulse.
fn pulse(plane: Plane) -> Pulse {
    match plane {
        Plane::Sagittal => ramp_pulse(-0.2, 1.5, 0.01, 0.0, -0.9),
        Plane::Lateral => ramp_pulse(-0.2, 1.5, 0.01, 0.0, 0.6),
    }
}

/// The accelerations of a step message for the in-plane `a_h`.
fn accel_fields(plane: Plane, ah: f64) -> (f64, f64) {
    match plane {
        Plane::Sagittal => (ah, 0.0),
        Plane::Lateral => (0.0, -ah),
    }
}

fn max_angle_diff(got: &[Vec<f64>], want: &Trace) -> f64 {
    let mut d: f64 = 0.0;
    for (k, col) in want.angles_deg.iter().enumerate() {
        for (i, w) in col.iter().enumerate() {
            d = d.max((got[i][k] - w).abs());
        }
    }
    d
}

#[test]
fn occupant_with_every_block_reproduces_simulate() {
    let server = TestServer::start(ServeConfig::default());
    for plane in [Plane::Sagittal, Plane::Lateral] {
        let mut detected = example(plane);
        detected.controller.onset_s = None;
        for (what, m) in [("given onset", example(plane)), ("detected onset", detected)] {
            let p = pulse(plane);
            let mut c = server.client();
            let ready = hello(&mut c, "occupant", &m);
            assert_eq!(ready["columns"], json!(m.angle_columns()));
            let (mut angles, mut belt) = (Vec::new(), Vec::new());
            for (&t, &a) in p.time_s.iter().zip(&p.a_h_mps2) {
                let (ax, ay) = accel_fields(plane, a);
                let r = c.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": ax, "accel_y_mps2": ay}));
                assert_eq!(r["type"], "state", "{r}");
                angles.push(f64s(&r["relative_deg"]));
                belt.push(r["belt_force_kN"].as_f64().expect("a belt force with a belt"));
            }
            let want = simulate(&m, &p, &p.time_s, &SimOptions::default()).unwrap();
            let d = max_angle_diff(&angles, &want);
            let wb = want.belt_force_kn.as_ref().unwrap();
            let peak = wb.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let db = belt.iter().zip(wb).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            eprintln!("occupant {plane:?} {what}: {d:.2e} deg, belt {db:.2e} kN of peak {peak:.3} kN");
            // The same integrator on the same samples: equal to rounding.
            assert!(d < 1e-9, "{plane:?} {what}: {d} deg from occufit simulate");
            assert!(db <= 1e-9 * peak.max(1.0), "{plane:?} {what}: belt {db} kN");
            let moved = want.angles_deg[0].iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(moved > 1.0 && peak > 0.05, "the pulse must move the torso ({moved} deg) and load the belt ({peak} kN)");
        }
    }
}

/// The client's body: occufit's plant with every block of the model (passive joints, contacts,
/// belt: in controller mode they are the client's), integrated by the client's own classical RK4
/// (steps of at most `h`, onto the pulse's samples and `tp`), each stage one controller `step`.
/// Like `occufit simulate`, the client keeps each contact's and the belt's mode fixed over a step
/// and ends a step on a switch: after the two midpoint stages it predicts the step's end; when a
/// switching function changes sign there it shortens the step to the predicted crossing (its
/// stages then re-evaluate times after the committed one, as the time rule allows) and repeats
/// until the crossing is within 1e-9 s. Returns the relative angles at the pulse's samples.
fn coupled(m: &ModelFile, p: &Pulse, tp: f64, h_max: f64, mut ctrl: impl FnMut(f64, f64, &[f64; 2], &[f64; 2]) -> [f64; 2]) -> Vec<Vec<f64>> {
    type V = SVector<f64, 2>;
    let body = Body::<2>::new(m);
    let mut f = |t: f64, ah: f64, phi: &V, w: &V, modes: u64| -> V {
        let tau = ctrl(t, ah, &[phi[0], phi[1]], &[w[0], w[1]]);
        let e = V::new(tau[0] - tau[1], tau[1]);
        body.acceleration(t, &Trig::of(phi), phi, w, ah, &e, modes)
    };
    let ts = &p.time_s;
    let mut knots: Vec<f64> = ts[1..].iter().copied().filter(|&t| (t - tp).abs() > 1e-12).collect();
    if tp > ts[0] && tp <= ts[ts.len() - 1] {
        knots.push(tp);
    }
    knots.sort_by(f64::total_cmp);
    let phi0 = body.phi0;
    let (mut phi, mut w, mut t) = (phi0, V::zeros(), ts[0]);
    let mut modes = body.modes_of(t, &phi, &w);
    let mut out = vec![vec![0.0, 0.0]];
    for &b in &knots {
        let (a0, a1) = (p.at(t), p.at(b));
        let (t_int, dt_int) = (t, b - t);
        let ah = |x: f64| a0 + (a1 - a0) * (x - t_int) / dt_int;
        while t < b {
            let ta = t;
            let mut hh = (b - ta).min(h_max);
            if b - ta - hh < 1e-9 {
                hh = b - ta;
            }
            let k1 = f(ta, ah(ta), &phi, &w, modes);
            loop {
                let end = if hh == b - ta { b } else { ta + hh };
                let tm = ta + 0.5 * hh;
                let (p2, w2) = (phi + w * (0.5 * hh), w + k1 * (0.5 * hh));
                let k2 = f(tm, ah(tm), &p2, &w2, modes);
                let (p3, w3) = (phi + w2 * (0.5 * hh), w + k2 * (0.5 * hh));
                let k3 = f(tm, ah(tm), &p3, &w3, modes);
                // The end predicted with k4 ~ k3: does an element switch within the step?
                let pred = |th: f64| (phi + (w + (w2 + w3) * 2.0 + w3) * (th * hh / 6.0), w + (k1 + (k2 + k3) * 2.0 + k3) * (th * hh / 6.0));
                let switched = |th: f64| {
                    let (pp, pw) = pred(th);
                    body.modes_of(ta + th * hh, &pp, &pw) != modes
                };
                if hh > 1e-9 && switched(1.0) {
                    let (mut lo, mut hi) = (0.0, 1.0);
                    for _ in 0..40 {
                        let mid = 0.5 * (lo + hi);
                        if switched(mid) {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    let new_h = (hi * hh).max(1e-9).min(hh);
                    if new_h < hh {
                        hh = new_h;
                        continue;
                    }
                }
                let tb = if end == b && b == tp { b.next_down() } else { end };
                let (p4, w4) = (phi + w3 * hh, w + k3 * hh);
                let k4 = f(tb, ah(tb), &p4, &w4, modes);
                phi += (w + (w2 + w3) * 2.0 + w4) * (hh / 6.0);
                w += (k1 + (k2 + k3) * 2.0 + k4) * (hh / 6.0);
                t = end;
                break;
            }
            modes = body.modes_of(t, &phi, &w);
        }
        if ts.iter().any(|&x| (x - b).abs() <= 1e-12) {
            out.push(vec![(phi[0] - phi0[0]).to_degrees(), (phi[1] - phi0[1]).to_degrees()]);
        }
    }
    out
}

/// Over TCP: the client's RK4 at 0.5 ms (the server reconstructs the delayed state and the lag
/// input from the states it receives, stage states included, which makes the coupled scheme
/// second order in the client's step: for this model 6e-2 deg at 10 ms, 6e-4 at 1 ms, 1.5e-4
/// at 0.5 ms against `occufit simulate` at the same step, measured): within 1e-3 deg of
/// `occufit simulate` at the same step. Against `occufit simulate` at its default 10 ms step the
/// difference also holds that simulator's own discretisation error (measured against a 0.1 ms
/// reference: 4e-4 deg sagittal, 1.7e-3 deg lateral, inside its 0.01 deg contract): 3e-3 deg.
#[test]
fn controller_with_every_block_coupled_over_tcp_reproduces_simulate() {
    let server = TestServer::start(ServeConfig::default());
    for plane in [Plane::Sagittal, Plane::Lateral] {
        let m = example(plane);
        let p = pulse(plane);
        let mut c = server.client();
        let ready = hello(&mut c, "controller", &m);
        let tp = ready["tp_s"].as_f64().expect("tp known from the given onset");
        let h = 0.0005;
        let mut n_high = 0;
        let got = coupled(&m, &p, tp, h, |t, ah, phi, w| {
            let (x, y) = accel_fields(plane, ah);
            let r = c.rq(&json!({"type": "step", "t_s": t, "accel_x_mps2": x, "accel_y_mps2": y, "angles_rad": phi, "rates_radps": w}));
            assert_eq!(r["type"], "torques", "{r}");
            n_high += usize::from(r["gains"] == "high");
            let tau = f64s(&r["joint_torques_nm"]);
            [tau[0], tau[1]]
        });
        assert!(n_high > 100);
        let want = simulate(&m, &p, &p.time_s, &SimOptions::default()).unwrap();
        let same = simulate(&m, &p, &p.time_s, &SimOptions { max_step_s: h, ..SimOptions::default() }).unwrap();
        let (d, ds) = (max_angle_diff(&got, &want), max_angle_diff(&got, &same));
        eprintln!("controller coupling {plane:?}, every block, client step {h} s: {d:.2e} deg from occufit simulate, {ds:.2e} at the same step");
        assert!(ds < 1e-3 && d < 3e-3, "{plane:?}: {d} / {ds} deg");
        let moved = want.angles_deg[0].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(moved > 1.0, "{moved}");
    }
}

/// The in-process component converges to `occufit simulate` as the client's step shrinks
/// (second order): the error at 1 ms is at most a third of that at 2 ms.
#[test]
fn controller_coupling_converges_with_the_client_step() {
    for plane in [Plane::Sagittal, Plane::Lateral] {
        let m = example(plane);
        let p = pulse(plane);
        let tp = m.controller.onset_s.unwrap() + m.controller.reaction_time_s;
        let err = |h: f64| {
            let mut ctrl = controller_from_model(&m, &StepOptions::default()).unwrap();
            let got = coupled(&m, &p, tp, h, |t, ah, phi, w| {
                let (x, y) = accel_fields(plane, ah);
                let o = ctrl.step(t, Accel { x_mps2: x, y_mps2: y }, phi, w).unwrap();
                [o.joint_torques_nm[0], o.joint_torques_nm[1]]
            });
            max_angle_diff(&got, &simulate(&m, &p, &p.time_s, &SimOptions { max_step_s: h, ..SimOptions::default() }).unwrap())
        };
        let (e2, e1) = (err(0.002), err(0.001));
        eprintln!("{plane:?}: {e2:.2e} deg at 2 ms, {e1:.2e} at 1 ms");
        assert!(e1 < e2 / 3.0 && e1 < 1e-3, "{plane:?}: {e2} -> {e1}");
    }
}

/// Repeated times re-evaluate from the committed state with every block: a probe with other
/// angles at a time, then the real state at the same time, gives the answers of a session that
/// never saw the probe; going back before the committed time is refused.
#[test]
fn repeated_times_with_every_block() {
    let m = example(Plane::Sagittal);
    let p = pulse(Plane::Sagittal);
    let mut a = controller_from_model(&m, &StepOptions::default()).unwrap();
    let mut b = controller_from_model(&m, &StepOptions::default()).unwrap();
    let mut phi = [m.segments[0].initial_angle_deg.to_radians(), m.segments[1].initial_angle_deg.to_radians()];
    for (i, (&t, &ah)) in p.time_s.iter().zip(&p.a_h_mps2).enumerate() {
        let acc = Accel { x_mps2: ah, y_mps2: 0.0 };
        let x = i as f64;
        phi[0] += 0.001 * (0.1 * x).sin();
        phi[1] -= 0.0015 * (0.07 * x).cos();
        let w = [0.1 * (0.1 * x).cos(), -0.1 * (0.07 * x).sin()];
        if i % 3 == 1 {
            a.step(t, acc, &[phi[0] + 0.3, phi[1] - 0.2], &[2.0, -1.0]).unwrap();
        }
        let ra = a.step(t, acc, &phi, &w).unwrap();
        let rb = b.step(t, acc, &phi, &w).unwrap();
        assert_eq!(ra.joint_torques_nm, rb.joint_torques_nm, "t {t}");
    }
    let e = a.step(p.time_s[p.time_s.len() - 3], Accel::default(), &phi, &[0.0, 0.0]).unwrap_err();
    assert!(e.to_string().contains("not after the last committed time"), "{e}");
}

#[test]
fn occupant_that_gives_up_on_switches_reports_simulates_error_and_keeps_its_last_good_state() {
    // The example's backrest and belt switch under the braking pulse; with a limit below their
    // number (the largest of 0..=3 that `occufit simulate` gives up at) the run gives up part way.
    let m = example(Plane::Sagittal);
    let p = pulse(Plane::Sagittal);
    let gives_up = |n: u32| simulate(&m, &p, &p.time_s, &SimOptions { max_switches: Some(n), ..SimOptions::default() }).err();
    let limit = (0..4).rev().find(|&n| gives_up(n).is_some()).expect("the example switches under the pulse");
    let want = gives_up(limit).unwrap().to_string();
    assert!(want.contains(&format!("more than {limit} contact or belt switches")), "{want}");
    let ok = simulate(&m, &p, &p.time_s, &SimOptions::default()).unwrap();

    let server = TestServer::start(ServeConfig::default());
    let mut c = server.client();
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": "occupant", "model": serde_json::to_value(&m).unwrap(), "max_switches": limit}));
    assert_eq!(r["type"], "ready", "{r}");
    let advance = |c: &mut Client, i: usize| c.rq(&json!({"type": "advance", "t_s": p.time_s[i], "accel_x_mps2": p.a_h_mps2[i]}));
    let mut failed_at = None;
    for i in 0..p.time_s.len() {
        let r = advance(&mut c, i);
        if r["type"] == "error" {
            failed_at = Some((i, r));
            break;
        }
        // Up to the give-up the state is the run's without a limit (the same steps).
        let rel = f64s(&r["relative_deg"]);
        assert!(rel.iter().all(|v| v.is_finite()), "{r}");
        assert!((rel[0] - ok.angles_deg[0][i]).abs() < 1e-9, "{r}");
    }
    let (i, r) = failed_at.expect("the session must give up");
    assert!(i > 10, "gave up at sample {i}");
    assert_eq!(r["code"], "simulation_failed", "{r}");
    assert_eq!(r["message"].as_str().unwrap(), want, "the message of `occufit simulate`");
    // The session's state is the last good one: the same advance gives up the same way (from the
    // committed state, not from NaN), and going back before it is a time error, not NaN.
    let again = advance(&mut c, i);
    assert_eq!(again["message"], r["message"], "{again}");
    let back = advance(&mut c, i - 1);
    assert_eq!(back["code"], "bad_time", "{back}");
    assert_eq!(c.rq(&json!({"type": "ping"}))["type"], "pong");
}

//! `occufit serve` with combined (2.5D) models (`../shared/spec/combined.md`): an occupant
//! session fed a pulse sample by sample reproduces `occufit simulate` (`sim::combined`) of the
//! same model on the same pulse for the fixtures of `tests/fixtures/combined/` (coupled and
//! planar internal models, every block); the time rule (a repeated time re-evaluates from the
//! committed state); both accelerations required, named when missing; the controller answers
//! `Controller25`'s law as joint torques of both planes, and a client coupling occufit's own
//! `Body25` to it by RK4 reproduces the simulator's closed loop (exactly without delay and lags,
//! to second order in the client's step with them).

mod serve_support;

use nalgebra::SVector;
use occufit::control::combined::Controller25;
use occufit::model::combined::Trig25;
use occufit::modelfile::combined::CombinedFile;
use occufit::modelfile::AnyModel;
use occufit::serve::ServeConfig;
use occufit::signal::Loads;
use occufit::sim::combined::CombinedPrepared;
use occufit::sim::{SimOptions, Trace};
use serde_json::{json, Value};
use serve_support::{f64s, Client, TestServer};
use std::path::PathBuf;

fn case(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/combined").join(name)
}

/// The fixture's model (as the server will read it), its JSON and its pulse.
fn fixture(name: &str) -> (CombinedFile, Value, Loads) {
    let dir = case(name);
    let AnyModel::Combined(m) = AnyModel::load(&dir.join("model.json")).unwrap() else { panic!("{name}: not a combined model") };
    let json: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    let loads = occufit::cli::simulate::read_loads(&dir.join("pulse.csv")).unwrap();
    (m, json, loads)
}

fn general() -> SimOptions {
    SimOptions { allow_fast_path: false, ..SimOptions::default() }
}

fn hello(c: &mut Client, mode: &str, model: &Value) -> Value {
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": mode, "model": model}));
    assert_eq!(r["type"], "ready", "{r}");
    r
}

/// Advance through every sample; optionally probe every fifth time first with another
/// acceleration (re-evaluated away by the real one). Returns the relative angles and the belt
/// force per sample.
fn run_session(c: &mut Client, l: &Loads, probe: bool) -> (Vec<Vec<f64>>, Vec<Option<f64>>) {
    let (mut angles, mut belt) = (Vec::new(), Vec::new());
    for (i, &t) in l.x.time_s.iter().enumerate() {
        let (ax, ay) = (l.x.a_h_mps2[i], l.y.a_h_mps2[i]);
        if probe && i % 5 == 3 {
            let r = c.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": ax + 3.0, "accel_y_mps2": -ay}));
            assert_eq!(r["type"], "state", "{r}");
        }
        let r = c.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": ax, "accel_y_mps2": ay}));
        assert_eq!(r["type"], "state", "{r}");
        angles.push(f64s(&r["relative_deg"]));
        belt.push(r["belt_force_kN"].as_f64());
    }
    (angles, belt)
}

fn max_diff(got: &[Vec<f64>], want: &Trace) -> f64 {
    let mut d: f64 = 0.0;
    for (c, col) in want.angles_deg.iter().enumerate() {
        for (i, w) in col.iter().enumerate() {
            d = d.max((got[i][c] - w).abs());
        }
    }
    d
}

#[test]
fn occupant_session_reproduces_simulate_on_the_fixtures() {
    let server = TestServer::start(ServeConfig::default());
    // The base coupled model, the planar internal model, every block (coupled and planar),
    // two reaction times with delayed feedforward, the belt alone, contacts alone, and
    // N = 3 too.
    for name in ["base_coupled", "base_planar", "all_coupled", "all_planar", "two_tr_delayed_planar", "belt", "contacts", "base_coupled_n3", "all_planar_n3"] {
        let (m, json, l) = fixture(name);
        let mut c = server.client();
        let ready = hello(&mut c, "occupant", &json);
        assert_eq!(ready["plane"], "combined");
        assert_eq!(ready["columns"], json!(m.angle_columns()), "{name}");
        let n = m.segments.len();
        assert_eq!(ready["coordinates"].as_array().unwrap().len(), 2 * n);
        assert_eq!(ready["coordinates"][0], json!(format!("{}_theta_rad", m.segments[0].name)));
        assert_eq!(ready["coordinates"][n], json!(format!("{}_psi_rad", m.segments[0].name)));
        let (got, belt) = run_session(&mut c, &l, false);
        let want = occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &general()).unwrap();
        let d = max_diff(&got, &want);
        // The same steps in the same order as the batch run: equal but for the last sample
        // (where the batch run ends on its output time, the stepper on the knot within 1e-12 s).
        assert!(d <= 1e-9, "{name}: session vs simulate (general path): {d} deg");
        if let Some(wb) = &want.belt_force_kn {
            let db = belt.iter().zip(wb).fold(0.0f64, |a, (g, w)| a.max((g.expect("a belt force") - w).abs()));
            assert!(db <= 1e-9, "{name}: belt {db} kN");
        } else {
            assert!(belt.iter().all(Option::is_none));
        }
        // `occufit simulate` itself (the closed form after perception where it holds).
        let fast = occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &SimOptions::default()).unwrap();
        let df = max_diff(&got, &fast);
        assert!(df <= 1e-4, "{name}: session vs occufit simulate: {df} deg");
        eprintln!("{name}: session vs general path {d:.1e} deg, vs occufit simulate {df:.1e} deg");
    }
}

#[test]
fn repeated_times_re_evaluate_and_both_accelerations_are_required() {
    let server = TestServer::start(ServeConfig::default());
    let (m, json, l) = fixture("all_coupled");
    let mut plain = server.client();
    hello(&mut plain, "occupant", &json);
    let (a, _) = run_session(&mut plain, &l, false);
    let mut probed = server.client();
    hello(&mut probed, "occupant", &json);
    let (b, _) = run_session(&mut probed, &l, true);
    // The probes (another acceleration at the same time, every fifth sample) leave no trace.
    assert_eq!(a, b);
    let want = occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &general()).unwrap();
    assert!(max_diff(&b, &want) <= 1e-9);
    // Going back before the committed time is refused; the session goes on.
    let t = l.x.time_s[l.x.time_s.len() - 3];
    let r = probed.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": 0.0, "accel_y_mps2": 0.0}));
    assert_eq!(r["code"], "bad_time", "{r}");
    // A combined model needs both accelerations: the missing one is named.
    let mut c = server.client();
    hello(&mut c, "occupant", &json);
    let r = c.rq(&json!({"type": "advance", "t_s": 0.0, "accel_x_mps2": 1.0}));
    assert_eq!((r["code"].as_str(), r["field"].as_str()), (Some("bad_field"), Some("accel_y_mps2")), "{r}");
    let r = c.rq(&json!({"type": "advance", "t_s": 0.0, "accel_y_mps2": 1.0}));
    assert_eq!(r["field"], "accel_x_mps2", "{r}");
    let r = c.rq(&json!({"type": "advance", "t_s": 0.0, "accel_x_mps2": 0.0, "accel_y_mps2": 0.0}));
    assert_eq!(r["type"], "state", "{r}");
    assert_eq!(f64s(&r["angles_rad"]).len(), 2 * m.segments.len());
    // The built-in 2.5D model by name.
    let mut d = server.client();
    let r = d.rq(&json!({"type": "hello", "version": 1, "mode": "occupant", "default_model": "combined"}));
    assert_eq!((r["type"].as_str(), r["plane"].as_str()), (Some("ready"), Some("combined")), "{r}");
    assert_eq!(r["columns"], json!(["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"]));
}

#[test]
fn controller_answers_the_combined_law_as_joint_torques_of_both_planes() {
    let server = TestServer::start(ServeConfig::default());
    for name in ["base_coupled", "base_planar", "two_tr_delayed_planar", "refw", "mismatch_coupled"] {
        let (m, json, l) = fixture(name);
        let mut c = server.client();
        let ready = hello(&mut c, "controller", &json);
        let n = m.segments.len();
        assert_eq!(ready["joint_torques"][0], json!(format!("{}_pitch_joint_torque_nm", m.segments[0].name)));
        assert_eq!(ready["joint_torques"][n], json!(format!("{}_roll_joint_torque_nm", m.segments[0].name)));
        // The reference: Controller25 with the offline onset and Tr per plane.
        let onset = l.detect_onset().unwrap();
        let tr = m.controller.reaction_time_s.per_plane();
        let prep = CombinedPrepared::<4>::new(&m);
        let cc = &m.controller;
        let ctl = Controller25 { schedule: prep.schedule(&cc.gains.sagittal, &cc.gains.lateral, onset, tr), ..prep.ctl.clone() };
        let mut worst: f64 = 0.0;
        let mut saw_high = false;
        for (i, &t) in l.x.time_s.iter().enumerate() {
            let x = i as f64;
            let q = SVector::<f64, 4>::from_fn(|k, _| prep.body.q0[k] + 0.02 * (0.1 * x + k as f64).sin());
            let w = SVector::<f64, 4>::from_fn(|k, _| 0.3 * (0.07 * x - k as f64).cos());
            let (ax, ay) = (l.x.a_h_mps2[i], l.y.a_h_mps2[i]);
            if i % 7 == 2 {
                // A probe with another state at the same time, re-evaluated away.
                let r = c.rq(
                    &json!({"type": "step", "t_s": t, "accel_x_mps2": ax, "accel_y_mps2": ay, "angles_rad": (q * 1.1).as_slice(), "rates_radps": w.as_slice()}),
                );
                assert_eq!(r["type"], "torques", "{r}");
            }
            let r = c.rq(&json!({"type": "step", "t_s": t, "accel_x_mps2": ax, "accel_y_mps2": ay, "angles_rad": q.as_slice(), "rates_radps": w.as_slice()}));
            assert_eq!(r["type"], "torques", "{r}");
            if r["tp_s"].is_number() {
                assert_eq!(r["tp_s"].as_f64(), Some(onset + tr[0]), "{name}");
                assert_eq!(r["tp_lateral_s"].as_f64(), Some(onset + tr[1]), "{name}");
            }
            saw_high |= r["gains"] == "high";
            let got = f64s(&r["joint_torques_nm"]);
            let e = ctl.command(t, &Trig25::of(&q), &q, &w, ctl.perceived(t, [ax, ay], &l));
            // tau_k = sum_(j >= k) E_j, in each plane.
            let want = [e[0] + e[1], e[1], e[2] + e[3], e[3]];
            for (g, wv) in got.iter().zip(&want) {
                worst = worst.max((g - wv).abs() / wv.abs().max(1.0));
            }
        }
        assert!(saw_high, "{name}");
        // The same law on the same numbers: round-off only.
        assert!(worst <= 1e-12, "{name}: torques vs Controller25::command: {worst} (relative)");
    }
    let mut c = server.client();
    // A wrong number of coordinates is named.
    let (_, json, _) = fixture("base_coupled");
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": "controller", "model": json}));
    assert_eq!(r["type"], "ready", "{r}");
    let r = c.rq(&json!({"type": "step", "t_s": 0.0, "accel_x_mps2": 0.0, "accel_y_mps2": 0.0, "angles_rad": [0.0, 0.0], "rates_radps": [0.0, 0.0]}));
    assert_eq!((r["code"].as_str(), r["field"].as_str()), (Some("bad_field"), Some("angles_rad")), "{r}");
}

/// RK4 of a client's body (occufit's own `Body25`, passive joints included: the client's body)
/// driven by the stepping controller, one controller evaluation per stage, with the simulator's
/// steps: every sample time and both `tp` are step ends, equal steps of at most `h` between, the
/// stage at a step's end on `tp` with `Side::Left`. Returns `q` at the sample times.
fn couple(m: &CombinedFile, l: &Loads, onset: f64, h: f64) -> Vec<SVector<f64, 4>> {
    use occufit::serve::stepper::{controller_from_any, Accel, Side, StepOptions};
    let mut ctrl = controller_from_any(&AnyModel::Combined(m.clone()), &StepOptions { onset_s: Some(onset), ..StepOptions::default() }).unwrap();
    let body = CombinedPrepared::<4>::new(m).body;
    let tp = m.controller.reaction_time_s.per_plane().map(|tr| onset + tr);
    let ts = &l.x.time_s;
    let mut knots: Vec<f64> = ts.iter().copied().chain(tp).collect();
    if m.controller.feedforward == occufit::modelfile::Feedforward::Delayed {
        // The kinks of the delayed perception.
        for (p, tr) in m.controller.reaction_time_s.per_plane().into_iter().enumerate() {
            knots.extend(ts.iter().map(|t| t + tr).filter(|&t| t > tp[p]));
        }
    }
    knots.retain(|&t| t > ts[0] && t <= ts[ts.len() - 1]);
    knots.sort_by(f64::total_cmp);
    // Merged within 1e-12 s, a `tp` kept where it merges (as the simulator does).
    let mut merged: Vec<f64> = Vec::new();
    for k in knots {
        match merged.last_mut() {
            Some(l) if k - *l <= 1e-12 => {
                if tp.contains(&k) {
                    *l = k;
                }
            }
            _ => merged.push(k),
        }
    }
    let knots = merged;
    let (mut q, mut w) = (body.q0, SVector::<f64, 4>::zeros());
    let mut out = vec![q];
    let (mut t, mut cx, mut cy) = (ts[0], 0, 0);
    let mut f = |t: f64, side: Side, a: [f64; 2], q: &SVector<f64, 4>, w: &SVector<f64, 4>| {
        let tau = ctrl.step_on(t, Accel { x_mps2: a[0], y_mps2: a[1] }, q.as_slice(), w.as_slice(), side).unwrap().joint_torques_nm;
        // Back to generalised torques: E_j = tau_j - tau_(j+1) in each plane.
        let e = SVector::<f64, 4>::new(tau[0] - tau[1], tau[1], tau[2] - tau[3], tau[3]);
        body.acceleration(side.eval_time(t), &Trig25::of(q), q, w, a[0], a[1], &e, 0)
    };
    for &b in &knots {
        let (ax0, axs) = l.x.segment_on(t, b, &mut cx);
        let (ay0, ays) = l.y.segment_on(t, b, &mut cy);
        let t_int = t;
        let a = |x: f64| [ax0 + axs * (x - t_int), ay0 + ays * (x - t_int)];
        let end_side = if tp.iter().any(|&p| (b - p).abs() <= 1e-12) { Side::Left } else { Side::Right };
        let n = ((b - t) / h - 1e-9).ceil().max(1.0) as usize;
        let hs = (b - t) / n as f64;
        for s in 0..n {
            let ta = t;
            let last = s + 1 == n;
            let hh = if last { b - ta } else { hs };
            let tb = if last { b } else { ta + hh };
            let tm = ta + 0.5 * hh;
            let k1 = (w, f(ta, Side::Right, a(ta), &q, &w));
            let (q2, w2) = (q + k1.0 * (0.5 * hh), w + k1.1 * (0.5 * hh));
            let k2 = (w2, f(tm, Side::Right, a(tm), &q2, &w2));
            let (q3, w3) = (q + k2.0 * (0.5 * hh), w + k2.1 * (0.5 * hh));
            let k3 = (w3, f(tm, Side::Right, a(tm), &q3, &w3));
            let (q4, w4) = (q + k3.0 * hh, w + k3.1 * hh);
            let side = if last { end_side } else { Side::Right };
            let k4 = (w4, f(tb, side, a(tb), &q4, &w4));
            q += (k1.0 + (k2.0 + k3.0) * 2.0 + k4.0) * (hh / 6.0);
            w += (k1.1 + (k2.1 + k3.1) * 2.0 + k4.1) * (hh / 6.0);
            t = tb;
        }
        if ts.iter().any(|&x| (x - b).abs() <= 1e-12) {
            out.push(q);
        }
    }
    out
}

/// The largest difference of the projected relative angles of `q` (at the sample times) from
/// `want`'s columns, deg.
fn max_projected_diff(q: &[SVector<f64, 4>], want: &Trace) -> f64 {
    use occufit::model::combined::projected;
    let p0 = projected(&q[0]);
    let mut worst: f64 = 0.0;
    for (i, qi) in q.iter().enumerate() {
        let p = projected(qi);
        for c in 0..4 {
            worst = worst.max(((p[c] - p0[c]).to_degrees() - want.angles_deg[c][i]).abs());
        }
    }
    worst
}

#[test]
fn controller_coupled_to_the_clients_body_reproduces_the_closed_loop() {
    for name in ["base_coupled", "base_planar", "two_tr_delayed_planar", "refw", "mismatch_coupled", "passive_both_planar"] {
        let (m, _, l) = fixture(name);
        let onset = l.detect_onset().unwrap();
        let q = couple(&m, &l, onset, 0.001);
        assert_eq!(q.len(), l.x.time_s.len(), "{name}");
        // The simulator with the same step bound and knots: the same RK4 on the same law.
        let want =
            occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &SimOptions { max_step_s: 0.001, allow_fast_path: false, ..SimOptions::default() }).unwrap();
        let worst = max_projected_diff(&q, &want);
        let moved = want.angles_deg.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        eprintln!("{name}: client RK4 at 1 ms with the controller vs simulate at 1 ms: {worst:.1e} deg (motion {moved:.2} deg)");
        // Only the order of floating-point operations differs (joint torques and back, the sines).
        assert!(worst <= 1e-9 && moved > 1.0, "{name}: {worst} deg");
    }
}

#[test]
fn controller_with_delay_and_lags_coupled_to_the_clients_body_reproduces_simulate() {
    // The sensed state interpolated from the states received (cubic Hermite) and the lags
    // integrated with the command linear over each client step: second order in the step.
    for name in ["delay", "lag1", "lag2_planar"] {
        let (m, _, l) = fixture(name);
        let onset = l.detect_onset().unwrap();
        // The simulator converged (0.2 ms steps; at its default 10 ms its own error is up to
        // 4e-4 deg with lags of 10 ms).
        let want = occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &SimOptions { max_step_s: 0.0002, ..general() }).unwrap();
        let moved = want.angles_deg.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut errs = Vec::new();
        for h in [0.001, 0.0005] {
            errs.push(max_projected_diff(&couple(&m, &l, onset, h), &want));
        }
        eprintln!(
            "{name}: client RK4 with the controller vs occufit simulate at 0.2 ms: {:.1e} deg at 1 ms, {:.1e} deg at 0.5 ms (motion {moved:.2} deg)",
            errs[0], errs[1]
        );
        assert!(moved > 1.0 && errs[0] < TOL_1MS_DEG && errs[1] < errs[0], "{name}: {errs:?}");
    }
}

/// Within the 0.01 deg of combined.md's accuracy contract by a factor of 10.
const TOL_1MS_DEG: f64 = 1e-3;

#[test]
fn hostile_messages_to_combined_sessions_get_replies() {
    let server = TestServer::start(ServeConfig::default());
    let (_, json, _) = fixture("all_coupled");
    for mode in ["occupant", "controller"] {
        let mut c = server.client();
        hello(&mut c, mode, &json);
        let kind = if mode == "occupant" { "advance" } else { "step" };
        let q = json!([0.0, 0.0, 0.0, 0.0]);
        let frames = [
            json!({"type": kind, "t_s": 0.0, "accel_x_mps2": 1e300, "accel_y_mps2": -1e300, "angles_rad": q, "rates_radps": q}),
            json!({"type": kind, "t_s": 0.0, "accel_x_mps2": 0.0, "accel_y_mps2": "x", "angles_rad": q, "rates_radps": q}),
            json!({"type": kind, "t_s": 0.0, "accel_x_mps2": 0.0, "accel_y_mps2": 0.0, "angles_rad": [1e300, -1e300, 1e300, 0.0], "rates_radps": [1e300, 0.0, 0.0, -1e300]}),
            json!({"type": kind, "t_s": 0.01, "accel_x_mps2": 1e8, "accel_y_mps2": -1e8, "angles_rad": [0.0, 0.0, 0.0], "rates_radps": q}),
            json!({"type": kind, "t_s": 0.02, "accel_x_mps2": 1e8, "accel_y_mps2": -1e8, "angles_rad": q, "rates_radps": q}),
            json!({"type": kind, "t_s": 0.03, "accel_x_mps2": -1e8, "accel_y_mps2": 1e8, "angles_rad": q, "rates_radps": q}),
            json!({"type": kind, "t_s": 0.01, "accel_x_mps2": 0.0, "accel_y_mps2": 0.0, "angles_rad": q, "rates_radps": q}),
        ];
        for f in frames {
            // The occupant ignores the state fields it does not take (they are unknown there).
            let mut f = f;
            if mode == "occupant" {
                f.as_object_mut().unwrap().retain(|k, _| !k.ends_with("_rad") && !k.ends_with("_radps"));
            }
            let r = c.rq(&f);
            assert!(["state", "torques", "error"].contains(&r["type"].as_str().unwrap_or("")), "{mode}: {f} -> {r}");
            for v in ["angles_rad", "relative_deg", "joint_torques_nm"] {
                if let Some(a) = r[v].as_array() {
                    assert!(a.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)), "{mode}: {f} -> {r}");
                }
            }
        }
        assert_eq!(c.rq(&json!({"type": "ping"}))["type"], "pong", "{mode}: the session goes on");
    }
    // Bad combined models name the field.
    let mut c = server.client();
    let mut bad = json.clone();
    bad["contacts"][0]["toward"] = json!([0.0, 0.0, 0.0]);
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": "occupant", "model": bad}));
    assert_eq!(r["code"], "bad_model", "{r}");
    assert!(r["field"].as_str().is_some_and(|f| f.starts_with("model.contacts[0]")), "{r}");
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": "fit", "default_model": "combined"}));
    assert_eq!((r["code"].as_str(), r["field"].as_str()), (Some("bad_model"), Some("model.plane")), "{r}");
}

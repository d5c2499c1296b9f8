//! `occufit serve`, controller and occupant sessions: a client coupling occufit's plant to the
//! server's controller reproduces `occufit simulate`; the occupant reproduces it; many sessions
//! at once do not mix; bad, huge and cut-off frames are answered and do not hurt other sessions.

mod common;
mod serve_support;

use common::{mismatched, model_with, ramp_pulse};
use nalgebra::SVector;
use occufit::model::{Chain, Plant};
use occufit::modelfile::ModelFile;
use occufit::modelfile::{Feedforward, Gains};
use occufit::serve::stepper::{occupant_from_model, Accel, StepOptions};
use occufit::serve::ServeConfig;
use occufit::signal::Plane;
use occufit::signal::Pulse;
use occufit::sim::{simulate, SimOptions};
use serde_json::{json, Value};
use serve_support::{f64s, Client, TestServer};
use std::time::Duration;

fn hello(c: &mut Client, mode: &str, m: &ModelFile) -> Value {
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": mode, "model": serde_json::to_value(m).unwrap()}));
    assert_eq!(r["type"], "ready", "{r}");
    r
}

/// The client's own RK4 over the knots of `occufit simulate` (pulse samples and `tp`), the plant
/// its own (`model::Chain`), the controller the server's: each stage is one `step`.
fn coupled(c: &mut Client, m: &ModelFile, pulse: &Pulse, tp: f64) -> Vec<[f64; 2]> {
    let plant = Chain::<2>::from_segments(&m.segments, m.gravity_mps2);
    let phi0 = SVector::<f64, 2>::from_fn(|k, _| m.segments[k].initial_angle_deg.to_radians());
    let mut step = |t: f64, ah: f64, phi: &SVector<f64, 2>, w: &SVector<f64, 2>| -> SVector<f64, 2> {
        let r = c.rq(&json!({"type": "step", "t_s": t, "accel_x_mps2": ah, "angles_rad": [phi[0], phi[1]], "rates_radps": [w[0], w[1]]}));
        assert_eq!(r["type"], "torques", "{r}");
        let tau = f64s(&r["joint_torques_nm"]);
        let e = SVector::<f64, 2>::new(tau[0] - tau[1], tau[1]);
        plant.acceleration(phi, w, ah, &e)
    };
    let ts = &pulse.time_s;
    // As `occufit simulate` merges them: a sample time within 1e-12 s of `tp` is replaced by `tp`.
    let mut knots: Vec<f64> = ts[1..].iter().copied().filter(|&t| (t - tp).abs() > 1e-12).collect();
    if tp > ts[0] && tp <= ts[ts.len() - 1] {
        knots.push(tp);
    }
    knots.sort_by(f64::total_cmp);
    let (mut phi, mut w, mut t) = (phi0, SVector::<f64, 2>::zeros(), ts[0]);
    let mut out = vec![[0.0, 0.0]];
    for &b in &knots {
        let (a0, a1) = (pulse.at(t), pulse.at(b));
        let (t_int, dt_int) = (t, b - t);
        let ah = |x: f64| a0 + (a1 - a0) * (x - t_int) / dt_int;
        let n = (dt_int / 0.01 - 1e-9).ceil().max(1.0) as usize;
        let h = dt_int / n as f64;
        for s in 0..n {
            let ta = t + s as f64 * h;
            let last = s + 1 == n;
            let hh = if last { b - ta } else { h };
            let tb = if last { b.next_down() } else { ta + hh };
            let tm = ta + 0.5 * hh;
            let k1 = step(ta, ah(ta), &phi, &w);
            let (p2, w2) = (phi + w * (0.5 * hh), w + k1 * (0.5 * hh));
            let k2 = step(tm, ah(tm), &p2, &w2);
            let (p3, w3) = (phi + w2 * (0.5 * hh), w + k2 * (0.5 * hh));
            let k3 = step(tm, ah(tm), &p3, &w3);
            let (p4, w4) = (phi + w3 * hh, w + k3 * hh);
            let k4 = step(tb, ah(tb), &p4, &w4);
            phi += (w + (w2 + w3) * 2.0 + w4) * (hh / 6.0);
            w += (k1 + (k2 + k3) * 2.0 + k4) * (hh / 6.0);
        }
        t = b;
        if ts.iter().any(|&x| (x - b).abs() <= 1e-12) {
            out.push([(phi[0] - phi0[0]).to_degrees(), (phi[1] - phi0[1]).to_degrees()]);
        }
    }
    out
}

fn max_diff(got: &[[f64; 2]], want: &occufit::sim::Trace) -> f64 {
    assert_eq!(got.len(), want.time_s.len());
    got.iter().enumerate().map(|(i, g)| (g[0] - want.angles_deg[0][i]).abs().max((g[1] - want.angles_deg[1][i]).abs())).fold(0.0, f64::max)
}

fn gains() -> [Gains; 2] {
    [common::g(25.0, 7.0, 90.0, 14.0), common::g(35.0, 5.0, 120.0, 16.0)]
}

#[test]
fn controller_coupled_to_own_plant_reproduces_simulate() {
    let server = TestServer::start(ServeConfig::default());
    let pulse = ramp_pulse(-0.2, 1.5, 0.01, 0.0, -0.9);
    let models = [
        ("perceived", model_with(gains(), 0.105, Feedforward::Perceived)),
        ("delayed", model_with(gains(), 0.12, Feedforward::Delayed)),
        ("mismatched internal model", mismatched(model_with(gains(), 0.09, Feedforward::Perceived))),
    ];
    for (what, m) in models {
        let mut c = server.client();
        let ready = hello(&mut c, "controller", &m);
        let tp = ready["tp_s"].as_f64().expect("tp_s known from the given onset");
        assert!((tp - m.controller.reaction_time_s).abs() < 1e-15);
        let got = coupled(&mut c, &m, &pulse, tp);
        // `occufit simulate` itself (the closed-form fast path where it applies): the contract.
        let sim = simulate(&m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
        let d = max_diff(&got, &sim);
        assert!(d < 1e-3, "{what}: {d} deg from occufit simulate");
        // The same RK4 in one process: only the JSON round trip of the numbers differs.
        let general = simulate(&m, &pulse, &pulse.time_s, &SimOptions { allow_fast_path: false, ..SimOptions::default() }).unwrap();
        eprintln!("controller coupling, {what}: {d:.2e} deg from occufit simulate, {:.2e} deg from its general path", max_diff(&got, &general));
        let d = max_diff(&got, &general);
        assert!(d < 1e-8, "{what}: {d} deg from the in-process general path");
        let peak = sim.angles_deg[0].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(peak > 1.0, "{what}: the pulse must move the torso ({peak} deg)");
    }
}

#[test]
fn occupant_session_reproduces_simulate() {
    let server = TestServer::start(ServeConfig::default());
    let pulse = ramp_pulse(-0.2, 1.5, 0.01, 0.013, -0.9);
    let mut detected = model_with(gains(), 0.11, Feedforward::Perceived);
    detected.controller.onset_s = None;
    for (what, m) in [
        ("given onset", model_with(gains(), 0.105, Feedforward::Perceived)),
        ("detected onset", detected),
        ("delayed", model_with(gains(), 0.1, Feedforward::Delayed)),
    ] {
        let mut c = server.client();
        let ready = hello(&mut c, "occupant", &m);
        assert_eq!(ready["columns"], json!(["torso_pitch_deg", "head_pitch_deg"]));
        let mut got = Vec::new();
        let mut last = json!(null);
        for (&t, &a) in pulse.time_s.iter().zip(&pulse.a_h_mps2) {
            last = c.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": a, "accel_y_mps2": 0.0}));
            assert_eq!(last["type"], "state", "{last}");
            let r = f64s(&last["relative_deg"]);
            got.push([r[0], r[1]]);
        }
        assert!(last["belt_force_kN"].is_null());
        let sim = simulate(&m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
        let d = max_diff(&got, &sim);
        assert!(d < 1e-3, "{what}: {d} deg from occufit simulate");
        let general = simulate(&m, &pulse, &pulse.time_s, &SimOptions { allow_fast_path: false, ..SimOptions::default() }).unwrap();
        assert!(max_diff(&got, &general) < 1e-9, "{what}");
        if what == "detected onset" {
            assert_eq!(last["onset_s"].as_f64(), pulse.detect_onset());
        }
    }
}

#[test]
fn controller_detects_the_onset_online() {
    let server = TestServer::start(ServeConfig::default());
    let pulse = ramp_pulse(-0.2, 0.6, 0.01, 0.031, -0.7);
    let mut m = ModelFile::default_for(Plane::Sagittal);
    m.controller.onset_s = None;
    let mut c = server.client();
    let ready = hello(&mut c, "controller", &m);
    assert!(ready["onset_s"].is_null() && ready["tp_s"].is_null());
    let want = pulse.detect_onset().unwrap();
    let mut seen_at = None;
    for (&t, &a) in pulse.time_s.iter().zip(&pulse.a_h_mps2) {
        let r = c.rq(&json!({"type": "step", "t_s": t, "accel_x_mps2": a, "angles_rad": [-0.26, -0.17], "rates_radps": [0.0, 0.0]}));
        if let Some(o) = r["onset_s"].as_f64() {
            assert_eq!(o, want);
            assert!((r["tp_s"].as_f64().unwrap() - (want + m.controller.reaction_time_s)).abs() < 1e-12);
            seen_at.get_or_insert(t);
            assert_eq!(r["gains"], if t >= want + m.controller.reaction_time_s { "high" } else { "low" });
        }
    }
    // Known 20 ms after the onset (the hold time), not before.
    assert!((seen_at.unwrap() - (want + 0.02)).abs() < 1e-9, "{seen_at:?}");
}

#[test]
fn repeated_times_reevaluate_and_going_back_is_an_error() {
    let server = TestServer::start(ServeConfig::default());
    let m = model_with(gains(), 0.1, Feedforward::Perceived);
    let mut c = server.client();
    hello(&mut c, "occupant", &m);
    let adv = |c: &mut Client, t: f64, a: f64| c.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": a}));
    adv(&mut c, 0.0, 0.0);
    let a = adv(&mut c, 0.05, -8.0);
    // A sub-step with other inputs, then the same time again: the answer is the first one's.
    adv(&mut c, 0.05, -2.0);
    let b = adv(&mut c, 0.05, -8.0);
    assert_eq!(a["angles_rad"], b["angles_rad"]);
    adv(&mut c, 0.1, -8.0);
    let e = adv(&mut c, 0.04, -8.0);
    assert_eq!(e["type"], "error");
    assert_eq!(e["code"], "bad_time");
    assert_eq!(e["field"], "t_s");
    // A time far ahead is refused at once (one advance may span at most 600 s), and the
    // session goes on from where it was.
    let far = adv(&mut c, 1e9, -8.0);
    assert_eq!((far["code"].as_str(), far["field"].as_str()), (Some("bad_time"), Some("t_s")), "{far}");
    assert!(far["message"].as_str().unwrap().contains("span at most 600 s"), "{far}");
    assert_eq!(adv(&mut c, 0.1, -8.0)["type"], "state");
    // The local stepping occupant on the committed inputs agrees.
    let mut occ = occupant_from_model(&m, &StepOptions::default()).unwrap();
    occ.advance_to(0.0, Accel::default()).unwrap();
    let s = occ.advance_to(0.05, Accel { x_mps2: -8.0, y_mps2: 0.0 }).unwrap();
    assert_eq!(json!(s.angles_rad), a["angles_rad"]);
}

#[test]
fn sixteen_concurrent_sessions_do_not_mix() {
    let server = TestServer::start(ServeConfig::default());
    let pulse = ramp_pulse(-0.1, 0.8, 0.01, 0.0, -0.8);
    let addr = server.addr;
    let handles: Vec<_> = (0..16)
        .map(|i| {
            let pulse = pulse.clone();
            std::thread::spawn(move || {
                let s = 1.0 + 0.2 * i as f64;
                let mut m = model_with(
                    [common::g(20.0 * s, 6.0, 60.0 * s, 12.0), common::g(30.0, 5.0, 90.0 * s, 14.0)],
                    0.08 + 0.005 * i as f64,
                    Feedforward::Perceived,
                );
                m.controller.onset_s = Some(0.0);
                let mut c = Client::connect(addr);
                hello(&mut c, "occupant", &m);
                let mut local = occupant_from_model(&m, &StepOptions::default()).unwrap();
                for (&t, &a) in pulse.time_s.iter().zip(&pulse.a_h_mps2) {
                    let r = c.rq(&json!({"type": "advance", "t_s": t, "accel_x_mps2": a, "id": i}));
                    assert_eq!(r["id"], i);
                    let want = local.advance_to(t, Accel { x_mps2: a, y_mps2: 0.0 }).unwrap();
                    let got = f64s(&r["relative_deg"]);
                    assert_eq!(got.len(), 2);
                    for (g, w) in got.iter().zip(&want.relative_deg) {
                        assert!((g - w).abs() < 1e-9, "session {i} at {t}: {g} vs {w}");
                    }
                }
                f64s(&c.rq(&json!({"type": "advance", "t_s": 0.85, "accel_x_mps2": -7.8}))["relative_deg"])[0]
            })
        })
        .collect();
    let finals: Vec<f64> = handles.into_iter().map(|h| h.join().expect("session thread")).collect();
    // Different models give different answers: a mix-up could not pass the check above.
    for i in 1..finals.len() {
        assert!((finals[i] - finals[i - 1]).abs() > 1e-3, "{finals:?}");
    }
}

#[test]
fn bad_and_huge_frames_get_errors_and_the_session_goes_on() {
    let server = TestServer::start(ServeConfig { max_frame_bytes: 4096, ..ServeConfig::default() });
    let mut c = server.client();
    let cases: Vec<(&[u8], &str, Option<&str>)> = vec![
        (b"{not json\n", "bad_json", None),
        (b"[1,2]\n", "bad_json", None),
        (b"{\"type\": 3}\n", "bad_field", Some("type")),
        (b"{\"type\": \"launch\"}\n", "bad_field", Some("type")),
        (b"{\"type\": \"step\", \"t_s\": 0}\n", "bad_state", Some("type")),
        (b"{\"type\": \"hello\", \"version\": 2, \"mode\": \"controller\", \"default_model\": \"sagittal\"}\n", "version", Some("version")),
        (b"{\"type\": \"hello\", \"version\": 1, \"mode\": \"dance\"}\n", "bad_field", Some("mode")),
        (b"{\"type\": \"hello\", \"version\": 1, \"mode\": \"controller\"}\n", "bad_field", Some("model")),
        (b"{\"type\": \"hello\", \"version\": 1, \"mode\": \"controller\", \"default_model\": \"sagittal\", \"colour\": 1}\n", "bad_field", Some("colour")),
    ];
    for (frame, code, field) in cases {
        let r = c.rq_raw(frame);
        assert_eq!(r["type"], "error", "{}", String::from_utf8_lossy(frame));
        assert_eq!(r["code"], code, "{r}");
        if let Some(f) = field {
            assert_eq!(r["field"], f, "{r}");
        }
        assert!(r["message"].as_str().unwrap().len() > 10);
    }
    // A model with a bad mass names the field.
    let mut m = serde_json::to_value(ModelFile::default_for(Plane::Sagittal)).unwrap();
    m["segments"][1]["mass_kg"] = json!(-1.0);
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": "controller", "model": m}));
    assert_eq!((r["code"].as_str(), r["field"].as_str()), (Some("bad_model"), Some("model.segments[1].mass_kg")), "{r}");
    // A huge frame (100 kB, limit 4 kB): one error, and the next frame is served.
    let mut huge = vec![b'x'; 100_000];
    huge.push(b'\n');
    let r = c.rq_raw(&huge);
    assert_eq!(r["code"], "too_large");
    let r = c.rq(&json!({"type": "hello", "version": 1, "mode": "controller", "default_model": "sagittal", "id": "h"}));
    assert_eq!((r["type"].as_str(), r["id"].as_str()), (Some("ready"), Some("h")));
    let r = c.rq(&json!({"type": "step", "t_s": 0.0, "angles_rad": [0.0, 0.0], "rates_radps": [0.0, 0.0]}));
    assert_eq!((r["code"].as_str(), r["field"].as_str()), (Some("bad_field"), Some("accel_x_mps2")));
    let r = c.rq(&json!({"type": "step", "t_s": 0.0, "accel_x_mps2": 0.0, "angles_rad": [0.0], "rates_radps": [0.0, 0.0]}));
    assert_eq!(r["code"], "bad_field");
    let r = c.rq(&json!({"type": "advance", "t_s": 0.0, "accel_x_mps2": 0.0}));
    assert_eq!(r["code"], "bad_state");
    assert_eq!(c.rq(&json!({"type": "ping"}))["type"], "pong");
}

impl Client {
    fn rq_raw(&mut self, frame: &[u8]) -> Value {
        self.send_raw(frame);
        self.recv().expect("a reply")
    }
}

#[test]
fn dropped_connections_free_their_sessions() {
    let server = TestServer::start(ServeConfig { max_sessions: 3, ..ServeConfig::default() });
    let mut keep = server.client();
    hello(&mut keep, "occupant", &model_with(gains(), 0.1, Feedforward::Perceived));
    for round in 0..20 {
        let mut c = server.client();
        // Writes may fail when the server refused the connection (busy): that is fine here.
        use std::io::Write;
        match round % 4 {
            0 => {
                let _ = c.w.write_all(b"{\"type\": \"hello\", \"vers");
            }
            1 => {
                let _ = c.w.write_all(b"{\"type\": \"hello\", \"version\": 1, \"mode\": \"controller\", \"default_model\": \"lateral\"}\n");
                let _ = c.w.write_all(b"{\"type\": \"step\", \"t_s\": 0.0, \"accel_y_mps2\"");
            }
            2 => {
                let _ = c.w.write_all(&vec![b'{'; 50_000]);
            }
            _ => {}
        }
        drop(c);
    }
    // All 20 are gone: two more sessions fit (3 allowed, one kept), a fourth is refused.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let mut opened = Vec::new();
    while opened.len() < 2 {
        assert!(std::time::Instant::now() < deadline, "sessions were not freed");
        let mut c = server.client();
        let r = c.rq(&json!({"type": "ping"}));
        if r["type"] == "pong" {
            opened.push(c);
        } else {
            assert_eq!(r["code"], "busy");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let mut extra = server.client();
    assert_eq!(extra.recv().expect("busy reply")["code"], "busy");
    assert!(extra.recv().is_none(), "a refused connection is closed");
    // The session kept open all along still answers.
    let r = keep.rq(&json!({"type": "advance", "t_s": 0.0, "accel_x_mps2": 0.0}));
    assert_eq!(r["type"], "state");
}

#[test]
fn idle_sessions_time_out() {
    let server = TestServer::start(ServeConfig { idle_timeout: Duration::from_millis(300), ..ServeConfig::default() });
    let mut c = server.client();
    assert_eq!(c.rq(&json!({"type": "ping"}))["type"], "pong");
    let r = c.recv().expect("an idle_timeout error");
    assert_eq!(r["code"], "idle_timeout");
    assert!(c.recv().is_none());
}

#[test]
fn lateral_occupant_uses_minus_accel_y() {
    let server = TestServer::start(ServeConfig::default());
    let mut m = ModelFile::default_for(Plane::Lateral);
    m.controller.onset_s = Some(0.0);
    // A lane change to the left (a_y > 0): a_h = -a_y, the occupant leans to the right (positive).
    let p = ramp_pulse(-0.1, 1.0, 0.01, 0.0, 0.5);
    let a_y: Vec<f64> = p.a_h_mps2.clone();
    let pulse = Pulse::new(p.time_s.clone(), a_y.iter().map(|a| -a).collect()).unwrap();
    let mut c = server.client();
    let ready = hello(&mut c, "occupant", &m);
    assert_eq!(ready["columns"], json!(["torso_roll_deg", "head_roll_deg"]));
    let r = c.rq(&json!({"type": "advance", "t_s": 0.0, "accel_x_mps2": 0.0}));
    assert_eq!((r["code"].as_str(), r["field"].as_str()), (Some("bad_field"), Some("accel_y_mps2")));
    let mut got = Vec::new();
    for (&t, &ay) in pulse.time_s.iter().zip(&a_y) {
        let r = c.rq(&json!({"type": "advance", "t_s": t, "accel_y_mps2": ay}));
        let v = f64s(&r["relative_deg"]);
        got.push([v[0], v[1]]);
    }
    let sim = simulate(&m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
    assert!(max_diff(&got, &sim) < 1e-3);
    assert!(got.iter().map(|g| g[0]).fold(f64::MIN, f64::max) > 0.5, "leans to the right");
}

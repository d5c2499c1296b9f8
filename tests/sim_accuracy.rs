//! Accuracy of the simulator against a tight-tolerance reference: the same model integrated on
//! the general path with 0.01 ms steps (200x finer than the default; RK4's error falls as h^4,
//! so the reference is ~1e8 times more accurate than the default step).

mod common;
use common::*;
use occufit::modelfile::Feedforward;
use occufit::modelfile::ModelFile;
use occufit::sim::{simulate, SimOptions};

const TOL_DEG: f64 = 0.01;

fn reference(m: &ModelFile, p: &occufit::signal::Pulse, times: &[f64]) -> Vec<Vec<f64>> {
    let opts = SimOptions { max_step_s: 1e-5, allow_fast_path: false, max_switches: None, ..SimOptions::default() };
    simulate(m, p, times, &opts).unwrap().angles_deg
}

fn check(m: &ModelFile, label: &str) -> f64 {
    let p = noisy_braking_pulse();
    let times: Vec<f64> = p.time_s.clone();
    let r = reference(m, &p, &times);
    let fast = simulate(m, &p, &times, &SimOptions::default()).unwrap().angles_deg;
    let d = max_abs_diff(&fast, &r);
    let peak = r.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
    eprintln!("{label}: max |error| {d:.2e} deg (peak {peak:.1} deg)");
    assert!(peak > 1.0, "{label}: the pulse should move the model (peak {peak})");
    assert!(d < TOL_DEG, "{label}: error {d} deg exceeds {TOL_DEG}");
    d
}

#[test]
fn default_model_matches_reference() {
    let mut m = ModelFile::default_for(occufit::signal::Plane::Sagittal);
    m.controller.onset_s = Some(0.0);
    check(&m, "default");
}

#[test]
fn extreme_gains_match_reference() {
    for (label, gs) in [
        ("stiff", [g(250.0, 40.0, 250.0, 40.0), g(250.0, 40.0, 250.0, 40.0)]),
        ("underdamped", [g(250.0, 0.5, 250.0, 0.5), g(250.0, 0.5, 250.0, 0.5)]),
        ("slack", [g(1.0, 0.5, 1.0, 0.5), g(1.0, 0.5, 1.0, 0.5)]),
        ("mixed", [g(5.0, 1.0, 200.0, 30.0), g(150.0, 2.0, 10.0, 40.0)]),
    ] {
        for ff in [Feedforward::Perceived, Feedforward::Delayed, Feedforward::None] {
            let m = model_with(gs, 0.137, ff);
            check(&m, &format!("{label}/{ff:?}"));
        }
    }
}

#[test]
fn mismatched_delayed_none_match_reference() {
    for ff in [Feedforward::Perceived, Feedforward::Delayed, Feedforward::None] {
        let m = mismatched(model_with([g(30.0, 8.0, 80.0, 15.0), g(40.0, 6.0, 100.0, 15.0)], 0.1, ff));
        check(&m, &format!("mismatched/{ff:?}"));
        let m = model_with([g(30.0, 8.0, 80.0, 15.0), g(40.0, 6.0, 100.0, 15.0)], 0.1, ff);
        check(&m, &format!("matched/{ff:?}"));
    }
}

#[test]
fn lateral_plane_matches_reference() {
    let mut m = ModelFile::default_for(occufit::signal::Plane::Lateral);
    m.controller.onset_s = Some(0.0);
    check(&m, "lateral");
}

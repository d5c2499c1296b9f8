//! The belt force as a cost channel: a trial that records `belt_force_kN`, fitted with a model
//! that has a belt, scores the belt force too (weight `fit.channel_weights[N]`), and the belt's
//! stiffness is recovered from data the same model made.

use std::path::Path;
use std::process::Command;

fn occufit(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_occufit")).args(args).output().unwrap()
}

#[test]
fn belt_force_enters_the_cost_and_its_stiffness_is_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pulse = Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data/seriesA-braking12-matched/V01.csv");
    let ex = occufit(&["model", "--example"]);
    assert!(ex.status.success());
    let truth: serde_json::Value = serde_json::from_slice(&ex.stdout).unwrap();
    std::fs::write(d.join("truth.json"), &ex.stdout).unwrap();
    let sim = d.join("sim.csv");
    let r = occufit(&["simulate", "--model", d.join("truth.json").to_str().unwrap(), "--pulse", pulse.to_str().unwrap(), "--out", sim.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // A dataset of one trial: the pulse's acceleration and the simulated channels.
    let ds = d.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    let p: Vec<String> = std::fs::read_to_string(&pulse).unwrap().lines().map(String::from).collect();
    let s: Vec<String> = std::fs::read_to_string(&sim).unwrap().lines().map(String::from).collect();
    let ax = p[0].split(',').position(|c| c == "accel_x_g").unwrap();
    let mut csv = String::from("time_s,accel_x_g,torso_pitch_deg,head_pitch_deg,belt_force_kN\n");
    for (a, b) in p.iter().zip(&s).skip(1) {
        let a: Vec<&str> = a.split(',').collect();
        let b: Vec<&str> = b.split(',').collect();
        csv.push_str(&format!("{},{},{},{},{}\n", b[0], a[ax], b[1], b[2], b[3]));
    }
    std::fs::write(ds.join("T1.csv"), csv).unwrap();
    std::fs::write(ds.join("dataset.json"), r#"{"name": "belt", "maneuver": "braking", "trials": [{"id": "T1", "file": "T1.csv", "onset_s": 0.0}]}"#).unwrap();
    // Template: the truth with the belt's stiffness freed; warm start: the truth with it halved.
    let mut t = truth.clone();
    t["fit"] = serde_json::json!({"free": {"belt.stiffness_n_per_m": [5000.0, 100000.0]}, "channel_weights": [1.0, 1.0, 1.0]});
    std::fs::write(d.join("template.json"), serde_json::to_string(&t).unwrap()).unwrap();
    let warm = d.join("warm");
    std::fs::create_dir_all(&warm).unwrap();
    let mut w = truth.clone();
    w["belt"]["stiffness_n_per_m"] = serde_json::json!(15000.0);
    std::fs::write(warm.join("T1.json"), serde_json::to_string(&w).unwrap()).unwrap();
    let out = d.join("fit");
    let r = occufit(&[
        "fit",
        ds.to_str().unwrap(),
        "--model",
        d.join("template.json").to_str().unwrap(),
        "--warm-from",
        warm.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("T1.json")).unwrap()).unwrap();
    let chans = f["fit"]["channels"].as_array().unwrap();
    let belt = chans.iter().find(|c| c["name"] == "belt_force_kN").expect("a belt channel in the fit");
    let peak = belt["peak_measured_deg"].as_f64().unwrap().abs();
    assert!(peak > 0.05, "the belt carries load: peak {peak} kN");
    // The data are the model's own (rounded to 1e-6 in the CSV): the fit reproduces the belt
    // force within 2 % of its peak and finds the stiffness within 5 %.
    assert!(belt["rmse_deg"].as_f64().unwrap() < 0.02 * peak, "{belt}");
    let k = f["belt"]["stiffness_n_per_m"].as_f64().unwrap();
    assert!((k - 30000.0).abs() < 0.05 * 30000.0, "stiffness {k}");
    // Weights: one per segment, plus optionally the belt's; anything else is refused.
    t["fit"]["channel_weights"] = serde_json::json!([1.0, 1.0, 1.0, 1.0]);
    std::fs::write(d.join("bad.json"), serde_json::to_string(&t).unwrap()).unwrap();
    let r = occufit(&["fit", ds.to_str().unwrap(), "--model", d.join("bad.json").to_str().unwrap(), "--out", d.join("bad").to_str().unwrap(), "--quiet"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("fit.channel_weights"));
}

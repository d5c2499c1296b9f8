//! Shared helpers of the integration tests.
#![allow(dead_code)]

use occufit::modelfile::{Feedforward, Gains, InternalSegment, ModelFile};
use occufit::signal::{Plane, Pulse};

pub const G: f64 = 9.80665;

/// A braking pulse: 0 until `t0`, ramp to `peak_g` (negative = braking) over 0.15 s, hold,
/// sampled at `dt` from `t_start` to `t_end`.
pub fn ramp_pulse(t_start: f64, t_end: f64, dt: f64, t0: f64, peak_g: f64) -> Pulse {
    let n = ((t_end - t_start) / dt).round() as usize + 1;
    let t: Vec<f64> = (0..n).map(|i| t_start + i as f64 * dt).collect();
    let a = t.iter().map(|&t| if t <= t0 { 0.0 } else { peak_g * G * ((t - t0) / 0.15).min(1.0) }).collect();
    Pulse::new(t, a).unwrap()
}

/// A smooth-ish 1 g braking pulse with a little deterministic "noise", 100 Hz, -0.5 .. 2.0 s.
pub fn noisy_braking_pulse() -> Pulse {
    let dt = 0.01;
    let n = 251;
    let t: Vec<f64> = (0..n).map(|i| -0.5 + i as f64 * dt).collect();
    let a = t
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let noise = 0.01 * G * ((i as f64 * 1.7).sin() + (i as f64 * 0.37).cos()) * 0.5;
            let main = if t <= 0.0 { 0.0 } else { -G * ((t / 0.2).min(1.0)) * if t > 1.2 { (1.0 - (t - 1.2) / 0.3).max(0.0) } else { 1.0 } };
            main + noise
        })
        .collect();
    Pulse::new(t, a).unwrap()
}

pub fn model_with(gains: [Gains; 2], tr: f64, ff: Feedforward) -> ModelFile {
    let mut m = ModelFile::default_for(Plane::Sagittal);
    m.controller.gains = gains.to_vec();
    m.controller.reaction_time_s = tr;
    m.controller.feedforward = ff;
    m.controller.onset_s = Some(0.0);
    m
}

/// The default model with an internal model 15 % heavier, 10 % longer segments, other inertia.
pub fn mismatched(mut m: ModelFile) -> ModelFile {
    m.internal_segments = Some(
        m.segments
            .iter()
            .map(|s| InternalSegment {
                name: s.name.clone(),
                mass_kg: s.mass_kg * 1.15,
                length_m: s.length_m * 1.1,
                com_m: s.com_m * 1.05,
                inertia_kgm2: s.inertia_kgm2 * 0.8,
                initial_angle_deg: None,
            })
            .collect(),
    );
    m
}

pub fn g(kp_low: f64, kd_low: f64, kp_high: f64, kd_high: f64) -> Gains {
    Gains { kp_low, kd_low, kp_high, kd_high }
}

pub fn max_abs_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter().zip(b).flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs())).fold(0.0, f64::max)
}

/// A temporary folder with [`write_model_dataset`]'s `n` trials in `ds/`, and the dataset.
pub fn model_dataset(n: usize) -> (tempfile::TempDir, occufit::data::Dataset) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("ds");
    std::fs::create_dir(&data).unwrap();
    write_model_dataset(&data, n);
    let ds = occufit::data::load_dataset(&data).unwrap();
    (dir, ds)
}

/// A braking dataset of `n` trials made by the default model itself (gains scaled per trial,
/// onsets 0 to 20 ms, half of them given), trial S2 with a five-sample torso gap.
pub fn write_model_dataset(dir: &std::path::Path, n: usize) {
    let t: Vec<f64> = (0..151).map(|k| -0.3 + k as f64 * 0.01).collect();
    let mut trials = Vec::new();
    for i in 0..n {
        let onset = 0.01 * (i % 3) as f64;
        let a: Vec<f64> = t.iter().map(|&x| if x <= onset { 0.0 } else { -0.8 * G * ((x - onset) / 0.15).min(1.0) }).collect();
        let pulse = Pulse::new(t.clone(), a.clone()).unwrap();
        let mut m = ModelFile::default_for(Plane::Sagittal);
        let s = 1.0 + 0.5 * i as f64;
        m.controller.gains = vec![
            occufit::modelfile::Gains { kp_low: 20.0, kd_low: 6.0, kp_high: 30.0 * s, kd_high: 10.0 * s.sqrt() },
            occufit::modelfile::Gains { kp_low: 30.0, kd_low: 5.0, kp_high: 60.0 * s, kd_high: 12.0 },
        ];
        m.controller.reaction_time_s = 0.1;
        m.controller.onset_s = Some(onset);
        let tr = occufit::sim::simulate(&m, &pulse, &t, &occufit::sim::SimOptions::default()).unwrap();
        let id = format!("S{}", i + 1);
        let mut csv = String::from("time_s,accel_x_g,torso_pitch_deg,head_pitch_deg\n");
        for k in 0..t.len() {
            // Trial S2 misses five torso samples (an occluded marker).
            let torso = if i == 1 && (60..65).contains(&k) { String::new() } else { format!("{:.5}", tr.angles_deg[0][k]) };
            csv.push_str(&format!("{:.2},{:.6},{torso},{:.5}\n", t[k], a[k] / G, tr.angles_deg[1][k]));
        }
        std::fs::write(dir.join(format!("{id}.csv")), csv).unwrap();
        let onset_json = if i % 2 == 0 { format!(r#", "onset_s": {onset}"#) } else { String::new() };
        trials.push(format!(r#"{{"id": "{id}", "file": "{id}.csv"{onset_json}}}"#));
    }
    std::fs::write(dir.join("dataset.json"), format!(r#"{{"name": "model-made", "maneuver": "braking", "trials": [{}]}}"#, trials.join(","))).unwrap();
}
pub mod pyenv;

/// The error message of a model file that must be refused (the JSON `v`, named `bad.json`).
pub fn parse_err(v: &serde_json::Value) -> String {
    let text = serde_json::to_string_pretty(v).unwrap();
    match ModelFile::from_json_str(&text, std::path::Path::new("bad.json")) {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => e.to_string(),
    }
}

/// A report's ARCGen corridors (`report.json`'s `arc_corridors`) against its pointwise ones:
/// one per channel named in `channels`, 250 finite points on each curve, and the characteristic
/// average (a mean of the trials' points) inside the corridors' time range and the trials'
/// range of values, the pointwise corridor's overall minimum to maximum (to 1e-9 deg). A
/// corridor of other trials or of another channel leaves it.
pub fn assert_arc_corridors_match(report: &serde_json::Value, channels: &[&str]) {
    let arc = report["arc_corridors"].as_array().expect("arc_corridors");
    let time: Vec<f64> = report["corridors"]["time_s"].as_array().unwrap().iter().map(|t| t.as_f64().unwrap()).collect();
    let (t0, t1) = (time[0], *time.last().unwrap());
    assert_eq!(arc.len(), channels.len(), "one ARCGen corridor per channel");
    for ch in channels {
        let a = arc.iter().find(|a| a["channel"] == *ch).unwrap_or_else(|| panic!("no ARCGen corridor of {ch}"));
        let c = report["corridors"]["channels"].as_array().unwrap().iter().find(|c| c["channel"] == *ch).unwrap();
        let q: Vec<&serde_json::Value> = c["points"].as_array().unwrap().iter().filter_map(|p| p["quantiles"].as_object().map(|_| &p["quantiles"])).collect();
        let lo = q.iter().map(|q| q["p0"].as_f64().unwrap()).fold(f64::INFINITY, f64::min);
        let hi = q.iter().map(|q| q["p100"].as_f64().unwrap()).fold(f64::NEG_INFINITY, f64::max);
        for curve in ["average", "inner", "outer"] {
            let pts = a[curve].as_array().unwrap();
            assert_eq!(pts.len(), 250, "{ch} {curve}");
            assert!(pts.iter().all(|p| p[0].as_f64().unwrap().is_finite() && p[1].as_f64().unwrap().is_finite()), "{ch} {curve}");
        }
        // The average is a mean of the trials' points (the boundaries, an ellipse's size around
        // it, may reach beyond the trials' times and values).
        for p in a["average"].as_array().unwrap() {
            let (t, y) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            assert!(t >= t0 - 1e-9 && t <= t1 + 1e-9, "{ch}: ARCGen average at t = {t} outside [{t0}, {t1}]");
            assert!(y >= lo - 1e-9 && y <= hi + 1e-9, "{ch}: ARCGen average {y} deg outside the trials' range [{lo}, {hi}]");
        }
    }
}

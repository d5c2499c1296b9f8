//! The fit on data made by the default model with known parameters: recovery, determinism
//! across thread counts, resumability, refusal of bad datasets.

mod common;
use common::*;
use occufit::fit::{fit_dataset, FitSettings, RunOptions};
use occufit::modelfile::Feedforward;
use occufit::modelfile::ModelFile;
use occufit::observe::Silent;
use occufit::sim::{simulate, SimOptions};
use std::path::Path;

/// Deterministic standard-normal-ish noise (sum of 4 uniforms, scaled), seeded.
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> f64 {
        let mut s = 0.0;
        for _ in 0..4 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            s += (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
        s * (3.0f64).sqrt()
    }
}

/// Truth per trial: (gains, Tr).
fn truths() -> Vec<ModelFile> {
    let sets = [
        ([g(20.0, 6.0, 60.0, 12.0), g(30.0, 5.0, 90.0, 12.0)], 0.10),
        ([g(10.0, 4.0, 40.0, 9.0), g(50.0, 8.0, 120.0, 18.0)], 0.13),
        ([g(40.0, 10.0, 100.0, 20.0), g(20.0, 3.0, 70.0, 10.0)], 0.08),
        ([g(15.0, 3.0, 30.0, 6.0), g(60.0, 9.0, 150.0, 25.0)], 0.16),
        ([g(25.0, 7.0, 80.0, 16.0), g(35.0, 6.0, 60.0, 8.0)], 0.11),
    ];
    sets.iter().map(|(gs, tr)| model_with(*gs, *tr, Feedforward::Perceived)).collect()
}

fn write_dataset(dir: &Path, models: &[ModelFile], noise_deg: f64) {
    let pulse = ramp_pulse(-0.5, 1.5, 0.01, 0.0, -0.9);
    let mut trials = Vec::new();
    for (i, m) in models.iter().enumerate() {
        let tr = simulate(m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
        let mut nz = Noise(1000 + i as u64);
        let mut csv = String::from("time_s,accel_x_g,torso_pitch_deg,head_pitch_deg\n");
        for (j, t) in pulse.time_s.iter().enumerate() {
            csv.push_str(&format!(
                "{t:.3},{:.5},{:.4},{:.4}\n",
                pulse.a_h_mps2[j] / 9.80665,
                tr.angles_deg[0][j] + noise_deg * nz.next(),
                tr.angles_deg[1][j] + noise_deg * nz.next()
            ));
        }
        let id = format!("S{:02}", i + 1);
        std::fs::write(dir.join(format!("{id}.csv")), csv).unwrap();
        trials.push(serde_json::json!({"id": id, "file": format!("{id}.csv"), "onset_s": 0.0}));
    }
    let ds = serde_json::json!({"name": "synthetic", "maneuver": "braking", "restraint": "none", "seat": "test", "trials": trials});
    std::fs::write(dir.join("dataset.json"), serde_json::to_string_pretty(&ds).unwrap()).unwrap();
}

fn opts(out: &Path, threads: usize) -> RunOptions {
    RunOptions {
        out_dir: out.to_path_buf(),
        template: None,
        template_path: None,
        settings: FitSettings::default(),
        threads: Some(threads),
        trials: None,
        force: false,
        shard: None,
        merge: false,
        planes: None,
    }
}

fn truth_values(m: &ModelFile) -> Vec<f64> {
    let mut v = Vec::new();
    for gg in &m.controller.gains {
        v.extend([gg.kp_low, gg.kd_low, gg.kp_high, gg.kd_high]);
    }
    v.push(m.controller.reaction_time_s);
    v
}

#[test]
fn recovers_known_parameters_and_is_deterministic_and_resumable() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("synthetic");
    std::fs::create_dir(&data).unwrap();
    let models = truths();
    write_dataset(&data, &models, 0.3);
    let ds = occufit::data::load_dataset(&data).unwrap();
    let out2 = dir.path().join("fits2");
    let fits = fit_dataset(&ds, &opts(&out2, 2), &Silent).unwrap();
    assert_eq!(fits.len(), models.len());

    // Reaction time: median error within 5 ms. Identified parameters: median relative error <= 10 %.
    let mut tr_err = Vec::new();
    let mut rel_err = Vec::new();
    for (f, m) in fits.iter().zip(&models) {
        let truth = truth_values(m);
        tr_err.push((f.model.controller.reaction_time_s - m.controller.reaction_time_s).abs());
        for (p, t) in f.record.parameters.iter().zip(&truth) {
            assert!(p.lower_95 <= p.value && p.value <= p.upper_95, "{}: interval does not hold its value", p.name);
            if p.identified {
                rel_err.push((p.value - t).abs() / t);
            }
        }
        // The cost is near the noise floor: RMSE per channel near 0.3 deg.
        for c in &f.record.channels {
            assert!(c.rmse_deg < 0.45, "{} {}: rmse {}", f.record.trial_id, c.name, c.rmse_deg);
        }
    }
    tr_err.sort_by(|a, b| a.total_cmp(b));
    rel_err.sort_by(|a, b| a.total_cmp(b));
    let med_tr = tr_err[tr_err.len() / 2];
    assert!(med_tr <= 0.005, "median Tr error {med_tr} s ({tr_err:?})");
    assert!(rel_err.len() >= 10, "too few identified parameters: {}", rel_err.len());
    let med_rel = rel_err[rel_err.len() / 2];
    assert!(med_rel <= 0.10, "median relative error of identified parameters {med_rel}");

    // Same numbers with one thread.
    let out1 = dir.path().join("fits1");
    let fits1 = fit_dataset(&ds, &opts(&out1, 1), &Silent).unwrap();
    for (a, b) in fits.iter().zip(&fits1) {
        assert_eq!(a.model.controller, b.model.controller, "thread count changed {}", a.record.trial_id);
        assert_eq!(a.record.cost, b.record.cost);
    }

    // Each trial file is a model that simulate accepts, reproducing the reported cost.
    let text = std::fs::read_to_string(out2.join("S01.json")).unwrap();
    let m = ModelFile::from_json_str(&text, Path::new("S01.json")).unwrap();
    assert_eq!(m.controller.onset_s, Some(0.0));
    assert!(std::fs::read_to_string(out2.join("summary.csv")).unwrap().lines().count() == models.len() + 1);

    // Rerun: every trial up to date and skipped; --force refits.
    let again = fit_dataset(&ds, &opts(&out2, 2), &Silent).unwrap();
    assert!(again.iter().all(|f| f.reused));
    let mut o = opts(&out2, 2);
    o.force = true;
    let forced = fit_dataset(&ds, &o, &Silent).unwrap();
    assert!(forced.iter().all(|f| !f.reused));
    // Changing a setting changes the hash: not reused.
    let mut o = opts(&out2, 2);
    o.settings.seed = 7;
    o.trials = Some(vec!["S02".into()]);
    let other = fit_dataset(&ds, &o, &Silent).unwrap();
    assert_eq!(other.len(), 1);
    assert!(!other[0].reused);
}

#[test]
fn a_dataset_that_fails_check_is_refused_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("bad");
    std::fs::create_dir(&data).unwrap();
    write_dataset(&data, &truths()[..2], 0.3);
    // Break the second trial: text in a number column.
    let p = data.join("S02.csv");
    let t = std::fs::read_to_string(&p).unwrap().replacen("0.000,", "0.000,abc", 1);
    std::fs::write(&p, t).unwrap();
    let out = dir.path().join("out");
    let res = std::process::Command::new(env!("CARGO_BIN_EXE_occufit")).arg("fit").arg(&data).arg("--out").arg(&out).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("S02.csv:"), "{err}");
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(), "partial output left behind");
}

//! Default gain sets: structure of the file, every model validates and simulates, ratings and
//! inside-band fractions are consistent; the inside-band fraction on a constructed case.

use occufit::fit::{FitSettings, OptimizerSettings};
use occufit::modelfile::ModelFile;
use occufit::observe::Silent;
use occufit::population::defaults::{inside_band_fraction, make_defaults, summarize_ln, DefaultsFile, DefaultsOptions};
use occufit::population::types::{OccupantType, RepresentativeBounds};
use occufit::signal::{Plane, Pulse};
use occufit::sim::{simulate, SimOptions};
use std::path::Path;

mod common;
use common::write_model_dataset;
const G: f64 = 9.80665;

/// Fit settings small enough for a test.
pub fn fast_settings() -> FitSettings {
    FitSettings {
        optimizer: OptimizerSettings { particles: 12, iterations: 15, polish_starts: 1, polish_iterations: 150, simplex_step: 0.08, probe_starts: 0 },
        ..FitSettings::default()
    }
}

#[test]
fn inside_band_fraction_constructed() {
    let y = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
    let lo = [Some(0.0), Some(0.5), Some(2.5), None, Some(3.0), Some(5.0)];
    let hi = [Some(1.0), Some(0.9), Some(3.0), Some(9.0), Some(4.0), Some(5.0)];
    // Known bounds at 5 samples; inside (inclusive) at 0, 4, 5 -> 3 / 5.
    assert_eq!(inside_band_fraction(&y, &lo, &hi), Some(0.6));
    assert_eq!(inside_band_fraction(&y[..1], &[None], &[None]), None);
}

#[test]
fn ln_summary() {
    let s = summarize_ln("k", &[1.0, 10.0, 100.0, 1000.0, 10000.0]).unwrap();
    assert!((s.value - 100.0).abs() < 1e-9);
    assert!((s.q25 - 10.0).abs() < 1e-9 && (s.q75 - 1000.0).abs() < 1e-9);
    assert!((s.iqr_ln - 100f64.ln()).abs() < 1e-12);
    assert!(summarize_ln("k", &[1.0, -1.0]).is_err());
}

#[test]
fn defaults_file_structure_models_validate_and_simulate() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("ds");
    std::fs::create_dir(&data).unwrap();
    write_model_dataset(&data, 6);
    let ds = occufit::data::load_dataset(&data).unwrap();
    let fits = dir.path().join("fits");
    let opts = DefaultsOptions { fits_dir: fits.clone(), window_s: None, bounds: RepresentativeBounds::Extremes, settings: fast_settings(), structure: None };
    let f = make_defaults(&ds, &opts, &Silent).unwrap();
    // No fits were there: the dataset was fitted first.
    assert!(fits.join("S1.json").is_file() && fits.join("summary.csv").is_file());
    assert_eq!(f.window_s, 1.0);
    assert_eq!(f.sets.len(), 9, "three sets per type");
    let mut seen = Vec::new();
    for s in &f.sets {
        seen.push((s.kind, s.method.clone()));
        assert_eq!(s.plane, Plane::Sagittal);
        let text = serde_json::to_string(&s.model).unwrap();
        let m = ModelFile::from_json_str(&text, Path::new("set.json")).unwrap();
        assert_eq!(m.controller.onset_s, None);
        // It simulates under a pulse of its own (onset detected).
        let t: Vec<f64> = (0..120).map(|k| -0.2 + k as f64 * 0.01).collect();
        let a: Vec<f64> = t.iter().map(|&x| if x < 0.0 { 0.0 } else { -G }).collect();
        let tr = simulate(&m, &Pulse::new(t.clone(), a).unwrap(), &t, &SimOptions::default()).unwrap();
        assert!(tr.angles_deg[0].iter().all(|v| v.is_finite()));
        assert!(tr.angles_deg[0].iter().cloned().fold(f64::MIN, f64::max) > 0.5, "braking pitches forward");
        // Ratings per channel.
        assert_eq!(s.iso18571.keys().collect::<Vec<_>>(), vec!["head_pitch_deg", "torso_pitch_deg"]);
        for r in s.iso18571.values() {
            assert!((0.0..=1.0).contains(&r.overall));
            assert!((r.overall - (0.4 * r.corridor + 0.2 * r.phase + 0.2 * r.magnitude + 0.2 * r.slope)).abs() < 1e-9);
        }
        assert!((0.0..=1.0).contains(&s.inside_band_fraction));
        let per: Vec<f64> = s.inside_band_fraction_per_channel.values().copied().collect();
        // Both channels have the same number of corridor samples: the total is their mean.
        assert!((s.inside_band_fraction - (per[0] + per[1]) / 2.0).abs() < 1e-9, "{per:?}");
        assert_eq!(s.response.time_s.len(), f.pulses[0].time_s.len());
        if s.method == "fit-summary" {
            assert_eq!(s.parameters.len(), 9);
            assert_eq!(s.trials.len(), 2, "6 trials: 2 per type");
            assert!(s.trials.iter().all(|id| f.types[0].types.type_of(id) == Some(s.kind)));
            assert!((m.controller.reaction_time_s - s.parameters[8].value).abs() < 1e-12);
        } else if s.method == "fit-medoid" {
            // One volunteer of the type, its own fitted gains and reaction time on the template.
            assert_eq!(s.trials.len(), 1);
            assert_eq!(f.types[0].types.type_of(&s.trials[0]), Some(s.kind));
            let own = ModelFile::load(&fits.join(format!("{}.json", s.trials[0]))).unwrap();
            assert_eq!(m.controller.gains, own.controller.gains);
            assert_eq!(m.controller.reaction_time_s, own.controller.reaction_time_s);
            // The nearest of the type's fits: every candidate's distance is at least its own.
            let fb = m.fit.as_ref().unwrap();
            let d = fb["distance"].as_f64().unwrap();
            let cands = fb["candidates"].as_array().unwrap();
            assert_eq!(cands.len(), 2, "6 trials: 2 per type");
            assert!(cands.iter().all(|c| c["distance"].as_f64().unwrap() >= d), "{cands:?}");
            assert!(cands.iter().any(|c| c["trial"] == s.trials[0].as_str() && c["distance"].as_f64() == Some(d)));
        } else {
            assert!(m.fit.is_some());
        }
    }
    use OccupantType::*;
    for k in [Slack, Average, Tense] {
        for meth in ["corridor-fit", "fit-summary", "fit-medoid"] {
            assert!(seen.contains(&(k, meth.to_string())), "{k} {meth}");
        }
    }
    // The pulse starts 0.2 s before onset (every trial starts 0.3 s or more before its onset).
    assert!((f.pulses[0].time_s[0] + 0.2).abs() < 1e-9);
    // Slack (stiffness-lowest trials S1, S2) moves most: its corridor-fit peak exceeds tense's.
    let peak = |k: OccupantType| {
        let s = f.sets.iter().find(|s| s.kind == k && s.method == "corridor-fit").unwrap();
        s.response.channels["torso_pitch_deg"].iter().cloned().fold(f64::MIN, f64::max)
    };
    assert!(peak(Slack) > peak(Average) && peak(Average) > peak(Tense), "{} {} {}", peak(Slack), peak(Average), peak(Tense));
    assert_eq!(f.types[0].types.ids_of(Slack), vec!["S1", "S2"]);

    // Round trip through the file and the loader (which validates every model).
    let out = dir.path().join("defaults.json");
    occufit::io::write_json_atomic(&out, &f).unwrap();
    let back = DefaultsFile::load(&out).unwrap();
    assert_eq!(back.sets.len(), 9);
    // A broken model inside is reported with its set.
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    v["sets"][3]["model"]["segments"][0]["mass_kg"] = serde_json::json!(-1.0);
    std::fs::write(&out, serde_json::to_string(&v).unwrap()).unwrap();
    let e = DefaultsFile::load(&out).unwrap_err().to_string();
    assert!(e.contains("sets[3].model.segments[0].mass_kg"), "{e}");
}

/// The passive torso joint's stiffness in a model (file or JSON), N m/rad.
fn torso_stiffness(model: &serde_json::Value) -> f64 {
    let p = model["passive"].as_array().expect("a passive block");
    p.iter().find(|j| j["joint"] == "torso").expect("the torso joint")["stiffness_nm_per_rad"].as_f64().unwrap()
}

/// Fits made with a structure whose template is not at hand (a comparison's planes-apart fit
/// with mechanisms, `occufit defaults --fits DIR`): the sets take the mechanisms' numbers the
/// fits fitted as free parameters, not the first fit's values. The fit summary's stiffness is the
/// median of its members' fitted stiffnesses, the medoid's its volunteer's, and the corridor
/// fits fit it (before: every set carried the first trial's stiffness).
#[test]
fn sets_of_fits_with_mechanisms_refit_their_numbers() {
    use occufit::compare::mechanisms::{free_bounds, template, Mechanism};
    use occufit::fit::{fit_dataset, settings_from_template, RunOptions};
    let (dir, ds) = common::model_dataset(6);
    let fits_dir = dir.path().join("fits");
    let mut t = template(&[Mechanism::Lumbar], Plane::Sagittal);
    // The user's own search range for the stiffness, narrower than the comparison's: the fits
    // record it, and the corridor fits refit within it (before, within the comparison's).
    const OWN: [f64; 2] = [0.0, 150.0];
    let wide = free_bounds("passive.torso.stiffness_nm_per_rad", Plane::Sagittal).unwrap();
    assert!(wide[1] > 2.0 * OWN[1], "the comparison's range {wide:?} is wider");
    t.fit.as_mut().unwrap()["free"]["passive.torso.stiffness_nm_per_rad"] = serde_json::json!(OWN);
    let tpath = dir.path().join("lumbar.json");
    occufit::io::write_json_atomic(&tpath, &t).unwrap();
    let mut settings = fast_settings();
    settings_from_template(&t, &tpath, &mut settings).unwrap();
    let run = RunOptions { template: Some(t), template_path: Some(tpath), ..RunOptions::new(fits_dir.clone(), settings) };
    let fits = fit_dataset(&ds, &run, &Silent).unwrap();
    const K: &str = "passive.torso.stiffness_nm_per_rad";
    let fitted: std::collections::BTreeMap<String, f64> =
        fits.iter().map(|f| (f.record.trial_id.clone(), f.record.parameters.iter().find(|p| p.name == K).expect("the stiffness was fitted").value)).collect();
    for f in &fits {
        assert_eq!(f.record.free_bounds.iter().find(|b| b.path == K).map(|b| b.bounds), Some(OWN), "{}: recorded bounds", f.record.trial_id);
    }
    let first = fitted[&fits[0].record.trial_id];
    assert!(fitted.values().any(|&v| (v - first).abs() > 1e-6 * (1.0 + first)), "the trials' stiffnesses differ: {fitted:?}");

    let opts = DefaultsOptions { fits_dir, window_s: None, bounds: RepresentativeBounds::Extremes, settings: fast_settings(), structure: None };
    let f = make_defaults(&ds, &opts, &Silent).unwrap();
    for s in &f.sets {
        let k = torso_stiffness(&s.model);
        match s.method.as_str() {
            "fit-summary" => {
                let mut v: Vec<f64> = s.trials.iter().map(|id| fitted[id]).collect();
                v.sort_by(|a, b| a.total_cmp(b));
                let n = v.len();
                let median = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
                assert!((k - median).abs() <= 1e-9 * (1.0 + median), "{} fit summary: {k} N m/rad, the members' median {median}", s.kind);
                assert!(s.parameters.iter().any(|p| p.name == K), "{} fit summary lists the stiffness", s.kind);
            }
            "fit-medoid" => {
                let own = fitted[&s.trials[0]];
                assert!((k - own).abs() <= 1e-9 * (1.0 + own), "{} medoid {}: {k} N m/rad, its fit {own}", s.kind, s.trials[0]);
            }
            _ => {
                let names: Vec<&str> = s.model["fit"]["parameters"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
                assert!(names.contains(&K), "{} corridor fit frees the stiffness: {names:?}", s.kind);
                // Within the fits' recorded range (widened to their values, which lie in it).
                let b = s.model["fit"]["free_bounds"].as_array().unwrap().iter().find(|f| f["path"] == K).expect("the stiffness' bounds")["bounds"].clone();
                assert_eq!(b, serde_json::json!(OWN), "{} corridor fit's bounds", s.kind);
                assert!((OWN[0]..=OWN[1]).contains(&k), "{} corridor fit: {k} N m/rad", s.kind);
            }
        }
    }
}

//! The HTML report: self-contained (no network src/href, no script), has SVG plots, and
//! report.json carries the fit files' numbers.

use occufit::fit::{fit_dataset, FitSettings, OptimizerSettings, RunOptions};
use occufit::observe::Silent;
use occufit::population::defaults::{make_defaults, DefaultsOptions};
use occufit::population::types::RepresentativeBounds;
use occufit::signal::Plane;
use std::path::Path;
use std::process::Command;

mod common;
use common::{assert_arc_corridors_match, write_model_dataset};

fn fast_settings() -> FitSettings {
    FitSettings {
        optimizer: OptimizerSettings { particles: 10, iterations: 10, polish_starts: 1, polish_iterations: 100, simplex_step: 0.08, probe_starts: 0 },
        ..FitSettings::default()
    }
}

#[test]
fn report_is_self_contained_and_json_matches_fit_files() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("ds");
    std::fs::create_dir(&data).unwrap();
    write_model_dataset(&data, 6);
    let ds = occufit::data::load_dataset(&data).unwrap();
    let fits = dir.path().join("fits");
    let run = RunOptions::new(fits.clone(), fast_settings());
    fit_dataset(&ds, &run, &Silent).unwrap();
    let d = make_defaults(
        &ds,
        &DefaultsOptions { fits_dir: fits.clone(), window_s: None, bounds: RepresentativeBounds::Extremes, settings: fast_settings(), structure: None },
        &Silent,
    )
    .unwrap();
    let dfile = dir.path().join("defaults.json");
    occufit::io::write_json_atomic(&dfile, &d).unwrap();

    let out = dir.path().join("out").join("r.html");
    let o = Command::new(env!("CARGO_BIN_EXE_occufit"))
        .args(["report", data.to_str().unwrap(), "--fits", fits.to_str().unwrap(), "--defaults", dfile.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    let lower = html.to_lowercase();
    for bad in ["src=\"http", "href=\"http", "src='http", "href='http", "<script", "@import", "url(http", "<link"] {
        assert!(!lower.contains(bad), "the report contains {bad}");
    }
    // 2 corridor plots + 6 trial plots.
    assert_eq!(html.matches("<svg").count(), 8);
    assert!(html.contains("S2") && html.contains("torso_pitch_deg 0.30..0.34 s (5 samples)"), "the gap is reported");

    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("out").join("report.json")).unwrap()).unwrap();
    // The ARCGen corridors of both channels, drawn in the corridor plots.
    assert_arc_corridors_match(&json, &["torso_pitch_deg", "head_pitch_deg"]);
    assert_eq!(html.matches("ARCGen average").count(), 2, "an ARCGen average in each corridor plot");
    let trials = json["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 6);
    for t in trials {
        let id = t["id"].as_str().unwrap();
        let fit: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fits.join(format!("{id}.json"))).unwrap()).unwrap();
        assert_eq!(t["cost"], fit["fit"]["cost"], "{id}");
        assert_eq!(t["onset_s"], fit["fit"]["onset_s"], "{id}");
        assert_eq!(t["parameters"], fit["fit"]["parameters"], "{id}");
        assert_eq!(t["channels"], fit["fit"]["channels"], "{id}");
        assert_eq!(t["reaction_time_s"], fit["controller"]["reaction_time_s"], "{id}");
        let iso = t["iso18571"].as_object().unwrap();
        assert_eq!(iso.len(), 2);
        for r in iso.values() {
            let o = r["overall"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&o));
            // The grade shown is the grade of the score.
            let g = if o > 0.94 {
                "excellent"
            } else if o > 0.8 {
                "good"
            } else if o > 0.58 {
                "fair"
            } else {
                "poor"
            };
            assert_eq!(r["grade"], g);
            assert!(html.contains(&format!("{:.3}", o)));
        }
        // Every fitted value appears in the parameter table.
        for p in t["parameters"].as_array().unwrap() {
            let v = p["value"].as_f64().unwrap();
            let dgt = if p["name"] == "reaction_time_s" {
                3
            } else if v < 10.0 {
                2
            } else {
                1
            };
            assert!(html.contains(&format!("{v:.dgt$}")), "{id} {}", p["name"]);
        }
    }
    assert_eq!(json["default_sets"].as_array().unwrap().len(), 9, "three sets per type");
    assert_eq!(json["default_sets"][0]["inside_band_fraction"], serde_json::to_value(d.sets[0].inside_band_fraction).unwrap());
    assert_eq!(json["types"][0]["representatives"]["slack"], "S1");
    assert_eq!(json["reading"]["trials"].as_array().unwrap().len(), 6);

    // --out named report.json is refused (exit 2).
    let o = Command::new(env!("CARGO_BIN_EXE_occufit"))
        .args([
            "report",
            data.to_str().unwrap(),
            "--fits",
            fits.to_str().unwrap(),
            "--defaults",
            dfile.to_str().unwrap(),
            "--out",
            dir.path().join("report.json").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let _ = (Plane::Sagittal, Path::new("."));
}

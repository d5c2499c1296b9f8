//! The population steps of a combined series with 2.5D fits (`population::combined`,
//! `report::combined`): on the matched series of `tests/fixtures/combined_matched/` (8 trials,
//! the 2.5D surrogate with the coupled controller), fitted once here with `occufit fit`:
//! - the torso excursion along the load direction of every trial equals a hand computation from
//!   its CSV (mean (-a_x, a_y) over the fit window, the projection's maximum) to 1e-9;
//! - 8 trials give 2 slack / 4 average / 2 tense, slack the largest excursions;
//! - the 2.5D default sets (`"plane": "combined"`) of the corridor fits follow the type's four
//!   target curves;
//! - the report rates all four channels of every trial, shows both planes, and draws the ARCGen
//!   corridor of each channel within the trials' range;
//! - a planar fit folder or defaults file for the combined series, and a combined comparison for
//!   a planar series, exit 2 with a message naming the file.

mod common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/combined_matched")
}

fn occufit(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_occufit")).args(args).output().unwrap()
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The 2.5D fits of the fixture, once for every test (and the defaults file beside them).
fn fits() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let fits = d.path().join("fits");
        ok(&occufit(&["fit".as_ref(), fixture().as_os_str(), "--out".as_ref(), fits.as_os_str(), "--quiet".as_ref()]));
        ok(&occufit(&[
            "defaults".as_ref(),
            fixture().as_os_str(),
            "--fits".as_ref(),
            fits.as_os_str(),
            "--out".as_ref(),
            fits.join("defaults.json").as_os_str(),
            "--quiet".as_ref(),
        ]));
        let out = d.path().join("report").join("report.html");
        ok(&occufit(&[
            "report".as_ref(),
            fixture().as_os_str(),
            "--fits".as_ref(),
            fits.as_os_str(),
            "--defaults".as_ref(),
            fits.join("defaults.json").as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--quiet".as_ref(),
        ]));
        d
    })
    .path()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Columns of a trial CSV by name.
fn csv(path: &Path) -> std::collections::HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for l in lines.filter(|l| !l.trim().is_empty()) {
        for (c, v) in l.split(',').enumerate() {
            cols[c].push(v.trim().parse().unwrap_or(f64::NAN));
        }
    }
    names.into_iter().zip(cols).collect()
}

fn types_json() -> Value {
    let dir = fits().join("fits");
    serde_json::from_str(&ok(&occufit(&["types".as_ref(), fixture().as_os_str(), "--fits".as_ref(), dir.as_os_str(), "--json".as_ref()]))).unwrap()
}

#[test]
fn excursion_along_the_load_direction_matches_a_hand_computation() {
    let types = types_json();
    assert_eq!(types["plane"], "combined");
    let trials = types["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 8);
    for t in trials {
        let id = t["id"].as_str().unwrap();
        let fit = json(&fits().join("fits").join(format!("{id}.json")));
        let (onset, window) = (fit["fit"]["onset_s"].as_f64().unwrap(), fit["fit"]["window_s"].as_f64().unwrap());
        let c = csv(&fixture().join(format!("{id}.csv")));
        let idx: Vec<usize> = (0..c["time_s"].len()).filter(|&i| c["time_s"][i] >= onset - 1e-9 && c["time_s"][i] <= onset + window + 1e-9).collect();
        let n = idx.len() as f64;
        // The load in the angles' frame: pitch forward takes -a_x, roll to the right takes a_y.
        let lx = idx.iter().map(|&i| -c["accel_x_g"][i]).sum::<f64>() / n;
        let ly = idx.iter().map(|&i| c["accel_y_g"][i]).sum::<f64>() / n;
        let (ux, uy) = (lx / lx.hypot(ly), ly / lx.hypot(ly));
        let (k, e) =
            idx.iter()
                .map(|&i| (i, ux * c["torso_pitch_deg"][i] + uy * c["torso_roll_deg"][i]))
                .fold((0, f64::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
        let got = t["torso_excursion_deg"].as_f64().unwrap();
        assert!((got - e).abs() < 1e-9, "{id}: excursion {got} against {e} by hand");
        let dir = uy.atan2(ux).to_degrees();
        assert!((t["load_direction_deg"].as_f64().unwrap() - dir).abs() < 1e-9, "{id}: direction {} against {dir}", t["load_direction_deg"]);
        assert!((t["peak_time_s"].as_f64().unwrap() - (c["time_s"][k] - onset)).abs() < 1e-9, "{id}: peak time");
        assert!(e > 1.0, "{id}: the torso moves with the load ({e} deg)");
        // The series is pushed to the right (roll +): the trials pushed left are mirrored.
        assert_eq!(t["roll_mirrored"], serde_json::json!(uy < 0.0), "{id}");
    }
    assert_eq!(types["load_direction_signs"], serde_json::json!([1.0, 1.0]));
    assert_eq!(trials.iter().filter(|t| t["roll_mirrored"] == true).count(), 2, "V04 and V07 are pushed to the left");
}

#[test]
fn eight_trials_make_two_four_two_with_slack_the_largest_excursions() {
    let types = types_json();
    let trials = types["trials"].as_array().unwrap();
    let of = |k: &str| trials.iter().filter(|t| t["type"] == k).map(|t| t["torso_excursion_deg"].as_f64().unwrap()).collect::<Vec<f64>>();
    let (s, a, t) = (of("slack"), of("average"), of("tense"));
    assert_eq!((s.len(), a.len(), t.len()), (2, 4, 2));
    let min_s = s.iter().copied().fold(f64::INFINITY, f64::min);
    let max_a = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min_a = a.iter().copied().fold(f64::INFINITY, f64::min);
    let max_t = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(min_s >= max_a && min_a >= max_t, "slack {s:?} average {a:?} tense {t:?}");
    // The representatives (extremes): slack the largest, tense the smallest excursion.
    let all: Vec<(&str, f64)> = trials.iter().map(|t| (t["id"].as_str().unwrap(), t["torso_excursion_deg"].as_f64().unwrap())).collect();
    let max = all.iter().max_by(|x, y| x.1.total_cmp(&y.1)).unwrap().0;
    let min = all.iter().min_by(|x, y| x.1.total_cmp(&y.1)).unwrap().0;
    assert_eq!(types["representatives"]["slack"], max);
    assert_eq!(types["representatives"]["tense"], min);
}

#[test]
fn corridor_fit_sets_follow_the_four_target_curves() {
    let d = json(&fits().join("fits").join("defaults.json"));
    assert_eq!(d["plane"], "combined");
    let sets = d["sets"].as_array().unwrap();
    let methods: Vec<&str> = sets.iter().map(|s| s["method"].as_str().unwrap()).collect();
    assert_eq!(methods.iter().filter(|m| **m == "corridor-fit").count(), 3);
    assert_eq!(methods.iter().filter(|m| **m == "fit-summary").count(), 3);
    // The raw corridors of `occufit corridor`: the four channels.
    let raw = csv(&{
        let p = fits().join("corridors.csv");
        ok(&occufit(&["corridor".as_ref(), fixture().as_os_str(), "--out".as_ref(), p.as_os_str()]));
        p
    });
    for ch in ["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"] {
        assert!(raw.contains_key(&format!("{ch}_p50")), "corridor of {ch}");
    }
    // The corridors the sets were made against (the series' direction, V04 and V07 mirrored in
    // roll), as the report shows them.
    let rep = json(&fits().join("report").join("report.json"));
    let mut corridors: std::collections::HashMap<String, Vec<f64>> = std::collections::HashMap::new();
    corridors.insert("time_s".into(), rep["corridors"]["time_s"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect());
    for c in rep["corridors"]["channels"].as_array().unwrap() {
        for q in ["p16", "p50", "p84"] {
            let v = c["points"].as_array().unwrap().iter().map(|p| p["quantiles"][q].as_f64().unwrap_or(f64::NAN)).collect();
            corridors.insert(format!("{}_{q}", c["channel"].as_str().unwrap()), v);
        }
    }
    let mut worst = 0.0f64;
    for s in sets {
        assert_eq!(s["plane"], "combined");
        assert_eq!(s["model"]["plane"], "combined", "a 2.5D model file");
        assert_eq!(s["iso18571"].as_object().unwrap().len(), 4, "four channels rated");
        if s["method"] != "corridor-fit" {
            continue;
        }
        // Against each target curve (the channel's corridor over [0, W], as the report shows it):
        // the RMS difference at most 10 % of the curve's peak. The smallest peak is 2.4 deg
        // (head pitch), so 10 % is 0.24 deg, about the fixture's 0.2 deg measurement noise: a
        // matched series, the 2.5D model made the data, so each quantile curve is close to one
        // of its responses. Measured: 1.5-7.1 %; without mirroring the trials pushed to the
        // left, the roll curves of slack and tense mixed two motions and missed by 36 %.
        // ISO/TS 18571 at least 0.7 on every channel (measured 0.77-0.92).
        let targets: Vec<&str> = s["target"].as_str().unwrap().split(", ").collect();
        assert_eq!(targets.len(), 4);
        let resp = &s["response"];
        let rt: Vec<f64> = resp["time_s"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        for tgt in targets {
            let ch = &tgt[..tgt.rfind('_').unwrap()];
            let y: Vec<f64> = resp["channels"][ch].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            let (mut sq, mut n, mut peak) = (0.0, 0, 0.0f64);
            for (k, &t) in corridors["time_s"].iter().enumerate() {
                let v = corridors[tgt][k];
                if t < -1e-9 || v.is_nan() {
                    continue;
                }
                let i = rt.iter().position(|x| (x - t).abs() < 1e-6).expect("response on the corridor grid");
                sq += (y[i] - v) * (y[i] - v);
                n += 1;
                peak = peak.max(v.abs());
            }
            let rel = (sq / n as f64).sqrt() / peak;
            eprintln!("{} {}: RMS {:.3} deg = {:.1} % of the peak {:.2} deg", s["type"], tgt, rel * peak, rel * 100.0, peak);
            let iso = s["iso18571"][ch]["overall"].as_f64().unwrap();
            eprintln!("   ISO/TS 18571 {iso}");
            assert!(iso >= 0.7, "{} {ch}: ISO/TS 18571 {iso}", s["type"]);
            worst = worst.max(rel);
        }
    }
    assert!(worst < 0.10, "worst {worst}");
}

#[test]
fn report_rates_four_channels_and_shows_both_planes() {
    let dir = fits().join("fits");
    let out = fits().join("report").join("report.html");
    let html = std::fs::read_to_string(&out).unwrap();
    let data = json(&out.with_file_name("report.json"));
    assert_eq!(data["plane"], "combined");
    let trials = data["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 8);
    for t in trials {
        let iso = t["iso18571"].as_object().unwrap();
        assert_eq!(iso.len(), 4, "{}: four channels rated", t["id"]);
        for r in iso.values() {
            let x = r["overall"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x));
        }
    }
    // The matched series: the fits rate well on the channels that move.
    for (ch, v) in data["share_iso_ge_0_8"].as_object().unwrap() {
        assert!(v[1].as_u64().unwrap() == 0 || v[0].as_f64().unwrap() >= 0.75, "{ch}: {v}");
    }
    for ch in ["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"] {
        assert!(html.contains(&format!("<th colspan=\"2\">{ch}</th>")), "ratings column of {ch}");
        assert!(html.contains(&format!("{} (deg) - corridor and default sets", ch.trim_end_matches("_deg").replace('_', " "))), "corridor plot of {ch}");
    }
    assert!(html.contains("V01 pitch") && html.contains("V01 roll"), "per trial both planes");
    // The ARCGen corridors of the four channels, of the same (roll-mirrored) series.
    common::assert_arc_corridors_match(&data, &["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"]);
    assert_eq!(html.matches("ARCGen average").count(), 4, "an ARCGen average in each corridor plot");
    assert_eq!(data["default_sets"].as_array().unwrap().len(), d_sets(&dir));
}

fn d_sets(dir: &Path) -> usize {
    json(&dir.join("defaults.json"))["sets"].as_array().unwrap().len()
}

fn fails_naming(o: &Output, name: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(name), "the message names {name}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn planar_input_for_the_combined_series_and_the_reverse_exit_2_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    // A planar fit file where a combined one belongs.
    let planar = tmp.path().join("planar");
    std::fs::create_dir_all(&planar).unwrap();
    let mut m: Value = serde_json::from_str(&ok(&occufit(&["model".as_ref(), "--default".as_ref()]))).unwrap();
    m["fit"] = serde_json::json!({"trial_id": "V01"});
    std::fs::write(planar.join("V01.json"), serde_json::to_string(&m).unwrap()).unwrap();
    fails_naming(&occufit(&["types".as_ref(), fixture().as_os_str(), "--fits".as_ref(), planar.as_os_str()]), "V01.json");
    let html = tmp.path().join("r.html");
    fails_naming(&occufit(&["report".as_ref(), fixture().as_os_str(), "--fits".as_ref(), planar.as_os_str(), "--out".as_ref(), html.as_os_str()]), "V01.json");
    // A planar defaults file for the 2.5D report.
    let planar_defaults = tmp.path().join("planar-defaults.json");
    std::fs::write(&planar_defaults, r#"{"dataset": "x", "maneuver": "braking", "sets": []}"#).unwrap();
    let dir = fits().join("fits");
    let o = occufit(&[
        "report".as_ref(),
        fixture().as_os_str(),
        "--fits".as_ref(),
        dir.as_os_str(),
        "--defaults".as_ref(),
        planar_defaults.as_os_str(),
        "--out".as_ref(),
        tmp.path().join("r.html").as_os_str(),
        "--quiet".as_ref(),
    ]);
    fails_naming(&o, "planar-defaults.json");
    // The reverse: a combined comparison for a planar (braking) series.
    let cmp = tmp.path().join("cmp");
    std::fs::create_dir_all(&cmp).unwrap();
    std::fs::write(cmp.join("compare.json"), r#"{"dataset": "x", "criterion": "c", "candidates": [], "steps": [], "chosen": "coupled", "trials": {}}"#)
        .unwrap();
    let braking = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("volunteer_data/seriesA-braking12-matched");
    for cmd in ["types", "defaults"] {
        fails_naming(&occufit(&[cmd.as_ref(), braking.as_os_str(), "--compare".as_ref(), cmp.as_os_str()]), "compare.json");
    }
    // A combined fit file for the planar series: its `<id>.json` is read as a planar fit.
    let ds: Value = json(&braking.join("dataset.json"));
    let id = ds["trials"][0]["id"].as_str().unwrap();
    let comb = tmp.path().join("comb");
    std::fs::create_dir_all(&comb).unwrap();
    std::fs::copy(dir.join("V01.json"), comb.join(format!("{id}.json"))).unwrap();
    fails_naming(&occufit(&["types".as_ref(), braking.as_os_str(), "--fits".as_ref(), comb.as_os_str()]), &format!("{id}.json"));
}

//! A combined trial fitted as one problem (`combined.md`, "Fitting a combined trial"): on the
//! matched series of `tests/fixtures/combined_matched/` (the 2.5D surrogate itself, made by the
//! independent reference, 0.2 deg noise) every trial is one fit of 17 parameters over the four
//! angle channels, `Tr` is recovered within 5 ms and the identified gains within 10 % (medians),
//! and the numbers do not depend on the thread count.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/combined_matched")
}

fn fit(out: &Path, threads: &str) {
    let o =
        Command::new(env!("CARGO_BIN_EXE_occufit")).arg("fit").arg(fixture()).arg("--out").arg(out).args(["--threads", threads, "--quiet"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[test]
fn matched_combined_series_recovers_tr_and_gains_as_one_problem_per_trial() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("t1"), dir.path().join("t2"));
    fit(&a, "1");
    fit(&b, "2");
    let truth: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture().join("truth.json")).unwrap()).unwrap();
    let trials = truth["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 8);
    let (mut tr_err, mut gain_err) = (Vec::new(), Vec::new());
    for t in trials {
        let id = t["id"].as_str().unwrap();
        let text = std::fs::read_to_string(a.join(format!("{id}.json"))).unwrap();
        assert_eq!(text, std::fs::read_to_string(b.join(format!("{id}.json"))).unwrap().replace(&wall(&b, id), &wall(&a, id)), "{id}: threads changed the fit");
        let f: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(f["plane"], "combined");
        assert_eq!(f["fit"]["plane"], "combined", "{id}: one problem over both planes");
        let params = f["fit"]["parameters"].as_array().unwrap();
        assert_eq!(params.len(), 17, "{id}: 16 gains and Tr");
        let chans: Vec<&str> = f["fit"]["channels"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
        assert_eq!(chans, ["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"]);
        tr_err.push((f["controller"]["reaction_time_s"].as_f64().unwrap() - t["reaction_time_s"].as_f64().unwrap()).abs());
        for p in params.iter().filter(|p| p["identified"] == true && p["name"] != "reaction_time_s") {
            let name = p["name"].as_str().unwrap();
            let parts: Vec<&str> = name.split('.').collect();
            let k = if parts[0] == "torso" { 0 } else { 1 };
            let want = t["gains"][parts[1]][k][parts[2]].as_f64().unwrap();
            gain_err.push((p["value"].as_f64().unwrap() / want - 1.0).abs());
        }
    }
    let (mt, mg) = (median(tr_err), median(gain_err.clone()));
    eprintln!("Tr median error {:.2} ms; identified gains ({}) median error {:.1} %", mt * 1e3, gain_err.len(), mg * 100.0);
    assert!(mt < 0.005, "Tr median error {mt} s");
    assert!(gain_err.len() >= 30, "only {} gains identified", gain_err.len());
    assert!(mg < 0.10, "identified gains' median error {mg}");
    let summary = std::fs::read_to_string(a.join("summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 9);
    assert!(summary.lines().nth(1).unwrap().starts_with("V01,combined,"));
}

/// The wall time of a fit file (the one field that differs between runs).
fn wall(dir: &Path, id: &str) -> String {
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{id}.json"))).unwrap()).unwrap();
    format!("\"wall_time_s\": {}", f["fit"]["wall_time_s"])
}

/// A warm start with a `Tr` per plane on the one-`Tr` structure (what `occufit compare` hands the
/// 2.5D base fits from the planes-apart fit) becomes two starts, one from each plane's `Tr`; one
/// with a single `Tr` stays one; the fit from it is never above the start (token swarm): with the
/// true gains and the true `Tr` in the *lateral* slot it ends within 2 ms of the true `Tr`.
#[test]
fn a_warm_start_with_a_tr_per_plane_starts_a_one_tr_fit_from_each() {
    use occufit::modelfile::combined::{CombinedFile, ReactionTime};
    let truth: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture().join("truth.json")).unwrap()).unwrap();
    let t = &truth["trials"][0];
    let id = t["id"].as_str().unwrap();
    let tr = t["reaction_time_s"].as_f64().unwrap();
    let mut m = CombinedFile::default_model();
    m.controller.gains.sagittal = serde_json::from_value(t["gains"]["sagittal"].clone()).unwrap();
    m.controller.gains.lateral = serde_json::from_value(t["gains"]["lateral"].clone()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let ds = occufit::data::load_dataset(&fixture()).unwrap();
    for (rt, want) in [(ReactionTime::PerPlane { sagittal: tr + 0.3, lateral: tr }, vec![tr + 0.3, tr]), (ReactionTime::Both(tr + 0.3), vec![tr + 0.3])] {
        let warm = dir.path().join(format!("warm-{}", want.len()));
        std::fs::create_dir_all(&warm).unwrap();
        let mut w = m.clone();
        w.controller.reaction_time_s = rt;
        std::fs::write(warm.join(format!("{id}.json")), serde_json::to_string_pretty(&w).unwrap()).unwrap();
        let settings = occufit::fit::FitSettings { warm_from: Some(warm.clone()), ..Default::default() };
        let opts = occufit::fit::RunOptions {
            out_dir: dir.path().join("out"),
            template: None,
            template_path: None,
            settings,
            threads: Some(1),
            trials: Some(vec![id.to_string()]),
            force: false,
            shard: None,
            merge: false,
            planes: None,
        };
        let jobs = occufit::fit::combined::jobs(&ds, &opts, &CombinedFile::default_model()).unwrap();
        let job = jobs.iter().find(|j| j.trial.id == id).unwrap();
        let got: Vec<[f64; 2]> = job.warm.iter().map(|w| w.controller.reaction_time_s.per_plane()).collect();
        assert_eq!(got, want.iter().map(|&x| [x, x]).collect::<Vec<_>>());
    }
    let o = Command::new(env!("CARGO_BIN_EXE_occufit"))
        .arg("fit")
        .arg(fixture())
        .arg("--out")
        .arg(dir.path().join("fit"))
        .arg("--warm-from")
        .arg(dir.path().join("warm-2"))
        .args(["--trials", id, "--particles", "8", "--iterations", "1", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("fit").join(format!("{id}.json"))).unwrap()).unwrap();
    let got = f["controller"]["reaction_time_s"].as_f64().unwrap();
    assert!((got - tr).abs() < 0.002, "Tr {got} s, truth {tr} s");
}

#[test]
fn a_combined_templates_fit_block_frees_its_numbers_and_bad_entries_exit_2_naming_the_field() {
    // Before, a combined template's `fit` block was ignored: a freed number was not fitted and a
    // path that names nothing passed silently.
    use occufit::modelfile::combined::{Belt25, CombinedFile};
    let dir = tempfile::tempdir().unwrap();
    let id = "V01";
    let write = |name: &str, fit: serde_json::Value| {
        let mut m = CombinedFile::default_model();
        m.belt = Some(Belt25 {
            segment: occufit::modelfile::SegmentRef::Name("torso".into()),
            at_m: 0.38,
            offset_m: None,
            offset_x_m: Some(0.10),
            offset_y_m: Some(0.08),
            anchor_m: vec![-0.20, 0.15, 0.55],
            stiffness_n_per_m: 0.0,
            damping_ns_per_m: 0.0,
            slack_m: 0.01,
            retraction_m: Vec::new(),
        });
        m.fit = Some(fit);
        let p = dir.path().join(name);
        std::fs::write(&p, serde_json::to_string_pretty(&m).unwrap()).unwrap();
        p
    };
    let run = |t: &Path, out: &str| {
        Command::new(env!("CARGO_BIN_EXE_occufit"))
            .arg("fit")
            .arg(fixture())
            .arg("--model")
            .arg(t)
            .arg("--out")
            .arg(dir.path().join(out))
            .args(["--trials", id, "--particles", "8", "--iterations", "2", "--quiet"])
            .output()
            .unwrap()
    };
    let good = write(
        "good.json",
        serde_json::json!({"free": {"belt.stiffness_n_per_m": [0.0, 100000.0], "belt.slack_m": [0.0, 0.06]}, "channel_weights": [1.0, 1.0, 1.0, 1.0]}),
    );
    let o = run(&good, "good");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("good").join(format!("{id}.json"))).unwrap()).unwrap();
    let names: Vec<&str> = f["fit"]["parameters"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 19, "{names:?}");
    assert!(names.contains(&"belt.stiffness_n_per_m") && names.contains(&"belt.slack_m"), "{names:?}");
    let bounds: Vec<(String, [f64; 2])> = f["fit"]["free_bounds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| (b["path"].as_str().unwrap().to_string(), serde_json::from_value(b["bounds"].clone()).unwrap()))
        .collect();
    // (The block's keys in the order serde_json's map keeps them: sorted.)
    assert_eq!(bounds, vec![("belt.slack_m".to_string(), [0.0, 0.06]), ("belt.stiffness_n_per_m".to_string(), [0.0, 100000.0])]);
    for (name, fit, field, says) in [
        ("unknown.json", serde_json::json!({"free": {"belt.anchor_m": [0.0, 1.0]}}), "fit.free.belt.anchor_m", "not a number a 2.5D fit frees"),
        (
            "absent.json",
            serde_json::json!({"free": {"contacts.backrest.stiffness_n_per_m": [0.0, 1e5]}}),
            "fit.free.contacts.backrest.stiffness_n_per_m",
            "no entry",
        ),
        ("gain.json", serde_json::json!({"free": {"controller.gains.sagittal": [0.0, 1.0]}}), "fit.free.controller.gains.sagittal", "always fitted"),
        ("weights.json", serde_json::json!({"channel_weights": [1.0, 1.0]}), "fit.channel_weights", "one per angle channel"),
        ("bounds.json", serde_json::json!({"bounds": {"kp": [5.0, 1.0]}}), "fit.bounds", ""),
    ] {
        let t = write(name, fit);
        let o = run(&t, name);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(name) && err.contains(&format!("field `{field}`")) && err.contains(says), "{name}: {err}");
        assert!(!dir.path().join(name).join(format!("{id}.json")).exists(), "{name}: a fit was written");
    }
}

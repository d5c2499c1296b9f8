//! `occufit compare`: the ladder chooses the base model on data the base model made, a richer
//! structure on data of a different body (with better ratings and a lower BIC), the same numbers
//! whatever the thread count or the sharding, and bad input is refused.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A dataset of the first `n` trials of a shipped one, in `dir`.
fn subset(name: &str, ids: &[&str], dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data").join(name);
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(src.join("dataset.json")).unwrap()).unwrap();
    let trials: Vec<serde_json::Value> = meta["trials"].as_array().unwrap().iter().filter(|t| ids.contains(&t["id"].as_str().unwrap())).cloned().collect();
    let out = dir.join(name);
    std::fs::create_dir_all(&out).unwrap();
    for t in &trials {
        let f = t["file"].as_str().unwrap();
        std::fs::copy(src.join(f), out.join(f)).unwrap();
    }
    meta["trials"] = serde_json::Value::Array(trials);
    std::fs::write(out.join("dataset.json"), serde_json::to_string_pretty(&meta).unwrap()).unwrap();
    out
}

fn compare(ds: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["compare", ds.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    args.extend(extra);
    Command::new(env!("CARGO_BIN_EXE_occufit")).args(&args).output().unwrap()
}

fn load(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap()
}

/// compare.json without the paths (which name the output folder).
fn without_paths(mut v: serde_json::Value) -> serde_json::Value {
    for c in v["candidates"].as_array_mut().unwrap() {
        c.as_object_mut().unwrap().remove("template_file");
        c.as_object_mut().unwrap().remove("fits_dir");
    }
    v
}

fn candidate<'a>(v: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    v["candidates"].as_array().unwrap().iter().find(|c| c["name"] == name).unwrap()
}

#[test]
fn base_data_choose_the_base_model() {
    let dir = tempfile::tempdir().unwrap();
    let ds = subset("seriesA-braking12-matched", &["V01", "V02", "V03", "V04", "V05", "V06"], dir.path());
    let out = dir.path().join("cmp");
    let r = compare(&ds, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = load(&out);
    assert_eq!(v["chosen"], "base", "{}", String::from_utf8_lossy(&r.stderr));
    let names: Vec<&str> = v["candidates"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["base", "lag", "head-weight", "seat", "delay"], "lap belt: no belt step");
    assert_eq!(v["skipped"][0][0], "belt");
    // Every candidate's fit files are those of `occufit fit`, and the table has every row.
    for n in &names {
        for id in ["V01", "V06"] {
            assert!(out.join(n).join(format!("{id}.json")).is_file(), "{n}/{id}");
        }
        assert!(out.join("templates").join(format!("{n}.json")).is_file());
    }
    let csv = std::fs::read_to_string(out.join("compare.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + names.len() * 7);
    // The base fit still rates well on its own data (the recovery tests check its parameters).
    let base = candidate(&v, "base");
    assert!(base["totals"]["channels"]["torso_pitch_deg"]["median_iso18571"].as_f64().unwrap() > 0.85);
}

#[test]
fn a_different_body_chooses_a_richer_structure() {
    let dir = tempfile::tempdir().unwrap();
    let ds = subset("seriesA-braking12-mismatched", &["V02", "V04", "V05", "V06", "V08", "V10"], dir.path());
    let out = dir.path().join("cmp");
    let r = compare(&ds, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = load(&out);
    let chosen = v["chosen"].as_str().unwrap();
    assert_ne!(chosen, "base");
    let (b, c) = (candidate(&v, "base"), candidate(&v, chosen));
    let bic = |x: &serde_json::Value| x["totals"]["bic"].as_f64().unwrap();
    assert!(bic(c) < bic(b) - 100.0, "BIC {} vs base {}", bic(c), bic(b));
    // The base model rates the head poorly (median ~0.46 on the whole series); the chosen one
    // must reach the floors on this subset.
    let head = |x: &serde_json::Value| x["totals"]["channels"]["head_pitch_deg"]["median_iso18571"].as_f64().unwrap();
    assert!(head(b) < 0.6 && head(c) > 0.8, "head median: base {}, {chosen} {}", head(b), head(c));
    assert!(c["totals"]["channels"]["torso_pitch_deg"]["fraction_ge_0_8"].as_f64().unwrap() >= 0.8);
    // Each step is warm-started from the one before: along the ladder no median cost rises much.
    let costs: Vec<f64> = v["candidates"].as_array().unwrap().iter().map(|c| c["totals"]["median_cost"].as_f64().unwrap()).collect();
    assert!(costs.windows(2).all(|w| w[1] <= w[0] * 1.05), "{costs:?}");
    // The criteria are in the file, with their formula.
    assert!(v["information_formula"].as_str().unwrap().contains("n_eff"));
    assert!(v["rule"].as_str().unwrap().contains("BIC"));
}

#[test]
fn threads_and_shards_give_the_same_comparison() {
    let dir = tempfile::tempdir().unwrap();
    let ds = subset("seriesA-braking12-mismatched", &["V01", "V02", "V03"], dir.path());
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/compare");
    let m = format!("{},{}", models.join("base.json").display(), models.join("lag.json").display());
    let one = dir.path().join("one");
    let r = compare(&ds, &one, &["--models", &m, "--threads", "1"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let two = dir.path().join("two");
    assert!(compare(&ds, &two, &["--models", &m, "--threads", "2"]).status.success());
    assert_eq!(without_paths(load(&one)), without_paths(load(&two)));
    let sh = dir.path().join("sharded");
    for k in ["1/2", "2/2"] {
        let r = compare(&ds, &sh, &["--models", &m, "--shard", k]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        assert!(!sh.join("compare.json").exists(), "a shard writes no comparison");
    }
    let r = compare(&ds, &sh, &["--models", &m, "--merge"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(without_paths(load(&sh)), without_paths(load(&one)));
}

#[test]
fn bad_input_is_refused_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let ds = subset("seriesA-braking12-mismatched", &["V01"], dir.path());
    let out = dir.path().join("cmp");
    let r = compare(&ds, &out, &["--models", "/nonexistent/model.json"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("/nonexistent/model.json"));
    assert!(!out.join("compare.json").exists());
    let lat = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/compare/lateral.json");
    let r = compare(&ds, &out, &["--models", lat.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("lateral"));
    assert!(!out.join("compare.json").exists());
}

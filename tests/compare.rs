//! `occufit compare`: the forward selection chooses the base model on data the base model made,
//! a richer structure on data of a different body; no candidate ends above its parent on any
//! trial; a recorded belt force does not let a belt candidate win (it is checked, not fitted); a
//! head that moves with the torso is found at its physical limit; the same numbers whatever the
//! thread count or the sharding; bad input is refused.

use std::path::{Path, PathBuf};
use std::process::Command;

fn occufit(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_occufit")).args(args).output().unwrap()
}

/// A dataset of the trials `ids` of a shipped one, in `dir`.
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
    occufit(&args)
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
    if let Some(f) = v["final_fits"].as_object_mut() {
        f.remove("template_file");
        f.remove("fits_dir");
    }
    v
}

fn candidate<'a>(v: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    v["candidates"].as_array().unwrap().iter().find(|c| c["name"] == name).unwrap_or_else(|| panic!("no candidate {name}"))
}

/// Every candidate's cost on every trial is at most its parent's: its search contains the
/// parent's optimum with the added numbers at no effect, which gives the parent's cost exactly.
fn assert_nested(v: &serde_json::Value) {
    let mut checked = 0;
    for c in v["candidates"].as_array().unwrap() {
        let Some(parent) = c["parent"].as_str() else { continue };
        let p = candidate(v, parent);
        for t in c["trials"].as_array().unwrap() {
            let id = t["trial_id"].as_str().unwrap();
            let pt = p["trials"].as_array().unwrap().iter().find(|x| x["trial_id"] == id).unwrap();
            let (a, b) = (t["cost"].as_f64().unwrap(), pt["cost"].as_f64().unwrap());
            assert!(a <= b, "{} on {id}: cost {a} above its parent {parent}'s {b}", c["name"]);
            checked += 1;
        }
    }
    assert!(checked > 0, "no candidate with a parent");
}

fn median_rating(c: &serde_json::Value, ch: &str) -> f64 {
    c["totals"]["channels"][ch]["median_iso18571"].as_f64().unwrap()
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
    // One step, every offered mechanism tried on the base model, none supported.
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 1);
    assert_eq!(steps[0]["accepted"], false);
    let tried: Vec<&str> = steps[0]["tried"].as_array().unwrap().iter().map(|t| t[0].as_str().unwrap()).collect();
    assert_eq!(tried, ["lag", "head-weight", "lumbar", "neck", "backrest", "delay"], "lap belt, sagittal: no belt, no supports");
    assert!(steps[0]["delta_bic"].as_f64().unwrap() > -(10.0 + 2.0 * 6.0) || steps[0]["trials_better"].as_u64().unwrap() < 3);
    let skipped: Vec<&str> = v["skipped"].as_array().unwrap().iter().map(|s| s[0].as_str().unwrap()).collect();
    assert_eq!(skipped, ["supports", "belt"]);
    assert_nested(&v);
    // Every candidate's fit files are those of `occufit fit`, and the table has every row.
    for n in ["base"].iter().chain(&tried) {
        for id in ["V01", "V06"] {
            assert!(out.join(n).join(format!("{id}.json")).is_file(), "{n}/{id}");
        }
        assert!(out.join("templates").join(format!("{n}.json")).is_file());
    }
    let csv = std::fs::read_to_string(out.join("compare.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + (1 + tried.len()) * 7);
    let base = candidate(&v, "base");
    assert!(median_rating(base, "torso_pitch_deg") > 0.85);
    // The base model is what `occufit fit` fits: its parameters are all gains and Tr.
    assert_eq!(base["totals"]["n_params_per_trial"], 9);
}

#[test]
fn a_different_body_chooses_a_richer_structure_and_no_candidate_ends_above_its_parent() {
    let dir = tempfile::tempdir().unwrap();
    let ds = subset("seriesA-braking12-mismatched", &["V02", "V04", "V05", "V06", "V08", "V10"], dir.path());
    let out = dir.path().join("cmp");
    let r = compare(&ds, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = load(&out);
    let chosen = v["chosen"].as_str().unwrap();
    assert_ne!(chosen, "base");
    assert!(chosen.split('+').count() >= 2, "more than one mechanism: {chosen}");
    assert_nested(&v);
    // Each accepted step lowered the BIC by more than the support margin; the last step did not.
    let steps = v["steps"].as_array().unwrap();
    for s in steps {
        let d = s["delta_bic"].as_f64().unwrap();
        let better = s["trials_better"].as_u64().unwrap();
        assert_eq!(s["accepted"].as_bool().unwrap(), d < -(10.0 + 2.0 * 6.0) && better >= 3, "{s}");
    }
    let (b, c) = (candidate(&v, "base"), candidate(&v, chosen));
    // The base model rates the head poorly (median ~0.46 on the whole series); the chosen one
    // reaches the floors on this subset.
    assert!(median_rating(b, "head_pitch_deg") < 0.6 && median_rating(c, "head_pitch_deg") > 0.85, "{b} {c}");
    assert!(c["totals"]["channels"]["torso_pitch_deg"]["fraction_ge_0_8"].as_f64().unwrap() >= 0.8);
    assert!(c["totals"]["at_bound_fraction"].as_f64().unwrap() < 0.2);
    // The criteria are in the file, with their formula.
    assert!(v["information_formula"].as_str().unwrap().contains("angle channels only"));
    assert!(v["rule"].as_str().unwrap().contains("forward selection"));
    assert_eq!(v["chosen_fits_dir"], "chosen");
    assert!(v["final_fits"]["totals"]["at_bound_fraction"].as_f64().unwrap() <= c["totals"]["at_bound_fraction"].as_f64().unwrap());
}

/// A dataset of `ids` of the matched braking series that records a belt force (a made-up
/// shoulder-belt load, about 0.29 kN at its peak), worn with a three-point belt.
fn with_belt_force(ids: &[&str], dir: &Path) -> PathBuf {
    let ds = subset("seriesA-braking12-matched", ids, dir);
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ds.join("dataset.json")).unwrap()).unwrap();
    meta["restraint"] = "three_point".into();
    std::fs::write(ds.join("dataset.json"), serde_json::to_string_pretty(&meta).unwrap()).unwrap();
    for id in ids {
        let f = ds.join(format!("{id}.csv"));
        let text = std::fs::read_to_string(&f).unwrap();
        let mut out = String::new();
        for (i, line) in text.lines().enumerate() {
            if i == 0 {
                out.push_str(&format!("{line},belt_force_kN\n"));
                continue;
            }
            let t: f64 = line.split(',').next().unwrap().parse().unwrap();
            let load = if t > 0.05 { 0.4 * (1.0 - (-(t - 0.05) / 0.15).exp()) * (-(t - 0.05) / 1.5).exp() } else { 0.0 };
            out.push_str(&format!("{line},{load:.4}\n"));
        }
        std::fs::write(&f, out).unwrap();
    }
    ds
}

#[test]
fn a_recorded_belt_force_is_checked_not_fitted() {
    let dir = tempfile::tempdir().unwrap();
    let ds = with_belt_force(&["V01", "V02", "V03", "V04"], dir.path());
    let out = dir.path().join("cmp");
    let r = compare(&ds, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = load(&out);
    // The angles are the base model's: no belt candidate wins by the belt-force channel.
    assert_eq!(v["chosen"], "base", "{}", String::from_utf8_lossy(&r.stderr));
    let belt = candidate(&v, "belt");
    for t in belt["trials"].as_array().unwrap() {
        let chk = &t["belt_force_check"];
        assert_eq!(chk["fitted"], false);
        assert!((0.2..0.4).contains(&chk["peak_measured_kN"].as_f64().unwrap()), "{chk}");
        assert!(chk["rmse_kN"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(belt["totals"]["belt_force_check"]["trials"], 4);
    // The fits saw the angles only.
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("belt/V01.json")).unwrap()).unwrap();
    let chans: Vec<&str> = f["fit"]["channels"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(chans, ["torso_pitch_deg", "head_pitch_deg"]);
    // --fit-belt-force makes it a channel of the fit (of the belt candidate only).
    let fit = dir.path().join("fit");
    let t = out.join("templates/belt.json");
    let r = occufit(&[
        "fit",
        ds.to_str().unwrap(),
        "--model",
        t.to_str().unwrap(),
        "--trials",
        "V01",
        "--fit-belt-force",
        "--out",
        fit.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fit.join("V01.json")).unwrap()).unwrap();
    assert!(f["fit"]["channels"].as_array().unwrap().iter().any(|c| c["name"] == "belt_force_kN"));
}

#[test]
fn a_head_that_moves_with_the_torso_is_estimated_at_its_limit_not_at_a_bound() {
    // Data of the base model with the head's reference weight 1 (the head holds the neck angle)
    // and a 30 ms activation lag, under four shipped pulses.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ex = occufit(&["model", "--default"]);
    let mut m: serde_json::Value = serde_json::from_slice(&ex.stdout).unwrap();
    m["controller"]["reference_weights"] = serde_json::json!([0.0, 1.0]);
    m["controller"]["activation"] = serde_json::json!({"activation_tau_s": 0.03});
    m["controller"]["onset_s"] = serde_json::json!(0.0);
    std::fs::write(d.join("truth.json"), serde_json::to_string(&m).unwrap()).unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data/seriesA-braking12-mismatched");
    let ds = d.join("headw1");
    std::fs::create_dir_all(&ds).unwrap();
    let ids = ["V01", "V02", "V03", "V04"];
    for id in ids {
        let pulse = src.join(format!("{id}.csv"));
        let sim = d.join(format!("{id}.sim.csv"));
        let r = occufit(&["simulate", "--model", d.join("truth.json").to_str().unwrap(), "--pulse", pulse.to_str().unwrap(), "--out", sim.to_str().unwrap()]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let p: Vec<String> = std::fs::read_to_string(&pulse).unwrap().lines().map(String::from).collect();
        let s: Vec<String> = std::fs::read_to_string(&sim).unwrap().lines().map(String::from).collect();
        let ax = p[0].split(',').position(|c| c == "accel_x_g").unwrap();
        let mut csv = String::from("time_s,accel_x_g,torso_pitch_deg,head_pitch_deg\n");
        for (k, (a, b)) in p.iter().zip(&s).enumerate().skip(1) {
            let a: Vec<&str> = a.split(',').collect();
            let b: Vec<&str> = b.split(',').collect();
            // A marker noise of 0.1 deg (deterministic).
            let n = |j: usize| 0.1 * ((k * 7919 + j * 104729) % 1000) as f64 / 500.0 - 0.1;
            let (x, y): (f64, f64) = (b[1].parse().unwrap(), b[2].parse().unwrap());
            csv.push_str(&format!("{},{},{:.4},{:.4}\n", b[0], a[ax], x + n(1), y + n(2)));
        }
        std::fs::write(ds.join(format!("{id}.csv")), csv).unwrap();
    }
    let trials: Vec<serde_json::Value> = ids.iter().map(|id| serde_json::json!({"id": id, "file": format!("{id}.csv"), "onset_s": 0.0})).collect();
    std::fs::write(ds.join("dataset.json"), serde_json::json!({"name": "head weight 1", "maneuver": "braking", "trials": trials}).to_string()).unwrap();
    let out = d.join("cmp");
    let r = compare(&ds, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = load(&out);
    assert_nested(&v);
    // The head weight's candidate after the lag finds the weight at 1, a physical limit (an
    // estimate, not a search that stopped short), and it fits far better than without it.
    // (Which structure is chosen is not asserted: on these four trials `lag+lumbar` fits better
    // than `lag+head-weight`, see docs/compare.md.)
    let hw = candidate(&v, "lag+head-weight");
    let lag = candidate(&v, "lag");
    assert!(hw["totals"]["median_cost"].as_f64().unwrap() < 0.8 * lag["totals"]["median_cost"].as_f64().unwrap());
    let mut at_one = 0;
    for id in ids {
        let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("lag+head-weight").join(format!("{id}.json"))).unwrap()).unwrap();
        let p = f["fit"]["parameters"].as_array().unwrap().iter().find(|p| p["name"] == "controller.reference_weights.1").unwrap();
        assert_eq!(p["at_bound"], false, "{p}");
        if (p["value"].as_f64().unwrap() - 1.0).abs() < 0.005 {
            assert_eq!(p["at_limit"], true, "{p}");
            at_one += 1;
        }
    }
    // The search reaches the limit in one of the four trials today (docs/compare.md, weak).
    assert!(at_one >= 1, "the weight at 1 in {at_one} of 4 trials");
}

#[test]
fn threads_and_shards_give_the_same_comparison() {
    let dir = tempfile::tempdir().unwrap();
    let ds = subset("seriesA-braking12-mismatched", &["V01", "V02", "V03"], dir.path());
    let quick = ["--particles", "16", "--iterations", "7", "--polish-iterations", "40"];
    let one = dir.path().join("one");
    let r = compare(&ds, &one, &[&quick[..], &["--threads", "1"]].concat());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let two = dir.path().join("two");
    assert!(compare(&ds, &two, &[&quick[..], &["--threads", "2"]].concat()).status.success());
    assert_eq!(without_paths(load(&one)), without_paths(load(&two)));
    assert!(!load(&one)["steps"].as_array().unwrap().is_empty(), "the selection took a step");
    // Shards: each round fits the shards' trials of the next step; --merge goes on while a step
    // waits for its shards (exit status 3) and writes the comparison once the selection ends.
    let sh = dir.path().join("sharded");
    let mut rounds = 0;
    loop {
        rounds += 1;
        assert!(rounds < 12, "the sharded selection does not end");
        for k in ["1/2", "2/2"] {
            let r = compare(&ds, &sh, &[&quick[..], &["--shard", k]].concat());
            assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        }
        let r = compare(&ds, &sh, &[&quick[..], &["--merge"]].concat());
        match r.status.code() {
            Some(0) => break,
            Some(3) => assert!(!sh.join("compare.json").exists(), "no comparison before the selection ends"),
            c => panic!("merge: {c:?} {}", String::from_utf8_lossy(&r.stderr)),
        }
    }
    assert!(rounds >= 2);
    assert_eq!(without_paths(load(&sh)), without_paths(load(&one)));
    // A forced shard of a selection would refit its first step every round: refused, nothing
    // written.
    let forced = dir.path().join("forced");
    let r = compare(&ds, &forced, &[&quick[..], &["--shard", "1/2", "--force"]].concat());
    assert_eq!(r.status.code(), Some(2), "{}", String::from_utf8_lossy(&r.stderr));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("--force with --shard") && err.contains(forced.to_str().unwrap()), "{err}");
    assert!(!forced.exists());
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
    // User models are still compared (lowest BIC), with the same files.
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/compare");
    let m = format!("{},{}", models.join("base.json").display(), models.join("lag.json").display());
    let r = compare(&ds, &out, &["--models", &m]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = load(&out);
    assert!(["base", "lag"].contains(&v["chosen"].as_str().unwrap()));
    assert!(v["steps"].as_array().unwrap().is_empty());
}

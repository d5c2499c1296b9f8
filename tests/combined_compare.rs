//! `occufit compare` on a combined series (`combined.md`: the data choose between the
//! planes-apart fit, the 2.5D body with the thesis' planar controller and with the coupled one,
//! then the 2.5D mechanisms): on the matched series (the coupled surrogate itself) the coupled
//! body is chosen by a clear margin over the planes-apart fit, no mechanism is added, every
//! child fits each trial at most as badly as its parent (exact nesting through the warm starts),
//! and the chosen structure's four channels are rated.

use std::path::PathBuf;
use std::process::Command;

#[test]
fn the_matched_combined_series_chooses_the_coupled_body() {
    let ds = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/combined_matched");
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_occufit")).arg("compare").arg(&ds).arg("--out").arg(dir.path()).arg("--quiet").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("compare.json")).unwrap()).unwrap();
    assert_eq!(c["chosen"], "coupled", "{}", String::from_utf8_lossy(&out.stderr));
    let cands = c["candidates"].as_array().unwrap();
    let by = |n: &str| cands.iter().find(|x| x["name"] == n).unwrap_or_else(|| panic!("no candidate {n}"));
    // BIC is summed over 8 trials; 10 is "very strong" evidence for one trial.
    assert!(by("planes-apart")["delta_bic"].as_f64().unwrap() > 10.0);
    assert!(by("planar")["delta_bic"].as_f64().unwrap() > 10.0);
    assert!(by("coupled")["trials_best"].as_u64().unwrap() >= 5);
    for s in c["steps"].as_array().unwrap() {
        assert_eq!(s[3], false, "a mechanism was added to the surrogate's own body: {s}");
    }
    // Nesting: every step's fit of every trial costs at most its parent's.
    let cost = |name: &str, id: &str| -> f64 {
        let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join(name).join(format!("{id}.json"))).unwrap()).unwrap();
        f["fit"]["cost"].as_f64().unwrap()
    };
    for s in c["steps"].as_array().unwrap() {
        let child = s[0].as_str().unwrap();
        for id in c["trials"].as_object().unwrap().keys() {
            assert!(cost(child, id) <= cost("coupled", id) + 1e-12, "{child} {id}: {} > {}", cost(child, id), cost("coupled", id));
        }
    }
    // The chosen structure rates >= 0.8 on every channel that moves 3 deg (matched body, 0.2 deg noise).
    for (ch, v) in by("coupled")["rated_0_8"].as_object().unwrap() {
        assert!(v[1].as_u64().unwrap() >= 4, "{ch}: few rated trials");
        assert!(v[0].as_f64().unwrap() >= 0.85, "{ch}: share {}", v[0]);
    }
    assert!(std::fs::read_to_string(dir.path().join("compare.csv")).unwrap().lines().count() >= 4);
    // The 2.5D base fits started from the planes-apart fit (each plane's gains and Tr).
    for id in c["trials"].as_object().unwrap().keys() {
        let w: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("planes-apart-as-2.5d").join(format!("{id}.json"))).unwrap()).unwrap();
        let sag: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("planes-apart").join(format!("{id}.sagittal.json"))).unwrap()).unwrap();
        assert_eq!(w["controller"]["gains"]["sagittal"], sag["controller"]["gains"], "{id}");
        assert_eq!(w["controller"]["reaction_time_s"]["sagittal"], sag["controller"]["reaction_time_s"], "{id}");
    }
    // The population pass of the chosen structure: its fits are what `make run` uses; no trial's
    // cost rises by more than the pass's 1 % and no parameter is left at a bound that was not.
    assert_eq!(c["chosen_fits_dir"], "chosen");
    let pass = by("coupled (population pass)");
    assert_eq!(pass["fits_dir"], "chosen");
    assert!(pass["at_bound_fraction"].as_f64().unwrap() <= by("coupled")["at_bound_fraction"].as_f64().unwrap());
    for id in c["trials"].as_object().unwrap().keys() {
        assert!(cost("chosen", id) <= cost("coupled", id) * 1.01 + 1e-12, "{id}: {} against {}", cost("chosen", id), cost("coupled", id));
    }
    // Sharded: in each round the two shards fit their trials of the first stage whose fits are
    // not all there (the base structures, each step of the selection, the planes-apart fits, each
    // step of the planes-apart fit's own selection, the population pass), and the merge goes
    // through every complete stage and waits (exit status 3) at the first that is not; the
    // comparison they reach is the one run's to the last digit (the fits are shard-independent).
    let sh = tempfile::tempdir().unwrap();
    let compare = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_occufit")).arg("compare").arg(&ds).arg("--out").arg(sh.path()).arg("--quiet").args(extra).output().unwrap()
    };
    let mut rounds = 0;
    loop {
        rounds += 1;
        assert!(rounds <= 40, "the sharded comparison did not finish in 40 rounds");
        for s in ["1/2", "2/2"] {
            let o = compare(&["--shard", s]);
            assert!(o.status.success(), "round {rounds}, shard {s}: {}", String::from_utf8_lossy(&o.stderr));
        }
        if rounds == 1 {
            assert!(!sh.path().join("compare.json").exists(), "a shard of an incomplete stage writes no comparison");
        }
        let o = compare(&["--merge"]);
        match o.status.code() {
            Some(0) => break,
            Some(3) => assert!(String::from_utf8_lossy(&o.stderr).contains("no fits to merge yet"), "{}", String::from_utf8_lossy(&o.stderr)),
            _ => panic!("round {rounds}, merge: {}", String::from_utf8_lossy(&o.stderr)),
        }
    }
    // The base structures, at least one step that is not taken, the planes-apart selections'
    // base fits and the population pass each took a round of the shards (nothing was left to
    // the merge to fit).
    let steps = c["steps"].as_array().unwrap().iter().filter(|s| s[3].as_bool().unwrap()).count();
    assert!(rounds >= 4 + steps, "{rounds} rounds for {steps} steps taken");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(sh.path().join("compare.json")).unwrap()).unwrap();
    assert_eq!(m["chosen"], c["chosen"]);
    let bics = |v: &serde_json::Value| {
        v["candidates"].as_array().unwrap().iter().map(|x| (x["name"].as_str().unwrap().to_string(), x["bic"].as_f64().unwrap())).collect::<Vec<_>>()
    };
    assert_eq!(bics(&m), bics(&c));
}

/// A forced shard would refit the base structures every round: refused (exit 2) before any fit,
/// no output folder.
fn assert_a_forced_shard_is_refused(data: &std::path::Path, dir: &std::path::Path) {
    let forced = dir.join("forced");
    let out = Command::new(env!("CARGO_BIN_EXE_occufit"))
        .arg("compare")
        .arg(data)
        .arg("--out")
        .arg(&forced)
        .args(["--shard", "2/3", "--force", "--quiet"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force with --shard"), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!forced.exists());
}

/// The synthetic series' sample times: -0.5 s to 2.5 s at 100 Hz.
fn series_times() -> Vec<f64> {
    (0..=300).map(|i| -0.5 + i as f64 * 0.01).collect()
}

/// Trial `k` of `n`'s factor on every gain: 0.8 (the slackest) to 1.25 (the tensest).
fn gain_factor(k: usize, n: usize) -> f64 {
    0.8 + 0.45 * k as f64 / (n - 1) as f64
}

/// The combined pulse of the synthetic series, g: 0.8 g braking with 0.9 g lateral toward
/// `side` (+1 left, -1 right), both ramped up over 0.15 s from t = 0.
fn combined_ramps(t: &[f64], side: f64) -> (Vec<f64>, Vec<f64>) {
    let ramp = |x: f64| if x <= 0.0 { 0.0 } else { (x / 0.15).min(1.0) };
    (t.iter().map(|&x| -0.8 * ramp(x)).collect(), t.iter().map(|&x| side * 0.9 * ramp(x)).collect())
}

/// A combined series whose body is two planar models run apart (no coupling at all), the
/// sagittal one with a passive joint at `joints[0]`, the lateral one at `joints[1]` (`torso`: L4/L5,
/// `head`: C7/T1), written in data-format.md's layout: per trial the sagittal model on
/// `a_x` (0.8 g braking) gives the pitch channels, the lateral one on `-a_y` (0.9 g, to either
/// side) the roll channels, 0.05 deg of (seeded) noise on every angle. (With 0.2 deg on smaller
/// motions the coupled body with a lumbar joint fits it as well, and wins by its fewer
/// parameters.)
fn planes_apart_series(dir: &std::path::Path, n: usize, joints: [&str; 2]) {
    use occufit::modelfile::{blocks::PassiveJoint, Gains, ModelFile, SegmentRef};
    use occufit::signal::{Plane, Pulse};
    let t = series_times();
    let mut noise = gaussian(0x2545_f491_4f6c_dd1d);
    let mut csvs = Vec::new();
    for k in 0..n {
        let (f, side) = (gain_factor(k, n), if k % 3 == 1 { -1.0 } else { 1.0 });
        let (ax_g, ay_g) = combined_ramps(&t, side);
        let mut cols: Vec<Vec<f64>> = Vec::new();
        for (p, (plane, a_h)) in
            [(Plane::Sagittal, ax_g.iter().map(|a| a * 9.80665).collect::<Vec<_>>()), (Plane::Lateral, ay_g.iter().map(|a| -a * 9.80665).collect())]
                .into_iter()
                .enumerate()
        {
            let mut m = ModelFile::default_for(plane);
            let g = |kp_l: f64, kd_l: f64, kp_h: f64, kd_h: f64| Gains { kp_low: kp_l * f, kd_low: kd_l * f, kp_high: kp_h * f, kd_high: kd_h * f };
            m.controller.gains = vec![g(25.0, 7.0, 70.0, 14.0), g(35.0, 6.0, 90.0, 15.0)];
            m.controller.reaction_time_s = 0.10 + 0.01 * k as f64;
            m.controller.onset_s = Some(0.0);
            let neck = joints[p] == "head";
            m.passive = Some(vec![PassiveJoint {
                joint: SegmentRef::Name(joints[p].into()),
                stiffness_nm_per_rad: if neck { 5.0 } else { 150.0 },
                cubic_nm_per_rad3: 0.0,
                damping_nms_per_rad: 0.0,
            }]);
            let pulse = Pulse::new(t.clone(), a_h).unwrap();
            let tr = occufit::sim::simulate(&m, &pulse, &t, &occufit::sim::SimOptions::default()).unwrap();
            cols.extend(tr.angles_deg);
        }
        // cols: torso pitch, head pitch, torso roll, head roll.
        let mut csv = String::from("time_s,accel_x_g,accel_y_g,torso_pitch_deg,torso_roll_deg,head_pitch_deg,head_roll_deg\n");
        for i in 0..t.len() {
            csv.push_str(&format!(
                "{:.2},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3}\n",
                t[i],
                ax_g[i],
                ay_g[i],
                cols[0][i] + noise(0.05),
                cols[2][i] + noise(0.05),
                cols[1][i] + noise(0.05),
                cols[3][i] + noise(0.05)
            ));
        }
        csvs.push(csv);
    }
    write_combined_dataset(dir, "planes apart with passive joints (synthetic)", "none", "A", &csvs);
}

/// Seeded Gaussian noise, `noise(sigma)` (Box-Muller on a 64-bit LCG).
fn gaussian(mut seed: u64) -> impl FnMut(f64) -> f64 {
    move |sigma| {
        let mut u = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        sigma * (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

/// The trials' CSVs as `<prefix>01.csv`, ... (one subject each, onset at 0) and a combined
/// `dataset.json` naming them, in data-format.md's layout.
fn write_combined_dataset(dir: &std::path::Path, name: &str, restraint: &str, prefix: &str, csvs: &[String]) {
    let mut trials = Vec::new();
    for (k, csv) in csvs.iter().enumerate() {
        let id = format!("{prefix}{:02}", k + 1);
        std::fs::write(dir.join(format!("{id}.csv")), csv).unwrap();
        trials.push(
            serde_json::json!({"id": id, "file": format!("{id}.csv"), "subject": {"id": format!("S{k}")}, "awareness": "unaware", "trial": 1, "onset_s": 0.0}),
        );
    }
    let ds = serde_json::json!({"name": name, "maneuver": "combined", "speed_kmh": 50, "restraint": restraint, "seat": "none", "trials": trials});
    std::fs::write(dir.join("dataset.json"), serde_json::to_string_pretty(&ds).unwrap()).unwrap();
}

#[test]
fn a_body_apart_with_other_joints_per_plane_is_chosen_by_its_own_selection() {
    // Two planar models run apart, a lumbar joint in the sagittal one and a neck joint in the
    // lateral one. The 2.5D selection can only add a mechanism to both planes at once, and the
    // planes-apart fit with its mechanisms has them in both planes too; the planes-apart fit's
    // own selection in each plane finds the body (before, it had no selection of its own).
    let data = tempfile::tempdir().unwrap();
    planes_apart_series(data.path(), 6, ["torso", "head"]);
    let dir = tempfile::tempdir().unwrap();
    assert_a_forced_shard_is_refused(data.path(), dir.path());
    let out = Command::new(env!("CARGO_BIN_EXE_occufit")).arg("compare").arg(data.path()).arg("--out").arg(dir.path()).arg("--quiet").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("compare.json")).unwrap()).unwrap();
    let chosen = c["chosen"].as_str().unwrap().to_string();
    for x in c["candidates"].as_array().unwrap() {
        eprintln!("{:<40} BIC {:>10.1}  delta {:>9.1}  median cost {:.4}", x["name"].as_str().unwrap(), x["bic"], x["delta_bic"], x["median_cost"]);
    }
    let own = &c["planes_apart_selection"];
    eprintln!(
        "chosen {chosen}; own selection {own}; selected 2.5D minus: planes-apart with its mechanisms {}, with its own selection {}",
        c["final_delta_bic_vs_planes_apart_with_mechanisms"], c["final_delta_bic_vs_planes_apart_selected"]
    );
    let has = |p: &str, m: &str| own[p].as_str().unwrap().split('+').any(|x| x == m);
    assert!(has("sagittal", "lumbar") && !has("sagittal", "neck"), "sagittal: {}", own["sagittal"]);
    // A neck spring, or the head's reference weight toward the torso (for a linear spring the
    // two act alike on the head; on this series the selection took the weight).
    assert!((has("lateral", "neck") || has("lateral", "head-weight")) && !has("lateral", "lumbar"), "lateral: {}", own["lateral"]);
    assert_eq!(chosen, "planes-apart-selected");
    assert!(c["final_delta_bic_vs_planes_apart_selected"].as_f64().unwrap() > 10.0, "{}", c["final_delta_bic_vs_planes_apart_selected"]);
    // The planes-apart fit with the 2.5D selection's mechanisms in both planes loses to it.
    let by = |n: &str| c["candidates"].as_array().unwrap().iter().find(|x| x["name"].as_str().unwrap() == n).cloned();
    if let Some(with) = c["candidates"].as_array().unwrap().iter().find(|x| x["name"].as_str().unwrap().starts_with("planes-apart+")) {
        assert!(with["bic"].as_f64().unwrap() > by(&chosen).unwrap()["bic"].as_f64().unwrap(), "{}", with["name"]);
    }
    assert!(c["chosen_fits_dir"].is_null());
    // Its fits: both planes of every trial, one summary of both.
    let fits = dir.path().join(&chosen);
    for k in 1..=6 {
        for p in ["sagittal", "lateral"] {
            assert!(fits.join(format!("A{k:02}.{p}.json")).is_file(), "A{k:02}.{p}.json");
        }
    }
    assert_eq!(std::fs::read_to_string(fits.join("summary.csv")).unwrap().lines().count(), 1 + 12);
    // `make run`'s population steps on it (the planar ones, per plane) and the 2.5D ones' refusal.
    let run = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_occufit")).args(args).output().unwrap();
    let ds = data.path().to_str().unwrap();
    let f = fits.to_str().unwrap();
    let o = run(&["types", ds, "--fits", f]);
    assert!(o.status.success(), "types: {}", String::from_utf8_lossy(&o.stderr));
    let d = dir.path().join("defaults.json");
    let o = run(&["defaults", ds, "--fits", f, "--out", d.to_str().unwrap()]);
    assert!(o.status.success(), "defaults: {}", String::from_utf8_lossy(&o.stderr));
    let html = dir.path().join("report.html");
    let o = run(&["report", ds, "--fits", f, "--defaults", d.to_str().unwrap(), "--out", html.to_str().unwrap()]);
    assert!(o.status.success() && html.is_file(), "report: {}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["types", ds, "--compare", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("--fits of its folder `{chosen}`")), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A combined series of the coupled 2.5D surrogate itself with a shoulder belt over its left
/// shoulder (the geometry of the selection's `belt-left`, 20 kN/m, 5 mm slack), 0.8 g braking
/// with 0.9 g lateral to either side, 0.05 deg of (seeded) noise on the angles; the trials record
/// the belt force (0.005 kN of noise).
fn belted_series(dir: &std::path::Path, n: usize) {
    use occufit::modelfile::combined::{Belt25, CombinedFile, ReactionTime};
    use occufit::modelfile::{Gains, SegmentRef};
    let t = series_times();
    let mut noise = gaussian(0x9e37_79b9_7f4a_7c15);
    let mut csvs = Vec::new();
    for k in 0..n {
        let (f, side) = (gain_factor(k, n), if k % 2 == 1 { -1.0 } else { 1.0 });
        let (ax_g, ay_g) = combined_ramps(&t, side);
        let mut m = CombinedFile::default_model();
        let g = |kp_l: f64, kd_l: f64, kp_h: f64, kd_h: f64| Gains { kp_low: kp_l * f, kd_low: kd_l * f, kp_high: kp_h * f, kd_high: kd_h * f };
        m.controller.gains.sagittal = vec![g(25.0, 7.0, 70.0, 14.0), g(35.0, 6.0, 90.0, 15.0)];
        m.controller.gains.lateral = vec![g(30.0, 8.0, 80.0, 15.0), g(40.0, 6.0, 100.0, 15.0)];
        m.controller.reaction_time_s = ReactionTime::Both(0.10 + 0.01 * k as f64);
        m.controller.onset_s = Some(0.0);
        m.belt = Some(Belt25 {
            segment: SegmentRef::Name("torso".into()),
            at_m: 0.38,
            offset_m: None,
            offset_x_m: Some(0.10),
            offset_y_m: Some(0.08),
            anchor_m: vec![-0.20, 0.15, 0.55],
            stiffness_n_per_m: 20000.0,
            damping_ns_per_m: 0.0,
            slack_m: 0.005,
            retraction_m: Vec::new(),
        });
        let loads = occufit::signal::Loads::new(t.clone(), ax_g.iter().map(|a| a * 9.80665).collect(), ay_g.iter().map(|a| a * 9.80665).collect()).unwrap();
        let tr = occufit::sim::combined::simulate(&m, &loads, &t, &occufit::sim::SimOptions::default()).unwrap();
        let col = |name: &str| &tr.angles_deg[tr.columns.iter().position(|c| c == name).unwrap()];
        let belt = tr.belt_force_kn.clone().unwrap();
        let mut csv = String::from("time_s,accel_x_g,accel_y_g,torso_pitch_deg,torso_roll_deg,head_pitch_deg,head_roll_deg,belt_force_kN\n");
        for i in 0..t.len() {
            csv.push_str(&format!(
                "{:.2},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{:.4}\n",
                t[i],
                ax_g[i],
                ay_g[i],
                col("torso_pitch_deg")[i] + noise(0.05),
                col("torso_roll_deg")[i] + noise(0.05),
                col("head_pitch_deg")[i] + noise(0.05),
                col("head_roll_deg")[i] + noise(0.05),
                belt[i] + noise(0.005)
            ));
        }
        csvs.push(csv);
    }
    write_combined_dataset(dir, "coupled surrogate with a left shoulder belt (synthetic)", "three_point", "B", &csvs);
}

#[test]
fn a_belted_body_is_given_the_belt_over_its_own_shoulder_and_the_recorded_force_checks_it() {
    // The 2.5D selection offers a shoulder belt over either shoulder where the series has one
    // (before, it offered none, and a belted body's belt was left to the other mechanisms). The
    // recorded belt force is not in the criterion; each belt structure is checked against it.
    let data = tempfile::tempdir().unwrap();
    belted_series(data.path(), 6);
    let dir = tempfile::tempdir().unwrap();
    assert_a_forced_shard_is_refused(data.path(), dir.path());
    let out = Command::new(env!("CARGO_BIN_EXE_occufit")).arg("compare").arg(data.path()).arg("--out").arg(dir.path()).arg("--quiet").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("compare.json")).unwrap()).unwrap();
    let cands = c["candidates"].as_array().unwrap();
    for x in cands {
        eprintln!(
            "{:<40} BIC {:>10.1}  delta {:>9.1}  median cost {:.4}  belt {}",
            x["name"].as_str().unwrap(),
            x["bic"],
            x["delta_bic"],
            x["median_cost"],
            x["belt_force_check"]
        );
    }
    let chosen = c["chosen"].as_str().unwrap();
    eprintln!("chosen {chosen}");
    let by = |n: &str| cands.iter().find(|x| x["name"] == n).unwrap_or_else(|| panic!("no candidate {n}"));
    // Step 1 tries both shoulders; the body's own is taken, the other never joins it.
    let (left, right) = (by("coupled+belt-left"), by("coupled+belt-right"));
    assert!(left["bic"].as_f64().unwrap() < right["bic"].as_f64().unwrap() - 10.0, "left {} right {}", left["bic"], right["bic"]);
    let steps = c["steps"].as_array().unwrap();
    assert!(steps.iter().any(|s| s[0] == "coupled+belt-left" && s[3] == true), "{steps:?}");
    assert!(steps.iter().all(|s| !(s[0].as_str().unwrap().contains("belt-left") && s[0].as_str().unwrap().contains("belt-right"))));
    assert!(chosen.split('+').any(|m| m == "belt-left"), "chosen {chosen}");
    // Not through the belt-force channel: the criterion has the four angles only.
    for id in c["trials"].as_object().unwrap().keys() {
        let f: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("coupled+belt-left").join(format!("{id}.json"))).unwrap()).unwrap();
        let chans: Vec<&str> = f["fit"]["information"]["channels"].as_array().unwrap().iter().map(|x| x["name"].as_str().unwrap()).collect();
        assert!(chans.iter().all(|n| n.ends_with("_deg")), "{id}: {chans:?}");
    }
    // The belt's prediction of the recorded force (20 kN/m fitted as a free stiffness on the true
    // geometry): close for the body's own shoulder, worse for the other; none for structures
    // without a belt.
    let check = |x: &serde_json::Value| (x["belt_force_check"]["median_rmse_kN"].as_f64().unwrap(), x["belt_force_check"]["median_iso18571"].as_f64().unwrap());
    let (l_rmse, l_iso) = check(left);
    let (r_rmse, _) = check(right);
    assert!(left["belt_force_check"]["trials"] == 6, "{}", left["belt_force_check"]);
    assert!(l_iso >= 0.8 && l_rmse < r_rmse, "left {l_rmse} kN ISO {l_iso}, right {r_rmse} kN");
    assert!(by("coupled")["belt_force_check"].is_null());
}

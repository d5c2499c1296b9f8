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
}

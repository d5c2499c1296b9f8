//! Accuracy of the extension blocks (`../shared/spec/extensions.md`, "Accuracy") against the
//! independent tight-tolerance reference (`tools/ext_ref/`, SciPy DOP853 at rtol 1e-11 with
//! knots, located events and the method of steps): every fixture under `tests/fixtures/ext/`
//! within 0.01 deg and the belt force within 1 % of its peak, at the default step; and against
//! our own general path at a 0.05 ms step, for each block alone and all together.

use occufit::modelfile::ModelFile;
use occufit::signal::Pulse;
use occufit::sim::{simulate, SimOptions, Trace};
use std::path::{Path, PathBuf};

const TOL_DEG: f64 = 0.01;
const TOL_BELT: f64 = 0.01;

struct Case {
    name: String,
    model: ModelFile,
    pulse: Pulse,
    time_s: Vec<f64>,
    /// Columns of expected.csv after time_s: (name, values).
    expected: Vec<(String, Vec<f64>)>,
}

fn fixtures_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ext")
}

fn load_cases() -> Vec<Case> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(fixtures_dir()) else { return out };
    let mut dirs: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.join("expected.csv").exists()).collect();
    dirs.sort();
    for d in dirs {
        let model = ModelFile::load(&d.join("model.json")).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
        let pulse = occufit::data::read_pulse(&d.join("pulse.csv"), model.plane).unwrap();
        let text = std::fs::read_to_string(d.join("expected.csv")).unwrap();
        let mut lines = text.lines();
        let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
        let mut cols = vec![Vec::new(); header.len()];
        for l in lines.filter(|l| !l.trim().is_empty()) {
            for (c, v) in l.split(',').enumerate() {
                cols[c].push(v.trim().parse::<f64>().unwrap());
            }
        }
        let time_s = cols[0].clone();
        let expected = header.into_iter().zip(cols).skip(1).collect();
        out.push(Case { name: d.file_name().unwrap().to_string_lossy().into_owned(), model, pulse, time_s, expected });
    }
    out
}

/// (max angle error deg, max belt error as a fraction of the peak) of a trace against a case.
fn errors(case: &Case, tr: &Trace) -> (f64, f64) {
    let mut ang: f64 = 0.0;
    let mut belt: f64 = 0.0;
    for (name, exp) in &case.expected {
        let got: &[f64] = if name == "belt_force_kN" {
            tr.belt_force_kn.as_deref().unwrap_or_else(|| panic!("{}: no belt_force_kN", case.name))
        } else {
            let k = tr.columns.iter().position(|c| c == name).unwrap_or_else(|| panic!("{}: no column {name}", case.name));
            &tr.angles_deg[k]
        };
        let d = got.iter().zip(exp).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        if name == "belt_force_kN" {
            let peak = exp.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            belt = belt.max(d / peak.max(1e-12));
        } else {
            ang = ang.max(d);
        }
    }
    (ang, belt)
}

#[test]
fn every_fixture_matches_the_reference() {
    let cases = load_cases();
    assert!(cases.len() >= 10, "expected the reference fixtures under {} ({} found)", fixtures_dir().display(), cases.len());
    let mut worst = (0.0f64, 0.0f64);
    let mut failures = Vec::new();
    for c in &cases {
        let tr = simulate(&c.model, &c.pulse, &c.time_s, &SimOptions::default()).unwrap();
        let (a, b) = errors(c, &tr);
        let fine =
            simulate(&c.model, &c.pulse, &c.time_s, &SimOptions { max_step_s: 5e-5, allow_fast_path: false, max_switches: None, ..SimOptions::default() })
                .unwrap();
        let (af, bf) = errors(c, &fine);
        eprintln!("{:28} default: {a:.2e} deg, belt {:.3} %   0.05 ms: {af:.2e} deg, belt {:.4} %", c.name, 100.0 * b, 100.0 * bf);
        worst = (worst.0.max(a), worst.1.max(b));
        if a > TOL_DEG || b > TOL_BELT {
            failures.push(c.name.clone());
        }
    }
    eprintln!("worst: {:.2e} deg, belt {:.3} % of peak", worst.0, 100.0 * worst.1);
    assert!(failures.is_empty(), "outside 0.01 deg / 1 %: {failures:?}");
}

/// Every number of `a` within `rel` of `b` (objects compared key by key; `skip` keys ignored).
fn numbers_close(a: &serde_json::Value, b: &serde_json::Value, rel: f64, path: &str, skip: &[&str]) -> Result<(), String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() <= rel * x.abs().max(y.abs()) + 1e-300 {
                Ok(())
            } else {
                Err(format!("{path}: {x} vs {y}"))
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            for k in x.keys().chain(y.keys()).filter(|k| !skip.contains(&k.as_str())) {
                numbers_close(x.get(k).unwrap_or(&Value::Null), y.get(k).unwrap_or(&Value::Null), rel, &format!("{path}.{k}"), skip)?;
            }
            Ok(())
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            x.iter().zip(y).enumerate().try_for_each(|(i, (p, q))| numbers_close(p, q, rel, &format!("{path}[{i}]"), skip))
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{path}: {a} vs {b}")),
    }
}

#[test]
fn subject_scaling_matches_the_reference() {
    let mut n = 0;
    for e in std::fs::read_dir(fixtures_dir()).unwrap() {
        let d = e.unwrap().path();
        if !d.join("input.json").exists() {
            continue;
        }
        let case: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("case.json")).unwrap()).unwrap();
        let input = ModelFile::load(&d.join("input.json")).unwrap();
        let expected: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("expected.json")).unwrap()).unwrap();
        let got = occufit::modelfile::blocks::scale_to_subject(&input, case["mass_kg"].as_f64().unwrap(), case["height_m"].as_f64().unwrap());
        // `subject` records for whom; occufit leaves it out for the reference body itself.
        numbers_close(&serde_json::to_value(&got).unwrap(), &expected, 1e-12, "", &["subject"]).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
        n += 1;
    }
    assert!(n >= 3, "scaling cases: {n}");
}

/// A lag faster than the pulse's sample interval (a 5 ms activation lag, or 3 ms excitation
/// with 30 ms activation, on a noisy 100 Hz pulse) is resolved: the default step is at most the
/// shortest time constant, and the run is within 2e-4 deg of the same integrator at a 0.05 ms
/// step planar (a fifth of the planar blocks' 1e-3 deg), within 5e-4 deg in 2.5D (a twentieth of
/// its 0.01 deg), every block of the examples. With steps of twice the time constant (the bound
/// until session 18), RK4 damps the lag's transient by 0.33 per step against the exact 0.14:
/// 2.0e-3 deg planar and 5.3e-3 deg in 2.5D on the 5 ms lag (now 5.3e-5 and 1.5e-4).
#[test]
fn a_lag_faster_than_the_samples_is_resolved() {
    use occufit::modelfile::blocks::{example_model, Activation};
    use occufit::modelfile::combined::CombinedFile;
    let t: Vec<f64> = (0..=250).map(|i| -0.2 + i as f64 * 0.01).collect();
    let mut seed = 12345u64;
    let mut noise = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
    };
    let ramp = |x: f64| if x <= 0.0 { 0.0 } else { (x / 0.25).min(1.0) };
    let ax: Vec<f64> = t.iter().map(|&x| -0.6 * 9.80665 * ramp(x) + noise()).collect();
    let ay: Vec<f64> = t.iter().map(|&x| 0.85 * 9.80665 * ramp(x) + noise()).collect();
    let pulse = Pulse::new(t.clone(), ax.clone()).unwrap();
    let loads = occufit::signal::Loads::new(t.clone(), ax, ay).unwrap();
    let fine = SimOptions { max_step_s: 5e-5, ..SimOptions::default() };
    let worst = |a: &Trace, b: &Trace| a.angles_deg.iter().flatten().zip(b.angles_deg.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    for (exc, act, delay) in [(0.0, 0.005, 0.0), (0.003, 0.03, 0.02), (0.005, 0.02, 0.02)] {
        let lags = Activation { excitation_tau_s: exc, activation_tau_s: act };
        let mut m = example_model(occufit::signal::Plane::Sagittal);
        m.controller.activation = Some(lags);
        m.controller.neural_delay_s = Some(delay);
        let e = worst(&simulate(&m, &pulse, &t, &SimOptions::default()).unwrap(), &simulate(&m, &pulse, &t, &fine).unwrap());
        let mut c = CombinedFile::example_model();
        c.controller.activation = Some(lags);
        c.controller.neural_delay_s = Some(delay);
        let sim25 = |o: &SimOptions| occufit::sim::combined::simulate(&c, &loads, &t, o).unwrap();
        let e25 = worst(&sim25(&SimOptions::default()), &sim25(&fine));
        eprintln!("lags {exc} s / {act} s, delay {delay} s: planar {e:.2e} deg, 2.5D {e25:.2e} deg");
        assert!(e < 2e-4 && e25 < 5e-4, "lags {exc} / {act} s, delay {delay} s: planar {e:.2e} deg, 2.5D {e25:.2e} deg");
    }
}

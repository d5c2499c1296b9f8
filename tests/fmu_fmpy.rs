//! `occufit fmu` checked by FMPy (an independent FMI 2.0 importer, from PyPI): both kinds pass
//! its validation; the occupant FMU under a trial's pulse reproduces `occufit simulate`; the
//! controller FMU answers the torques of the controller of `model.md`.

mod common;

use common::{model_with, ramp_pulse};
use nalgebra::SVector;
use occufit::control::{ComputedTorque, Controller, Schedule};
use occufit::model::Chain;
use occufit::modelfile::Feedforward;
use occufit::modelfile::ModelFile;
use occufit::sim::{simulate, SimOptions};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

fn driver() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fmu_support/fmpy_driver.py")
}

fn py(args: &[&str]) -> String {
    let out = Command::new(common::pyenv::python()).arg(driver()).args(args).output().unwrap();
    assert!(out.status.success(), "fmpy_driver {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn make_fmu(dir: &Path, m: &ModelFile, kind: &str) -> PathBuf {
    let model = dir.join(format!("{kind}.json"));
    std::fs::write(&model, serde_json::to_string_pretty(m).unwrap()).unwrap();
    let fmu = dir.join(format!("{kind}.fmu"));
    let out = Command::new(env!("CARGO_BIN_EXE_occufit")).args(["fmu", "--kind", kind, "--model"]).arg(&model).arg("--out").arg(&fmu).output().unwrap();
    assert!(out.status.success(), "occufit fmu: {}", String::from_utf8_lossy(&out.stderr));
    fmu
}

fn fitted_like() -> ModelFile {
    // As a fit file: gains, reaction time and the trial's onset.
    let mut m = model_with([common::g(25.0, 7.0, 90.0, 14.0), common::g(35.0, 5.0, 120.0, 16.0)], 0.105, Feedforward::Perceived);
    m.controller.onset_s = Some(0.0);
    m
}

#[test]
fn occupant_fmu_validates_and_reproduces_simulate() {
    let dir = tempfile::tempdir().unwrap();
    let m = fitted_like();
    let fmu = make_fmu(dir.path(), &m, "occupant");
    let problems: Vec<String> = serde_json::from_str(&py(&["validate", fmu.to_str().unwrap()])).unwrap();
    assert!(problems.is_empty(), "{problems:?}");

    let pulse = ramp_pulse(-0.2, 1.5, 0.01, 0.0, -0.9);
    let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
    for (t, a) in pulse.time_s.iter().zip(&pulse.a_h_mps2) {
        csv.push_str(&format!("{t:?},{a:?},0.0\n"));
    }
    let pulse_csv = dir.path().join("pulse.csv");
    std::fs::write(&pulse_csv, csv).unwrap();
    let want = simulate(&m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
    let peak = want.angles_deg[0].iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(peak > 1.0);

    // simulate_fmu with the pulse as input table, communication every 5 ms (the pulse's sample
    // times are communication points). The FMU's committed trajectory is occufit's RK4 on the
    // same knots; what FMPy records right after each step was computed with the input held over
    // that step (FMPy 0.3.32 cannot pass input derivatives from simulate_fmu), which the next
    // step revises; that error shrinks as h^3 and is ~2e-4 deg at 5 ms for this 0.9 g pulse, and
    // `occufit simulate`'s closed form differs from RK4 by < 6e-4 deg: 1e-3 deg covers both.
    let text = py(&["simulate", fmu.to_str().unwrap(), pulse_csv.to_str().unwrap(), "0.005"]);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert!(header.contains(&"torso_pitch_deg") && header.contains(&"head_pitch_deg"), "{header:?}");
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let mut worst: f64 = 0.0;
    for (i, &t) in pulse.time_s.iter().enumerate() {
        let r = rows.iter().find(|r| (r[0] - t).abs() < 1e-9).unwrap_or_else(|| panic!("no FMU output at {t}"));
        for (k, c) in ["torso_pitch_deg", "head_pitch_deg"].iter().enumerate() {
            worst = worst.max((r[col(c)] - want.angles_deg[k][i]).abs());
        }
    }
    assert!(worst < 1e-3, "FMU vs occufit simulate: {worst} deg");

    // FMPy's slave API, stepping at the pulse's sample times with the input's forward derivative
    // set: every recorded output is then final, and equals occufit's RK4 to rounding.
    let ts = &pulse.time_s;
    let steps: Vec<Value> = (0..ts.len())
        .map(|i| {
            let (h, d) = if i + 1 < ts.len() { (ts[i + 1] - ts[i], (pulse.a_h_mps2[i + 1] - pulse.a_h_mps2[i]) / (ts[i + 1] - ts[i])) } else { (0.0, 0.0) };
            json!({"t": ts[i], "set": {"accel_x_mps2": pulse.a_h_mps2[i], "accel_y_mps2": 0.0}, "der": {"accel_x_mps2": d}, "h": h})
        })
        .collect();
    let spec = dir.path().join("steps.json");
    std::fs::write(&spec, json!({"start": ts[0], "steps": steps}).to_string()).unwrap();
    let out: Vec<Value> = serde_json::from_str(&py(&["slave", fmu.to_str().unwrap(), spec.to_str().unwrap()])).unwrap();
    let general = simulate(&m, &pulse, ts, &SimOptions { allow_fast_path: false, ..SimOptions::default() }).unwrap();
    for (i, o) in out.iter().enumerate() {
        // Output i is read before step i: the state at ts[i].
        for (k, c) in ["torso_pitch_deg", "head_pitch_deg"].iter().enumerate() {
            let d = (o[c].as_f64().unwrap() - general.angles_deg[k][i]).abs();
            assert!(d < 1e-9, "{c} at {}: {d}", ts[i]);
        }
    }
}

#[test]
fn controller_fmu_validates_and_answers_the_control_law() {
    let dir = tempfile::tempdir().unwrap();
    let m = mismatched_delayed();
    let fmu = make_fmu(dir.path(), &m, "controller");
    let problems: Vec<String> = serde_json::from_str(&py(&["validate", fmu.to_str().unwrap()])).unwrap();
    assert!(problems.is_empty(), "{problems:?}");

    // Some body states along a braking pulse, the same time twice (a sub-step) now and then.
    let pulse = ramp_pulse(-0.1, 0.6, 0.01, 0.0, -0.8);
    let mut steps = Vec::new();
    let mut states = Vec::new();
    for (i, (&t, &a)) in pulse.time_s.iter().zip(&pulse.a_h_mps2).enumerate() {
        let x = i as f64;
        let phi = [-0.26 + 0.002 * x, -0.17 + 0.004 * (0.3 * x).sin()];
        let w = [0.03 * (0.2 * x).cos(), -0.05 * (0.1 * x).sin()];
        let set = json!({"accel_x_mps2": a, "accel_y_mps2": 0.0, "torso_angle_rad": phi[0], "head_angle_rad": phi[1], "torso_rate_radps": w[0], "head_rate_radps": w[1]});
        if i % 7 == 3 {
            // A first evaluation with other angles, then the real one at the same time.
            let mut other = set.clone();
            other["torso_angle_rad"] = json!(phi[0] + 0.1);
            steps.push(json!({"t": t, "set": other, "h": 0.0, "probe": true}));
        }
        let h = pulse.time_s.get(i + 1).map(|n| n - t).unwrap_or(0.0);
        steps.push(json!({"t": t, "set": set, "h": h}));
        states.push((t, phi, w));
    }
    let spec = dir.path().join("steps.json");
    std::fs::write(&spec, json!({"start": pulse.time_s[0], "steps": steps}).to_string()).unwrap();
    let out: Vec<Value> = serde_json::from_str(&py(&["slave", fmu.to_str().unwrap(), spec.to_str().unwrap()])).unwrap();
    let out: Vec<&Value> = steps.iter().zip(&out).filter(|(s, _)| s.get("probe").is_none()).map(|(_, o)| o).collect();
    assert_eq!(out.len(), states.len());
    // The law of model.md directly: E = M^ v + b^ - Q^(a^), tau_2 = E_2, tau_1 = E_1 + E_2.
    let internal = Chain::<2>::from_internal(&m.internal(), m.gravity_mps2);
    let c = &m.controller;
    let sch = Schedule::<2>::new(&c.gains, c.onset_s.unwrap(), c.reaction_time_s, c.feedforward);
    let phi_d = SVector::<f64, 2>::from_fn(|k, _| m.segments[k].initial_angle_deg.to_radians());
    let ct = ComputedTorque { internal, schedule: sch, phi_d };
    let mut n_high = 0;
    for ((t, phi, w), o) in states.iter().zip(&out) {
        let e = ct.torque(*t, &SVector::from(*phi), &SVector::from(*w), &pulse);
        let tau = [e[0] + e[1], e[1]];
        let got = [o["torso_joint_torque_nm"].as_f64().unwrap(), o["head_joint_torque_nm"].as_f64().unwrap()];
        for k in 0..2 {
            assert!((got[k] - tau[k]).abs() <= 1e-9 * tau[k].abs().max(1.0), "t {t}: joint {k}: {} vs {}", got[k], tau[k]);
        }
        n_high += usize::from(*t >= sch.tp_s);
    }
    assert!(n_high > 10, "the test must cover the high gains");
}

fn mismatched_delayed() -> ModelFile {
    let mut m = common::mismatched(model_with([common::g(25.0, 7.0, 90.0, 14.0), common::g(35.0, 5.0, 120.0, 16.0)], 0.12, Feedforward::Delayed));
    m.controller.onset_s = Some(0.0);
    m
}

#[test]
fn fmu_without_library_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_occufit"))
        .args(["fmu", "--kind", "occupant", "--out"])
        .arg(dir.path().join("x.fmu"))
        .env("OCCUFIT_FMU_LIBRARY", dir.path().join("missing.so"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("OCCUFIT_FMU_LIBRARY") && err.contains("missing.so"), "{err}");
    assert!(!dir.path().join("x.fmu").exists());
}

/// The example model with every extension block, with a given onset (as a fit file has it).
fn every_block(plane: occufit::signal::Plane) -> ModelFile {
    let mut m = occufit::modelfile::blocks::example_model(plane);
    m.controller.onset_s = Some(0.0);
    m
}

#[test]
fn occupant_fmu_with_every_block_validates_and_reproduces_simulate() {
    use occufit::signal::Plane;
    for (plane, peak_g) in [(Plane::Sagittal, -0.9), (Plane::Lateral, 0.6)] {
        let dir = tempfile::tempdir().unwrap();
        let m = every_block(plane);
        let fmu = make_fmu(dir.path(), &m, "occupant");
        let problems: Vec<String> = serde_json::from_str(&py(&["validate", fmu.to_str().unwrap()])).unwrap();
        assert!(problems.is_empty(), "{problems:?}");
        let pulse = ramp_pulse(-0.2, 1.5, 0.01, 0.0, peak_g);
        let input = if plane == Plane::Sagittal { "accel_x_mps2" } else { "accel_y_mps2" };
        // a_h = accel_x (sagittal) or -accel_y (lateral).
        let sign = if plane == Plane::Sagittal { 1.0 } else { -1.0 };
        let ts = &pulse.time_s;
        let steps: Vec<Value> = (0..ts.len())
            .map(|i| {
                let (h, d) = if i + 1 < ts.len() { (ts[i + 1] - ts[i], (pulse.a_h_mps2[i + 1] - pulse.a_h_mps2[i]) / (ts[i + 1] - ts[i])) } else { (0.0, 0.0) };
                let mut set = json!({"accel_x_mps2": 0.0, "accel_y_mps2": 0.0});
                set[input] = json!(sign * pulse.a_h_mps2[i]);
                json!({"t": ts[i], "set": set, "der": {input: sign * d}, "h": h})
            })
            .collect();
        let spec = dir.path().join("steps.json");
        std::fs::write(&spec, json!({"start": ts[0], "steps": steps}).to_string()).unwrap();
        let out: Vec<Value> = serde_json::from_str(&py(&["slave", fmu.to_str().unwrap(), spec.to_str().unwrap()])).unwrap();
        let want = simulate(&m, &pulse, ts, &SimOptions::default()).unwrap();
        let belt = want.belt_force_kn.as_ref().unwrap();
        let peak = belt.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(peak > 0.05, "the pulse must load the belt ({peak} kN)");
        let (mut worst, mut worst_belt) = (0.0f64, 0.0f64);
        for (i, o) in out.iter().enumerate() {
            for (k, c) in want.columns.iter().enumerate() {
                worst = worst.max((o[c].as_f64().unwrap() - want.angles_deg[k][i]).abs());
            }
            worst_belt = worst_belt.max((o["belt_force_kN"].as_f64().expect("a belt_force_kN output") - belt[i]).abs());
        }
        eprintln!("occupant FMU {plane:?}, every block: {worst:.2e} deg, belt {worst_belt:.2e} kN (peak {peak:.3})");
        // The FMU runs occufit's own extension integrator on the same samples: equal to rounding.
        assert!(worst < 1e-9 && worst_belt < 1e-9, "{plane:?}: {worst} deg, {worst_belt} kN");

        // simulate_fmu with the pulse as its input table at 5 ms: FMPy records each output right
        // after the step, computed with the input extrapolated from the previous communication
        // point (exact on the pulse's linear pieces; the next step revises it). The FMU then
        // steps at 5 ms, as `occufit simulate` with a 5 ms step; against `occufit simulate` at its
        // default 10 ms the difference is that simulator's own discretisation error (4e-4 deg
        // sagittal, 1.7e-3 deg lateral against a 0.1 ms reference, within its 0.01 deg contract).
        let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
        for (t, a) in ts.iter().zip(&pulse.a_h_mps2) {
            let (x, y) = if plane == Plane::Sagittal { (*a, 0.0) } else { (0.0, -*a) };
            csv.push_str(&format!("{t:?},{x:?},{y:?}\n"));
        }
        let pulse_csv = dir.path().join("pulse.csv");
        std::fs::write(&pulse_csv, csv).unwrap();
        let fine = simulate(&m, &pulse, ts, &SimOptions { max_step_s: 0.005, ..SimOptions::default() }).unwrap();
        let [w2, wb2, w5, wb5] = simulate_fmu_vs(&fmu, &pulse_csv, &want, &fine);
        eprintln!(
            "simulate_fmu {plane:?}, every block, 5 ms: {w2:.2e} deg, belt {wb2:.2e} kN from occufit simulate; {w5:.2e} deg, {wb5:.2e} kN at its 5 ms step"
        );
        assert!(w5 < 1e-4 && wb5 < 1e-3 * peak, "{plane:?}: {w5} deg, {wb5} kN at the same step");
        assert!(w2 < 3e-3 && wb2 < 0.01 * peak, "{plane:?}: {w2} deg, {wb2} kN");
    }
}

#[test]
fn controller_fmu_with_every_block_answers_as_the_server() {
    use occufit::serve::stepper::{controller_from_model, Accel, StepOptions};
    use occufit::signal::Plane;
    let dir = tempfile::tempdir().unwrap();
    let m = every_block(Plane::Sagittal);
    let fmu = make_fmu(dir.path(), &m, "controller");
    let problems: Vec<String> = serde_json::from_str(&py(&["validate", fmu.to_str().unwrap()])).unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    // A body moving along a braking pulse at 2 ms communication steps, a probe with other angles
    // at the same time now and then (re-evaluated away); the component of `occufit serve` on the
    // same committed sequence is the reference (delay, lags and reference weights included).
    let pulse = ramp_pulse(-0.1, 0.8, 0.002, 0.0, -0.8);
    let mut ctrl = controller_from_model(&m, &StepOptions::default()).unwrap();
    let (mut steps, mut want) = (Vec::new(), Vec::new());
    for (i, (&t, &a)) in pulse.time_s.iter().zip(&pulse.a_h_mps2).enumerate() {
        let x = t.max(0.0);
        let phi = [-0.26 + 0.3 * x * x, -0.17 - 0.2 * x * x + 0.01 * (20.0 * x).sin()];
        let w = [0.6 * x, -0.4 * x + 0.2 * (20.0 * x).cos() * if t > 0.0 { 1.0 } else { 0.0 }];
        let set = json!({"accel_x_mps2": a, "accel_y_mps2": 0.0, "torso_angle_rad": phi[0], "head_angle_rad": phi[1], "torso_rate_radps": w[0], "head_rate_radps": w[1]});
        if i % 5 == 2 {
            let mut other = set.clone();
            other["torso_angle_rad"] = json!(phi[0] + 0.1);
            steps.push(json!({"t": t, "set": other, "h": 0.0, "probe": true}));
        }
        let h = pulse.time_s.get(i + 1).map(|n| n - t).unwrap_or(0.0);
        steps.push(json!({"t": t, "set": set, "h": h}));
        want.push(ctrl.step(t, Accel { x_mps2: a, y_mps2: 0.0 }, &phi, &w).unwrap().joint_torques_nm);
    }
    let spec = dir.path().join("steps.json");
    std::fs::write(&spec, json!({"start": pulse.time_s[0], "steps": steps}).to_string()).unwrap();
    let out: Vec<Value> = serde_json::from_str(&py(&["slave", fmu.to_str().unwrap(), spec.to_str().unwrap()])).unwrap();
    let out: Vec<&Value> = steps.iter().zip(&out).filter(|(s, _)| s.get("probe").is_none()).map(|(_, o)| o).collect();
    assert_eq!(out.len(), want.len());
    let mut moved = 0.0f64;
    for (o, w) in out.iter().zip(&want) {
        let got = [o["torso_joint_torque_nm"].as_f64().unwrap(), o["head_joint_torque_nm"].as_f64().unwrap()];
        for k in 0..2 {
            assert!((got[k] - w[k]).abs() <= 1e-12 * w[k].abs().max(1.0), "joint {k}: {} vs {}", got[k], w[k]);
        }
        moved = moved.max((w[0] - want[0][0]).abs());
    }
    assert!(moved > 5.0, "the torques must change along the run ({moved} N m)");
}

#[test]
fn controller_fmu_with_every_controller_block_coupled_to_a_plant_reproduces_simulate() {
    use occufit::signal::Plane;
    // The plant is the Python body of tests/serve_support/protocol_client.py (the chain with the
    // passive joints; contacts and belt removed from the model, that body has none), driven by
    // the controller FMU (delay, two lags, reference weights) under FMPy, RK4 at 0.5 ms, one
    // FMU evaluation per stage: as the TCP coupling, within 1e-3 deg of `occufit simulate`.
    for (plane, peak_g) in [(Plane::Sagittal, -0.9), (Plane::Lateral, 0.6)] {
        let dir = tempfile::tempdir().unwrap();
        let mut m = every_block(plane);
        m.contacts = None;
        m.belt = None;
        let fmu = make_fmu(dir.path(), &m, "controller");
        let pulse = ramp_pulse(-0.2, 1.0, 0.01, 0.0, peak_g);
        let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
        for (t, a) in pulse.time_s.iter().zip(&pulse.a_h_mps2) {
            let (x, y) = if plane == Plane::Sagittal { (*a, 0.0) } else { (0.0, -*a) };
            csv.push_str(&format!("{t:?},{x:?},{y:?}\n"));
        }
        let pulse_csv = dir.path().join("pulse.csv");
        std::fs::write(&pulse_csv, csv).unwrap();
        let model = dir.path().join("controller.json");
        let out: std::collections::HashMap<String, Vec<f64>> =
            serde_json::from_str(&py(&["couple", fmu.to_str().unwrap(), model.to_str().unwrap(), pulse_csv.to_str().unwrap(), "0.0005"])).unwrap();
        let want = simulate(&m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
        let mut worst = 0.0f64;
        for (i, t) in pulse.time_s.iter().enumerate() {
            let got = out.get(&format!("{t:?}")).unwrap_or_else(|| panic!("no coupled state at {t}"));
            for (g, col) in got.iter().zip(&want.angles_deg) {
                worst = worst.max((g - col[i]).abs());
            }
        }
        let moved = want.angles_deg[1].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        eprintln!("controller FMU coupled under FMPy, {plane:?}: {worst:.2e} deg from occufit simulate (head moves {moved:.1} deg)");
        assert!(worst < 1e-3 && moved > 1.0, "{plane:?}: {worst} deg");
    }
}

#[test]
fn controller_fmu_coupled_across_tp_with_left_limit_reproduces_simulate_of_the_base_model() {
    // The base model (the law jumps at tp), RK4 at 1 ms under FMPy with a step boundary on tp:
    // with the input left_limit = 1 on the stage at each step's end the step ending at tp takes
    // the low gains at its end, as `occufit simulate`; without it, the high gains.
    let dir = tempfile::tempdir().unwrap();
    let mut m = ModelFile::default_for(occufit::signal::Plane::Sagittal);
    m.controller.onset_s = Some(0.0);
    let fmu = make_fmu(dir.path(), &m, "controller");
    // Sample times as a recording has them (0.1, not -0.2 + 30 * 0.01): one is tp itself.
    let p = ramp_pulse(-0.2, 1.0, 0.01, 0.0, -0.9);
    let pulse = occufit::signal::Pulse::new(p.time_s.iter().map(|t| (t * 100.0).round() / 100.0).collect(), p.a_h_mps2.clone()).unwrap();
    let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
    for (t, a) in pulse.time_s.iter().zip(&pulse.a_h_mps2) {
        csv.push_str(&format!("{t:?},{a:?},0.0\n"));
    }
    let pulse_csv = dir.path().join("pulse.csv");
    std::fs::write(&pulse_csv, csv).unwrap();
    let model = dir.path().join("controller.json");
    let want = simulate(&m, &pulse, &pulse.time_s, &SimOptions::default()).unwrap();
    let worst = |extra: &[&str]| {
        let mut args = vec!["couple", fmu.to_str().unwrap(), model.to_str().unwrap(), pulse_csv.to_str().unwrap(), "0.001"];
        args.extend_from_slice(extra);
        let out: std::collections::HashMap<String, Vec<f64>> = serde_json::from_str(&py(&args)).unwrap();
        let mut worst = 0.0f64;
        for (i, t) in pulse.time_s.iter().enumerate() {
            let got = out.get(&format!("{t:?}")).unwrap_or_else(|| panic!("no coupled state at {t}"));
            for (g, col) in got.iter().zip(&want.angles_deg) {
                worst = worst.max((g - col[i]).abs());
            }
        }
        worst
    };
    let (left, right) = (worst(&[]), worst(&["no-left-limit"]));
    eprintln!("controller FMU, base model, RK4 at 1 ms: {left:.2e} deg from occufit simulate with left_limit, {right:.2e} without");
    assert!(left < 1e-5, "{left} deg");
    assert!(right > 5e-3, "without left_limit the step ending at tp is wrong: {right} deg");
}

/// FMPy's `simulate_fmu` of the occupant FMU `fmu` with `pulse_csv` as its input table at 5 ms
/// against two runs of `occufit simulate` with a belt (at the pulse's sample times): the largest
/// differences `[deg from want, kN from want, deg from fine, kN from fine]`.
fn simulate_fmu_vs(fmu: &Path, pulse_csv: &Path, want: &occufit::sim::Trace, fine: &occufit::sim::Trace) -> [f64; 4] {
    let text = py(&["simulate", fmu.to_str().unwrap(), pulse_csv.to_str().unwrap(), "0.005"]);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no column {n} in {header:?}"));
    let (belt, fine_belt) = (want.belt_force_kn.as_ref().unwrap(), fine.belt_force_kn.as_ref().unwrap());
    let mut d = [0.0f64; 4];
    for (i, &t) in want.time_s.iter().enumerate() {
        let r = rows.iter().find(|r| (r[0] - t).abs() < 1e-9).unwrap_or_else(|| panic!("no FMU output at {t}"));
        for (k, c) in want.columns.iter().enumerate() {
            d[0] = d[0].max((r[col(c)] - want.angles_deg[k][i]).abs());
            d[2] = d[2].max((r[col(c)] - fine.angles_deg[k][i]).abs());
        }
        d[1] = d[1].max((r[col("belt_force_kN")] - belt[i]).abs());
        d[3] = d[3].max((r[col("belt_force_kN")] - fine_belt[i]).abs());
    }
    d
}

/// The FMU of `kind` for the 2.5D fixture with every block (`tests/fixtures/combined/all_coupled`)
/// with its onset given, as a fit file has it (FMPy's communication points are samples of their
/// own to an online detector, interpolated between the pulse's, which would see the onset up to
/// a communication step earlier than `occufit simulate` on the pulse's samples); the model and
/// the pulse.
fn combined_fmu(dir: &Path, kind: &str) -> (PathBuf, occufit::modelfile::AnyModel, occufit::signal::Loads) {
    let case = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/combined/all_coupled");
    let l = occufit::cli::simulate::read_loads(&case.join("pulse.csv")).unwrap();
    let mut json: Value = serde_json::from_str(&std::fs::read_to_string(case.join("model.json")).unwrap()).unwrap();
    json["controller"]["onset_s"] = json!(l.detect_onset().unwrap());
    let model = dir.join(format!("combined_{kind}.json"));
    std::fs::write(&model, json.to_string()).unwrap();
    let m = occufit::modelfile::AnyModel::load(&model).unwrap();
    let fmu = dir.join(format!("combined_{kind}.fmu"));
    let out = Command::new(env!("CARGO_BIN_EXE_occufit")).args(["fmu", "--kind", kind, "--model"]).arg(&model).arg("--out").arg(&fmu).output().unwrap();
    assert!(out.status.success(), "occufit fmu: {}", String::from_utf8_lossy(&out.stderr));
    (fmu, m, l)
}

#[test]
fn combined_occupant_fmu_validates_and_reproduces_simulate() {
    use occufit::modelfile::AnyModel;
    // The 2.5D fixture with every block (passive joints, tilted backrest and bolsters, belt with
    // a 3D anchor, delay, two lags, reference weights) under its braking-while-steering pulse.
    let dir = tempfile::tempdir().unwrap();
    let (fmu, m, l) = combined_fmu(dir.path(), "occupant");
    let AnyModel::Combined(m) = m else { panic!("not a combined model") };
    let problems: Vec<String> = serde_json::from_str(&py(&["validate", fmu.to_str().unwrap()])).unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    let ts = &l.x.time_s;
    let (ax, ay) = (&l.x.a_h_mps2, &l.y.a_h_mps2);
    // FMPy's slave API at the pulse's sample times with both inputs' forward derivatives: the
    // FMU continues occufit's own 2.5D integrator over the same samples, equal to rounding.
    let steps: Vec<Value> = (0..ts.len())
        .map(|i| {
            let (h, dx, dy) = if i + 1 < ts.len() {
                let h = ts[i + 1] - ts[i];
                (h, (ax[i + 1] - ax[i]) / h, (ay[i + 1] - ay[i]) / h)
            } else {
                (0.0, 0.0, 0.0)
            };
            json!({"t": ts[i], "set": {"accel_x_mps2": ax[i], "accel_y_mps2": ay[i]}, "der": {"accel_x_mps2": dx, "accel_y_mps2": dy}, "h": h})
        })
        .collect();
    let spec = dir.path().join("steps.json");
    std::fs::write(&spec, json!({"start": ts[0], "steps": steps}).to_string()).unwrap();
    let got: Vec<Value> = serde_json::from_str(&py(&["slave", fmu.to_str().unwrap(), spec.to_str().unwrap()])).unwrap();
    let want = occufit::sim::combined::simulate(&m, &l, ts, &SimOptions::default()).unwrap();
    assert_eq!(want.columns, ["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"]);
    let belt = want.belt_force_kn.as_ref().unwrap();
    let peak = belt.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let roll = want.angles_deg[1].iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(peak > 0.05 && roll > 1.0, "the pulse must load the belt ({peak} kN) and roll the torso ({roll} deg)");
    let (mut worst, mut worst_belt) = (0.0f64, 0.0f64);
    for (i, o) in got.iter().enumerate() {
        for (k, c) in want.columns.iter().enumerate() {
            worst = worst.max((o[c].as_f64().unwrap_or_else(|| panic!("no output {c}")) - want.angles_deg[k][i]).abs());
        }
        worst_belt = worst_belt.max((o["belt_force_kN"].as_f64().expect("a belt_force_kN output") - belt[i]).abs());
    }
    eprintln!("combined occupant FMU, every block, slave API at the samples: {worst:.2e} deg, belt {worst_belt:.2e} kN (peak {peak:.3})");
    assert!(worst < 1e-9 && worst_belt < 1e-9, "{worst} deg, {worst_belt} kN");

    // simulate_fmu with the pulse as its input table at 5 ms (inputs extrapolated from the
    // previous communication point: exact at the samples, which end linear pieces): `occufit
    // simulate` at a 5 ms step to rounding of its steps' order, and at its default 10 ms within
    // that step's own discretisation error, as the planar test above.
    let mut csv = String::from("time_s,accel_x_mps2,accel_y_mps2\n");
    for i in 0..ts.len() {
        csv.push_str(&format!("{:?},{:?},{:?}\n", ts[i], ax[i], ay[i]));
    }
    let pulse_csv = dir.path().join("pulse.csv");
    std::fs::write(&pulse_csv, csv).unwrap();
    let fine = occufit::sim::combined::simulate(&m, &l, ts, &SimOptions { max_step_s: 0.005, ..SimOptions::default() }).unwrap();
    let [w2, wb2, w5, wb5] = simulate_fmu_vs(&fmu, &pulse_csv, &want, &fine);
    eprintln!("combined simulate_fmu, every block, 5 ms: {w2:.2e} deg, belt {wb2:.2e} kN from occufit simulate; {w5:.2e} deg, {wb5:.2e} kN at its 5 ms step");
    assert!(w5 < 1e-4 && wb5 < 1e-3 * peak, "{w5} deg, {wb5} kN at the same step");
    assert!(w2 < 3e-3 && wb2 < 0.01 * peak, "{w2} deg, {wb2} kN");
}

#[test]
fn combined_controller_fmu_validates_and_answers_as_the_server() {
    use occufit::modelfile::AnyModel;
    use occufit::serve::stepper::{controller_from_any, Accel, StepOptions};
    // The 2.5D fixture with every block (the controller's: delay, two lags, reference weights).
    let dir = tempfile::tempdir().unwrap();
    let (fmu, m, l) = combined_fmu(dir.path(), "controller");
    let AnyModel::Combined(cm) = &m else { panic!("not a combined model") };
    let names: Vec<&str> = cm.names();
    let problems: Vec<String> = serde_json::from_str(&py(&["validate", fmu.to_str().unwrap()])).unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    // A body moving along the pulse (the first second, 10 ms steps), a probe with other
    // coordinates at the same time now and then; the component of `occufit serve` on the same
    // committed sequence is the reference.
    let mut ctrl = controller_from_any(&m, &StepOptions::default()).unwrap();
    let (mut steps, mut want) = (Vec::new(), Vec::new());
    let n_t = l.x.time_s.iter().filter(|&&t| t <= 1.0).count();
    for i in 0..n_t {
        let t = l.x.time_s[i];
        let x = t.max(0.0);
        let q = [-0.26 + 0.3 * x * x, -0.17 - 0.2 * x * x, 0.1 * x * x, -0.05 * x + 0.01 * (20.0 * x).sin()];
        let w = [0.6 * x, -0.4 * x, 0.2 * x, -0.05 + 0.2 * (20.0 * x).cos()];
        let mut set = json!({"accel_x_mps2": l.x.a_h_mps2[i], "accel_y_mps2": l.y.a_h_mps2[i]});
        for (k, s) in names.iter().enumerate() {
            set[format!("{s}_theta_rad")] = json!(q[k]);
            set[format!("{s}_psi_rad")] = json!(q[2 + k]);
            set[format!("{s}_theta_rate_radps")] = json!(w[k]);
            set[format!("{s}_psi_rate_radps")] = json!(w[2 + k]);
        }
        if i % 5 == 2 {
            let mut other = set.clone();
            other["torso_psi_rad"] = json!(q[2] + 0.1);
            steps.push(json!({"t": t, "set": other, "h": 0.0, "probe": true}));
        }
        let h = if i + 1 < n_t { l.x.time_s[i + 1] - t } else { 0.0 };
        steps.push(json!({"t": t, "set": set, "h": h}));
        want.push(ctrl.step(t, Accel { x_mps2: l.x.a_h_mps2[i], y_mps2: l.y.a_h_mps2[i] }, &q, &w).unwrap().joint_torques_nm);
    }
    let spec = dir.path().join("steps.json");
    std::fs::write(&spec, json!({"start": l.x.time_s[0], "steps": steps}).to_string()).unwrap();
    let out: Vec<Value> = serde_json::from_str(&py(&["slave", fmu.to_str().unwrap(), spec.to_str().unwrap()])).unwrap();
    let out: Vec<&Value> = steps.iter().zip(&out).filter(|(s, _)| s.get("probe").is_none()).map(|(_, o)| o).collect();
    assert_eq!(out.len(), want.len());
    let cols: Vec<String> =
        names.iter().map(|s| format!("{s}_pitch_joint_torque_nm")).chain(names.iter().map(|s| format!("{s}_roll_joint_torque_nm"))).collect();
    let mut moved = 0.0f64;
    for (o, w) in out.iter().zip(&want) {
        for (k, c) in cols.iter().enumerate() {
            let g = o[c].as_f64().unwrap_or_else(|| panic!("no output {c}"));
            assert!((g - w[k]).abs() <= 1e-12 * w[k].abs().max(1.0), "{c}: {g} vs {}", w[k]);
        }
        moved = moved.max((w[2] - want[0][2]).abs());
    }
    assert!(moved > 1.0, "the roll torques must change along the run ({moved} N m)");
}

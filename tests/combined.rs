//! The 2.5D occupant (`../shared/spec/combined.md`): `occufit simulate` against the independent
//! scipy reference's cases (`tests/fixtures/combined/`, made by `tools/combined_ref/`: both
//! internal models, every block, N = 2 and 3) within the contract (0.01 deg, belt force 1 % of
//! its peak); the planar models reproduced to round-off when one acceleration is zero; energy
//! conserved without control, field and damping; bad combined blocks exit 2 naming the field;
//! the fixtures are what the reference computes.

mod common;

use nalgebra::SVector;
use occufit::model::combined::{Body25, Trig25};
use occufit::modelfile::combined::CombinedFile;
use occufit::modelfile::{AnyModel, ModelFile};
use occufit::signal::{Loads, Plane, Pulse, G0_MPS2};
use occufit::sim::SimOptions;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/combined")
}

fn read_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines.filter(|l| !l.is_empty()).map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
    (head, rows)
}

#[test]
fn simulate_matches_the_independent_reference_in_every_case() {
    let mut cases: Vec<PathBuf> = std::fs::read_dir(fixtures()).unwrap().map(|e| e.unwrap().path()).filter(|p| p.join("model.json").exists()).collect();
    cases.sort();
    assert!(cases.len() >= 25, "only {} cases", cases.len());
    let mut worst = (0.0f64, String::new());
    let mut worst_belt = 0.0f64;
    let mut n3 = 0;
    for case in &cases {
        let out = Command::new(env!("CARGO_BIN_EXE_occufit"))
            .args(["simulate", "--model"])
            .arg(case.join("model.json"))
            .arg("--pulse")
            .arg(case.join("pulse.csv"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}: {}", case.display(), String::from_utf8_lossy(&out.stderr));
        let (gh, got) = read_csv(&String::from_utf8_lossy(&out.stdout));
        let (eh, exp) = read_csv(&std::fs::read_to_string(case.join("expected.csv")).unwrap());
        assert_eq!(gh, eh, "{}: columns", case.display());
        assert_eq!(got.len(), exp.len());
        if gh.len() >= 7 {
            n3 += 1;
        }
        let belt = eh.iter().position(|c| c == "belt_force_kN");
        let peak = belt.map_or(0.0, |b| exp.iter().fold(0.0f64, |a, r| a.max(r[b].abs())));
        for (g, e) in got.iter().zip(&exp) {
            for c in 1..eh.len() {
                let d = (g[c] - e[c]).abs();
                if Some(c) == belt {
                    worst_belt = worst_belt.max(d / peak);
                    assert!(d <= 0.01 * peak, "{}: belt {} vs {} kN at t = {}", case.display(), g[c], e[c], e[0]);
                } else {
                    if d > worst.0 {
                        worst = (d, format!("{} {}", case.display(), eh[c]));
                    }
                    assert!(d <= 0.01, "{}: {} {} vs {} deg at t = {}", case.display(), eh[c], g[c], e[c], e[0]);
                }
            }
        }
    }
    assert!(n3 >= 3, "three-segment cases: {n3}");
    eprintln!("worst angle difference {:.2e} deg ({}), worst belt {:.3} % of peak", worst.0, worst.1, worst_belt * 100.0);
}

fn combined(path: &Path) -> CombinedFile {
    match AnyModel::load(path).unwrap() {
        AnyModel::Combined(m) => m,
        AnyModel::Planar(_) => panic!("{} is planar", path.display()),
    }
}

/// A braking-and-steering pulse, 100 Hz over 2.5 s; `kx`, `ky` scale the two components.
fn loads(kx: f64, ky: f64) -> Loads {
    let t: Vec<f64> = (0..=250).map(|i| i as f64 * 0.01).collect();
    let ramp = |x: f64| if x < 0.1 { 0.0 } else { ((x - 0.1) / 0.25).min(1.0) * if x > 1.9 { (1.0 - (x - 1.9) / 0.3).max(0.0) } else { 1.0 } };
    let ax = t.iter().map(|&x| -0.6 * G0_MPS2 * kx * ramp(x)).collect();
    let ay = t.iter().map(|&x| 0.85 * G0_MPS2 * ky * ramp(x)).collect();
    Loads::new(t, ax, ay).unwrap()
}

/// The planar view of a combined model in `plane` (pitch or roll only).
fn planar_view(m: &CombinedFile, plane: Plane) -> ModelFile {
    let mut p = ModelFile::default_for(plane);
    let k = if plane == Plane::Sagittal { 0 } else { 1 };
    for (ps, cs) in p.segments.iter_mut().zip(&m.segments) {
        ps.inertia_kgm2 = cs.inertias()[k];
        ps.initial_angle_deg = cs.initial_deg()[k];
    }
    p.controller.gains = if k == 0 { m.controller.gains.sagittal.clone() } else { m.controller.gains.lateral.clone() };
    p.controller.reaction_time_s = m.controller.reaction_time_s.per_plane()[k];
    p.controller.neural_delay_s = m.controller.neural_delay_s;
    p.controller.activation = m.controller.activation;
    p.controller.reference_weights = m.controller.reference_weights.clone();
    p
}

#[test]
fn the_planar_models_are_reproduced_to_round_off_when_one_acceleration_is_zero() {
    for internal in ["coupled", "planar"] {
        for extras in [false, true] {
            let mut m = CombinedFile::default_model();
            m.controller.internal_model = serde_json::from_value(serde_json::json!(internal)).unwrap();
            m.controller.gains.lateral[1].kp_high = 140.0;
            if extras {
                m.controller.neural_delay_s = Some(0.02);
                m.controller.activation = Some(occufit::modelfile::Activation { excitation_tau_s: 0.01, activation_tau_s: 0.03 });
                m.controller.reference_weights = Some(vec![0.0, 0.3]);
            }
            // Braking alone from a roll-free posture: the pitch is the sagittal model's, roll 0.
            let l = loads(1.0, 0.0);
            let c = occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &SimOptions::default()).unwrap();
            // The combined model with the `planar` controller is integrated throughout; so is the
            // planar model then (its closed form after perception differs by RK4's ~1e-6 deg).
            let popts = SimOptions { allow_fast_path: internal == "coupled", ..SimOptions::default() };
            let sag = planar_view(&m, Plane::Sagittal);
            let pulse = Pulse::new(l.x.time_s.clone(), l.x.a_h_mps2.clone()).unwrap();
            let p = occufit::sim::simulate(&sag, &pulse, &pulse.time_s, &popts).unwrap();
            for k in 0..2 {
                let d = common::max_abs_diff(&[c.angles_deg[2 * k].clone()], &[p.angles_deg[k].clone()]);
                assert!(d < 1e-9, "{internal} extras {extras}: pitch of segment {k} differs by {d} deg");
                assert!(c.angles_deg[2 * k + 1].iter().all(|v| v.abs() < 1e-12), "roll moved under braking alone");
            }
            // Steering alone from a pitch-free posture: the roll is the lateral model's.
            let mut ml = m.clone();
            ml.segments.iter_mut().for_each(|s| s.initial_angle_deg.as_mut().unwrap().pitch = Some(0.0));
            let l = loads(0.0, 1.0);
            let c = occufit::sim::combined::simulate(&ml, &l, &l.x.time_s, &SimOptions::default()).unwrap();
            let lat = planar_view(&ml, Plane::Lateral);
            let pulse = Pulse::new(l.y.time_s.clone(), l.y.a_h_mps2.iter().map(|a| -a).collect()).unwrap();
            let p = occufit::sim::simulate(&lat, &pulse, &pulse.time_s, &popts).unwrap();
            for k in 0..2 {
                let d = common::max_abs_diff(&[c.angles_deg[2 * k + 1].clone()], &[p.angles_deg[k].clone()]);
                assert!(d < 1e-9, "{internal} extras {extras}: roll of segment {k} differs by {d} deg");
                assert!(c.angles_deg[2 * k].iter().all(|v| v.abs() < 1e-12), "pitch moved under steering alone");
            }
            // And the motion is not nothing (a test that cannot fail would be).
            assert!(c.angles_deg[1].iter().fold(0.0f64, |a, v| a.max(v.abs())) > 1.0);
        }
    }
}

/// The perfect computed-torque shortcut (`q'' = v + M^-1 Q_a(a - a^)`, one mass matrix and no
/// bias per evaluation), the rest skip before the onset and the closed form after `tp` give the
/// motion of the full law integrated throughout (`allow_fast_path: false`) to RK4's error at
/// 10 ms steps (~1e-6 deg): with and without reference weights (which leave the closed form
/// but not the shortcut), on a pulse that is exactly zero before the onset and on one with
/// sensor noise there (no rest skip).
#[test]
fn the_perfect_model_shortcuts_match_the_full_law() {
    let slow = SimOptions { allow_fast_path: false, ..SimOptions::default() };
    let clean = loads(1.0, 1.0);
    let mut noisy_x = clean.x.a_h_mps2.clone();
    let mut noisy_y = clean.y.a_h_mps2.clone();
    for (i, (x, y)) in noisy_x.iter_mut().zip(noisy_y.iter_mut()).enumerate().take(10) {
        *x += 0.05 * ((i as f64) * 1.7).sin();
        *y -= 0.05 * ((i as f64) * 2.3).cos();
    }
    let noisy = Loads::new(clean.x.time_s.clone(), noisy_x, noisy_y).unwrap();
    for weights in [None, Some(vec![0.0, 0.4])] {
        let mut m = CombinedFile::default_model();
        m.controller.onset_s = Some(0.1);
        m.controller.reference_weights = weights.clone();
        for l in [&clean, &noisy] {
            let t = &l.x.time_s;
            let fast = occufit::sim::combined::simulate(&m, l, t, &SimOptions::default()).unwrap();
            let full = occufit::sim::combined::simulate(&m, l, t, &slow).unwrap();
            let d = common::max_abs_diff(&fast.angles_deg, &full.angles_deg);
            assert!(d < 1e-5, "weights {weights:?}: the shortcuts differ from the full law by {d} deg");
            let moved = full.angles_deg.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(moved > 1.0, "the motion is {moved} deg: nothing to compare");
        }
    }
}

#[test]
fn energy_is_conserved_without_control_field_and_damping() {
    let mut m = CombinedFile::example_model();
    m.contacts = None;
    m.belt = None;
    for p in m.passive.iter_mut().flatten() {
        p.damping_nms_per_rad = 0.0;
    }
    m.segments.push(m.segments[1].clone());
    m.segments[2].name = "hat".into();
    m.segments[2].initial_angle_deg = Some(occufit::modelfile::combined::PitchRoll { pitch: Some(20.0), roll: Some(-10.0) });
    m.controller.gains.sagittal.push(m.controller.gains.sagittal[1]);
    m.controller.gains.lateral.push(m.controller.gains.lateral[1]);
    m.controller.reference_weights = None;
    let body = Body25::<6>::new(&m);
    // A passive body (no torques) from a moving state, integrated by RK4 at 0.1 ms.
    let mut q = body.q0;
    let mut w = SVector::<f64, 6>::from_column_slice(&[0.8, -1.5, 2.0, 1.2, -0.7, 2.5]);
    let e0 = body.energy(&q, &w);
    let zero = SVector::<f64, 6>::zeros();
    let f = |q: &SVector<f64, 6>, w: &SVector<f64, 6>| body.acceleration(0.0, &Trig25::of(q), q, w, 0.0, 0.0, &zero, 0);
    let h = 1e-4;
    let mut drift = 0.0f64;
    for _ in 0..5000 {
        let (k1q, k1w) = (w, f(&q, &w));
        let (k2q, k2w) = (w + k1w * (h / 2.0), f(&(q + k1q * (h / 2.0)), &(w + k1w * (h / 2.0))));
        let (k3q, k3w) = (w + k2w * (h / 2.0), f(&(q + k2q * (h / 2.0)), &(w + k2w * (h / 2.0))));
        let (k4q, k4w) = (w + k3w * h, f(&(q + k3q * h), &(w + k3w * h)));
        q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
        w += (k1w + k2w * 2.0 + k3w * 2.0 + k4w) * (h / 6.0);
        drift = drift.max((body.energy(&q, &w) - e0).abs());
    }
    // The motion is large (several rad/s), the energy some tens of J; RK4 at 0.1 ms keeps it to
    // ~1e-9 J, a wrong term in M, b or the field would show at the 1e-2 J level.
    assert!(w.norm() > 0.5, "the body came to rest: no test");
    assert!(drift < 1e-6, "energy drifted by {drift} J of {e0} J");
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_occufit")).args(args).output().unwrap()
}

#[test]
fn bad_combined_blocks_exit_2_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let good: serde_json::Value = serde_json::to_value(CombinedFile::example_model()).unwrap();
    let pulse = fixtures().join("base_coupled/pulse.csv");
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit)> = vec![
        ("contacts[0].toward", Box::new(|v| v["contacts"][0]["toward"] = serde_json::json!([0.0, 0.0, 0.0]))),
        ("contacts[1].toward_deg", Box::new(|v| v["contacts"][1]["toward_deg"] = serde_json::json!(90.0))),
        ("belt.anchor_m", Box::new(|v| v["belt"]["anchor_m"] = serde_json::json!([-0.2, 0.55]))),
        ("passive[1].joint", Box::new(|v| v["passive"][1]["joint"] = serde_json::json!("torso"))),
        ("controller.gains.lateral", Box::new(|v| v["controller"]["gains"]["lateral"].as_array_mut().unwrap().pop().map(|_| ()).unwrap())),
        ("segments[0].inertia_kgm2.axial", Box::new(|v| v["segments"][0]["inertia_kgm2"]["axial"] = serde_json::json!(-1.0))),
        ("controller.reaction_time_s.lateral", Box::new(|v| v["controller"]["reaction_time_s"] = serde_json::json!({"sagittal": 0.1, "lateral": -0.2}))),
        ("contacts[2].offset_m", Box::new(|v| v["contacts"][2]["offset_m"] = serde_json::json!(0.1))),
        ("controller.internal_model", Box::new(|v| v["controller"]["internal_model"] = serde_json::json!("exact"))),
    ];
    for (field, edit) in cases {
        let mut v = good.clone();
        edit(&mut v);
        let p = dir.path().join("m.json");
        std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
        let out = run(&["simulate", "--model", p.to_str().unwrap(), "--pulse", pulse.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{field}: {err}");
        assert!(err.contains(field), "{field} not named: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // A segment of another name must give its axial inertia.
    let mut v = good.clone();
    v["segments"][1]["name"] = serde_json::json!("neck");
    v["segments"][1]["inertia_kgm2"].as_object_mut().unwrap().remove("axial");
    v["passive"][1]["joint"] = serde_json::json!("neck");
    let p = dir.path().join("m2.json");
    std::fs::write(&p, v.to_string()).unwrap();
    let out = run(&["simulate", "--model", p.to_str().unwrap(), "--pulse", pulse.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("segments[1].inertia_kgm2"));
}

#[test]
fn the_default_and_example_combined_models_round_trip_and_run() {
    for args in [["model", "--default", "--plane", "combined"], ["model", "--example", "--plane", "combined"]] {
        let out = run(&args);
        assert!(out.status.success());
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        let m = CombinedFile::from_json_str(&text, Path::new("stdout")).unwrap();
        assert_eq!(serde_json::to_string_pretty(&m).unwrap() + "\n", text, "the canonical file is written back as read");
        let l = loads(1.0, 1.0);
        let t = occufit::sim::combined::simulate(&m, &l, &l.x.time_s, &SimOptions::default()).unwrap();
        assert_eq!(t.columns, ["torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg"]);
        assert_eq!(t.belt_force_kn.is_some(), m.belt.is_some());
        let peak_roll = t.angles_deg[1].iter().fold(0.0f64, |a, v| a.max(*v));
        assert!(peak_roll > 0.5, "a load to the left leans the torso to the right: {peak_roll}");
    }
    let _ = combined(&fixtures().join("base_coupled/model.json"));
}

#[test]
fn combined_fixtures_are_reproduced_by_the_reference() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(common::pyenv::python())
        .arg(root.join("tools/combined_ref/make_cases.py"))
        .arg("--verify")
        .current_dir(&root)
        .output()
        .expect("running make_cases.py --verify");
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

/// A three-segment body with a wall on every segment and the belt on the middle one, so that
/// the fused kernels' point columns run over every segment count.
fn three_segments_every_block() -> CombinedFile {
    let mut m = CombinedFile::example_model();
    m.segments.push(m.segments[1].clone());
    m.segments[2].name = "hat".into();
    m.segments[2].initial_angle_deg = Some(occufit::modelfile::combined::PitchRoll { pitch: Some(20.0), roll: Some(-10.0) });
    m.controller.gains.sagittal.push(m.controller.gains.sagittal[1]);
    m.controller.gains.lateral.push(m.controller.gains.lateral[1]);
    m.controller.reference_weights = Some(vec![0.0, 0.4, 0.2]);
    let contacts = m.contacts.as_mut().unwrap();
    let mut c1 = contacts[0].clone();
    c1.segment = occufit::modelfile::blocks::SegmentRef::Name("head".into());
    c1.at_m = 0.1;
    c1.offset_y_m = Some(0.05);
    let mut c2 = contacts[1].clone();
    c2.segment = occufit::modelfile::blocks::SegmentRef::Name("hat".into());
    c2.at_m = 0.2;
    c2.offset_x_m = Some(-0.03);
    contacts.extend([c1, c2]);
    m.belt.as_mut().unwrap().segment = occufit::modelfile::blocks::SegmentRef::Name("head".into());
    m.belt.as_mut().unwrap().at_m = 0.12;
    m
}

/// The integrator's fused kernels (`Body25::acceleration`: `M` and `Q_field - b` in one pass,
/// the blocks through projected point columns; `Chain25::inverse_dynamics`, the coupled
/// controller's `M v + b - Q_field` without `M`) equal the module's terms one by one (`M`, `b`,
/// `Q_field`, the point Jacobians) at random states, loads, torques and contact modes. The
/// tolerance is round-off: a wrong term would differ by its own size, O(1) here.
fn fused_equals_term_by_term<const Q: usize>(m: &CombinedFile, seed: u64) {
    use occufit::model::combined::all_axes;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let body = Body25::<Q>::new(m);
    let ctl = &body.chain;
    let mut runner = TestRunner::new_with_rng(Config { cases: 400, ..Config::default() }, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed as u8; 32]));
    let n_el = body.elements();
    let strat = (
        proptest::collection::vec(-0.6f64..0.6, Q),
        proptest::collection::vec(-4.0f64..4.0, Q),
        proptest::collection::vec(-100.0f64..100.0, Q),
        0u64..(1u64 << n_el),
        -8.0f64..8.0,
        -8.0f64..8.0,
        0.0f64..0.5,
    );
    runner
        .run(&strat, |(dq, w, e, modes, ax, ay, t)| {
            let q = body.q0 + SVector::<f64, Q>::from_column_slice(&dq);
            let w = SVector::<f64, Q>::from_column_slice(&w);
            let e = SVector::<f64, Q>::from_column_slice(&e);
            let tr = Trig25::of(&q);
            let fused = body.acceleration(t, &tr, &q, &w, ax, ay, &e, modes);
            let terms = body.acceleration_term_by_term(t, &tr, &q, &w, ax, ay, &e, modes);
            let scale = 1.0 + terms.abs().max();
            prop_assert!((fused - terms).abs().max() <= 1e-11 * scale, "acceleration {fused} vs {terms}");
            let axes = all_axes(&tr, Q / 2);
            let id = ctl.inverse_dynamics(&tr, &axes, &w, &e, [-ax, -ay, -ctl.gravity_mps2]);
            let ax_n = &axes[..Q / 2];
            let want = ctl.mass_matrix(&tr, ax_n) * e + ctl.bias(&tr, ax_n, &w) - ctl.field(ax_n, ax, ay);
            prop_assert!((id - want).abs().max() <= 1e-11 * (1.0 + want.abs().max()), "inverse dynamics {id} vs {want}");
            Ok(())
        })
        .unwrap();
}

#[test]
fn the_fused_kernels_equal_the_terms_one_by_one() {
    fused_equals_term_by_term::<4>(&CombinedFile::example_model(), 7);
    fused_equals_term_by_term::<6>(&three_segments_every_block(), 11);
}

/// One model's run in both builds of the 2.5D integrator (portable; AVX2 where the CPU has it),
/// gains scaled by `scale`, reaction times `tr`: the same numbers bit for bit, belt force too.
fn both_builds_agree<const Q: usize>(m: &CombinedFile, scale: f64, tr: [f64; 2], l: &Loads) -> bool {
    use occufit::sim::combined::CombinedPrepared;
    let prep = CombinedPrepared::<Q>::new(m);
    let g = &m.controller.gains;
    let sc = |v: &[occufit::modelfile::Gains]| {
        v.iter().map(|x| occufit::modelfile::Gains { kp_high: x.kp_high * scale, kd_high: x.kd_high * scale, ..*x }).collect::<Vec<_>>()
    };
    let sch = prep.schedule(&sc(&g.sagittal), &sc(&g.lateral), 0.1, tr);
    let t = &l.x.time_s;
    let run = |portable: bool| {
        let opts = SimOptions { portable_code: portable, ..SimOptions::default() };
        let mut q = vec![SVector::<f64, Q>::zeros(); t.len()];
        let mut f = vec![0.0; t.len()];
        prep.run(&sch, l, t, &opts, &mut q, m.belt.is_some().then_some(&mut f[..]));
        (q, f)
    };
    let ((qa, fa), (qp, fp)) = (run(false), run(true));
    let bits = |v: &[SVector<f64, Q>]| v.iter().flat_map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>()).collect::<Vec<_>>();
    bits(&qa) == bits(&qp) && fa.iter().map(|x| x.to_bits()).eq(fp.iter().map(|x| x.to_bits()))
}

/// The 2.5D integrator's AVX2 build (taken where the CPU has it) gives the portable build's
/// numbers bit for bit: every reference case's model (both internal models, every block, N = 2
/// and 3) and the three-segment body with a wall on every segment, under random pulses (noisy
/// or not), gains and reaction times. Exact equality is the claim (LLVM neither reassociates nor
/// contracts floating-point operations), so no tolerance. On a CPU without AVX2 both runs take the
/// portable build and the test holds trivially; this machine and the CI's have AVX2.
#[test]
fn the_avx2_build_gives_the_portable_numbers_bit_for_bit() {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut models: Vec<CombinedFile> = std::fs::read_dir(fixtures())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("model.json").exists())
        .map(|p| combined(&p.join("model.json")))
        .collect();
    models.sort_by_key(|m| serde_json::to_string(m).unwrap());
    models.push(three_segments_every_block());
    let n = models.len();
    let mut runner =
        TestRunner::new_with_rng(Config { cases: 48, failure_persistence: None, ..Config::default() }, TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]));
    let strategy = (0..n, 0.3f64..1.5, 0.3f64..1.5, 0.0f64..0.04, 0.0f64..6.3, 0.5f64..1.5, 0.05f64..0.2, 0.05f64..0.2);
    runner
        .run(&strategy, |(i, kx, ky, noise, phase, scale, tr_s, tr_lat_s)| {
            let base = loads(kx, ky);
            // A deterministic noise of `noise` g amplitude, its phase drawn.
            let wiggle = |i: usize, k: f64| noise * G0_MPS2 * (i as f64 * k + phase).sin();
            let ax: Vec<f64> = base.x.a_h_mps2.iter().enumerate().map(|(i, v)| v + wiggle(i, 1.7)).collect();
            let ay: Vec<f64> = base.y.a_h_mps2.iter().enumerate().map(|(i, v)| v + wiggle(i, 2.3)).collect();
            let l = Loads::new(base.x.time_s.clone(), ax, ay).unwrap();
            let m = &models[i];
            let same = match m.segments.len() {
                2 => both_builds_agree::<4>(m, scale, [tr_s, tr_lat_s], &l),
                3 => both_builds_agree::<6>(m, scale, [tr_s, tr_lat_s], &l),
                k => panic!("{k} segments"),
            };
            prop_assert!(same, "model {i} ({} segments): the builds differ", m.segments.len());
            Ok(())
        })
        .unwrap();
}

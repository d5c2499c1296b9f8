//! Physics properties of the simulator: energy, equilibrium, closed-form error dynamics,
//! continuity in Tr and the gains, signs, other chain sizes.

mod common;
use common::*;
use nalgebra::{Complex, SVector};
use occufit::control::{ComputedTorque, Passive, Schedule};
use occufit::model::Chain;
use occufit::modelfile::{Feedforward, ModelFile, Segment};
use occufit::signal::{Plane, Pulse};
use occufit::sim::{run_general_states, simulate, Prepared, SimOptions};
use proptest::prelude::*;

fn fine() -> SimOptions {
    SimOptions { max_step_s: 1e-4, allow_fast_path: false, max_switches: None, ..SimOptions::default() }
}

/// Energy drift of a passive chain over `t_end` s, relative to the energy scale `sum |G_j| g + KE0`.
fn passive_energy_drift<const N: usize>(chain: &Chain<N>, phi0: SVector<f64, N>, w0: SVector<f64, N>, t_end: f64, step: f64) -> f64 {
    let n = (t_end / 0.01).round() as usize + 1;
    let times: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
    let pulse = Pulse::new(vec![0.0, t_end], vec![0.0, 0.0]).unwrap();
    let mut phi = vec![SVector::<f64, N>::zeros(); n];
    let mut w = vec![SVector::<f64, N>::zeros(); n];
    let opts = SimOptions { max_step_s: step, allow_fast_path: false, max_switches: None, ..SimOptions::default() };
    run_general_states(chain, &Passive, phi0, w0, &pulse, &times, &opts, &mut phi, Some(&mut w));
    let e0 = chain.energy(&phi0, &w0);
    let scale = chain.g.iter().map(|g| g.abs()).sum::<f64>() * chain.gravity_mps2 + 0.5 * w0.dot(&(chain.mass_matrix(&phi0) * w0)) + 1e-12;
    (0..n).map(|i| (chain.energy(&phi[i], &w[i]) - e0).abs() / scale).fold(0.0, f64::max)
}

fn default_chain(gravity: f64) -> Chain<2> {
    let m = ModelFile::default_for(Plane::Sagittal);
    Chain::<2>::from_segments(&m.segments, gravity)
}

#[test]
fn energy_conserved_without_field_and_control() {
    // No field (g = 0, a = 0), no control, spinning chain: kinetic energy is conserved.
    let c = default_chain(0.0);
    let drift = passive_energy_drift(&c, SVector::<f64, 2>::new(0.2, -0.4), SVector::<f64, 2>::new(3.0, -5.0), 2.0, 1e-3);
    assert!(drift < 1e-8, "relative kinetic energy drift {drift}");
    // And a second check that the test can fail: the energy really changes form over the run.
    let m = c.mass_matrix(&SVector::<f64, 2>::new(0.2, -0.4));
    assert!(m[(0, 1)] != 0.0);
}

#[test]
fn energy_conserved_with_gravity_and_no_control() {
    // Gravity alone is conservative: kinetic + potential energy stays constant while the
    // inverted double pendulum falls through large angles.
    let c = default_chain(9.81);
    let drift = passive_energy_drift(&c, SVector::<f64, 2>::new(0.3, -0.2), SVector::zeros(), 1.0, 1e-3);
    assert!(drift < 1e-7, "relative energy drift {drift}");
}

#[test]
fn energy_conserved_for_three_segments() {
    let c = Chain::<3>::new(&[(20.0, 0.3, 0.15, 0.3), (12.0, 0.25, 0.1, 0.1), (6.0, 0.2, 0.12, 0.04)], 9.81);
    let drift = passive_energy_drift(&c, SVector::<f64, 3>::new(0.1, -0.3, 0.5), SVector::<f64, 3>::new(1.0, 0.0, -2.0), 1.0, 5e-4);
    assert!(drift < 1e-7, "relative energy drift {drift}");
}

#[test]
fn default_model_at_rest_stays_at_rest_before_onset() {
    // A perfect internal model compensates gravity exactly: with a_h = 0 the initial posture is an
    // equilibrium, so nothing moves until onset (exactly zero on both paths).
    let p = ramp_pulse(-0.5, 1.0, 0.01, 0.2, -1.0);
    let times = p.time_s.clone();
    for opts in [SimOptions::default(), fine()] {
        let mut m = ModelFile::default_for(Plane::Sagittal);
        m.controller.onset_s = Some(0.2);
        let tr = simulate(&m, &p, &times, &opts).unwrap();
        for (i, t) in times.iter().enumerate() {
            if *t <= 0.2 {
                for k in 0..2 {
                    assert!(tr.angles_deg[k][i].abs() < 1e-12, "moved before onset at {t}: {}", tr.angles_deg[k][i]);
                }
            }
        }
        let peak = tr.angles_deg[0].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(peak > 0.5, "the pulse must move the torso ({peak} deg)");
    }
}

/// e(tau) for e'' + kd e' + kp e = 0 by complex exponentials (independent of the library's form).
fn closed_form(kp: f64, kd: f64, e0: f64, de0: f64, tau: f64) -> f64 {
    let disc = Complex::new(kd * kd - 4.0 * kp, 0.0).sqrt();
    let l1 = (Complex::new(-kd, 0.0) + disc) / 2.0;
    let l2 = (Complex::new(-kd, 0.0) - disc) / 2.0;
    let c1 = (Complex::new(de0, 0.0) - l2 * e0) / (l1 - l2);
    let c2 = (l1 * e0 - Complex::new(de0, 0.0)) / (l1 - l2);
    (c1 * (l1 * tau).exp() + c2 * (l2 * tau).exp()).re
}

#[test]
fn after_perception_motion_is_the_decoupled_error_dynamics() {
    // Perfect internal model + perceived: after tp, phi'' = v exactly. The general path (plant and
    // controller integrated separately) must follow the closed form from its own state at tp.
    let p = noisy_braking_pulse();
    for gains in [
        [g(30.0, 8.0, 80.0, 15.0), g(40.0, 6.0, 100.0, 15.0)], // underdamped
        [g(10.0, 2.0, 20.0, 30.0), g(40.0, 6.0, 4.0, 4.0)],    // overdamped / critical
    ] {
        let m = model_with(gains, 0.12, Feedforward::Perceived);
        let prep = Prepared::<2>::new(&m);
        let sch = Schedule::<2>::new(&m.controller.gains, 0.0, 0.12, Feedforward::Perceived);
        let ctrl = ComputedTorque { internal: prep.internal, schedule: sch, phi_d: prep.phi0 };
        let tp = 0.12;
        let times: Vec<f64> = std::iter::once(tp).chain((1..=150).map(|i| tp + i as f64 * 0.01)).collect();
        let mut phi = vec![SVector::<f64, 2>::zeros(); times.len()];
        let mut w = vec![SVector::<f64, 2>::zeros(); times.len()];
        run_general_states(&prep.plant, &ctrl, prep.phi0, SVector::zeros(), &p, &times, &fine(), &mut phi, Some(&mut w));
        let mut max_err: f64 = 0.0;
        let mut max_dev: f64 = 0.0;
        for (i, &t) in times.iter().enumerate() {
            for k in 0..2 {
                let e = closed_form(gains[k].kp_high, gains[k].kd_high, phi[0][k] - prep.phi0[k], w[0][k], t - tp);
                max_err = max_err.max((phi[i][k] - prep.phi0[k] - e).abs().to_degrees());
                max_dev = max_dev.max((phi[i][k] - prep.phi0[k]).abs().to_degrees());
            }
        }
        assert!(max_dev > 0.2, "the test needs motion ({max_dev} deg)");
        assert!(max_err < 1e-7, "general path deviates from the closed form by {max_err} deg");
        // The fast path agrees with the general path.
        let fast = prep.run_relative_deg(&sch, &p, &p.time_s, &SimOptions::default());
        let gen = prep.run_relative_deg(&sch, &p, &p.time_s, &fine());
        assert!(max_abs_diff(&fast, &gen) < 1e-3);
    }
}

fn sweep_jumps(values: &[f64], mut run: impl FnMut(f64) -> Vec<Vec<f64>>) -> (f64, f64) {
    let traces: Vec<_> = values.iter().map(|&v| run(v)).collect();
    let d: Vec<f64> = traces.windows(2).map(|w| max_abs_diff(&w[0], &w[1])).collect();
    let mut sorted = d.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    (sorted[sorted.len() - 1], sorted[sorted.len() / 2])
}

#[test]
fn trajectory_is_continuous_in_reaction_time() {
    // Tr swept in 0.1 ms steps across several 10 ms sample intervals and integrator steps: a
    // switch rounded to the grid would make jumps of a whole step's effect between neighbours.
    let p = noisy_braking_pulse();
    let times = p.time_s.clone();
    for ff in [Feedforward::Perceived, Feedforward::Delayed, Feedforward::None] {
        let values: Vec<f64> = (0..=250).map(|i| 0.095 + i as f64 * 1e-4).collect();
        let (max_jump, median_jump) = sweep_jumps(&values, |tr| {
            let m = model_with([g(30.0, 8.0, 80.0, 15.0), g(40.0, 6.0, 100.0, 15.0)], tr, ff);
            simulate(&m, &p, &times, &SimOptions::default()).unwrap().angles_deg
        });
        assert!(median_jump > 0.0);
        assert!(max_jump < 3.0 * median_jump + 1e-9, "{ff:?}: jump {max_jump} vs median {median_jump}");
        assert!(max_jump < 0.01, "{ff:?}: 0.1 ms of Tr moves the trace by {max_jump} deg");
    }
}

#[test]
fn trajectory_is_continuous_in_each_gain() {
    let p = noisy_braking_pulse();
    let times = p.time_s.clone();
    for which in 0..8 {
        let values: Vec<f64> = (0..=100).map(|i| 20.0 + i as f64 * 0.01).collect();
        let (max_jump, median_jump) = sweep_jumps(&values, |v| {
            let mut gs = [g(30.0, 8.0, 80.0, 15.0), g(40.0, 6.0, 100.0, 15.0)];
            let s = &mut gs[which / 4];
            *[&mut s.kp_low, &mut s.kd_low, &mut s.kp_high, &mut s.kd_high][which % 4] = v;
            let m = model_with(gs, 0.1, Feedforward::Perceived);
            simulate(&m, &p, &times, &SimOptions::default()).unwrap().angles_deg
        });
        assert!(max_jump < 3.0 * median_jump + 1e-9, "gain {which}: jump {max_jump} vs median {median_jump}");
    }
}

#[test]
fn braking_pitches_forward_and_left_lane_change_rolls_right() {
    // Braking: a_x < 0, a_h = a_x: positive (forward) pitch.
    let p = ramp_pulse(-0.5, 1.5, 0.01, 0.0, -0.8);
    let mut m = ModelFile::default_for(Plane::Sagittal);
    m.controller.onset_s = Some(0.0);
    let tr = simulate(&m, &p, &p.time_s, &SimOptions::default()).unwrap();
    let i = p.time_s.iter().position(|&t| t >= 0.3).unwrap();
    // The torso pitches forward; the head-neck, carried by the torso, lags behind it (its absolute
    // angle goes backward at first), as in the matched synthetic data.
    assert!(tr.angles_deg[0][i] > 0.5, "braking: torso {}", tr.angles_deg[0][i]);
    assert!(tr.angles_deg[1][i] < 0.0, "braking: head {}", tr.angles_deg[1][i]);
    // Lane change to the left: a_y > 0, a_h = -a_y < 0: positive roll (lean to the right).
    let a_y = 0.5 * G;
    let lat = Pulse::new(p.time_s.clone(), p.time_s.iter().map(|&t| if t <= 0.0 { 0.0 } else { -a_y * (t / 0.15).min(1.0) }).collect()).unwrap();
    let mut m = ModelFile::default_for(Plane::Lateral);
    m.controller.onset_s = Some(0.0);
    let tr = simulate(&m, &lat, &lat.time_s, &SimOptions::default()).unwrap();
    assert!(tr.angles_deg[0][i] > 0.2, "lane change: {}", tr.angles_deg[0][i]);
    assert_eq!(tr.columns, vec!["torso_roll_deg", "head_roll_deg"]);
}

fn chain_model(n: usize) -> ModelFile {
    let mut m = ModelFile::default_for(Plane::Sagittal);
    let base = m.segments.clone();
    m.segments = (0..n)
        .map(|k| {
            let b = &base[k.min(1)];
            Segment { name: format!("s{k}"), mass_kg: b.mass_kg / (n as f64 / 2.0), initial_angle_deg: -5.0 * k as f64, ..b.clone() }
        })
        .collect();
    m.controller.gains = (0..n).map(|k| m.controller.gains[k.min(1)]).collect();
    m.controller.onset_s = Some(0.0);
    m
}

#[test]
fn one_and_three_segments_run_and_are_accurate() {
    let p = noisy_braking_pulse();
    for n in [1usize, 3, 5] {
        for ff in [Feedforward::Perceived, Feedforward::None] {
            let mut m = chain_model(n);
            m.controller.feedforward = ff;
            m.validate(std::path::Path::new("test")).unwrap();
            let a = simulate(&m, &p, &p.time_s, &SimOptions::default()).unwrap();
            let r = simulate(&m, &p, &p.time_s, &SimOptions { max_step_s: 1e-5, allow_fast_path: false, max_switches: None, ..SimOptions::default() }).unwrap();
            assert_eq!(a.angles_deg.len(), n);
            let d = max_abs_diff(&a.angles_deg, &r.angles_deg);
            assert!(d < 0.01, "N={n} {ff:?}: {d}");
            assert!(a.angles_deg[0].iter().any(|v| v.abs() > 0.5));
        }
    }
}

#[test]
fn single_segment_static_deflection_matches_hand_calculation() {
    // One segment, constant a_h from t0 = 0 and Tr longer than the run: the low-gain loop
    // phi'' = -kd phi' - kp e - G a cos(phi) / (m s^2 + J) settles where kp e = -G a cos(phi) / I.
    let mut m = chain_model(1);
    m.controller.reaction_time_s = 100.0;
    m.controller.gains[0] = g(60.0, 20.0, 60.0, 20.0);
    let t: Vec<f64> = (0..=500).map(|i| i as f64 * 0.01).collect();
    let a = -0.5 * G;
    let p = Pulse::new(t.clone(), vec![a; t.len()]).unwrap();
    let tr = simulate(&m, &p, &t, &SimOptions::default()).unwrap();
    let s = &m.segments[0];
    let inertia = s.mass_kg * s.com_m * s.com_m + s.inertia_kgm2;
    let gj = s.mass_kg * s.com_m;
    // Solve kp e = -G a cos(phi0 + e) / I for e by fixed point.
    let phi0 = s.initial_angle_deg.to_radians();
    let mut e = 0.0;
    for _ in 0..50 {
        e = -gj * a * (phi0 + e).cos() / inertia / 60.0;
    }
    let last = *tr.angles_deg[0].last().unwrap();
    assert!((last - e.to_degrees()).abs() < 1e-3, "settled at {last}, expected {}", e.to_degrees());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    #[test]
    fn random_valid_models_give_finite_results(
        m1 in 5.0f64..60.0, m2 in 1.0f64..15.0, l1 in 0.2f64..0.6, l2 in 0.1f64..0.4,
        f1 in 0.05f64..0.95, f2 in 0.05f64..0.95, j1 in 0.01f64..1.0, j2 in 0.001f64..0.2,
        a1 in -30.0f64..10.0, a2 in -30.0f64..10.0,
        kp in proptest::collection::vec(1.0f64..250.0, 4), kd in proptest::collection::vec(0.5f64..40.0, 4),
        tr in 0.03f64..0.25, peak in -1.0f64..1.0, ff in 0usize..3, mis in 0.8f64..1.25,
    ) {
        let mut m = ModelFile::default_for(Plane::Sagittal);
        m.segments[0] = Segment { name: "torso".into(), mass_kg: m1, length_m: l1, com_m: f1 * l1, inertia_kgm2: j1, initial_angle_deg: a1 };
        m.segments[1] = Segment { name: "head".into(), mass_kg: m2, length_m: l2, com_m: f2 * l2, inertia_kgm2: j2, initial_angle_deg: a2 };
        m.controller.gains = vec![g(kp[0], kd[0], kp[1], kd[1]), g(kp[2], kd[2], kp[3], kd[3])];
        m.controller.reaction_time_s = tr;
        m.controller.onset_s = Some(0.0);
        m.controller.feedforward = [Feedforward::Perceived, Feedforward::Delayed, Feedforward::None][ff];
        if mis != 1.0 {
            m = mismatched(m);
            for s in m.internal_segments.as_mut().unwrap() { s.mass_kg *= mis; }
        }
        m.validate(std::path::Path::new("prop")).unwrap();
        let p = ramp_pulse(-0.2, 1.0, 0.01, 0.0, peak);
        let tr = simulate(&m, &p, &p.time_s, &SimOptions::default()).unwrap();
        for ch in &tr.angles_deg { for v in ch { prop_assert!(v.is_finite()); } }
    }

    #[test]
    fn random_passive_chains_conserve_energy(
        m1 in 5.0f64..60.0, m2 in 1.0f64..15.0, l1 in 0.2f64..0.6, l2 in 0.1f64..0.4,
        f1 in 0.0f64..1.0, f2 in 0.0f64..1.0, j1 in 0.01f64..1.0, j2 in 0.001f64..0.2,
        p1 in -0.5f64..0.5, p2 in -0.5f64..0.5, w1 in -3.0f64..3.0, w2 in -3.0f64..3.0, grav in 0.0f64..10.0,
    ) {
        let c = Chain::<2>::new(&[(m1, l1, f1 * l1, j1), (m2, l2, f2 * l2, j2)], grav);
        // The step resolves the fastest chain of the range (a head of 0.001 kg m^2 with its
        // mass far out): at 5e-4 s one such chain drifted 1.4e-5 (a CI run); RK4's energy error
        // goes as h^4, 625 times smaller at 1e-4 s (2,000 random chains: all below 1e-6).
        let drift = passive_energy_drift(&c, SVector::<f64, 2>::new(p1, p2), SVector::<f64, 2>::new(w1, w2), 0.5, 1e-4);
        prop_assert!(drift < 1e-6, "drift {}", drift);
    }
}

//! Each extension block changes the motion the way the physics says, energy is conserved where
//! it must be, and every block reduces to the base model in its limit.

mod common;
use common::*;
use nalgebra::SVector;
use occufit::control::muscles::Muscles;
use occufit::control::Schedule;
use occufit::model::body::Body;
use occufit::modelfile::blocks::{example_model, Activation, Belt, Contact, PassiveJoint, SegmentRef};
use occufit::modelfile::{Feedforward, ModelFile};
use occufit::signal::{Plane, Pulse};
use occufit::sim::ext::{run_ext, ExtOut};
use occufit::sim::{simulate, SimOptions};
use proptest::prelude::*;

fn base() -> ModelFile {
    let mut m = ModelFile::default_for(Plane::Sagittal);
    m.controller.onset_s = Some(0.0);
    m
}

fn run(m: &ModelFile, p: &Pulse) -> occufit::sim::Trace {
    simulate(m, p, &p.time_s, &SimOptions::default()).unwrap()
}

fn backrest(gap: f64) -> Contact {
    Contact {
        name: Some("backrest".into()),
        segment: SegmentRef::Name("torso".into()),
        at_m: 0.3,
        offset_m: -0.1,
        toward_deg: 180.0,
        gap_m: gap,
        stiffness_n_per_m: 20000.0,
        damping_ns_per_m: 400.0,
    }
}

#[test]
fn the_backrest_stops_the_torso_going_back() {
    // A rearward pulse (a_h > 0, e.g. accelerating) pitches the torso back (negative).
    let p = ramp_pulse(-0.2, 1.5, 0.01, 0.0, 0.6);
    let mut free = base();
    free.controller.feedforward = Feedforward::None;
    let mut seat = free.clone();
    seat.contacts = Some(vec![backrest(0.0)]);
    let a = run(&free, &p);
    let b = run(&seat, &p);
    let min = |v: &[f64]| v.iter().fold(0.0f64, |x, &y| x.min(y));
    let (fa, fb) = (min(&a.angles_deg[0]), min(&b.angles_deg[0]));
    assert!(fa < -3.0, "without a backrest the torso goes back ({fa} deg)");
    assert!(fb > 0.25 * fa, "the backrest holds it: {fb} vs {fa} deg");
    // Forward of the wall nothing changes: a braking pulse never reaches it.
    let brake = ramp_pulse(-0.2, 1.0, 0.01, 0.0, -0.5);
    let mut m = base();
    m.contacts = Some(vec![backrest(0.0)]);
    let peak = |tr: &occufit::sim::Trace| tr.angles_deg[0].iter().fold(0.0f64, |a, &b| a.max(b));
    let (pb, p0) = (peak(&run(&m, &brake)), peak(&run(&base(), &brake)));
    assert!(p0 > 1.0 && (pb - p0).abs() < 0.01 * p0, "a wall behind changes the forward peak: {pb} vs {p0} deg");
}

#[test]
fn a_run_that_gives_up_on_switches_is_an_error_not_nan() {
    // The rearward pulse drives the torso onto the backrest: at least one located switch.
    let p = ramp_pulse(-0.2, 1.5, 0.01, 0.0, 0.6);
    let mut seat = base();
    seat.controller.feedforward = Feedforward::None;
    seat.contacts = Some(vec![backrest(0.0)]);
    assert!(simulate(&seat, &p, &p.time_s, &SimOptions::default()).is_ok(), "the default limit is far above a real contact's switches");
    let e = simulate(&seat, &p, &p.time_s, &SimOptions { max_switches: Some(0), ..SimOptions::default() }).unwrap_err().to_string();
    assert!(e.contains("more than 0 contact or belt switches") && e.contains("from t = "), "{e}");
}

fn belt(slack: f64) -> Belt {
    Belt {
        segment: SegmentRef::Name("torso".into()),
        at_m: 0.38,
        offset_m: 0.1,
        anchor_m: vec![-0.2, 0.55],
        stiffness_n_per_m: 30000.0,
        damping_ns_per_m: 500.0,
        slack_m: slack,
        retraction_m: vec![],
    }
}

#[test]
fn a_slack_belt_does_nothing_until_taut() {
    let p = ramp_pulse(-0.2, 1.2, 0.01, 0.0, -0.8);
    let mut m = base();
    m.controller.feedforward = Feedforward::None;
    let free = run(&m, &p);
    m.belt = Some(belt(0.03));
    let belted = run(&m, &p);
    let force = belted.belt_force_kn.as_ref().unwrap();
    let first = force.iter().position(|&f| f > 0.0).expect("the belt becomes taut");
    assert!(first > 25, "taut too early (sample {first})");
    for i in 0..first {
        for k in 0..2 {
            assert!((belted.angles_deg[k][i] - free.angles_deg[k][i]).abs() < 2e-6, "differs before the belt is taut at {}", p.time_s[i]);
        }
    }
    let peak_free = free.angles_deg[0].iter().fold(0.0f64, |a, &b| a.max(b));
    let peak_belt = belted.angles_deg[0].iter().fold(0.0f64, |a, &b| a.max(b));
    assert!(peak_belt < peak_free - 0.5, "the taut belt holds the torso back: {peak_belt} vs {peak_free}");
    assert!(force.iter().all(|&f| f >= 0.0));
}

#[test]
fn a_lag_delays_the_return() {
    let p = ramp_pulse(-0.2, 1.5, 0.01, 0.0, -0.6);
    let m0 = base();
    let mut m1 = base();
    m1.controller.activation = Some(Activation { excitation_tau_s: 0.0, activation_tau_s: 0.05 });
    let peak_time = |tr: &occufit::sim::Trace| {
        let v = &tr.angles_deg[0];
        let i = (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap();
        p.time_s[i]
    };
    let (t0, t1) = (peak_time(&run(&m0, &p)), peak_time(&run(&m1, &p)));
    assert!(t1 > t0 + 0.02, "time to peak {t1} s with a 50 ms lag vs {t0} s without");
}

#[test]
fn weight_one_carries_the_head_with_the_torso() {
    let p = ramp_pulse(-0.2, 1.2, 0.01, 0.0, -0.8);
    // After the perception (tp = 0.1 s) and 0.5 s of the high gains' tracking: w = 0 holds the
    // head upright in space while the torso stays pitched (the neck bends by the torso's angle);
    // w = 1 holds the neck angle (the head rides with the torso).
    let neck_excursion = |w: f64| {
        let mut m = base();
        m.controller.gains[1] = g(250.0, 40.0, 250.0, 40.0);
        // A slack torso after perception: it returns slowly and stays pitched.
        m.controller.gains[0] = g(30.0, 8.0, 2.0, 3.0);
        m.controller.reference_weights = Some(vec![0.0, w]);
        let tr = run(&m, &p);
        let torso = (0..tr.time_s.len()).filter(|&i| tr.time_s[i] >= 0.6).map(|i| tr.angles_deg[0][i].abs()).fold(0.0, f64::max);
        let neck = (0..tr.time_s.len()).filter(|&i| tr.time_s[i] >= 0.6).map(|i| (tr.angles_deg[1][i] - tr.angles_deg[0][i]).abs()).fold(0.0, f64::max);
        (torso, neck)
    };
    let ((torso0, held_in_space), (torso1, with_torso)) = (neck_excursion(0.0), neck_excursion(1.0));
    assert!(torso0 > 1.0 && torso1 > 1.0, "the torso must move ({torso0}, {torso1} deg)");
    assert!(held_in_space > 0.8 * torso0, "w = 0: the neck bends by the torso's angle ({held_in_space} vs {torso0} deg)");
    assert!(with_torso < 0.1 * held_in_space, "w = 1: neck angle nearly constant ({with_torso} vs {held_in_space} deg)");
}

/// Run a body without control from rest under a short pulse, then free; energies after it.
fn free_energies(m: &ModelFile, pulse: &Pulse, from: f64) -> Vec<f64> {
    let body = Body::<2>::new(m);
    let sch = Schedule::<2>::new(&m.controller.gains, 0.0, 0.1, Feedforward::None);
    let mut ctl = Muscles::new(m, body.chain, sch);
    ctl.active = false;
    let times: Vec<f64> = (0..=150).map(|i| i as f64 * 0.01).collect();
    let mut phi = vec![SVector::<f64, 2>::zeros(); times.len()];
    let mut w = vec![SVector::<f64, 2>::zeros(); times.len()];
    run_ext(&body, &ctl, pulse, &times, &SimOptions::default(), ExtOut { phi: &mut phi, tension_n: None, rates: Some(&mut w) });
    let moved = phi.iter().map(|p| (p - body.phi0).norm()).fold(0.0, f64::max);
    assert!(moved > 0.05, "the test needs motion ({moved} rad)");
    times.iter().zip(phi.iter().zip(&w)).filter(|(t, _)| **t >= from).map(|(_, (p, v))| body.energy(p, v)).collect()
}

#[test]
fn energy_is_conserved_with_passive_springs_and_no_field() {
    // g = 0, a short push, then no field: kinetic + spring energy is constant; with damping it falls.
    let mut m = ModelFile::default_for(Plane::Sagittal);
    m.gravity_mps2 = 0.0;
    let spring = |c: f64, k3: f64| {
        vec![
            PassiveJoint { joint: SegmentRef::Name("torso".into()), stiffness_nm_per_rad: 150.0, cubic_nm_per_rad3: k3, damping_nms_per_rad: c },
            PassiveJoint { joint: SegmentRef::Index(1), stiffness_nm_per_rad: 20.0, cubic_nm_per_rad3: 0.0, damping_nms_per_rad: c * 0.1 },
        ]
    };
    let pulse = Pulse::new(vec![0.0, 0.05, 0.1, 0.15], vec![0.0, -15.0, 0.0, 0.0]).unwrap();
    for k3 in [0.0, 300.0] {
        m.passive = Some(spring(0.0, k3));
        let e = free_energies(&m, &pulse, 0.1);
        let drift = e.iter().map(|x| (x - e[0]).abs()).fold(0.0, f64::max) / e[0].abs();
        assert!(drift < 1e-5, "k3 = {k3}: relative energy drift {drift}");
    }
    m.passive = Some(spring(5.0, 0.0));
    let e = free_energies(&m, &pulse, 0.1);
    assert!(e.last().unwrap() < &(0.9 * e[0]), "damping dissipates: {} -> {}", e[0], e.last().unwrap());
}

#[test]
fn blocks_reduce_to_the_base_model_in_their_limits() {
    let p = noisy_braking_pulse();
    let reference = run(&base(), &p).angles_deg;
    let close = |m: &ModelFile, tol: f64, label: &str| {
        assert!(m.has_extensions(), "{label}: the general path must be taken");
        let d = max_abs_diff(&run(m, &p).angles_deg, &reference);
        assert!(d < tol, "{label}: {d} deg from the base model");
    };
    let mut m = base();
    m.controller.activation = Some(Activation { excitation_tau_s: 1e-4, activation_tau_s: 0.0 });
    close(&m, 0.01, "lag 0.1 ms");
    let mut m = base();
    m.controller.neural_delay_s = Some(1e-4);
    close(&m, 0.01, "delay 0.1 ms");
    let mut m = base();
    m.contacts = Some(vec![backrest(10.0), Contact { toward_deg: 0.0, ..backrest(10.0) }]);
    close(&m, 1e-3, "walls 10 m away");
    let mut m = base();
    m.belt = Some(belt(10.0));
    close(&m, 1e-3, "belt with 10 m slack");
    let mut m = base();
    m.passive = Some(vec![PassiveJoint { joint: SegmentRef::Index(0), stiffness_nm_per_rad: 0.0, cubic_nm_per_rad3: 0.0, damping_nms_per_rad: 0.0 }]);
    close(&m, 1e-3, "passive joint of zero stiffness");
    let mut m = base();
    m.controller.reference_weights = Some(vec![0.0, 1e-12]);
    close(&m, 1e-3, "weight 1e-12");
    // And exact zeros are no extension at all.
    let mut m = base();
    m.controller.reference_weights = Some(vec![0.0, 0.0]);
    m.controller.neural_delay_s = Some(0.0);
    m.controller.activation = Some(Activation::default());
    assert!(!m.has_extensions());
}

#[test]
fn the_example_runs_at_rest_before_the_onset_and_moves_after() {
    let p = ramp_pulse(-0.5, 1.0, 0.01, 0.0, -1.0);
    for plane in [Plane::Sagittal, Plane::Lateral] {
        let mut m = example_model(plane);
        m.controller.onset_s = Some(0.0);
        m.belt.as_mut().unwrap().retraction_m.clear();
        let tr = run(&m, &p);
        for (i, &t) in p.time_s.iter().enumerate() {
            if t <= 0.0 {
                assert!(tr.angles_deg.iter().all(|c| c[i] == 0.0), "{plane:?}: moved at rest at {t}");
            }
        }
        assert!(tr.angles_deg[0].iter().any(|v| v.abs() > 0.5));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn random_valid_blocks_give_finite_results(
        k in 0.0f64..400.0, k3 in 0.0f64..500.0, c in 0.0f64..30.0, kw in 0.0f64..60000.0, cw in 0.0f64..800.0,
        gap in -0.005f64..0.03, toward in 0.0f64..360.0, at in 0.0f64..0.4, off in -0.15f64..0.15,
        kb in 0.0f64..60000.0, slack in 0.0f64..0.05, retr in 0.0f64..0.05,
        delay in 0.0f64..0.05, te in 0.0f64..0.05, ta in 0.0f64..0.12, w in 0.0f64..1.0,
        peak in -1.0f64..1.0, lateral in proptest::bool::ANY, ff in 0usize..3,
    ) {
        let plane = if lateral { Plane::Lateral } else { Plane::Sagittal };
        let mut m = example_model(plane);
        m.controller.onset_s = Some(0.0);
        m.controller.feedforward = [Feedforward::Perceived, Feedforward::Delayed, Feedforward::None][ff];
        m.passive = Some(vec![PassiveJoint { joint: SegmentRef::Index(0), stiffness_nm_per_rad: k, cubic_nm_per_rad3: k3, damping_nms_per_rad: c }]);
        m.contacts = Some(vec![Contact { name: None, segment: SegmentRef::Index(0), at_m: at, offset_m: off, toward_deg: toward, gap_m: gap, stiffness_n_per_m: kw, damping_ns_per_m: cw }]);
        let b = m.belt.as_mut().unwrap();
        b.stiffness_n_per_m = kb;
        b.slack_m = slack;
        b.retraction_m = vec![vec![0.0, 0.0], vec![0.03, retr]];
        m.controller.neural_delay_s = Some(delay);
        m.controller.activation = Some(Activation { excitation_tau_s: te, activation_tau_s: ta });
        m.controller.reference_weights = Some(vec![0.0, w]);
        m.validate(std::path::Path::new("prop")).unwrap();
        let p = ramp_pulse(-0.1, 0.8, 0.01, 0.0, peak);
        let tr = run(&m, &p);
        for ch in &tr.angles_deg { for v in ch { prop_assert!(v.is_finite()); } }
        for f in tr.belt_force_kn.as_ref().unwrap() { prop_assert!(f.is_finite() && *f >= 0.0); }
    }
}

//! Simulator throughput: the default model (fast path) and the general case (mismatched
//! internal model, `delayed`, `none`) over a 1.5 s window of a 1 g braking pulse with 100 Hz
//! output. Run: `cargo bench --bench simulate`.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::SVector;
use occufit::control::Schedule;
use occufit::modelfile::{Feedforward, InternalSegment, ModelFile};
use occufit::signal::{Plane, Pulse};
use occufit::sim::{Prepared, SimOptions};
use std::hint::black_box;

fn pulse() -> Pulse {
    // -0.5 .. 1.0 s at 100 Hz: 0.5 s of rest, then a ramp to -1 g over 0.2 s, held.
    let t: Vec<f64> = (0..151).map(|i| -0.5 + i as f64 * 0.01).collect();
    let a = t.iter().map(|&t: &f64| if t <= 0.0 { 0.0 } else { -9.80665 * (t / 0.2).min(1.0) }).collect();
    Pulse::new(t, a).unwrap()
}

fn bench_model(c: &mut Criterion, label: &str, m: &ModelFile) {
    bench_model_on(c, label, m, &pulse());
}

fn bench_model_on(c: &mut Criterion, label: &str, m: &ModelFile, p: &Pulse) {
    let p = p.clone();
    let times = p.time_s.clone();
    let prep = Prepared::<2>::new(m);
    let ctl = &m.controller;
    let sch = Schedule::<2>::new(&ctl.gains, 0.0, ctl.reaction_time_s, ctl.feedforward);
    let opts = SimOptions::default();
    let mut out = vec![SVector::<f64, 2>::zeros(); times.len()];
    c.bench_function(label, |b| {
        b.iter(|| {
            prep.run(black_box(&sch), black_box(&p), &times, &opts, &mut out);
            black_box(out[100][0])
        })
    });
}

fn benches(c: &mut Criterion) {
    let base = ModelFile::default_for(Plane::Sagittal);
    bench_model(c, "simulate/default (perfect, perceived)", &base);
    let mut mis = base.clone();
    mis.internal_segments = Some(base.segments.iter().map(|s| InternalSegment { mass_kg: s.mass_kg * 1.1, ..InternalSegment::from(s) }).collect());
    bench_model(c, "simulate/mismatched internal model", &mis);
    for ff in [Feedforward::Delayed, Feedforward::None] {
        let mut m = base.clone();
        m.controller.feedforward = ff;
        bench_model(c, &format!("simulate/feedforward {}", ff.as_str()), &m);
    }
    // Every extension block on (passive joints, backrest, belt with retraction, 20 ms delay,
    // two activation lags, head reference weight 0.4): `occufit model --example`.
    let ex = occufit::modelfile::blocks::example_model(Plane::Sagittal);
    bench_model(c, "simulate/every extension block", &ex);
    // The same over a pulse that is never exactly at rest (noise before the onset).
    let mut noisy = pulse();
    for (i, a) in noisy.a_h_mps2.iter_mut().enumerate() {
        *a += 0.02 * ((i as f64) * 1.7).sin();
    }
    bench_model_on(c, "simulate/every extension block, noisy pulse", &ex, &noisy);
}

criterion_group! {
    name = sim;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = benches
}

/// The 2.5D occupant (`combined.md`) over 2.5 s of a combined pulse (0.6 g braking with
/// 0.85 g lateral) at 100 Hz: the base coupled model on the closed form after perception, the
/// `planar` controller, and every block (`occufit model --example --plane combined`).
fn combined_benches(c: &mut Criterion) {
    use occufit::modelfile::combined::{CombinedFile, InternalModel};
    use occufit::sim::combined::CombinedPrepared;
    let t: Vec<f64> = (0..=250).map(|i| -0.2 + i as f64 * 0.01).collect();
    let ramp = |x: f64| if x <= 0.0 { 0.0 } else { (x / 0.25).min(1.0) };
    let loads =
        occufit::signal::Loads::new(t.clone(), t.iter().map(|&x| -0.6 * 9.80665 * ramp(x)).collect(), t.iter().map(|&x| 0.85 * 9.80665 * ramp(x)).collect())
            .unwrap();
    let base = CombinedFile::default_model();
    let mut planar = base.clone();
    planar.controller.internal_model = InternalModel::Planar;
    let every = CombinedFile::example_model();
    for (label, m) in [
        ("simulate/combined coupled (closed form after perception)", &base),
        ("simulate/combined planar controller", &planar),
        ("simulate/combined every block", &every),
    ] {
        let prep = CombinedPrepared::<4>::new(m);
        let g = &m.controller.gains;
        let sch = prep.schedule(&g.sagittal, &g.lateral, 0.0, m.controller.reaction_time_s.per_plane());
        let opts = SimOptions::default();
        let mut out = vec![SVector::<f64, 4>::zeros(); t.len()];
        c.bench_function(label, |b| {
            b.iter(|| {
                prep.run(black_box(&sch), black_box(&loads), &t, &opts, &mut out, None);
                black_box(out[100][0])
            })
        });
    }
}

criterion_group! {
    name = combined;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = combined_benches
}
criterion_main!(sim, combined);

//! The stages of a whole study after the fit, on the shipped mismatched braking series (22
//! trials, fits made once in a temporary folder before the measurements): the ISO/TS 18571 rating
//! of one trial's channel (fitted against measured over the 1 s window), the report's numbers
//! (`report::html::build`, every trial simulated and rated), the default sets
//! (`make_defaults`: three corridor fits, six sets simulated and rated) and the arc-length
//! corridors of both channels. Run: `cargo bench --bench study`.

use criterion::{criterion_group, criterion_main, Criterion};
use occufit::fit::{fit_dataset, FitSettings, RunOptions};
use occufit::observe::Silent;
use occufit::population::defaults::{make_defaults, DefaultsOptions};
use occufit::population::types::{dataset_arc_corridors, RepresentativeBounds};
use occufit::report::html::{build, ReportOptions};
use occufit::sim::{simulate, SimOptions};
use std::path::Path;

const DATASET: &str = "volunteer_data/seriesA-braking12-mismatched";

fn benches(c: &mut Criterion) {
    let ds = occufit::data::load_dataset(Path::new(DATASET)).expect("shipped dataset");
    let dir = std::env::temp_dir().join(format!("occufit-bench-study-{}", std::process::id()));
    let run = RunOptions {
        out_dir: dir.clone(),
        template: None,
        template_path: None,
        settings: FitSettings::default(),
        threads: None,
        trials: None,
        force: true,
        shard: None,
        merge: false,
        planes: None,
    };
    let fits = fit_dataset(&ds, &run, &Silent).expect("fit of the shipped data");

    // One trial's torso channel: fitted against measured over the fit window, as the report rates it.
    let f = &fits[0];
    let trial = ds.trials.iter().find(|t| t.id == f.record.trial_id).expect("trial of the fit");
    let pulse = occufit::signal::Pulse::new(trial.time_s.clone(), trial.accel_h_mps2(f.record.plane).expect("acceleration")).expect("pulse");
    let mut model = f.model.clone();
    model.controller.onset_s = Some(f.record.onset_s);
    let sim = simulate(&model, &pulse, &trial.time_s, &SimOptions::default()).expect("simulation");
    let ch = trial.angles.iter().find(|a| a.name == sim.columns[0]).expect("torso channel");
    let (mut tt, mut ty, mut cy) = (Vec::new(), Vec::new(), Vec::new());
    for (i, &t) in trial.time_s.iter().enumerate() {
        if t >= f.record.onset_s - 1e-9 && t <= f.record.onset_s + f.record.window_s + 1e-9 {
            if let Some(v) = ch.values_deg[i] {
                tt.push(t);
                ty.push(v);
                cy.push(sim.angles_deg[0][i]);
            }
        }
    }
    let mut g = c.benchmark_group("study (mismatched braking, 22 trials)");
    g.sample_size(10);
    g.bench_function("rating one trial channel (1 s at 10 kHz)", |b| b.iter(|| occufit::rating::rate((&tt, &ty), (&tt, &cy)).unwrap()));
    let dopts =
        DefaultsOptions { fits_dir: dir.clone(), window_s: None, bounds: RepresentativeBounds::Extremes, settings: FitSettings::default(), structure: None };
    g.bench_function("defaults", |b| b.iter(|| make_defaults(&ds, &dopts, &Silent).unwrap()));
    let defaults = make_defaults(&ds, &dopts, &Silent).unwrap();
    occufit::io::write_json_atomic(&dir.join("defaults.json"), &defaults).unwrap();
    let ropts = ReportOptions { fits_dir: dir.clone(), defaults: Some(dir.join("defaults.json")), bounds: RepresentativeBounds::Extremes, compare: None };
    g.bench_function("report numbers", |b| b.iter(|| build(Path::new(DATASET), &ropts, &Silent).unwrap()));
    g.bench_function("arc-length corridors, 2 channels", |b| b.iter(|| dataset_arc_corridors(&ds, 0.0, 1.0).unwrap()));
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = study;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(4));
    targets = benches
}
criterion_main!(study);

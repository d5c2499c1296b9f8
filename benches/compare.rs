//! The fit of one candidate of the forward selection: `lag+head-weight+lumbar+backrest` (14
//! parameters: 8 gains, Tr, the activation lag, the head weight, L4/L5 stiffness, the backrest's
//! stiffness and damping) with the selection's search, on the 22 trials of the shipped
//! mismatched braking series, warm-started from the base fits, on all threads. Run: `cargo bench
//! --bench compare`. The whole selection is timed by `time occufit compare
//! volunteer_data/seriesA-braking12-mismatched --out /tmp/cmp --force`.

use criterion::{criterion_group, criterion_main, Criterion};
use occufit::compare::mechanisms::{template, Mechanism};
use occufit::compare::screening_settings;
use occufit::fit::{fit_dataset, settings_from_template, FitSettings, RunOptions};
use occufit::observe::Silent;
use occufit::signal::Plane;
use std::path::Path;

fn benches(c: &mut Criterion) {
    let ds = occufit::data::load_dataset(Path::new("volunteer_data/seriesA-braking12-mismatched")).expect("shipped dataset");
    let dir = std::env::temp_dir().join(format!("occufit-bench-compare-{}", std::process::id()));
    let base_dir = dir.join("base");
    let run = |out: &Path, template: Option<&occufit::modelfile::ModelFile>, warm: Option<&Path>| {
        let mut settings = FitSettings::default();
        if let Some(t) = template {
            settings_from_template(t, Path::new("seat.json"), &mut settings).unwrap();
            settings = screening_settings(&settings);
        }
        settings.warm_from = warm.map(Path::to_path_buf);
        let o = RunOptions {
            out_dir: out.to_path_buf(),
            template: template.cloned(),
            template_path: None,
            settings,
            threads: None,
            trials: None,
            force: true,
            shard: None,
            merge: false,
            planes: None,
        };
        fit_dataset(&ds, &o, &Silent).unwrap()
    };
    run(&base_dir, None, None);
    let seat = template(&[Mechanism::Lag, Mechanism::HeadWeight, Mechanism::Lumbar, Mechanism::Backrest], Plane::Sagittal);
    let mut g = c.benchmark_group("compare/22 trials (mismatched braking)");
    g.sample_size(10);
    g.bench_function("lag+head-weight+lumbar+backrest, 14 parameters, selection search, warm from base", |b| {
        b.iter(|| run(&dir.join("seat"), Some(&seat), Some(&base_dir)))
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = compare;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(20));
    targets = benches
}
criterion_main!(compare);

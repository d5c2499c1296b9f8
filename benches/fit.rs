//! Fit throughput: one trial of the shipped mismatched braking series (the profiled fit: swarms,
//! Nelder-Mead on the profile, Levenberg-Marquardt on the full cost, with its identifiability
//! analysis), and the whole 22-trial dataset on one
//! thread and on all threads; and one evaluation of the profiled cost (what the search spends
//! nearly all its time in). Run: `cargo bench --bench fit`.

use criterion::{criterion_group, criterion_main, Criterion};
use occufit::fit::{build_problem, fit_dataset, jobs, FitSettings, RunOptions};
use occufit::observe::Silent;
use std::path::Path;

fn opts(out: &Path, threads: Option<usize>, trials: Option<Vec<String>>) -> RunOptions {
    RunOptions {
        out_dir: out.to_path_buf(),
        template: None,
        template_path: None,
        settings: FitSettings::default(),
        threads,
        trials,
        force: true,
        shard: None,
        merge: false,
        planes: None,
    }
}

fn benches(c: &mut Criterion) {
    let ds = occufit::data::load_dataset(Path::new("volunteer_data/seriesA-braking12-mismatched")).expect("shipped dataset");
    let dir = std::env::temp_dir().join(format!("occufit-bench-fit-{}", std::process::id()));
    let probe = opts(&dir, Some(1), Some(vec!["V01".into()]));
    let job = &jobs(&ds, &probe).expect("jobs")[0];
    let problem = build_problem::<2>(job, &probe.settings).expect("problem");
    let outer: Vec<f64> = (0..problem.outer_dim()).map(|i| 0.3 + 0.1 * i as f64).collect();
    c.bench_function("fit/profiled cost, one evaluation (V01, mismatched braking)", |b| b.iter(|| problem.profile(std::hint::black_box(&outer))));
    c.bench_function("fit/one trial (V01, mismatched braking)", |b| {
        b.iter(|| fit_dataset(&ds, &opts(&dir, Some(1), Some(vec!["V01".into()])), &Silent).unwrap())
    });
    let mut g = c.benchmark_group("fit/22 trials (mismatched braking)");
    g.sample_size(10);
    g.bench_function("1 thread", |b| b.iter(|| fit_dataset(&ds, &opts(&dir, Some(1), None), &Silent).unwrap()));
    g.bench_function("all threads", |b| b.iter(|| fit_dataset(&ds, &opts(&dir, None, None), &Silent).unwrap()));
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = fit;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(5));
    targets = benches
}
criterion_main!(fit);

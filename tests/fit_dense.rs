//! Densely sampled trials: the fit searches a 100 Hz stand-in of a 1 kHz trial and finishes on
//! every sample. The stand-in is the same problem on every 10th sample; the dense fit is no worse
//! on its own cost than the fit of the same trial at 100 Hz; 100 Hz trials have no stand-in (their
//! fits are what they were).

use occufit::data::{AngleChannel, Trial};
use occufit::fit::{build_problem, fit_job, template_for, FitSettings, Job};
use occufit::signal::Plane;
use std::path::Path;

const DATASET: &str = "volunteer_data/seriesA-braking12-mismatched";

/// `y` linearly interpolated at `t` (both ascending; NaN where either neighbour is missing).
fn interp(ts: &[f64], y: &[Option<f64>], t: f64) -> Option<f64> {
    let j = ts.partition_point(|&x| x <= t).clamp(1, ts.len() - 1);
    let (a, b) = (y[j - 1]?, y[j]?);
    let w = ((t - ts[j - 1]) / (ts[j] - ts[j - 1])).clamp(0.0, 1.0);
    Some(a + w * (b - a))
}

/// The trial resampled by linear interpolation at `factor` times its rate.
fn upsampled(tr: &Trial, factor: usize) -> Trial {
    let dt = (tr.time_s[1] - tr.time_s[0]) / factor as f64;
    let n = (tr.time_s.len() - 1) * factor + 1;
    let t: Vec<f64> = (0..n).map(|i| tr.time_s[0] + i as f64 * dt).collect();
    let some = |v: &[f64]| v.iter().map(|&x| Some(x)).collect::<Vec<_>>();
    let acc = |v: &Option<Vec<f64>>| v.as_ref().map(|v| t.iter().map(|&x| interp(&tr.time_s, &some(v), x).unwrap()).collect());
    let mut out = tr.clone();
    out.accel_x_mps2 = acc(&tr.accel_x_mps2);
    out.accel_y_mps2 = acc(&tr.accel_y_mps2);
    out.angles =
        tr.angles.iter().map(|c| AngleChannel { values_deg: t.iter().map(|&x| interp(&tr.time_s, &c.values_deg, x)).collect(), ..c.clone() }).collect();
    out.time_s = t;
    out
}

fn job<'a>(trial: &'a Trial) -> Job<'a> {
    let (onset_s, onset_source) = trial.onset_s(Plane::Sagittal).unwrap();
    Job {
        trial,
        plane: Plane::Sagittal,
        template: template_for(None, Plane::Sagittal),
        onset_s,
        onset_source,
        window_s: 1.0,
        file: std::env::temp_dir().join(format!("occufit-dense-{}.json", trial.id)),
        hash: String::new(),
        warm: Vec::new(),
    }
}

fn trials() -> Vec<Trial> {
    let ds = occufit::data::load_dataset(&Path::new(env!("CARGO_MANIFEST_DIR")).join(DATASET)).unwrap();
    // V09 has a gap in its torso channel; V17 and V08 were among the trials whose fits differed most.
    ds.trials.into_iter().filter(|t| ["V01", "V08", "V09", "V17"].contains(&t.id.as_str())).collect()
}

#[test]
fn stand_in_is_every_tenth_sample_and_estimates_the_cost() {
    let settings = FitSettings::default();
    for tr in trials() {
        let sparse = build_problem::<2>(&job(&tr), &settings).unwrap();
        assert!(sparse.coarsened().is_none(), "{}: a 100 Hz trial is searched as it is", tr.id);
        let dense_trial = upsampled(&tr, 10);
        let full = build_problem::<2>(&job(&dense_trial), &settings).unwrap();
        let c = full.coarsened().expect("a 1 kHz trial has a stand-in");
        assert_eq!(c.out_times.len(), full.out_times.len().div_ceil(10));
        for (j, t) in c.out_times.iter().enumerate() {
            assert_eq!(*t, full.out_times[10 * j]);
        }
        for (a, b) in c.dense_deg.iter().zip(&full.dense_deg) {
            for (j, v) in a.iter().enumerate() {
                assert!(v.to_bits() == b[10 * j].to_bits(), "{} sample {j}", tr.id);
            }
        }
        for (a, b) in c.targets.iter().zip(&full.targets) {
            assert_eq!((a.scale_deg, a.weight), (b.scale_deg, b.weight));
        }
        assert_eq!(c.pulse.time_s.first(), full.pulse.time_s.first());
        assert_eq!(c.pulse.time_s.last(), full.pulse.time_s.last());
        // The costs of the stand-in and of the full problem at spread points: RMSEs of smooth
        // residuals over every 10th sample (here the original 100 Hz samples) and over all of
        // them (the data linear in between) differ by a few tenths of a percent; 1 % allowed.
        let d = full.space.dim();
        for k in 0..12 {
            let u: Vec<f64> = (0..d).map(|i| ((k * 7 + i * 3) % 11) as f64 / 10.0).collect();
            let (a, b) = (c.cost_unit(&u), full.cost_unit(&u));
            assert!((a - b).abs() <= 0.01 * b, "{} point {k}: stand-in {a} vs full {b}", tr.id);
        }
    }
}

#[test]
fn dense_fit_is_no_worse_than_the_sparse_fit_on_the_dense_cost() {
    let settings = FitSettings::default();
    for tr in trials() {
        let sparse_fit = fit_job(&job(&tr), &settings, "dense").unwrap();
        let dense_trial = upsampled(&tr, 10);
        let dense_job = job(&dense_trial);
        let dense_fit = fit_job(&dense_job, &settings, "dense").unwrap();
        let full = build_problem::<2>(&dense_job, &settings).unwrap();
        // The sparse fit's parameters on the dense cost.
        let v = full.space.layout.pack_model(&sparse_fit.model);
        let at_sparse = full.cost_of(&full.evaluate_values(&v));
        // The dense fit finishes with a Levenberg-Marquardt on every sample, from a search of the
        // 100 Hz stand-in; 1e-6 relative covers the finish's stopping rule (1e-13 per step) and
        // the profile's inner tolerance.
        assert!(dense_fit.record.cost <= at_sparse * (1.0 + 1e-6), "{}: dense {} vs sparse fit's parameters {}", tr.id, dense_fit.record.cost, at_sparse);
        // The cost it reports is the full problem's at the written model.
        let own = full.cost_of(&full.evaluate_values(&full.space.layout.pack_model(&dense_fit.model)));
        assert!((dense_fit.record.cost - own).abs() <= 1e-12 * own, "{}: {} vs {own}", tr.id, dense_fit.record.cost);
    }
}

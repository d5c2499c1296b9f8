//! A combined trial (braking and steering at once) fitted as one problem with the 2.5D model
//! (`../shared/spec/combined.md`, "Fitting a combined trial"): every angle channel of both planes
//! in one cost (the planar fit's cost summed over the four channels), the gains of both planes
//! and `Tr` together (17 parameters for two segments with one `Tr`; 18 with one per plane). The
//! search, polish, identifiability, information criteria, seeds, shards and resume are the
//! planar fit's: the problem is a [`TrialProblem`] whose simulator is the 2.5D model
//! ([`TrialProblem::combined`]). The profile does not apply (the roll channel is the projection
//! of both coordinates, not one coordinate's closed-form motion), so the search is the full one.
//!
//! Parameters are named `<segment>.<plane>.<gain>` (`torso.sagittal.kp_high`) and
//! `reaction_time_s` (the sagittal one, `controller.reaction_time_s.lateral` the lateral one
//! when the template gives one per plane).

use super::free::{get_free, set_free, FreeParam};
pub use super::free::{is_free_path, FREE_PATHS};
use super::layout::ParamLayout;
use super::problem::{CombinedEngine, ParamSpace, Target, TrialProblem};
use super::{channel_fits, fnv1a, identify, optimize, FitRecord, FitSettings, RunOptions, BELT_CHANNEL, COST_DEFINITION, MAX_SWITCHES};
use crate::data::{preprocess, Dataset, OnsetSource, Trial};
use crate::error::{Diagnostic, Error, Result};
use crate::modelfile::combined::{CombinedFile, CombinedTag, ReactionTime};
use crate::modelfile::Gains;
use crate::observe::Observer;
use crate::signal::{Loads, Plane};
use crate::sim::combined::CombinedPrepared;
use crate::sim::{Prepared, SimOptions};
use crate::with_combined_size;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// The free-parameter path of the lateral plane's own reaction time.
pub const LATERAL_TR_PATH: &str = "controller.reaction_time_s.lateral";

/// A combined trial fitted as one problem.
#[derive(Debug, Clone)]
pub struct CombinedFit {
    /// The fitted 2.5D model file, with the `fit` block.
    pub model: CombinedFile,
    /// The `fit` block, typed.
    pub record: FitRecord<CombinedTag>,
    /// `true` when an up-to-date file was reused.
    pub reused: bool,
    /// The fit file (`<trial>.json`).
    pub file: PathBuf,
}

/// Everything one combined fit needs.
pub struct CombinedJob<'a> {
    /// The trial.
    pub trial: &'a Trial,
    /// The template (no `fit` block, no onset).
    pub template: CombinedFile,
    /// Onset, s.
    pub onset_s: f64,
    /// Where the onset came from.
    pub onset_source: OnsetSource,
    /// Window after onset, s.
    pub window_s: f64,
    /// The fit file.
    pub file: PathBuf,
    /// Hash of the trial's bytes, the settings, the template, the window, the warm start and
    /// the version.
    pub hash: String,
    /// Warm starts: this trial's fits of a simpler structure (`FitSettings::warm_from`); the
    /// numbers they lack start at the template's values (in `occufit compare`, the no-effect
    /// values), and the fit never ends above them.
    pub warm: Vec<CombinedFile>,
}

/// The template: the user's, else the built-in 2.5D model; its `fit` block and onset dropped.
pub fn template_for(user: Option<&CombinedFile>) -> CombinedFile {
    let mut m = user.cloned().unwrap_or_else(CombinedFile::default_model);
    m.fit = None;
    m.controller.onset_s = None;
    m
}

/// The parameter layout of a combined template: four gains per segment and plane (sagittal
/// rows first), `reaction_time_s`, with one `Tr` per plane the lateral one, then the freed
/// numbers of `settings.free` that [`set_free`] sets.
pub fn layout_of(t: &CombinedFile, settings: &FitSettings) -> ParamLayout {
    let mut names: Vec<String> = t.segments.iter().map(|s| format!("{}.{}", s.name, Plane::Sagittal.as_str())).collect();
    names.extend(t.segments.iter().map(|s| format!("{}.{}", s.name, Plane::Lateral.as_str())));
    let mut free: Vec<FreeParam> = match t.controller.reaction_time_s {
        ReactionTime::PerPlane { .. } => vec![FreeParam { path: LATERAL_TR_PATH.into(), bounds: settings.bounds.reaction_time_s }],
        ReactionTime::Both(_) => Vec::new(),
    };
    free.extend(settings.free.iter().filter(|f| is_free_path(&f.path)).cloned());
    ParamLayout::with_free(&names, &free)
}

/// The parameter vector of a combined model in `layout`'s order.
pub fn pack(layout: &ParamLayout, m: &CombinedFile) -> Vec<f64> {
    let g: Vec<Gains> = m.controller.gains.sagittal.iter().chain(&m.controller.gains.lateral).copied().collect();
    let [tr_s, tr_l] = m.controller.reaction_time_s.per_plane();
    let mut v = layout.pack(&g, tr_s);
    if let Some(i) = layout.index(LATERAL_TR_PATH) {
        v[i] = tr_l;
    }
    for (i, f) in layout.free().iter().enumerate().filter(|(_, f)| f.path != LATERAL_TR_PATH) {
        let slot = layout.names().len() - layout.free().len() + i;
        v[slot] = get_free(m, &f.path);
    }
    v
}

/// Write parameter values into a combined model.
pub fn apply(layout: &ParamLayout, values: &[f64], m: &mut CombinedFile) {
    let (gains, tr) = layout.unpack(values);
    let n = m.segments.len();
    m.controller.gains.sagittal = gains[..n].to_vec();
    m.controller.gains.lateral = gains[n..].to_vec();
    m.controller.reaction_time_s = match layout.index(LATERAL_TR_PATH) {
        Some(i) => ReactionTime::PerPlane { sagittal: tr, lateral: values[i] },
        None => ReactionTime::Both(tr),
    };
    let first = layout.names().len() - layout.free().len();
    for (i, f) in layout.free().iter().enumerate().filter(|(_, f)| f.path != LATERAL_TR_PATH) {
        set_free(m, &f.path, super::free::effective_value(&f.path, values[first + i]));
    }
}

/// Both accelerations of a trial.
///
/// Errors: a trial without `accel_x` or `accel_y`.
pub fn loads_of(trial: &Trial) -> Result<Loads> {
    let (Some(ax), Some(ay)) = (&trial.accel_x_mps2, &trial.accel_y_mps2) else {
        return Err(Error::input(Diagnostic::new(&trial.file, "a combined fit needs both accel_x and accel_y columns")));
    };
    Loads::new(trial.time_s.clone(), ax.clone(), ay.clone()).map_err(|e| Error::input(Diagnostic::new(&trial.file, e.to_string())))
}

/// The fit problem of a combined job with `Q = 2n` coordinates.
///
/// Errors: a trial without the template's channels or accelerations, or too short a window.
pub fn build_problem<const Q: usize>(job: &CombinedJob, settings: &FitSettings) -> Result<TrialProblem<Q>> {
    let trial = job.trial;
    let loads = loads_of(trial)?;
    let range = preprocess::window_range(&trial.time_s, job.onset_s, job.window_s);
    let out_times: Vec<f64> = trial.time_s[range.clone()].to_vec();
    if out_times.len() < 3 {
        return Err(Error::input(Diagnostic::new(
            &trial.file,
            format!("only {} samples between onset {:.3} s and onset + {} s; expected at least 3", out_times.len(), job.onset_s, job.window_s),
        )));
    }
    let collect = |vals: &dyn Fn(usize) -> Option<f64>| {
        let mut index = Vec::new();
        let mut value = Vec::new();
        for (j, i) in range.clone().enumerate() {
            if let Some(v) = vals(i) {
                index.push(j);
                value.push(v);
            }
        }
        (index, value)
    };
    let mut targets = Vec::new();
    let mut k = 0;
    for seg in &job.template.segments {
        for plane in [Plane::Sagittal, Plane::Lateral] {
            let col = plane.angle_column(&seg.name);
            let ch = trial.angle(&seg.name, plane).ok_or_else(|| {
                Error::input(Diagnostic::new(&trial.file, format!("no column `{col}`; the combined template's segment `{}` needs it", seg.name)))
            })?;
            let (index, value) = collect(&|i| ch.values_deg[i]);
            let peak = value.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let weight = settings.channel_weights.as_ref().and_then(|w| w.get(k).copied()).unwrap_or(1.0);
            targets.push(Target { name: col, index, value_deg: value, scale_deg: peak.max(1.0), weight });
            k += 1;
        }
    }
    let q = 2 * job.template.segments.len();
    if let (true, Some(bf), Some(_)) = (settings.fit_belt_force, &trial.belt_force_kn, &job.template.belt) {
        let (index, value) = collect(&|i| bf[i]);
        let peak = value.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let weight = settings.channel_weights.as_ref().and_then(|w| w.get(q).copied()).unwrap_or(1.0);
        targets.push(Target { name: BELT_CHANNEL.into(), index, value_deg: value, scale_deg: peak.max(0.1), weight });
    }
    let layout = layout_of(&job.template, settings);
    let lateral_tr_index = layout.index(LATERAL_TR_PATH);
    let first = layout.names().len() - layout.free().len();
    let free: Vec<(usize, String)> =
        layout.free().iter().enumerate().filter(|(_, f)| f.path != LATERAL_TR_PATH).map(|(i, f)| (first + i, f.path.clone())).collect();
    // The planar stand-in that the problem carries but never runs (see `TrialProblem::combined`).
    let mut stand_in = crate::modelfile::ModelFile::default_for(Plane::Sagittal);
    stand_in.segments = (0..Q).map(|i| stand_in.segments[i % 2].clone()).collect();
    stand_in.segments.iter_mut().enumerate().for_each(|(i, s)| s.name = format!("q{i}"));
    stand_in.controller.gains = vec![stand_in.controller.gains[0]; Q];
    let mut problem = TrialProblem::new(
        Prepared::<Q>::new(&stand_in),
        loads.x.clone(),
        job.onset_s,
        out_times,
        targets,
        ParamSpace { layout, bounds: settings.bounds },
        SimOptions { max_switches: Some(MAX_SWITCHES), ..SimOptions::default() },
    );
    let template = (!free.is_empty()).then(|| job.template.clone());
    problem.combined = Some(Box::new(CombinedEngine { prep: CombinedPrepared::<Q>::new(&job.template), loads, lateral_tr_index, template, free }));
    Ok(problem)
}

fn fit_job_q<const Q: usize>(job: &CombinedJob, settings: &FitSettings, dataset_name: &str) -> Result<CombinedFit> {
    let start = Instant::now();
    let problem = build_problem::<Q>(job, settings)?;
    let names: Vec<String> = problem.space.layout.names().to_vec();
    let seed = fnv1a(&[&settings.seed.to_le_bytes(), job.trial.id.as_bytes(), b"combined"]);
    let lay = &problem.space.layout;
    // A warm model's values in this layout: its gains and Tr, the freed numbers it has, the
    // template's for the rest.
    let warm_values = |w: &CombinedFile| {
        let mut m = job.template.clone();
        m.controller.gains = w.controller.gains.clone();
        m.controller.reaction_time_s = w.controller.reaction_time_s;
        for f in lay.free() {
            if f.path != LATERAL_TR_PATH {
                set_free(&mut m, &f.path, get_free(w, &f.path));
            }
        }
        pack(lay, &m)
    };
    // Each warm start, and its probes of the numbers its own fit did not fit (as the planar fit's).
    let warm_units: Vec<Vec<f64>> = job
        .warm
        .iter()
        .flat_map(|w| {
            let u = warm_values(w).iter().enumerate().map(|(i, &v)| problem.space.unit(i, v).clamp(0.0, 1.0)).collect();
            super::with_probes(u, lay.names(), w.fit.as_ref(), settings.optimizer.probe_starts)
        })
        .collect();
    let snap = |mut v: Vec<f64>| {
        let first = lay.names().len() - lay.free().len();
        for (i, f) in lay.free().iter().enumerate() {
            v[first + i] = super::free::effective_value(&f.path, v[first + i]);
        }
        v
    };
    let (values, ev, held, stand_in) = match (&settings.population, job.warm.first()) {
        // The population pass (as the planar fit's): from the trial's own fit of this structure.
        (Some(pop), Some(w)) => {
            let (v, e, h) = super::held_optimum_from(&problem, pop, snap(warm_values(w)), &super::at_bound_names(w.fit.as_ref()));
            (v, e, h, None)
        }
        _ => {
            let (opt, stand_in) = optimize::optimize_dense(&problem, &settings.optimizer, seed, &warm_units)
                .map_err(|e| Error::Invalid(format!("{}: optimiser failed: {e}", job.trial.id)))?;
            let mut values = snap(problem.space.values(&opt.unit));
            let mut ev = problem.evaluate_values(&values);
            // Never above a warm start (a simpler structure nested in this one): its own values as they are.
            for w in &job.warm {
                let v = snap(warm_values(w));
                let inside = v.iter().enumerate().all(|(i, &x)| (-1e-9..=1.0 + 1e-9).contains(&problem.space.unit(i, x)));
                if inside {
                    let e = problem.evaluate_values(&v);
                    if problem.cost_of(&e) < problem.cost_of(&ev) {
                        (values, ev) = (v, e);
                    }
                }
            }
            (values, ev, Vec::new(), stand_in)
        }
    };
    let unit: Vec<f64> = values.iter().enumerate().map(|(i, &v)| problem.space.unit(i, v).clamp(0.0, 1.0)).collect();
    let mut ident = identify::identify(&problem, &unit, &names);
    if let Some(pop) = &settings.population {
        super::mark_held(&mut ident.parameters, &held, pop);
    }
    let cost = problem.cost_of(&ev);
    let channels = channel_fits(&problem, &ev, job.onset_s);
    let mut model = job.template.clone();
    apply(&problem.space.layout, &values, &mut model);
    model.controller.onset_s = Some(job.onset_s);
    let o = &settings.optimizer;
    let record = FitRecord {
        trial_id: job.trial.id.clone(),
        plane: CombinedTag::Combined,
        dataset: dataset_name.to_string(),
        cost,
        cost_definition: COST_DEFINITION.into(),
        window_s: job.window_s,
        onset_s: job.onset_s,
        onset_source: match job.onset_source {
            OnsetSource::Given => "given".into(),
            OnsetSource::Detected => "detected".into(),
        },
        channels,
        parameters: ident.parameters,
        correlation: ident.correlation,
        information: Some(identify::information_criteria(
            &ev.residuals_deg,
            &problem.targets.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
            problem.space.dim(),
        )),
        interval_method: identify::INTERVAL_METHOD.into(),
        identified_rule: identify::IDENTIFIED_RULE.into(),
        n_simulations: problem.evaluations() + stand_in.map_or(0, |s| s.simulations),
        wall_time_s: start.elapsed().as_secs_f64(),
        optimizer: *o,
        optimizer_description: match &settings.population {
            Some(_) => format!(
                "one problem over both planes (the 2.5D model, {} internal model); population pass: from the trial's own fit (the warm start), each parameter it put at a search bound held, one at a time, at the median of the trials that determine it and the rest polished by the bounded, re-weighted Levenberg-Marquardt (30 Jacobians), kept where the trial's cost rises by at most 1 % and its BIC over the angle channels does not rise (held: {})",
                job.template.controller.internal_model.as_str(),
                if held.is_empty() { "none".to_string() } else { held.iter().map(|&i| names[i].as_str()).collect::<Vec<_>>().join(", ") }
            ),
            None => format!(
                "one problem over both planes (the 2.5D model, {} internal model): {}",
                job.template.controller.internal_model.as_str(),
                optimize::describe_dense(o, false, stand_in)
            ),
        },
        bounds: settings.bounds,
        free_bounds: problem.space.layout.free().to_vec(),
        seed: settings.seed,
        hash: job.hash.clone(),
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    };
    model.fit = Some(serde_json::to_value(&record).map_err(|e| Error::Invalid(e.to_string()))?);
    Ok(CombinedFit { model, record, reused: false, file: job.file.clone() })
}

/// Fit one combined job.
///
/// Errors: those of [`build_problem`], an optimiser failure.
pub fn fit_job(job: &CombinedJob, settings: &FitSettings, dataset_name: &str) -> Result<CombinedFit> {
    with_combined_size!(job.template.segments.len(), Q => fit_job_q::<Q>(job, settings, dataset_name))
}

/// The jobs of a combined dataset: one per selected trial (of this shard).
///
/// Errors: unknown `--trials`, a bad window, unreadable trial files, missing subject data with
/// `--scale-by-subject`, a trial without an onset.
pub fn jobs<'a>(ds: &'a Dataset, opts: &RunOptions, template: &CombinedFile) -> Result<Vec<CombinedJob<'a>>> {
    let window = opts.settings.window_s.unwrap_or(ds.maneuver.default_window_s());
    if !(window.is_finite() && window > 0.0) {
        return Err(Error::Invalid(format!("--window-s {window}; expected a positive number of seconds")));
    }
    let mut v = Vec::new();
    for trial in super::selected_trials(ds, opts)? {
        let bytes = std::fs::read(&trial.file).map_err(|e| Error::io(&trial.file, e))?;
        let mut t = template_for(Some(template));
        if opts.settings.scale_by_subject {
            let (Some(mass_kg), Some(height_cm)) = (trial.subject.mass_kg, trial.subject.height_cm) else {
                return Err(Error::input(
                    Diagnostic::new(ds.dir.join("dataset.json"), format!("trial {}: --scale-by-subject needs subject.mass_kg and subject.height_cm", trial.id))
                        .field("subject"),
                ));
            };
            t = t.scale_to_subject(mass_kg, height_cm / 100.0);
        }
        let (onset_s, src) = match trial.onset_given_s {
            Some(x) => (x, OnsetSource::Given),
            None => {
                let loads = loads_of(trial)?;
                let t0 = loads.detect_onset().ok_or_else(|| {
                    Error::input(Diagnostic::new(
                        &trial.file,
                        "no maneuver onset: max(|a_x|, |a_y|) never stays at or above 0.05 g for 20 ms; give onset_s in dataset.json",
                    ))
                })?;
                (t0, OnsetSource::Detected)
            }
        };
        let mut warm = Vec::new();
        let mut warm_bytes = Vec::new();
        if let Some(dir) = &opts.settings.warm_from {
            let f = dir.join(format!("{}.json", trial.id));
            if let Ok(text) = std::fs::read_to_string(&f) {
                let mut m = CombinedFile::from_json_str(&text, &f)?;
                let rec = m.fit.take();
                // The warm file's numbers, not its wall time, enter the hash.
                warm_bytes.extend_from_slice(serde_json::to_string(&(&m, rec.as_ref().and_then(|r| r.get("cost")))).unwrap_or_default().as_bytes());
                // Its `fit` block stays: the population pass reads which parameters were at a bound.
                m.fit = rec;
                // A warm start with a `Tr` per plane on a structure with one: a start from each.
                match (m.controller.reaction_time_s, t.controller.reaction_time_s) {
                    (ReactionTime::PerPlane { sagittal, lateral }, ReactionTime::Both(_)) => {
                        for tr in [sagittal, lateral] {
                            let mut one = m.clone();
                            one.controller.reaction_time_s = ReactionTime::Both(tr);
                            warm.push(one);
                        }
                    }
                    _ => warm.push(m),
                }
            }
        }
        let settings_json = serde_json::to_string(&(&opts.settings, &t, "combined", window)).map_err(|e| Error::Invalid(e.to_string()))?;
        let hash = format!("{:016x}", fnv1a(&[&bytes, settings_json.as_bytes(), env!("CARGO_PKG_VERSION").as_bytes(), &warm_bytes]));
        v.push(CombinedJob {
            trial,
            template: t,
            onset_s,
            onset_source: src,
            window_s: window,
            file: opts.out_dir.join(format!("{}.json", trial.id)),
            hash,
            warm,
        });
    }
    Ok(v)
}

/// A previous combined fit file with the same hash.
pub fn reusable(job: &CombinedJob) -> Option<CombinedFit> {
    let text = std::fs::read_to_string(&job.file).ok()?;
    let model = CombinedFile::from_json_str(&text, &job.file).ok()?;
    let record: FitRecord<CombinedTag> = serde_json::from_value(model.fit.clone()?).ok()?;
    (record.hash == job.hash).then(|| CombinedFit { model, record, reused: true, file: job.file.clone() })
}

/// Read a folder's combined fit files of `ds` (one per trial, `<id>.json`), in dataset order.
///
/// Errors: a fit file that is not a combined fit.
pub fn read_fits(ds: &Dataset, dir: &std::path::Path) -> Result<Vec<CombinedFit>> {
    let mut out = Vec::new();
    for t in &ds.trials {
        let f = dir.join(format!("{}.json", t.id));
        let Ok(text) = std::fs::read_to_string(&f) else { continue };
        let model = CombinedFile::from_json_str(&text, &f)?;
        let rec =
            model.fit.clone().ok_or_else(|| Error::input(Diagnostic::new(&f, "no fit block; expected a combined fit file of occufit fit").field("fit")))?;
        let record: FitRecord<CombinedTag> = serde_json::from_value(rec)
            .map_err(|e| Error::input(Diagnostic::new(&f, format!("{e}; expected the fit block of a combined fit")).field("fit")))?;
        out.push(CombinedFit { model, record, reused: true, file: f });
    }
    Ok(out)
}

/// Fit every selected combined trial of `ds` in parallel, each as one problem; files written
/// atomically as they are done, then `summary.csv` (one row per trial, plane `combined`).
///
/// Errors: those of [`jobs`] and [`fit_job`], missing shards with `--merge`, I/O errors,
/// cancellation.
pub fn fit_dataset(ds: &Dataset, opts: &RunOptions, template: &CombinedFile, obs: &dyn Observer) -> Result<Vec<CombinedFit>> {
    let jobs = jobs(ds, opts, template)?;
    if opts.merge {
        let missing: Vec<String> = jobs.iter().filter(|j| reusable(j).is_none()).map(|j| j.trial.id.clone()).collect();
        if !missing.is_empty() {
            return Err(Error::Invalid(format!(
                "--merge: no up-to-date fit file in {} for {}; run the missing shards (or `occufit fit` without --merge) with the same settings",
                opts.out_dir.display(),
                missing.join(", ")
            )));
        }
    }
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| Error::io(&opts.out_dir, e))?;
    let name = ds.dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    obs.start("fitting (both planes as one problem)", jobs.len() as u64);
    let run = || -> Vec<Result<CombinedFit>> {
        jobs.par_iter()
            .map(|job| {
                if obs.cancelled() {
                    return Err(Error::Cancelled);
                }
                if !opts.force {
                    if let Some(f) = reusable(job) {
                        obs.item_done(&format!("{} (combined) up to date, skipped", job.trial.id));
                        return Ok(f);
                    }
                }
                let f = fit_job(job, &opts.settings, &name)?;
                if obs.cancelled() {
                    return Err(Error::Cancelled);
                }
                crate::io::write_json_atomic(&job.file, &f.model)?;
                let [tr_s, tr_l] = f.model.controller.reaction_time_s.per_plane();
                obs.item_done(&format!(
                    "{} (combined): cost {:.4}, Tr {:.3}/{:.3} s, {} simulations, {:.2} s",
                    job.trial.id, f.record.cost, tr_s, tr_l, f.record.n_simulations, f.record.wall_time_s
                ));
                Ok(f)
            })
            .collect()
    };
    let results = crate::workers::install(opts.threads, run)?;
    obs.finish();
    let fits: Vec<CombinedFit> = results.into_iter().collect::<Result<_>>()?;
    let summary = match opts.shard {
        Some(sh) => format!("summary.shard-{}-of-{}.csv", sh.index, sh.count),
        None => "summary.csv".into(),
    };
    crate::io::write_atomic(&opts.out_dir.join(summary), super::summary_rows(fits.iter().map(|f| (&f.record, "combined"))).as_bytes())?;
    Ok(fits)
}

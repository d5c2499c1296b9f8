//! Gain identification: for every trial (and plane) of a dataset, the controller gains and the
//! reaction time with which the surrogate reproduces the volunteer's torso and head angles.
//!
//! The cost (the default, and what every fit file reports as `cost`): the sum over the angle
//! channels of `w_c RMSE_c / max(peak |y_c|, 1 deg)`, over the samples from onset to onset + W
//! (W = 1.0 s for braking and sled_frontal, 2.0 s otherwise, or `--window-s`), missing samples
//! left out, the peak over the same window; channel weights `w_c` default to 1.

pub mod combined;
pub mod free;
pub mod identify;
pub mod layout;
pub mod lm;
pub mod optimize;
pub mod problem;
pub mod settings;

pub use optimize::OptimizerSettings;
pub use problem::Bounds;

use crate::data::{preprocess, Dataset, OnsetSource, Trial};
use crate::error::{Diagnostic, Error, Result};
use crate::modelfile::ModelFile;
use crate::observe::Observer;
use crate::signal::{Plane, Pulse};
use crate::sim::{Prepared, SimOptions};
use crate::with_chain_size;
use layout::ParamLayout;
use problem::{ParamSpace, Target, TrialProblem};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The cost definition, as written into every fit file (`cost_definition`).
pub const COST_DEFINITION: &str =
    "sum over angle channels of w_c * RMSE_c / max(peak |y_c|, 1 deg), samples from onset to onset + window_s, missing samples left out";

/// The name of the belt-force channel of the cost (values in kN, not deg).
pub const BELT_CHANNEL: &str = "belt_force_kN";

/// The fit's simulations give up after this many contact or belt switches (the candidate then
/// costs the most): a wall that is touched and left more often than this within one trial is a
/// chattering, damper-dominated contact, not a body a volunteer has.
pub const MAX_SWITCHES: u32 = 400;

/// Everything that determines a fit's numbers (hashed into every output).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FitSettings {
    /// Fit window after onset, s; `None`: the maneuver's default.
    pub window_s: Option<f64>,
    /// Seed of the global search, mixed with the trial id and plane into each fit's own seed.
    pub seed: u64,
    /// Search bounds of the gains and the reaction time.
    pub bounds: Bounds,
    /// Per-channel weights in segment order; `None`: all 1.
    pub channel_weights: Option<Vec<f64>>,
    /// Settings of the global search and polish.
    pub optimizer: OptimizerSettings,
    /// Free parameters of the template beyond the gains and `Tr` (its `fit.free` block).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub free: Vec<free::FreeParam>,
    /// Scale the template to each trial's subject (`subject.mass_kg`, `subject.height_cm`) by the
    /// rule of `extensions.md` before fitting (`--scale-by-subject`); trials without both are
    /// refused.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub scale_by_subject: bool,
    /// A folder of earlier fits (of a simpler structure, e.g. the parent of a candidate in `occufit compare`)
    /// whose fit file of each trial is a warm start: its gains, `Tr` and whatever free
    /// parameters it has; the added parameters start at the template's values. The warm file's
    /// bytes enter the fit's hash.
    #[serde(skip)]
    pub warm_from: Option<PathBuf>,
    /// Fit a recorded belt force as a channel of the cost (`--fit-belt-force`, or a template
    /// whose `fit.channel_weights` has the belt's weight). Otherwise the cost is the angles'
    /// alone, and a recorded belt force is a check of the fit's prediction, not a target.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fit_belt_force: bool,
    /// The population pass: with the population of the dataset's fits of this structure (the
    /// warm starts), each trial's parameters that its own fit put at a search bound are held at
    /// the population's median and the others refitted, where the trial's data do not determine
    /// them; no search otherwise ([`Population`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub population: Option<Population>,
}

/// A structure's parameters over a dataset's trials: per parameter, the 16, 50 and 84 %
/// quantiles of the fits that determine it (not at a search bound; at a physical limit counts),
/// in the parameter's own unit; parameters with fewer than three such fits have none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Population {
    /// Parameter name -> [16 %, 50 %, 84 %] quantiles.
    pub quantiles: std::collections::BTreeMap<String, [f64; 3]>,
}

impl Population {
    /// The population of `fits` (one structure's fits of a dataset's trials).
    pub fn of(fits: &[TrialFit]) -> Population {
        Population::of_records(fits.iter().map(|f| &f.record))
    }

    /// The population of one structure's fit records of a dataset's trials (planar or 2.5D).
    pub fn of_records<'a, P: 'a>(records: impl IntoIterator<Item = &'a FitRecord<P>>) -> Population {
        let mut by: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
        for r in records {
            for p in &r.parameters {
                if !p.at_bound && p.value.is_finite() {
                    by.entry(p.name.clone()).or_default().push(p.value);
                }
            }
        }
        let q = |v: &[f64], p: f64| {
            let x = p * (v.len() - 1) as f64;
            let (i, fr) = (x.floor() as usize, x - x.floor());
            if i + 1 < v.len() {
                v[i] + fr * (v[i + 1] - v[i])
            } else {
                v[i]
            }
        };
        let quantiles = by
            .into_iter()
            .filter(|(_, v)| v.len() >= 3)
            .map(|(k, mut v)| {
                v.sort_by(|a, b| a.total_cmp(b));
                (k, [q(&v, 0.16), q(&v, 0.5), q(&v, 0.84)])
            })
            .collect();
        Population { quantiles }
    }
}

/// How much a trial's cost may rise when a parameter its fit put at a search bound is held at the
/// population's median (relative): within it the trial's data do not determine the parameter.
pub const POPULATION_COST_SLACK: f64 = 0.01;

/// The population pass of one trial ([`FitSettings::population`]): from the trial's own fit
/// `warm`, each parameter it put at a search bound (one at a time, in layout order) held at the
/// population's median and the rest polished by the Levenberg-Marquardt; kept when the trial's
/// cost rises by at most [`POPULATION_COST_SLACK`] and its BIC (over the angle channels, the
/// free fit's effective sample sizes) is at most the free fit's, which has the parameter more.
/// Returns the values, their evaluation and the held parameters' indices.
fn held_optimum<const N: usize>(problem: &TrialProblem<N>, pop: &Population, warm: &ModelFile, job: &Job) -> (Vec<f64>, problem::Evaluation, Vec<usize>) {
    let v0 = problem.space.layout.pack_model_or(warm, &job.template);
    held_optimum_from(problem, pop, v0, &at_bound_names(warm.fit.as_ref()))
}

/// The parameters a fit file's `fit` block marks `at_bound`.
pub(crate) fn at_bound_names(fit: Option<&serde_json::Value>) -> Vec<String> {
    let Some(params) = fit.and_then(|f| f.get("parameters")).and_then(|p| p.as_array()) else { return Vec::new() };
    params.iter().filter(|p| p.get("at_bound").and_then(|b| b.as_bool()) == Some(true)).filter_map(|p| p.get("name")?.as_str().map(String::from)).collect()
}

/// [`held_optimum`] from the trial's own fit's values `v0` (in the problem's layout) and the
/// names of the parameters it put at a search bound: planar and 2.5D fits alike.
pub(crate) fn held_optimum_from<const N: usize>(
    problem: &TrialProblem<N>,
    pop: &Population,
    v0: Vec<f64>,
    at_bound: &[String],
) -> (Vec<f64>, problem::Evaluation, Vec<usize>) {
    let lay = &problem.space.layout;
    let ev0 = problem.evaluate_values(&v0);
    let hold: Vec<usize> = (0..lay.len()).filter(|&i| at_bound.contains(&lay.names()[i]) && pop.quantiles.contains_key(&lay.names()[i])).collect();
    // The angle channels' BIC, with the free fit's effective sample sizes for every point.
    let angles = |ev: &problem::Evaluation| -> Vec<Vec<f64>> {
        problem.targets.iter().zip(&ev.residuals_deg).filter(|(t, _)| t.name != BELT_CHANNEL).map(|(_, r)| r.clone()).collect()
    };
    let free = identify::information_criteria(&angles(&ev0), &[], problem.space.dim());
    let bic_of = |ev: &problem::Evaluation, held: usize| -> Option<f64> {
        let h = identify::information_criteria(&angles(ev), &[], problem.space.dim() - held);
        if h.channels.len() != free.channels.len() {
            return None;
        }
        let ll = identify::log_likelihood_with(&h.channels, free.channels.iter().map(|f| f.n_effective));
        Some(h.k as f64 * free.n_effective.max(1.0).ln() - 2.0 * ll)
    };
    let c0 = problem.cost_of(&ev0);
    let (mut best_v, mut best_ev, mut held): (Vec<f64>, problem::Evaluation, Vec<usize>) = (v0, ev0, Vec::new());
    for &j in &hold {
        let mut trial_hold = held.clone();
        trial_hold.push(j);
        let median = pop.quantiles[&lay.names()[j]][1];
        let mut u: Vec<f64> = best_v.iter().enumerate().map(|(i, &x)| problem.space.unit(i, x).clamp(0.0, 1.0)).collect();
        u[j] = problem.space.unit(j, median).clamp(0.0, 1.0);
        let o = lm::polish_holding(problem, &u, &lm::LmSettings { max_iters: 30, ..Default::default() }, &trial_hold);
        let mut vh = problem.space.values(&o.unit);
        for &i in &trial_hold {
            vh[i] = if i == j { median } else { best_v[i] };
        }
        let evh = problem.evaluate_values(&vh);
        let ch = problem.cost_of(&evh);
        if ch <= c0 * (1.0 + POPULATION_COST_SLACK) && bic_of(&evh, trial_hold.len()).is_some_and(|b| b <= free.bic) {
            (best_v, best_ev, held) = (vh, evh, trial_hold);
        }
    }
    (best_v, best_ev, held)
}

/// The parameters the population pass held (`held`, indices in the layout): no longer at a
/// bound or identified, `population`, their interval the population's 16-84 % range.
pub(crate) fn mark_held(params: &mut [identify::ParameterReport], held: &[usize], pop: &Population) {
    for &i in held {
        let p = &mut params[i];
        let q = pop.quantiles[&p.name];
        (p.at_bound, p.at_limit, p.identified, p.population) = (false, false, false, true);
        (p.lower_95, p.upper_95) = (q[0].min(p.value), q[2].max(p.value));
    }
}

impl FitSettings {
    /// Whether a trial's recorded belt force is a channel of the cost for a template with
    /// `n_segments` segments (see [`FitSettings::fit_belt_force`]).
    pub fn belt_channel(&self, n_segments: usize) -> bool {
        self.fit_belt_force || self.channel_weights.as_ref().is_some_and(|w| w.len() > n_segments)
    }
}

/// One channel's goodness of fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelFit {
    /// Channel name, e.g. `torso_pitch_deg`.
    pub name: String,
    /// Weight `w_c` of the channel in the cost.
    pub weight: f64,
    /// Number of valid (non-missing) measured samples in the window.
    pub n_samples: usize,
    /// Root mean square of simulated - measured over those samples, deg.
    pub rmse_deg: f64,
    /// Measured extreme (largest |y|) over the window, signed, deg (0 without valid samples).
    pub peak_measured_deg: f64,
    /// Time of that peak from onset, s.
    pub time_to_peak_measured_s: f64,
    /// Simulated extreme (largest |y|) over the window, signed, deg.
    pub peak_simulated_deg: f64,
    /// Time of that peak from onset, s.
    pub time_to_peak_simulated_s: f64,
    /// Simulated - measured peak, deg.
    pub peak_error_deg: f64,
    /// Simulated - measured time to peak, s.
    pub time_to_peak_error_s: f64,
}

/// The `fit` block of a fitted model file; `P` is what was fitted: a [`Plane`] (pitch:
/// sagittal, roll: lateral), or both at once (`combined`, [`crate::modelfile::combined::CombinedTag`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitRecord<P = Plane> {
    /// Trial id.
    pub trial_id: String,
    /// Plane of the fit (`sagittal`, `lateral`; `combined` for a 2.5D fit of both at once).
    pub plane: P,
    /// Name of the dataset folder.
    pub dataset: String,
    /// Cost at the optimum (see [`COST_DEFINITION`]; 0 is a perfect fit).
    pub cost: f64,
    /// The cost definition in words ([`COST_DEFINITION`]).
    pub cost_definition: String,
    /// Fit window after onset, s.
    pub window_s: f64,
    /// Onset used, s on the trial's time base.
    pub onset_s: f64,
    /// Where the onset came from: `given` (in `dataset.json`) or `detected`.
    pub onset_source: String,
    /// Goodness of fit per angle channel, in segment order.
    pub channels: Vec<ChannelFit>,
    /// Every fitted parameter with its interval, `at_bound` and `identified`.
    pub parameters: Vec<identify::ParameterReport>,
    /// Parameter correlation matrix, rows and columns in the order of `parameters`.
    pub correlation: Vec<Vec<f64>>,
    /// AIC and BIC of the fit's residuals (absent in files of occufit before 0.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub information: Option<identify::InformationCriteria>,
    /// How the intervals were computed ([`identify::INTERVAL_METHOD`]).
    pub interval_method: String,
    /// The rule for `identified` ([`identify::IDENTIFIED_RULE`]).
    pub identified_rule: String,
    /// Simulations of the fit, the identifiability analysis included.
    pub n_simulations: u64,
    /// Wall time of the fit, s.
    pub wall_time_s: f64,
    /// Settings of the global search and polish.
    pub optimizer: OptimizerSettings,
    /// The optimiser's strategy in words.
    pub optimizer_description: String,
    /// Search bounds used.
    pub bounds: Bounds,
    /// The freed model numbers (a template's `free` block, a comparison's mechanisms) with the
    /// search bounds this fit used, in the order of `parameters`; absent when none was freed
    /// (and in files of occufit before 0.2, whose readers fall back on `occufit compare`'s
    /// bounds).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub free_bounds: Vec<free::FreeParam>,
    /// The user's seed (`--seed`), before mixing with the trial id and plane.
    pub seed: u64,
    /// FNV-1a 64 (16 hex digits) of the trial's CSV bytes, the settings, the template, the plane,
    /// the window and the occufit version; a rerun with the same hash is skipped.
    pub hash: String,
    /// Version of occufit that made the fit (part of the hash).
    pub occufit_version: String,
}

/// A fitted trial in one plane.
#[derive(Debug, Clone)]
pub struct TrialFit {
    /// The fitted model file (the template with the fitted gains, `Tr` and onset), with the `fit`
    /// block.
    pub model: ModelFile,
    /// The `fit` block, typed.
    pub record: FitRecord,
    /// `true` when an up-to-date file was found and reused.
    pub reused: bool,
    /// The fit file (`<trial>.json`, or `<trial>.<plane>.json` for a combined maneuver).
    pub file: PathBuf,
}

/// FNV-1a, 64 bit: a stable content hash (not cryptographic).
pub fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for p in parts {
        for &b in *p {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
        h ^= 0xff;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// The template for `plane`: the user's (when its plane matches), else the built-in default of
/// that plane with the user's feedforward. The template's `fit` block and `controller.onset_s`
/// are dropped (each trial's onset is set when it is fitted).
pub fn template_for(user: Option<&ModelFile>, plane: Plane) -> ModelFile {
    let mut m = match user {
        Some(t) if t.plane == plane => t.clone(),
        Some(t) => {
            let mut d = ModelFile::default_for(plane);
            d.controller.feedforward = t.controller.feedforward;
            d
        }
        None => ModelFile::default_for(plane),
    };
    m.fit = None;
    m.controller.onset_s = None;
    m
}

/// Settings read from a template's `fit` block: `{"bounds": {...}, "channel_weights": [...],
/// "free": {...}}`.
pub fn settings_from_template(t: &ModelFile, path: &Path, s: &mut FitSettings) -> Result<()> {
    let Some(fit) = &t.fit else { return Ok(()) };
    let n = t.segments.len();
    bounds_and_weights(
        fit,
        path,
        n,
        t.belt.is_some(),
        &format!("expected {n} non-negative weights, one per segment (with a belt, optionally one more: the belt_force_kN channel's)"),
        s,
    )?;
    s.free = free::free_params(t, path)?;
    Ok(())
}

/// Settings read from a combined (2.5D) template's `fit` block, as [`settings_from_template`]:
/// `channel_weights` one per angle channel (per segment its pitch, then its roll; with a belt
/// optionally one more, the belt force's), `free` the numbers [`free::free_params_combined`]
/// accepts.
pub fn settings_from_combined_template(t: &crate::modelfile::combined::CombinedFile, path: &Path, s: &mut FitSettings) -> Result<()> {
    let Some(fit) = &t.fit else { return Ok(()) };
    let q = 2 * t.segments.len();
    let msg = format!("expected {q} non-negative weights, one per angle channel (per segment its pitch, then its roll; with a belt, optionally one more: the belt_force_kN channel's)");
    bounds_and_weights(fit, path, q, t.belt.is_some(), &msg, s)?;
    s.free = free::free_params_combined(t, path)?;
    Ok(())
}

/// `fit.bounds` and `fit.channel_weights` (`n` angle channels, one more allowed with a belt;
/// `msg` says what is expected of them) into `s`.
fn bounds_and_weights(fit: &serde_json::Value, path: &Path, n: usize, belt: bool, msg: &str, s: &mut FitSettings) -> Result<()> {
    if let Some(b) = fit.get("bounds") {
        let b: Bounds = serde_json::from_value(b.clone()).map_err(|e| {
            Error::input(
                Diagnostic::new(path, format!("{e}; expected {{\"kp\": [lo, hi], \"kd\": [lo, hi], \"reaction_time_s\": [lo, hi]}}")).field("fit.bounds"),
            )
        })?;
        b.validate().map_err(|m| Error::input(Diagnostic::new(path, m).field("fit.bounds")))?;
        s.bounds = b;
    }
    if let Some(w) = fit.get("channel_weights") {
        let w: Vec<f64> =
            serde_json::from_value(w.clone()).map_err(|e| Error::input(Diagnostic::new(path, format!("{e}; {msg}")).field("fit.channel_weights")))?;
        let ok_len = w.len() == n || (w.len() == n + 1 && belt);
        if !ok_len || w.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
            return Err(Error::input(Diagnostic::new(path, msg).field("fit.channel_weights")));
        }
        s.channel_weights = Some(w);
    }
    Ok(())
}

/// The default fit folder of a dataset: `fits/<dataset folder name>/`.
pub fn default_fits_dir(dataset_dir: &Path) -> PathBuf {
    let name = dataset_dir.file_name().map(|s| s.to_os_string()).unwrap_or_else(|| "dataset".into());
    PathBuf::from("fits").join(name)
}

/// The fit file of a trial in `plane` as `occufit fit` names it.
pub fn fit_file(dir: &Path, ds: &Dataset, id: &str, plane: Plane) -> PathBuf {
    if ds.maneuver.planes().len() > 1 {
        dir.join(format!("{id}.{}.json", plane.as_str()))
    } else {
        dir.join(format!("{id}.json"))
    }
}

/// Everything one trial-plane fit needs, before optimisation.
pub struct Job<'a> {
    /// The trial to fit.
    pub trial: &'a Trial,
    /// The plane to fit.
    pub plane: Plane,
    /// The template model for this plane (no `fit` block, no onset).
    pub template: ModelFile,
    /// Onset, s on the trial's time base.
    pub onset_s: f64,
    /// Where the onset came from.
    pub onset_source: OnsetSource,
    /// Fit window after onset, s.
    pub window_s: f64,
    /// Where the fit file is written.
    pub file: PathBuf,
    /// Hash (16 hex digits) of the trial's CSV bytes, the settings, the template, the plane, the window
    /// and the occufit version.
    pub hash: String,
    /// Warm starts: fitted models of this trial (see [`FitSettings::warm_from`]).
    pub warm: Vec<ModelFile>,
}

fn extreme(t: &[f64], y: impl Iterator<Item = (usize, f64)>) -> (f64, f64) {
    let mut best = (0.0f64, f64::NAN);
    for (i, v) in y {
        if best.1.is_nan() || v.abs() > best.0.abs() {
            best = (v, t[i]);
        }
    }
    (best.0, if best.1.is_nan() { 0.0 } else { best.1 })
}

/// The optimisation problem of one job for a chain of `N` segments (window, targets, bounds).
pub fn build_problem<const N: usize>(job: &Job, settings: &FitSettings) -> Result<TrialProblem<N>> {
    let trial = job.trial;
    let a_h = trial
        .accel_h_mps2(job.plane)
        .ok_or_else(|| Error::input(Diagnostic::new(&trial.file, format!("no acceleration column for the {} plane", job.plane.as_str()))))?;
    let pulse = Pulse::new(trial.time_s.clone(), a_h).map_err(|e| Error::input(Diagnostic::new(&trial.file, e.to_string())))?;
    let range = preprocess::window_range(&trial.time_s, job.onset_s, job.window_s);
    let out_times: Vec<f64> = trial.time_s[range.clone()].to_vec();
    if out_times.len() < 3 {
        return Err(Error::input(Diagnostic::new(
            &trial.file,
            format!("only {} samples between onset {:.3} s and onset + {} s; expected at least 3", out_times.len(), job.onset_s, job.window_s),
        )));
    }
    let mut targets = Vec::new();
    for (k, seg) in job.template.segments.iter().enumerate() {
        let col = job.plane.angle_column(&seg.name);
        let ch = trial
            .angle(&seg.name, job.plane)
            .ok_or_else(|| Error::input(Diagnostic::new(&trial.file, format!("no column `{col}`; the template's segment `{}` needs it", seg.name))))?;
        let mut index = Vec::new();
        let mut value = Vec::new();
        for (j, i) in range.clone().enumerate() {
            if let Some(v) = ch.values_deg[i] {
                index.push(j);
                value.push(v);
            }
        }
        let peak = value.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let weight = settings.channel_weights.as_ref().map(|w| w[k]).unwrap_or(1.0);
        targets.push(Target { name: col, index, value_deg: value, scale_deg: peak.max(1.0), weight });
    }
    // The belt force as a channel, when the user asks for it (`--fit-belt-force` or the belt's
    // channel weight), the trial records it and the model has a belt: its RMSE in kN over
    // max(peak, 0.1 kN), weight `fit.channel_weights[N]` (default 1).
    if let (true, Some(bf), Some(_)) = (settings.belt_channel(job.template.segments.len()), &trial.belt_force_kn, &job.template.belt) {
        let mut index = Vec::new();
        let mut value = Vec::new();
        for (j, i) in range.clone().enumerate() {
            if let Some(v) = bf[i] {
                index.push(j);
                value.push(v);
            }
        }
        let peak = value.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let weight = settings.channel_weights.as_ref().and_then(|w| w.get(job.template.segments.len()).copied()).unwrap_or(1.0);
        targets.push(Target { name: BELT_CHANNEL.into(), index, value_deg: value, scale_deg: peak.max(0.1), weight });
    }
    let seg_names: Vec<String> = job.template.segments.iter().map(|s| s.name.clone()).collect();
    let layout = ParamLayout::with_free(&seg_names, &settings.free);
    let template_json = if settings.free.is_empty() { None } else { Some(serde_json::to_value(&job.template).map_err(|e| Error::Invalid(e.to_string()))?) };
    let mut problem = TrialProblem::new(
        Prepared::<N>::new(&job.template),
        pulse,
        job.onset_s,
        out_times,
        targets,
        ParamSpace { layout, bounds: settings.bounds },
        SimOptions { max_switches: Some(MAX_SWITCHES), ..SimOptions::default() },
    );
    if !settings.free.is_empty() && free::all_typed(&job.template, &settings.free) {
        problem.template_model = Some(job.template.clone());
    }
    problem.template_json = template_json;
    Ok(problem)
}

/// Goodness of fit per channel of `problem` at the evaluation `ev` (peaks and times from
/// `onset_s`).
fn channel_fits<const N: usize>(problem: &TrialProblem<N>, ev: &problem::Evaluation, onset_s: f64) -> Vec<ChannelFit> {
    let t_rel: Vec<f64> = problem.out_times.iter().map(|t| t - onset_s).collect();
    problem
        .targets
        .iter()
        .zip(&ev.residuals_deg)
        .zip(&ev.simulated_deg)
        .map(|((tg, r), sim)| {
            let rmse = if r.is_empty() { 0.0 } else { (r.iter().map(|e| e * e).sum::<f64>() / r.len() as f64).sqrt() };
            let (pm, tm) = extreme(&t_rel, tg.index.iter().zip(&tg.value_deg).map(|(&i, &v)| (i, v)));
            let (ps, ts) = extreme(&t_rel, sim.iter().copied().enumerate());
            ChannelFit {
                name: tg.name.clone(),
                weight: tg.weight,
                n_samples: r.len(),
                rmse_deg: rmse,
                peak_measured_deg: pm,
                time_to_peak_measured_s: tm,
                peak_simulated_deg: ps,
                time_to_peak_simulated_s: ts,
                peak_error_deg: ps - pm,
                time_to_peak_error_s: ts - tm,
            }
        })
        .collect()
}

fn fit_job_n<const N: usize>(job: &Job, settings: &FitSettings, dataset_name: &str) -> Result<TrialFit> {
    let start = Instant::now();
    let problem = build_problem::<N>(job, settings)?;
    let names: Vec<String> = problem.space.layout.names().to_vec();
    // Per-trial seed: the user's seed mixed with the trial id and plane (thread-count independent).
    let seed = fnv1a(&[&settings.seed.to_le_bytes(), job.trial.id.as_bytes(), job.plane.as_str().as_bytes()]);
    let warm = warm_starts(&problem, job, settings.optimizer.probe_starts);
    let (values, ev, held, stand_in) = match (&settings.population, job.warm.first()) {
        (Some(pop), Some(w)) => {
            let (v, e, h) = held_optimum(&problem, pop, w, job);
            (v, e, h, None)
        }
        _ => {
            let (opt, stand_in) = optimize::optimize_dense(&problem, &settings.optimizer, seed, &warm)
                .map_err(|e| Error::Invalid(format!("{}: optimiser failed: {e}", job.trial.id)))?;
            let (v, e) = nested_optimum(&problem, &opt.unit, job);
            (v, e, Vec::new(), stand_in)
        }
    };
    let unit: Vec<f64> = values.iter().enumerate().map(|(i, &v)| problem.space.unit(i, v).clamp(0.0, 1.0)).collect();
    let mut ident = identify::identify(&problem, &unit, &names);
    if let Some(pop) = &settings.population {
        mark_held(&mut ident.parameters, &held, pop);
    }
    let cost = problem.cost_of(&ev);
    let channels = channel_fits(&problem, &ev, job.onset_s);
    let mut model = match &problem.template_json {
        Some(json) => free::with_values(json, problem.space.layout.free(), &problem.space.layout.free_values(&values))
            .map_err(|e| Error::Invalid(format!("{}: the fitted free parameters make no valid model: {e}", job.trial.id)))?,
        None => job.template.clone(),
    };
    problem.space.layout.apply(&values, &mut model);
    model.controller.onset_s = Some(job.onset_s);
    let o = &settings.optimizer;
    let record = FitRecord {
        trial_id: job.trial.id.clone(),
        plane: job.plane,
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
                "population pass: from the trial's own fit (the warm start), each parameter it put at a search bound held, one at a time, at the median of the trials that determine it and the rest polished by the bounded, re-weighted Levenberg-Marquardt (30 Jacobians), kept where the trial's cost rises by at most 1 % and its BIC over the angle channels does not rise (held: {})",
                if held.is_empty() { "none".to_string() } else { held.iter().map(|&i| names[i].clone()).collect::<Vec<_>>().join(", ") }
            ),
            None => optimize::describe_dense(o, problem.has_profile() && job.warm.is_empty(), stand_in),
        },
        bounds: settings.bounds,
        free_bounds: problem.space.layout.free().to_vec(),
        seed: settings.seed,
        hash: job.hash.clone(),
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    };
    model.fit = Some(serde_json::to_value(&record).map_err(|e| Error::Invalid(e.to_string()))?);
    Ok(TrialFit { model, record, reused: false, file: job.file.clone() })
}

/// The unit-cube starts of `job`'s warm models: each one as it is (the parameters it lacks at the
/// template's values), then `probes` more with the parameters its own fit did not fit (those of
/// a richer structure) at `k / (probes + 1)` of their range ([`OptimizerSettings::probe_starts`]).
fn warm_starts<const N: usize>(problem: &TrialProblem<N>, job: &Job, probes: usize) -> Vec<Vec<f64>> {
    let lay = &problem.space.layout;
    let mut out = Vec::new();
    for m in &job.warm {
        let v = lay.pack_model_or(m, &job.template);
        let u: Vec<f64> = v.iter().enumerate().map(|(i, &x)| problem.space.unit(i, x).clamp(0.0, 1.0)).collect();
        out.extend(with_probes(u, lay.names(), m.fit.as_ref(), probes));
    }
    out
}

/// A warm start `u` (unit cube, parameters `names`) and, when its fit (the warm model's `fit`
/// block) fitted some of the parameters and not others, `probes` more with those others (a
/// richer structure's) at `k / (probes + 1)` of their range.
pub(crate) fn with_probes(u: Vec<f64>, names: &[String], fit: Option<&serde_json::Value>, probes: usize) -> Vec<Vec<f64>> {
    let fitted: Vec<&str> = fit
        .and_then(|f| f.get("parameters"))
        .and_then(|p| p.as_array())
        .map(|a| a.iter().filter_map(|x| x.get("name").and_then(|n| n.as_str())).collect())
        .unwrap_or_default();
    let added: Vec<usize> = (0..names.len()).filter(|&i| !fitted.contains(&names[i].as_str())).collect();
    let mut out = vec![u.clone()];
    if !added.is_empty() && !fitted.is_empty() {
        for k in 1..=probes {
            let mut p = u.clone();
            for &i in &added {
                p[i] = k as f64 / (probes + 1) as f64;
            }
            out.push(p);
        }
    }
    out
}

/// The fit's parameter values from the search's optimum `unit`, never above a warm start: each
/// warm start's own values (a simpler structure's optimum, with the added parameters at the
/// template's values, which in `occufit compare` are their no-effect values) are evaluated as
/// they are, without the round trip through the unit cube, and the lowest cost wins; so a
/// structure nested in the warm start's ends at most at its cost, exactly. Time constants below
/// [`free::MIN_EFFECTIVE_TIME_S`] are written as 0 (as the model is simulated). Returns the values
/// and their evaluation.
fn nested_optimum<const N: usize>(problem: &TrialProblem<N>, unit: &[f64], job: &Job) -> (Vec<f64>, problem::Evaluation) {
    let lay = &problem.space.layout;
    let snap = |mut v: Vec<f64>| {
        for (i, s) in lay.slots().iter().enumerate() {
            if let layout::Slot::Free { index } = *s {
                v[i] = free::effective_value(&lay.free()[index].path, v[i]);
            }
        }
        v
    };
    let mut best = snap(problem.space.values(unit));
    let mut best_ev = problem.evaluate_values(&best);
    let mut best_cost = problem.cost_of(&best_ev);
    for m in &job.warm {
        let v = snap(lay.pack_model_or(m, &job.template));
        let inside = v.iter().enumerate().all(|(i, &x)| {
            let u = problem.space.unit(i, x);
            (-1e-9..=1.0 + 1e-9).contains(&u)
        });
        if !inside {
            continue;
        }
        let ev = problem.evaluate_values(&v);
        let c = problem.cost_of(&ev);
        if c < best_cost {
            (best, best_ev, best_cost) = (v, ev, c);
        }
    }
    (best, best_ev)
}

/// Fit one job (dispatching the chain size).
pub fn fit_job(job: &Job, settings: &FitSettings, dataset_name: &str) -> Result<TrialFit> {
    let n = job.template.segments.len();
    with_chain_size!(n, N => fit_job_n::<N>(job, settings, dataset_name))
}

/// How a dataset fit is run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Folder of the fit files and `summary.csv`.
    pub out_dir: PathBuf,
    /// The user's template model file, if given.
    pub template: Option<ModelFile>,
    /// Its path, if given.
    pub template_path: Option<PathBuf>,
    /// Everything that determines the fits' numbers.
    pub settings: FitSettings,
    /// Worker threads; `None`: rayon's default (all cores).
    pub threads: Option<usize>,
    /// Fit only these trial ids; `None`: every trial.
    pub trials: Option<Vec<String>>,
    /// Refit even when an up-to-date fit file exists.
    pub force: bool,
    /// Only this shard of the selected trials (job arrays on a cluster).
    pub shard: Option<Shard>,
    /// Fit nothing: every selected trial must have an up-to-date fit file (from the shards of
    /// a job array); writes `summary.csv` of them all.
    pub merge: bool,
    /// Fit only these planes of the trials (a combined series' planes fitted apart with a
    /// template per plane); `None`: every plane of the maneuver.
    pub planes: Option<Vec<Plane>>,
}

impl RunOptions {
    /// Every trial and plane of the dataset into `out_dir` with `settings`: no template, the
    /// default threads, up-to-date fits kept, no shard.
    pub fn new(out_dir: PathBuf, settings: FitSettings) -> Self {
        RunOptions {
            out_dir,
            template: None,
            template_path: None,
            settings,
            threads: None,
            trials: None,
            force: false,
            shard: None,
            merge: false,
            planes: None,
        }
    }
}

/// Shard `index` (1-based) of `count`: the selected trials whose position in the dataset (among
/// the selected ones, 0-based) is `index - 1` modulo `count`. Deterministic and balanced; the
/// union of the shards `1/N` to `N/N` is every trial once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 1-based shard number.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let err = || format!("`{s}`; expected K/N with 1 <= K <= N, e.g. 3/8");
        let (k, n) = s.split_once('/').ok_or_else(err)?;
        let (index, count) = (k.trim().parse::<usize>().map_err(|_| err())?, n.trim().parse::<usize>().map_err(|_| err())?);
        if index == 0 || count == 0 || index > count {
            return Err(err());
        }
        Ok(Shard { index, count })
    }
}

impl Shard {
    /// Whether the selected trial at position `i` belongs to this shard.
    pub fn holds(&self, i: usize) -> bool {
        i % self.count == self.index - 1
    }
}

/// The trials `opts` selects (`--trials`, in dataset order), of its shard.
///
/// Errors: `--trials` naming trials that are not in the dataset.
pub fn selected_trials<'a>(ds: &'a Dataset, opts: &RunOptions) -> Result<Vec<&'a Trial>> {
    if let Some(sel) = &opts.trials {
        let unknown: Vec<&String> = sel.iter().filter(|id| !ds.trials.iter().any(|t| &t.id == *id)).collect();
        if !unknown.is_empty() {
            let known: Vec<&str> = ds.trials.iter().map(|t| t.id.as_str()).collect();
            return Err(Error::Invalid(format!(
                "--trials names {} not in the dataset; expected some of {}",
                unknown.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "),
                known.join(", ")
            )));
        }
    }
    let mut out = Vec::new();
    let mut position = 0usize;
    for trial in &ds.trials {
        if let Some(sel) = &opts.trials {
            if !sel.contains(&trial.id) {
                continue;
            }
        }
        position += 1;
        if let Some(sh) = opts.shard {
            if !sh.holds(position - 1) {
                continue;
            }
        }
        out.push(trial);
    }
    Ok(out)
}

/// The jobs of a dataset: one per selected trial and plane.
pub fn jobs<'a>(ds: &'a Dataset, opts: &RunOptions) -> Result<Vec<Job<'a>>> {
    let planes = ds.maneuver.planes();
    let window = opts.settings.window_s.unwrap_or(ds.maneuver.default_window_s());
    if !(window.is_finite() && window > 0.0) {
        return Err(Error::Invalid(format!("--window-s {window}; expected a positive number of seconds")));
    }
    let mut v = Vec::new();
    for trial in selected_trials(ds, opts)? {
        let bytes = std::fs::read(&trial.file).map_err(|e| Error::io(&trial.file, e))?;
        for &plane in planes.iter().filter(|p| opts.planes.as_ref().is_none_or(|v| v.contains(p))) {
            let mut template = template_for(opts.template.as_ref(), plane);
            if opts.settings.scale_by_subject {
                let (Some(mass_kg), Some(height_cm)) = (trial.subject.mass_kg, trial.subject.height_cm) else {
                    return Err(Error::input(
                        Diagnostic::new(
                            ds.dir.join("dataset.json"),
                            format!("trial {}: --scale-by-subject needs subject.mass_kg and subject.height_cm", trial.id),
                        )
                        .field("subject"),
                    ));
                };
                template = crate::modelfile::scale_to_subject(&template, mass_kg, height_cm / 100.0);
                template.fit = None;
            }
            let mut warm = Vec::new();
            let mut warm_bytes = Vec::new();
            if let Some(dir) = &opts.settings.warm_from {
                let f = fit_file(dir, ds, &trial.id, plane);
                if let Ok(text) = std::fs::read_to_string(&f) {
                    let m = ModelFile::from_json_str(&text, &f)?;
                    warm_bytes.extend_from_slice(text.as_bytes());
                    warm.push(m);
                }
            }
            let (onset_s, src) = trial.onset_s(plane).ok_or_else(|| {
                Error::input(Diagnostic::new(
                    &trial.file,
                    format!("no maneuver onset: |a_h| never stays at or above 0.05 g for 20 ms in the {} plane; give onset_s in dataset.json", plane.as_str()),
                ))
            })?;
            let settings_json = serde_json::to_string(&(&opts.settings, &template, plane, window)).map_err(|e| Error::Invalid(e.to_string()))?;
            let hash = format!("{:016x}", fnv1a(&[&bytes, settings_json.as_bytes(), env!("CARGO_PKG_VERSION").as_bytes(), &warm_bytes]));
            v.push(Job {
                trial,
                plane,
                template,
                onset_s,
                onset_source: src,
                window_s: window,
                file: fit_file(&opts.out_dir, ds, &trial.id, plane),
                hash,
                warm,
            });
        }
    }
    Ok(v)
}

/// A previous fit file with the same hash, if there is one.
pub fn reusable(job: &Job) -> Option<TrialFit> {
    let text = std::fs::read_to_string(&job.file).ok()?;
    let model = ModelFile::from_json_str(&text, &job.file).ok()?;
    let record: FitRecord = serde_json::from_value(model.fit.clone()?).ok()?;
    (record.hash == job.hash).then(|| TrialFit { model, record, reused: true, file: job.file.clone() })
}

/// Whether every selected trial of `ds` (every shard's) has an up-to-date fit file in
/// `opts.out_dir` (so that `--merge` would succeed).
///
/// Errors: those of [`jobs`].
pub fn up_to_date(ds: &Dataset, opts: &RunOptions) -> Result<bool> {
    let all = RunOptions { shard: None, ..opts.clone() };
    Ok(jobs(ds, &all)?.iter().all(|j| reusable(j).is_some()))
}

/// Fit every selected trial of `ds` in parallel; each trial's file is written atomically as soon
/// as it is done, then `summary.csv`. Results are in job order, independent of the thread count.
/// When `obs` is cancelled no further trial is started or written and the result is
/// [`Error::Cancelled`] (no `summary.csv`).
pub fn fit_dataset(ds: &Dataset, opts: &RunOptions, obs: &dyn Observer) -> Result<Vec<TrialFit>> {
    let jobs = jobs(ds, opts)?;
    if opts.merge {
        let missing: Vec<String> = jobs.iter().filter(|j| reusable(j).is_none()).map(|j| format!("{} ({})", j.trial.id, j.plane.as_str())).collect();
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
    obs.start("fitting", jobs.len() as u64);
    let run = || -> Vec<Result<TrialFit>> {
        jobs.par_iter()
            .map(|job| {
                if obs.cancelled() {
                    return Err(Error::Cancelled);
                }
                if !opts.force {
                    if let Some(f) = reusable(job) {
                        obs.item_done(&format!("{} ({}) up to date, skipped", job.trial.id, job.plane.as_str()));
                        return Ok(f);
                    }
                }
                let f = fit_job(job, &opts.settings, &name)?;
                if obs.cancelled() {
                    return Err(Error::Cancelled);
                }
                crate::io::write_json_atomic(&job.file, &f.model)?;
                obs.item_done(&format!(
                    "{} ({}): cost {:.4}, Tr {:.3} s, {} simulations, {:.2} s",
                    job.trial.id,
                    job.plane.as_str(),
                    f.record.cost,
                    f.model.controller.reaction_time_s,
                    f.record.n_simulations,
                    f.record.wall_time_s
                ));
                Ok(f)
            })
            .collect()
    };
    let results = crate::workers::install(opts.threads, run)?;
    obs.finish();
    let fits: Vec<TrialFit> = results.into_iter().collect::<Result<_>>()?;
    let summary = match opts.shard {
        Some(sh) => format!("summary.shard-{}-of-{}.csv", sh.index, sh.count),
        None => "summary.csv".into(),
    };
    crate::io::write_atomic(&opts.out_dir.join(summary), summary_csv(&fits).as_bytes())?;
    Ok(fits)
}

/// `summary.csv`: one row per trial and plane with every parameter and metric.
pub fn summary_csv(fits: &[TrialFit]) -> String {
    summary_rows(fits.iter().map(|f| (&f.record, f.record.plane.as_str())))
}

/// The rows of `summary.csv` for records with their plane's name.
pub fn summary_rows<'a, P: 'a>(records: impl Iterator<Item = (&'a FitRecord<P>, &'static str)> + Clone) -> String {
    let mut s = String::new();
    let Some((first, _)) = records.clone().next() else { return "trial_id,plane,cost\n".into() };
    let mut header = vec!["trial_id".to_string(), "plane".into(), "cost".into(), "onset_s".into(), "onset_source".into(), "window_s".into()];
    for p in &first.parameters {
        for suffix in ["", "_lower_95", "_upper_95", "_at_bound", "_identified"] {
            header.push(format!("{}{suffix}", p.name));
        }
    }
    for c in &first.channels {
        for suffix in ["rmse_deg", "peak_error_deg", "time_to_peak_error_s"] {
            header.push(format!("{}.{suffix}", c.name));
        }
    }
    header.extend(["n_simulations".into(), "wall_time_s".into(), "hash".into()]);
    s.push_str(&header.join(","));
    s.push('\n');
    for (r, plane) in records {
        let mut row =
            vec![r.trial_id.clone(), plane.into(), format!("{:.6}", r.cost), format!("{:.4}", r.onset_s), r.onset_source.clone(), format!("{}", r.window_s)];
        for p in &r.parameters {
            row.extend([
                format!("{:.6}", p.value),
                format!("{:.6}", p.lower_95),
                format!("{:.6}", p.upper_95),
                p.at_bound.to_string(),
                p.identified.to_string(),
            ]);
        }
        for c in &r.channels {
            row.extend([format!("{:.4}", c.rmse_deg), format!("{:.4}", c.peak_error_deg), format!("{:.4}", c.time_to_peak_error_s)]);
        }
        row.extend([r.n_simulations.to_string(), format!("{:.3}", r.wall_time_s), r.hash.clone()]);
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

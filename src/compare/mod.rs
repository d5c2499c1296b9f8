//! `occufit compare`: fit several model structures to every trial of a dataset and let the data
//! choose between them.
//!
//! Each candidate is a template (a model file whose `fit` block frees extension parameters, see
//! `extensions.md`); its fits are exactly those of `occufit fit` with that template, written
//! under `<out>/<candidate name>/`. The built-in ladder ([`ladder::ladder`]) starts at the base
//! model and adds one mechanism at a time, each step warm-started from the step before
//! (`FitSettings::warm_from`). Per trial and candidate: cost, RMSE and ISO/TS 18571 rating per
//! channel, parameters at a bound and identified, AIC and BIC; where a subject (`subject.id`)
//! has several trials, the fit of each predicts the subject's other trials (the prediction
//! cost, on their own pulse and onset, nothing refitted). The dataset's choice is [`RULE`].

pub mod ladder;

use crate::data::{preprocess, Dataset};
use crate::error::{Error, Result};
use crate::fit::settings::{fit_settings, FitOptions};
use crate::fit::{fit_dataset, FitSettings, RunOptions, Shard, TrialFit};
use crate::modelfile::ModelFile;
use crate::observe::Observer;
use crate::rating::rate;
use crate::signal::{Plane, Pulse};
use crate::sim::{simulate, SimOptions};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The rule by which the dataset's structure is chosen, as written into `compare.json`.
pub const RULE: &str = "among the eligible candidates, the lowest total BIC of the comparison (the sum over the trials of each trial's BIC); among those whose total BIC is within 2 of the lowest (no positive evidence against them), the one with the fewest parameters per trial (the earlier on a tie). A candidate is not eligible when a parameter it adds to the candidate before it sits at a bound in more than half of the trials: the data do not determine that mechanism (at its no-effect bound they do not use it), so its BIC gain is not evidence for it";

/// Share of trials above which a parameter at a bound makes its candidate ineligible ([`RULE`]).
pub const MAX_AT_BOUND_SHARE: f64 = 0.5;

/// BIC margin of [`RULE`].
pub const BIC_TIE: f64 = 2.0;

/// A channel moves enough to be rated when its measured peak |angle| over the fit window is at
/// least this, deg.
pub const MIN_RATED_PEAK_DEG: f64 = 3.0;

/// One model structure to fit.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// Name (also the folder of its fits).
    pub name: String,
    /// What it adds, in words.
    pub description: String,
    /// The template, with its `fit` block (`free`, `bounds`).
    pub template: ModelFile,
}

/// Which candidates to fit.
#[derive(Debug, Clone)]
pub enum Candidates {
    /// The built-in ladder.
    Ladder,
    /// Model files given by the user, in this order (named by their file stem; each warm-started
    /// from the one before).
    Models(Vec<PathBuf>),
}

/// How a comparison is run.
#[derive(Debug, Clone)]
pub struct CompareOptions {
    /// Output folder: `<out>/<candidate>/` fits, `<out>/templates/`, `compare.json`, `compare.csv`.
    pub out_dir: PathBuf,
    /// The candidates.
    pub candidates: Candidates,
    /// The fits' window, seed and search effort (as `occufit fit`'s).
    pub fit: FitOptions,
    /// Scale each candidate's template to the trial's subject.
    pub scale_by_subject: bool,
    /// Worker threads (`None`: all cores).
    pub threads: Option<usize>,
    /// Refit trials whose fit is up to date.
    pub force: bool,
    /// Only this shard of the trials (the comparison files are then not written).
    pub shard: Option<Shard>,
    /// Fit nothing: every fit must be up to date (from the shards); write the comparison.
    pub merge: bool,
}

/// One channel of one trial under one candidate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChannelEntry {
    /// Channel name, e.g. `head_pitch_deg`.
    pub name: String,
    /// RMSE over the fit window, deg.
    pub rmse_deg: f64,
    /// Measured peak |angle| over the window, deg.
    pub peak_measured_deg: f64,
    /// Whether the channel moves at least [`MIN_RATED_PEAK_DEG`] (rated in the totals).
    pub rated: bool,
    /// ISO/TS 18571 overall rating over the fit window (valid samples), when it can be computed.
    pub iso18571: Option<f64>,
    /// Its grade (excellent, good, fair, poor).
    pub grade: Option<String>,
}

/// Prediction of a subject's other trials by one trial's fit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Prediction {
    /// Per other trial of the same subject: its id and the cost of the prediction (the spec's
    /// cost on that trial's window, the fitted model run under that trial's pulse and onset).
    pub trials: Vec<(String, f64)>,
    /// Mean of those costs.
    pub mean_cost: f64,
    /// Other trials of the subject on which the fitted model gives no finite motion (a contact
    /// chattering under that pulse, see `SimOptions::max_switches`): left out of the mean, and
    /// named here with the reason.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failed: Vec<(String, String)>,
}

/// One trial under one candidate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialEntry {
    /// Trial id.
    pub trial_id: String,
    /// `subject.id`, if given.
    pub subject_id: Option<String>,
    /// Cost of the fit.
    pub cost: f64,
    /// Per channel goodness of fit.
    pub channels: Vec<ChannelEntry>,
    /// Number of fitted parameters.
    pub n_params: usize,
    /// Names of the parameters at a bound.
    pub at_bound: Vec<String>,
    /// Names of the parameters identified.
    pub identified: Vec<String>,
    /// AIC of the fit's residuals.
    pub aic: f64,
    /// BIC of the fit's residuals.
    pub bic: f64,
    /// Prediction of the subject's other trials (absent when the subject has no other trial).
    pub prediction: Option<Prediction>,
}

/// A candidate's totals over the dataset.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Totals {
    /// Sum of the trials' AIC.
    pub aic: f64,
    /// Sum of the trials' BIC.
    pub bic: f64,
    /// Fitted parameters per trial.
    pub n_params_per_trial: usize,
    /// Median cost.
    pub median_cost: f64,
    /// Per channel: median ISO/TS 18571 rating of the rated trials, and the fractions at or
    /// above 0.7 and 0.8.
    pub channels: BTreeMap<String, ChannelTotals>,
    /// Fraction of all fitted parameters (over the trials) at a bound.
    pub at_bound_fraction: f64,
    /// Fraction of all fitted parameters identified.
    pub identified_fraction: f64,
    /// Mean prediction cost over the trials with a prediction (`None` when no subject repeats).
    pub prediction_mean_cost: Option<f64>,
    /// Trials with a prediction.
    pub prediction_trials: usize,
}

/// One channel's totals.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChannelTotals {
    /// Trials in which the channel is rated (moves at least [`MIN_RATED_PEAK_DEG`]).
    pub rated_trials: usize,
    /// Median rating of those.
    pub median_iso18571: f64,
    /// Fraction of them rated >= 0.7.
    pub fraction_ge_0_7: f64,
    /// Fraction of them rated >= 0.8.
    pub fraction_ge_0_8: f64,
}

/// One candidate's results.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CandidateEntry {
    /// Name.
    pub name: String,
    /// What it adds.
    pub description: String,
    /// Its template file (`<out>/templates/<name>.json`).
    pub template_file: String,
    /// Folder of its fit files.
    pub fits_dir: String,
    /// Free parameters beyond the gains and Tr (paths).
    pub free: Vec<String>,
    /// Per trial.
    pub trials: Vec<TrialEntry>,
    /// Over the dataset.
    pub totals: Totals,
    /// Whether the candidate may be chosen ([`RULE`]).
    #[serde(default = "yes")]
    pub eligible: bool,
    /// Why not, when it is not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ineligible_because: Option<String>,
}

fn yes() -> bool {
    true
}

/// `compare.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompareFile {
    /// Dataset name.
    pub dataset: String,
    /// Plane of the fits.
    pub plane: Plane,
    /// The candidates in order.
    pub candidates: Vec<CandidateEntry>,
    /// Ladder steps left out, with the reason.
    pub skipped: Vec<(String, String)>,
    /// The chosen candidate's name.
    pub chosen: String,
    /// The rule of the choice ([`RULE`]).
    pub rule: String,
    /// How AIC and BIC are computed.
    pub information_formula: String,
    /// How the prediction cost is computed.
    pub prediction_definition: String,
    /// Which channels are rated.
    pub rated_channels: String,
    /// occufit version.
    pub occufit_version: String,
}

impl CompareFile {
    /// The chosen candidate's entry.
    pub fn chosen_entry(&self) -> Option<&CandidateEntry> {
        self.candidates.iter().find(|c| c.name == self.chosen)
    }

    /// Read `compare.json` from a comparison folder (or the file itself).
    pub fn load(path: &Path) -> Result<CompareFile> {
        let file = if path.is_dir() { path.join("compare.json") } else { path.to_path_buf() };
        let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
        serde_json::from_str(&text).map_err(|e| {
            Error::input(crate::error::Diagnostic::new(&file, format!("{e}; expected the compare.json that `occufit compare` writes")).at(e.line(), e.column()))
        })
    }
}

/// The structure a comparison chose: its fits folder, its template and the template's file.
///
/// Errors: `dir` holds no readable `compare.json`, or the chosen candidate's template cannot be
/// read.
pub fn chosen_structure(dir: &Path) -> Result<(PathBuf, ModelFile, PathBuf)> {
    let f = CompareFile::load(dir)?;
    let c =
        f.chosen_entry().ok_or_else(|| Error::Invalid(format!("{}: compare.json names `{}` as chosen but has no such candidate", dir.display(), f.chosen)))?;
    let base = if dir.is_dir() { dir.to_path_buf() } else { dir.parent().map(Path::to_path_buf).unwrap_or_default() };
    let tpath = base.join("templates").join(format!("{}.json", c.name));
    let template = ModelFile::load(&tpath)?;
    Ok((base.join(&c.name), template, tpath))
}

/// Ladder steps left out: (name, reason).
pub type Skipped = Vec<(String, String)>;

/// The candidates of `opts` for `ds` in `plane`, and skipped ladder steps.
pub fn candidates(ds: &Dataset, plane: Plane, which: &Candidates) -> Result<(Vec<Candidate>, Skipped)> {
    match which {
        Candidates::Ladder => Ok(ladder::ladder(ds, plane)),
        Candidates::Models(paths) => {
            let mut v: Vec<Candidate> = Vec::new();
            for p in paths {
                let template = ModelFile::load(p)?;
                let name = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
                if v.iter().any(|c| c.name == name) || name == "templates" {
                    return Err(Error::Invalid(format!(
                        "--models: two candidates named `{name}` (or the reserved name `templates`); expected distinct file names"
                    )));
                }
                v.push(Candidate { name, description: format!("model file {}", p.display()), template });
            }
            if v.is_empty() {
                return Err(Error::Invalid("--models names no file; expected A.json,B.json,...".into()));
            }
            Ok((v, Vec::new()))
        }
    }
}

/// Fit every candidate (in order, each warm-started from the one before) and, unless only a
/// shard was fitted, write `compare.json` and `compare.csv`. Returns the comparison (`None` for
/// a shard).
pub fn run_compare(ds: &Dataset, opts: &CompareOptions, obs: &dyn Observer) -> Result<Option<CompareFile>> {
    let planes = ds.maneuver.planes();
    if planes.len() != 1 {
        return Err(Error::Invalid(format!(
            "occufit compare fits one plane; the maneuver `{}` has {} (fit each plane's trials as a dataset of its own)",
            ds.maneuver.as_str(),
            planes.len()
        )));
    }
    let plane = planes[0];
    let (cands, skipped) = candidates(ds, plane, &opts.candidates)?;
    for c in &cands {
        if c.template.plane != plane {
            return Err(Error::Invalid(format!(
                "candidate `{}` is a {} model; the dataset's maneuver is in the {} plane",
                c.name,
                c.template.plane.as_str(),
                plane.as_str()
            )));
        }
    }
    let tdir = opts.out_dir.join("templates");
    std::fs::create_dir_all(&tdir).map_err(|e| Error::io(&tdir, e))?;
    let mut all: Vec<(Candidate, Vec<TrialFit>, FitSettings)> = Vec::new();
    let mut prev: Option<PathBuf> = None;
    for c in cands {
        let tfile = tdir.join(format!("{}.json", c.name));
        crate::io::write_json_atomic(&tfile, &c.template)?;
        let mut settings = fit_settings(&opts.fit, Some((&c.template, &tfile)))?;
        settings.scale_by_subject = opts.scale_by_subject;
        settings.warm_from = prev.clone();
        let dir = opts.out_dir.join(&c.name);
        let run = RunOptions {
            out_dir: dir.clone(),
            template: Some(c.template.clone()),
            template_path: Some(tfile),
            settings: settings.clone(),
            threads: opts.threads,
            trials: None,
            force: opts.force,
            shard: opts.shard,
            merge: opts.merge,
        };
        let fits = fit_dataset(ds, &run, obs)?;
        prev = Some(dir);
        all.push((c, fits, settings));
    }
    if opts.shard.is_some() {
        return Ok(None);
    }
    let pool = match opts.threads {
        Some(n) => Some(rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build().map_err(|e| Error::Invalid(format!("cannot start {n} threads: {e}")))?),
        None => None,
    };
    let build = || -> Result<Vec<CandidateEntry>> { all.iter().map(|(c, fits, s)| candidate_entry(ds, plane, c, fits, s, &opts.out_dir)).collect() };
    let entries = match &pool {
        Some(p) => p.install(build)?,
        None => build()?,
    };
    let mut entries = entries;
    common_criteria(&mut entries, &all.iter().map(|(_, f, _)| f.as_slice()).collect::<Vec<_>>());
    mark_eligible(&mut entries);
    let chosen = choose(&entries);
    let file = CompareFile {
        dataset: ds.name.clone(),
        plane,
        candidates: entries,
        skipped,
        chosen,
        rule: RULE.into(),
        information_formula: COMPARISON_CRITERIA.into(),
        prediction_definition: "for a trial whose subject (subject.id) has other trials: its fitted model (gains, Tr, every fitted block) run under each other trial's pulse with that trial's onset, scored by the spec's cost on that trial's window; nothing refitted".into(),
        rated_channels: format!("a channel is rated when its measured peak |angle| over the fit window is at least {MIN_RATED_PEAK_DEG} deg; ISO/TS 18571 over the fit window, valid samples"),
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    };
    crate::io::write_json_atomic(&opts.out_dir.join("compare.json"), &file)?;
    crate::io::write_atomic(&opts.out_dir.join("compare.csv"), compare_csv(&file).as_bytes())?;
    Ok(Some(file))
}

/// How the comparison's AIC and BIC are computed, as written into `compare.json`.
pub const COMPARISON_CRITERIA: &str = "per trial and angle channel c: sigma_c^2 = each candidate's own mean squared residual; n_eff_c = the AR(1) effective sample size n_c (1 - rho_c)/(1 + rho_c) of the residuals of the candidate that fits that trial best (lowest cost), the same for every candidate, so that the likelihoods are comparable (a candidate's own n_eff shrinks with a smooth misfit and would reward it); ln L = sum_c -n_eff_c/2 (ln(2 pi sigma_c^2) + 1); k = fitted parameters + one variance per channel; AIC = 2k - 2 ln L; BIC = k ln(sum_c n_eff_c) - 2 ln L; totals are sums over the trials";

/// Recompute every trial's AIC and BIC with the common effective sample sizes of
/// [`COMPARISON_CRITERIA`] and the totals from them. `fits[c]` are candidate c's fits in the
/// order of its entry's trials.
fn common_criteria(entries: &mut [CandidateEntry], fits: &[&[TrialFit]]) {
    let n_trials = entries.first().map(|e| e.trials.len()).unwrap_or(0);
    for t in 0..n_trials {
        let best = (0..entries.len()).min_by(|&a, &b| entries[a].trials[t].cost.total_cmp(&entries[b].trials[t].cost)).unwrap_or(0);
        let Some(info) = fits[best].get(t).and_then(|f| f.record.information.clone()) else { continue };
        let n_eff: Vec<f64> = info.channels.iter().map(|c| c.n_effective).collect();
        let n_sum: f64 = n_eff.iter().sum();
        for (e, f) in entries.iter_mut().zip(fits) {
            let Some(own) = f.get(t).and_then(|f| f.record.information.clone()) else { continue };
            if own.channels.len() != n_eff.len() {
                continue;
            }
            let ll: f64 = own.channels.iter().zip(&n_eff).map(|(c, &ne)| -0.5 * ne * ((2.0 * std::f64::consts::PI * c.variance_deg2).ln() + 1.0)).sum();
            let k = own.k as f64;
            e.trials[t].aic = 2.0 * k - 2.0 * ll;
            e.trials[t].bic = k * n_sum.max(1.0).ln() - 2.0 * ll;
        }
    }
    for e in entries.iter_mut() {
        e.totals.aic = e.trials.iter().map(|t| t.aic).sum();
        e.totals.bic = e.trials.iter().map(|t| t.bic).sum();
    }
}

/// Mark the candidates that add a parameter at a bound in more than [`MAX_AT_BOUND_SHARE`] of
/// the trials as not eligible ([`RULE`]).
pub fn mark_eligible(entries: &mut [CandidateEntry]) {
    for i in 1..entries.len() {
        let before: Vec<String> = entries[i - 1].free.clone();
        let n = entries[i].trials.len().max(1) as f64;
        let mut why = Vec::new();
        for p in entries[i].free.iter().filter(|p| !before.contains(p)) {
            let k = entries[i].trials.iter().filter(|t| t.at_bound.contains(p)).count();
            if k as f64 > MAX_AT_BOUND_SHARE * n {
                why.push(format!("{p} at a bound in {k} of {} trials", entries[i].trials.len()));
            }
        }
        if !why.is_empty() {
            entries[i].eligible = false;
            entries[i].ineligible_because = Some(why.join("; "));
        }
    }
}

/// The chosen candidate by [`RULE`].
pub fn choose(entries: &[CandidateEntry]) -> String {
    let min = entries.iter().filter(|e| e.eligible).map(|e| e.totals.bic).fold(f64::INFINITY, f64::min);
    let mut best: Option<&CandidateEntry> = None;
    for e in entries.iter().filter(|e| e.eligible) {
        if e.totals.bic <= min + BIC_TIE && best.is_none_or(|b| e.totals.n_params_per_trial < b.totals.n_params_per_trial) {
            best = Some(e);
        }
    }
    best.map(|b| b.name.clone()).unwrap_or_default()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Simulate `model` (onset `onset_s`) on trial `trial`'s pulse over its window from `onset_s`:
/// per channel of `channels`, the measured valid samples and the simulated values at their times.
struct Window {
    times: Vec<f64>,
    measured: Vec<Vec<Option<f64>>>,
    simulated: Vec<Vec<f64>>,
    names: Vec<String>,
}

fn simulate_window(trial: &crate::data::Trial, plane: Plane, model: &ModelFile, onset_s: f64, window_s: f64) -> Result<Window> {
    let a = trial.accel_h_mps2(plane).ok_or_else(|| Error::Invalid(format!("trial {}: no acceleration for the {} plane", trial.id, plane.as_str())))?;
    let pulse = Pulse::new(trial.time_s.clone(), a)?;
    let r = preprocess::window_range(&trial.time_s, onset_s, window_s);
    let times: Vec<f64> = trial.time_s[r.clone()].to_vec();
    let mut m = model.clone();
    m.fit = None;
    m.controller.onset_s = Some(onset_s);
    let sim = simulate(&m, &pulse, &times, &SimOptions::default())?;
    let mut measured = Vec::new();
    let mut simulated = Vec::new();
    let mut names = Vec::new();
    for (k, col) in sim.columns.iter().enumerate() {
        let Some(ch) = trial.angles.iter().find(|c| &c.name == col) else { continue };
        measured.push(ch.values_deg[r.clone()].to_vec());
        simulated.push(sim.angles_deg[k].clone());
        names.push(col.clone());
    }
    Ok(Window { times, measured, simulated, names })
}

/// The spec's cost of a window (all weights 1).
fn window_cost(w: &Window) -> f64 {
    let mut c = 0.0;
    for (m, s) in w.measured.iter().zip(&w.simulated) {
        let (mut sse, mut n, mut peak) = (0.0, 0usize, 0.0f64);
        for (y, x) in m.iter().zip(s) {
            if let Some(y) = y {
                sse += (x - y) * (x - y);
                n += 1;
                peak = peak.max(y.abs());
            }
        }
        if n > 0 {
            c += (sse / n as f64).sqrt() / peak.max(1.0);
        }
    }
    c
}

fn candidate_entry(ds: &Dataset, plane: Plane, c: &Candidate, fits: &[TrialFit], settings: &FitSettings, out: &Path) -> Result<CandidateEntry> {
    use rayon::prelude::*;
    let by_id: BTreeMap<&str, &TrialFit> = fits.iter().map(|f| (f.record.trial_id.as_str(), f)).collect();
    let trials: Vec<TrialEntry> = fits
        .par_iter()
        .map(|f| -> Result<TrialEntry> {
            let r = &f.record;
            let trial = ds.trials.iter().find(|t| t.id == r.trial_id).ok_or_else(|| Error::Invalid(format!("fit of unknown trial {}", r.trial_id)))?;
            let w = simulate_window(trial, plane, &f.model, r.onset_s, r.window_s)?;
            let mut channels = Vec::new();
            for (k, name) in w.names.iter().enumerate() {
                let (mut tt, mut ty, mut cy) = (Vec::new(), Vec::new(), Vec::new());
                for (i, y) in w.measured[k].iter().enumerate() {
                    if let Some(y) = y {
                        tt.push(w.times[i]);
                        ty.push(*y);
                        cy.push(w.simulated[k][i]);
                    }
                }
                let peak = ty.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                let rmse = if ty.is_empty() { 0.0 } else { (ty.iter().zip(&cy).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() / ty.len() as f64).sqrt() };
                let rt = rate((&tt, &ty), (&tt, &cy)).ok();
                channels.push(ChannelEntry {
                    name: name.clone(),
                    rmse_deg: rmse,
                    peak_measured_deg: peak,
                    rated: peak >= MIN_RATED_PEAK_DEG && rt.is_some(),
                    iso18571: rt.as_ref().map(|x| x.overall),
                    grade: rt.as_ref().map(|x| x.grade.as_str().to_string()),
                });
            }
            // Prediction of the subject's other trials.
            let prediction = match &trial.subject.id {
                Some(sid) => {
                    let mut preds = Vec::new();
                    let mut failed = Vec::new();
                    for other in ds.trials.iter().filter(|t| t.id != trial.id && t.subject.id.as_deref() == Some(sid.as_str())) {
                        let Some(of) = by_id.get(other.id.as_str()) else { continue };
                        match simulate_window(other, plane, &f.model, of.record.onset_s, of.record.window_s) {
                            Ok(wo) => preds.push((other.id.clone(), window_cost(&wo))),
                            Err(e) => failed.push((other.id.clone(), e.to_string())),
                        }
                    }
                    (!preds.is_empty()).then(|| {
                        let mean = preds.iter().map(|p| p.1).sum::<f64>() / preds.len() as f64;
                        Prediction { trials: preds, mean_cost: mean, failed }
                    })
                }
                None => None,
            };
            let info = r.information.clone().unwrap_or_else(|| crate::fit::identify::information_criteria(&[], r.parameters.len()));
            Ok(TrialEntry {
                trial_id: r.trial_id.clone(),
                subject_id: trial.subject.id.clone(),
                cost: r.cost,
                channels,
                n_params: r.parameters.len(),
                at_bound: r.parameters.iter().filter(|p| p.at_bound).map(|p| p.name.clone()).collect(),
                identified: r.parameters.iter().filter(|p| p.identified).map(|p| p.name.clone()).collect(),
                aic: info.aic,
                bic: info.bic,
                prediction,
            })
        })
        .collect::<Result<_>>()?;
    let n_all: usize = trials.iter().map(|t| t.n_params).sum();
    let mut costs: Vec<f64> = trials.iter().map(|t| t.cost).collect();
    let mut ch: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for t in &trials {
        for c in &t.channels {
            let e = ch.entry(c.name.clone()).or_default();
            if c.rated {
                e.push(c.iso18571.unwrap_or(0.0));
            }
        }
    }
    let channels = ch
        .into_iter()
        .map(|(name, mut v)| {
            let n = v.len();
            let f = |thr: f64, v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().filter(|&&x| x >= thr).count() as f64 / v.len() as f64 };
            let (a, b) = (f(0.7, &v), f(0.8, &v));
            (name, ChannelTotals { rated_trials: n, median_iso18571: median(&mut v), fraction_ge_0_7: a, fraction_ge_0_8: b })
        })
        .collect();
    let preds: Vec<f64> = trials.iter().filter_map(|t| t.prediction.as_ref().map(|p| p.mean_cost)).collect();
    let totals = Totals {
        aic: trials.iter().map(|t| t.aic).sum(),
        bic: trials.iter().map(|t| t.bic).sum(),
        n_params_per_trial: trials.first().map(|t| t.n_params).unwrap_or(0),
        median_cost: median(&mut costs),
        channels,
        at_bound_fraction: trials.iter().map(|t| t.at_bound.len()).sum::<usize>() as f64 / n_all.max(1) as f64,
        identified_fraction: trials.iter().map(|t| t.identified.len()).sum::<usize>() as f64 / n_all.max(1) as f64,
        prediction_mean_cost: (!preds.is_empty()).then(|| preds.iter().sum::<f64>() / preds.len() as f64),
        prediction_trials: preds.len(),
    };
    Ok(CandidateEntry {
        name: c.name.clone(),
        description: c.description.clone(),
        template_file: out.join("templates").join(format!("{}.json", c.name)).display().to_string(),
        fits_dir: out.join(&c.name).display().to_string(),
        free: settings.free.iter().map(|f| f.path.clone()).collect(),
        trials,
        totals,
        eligible: true,
        ineligible_because: None,
    })
}

/// `compare.csv`: one row per candidate and trial, then one `ALL` row per candidate.
pub fn compare_csv(f: &CompareFile) -> String {
    let chans: Vec<String> =
        f.candidates.first().and_then(|c| c.trials.first()).map(|t| t.channels.iter().map(|c| c.name.clone()).collect()).unwrap_or_default();
    let mut s = String::from("candidate,chosen,trial_id,n_params,cost,aic,bic,at_bound,identified,prediction_cost");
    for c in &chans {
        s.push_str(&format!(",{c}.rmse_deg,{c}.iso18571,{c}.rated"));
    }
    s.push('\n');
    let num = |x: Option<f64>| x.map(|v| format!("{v:.6}")).unwrap_or_default();
    for c in &f.candidates {
        let chosen = c.name == f.chosen;
        for t in &c.trials {
            s.push_str(&format!(
                "{},{},{},{},{:.6},{:.3},{:.3},{},{},{}",
                c.name,
                chosen,
                t.trial_id,
                t.n_params,
                t.cost,
                t.aic,
                t.bic,
                t.at_bound.len(),
                t.identified.len(),
                num(t.prediction.as_ref().map(|p| p.mean_cost))
            ));
            for name in &chans {
                match t.channels.iter().find(|x| &x.name == name) {
                    Some(x) => s.push_str(&format!(",{:.4},{},{}", x.rmse_deg, num(x.iso18571), x.rated)),
                    None => s.push_str(",,,"),
                }
            }
            s.push('\n');
        }
        let tt = &c.totals;
        s.push_str(&format!(
            "{},{},ALL,{},{:.6},{:.3},{:.3},{:.4},{:.4},{}",
            c.name,
            chosen,
            tt.n_params_per_trial,
            tt.median_cost,
            tt.aic,
            tt.bic,
            tt.at_bound_fraction,
            tt.identified_fraction,
            num(tt.prediction_mean_cost)
        ));
        for name in &chans {
            match tt.channels.get(name) {
                Some(x) => s.push_str(&format!(",,{},{}", num(Some(x.median_iso18571)), x.rated_trials)),
                None => s.push_str(",,,"),
            }
        }
        s.push('\n');
    }
    s
}

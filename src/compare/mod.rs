//! `occufit compare`: fit several model structures to every trial of a dataset and let the data
//! choose between them.
//!
//! Each candidate is a template (a model file whose `fit` block frees extension parameters, see
//! `extensions.md`); its fits are exactly those of `occufit fit` with that template, written
//! under `<out>/<candidate name>/`. The built-in candidates are chosen by forward selection over
//! the mechanisms of [`mechanisms::Mechanism`]: from the base model, every step fits each
//! mechanism not yet in the structure added to it (warm-started from the structure's fits, the
//! added numbers at their no-effect values, so no candidate ends above its parent), keeps the
//! one the criterion favours most, and stops when none is supported ([`RULE`]). Per trial and
//! candidate: cost, RMSE and ISO/TS 18571 rating per channel, parameters at a search bound, at a
//! physical limit and identified, AIC and BIC of the angle channels; a recorded belt force
//! compared with each belt candidate's prediction; where a subject (`subject.id`) has several
//! trials, the fit of each predicts the subject's other trials (the prediction cost, on their
//! own pulse and onset, nothing refitted).

pub mod combined;
pub mod mechanisms;

use crate::data::{preprocess, Dataset};
use crate::error::{Error, Result};
use crate::fit::settings::{fit_settings, FitOptions};
use crate::fit::{fit_dataset, up_to_date, FitSettings, RunOptions, Shard, TrialFit, BELT_CHANNEL};
use crate::modelfile::ModelFile;
use crate::observe::{Grouped, Observer, Prefixed};
use crate::rating::rate;
use crate::signal::{Plane, Pulse};
use crate::sim::{simulate, SimOptions};
use mechanisms::Mechanism;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The rule by which the dataset's structure is chosen, as written into `compare.json`.
pub const RULE: &str = "forward selection on the angle channels: start from the base model; at each step fit every mechanism not yet in the structure (whose prerequisites are) added to it, each warm-started from the structure's fits with the added numbers at their no-effect values; the step's best candidate is the one with the lowest total BIC of the comparison (the sum over the trials of each trial's BIC over the angle channels; among candidates within 2 of the lowest, the one with fewer parameters, then the earlier in the canonical order); it replaces the structure when its total BIC is lower than the structure's by more than 10 + 2 per trial (very strong evidence overall on the scale of Kass and Raftery, and positive evidence per trial) and it lowers the BIC of at least a quarter of the trials and of three (all of a smaller dataset: a mechanism of some bodies at least, not a fit of a few trials' noise), otherwise the selection stops and the structure is chosen. Where a parameter sits does not rule a candidate out: a parameter at a physical limit (a stiffness of 0, a reference weight of 1) is an estimate, and a mechanism the data do not use does not lower the BIC by more than its penalty";

/// The folder, in the comparison's, of the chosen structure's final fits (its population pass).
pub const CHOSEN_DIR: &str = "chosen";

/// A step's best candidate must lower the BIC of at least this many trials (all of them in a
/// smaller dataset), and of at least a quarter of them ([`RULE`]).
pub const MIN_TRIALS_BETTER: usize = 3;

/// Per trial, the step's BIC margin grows by this ([`RULE`]: positive evidence per trial).
pub const BIC_SUPPORT_PER_TRIAL: f64 = 2.0;

/// The BIC margin by which a step's best candidate must beat the structure ([`RULE`]).
pub const BIC_SUPPORT: f64 = 10.0;

/// Candidates within this of a step's lowest BIC are tied ([`RULE`]).
pub const BIC_TIE: f64 = 2.0;

/// A channel moves enough to be rated when its measured peak |angle| over the fit window is at
/// least this, deg.
pub const MIN_RATED_PEAK_DEG: f64 = 3.0;

/// The search of every candidate of the forward selection: `occufit fit`'s search of rich
/// structures at a lighter effort (eight swarms of 8 x 11 instead of 16 x 15, one start from
/// each, Levenberg-Marquardt of 3 and 18 Jacobians instead of 10 and 60), warm-started from the
/// parent's optimum with the added numbers at no effect and at a third and two thirds of their
/// ranges. The base model's fit is `occufit fit`'s own (global, profiled).
pub fn screening_settings(s: &FitSettings) -> FitSettings {
    let mut s = s.clone();
    let o = &mut s.optimizer;
    o.particles = (o.particles / 2).max(8);
    o.iterations = (o.iterations * 4 / 7).max(2);
    o.polish_starts = 1;
    o.polish_iterations = (o.polish_iterations * 3 / 10).max(10);
    o.probe_starts = 2;
    s
}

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
    /// Forward selection over the built-in mechanisms.
    Forward,
    /// Model files given by the user, in this order (named by their file stem; each warm-started
    /// from the one before; the lowest total BIC among them is chosen).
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
    /// Cost over the angle channels alone ([`angle_cost`]; the cost itself unless the belt
    /// force was fitted).
    #[serde(default)]
    pub angle_cost: f64,
    /// Per channel goodness of fit.
    pub channels: Vec<ChannelEntry>,
    /// Number of fitted parameters.
    pub n_params: usize,
    /// Names of the parameters at a search bound (not a physical limit).
    pub at_bound: Vec<String>,
    /// Names of the parameters at a physical limit (a stiffness of 0, a weight of 1, ...).
    #[serde(default)]
    pub at_limit: Vec<String>,
    /// Names of the parameters identified.
    pub identified: Vec<String>,
    /// AIC of the fit's residuals.
    pub aic: f64,
    /// BIC of the fit's residuals.
    pub bic: f64,
    /// Prediction of the subject's other trials (absent when the subject has no other trial).
    pub prediction: Option<Prediction>,
    /// The recorded belt force against the candidate's (a candidate with a belt, a trial that
    /// records it; [`BELT_CHECK`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt_force_check: Option<BeltCheck>,
}

/// A recorded belt force against a candidate's prediction ([`BELT_CHECK`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BeltCheck {
    /// RMSE over the fit window's valid samples, kN.
    #[serde(rename = "rmse_kN")]
    pub rmse_kn: f64,
    /// Recorded peak |F|, kN.
    #[serde(rename = "peak_measured_kN")]
    pub peak_measured_kn: f64,
    /// Predicted peak |F|, kN.
    #[serde(rename = "peak_simulated_kN")]
    pub peak_simulated_kn: f64,
    /// ISO/TS 18571 overall rating, when it can be computed.
    pub iso18571: Option<f64>,
    /// Whether the belt force was a channel of the fit (`--fit-belt-force`).
    pub fitted: bool,
}

/// The belt-force checks of a candidate over the trials.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BeltTotals {
    /// Trials with a check.
    pub trials: usize,
    /// Median RMSE, kN.
    #[serde(rename = "median_rmse_kN")]
    pub median_rmse_kn: f64,
    /// Median ISO/TS 18571 rating.
    pub median_iso18571: f64,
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
    /// Fraction of all fitted parameters (over the trials) at a search bound.
    pub at_bound_fraction: f64,
    /// Fraction of all fitted parameters at a physical limit.
    #[serde(default)]
    pub at_limit_fraction: f64,
    /// Fraction of all fitted parameters identified.
    pub identified_fraction: f64,
    /// Mean prediction cost over the trials with a prediction (`None` when no subject repeats).
    pub prediction_mean_cost: Option<f64>,
    /// Trials with a prediction.
    pub prediction_trials: usize,
    /// The belt-force checks (a candidate with a belt on trials that record it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt_force_check: Option<BeltTotals>,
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
    /// The step of the forward selection that fitted it (0: the base model; with `--models`,
    /// its position).
    #[serde(default)]
    pub step: usize,
    /// The structure it was added to (warm-started from), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<String>,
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
    /// Mechanisms not offered, with the reason.
    pub skipped: Vec<(String, String)>,
    /// The steps of the forward selection (empty with `--models`).
    #[serde(default)]
    pub steps: Vec<Step>,
    /// The chosen candidate's name.
    pub chosen: String,
    /// The folder of the chosen structure's final fits (`<out>/chosen/`: its global search; the
    /// base model's own fits when the base model is chosen).
    #[serde(default)]
    pub chosen_fits_dir: String,
    /// The chosen structure's final fits (when the selection's fits of it were refined by the
    /// global search); its numbers are those a user of the chosen structure gets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_fits: Option<CandidateEntry>,
    /// The rule of the choice ([`RULE`]).
    pub rule: String,
    /// How AIC and BIC are computed.
    pub information_formula: String,
    /// How the prediction cost is computed.
    pub prediction_definition: String,
    /// How a recorded belt force is checked ([`BELT_CHECK`]).
    #[serde(default)]
    pub belt_force_check_definition: String,
    /// Which channels are rated.
    pub rated_channels: String,
    /// occufit version.
    pub occufit_version: String,
}

impl CompareFile {
    /// The chosen structure's entry: its final fits when there are, else the selection's.
    pub fn chosen_entry(&self) -> Option<&CandidateEntry> {
        self.final_fits.as_ref().or_else(|| self.candidates.iter().find(|c| c.name == self.chosen))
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
    let fits = if f.chosen_fits_dir.is_empty() { base.join(&c.name) } else { base.join(Path::new(&f.chosen_fits_dir).file_name().unwrap_or_default()) };
    Ok((fits, template, tpath))
}

/// The structure a comparison of a combined series chose ([`combined::run`]).
#[derive(Debug, Clone)]
pub struct ChosenCombined {
    /// Its name (`coupled`, `coupled+lumbar`, ...).
    pub name: String,
    /// Its fits folder (`<dir>/<name>/`, one combined fit file per trial).
    pub fits_dir: PathBuf,
    /// The numbers its mechanisms free, with their search bounds (as the comparison fitted them).
    pub free: Vec<crate::fit::free::FreeParam>,
    /// The whole comparison (`compare.json`).
    pub comparison: combined::CombinedComparison,
}

/// The structure the comparison of a combined series in `dir` (its folder or its
/// `compare.json`) chose: `Ok(None)` when the file is the comparison of a planar series.
///
/// Errors: no readable `compare.json`; one that is neither comparison (message naming the
/// file); a chosen structure `planes-apart`, `planes-apart+<mechanisms>` or
/// `planes-apart-selected` (its fits are planar: the 2.5D population steps need a 2.5D structure).
pub fn chosen_combined(dir: &Path) -> Result<Option<ChosenCombined>> {
    let file = if dir.is_dir() { dir.join("compare.json") } else { dir.to_path_buf() };
    let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
    let comparison: combined::CombinedComparison = match serde_json::from_str(&text) {
        Ok(c) => c,
        Err(e) => {
            if serde_json::from_str::<CompareFile>(&text).is_ok() {
                return Ok(None);
            }
            return Err(Error::input(
                crate::error::Diagnostic::new(&file, format!("{e}; expected the compare.json that `occufit compare` writes")).at(e.line(), e.column()),
            ));
        }
    };
    if comparison.chosen.starts_with(combined::CANDIDATES[0]) {
        return Err(Error::input(
            crate::error::Diagnostic::new(
                &file,
                format!(
                    "the comparison chose `{0}` (planar fits); the 2.5D population steps need a 2.5D structure: give --fits of its folder `{0}` for the planar steps",
                    comparison.chosen
                ),
            )
            .field("chosen"),
        ));
    }
    let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let free = comparison
        .chosen
        .split('+')
        .skip(1)
        .map(|m| {
            combined::Mech25::from_name(m).ok_or_else(|| {
                Error::input(
                    crate::error::Diagnostic::new(&file, format!("the chosen structure `{}` names an unknown mechanism `{m}`", comparison.chosen))
                        .field("chosen"),
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let free = combined::free_of(&free);
    let fits_dir = base.join(comparison.chosen_fits_dir.as_deref().unwrap_or(&comparison.chosen));
    Ok(Some(ChosenCombined { name: comparison.chosen.clone(), fits_dir, free, comparison }))
}

/// Mechanisms not offered: (name, reason).
pub type Skipped = Vec<(String, String)>;

/// What a run of [`run_compare`] came to.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// The comparison is complete: `compare.json` and `compare.csv` are written.
    Done(Box<CompareFile>),
    /// Only a shard (or a merge of incomplete shards) ran: the forward selection waits for the
    /// fits of the named step's candidates for every trial (run the shards again, then
    /// `--merge`).
    Waiting {
        /// The step (0: the base model) whose fits are incomplete.
        step: usize,
        /// Its candidates.
        candidates: Vec<String>,
        /// Whether this run fitted a shard of them.
        fitted: bool,
    },
}

/// One step of the forward selection, as written into `compare.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Step {
    /// Step number (1: the first mechanism added to the base model).
    pub step: usize,
    /// The structure the step starts from.
    pub from: String,
    /// Its total BIC in the step's comparison.
    pub from_bic: f64,
    /// The candidates tried, with their total BIC in the step's comparison.
    pub tried: Vec<(String, f64)>,
    /// The step's best candidate.
    pub best: String,
    /// Its BIC minus the structure's (negative: better).
    pub delta_bic: f64,
    /// The trials whose BIC it lowers.
    #[serde(default)]
    pub trials_better: usize,
    /// Whether it replaced the structure.
    pub accepted: bool,
}

/// The comparison's common effective sample sizes, BIC, and the eligibility bookkeeping run
/// over `set` (indices into `entries`/`fits`); returns each member's total BIC.
fn totals_over(entries: &mut [CandidateEntry], fits: &[&[TrialFit]], set: &[usize]) -> Vec<f64> {
    let mut sub: Vec<CandidateEntry> = set.iter().map(|&i| entries[i].clone()).collect();
    let sub_fits: Vec<&[TrialFit]> = set.iter().map(|&i| fits[i]).collect();
    common_criteria(&mut sub, &sub_fits);
    sub.iter().map(|e| e.totals.bic).collect()
}

/// The index of the best of `tried` by total BIC `bic` ([`RULE`]: lowest; within [`BIC_TIE`],
/// fewer parameters, then the earlier).
fn best_of(tried: &[usize], bic: &[f64], n_params: &[usize]) -> usize {
    let min = bic.iter().copied().fold(f64::INFINITY, f64::min);
    let mut best: Option<usize> = None;
    for (k, &b) in bic.iter().enumerate() {
        if b <= min + BIC_TIE && best.is_none_or(|j| n_params[k] < n_params[j]) {
            best = Some(k);
        }
    }
    tried[best.unwrap_or(0)]
}

/// Fit several structures at once: `f` of every job, concurrently (rayon, in a pool of
/// `threads` workers or the current one; each fit's trials and searches are parallel within
/// it, so a step's structures and their trials share the cores instead of each structure
/// waiting for the slowest trial of the one before). One progress stage of `total` items
/// (`stage`) for all of them: `f` gets a [`Grouped`] observer under its job's name (`name_of`),
/// and fits in the pool it is called in (a fit asking for the pool's size of workers runs in it:
/// [`crate::workers::install`]). The results are
/// those of fitting one job after the other, in the jobs' order (every fit is deterministic
/// whatever the thread count); the first error in that order is returned.
pub(crate) fn concurrently<J: Sync, T: Send>(
    jobs: &[J],
    threads: Option<usize>,
    stage: &str,
    total: u64,
    obs: &dyn Observer,
    name_of: impl Fn(&J) -> String + Sync,
    f: impl Fn(&J, &dyn Observer) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    use rayon::prelude::*;
    obs.start(stage, total);
    let run = || -> Vec<Result<T>> { jobs.par_iter().map(|j| f(j, &Grouped { inner: obs, prefix: name_of(j) })).collect() };
    let results = crate::workers::install(threads, run)?;
    obs.finish();
    results.into_iter().collect()
}

/// Fit one candidate's trials (or a shard of them) under `opts`: its fits when every trial's
/// fit is there, `None` when only a shard ran or a merge found fits missing.
#[allow(clippy::too_many_arguments)]
fn fit_candidate(
    ds: &Dataset,
    plane: Plane,
    c: &Candidate,
    settings: &FitSettings,
    dir: &Path,
    opts: &CompareOptions,
    label: &str,
    obs: &dyn Observer,
) -> Result<Option<Vec<TrialFit>>> {
    let tfile = opts.out_dir.join("templates").join(format!("{}.json", c.name));
    crate::io::write_json_atomic(&tfile, &c.template)?;
    let run = RunOptions {
        out_dir: dir.to_path_buf(),
        template: Some(c.template.clone()),
        template_path: Some(tfile),
        settings: settings.clone(),
        threads: opts.threads,
        trials: None,
        force: opts.force,
        shard: None,
        merge: false,
        // A plane of a combined series (the planes-apart fit's own selection): that plane only.
        planes: (ds.maneuver.planes().len() > 1).then(|| vec![plane]),
    };
    let complete = !opts.force && up_to_date(ds, &run)?;
    let obs = Prefixed { inner: obs, prefix: format!("{label} {}", c.name) };
    if complete || (opts.shard.is_none() && !opts.merge) {
        return Ok(Some(fit_dataset(ds, &RunOptions { merge: complete, ..run }, &obs)?));
    }
    if let Some(sh) = opts.shard {
        fit_dataset(ds, &RunOptions { shard: Some(sh), ..run }, &obs)?;
    }
    Ok(None)
}

/// Settings of candidate `c` under `opts`.
fn settings_of(c: &Candidate, opts: &CompareOptions, tfile: &Path) -> Result<FitSettings> {
    let mut s = fit_settings(&opts.fit, Some((&c.template, tfile)))?;
    s.scale_by_subject = opts.scale_by_subject;
    Ok(s)
}

/// Fit the candidates and, once every fit is there, write `compare.json` and `compare.csv`.
/// With `--shard`, only the shard's trials of the first step whose fits are incomplete are
/// fitted ([`Outcome::Waiting`]); with `--merge`, nothing is fitted.
pub fn run_compare(ds: &Dataset, opts: &CompareOptions, obs: &dyn Observer) -> Result<Outcome> {
    let planes = ds.maneuver.planes();
    if planes.len() != 1 {
        return Err(Error::Invalid(format!(
            "occufit compare fits one plane; the maneuver `{}` has {} (fit each plane's trials as a dataset of its own)",
            ds.maneuver.as_str(),
            planes.len()
        )));
    }
    let plane = planes[0];
    if matches!(opts.candidates, Candidates::Forward) {
        refuse_forced_shards(opts.force, opts.shard.is_some(), &opts.out_dir)?;
    }
    let tdir = opts.out_dir.join("templates");
    std::fs::create_dir_all(&tdir).map_err(|e| Error::io(&tdir, e))?;
    match &opts.candidates {
        Candidates::Models(paths) => run_models(ds, plane, paths, opts, obs),
        Candidates::Forward => Ok(run_forward(ds, plane, opts, obs)?.0),
    }
}

/// `--force` with `--shard` in a comparison that goes by stages (forward selection, a combined
/// series) is refused: each round of shards and `--merge` takes the first stage whose fits are
/// not all there, and a forced shard refits its trials of the first stage every round, so no
/// stage after it would ever be reached. (With `--models` the comparison is one stage: a forced
/// shard refits its trials once and the merge loads them.)
///
/// Errors: both given.
pub(crate) fn refuse_forced_shards(force: bool, shard: bool, out_dir: &Path) -> Result<()> {
    if force && shard {
        return Err(Error::Invalid(format!(
            "--force with --shard: a sharded comparison goes stage by stage (each round of shards and --merge fits the first stage not yet complete), and a forced shard would refit the first stage every round; to fit again, remove `{}` (or the structures' folders in it) and run the shards without --force",
            out_dir.display()
        )));
    }
    Ok(())
}

/// A fitted candidate: its description, fits, settings, folder and (forward selection) its
/// mechanisms and step.
struct Fitted {
    cand: Candidate,
    fits: Vec<TrialFit>,
    settings: FitSettings,
    dir: PathBuf,
    step: usize,
    parent: Option<String>,
}

fn run_models(ds: &Dataset, plane: Plane, paths: &[PathBuf], opts: &CompareOptions, obs: &dyn Observer) -> Result<Outcome> {
    let cands = user_candidates(paths)?;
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
    let mut done: Vec<Fitted> = Vec::new();
    let mut prev: Option<PathBuf> = None;
    let mut waiting = false;
    for (i, c) in cands.iter().enumerate() {
        let tfile = opts.out_dir.join("templates").join(format!("{}.json", c.name));
        let mut settings = settings_of(c, opts, &tfile)?;
        settings.warm_from = prev.clone();
        let dir = opts.out_dir.join(&c.name);
        match fit_candidate(ds, plane, c, &settings, &dir, opts, &format!("model {}/{}", i + 1, cands.len()), obs)? {
            Some(fits) => done.push(Fitted { cand: c.clone(), fits, settings, dir: dir.clone(), step: i, parent: done.last().map(|f| f.cand.name.clone()) }),
            None => {
                if opts.shard.is_none() {
                    return Ok(Outcome::Waiting { step: i, candidates: vec![c.name.clone()], fitted: false });
                }
                waiting = true;
            }
        }
        prev = Some(dir);
    }
    if waiting {
        return Ok(Outcome::Waiting { step: 0, candidates: cands.iter().map(|c| c.name.clone()).collect(), fitted: true });
    }
    let all: Vec<usize> = (0..done.len()).collect();
    let mut entries = entries_of(ds, plane, &done, opts, Ratings::With)?;
    let fits: Vec<&[TrialFit]> = done.iter().map(|f| f.fits.as_slice()).collect();
    let bic = totals_over(&mut entries, &fits, &all);
    let n_params: Vec<usize> = entries.iter().map(|e| e.totals.n_params_per_trial).collect();
    let chosen = entries[best_of(&all, &bic, &n_params)].name.clone();
    let chosen_fits = chosen.clone();
    finish(ds, plane, entries, Vec::new(), Vec::new(), chosen, chosen_fits, None, opts)
}

fn user_candidates(paths: &[PathBuf]) -> Result<Vec<Candidate>> {
    let mut v: Vec<Candidate> = Vec::new();
    for p in paths {
        let template = ModelFile::load(p)?;
        let name = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
        if v.iter().any(|c| c.name == name) || name == "templates" || name == "chosen" {
            return Err(Error::Invalid(format!(
                "--models: two candidates named `{name}` (or a reserved name, `templates` or `chosen`); expected distinct file names"
            )));
        }
        v.push(Candidate { name, description: format!("model file {}", p.display()), template });
    }
    if v.is_empty() {
        return Err(Error::Invalid("--models names no file; expected A.json,B.json,...".into()));
    }
    Ok(v)
}

/// The forward selection in one plane of a combined series (the planes-apart fit's own
/// selection, `compare::combined`): as `occufit compare` on a planar series of that plane's
/// channels and pulses, files under `opts.out_dir`. Returns the outcome and, when it is done,
/// the chosen structure's final fits (its population pass).
pub(crate) fn select_in_plane(ds: &Dataset, plane: Plane, opts: &CompareOptions, obs: &dyn Observer) -> Result<(Outcome, Option<Vec<TrialFit>>)> {
    let tdir = opts.out_dir.join("templates");
    std::fs::create_dir_all(&tdir).map_err(|e| Error::io(&tdir, e))?;
    run_forward(ds, plane, opts, obs)
}

/// The forward selection: its outcome and, when it is done, the chosen structure's final fits.
fn run_forward(ds: &Dataset, plane: Plane, opts: &CompareOptions, obs: &dyn Observer) -> Result<(Outcome, Option<Vec<TrialFit>>)> {
    let skipped: Skipped = Mechanism::ALL.iter().filter_map(|m| m.offered(plane, ds).err().map(|why| (m.name().to_string(), why))).collect();
    let offered: Vec<Mechanism> = Mechanism::ALL.iter().copied().filter(|m| m.offered(plane, ds).is_ok()).collect();
    let cand_of = |set: &[Mechanism]| Candidate {
        name: mechanisms::structure_name(set),
        description: mechanisms::describe(set, plane),
        template: mechanisms::template(set, plane),
    };
    let mut done: Vec<Fitted> = Vec::new();
    // Step 0: the base model, `occufit fit`'s own fit.
    let base = cand_of(&[]);
    let tfile = opts.out_dir.join("templates").join("base.json");
    let base_settings = settings_of(&base, opts, &tfile)?;
    let dir = opts.out_dir.join(&base.name);
    match fit_candidate(ds, plane, &base, &base_settings, &dir, opts, "step 0:", obs)? {
        Some(fits) => done.push(Fitted { cand: base, fits, settings: base_settings, dir, step: 0, parent: None }),
        None => return Ok((Outcome::Waiting { step: 0, candidates: vec!["base".into()], fitted: opts.shard.is_some() }, None)),
    }
    let mut current: Vec<Mechanism> = Vec::new();
    let mut cur_idx = 0usize;
    let mut steps: Vec<Step> = Vec::new();
    // Each candidate's entry, computed once; its AIC and BIC are those of the comparison of
    // the step that fitted it (the base model's: of step 1).
    let mut entries: Vec<CandidateEntry> = entries_of(ds, plane, &done, opts, Ratings::Without)?;
    let mut dropped: Vec<Mechanism> = Vec::new();
    let mut failed_once: Vec<Mechanism> = Vec::new();
    for step in 1.. {
        let options: Vec<Mechanism> =
            offered.iter().copied().filter(|m| !current.contains(m) && !dropped.contains(m) && m.requires().iter().all(|r| current.contains(r))).collect();
        if options.is_empty() {
            break;
        }
        let mut tried = Vec::new();
        let mut missing = Vec::new();
        let mut jobs = Vec::new();
        for m in &options {
            let mut set = current.clone();
            set.push(*m);
            let c = cand_of(&set);
            let tfile = opts.out_dir.join("templates").join(format!("{}.json", c.name));
            let mut settings = screening_settings(&settings_of(&c, opts, &tfile)?);
            settings.warm_from = Some(done[cur_idx].dir.clone());
            let dir = opts.out_dir.join(&c.name);
            jobs.push((c, settings, dir));
        }
        // The step's candidates fitted at once (their fits are those of one after the other).
        let label = format!("step {step}:");
        let fitted = concurrently(
            &jobs,
            opts.threads,
            &format!("step {step}: fitting {} structures", jobs.len()),
            // A shard's structures fit its trials, a structure whose fits are all there loads
            // every trial's: a count without a bar then.
            if opts.shard.is_some() { 0 } else { (jobs.len() * ds.trials.len()) as u64 },
            obs,
            |(c, _, _)| c.name.clone(),
            |(c, settings, dir), o| fit_candidate(ds, plane, c, settings, dir, opts, &label, o),
        )?;
        for ((c, settings, dir), fits) in jobs.into_iter().zip(fitted) {
            match fits {
                Some(fits) => {
                    tried.push(done.len());
                    done.push(Fitted { cand: c, fits, settings, dir, step, parent: Some(done[cur_idx].cand.name.clone()) });
                }
                None => missing.push(c.name),
            }
        }
        if !missing.is_empty() {
            return Ok((Outcome::Waiting { step, candidates: missing, fitted: opts.shard.is_some() }, None));
        }
        entries.extend(entries_of(ds, plane, &done[entries.len()..], opts, Ratings::Without)?);
        // The step's comparison: the structure and its children (the common effective sample
        // sizes come from the best-fitting of them).
        let mut set = vec![cur_idx];
        set.extend(&tried);
        let mut sub: Vec<CandidateEntry> = set.iter().map(|&i| entries[i].clone()).collect();
        let sub_fits: Vec<&[TrialFit]> = set.iter().map(|&i| done[i].fits.as_slice()).collect();
        common_criteria(&mut sub, &sub_fits);
        for (k, &i) in set.iter().enumerate() {
            if k > 0 || step == 1 {
                entries[i].trials = sub[k].trials.clone();
                entries[i].totals.aic = sub[k].totals.aic;
                entries[i].totals.bic = sub[k].totals.bic;
            }
        }
        let from_bic = sub[0].totals.bic;
        let tb: Vec<f64> = sub[1..].iter().map(|e| e.totals.bic).collect();
        let tn: Vec<usize> = sub[1..].iter().map(|e| e.totals.n_params_per_trial).collect();
        let best = best_of(&tried, &tb, &tn);
        let delta = entries[best].totals.bic - from_bic;
        let k = set.iter().position(|&i| i == best).unwrap_or(0);
        let better = sub[k].trials.iter().zip(&sub[0].trials).filter(|(c, p)| c.bic < p.bic).count();
        let n_trials = sub[0].trials.len();
        let accepted = delta < -(BIC_SUPPORT + BIC_SUPPORT_PER_TRIAL * n_trials as f64) && better >= MIN_TRIALS_BETTER.max(n_trials.div_ceil(4)).min(n_trials);
        // A mechanism that lowered the criterion not at all in two steps is not tried again.
        for (k, m) in options.iter().enumerate() {
            if tb[k] >= from_bic {
                if failed_once.contains(m) {
                    dropped.push(*m);
                } else {
                    failed_once.push(*m);
                }
            }
        }
        steps.push(Step {
            step,
            from: done[cur_idx].cand.name.clone(),
            from_bic,
            tried: tried.iter().zip(&tb).map(|(&i, &b)| (done[i].cand.name.clone(), b)).collect(),
            best: done[best].cand.name.clone(),
            delta_bic: delta,
            trials_better: better,
            accepted,
        });
        if !accepted {
            break;
        }
        current.push(options[tried.iter().position(|&i| i == best).unwrap_or(0)]);
        cur_idx = best;
    }
    let chosen = done[cur_idx].cand.name.clone();
    // The population pass of the chosen structure (`<out>/chosen/`): parameters a trial's fit put
    // at a search bound are held at the population's median where that trial's BIC supports it.
    let c = done[cur_idx].cand.clone();
    let mut settings = done[cur_idx].settings.clone();
    settings.population = Some(crate::fit::Population::of(&done[cur_idx].fits));
    settings.warm_from = Some(done[cur_idx].dir.clone());
    let dir = opts.out_dir.join(CHOSEN_DIR);
    let Some(fits) = fit_candidate(ds, plane, &c, &settings, &dir, opts, "chosen (population pass):", obs)? else {
        return Ok((Outcome::Waiting { step: steps.len() + 1, candidates: vec![format!("{chosen} (population pass)")], fitted: opts.shard.is_some() }, None));
    };
    let fin = Fitted { cand: c, fits, settings, dir, step: done[cur_idx].step, parent: done[cur_idx].parent.clone() };
    // Ratings for the selection's path (the base model, each step's best) and the final fits.
    let mut path: Vec<usize> = vec![0];
    for st in &steps {
        if let Some(i) = done.iter().position(|f| f.cand.name == st.best) {
            path.push(i);
        }
    }
    for i in path {
        let mut rated = entries_of(ds, plane, &done[i..i + 1], opts, Ratings::With)?.remove(0);
        for (r, e) in rated.trials.iter_mut().zip(&entries[i].trials) {
            (r.aic, r.bic) = (e.aic, e.bic);
        }
        (rated.totals.aic, rated.totals.bic) = (entries[i].totals.aic, entries[i].totals.bic);
        entries[i] = rated;
    }
    let mut final_entry = entries_of(ds, plane, std::slice::from_ref(&fin), opts, Ratings::With)?.pop();
    if let Some(e) = &mut final_entry {
        // Its criterion beside the selection's fits of the structure (the same trials).
        let mut pair = vec![entries[cur_idx].clone(), e.clone()];
        common_criteria(&mut pair, &[done[cur_idx].fits.as_slice(), fin.fits.as_slice()]);
        *e = pair.pop().expect("two entries");
    }
    let out = finish(ds, plane, entries, skipped, steps, chosen, CHOSEN_DIR.into(), final_entry, opts)?;
    Ok((out, Some(fin.fits)))
}

/// Every fitted candidate's entry (in order) and the fits behind them.
fn entries_of(ds: &Dataset, plane: Plane, done: &[Fitted], opts: &CompareOptions, ratings: Ratings) -> Result<Vec<CandidateEntry>> {
    let build = || -> Result<Vec<CandidateEntry>> {
        done.iter()
            .map(|f| {
                let mut e = candidate_entry(ds, plane, &f.cand, &f.fits, &f.settings, &opts.out_dir, &f.dir, ratings)?;
                e.step = f.step;
                e.parent = f.parent.clone();
                Ok(e)
            })
            .collect()
    };
    crate::workers::install(opts.threads, build)?
}

/// Write `compare.json` and `compare.csv`.
#[allow(clippy::too_many_arguments)]
fn finish(
    ds: &Dataset,
    plane: Plane,
    entries: Vec<CandidateEntry>,
    skipped: Skipped,
    steps: Vec<Step>,
    chosen: String,
    chosen_fits_dir: String,
    final_fits: Option<CandidateEntry>,
    opts: &CompareOptions,
) -> Result<Outcome> {
    let file = CompareFile {
        dataset: ds.name.clone(),
        plane,
        candidates: entries,
        skipped,
        steps,
        chosen,
        chosen_fits_dir,
        final_fits,
        rule: RULE.into(),
        information_formula: COMPARISON_CRITERIA.into(),
        prediction_definition: "for a trial whose subject (subject.id) has other trials: its fitted model (gains, Tr, every fitted block) run under each other trial's pulse with that trial's onset, scored by the spec's cost on that trial's window; nothing refitted".into(),
        belt_force_check_definition: BELT_CHECK.into(),
        rated_channels: format!("a channel is rated when its measured peak |angle| over the fit window is at least {MIN_RATED_PEAK_DEG} deg; ISO/TS 18571 over the fit window, valid samples"),
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    };
    crate::io::write_json_atomic(&opts.out_dir.join("compare.json"), &file)?;
    crate::io::write_atomic(&opts.out_dir.join("compare.csv"), compare_csv(&file).as_bytes())?;
    Ok(Outcome::Done(Box::new(file)))
}

/// How a recorded belt force is compared with a candidate's, as written into `compare.json`.
pub const BELT_CHECK: &str = "for a candidate with a belt and a trial that records belt_force_kN: the fitted model's belt force over the fit window against the recording (RMSE in kN, peaks, ISO/TS 18571); a check of the prediction, not part of the criterion (unless --fit-belt-force, the fits do not see the belt force)";

/// How the comparison's AIC and BIC are computed, as written into `compare.json`.
pub const COMPARISON_CRITERIA: &str = "over the angle channels only, the same data for every candidate (a recorded belt force is not part of the criterion): per trial and angle channel c: sigma_c^2 = each candidate's own mean squared residual; n_eff_c = the AR(1) effective sample size n_c (1 - rho_c)/(1 + rho_c) of the residuals of the candidate whose angles fit that trial best (lowest sum of w_c RMSE_c / max(peak_c, 1 deg) over the angle channels), the same for every candidate, so that the likelihoods are comparable (a candidate's own n_eff shrinks with a smooth misfit and would reward it); ln L = sum_c -n_eff_c/2 (ln(2 pi sigma_c^2) + 1); k = fitted parameters + one variance per angle channel; AIC = 2k - 2 ln L; BIC = k ln(sum_c n_eff_c) - 2 ln L; totals are sums over the trials";

/// The angle channels of a fit's information (its belt-force channel left out), in order.
fn angle_information(f: &TrialFit) -> Option<Vec<crate::fit::identify::ChannelInformation>> {
    let info = f.record.information.as_ref()?;
    let n_seg = f.model.segments.len();
    Some(info.channels.iter().enumerate().filter(|(i, c)| c.name.as_deref().map_or(*i < n_seg, |n| n != BELT_CHANNEL)).map(|(_, c)| c.clone()).collect())
}

/// A fit's cost over its angle channels alone (the spec's cost without a belt-force channel).
pub fn angle_cost(f: &crate::fit::FitRecord) -> f64 {
    f.channels.iter().filter(|c| c.name != BELT_CHANNEL).map(|c| c.weight * c.rmse_deg / c.peak_measured_deg.abs().max(1.0)).sum()
}

/// Recompute every trial's AIC and BIC with the common effective sample sizes of
/// [`COMPARISON_CRITERIA`] and the totals from them. `fits[c]` are candidate c's fits in the
/// order of its entry's trials.
fn common_criteria(entries: &mut [CandidateEntry], fits: &[&[TrialFit]]) {
    let n_trials = entries.first().map(|e| e.trials.len()).unwrap_or(0);
    for t in 0..n_trials {
        let best = (0..entries.len()).min_by(|&a, &b| entries[a].trials[t].angle_cost.total_cmp(&entries[b].trials[t].angle_cost)).unwrap_or(0);
        let Some(info) = fits[best].get(t).and_then(angle_information) else { continue };
        let n_eff: Vec<f64> = info.iter().map(|c| c.n_effective).collect();
        let n_sum: f64 = n_eff.iter().sum();
        for (e, f) in entries.iter_mut().zip(fits) {
            let Some(own) = f.get(t).and_then(angle_information) else { continue };
            if own.len() != n_eff.len() {
                continue;
            }
            let ll = crate::fit::identify::log_likelihood_with(&own, n_eff.iter().copied());
            let k = (e.trials[t].n_params + own.len()) as f64;
            e.trials[t].aic = 2.0 * k - 2.0 * ll;
            e.trials[t].bic = k * n_sum.max(1.0).ln() - 2.0 * ll;
        }
    }
    for e in entries.iter_mut() {
        e.totals.aic = e.trials.iter().map(|t| t.aic).sum();
        e.totals.bic = e.trials.iter().map(|t| t.bic).sum();
    }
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
    /// The recorded belt force (valid samples) and the model's, kN, when both exist.
    belt: Option<(Vec<Option<f64>>, Vec<f64>)>,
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
    let belt = match (&trial.belt_force_kn, sim.belt_force_kn) {
        (Some(rec), Some(b)) => Some((rec[r.clone()].to_vec(), b)),
        _ => None,
    };
    Ok(Window { times, measured, simulated, names, belt })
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

fn belt_check(w: &Window, fitted: bool) -> Option<BeltCheck> {
    let (rec, sim) = w.belt.as_ref()?;
    belt_check_of(&w.times, rec, sim, fitted)
}

/// A recorded belt force (`None`: a gap) against a simulated one at the same `times` (kN):
/// [`BELT_CHECK`] over the recorded samples; `None` with fewer than two of them.
pub(crate) fn belt_check_of(times: &[f64], recorded: &[Option<f64>], simulated: &[f64], fitted: bool) -> Option<BeltCheck> {
    let (mut tt, mut ty, mut cy) = (Vec::new(), Vec::new(), Vec::new());
    for ((t, y), c) in times.iter().zip(recorded).zip(simulated) {
        if let Some(y) = y {
            tt.push(*t);
            ty.push(*y);
            cy.push(*c);
        }
    }
    if ty.len() < 2 {
        return None;
    }
    let rmse = (ty.iter().zip(&cy).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() / ty.len() as f64).sqrt();
    Some(BeltCheck {
        rmse_kn: rmse,
        peak_measured_kn: ty.iter().fold(0.0f64, |a, v| a.max(v.abs())),
        peak_simulated_kn: cy.iter().fold(0.0f64, |a, v| a.max(v.abs())),
        iso18571: rate((&tt, &ty), (&tt, &cy)).ok().map(|r| r.overall),
        fitted,
    })
}

/// The medians of a candidate's belt-force checks over the trials (`None` without any).
pub(crate) fn belt_totals<'a>(checks: impl Iterator<Item = &'a BeltCheck>) -> Option<BeltTotals> {
    let (mut rm, mut iso): (Vec<f64>, Vec<f64>) = checks.map(|b| (b.rmse_kn, b.iso18571.unwrap_or(0.0))).unzip();
    (!rm.is_empty()).then(|| BeltTotals { trials: rm.len(), median_rmse_kn: median(&mut rm), median_iso18571: median(&mut iso) })
}

/// Whether an entry's channels get their ISO/TS 18571 ratings (at 10 kHz with DTW they are most of
/// a comparison's time outside the fits: the selection's other candidates go without).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ratings {
    With,
    Without,
}

#[allow(clippy::too_many_arguments)]
fn candidate_entry(
    ds: &Dataset,
    plane: Plane,
    c: &Candidate,
    fits: &[TrialFit],
    settings: &FitSettings,
    out: &Path,
    dir: &Path,
    ratings: Ratings,
) -> Result<CandidateEntry> {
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
                let rt = if ratings == Ratings::With { rate((&tt, &ty), (&tt, &cy)).ok() } else { None };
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
            let info = r.information.clone().unwrap_or_else(|| crate::fit::identify::information_criteria(&[], &[], r.parameters.len()));
            let fitted_belt = r.channels.iter().any(|c| c.name == BELT_CHANNEL);
            Ok(TrialEntry {
                trial_id: r.trial_id.clone(),
                subject_id: trial.subject.id.clone(),
                cost: r.cost,
                angle_cost: angle_cost(r),
                channels,
                n_params: r.parameters.len(),
                at_bound: r.parameters.iter().filter(|p| p.at_bound).map(|p| p.name.clone()).collect(),
                at_limit: r.parameters.iter().filter(|p| p.at_limit).map(|p| p.name.clone()).collect(),
                identified: r.parameters.iter().filter(|p| p.identified).map(|p| p.name.clone()).collect(),
                aic: info.aic,
                bic: info.bic,
                prediction,
                belt_force_check: belt_check(&w, fitted_belt),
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
        .filter(|(_, v)| !v.is_empty())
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
        at_limit_fraction: trials.iter().map(|t| t.at_limit.len()).sum::<usize>() as f64 / n_all.max(1) as f64,
        identified_fraction: trials.iter().map(|t| t.identified.len()).sum::<usize>() as f64 / n_all.max(1) as f64,
        prediction_mean_cost: (!preds.is_empty()).then(|| preds.iter().sum::<f64>() / preds.len() as f64),
        prediction_trials: preds.len(),
        belt_force_check: belt_totals(trials.iter().filter_map(|t| t.belt_force_check.as_ref())),
    };
    Ok(CandidateEntry {
        name: c.name.clone(),
        description: c.description.clone(),
        template_file: out.join("templates").join(format!("{}.json", c.name)).display().to_string(),
        fits_dir: dir.display().to_string(),
        free: settings.free.iter().map(|f| f.path.clone()).collect(),
        trials,
        totals,
        step: 0,
        parent: None,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::{Collect, Event};

    /// Jobs that finish out of order (the first sleeps longest) come back in their order, in one
    /// stage of the caller's, their items under their names; the first failing job's error in
    /// the jobs' order is the one returned, whichever fails first in time.
    #[test]
    fn concurrent_fits_return_in_order_under_one_stage() {
        let obs = Collect::default();
        let jobs: Vec<u64> = vec![30, 20, 10, 0];
        let out = concurrently(
            &jobs,
            Some(4),
            "step 1: fitting 4 structures",
            4,
            &obs,
            |j| format!("s{j}"),
            |&j, o| {
                std::thread::sleep(std::time::Duration::from_millis(j));
                o.start("fitting", 1);
                o.item_done("V01");
                o.finish();
                Ok(j * 2)
            },
        )
        .unwrap();
        assert_eq!(out, vec![60, 40, 20, 0]);
        let ev = obs.events();
        assert_eq!(ev.first(), Some(&Event::Start("step 1: fitting 4 structures".into(), 4)));
        assert_eq!(ev.last(), Some(&Event::Finish));
        assert_eq!(ev.len(), 6, "one stage, four items: {ev:?}");
        for j in &jobs {
            assert!(ev.contains(&Event::ItemDone(format!("s{j}: V01"))), "{ev:?}");
        }
        let err = concurrently(
            &jobs,
            None,
            "x",
            4,
            &obs,
            |j| j.to_string(),
            |&j, _| {
                std::thread::sleep(std::time::Duration::from_millis(j));
                if j <= 20 {
                    Err(Error::Invalid(format!("job {j}")))
                } else {
                    Ok(j)
                }
            },
        );
        assert!(matches!(err, Err(Error::Invalid(m)) if m == "job 20"));
    }
}

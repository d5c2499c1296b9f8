//! `occufit compare` on a combined (braking and steering) series: do the two planes need one
//! coupled body? Three structures are fitted (`combined.md`, "Fitting a combined trial"):
//! - `planes-apart`: the planar model in each plane, fitted separately (occufit's planar fit of
//!   a combined maneuver; 2 x 9 parameters);
//! - `planar`: the 2.5D body with the thesis' controller (two planar laws superposed), one
//!   problem per trial (17 parameters);
//! - `coupled`: the 2.5D body with the 2.5D computed-torque controller (17 parameters).
//!
//! The criterion is the comparison's of the planar selection, on one set of data: per trial,
//! the BIC of the four angle channels, every candidate's channel variances counted with the
//! same effective sample sizes (those of the compared candidate that fits the trial best, the
//! lowest cost: among the three base structures, then among a step's parent and children),
//! `k` = fitted parameters plus one variance per channel; the structure with the lowest total
//! over the trials wins the base round, and the number of trials whose own BIC it lowers is
//! reported beside it.
//!
//! The forward selection then goes on from the better 2.5D structure (also when the
//! planes-apart fit won the base round: a bare 2.5D kernel lacks what the selection adds) in the
//! 2.5D form of the planar selection's mechanisms: an activation lag, a second lag, a neural delay, the head's
//! reference weight, passive lumbar and neck joints (both planes), a backrest, two lateral
//! bolsters and, where the series has a shoulder belt (`restraint` or a recorded
//! `belt_force_kN`), a belt with a 3D D-ring over the left or the right shoulder (one of the
//! two: `belt-left`, `belt-right`), each added at its no-effect value with the parent's fits as
//! warm starts (so a child never fits worse than its parent), by the planar rule: the best
//! child is taken when its total BIC is lower by more than 10 + 2 per trial and it lowers the
//! BIC of at least a quarter of the trials (and three); every mechanism not yet in is tried at
//! every step. A recorded belt force is not in the criterion:
//! each structure with a belt is checked against it ([`super::BELT_CHECK`]). The planes-apart fit is then given the
//! selected structure's mechanisms in their planar form (`planes-apart+<mechanisms>`: the planar
//! selection's blocks, per plane where they act), and the final choice is the lowest total BIC,
//! on their common samples, of the selected 2.5D structure, the planes-apart fit, the
//! planes-apart fit with those mechanisms (two bodies with the same blocks, coupled or apart)
//! and the planes-apart fit with a planar selection of its own in each plane
//! ([`SELECTED`]: a body apart whose planes need other blocks).
//! Every structure on the path is rated (ISO/TS 18571 of the four angle channels, channels that
//! move at least 3 deg).

use crate::compare::mechanisms::Mechanism;
use crate::compare::{belt_check_of, belt_totals, BeltCheck, BeltTotals, Candidates, CompareOptions, Outcome};
use crate::data::Dataset;
use crate::error::{Error, Result};
use crate::fit::combined::fit_dataset as fit_combined;
use crate::fit::free::FreeParam;
use crate::fit::identify::{log_likelihood_with, ChannelInformation, InformationCriteria};
use crate::fit::problem::{Evaluation, Target};
use crate::fit::{fit_dataset, RunOptions};
use crate::modelfile::combined::{CombinedFile, InternalModel};
use crate::observe::{Observer, Prefixed};
use crate::rating::rate;
use crate::signal::Plane;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The candidates of a combined comparison, in order.
pub const CANDIDATES: [&str; 3] = ["planes-apart", "planar", "coupled"];

/// The planes-apart fit with the structures its own planar selections chose (one per plane),
/// and the folder of its fits (`<id>.sagittal.json`, `<id>.lateral.json`).
pub const SELECTED: &str = "planes-apart-selected";

/// The folder of the planes-apart fit's own planar selections (`<plane>/`, each laid out as
/// `occufit compare` lays out a planar series' comparison).
pub const SELECTION_DIR: &str = "planes-apart-selection";

/// One candidate's totals.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CombinedCandidate {
    /// `planes-apart`, `planar`, `coupled`, or a 2.5D structure with mechanisms
    /// (`coupled+lag+delay`).
    pub name: String,
    /// Fitted parameters per trial.
    pub n_parameters: usize,
    /// Total BIC over the trials (angle channels, common effective samples).
    pub bic: f64,
    /// A base structure: its BIC minus the lowest of the three. A step's candidate: its BIC
    /// minus its parent's, both on the step's common effective samples.
    pub delta_bic: f64,
    /// Trials in which this candidate has the lowest BIC of the three base structures (for a
    /// step: in which it lowers its parent's).
    pub trials_best: usize,
    /// Median cost (the sum over the four channels of RMSE / max(peak, 1 deg)).
    pub median_cost: f64,
    /// Median RMSE per channel, deg.
    pub median_rmse_deg: BTreeMap<String, f64>,
    /// Per channel: the share of the trials whose channel moves at least 3 deg that rate at
    /// least 0.8 (ISO/TS 18571), and how many such trials there are.
    pub rated_0_8: BTreeMap<String, (f64, usize)>,
    /// Fraction of the parameters at a search bound.
    pub at_bound_fraction: f64,
    /// Its fits (a folder under the comparison's).
    pub fits_dir: String,
    /// A structure with a belt on a series that records `belt_force_kN`: its belt force against
    /// the recording ([`super::BELT_CHECK`]), beside the criterion, not in it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt_force_check: Option<BeltTotals>,
}

/// The comparison's result (`compare.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CombinedComparison {
    /// The dataset's name.
    pub dataset: String,
    /// The criterion in words.
    pub criterion: String,
    /// The candidates: the three base structures, then each step's.
    pub candidates: Vec<CombinedCandidate>,
    /// The steps of the forward selection from the best 2.5D structure: (candidate, total BIC
    /// change against its parent, trials it lowers, taken).
    pub steps: Vec<(String, f64, usize, bool)>,
    /// The chosen structure.
    pub chosen: String,
    /// The total BIC of the selected 2.5D structure minus the bare planes-apart fit's, on the
    /// finalists' common effective samples (the final choice is the finalist with the lowest
    /// total: the 2.5D structure, the planes-apart fit and, with mechanisms, the planes-apart fit
    /// with them); `None` for a shard.
    #[serde(default)]
    pub final_delta_bic_vs_planes_apart: Option<f64>,
    /// The total BIC of the selected 2.5D structure minus that of the planes-apart fit with the
    /// same mechanisms in their planar form (`planes-apart+<mechanisms>`), on the finalists'
    /// common effective samples; `None` when the selection added no mechanism, or for a shard.
    #[serde(default)]
    pub final_delta_bic_vs_planes_apart_with_mechanisms: Option<f64>,
    /// The folder (in the comparison's) of the chosen 2.5D structure's final fits: its
    /// population pass ([`super::CHOSEN_DIR`]); `None` when planes-apart is chosen (its fits are
    /// under `planes-apart/`) or for a shard.
    #[serde(default)]
    pub chosen_fits_dir: Option<String>,
    /// The planes-apart fit's own selection ([`SELECTED`]): per plane (`sagittal`, `lateral`)
    /// the structure the planar forward selection chose on that plane's channels (`base`,
    /// `lumbar+backrest`, ...); `None` for a shard.
    #[serde(default)]
    pub planes_apart_selection: Option<BTreeMap<String, String>>,
    /// The total BIC of the selected 2.5D structure minus that of [`SELECTED`], on the
    /// finalists' common effective samples; `None` when neither plane's selection added a
    /// mechanism (it is then the bare planes-apart fit), or for a shard.
    #[serde(default)]
    pub final_delta_bic_vs_planes_apart_selected: Option<f64>,
    /// Per trial: the base candidates' BIC, in [`CANDIDATES`] order.
    pub trials: BTreeMap<String, Vec<f64>>,
}

/// One fitted structure: per trial its channels' (variance, n_eff), parameter count, cost,
/// at-bound count and the ratings of its channels.
struct Fitted {
    name: String,
    per: BTreeMap<String, TrialInfo>,
}

/// A candidate's information per trial id.
type PerTrial = BTreeMap<String, TrialInfo>;

/// Per-trial information of a candidate.
struct TrialInfo {
    channels: BTreeMap<String, (f64, f64)>,
    k: usize,
    cost: f64,
    at_bound: usize,
    /// Channel -> (ISO/TS 18571 overall, peak |measured| deg).
    ratings: BTreeMap<String, (f64, f64)>,
    /// The recorded belt force against the fit's (a 2.5D structure with a belt, a trial that
    /// records it).
    belt: Option<BeltCheck>,
}

fn add_info(t: &mut TrialInfo, info: &Option<InformationCriteria>, params: usize, cost: f64, at_bound: usize) {
    if let Some(i) = info {
        for c in &i.channels {
            if let Some(n) = &c.name {
                if n.ends_with("_deg") {
                    t.channels.insert(n.clone(), (c.variance_deg2, c.n_effective));
                }
            }
        }
    }
    t.k += params;
    t.cost += cost;
    t.at_bound += at_bound;
}

fn new_info() -> TrialInfo {
    TrialInfo { channels: BTreeMap::new(), k: 0, cost: 0.0, at_bound: 0, ratings: BTreeMap::new(), belt: None }
}

/// ISO/TS 18571 of every angle target of an evaluation: channel -> (overall, peak).
fn rate_targets(targets: &[Target], out_times: &[f64], ev: &Evaluation) -> BTreeMap<String, (f64, f64)> {
    let mut out = BTreeMap::new();
    for (k, tg) in targets.iter().enumerate().filter(|(_, t)| t.name.ends_with("_deg")) {
        let tt: Vec<f64> = tg.index.iter().map(|&i| out_times[i]).collect();
        let cy: Vec<f64> = tg.index.iter().map(|&i| ev.simulated_deg[k][i]).collect();
        let peak = tg.value_deg.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if let Ok(r) = rate((&tt, &tg.value_deg), (&tt, &cy)) {
            out.insert(tg.name.clone(), (r.overall, peak));
        }
    }
    out
}

/// The planes-apart structure: both planes' planar fits per trial, rated.
fn fit_planes_apart(ds: &Dataset, opts: &RunOptions, obs: &dyn Observer, warm_dir: &Path) -> Result<BTreeMap<String, TrialInfo>> {
    let fits = fit_dataset(ds, opts, &Prefixed { inner: obs, prefix: "planes-apart".into() })?;
    write_planes_apart_warm(&fits, warm_dir)?;
    let rated = rate_planar(ds, opts, &fits)?;
    Ok(planar_info(&fits, rated))
}

/// Channel -> (ISO/TS 18571 overall, peak |measured| deg) of one fit (`None`: not rated).
type Ratings = Option<BTreeMap<String, (f64, f64)>>;

/// ISO/TS 18571 of every angle channel of planar fits made under `opts`.
fn rate_planar(ds: &Dataset, opts: &RunOptions, fits: &[crate::fit::TrialFit]) -> Result<Vec<Ratings>> {
    let jobs = crate::fit::jobs(ds, &RunOptions { shard: None, ..opts.clone() })?;
    Ok(fits
        .par_iter()
        .map(|f| {
            let job = jobs.iter().find(|j| j.trial.id == f.record.trial_id && j.plane == f.record.plane)?;
            crate::with_chain_size!(job.template.segments.len(), N => {
                let p = crate::fit::build_problem::<N>(job, &opts.settings).ok()?;
                let ev = p.evaluate_values(&p.space.layout.pack_model(&f.model));
                Some(rate_targets(&p.targets, &p.out_times, &ev))
            })
        })
        .collect())
}

/// Per trial, the information of both planes' planar fits together.
fn planar_info(fits: &[crate::fit::TrialFit], rated: Vec<Ratings>) -> BTreeMap<String, TrialInfo> {
    let mut per: BTreeMap<String, TrialInfo> = BTreeMap::new();
    for (f, r) in fits.iter().zip(rated) {
        let rec = &f.record;
        let t = per.entry(rec.trial_id.clone()).or_insert_with(new_info);
        add_info(t, &rec.information, rec.parameters.len(), rec.cost, rec.parameters.iter().filter(|p| p.at_bound).count());
        t.ratings.extend(r.unwrap_or_default());
    }
    per
}

/// The planes-apart structure with the mechanisms `set` in their planar
/// form in each plane ([`Mech25::planar`]; the planar selection's templates, bounds and no-effect
/// starts), warm-started from the planes-apart fits: the same mechanisms as the selected 2.5D
/// structure, so that the final choice compares two bodies with the same blocks (one coupled, one
/// apart) rather than a 2.5D body with blocks against a bare planar one. Fits in
/// `base.out_dir/<name>/` (`<id>.<plane>.json`, one `summary.csv` of both planes). `None` while
/// the fits wait for shards ([`pass_of`]).
fn fit_planes_apart_with(ds: &Dataset, base: &RunOptions, set: &[Mech25], name: &str, obs: &dyn Observer) -> Result<Option<PerTrial>> {
    let dir = base.out_dir.join(name);
    let planes = [Plane::Sagittal, Plane::Lateral];
    let mut opts = Vec::new();
    for plane in planes {
        let mech: Vec<Mechanism> = set.iter().filter_map(|m| m.planar(plane)).collect();
        let template = crate::compare::mechanisms::template(&mech, plane);
        let tfile = base.out_dir.join("templates").join(format!("{name}.{}.json", plane.as_str()));
        crate::io::write_json_atomic(&tfile, &template)?;
        let mut settings = base.settings.clone();
        settings.free = Vec::new();
        crate::fit::settings_from_template(&template, &tfile, &mut settings)?;
        settings.warm_from = Some(base.out_dir.join(CANDIDATES[0]));
        let o = RunOptions { out_dir: dir.clone(), template: Some(template), template_path: Some(tfile), settings, planes: Some(vec![plane]), ..base.clone() };
        opts.push((plane, o));
    }
    let Some(pass) = pass_of(base, || all_of(opts.iter().map(|(_, o)| crate::fit::up_to_date(ds, o))))? else { return Ok(None) };
    // Both planes at once (each plane's fits are those of one run after the other).
    let per_plane = super::concurrently(
        &opts,
        base.threads,
        &format!("{name}: fitting both planes"),
        (planes.len() * pass.trials(ds.trials.len())) as u64,
        obs,
        |(plane, _)| format!("{name} ({})", plane.as_str()),
        |(_, o), ob| {
            let o = pass.apply(o.clone());
            let f = fit_dataset(ds, &o, ob)?;
            let r = rate_planar(ds, &o, &f)?;
            Ok((f, r))
        },
    )?;
    if !pass.complete() {
        return Ok(None);
    }
    let mut fits = Vec::new();
    let mut rated = Vec::new();
    for (f, r) in per_plane {
        fits.extend(f);
        rated.extend(r);
    }
    // Each plane's run wrote its own `summary.csv`: one of both.
    crate::io::write_atomic(&dir.join("summary.csv"), crate::fit::summary_csv(&fits).as_bytes())?;
    Ok(Some(planar_info(&fits, rated)))
}

/// The planes-apart fit's own selection once done: its fits (`None`: the bare planes-apart fit)
/// and each plane's chosen structure.
type OwnSelection = (Option<PerTrial>, BTreeMap<String, String>);

/// The planes-apart fit's own selection: in each plane, the planar forward selection (as
/// `occufit compare` on a planar series: its mechanisms, rule and population pass) on that
/// plane's channels, under `planar`'s settings, in `<out>/planes-apart-selection/<plane>/`.
/// Returns the per-trial information of both planes' chosen fits together (copied to
/// `<out>/planes-apart-selected/`, with one `summary.csv`), or `None` when neither plane's
/// selection added a mechanism (the fit is then the bare planes-apart fit), and each plane's
/// chosen structure; `None` while either plane's selection waits for shards (`--shard`,
/// `--merge`: each goes as far as the shards have fitted it).
fn fit_planes_apart_selected(ds: &Dataset, planar: &CompareOptions, obs: &dyn Observer) -> Result<Option<OwnSelection>> {
    let mut fits = Vec::new();
    let mut rated: Vec<Ratings> = Vec::new();
    let mut chosen = BTreeMap::new();
    let planes = [Plane::Sagittal, Plane::Lateral];
    // Both planes' selections at once (each is the selection one run after the other makes).
    let selections = super::concurrently(
        &planes,
        planar.threads,
        "planes-apart selection: both planes",
        0,
        obs,
        |plane| format!("planes-apart selection ({})", plane.as_str()),
        |&plane, o| {
            let opts = CompareOptions {
                out_dir: planar.out_dir.join(SELECTION_DIR).join(plane.as_str()),
                candidates: Candidates::Forward,
                // The shards' and the merge's: each plane's selection goes as far as the shards
                // have fitted it (`compare::run_forward`).
                ..planar.clone()
            };
            crate::compare::select_in_plane(ds, plane, &opts, o)
        },
    )?;
    if selections.iter().any(|(o, _)| matches!(o, Outcome::Waiting { .. })) {
        return Ok(None);
    }
    for (plane, (outcome, f)) in planes.into_iter().zip(selections) {
        let (Outcome::Done(file), Some(f)) = (outcome, f) else {
            return Err(Error::Invalid(format!("the planes-apart selection in the {} plane did not finish", plane.as_str())));
        };
        let entry = file.final_fits.as_ref();
        for fit in &f {
            let trial = entry.and_then(|e| e.trials.iter().find(|t| t.trial_id == fit.record.trial_id));
            rated.push(trial.map(|t| t.channels.iter().filter_map(|c| c.iso18571.map(|r| (c.name.clone(), (r, c.peak_measured_deg)))).collect()));
        }
        chosen.insert(plane.as_str().to_string(), file.chosen.clone());
        fits.extend(f);
    }
    if chosen.values().all(|c| *c == crate::compare::mechanisms::structure_name(&[])) {
        return Ok(Some((None, chosen)));
    }
    // Both planes' chosen fits in one folder, as a planes-apart fit's (`--fits DIR`).
    let dir = planar.out_dir.join(SELECTED);
    for f in &fits {
        let bytes = std::fs::read(&f.file).map_err(|e| Error::io(&f.file, e))?;
        crate::io::write_atomic(&crate::fit::fit_file(&dir, ds, &f.record.trial_id, f.record.plane), &bytes)?;
    }
    crate::io::write_atomic(&dir.join("summary.csv"), crate::fit::summary_csv(&fits).as_bytes())?;
    Ok(Some((Some(planar_info(&fits, rated)), chosen)))
}

/// Per trial, the planes-apart fit as a 2.5D warm start: the sagittal fit's gains on the `theta`
/// rows, the lateral fit's on the `psi` rows, each plane's `Tr` (`reaction_time_s` per plane; a
/// one-`Tr` structure starts from each). The 2.5D base structures start their searches there too,
/// so a 2.5D fit is never worse than the planes-apart solution evaluated in its own model: the
/// two differ by the coupling alone (`combined.md`: within about 0.8 deg with the `coupled`
/// controller), and the 17-parameter search without a profile can otherwise end above it.
fn write_planes_apart_warm(fits: &[crate::fit::TrialFit], dir: &Path) -> Result<()> {
    let mut by_trial: BTreeMap<&str, [Option<&crate::fit::TrialFit>; 2]> = BTreeMap::new();
    for f in fits {
        let slot = if f.record.plane == crate::signal::Plane::Sagittal { 0 } else { 1 };
        by_trial.entry(f.record.trial_id.as_str()).or_default()[slot] = Some(f);
    }
    for (id, pair) in by_trial {
        let [Some(sag), Some(lat)] = pair else { continue };
        let mut m = CombinedFile::default_model();
        if sag.model.segments.len() != m.segments.len() || lat.model.segments.len() != m.segments.len() {
            continue;
        }
        m.controller.gains.sagittal = sag.model.controller.gains.clone();
        m.controller.gains.lateral = lat.model.controller.gains.clone();
        m.controller.reaction_time_s = crate::modelfile::combined::ReactionTime::PerPlane {
            sagittal: sag.model.controller.reaction_time_s,
            lateral: lat.model.controller.reaction_time_s,
        };
        std::fs::create_dir_all(dir).map_err(|e| Error::Invalid(format!("{}: cannot create: {e}", dir.display())))?;
        crate::io::write_json_atomic(&dir.join(format!("{id}.json")), &m)?;
    }
    Ok(())
}

/// The name suffix of the chosen structure's population pass among the candidates.
pub const PASS_SUFFIX: &str = " (population pass)";

/// The population of a 2.5D structure's fits of the trials `ids` (their files in `dir`).
fn population_of(dir: &Path, ids: &[String]) -> Result<crate::fit::Population> {
    let mut recs = Vec::new();
    for id in ids {
        let f = dir.join(format!("{id}.json"));
        let text = std::fs::read_to_string(&f).map_err(|e| Error::io(&f, e))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Invalid(format!("{}: {e}", f.display())))?;
        let rec: crate::fit::FitRecord<crate::modelfile::combined::CombinedTag> =
            serde_json::from_value(v["fit"].clone()).map_err(|e| Error::Invalid(format!("{}: fit block: {e}", f.display())))?;
        recs.push(rec);
    }
    Ok(crate::fit::Population::of_records(&recs))
}

/// A 2.5D structure: one fit per trial, rated.
fn fit_25d(ds: &Dataset, opts: &RunOptions, template: &CombinedFile, name: &str, obs: &dyn Observer) -> Result<BTreeMap<String, TrialInfo>> {
    let fits = fit_combined(ds, opts, template, &Prefixed { inner: obs, prefix: name.into() })?;
    let jobs = crate::fit::combined::jobs(ds, &RunOptions { shard: None, ..opts.clone() }, template)?;
    let rated: Vec<(Ratings, Option<BeltCheck>)> = fits
        .par_iter()
        .map(|f| {
            let Some(job) = jobs.iter().find(|j| j.trial.id == f.record.trial_id) else { return (None, None) };
            let ratings = crate::with_combined_size!(template.segments.len(), Q => {
                crate::fit::combined::build_problem::<Q>(job, &opts.settings).ok().map(|p| {
                    let ev = p.evaluate_values(&crate::fit::combined::pack(&p.space.layout, &f.model));
                    rate_targets(&p.targets, &p.out_times, &ev)
                })
            });
            (ratings, belt_check_25d(job.trial, f, opts.settings.fit_belt_force))
        })
        .collect();
    let mut per: BTreeMap<String, TrialInfo> = BTreeMap::new();
    for (f, (r, belt)) in fits.iter().zip(rated) {
        let rec = &f.record;
        let t = per.entry(rec.trial_id.clone()).or_insert_with(new_info);
        add_info(t, &rec.information, rec.parameters.len(), rec.cost, rec.parameters.iter().filter(|p| p.at_bound).count());
        t.ratings = r.unwrap_or_default();
        t.belt = belt;
    }
    Ok(per)
}

/// A 2.5D fit's belt force over its window against the trial's recording ([`super::BELT_CHECK`]):
/// `None` without a belt in the fitted model or a recorded belt force, or when it does not
/// simulate.
fn belt_check_25d(trial: &crate::data::Trial, f: &crate::fit::combined::CombinedFit, fitted: bool) -> Option<BeltCheck> {
    let (Some(rec), Some(_)) = (&trial.belt_force_kn, &f.model.belt) else { return None };
    let r = crate::data::preprocess::window_range(&trial.time_s, f.record.onset_s, f.record.window_s);
    let times = &trial.time_s[r.clone()];
    let mut m = f.model.clone();
    m.fit = None;
    m.controller.onset_s = Some(f.record.onset_s);
    let loads = crate::fit::combined::loads_of(trial).ok()?;
    let sim = crate::sim::combined::simulate(&m, &loads, times, &crate::sim::SimOptions::default()).ok()?;
    belt_check_of(times, &rec[r], sim.belt_force_kn.as_deref()?, fitted)
}

/// Per trial, the BIC of every member of `set` over the four angle channels, the channel
/// variances counted on common effective samples: those of the member that fits the trial best
/// (the lowest cost), as the planar comparison's criterion does. A fixed reference would count
/// a channel its smooth misfit leaves with few effective samples as nearly uninformative, so
/// that a structure mending that channel could not win.
fn bics(set: &[&Fitted]) -> Result<Vec<BTreeMap<String, f64>>> {
    let mut out = vec![BTreeMap::new(); set.len()];
    let Some(first) = set.first() else { return Ok(out) };
    for id in first.per.keys() {
        let per: Vec<&TrialInfo> =
            set.iter().map(|f| f.per.get(id).ok_or_else(|| Error::Invalid(format!("trial {id}: no {} fit", f.name)))).collect::<Result<_>>()?;
        let r = per.iter().min_by(|a, b| a.cost.total_cmp(&b.cost)).expect("non-empty set");
        let names: Vec<&String> = r.channels.keys().collect();
        let n_eff: Vec<f64> = names.iter().map(|n| r.channels[*n].1).collect();
        let n_total: f64 = n_eff.iter().sum();
        for (o, t) in out.iter_mut().zip(&per) {
            let own: Vec<ChannelInformation> = names
                .iter()
                .map(|n| {
                    let (v, ne) = t.channels.get(*n).copied().unwrap_or((f64::INFINITY, 0.0));
                    ChannelInformation { name: Some((*n).clone()), variance_deg2: v, n_effective: ne }
                })
                .collect();
            let ll = log_likelihood_with(&own, n_eff.iter().copied());
            let k = t.k + names.len();
            o.insert(id.clone(), k as f64 * n_total.max(1.0).ln() - 2.0 * ll);
        }
    }
    Ok(out)
}

/// A freed number's path and search bounds.
pub type Freed = (&'static str, [f64; 2]);

/// The shoulder belt's freed numbers (either shoulder): its stiffness and its slack.
const BELT_FREED: &[Freed] = &[("belt.stiffness_n_per_m", [0.0, 100000.0]), ("belt.slack_m", [0.0, 0.06])];

/// A 2.5D mechanism of the forward selection. The passive joints act in both planes; the
/// backrest and the two bolsters are the walls of `occufit model --example --plane combined`,
/// the belts its shoulder belt over either shoulder (offered only with a shoulder belt,
/// [`offered`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Mech25 {
    /// One activation lag.
    Lag,
    /// The second lag (after the first).
    Lag2,
    /// A neural delay.
    Delay,
    /// The head's reference weight.
    HeadWeight,
    /// A lumbar passive joint.
    Lumbar,
    /// A neck passive joint.
    Neck,
    /// The backrest.
    Backrest,
    /// The two side bolsters.
    Supports,
    /// The shoulder belt over the left shoulder.
    BeltLeft,
    /// The shoulder belt over the right shoulder.
    BeltRight,
}

impl Mech25 {
    /// Every mechanism, in the order of the selection's names.
    pub const ALL: [Mech25; 10] = [
        Mech25::Lag,
        Mech25::Lag2,
        Mech25::Delay,
        Mech25::HeadWeight,
        Mech25::Lumbar,
        Mech25::Neck,
        Mech25::Backrest,
        Mech25::Supports,
        Mech25::BeltLeft,
        Mech25::BeltRight,
    ];

    /// Its name in a structure's name (`coupled+lag+belt-left`).
    pub fn name(self) -> &'static str {
        match self {
            Mech25::Lag => "lag",
            Mech25::Lag2 => "lag2",
            Mech25::Delay => "delay",
            Mech25::HeadWeight => "head-weight",
            Mech25::Lumbar => "lumbar",
            Mech25::Neck => "neck",
            Mech25::Backrest => "backrest",
            Mech25::Supports => "supports",
            Mech25::BeltLeft => "belt-left",
            Mech25::BeltRight => "belt-right",
        }
    }

    /// The mechanism of a name, if any.
    pub fn from_name(name: &str) -> Option<Mech25> {
        Mech25::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether it is a shoulder belt.
    pub fn is_belt(self) -> bool {
        matches!(self, Mech25::BeltLeft | Mech25::BeltRight)
    }

    /// The numbers it frees, with the planar selection's search bounds.
    pub fn freed(self) -> &'static [Freed] {
        match self {
            Mech25::Lag => &[("controller.activation.activation_tau_s", [0.0, 0.2])],
            Mech25::Lag2 => &[("controller.activation.excitation_tau_s", [0.0, 0.1])],
            Mech25::Delay => &[("controller.neural_delay_s", [0.0, 0.06])],
            Mech25::HeadWeight => &[("controller.reference_weights.1", [0.0, 1.0])],
            Mech25::Lumbar => &[("passive.torso.stiffness_nm_per_rad", [0.0, 400.0]), ("passive.torso.damping_nms_per_rad", [0.0, 40.0])],
            Mech25::Neck => &[("passive.head.stiffness_nm_per_rad", [0.0, 100.0]), ("passive.head.damping_nms_per_rad", [0.0, 10.0])],
            Mech25::Backrest => &[("contacts.backrest.stiffness_n_per_m", [0.0, 500000.0]), ("contacts.backrest.damping_ns_per_m", [0.0, 3000.0])],
            Mech25::Supports => &[
                ("contacts.bolster_left.stiffness_n_per_m", [0.0, 500000.0]),
                ("contacts.bolster_right.stiffness_n_per_m", [0.0, 500000.0]),
                ("contacts.bolster_left.damping_ns_per_m", [0.0, 3000.0]),
                ("contacts.bolster_right.damping_ns_per_m", [0.0, 3000.0]),
            ],
            Mech25::BeltLeft | Mech25::BeltRight => BELT_FREED,
        }
    }

    /// Its planar form in `plane`: none where it does not act in that plane (the backrest
    /// laterally, the bolsters sagittally; a belt is the planar sagittal belt).
    pub fn planar(self, plane: Plane) -> Option<Mechanism> {
        match (self, plane) {
            (Mech25::Lag, _) => Some(Mechanism::Lag),
            (Mech25::Lag2, _) => Some(Mechanism::Lag2),
            (Mech25::Delay, _) => Some(Mechanism::Delay),
            (Mech25::HeadWeight, _) => Some(Mechanism::HeadWeight),
            (Mech25::Lumbar, _) => Some(Mechanism::Lumbar),
            (Mech25::Neck, _) => Some(Mechanism::Neck),
            (Mech25::Backrest, Plane::Sagittal) => Some(Mechanism::Backrest),
            (Mech25::Supports, Plane::Lateral) => Some(Mechanism::Supports),
            (Mech25::BeltLeft | Mech25::BeltRight, Plane::Sagittal) => Some(Mechanism::Belt),
            _ => None,
        }
    }
}

/// The free numbers of the mechanisms `set`, with their bounds.
pub fn free_of(set: &[Mech25]) -> Vec<FreeParam> {
    set.iter().flat_map(|m| m.freed().iter().map(|(p, b)| FreeParam { path: (*p).into(), bounds: *b })).collect()
}

/// A structure's name: the kernel's, then its mechanisms', joined by `+`.
fn structure_name(kernel: &str, set: &[Mech25]) -> String {
    std::iter::once(kernel).chain(set.iter().map(|m| m.name())).collect::<Vec<_>>().join("+")
}

/// Whether the selection offers mechanism `m` after `current`: the second lag after the first,
/// the head's reference weight on a chain of two or more segments, a shoulder belt (over either
/// shoulder, one of them) only where the series has one.
fn offered(m: Mech25, current: &[Mech25], n_seg: usize, shoulder_belt: bool) -> bool {
    !current.contains(&m)
        && (m != Mech25::Lag2 || current.contains(&Mech25::Lag))
        && (m != Mech25::HeadWeight || n_seg >= 2)
        && (!m.is_belt() || (shoulder_belt && !current.iter().any(|c| c.is_belt())))
}

/// The kernel `name` (`planar` or `coupled`) with the blocks of the mechanisms `set` at their
/// no-effect values (zero stiffness and damping: inert, so a parent's fit is exactly a child's).
fn template_with(name: &str, set: &[Mech25]) -> CombinedFile {
    let mut t = CombinedFile::default_model();
    if name == "planar" {
        t.controller.internal_model = InternalModel::Planar;
    }
    let ex = CombinedFile::example_model();
    for &m in set {
        match m {
            Mech25::Lumbar | Mech25::Neck => {
                let joint = if m == Mech25::Lumbar { "torso" } else { "head" };
                let mut p = ex
                    .passive
                    .as_ref()
                    .expect("example")
                    .iter()
                    .find(|p| p.joint == crate::modelfile::SegmentRef::Name(joint.into()))
                    .expect("example joint")
                    .clone();
                (p.stiffness_nm_per_rad, p.cubic_nm_per_rad3, p.damping_nms_per_rad) = (0.0, 0.0, 0.0);
                t.passive.get_or_insert_with(Vec::new).push(p);
            }
            Mech25::BeltLeft | Mech25::BeltRight => {
                // The example's shoulder belt (its D-ring 0.20 m behind, 0.15 m to the side of
                // and 0.55 m above L4/L5, the belt point 0.38 m up the torso, 0.10 m in front of
                // and 0.08 m to the side of its axis) over the named shoulder (y to the left),
                // inert: no stiffness, damping or retraction; its slack (0 to 60 mm) is fitted
                // with the stiffness (a belt's slack differs from car to car and occupant to
                // occupant: series B's is 40 mm), starting at 10 mm.
                let y = if m == Mech25::BeltLeft { 1.0 } else { -1.0 };
                let mut b = ex.belt.clone().expect("example belt");
                b.offset_y_m = Some(0.08 * y);
                b.anchor_m = vec![-0.20, 0.15 * y, 0.55];
                (b.stiffness_n_per_m, b.damping_ns_per_m, b.slack_m) = (0.0, 0.0, 0.01);
                b.retraction_m.clear();
                t.belt = Some(b);
            }
            Mech25::Backrest | Mech25::Supports => {
                for c in ex.contacts.as_ref().expect("example") {
                    let name = c.name.as_deref().unwrap_or("");
                    let wanted = if m == Mech25::Backrest { name == "backrest" } else { name.starts_with("bolster") };
                    if wanted {
                        let mut c = c.clone();
                        (c.stiffness_n_per_m, c.damping_ns_per_m) = (0.0, 0.0);
                        t.contacts.get_or_insert_with(Vec::new).push(c);
                    }
                }
            }
            _ => {}
        }
    }
    t
}

/// What a run of the combined comparison came to.
#[derive(Debug, Clone)]
pub enum Outcome25 {
    /// The comparison is done (`compare.json` written).
    Done(CombinedComparison),
    /// A stage's fits are not all there (`--shard`, `--merge`): the stage and its structures,
    /// and whether this run fitted its shard of them.
    Waiting {
        /// The stage (`base structures`, `2.5D step 2`, ...).
        stage: String,
        /// Its structures.
        candidates: Vec<String>,
        /// This run fitted its shard of them (`--shard`); `false`: a merge found them incomplete.
        fitted: bool,
    },
}

/// How a stage's fits are made in this run.
#[derive(Debug, Clone, Copy)]
enum Pass {
    /// Every trial (no shards).
    All,
    /// Every trial's fit is there (the shards made them): loaded.
    Load,
    /// This shard's trials; the stage waits for the others.
    Shard(crate::fit::Shard),
}

impl Pass {
    /// `o` for this pass.
    fn apply(self, o: RunOptions) -> RunOptions {
        match self {
            Pass::All => RunOptions { shard: None, merge: false, ..o },
            Pass::Load => RunOptions { shard: None, merge: true, ..o },
            Pass::Shard(sh) => RunOptions { shard: Some(sh), merge: false, ..o },
        }
    }
    /// The trials a structure's fit takes in this pass, of `n`.
    fn trials(self, n: usize) -> usize {
        match self {
            Pass::Shard(sh) => (0..n).filter(|&i| sh.holds(i)).count(),
            Pass::All | Pass::Load => n,
        }
    }
    /// The stage's fits are all there after this pass.
    fn complete(self) -> bool {
        !matches!(self, Pass::Shard(_))
    }
}

/// The pass of a stage under `base` (`None`: a merge that finds the stage's fits incomplete).
/// Without `--shard` or `--merge`, every trial; else the shards' fits are loaded once every
/// trial's fit of every structure of the stage is up to date (`complete`, asked only then), and
/// a shard fits its trials until they are.
fn pass_of(base: &RunOptions, complete: impl FnOnce() -> Result<bool>) -> Result<Option<Pass>> {
    if base.shard.is_none() && !base.merge {
        return Ok(Some(Pass::All));
    }
    if !base.force && complete()? {
        return Ok(Some(Pass::Load));
    }
    Ok(base.shard.map(Pass::Shard))
}

/// Every check true, asked in order until one is false (a stage's structures: the later ones'
/// fits are not read once one is incomplete).
///
/// Errors: the first check's error.
fn all_of(checks: impl IntoIterator<Item = Result<bool>>) -> Result<bool> {
    for c in checks {
        if !c? {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Every trial's fit of the 2.5D structure `template` under `opts` is up to date.
fn complete_25d(ds: &Dataset, opts: &RunOptions, template: &CombinedFile) -> Result<bool> {
    let jobs = crate::fit::combined::jobs(ds, &RunOptions { shard: None, ..opts.clone() }, template)?;
    Ok(jobs.iter().all(|j| crate::fit::combined::reusable(j).is_some()))
}

/// A stage of 2.5D structures (`name`, template, options of a run without shards) fitted at once
/// in this run's pass: `Ok(Some(per structure))` once the stage is complete, `Ok(None)` while it
/// waits for shards.
fn stage_25d(
    ds: &Dataset,
    base: &RunOptions,
    jobs: &[(String, CombinedFile, RunOptions)],
    stage: &str,
    n_trials: usize,
    obs: &dyn Observer,
) -> Result<Option<Vec<BTreeMap<String, TrialInfo>>>> {
    let Some(pass) = pass_of(base, || all_of(jobs.iter().map(|(_, t, o)| complete_25d(ds, o, t))))? else { return Ok(None) };
    let pers = fit_25d_in(ds, base, pass, jobs, stage, n_trials, obs)?;
    Ok(pass.complete().then_some(pers))
}

/// The 2.5D structures `jobs` fitted at once in `pass` (`n_trials` trials without shards), one
/// progress stage under `stage`.
fn fit_25d_in(
    ds: &Dataset,
    base: &RunOptions,
    pass: Pass,
    jobs: &[(String, CombinedFile, RunOptions)],
    stage: &str,
    n_trials: usize,
    obs: &dyn Observer,
) -> Result<Vec<BTreeMap<String, TrialInfo>>> {
    super::concurrently(
        jobs,
        base.threads,
        &match jobs {
            [(name, _, _)] => format!("{stage}: fitting {name}"),
            _ => format!("{stage}: fitting {} structures", jobs.len()),
        },
        (jobs.len() * pass.trials(n_trials)) as u64,
        obs,
        |(name, _, _)| name.clone(),
        |(name, t, o), ob| fit_25d(ds, &pass.apply(o.clone()), t, name, ob),
    )
}

/// Fit the three structures of a combined series under `base.out_dir/<name>/`, go on from the
/// better 2.5D one by forward selection, choose, and write `compare.json` and `compare.csv`
/// (once every stage is complete).
///
/// With `--shard K/N` a run goes through the stages whose fits the shards have all made (loading
/// them), fits its trials of the first one that is not complete, and returns
/// [`Outcome25::Waiting`]; with `--merge` it fits nothing and waits at that stage. The stages: the
/// base structures, each step of the selection, the planes-apart fit with the selection's
/// mechanisms, each step of the planes-apart fit's own selection per plane, the population pass.
/// The comparison the shards reach is that of one run (every fit is shard-independent).
///
/// Errors: `--force` with `--shard` ([`super::refuse_forced_shards`]), those of the fits, a
/// trial missing from a candidate's fits, I/O errors.
pub fn run(ds: &Dataset, base: &RunOptions, planar: &CompareOptions, obs: &dyn Observer) -> Result<Outcome25> {
    super::refuse_forced_shards(base.force, base.shard.is_some(), &base.out_dir)?;
    let opts_for = |name: &str| RunOptions { out_dir: base.out_dir.join(name), template: None, template_path: None, ..base.clone() };
    let kernel = |name: &str| template_with(name, &[]);
    let warm_dir = base.out_dir.join("planes-apart-as-2.5d");
    let kernels = ["planar", "coupled"];
    let kernel_opts = |name: &str| {
        let mut o = opts_for(name);
        o.settings.warm_from = Some(warm_dir.clone());
        o
    };
    let wait = |stage: &str, candidates: Vec<String>| Outcome25::Waiting { stage: stage.into(), candidates, fitted: base.shard.is_some() };
    // The base structures: planes-apart, then both 2.5D kernels from it at once (a trial's
    // kernels start from its own planes-apart fit, so a shard fits all three of its trials).
    let base_names: Vec<String> = CANDIDATES.iter().map(|c| c.to_string()).collect();
    let base_pass = pass_of(base, || {
        let planes_apart = std::iter::once_with(|| crate::fit::up_to_date(ds, &opts_for(CANDIDATES[0])));
        all_of(planes_apart.chain(kernels.iter().map(|k| complete_25d(ds, &kernel_opts(k), &kernel(k)))))
    })?;
    let Some(bp) = base_pass else { return Ok(wait("base structures", base_names)) };
    let mut fitted = vec![Fitted { name: CANDIDATES[0].into(), per: fit_planes_apart(ds, &bp.apply(opts_for(CANDIDATES[0])), obs, &warm_dir)? }];
    let kernel_jobs: Vec<(String, CombinedFile, RunOptions)> = kernels.iter().map(|&k| (k.to_string(), kernel(k), kernel_opts(k))).collect();
    let pers = fit_25d_in(ds, base, bp, &kernel_jobs, "2.5D base structures", ds.trials.len(), obs)?;
    if !bp.complete() {
        return Ok(wait("base structures", base_names));
    }
    fitted.extend(kernels.iter().zip(pers).map(|(name, per)| Fitted { name: name.to_string(), per }));
    let base_bics = bics(&fitted.iter().collect::<Vec<_>>())?;
    let ids: Vec<String> = fitted[0].per.keys().cloned().collect();
    let totals: Vec<f64> = base_bics.iter().map(|b| b.values().sum()).collect();
    let mut best = [0usize; 3];
    let mut trials = BTreeMap::new();
    for id in &ids {
        let row: Vec<f64> = base_bics.iter().map(|b| b[id]).collect();
        best[(0..3).min_by(|&a, &b| row[a].total_cmp(&row[b])).expect("three")] += 1;
        trials.insert(id.clone(), row);
    }
    let base_i = (0..3).min_by(|&a, &b| totals[a].total_cmp(&totals[b])).expect("three");
    let lowest = totals[base_i];
    // (total BIC, trials better, the BIC it is measured against)
    let mut cand_bic: Vec<(f64, usize, f64)> = (0..3).map(|c| (totals[c], best[c], lowest)).collect();
    let mut steps = Vec::new();
    let mut final_delta_with = None;
    let mut final_delta_own = None;
    let mut chosen_dir = None;
    // Forward selection from the better 2.5D structure, also when the planes-apart fit won
    // the base round: the bare kernels lack what the planar selection would add to it.
    let k_i = if totals[1] < totals[2] { 1 } else { 2 };
    let kname = fitted[k_i].name.clone();
    let mut current: Vec<Mech25> = Vec::new();
    let mut parent = k_i;
    let n = ids.len() as f64;
    let need = ((ids.len() as f64 / 4.0).ceil() as usize).max(3).min(ids.len());
    let n_seg = CombinedFile::default_model().segments.len();
    let shoulder_belt = super::mechanisms::has_shoulder_belt(ds);
    let mut steps_done = 0usize;
    loop {
        // Every mechanism not yet in is tried at every step (no planar-style dropping of one
        // that failed twice: on series B the bolsters raised the BIC at steps 2 and 3 and
        // were taken at step 7).
        let options: Vec<Mech25> = Mech25::ALL.into_iter().filter(|&m| offered(m, &current, n_seg, shoulder_belt)).collect();
        if options.is_empty() {
            break;
        }
        let mut jobs = Vec::new();
        let mut sets = Vec::new();
        for &m in &options {
            let mut set = current.clone();
            set.push(m);
            set.sort();
            let name = structure_name(&kname, &set);
            let mut opts = opts_for(&name);
            opts.settings.free = free_of(&set);
            opts.settings.warm_from = Some(base.out_dir.join(&fitted[parent].name));
            // Screening effort (as the planar selection's): a lighter swarm, the parent's
            // fit as a warm start, probe starts of the added numbers.
            let o = &mut opts.settings.optimizer;
            o.particles = (o.particles / 4).max(8);
            o.iterations = (o.iterations / 2).max(10);
            o.probe_starts = 2;
            sets.push(set.clone());
            jobs.push((name, template_with(&kname, &set), opts));
        }
        // The step's structures fitted at once (the same fits as one after the other).
        steps_done += 1;
        let stage = format!("2.5D step {steps_done}");
        let Some(pers) = stage_25d(ds, base, &jobs, &stage, ids.len(), obs)? else {
            return Ok(wait(&stage, jobs.into_iter().map(|j| j.0).collect()));
        };
        let children: Vec<(Fitted, Vec<Mech25>)> = jobs.into_iter().zip(pers).zip(sets).map(|(((name, _, _), per), set)| (Fitted { name, per }, set)).collect();
        // The step's criterion over the parent and its children.
        let step_bics = bics(&std::iter::once(&fitted[parent]).chain(children.iter().map(|c| &c.0)).collect::<Vec<_>>())?;
        let parent_bics = &step_bics[0];
        let parent_total: f64 = parent_bics.values().sum();
        let results: Vec<(Fitted, f64, usize, Vec<Mech25>)> = children
            .into_iter()
            .zip(&step_bics[1..])
            .map(|((f, set), b)| {
                let better = ids.iter().filter(|id| b[*id] < parent_bics[*id]).count();
                (f, b.values().sum(), better, set)
            })
            .collect();
        let (bi, _) = results.iter().enumerate().min_by(|a, b| a.1 .1.total_cmp(&b.1 .1)).expect("options");
        let mut taken = None;
        for (i, (f, total, better, set)) in results.into_iter().enumerate() {
            let delta = total - parent_total;
            let accept = i == bi && delta < -(10.0 + 2.0 * n) && better >= need;
            steps.push((f.name.clone(), delta, better, accept));
            cand_bic.push((total, better, parent_total));
            fitted.push(f);
            if accept {
                taken = Some((fitted.len() - 1, set));
            }
        }
        match taken {
            Some((i, set)) => {
                parent = i;
                current = set;
            }
            None => break,
        }
    }
    // The planes-apart fit with the selected structure's mechanisms in their planar form
    // (when it has any), so that the final choice is between bodies with the same blocks.
    let with_i = if current.is_empty() {
        None
    } else {
        let name = structure_name(CANDIDATES[0], &current);
        let Some(per) = fit_planes_apart_with(ds, base, &current, &name, obs)? else {
            return Ok(wait("the planes-apart fit with the selected mechanisms", vec![name]));
        };
        fitted.push(Fitted { name, per });
        Some(fitted.len() - 1)
    };
    // The planes-apart fit with its own selection in each plane (when either added a
    // mechanism): a body apart whose blocks differ from the 2.5D selection's.
    let Some((own, selection)) = fit_planes_apart_selected(ds, planar, obs)? else {
        return Ok(wait("the planes-apart fit's own selection", vec![SELECTED.into()]));
    };
    let planes_apart_selection = Some(selection);
    let own_i = own.map(|per| {
        fitted.push(Fitted { name: SELECTED.into(), per });
        fitted.len() - 1
    });
    // The selected 2.5D structure against the planes-apart fits, on their common samples:
    // the lowest total BIC is chosen.
    let mut finalists = vec![0, parent];
    finalists.extend(with_i);
    finalists.extend(own_i);
    let last = bics(&finalists.iter().map(|&i| &fitted[i]).collect::<Vec<_>>())?;
    let totals_f: Vec<f64> = last.iter().map(|b| b.values().sum::<f64>()).collect();
    let final_delta = Some(totals_f[1] - totals_f[0]);
    for (k, i) in finalists.iter().enumerate().skip(2) {
        let delta = totals_f[1] - totals_f[k];
        if Some(*i) == with_i {
            final_delta_with = Some(delta);
        } else {
            final_delta_own = Some(delta);
        }
        let better = ids.iter().filter(|id| last[k][*id] < last[0][*id]).count();
        cand_bic.push((totals_f[k], better, totals_f[0]));
        debug_assert_eq!(cand_bic.len(), i + 1);
    }
    let best_f = (0..finalists.len()).min_by(|&a, &b| totals_f[a].total_cmp(&totals_f[b])).expect("finalists");
    let chosen = finalists[best_f];
    if chosen == parent {
        // The population pass of the chosen structure (as the planar comparison's): from
        // each trial's own fit, the parameters it put at a search bound held at the median
        // of the trials that determine them where the trial's BIC supports it.
        let name = fitted[chosen].name.clone();
        let from = base.out_dir.join(&name);
        let mut opts = opts_for(super::CHOSEN_DIR);
        opts.settings.free = free_of(&current);
        opts.settings.population = Some(population_of(&from, &ids)?);
        opts.settings.warm_from = Some(from);
        let jobs = [(format!("{name}{PASS_SUFFIX}"), template_with(&kname, &current), opts)];
        let Some(mut pers) = stage_25d(ds, base, &jobs, "the population pass", ids.len(), obs)? else {
            return Ok(wait("the population pass", vec![jobs[0].0.clone()]));
        };
        let per = pers.remove(0);
        let pass = Fitted { name: format!("{name}{PASS_SUFFIX}"), per };
        let b = bics(&[&fitted[chosen], &pass])?;
        let better = ids.iter().filter(|id| b[1][*id] < b[0][*id]).count();
        cand_bic.push((b[1].values().sum(), better, b[0].values().sum()));
        fitted.push(pass);
        chosen_dir = Some(super::CHOSEN_DIR.to_string());
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let candidates = fitted
        .iter()
        .zip(&cand_bic)
        .map(|(f, &(total, better, against))| {
            let per = &f.per;
            let any = per.values().next();
            let chans: Vec<String> = any.map(|t| t.channels.keys().cloned().collect()).unwrap_or_default();
            let params: usize = per.values().map(|t| t.k).sum();
            let rated_0_8 = chans
                .iter()
                .map(|c| {
                    let rated: Vec<f64> = per.values().filter_map(|t| t.ratings.get(c)).filter(|r| r.1 >= super::MIN_RATED_PEAK_DEG).map(|r| r.0).collect();
                    let share = if rated.is_empty() { f64::NAN } else { rated.iter().filter(|&&r| r >= 0.8).count() as f64 / rated.len() as f64 };
                    (c.clone(), (share, rated.len()))
                })
                .collect();
            CombinedCandidate {
                name: f.name.clone(),
                n_parameters: any.map_or(0, |t| t.k),
                bic: total,
                delta_bic: total - against,
                trials_best: better,
                median_cost: median(per.values().map(|t| t.cost).collect()),
                median_rmse_deg: chans
                    .iter()
                    .map(|n| (n.clone(), median(per.values().filter_map(|t| t.channels.get(n)).map(|x| x.0.sqrt()).collect())))
                    .collect(),
                rated_0_8,
                at_bound_fraction: per.values().map(|t| t.at_bound).sum::<usize>() as f64 / params.max(1) as f64,
                fits_dir: if f.name.ends_with(PASS_SUFFIX) { super::CHOSEN_DIR.to_string() } else { f.name.clone() },
                belt_force_check: belt_totals(per.values().filter_map(|t| t.belt.as_ref())),
            }
        })
        .collect();
    let out = CombinedComparison {
        dataset: ds.dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        criterion: "per trial the BIC of the four angle channels (Gaussian, AR(1) effective samples), every candidate's channel variances counted with common effective sample sizes (per trial those of the compared candidate with the lowest cost: of the three base structures, then of the parent and its children at each step), k = fitted parameters + one variance per channel; summed over the trials; forward selection of lag, lag2, delay, head-weight, lumbar, neck, backrest, supports and (with a shoulder belt) belt-left or belt-right from the better of planar and coupled (a step needs a total BIC change below -(10 + 2 per trial) and a lower BIC in a quarter of the trials and at least three; every mechanism not yet in is tried at every step); a recorded belt force is not in the criterion (belt_force_check: the belt structures' prediction of it); chosen: of the selected 2.5D structure, the planes-apart fit (when the selection added mechanisms) the planes-apart fit with the same mechanisms in their planar form and (when either plane's selection added one) the planes-apart fit with the planar forward selection's choice in each plane (planes-apart-selected), the lowest total BIC on their common samples".into(),
        candidates,
        steps,
        chosen: fitted[chosen].name.clone(),
        final_delta_bic_vs_planes_apart: final_delta,
        final_delta_bic_vs_planes_apart_with_mechanisms: final_delta_with,
        chosen_fits_dir: chosen_dir,
        planes_apart_selection,
        final_delta_bic_vs_planes_apart_selected: final_delta_own,
        trials,
    };
    crate::io::write_json_atomic(&base.out_dir.join("compare.json"), &out)?;
    let mut csv = String::from("candidate,n_parameters,bic,delta_bic,trials_best,median_cost,at_bound_fraction,chosen");
    let chans: Vec<String> = out.candidates.first().map(|c| c.rated_0_8.keys().cloned().collect()).unwrap_or_default();
    for c in &chans {
        csv.push_str(&format!(",{c}.share_iso_ge_0_8"));
    }
    csv.push('\n');
    for c in &out.candidates {
        csv.push_str(&format!(
            "{},{},{:.3},{:.3},{},{:.6},{:.4},{}",
            c.name,
            c.n_parameters,
            c.bic,
            c.delta_bic,
            c.trials_best,
            c.median_cost,
            c.at_bound_fraction,
            c.name == out.chosen
        ));
        for ch in &chans {
            csv.push_str(&format!(",{:.3}", c.rated_0_8.get(ch).map_or(f64::NAN, |x| x.0)));
        }
        csv.push('\n');
    }
    crate::io::write_atomic(&base.out_dir.join("compare.csv"), csv.as_bytes())?;
    Ok(Outcome25::Done(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial of one candidate: channel -> (variance deg^2, effective samples), its cost.
    fn trial(channels: &[(&str, f64, f64)], cost: f64, k: usize) -> TrialInfo {
        let mut t = new_info();
        for (n, v, ne) in channels {
            t.channels.insert((*n).to_string(), (*v, *ne));
        }
        t.cost = cost;
        t.k = k;
        t
    }

    fn fitted(name: &str, t: TrialInfo) -> Fitted {
        Fitted { name: name.into(), per: BTreeMap::from([("V01".to_string(), t)]) }
    }

    /// The parent misfits the head smoothly (few effective samples there); the child mends the
    /// head at a small cost in the torso. Counted on the parent's effective samples the child
    /// would lose; on the best-fitting member's (the child's) it wins, by the likelihood of the
    /// hand computation.
    #[test]
    fn the_common_samples_are_the_best_fitting_members() {
        let parent = fitted("p", trial(&[("torso_pitch_deg", 0.09, 300.0), ("head_pitch_deg", 1.0, 5.0)], 0.8, 9));
        let child = fitted("c", trial(&[("torso_pitch_deg", 0.10, 300.0), ("head_pitch_deg", 0.16, 200.0)], 0.5, 10));
        let b = bics(&[&parent, &child]).unwrap();
        let n = 500.0f64;
        let ll =
            |vt: f64, vh: f64| -0.5 * 300.0 * ((2.0 * std::f64::consts::PI * vt).ln() + 1.0) - 0.5 * 200.0 * ((2.0 * std::f64::consts::PI * vh).ln() + 1.0);
        let want_p = 11.0 * n.ln() - 2.0 * ll(0.09, 1.0);
        let want_c = 12.0 * n.ln() - 2.0 * ll(0.10, 0.16);
        assert!((b[0]["V01"] - want_p).abs() < 1e-9 && (b[1]["V01"] - want_c).abs() < 1e-9, "{b:?}");
        assert!(b[1]["V01"] < b[0]["V01"] - 100.0, "the child should win clearly: {b:?}");
        // On the parent's samples (5 for the head) the torso's small loss would decide.
        let n_p = 305.0f64;
        let ll_p =
            |vt: f64, vh: f64| -0.5 * 300.0 * ((2.0 * std::f64::consts::PI * vt).ln() + 1.0) - 0.5 * 5.0 * ((2.0 * std::f64::consts::PI * vh).ln() + 1.0);
        assert!(12.0 * n_p.ln() - 2.0 * ll_p(0.10, 0.16) > 11.0 * n_p.ln() - 2.0 * ll_p(0.09, 1.0));
        // The order of the set does not matter.
        let r = bics(&[&child, &parent]).unwrap();
        assert_eq!((r[0]["V01"], r[1]["V01"]), (b[1]["V01"], b[0]["V01"]));
        // A trial missing from a member is an error naming it.
        let other = Fitted { name: "x".into(), per: BTreeMap::new() };
        assert!(matches!(bics(&[&parent, &other]), Err(Error::Invalid(m)) if m.contains("no x fit")));
    }
}

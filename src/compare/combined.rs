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
//! same effective sample sizes (those of the `coupled` fit), `k` = fitted parameters plus one
//! variance per channel; the structure with the lowest total over the trials is chosen, and the
//! number of trials whose own BIC it lowers is reported beside it.

use crate::data::Dataset;
use crate::error::{Error, Result};
use crate::fit::combined::fit_dataset as fit_combined;
use crate::fit::identify::{log_likelihood_with, InformationCriteria};
use crate::fit::{fit_dataset, RunOptions};
use crate::modelfile::combined::{CombinedFile, InternalModel};
use crate::observe::Observer;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The candidates of a combined comparison, in order.
pub const CANDIDATES: [&str; 3] = ["planes-apart", "planar", "coupled"];

/// One candidate's totals.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CombinedCandidate {
    /// `planes-apart`, `planar` or `coupled`.
    pub name: String,
    /// Fitted parameters per trial.
    pub n_parameters: usize,
    /// Total BIC over the trials (angle channels, common effective samples).
    pub bic: f64,
    /// BIC minus the lowest total.
    pub delta_bic: f64,
    /// Trials in which this candidate has the lowest BIC.
    pub trials_best: usize,
    /// Median cost (the sum over the four channels of RMSE / max(peak, 1 deg)).
    pub median_cost: f64,
    /// Median RMSE per channel, deg.
    pub median_rmse_deg: BTreeMap<String, f64>,
    /// Fraction of the parameters at a search bound.
    pub at_bound_fraction: f64,
    /// Its fits.
    pub fits_dir: String,
}

/// The comparison's result (`compare.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CombinedComparison {
    /// The dataset's name.
    pub dataset: String,
    /// The criterion in words.
    pub criterion: String,
    /// The candidates.
    pub candidates: Vec<CombinedCandidate>,
    /// The chosen structure.
    pub chosen: String,
    /// Per trial: the candidates' BIC, in [`CANDIDATES`] order.
    pub trials: BTreeMap<String, Vec<f64>>,
}

/// Per-trial information of a candidate: channel name -> (variance, n_eff), the parameter
/// count, the cost and the at-bound count.
struct TrialInfo {
    channels: BTreeMap<String, (f64, f64)>,
    k: usize,
    cost: f64,
    at_bound: usize,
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

/// Fit the three structures of a combined series under `base.out_dir/<name>/` and choose one;
/// writes `compare.json` and `compare.csv` there (not for a shard).
///
/// Errors: those of the fits, a trial missing from a candidate's fits, I/O errors.
pub fn run(ds: &Dataset, base: &RunOptions, obs: &dyn Observer) -> Result<CombinedComparison> {
    let mut infos: Vec<BTreeMap<String, TrialInfo>> = Vec::new();
    for name in CANDIDATES {
        let opts = RunOptions { out_dir: base.out_dir.join(name), template: None, template_path: None, ..base.clone() };
        let mut per: BTreeMap<String, TrialInfo> = BTreeMap::new();
        let new = || TrialInfo { channels: BTreeMap::new(), k: 0, cost: 0.0, at_bound: 0 };
        match name {
            "planes-apart" => {
                for f in fit_dataset(ds, &opts, &crate::observe::Prefixed { inner: obs, prefix: name.to_string() })? {
                    let r = &f.record;
                    let t = per.entry(r.trial_id.clone()).or_insert_with(new);
                    add_info(t, &r.information, r.parameters.len(), r.cost, r.parameters.iter().filter(|p| p.at_bound).count());
                }
            }
            _ => {
                let mut template = CombinedFile::default_model();
                if name == "planar" {
                    template.controller.internal_model = InternalModel::Planar;
                }
                for f in fit_combined(ds, &opts, &template, &crate::observe::Prefixed { inner: obs, prefix: name.to_string() })? {
                    let r = &f.record;
                    let t = per.entry(r.trial_id.clone()).or_insert_with(new);
                    add_info(t, &r.information, r.parameters.len(), r.cost, r.parameters.iter().filter(|p| p.at_bound).count());
                }
            }
        }
        infos.push(per);
    }
    let reference = CANDIDATES.iter().position(|&c| c == "coupled").expect("listed");
    let ids: Vec<String> = infos[reference].keys().cloned().collect();
    let mut trials = BTreeMap::new();
    let mut totals = [0.0f64; 3];
    let mut best = [0usize; 3];
    for id in &ids {
        let refc = &infos[reference][id].channels;
        let names: Vec<&String> = refc.keys().collect();
        let n_eff: Vec<f64> = names.iter().map(|n| refc[*n].1).collect();
        let n_total: f64 = n_eff.iter().sum();
        let mut row = Vec::new();
        for (c, per) in infos.iter().enumerate() {
            let t = per.get(id).ok_or_else(|| Error::Invalid(format!("trial {id}: no {} fit", CANDIDATES[c])))?;
            let own: Vec<crate::fit::identify::ChannelInformation> = names
                .iter()
                .map(|n| {
                    let (v, ne) = t.channels.get(*n).copied().unwrap_or((f64::INFINITY, 0.0));
                    crate::fit::identify::ChannelInformation { name: Some((*n).clone()), variance_deg2: v, n_effective: ne }
                })
                .collect();
            let ll = log_likelihood_with(&own, n_eff.iter().copied());
            let k = t.k + names.len();
            let bic = k as f64 * n_total.max(1.0).ln() - 2.0 * ll;
            totals[c] += bic;
            row.push(bic);
        }
        let b = (0..3).min_by(|&a, &b| row[a].total_cmp(&row[b])).expect("three");
        best[b] += 1;
        trials.insert(id.clone(), row);
    }
    let chosen_i = (0..3).min_by(|&a, &b| totals[a].total_cmp(&totals[b])).expect("three");
    let lowest = totals[chosen_i];
    let median = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let candidates = (0..3)
        .map(|c| {
            let per = &infos[c];
            let any = per.values().next();
            let chans: Vec<String> = any.map(|t| t.channels.keys().cloned().collect()).unwrap_or_default();
            let n_par: usize = any.map_or(0, |t| t.k);
            let params: usize = per.values().map(|t| t.k).sum();
            CombinedCandidate {
                name: CANDIDATES[c].into(),
                n_parameters: n_par,
                bic: totals[c],
                delta_bic: totals[c] - lowest,
                trials_best: best[c],
                median_cost: median(per.values().map(|t| t.cost).collect()),
                median_rmse_deg: chans
                    .iter()
                    .map(|n| (n.clone(), median(per.values().filter_map(|t| t.channels.get(n)).map(|x| x.0.sqrt()).collect())))
                    .collect(),
                at_bound_fraction: per.values().map(|t| t.at_bound).sum::<usize>() as f64 / params.max(1) as f64,
                fits_dir: CANDIDATES[c].into(),
            }
        })
        .collect();
    let out = CombinedComparison {
        dataset: ds.dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        criterion: "per trial the BIC of the four angle channels (Gaussian, AR(1) effective samples), every candidate's channel variances counted with the coupled fit's effective sample sizes, k = fitted parameters + one variance per channel; summed over the trials, lowest chosen".into(),
        candidates,
        chosen: CANDIDATES[chosen_i].into(),
        trials,
    };
    if base.shard.is_none() {
        crate::io::write_json_atomic(&base.out_dir.join("compare.json"), &out)?;
        let mut csv = String::from("candidate,n_parameters,bic,delta_bic,trials_best,median_cost,at_bound_fraction,chosen\n");
        for c in &out.candidates {
            csv.push_str(&format!(
                "{},{},{:.3},{:.3},{},{:.6},{:.4},{}\n",
                c.name,
                c.n_parameters,
                c.bic,
                c.delta_bic,
                c.trials_best,
                c.median_cost,
                c.at_bound_fraction,
                c.name == out.chosen
            ));
        }
        crate::io::write_atomic(&base.out_dir.join("compare.csv"), csv.as_bytes())?;
    }
    Ok(out)
}

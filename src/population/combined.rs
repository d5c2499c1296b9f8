//! The population steps of a combined (braking and steering) series with 2.5D fits
//! (`fit::combined`): occupant types by the torso excursion in the direction of the resultant
//! load, and default 2.5D gain sets per type fitted to the four corridor curves.
//!
//! **Load direction.** Per trial, over the fit window `[onset, onset + W]` (the fit's onset and
//! window where the trial has a 2.5D fit, else the combined onset of [`combined_onset`] and the
//! maneuver's window), the mean of the horizontal inertial load in the angles' frame,
//! `L = (mean(-a_x), mean(a_y))`: a positive pitch is forward (the braking load `-a_x > 0` pushes
//! the torso there), a positive roll is a lean to the occupant's right, toward `-y`, where the
//! load `-a_y` of a positive `a_y` (a turn to the left) pushes it. These are the signs of
//! `model.md`'s two planes (`d = sign(-a_h)`, `a_h = a_x` sagittal, `-a_y` lateral). The unit
//! vector `u = L / |L|` is the trial's load direction; `load_direction_deg = atan2(u_roll,
//! u_pitch)` in degrees (0: pure braking, +90: pushed to the right, -90: to the left). The mean
//! rather than the value at the peak: it is the direction of the whole maneuver, not of one
//! noisy sample.
//!
//! **Excursion.** `torso_excursion_deg` is the largest, over the window's samples where both
//! torso channels are valid, of `u_pitch * torso_pitch_deg + u_roll * torso_roll_deg`: the
//! torso's (relative, projected) angle vector along the load direction. Types and
//! representatives follow by the planar tertile rule on it (`population::types`).
//!
//! **Default sets.** The representative pulse is the pointwise median of both onset-aligned
//! accelerations (each component its own median, [`PULSE_DESCRIPTION`]), in the series' load
//! direction: the signs of the summed `u` components, and the trials whose `u_roll` has the
//! other sign enter with their roll channels and `a_y` mirrored (`roll_mirrored`: the body is
//! symmetric about its sagittal plane, and a pointwise corridor of occupants pushed left and
//! right would mix two motions). Each channel's target curve is the type's corridor curve in
//! that channel's load direction (slack 84 % where the load pushes toward positive angles, 16 %
//! where it pushes toward negative ones). Per type: `corridor-fit` (the 2.5D fit of
//! `fit::combined` of a synthetic trial whose four channels are the target curves, driven by the
//! representative pulse, warm-started from the type's own fits), `fit-summary` (medians in ln
//! space of the type's fits, linear for linearly searched free numbers) and `fit-medoid` (the
//! type's fit whose response is nearest the target curves), as the planar sets
//! (`population::defaults`).

use crate::data::{preprocess, Dataset, OnsetSource, Trial};
use crate::error::{Diagnostic, Error, Result};
use crate::fit::combined::{apply, fit_job, layout_of, loads_of, pack, read_fits, template_for, CombinedFit, CombinedJob};
use crate::fit::{fnv1a, FitSettings};
use crate::modelfile::combined::{CombinedFile, CombinedTag};
use crate::observe::Observer;
use crate::population::corridor::{pointwise, ChannelCorridor, Series, Window};
use crate::population::defaults::{
    by_type, in_set_model, medoid, medoid_block, rated_sets, read_defaults_json, suffix, summarize_members, summary_block, target_probability, DefaultSet,
    ParameterSummary, Response, TargetCurves, PRE_ONSET_S,
};
use crate::population::types::{
    aligned, classify, combined_onset, counts_line, sampling_interval_s, OccupantType, Peak, RepresentativeBounds, Representatives,
};
use crate::signal::{Loads, Plane};
use crate::sim::SimOptions;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The direction rule in words (written into the types and the defaults file).
pub const DIRECTION_RULE: &str = "per trial u = L/|L| with L = (mean(-a_x), mean(a_y)) over the fit window [onset, onset + W] (pitch positive forward, roll positive to the occupant's right); load_direction_deg = atan2(u_roll, u_pitch); torso_excursion_deg = max over the window of u_pitch * torso_pitch_deg + u_roll * torso_roll_deg";

/// How the representative pulse of a combined series is made.
pub const PULSE_DESCRIPTION: &str = "pointwise median over all trials of the onset-aligned (combined onset) a_x and, separately, a_y (m/s^2), at the data's sampling interval, from 0.2 s before onset (or from the latest trial start, if later) to the end of the window; onset at t = 0; the sets are simulated and fitted from rest at its first sample";

/// One trial's load direction, excursion and type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CombinedTrialType {
    /// Trial id.
    pub id: String,
    /// Direction of the mean horizontal inertial load, `atan2(u_roll, u_pitch)`, deg (0: forward
    /// pitch, +90: toward a positive roll, the occupant's right).
    pub load_direction_deg: f64,
    /// Largest torso angle along the load direction over the window, deg.
    pub torso_excursion_deg: f64,
    /// Time of that sample from onset, s.
    pub peak_time_s: f64,
    /// The relative torso pitch at that sample, deg.
    pub torso_pitch_at_peak_deg: f64,
    /// The relative torso roll at that sample, deg.
    pub torso_roll_at_peak_deg: f64,
    /// The load pushes this trial's roll against the series' direction: its roll channels and
    /// `a_y` enter the default sets' corridors mirrored (sign changed).
    pub roll_mirrored: bool,
    /// The trial's type (serialised as `type`).
    #[serde(rename = "type")]
    pub kind: OccupantType,
}

/// The classification of a combined series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CombinedTypes {
    /// `combined`.
    pub plane: CombinedTag,
    /// [`DIRECTION_RULE`].
    pub direction_rule: String,
    /// The series' load direction `[pitch, roll]`: the signs of the summed unit vectors (+1 when
    /// the load pushes toward positive angles).
    pub load_direction_signs: [f64; 2],
    /// In dataset order.
    pub trials: Vec<CombinedTrialType>,
    /// The representatives of the three types.
    pub representatives: Representatives,
}

impl CombinedTypes {
    /// The type of trial `id`, when classified.
    pub fn type_of(&self, id: &str) -> Option<OccupantType> {
        self.trials.iter().find(|t| t.id == id).map(|t| t.kind)
    }
}

/// The combined fits of `ds` in `dir` (one `<id>.json` per trial).
///
/// Errors: a file there that is not a combined fit (named); no combined fit at all while `dir`
/// holds planar fit files `<id>.<plane>.json` (the first one named: a planes-apart folder); an
/// empty or missing folder.
pub fn load_combined_fits(ds: &Dataset, dir: &Path) -> Result<Vec<CombinedFit>> {
    let fits = read_fits(ds, dir)?;
    if fits.is_empty() {
        let planar = ds.trials.iter().flat_map(|t| [Plane::Sagittal, Plane::Lateral].map(|p| crate::fit::fit_file(dir, ds, &t.id, p))).find(|f| f.is_file());
        return Err(match planar {
            Some(f) => Error::input(Diagnostic::new(
                &f,
                "a planar fit (planes apart); the 2.5D population steps of a combined series need combined fit files `<trial>.json` (`\"plane\": \"combined\"`): give --compare of the comparison or --fits of a 2.5D structure's folder",
            )),
            None => Error::input(Diagnostic::new(dir, "no combined fit file `<trial>.json` of this dataset here; run `occufit fit` or `occufit compare` first")),
        });
    }
    Ok(fits)
}

/// Onset and window per trial id from combined fits.
pub fn fit_windows(fits: &[CombinedFit]) -> crate::population::types::FitWindows {
    fits.iter().map(|f| (f.record.trial_id.clone(), (f.record.onset_s, f.record.window_s))).collect()
}

/// The unit load direction `u = (u_pitch, u_roll)` of `trial` over `[onset_s, onset_s + window_s]`
/// (module documentation).
///
/// Errors: no accelerations, no sample in the window, or a zero mean load (named file).
pub fn load_unit(trial: &Trial, onset_s: f64, window_s: f64) -> Result<[f64; 2]> {
    let loads = loads_of(trial)?;
    let r = preprocess::window_range(&trial.time_s, onset_s, window_s);
    let n = r.len() as f64;
    let (mut sx, mut sy) = (0.0, 0.0);
    for i in r {
        sx += -loads.x.a_h_mps2[i];
        sy += loads.y.a_h_mps2[i];
    }
    let (lx, ly) = (sx / n, sy / n);
    let norm = lx.hypot(ly);
    if !(norm.is_finite() && norm > 0.0) {
        return Err(Error::input(Diagnostic::new(
            &trial.file,
            format!("no horizontal load between onset {onset_s:.3} s and onset + {window_s} s (mean (-a_x, a_y) = ({lx}, {ly}) m/s^2); expected a maneuver"),
        )));
    }
    Ok([lx / norm, ly / norm])
}

/// The trial's load direction and torso excursion (module documentation), its type left at
/// `average` (the classification sets it).
///
/// Errors: those of [`load_unit`], a missing torso channel, no valid sample pair in the window.
pub fn torso_excursion(trial: &Trial, onset_s: f64, window_s: f64) -> Result<CombinedTrialType> {
    let u = load_unit(trial, onset_s, window_s)?;
    let chan = |p: Plane| {
        trial.angle("torso", p).ok_or_else(|| {
            Error::input(Diagnostic::new(&trial.file, format!("no column `{}`; occupant types need both torso angles", p.angle_column("torso"))))
        })
    };
    let (pitch, roll) = (chan(Plane::Sagittal)?, chan(Plane::Lateral)?);
    let mut best: Option<(usize, f64)> = None;
    for i in preprocess::window_range(&trial.time_s, onset_s, window_s) {
        if let (Some(p), Some(r)) = (pitch.values_deg[i], roll.values_deg[i]) {
            let e = u[0] * p + u[1] * r;
            if best.is_none_or(|(_, b)| e > b) {
                best = Some((i, e));
            }
        }
    }
    let (i, e) = best.ok_or_else(|| {
        Error::input(Diagnostic::new(&trial.file, format!("no sample with both torso angles between onset {onset_s:.3} s and onset + {window_s} s")))
    })?;
    Ok(CombinedTrialType {
        id: trial.id.clone(),
        load_direction_deg: u[1].atan2(u[0]).to_degrees(),
        torso_excursion_deg: e,
        peak_time_s: trial.time_s[i] - onset_s,
        torso_pitch_at_peak_deg: pitch.values_deg[i].unwrap_or(f64::NAN),
        torso_roll_at_peak_deg: roll.values_deg[i].unwrap_or(f64::NAN),
        roll_mirrored: false,
        kind: OccupantType::Average,
    })
}

/// Classify a combined series: per trial [`torso_excursion`] over its fit's window (else its
/// combined onset and `window_s`), then the planar tertile rule and representatives.
///
/// Errors: the located errors of every trial, fewer than 3 trials.
pub fn combined_types(ds: &Dataset, window_s: f64, windows: &crate::population::types::FitWindows, bounds: RepresentativeBounds) -> Result<CombinedTypes> {
    let mut rows = Vec::new();
    let mut errs = Vec::new();
    for t in &ds.trials {
        let w = match windows.get(&t.id) {
            Some(&w) => Ok(w),
            None => combined_onset(t).map(|o| (o.0, window_s)),
        };
        match w.and_then(|(o, w)| torso_excursion(t, o, w)) {
            Ok(r) => rows.push(r),
            Err(Error::Input(d)) => errs.extend(d),
            Err(e) => return Err(e),
        }
    }
    if !errs.is_empty() {
        return Err(Error::Input(errs));
    }
    let peaks: Vec<Peak> = rows.iter().map(|r| Peak { id: r.id.clone(), value_deg: r.torso_excursion_deg, time_s: r.peak_time_s, direction: 1.0 }).collect();
    let types = classify(&peaks, bounds)?;
    let sum = rows.iter().fold([0.0, 0.0], |s, r| [s[0] + r.load_direction_deg.to_radians().cos(), s[1] + r.load_direction_deg.to_radians().sin()]);
    let signs = sum.map(|x| if x < 0.0 { -1.0 } else { 1.0 });
    for (r, t) in rows.iter_mut().zip(&types.trials) {
        r.kind = t.kind;
        r.roll_mirrored = r.load_direction_deg.to_radians().sin() * signs[1] < 0.0;
    }
    Ok(CombinedTypes {
        plane: CombinedTag::Combined,
        direction_rule: DIRECTION_RULE.into(),
        load_direction_signs: signs,
        trials: rows,
        representatives: types.representatives,
    })
}

/// A plain-text table of a combined classification.
pub fn table_text(types: &CombinedTypes) -> String {
    let mut s = format!("{:<12} {:>14} {:>16} {:>8} {:>10} {:>10}  {}\n", "trial", "load dir deg", "excursion deg", "at s", "pitch deg", "roll deg", "type");
    s.push_str(&format!("{}\n", "-".repeat(84)));
    for t in &types.trials {
        let rep = OccupantType::ALL.iter().find(|k| types.representatives.get(**k) == t.id).map(|k| format!("  (representative {k})")).unwrap_or_default();
        s.push_str(&format!(
            "{:<12} {:>14.1} {:>16.2} {:>8.3} {:>10.2} {:>10.2}  {}{}\n",
            t.id, t.load_direction_deg, t.torso_excursion_deg, t.peak_time_s, t.torso_pitch_at_peak_deg, t.torso_roll_at_peak_deg, t.kind, rep
        ));
    }
    s.push_str(&counts_line(
        "combined (torso excursion along the load direction)",
        &types.trials.iter().map(|t| t.kind).collect::<Vec<_>>(),
        &types.representatives,
    ));
    s
}

/// The representative pulse of a combined series (time from onset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CombinedPulse {
    /// Sample times, s from onset (negative before onset).
    pub time_s: Vec<f64>,
    /// `a_x` at each time, m/s^2 (forward positive).
    pub a_x_mps2: Vec<f64>,
    /// `a_y` at each time, m/s^2 (to the occupant's left positive).
    pub a_y_mps2: Vec<f64>,
}

/// Everything the 2.5D sets are made and rated against.
pub struct CombinedBasis {
    /// Time from onset, from the pulse start to the window end.
    pub time_s: Vec<f64>,
    /// The representative pulse on `time_s` (onset at t = 0).
    pub loads: Loads,
    /// The corridors of the template's channels (per segment pitch, roll) on `time_s`.
    pub corridors: Vec<ChannelCorridor>,
    /// Per channel: +1 when the load pushes toward positive angles, -1 otherwise.
    pub directions: Vec<f64>,
    /// Per channel (in the order of `corridors`) the trials' series the corridor was made of,
    /// aligned at onset, in the series' load direction, and the channel's name.
    pub series: Vec<(Vec<Series>, String)>,
    /// Window after onset, s.
    pub window_s: f64,
}

/// The representative pulse and corridors of a combined series for `template`'s channels, in
/// the series' load direction `types.load_direction_signs`: the roll channels and `a_y` of the
/// trials `types` marks `roll_mirrored` enter mirrored (the body is symmetric about its
/// sagittal plane; a corridor of trials pushed left and right would mix the two motions).
///
/// Errors: fewer than 3 trials with both accelerations or a channel, or covering the window.
pub fn combined_basis(ds: &Dataset, template: &CombinedFile, window_s: f64, types: &CombinedTypes) -> Result<CombinedBasis> {
    let dt = sampling_interval_s(ds)?;
    let directions = types.load_direction_signs;
    let sign = |t: &Trial, plane: Plane| if plane == Plane::Lateral && types.trials.iter().any(|r| r.id == t.id && r.roll_mirrored) { -1.0 } else { 1.0 };
    let series = |plane: Plane, values: &dyn Fn(&Trial) -> Option<Vec<Option<f64>>>| -> Result<Vec<Series>> {
        let v = aligned(ds, plane, &|t| values(t).map(|v| v.into_iter().map(|x| x.map(|x| sign(t, plane) * x)).collect()))?;
        Ok(v.into_iter().map(|(_, s)| s).collect())
    };
    let ax = series(Plane::Sagittal, &|t| t.accel_x_mps2.as_ref().map(|a| a.iter().map(|&x| Some(x)).collect()))?;
    let ay = series(Plane::Lateral, &|t| t.accel_y_mps2.as_ref().map(|a| a.iter().map(|&x| Some(x)).collect()))?;
    if ax.len() < 3 || ay.len() < 3 {
        return Err(Error::Invalid(format!("{} trial(s) with a_x and {} with a_y; default sets need at least 3", ax.len(), ay.len())));
    }
    let latest_start = ax.iter().map(|s| s.time_s[0]).fold(f64::NEG_INFINITY, f64::max);
    let pre = PRE_ONSET_S.min((-latest_start).max(0.0));
    let mut names = Vec::new();
    let mut dirs = Vec::new();
    let mut chan_series = Vec::new();
    for seg in &template.segments {
        for (plane, d) in [(Plane::Sagittal, directions[0]), (Plane::Lateral, directions[1])] {
            let col = plane.angle_column(&seg.name);
            let s = series(plane, &|t| t.angles.iter().find(|c| c.name == col).map(|c| c.values_deg.clone()))?;
            if s.len() < 3 {
                return Err(Error::Invalid(format!("{} trial(s) with `{col}`; default sets need at least 3", s.len())));
            }
            names.push(col);
            dirs.push(d);
            chan_series.push(s);
        }
    }
    let mut refs: Vec<(&str, &[Series])> = vec![("a_x", ax.as_slice()), ("a_y", ay.as_slice())];
    refs.extend(names.iter().zip(&chan_series).map(|(n, s)| (n.as_str(), s.as_slice())));
    let c = pointwise(&refs, &Window { dt_s: dt, t_from_s: -pre, t_to_s: window_s })?;
    let keep = c.channels[0].points.iter().zip(&c.channels[1].points).take_while(|(a, b)| a.quantiles.is_some() && b.quantiles.is_some()).count();
    let onset_k = c.time_s.iter().position(|t| t.abs() < 1e-9 * dt.max(1.0)).unwrap_or(0);
    if keep < onset_k + 3 {
        return Err(Error::Invalid("fewer than 3 trials cover the window after onset; no representative pulse".into()));
    }
    let time_s: Vec<f64> = c.time_s[..keep].iter().map(|t| (t * 1e12).round() / 1e12).collect();
    let median = |k: usize| -> Vec<f64> { c.channels[k].points[..keep].iter().map(|p| p.quantiles.map_or(f64::NAN, |q| q.p50)).collect() };
    let loads = Loads::new(time_s.clone(), median(0), median(1))?;
    let corridors = c.channels[2..].iter().map(|ch| ChannelCorridor { channel: ch.channel.clone(), points: ch.points[..keep].to_vec() }).collect();
    let series = chan_series.into_iter().zip(names).collect();
    Ok(CombinedBasis { time_s, loads, corridors, directions: dirs, series, window_s })
}

impl CombinedBasis {
    /// The corridor curves the sets are rated against.
    pub fn curves(&self) -> TargetCurves<'_> {
        TargetCurves { time_s: &self.time_s, corridors: &self.corridors, window_s: self.window_s }
    }

    /// The target probability of each channel for type `kind`.
    pub fn probabilities(&self, kind: OccupantType) -> Vec<f64> {
        self.directions.iter().map(|&d| target_probability(kind, d)).collect()
    }

    /// The target curves in words: `torso_pitch_deg_p84, torso_roll_deg_p16, ...`.
    pub fn target_text(&self, probs: &[f64]) -> String {
        self.corridors.iter().zip(probs).map(|(c, &p)| format!("{}_{}", c.channel, suffix(p))).collect::<Vec<_>>().join(", ")
    }

    /// The representative pulse as written into the defaults file.
    pub fn pulse(&self) -> CombinedPulse {
        CombinedPulse { time_s: self.time_s.clone(), a_x_mps2: self.loads.x.a_h_mps2.clone(), a_y_mps2: self.loads.y.a_h_mps2.clone() }
    }

    /// Simulate `model` (its onset replaced by 0) under the representative pulse.
    pub fn respond(&self, model: &CombinedFile) -> Result<Response> {
        let mut m = model.clone();
        m.controller.onset_s = Some(0.0);
        let tr = crate::sim::combined::simulate(&m, &self.loads, &self.time_s, &SimOptions::default())?;
        Ok(Response { time_s: tr.time_s, channels: tr.columns.into_iter().zip(tr.angles_deg).collect() })
    }

    /// A synthetic trial whose angle channels are the corridor curves at `probs` and whose
    /// accelerations are the representative pulse; onset given at 0.
    pub fn synthetic_trial(&self, ds: &Dataset, id: &str, probs: &[f64]) -> Trial {
        let accel = (Some(self.loads.x.a_h_mps2.clone()), Some(self.loads.y.a_h_mps2.clone()));
        crate::population::defaults::synthetic_trial(ds, id, self.curves(), probs, accel, Plane::Sagittal)
    }

    /// A default set: `model` simulated under the representative pulse and rated against the
    /// type's target curves.
    fn default_set(&self, spec: SetSpec) -> Result<DefaultSet<CombinedTag>> {
        let probs = self.probabilities(spec.kind);
        let response = self.respond(&spec.model)?;
        let (iso18571, inside_band_fraction, inside_band_fraction_per_channel) = self.curves().rate(&response, &probs)?;
        Ok(DefaultSet {
            kind: spec.kind,
            method: spec.method.into(),
            plane: CombinedTag::Combined,
            model: serde_json::to_value(&spec.model).map_err(|e| Error::Invalid(e.to_string()))?,
            target: self.target_text(&probs),
            iso18571,
            inside_band_fraction,
            inside_band_fraction_per_channel,
            trials: spec.trials,
            parameters: spec.parameters,
            response,
        })
    }
}

/// A set before it is simulated and rated.
struct SetSpec {
    kind: OccupantType,
    method: &'static str,
    model: CombinedFile,
    trials: Vec<String>,
    parameters: Vec<ParameterSummary>,
}

/// The defaults file of a combined series (`"plane": "combined"`; otherwise parallel to the
/// planar `DefaultsFile`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CombinedDefaultsFile {
    /// `name` of the dataset.
    pub dataset: String,
    /// `combined`.
    pub maneuver: String,
    /// `combined`: every set is a 2.5D model file.
    pub plane: CombinedTag,
    /// The structure of the sets (the comparison's choice, or the fits' structure).
    pub structure: String,
    /// Window after onset over which the sets are fitted and rated, s.
    pub window_s: f64,
    /// How the representative pulse is made ([`PULSE_DESCRIPTION`]).
    pub pulse_description: String,
    /// The representative pulse.
    pub pulse: CombinedPulse,
    /// Per channel: +1 when the load pushes toward positive angles, -1 otherwise (it decides
    /// which corridor curve a type's target is).
    pub load_direction_per_channel: BTreeMap<String, f64>,
    /// The classification.
    pub types: CombinedTypes,
    /// Folder of the individual fits summarised.
    pub fits_dir: String,
    /// Every set: per type `corridor-fit`, `fit-summary`, `fit-medoid`.
    pub sets: Vec<DefaultSet<CombinedTag>>,
    /// Version of occufit that made the file.
    pub occufit_version: String,
}

impl CombinedDefaultsFile {
    /// Read a combined defaults file; every set's model is validated.
    ///
    /// Errors: the file is not one (field, line and column named), a set's invalid model.
    pub fn load(path: &Path) -> Result<CombinedDefaultsFile> {
        let f: CombinedDefaultsFile = read_defaults_json(path)?;
        for (i, s) in f.sets.iter().enumerate() {
            let text = serde_json::to_string(&s.model).map_err(|e| Error::Invalid(e.to_string()))?;
            CombinedFile::from_json_str(&text, path).map_err(|e| in_set_model(e, i))?;
        }
        Ok(f)
    }
}

/// How the combined default sets are made.
#[derive(Debug, Clone)]
pub struct CombinedDefaultsOptions {
    /// Folder of the individual 2.5D fits.
    pub fits_dir: PathBuf,
    /// The structure's name (written into the file).
    pub structure: String,
    /// Window after onset, s; `None`: the fits' window.
    pub window_s: Option<f64>,
    /// How the representatives are chosen.
    pub bounds: RepresentativeBounds,
    /// Settings of the corridor fits (seed, bounds, optimiser, the structure's freed numbers).
    pub settings: FitSettings,
}

/// The combined default sets of `ds` from the 2.5D fits in `opts.fits_dir` (module
/// documentation).
///
/// Errors: those of [`load_combined_fits`], [`combined_types`], [`combined_basis`] and the
/// corridor fits.
pub fn make_combined_defaults(ds: &Dataset, opts: &CombinedDefaultsOptions, obs: &dyn Observer) -> Result<CombinedDefaultsFile> {
    let fits = load_combined_fits(ds, &opts.fits_dir)?;
    if fits.len() < ds.trials.len() {
        obs.warning(&format!(
            "{}: combined fits of {} of {} trials; the others are left out of the sets",
            opts.fits_dir.display(),
            fits.len(),
            ds.trials.len()
        ));
    }
    let window_s = opts.window_s.unwrap_or(fits[0].record.window_s);
    let types = combined_types(ds, window_s, &fit_windows(&fits), opts.bounds)?;
    let template = template_for(Some(&fits[0].model));
    let basis = combined_basis(ds, &template, window_s, &types)?;
    let settings = FitSettings { window_s: Some(window_s), ..opts.settings.clone() };
    let layout = layout_of(&template, &settings);
    let members_of = |kind| fits.iter().filter(|f| types.type_of(&f.record.trial_id) == Some(kind)).collect::<Vec<_>>();
    obs.start("default sets (combined)", 2 * OccupantType::ALL.len() as u64);
    let corridor_sets = || -> Result<Vec<DefaultSet<CombinedTag>>> {
        OccupantType::ALL
            .par_iter()
            .map(|&kind| {
                let probs = basis.probabilities(kind);
                let id = format!("corridor-{}", kind.as_str());
                let trial = basis.synthetic_trial(ds, &id, &probs);
                let job = CombinedJob {
                    trial: &trial,
                    template: template.clone(),
                    onset_s: 0.0,
                    onset_source: OnsetSource::Given,
                    window_s,
                    file: opts.fits_dir.join(format!("{id}.json")),
                    hash: format!("{:016x}", fnv1a(&[format!("{:?}", trial.angles).as_bytes(), format!("{:?}", basis.loads).as_bytes()])),
                    warm: members_of(kind).iter().map(|f| f.model.clone()).collect(),
                };
                let fit = fit_job(&job, &settings, &ds.name)?;
                let mut model = fit.model;
                model.controller.onset_s = None;
                let set = basis.default_set(SetSpec { kind, method: "corridor-fit", model, trials: Vec::new(), parameters: Vec::new() })?;
                obs.item_done(&format!("{} (combined) corridor fit done", kind.as_str()));
                Ok(set)
            })
            .collect()
    };
    let member_sets = || -> Result<Vec<DefaultSet<CombinedTag>>> {
        let mut specs = Vec::new();
        for kind in OccupantType::ALL {
            let members = members_of(kind);
            if members.is_empty() {
                obs.item_done(&format!("{} (combined) fit summary: no trials of this type", kind.as_str()));
                continue;
            }
            let values: Vec<Vec<f64>> = members.iter().map(|f| pack(&layout, &f.model)).collect();
            let params = summarize_members(&layout, &values)?;
            let ids: Vec<String> = members.iter().map(|f| f.record.trial_id.clone()).collect();
            let model_with = |v: &[f64]| {
                let mut m = template.clone();
                apply(&layout, v, &mut m);
                m
            };
            let mut model = model_with(&params.iter().map(|p| p.value).collect::<Vec<_>>());
            model.fit = Some(summary_block(&ds.name, kind, &ids, &params));
            specs.push(SetSpec { kind, method: "fit-summary", model, trials: ids.clone(), parameters: params });
            let probs = basis.probabilities(kind);
            let distances: Vec<f64> =
                values.par_iter().map(|v| basis.respond(&model_with(v)).and_then(|r| basis.curves().distance(&r, &probs)).unwrap_or(f64::NAN)).collect();
            if let Some((i, d)) = medoid(&distances) {
                let mut model = model_with(&values[i]);
                model.fit = Some(medoid_block(&ds.name, kind, &ids, i, d, &distances));
                specs.push(SetSpec { kind, method: "fit-medoid", model, trials: vec![ids[i].clone()], parameters: Vec::new() });
            }
            obs.item_done(&format!("{} (combined) fit summary and medoid done", kind.as_str()));
        }
        rated_sets(specs, "combined", obs, |s| (s.kind, s.method, basis.default_set(s)))
    };
    let sets = by_type(rayon::join(corridor_sets, member_sets), obs)?;
    Ok(CombinedDefaultsFile {
        dataset: ds.name.clone(),
        maneuver: ds.maneuver.as_str().into(),
        plane: CombinedTag::Combined,
        structure: opts.structure.clone(),
        window_s,
        pulse_description: PULSE_DESCRIPTION.into(),
        pulse: basis.pulse(),
        load_direction_per_channel: basis.corridors.iter().map(|c| c.channel.clone()).zip(basis.directions.iter().copied()).collect(),
        types,
        fits_dir: opts.fits_dir.display().to_string(),
        sets,
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    })
}

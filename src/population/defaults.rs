//! Default gain sets per occupant type: what to put into a simulation without testing
//! volunteers of one's own.
//!
//! For every plane of the maneuver and every type (slack, average, tense; see
//! [`crate::population::types`]) three sets are made:
//! - `corridor-fit`: the model fitted, with the machinery of `occufit fit` ([`fit_job`]), to the
//!   type's corridor curve (slack: the 84 % curve, average: the median, tense: the 16 % curve,
//!   all channels together; in a plane whose load pushes toward negative angles, 16 % and 84 %
//!   swap), driven by the representative pulse ([`PULSE_DESCRIPTION`]). The fit sees a synthetic
//!   trial whose angle channels are the corridor curves and whose acceleration is that pulse.
//! - `fit-summary`: the robust summary of the individual fits of the trials of that type: per
//!   parameter the median of ln(value) (gains and the reaction time alike), with the quartiles
//!   and the interquartile range in ln space; the model gets exp(median). Medians of correlated
//!   parameters need not make a motion like any of the volunteers' (on the shipped mismatched
//!   braking series with the `seat` structure its head rates 0.43-0.63), so a third set is made:
//! - `fit-medoid`: the type's most representative volunteer, the individual fit of the type whose
//!   response under the representative pulse is nearest the type's target curve
//!   ([`MEDOID_RULE`]): one person's parameters, which belong together.
//!
//! Each set is rated against its target curve over `[0, window]` (ISO/TS 18571 per channel) and
//! by the share of the window's corridor samples where its response lies in the 16-84 % band.

use crate::data::{preprocess, AngleChannel, Dataset, OnsetSource, Trial};
use crate::error::{Diagnostic, Error, Result};
use crate::fit::free::FreeParam;
use crate::fit::layout::ParamLayout;
use crate::fit::{fit_dataset, fit_file, fit_job, fnv1a, template_for, FitRecord, FitSettings, Job, RunOptions, TrialFit};
use crate::modelfile::ModelFile;
use crate::observe::Observer;
use crate::population::corridor::{pointwise, quantile_sorted, ChannelCorridor, Series, Window};
use crate::population::types::{
    aligned_accel, aligned_channel, dataset_load_direction, dataset_types, sampling_interval_s, FitWindows, OccupantType, RepresentativeBounds, Types,
};
use crate::rating::{rate, Iso18571};
use crate::signal::{Plane, Pulse};
use crate::sim::{simulate, SimOptions};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How the `fit-medoid` set's volunteer is chosen, as written into its model's `fit` block.
pub const MEDOID_RULE: &str = "among the individual fits of the type, the one whose response under the representative pulse (its gains, reaction time and free parameters on the sets' structure) has the smallest distance to the type's target curve over [0, window]: the mean over the channels of the RMS difference divided by the target's largest |value| (the earlier trial on a tie)";

/// What [`PlaneBasis::rate`] gives: ISO/TS 18571 ratings per channel, the inside-band fraction
/// over all channels, and per channel.
pub type SetRatings = (BTreeMap<String, Rating>, f64, BTreeMap<String, f64>);

/// Read the fit files of `ds` in `plane` found in `dir` (trials without a file are left out).
/// A file that exists but is not a valid fitted model file is an error.
pub fn load_fits(ds: &Dataset, dir: &Path, plane: Plane, obs: &dyn Observer) -> Result<Vec<TrialFit>> {
    let mut out = Vec::new();
    let mut missing = Vec::new();
    for t in &ds.trials {
        let file = fit_file(dir, ds, &t.id, plane);
        let text = match std::fs::read_to_string(&file) {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                missing.push(t.id.as_str());
                continue;
            }
            Err(e) => return Err(Error::io(&file, e)),
        };
        let model = ModelFile::from_json_str(&text, &file)?;
        let Some(fit) = model.fit.clone() else {
            return Err(Error::input(crate::error::Diagnostic::new(&file, "no `fit` block; expected a model file written by `occufit fit`").field("fit")));
        };
        let record: FitRecord = serde_json::from_value(fit)
            .map_err(|e| Error::input(crate::error::Diagnostic::new(&file, format!("{e}; expected the `fit` block of `occufit fit`")).field("fit")))?;
        out.push(TrialFit { model, record, reused: true, file });
    }
    if !out.is_empty() && !missing.is_empty() {
        obs.warning(&format!(
            "{}: no {} fit for trial(s) {}; they are left out (run `occufit fit` to add them)",
            dir.display(),
            plane.as_str(),
            missing.join(", ")
        ));
    }
    Ok(out)
}

/// Seconds of the representative pulse before onset (at most; less when a trial starts later).
pub const PRE_ONSET_S: f64 = 0.2;

/// How the representative pulse is made (written into every defaults file).
pub const PULSE_DESCRIPTION: &str = "pointwise median over all trials of the onset-aligned in-plane acceleration a_h (m/s^2), at the data's sampling interval, from 0.2 s before onset (or from the latest trial start, if later) to the end of the window; onset at t = 0; the sets are simulated and fitted from rest at its first sample";

/// One parameter of a fit-summary set: median and quartiles of the individual fits, in ln space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterSummary {
    /// Parameter name, as in the fit files (`torso.kp_low`, ..., `reaction_time_s`).
    pub name: String,
    /// exp(median of ln value).
    pub value: f64,
    /// exp(25 % quantile of ln value).
    pub q25: f64,
    /// exp(75 % quantile of ln value).
    pub q75: f64,
    /// Interquartile range in ln space.
    pub iqr_ln: f64,
    /// Number of fits summarised.
    pub n: usize,
}

/// The four ISO/TS 18571 scores, overall rating and grade of one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rating {
    /// Corridor score Z.
    pub corridor: f64,
    /// Phase score E_P.
    pub phase: f64,
    /// Magnitude score E_M.
    pub magnitude: f64,
    /// Slope score E_S.
    pub slope: f64,
    /// Overall rating `0.4 Z + 0.2 E_P + 0.2 E_M + 0.2 E_S`.
    pub overall: f64,
    /// Grade: `excellent`, `good`, `fair` or `poor`.
    pub grade: String,
}

impl From<&Iso18571> for Rating {
    fn from(r: &Iso18571) -> Self {
        Rating { corridor: r.corridor, phase: r.phase, magnitude: r.magnitude, slope: r.slope, overall: r.overall, grade: r.grade.as_str().into() }
    }
}

/// Relative angles over time, one vector per channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// Sample times, s from onset.
    pub time_s: Vec<f64>,
    /// Per channel name (`torso_pitch_deg`, ...), the simulated angle at each time, deg.
    pub channels: BTreeMap<String, Vec<f64>>,
}

/// The representative pulse of one plane (time from onset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RepresentativePulse {
    /// The plane whose in-plane acceleration this is.
    pub plane: Plane,
    /// Sample times, s from onset (negative before onset).
    pub time_s: Vec<f64>,
    /// In-plane horizontal vehicle acceleration `a_h` at each time, m/s^2 (`a_x` sagittal, `-a_y`
    /// lateral).
    pub a_h_mps2: Vec<f64>,
}

/// One default gain set (`P`: the plane tag of its model, [`Plane`] or, for a 2.5D set,
/// `CombinedTag`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DefaultSet<P = Plane> {
    /// The occupant type the set stands for (serialised as `type`).
    #[serde(rename = "type")]
    pub kind: OccupantType,
    /// `corridor-fit`, `fit-summary` or `fit-medoid`.
    pub method: String,
    /// The plane of the set's model.
    pub plane: P,
    /// A model file (`occufit simulate --model` accepts it); `controller.onset_s` is left out so
    /// that the onset is detected from whatever pulse it is given.
    pub model: serde_json::Value,
    /// The target curve: `<channel>_p84` etc. of the pointwise corridor.
    pub target: String,
    /// ISO/TS 18571 rating of the response against the target curve, per channel, over the window.
    pub iso18571: BTreeMap<String, Rating>,
    /// Share of the window's corridor samples (all channels) where the response is inside the
    /// 16-84 % band (inclusive).
    pub inside_band_fraction: f64,
    /// The same share per channel.
    pub inside_band_fraction_per_channel: BTreeMap<String, f64>,
    /// fit-summary: the trials summarised; fit-medoid: the trial chosen; corridor-fit: empty.
    pub trials: Vec<String>,
    /// fit-summary: the robust summary of every parameter; corridor-fit: empty.
    pub parameters: Vec<ParameterSummary>,
    /// The response to the representative pulse (time from onset).
    pub response: Response,
}

/// The classification used, per plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaneTypes {
    /// The plane classified.
    pub plane: Plane,
    /// +1 when the load pushes toward positive angles, -1 otherwise.
    pub load_direction: f64,
    /// The trials' types and the representatives.
    #[serde(flatten)]
    pub types: Types,
}

/// The `defaults.json` file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DefaultsFile {
    /// `name` of the dataset, from `dataset.json`.
    pub dataset: String,
    /// The dataset's maneuver (`braking`, `lane_change`, ...).
    pub maneuver: String,
    /// Window after onset over which the sets are fitted and rated, s.
    pub window_s: f64,
    /// How the representative pulses are made ([`PULSE_DESCRIPTION`]).
    pub pulse_description: String,
    /// The representative pulse of each plane.
    pub pulses: Vec<RepresentativePulse>,
    /// The classification of each plane.
    pub types: Vec<PlaneTypes>,
    /// Folder of the individual fits that were summarised.
    pub fits_dir: String,
    /// Every default set: per plane and type, `corridor-fit` and `fit-summary`.
    pub sets: Vec<DefaultSet>,
    /// Version of occufit that made the file.
    pub occufit_version: String,
}

impl DefaultSet<Plane> {
    /// The set's model, validated.
    pub fn model_file(&self, path: &Path) -> Result<ModelFile> {
        let text = serde_json::to_string(&self.model).map_err(|e| Error::Invalid(e.to_string()))?;
        ModelFile::from_json_str(&text, path)
    }
}

impl DefaultsFile {
    /// Read a defaults file; every set's model is validated.
    pub fn load(path: &Path) -> Result<DefaultsFile> {
        let f: DefaultsFile = read_defaults_json(path)?;
        for (i, s) in f.sets.iter().enumerate() {
            s.model_file(path).map_err(|e| in_set_model(e, i))?;
        }
        Ok(f)
    }
}

/// Read a JSON file written by `occufit defaults` into `T`; a mismatch names the file, the field
/// and the line and column.
pub fn read_defaults_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        let mut d = Diagnostic::new(path, format!("{inner}; expected a defaults file written by `occufit defaults`"));
        if inner.line() > 0 {
            d = d.at(inner.line(), inner.column());
        }
        Error::input(d.field(field))
    })
}

/// Rename the located errors of `sets[i].model` so that they name the set's field.
pub fn in_set_model(e: Error, i: usize) -> Error {
    match e {
        Error::Input(ds) => Error::Input(
            ds.into_iter()
                .map(|d| {
                    let fld = d.field.clone().map(|x| format!("sets[{i}].model.{x}")).unwrap_or(format!("sets[{i}].model"));
                    Diagnostic { line: None, column: None, field: Some(fld), ..d }
                })
                .collect(),
        ),
        o => o,
    }
}

/// Share of samples with `lower <= y <= upper` among those where both bounds are known; `None`
/// when there are none.
pub fn inside_band_fraction(values: &[f64], lower: &[Option<f64>], upper: &[Option<f64>]) -> Option<f64> {
    let (inside, count) = inside_band_counts(values, lower, upper);
    (count > 0).then(|| inside as f64 / count as f64)
}

fn inside_band_counts(values: &[f64], lower: &[Option<f64>], upper: &[Option<f64>]) -> (usize, usize) {
    let mut inside = 0;
    let mut count = 0;
    for ((y, lo), hi) in values.iter().zip(lower).zip(upper) {
        if let (Some(lo), Some(hi)) = (lo, hi) {
            count += 1;
            if *y >= *lo && *y <= *hi {
                inside += 1;
            }
        }
    }
    (inside, count)
}

/// The median and quartiles of `values` on a linear scale (a reaction time, a weight, a free
/// parameter searched linearly); `iqr_ln` then holds the linear q75 - q25.
pub fn summarize_linear(name: &str, values: &[f64]) -> Result<ParameterSummary> {
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!("parameter {name}: expected finite values to summarise, got {values:?}")));
    }
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let (q25, q50, q75) = (quantile_sorted(&v, 0.25), quantile_sorted(&v, 0.5), quantile_sorted(&v, 0.75));
    Ok(ParameterSummary { name: name.into(), value: q50, q25, q75, iqr_ln: q75 - q25, n: values.len() })
}

/// The median (in ln space) and quartiles of positive `values`.
pub fn summarize_ln(name: &str, values: &[f64]) -> Result<ParameterSummary> {
    if values.is_empty() || values.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(Error::Invalid(format!("parameter {name}: expected positive values to summarise in ln space, got {values:?}")));
    }
    let mut ln: Vec<f64> = values.iter().map(|v| v.ln()).collect();
    ln.sort_by(|a, b| a.total_cmp(b));
    let (q25, q50, q75) = (quantile_sorted(&ln, 0.25), quantile_sorted(&ln, 0.5), quantile_sorted(&ln, 0.75));
    Ok(ParameterSummary { name: name.into(), value: q50.exp(), q25: q25.exp(), q75: q75.exp(), iqr_ln: q75 - q25, n: values.len() })
}

/// Quantile curve `p` of a channel corridor (`None` where n < 3).
pub fn corridor_curve(c: &ChannelCorridor, p: f64) -> Vec<Option<f64>> {
    c.points
        .iter()
        .map(|pt| {
            pt.quantiles.map(|q| match p {
                0.0 => q.p0,
                0.16 => q.p16,
                0.5 => q.p50,
                0.84 => q.p84,
                _ => q.p100,
            })
        })
        .collect()
}

/// The corridor probability of a type's target curve in a plane with load direction `d`:
/// slack moves most in the load direction (84 % for d = +1, 16 % for d = -1).
pub fn target_probability(kind: OccupantType, d: f64) -> f64 {
    let p = kind.corridor_probability();
    if d < 0.0 {
        1.0 - p
    } else {
        p
    }
}

/// Every set of `specs` made by `make` (kind, method, the set) in parallel, in order; a
/// `fit-summary` set whose model gives no motion under the representative pulse is left out
/// with a warning (`label`: the plane, or `combined`).
///
/// Errors: the first failing set that is not a fit summary.
pub fn rated_sets<S: Send, P: Send>(
    specs: Vec<S>,
    label: &str,
    obs: &dyn Observer,
    make: impl Fn(S) -> (OccupantType, &'static str, Result<DefaultSet<P>>) + Sync + Send,
) -> Result<Vec<DefaultSet<P>>> {
    specs
        .into_par_iter()
        .map(|s| match make(s) {
            // The median parameters of correlated fits can make a model whose contact chatters
            // under the representative pulse: that set is left out, said so.
            (kind, "fit-summary", Err(e)) => {
                obs.warning(&format!("{} ({label}) fit summary left out: its model under the representative pulse: {e}", kind.as_str()));
                Ok(None)
            }
            (_, _, other) => other.map(Some),
        })
        .collect::<Result<Vec<_>>>()
        .map(|v| v.into_iter().flatten().collect())
}

/// Default sets or the error that stopped them.
pub type SetsResult<P> = Result<Vec<DefaultSet<P>>>;

/// The corridor fits and the member sets (as `rayon::join` gives them) in the file's order:
/// per type the corridor fit, then the fit summary and the medoid; `obs` is told the step is
/// done.
///
/// Errors: either side's.
pub fn by_type<P>(joined: (SetsResult<P>, SetsResult<P>), obs: &dyn Observer) -> SetsResult<P> {
    let (corridor, mut members) = (joined.0?, joined.1?);
    obs.finish();
    let mut sets = Vec::new();
    for c in corridor {
        let kind = c.kind;
        sets.push(c);
        sets.extend(members.extract_if(.., |m| m.kind == kind));
    }
    Ok(sets)
}

/// The `fit` block of a `fit-summary` set.
pub fn summary_block(dataset: &str, kind: OccupantType, ids: &[String], params: &[ParameterSummary]) -> serde_json::Value {
    serde_json::json!({
        "method": "fit-summary",
        "summary": "median of ln(value) over the individual fits of the type, exp'd; q25/q75 likewise; iqr_ln = q75 - q25 of ln(value) (for linearly searched free parameters: median, quartiles and q75 - q25 on the linear scale)",
        "dataset": dataset,
        "type": kind.as_str(),
        "trials": ids,
        "parameters": params,
    })
}

/// The `fit` block of a `fit-medoid` set: member `i` of `ids` chosen at distance `d`.
pub fn medoid_block(dataset: &str, kind: OccupantType, ids: &[String], i: usize, d: f64, distances: &[f64]) -> serde_json::Value {
    serde_json::json!({
        "method": "fit-medoid",
        "selection": MEDOID_RULE,
        "dataset": dataset,
        "type": kind.as_str(),
        "trial": ids[i],
        "distance": d,
        "candidates": ids.iter().zip(distances).map(|(id, d)| serde_json::json!({"trial": id, "distance": d.is_finite().then_some(*d)})).collect::<Vec<_>>(),
    })
}

/// The member with the smallest finite distance (the earlier on a tie) and that distance.
pub fn medoid(distances: &[f64]) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &d) in distances.iter().enumerate() {
        if d.is_finite() && best.is_none_or(|(_, b)| d < b) {
            best = Some((i, d));
        }
    }
    best
}

/// Per parameter of `layout`, the summary of the members' values (`member_values[m][i]`):
/// in ln space, linearly for linearly searched free parameters.
pub fn summarize_members(layout: &ParamLayout, member_values: &[Vec<f64>]) -> Result<Vec<ParameterSummary>> {
    let mut params = Vec::new();
    for (i, name) in layout.names().iter().enumerate() {
        let vals: Vec<f64> = member_values.iter().map(|v| v[i]).collect();
        params.push(if layout.kind(i) == crate::fit::layout::ParamKind::FreeLinear { summarize_linear(name, &vals)? } else { summarize_ln(name, &vals)? });
    }
    Ok(params)
}

/// The corridor column suffix of probability `p` (`p16`, `p50`, `p84`).
pub fn suffix(p: f64) -> &'static str {
    if p == 0.84 {
        "p84"
    } else if p == 0.16 {
        "p16"
    } else {
        "p50"
    }
}

/// Everything the sets of one plane are made and rated against.
pub struct PlaneBasis {
    /// The plane.
    pub plane: Plane,
    /// +1 when the load pushes toward positive angles, -1 otherwise.
    pub load_direction: f64,
    /// Time from onset, from the pulse start to the window end.
    pub time_s: Vec<f64>,
    /// The representative pulse on `time_s` (onset at t = 0).
    pub pulse: Pulse,
    /// The corridors of the plane's channels (segment order of the template) on `time_s`.
    pub corridors: Vec<ChannelCorridor>,
    /// Window after onset, s.
    pub window_s: f64,
}

/// The representative pulse and corridors of `plane`.
pub fn plane_basis(ds: &Dataset, plane: Plane, template: &ModelFile, window_s: f64) -> Result<PlaneBasis> {
    let dt = sampling_interval_s(ds)?;
    let acc = aligned_accel(ds, plane)?;
    if acc.len() < 3 {
        return Err(Error::Invalid(format!("{} trial(s) with an acceleration for the {} plane; default sets need at least 3", acc.len(), plane.as_str())));
    }
    let latest_start = acc.iter().map(|(_, s)| s.time_s[0]).fold(f64::NEG_INFINITY, f64::max);
    let pre = PRE_ONSET_S.min((-latest_start).max(0.0));
    let win = Window { dt_s: dt, t_from_s: -pre, t_to_s: window_s };
    let acc_series: Vec<Series> = acc.into_iter().map(|(_, s)| s).collect();
    let mut names = Vec::new();
    let mut chan_series = Vec::new();
    for seg in &template.segments {
        let col = plane.angle_column(&seg.name);
        let s: Vec<Series> = aligned_channel(ds, plane, &col)?.into_iter().map(|(_, s)| s).collect();
        if s.len() < 3 {
            return Err(Error::Invalid(format!("{} trial(s) with `{col}`; default sets need at least 3", s.len())));
        }
        names.push(col);
        chan_series.push(s);
    }
    let mut refs: Vec<(&str, &[Series])> = vec![("a_h", acc_series.as_slice())];
    refs.extend(names.iter().zip(&chan_series).map(|(n, s)| (n.as_str(), s.as_slice())));
    let c = pointwise(&refs, &win)?;
    // Keep the leading run of times where the pulse median exists.
    let keep = c.channels[0].points.iter().take_while(|p| p.quantiles.is_some()).count();
    let onset_k = c.time_s.iter().position(|t| t.abs() < 1e-9 * dt.max(1.0)).unwrap_or(0);
    if keep < onset_k + 3 {
        return Err(Error::Invalid("fewer than 3 trials cover the window after onset; no representative pulse".into()));
    }
    let time_s: Vec<f64> = c.time_s[..keep].iter().map(|t| (t * 1e12).round() / 1e12).collect();
    let a: Vec<f64> = c.channels[0].points[..keep].iter().map(|p| p.quantiles.unwrap().p50).collect();
    let pulse = Pulse::new(time_s.clone(), a)?;
    let corridors = c.channels[1..].iter().map(|ch| ChannelCorridor { channel: ch.channel.clone(), points: ch.points[..keep].to_vec() }).collect();
    Ok(PlaneBasis { plane, load_direction: dataset_load_direction(ds, plane), time_s, pulse, corridors, window_s })
}

impl PlaneBasis {
    /// A default set: `model` simulated under the representative pulse and rated against the
    /// corridor curve at probability `p`.
    #[allow(clippy::too_many_arguments)]
    fn default_set(
        &self,
        kind: OccupantType,
        method: &str,
        plane: Plane,
        model: &ModelFile,
        p: f64,
        trials: Vec<String>,
        parameters: Vec<ParameterSummary>,
    ) -> Result<DefaultSet> {
        let response = self.respond(model)?;
        let (iso18571, inside_band_fraction, inside_band_fraction_per_channel) = self.rate(&response, p)?;
        Ok(DefaultSet {
            kind,
            method: method.into(),
            plane,
            model: model_json(model)?,
            target: format!("{} corridor curve of every channel", suffix(p)),
            iso18571,
            inside_band_fraction,
            inside_band_fraction_per_channel,
            trials,
            parameters,
            response,
        })
    }

    /// The corridor curves the plane's sets are rated against.
    pub fn curves(&self) -> TargetCurves<'_> {
        TargetCurves { time_s: &self.time_s, corridors: &self.corridors, window_s: self.window_s }
    }

    /// A synthetic trial whose angle channels are the corridor curves at probability `p` and whose
    /// acceleration is the representative pulse; onset given at 0.
    pub fn synthetic_trial(&self, ds: &Dataset, id: &str, p: f64) -> Trial {
        let a = self.pulse.a_h_mps2.clone();
        let (ax, ay) = match self.plane {
            Plane::Sagittal => (Some(a), None),
            Plane::Lateral => (None, Some(a.iter().map(|x| -x).collect())),
        };
        synthetic_trial(ds, id, self.curves(), &vec![p; self.corridors.len()], (ax, ay), self.plane)
    }

    /// Simulate `model` (its onset replaced by 0) under the representative pulse.
    pub fn respond(&self, model: &ModelFile) -> Result<Response> {
        let mut m = model.clone();
        m.controller.onset_s = Some(0.0);
        let tr = simulate(&m, &self.pulse, &self.time_s, &SimOptions::default())?;
        Ok(Response { time_s: tr.time_s, channels: tr.columns.into_iter().zip(tr.angles_deg).collect() })
    }

    /// [`TargetCurves::distance`] with the corridor curve `p` in every channel.
    pub fn distance_to_target(&self, resp: &Response, p: f64) -> Result<f64> {
        self.curves().distance(resp, &vec![p; self.corridors.len()])
    }

    /// [`TargetCurves::rate`] with the corridor curve `p` in every channel.
    pub fn rate(&self, resp: &Response, p: f64) -> Result<SetRatings> {
        self.curves().rate(resp, &vec![p; self.corridors.len()])
    }
}

/// A synthetic trial on `curves`' time base whose angle channels are its corridor curves at
/// `probs` (one per channel; a channel name without a plane taken in `plane`) and whose
/// accelerations are `accel` (`a_x`, `a_y`); onset given at 0.
pub fn synthetic_trial(ds: &Dataset, id: &str, curves: TargetCurves<'_>, probs: &[f64], accel: (Option<Vec<f64>>, Option<Vec<f64>>), plane: Plane) -> Trial {
    let angles = curves
        .corridors
        .iter()
        .zip(probs)
        .map(|(c, &p)| {
            let (segment, plane) = crate::data::trial::parse_angle_column(&c.channel).unwrap_or((c.channel.clone(), plane));
            AngleChannel { name: c.channel.clone(), segment, plane, values_deg: corridor_curve(c, p) }
        })
        .collect();
    Trial {
        id: id.into(),
        file: ds.dir.join(format!("<{id}>")),
        subject: Default::default(),
        awareness: None,
        repetition: None,
        onset_given_s: Some(0.0),
        time_s: curves.time_s.to_vec(),
        accel_x_mps2: accel.0,
        accel_y_mps2: accel.1,
        angles,
        belt_force_kn: None,
    }
}

/// Corridors of some channels on one time base from onset, and the window the sets are rated
/// over: what a default set of either kind (planar, 2.5D) is rated against.
#[derive(Debug, Clone, Copy)]
pub struct TargetCurves<'a> {
    /// Time from onset, s.
    pub time_s: &'a [f64],
    /// One corridor per channel on `time_s`.
    pub corridors: &'a [ChannelCorridor],
    /// Window after onset, s.
    pub window_s: f64,
}

impl TargetCurves<'_> {
    /// Indices of `time_s` inside the window `[0, window_s]`.
    fn window_idx(&self) -> std::ops::Range<usize> {
        preprocess::window_range(self.time_s, 0.0, self.window_s)
    }

    /// The distance of [`MEDOID_RULE`] between a response and the corridor curves `probs` (one
    /// probability per channel) over the window: the mean over the channels of the RMS
    /// difference (samples where the curve is known) divided by the curve's largest |value|;
    /// channels without a known sample or with a zero curve left out (NaN when none is left).
    pub fn distance(&self, resp: &Response, probs: &[f64]) -> Result<f64> {
        let r = self.window_idx();
        let (mut sum, mut n) = (0.0, 0usize);
        for (c, &p) in self.corridors.iter().zip(probs) {
            let y = resp.channels.get(&c.channel).ok_or_else(|| Error::Invalid(format!("the response has no channel `{}`", c.channel)))?;
            let target = corridor_curve(c, p);
            let (mut sq, mut k, mut peak) = (0.0, 0usize, 0.0f64);
            for i in r.clone() {
                if let Some(v) = target[i] {
                    sq += (y[i] - v) * (y[i] - v);
                    k += 1;
                    peak = peak.max(v.abs());
                }
            }
            if k > 0 && peak > 0.0 {
                sum += (sq / k as f64).sqrt() / peak;
                n += 1;
            }
        }
        Ok(if n > 0 { sum / n as f64 } else { f64::NAN })
    }

    /// ISO/TS 18571 ratings against the corridor curves `probs` (one probability per channel)
    /// and the inside-band fractions.
    pub fn rate(&self, resp: &Response, probs: &[f64]) -> Result<SetRatings> {
        let r = self.window_idx();
        // Per channel (in parallel, each a 10 kHz rating): the rating and the inside-band counts.
        let per_channel = self
            .corridors
            .par_iter()
            .zip(probs)
            .map(|(c, &p)| {
                let y = resp.channels.get(&c.channel).ok_or_else(|| Error::Invalid(format!("the response has no channel `{}`", c.channel)))?;
                let target = corridor_curve(c, p);
                let (mut tt, mut ty, mut cy) = (Vec::new(), Vec::new(), Vec::new());
                for i in r.clone() {
                    if let Some(v) = target[i] {
                        tt.push(self.time_s[i]);
                        ty.push(v);
                        cy.push(y[i]);
                    }
                }
                let rating = rate((&tt, &ty), (&tt, &cy))?;
                let lo = corridor_curve(c, 0.16);
                let hi = corridor_curve(c, 0.84);
                let (a, b) = inside_band_counts(&y[r.clone()], &lo[r.clone()], &hi[r.clone()]);
                Ok((c.channel.clone(), Rating::from(&rating), a, b))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut ratings = BTreeMap::new();
        let mut per = BTreeMap::new();
        let (mut inside, mut count) = (0, 0);
        for (channel, rating, a, b) in per_channel {
            ratings.insert(channel.clone(), rating);
            inside += a;
            count += b;
            per.insert(channel, if b > 0 { a as f64 / b as f64 } else { f64::NAN });
        }
        let frac = if count > 0 { inside as f64 / count as f64 } else { f64::NAN };
        Ok((ratings, frac, per))
    }
}

/// A default set before it is simulated and rated.
struct SetSpec {
    kind: OccupantType,
    method: &'static str,
    model: ModelFile,
    p: f64,
    trials: Vec<String>,
    parameters: Vec<ParameterSummary>,
}

/// How `occufit defaults` runs.
#[derive(Debug, Clone)]
pub struct DefaultsOptions {
    /// Folder of the individual fits (fitted first when it holds none).
    pub fits_dir: PathBuf,
    /// Window after onset, s; `None`: the fits' window, else the maneuver's default.
    pub window_s: Option<f64>,
    /// How the types' representatives are chosen.
    pub bounds: RepresentativeBounds,
    /// Settings of the corridor fits (the seed, bounds and optimiser of `occufit fit`; with a
    /// structure, its free parameters).
    pub settings: FitSettings,
    /// The model structure of the sets (a template with extension blocks, e.g. the structure
    /// `occufit compare` chose); `None`: the structure of the individual fits, the mechanisms'
    /// numbers they fitted (their parameters named as a comparison's templates free them) freed
    /// with those templates' bounds and the fits' gain bounds. The corridor fits free what
    /// `settings.free` names (or those numbers); the fit summaries take the median of every
    /// fitted parameter, free ones included; a medoid keeps its volunteer's.
    pub structure: Option<ModelFile>,
}

/// The model numbers that the fits of `plane` freed, in the fits' order, each with the search
/// bounds the first fit recorded (`free_bounds`; for files without them, the parameters named
/// as [`crate::compare::mechanisms::free_bounds`] knows them, with its bounds), widened to hold
/// every fit's value.
fn fitted_block_numbers(fits: &[TrialFit], plane: Plane) -> Vec<FreeParam> {
    let Some(first) = fits.first() else { return Vec::new() };
    let rec = &first.record;
    let bounds = |name: &str| match rec.free_bounds.is_empty() {
        true => crate::compare::mechanisms::free_bounds(name, plane),
        false => rec.free_bounds.iter().find(|f| f.path == name).map(|f| f.bounds),
    };
    rec.parameters
        .iter()
        .filter_map(|p| {
            let [mut lo, mut hi] = bounds(&p.name)?;
            for f in fits {
                if let Some(v) = f.record.parameters.iter().find(|q| q.name == p.name).map(|q| q.value) {
                    (lo, hi) = (lo.min(v), hi.max(v));
                }
            }
            Some(FreeParam { path: p.name.clone(), bounds: [lo, hi] })
        })
        .collect()
}

fn model_json(m: &ModelFile) -> Result<serde_json::Value> {
    serde_json::to_value(m).map_err(|e| Error::Invalid(e.to_string()))
}

/// Make the default sets of `ds`: for each plane and type a corridor fit, a fit summary and the
/// fit medoid.
/// When `fits_dir` holds no fit of the dataset, `occufit fit` is run into it first.
pub fn make_defaults(ds: &Dataset, opts: &DefaultsOptions, obs: &dyn Observer) -> Result<DefaultsFile> {
    let mut fits_by_plane = Vec::new();
    let mut any = false;
    for &plane in ds.maneuver.planes() {
        let f = if opts.fits_dir.is_dir() { load_fits(ds, &opts.fits_dir, plane, obs)? } else { Vec::new() };
        any |= !f.is_empty();
        fits_by_plane.push(f);
    }
    if !any {
        let run = RunOptions::new(opts.fits_dir.clone(), FitSettings { window_s: opts.window_s, ..opts.settings.clone() });
        let all = fit_dataset(ds, &run, obs)?;
        fits_by_plane = ds.maneuver.planes().iter().map(|&p| all.iter().filter(|f| f.record.plane == p).cloned().collect()).collect();
    }
    let window_s = opts.window_s.or_else(|| fits_by_plane.iter().flatten().next().map(|f| f.record.window_s)).unwrap_or(ds.maneuver.default_window_s());
    let mut sets = Vec::new();
    let mut pulses = Vec::new();
    let mut all_types = Vec::new();
    for (&plane, fits) in ds.maneuver.planes().iter().zip(&fits_by_plane) {
        let template = match (&opts.structure, fits.first()) {
            (Some(t), _) => {
                let mut m = t.clone();
                m.fit = None;
                m.controller.onset_s = None;
                m
            }
            (None, Some(f)) => {
                let mut m = f.model.clone();
                m.fit = None;
                m.controller.onset_s = None;
                m
            }
            (None, None) => template_for(None, plane),
        };
        // Without a structure given, the fits' own: their template is not at hand, but their
        // parameters name the mechanisms' numbers it freed (a comparison's planes-apart fit
        // with mechanisms, say), and their records its gain bounds.
        let (settings_p, rich) = match (&opts.structure, fits.first()) {
            (None, Some(f)) => match fitted_block_numbers(fits, plane) {
                free if free.is_empty() => (opts.settings.clone(), false),
                free => (FitSettings { free, bounds: f.record.bounds, ..opts.settings.clone() }, true),
            },
            (s, _) => (opts.settings.clone(), s.is_some()),
        };
        let fw: FitWindows = fits.iter().map(|f| (f.record.trial_id.clone(), (f.record.onset_s, f.record.window_s))).collect();
        let types = dataset_types(ds, plane, window_s, &fw, opts.bounds)?;
        let basis = plane_basis(ds, plane, &template, window_s)?;
        pulses.push(RepresentativePulse { plane, time_s: basis.time_s.clone(), a_h_mps2: basis.pulse.a_h_mps2.clone() });
        // (a) corridor fits, in parallel, each simulated and rated; (b) beside them, the sets
        // made of the individual fits (they do not wait for the fits, so that the cores stay
        // busy while the last corridor fit runs).
        obs.start(&format!("default sets ({})", plane.as_str()), 2 * OccupantType::ALL.len() as u64);
        let corridor_sets = || -> Result<Vec<DefaultSet>> {
            OccupantType::ALL
                .par_iter()
                .map(|&kind| {
                    let p = target_probability(kind, basis.load_direction);
                    let id = format!("corridor-{}", kind.as_str());
                    let trial = basis.synthetic_trial(ds, &id, p);
                    let job = Job {
                        trial: &trial,
                        plane,
                        template: template.clone(),
                        onset_s: 0.0,
                        onset_source: OnsetSource::Given,
                        window_s,
                        file: opts.fits_dir.join(format!("{id}.json")),
                        hash: format!("{:016x}", fnv1a(&[format!("{:?}", trial.angles).as_bytes(), format!("{:?}", trial.accel_x_mps2).as_bytes()])),
                        // With a richer structure the corridor fit starts from the type's own
                        // individual fits (its search has no profile; the base fit keeps its own).
                        warm: if rich {
                            fits.iter().filter(|f| types.type_of(&f.record.trial_id) == Some(kind)).map(|f| f.model.clone()).collect()
                        } else {
                            Vec::new()
                        },
                    };
                    let settings = FitSettings { window_s: Some(window_s), ..settings_p.clone() };
                    let fit = fit_job(&job, &settings, &ds.name)?;
                    let mut model = fit.model.clone();
                    model.controller.onset_s = None;
                    let set = basis.default_set(kind, "corridor-fit", plane, &model, p, Vec::new(), Vec::new())?;
                    obs.item_done(&format!("{} ({}) corridor fit done", kind.as_str(), plane.as_str()));
                    Ok(set)
                })
                .collect()
        };
        // (b) per type the summary of the individual fits of that type and its medoid.
        let member_sets = || -> Result<Vec<DefaultSet>> {
            let mut specs: Vec<SetSpec> = Vec::new();
            for kind in OccupantType::ALL {
                let p = target_probability(kind, basis.load_direction);
                let members: Vec<&TrialFit> = fits.iter().filter(|f| types.type_of(&f.record.trial_id) == Some(kind)).collect();
                if members.is_empty() {
                    obs.item_done(&format!("{} ({}) fit summary: no trials of this type", kind.as_str(), plane.as_str()));
                    continue;
                }
                let names: Vec<String> = template.segments.iter().map(|s| s.name.clone()).collect();
                let layout = ParamLayout::with_free(&names, if rich { &settings_p.free } else { &[] });
                let member_values: Vec<Vec<f64>> = members.iter().map(|f| layout.pack_model(&f.model)).collect();
                let params = summarize_members(&layout, &member_values)?;
                // The sets' structure with the given values of the layout's parameters.
                let model_with = |values: &[f64], what: &str| -> Result<ModelFile> {
                    let mut model = if layout.has_free() {
                        crate::fit::free::with_values(&model_json(&template)?, layout.free(), &layout.free_values(values))
                            .map_err(|e| Error::Invalid(format!("the {} type's {what} free parameters make no valid model: {e}", kind.as_str())))?
                    } else {
                        template.clone()
                    };
                    layout.apply(values, &mut model);
                    Ok(model)
                };
                let values: Vec<f64> = params.iter().map(|p| p.value).collect();
                let mut model = model_with(&values, "median")?;
                let ids: Vec<String> = members.iter().map(|f| f.record.trial_id.clone()).collect();
                model.fit = Some(summary_block(&ds.name, kind, &ids, &params));
                specs.push(SetSpec { kind, method: "fit-summary", model, p, trials: ids.clone(), parameters: params });
                // The type's most representative volunteer ([`MEDOID_RULE`]), the members in parallel.
                let distances = member_values
                    .par_iter()
                    .map(|v| {
                        let m = model_with(v, "member fit's")?;
                        // A member whose model gives no finite motion under the representative pulse
                        // (a contact chattering) is not a candidate: NaN, skipped below.
                        match basis.respond(&m) {
                            Ok(r) => basis.distance_to_target(&r, p),
                            Err(_) => Ok(f64::NAN),
                        }
                    })
                    .collect::<Result<Vec<f64>>>()?;
                if let Some((i, d)) = medoid(&distances) {
                    let mut model = model_with(&member_values[i], "member fit's")?;
                    model.fit = Some(medoid_block(&ds.name, kind, &ids, i, d, &distances));
                    specs.push(SetSpec { kind, method: "fit-medoid", model, p, trials: vec![ids[i].clone()], parameters: Vec::new() });
                }
            }
            // Every set simulated once under the representative pulse and rated, in parallel
            // (results in the order above).
            rated_sets(specs, plane.as_str(), obs, |s| {
                let set = basis.default_set(s.kind, s.method, plane, &s.model, s.p, s.trials, s.parameters);
                if s.method == "fit-summary" {
                    obs.item_done(&format!("{} ({}) fit summary and medoid done", s.kind.as_str(), plane.as_str()));
                }
                (s.kind, s.method, set)
            })
        };
        sets.extend(by_type(rayon::join(corridor_sets, member_sets), obs)?);
        all_types.push(PlaneTypes { plane, load_direction: basis.load_direction, types });
    }
    Ok(DefaultsFile {
        dataset: ds.name.clone(),
        maneuver: ds.maneuver.as_str().into(),
        window_s,
        pulse_description: PULSE_DESCRIPTION.into(),
        pulses,
        types: all_types,
        fits_dir: opts.fits_dir.display().to_string(),
        sets,
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    })
}

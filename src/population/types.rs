//! Occupant types (slack, average, tense) and the onset-aligned channels of a dataset that the
//! population results are computed from.
//!
//! **Peak.** Each trial's peak is the extreme of its relative torso angle in the direction the
//! inertial load pushes at onset, over the fit window `[onset, onset + W]`: with `d = +1` when
//! the load pushes toward positive angles (braking, lane change to the left) and `d = -1`
//! otherwise (the sign opposite to `a_h` after onset, as `occufit check` decides it), the peak is
//! the sample `y` with the largest `d * y` (missing samples left out). Types and representatives
//! are decided on the *excursion* `d * y` (how far the occupant moves with the load).
//!
//! **Tertile rule.** Sort the trials by excursion, largest first, ties by trial id. With
//! `n = 3q + r` trials (`r` in 0, 1, 2), the first `q` are `slack`, the last `q` are `tense` and
//! the `q + r` between them are `average`: the two outer thirds have equal size and the middle
//! third takes the remainder (7 trials: 2 / 3 / 2; 8 trials: 2 / 4 / 2; 22 trials: 7 / 8 / 7).
//! At least 3 trials are needed.
//!
//! **Representatives.** With [`RepresentativeBounds::Extremes`] (the thesis' choice) the trials
//! nearest to the maximum (slack), the median (average) and the minimum (tense) excursion; with
//! [`RepresentativeBounds::Quantile`] the trials nearest to the 84, 50 and 16 % quantiles. The
//! median and quantiles are those of the corridors (linear interpolation at `(n - 1) p`).
//! "Nearest" is the smallest absolute difference; a tie goes to the trial first in the sorted
//! order (the larger excursion, then the smaller id).

use crate::data::{preprocess, summary, Dataset, Trial};
use crate::error::{Diagnostic, Error, Result};
use crate::population::corridor::{pointwise, quantile_sorted, Corridors, Series, Window};
use crate::signal::Plane;
use serde::{Deserialize, Serialize};

/// The three occupant types of the thesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum OccupantType {
    /// The largest excursions in the load direction (the first `floor(n/3)` by excursion).
    Slack,
    /// The middle group (the remaining `n - 2 floor(n/3)` trials).
    Average,
    /// The smallest excursions in the load direction (the last `floor(n/3)` by excursion).
    Tense,
}

impl OccupantType {
    /// Every type, in the order slack, average, tense.
    pub const ALL: [OccupantType; 3] = [OccupantType::Slack, OccupantType::Average, OccupantType::Tense];
    /// The type's name in lower case (`slack`, `average`, `tense`), as serialised.
    pub fn as_str(self) -> &'static str {
        match self {
            OccupantType::Slack => "slack",
            OccupantType::Average => "average",
            OccupantType::Tense => "tense",
        }
    }
    /// The probability of the corridor curve that stands for this type, in the load direction
    /// (slack 84 %, average 50 %, tense 16 %).
    pub fn corridor_probability(self) -> f64 {
        match self {
            OccupantType::Slack => 0.84,
            OccupantType::Average => 0.5,
            OccupantType::Tense => 0.16,
        }
    }
}

impl std::fmt::Display for OccupantType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How the representatives are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RepresentativeBounds {
    /// Nearest to the maximum, the median and the minimum (the thesis).
    #[default]
    Extremes,
    /// Nearest to the 84, 50 and 16 % quantiles.
    Quantile,
}

/// One trial's peak and type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialType {
    /// Trial id.
    pub id: String,
    /// Signed relative torso angle at the peak, deg.
    pub peak_torso_deg: f64,
    /// Time of the peak from onset, s.
    pub peak_time_s: f64,
    /// The trial's type (serialised as `type`).
    #[serde(rename = "type")]
    pub kind: OccupantType,
}

/// Representative trial ids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Representatives {
    /// Id of the slack representative.
    pub slack: String,
    /// Id of the average representative.
    pub average: String,
    /// Id of the tense representative.
    pub tense: String,
}

impl Representatives {
    /// The representative's id of type `t`.
    pub fn get(&self, t: OccupantType) -> &str {
        match t {
            OccupantType::Slack => &self.slack,
            OccupantType::Average => &self.average,
            OccupantType::Tense => &self.tense,
        }
    }
}

/// The classification of a dataset (in one plane).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Types {
    /// In dataset order.
    pub trials: Vec<TrialType>,
    /// The representatives of the three types.
    pub representatives: Representatives,
}

impl Types {
    /// The type of trial `id`, or `None` when it is not in the classification.
    pub fn type_of(&self, id: &str) -> Option<OccupantType> {
        self.trials.iter().find(|t| t.id == id).map(|t| t.kind)
    }
    /// The ids of the trials of type `kind`, in dataset order.
    pub fn ids_of(&self, kind: OccupantType) -> Vec<&str> {
        self.trials.iter().filter(|t| t.kind == kind).map(|t| t.id.as_str()).collect()
    }
}

/// One trial's peak before classification.
#[derive(Debug, Clone, PartialEq)]
pub struct Peak {
    /// Trial id.
    pub id: String,
    /// Signed angle at the peak, deg.
    pub value_deg: f64,
    /// Time from onset, s.
    pub time_s: f64,
    /// +1 or -1: the load direction (`value_deg * direction` is the excursion).
    pub direction: f64,
}

impl Peak {
    /// How far the occupant moves with the load: `value_deg * direction`, deg (positive in the load
    /// direction).
    pub fn excursion(&self) -> f64 {
        self.value_deg * self.direction
    }
}

/// Sizes of the (slack, average, tense) groups of `n` trials (see the module documentation).
pub fn tertile_sizes(n: usize) -> (usize, usize, usize) {
    let q = n / 3;
    (q, n - 2 * q, q)
}

/// Classify trials by their peaks (module documentation: tertile rule and representatives).
pub fn classify(peaks: &[Peak], bounds: RepresentativeBounds) -> Result<Types> {
    if peaks.len() < 3 {
        return Err(Error::Invalid(format!("{} trial(s) with a torso peak; occupant types need at least 3", peaks.len())));
    }
    if let Some(p) = peaks.iter().find(|p| !(p.value_deg.is_finite() && p.time_s.is_finite())) {
        return Err(Error::Invalid(format!("trial {}: the torso peak {} deg is not a finite number", p.id, p.value_deg)));
    }
    let n = peaks.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| peaks[b].excursion().total_cmp(&peaks[a].excursion()).then_with(|| peaks[a].id.cmp(&peaks[b].id)));
    let (ns, _, nt) = tertile_sizes(n);
    let mut kind = vec![OccupantType::Average; n];
    for (rank, &i) in order.iter().enumerate() {
        kind[i] = if rank < ns {
            OccupantType::Slack
        } else if rank >= n - nt {
            OccupantType::Tense
        } else {
            OccupantType::Average
        };
    }
    let mut asc: Vec<f64> = peaks.iter().map(|p| p.excursion()).collect();
    asc.sort_by(|a, b| a.total_cmp(b));
    let targets = match bounds {
        RepresentativeBounds::Extremes => [asc[n - 1], quantile_sorted(&asc, 0.5), asc[0]],
        RepresentativeBounds::Quantile => [quantile_sorted(&asc, 0.84), quantile_sorted(&asc, 0.5), quantile_sorted(&asc, 0.16)],
    };
    let nearest = |target: f64| -> String {
        let mut best = order[0];
        for &i in &order {
            if (peaks[i].excursion() - target).abs() < (peaks[best].excursion() - target).abs() {
                best = i;
            }
        }
        peaks[best].id.clone()
    };
    let representatives = Representatives { slack: nearest(targets[0]), average: nearest(targets[1]), tense: nearest(targets[2]) };
    let trials = peaks.iter().zip(kind).map(|(p, k)| TrialType { id: p.id.clone(), peak_torso_deg: p.value_deg, peak_time_s: p.time_s, kind: k }).collect();
    Ok(Types { trials, representatives })
}

/// The load direction of `trial` in `plane` (+1 or -1), as `occufit check` decides it.
pub fn load_direction(trial: &Trial, plane: Plane) -> f64 {
    summary::summarize(trial, &[plane]).planes.first().map(|p| p.load_direction).unwrap_or(1.0)
}

/// The load direction of a dataset in `plane`: the sign of the sum of its trials' directions
/// (+1 on a tie).
pub fn dataset_load_direction(ds: &Dataset, plane: Plane) -> f64 {
    let s: f64 = ds.trials.iter().map(|t| load_direction(t, plane)).sum();
    if s < 0.0 {
        -1.0
    } else {
        1.0
    }
}

/// The onset of `trial` in `plane`, or a located error.
pub fn onset(trial: &Trial, plane: Plane) -> Result<f64> {
    trial.onset_s(plane).map(|o| o.0).ok_or_else(|| {
        Error::input(Diagnostic::new(
            &trial.file,
            format!("no maneuver onset: |a_h| never stays at or above 0.05 g for 20 ms in the {} plane; give onset_s in dataset.json", plane.as_str()),
        ))
    })
}

/// The torso peak of `trial` over `[onset_s, onset_s + window_s]` in the load direction.
pub fn torso_peak(trial: &Trial, plane: Plane, onset_s: f64, window_s: f64) -> Result<Peak> {
    let ch = trial.angle("torso", plane).ok_or_else(|| {
        Error::input(Diagnostic::new(&trial.file, format!("no column `{}`; occupant types need the torso angle", plane.angle_column("torso"))))
    })?;
    let d = load_direction(trial, plane);
    let r = preprocess::window_range(&trial.time_s, onset_s, window_s);
    let best = r.filter_map(|i| ch.values_deg[i].map(|v| (i, v))).fold(None::<(usize, f64)>, |b, (i, v)| match b {
        Some((_, bv)) if d * bv >= d * v => b,
        _ => Some((i, v)),
    });
    let (i, v) = best.ok_or_else(|| {
        Error::input(Diagnostic::new(&trial.file, format!("no valid `{}` sample between onset {onset_s:.3} s and onset + {window_s} s", ch.name)))
    })?;
    Ok(Peak { id: trial.id.clone(), value_deg: v, time_s: trial.time_s[i] - onset_s, direction: d })
}

/// Fit onset and window per trial id (from fit files), when known.
pub type FitWindows = std::collections::HashMap<String, (f64, f64)>;

/// The torso peaks of every trial of `ds` in `plane`: onset and window from `fit_windows` where a
/// trial has a fit, else the trial's onset and `window_s`.
pub fn dataset_peaks(ds: &Dataset, plane: Plane, window_s: f64, fit_windows: &FitWindows) -> Result<Vec<Peak>> {
    let mut out = Vec::new();
    let mut errs = Vec::new();
    for t in &ds.trials {
        let (t0, w) = match fit_windows.get(&t.id) {
            Some(&(o, w)) => (o, w),
            None => match onset(t, plane) {
                Ok(o) => (o, window_s),
                Err(Error::Input(d)) => {
                    errs.extend(d);
                    continue;
                }
                Err(e) => return Err(e),
            },
        };
        match torso_peak(t, plane, t0, w) {
            Ok(p) => out.push(p),
            Err(Error::Input(d)) => errs.extend(d),
            Err(e) => return Err(e),
        }
    }
    if !errs.is_empty() {
        return Err(Error::Input(errs));
    }
    Ok(out)
}

/// Types of a dataset in `plane`.
pub fn dataset_types(ds: &Dataset, plane: Plane, window_s: f64, fit_windows: &FitWindows, bounds: RepresentativeBounds) -> Result<Types> {
    classify(&dataset_peaks(ds, plane, window_s, fit_windows)?, bounds)
}

/// The sampling interval of a dataset: the median of its trials' median sample intervals.
pub fn sampling_interval_s(ds: &Dataset) -> Result<f64> {
    let mut dts: Vec<f64> = ds.trials.iter().filter_map(|t| preprocess::time_base(&t.time_s).map(|b| b.median_dt_s)).collect();
    if dts.is_empty() {
        return Err(Error::Invalid(format!("dataset `{}`: no trial has two samples", ds.name)));
    }
    dts.sort_by(|a, b| a.total_cmp(b));
    Ok(dts[dts.len() / 2])
}

/// The onset a trial's population series are aligned at: in a combined dataset the onset of
/// `combined.md` (the given `onset_s`, else `model.md`'s rule on `max(|a_x|, |a_y|)`, as the 2.5D
/// fit takes it) for every channel, else the plane's onset ([`onset`]).
pub fn trial_onset(ds: &Dataset, trial: &Trial, plane: Plane) -> Result<f64> {
    if ds.maneuver == crate::data::Maneuver::Combined {
        combined_onset(trial).map(|o| o.0)
    } else {
        onset(trial, plane)
    }
}

/// The onset of a combined trial (`combined.md`): the given `onset_s`, else detected on
/// `max(|a_x|, |a_y|)`; a located error when there is none.
pub fn combined_onset(trial: &Trial) -> Result<(f64, crate::data::OnsetSource)> {
    if let Some(t) = trial.onset_given_s {
        return Ok((t, crate::data::OnsetSource::Given));
    }
    let loads = crate::fit::combined::loads_of(trial)?;
    loads.detect_onset().map(|t| (t, crate::data::OnsetSource::Detected)).ok_or_else(|| {
        Error::input(Diagnostic::new(
            &trial.file,
            "no maneuver onset: max(|a_x|, |a_y|) never stays at or above 0.05 g for 20 ms; give onset_s in dataset.json",
        ))
    })
}

/// Per trial that `values` gives a series for, that series on onset-relative time
/// ([`trial_onset`] in `plane`).
pub fn aligned(ds: &Dataset, plane: Plane, values: &dyn Fn(&Trial) -> Option<Vec<Option<f64>>>) -> Result<Vec<(String, Series)>> {
    let mut v = Vec::new();
    for t in &ds.trials {
        let Some(vals) = values(t) else { continue };
        let t0 = trial_onset(ds, t, plane)?;
        v.push((t.id.clone(), Series { time_s: t.time_s.iter().map(|x| x - t0).collect(), values: vals }));
    }
    Ok(v)
}

/// One channel of every trial on onset-relative time ([`trial_onset`]).
pub fn aligned_channel(ds: &Dataset, plane: Plane, channel: &str) -> Result<Vec<(String, Series)>> {
    aligned(ds, plane, &|t| t.angles.iter().find(|c| c.name == channel && c.plane == plane).map(|c| c.values_deg.clone()))
}

/// The in-plane acceleration `a_h` (m/s^2) of every trial on onset-relative time
/// ([`trial_onset`]).
pub fn aligned_accel(ds: &Dataset, plane: Plane) -> Result<Vec<(String, Series)>> {
    aligned(ds, plane, &|t| t.accel_h_mps2(plane).map(|a| a.into_iter().map(Some).collect()))
}

/// Every angle channel of the dataset's planes, in order of first appearance: (name, plane).
pub fn angle_channels(ds: &Dataset) -> Vec<(String, Plane)> {
    let mut v: Vec<(String, Plane)> = Vec::new();
    for &plane in ds.maneuver.planes() {
        for t in &ds.trials {
            for c in t.angles.iter().filter(|c| c.plane == plane) {
                if !v.iter().any(|(n, _)| n == &c.name) {
                    v.push((c.name.clone(), plane));
                }
            }
        }
    }
    v
}

/// Pointwise corridors of every angle channel of `ds` from `from_s` to `to_s` (seconds from
/// onset) at the data's sampling interval.
pub fn dataset_corridors(ds: &Dataset, from_s: f64, to_s: f64) -> Result<Corridors> {
    let dt = sampling_interval_s(ds)?;
    let chans = angle_channels(ds);
    let mut series = Vec::new();
    for (name, plane) in &chans {
        series.push(aligned_channel(ds, *plane, name)?.into_iter().map(|(_, s)| s).collect::<Vec<_>>());
    }
    let refs: Vec<(&str, &[Series])> = chans.iter().zip(&series).map(|((n, _), s)| (n.as_str(), s.as_slice())).collect();
    pointwise(&refs, &Window { dt_s: dt, t_from_s: from_s, t_to_s: to_s })
}

/// ARCGen arc-length corridors (defaults of `ArcgenOptions`: normalised axes, 250 points, 2
/// warp control points, penalty 0.01, one standard deviation) of every angle channel over
/// `[from_s, to_s]` s from onset: `{"<channel>": {"average", "inner", "outer"}}` as `[t, y]` pairs.
pub fn dataset_arc_corridors(ds: &Dataset, from_s: f64, to_s: f64) -> Result<serde_json::Value> {
    dataset_arc_corridors_observed(ds, from_s, to_s, &crate::observe::Silent)
}

/// [`dataset_arc_corridors`] telling `obs` when each channel is done.
pub fn dataset_arc_corridors_observed(ds: &Dataset, from_s: f64, to_s: f64, obs: &dyn crate::observe::Observer) -> Result<serde_json::Value> {
    let corridors = arc_channels(&channel_series(ds)?, from_s, to_s, obs).into_iter().collect::<Result<Vec<ArcChannel>>>()?;
    Ok(serde_json::Value::Object(
        corridors.into_iter().map(|c| (c.channel, serde_json::json!({"average": c.average, "inner": c.inner, "outer": c.outer}))).collect(),
    ))
}

/// Every angle channel's trial series aligned at onset, with the channel's name.
pub fn channel_series(ds: &Dataset) -> Result<Vec<(Vec<Series>, String)>> {
    angle_channels(ds).into_iter().map(|(name, plane)| Ok((aligned_channel(ds, plane, &name)?.into_iter().map(|(_, s)| s).collect(), name))).collect()
}

/// [`arc_channels`]' results split into the corridors drawn and, for the others, why not.
pub fn drawn_arc_channels(results: Vec<Result<ArcChannel>>) -> (Vec<ArcChannel>, Vec<String>) {
    let mut drawn = Vec::new();
    let mut missing = Vec::new();
    for r in results {
        match r {
            Ok(c) => drawn.push(c),
            Err(e) => missing.push(e.to_string()),
        }
    }
    (drawn, missing)
}

/// One channel's ARCGen corridor, as the report draws it: `[time_s, value]` pairs.
#[derive(Debug, Clone, Serialize)]
pub struct ArcChannel {
    /// The channel, `torso_pitch_deg`.
    pub channel: String,
    /// The characteristic average.
    pub average: Vec<[f64; 2]>,
    /// The corridor boundary on the right of the average's direction of travel (below it).
    pub inner: Vec<[f64; 2]>,
    /// The boundary on the left (above it).
    pub outer: Vec<[f64; 2]>,
}

/// ARCGen corridors (the defaults of `ArcgenOptions`) of `channels` (each channel's trial
/// series and its name) over `[from_s, to_s]` s from onset, in channel order; computed in
/// parallel. A channel ARCGen cannot draw (fewer than two trials, no variation) gets its error.
pub fn arc_channels(channels: &[(Vec<Series>, String)], from_s: f64, to_s: f64, obs: &dyn crate::observe::Observer) -> Vec<Result<ArcChannel>> {
    use crate::population::arcgen::{arcgen_series, ArcgenOptions};
    use rayon::prelude::*;
    obs.start("arc-length corridors", channels.len() as u64);
    // The channels are independent: computed in parallel, returned in channel order.
    let out = channels
        .par_iter()
        .map(|(series, name)| -> Result<ArcChannel> {
            let clipped: Vec<Series> = series
                .iter()
                .map(|s| {
                    let keep: Vec<usize> = (0..s.time_s.len()).filter(|&i| s.time_s[i] >= from_s - 1e-9 && s.time_s[i] <= to_s + 1e-9).collect();
                    Series { time_s: keep.iter().map(|&i| s.time_s[i]).collect(), values: keep.iter().map(|&i| s.values[i]).collect() }
                })
                .collect();
            let c = arcgen_series(&clipped, &ArcgenOptions::default()).map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
            obs.item_done(&format!("{name} arc-length corridor done"));
            Ok(ArcChannel { channel: name.clone(), average: c.average, inner: c.inner, outer: c.outer })
        })
        .collect();
    obs.finish();
    out
}

/// A plain-text table of the types.
pub fn table_text(types: &Types, plane: Plane) -> String {
    let mut s = format!("{:<12} {:>16} {:>12}  {}\n", "trial", "peak torso deg", "at s", "type");
    s.push_str(&format!("{}\n", "-".repeat(50)));
    for t in &types.trials {
        let rep = OccupantType::ALL.iter().find(|k| types.representatives.get(**k) == t.id).map(|k| format!("  (representative {k})")).unwrap_or_default();
        s.push_str(&format!("{:<12} {:>16.2} {:>12.3}  {}{}\n", t.id, t.peak_torso_deg, t.peak_time_s, t.kind, rep));
    }
    s.push_str(&counts_line(&format!("{} plane", plane.as_str()), &types.trials.iter().map(|t| t.kind).collect::<Vec<_>>(), &types.representatives));
    s
}

/// The last line of a types table: `<label>: n slack, n average, n tense; representatives: ...`.
pub fn counts_line(label: &str, kinds: &[OccupantType], reps: &Representatives) -> String {
    let count = |k| kinds.iter().filter(|x| **x == k).count();
    format!(
        "\n{label}: {} slack, {} average, {} tense; representatives: slack {}, average {}, tense {}\n",
        count(OccupantType::Slack),
        count(OccupantType::Average),
        count(OccupantType::Tense),
        reps.slack,
        reps.average,
        reps.tense
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes() {
        assert_eq!(tertile_sizes(3), (1, 1, 1));
        assert_eq!(tertile_sizes(7), (2, 3, 2));
        assert_eq!(tertile_sizes(8), (2, 4, 2));
        assert_eq!(tertile_sizes(22), (7, 8, 7));
    }
}

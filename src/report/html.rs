//! The corridor comparison report: one self-contained HTML file (inline SVG, inline CSS, no
//! script, no font or image from anywhere) and a `report.json` with the same numbers.
//!
//! Contents: per channel the pointwise corridor (full range and 16-84 % bands, median line) with
//! the default sets' responses to the representative pulse; the default sets with their ISO/TS
//! 18571 ratings and inside-band fractions; the occupant types; every fitted parameter with its
//! 95 % interval and identifiability mark; the ISO/TS 18571 rating of every fit (fitted against
//! measured, per channel, over the fit window, missing samples left out); per trial the measured
//! and fitted traces; how the dataset was read (trials, onsets, gaps, warnings). Times are in
//! seconds from onset, angles in degrees.

use super::markup::esc;
use super::plot::{render, Band, Line, Plot, Rgb};
use crate::data::{check_dataset, preprocess, Dataset, TrialSummary};
use crate::error::{Error, Result};
use crate::fit::identify::ParameterReport;
use crate::fit::{fit_dataset, ChannelFit, FitSettings, RunOptions, TrialFit};
use crate::observe::Observer;
use crate::population::corridor::Corridors;
use crate::population::defaults::{corridor_curve, load_fits, make_defaults, DefaultsFile, DefaultsOptions, Rating, Response};
use crate::population::types::{arc_channels, channel_series, dataset_corridors, drawn_arc_channels, ArcChannel, OccupantType, RepresentativeBounds};
use crate::rating::rate;
use crate::signal::Plane;
use crate::signal::Pulse;
use crate::sim::{simulate, SimOptions};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Seconds before onset shown in the plots.
pub const PLOT_PRE_ONSET_S: f64 = 0.2;

/// How a report is made.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Folder of the fits; the dataset is fitted into it first when it holds none.
    pub fits_dir: PathBuf,
    /// A defaults file; `None`: `<fits_dir>/defaults.json` when it exists, else computed.
    pub defaults: Option<PathBuf>,
    /// How the representatives are chosen when the default sets are computed for the report.
    pub bounds: RepresentativeBounds,
    /// A comparison of model structures (`occufit compare`'s folder): the report shows it, and
    /// default sets computed for the report use the chosen structure.
    pub compare: Option<PathBuf>,
}

/// One fitted trial as the report shows it (`P`: the fit's plane, or `CombinedTag` for a 2.5D
/// fit; `R`: its reaction time, s, or both planes' `[sagittal, lateral]`).
#[derive(Debug, Clone, Serialize)]
pub struct TrialReport<P = Plane, R = f64> {
    /// Trial id.
    pub id: String,
    /// Plane of the fit.
    pub plane: P,
    /// The fit file the numbers come from.
    pub fit_file: String,
    /// The trial's occupant type in this plane, when the classification has it (serialised as
    /// `type`).
    #[serde(rename = "type")]
    pub kind: Option<OccupantType>,
    /// Cost at the optimum (see [`crate::fit::COST_DEFINITION`]).
    pub cost: f64,
    /// Onset used, s on the trial's time base.
    pub onset_s: f64,
    /// Where the onset came from: `given` or `detected`.
    pub onset_source: String,
    /// Fit window after onset, s.
    pub window_s: f64,
    /// Fitted reaction time `Tr`, s.
    pub reaction_time_s: R,
    /// Every fitted parameter with its 95 % interval and identifiability.
    pub parameters: Vec<ParameterReport>,
    /// Goodness of fit per angle channel (RMSE, peak and time-to-peak errors).
    pub channels: Vec<ChannelFit>,
    /// Fitted (comparison) against measured (reference) per channel over the fit window.
    pub iso18571: BTreeMap<String, Rating>,
    /// The traces of every rated channel.
    #[serde(skip)]
    pub traces: Vec<TraceChannel>,
}

/// One channel's measured and fitted traces on time from onset.
#[derive(Debug, Clone)]
pub struct TraceChannel {
    /// Channel name.
    pub channel: String,
    /// Time from onset, s.
    pub time_s: Vec<f64>,
    /// Measured angle, deg (`None`: missing sample).
    pub measured: Vec<Option<f64>>,
    /// Fitted angle, deg.
    pub fitted: Vec<f64>,
}

/// A default set as the report shows it (the full sets are in the defaults file).
#[derive(Debug, Clone, Serialize)]
pub struct SetReport<P = Plane> {
    /// The occupant type the set stands for (serialised as `type`).
    #[serde(rename = "type")]
    pub kind: OccupantType,
    /// `corridor-fit`, `fit-summary` or `fit-medoid`.
    pub method: String,
    /// Plane of the set.
    pub plane: P,
    /// The target curve, e.g. `torso_pitch_deg_p84`.
    pub target: String,
    /// The set's `controller` block (gains, reaction time, feedforward) as in the model file.
    pub controller: serde_json::Value,
    /// ISO/TS 18571 rating of the response against the target curve, per channel, over the window.
    pub iso18571: BTreeMap<String, Rating>,
    /// Share of the window's corridor samples (all channels) where the response is inside the 16-84 %
    /// band.
    pub inside_band_fraction: f64,
    /// The same share per channel.
    pub inside_band_fraction_per_channel: BTreeMap<String, f64>,
    /// The response to the representative pulse.
    #[serde(skip)]
    pub response: Response,
}

impl<P: Clone> SetReport<P> {
    /// A set of a defaults file as the report shows it.
    pub fn of(s: &crate::population::defaults::DefaultSet<P>) -> Self {
        SetReport {
            kind: s.kind,
            method: s.method.clone(),
            plane: s.plane.clone(),
            target: s.target.clone(),
            controller: s.model["controller"].clone(),
            iso18571: s.iso18571.clone(),
            inside_band_fraction: s.inside_band_fraction,
            inside_band_fraction_per_channel: s.inside_band_fraction_per_channel.clone(),
            response: s.response.clone(),
        }
    }
}

/// Everything in `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ReportData {
    /// The dataset's description.
    pub dataset: DatasetInfo,
    /// How the dataset was read: per trial summaries and warnings.
    pub reading: Reading,
    /// The classification per plane (from the defaults file).
    pub types: Vec<crate::population::defaults::PlaneTypes>,
    /// Pointwise corridors of every angle channel, from [`PLOT_PRE_ONSET_S`] before onset to the
    /// window end.
    pub corridors: Corridors,
    /// ARCGen arc-length corridors of the channels over the same range (the defaults of
    /// `occufit corridor --method arc-length`).
    pub arc_corridors: Vec<ArcChannel>,
    /// The channels without an ARCGen corridor, and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub arc_missing: Vec<String>,
    /// Where the default sets came from: the defaults file's path, or a note that they were computed
    /// for the report.
    pub defaults_source: String,
    /// The default sets, without their responses.
    pub default_sets: Vec<SetReport>,
    /// One entry per fitted trial and plane.
    pub trials: Vec<TrialReport>,
    /// The comparison of model structures, when the report was pointed at one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub structures: Option<crate::compare::CompareFile>,
    /// Version of occufit that made the report.
    pub occufit_version: String,
}

/// The dataset as `report.json` describes it.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetInfo {
    /// `name` from `dataset.json`.
    pub name: String,
    /// The dataset folder.
    pub dir: String,
    /// The dataset's maneuver (`braking`, `lane_change`, ...).
    pub maneuver: String,
    /// Test speed in km/h, if given.
    pub speed_kmh: Option<f64>,
    /// Restraint, if given.
    pub restraint: Option<String>,
    /// Seat, if given.
    pub seat: Option<String>,
    /// Number of trials.
    pub trials: usize,
    /// Window after onset of the fits (else of the default sets), s.
    pub window_s: f64,
    /// Folder of the fits.
    pub fits_dir: String,
}

/// How the dataset was read, as `occufit check` reports it.
#[derive(Debug, Clone, Serialize)]
pub struct Reading {
    /// Summary of every trial that was read.
    pub trials: Vec<TrialSummary>,
    /// Every warning, formatted as `file:line:column: message`.
    pub warnings: Vec<String>,
}

fn load_or_fit(ds: &Dataset, opts: &ReportOptions, obs: &dyn Observer) -> Result<Vec<TrialFit>> {
    let mut fits = Vec::new();
    if opts.fits_dir.is_dir() {
        for &plane in ds.maneuver.planes() {
            fits.extend(load_fits(ds, &opts.fits_dir, plane, obs)?);
        }
    }
    if fits.is_empty() {
        let run = RunOptions::new(opts.fits_dir.clone(), FitSettings::default());
        fits = fit_dataset(ds, &run, obs)?;
    }
    Ok(fits)
}

/// One fit as the report shows it: its numbers and the ISO/TS 18571 rating of the fitted traces
/// against the measured ones per channel (the Python module's `Fit.ratings` too).
///
/// Errors: a fit of a trial that is not in `ds`, or one whose simulation fails.
pub fn trial_report(ds: &Dataset, f: &TrialFit, kind: Option<OccupantType>) -> Result<TrialReport> {
    fit_report(ds, &f.record, &f.file, kind, f.model.controller.reaction_time_s, |trial, times| {
        let plane = f.record.plane;
        let a = trial.accel_h_mps2(plane).ok_or_else(|| Error::Invalid(format!("trial {}: no acceleration for the {} plane", trial.id, plane.as_str())))?;
        let pulse = Pulse::new(trial.time_s.clone(), a)?;
        let mut model = f.model.clone();
        model.controller.onset_s = Some(f.record.onset_s);
        simulate(&model, &pulse, times, &SimOptions::default())
    })
}

/// A fit (record `r` from `file`) as the report shows it: `simulate` gives the fitted traces at
/// the trial's sample times from [`PLOT_PRE_ONSET_S`] before onset to the window end; each
/// channel is rated (fitted against measured over the fit window, missing samples left out).
///
/// Errors: a fit of a trial that is not in `ds`, or those of `simulate`.
pub fn fit_report<P: Clone, R>(
    ds: &Dataset,
    r: &crate::fit::FitRecord<P>,
    file: &Path,
    kind: Option<OccupantType>,
    reaction_time_s: R,
    simulate: impl FnOnce(&crate::data::Trial, &[f64]) -> Result<crate::sim::Trace>,
) -> Result<TrialReport<P, R>> {
    let trial = ds
        .trials
        .iter()
        .find(|t| t.id == r.trial_id)
        .ok_or_else(|| Error::Invalid(format!("{}: the fit names trial {}, which is not in the dataset", file.display(), r.trial_id)))?;
    let from = trial.time_s.partition_point(|&t| t < r.onset_s - PLOT_PRE_ONSET_S - 1e-9);
    let to = trial.time_s.partition_point(|&t| t <= r.onset_s + r.window_s + 1e-9);
    let times: Vec<f64> = trial.time_s[from..to].to_vec();
    let sim = simulate(trial, &times)?;
    let win = preprocess::window_range(&times, r.onset_s, r.window_s);
    let onset_s = r.onset_s;
    // The channels' ratings in parallel (each is a 10 kHz DTW); collected in channel order.
    let per_channel: Vec<(Option<(String, Rating)>, TraceChannel)> = sim
        .columns
        .par_iter()
        .enumerate()
        .filter_map(|(k, col)| {
            let ch = trial.angles.iter().find(|c| &c.name == col)?;
            let measured: Vec<Option<f64>> = ch.values_deg[from..to].to_vec();
            let (mut tt, mut ty, mut cy) = (Vec::new(), Vec::new(), Vec::new());
            for i in win.clone() {
                if let Some(v) = measured[i] {
                    tt.push(times[i]);
                    ty.push(v);
                    cy.push(sim.angles_deg[k][i]);
                }
            }
            let rating = rate((&tt, &ty), (&tt, &cy)).ok().map(|rt| (col.clone(), Rating::from(&rt)));
            let time_s = times.iter().map(|t| t - onset_s).collect();
            Some((rating, TraceChannel { channel: col.clone(), time_s, measured, fitted: sim.angles_deg[k].clone() }))
        })
        .collect();
    let mut iso = BTreeMap::new();
    let mut traces = Vec::new();
    for (rating, trace) in per_channel {
        iso.extend(rating);
        traces.push(trace);
    }
    Ok(TrialReport {
        id: r.trial_id.clone(),
        plane: r.plane.clone(),
        fit_file: file.display().to_string(),
        kind,
        cost: r.cost,
        onset_s: r.onset_s,
        onset_source: r.onset_source.clone(),
        window_s: r.window_s,
        reaction_time_s,
        parameters: r.parameters.clone(),
        channels: r.channels.clone(),
        iso18571: iso,
        traces,
    })
}

/// Collect every number of the report of the dataset in `dataset_dir`.
pub fn build(dataset_dir: &Path, opts: &ReportOptions, obs: &dyn Observer) -> Result<ReportData> {
    let check = check_dataset(dataset_dir);
    let ds = match &check.dataset {
        Some(d) => d.clone(),
        None => return Err(Error::Input(check.errors.clone())),
    };
    let fits = load_or_fit(&ds, opts, obs)?;
    let (defaults, source) = match &opts.defaults {
        Some(p) => (DefaultsFile::load(p)?, p.display().to_string()),
        None => {
            let p = opts.fits_dir.join("defaults.json");
            if p.is_file() {
                (DefaultsFile::load(&p)?, p.display().to_string())
            } else {
                let mut settings = FitSettings::default();
                let structure = match &opts.compare {
                    Some(dir) => {
                        let (_, t, tp) = crate::compare::chosen_structure(dir)?;
                        crate::fit::settings_from_template(&t, &tp, &mut settings)?;
                        Some(t)
                    }
                    None => None,
                };
                let d =
                    make_defaults(&ds, &DefaultsOptions { fits_dir: opts.fits_dir.clone(), window_s: None, bounds: opts.bounds, settings, structure }, obs)?;
                (d, "computed for this report (no defaults file given)".to_string())
            }
        }
    };
    let window_s = fits.first().map(|f| f.record.window_s).unwrap_or(defaults.window_s);
    let types_of = |plane: Plane, id: &str| defaults.types.iter().find(|t| t.plane == plane).and_then(|t| t.types.type_of(id));
    obs.start("rating fits", fits.len() as u64);
    let trials = fits
        .par_iter()
        .map(|f| {
            let t = trial_report(&ds, f, types_of(f.record.plane, &f.record.trial_id));
            obs.item_done(&format!("{} ({}) simulated and rated", f.record.trial_id, f.record.plane.as_str()));
            t
        })
        .collect::<Result<Vec<_>>>();
    obs.finish();
    let trials = trials?;
    let corridors = dataset_corridors(&ds, -PLOT_PRE_ONSET_S, window_s)?;
    let (arc_corridors, arc_missing) = drawn_arc_channels(arc_channels(&channel_series(&ds)?, -PLOT_PRE_ONSET_S, window_s, obs));
    let default_sets = defaults.sets.iter().map(SetReport::of).collect();
    Ok(ReportData {
        dataset: DatasetInfo::of(&ds, window_s, &opts.fits_dir),
        reading: Reading::of(&check),
        types: defaults.types.clone(),
        corridors,
        arc_corridors,
        arc_missing,
        defaults_source: source,
        default_sets,
        trials,
        structures: opts.compare.as_deref().map(crate::compare::CompareFile::load).transpose()?,
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    })
}

// ---------------------------------------------------------------------------------------------
// HTML

/// Colour of the ARCGen corridor in the plots (purple).
pub const ARC_COLOR: Rgb = (128, 60, 170);

/// Colour of an occupant type in the plots: slack red, average green, tense blue.
pub fn type_color(k: OccupantType) -> Rgb {
    match k {
        OccupantType::Slack => (214, 39, 40),
        OccupantType::Average => (44, 160, 44),
        OccupantType::Tense => (31, 119, 180),
    }
}

const CHANNEL_COLORS: [Rgb; 4] = [(31, 119, 180), (255, 127, 14), (148, 103, 189), (140, 86, 75)];

/// Two table cells: the overall rating and its grade (`-` without a rating).
pub fn grade_cell(r: Option<&Rating>) -> String {
    match r {
        Some(r) => format!(r#"<td class="num">{:.3}</td><td><span class="g {g}">{g}</span></td>"#, r.overall, g = esc(&r.grade)),
        None => "<td>-</td><td>-</td>".into(),
    }
}

/// The rating cells of `chans` (overall and grade each) and the row's end.
pub fn grade_row_end(iso: &BTreeMap<String, Rating>, chans: &[String]) -> String {
    let mut h: String = chans.iter().map(|c| grade_cell(iso.get(c))).collect();
    h.push_str("</tr>\n");
    h
}

/// `x` with `d` decimals, `-` when not finite.
pub fn f(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        "-".into()
    }
}

/// `torso_pitch_deg` as `torso pitch (deg)`.
pub fn pretty_channel(c: &str) -> String {
    let s = c.trim_end_matches("_deg").replace('_', " ");
    format!("{s} (deg)")
}

fn corridor_plot(data: &ReportData, ci: usize) -> Result<String> {
    let sets: Vec<(OccupantType, &str, &Response)> = data.default_sets.iter().map(|s| (s.kind, s.method.as_str(), &s.response)).collect();
    let arc = data.arc_corridors.iter().find(|a| a.channel == data.corridors.channels[ci].channel);
    corridor_plot_of(&data.corridors, ci, arc, &sets, 1000)
}

/// The report's words on the ARCGen lines of the corridor plots, and on the channels without.
pub fn arc_note(missing: &[String]) -> String {
    let mut s = String::from(
        "<p class=\"note\">Purple: the ARCGen arc-length corridor of the same trials (Hartlen and Cronin 2022; axes normalised by the mean range, 250 points, 2 warp control points, penalty 0.01, one standard deviation): dashed the characteristic average, thin lines the corridor's two boundaries. It averages the trials along their arc length after aligning their shapes, so that a response whose timing varies is not smeared as in the pointwise bands.",
    );
    if !missing.is_empty() {
        let _ = write!(s, " No ARCGen corridor for: {}.", esc(&missing.join("; ")));
    }
    s.push_str("</p>\n");
    s
}

/// The corridor of channel `ci` of `c` (full range, 16-84 % band, median), its ARCGen corridor
/// `arc` where there is one, and the responses of `sets` (type, method, response), `width` px
/// wide.
pub fn corridor_plot_of(c: &Corridors, ci: usize, arc: Option<&ArcChannel>, sets: &[(OccupantType, &str, &Response)], width: u32) -> Result<String> {
    let ch = &c.channels[ci];
    let mut p = Plot {
        title: format!("{} - corridor and default sets", pretty_channel(&ch.channel)),
        x_label: "time from onset (s)".into(),
        y_label: pretty_channel(&ch.channel),
        width,
        height: 440,
        ..Default::default()
    };
    p.bands.push(Band {
        time_s: c.time_s.clone(),
        lower: corridor_curve(ch, 0.0),
        upper: corridor_curve(ch, 1.0),
        color: (150, 150, 150),
        opacity: 0.25,
        label: Some("full range (0-100 %)".into()),
    });
    p.bands.push(Band {
        time_s: c.time_s.clone(),
        lower: corridor_curve(ch, 0.16),
        upper: corridor_curve(ch, 0.84),
        color: (90, 90, 90),
        opacity: 0.35,
        label: Some("16-84 %".into()),
    });
    let med: Vec<(f64, f64)> = c.time_s.iter().zip(corridor_curve(ch, 0.5)).filter_map(|(t, v)| v.map(|v| (*t, v))).collect();
    p.lines.push(Line { points: med, color: (0, 0, 0), width: 2, dashed: false, label: Some("median".into()) });
    if let Some(a) = arc {
        let pts = |v: &[[f64; 2]]| v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
        p.lines.push(Line { points: pts(&a.inner), color: ARC_COLOR, width: 1, dashed: false, label: Some("ARCGen corridor".into()) });
        p.lines.push(Line { points: pts(&a.outer), color: ARC_COLOR, width: 1, dashed: false, label: None });
        p.lines.push(Line { points: pts(&a.average), color: ARC_COLOR, width: 2, dashed: true, label: Some("ARCGen average".into()) });
    }
    for (kind, method, response) in sets {
        let Some(y) = response.channels.get(&ch.channel) else { continue };
        let pts = response.time_s.iter().copied().zip(y.iter().copied()).collect();
        // Corridor fit solid, fit summary dashed, the medoid volunteer thin.
        let (dashed, width) = match *method {
            "fit-summary" => (true, 2),
            "fit-medoid" => (false, 1),
            _ => (false, 2),
        };
        p.lines.push(Line { points: pts, color: type_color(*kind), width, dashed, label: Some(format!("{kind} {method}")) });
    }
    p.x_range = Some((c.time_s[0], *c.time_s.last().unwrap()));
    render(&p)
}

fn trial_plot(t: &TrialReport) -> Result<String> {
    let title = format!("{}{} - cost {:.3}", t.id, t.kind.map(|k| format!(" ({k})")).unwrap_or_default(), t.cost);
    traces_plot(title, &t.traces.iter().collect::<Vec<_>>(), t.window_s, 460)
}

/// Measured (solid, broken at missing samples) and fitted (dashed) traces, one colour per trace.
pub fn traces_plot(title: String, traces: &[&TraceChannel], window_s: f64, width: u32) -> Result<String> {
    let mut p = Plot { title, x_label: "time from onset (s)".into(), y_label: "angle (deg)".into(), width, height: 280, ..Default::default() };
    for (k, tr) in traces.iter().enumerate() {
        let c = CHANNEL_COLORS[k % CHANNEL_COLORS.len()];
        // Measured: break the line at missing samples (one line per run).
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for (x, y) in tr.time_s.iter().zip(&tr.measured) {
            match y {
                Some(y) => runs.last_mut().unwrap().push((*x, *y)),
                None => runs.push(Vec::new()),
            }
        }
        for r in runs.into_iter().filter(|r| !r.is_empty()) {
            p.lines.push(Line { points: r, color: c, width: 2, dashed: false, label: None });
        }
        let dark = (c.0 / 2, c.1 / 2, c.2 / 2);
        p.lines.push(Line { points: tr.time_s.iter().copied().zip(tr.fitted.iter().copied()).collect(), color: dark, width: 2, dashed: true, label: None });
    }
    p.x_range = Some((-PLOT_PRE_ONSET_S, window_s));
    render(&p)
}

/// The report's style sheet.
pub const CSS: &str = r#"
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 24px auto; max-width: 1240px; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 2px solid #ddd; padding-bottom: 4px; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.6em 0; }
th, td { border: 1px solid #ddd; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f4f4f4; } td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.g { padding: 1px 6px; border-radius: 3px; color: #fff; font-size: 0.9em; }
.excellent { background: #1a7f37; } .good { background: #4c9a2a; } .fair { background: #c98a00; } .poor { background: #c0392b; }
.id { color: #1a7f37; font-weight: bold; } .bound { color: #c0392b; font-weight: bold; } .limit { color: #7a5c00; font-weight: bold; } .summary { border: 1px solid #bbb; background: #f7f7f2; padding: 0.4em 1em; margin: 0.8em 0; } .unid { color: #888; }
.slack { color: #d62728; font-weight: bold; } .average { color: #2ca02c; font-weight: bold; } .tense { color: #1f77b4; font-weight: bold; }
.grid { display: flex; flex-wrap: wrap; gap: 8px; } .grid > div { border: 1px solid #eee; }
.note { color: #555; font-size: 0.9em; } nav a { margin-right: 1em; } svg { display: block; }
.warn { color: #8a5a00; }
"#;

/// The box at the top: which body the fits are of and why, and how well they fit (shares of the
/// rated channels at or above 0.8, parameters at a search bound and at a physical limit, the
/// default sets' ratings), so that a reader sees at once whether the fits are good.
pub fn summary(data: &ReportData) -> String {
    let mut h = String::from("<div class=\"summary\">\n");
    match &data.structures {
        Some(c) => {
            let path: Vec<String> = c.steps.iter().filter(|s| s.accepted).map(|s| format!("{} (BIC {:+.0})", esc(&s.best), s.delta_bic)).collect();
            let stop = c.steps.iter().find(|s| !s.accepted).map(|s| {
                format!(
                    "; the selection stopped at step {}: its best, <code>{}</code>, changed the BIC by {:+.1}, lower in {} trials (a mechanism is added only below {:+.0} and in at least a quarter of the trials and three)",
                    s.step,
                    esc(&s.best),
                    s.delta_bic,
                    s.trials_better,
                    -(crate::compare::BIC_SUPPORT + crate::compare::BIC_SUPPORT_PER_TRIAL * data.trials.len() as f64)
                )
            });
            let why = if c.steps.is_empty() {
                format!("the lowest total BIC among the {} given models", c.candidates.len())
            } else {
                format!(
                    "forward selection over the mechanisms on the angle channels: base{}{}",
                    path.iter().map(|p| format!(" &rarr; {p}")).collect::<String>(),
                    stop.unwrap_or_else(|| "; no mechanism left to try".into())
                )
            };
            let _ = writeln!(h, "<p><b>Body: <code>{}</code></b>, chosen by {}.</p>", esc(&c.chosen), why);
        }
        None => {
            let _ = writeln!(h, "<p><b>Body: the fits' own template</b> (no structure comparison; <code>occufit compare</code> lets the data choose, see <code>make run</code>).</p>");
        }
    }
    // Fit quality: per channel, the share of rated trials (measured peak >= 3 deg) rated >= 0.8.
    let mut names: Vec<String> = Vec::new();
    for t in &data.trials {
        for c in &t.channels {
            if !names.contains(&c.name) && t.iso18571.contains_key(&c.name) {
                names.push(c.name.clone());
            }
        }
    }
    let mut parts = Vec::new();
    let mut good = true;
    for n in &names {
        let mut v: Vec<f64> = data
            .trials
            .iter()
            .filter(|t| t.channels.iter().any(|c| &c.name == n && c.peak_measured_deg.abs() >= crate::compare::MIN_RATED_PEAK_DEG))
            .filter_map(|t| t.iso18571.get(n).map(|r| r.overall))
            .collect();
        if v.is_empty() {
            continue;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        let share = v.iter().filter(|&&x| x >= 0.8).count() as f64 / v.len() as f64;
        good &= share >= 0.85;
        parts.push(format!("{} rated &ge; 0.8 in {:.0} % of {} trials (median {:.2})", esc(&pretty_channel(n)), 100.0 * share, v.len(), v[v.len() / 2]));
    }
    let n_par: usize = data.trials.iter().map(|t| t.parameters.len()).sum();
    let count = |f: &dyn Fn(&ParameterReport) -> bool| data.trials.iter().flat_map(|t| &t.parameters).filter(|p| f(p)).count() as f64 / n_par.max(1) as f64;
    let (bound, limit, ident) = (count(&|p| p.at_bound), count(&|p| p.at_limit), count(&|p| p.identified));
    let _ = writeln!(
        h,
        "<p><b>Fits: {}.</b> {}. Parameters: {:.0} % at a search bound, {:.0} % at a physical limit, {:.0} % identified.</p>",
        if good { "good" } else { "poor in some trials" },
        parts.join("; "),
        100.0 * bound,
        100.0 * limit,
        100.0 * ident
    );
    let mut sets = Vec::new();
    for n in &names {
        let v: Vec<f64> = data.default_sets.iter().filter_map(|s| s.iso18571.get(n).map(|r| r.overall)).collect();
        if !v.is_empty() {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            sets.push(format!("{} {:.2} to {:.2}", esc(&pretty_channel(n)), lo, v.iter().copied().fold(f64::NEG_INFINITY, f64::max)));
        }
    }
    if !sets.is_empty() {
        let _ = writeln!(h, "<p><b>Default sets</b> against their target curves: {}.</p>", sets.join("; "));
    }
    h.push_str("</div>\n");
    h
}

/// A types table: `label` and the representatives, then per trial (id, type, cells) a row of
/// the id (marked when a representative), the cells under `header`, and the type.
pub fn types_table<'a>(
    label: &str,
    r: &crate::population::types::Representatives,
    header: &[&str],
    rows: impl Iterator<Item = (&'a str, OccupantType, Vec<String>)>,
) -> String {
    let mut h = format!(
        "<p>{}representatives <span class=\"slack\">slack {}</span>, <span class=\"average\">average {}</span>, <span class=\"tense\">tense {}</span>.</p>\n<table><tr><th>trial</th>{}<th>type</th></tr>\n",
        esc(label),
        esc(&r.slack),
        esc(&r.average),
        esc(&r.tense),
        header.iter().map(|c| format!("<th>{}</th>", esc(c))).collect::<String>()
    );
    for (id, kind, cells) in rows {
        let rep = OccupantType::ALL.iter().any(|k| r.get(*k) == id);
        let _ = writeln!(
            h,
            "<tr><td>{}{}</td>{}<td class=\"{k}\">{k}</td></tr>",
            esc(id),
            if rep { " (representative)" } else { "" },
            cells.iter().map(|c| format!("<td class=\"num\">{c}</td>")).collect::<String>(),
            k = kind.as_str()
        );
    }
    h.push_str("</table>\n");
    h
}

/// The document's start up to the title heading: `occufit report: <name><suffix>`.
pub fn head(name: &str, suffix: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>occufit report - {n}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>occufit report: {n}{}</h1>\n",
        esc(suffix),
        n = esc(name)
    )
}

/// Render the report as one self-contained HTML document.
pub fn to_html(data: &ReportData) -> Result<String> {
    let d = &data.dataset;
    let mut h = head(&d.name, "");
    let _ = writeln!(
        h,
        "<p class=\"note\">Dataset <code>{}</code>: {}{}{}{}, {} trials. Fits from <code>{}</code>, fit window {} s after onset. Default sets: {}. occufit {}. \
         Times are in seconds from each trial's onset, angles are relative angles in degrees (positive: forward flexion in the sagittal plane, lean to the right in the lateral plane).</p>",
        esc(&d.dir),
        esc(&d.maneuver),
        d.speed_kmh.map(|v| format!(" at {v} km/h")).unwrap_or_default(),
        d.restraint.as_ref().map(|r| format!(", restraint {}", esc(r))).unwrap_or_default(),
        d.seat.as_ref().map(|r| format!(", seat {}", esc(r))).unwrap_or_default(),
        d.trials,
        esc(&d.fits_dir),
        d.window_s,
        esc(&data.defaults_source),
        esc(&data.occufit_version)
    );
    h.push_str(&summary(data));
    h.push_str(&format!("<nav><a href=\"#corridors\">Corridors and default sets</a><a href=\"#types\">Occupant types</a><a href=\"#parameters\">Fitted parameters</a><a href=\"#ratings\">ISO/TS 18571 ratings</a><a href=\"#traces\">Traces per trial</a><a href=\"#reading\">How the data were read</a>{}</nav>\n", if data.structures.is_some() { "<a href=\"#structures\">Model structures</a>" } else { "" }));
    if let Some(c) = &data.structures {
        h.push_str(&super::structures::section(c)?);
    }

    // Corridors.
    h.push_str("<h2 id=\"corridors\">Corridors and default sets</h2>\n");
    h.push_str("<p class=\"note\">Pointwise corridors of all trials aligned at onset: light band the full range, dark band the 16-84 % quantiles, black line the median (quantiles only where at least 3 trials have a sample). Coloured lines: the default sets' responses to the representative pulse (solid: fitted to the type's corridor curve; dashed: median of the individual fits of that type; thin: the type's most representative volunteer, the individual fit nearest the type's corridor curve). Slack red, average green, tense blue.</p>\n");
    h.push_str(&arc_note(&data.arc_missing));
    for ci in 0..data.corridors.channels.len() {
        h.push_str(&corridor_plot(data, ci)?);
        h.push('\n');
    }
    h.push_str("<h3>Default gain sets</h3>\n<table>\n<tr><th>type</th><th>method</th><th>plane</th><th>target</th><th>gains per segment (kp_low, kd_low, kp_high, kd_high)</th><th>Tr (s)</th><th>inside 16-84 %</th>");
    let chans: Vec<String> = data.corridors.channels.iter().map(|c| c.channel.clone()).collect();
    for c in &chans {
        let _ = write!(h, "<th colspan=\"2\">{} ISO/TS 18571</th>", esc(c));
    }
    h.push_str("</tr>\n");
    for s in &data.default_sets {
        let gains = s.controller["gains"]
            .as_array()
            .map(|gs| {
                gs.iter()
                    .map(|g| {
                        format!(
                            "{} / {} / {} / {}",
                            f(g["kp_low"].as_f64().unwrap_or(f64::NAN), 1),
                            f(g["kd_low"].as_f64().unwrap_or(f64::NAN), 2),
                            f(g["kp_high"].as_f64().unwrap_or(f64::NAN), 1),
                            f(g["kd_high"].as_f64().unwrap_or(f64::NAN), 2)
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("<br>")
            })
            .unwrap_or_default();
        let _ = write!(
            h,
            "<tr><td class=\"{k}\">{k}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"num\">{gains}</td><td class=\"num\">{}</td><td class=\"num\">{} %</td>",
            esc(&s.method),
            s.plane.as_str(),
            esc(&s.target),
            f(s.controller["reaction_time_s"].as_f64().unwrap_or(f64::NAN), 3),
            f(100.0 * s.inside_band_fraction, 0),
            k = s.kind.as_str()
        );
        h.push_str(&grade_row_end(&s.iso18571, &chans));
    }
    h.push_str("</table>\n");

    // Types.
    h.push_str("<h2 id=\"types\">Occupant types</h2>\n<p class=\"note\">Peak relative torso angle in the direction the inertial load pushes, over the fit window. Sorted by that excursion, the largest floor(n/3) trials are slack, the smallest floor(n/3) tense, the rest average. Representatives: the trials nearest to the maximum, the median and the minimum (or to the 84, 50 and 16 % quantiles with <code>--bounds quantile</code>).</p>\n");
    for pt in &data.types {
        let rows = pt.types.trials.iter().map(|t| (t.id.as_str(), t.kind, vec![f(t.peak_torso_deg, 2), f(t.peak_time_s, 3)]));
        h.push_str(&types_table(&format!("{} plane: ", pt.plane.as_str()), &pt.types.representatives, &["peak torso (deg)", "at (s)"], rows));
    }

    // Parameters.
    h.push_str("<h2 id=\"parameters\">Fitted parameters</h2>\n<p class=\"note\">Value and 95 % interval per trial. Marks: <span class=\"id\">&#10003;</span> identified (not at a bound, interval half-width at most 20 % of the value), <span class=\"bound\">B</span> at a search bound (the data may want a value beyond it), <span class=\"limit\">L</span> at a physical limit (a stiffness or lag of 0, a reference weight of 0 or 1, a rigid contact: an estimate), <span class=\"unid\">~</span> not identified. Gains in 1/s^2 (kp) and 1/s (kd).</p>\n");
    if let Some(first) = data.trials.first() {
        h.push_str("<table>\n<tr><th>trial</th><th>type</th><th>cost</th><th>onset (s)</th>");
        for p in &first.parameters {
            let _ = write!(h, "<th>{}</th>", esc(&p.name));
        }
        h.push_str("</tr>\n");
        for t in &data.trials {
            let _ = write!(
                h,
                "<tr><td>{}</td><td class=\"{k}\">{k}</td><td class=\"num\">{}</td><td class=\"num\">{} {}</td>",
                esc(&t.id),
                f(t.cost, 3),
                f(t.onset_s, 3),
                esc(&t.onset_source),
                k = t.kind.map(|k| k.as_str()).unwrap_or("-")
            );
            for p in &t.parameters {
                let (mark, cls) = if p.identified {
                    ("&#10003;", "id")
                } else if p.at_bound {
                    ("B", "bound")
                } else if p.at_limit {
                    ("L", "limit")
                } else {
                    ("~", "unid")
                };
                let d = if p.name == "reaction_time_s" {
                    3
                } else if p.value < 10.0 {
                    2
                } else {
                    1
                };
                let _ = write!(
                    h,
                    "<td class=\"num\">{} <span class=\"{cls}\">{mark}</span><br><small>[{}, {}]</small></td>",
                    f(p.value, d),
                    f(p.lower_95, d),
                    f(p.upper_95, d)
                );
            }
            h.push_str("</tr>\n");
        }
        h.push_str("</table>\n");
    }

    // Ratings.
    h.push_str("<h2 id=\"ratings\">ISO/TS 18571 ratings of the fits</h2>\n<p class=\"note\">Fitted (comparison) against measured (reference) over the fit window, per channel: corridor Z, phase E_P, magnitude E_M, slope E_S, overall R = 0.4 Z + 0.2 (E_P + E_M + E_S); grades excellent &gt; 0.94, good &gt; 0.80, fair &gt; 0.58, poor otherwise. RMSE and peak errors from the fit files.</p>\n<table>\n<tr><th>trial</th><th>channel</th><th>Z</th><th>E_P</th><th>E_M</th><th>E_S</th><th>R</th><th>grade</th><th>RMSE (deg)</th><th>peak error (deg)</th><th>time-to-peak error (s)</th></tr>\n");
    for t in &data.trials {
        for c in &t.channels {
            let r = t.iso18571.get(&c.name);
            let sc = |x: Option<f64>| x.map(|v| f(v, 3)).unwrap_or_else(|| "-".into());
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>{}<td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                esc(&t.id),
                esc(&c.name),
                sc(r.map(|r| r.corridor)),
                sc(r.map(|r| r.phase)),
                sc(r.map(|r| r.magnitude)),
                sc(r.map(|r| r.slope)),
                grade_cell(r),
                f(c.rmse_deg, 2),
                f(c.peak_error_deg, 2),
                f(c.time_to_peak_error_s, 3)
            );
        }
    }
    h.push_str("</table>\n");

    // Traces.
    h.push_str("<h2 id=\"traces\">Measured and fitted traces</h2>\n<p class=\"note\"><span style=\"color:#1f77b4\">&#9644;&#9644;</span> torso measured, <span style=\"color:#0f3b5a\">- - -</span> torso fitted, <span style=\"color:#ff7f0e\">&#9644;&#9644;</span> head measured, <span style=\"color:#7f3f07\">- - -</span> head fitted (measured lines break at missing samples; the fitted model is driven by the trial's own acceleration from the first sample).</p>\n<div class=\"grid\">\n");
    for t in &data.trials {
        h.push_str("<div>");
        h.push_str(&trial_plot(t)?);
        h.push_str("</div>\n");
    }
    h.push_str("</div>\n");

    h.push_str(&reading_section(&data.reading));
    h.push_str("</body>\n</html>\n");
    Ok(h)
}

/// The "How the data were read" section: per trial and plane the samples, rate, onsets, peak
/// acceleration and gaps, then the warnings.
pub fn reading_section(reading: &Reading) -> String {
    let mut h = String::new();
    h.push_str("<h2 id=\"reading\">How the data were read</h2>\n<table>\n<tr><th>trial</th><th>samples</th><th>rate (Hz)</th><th>duration (s)</th><th>onset (s)</th><th>detected onset (s)</th><th>peak a_h (g) at (s)</th><th>gaps</th></tr>\n");
    for s in &reading.trials {
        for p in &s.planes {
            let src = match p.onset_source {
                Some(crate::data::OnsetSource::Given) => "given",
                Some(crate::data::OnsetSource::Detected) => "detected",
                None => "none",
            };
            let gaps = if s.gaps.is_empty() {
                "-".to_string()
            } else {
                s.gaps
                    .iter()
                    .flat_map(|c| c.gaps.iter().map(move |g| format!("{} {}..{} s ({} samples)", esc(&c.channel), f(g.first_s, 2), f(g.last_s, 2), g.samples)))
                    .collect::<Vec<_>>()
                    .join("<br>")
            };
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{} {src}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{gaps}</td></tr>",
                esc(&s.id),
                s.samples,
                s.time_base.map(|b| f(b.sample_rate_hz, 1)).unwrap_or_else(|| "-".into()),
                f(s.duration_s, 2),
                p.onset_s.map(|t| f(t, 3)).unwrap_or_else(|| "-".into()),
                p.onset_detected_s.map(|t| f(t, 3)).unwrap_or_else(|| "-".into()),
                p.peak_accel_h.as_ref().map(|k| format!("{} at {}", f(crate::data::summary::to_g(k.value), 3), f(k.time_s, 2))).unwrap_or_else(|| "-".into()),
            );
        }
    }
    h.push_str("</table>\n");
    if reading.warnings.is_empty() {
        h.push_str("<p>No warnings.</p>\n");
    } else {
        h.push_str("<p>Warnings:</p>\n<ul>\n");
        for w in &reading.warnings {
            let _ = writeln!(h, "<li class=\"warn\">{}</li>", esc(w));
        }
        h.push_str("</ul>\n");
    }
    h
}

/// Build the report of the dataset in `dataset_dir` and write `out` (HTML) and `report.json`
/// beside it, both atomically. Returns the data and the path of the JSON file.
pub fn write_report(dataset_dir: &Path, opts: &ReportOptions, out: &Path, obs: &dyn Observer) -> Result<(ReportData, PathBuf)> {
    write_html_and_json(out, || {
        let data = build(dataset_dir, opts, obs)?;
        let html = to_html(&data)?;
        Ok((data, html))
    })
}

/// Check `out`, make the report's numbers and HTML with `make`, and write `out` and
/// `report.json` beside it, both atomically. Returns the numbers and the JSON file.
///
/// Errors: an `out` called `report.json`, those of `make`, I/O errors.
pub fn write_html_and_json<T: Serialize>(out: &Path, make: impl FnOnce() -> Result<(T, String)>) -> Result<(T, PathBuf)> {
    let json_path = out.with_file_name("report.json");
    if json_path == out {
        return Err(Error::Invalid(format!("--out {}: the HTML report cannot be called report.json (that is the JSON file beside it)", out.display())));
    }
    let (data, html) = make()?;
    crate::io::write_json_atomic(&json_path, &data)?;
    crate::io::write_atomic(out, html.as_bytes())?;
    Ok((data, json_path))
}

impl DatasetInfo {
    /// The description of `ds` with its fits' window and folder.
    pub fn of(ds: &Dataset, window_s: f64, fits_dir: &Path) -> DatasetInfo {
        DatasetInfo {
            name: ds.name.clone(),
            dir: ds.dir.display().to_string(),
            maneuver: ds.maneuver.as_str().into(),
            speed_kmh: ds.speed_kmh,
            restraint: ds.restraint.clone(),
            seat: ds.seat.clone(),
            trials: ds.trials.len(),
            window_s,
            fits_dir: fits_dir.display().to_string(),
        }
    }
}

impl Reading {
    /// How `occufit check` read the dataset.
    pub fn of(check: &crate::data::CheckReport) -> Reading {
        Reading { trials: check.trials.iter().filter_map(|t| t.summary.clone()).collect(), warnings: check.warnings.iter().map(|w| w.to_string()).collect() }
    }
}

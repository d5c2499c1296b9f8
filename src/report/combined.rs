//! The report of a combined (braking and steering) series with 2.5D fits: the same
//! self-contained HTML and `report.json` as [`super::html`], with both planes side by side.
//!
//! Contents: the structures of the comparison (candidates, ΔBIC, the choice, the shares of
//! trials rated ISO/TS 18571 >= 0.8 per channel), per segment the pitch and the roll corridor
//! side by side with the 2.5D default sets' responses, the sets' ratings on the four channels,
//! the occupant types by the torso excursion along the load direction
//! (`population::combined`), per trial the ISO/TS 18571 rating of all four channels (fitted
//! against measured over the fit window) and its pitch and roll traces side by side, and how
//! the dataset was read.

use super::html::{
    arc_note, corridor_plot_of, f, fit_report, grade_cell, grade_row_end, pretty_channel, traces_plot, DatasetInfo, Reading, SetReport, TraceChannel,
    TrialReport,
};
use super::markup::esc;
use crate::compare::combined::CombinedComparison;
use crate::data::{check_dataset, Dataset};
use crate::error::{Error, Result};
use crate::fit::combined::{loads_of, CombinedFit};
use crate::fit::FitSettings;
use crate::modelfile::combined::CombinedTag;
use crate::observe::Observer;
use crate::population::combined::{combined_basis, load_combined_fits, make_combined_defaults, CombinedDefaultsFile, CombinedDefaultsOptions, CombinedTypes};
use crate::population::corridor::Corridors;
use crate::population::defaults::Response;
use crate::population::types::{arc_channels, drawn_arc_channels, ArcChannel, OccupantType, RepresentativeBounds};
use crate::sim::SimOptions;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// How a combined report is made.
#[derive(Debug, Clone)]
pub struct CombinedReportOptions {
    /// Folder of the 2.5D fits.
    pub fits_dir: PathBuf,
    /// The structure's name.
    pub structure: String,
    /// A combined defaults file; `None`: `<fits_dir>/defaults.json` when it exists, else computed.
    pub defaults: Option<PathBuf>,
    /// How the representatives are chosen when the sets are computed for the report.
    pub bounds: RepresentativeBounds,
    /// Settings of corridor fits computed for the report.
    pub settings: FitSettings,
    /// The comparison, shown in the report.
    pub comparison: Option<CombinedComparison>,
}

/// One 2.5D fit as the report shows it (reaction times `[sagittal, lateral]`).
pub type CombinedTrialReport = TrialReport<CombinedTag, [f64; 2]>;

/// A 2.5D default set as the report shows it.
pub type CombinedSetReport = SetReport<CombinedTag>;

/// Everything in a combined series' `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct CombinedReportData {
    /// `combined`.
    pub plane: CombinedTag,
    /// The dataset.
    pub dataset: DatasetInfo,
    /// The 2.5D structure of the fits.
    pub structure: String,
    /// How the dataset was read.
    pub reading: Reading,
    /// The classification.
    pub types: CombinedTypes,
    /// Pointwise corridors of the four channels (combined onset, the series' load direction: roll
    /// mirrored for the trials pushed the other way), from 0.2 s before onset.
    pub corridors: Corridors,
    /// ARCGen arc-length corridors of the same series (the defaults of `occufit corridor
    /// --method arc-length`).
    pub arc_corridors: Vec<ArcChannel>,
    /// The channels without an ARCGen corridor, and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub arc_missing: Vec<String>,
    /// Where the sets came from.
    pub defaults_source: String,
    /// The 2.5D default sets, without their responses.
    pub default_sets: Vec<CombinedSetReport>,
    /// Per channel: the share of the trials whose channel moves at least 3 deg that rate >= 0.8,
    /// and their number.
    pub share_iso_ge_0_8: BTreeMap<String, (f64, usize)>,
    /// One entry per fitted trial.
    pub trials: Vec<CombinedTrialReport>,
    /// The comparison of structures, when given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub structures: Option<CombinedComparison>,
    /// Version of occufit.
    pub occufit_version: String,
}

/// One 2.5D fit simulated under its trial's accelerations and rated on every channel.
///
/// Errors: a fit of a trial not in `ds`, a failing simulation.
pub fn combined_trial_report(ds: &Dataset, fit: &CombinedFit, kind: Option<OccupantType>) -> Result<CombinedTrialReport> {
    fit_report(ds, &fit.record, &fit.file, kind, fit.model.controller.reaction_time_s.per_plane(), |trial, times| {
        let mut model = fit.model.clone();
        model.controller.onset_s = Some(fit.record.onset_s);
        crate::sim::combined::simulate(&model, &loads_of(trial)?, times, &SimOptions::default())
    })
}

/// The combined defaults file of the report: `opts.defaults`, else `<fits>/defaults.json`, else
/// computed. A planar defaults file is refused with its name.
fn defaults_for(ds: &Dataset, opts: &CombinedReportOptions, obs: &dyn Observer) -> Result<(CombinedDefaultsFile, String)> {
    let path = opts.defaults.clone().or_else(|| Some(opts.fits_dir.join("defaults.json")).filter(|p| p.is_file()));
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
            if v.get("plane").and_then(|x| x.as_str()) != Some("combined") {
                return Err(Error::input(
                    crate::error::Diagnostic::new(
                        &p,
                        "not the 2.5D defaults file of a combined series (no `\"plane\": \"combined\"`); run `occufit defaults` on the 2.5D fits",
                    )
                    .field("plane"),
                ));
            }
            Ok((CombinedDefaultsFile::load(&p)?, p.display().to_string()))
        }
        None => {
            let d = make_combined_defaults(
                ds,
                &CombinedDefaultsOptions {
                    fits_dir: opts.fits_dir.clone(),
                    structure: opts.structure.clone(),
                    window_s: None,
                    bounds: opts.bounds,
                    settings: opts.settings.clone(),
                },
                obs,
            )?;
            Ok((d, "computed for this report (no defaults file given)".into()))
        }
    }
}

/// Collect the numbers of a combined series' report.
///
/// Errors: the dataset's input errors, the fits' (named files), the defaults file's, failing
/// simulations.
pub fn build(dataset_dir: &Path, opts: &CombinedReportOptions, obs: &dyn Observer) -> Result<CombinedReportData> {
    let check = check_dataset(dataset_dir);
    let ds = match &check.dataset {
        Some(d) => d.clone(),
        None => return Err(Error::Input(check.errors.clone())),
    };
    let fits = load_combined_fits(&ds, &opts.fits_dir)?;
    let (defaults, source) = defaults_for(&ds, opts, obs)?;
    let window_s = fits[0].record.window_s;
    obs.start("rating 2.5D fits", fits.len() as u64);
    let trials = fits
        .par_iter()
        .map(|f| {
            let t = combined_trial_report(&ds, f, defaults.types.type_of(&f.record.trial_id));
            obs.item_done(&format!("{} (combined) simulated and rated", f.record.trial_id));
            t
        })
        .collect::<Result<Vec<_>>>();
    obs.finish();
    let trials = trials?;
    // The corridors the sets were made against: the series' load direction, the trials pushed
    // the other way mirrored in roll.
    let basis = combined_basis(&ds, &crate::fit::combined::template_for(Some(&fits[0].model)), window_s, &defaults.types)?;
    let (arc_corridors, arc_missing) = drawn_arc_channels(arc_channels(&basis.series, basis.time_s[0], window_s, obs));
    let corridors = Corridors { time_s: basis.time_s, channels: basis.corridors };
    let mut share_iso_ge_0_8 = BTreeMap::new();
    for c in &corridors.channels {
        let rated: Vec<f64> = trials
            .iter()
            .filter(|t| t.channels.iter().any(|x| x.name == c.channel && x.peak_measured_deg.abs() >= crate::compare::MIN_RATED_PEAK_DEG))
            .filter_map(|t| t.iso18571.get(&c.channel).map(|r| r.overall))
            .collect();
        let share = if rated.is_empty() { f64::NAN } else { rated.iter().filter(|&&r| r >= 0.8).count() as f64 / rated.len() as f64 };
        share_iso_ge_0_8.insert(c.channel.clone(), (share, rated.len()));
    }
    let default_sets = defaults.sets.iter().map(SetReport::of).collect();
    Ok(CombinedReportData {
        plane: CombinedTag::Combined,
        dataset: DatasetInfo::of(&ds, window_s, &opts.fits_dir),
        structure: opts.structure.clone(),
        reading: Reading::of(&check),
        types: defaults.types.clone(),
        corridors,
        arc_corridors,
        arc_missing,
        defaults_source: source,
        default_sets,
        share_iso_ge_0_8,
        trials,
        structures: opts.comparison.clone(),
        occufit_version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// The channel names of segment `seg` in the two planes.
fn plane_pair(seg: &str) -> [String; 2] {
    [format!("{seg}_pitch_deg"), format!("{seg}_roll_deg")]
}

/// The segments of the corridors' channels, in order (`torso`, `head`).
fn segments(c: &Corridors) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for ch in &c.channels {
        let seg = ch.channel.trim_end_matches("_deg").trim_end_matches("_pitch").trim_end_matches("_roll").to_string();
        if !v.contains(&seg) {
            v.push(seg);
        }
    }
    v
}

fn structures_section(h: &mut String, c: &CombinedComparison) {
    let chans: Vec<String> = c.candidates.first().map(|x| x.rated_0_8.keys().cloned().collect()).unwrap_or_default();
    let belt = c.candidates.iter().any(|k| k.belt_force_check.is_some());
    let _ = writeln!(
        h,
        "<h2 id=\"structures\">Model structures</h2>\n<p class=\"note\">{}</p>\n<p>Chosen: <code>{}</code>.</p>\n<table>\n<tr><th>structure</th><th>k</th><th>BIC</th><th>&Delta;BIC</th><th>trials best</th><th>median cost</th>{}{}</tr>",
        esc(&c.criterion),
        esc(&c.chosen),
        chans.iter().map(|n| format!("<th>{} ISO &ge; 0.8</th>", esc(n))).collect::<String>(),
        if belt { "<th>belt force check: median RMSE (kN), ISO</th>" } else { "" }
    );
    for k in &c.candidates {
        let pass = k.name.ends_with(crate::compare::combined::PASS_SUFFIX);
        let mark = match (k.name == c.chosen, pass) {
            (true, _) if c.chosen_fits_dir.is_some() => " (chosen; selection fit)",
            (true, _) | (_, true) => " <b>(chosen)</b>",
            _ => "",
        };
        let _ = write!(
            h,
            "<tr><td>{}{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{:+.1}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>",
            esc(&k.name),
            mark,
            k.n_parameters,
            f(k.bic, 1),
            k.delta_bic,
            k.trials_best,
            f(k.median_cost, 3)
        );
        for n in &chans {
            let (share, count) = k.rated_0_8.get(n).copied().unwrap_or((f64::NAN, 0));
            let _ = write!(h, "<td class=\"num\">{} % of {count}</td>", f(100.0 * share, 0));
        }
        if belt {
            h.push_str(&match &k.belt_force_check {
                Some(b) => format!("<td class=\"num\">{}, {} ({} trials)</td>", f(b.median_rmse_kn, 3), f(b.median_iso18571, 2), b.trials),
                None => "<td></td>".into(),
            });
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    if !c.steps.is_empty() {
        h.push_str("<p>Forward selection steps (candidate, BIC change against its parent, trials it lowers, taken):</p>\n<table><tr><th>candidate</th><th>&Delta;BIC</th><th>trials lower</th><th>taken</th></tr>\n");
        for (n, d, better, taken) in &c.steps {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td class=\"num\">{d:+.1}</td><td class=\"num\">{better}</td><td>{}</td></tr>",
                esc(n),
                if *taken { "yes" } else { "no" }
            );
        }
        h.push_str("</table>\n");
    }
}

/// Render a combined report as one self-contained HTML document.
///
/// Errors: a plot that cannot be drawn.
pub fn to_html(data: &CombinedReportData) -> Result<String> {
    let d = &data.dataset;
    let mut h = super::html::head(&d.name, " (2.5D, both planes)");
    let _ = writeln!(
        h,
        "<p class=\"note\">Dataset <code>{}</code>: {}, {} trials. 2.5D fits (structure <code>{}</code>) from <code>{}</code>, fit window {} s after onset. Default sets: {}. occufit {}. Times in seconds from each trial's combined onset; angles are the projected relative angles in degrees (pitch positive forward, roll positive to the occupant's right).</p>",
        esc(&d.dir),
        esc(&d.maneuver),
        d.trials,
        esc(&data.structure),
        esc(&d.fits_dir),
        d.window_s,
        esc(&data.defaults_source),
        esc(&data.occufit_version)
    );
    let chans: Vec<String> = data.corridors.channels.iter().map(|c| c.channel.clone()).collect();
    let shares: Vec<String> =
        data.share_iso_ge_0_8.iter().map(|(c, (s, n))| format!("{} rated &ge; 0.8 in {} % of {n} trials", esc(&pretty_channel(c)), f(100.0 * s, 0))).collect();
    let _ = writeln!(h, "<div class=\"summary\"><p><b>Body: <code>{}</code></b>. Fits: {}.</p></div>", esc(&data.structure), shares.join("; "));
    h.push_str("<nav><a href=\"#structures\">Model structures</a><a href=\"#corridors\">Corridors and default sets</a><a href=\"#types\">Occupant types</a><a href=\"#ratings\">ISO/TS 18571 ratings</a><a href=\"#traces\">Traces per trial</a><a href=\"#reading\">How the data were read</a></nav>\n");
    if let Some(c) = &data.structures {
        structures_section(&mut h, c);
    }

    // Corridors: per segment pitch and roll side by side.
    h.push_str("<h2 id=\"corridors\">Corridors and default sets</h2>\n<p class=\"note\">Pointwise corridors of all trials aligned at the combined onset, in the series' load direction (the roll channels of the trials pushed the other way mirrored, as the types table marks them), pitch (left) and roll (right) side by side: light band the full range, dark band 16-84 %, black line the median. Coloured lines: the 2.5D default sets' responses to the representative pulse of both accelerations (solid: fitted to the type's four corridor curves; dashed: median of the type's fits; thin: the type's most representative volunteer). Slack red, average green, tense blue.</p>\n");
    h.push_str(&arc_note(&data.arc_missing));
    let sets: Vec<(OccupantType, &str, &Response)> = data.default_sets.iter().map(|s| (s.kind, s.method.as_str(), &s.response)).collect();
    for seg in segments(&data.corridors) {
        h.push_str("<div class=\"grid\">");
        for name in plane_pair(&seg) {
            if let Some(ci) = chans.iter().position(|c| *c == name) {
                let arc = data.arc_corridors.iter().find(|a| a.channel == name);
                let _ = write!(h, "<div>{}</div>", corridor_plot_of(&data.corridors, ci, arc, &sets, 610)?);
            }
        }
        h.push_str("</div>\n");
    }
    h.push_str("<h3>Default gain sets (2.5D)</h3>\n<table>\n<tr><th>type</th><th>method</th><th>target curves</th><th>Tr (s)</th><th>inside 16-84 %</th>");
    for c in &chans {
        let _ = write!(h, "<th colspan=\"2\">{} ISO/TS 18571</th>", esc(c));
    }
    h.push_str("</tr>\n");
    for s in &data.default_sets {
        let tr = &s.controller["reaction_time_s"];
        let tr = tr
            .as_f64()
            .map(|t| f(t, 3))
            .unwrap_or_else(|| format!("{} / {}", f(tr["sagittal"].as_f64().unwrap_or(f64::NAN), 3), f(tr["lateral"].as_f64().unwrap_or(f64::NAN), 3)));
        let _ = write!(
            h,
            "<tr><td class=\"{k}\">{k}</td><td>{}</td><td>{}</td><td class=\"num\">{tr}</td><td class=\"num\">{} %</td>",
            esc(&s.method),
            esc(&s.target),
            f(100.0 * s.inside_band_fraction, 0),
            k = s.kind.as_str()
        );
        h.push_str(&grade_row_end(&s.iso18571, &chans));
    }
    h.push_str("</table>\n");

    // Types.
    let _ = writeln!(
        h,
        "<h2 id=\"types\">Occupant types</h2>\n<p class=\"note\">By the peak torso excursion in the direction of the resultant load: {}. Tertiles as in the planar rule.</p>",
        esc(&data.types.direction_rule)
    );
    let rows = data.types.trials.iter().map(|t| {
        let cells = [(t.load_direction_deg, 1), (t.torso_excursion_deg, 2), (t.peak_time_s, 3), (t.torso_pitch_at_peak_deg, 2), (t.torso_roll_at_peak_deg, 2)];
        let mut cells: Vec<String> = cells.iter().map(|&(x, d)| f(x, d)).collect();
        cells.push(if t.roll_mirrored { "yes".into() } else { "no".into() });
        (t.id.as_str(), t.kind, cells)
    });
    let header = ["load direction (deg)", "torso excursion (deg)", "at (s)", "torso pitch (deg)", "torso roll (deg)", "roll mirrored"];
    h.push_str(&super::html::types_table("", &data.types.representatives, &header, rows));

    // Ratings: one row per trial, the four channels.
    h.push_str("<h2 id=\"ratings\">ISO/TS 18571 ratings of the fits</h2>\n<p class=\"note\">Fitted (comparison) against measured (reference) over the fit window, overall rating R and grade per channel; RMSE from the fit files.</p>\n<table>\n<tr><th>trial</th><th>type</th><th>cost</th><th>Tr (s)</th>");
    for c in &chans {
        let _ = write!(h, "<th colspan=\"2\">{}</th><th>RMSE (deg)</th>", esc(c));
    }
    h.push_str("</tr>\n");
    for t in &data.trials {
        let _ = write!(
            h,
            "<tr><td>{}</td><td class=\"{k}\">{k}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>",
            esc(&t.id),
            f(t.cost, 3),
            f(t.reaction_time_s[0], 3),
            k = t.kind.map(|k| k.as_str()).unwrap_or("-")
        );
        for c in &chans {
            h.push_str(&grade_cell(t.iso18571.get(c)));
            let _ = write!(h, "<td class=\"num\">{}</td>", t.channels.iter().find(|x| &x.name == c).map(|x| f(x.rmse_deg, 2)).unwrap_or_else(|| "-".into()));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");

    // Traces: per trial pitch and roll side by side.
    h.push_str("<h2 id=\"traces\">Measured and fitted traces</h2>\n<p class=\"note\">Per trial the pitch (left) and the roll (right): <span style=\"color:#1f77b4\">&#9644;&#9644;</span> torso measured, <span style=\"color:#0f3b5a\">- - -</span> torso fitted, <span style=\"color:#ff7f0e\">&#9644;&#9644;</span> head measured, <span style=\"color:#7f3f07\">- - -</span> head fitted.</p>\n");
    let segs = segments(&data.corridors);
    for t in &data.trials {
        h.push_str("<div class=\"grid\">");
        for (pi, plane) in ["pitch", "roll"].iter().enumerate() {
            let traces: Vec<&TraceChannel> = segs.iter().filter_map(|s| t.traces.iter().find(|x| x.channel == plane_pair(s)[pi])).collect();
            let title = format!("{} {plane}{} - cost {:.3}", t.id, t.kind.map(|k| format!(" ({k})")).unwrap_or_default(), t.cost);
            let _ = write!(h, "<div>{}</div>", traces_plot(title, &traces, t.window_s, 600)?);
        }
        h.push_str("</div>\n");
    }

    h.push_str(&super::html::reading_section(&data.reading));
    h.push_str("</body>\n</html>\n");
    Ok(h)
}

/// Build a combined report and write `out` (HTML) and `report.json` beside it, atomically.
///
/// Errors: those of [`build`], an `out` called `report.json`, I/O errors.
pub fn write_report(dataset_dir: &Path, opts: &CombinedReportOptions, out: &Path, obs: &dyn Observer) -> Result<(CombinedReportData, PathBuf)> {
    super::html::write_html_and_json(out, || {
        let data = build(dataset_dir, opts, obs)?;
        let html = to_html(&data)?;
        Ok((data, html))
    })
}

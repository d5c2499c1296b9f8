//! `occufit report <dataset> [--fits DIR] [--defaults FILE] [--out report.html]`: the
//! self-contained HTML corridor comparison report, and `report.json` beside it
//! (`report::html`).

use crate::error::Result;
use crate::fit::default_fits_dir;
use crate::population::types::RepresentativeBounds;
use crate::report::combined::CombinedReportOptions;
use crate::report::html::{write_report, ReportOptions};
use std::path::PathBuf;

/// Arguments of `occufit report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (dataset.json plus one CSV per trial)
    pub dataset: PathBuf,
    /// Folder of the fits (default: fits/<dataset folder name>/); fitted first when empty
    #[arg(long)]
    pub fits: Option<PathBuf>,
    /// Defaults file from `occufit defaults` (default: <fits>/defaults.json if present, else computed)
    #[arg(long)]
    pub defaults: Option<PathBuf>,
    /// Output HTML file (default: <fits>/report.html); report.json is written beside it
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Representatives when the default sets are computed here
    #[arg(long, value_enum, default_value_t = RepresentativeBounds::Extremes)]
    pub bounds: RepresentativeBounds,
    /// Show a comparison of model structures (`occufit compare`'s folder) and report the chosen structure's fits (unless --fits)
    #[arg(long, value_name = "DIR")]
    pub compare: Option<PathBuf>,
    /// No progress output
    #[arg(long, short)]
    pub quiet: bool,
}

/// Write the HTML report to `--out` and `report.json` beside it, computing the fits and default
/// sets that are not already on disk, and print where the files are to standard error.
///
/// Errors: the dataset's input errors, failures of the fits and default sets, and I/O errors.
pub fn run(args: Args) -> Result<()> {
    let (data, out, json) = write(&args, &super::progress::Stderr::new(args.quiet))?;
    eprintln!("report of {} trials written to {} (numbers in {})", data.trial_count(), out.display(), json.display());
    Ok(())
}

/// The numbers of a report: planar, or a combined series' 2.5D one.
#[derive(Debug, Clone, serde::Serialize)]
#[serde(untagged)]
pub enum Written {
    /// Per plane (planar maneuvers, a combined series' planes-apart fits).
    Planar(Box<crate::report::html::ReportData>),
    /// The 2.5D report of a combined series.
    Combined(Box<crate::report::combined::CombinedReportData>),
}

impl Written {
    /// The number of fitted trials reported.
    pub fn trial_count(&self) -> usize {
        match self {
            Written::Planar(d) => d.trials.len(),
            Written::Combined(d) => d.trials.len(),
        }
    }
}

/// Write the report's HTML and JSON files; returns its numbers, the HTML file and the JSON file.
/// The Python module's `report` calls this too. A combined series with 2.5D fits (`--compare`
/// of its comparison, or `--fits` of combined fit files) gets the 2.5D report
/// (`report::combined`).
///
/// Errors: those of [`run`].
pub fn write(args: &Args, obs: &dyn crate::observe::Observer) -> Result<(Written, PathBuf, PathBuf)> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    if let Some(src) = super::flags::combined_source(&ds, &args.dataset, args.fits.as_deref(), args.compare.as_deref())? {
        let fits = crate::population::combined::load_combined_fits(&ds, &src.fits_dir)?;
        let out = args.out.clone().unwrap_or_else(|| src.fits_dir.join("report.html"));
        let opts = CombinedReportOptions {
            fits_dir: src.fits_dir.clone(),
            structure: src.structure(),
            defaults: args.defaults.clone(),
            bounds: args.bounds,
            settings: src.settings(&fits, 0),
            comparison: src.chosen.map(|c| c.comparison),
        };
        let (data, json) = crate::report::combined::write_report(&args.dataset, &opts, &out, obs)?;
        return Ok((Written::Combined(Box::new(data)), out, json));
    }
    let chosen_fits = match &args.compare {
        Some(dir) => Some(crate::compare::chosen_structure(dir)?.0),
        None => None,
    };
    let fits_dir = args.fits.clone().or(chosen_fits).unwrap_or_else(|| default_fits_dir(&args.dataset));
    let out = args.out.clone().unwrap_or_else(|| fits_dir.join("report.html"));
    let opts = ReportOptions { fits_dir, defaults: args.defaults.clone(), bounds: args.bounds, compare: args.compare.clone() };
    let (data, json) = write_report(&args.dataset, &opts, &out, obs)?;
    Ok((Written::Planar(Box::new(data)), out, json))
}

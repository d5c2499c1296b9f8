//! `occufit report <dataset> [--fits DIR] [--defaults FILE] [--out report.html]`: the
//! self-contained HTML corridor comparison report, and `report.json` beside it
//! (`report::html`).

use crate::error::Result;
use crate::fit::default_fits_dir;
use crate::population::types::RepresentativeBounds;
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
    eprintln!("report of {} trials written to {} (numbers in {})", data.trials.len(), out.display(), json.display());
    Ok(())
}

/// Write the report's HTML and JSON files; returns its numbers, the HTML file and the JSON file.
/// The Python module's `report` calls this too.
///
/// Errors: those of [`run`].
pub fn write(args: &Args, obs: &dyn crate::observe::Observer) -> Result<(crate::report::html::ReportData, PathBuf, PathBuf)> {
    let chosen_fits = match &args.compare {
        Some(dir) => Some(crate::compare::chosen_structure(dir)?.0),
        None => None,
    };
    let fits_dir = args.fits.clone().or(chosen_fits).unwrap_or_else(|| default_fits_dir(&args.dataset));
    let out = args.out.clone().unwrap_or_else(|| fits_dir.join("report.html"));
    let opts = ReportOptions { fits_dir, defaults: args.defaults.clone(), bounds: args.bounds, compare: args.compare.clone() };
    let (data, json) = write_report(&args.dataset, &opts, &out, obs)?;
    Ok((data, out, json))
}

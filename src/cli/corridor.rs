//! `occufit corridor <dataset> [--out FILE] [--window-s W] [--from-s T] [--method pointwise|arc-length]`:
//! corridors of every angle channel on the onset-aligned time base.

use crate::error::{Error, Result};
use crate::population::types::dataset_corridors;
use std::path::PathBuf;

/// How `occufit corridor` builds the corridors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// Pointwise quantiles 0, 16, 50, 84, 100 % and n (CSV)
    Pointwise,
    /// ARCGen arc-length corridors (JSON)
    ArcLength,
}

/// Arguments of `occufit corridor`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (dataset.json plus one CSV per trial)
    pub dataset: PathBuf,
    /// Output file (default: standard output)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Window after onset in s (default: 1.0 braking / sled_frontal, 2.0 otherwise)
    #[arg(long)]
    pub window_s: Option<f64>,
    /// Start of the time base in s from onset (negative: include the pre-onset part)
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub from_s: f64,
    /// Corridor method
    #[arg(long, value_enum, default_value_t = Method::Pointwise)]
    pub method: Method,
    /// No progress output (arc-length)
    #[arg(long, short)]
    pub quiet: bool,
}

/// Load the dataset and write the corridors of every angle channel, over `--from-s` to the window
/// end (s from onset), as CSV (pointwise) or JSON (arc-length) to `--out` or standard output.
///
/// Errors: the dataset's input errors; an invalid `--window-s` or a `--from-s` not below the
/// window end (`Error::Invalid`); an I/O error writing the output.
pub fn run(args: Args) -> Result<()> {
    let text = corridors_text(&args, &super::progress::Stderr::new(args.quiet))?;
    super::emit(args.out.as_deref(), &text)
}

/// The corridors as the text `run` writes: CSV (pointwise) or JSON (arc-length, progress to
/// `obs`). The Python module's `corridor` calls this too.
///
/// Errors: those of [`run`] but writing.
pub fn corridors_text(args: &Args, obs: &dyn crate::observe::Observer) -> Result<String> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    let window = super::flags::check_window(args.window_s.unwrap_or(ds.maneuver.default_window_s()))?;
    if !(args.from_s.is_finite() && args.from_s < window) {
        return Err(Error::Invalid(format!("--from-s {}; expected a number of seconds below the window end {window}", args.from_s)));
    }
    match args.method {
        Method::Pointwise => Ok(dataset_corridors(&ds, args.from_s, window)?.to_csv()),
        Method::ArcLength => {
            let v = crate::population::types::dataset_arc_corridors_observed(&ds, args.from_s, window, obs)?;
            let mut text = serde_json::to_string_pretty(&v).map_err(|e| Error::Invalid(e.to_string()))?;
            text.push('\n');
            Ok(text)
        }
    }
}

//! `occufit types <dataset> [--fits DIR] [--json] [--bounds extremes|quantile] [--window-s W]`:
//! each trial's torso peak in the load direction, its type by tertile, and the representatives
//! (rules in `population::types`). A combined series with 2.5D fits (`--compare` of its
//! comparison, or `--fits` of combined fit files) gets one classification by the torso
//! excursion along the resultant load (`population::combined`).

use crate::error::Result;
use crate::fit::default_fits_dir;
use crate::population::defaults::load_fits;
use crate::population::types::{dataset_types, table_text, FitWindows, RepresentativeBounds};
use std::path::PathBuf;

/// Arguments of `occufit types`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (dataset.json plus one CSV per trial)
    pub dataset: PathBuf,
    /// Fit folder whose onsets and windows to use (default: fits/<dataset folder name>/ when it exists)
    #[arg(long)]
    pub fits: Option<PathBuf>,
    /// Use the fits of the structure `occufit compare` chose (its folder; unless --fits)
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// Print JSON instead of a table
    #[arg(long)]
    pub json: bool,
    /// Representatives nearest to max / median / min (extremes) or to the 84 / 50 / 16 % quantiles
    #[arg(long, value_enum, default_value_t = RepresentativeBounds::Extremes)]
    pub bounds: RepresentativeBounds,
    /// Window after onset in s for trials without a fit (default: 1.0 braking / sled_frontal, 2.0 otherwise)
    #[arg(long)]
    pub window_s: Option<f64>,
}

/// Classify the dataset's trials per plane (slack, average, tense) and print the table, or JSON
/// (one object, or one per plane for combined maneuvers), to standard output.
///
/// Errors: the dataset's and the fits' input errors, and an invalid `--window-s`.
pub fn run(args: Args) -> Result<()> {
    let (text, json) = classify(&args, &super::progress::Stderr::new(false))?;
    super::emit(None, if args.json { &json } else { &text })
}

/// The classification's table and JSON text (both with a trailing newline); the fits' warnings
/// go to `obs`. The Python module's `types` calls this too.
///
/// Errors: those of [`run`].
pub fn classify(args: &Args, obs: &dyn crate::observe::Observer) -> Result<(String, String)> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    let window = super::flags::check_window(args.window_s.unwrap_or(ds.maneuver.default_window_s()))?;
    if let Some(src) = super::flags::combined_source(&ds, &args.dataset, args.fits.as_deref(), args.compare.as_deref())? {
        // The 2.5D fits of a combined series: one classification by the torso excursion along
        // the load direction (`population::combined`).
        let fits = crate::population::combined::load_combined_fits(&ds, &src.fits_dir)?;
        let types = crate::population::combined::combined_types(&ds, window, &crate::population::combined::fit_windows(&fits), args.bounds)?;
        let mut s = serde_json::to_string_pretty(&types).map_err(|e| crate::error::Error::Invalid(e.to_string()))?;
        s.push('\n');
        return Ok((crate::population::combined::table_text(&types), s));
    }
    let dir = match (&args.fits, &args.compare) {
        (Some(f), _) => f.clone(),
        (None, Some(c)) => crate::compare::chosen_structure(c)?.0,
        (None, None) => default_fits_dir(&args.dataset),
    };
    let planes = ds.maneuver.planes();
    let mut text = String::new();
    let mut json = Vec::new();
    for &plane in planes {
        let fits = if dir.is_dir() { load_fits(&ds, &dir, plane, obs)? } else { Vec::new() };
        let fw: FitWindows = fits.iter().map(|f| (f.record.trial_id.clone(), (f.record.onset_s, f.record.window_s))).collect();
        let types = dataset_types(&ds, plane, window, &fw, args.bounds)?;
        text.push_str(&table_text(&types, plane));
        json.push((plane, types));
    }
    let v = if json.len() == 1 {
        serde_json::to_string_pretty(&json[0].1)
    } else {
        serde_json::to_string_pretty(&json.iter().map(|(p, t)| (p.as_str(), t)).collect::<std::collections::BTreeMap<_, _>>())
    };
    let mut s = v.map_err(|e| crate::error::Error::Invalid(e.to_string()))?;
    s.push('\n');
    Ok((text, s))
}

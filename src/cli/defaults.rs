//! `occufit defaults <dataset> [--fits DIR] [--out defaults.json] [--bounds extremes|quantile]
//! [--window-s W] [--seed N]`: default gain sets per occupant type, made three ways
//! (`population::defaults`). A table of the sets goes to standard error.

use crate::error::Result;
use crate::fit::default_fits_dir;
use crate::fit::{settings_from_template, FitSettings};
use crate::modelfile::ModelFile;
use crate::population::combined::{make_combined_defaults, CombinedDefaultsFile, CombinedDefaultsOptions};
use crate::population::defaults::{make_defaults, DefaultsFile, DefaultsOptions};
use crate::population::types::RepresentativeBounds;
use std::path::PathBuf;

/// Arguments of `occufit defaults`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (dataset.json plus one CSV per trial)
    pub dataset: PathBuf,
    /// Folder of the individual fits (default: fits/<dataset folder name>/); fitted first when empty
    #[arg(long)]
    pub fits: Option<PathBuf>,
    /// Output file (default: <fits folder>/defaults.json)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How the types' representatives are chosen (recorded in the file)
    #[arg(long, value_enum, default_value_t = RepresentativeBounds::Extremes)]
    pub bounds: RepresentativeBounds,
    /// Window after onset in s (default: the fits' window, else 1.0 braking / sled_frontal, 2.0 otherwise)
    #[arg(long)]
    pub window_s: Option<f64>,
    /// Random seed of the corridor fits' global search
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Use the structure `occufit compare` chose: its fits (unless --fits) and its template (free parameters fitted to the corridors too)
    #[arg(long, value_name = "DIR", conflicts_with = "model")]
    pub compare: Option<PathBuf>,
    /// Use this structure (a template with extension blocks and `fit.free`) for the sets; --fits should hold fits of it
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// No progress output
    #[arg(long, short)]
    pub quiet: bool,
}

/// A plain-text table of the sets.
pub fn table_text(f: &DefaultsFile) -> String {
    let mut s = format!(
        "{:<8} {:<13} {:<9} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6}  {}\n",
        "type", "method", "plane", "t.kp_lo", "t.kd_lo", "t.kp_hi", "t.kd_hi", "h.kp_hi", "h.kd_hi", "Tr s", "inside", "", "ISO/TS 18571 per channel"
    );
    for set in &f.sets {
        let m = &set.model["controller"];
        let g = |k: usize, n: &str| m["gains"][k][n].as_f64().unwrap_or(f64::NAN);
        let iso: Vec<String> = set.iso18571.iter().map(|(c, r)| format!("{c} {:.3} {}", r.overall, r.grade)).collect();
        s.push_str(&format!(
            "{:<8} {:<13} {:<9} {:>7.1} {:>7.2} {:>7.1} {:>7.2} {:>7.1} {:>7.2} {:>7.3} {:>6.0}% {:>6}  {}\n",
            set.kind.as_str(),
            set.method,
            set.plane.as_str(),
            g(0, "kp_low"),
            g(0, "kd_low"),
            g(0, "kp_high"),
            g(0, "kd_high"),
            g(1, "kp_high"),
            g(1, "kd_high"),
            m["reaction_time_s"].as_f64().unwrap_or(f64::NAN),
            100.0 * set.inside_band_fraction,
            "",
            iso.join("; ")
        ));
    }
    s
}

/// Make the default gain sets of the dataset (fitting the trials first when `--fits` holds no
/// fits), write them atomically to `--out` and print their table to standard error.
///
/// Errors: the dataset's input errors, an invalid `--window-s`, failures of the fits or corridor
/// fits, and I/O errors.
pub fn run(args: Args) -> Result<()> {
    let (f, out) = make(&args, &super::progress::Stderr::new(args.quiet))?;
    eprint!("{}", f.table_text());
    eprintln!("{} default sets written to {}", f.len(), out.display());
    Ok(())
}

/// Make the default gain sets and write them atomically to `--out` (default
/// `<fits folder>/defaults.json`); returns them and the file. The Python module's `defaults`
/// calls this too.
///
/// Errors: those of [`run`].
pub fn make(args: &Args, obs: &dyn crate::observe::Observer) -> Result<(Made, PathBuf)> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    if let Some(w) = args.window_s {
        super::flags::check_window(w)?;
    }
    if let Some(src) = super::flags::combined_source(&ds, &args.dataset, args.fits.as_deref(), args.compare.as_deref())? {
        return make_combined(args, &ds, &src, obs).map(|(f, out)| (Made::Combined(Box::new(f)), out));
    }
    let mut settings = FitSettings { seed: args.seed, ..FitSettings::default() };
    let (structure, chosen_fits) = match (&args.compare, &args.model) {
        (Some(dir), _) => {
            let (fits, template, path) = crate::compare::chosen_structure(dir)?;
            settings_from_template(&template, &path, &mut settings)?;
            (Some(template), Some(fits))
        }
        (None, Some(p)) => {
            let template = ModelFile::load(p)?;
            settings_from_template(&template, p, &mut settings)?;
            (Some(template), None)
        }
        (None, None) => (None, None),
    };
    let fits_dir = args.fits.clone().or(chosen_fits).unwrap_or_else(|| default_fits_dir(&args.dataset));
    let opts = DefaultsOptions { fits_dir: fits_dir.clone(), window_s: args.window_s, bounds: args.bounds, settings, structure };
    let f = make_defaults(&ds, &opts, obs)?;
    let out = args.out.clone().unwrap_or_else(|| fits_dir.join("defaults.json"));
    crate::io::write_json_atomic(&out, &f)?;
    Ok((Made::Planar(Box::new(f)), out))
}

/// What `occufit defaults` made: the planar file, or a combined series' 2.5D one.
#[derive(Debug, Clone, serde::Serialize)]
#[serde(untagged)]
pub enum Made {
    /// Per plane (planar maneuvers, and a combined series' planes-apart fits).
    Planar(Box<DefaultsFile>),
    /// The 2.5D sets of a combined series (`"plane": "combined"`).
    Combined(Box<CombinedDefaultsFile>),
}

impl Made {
    /// The number of sets.
    pub fn len(&self) -> usize {
        match self {
            Made::Planar(f) => f.sets.len(),
            Made::Combined(f) => f.sets.len(),
        }
    }
    /// No set.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The table of the sets.
    pub fn table_text(&self) -> String {
        match self {
            Made::Planar(f) => table_text(f),
            Made::Combined(f) => combined_table_text(f),
        }
    }
}

/// A plain-text table of the 2.5D sets: type, method, Tr, inside-band share, ISO/TS 18571 per
/// channel.
pub fn combined_table_text(f: &CombinedDefaultsFile) -> String {
    let mut s = format!("{:<8} {:<13} {:>9} {:>7}  {}\n", "type", "method", "Tr s", "inside", "ISO/TS 18571 per channel");
    for set in &f.sets {
        let tr = &set.model["controller"]["reaction_time_s"];
        let tr = tr
            .as_f64()
            .map(|t| format!("{t:.3}"))
            .unwrap_or_else(|| format!("{:.3}/{:.3}", tr["sagittal"].as_f64().unwrap_or(f64::NAN), tr["lateral"].as_f64().unwrap_or(f64::NAN)));
        let iso: Vec<String> = set.iso18571.iter().map(|(c, r)| format!("{c} {:.3} {}", r.overall, r.grade)).collect();
        s.push_str(&format!("{:<8} {:<13} {:>9} {:>6.0}%  {}\n", set.kind.as_str(), set.method, tr, 100.0 * set.inside_band_fraction, iso.join("; ")));
    }
    s
}

/// The 2.5D default sets of a combined series from `src`'s fits, written atomically to
/// `--out` (default `<fits folder>/defaults.json`).
fn make_combined(
    args: &Args,
    ds: &crate::data::Dataset,
    src: &super::flags::CombinedSource,
    obs: &dyn crate::observe::Observer,
) -> Result<(CombinedDefaultsFile, PathBuf)> {
    if args.model.is_some() {
        return Err(crate::error::Error::Invalid(
            "--model: the 2.5D default sets of a combined series take the structure of their fits (--compare or --fits)".into(),
        ));
    }
    let fits = crate::population::combined::load_combined_fits(ds, &src.fits_dir)?;
    let opts = CombinedDefaultsOptions {
        fits_dir: src.fits_dir.clone(),
        structure: src.structure(),
        window_s: args.window_s,
        bounds: args.bounds,
        settings: src.settings(&fits, args.seed),
    };
    let f = make_combined_defaults(ds, &opts, obs)?;
    let out = args.out.clone().unwrap_or_else(|| src.fits_dir.join("defaults.json"));
    crate::io::write_json_atomic(&out, &f)?;
    Ok((f, out))
}

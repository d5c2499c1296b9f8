//! Flag groups shared by the subcommands that fit (`occufit fit`, `occufit compare`): parsed here
//! (clap `#[command(flatten)]`), resolved into the library's options by the subcommand's driver.

use crate::error::{Error, Result};
use crate::fit::settings::FitOptions;
use crate::fit::Shard;
use std::path::{Path, PathBuf};

/// The options that change a fit's numbers: window, seed and the search's effort.
#[derive(clap::Args, Debug, Clone)]
pub struct SearchFlags {
    /// Fit window after onset in s (default: 1.0 braking / sled_frontal, 2.0 otherwise)
    #[arg(long)]
    pub window_s: Option<f64>,
    /// Random seed of the global search
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Global search: particles of the swarm (default 64; without the profile: eight swarms of a quarter as many each)
    #[arg(long)]
    pub particles: Option<usize>,
    /// Global search: iterations of the swarm (default 35; without the profile: 3/7 as many per swarm)
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Local polish: number of distinct starts taken from the swarm (distinct in Tr where the cost is profiled; without the profile: from each swarm)
    #[arg(long)]
    pub polish_starts: Option<usize>,
    /// Local polish: iterations (default 100; profiled: Nelder-Mead runs half, then a quarter; otherwise every start's Levenberg-Marquardt evaluates 1/10 as many Jacobians and the three best 3/5 more)
    #[arg(long)]
    pub polish_iterations: Option<u64>,
    /// Scale the template to each trial's subject (mass_kg, height_cm in dataset.json) before fitting
    #[arg(long)]
    pub scale_by_subject: bool,
    /// Fit the recorded belt force (belt_force_kN) as a channel of the cost when the model has a belt (default: the angles only; the belt force is compared with the fit's prediction)
    #[arg(long)]
    pub fit_belt_force: bool,
}

impl SearchFlags {
    /// The library's fit options for these flags.
    pub fn fit_options(&self) -> FitOptions {
        FitOptions {
            window_s: self.window_s,
            seed: self.seed,
            particles: self.particles,
            iterations: self.iterations,
            polish_starts: self.polish_starts,
            polish_iterations: self.polish_iterations,
            fit_belt_force: self.fit_belt_force,
        }
    }
}

/// How a fitting run is carried out: threads, reuse, sharding, progress. None of them changes a
/// number.
#[derive(clap::Args, Debug, Clone)]
pub struct RunFlags {
    /// Worker threads (default: all cores); results do not depend on it
    #[arg(long)]
    pub threads: Option<usize>,
    /// Refit trials whose output is up to date
    #[arg(long)]
    pub force: bool,
    /// Fit only shard K of N of the trials (K/N, 1-based; then `--merge`, see docs/fit.md)
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
    /// Fit nothing: build the summary files from the shards' fit files (all must be up to date)
    #[arg(long, conflicts_with_all = ["shard", "force"])]
    pub merge: bool,
    /// No progress output
    #[arg(long, short)]
    pub quiet: bool,
}

/// A `--window-s` that is positive and finite.
///
/// Errors: any other value, naming the flag and what was expected.
pub fn check_window(w: f64) -> Result<f64> {
    if w.is_finite() && w > 0.0 {
        Ok(w)
    } else {
        Err(Error::Invalid(format!("--window-s {w}; expected a positive number of seconds")))
    }
}

/// Where the 2.5D population steps of a combined series take their fits from.
#[derive(Debug, Clone)]
pub struct CombinedSource {
    /// The folder of the combined fit files.
    pub fits_dir: PathBuf,
    /// The comparison's choice, with `--compare`.
    pub chosen: Option<crate::compare::ChosenCombined>,
}

impl CombinedSource {
    /// The structure's name: the comparison's choice, else the fits folder's name.
    pub fn structure(&self) -> String {
        match &self.chosen {
            Some(c) => c.name.clone(),
            None => self.fits_dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        }
    }

    /// Settings for fits of the structure as `fits` were made: their search bounds, and the
    /// numbers the structure frees (the comparison's mechanisms, else the fits' parameters that
    /// are mechanisms' numbers, with the comparison's bounds).
    pub fn settings(&self, fits: &[crate::fit::combined::CombinedFit], seed: u64) -> crate::fit::FitSettings {
        let free = match &self.chosen {
            Some(c) => c.free.clone(),
            None => fits
                .first()
                .map(|f| {
                    f.record
                        .parameters
                        .iter()
                        .filter_map(|p| {
                            crate::compare::combined::Mech25::ALL
                                .iter()
                                .flat_map(|m| m.freed().iter())
                                .find(|(path, _)| *path == p.name)
                                .map(|(path, b)| crate::fit::free::FreeParam { path: (*path).into(), bounds: *b })
                        })
                        .collect()
                })
                .unwrap_or_default(),
        };
        let mut s = crate::fit::FitSettings { seed, free, ..crate::fit::FitSettings::default() };
        if let Some(f) = fits.first() {
            s.bounds = f.record.bounds;
        }
        s
    }
}

/// Whether `types`, `defaults` and `report` take the 2.5D path: a combined dataset with
/// `--compare` of its comparison (the chosen structure's folder, unless `--fits`), or with a
/// fits folder (`--fits`, else the default) that holds combined fit files. `None`: the planar
/// path (another maneuver, or a combined series' planes-apart fits).
///
/// Errors: `--compare` of a combined comparison for a planar dataset or of a planar one for a
/// combined dataset, a file in the fits folder that is not a combined fit (both named).
pub fn combined_source(ds: &crate::data::Dataset, dataset: &Path, fits: Option<&Path>, compare: Option<&Path>) -> Result<Option<CombinedSource>> {
    let combined = ds.maneuver == crate::data::Maneuver::Combined;
    let file = |c: &Path| if c.is_dir() { c.join("compare.json") } else { c.to_path_buf() };
    if let Some(c) = compare {
        let chosen = crate::compare::chosen_combined(c)?;
        return match (combined, chosen) {
            (true, Some(ch)) => Ok(Some(CombinedSource { fits_dir: fits.map(Path::to_path_buf).unwrap_or_else(|| ch.fits_dir.clone()), chosen: Some(ch) })),
            (false, None) => Ok(None),
            (true, None) => Err(Error::input(crate::error::Diagnostic::new(
                file(c),
                "the comparison of a planar series; this dataset is combined (expected the compare.json `occufit compare` writes for it)",
            ))),
            (false, Some(_)) => Err(Error::input(crate::error::Diagnostic::new(
                file(c),
                format!("the comparison of a combined series; this dataset's maneuver is {}", ds.maneuver.as_str()),
            ))),
        };
    }
    if !combined {
        return Ok(None);
    }
    let dir = fits.map(Path::to_path_buf).unwrap_or_else(|| crate::fit::default_fits_dir(dataset));
    if dir.is_dir() && !crate::fit::combined::read_fits(ds, &dir)?.is_empty() {
        return Ok(Some(CombinedSource { fits_dir: dir, chosen: None }));
    }
    Ok(None)
}

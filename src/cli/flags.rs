//! Flag groups shared by the subcommands that fit (`occufit fit`, `occufit compare`): parsed here
//! (clap `#[command(flatten)]`), resolved into the library's options by the subcommand's driver.

use crate::error::{Error, Result};
use crate::fit::settings::FitOptions;
use crate::fit::Shard;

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

//! The fit settings of `occufit fit` and of an `occufit serve` fit job, built in one place so that
//! both give the same numbers for the same options.

use super::{settings_from_template, FitSettings};
use crate::error::Result;
use crate::modelfile::ModelFile;
use std::path::Path;

/// The options of `occufit fit` (and of a fit job's `settings`) that change the fit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FitOptions {
    /// Fit window after onset, s; `None`: the maneuver's default.
    pub window_s: Option<f64>,
    /// Seed of the global search.
    pub seed: u64,
    /// Particles of the swarm (at least 2); `None`: the default.
    pub particles: Option<usize>,
    /// Iterations of the swarm; `None`: the default.
    pub iterations: Option<u64>,
    /// Distinct local-polish starts (at least 1); `None`: the default.
    pub polish_starts: Option<usize>,
    /// Local-polish iterations ([`super::OptimizerSettings::polish_iterations`]); `None`: the default.
    pub polish_iterations: Option<u64>,
    /// Fit the recorded belt force as a channel of the cost (`--fit-belt-force`); otherwise a
    /// recorded belt force is only compared with the fit's prediction.
    pub fit_belt_force: bool,
}

/// The settings for `opts`: the defaults, the options (particles raised to 2, polish starts to 1),
/// then the template's `fit` block (`bounds`, `channel_weights`, `free`), read as the file `path`.
///
/// Errors: input errors of the template's `fit` block, naming `path` and the field.
pub fn fit_settings(opts: &FitOptions, template: Option<(&ModelFile, &Path)>) -> Result<FitSettings> {
    let mut settings = FitSettings { window_s: opts.window_s, seed: opts.seed, fit_belt_force: opts.fit_belt_force, ..FitSettings::default() };
    let o = &mut settings.optimizer;
    if let Some(v) = opts.particles {
        o.particles = v.max(2);
    }
    if let Some(v) = opts.iterations {
        o.iterations = v;
    }
    if let Some(v) = opts.polish_starts {
        o.polish_starts = v.max(1);
    }
    if let Some(v) = opts.polish_iterations {
        o.polish_iterations = v;
    }
    if let Some((t, p)) = template {
        settings_from_template(t, p, &mut settings)?;
    }
    Ok(settings)
}

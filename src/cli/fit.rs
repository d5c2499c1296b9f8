//! `occufit fit <dataset> [--model TEMPLATE.json] [--out DIR] [--window-s W] [--seed N]
//! [--threads N] [--trials ID,ID] [--force]`.

use crate::error::Result;
use crate::fit::{fit_dataset, RunOptions};
use crate::modelfile::ModelFile;
use std::path::PathBuf;

/// Arguments of `occufit fit`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (dataset.json plus one CSV per trial)
    pub dataset: PathBuf,
    /// Template model file: segments, feedforward and optionally `fit.bounds` / `fit.channel_weights`
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output folder (default: fits/<dataset folder name>/)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Fit window after onset in s (default: 1.0 braking / sled_frontal, 2.0 otherwise)
    #[arg(long)]
    pub window_s: Option<f64>,
    /// Random seed of the global search
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores); results do not depend on it
    #[arg(long)]
    pub threads: Option<usize>,
    /// Fit only these trials (comma separated ids)
    #[arg(long, value_delimiter = ',')]
    pub trials: Option<Vec<String>>,
    /// Refit trials whose output is up to date
    #[arg(long)]
    pub force: bool,
    /// Fit only shard K of N of the trials (K/N, 1-based; for job arrays, see the README)
    #[arg(long, value_name = "K/N")]
    pub shard: Option<crate::fit::Shard>,
    /// Fit nothing: build summary.csv from the shards' fit files (all must be up to date)
    #[arg(long, conflicts_with_all = ["shard", "force"])]
    pub merge: bool,
    /// Global search: particles of the swarm
    #[arg(long)]
    pub particles: Option<usize>,
    /// Global search: iterations of the swarm
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Local polish: number of distinct starts taken from the swarm (distinct in Tr where the cost is profiled)
    #[arg(long)]
    pub polish_starts: Option<usize>,
    /// Local polish: iterations (profiled: Nelder-Mead runs half, then a quarter; otherwise each Levenberg-Marquardt evaluates 2/5 as many Jacobians)
    #[arg(long)]
    pub polish_iterations: Option<u64>,
    /// Scale the template to each trial's subject (mass_kg, height_cm in dataset.json) before fitting
    #[arg(long)]
    pub scale_by_subject: bool,
    /// Warm starts: a folder of earlier fits (e.g. of a simpler structure) whose file of each trial starts the search
    #[arg(long, value_name = "DIR")]
    pub warm_from: Option<PathBuf>,
    /// No progress output
    #[arg(long, short)]
    pub quiet: bool,
}

/// Fit every selected trial of the dataset (or reuse the up-to-date fits in the output folder) and
/// print one summary line (fits, median cost, identified parameters) to standard error.
///
/// Errors: the dataset's and the template's input errors, and the errors of the fits and of
/// writing their files.
pub fn run(args: Args) -> Result<()> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    let template = args.model.as_deref().map(ModelFile::load).transpose()?;
    let fit_opts = crate::fit::settings::FitOptions {
        window_s: args.window_s,
        seed: args.seed,
        particles: args.particles,
        iterations: args.iterations,
        polish_starts: args.polish_starts,
        polish_iterations: args.polish_iterations,
    };
    let mut settings = crate::fit::settings::fit_settings(&fit_opts, template.as_ref().zip(args.model.as_deref()))?;
    settings.scale_by_subject = args.scale_by_subject;
    settings.warm_from = args.warm_from.clone();
    let out_dir = args.out.clone().unwrap_or_else(|| crate::fit::default_fits_dir(&args.dataset));
    let opts = RunOptions {
        out_dir: out_dir.clone(),
        template,
        template_path: args.model.clone(),
        settings,
        threads: args.threads,
        trials: args.trials.clone(),
        force: args.force,
        shard: args.shard,
        merge: args.merge,
    };
    let start = std::time::Instant::now();
    let fits = fit_dataset(&ds, &opts, &super::progress::Stderr::new(args.quiet))?;
    let fitted = fits.iter().filter(|f| !f.reused).count();
    let identified: usize = fits.iter().map(|f| f.record.parameters.iter().filter(|p| p.identified).count()).sum();
    let total: usize = fits.iter().map(|f| f.record.parameters.len()).sum();
    let mut costs: Vec<f64> = fits.iter().map(|f| f.record.cost).collect();
    costs.sort_by(|a, b| a.total_cmp(b));
    let median = costs.get(costs.len() / 2).copied().unwrap_or(f64::NAN);
    eprintln!(
        "{} fits ({} fitted, {} up to date) in {:.2} s; median cost {:.4}; {}/{} parameters identified; results in {}",
        fits.len(),
        fitted,
        fits.len() - fitted,
        start.elapsed().as_secs_f64(),
        median,
        identified,
        total,
        out_dir.display()
    );
    Ok(())
}

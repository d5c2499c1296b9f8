//! `occufit fit <dataset> [--model TEMPLATE.json] [--out DIR] [--trials ID,ID] [search flags]
//! [run flags]` (the flag groups in [`super::flags`]).

use super::flags::{RunFlags, SearchFlags};
use crate::error::Result;
use crate::fit::combined::CombinedFit;
use crate::fit::{fit_dataset, RunOptions, TrialFit};
use crate::modelfile::AnyModel;
use crate::modelfile::ModelFile;
use crate::observe::Observer;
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
    /// Fit only these trials (comma separated ids)
    #[arg(long, value_delimiter = ',')]
    pub trials: Option<Vec<String>>,
    /// Warm starts: a folder of earlier fits (e.g. of a simpler structure) whose file of each trial starts the search
    #[arg(long, value_name = "DIR")]
    pub warm_from: Option<PathBuf>,
    /// A combined (braking and steering) dataset: fit the two planes apart with planar models
    /// (the default fits each trial as one problem with the 2.5D model)
    #[arg(long)]
    pub planes_apart: bool,
    /// The search
    #[command(flatten)]
    pub search: SearchFlags,
    /// The run
    #[command(flatten)]
    pub run: RunFlags,
}

/// Fit every selected trial of the dataset (or reuse the up-to-date fits in the output folder) and
/// print one summary line (fits, median cost, identified parameters) to standard error.
///
/// Errors: the dataset's and the template's input errors, and the errors of the fits and of
/// writing their files.
pub fn run(args: Args) -> Result<()> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    let user = args.model.as_deref().map(crate::modelfile::AnyModel::load).transpose()?;
    let start = std::time::Instant::now();
    let (fits, out_dir) = fit_any(&ds, &args, user, &super::progress::Stderr::new(args.run.quiet))?;
    match &fits {
        Fits::Planar(f) => print_summary(&f.iter().map(|f| (&f.record, f.reused)).collect::<Vec<_>>(), start, &out_dir),
        Fits::Combined(f) => print_summary(&f.iter().map(|f| (&f.record, f.reused)).collect::<Vec<_>>(), start, &out_dir),
    }
    Ok(())
}

/// What a fit run made: planar fits (one per trial and plane) or 2.5D fits (one per trial).
pub enum Fits {
    /// `occufit fit` of a single-plane dataset, or of a combined one with `--planes-apart` or a
    /// planar template.
    Planar(Vec<TrialFit>),
    /// The 2.5D fit of a combined dataset.
    Combined(Vec<CombinedFit>),
}

/// The fits `occufit fit` makes of `ds` with these arguments and the template `user` (read from
/// `args.model`): a combined dataset is fitted with the 2.5D model (the default one, or a
/// combined template) unless `--planes-apart` or a planar template asks for planar fits. Returns
/// them with the output folder. The Python module's `fit` calls this too.
///
/// Errors: a combined template with a single-plane dataset, invalid settings, the fits' errors.
pub fn fit_any(ds: &crate::data::Dataset, args: &Args, user: Option<AnyModel>, obs: &dyn Observer) -> Result<(Fits, PathBuf)> {
    let combined = match &user {
        Some(AnyModel::Combined(c)) => Some(c.clone()),
        Some(AnyModel::Planar(_)) => None,
        None => (ds.maneuver == crate::data::Maneuver::Combined && !args.planes_apart).then(crate::modelfile::CombinedFile::default_model),
    };
    if let Some(template) = combined {
        if ds.maneuver != crate::data::Maneuver::Combined {
            return Err(crate::error::Error::Invalid(format!(
                "--model {}: a combined (2.5D) template needs a combined dataset; {} is {}",
                args.model.as_deref().map(|p| p.display().to_string()).unwrap_or_default(),
                args.dataset.display(),
                ds.maneuver.as_str()
            )));
        }
        let mut opts = run_options_with(args, None)?;
        // A combined template's own `fit` block (bounds, channel weights, freed numbers).
        if let (Some(AnyModel::Combined(_)), Some(path)) = (&user, &args.model) {
            crate::fit::settings_from_combined_template(&template, path, &mut opts.settings)?;
        }
        let fits = crate::fit::combined::fit_dataset(ds, &opts, &template, obs)?;
        return Ok((Fits::Combined(fits), opts.out_dir));
    }
    let template = match user {
        Some(AnyModel::Planar(m)) => Some(m),
        _ => None,
    };
    let opts = run_options_with(args, template)?;
    let fits = fit_dataset(ds, &opts, obs)?;
    Ok((Fits::Planar(fits), opts.out_dir))
}

/// The one summary line of a fit run on standard error.
fn print_summary<P>(fits: &[(&crate::fit::FitRecord<P>, bool)], start: std::time::Instant, out_dir: &std::path::Path) {
    let fitted = fits.iter().filter(|f| !f.1).count();
    let identified: usize = fits.iter().map(|f| f.0.parameters.iter().filter(|p| p.identified).count()).sum();
    let total: usize = fits.iter().map(|f| f.0.parameters.len()).sum();
    let mut costs: Vec<f64> = fits.iter().map(|f| f.0.cost).collect();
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
}

/// The library's options of a fit run with these arguments: the template (`--model`) and the
/// settings it and the search flags make, the output folder (default `fits/<dataset name>/`),
/// the trials and the run flags. The Python module's `fit` calls this too.
///
/// Errors: the template's input errors and invalid settings.
pub fn run_options(args: &Args) -> Result<RunOptions> {
    let template = args.model.as_deref().map(ModelFile::load).transpose()?;
    run_options_with(args, template)
}

/// [`run_options`] with the template already read (`args.model` then only names it in messages).
///
/// Errors: invalid settings in the template's `fit` block.
pub fn run_options_with(args: &Args, template: Option<ModelFile>) -> Result<RunOptions> {
    let mut settings = crate::fit::settings::fit_settings(&args.search.fit_options(), template.as_ref().zip(args.model.as_deref()))?;
    settings.scale_by_subject = args.search.scale_by_subject;
    settings.warm_from = args.warm_from.clone();
    Ok(RunOptions {
        out_dir: args.out.clone().unwrap_or_else(|| crate::fit::default_fits_dir(&args.dataset)),
        template,
        template_path: args.model.clone(),
        settings,
        threads: args.run.threads,
        trials: args.trials.clone(),
        force: args.run.force,
        shard: args.run.shard,
        merge: args.run.merge,
        planes: None,
    })
}

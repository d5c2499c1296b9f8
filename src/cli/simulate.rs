//! `occufit simulate [--model M.json] --pulse P.csv [--out OUT.csv]`.

use crate::error::Result;
use crate::modelfile::ModelFile;
use crate::sim::{simulate, SimOptions};
use std::path::PathBuf;

/// Arguments of `occufit simulate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model file (JSON); default: the built-in model
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Pulse CSV with `time_s` and `accel_x_g`/`accel_y_g` (or `_mps2`) columns
    #[arg(long)]
    pub pulse: PathBuf,
    /// Output CSV (default: standard output)
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Simulate the model (or the built-in sagittal default) under the pulse and write `time_s` and
/// the relative angle of each segment (deg) at the pulse's sample times as CSV to `--out` or
/// standard output.
///
/// Errors: input errors of the model file or the pulse CSV, and I/O errors.
pub fn run(args: Args) -> Result<()> {
    let model = load_model(args.model.as_deref())?;
    let pulse = crate::data::read_pulse(&args.pulse, model.plane)?;
    let trace = simulate(&model, &pulse, &pulse.time_s, &SimOptions::default())?;
    super::emit(args.out.as_deref(), &trace.to_csv())
}

/// The model file at `path`, or the built-in sagittal model (`--model` of simulate and fmu).
///
/// Errors: the model file's input errors.
pub fn load_model(path: Option<&std::path::Path>) -> Result<ModelFile> {
    match path {
        Some(p) => ModelFile::load(p),
        None => Ok(ModelFile::default_for(crate::signal::Plane::Sagittal)),
    }
}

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
    let model = match args.model.as_deref() {
        Some(p) => crate::modelfile::AnyModel::load(p)?,
        None => crate::modelfile::AnyModel::Planar(ModelFile::default_for(crate::signal::Plane::Sagittal)),
    };
    let trace = match &model {
        crate::modelfile::AnyModel::Planar(model) => {
            let pulse = crate::data::read_pulse(&args.pulse, model.plane)?;
            simulate(model, &pulse, &pulse.time_s, &SimOptions::default())?
        }
        crate::modelfile::AnyModel::Combined(model) => {
            let loads = read_loads(&args.pulse)?;
            crate::sim::combined::simulate(model, &loads, &loads.x.time_s, &SimOptions::default())?
        }
    };
    super::emit(args.out.as_deref(), &trace.to_csv())
}

/// Both accelerations of a pulse CSV (`accel_x_g` and `accel_y_g`, or `_mps2`), for a combined
/// model.
///
/// Errors: the pulse CSV's input errors (a missing column named).
pub fn read_loads(path: &std::path::Path) -> Result<crate::signal::Loads> {
    let x = crate::data::read_pulse(path, crate::signal::Plane::Sagittal);
    let y = crate::data::read_pulse(path, crate::signal::Plane::Lateral);
    match (x, y) {
        (Ok(x), Ok(y)) => Ok(crate::signal::Loads { y: crate::signal::Pulse { time_s: y.time_s, a_h_mps2: y.a_h_mps2.iter().map(|a| -a).collect() }, x }),
        (Err(e), Ok(_)) | (Ok(_), Err(e)) => Err(e),
        (Err(crate::error::Error::Input(mut a)), Err(crate::error::Error::Input(b))) => {
            for d in b {
                if !a.iter().any(|x| x.to_string() == d.to_string()) {
                    a.push(d);
                }
            }
            Err(crate::error::Error::Input(a))
        }
        (Err(e), Err(_)) => Err(e),
    }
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

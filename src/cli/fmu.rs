//! `occufit fmu [--model M.json] --kind controller|occupant --out X.fmu`.

use crate::error::Result;
use crate::fmu::{write_fmu, Kind};
use std::path::PathBuf;

/// Arguments of `occufit fmu`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model file (JSON), planar or combined (`"plane": "combined"`), e.g. a fit file; default: the built-in sagittal model
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The component: `controller` (angles and rates in, joint torques out) or `occupant`
    /// (vehicle acceleration in, relative angles out)
    #[arg(long, value_enum)]
    pub kind: Kind,
    /// The FMU file to write
    #[arg(long)]
    pub out: PathBuf,
}

/// Run `occufit fmu`.
pub fn run(args: Args) -> Result<()> {
    let model = match args.model.as_deref() {
        Some(p) => crate::modelfile::AnyModel::load(p)?,
        None => crate::modelfile::AnyModel::Planar(crate::modelfile::ModelFile::default_for(crate::signal::Plane::Sagittal)),
    };
    write_fmu(&model, args.kind, &args.out)?;
    eprintln!("occufit fmu: wrote {} ({} FMU, FMI 2.0 co-simulation, linux64)", args.out.display(), args.kind.as_str());
    Ok(())
}

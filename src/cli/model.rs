//! `occufit model --default [--plane lateral] [--mass-kg M --height-m H]`: print the built-in
//! model file, scaled to a subject; `occufit model --example`: the same with every extension
//! block filled in (`../shared/spec/extensions.md`).

use crate::error::{Error, Result};
use crate::modelfile::ModelFile;
use crate::signal::Plane;

/// Arguments of `occufit model`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print the built-in default model (50th-percentile male, example gains)
    #[arg(long)]
    pub default: bool,
    /// Print the built-in model with every extension block filled in with example values
    /// (passive joints, seat contacts, belt, delay, activation lags, reference weights)
    #[arg(long)]
    pub example: bool,
    /// Scale the model to a subject of this mass (kg; reference 77 kg)
    #[arg(long)]
    pub mass_kg: Option<f64>,
    /// Scale the model to a subject of this height (m; reference 1.75 m)
    #[arg(long)]
    pub height_m: Option<f64>,
    /// Plane of the default model
    #[arg(long, value_enum, default_value = "sagittal")]
    pub plane: PlaneArg,
}

/// Plane of the built-in model, as given on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum PlaneArg {
    /// Sagittal plane: pitch (braking, frontal sled)
    Sagittal,
    /// Lateral plane: roll (lane change, lateral sled)
    Lateral,
    /// Both at once: the 2.5D occupant (braking while steering)
    Combined,
}

impl PlaneArg {
    /// The plane of a planar model (`None` for `combined`).
    pub fn planar(self) -> Option<Plane> {
        match self {
            PlaneArg::Sagittal => Some(Plane::Sagittal),
            PlaneArg::Lateral => Some(Plane::Lateral),
            PlaneArg::Combined => None,
        }
    }
}

/// Print the requested model file (the built-in default, or the example with every extension
/// block; optionally scaled to a subject) as JSON to standard output.
///
/// Errors: `Error::Invalid` without `--default` or `--example`, or with a non-positive size.
pub fn run(args: Args) -> Result<()> {
    if !args.default && !args.example {
        return Err(Error::Invalid("`occufit model` needs --default (print the built-in model) or --example (with every extension block)".into()));
    }
    let size = if args.mass_kg.is_some() || args.height_m.is_some() {
        let mass = args.mass_kg.unwrap_or(crate::modelfile::blocks::REFERENCE_MASS_KG);
        let height = args.height_m.unwrap_or(crate::modelfile::blocks::REFERENCE_HEIGHT_M);
        if !(mass.is_finite() && mass > 0.0) {
            return Err(Error::Invalid(format!("--mass-kg {mass}: expected a positive mass in kg")));
        }
        if !(height.is_finite() && height > 0.0) {
            return Err(Error::Invalid(format!("--height-m {height}: expected a positive height in m")));
        }
        Some((mass, height))
    } else {
        None
    };
    let json = match args.plane.planar() {
        Some(plane) => {
            let mut m = if args.example { crate::modelfile::blocks::example_model(plane) } else { ModelFile::default_for(plane) };
            if let Some((mass, height)) = size {
                m = crate::modelfile::blocks::scale_to_subject(&m, mass, height);
            }
            serde_json::to_string_pretty(&m)
        }
        None => {
            let mut m = if args.example { crate::modelfile::CombinedFile::example_model() } else { crate::modelfile::CombinedFile::default_model() };
            if let Some((mass, height)) = size {
                m = m.scale_to_subject(mass, height);
            }
            serde_json::to_string_pretty(&m)
        }
    };
    let mut s = json.map_err(|e| Error::Invalid(e.to_string()))?;
    s.push('\n');
    super::emit(None, &s)
}

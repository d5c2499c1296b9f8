//! `occufit fmu`: FMI 2.0 co-simulation FMUs of the controller and of the occupant.
//!
//! An FMU is a zip archive with `modelDescription.xml` (written by [`model_description`]),
//! `binaries/linux64/<modelIdentifier>.so` (this crate's own cdylib, `liboccufit.so`, copied:
//! [`find_library`] says where it is looked for), `resources/model.json` (the model file) and
//! `resources/occufit.json` (the kind and the GUID). The FMI functions themselves are in
//! [`capi`], the crate's `unsafe` code (but for the one call of an AVX2 build in
//! `sim::dispatch`); they run the same stepping
//! components as `occufit serve` ([`crate::serve::stepper`]).
//!
//! Variables (value references in this order):
//! - occupant: inputs `accel_x_mps2`, `accel_y_mps2`; outputs the columns of `occufit simulate`
//!   (`<segment>_pitch_deg` or `_roll_deg`, relative angles; `belt_force_kN` with a belt);
//! - controller: inputs `accel_x_mps2`, `accel_y_mps2`, `<segment>_angle_rad` (absolute, from the
//!   vehicle vertical), `<segment>_rate_radps`; outputs `<segment>_joint_torque_nm` (the joint
//!   below that segment, acting on it).
//!
//! A combined (2.5D) model: the occupant's outputs are per segment `<segment>_pitch_deg`,
//! `<segment>_roll_deg` (then `belt_force_kN`); the controller's inputs the coordinates
//! `<segment>_theta_rad` (every segment), `<segment>_psi_rad`, then their rates
//! `<segment>_theta_rate_radps`, `<segment>_psi_rate_radps`, its outputs
//! `<segment>_pitch_joint_torque_nm` (every segment), then `<segment>_roll_joint_torque_nm`.

pub mod capi;

use crate::error::{Error, Result};
use crate::modelfile::AnyModel;
use crate::serve::stepper::{model_hash_any, occupant_from_any, StepOptions};
use crate::serve::stepper_combined::{coordinate_names, rate_names, torque_names};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Which component an FMU holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Angles and rates in, joint torques out.
    Controller,
    /// Vehicle acceleration in, the occupant's relative angles out.
    Occupant,
}

impl Kind {
    /// The kind's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Controller => "controller",
            Kind::Occupant => "occupant",
        }
    }
}

/// Input or output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// Set by the importer.
    Input,
    /// Computed by the FMU.
    Output,
}

/// One FMU variable (all are Real).
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// occufit column name.
    pub name: String,
    /// Input or output.
    pub causality: Causality,
    /// Unit name (defined in `UnitDefinitions`).
    pub unit: &'static str,
    /// Human description.
    pub description: String,
}

/// The controller kind's input that selects the law's left limit (nonzero: [`crate::serve::stepper::Side::Left`]).
pub const LEFT_LIMIT: &str = "left_limit";

/// `resources/occufit.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FmuInfo {
    /// The component.
    pub kind: Kind,
    /// The GUID of the model description.
    pub guid: String,
    /// The model hash (as in the serve handshake).
    pub model_hash: String,
}

/// The variables of an FMU of `kind` for `model`, in value-reference order.
pub fn variables(model: &AnyModel, kind: Kind) -> Result<Vec<Variable>> {
    let inp = |name: String, unit, description: String| Variable { name, causality: Causality::Input, unit, description };
    let out = |name: String, unit, description: String| Variable { name, causality: Causality::Output, unit, description };
    let mut v = vec![
        inp("accel_x_mps2".into(), "m/s2", "vehicle longitudinal acceleration (ISO 8855, braking negative), linear between communication points".into()),
        inp("accel_y_mps2".into(), "m/s2", "vehicle lateral acceleration (to the left positive), linear between communication points".into()),
    ];
    match (kind, model) {
        (Kind::Occupant, _) => {
            let occ = occupant_from_any(model, &StepOptions::default())?;
            let mut columns = occ.columns();
            let belt = match model {
                AnyModel::Planar(m) => m.belt.is_some(),
                AnyModel::Combined(m) => m.belt.is_some(),
            };
            if belt {
                columns.push("belt_force_kN".into());
            }
            for c in columns {
                let (unit, d) = if c.ends_with("_kN") {
                    ("kN", "belt tension")
                } else if matches!(model, AnyModel::Combined(_)) {
                    (
                        "deg",
                        "relative angle: change of the segment axis' angle projected into the vehicle plane (pitch: x-z, roll: y-z) from the initial posture",
                    )
                } else {
                    ("deg", "relative angle: change of the absolute segment angle from the initial posture")
                };
                v.push(out(c, unit, d.into()));
            }
        }
        (Kind::Controller, AnyModel::Combined(m)) => {
            crate::serve::stepper_combined::controller_from_combined(m, &StepOptions::default())?;
            for c in coordinate_names(m) {
                let d = if c.ends_with("_theta_rad") {
                    "absolute pitch theta (combined.md: first about the vehicle y axis, forward positive)"
                } else {
                    "absolute roll psi (combined.md: then about the rotated x axis, to the occupant's right positive)"
                };
                v.push(inp(c, "rad", d.into()));
            }
            for c in rate_names(m) {
                v.push(inp(c, "rad/s", "rate of the coordinate of the same name".into()));
            }
            v.push(left_limit());
            for c in torque_names(m) {
                let d = if c.contains("_pitch_") {
                    "pitch joint torque: the theta rows' generalised torques as the torque of the joint below the segment"
                } else {
                    "roll joint torque: the psi rows' generalised torques as the torque of the joint below the segment"
                };
                v.push(out(c, "N.m", d.into()));
            }
        }
        (Kind::Controller, AnyModel::Planar(model)) => {
            for s in &model.segments {
                v.push(inp(
                    format!("{}_angle_rad", s.name),
                    "rad",
                    format!("absolute angle of segment {} from the vehicle vertical ({} plane sign convention)", s.name, model.plane.as_str()),
                ));
            }
            for s in &model.segments {
                v.push(inp(format!("{}_rate_radps", s.name), "rad/s", format!("angular rate of segment {}", s.name)));
            }
            v.push(left_limit());
            for s in &model.segments {
                v.push(out(
                    format!("{}_joint_torque_nm", s.name),
                    "N.m",
                    format!("torque of the joint below segment {} acting on it (and its opposite on the segment below)", s.name),
                ));
            }
        }
    }
    Ok(v)
}

/// The controller kind's `left_limit` input.
fn left_limit() -> Variable {
    Variable {
        name: LEFT_LIMIT.into(),
        causality: Causality::Input,
        unit: "1",
        description: "0 (start): the torques are the law at the current time; 1: its limit from before it (at the gain switch tp the low gains), for the stage at the end of the importer's step".into(),
    }
}

/// `sagittal`, `lateral` or `combined`.
fn plane_name(model: &AnyModel) -> &'static str {
    match model {
        AnyModel::Planar(m) => m.plane.as_str(),
        AnyModel::Combined(_) => "combined",
    }
}

/// The number of segments of either kind of model.
pub fn segment_count(model: &AnyModel) -> usize {
    match model {
        AnyModel::Planar(m) => m.segments.len(),
        AnyModel::Combined(m) => m.segments.len(),
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('\'', "&apos;")
}

/// The model identifier (a C identifier, the shared library's name): `occufit_<kind>`.
pub fn model_identifier(kind: Kind) -> String {
    format!("occufit_{}", kind.as_str())
}

/// A GUID made from the model hash and the kind (stable for the same model and kind).
pub fn guid(model: &AnyModel, kind: Kind) -> String {
    let h = model_hash_any(model);
    let k = format!("{:016x}", crate::fit::fnv1a(&[h.as_bytes(), kind.as_str().as_bytes(), env!("CARGO_PKG_VERSION").as_bytes()]));
    format!("{{{}-{}-{}-{}-{}}}", &h[..8], &h[8..12], &h[12..16], &k[..4], &k[4..16])
}

/// `modelDescription.xml` (FMI 2.0, co-simulation).
pub fn model_description(model: &AnyModel, kind: Kind) -> Result<String> {
    let vars = variables(model, kind)?;
    let id = model_identifier(kind);
    let mut x = String::new();
    let w = |x: &mut String, s: String| {
        x.push_str(&s);
        x.push('\n');
    };
    w(&mut x, r#"<?xml version="1.0" encoding="UTF-8"?>"#.into());
    w(
        &mut x,
        format!(
            r#"<fmiModelDescription fmiVersion="2.0" modelName="{id}" guid="{}" description="{}" generationTool="occufit {}" variableNamingConvention="flat" numberOfEventIndicators="0">"#,
            guid(model, kind),
            xml_escape(&format!(
                "occufit surrogate occupant {} ({} plane, {} segments, model hash {})",
                kind.as_str(),
                plane_name(model),
                segment_count(model),
                model_hash_any(model)
            )),
            env!("CARGO_PKG_VERSION")
        ),
    );
    w(
        &mut x,
        format!(
            r#"  <CoSimulation modelIdentifier="{id}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="true" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>"#
        ),
    );
    w(&mut x, "  <UnitDefinitions>".into());
    let used: Vec<&str> = {
        let mut u: Vec<&str> = vars.iter().map(|v| v.unit).collect();
        u.sort();
        u.dedup();
        u
    };
    for u in used {
        let base = match u {
            "m/s2" => r#"<BaseUnit m="1" s="-2"/>"#,
            "rad" => r#"<BaseUnit rad="1"/>"#,
            "rad/s" => r#"<BaseUnit rad="1" s="-1"/>"#,
            "deg" => r#"<BaseUnit rad="1" factor="0.017453292519943295"/>"#,
            "N.m" => r#"<BaseUnit kg="1" m="2" s="-2"/>"#,
            "kN" => r#"<BaseUnit kg="1" m="1" s="-2" factor="1000"/>"#,
            "1" => "<BaseUnit/>",
            other => return Err(Error::Invalid(format!("internal: unit {other} has no definition"))),
        };
        w(&mut x, format!(r#"    <Unit name="{u}">{base}</Unit>"#));
    }
    w(&mut x, "  </UnitDefinitions>".into());
    w(&mut x, r#"  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.001"/>"#.into());
    w(&mut x, "  <ModelVariables>".into());
    for (i, v) in vars.iter().enumerate() {
        let (caus, extra) = match v.causality {
            Causality::Input => ("input", r#" start="0""#),
            Causality::Output => ("output", ""),
        };
        w(&mut x, format!(r#"    <!-- index {} -->"#, i + 1));
        w(
            &mut x,
            format!(
                r#"    <ScalarVariable name="{}" valueReference="{i}" description="{}" causality="{caus}" variability="continuous"{}><Real unit="{}"{extra}/></ScalarVariable>"#,
                xml_escape(&v.name),
                xml_escape(&v.description),
                if v.causality == Causality::Output { r#" initial="calculated""# } else { "" },
                v.unit
            ),
        );
    }
    w(&mut x, "  </ModelVariables>".into());
    w(&mut x, "  <ModelStructure>".into());
    let inputs: Vec<String> = vars.iter().enumerate().filter(|(_, v)| v.causality == Causality::Input).map(|(i, _)| (i + 1).to_string()).collect();
    // The controller's torques depend directly on its inputs; the occupant's angles do not (they
    // are states, integrated from the inputs over the step).
    let deps = match kind {
        Kind::Controller => inputs.join(" "),
        Kind::Occupant => String::new(),
    };
    for section in ["Outputs", "InitialUnknowns"] {
        w(&mut x, format!("    <{section}>"));
        for (i, v) in vars.iter().enumerate() {
            if v.causality == Causality::Output {
                let mut line = String::new();
                let _ = write!(line, r#"      <Unknown index="{}" dependencies="{deps}"/>"#, i + 1);
                w(&mut x, line);
            }
        }
        w(&mut x, format!("    </{section}>"));
    }
    w(&mut x, "  </ModelStructure>".into());
    w(&mut x, "</fmiModelDescription>".into());
    Ok(x)
}

/// The library file name the crate builds.
pub const LIBRARY_FILE: &str = "liboccufit.so";

/// Where `occufit fmu` finds the shared library it packs: `$OCCUFIT_FMU_LIBRARY` if set, else
/// `liboccufit.so` next to the running executable (`target/release/occufit` has
/// `target/release/liboccufit.so` beside it after `cargo build --release`), in `deps/` beside it
/// (where `cargo test` leaves the cdylib), in its parent folder, or in `../lib/` (an installed
/// layout); of those that exist, the most recently built.
pub fn find_library() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("OCCUFIT_FMU_LIBRARY") {
        let p = PathBuf::from(p);
        return if p.is_file() { Ok(p) } else { Err(Error::Invalid(format!("OCCUFIT_FMU_LIBRARY={}: no such file", p.display()))) };
    }
    let exe = std::env::current_exe().map_err(|e| Error::Invalid(format!("cannot locate the running executable: {e}")))?;
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let candidates =
        [dir.join(LIBRARY_FILE), dir.join("deps").join(LIBRARY_FILE), dir.join("..").join(LIBRARY_FILE), dir.join("..").join("lib").join(LIBRARY_FILE)];
    let modified = |p: &PathBuf| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    candidates.iter().filter(|p| p.is_file()).max_by_key(|p| modified(p)).cloned().ok_or_else(|| {
        Error::Invalid(format!(
            "the FMU binary {LIBRARY_FILE} was not found (looked in {}); build it with `cargo build --release` (the crate's library is also a cdylib) or point OCCUFIT_FMU_LIBRARY at it",
            candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        ))
    })
}

/// Build the FMU archive in memory.
pub fn build_fmu(model: &AnyModel, kind: Kind, library: &Path) -> Result<Vec<u8>> {
    let md = model_description(model, kind)?;
    let lib = std::fs::read(library).map_err(|e| Error::io(library, e))?;
    let model_json = match model {
        AnyModel::Planar(m) => serde_json::to_string_pretty(m),
        AnyModel::Combined(m) => serde_json::to_string_pretty(m),
    }
    .map_err(|e| Error::Invalid(e.to_string()))?;
    let info = FmuInfo { kind, guid: guid(model, kind), model_hash: model_hash_any(model) };
    let info_json = serde_json::to_string_pretty(&info).map_err(|e| Error::Invalid(e.to_string()))?;
    let mut zw = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let zerr = |e: zip::result::ZipError| Error::Invalid(format!("cannot write the FMU archive: {e}"));
    let files: [(String, &[u8], u32); 4] = [
        ("modelDescription.xml".into(), md.as_bytes(), 0o644),
        (format!("binaries/linux64/{}.so", model_identifier(kind)), &lib, 0o755),
        ("resources/model.json".into(), model_json.as_bytes(), 0o644),
        ("resources/occufit.json".into(), info_json.as_bytes(), 0o644),
    ];
    for (name, bytes, mode) in files {
        zw.start_file(name, opts.unix_permissions(mode)).map_err(zerr)?;
        zw.write_all(bytes).map_err(|e| Error::Invalid(format!("cannot write the FMU archive: {e}")))?;
    }
    Ok(zw.finish().map_err(zerr)?.into_inner())
}

/// `occufit fmu`: write the FMU atomically.
pub fn write_fmu(model: &AnyModel, kind: Kind, out: &Path) -> Result<()> {
    let lib = find_library()?;
    let bytes = build_fmu(model, kind, &lib)?;
    crate::io::write_atomic(out, &bytes)
}

//! The model file: what a user writes and occufit reads and writes (`../shared/spec/model.md`):
//! the plant's segments, an optional internal model, the controller block, and the built-in
//! 50th-percentile-male default. Loading validates every number and names the field of every
//! problem. Both the plant (`model`) and the controller (`control`) are built
//! from it; it depends on neither.

use crate::error::{Diagnostic, Error, Result};
use crate::signal::Plane;
pub use blocks::{scale_to_subject, Activation, Belt, Contact, PassiveJoint, SegmentRef, Subject};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod blocks;
pub mod combined;
pub use combined::CombinedFile;

/// A JSON parse error of a model file as a located diagnostic naming the field; `expected` says
/// what the file should have been.
pub(crate) fn parse_error(e: serde_path_to_error::Error<serde_json::Error>, path: &Path, expected: &str) -> Error {
    let field = e.path().to_string();
    let inner = e.into_inner();
    let mut d = Diagnostic::new(path, format!("{inner}; expected {expected}"));
    if inner.line() > 0 {
        d = d.at(inner.line(), inner.column());
    }
    if field != "." && !field.is_empty() {
        d = d.field(field);
    }
    // serde's own message repeats "at line L column C": strip it, we print it in front.
    let msg = d.message.clone();
    if let Some(pos) = msg.find(" at line ") {
        if let Some(semi) = msg[pos..].find(';') {
            d.message = format!("{}{}", &msg[..pos], &msg[pos + semi..]);
        }
    }
    Error::input(d)
}

/// A planar or a combined (2.5D) model file, as its `plane` says.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyModel {
    /// `"plane": "sagittal"` or `"lateral"`.
    Planar(ModelFile),
    /// `"plane": "combined"`.
    Combined(CombinedFile),
}

impl AnyModel {
    /// Parse and validate a model file of either kind.
    pub fn from_json_str(text: &str, path: &Path) -> Result<AnyModel> {
        let combined = serde_json::from_str::<serde_json::Value>(text).ok().is_some_and(|v| v.get("plane").and_then(|p| p.as_str()) == Some("combined"));
        if combined {
            CombinedFile::from_json_str(text, path).map(AnyModel::Combined)
        } else {
            ModelFile::from_json_str(text, path).map(AnyModel::Planar)
        }
    }
    /// Read, parse and validate a model file of either kind.
    pub fn load(path: &Path) -> Result<AnyModel> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json_str(&text, path)
    }
}

/// The largest chain the simulator is compiled for.
pub const MAX_SEGMENTS: usize = 8;

/// One rigid segment of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Segment name (used in column names such as `torso_pitch_deg`).
    pub name: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Joint-to-joint length.
    pub length_m: f64,
    /// Centre-of-mass distance from the segment's lower joint, on its axis.
    pub com_m: f64,
    /// Moment of inertia about the segment's own centre of mass, for the plane's axis.
    pub inertia_kgm2: f64,
    /// Absolute angle from the vehicle vertical at the first sample time (positive as the plane
    /// defines it).
    pub initial_angle_deg: f64,
}

/// A segment of the controller's internal model (its initial angle, if given, is ignored: the
/// demand posture is always the plant's initial posture).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InternalSegment {
    /// Segment name (used in column names such as `torso_pitch_deg`).
    pub name: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Joint-to-joint length, m.
    pub length_m: f64,
    /// Centre-of-mass distance from the lower joint, m.
    pub com_m: f64,
    /// Moment of inertia about the centre of mass, kg m^2.
    pub inertia_kgm2: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// Ignored: the demand posture is the plant's initial posture.
    pub initial_angle_deg: Option<f64>,
}

impl From<&Segment> for InternalSegment {
    fn from(s: &Segment) -> Self {
        InternalSegment {
            name: s.name.clone(),
            mass_kg: s.mass_kg,
            length_m: s.length_m,
            com_m: s.com_m,
            inertia_kgm2: s.inertia_kgm2,
            initial_angle_deg: None,
        }
    }
}

fn default_gravity() -> f64 {
    9.81
}

/// A model file: plant, optional internal model, controller, and (from `occufit fit`) a `fit`
/// block with the fit's results, which the simulator ignores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// The plane the model lives in.
    pub plane: Plane,
    #[serde(default = "default_gravity")]
    /// Gravity, m/s^2.
    pub gravity_mps2: f64,
    /// The plant's segments, base first.
    pub segments: Vec<Segment>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// The controller's internal model (absent: equal to the plant).
    pub internal_segments: Option<Vec<InternalSegment>>,
    /// The controller block.
    pub controller: ControllerSpec,
    /// Passive joints (`extensions.md`); absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passive: Option<Vec<PassiveJoint>>,
    /// Contacts with the seat and its supports; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<Vec<Contact>>,
    /// A shoulder belt; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt: Option<Belt>,
    /// For whom the numbers are (a record; the simulator does not scale again).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subject: Option<Subject>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// Results of `occufit fit` (ignored by the simulator).
    pub fit: Option<serde_json::Value>,
}

/// Example gains of the built-in model, per segment (torso, head): documented in docs/model.md.
pub const DEFAULT_GAINS: [Gains; 2] =
    [Gains { kp_low: 30.0, kd_low: 8.0, kp_high: 80.0, kd_high: 15.0 }, Gains { kp_low: 40.0, kd_low: 6.0, kp_high: 100.0, kd_high: 15.0 }];
/// Example reaction time of the built-in model.
pub const DEFAULT_REACTION_TIME_S: f64 = 0.10;

impl ModelFile {
    /// The built-in two-segment 50th-percentile-male model (spec table), with example gains.
    pub fn default_for(plane: Plane) -> ModelFile {
        let (jt, jh, at, ah) = match plane {
            Plane::Sagittal => (0.55, 0.050, -15.0, -10.0),
            Plane::Lateral => (0.45, 0.045, 0.0, 0.0),
        };
        ModelFile {
            plane,
            gravity_mps2: 9.81,
            segments: vec![
                Segment { name: "torso".into(), mass_kg: 31.72, length_m: 0.40, com_m: 0.20, inertia_kgm2: jt, initial_angle_deg: at },
                Segment { name: "head".into(), mass_kg: 7.60, length_m: 0.25, com_m: 0.14, inertia_kgm2: jh, initial_angle_deg: ah },
            ],
            internal_segments: None,
            controller: ControllerSpec {
                feedforward: Feedforward::Perceived,
                reaction_time_s: DEFAULT_REACTION_TIME_S,
                onset_s: None,
                gains: DEFAULT_GAINS.to_vec(),
                neural_delay_s: None,
                activation: None,
                reference_weights: None,
            },
            passive: None,
            contacts: None,
            belt: None,
            subject: None,
            fit: None,
        }
    }

    /// Parse and validate a model file's text; `path` names it in messages.
    pub fn from_json_str(text: &str, path: &Path) -> Result<ModelFile> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let m: ModelFile = serde_path_to_error::deserialize(de).map_err(|e| parse_error(e, path, "a model file as documented by `occufit model --default`"))?;
        m.validate(path)?;
        Ok(m)
    }

    /// Read, parse and validate a model file.
    pub fn load(path: &Path) -> Result<ModelFile> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json_str(&text, path)
    }

    /// Check the physical and structural constraints; every violation is reported.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let mut errs = Vec::new();
        let n = self.segments.len();
        if n == 0 {
            errs.push(Diagnostic::new(path, "no segments; expected at least one").field("segments"));
        }
        if n > MAX_SEGMENTS {
            errs.push(Diagnostic::new(path, format!("{n} segments; occufit supports 1 to {MAX_SEGMENTS}")).field("segments"));
        }
        if !(self.gravity_mps2.is_finite() && self.gravity_mps2 >= 0.0) {
            errs.push(Diagnostic::new(path, format!("{} is not a non-negative number", self.gravity_mps2)).field("gravity_mps2"));
        }
        let mut check_seg = |prefix: &str, i: usize, name: &str, m: f64, l: f64, s: f64, j: f64| {
            let f = |x: &str| format!("{prefix}[{i}].{x}");
            if name.trim().is_empty() {
                errs.push(Diagnostic::new(path, "empty segment name; expected a name such as \"torso\"").field(f("name")));
            }
            if !(m.is_finite() && m > 0.0) {
                errs.push(Diagnostic::new(path, format!("{m} kg; expected a positive mass")).field(f("mass_kg")));
            }
            if !(l.is_finite() && l > 0.0) {
                errs.push(Diagnostic::new(path, format!("{l} m; expected a positive length")).field(f("length_m")));
            }
            if l.is_finite() && l > 0.0 && !(s.is_finite() && s >= 0.0 && s <= l) {
                errs.push(
                    Diagnostic::new(path, format!("{s} m is outside the segment; expected a centre of mass between 0 and length_m = {l} m")).field(f("com_m")),
                );
            }
            if !(j.is_finite() && j >= 0.0) {
                errs.push(Diagnostic::new(path, format!("{j} kg m^2; expected a non-negative moment of inertia")).field(f("inertia_kgm2")));
            }
        };
        for (i, s) in self.segments.iter().enumerate() {
            check_seg("segments", i, &s.name, s.mass_kg, s.length_m, s.com_m, s.inertia_kgm2);
        }
        if let Some(int) = &self.internal_segments {
            for (i, s) in int.iter().enumerate() {
                check_seg("internal_segments", i, &s.name, s.mass_kg, s.length_m, s.com_m, s.inertia_kgm2);
            }
        }
        for (i, s) in self.segments.iter().enumerate() {
            if !(s.initial_angle_deg.is_finite() && s.initial_angle_deg.abs() < 180.0) {
                errs.push(
                    Diagnostic::new(path, format!("{} deg; expected an angle between -180 and 180", s.initial_angle_deg))
                        .field(format!("segments[{i}].initial_angle_deg")),
                );
            }
        }
        if let Some(int) = &self.internal_segments {
            if int.len() != n {
                errs.push(Diagnostic::new(path, format!("{} internal segments; expected {n}, one per segment", int.len())).field("internal_segments"));
            }
        }
        for (i, a) in self.segments.iter().enumerate() {
            if self.segments[..i].iter().any(|b| b.name == a.name) {
                errs.push(Diagnostic::new(path, format!("duplicate segment name \"{}\"; expected unique names", a.name)).field(format!("segments[{i}].name")));
            }
        }
        self.controller.validate(path, n, &mut errs);
        crate::modelfile::blocks::validate(self, path, &mut errs);
        if errs.is_empty() {
            Ok(())
        } else {
            Err(Error::Input(errs))
        }
    }

    /// The controller's internal model segments (the plant's when none are given).
    pub fn internal(&self) -> Vec<InternalSegment> {
        match &self.internal_segments {
            Some(v) => v.clone(),
            None => self.segments.iter().map(InternalSegment::from).collect(),
        }
    }

    /// The model without its inert blocks: passive joints whose three coefficients are 0,
    /// contacts and a belt whose stiffness and damping are 0 (they exert no force or torque at
    /// any state), and lags of 0 s. What is left moves exactly as the whole model does, and a
    /// model whose blocks are all inert is the base model, on the base model's path (so that a
    /// structure with its added mechanisms at their no-effect values gives its parent's numbers
    /// bit for bit, which the exact nesting of `occufit compare` rests on).
    pub fn without_inert_blocks(&self) -> ModelFile {
        let mut m = self.clone();
        if let Some(p) = &mut m.passive {
            p.retain(|j| j.stiffness_nm_per_rad != 0.0 || j.cubic_nm_per_rad3 != 0.0 || j.damping_nms_per_rad != 0.0);
            if p.is_empty() {
                m.passive = None;
            }
        }
        if let Some(c) = &mut m.contacts {
            c.retain(|c| c.stiffness_n_per_m != 0.0 || c.damping_ns_per_m != 0.0);
            if c.is_empty() {
                m.contacts = None;
            }
        }
        if m.belt.as_ref().is_some_and(|b| b.stiffness_n_per_m == 0.0 && b.damping_ns_per_m == 0.0) {
            m.belt = None;
        }
        if m.controller.activation.is_some_and(|a| a.lags().is_empty()) {
            m.controller.activation = None;
        }
        m
    }

    /// Whether any extension block is active (`extensions.md`): passive joints, contacts, a
    /// belt, a neural delay, an activation lag or a non-zero reference weight. Any of them makes
    /// the closed loop differ from the base model's, so the simulator takes its general path.
    /// (`subject` is a record only and changes nothing.)
    pub fn has_extensions(&self) -> bool {
        let c = &self.controller;
        self.passive.as_ref().is_some_and(|v| !v.is_empty())
            || self.contacts.as_ref().is_some_and(|v| !v.is_empty())
            || self.belt.is_some()
            || c.neural_delay_s.is_some_and(|d| d > 0.0)
            || c.activation.is_some_and(|a| !a.lags().is_empty())
            || c.reference_weights.as_ref().is_some_and(|w| w.iter().any(|&x| x != 0.0))
    }

    /// Output column names, one per segment (`torso_pitch_deg`, ...).
    pub fn angle_columns(&self) -> Vec<String> {
        self.segments.iter().map(|s| self.plane.angle_column(&s.name)).collect()
    }
}

/// How the controller perceives the maneuver after `tp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feedforward {
    /// `a^(t) = a_h(t)` from `tp` on.
    #[default]
    Perceived,
    /// `a^(t) = a_h(t - Tr)` from `tp` on.
    Delayed,
    /// `a^ = 0` throughout: feedback with gravity compensation only.
    None,
}

impl Feedforward {
    /// The model-file spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Feedforward::Perceived => "perceived",
            Feedforward::Delayed => "delayed",
            Feedforward::None => "none",
        }
    }
}

/// One segment's gains: `kp` in 1/s^2, `kd` in 1/s, before (`low`) and after (`high`) `tp`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Proportional gains before `tp`, 1/s^2.
    pub kp_low: f64,
    /// Derivative gains before `tp`, 1/s.
    pub kd_low: f64,
    /// Proportional gains from `tp` on, 1/s^2.
    pub kp_high: f64,
    /// Derivative gains from `tp` on, 1/s.
    pub kd_high: f64,
}

/// The `controller` block of a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    #[serde(default)]
    /// How the maneuver is perceived after `tp`.
    pub feedforward: Feedforward,
    /// Reaction time `Tr`, s.
    pub reaction_time_s: f64,
    /// Maneuver onset; when absent it is detected from the pulse as the spec says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onset_s: Option<f64>,
    /// One entry per segment, base first.
    pub gains: Vec<Gains>,
    /// Neural delay of the sensed state, s (`extensions.md`); absent = 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neural_delay_s: Option<f64>,
    /// Activation lags between command and joint torque; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activation: Option<Activation>,
    /// What each segment holds: one weight per segment in [0, 1], the first 0; absent = all 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_weights: Option<Vec<f64>>,
}

impl ControllerSpec {
    pub(crate) fn validate(&self, path: &Path, n_segments: usize, errs: &mut Vec<Diagnostic>) {
        if !(self.reaction_time_s.is_finite() && self.reaction_time_s >= 0.0) {
            errs.push(Diagnostic::new(path, format!("{} s; expected a non-negative reaction time", self.reaction_time_s)).field("controller.reaction_time_s"));
        }
        if let Some(t) = self.onset_s {
            if !t.is_finite() {
                errs.push(Diagnostic::new(path, "expected a finite onset time in s").field("controller.onset_s"));
            }
        }
        if self.gains.len() != n_segments {
            errs.push(Diagnostic::new(path, format!("{} gain sets; expected {n_segments}, one per segment", self.gains.len())).field("controller.gains"));
        }
        for (i, g) in self.gains.iter().enumerate() {
            for (name, v) in [("kp_low", g.kp_low), ("kd_low", g.kd_low), ("kp_high", g.kp_high), ("kd_high", g.kd_high)] {
                if !(v.is_finite() && v >= 0.0) {
                    errs.push(Diagnostic::new(path, format!("{v}; expected a non-negative gain")).field(format!("controller.gains[{i}].{name}")));
                }
            }
        }
    }
}

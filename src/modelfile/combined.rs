//! The 2.5D model file (`"plane": "combined"`, `../shared/spec/combined.md`): segments with
//! inertias about three axes and pitch and roll initial angles, gains per plane, one reaction
//! time or one per plane, the `coupled` or `planar` internal model, and every extension block in
//! its 2.5D form (passive joints per plane, contacts with a 3D direction, a belt with a 3D
//! anchor). Loading validates every number and names the field of every problem; the file is
//! written back in one canonical spelling (inertias and initial angles as objects).

use crate::error::{Diagnostic, Error, Result};
use crate::modelfile::{Activation, Feedforward, Gains, SegmentRef, Subject, MAX_SEGMENTS};
use crate::signal::Plane;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `plane` tag of a combined file: exactly `"combined"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CombinedTag {
    /// `"combined"`.
    #[default]
    Combined,
}

/// Inertias about the segment's own three axes, kg m^2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inertia3 {
    /// About the segment's y axis (`model.md`'s sagittal inertia).
    pub sagittal: f64,
    /// About its x axis (the lateral one).
    pub lateral: f64,
    /// About its long axis (default torso 0.30, head 0.035).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axial: Option<f64>,
}

/// Initial absolute angles, deg.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PitchRoll {
    /// Pitch `theta`, forward positive (default as `model.md`'s sagittal table).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch: Option<f64>,
    /// Roll `psi`, to the occupant's right positive (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roll: Option<f64>,
}

/// One segment of a combined plant (or of its internal model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment25 {
    /// Segment name (column names `<name>_pitch_deg`, `<name>_roll_deg`).
    pub name: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Joint-to-joint length, m.
    pub length_m: f64,
    /// Centre-of-mass distance from the lower joint on the axis, m.
    pub com_m: f64,
    /// Inertias about the centre of mass (or the three keys below).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_kgm2: Option<Inertia3>,
    /// Sagittal inertia, kg m^2 (alternative spelling).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_sagittal_kgm2: Option<f64>,
    /// Lateral inertia, kg m^2 (alternative spelling).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_lateral_kgm2: Option<f64>,
    /// Axial inertia, kg m^2 (alternative spelling).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_axial_kgm2: Option<f64>,
    /// Initial angles (ignored in `internal_segments`: the demand is the plant's posture).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_angle_deg: Option<PitchRoll>,
}

/// Default axial inertia of a segment named `name` (combined.md: torso 0.30, head 0.035 kg m^2,
/// of the order of standard radii of gyration about the long axis).
pub fn default_axial_inertia(name: &str) -> Option<f64> {
    match name {
        "torso" => Some(0.30),
        "head" => Some(0.035),
        _ => None,
    }
}

/// Default initial pitch of a segment named `name`, deg (`model.md`'s sagittal table).
pub fn default_pitch_deg(name: &str) -> f64 {
    match name {
        "torso" => -15.0,
        "head" => -10.0,
        _ => 0.0,
    }
}

impl Segment25 {
    /// `(sagittal, lateral, axial)` inertias (validated: all present).
    pub fn inertias(&self) -> [f64; 3] {
        let i = self.inertia_kgm2.as_ref();
        let sag = i.map(|x| x.sagittal).or(self.inertia_sagittal_kgm2).unwrap_or(f64::NAN);
        let lat = i.map(|x| x.lateral).or(self.inertia_lateral_kgm2).unwrap_or(f64::NAN);
        let ax = i.and_then(|x| x.axial).or(self.inertia_axial_kgm2).or_else(|| default_axial_inertia(&self.name)).unwrap_or(f64::NAN);
        [sag, lat, ax]
    }
    /// Initial `(pitch, roll)`, deg, defaults filled in.
    pub fn initial_deg(&self) -> [f64; 2] {
        let a = self.initial_angle_deg.unwrap_or(PitchRoll { pitch: None, roll: None });
        [a.pitch.unwrap_or_else(|| default_pitch_deg(&self.name)), a.roll.unwrap_or(0.0)]
    }
    /// The segment in the canonical spelling (inertias and angles as objects, defaults written).
    fn canonical(&self, angles: bool) -> Segment25 {
        let [sagittal, lateral, axial] = self.inertias();
        let [pitch, roll] = self.initial_deg();
        Segment25 {
            name: self.name.clone(),
            mass_kg: self.mass_kg,
            length_m: self.length_m,
            com_m: self.com_m,
            inertia_kgm2: Some(Inertia3 { sagittal, lateral, axial: Some(axial) }),
            inertia_sagittal_kgm2: None,
            inertia_lateral_kgm2: None,
            inertia_axial_kgm2: None,
            initial_angle_deg: angles.then_some(PitchRoll { pitch: Some(pitch), roll: Some(roll) }),
        }
    }
}

/// One reaction time, or one per plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ReactionTime {
    /// Both planes.
    Both(f64),
    /// Per plane.
    PerPlane {
        /// The `theta` rows' `Tr`, s.
        sagittal: f64,
        /// The `psi` rows' `Tr`, s.
        lateral: f64,
    },
}

impl ReactionTime {
    /// `[sagittal, lateral]`, s.
    pub fn per_plane(self) -> [f64; 2] {
        match self {
            ReactionTime::Both(t) => [t, t],
            ReactionTime::PerPlane { sagittal, lateral } => [sagittal, lateral],
        }
    }
}

/// Gains per plane, one set per segment in each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneGains {
    /// The `theta` rows.
    pub sagittal: Vec<Gains>,
    /// The `psi` rows.
    pub lateral: Vec<Gains>,
}

/// Which internal model the controller computes its torques with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InternalModel {
    /// The 2.5D internal model: `E = M^ v + b^ - Q^_field(q, a^)`.
    #[default]
    Coupled,
    /// The thesis' superposition of a sagittal and a lateral planar controller.
    Planar,
}

impl InternalModel {
    /// The model-file spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            InternalModel::Coupled => "coupled",
            InternalModel::Planar => "planar",
        }
    }
}

/// The controller block of a combined file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Controller25 {
    /// How the maneuver is perceived after `tp`.
    #[serde(default)]
    pub feedforward: Feedforward,
    /// `Tr`: one number, or `{"sagittal": .., "lateral": ..}`.
    pub reaction_time_s: ReactionTime,
    /// Maneuver onset; absent: detected on `max(|a_x|, |a_y|)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onset_s: Option<f64>,
    /// Gains per plane.
    pub gains: PlaneGains,
    /// `coupled` (default) or `planar`.
    #[serde(default)]
    pub internal_model: InternalModel,
    /// Neural delay of the sensed state, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neural_delay_s: Option<f64>,
    /// Activation lags, applied coordinate by coordinate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activation: Option<Activation>,
    /// Reference weights per segment, the same in both planes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_weights: Option<Vec<f64>>,
}

/// A passive joint in one plane or both.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Passive25 {
    /// The segment above the joint.
    pub joint: SegmentRef,
    /// The plane it acts in; absent: both, with the same numbers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane: Option<Plane>,
    /// Linear stiffness, N m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Cubic stiffness, N m/rad^3.
    #[serde(default)]
    pub cubic_nm_per_rad3: f64,
    /// Damping, N m s/rad.
    #[serde(default)]
    pub damping_nms_per_rad: f64,
}

/// A plane wall fixed in the vehicle, with a 3D direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Contact25 {
    /// A name for messages and fit paths.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The segment carrying the contact point.
    pub segment: SegmentRef,
    /// Along the segment's axis from its lower joint, m.
    pub at_m: f64,
    /// Same as `offset_x_m` (a file may not give both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<f64>,
    /// Along the segment's own x axis (forward), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_x_m: Option<f64>,
    /// Along the segment's own y axis (to the occupant's left), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_y_m: Option<f64>,
    /// Direction from the body into the wall, `[x, y, z]` (normalised on reading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toward: Option<Vec<f64>>,
    /// Refused in a combined file (read only to say so).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toward_deg: Option<f64>,
    /// Clearance in the initial posture, m.
    #[serde(default)]
    pub gap_m: f64,
    /// Stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Damping, N s/m.
    #[serde(default)]
    pub damping_ns_per_m: f64,
}

/// The shoulder belt with a 3D anchor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Belt25 {
    /// The segment carrying the belt point.
    pub segment: SegmentRef,
    /// Along the axis, m.
    pub at_m: f64,
    /// Same as `offset_x_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<f64>,
    /// Along the segment's x axis, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_x_m: Option<f64>,
    /// Along the segment's y axis, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_y_m: Option<f64>,
    /// The D-ring `[x, y, z]` from the L4/L5 joint, m: exactly three numbers.
    pub anchor_m: Vec<f64>,
    /// Stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Damping on `L'`, N s/m.
    #[serde(default)]
    pub damping_ns_per_m: f64,
    /// Slack in the initial posture, m.
    #[serde(default)]
    pub slack_m: f64,
    /// Retraction table `[time s, m]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub retraction_m: Vec<Vec<f64>>,
}

/// `(offset_x, offset_y)` of a contact or belt point (validated).
pub fn offsets(offset_m: Option<f64>, x: Option<f64>, y: Option<f64>) -> [f64; 2] {
    [x.or(offset_m).unwrap_or(0.0), y.unwrap_or(0.0)]
}

fn default_gravity() -> f64 {
    9.81
}

/// A `"plane": "combined"` model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CombinedFile {
    /// `"combined"`.
    pub plane: CombinedTag,
    /// Gravity, m/s^2.
    #[serde(default = "default_gravity")]
    pub gravity_mps2: f64,
    /// The plant's segments, base first.
    pub segments: Vec<Segment25>,
    /// The controller's internal model (absent: the plant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub internal_segments: Option<Vec<Segment25>>,
    /// The controller block.
    pub controller: Controller25,
    /// Passive joints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passive: Option<Vec<Passive25>>,
    /// Contacts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<Vec<Contact25>>,
    /// The belt.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt: Option<Belt25>,
    /// For whom the numbers are (a record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subject: Option<Subject>,
    /// Results of `occufit fit` (ignored by the simulator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<serde_json::Value>,
}

fn nonneg(v: f64) -> bool {
    v.is_finite() && v >= 0.0
}

impl CombinedFile {
    /// The built-in two-segment 2.5D model: `model.md`'s segments with both inertias, the axial
    /// defaults, pitch -15/-10 deg and roll 0, the planar default gains in both planes.
    pub fn default_model() -> CombinedFile {
        let sag = crate::modelfile::ModelFile::default_for(Plane::Sagittal);
        let lat = crate::modelfile::ModelFile::default_for(Plane::Lateral);
        let segments = sag
            .segments
            .iter()
            .zip(&lat.segments)
            .map(|(s, l)| Segment25 {
                name: s.name.clone(),
                mass_kg: s.mass_kg,
                length_m: s.length_m,
                com_m: s.com_m,
                inertia_kgm2: Some(Inertia3 { sagittal: s.inertia_kgm2, lateral: l.inertia_kgm2, axial: default_axial_inertia(&s.name) }),
                inertia_sagittal_kgm2: None,
                inertia_lateral_kgm2: None,
                inertia_axial_kgm2: None,
                initial_angle_deg: Some(PitchRoll { pitch: Some(s.initial_angle_deg), roll: Some(0.0) }),
            })
            .collect();
        CombinedFile {
            plane: CombinedTag::Combined,
            gravity_mps2: sag.gravity_mps2,
            segments,
            internal_segments: None,
            controller: Controller25 {
                feedforward: Feedforward::Perceived,
                reaction_time_s: ReactionTime::Both(sag.controller.reaction_time_s),
                onset_s: None,
                gains: PlaneGains { sagittal: sag.controller.gains.clone(), lateral: lat.controller.gains.clone() },
                internal_model: InternalModel::Coupled,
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

    /// The built-in model with every block in its 2.5D form (`occufit model --example --plane
    /// combined`): the planar example's passive joints (both planes), a backrest and the two
    /// lateral bolsters of series B, a shoulder belt over the right shoulder, delay, lags and
    /// reference weights.
    pub fn example_model() -> CombinedFile {
        let mut m = Self::default_model();
        m.passive = Some(vec![
            Passive25 {
                joint: SegmentRef::Name("torso".into()),
                plane: None,
                stiffness_nm_per_rad: 150.0,
                cubic_nm_per_rad3: 400.0,
                damping_nms_per_rad: 10.0,
            },
            Passive25 { joint: SegmentRef::Name("head".into()), plane: None, stiffness_nm_per_rad: 10.0, cubic_nm_per_rad3: 30.0, damping_nms_per_rad: 0.5 },
        ]);
        let wall = |name: &str, oy: f64, toward: [f64; 3], gap: f64, k: f64, c: f64, at: f64, ox: f64| Contact25 {
            name: Some(name.into()),
            segment: SegmentRef::Name("torso".into()),
            at_m: at,
            offset_m: None,
            offset_x_m: Some(ox),
            offset_y_m: Some(oy),
            toward: Some(toward.to_vec()),
            toward_deg: None,
            gap_m: gap,
            stiffness_n_per_m: k,
            damping_ns_per_m: c,
        };
        m.contacts = Some(vec![
            wall("backrest", 0.0, [-1.0, 0.0, 0.0], 0.0, 20000.0, 400.0, 0.30, -0.10),
            wall("bolster_left", 0.17, [0.0, 1.0, 0.0], 0.01, 15000.0, 300.0, 0.25, 0.0),
            wall("bolster_right", -0.17, [0.0, -1.0, 0.0], 0.01, 15000.0, 300.0, 0.25, 0.0),
        ]);
        m.belt = Some(Belt25 {
            segment: SegmentRef::Name("torso".into()),
            at_m: 0.38,
            offset_m: None,
            offset_x_m: Some(0.10),
            offset_y_m: Some(-0.08),
            anchor_m: vec![-0.20, -0.15, 0.55],
            stiffness_n_per_m: 30000.0,
            damping_ns_per_m: 500.0,
            slack_m: 0.01,
            retraction_m: vec![vec![0.03, 0.0], vec![0.06, 0.02]],
        });
        m.controller.neural_delay_s = Some(0.02);
        m.controller.activation = Some(Activation { excitation_tau_s: 0.01, activation_tau_s: 0.04 });
        m.controller.reference_weights = Some(vec![0.0, 0.4]);
        m
    }

    /// Parse and validate a combined file's text; `path` names it in messages.
    pub fn from_json_str(text: &str, path: &Path) -> Result<CombinedFile> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let m: CombinedFile = serde_path_to_error::deserialize(de)
            .map_err(|e| crate::modelfile::parse_error(e, path, "a combined model file as documented by `occufit model --default --plane combined`"))?;
        m.validate(path)?;
        Ok(m.canonical())
    }

    /// The file in its canonical spelling: inertias and initial angles as objects with every
    /// default written, `offset_m` as `offset_x_m`, `toward` normalised.
    pub fn canonical(&self) -> CombinedFile {
        let mut m = self.clone();
        m.segments = self.segments.iter().map(|s| s.canonical(true)).collect();
        m.internal_segments = self.internal_segments.as_ref().map(|v| v.iter().map(|s| s.canonical(false)).collect());
        if let Some(cs) = &mut m.contacts {
            for c in cs {
                let [x, y] = offsets(c.offset_m, c.offset_x_m, c.offset_y_m);
                (c.offset_m, c.offset_x_m, c.offset_y_m) = (None, Some(x), Some(y));
                if let Some(t) = &mut c.toward {
                    let n = t.iter().map(|v| v * v).sum::<f64>().sqrt();
                    t.iter_mut().for_each(|v| *v /= n);
                }
            }
        }
        if let Some(b) = &mut m.belt {
            let [x, y] = offsets(b.offset_m, b.offset_x_m, b.offset_y_m);
            (b.offset_m, b.offset_x_m, b.offset_y_m) = (None, Some(x), Some(y));
        }
        m
    }

    /// Segment names, base first.
    pub fn names(&self) -> Vec<&str> {
        self.segments.iter().map(|s| s.name.as_str()).collect()
    }

    /// Output column names: per segment `<name>_pitch_deg`, `<name>_roll_deg`.
    pub fn angle_columns(&self) -> Vec<String> {
        self.segments.iter().flat_map(|s| [Plane::Sagittal.angle_column(&s.name), Plane::Lateral.angle_column(&s.name)]).collect()
    }

    /// Whether the internal model equals the plant (absent, or the same numbers).
    pub fn perfect_internal(&self) -> bool {
        match &self.internal_segments {
            None => true,
            Some(int) => {
                int.len() == self.segments.len()
                    && self
                        .segments
                        .iter()
                        .zip(int)
                        .all(|(s, i)| s.mass_kg == i.mass_kg && s.length_m == i.length_m && s.com_m == i.com_m && s.inertias() == i.inertias())
            }
        }
    }

    /// The model without inert blocks (zero stiffness and damping, lags of 0 s).
    pub fn without_inert_blocks(&self) -> CombinedFile {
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

    /// Whether any extension block is active.
    pub fn has_extensions(&self) -> bool {
        let c = &self.controller;
        self.passive.as_ref().is_some_and(|v| !v.is_empty())
            || self.contacts.as_ref().is_some_and(|v| !v.is_empty())
            || self.belt.is_some()
            || c.neural_delay_s.is_some_and(|d| d > 0.0)
            || c.activation.is_some_and(|a| !a.lags().is_empty())
            || c.reference_weights.as_ref().is_some_and(|w| w.iter().any(|&x| x != 0.0))
    }

    /// Whether the closed loop after the (later) perception time is `q'' = v`: the `coupled`
    /// internal model equal to the plant, `perceived` feedforward, no active block.
    pub fn closed_form_after_perception(&self) -> bool {
        let m = self.without_inert_blocks();
        m.controller.internal_model == InternalModel::Coupled
            && m.perfect_internal()
            && m.controller.feedforward == Feedforward::Perceived
            && !m.has_extensions()
    }

    /// The initial position of a point of segment `s` (at `at_m` along its axis, offsets in its
    /// own x and y), m.
    pub fn point_at_rest(&self, s: usize, at_m: f64, off: [f64; 2]) -> [f64; 3] {
        let mut p = [0.0; 3];
        for seg in &self.segments[..s] {
            let u = axis(seg.initial_deg());
            for i in 0..3 {
                p[i] += seg.length_m * u[i];
            }
        }
        let [th, ps] = self.segments[s].initial_deg().map(f64::to_radians);
        let u = axis(self.segments[s].initial_deg());
        let ex = [th.cos(), 0.0, -th.sin()];
        let ey = [ps.sin() * th.sin(), ps.cos(), ps.sin() * th.cos()];
        for i in 0..3 {
            p[i] += at_m * u[i] + off[0] * ex[i] + off[1] * ey[i];
        }
        p
    }

    /// Check every constraint; every violation is reported with its field.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let mut errs = Vec::new();
        let mut err = |field: String, msg: String| errs.push(Diagnostic::new(path, msg).field(field));
        let n = self.segments.len();
        if n == 0 {
            err("segments".into(), "no segments; expected at least one".into());
        }
        if n > MAX_SEGMENTS / 2 {
            err("segments".into(), format!("{n} segments; a combined model has 1 to {} (two coordinates each)", MAX_SEGMENTS / 2));
        }
        if !nonneg(self.gravity_mps2) {
            err("gravity_mps2".into(), format!("{} is not a non-negative number", self.gravity_mps2));
        }
        let check_seg = |prefix: &str, i: usize, s: &Segment25, err: &mut dyn FnMut(String, String)| {
            let f = |x: &str| format!("{prefix}[{i}].{x}");
            if s.name.trim().is_empty() {
                err(f("name"), "empty segment name; expected a name such as \"torso\"".into());
            }
            if !(s.mass_kg.is_finite() && s.mass_kg > 0.0) {
                err(f("mass_kg"), format!("{} kg; expected a positive mass", s.mass_kg));
            }
            if !(s.length_m.is_finite() && s.length_m > 0.0) {
                err(f("length_m"), format!("{} m; expected a positive length", s.length_m));
            } else if !(s.com_m.is_finite() && s.com_m >= 0.0 && s.com_m <= s.length_m) {
                err(f("com_m"), format!("{} m is outside the segment; expected a centre of mass between 0 and length_m = {} m", s.com_m, s.length_m));
            }
            let three = [s.inertia_sagittal_kgm2, s.inertia_lateral_kgm2, s.inertia_axial_kgm2];
            if s.inertia_kgm2.is_some() && three.iter().any(Option::is_some) {
                err(f("inertia_kgm2"), "both inertia_kgm2 and inertia_*_kgm2 keys; expected one spelling".into());
            }
            let [sag, lat, ax] = s.inertias();
            for (key, v) in [("sagittal", sag), ("lateral", lat), ("axial", ax)] {
                if v.is_nan() {
                    let hint = if key == "axial" { " (only segments named torso or head have a default)" } else { "" };
                    err(
                        f("inertia_kgm2"),
                        format!("no {key} inertia; expected inertia_kgm2 as {{\"sagittal\": .., \"lateral\": .., \"axial\": ..}} or inertia_{key}_kgm2{hint}"),
                    );
                } else if !nonneg(v) {
                    err(f(&format!("inertia_kgm2.{key}")), format!("{v} kg m^2; expected a non-negative moment of inertia"));
                }
            }
            if prefix == "segments" {
                for (key, v) in ["pitch", "roll"].into_iter().zip(s.initial_deg()) {
                    if !(v.is_finite() && v.abs() < 90.0) {
                        err(f(&format!("initial_angle_deg.{key}")), format!("{v} deg; expected an angle between -90 and 90"));
                    }
                }
            }
        };
        for (i, s) in self.segments.iter().enumerate() {
            check_seg("segments", i, s, &mut err);
            if self.segments[..i].iter().any(|b| b.name == s.name) {
                err(format!("segments[{i}].name"), format!("duplicate segment name \"{}\"; expected unique names", s.name));
            }
        }
        if let Some(int) = &self.internal_segments {
            if int.len() != n {
                err("internal_segments".into(), format!("{} internal segments; expected {n}, one per segment", int.len()));
            }
            for (i, s) in int.iter().enumerate() {
                check_seg("internal_segments", i, s, &mut err);
            }
        }
        let c = &self.controller;
        for (key, t) in [("sagittal", c.reaction_time_s.per_plane()[0]), ("lateral", c.reaction_time_s.per_plane()[1])] {
            if !nonneg(t) {
                let field = match c.reaction_time_s {
                    ReactionTime::Both(_) => "controller.reaction_time_s".to_string(),
                    ReactionTime::PerPlane { .. } => format!("controller.reaction_time_s.{key}"),
                };
                err(field, format!("{t} s; expected a non-negative reaction time"));
            }
        }
        if let Some(t) = c.onset_s {
            if !t.is_finite() {
                err("controller.onset_s".into(), "expected a finite onset time in s".into());
            }
        }
        for (key, g) in [("sagittal", &c.gains.sagittal), ("lateral", &c.gains.lateral)] {
            if g.len() != n {
                err(format!("controller.gains.{key}"), format!("{} gain sets; expected {n}, one per segment", g.len()));
            }
            for (i, g) in g.iter().enumerate() {
                for (name, v) in [("kp_low", g.kp_low), ("kd_low", g.kd_low), ("kp_high", g.kp_high), ("kd_high", g.kd_high)] {
                    if !nonneg(v) {
                        err(format!("controller.gains.{key}[{i}].{name}"), format!("{v}; expected a non-negative gain"));
                    }
                }
            }
        }
        if let Some(d) = c.neural_delay_s {
            if !nonneg(d) {
                err("controller.neural_delay_s".into(), format!("{d} s; expected a non-negative delay"));
            }
        }
        if let Some(a) = &c.activation {
            for (k, v) in [("excitation_tau_s", a.excitation_tau_s), ("activation_tau_s", a.activation_tau_s)] {
                if !nonneg(v) {
                    err(format!("controller.activation.{k}"), format!("{v} s; expected a non-negative time constant"));
                }
            }
        }
        if let Some(w) = &c.reference_weights {
            if w.len() != n {
                err("controller.reference_weights".into(), format!("{} weights; expected {n}, one per segment", w.len()));
            }
            for (i, &v) in w.iter().enumerate() {
                if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                    err(format!("controller.reference_weights[{i}]"), format!("{v}; expected a weight between 0 and 1"));
                } else if i == 0 && v != 0.0 {
                    err("controller.reference_weights[0]".into(), format!("{v}; expected 0 (the base segment has no segment below it)"));
                }
            }
        }
        let names = self.names();
        let seg_ref = |r: &SegmentRef, what: &str| -> Option<String> {
            match r.resolve(&names) {
                Some(_) => None,
                None => Some(format!(
                    "unknown {what} {}; expected a segment name ({}) or an index 0 to {}",
                    match r {
                        SegmentRef::Index(i) => format!("index {i}"),
                        SegmentRef::Name(s) => format!("\"{s}\""),
                    },
                    names.join(", "),
                    n.saturating_sub(1)
                )),
            }
        };
        if let Some(list) = &self.passive {
            for (i, p) in list.iter().enumerate() {
                let f = |x: &str| format!("passive[{i}].{x}");
                if let Some(msg) = seg_ref(&p.joint, "joint") {
                    err(f("joint"), msg);
                } else {
                    let planes = |q: &Passive25| -> Vec<Plane> { q.plane.map_or(vec![Plane::Sagittal, Plane::Lateral], |x| vec![x]) };
                    let twice = list[..i].iter().any(|q| q.joint.resolve(&names) == p.joint.resolve(&names) && planes(q).iter().any(|x| planes(p).contains(x)));
                    if twice {
                        err(f("joint"), format!("joint {:?} given twice in one plane; expected one entry per joint and plane", p.joint));
                    }
                }
                for (k, v, unit) in [
                    ("stiffness_nm_per_rad", p.stiffness_nm_per_rad, "N m/rad"),
                    ("cubic_nm_per_rad3", p.cubic_nm_per_rad3, "N m/rad^3"),
                    ("damping_nms_per_rad", p.damping_nms_per_rad, "N m s/rad"),
                ] {
                    if !nonneg(v) {
                        err(f(k), format!("{v} {unit}; expected a non-negative number"));
                    }
                }
            }
        }
        let check_point = |f: &dyn Fn(&str) -> String, at: f64, o: Option<f64>, ox: Option<f64>, oy: Option<f64>, err: &mut dyn FnMut(String, String)| {
            if o.is_some() && ox.is_some() {
                err(f("offset_m"), "both offset_m and offset_x_m; expected one (offset_m means offset_x_m)".into());
            }
            for (k, v) in [("at_m", Some(at)), ("offset_m", o), ("offset_x_m", ox), ("offset_y_m", oy)] {
                if let Some(v) = v {
                    if !v.is_finite() {
                        err(f(k), format!("{v}; expected a finite number in m"));
                    }
                }
            }
        };
        if let Some(list) = &self.contacts {
            if list.len() >= crate::modelfile::blocks::MAX_ELEMENTS {
                err("contacts".into(), format!("{} contacts; expected at most {}", list.len(), crate::modelfile::blocks::MAX_ELEMENTS - 1));
            }
            for (i, c) in list.iter().enumerate() {
                let f = |x: &str| format!("contacts[{i}].{x}");
                if let Some(name) = &c.name {
                    if name.trim().is_empty() {
                        err(f("name"), "empty contact name; expected a name such as \"backrest\" or none".into());
                    } else if list[..i].iter().any(|d| d.name.as_deref() == Some(name)) {
                        err(f("name"), format!("duplicate contact name \"{name}\"; expected unique names"));
                    }
                }
                if let Some(msg) = seg_ref(&c.segment, "segment") {
                    err(f("segment"), msg);
                }
                check_point(&f, c.at_m, c.offset_m, c.offset_x_m, c.offset_y_m, &mut err);
                if c.toward_deg.is_some() {
                    err(f("toward_deg"), "toward_deg is the planar direction; expected toward: [x, y, z] in a combined model file".into());
                }
                match &c.toward {
                    None => {
                        if c.toward_deg.is_none() {
                            err(f("toward"), "missing; expected the direction from the body into the wall as [x, y, z]".into());
                        }
                    }
                    Some(t) if t.len() != 3 || t.iter().any(|v| !v.is_finite()) => err(f("toward"), format!("{t:?}; expected three finite numbers [x, y, z]")),
                    Some(t) if t.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-12 => {
                        err(f("toward"), format!("{t:?} is a zero vector; expected a direction [x, y, z]"))
                    }
                    Some(_) => {}
                }
                if !c.gap_m.is_finite() {
                    err(f("gap_m"), format!("{}; expected a finite number in m", c.gap_m));
                }
                for (k, v, unit) in [("stiffness_n_per_m", c.stiffness_n_per_m, "N/m"), ("damping_ns_per_m", c.damping_ns_per_m, "N s/m")] {
                    if !nonneg(v) {
                        err(f(k), format!("{v} {unit}; expected a non-negative number"));
                    }
                }
            }
        }
        if let Some(b) = &self.belt {
            let f = |x: &str| format!("belt.{x}");
            if let Some(msg) = seg_ref(&b.segment, "segment") {
                err(f("segment"), msg);
            }
            check_point(&f, b.at_m, b.offset_m, b.offset_x_m, b.offset_y_m, &mut err);
            if b.anchor_m.len() != 3 || b.anchor_m.iter().any(|v| !v.is_finite()) {
                let why = if b.anchor_m.len() == 2 { " (a two-number anchor is planar)" } else { "" };
                err(f("anchor_m"), format!("{:?}; expected three finite numbers [x, y, z] in m{why}", b.anchor_m));
            }
            for (k, v, unit) in
                [("stiffness_n_per_m", b.stiffness_n_per_m, "N/m"), ("damping_ns_per_m", b.damping_ns_per_m, "N s/m"), ("slack_m", b.slack_m, "m")]
            {
                if !nonneg(v) {
                    err(f(k), format!("{v} {unit}; expected a non-negative number"));
                }
            }
            for (j, p) in b.retraction_m.iter().enumerate() {
                if p.len() != 2 || p.iter().any(|v| !v.is_finite()) {
                    err(format!("belt.retraction_m[{j}]"), format!("{p:?}; expected a pair [time in s, retraction in m] of finite numbers"));
                } else if j > 0 && b.retraction_m[j - 1].len() == 2 && p[0].partial_cmp(&b.retraction_m[j - 1][0]) != Some(std::cmp::Ordering::Greater) {
                    err(format!("belt.retraction_m[{j}]"), format!("time {} s after {} s; expected increasing times", p[0], b.retraction_m[j - 1][0]));
                }
            }
        }
        if let Some(s) = &self.subject {
            if !(s.mass_kg.is_finite() && s.mass_kg > 0.0) {
                err("subject.mass_kg".into(), format!("{} kg; expected a positive mass", s.mass_kg));
            }
            if !(s.height_m.is_finite() && s.height_m > 0.0) {
                err("subject.height_m".into(), format!("{} m; expected a positive height", s.height_m));
            }
        }

        // A belt of positive length (only once the segments themselves are sound).
        if errs.is_empty() {
            if let Some(b) = &self.belt {
                let s = b.segment.resolve(&names).expect("checked");
                let p = self.point_at_rest(s, b.at_m, offsets(b.offset_m, b.offset_x_m, b.offset_y_m));
                let d: f64 = (0..3).map(|i| (p[i] - b.anchor_m[i]).powi(2)).sum::<f64>().sqrt();
                if d < 1e-6 {
                    errs.push(
                        Diagnostic::new(path, "the anchor coincides with the belt point in the initial posture; expected a belt of positive length")
                            .field("belt.anchor_m"),
                    );
                }
            }
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(Error::Input(errs))
        }
    }

    /// Scale to a subject (`extensions.md`'s rule; `inertia_axial_kgm2` like the other inertias).
    pub fn scale_to_subject(&self, mass_kg: f64, height_m: f64) -> CombinedFile {
        let from =
            self.subject.unwrap_or(Subject { mass_kg: crate::modelfile::blocks::REFERENCE_MASS_KG, height_m: crate::modelfile::blocks::REFERENCE_HEIGHT_M });
        let (fm, fl) = (mass_kg / from.mass_kg, height_m / from.height_m);
        let fj = fm * fl * fl;
        let mut m = self.canonical();
        let scale_seg = |s: &mut Segment25| {
            s.mass_kg *= fm;
            s.length_m *= fl;
            s.com_m *= fl;
            if let Some(i) = &mut s.inertia_kgm2 {
                i.sagittal *= fj;
                i.lateral *= fj;
                i.axial = i.axial.map(|a| a * fj);
            }
        };
        m.segments.iter_mut().for_each(scale_seg);
        if let Some(int) = &mut m.internal_segments {
            int.iter_mut().for_each(scale_seg);
        }
        if let Some(cs) = &mut m.contacts {
            for c in cs {
                c.at_m *= fl;
                c.offset_x_m = c.offset_x_m.map(|v| v * fl);
                c.offset_y_m = c.offset_y_m.map(|v| v * fl);
            }
        }
        if let Some(b) = &mut m.belt {
            b.at_m *= fl;
            b.offset_x_m = b.offset_x_m.map(|v| v * fl);
            b.offset_y_m = b.offset_y_m.map(|v| v * fl);
            b.anchor_m.iter_mut().for_each(|a| *a *= fl);
        }
        let reference = mass_kg == crate::modelfile::blocks::REFERENCE_MASS_KG && height_m == crate::modelfile::blocks::REFERENCE_HEIGHT_M;
        m.subject = if reference { None } else { Some(Subject { mass_kg, height_m }) };
        m
    }
}

/// The long axis `u` of a segment at `[pitch, roll]` in deg.
pub fn axis(angles_deg: [f64; 2]) -> [f64; 3] {
    let [th, ps] = angles_deg.map(f64::to_radians);
    [ps.cos() * th.sin(), -ps.sin(), ps.cos() * th.cos()]
}

//! The optional extension blocks of a model file (`../shared/spec/extensions.md`): passive
//! joints, contacts with the seat and its supports, a shoulder belt, the subject's size, and the
//! controller's neural delay, activation lags and reference weights. Every block is off when
//! absent, so every base model file keeps its meaning; every number is validated with a message
//! naming its field. Also the subject-size scaling rule and the example model with every block.

use crate::error::Diagnostic;
use crate::modelfile::ModelFile;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Largest number of switching elements (contacts plus the belt) a model may have.
pub const MAX_ELEMENTS: usize = 32;

/// Reference body of the built-in defaults: 77 kg.
pub const REFERENCE_MASS_KG: f64 = 77.0;
/// Reference body of the built-in defaults: 1.75 m.
pub const REFERENCE_HEIGHT_M: f64 = 1.75;

/// A segment (or the joint below it) named by the segment's `name` or by a 0-based index.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SegmentRef {
    /// 0-based segment index (0 = the base segment, the torso).
    Index(usize),
    /// A segment's `name`.
    Name(String),
}

impl SegmentRef {
    /// The 0-based index of the segment in `names`, if it exists.
    pub fn resolve(&self, names: &[&str]) -> Option<usize> {
        match self {
            SegmentRef::Index(i) => (*i < names.len()).then_some(*i),
            SegmentRef::Name(n) => names.iter().position(|s| s == n),
        }
    }
    fn describe(&self) -> String {
        match self {
            SegmentRef::Index(i) => format!("index {i}"),
            SegmentRef::Name(n) => format!("\"{n}\""),
        }
    }
}

/// A passive joint: `tau = -k (theta - theta0) - k3 (theta - theta0)^3 - c theta'`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PassiveJoint {
    /// The segment above the joint (`"torso"`: the L4/L5 joint).
    pub joint: SegmentRef,
    /// Linear stiffness `k`, N m/rad (required, >= 0).
    pub stiffness_nm_per_rad: f64,
    /// Cubic stiffness `k3`, N m/rad^3 (>= 0, default 0).
    #[serde(default)]
    pub cubic_nm_per_rad3: f64,
    /// Damping `c`, N m s/rad (>= 0, default 0).
    #[serde(default)]
    pub damping_nms_per_rad: f64,
}

/// A plane wall fixed in the vehicle (backrest, lateral support).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Contact {
    /// A name for messages and fit paths (`contacts.backrest.stiffness_n_per_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The segment carrying the contact point.
    pub segment: SegmentRef,
    /// Distance of the contact point along the segment's axis from its lower joint, m.
    pub at_m: f64,
    /// Distance of the contact point forward of the axis (direction `n(phi)`), m.
    #[serde(default)]
    pub offset_m: f64,
    /// Direction from the body into the wall, degrees from +h toward +z (180: behind).
    pub toward_deg: f64,
    /// Clearance between the initial posture and the wall, m.
    #[serde(default)]
    pub gap_m: f64,
    /// Wall stiffness, N/m (required, >= 0).
    pub stiffness_n_per_m: f64,
    /// Wall damping, N s/m (>= 0).
    #[serde(default)]
    pub damping_ns_per_m: f64,
}

/// A shoulder belt from a vehicle-fixed anchor to a point on a segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Belt {
    /// The segment carrying the belt point (usually the torso).
    pub segment: SegmentRef,
    /// Belt point along the segment's axis from its lower joint, m.
    pub at_m: f64,
    /// Belt point forward of the axis, m.
    #[serde(default)]
    pub offset_m: f64,
    /// The anchor (D-ring) as (h, z) from the L4/L5 joint, m: exactly two numbers.
    pub anchor_m: Vec<f64>,
    /// Belt stiffness, N/m (required, >= 0).
    pub stiffness_n_per_m: f64,
    /// Damping on the belt length's rate, N s/m (>= 0).
    #[serde(default)]
    pub damping_ns_per_m: f64,
    /// Slack of the initial posture, m (>= 0).
    #[serde(default)]
    pub slack_m: f64,
    /// Pretensioner retraction table: [time in s on the pulse's clock, metres pulled in], times
    /// increasing; linear between points, held at the ends; empty = no retraction.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub retraction_m: Vec<Vec<f64>>,
}

impl Belt {
    /// Retraction `r(t)` in m: linear in the table, held at its ends, 0 without a table.
    pub fn retraction_at(&self, t: f64) -> f64 {
        retraction(&self.retraction_m, t)
    }
}

/// `r(t)` of a retraction table (validated: pairs with increasing times).
#[inline(always)]
pub fn retraction(table: &[Vec<f64>], t: f64) -> f64 {
    match table.len() {
        0 => 0.0,
        n => {
            if t <= table[0][0] {
                return table[0][1];
            }
            if t >= table[n - 1][0] {
                return table[n - 1][1];
            }
            let i = table.partition_point(|p| p[0] <= t);
            let (a, b) = (&table[i - 1], &table[i]);
            a[1] + (b[1] - a[1]) * (t - a[0]) / (b[0] - a[0])
        }
    }
}

/// The subject whose size the model's numbers are scaled to (a record: not applied again).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Subject {
    /// Body mass, kg.
    pub mass_kg: f64,
    /// Standing height, m.
    pub height_m: f64,
}

/// Activation dynamics between the controller's command and the joint torque.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Activation {
    /// First lag (excitation), s; 0 or absent = none.
    #[serde(default)]
    pub excitation_tau_s: f64,
    /// Second lag (activation), s; 0 or absent = none.
    #[serde(default)]
    pub activation_tau_s: f64,
}

impl Activation {
    /// The time constants of the lags in series, in order (0, 1 or 2 of them).
    pub fn lags(&self) -> Vec<f64> {
        [self.excitation_tau_s, self.activation_tau_s].into_iter().filter(|&t| t > 0.0).collect()
    }
}

fn nonneg(v: f64) -> bool {
    v.is_finite() && v >= 0.0
}

/// Validate every extension block of `m`, appending one diagnostic per problem.
pub(crate) fn validate(m: &ModelFile, path: &Path, errs: &mut Vec<Diagnostic>) {
    let names: Vec<&str> = m.segments.iter().map(|s| s.name.as_str()).collect();
    let n = names.len();
    let mut err = |field: String, msg: String| errs.push(Diagnostic::new(path, msg).field(field));
    let seg_ref = |r: &SegmentRef, what: &str| -> Option<String> {
        match r.resolve(&names) {
            Some(_) => None,
            None => Some(format!("unknown {what} {}; expected a segment name ({}) or an index 0 to {}", r.describe(), names.join(", "), n.saturating_sub(1))),
        }
    };
    if let Some(list) = &m.passive {
        for (i, p) in list.iter().enumerate() {
            let f = |x: &str| format!("passive[{i}].{x}");
            if let Some(msg) = seg_ref(&p.joint, "joint") {
                err(f("joint"), msg);
            } else if list[..i].iter().any(|q| q.joint.resolve(&names) == p.joint.resolve(&names)) {
                err(f("joint"), format!("joint {} given twice; expected one entry per joint", p.joint.describe()));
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
    if let Some(list) = &m.contacts {
        if list.len() >= MAX_ELEMENTS {
            err("contacts".into(), format!("{} contacts; expected at most {}", list.len(), MAX_ELEMENTS - 1));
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
            for (k, v) in [("at_m", c.at_m), ("offset_m", c.offset_m), ("toward_deg", c.toward_deg), ("gap_m", c.gap_m)] {
                if !v.is_finite() {
                    err(f(k), format!("{v}; expected a finite number"));
                }
            }
            for (k, v, unit) in [("stiffness_n_per_m", c.stiffness_n_per_m, "N/m"), ("damping_ns_per_m", c.damping_ns_per_m, "N s/m")] {
                if !nonneg(v) {
                    err(f(k), format!("{v} {unit}; expected a non-negative number"));
                }
            }
        }
    }
    if let Some(b) = &m.belt {
        let f = |x: &str| format!("belt.{x}");
        if let Some(msg) = seg_ref(&b.segment, "segment") {
            err(f("segment"), msg);
        }
        for (k, v) in [("at_m", b.at_m), ("offset_m", b.offset_m)] {
            if !v.is_finite() {
                err(f(k), format!("{v}; expected a finite number"));
            }
        }
        if b.anchor_m.len() != 2 || b.anchor_m.iter().any(|v| !v.is_finite()) {
            err(f("anchor_m"), format!("{:?}; expected two finite numbers [h, z] in m", b.anchor_m));
        }
        for (k, v, unit) in [("stiffness_n_per_m", b.stiffness_n_per_m, "N/m"), ("damping_ns_per_m", b.damping_ns_per_m, "N s/m"), ("slack_m", b.slack_m, "m")]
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
        // The belt must have a length: the point may not sit on the anchor.
        if b.anchor_m.len() == 2 && b.at_m.is_finite() && b.offset_m.is_finite() {
            if let Some(s) = b.segment.resolve(&names) {
                let (ph, pz) = point_at_rest(m, s, b.at_m, b.offset_m);
                if ((ph - b.anchor_m[0]).powi(2) + (pz - b.anchor_m[1]).powi(2)).sqrt() < 1e-6 {
                    err(f("anchor_m"), "the anchor coincides with the belt point in the initial posture; expected a belt of positive length".into());
                }
            }
        }
    }
    if let Some(s) = &m.subject {
        if !(s.mass_kg.is_finite() && s.mass_kg > 0.0) {
            err("subject.mass_kg".into(), format!("{} kg; expected a positive mass", s.mass_kg));
        }
        if !(s.height_m.is_finite() && s.height_m > 0.0) {
            err("subject.height_m".into(), format!("{} m; expected a positive height", s.height_m));
        }
    }
    let c = &m.controller;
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
}

/// The point at (`at_m`, `offset_m`) on segment `s` in the initial posture, (h, z) in m.
pub fn point_at_rest(m: &ModelFile, s: usize, at_m: f64, offset_m: f64) -> (f64, f64) {
    let (mut h, mut z) = (0.0, 0.0);
    for seg in &m.segments[..s] {
        let (sn, cs) = seg.initial_angle_deg.to_radians().sin_cos();
        h += seg.length_m * sn;
        z += seg.length_m * cs;
    }
    let (sn, cs) = m.segments[s].initial_angle_deg.to_radians().sin_cos();
    (h + at_m * sn + offset_m * cs, z + at_m * cs - offset_m * sn)
}

/// Scale a model to a subject's mass and height (`extensions.md`, "Subject size"): masses by the
/// mass ratio, lengths, centres of mass and contact/belt points by the height ratio, inertias by
/// both; clearances, stiffness, damping, angles, gains and gravity are kept. The ratios are taken
/// from the model's own `subject` (a model without one is the reference body, 77 kg and 1.75 m).
/// The result records the subject in `subject`, which is left out for the reference body itself,
/// so scaling a reference model to 77 kg and 1.75 m returns it unchanged.
pub fn scale_to_subject(model: &ModelFile, mass_kg: f64, height_m: f64) -> ModelFile {
    let from = model.subject.unwrap_or(Subject { mass_kg: REFERENCE_MASS_KG, height_m: REFERENCE_HEIGHT_M });
    let fm = mass_kg / from.mass_kg;
    let fl = height_m / from.height_m;
    let fj = fm * fl * fl;
    let mut m = model.clone();
    for s in &mut m.segments {
        s.mass_kg *= fm;
        s.length_m *= fl;
        s.com_m *= fl;
        s.inertia_kgm2 *= fj;
    }
    if let Some(int) = &mut m.internal_segments {
        for s in int {
            s.mass_kg *= fm;
            s.length_m *= fl;
            s.com_m *= fl;
            s.inertia_kgm2 *= fj;
        }
    }
    if let Some(cs) = &mut m.contacts {
        for c in cs {
            c.at_m *= fl;
            c.offset_m *= fl;
        }
    }
    if let Some(b) = &mut m.belt {
        b.at_m *= fl;
        b.offset_m *= fl;
        for a in &mut b.anchor_m {
            *a *= fl;
        }
    }
    m.subject = if mass_kg == REFERENCE_MASS_KG && height_m == REFERENCE_HEIGHT_M { None } else { Some(Subject { mass_kg, height_m }) };
    m
}

/// The built-in model of `plane` with every extension block filled in with plausible values
/// (`occufit model --example`; the values and their sources are in docs/blocks.md; sagittal values as `tools/ext_ref/example_model.json`). Sagittal: a backrest
/// behind the torso; lateral: bolsters on both sides (10 mm gap, 15 kN/m, 300 N s/m).
pub fn example_model(plane: crate::signal::Plane) -> ModelFile {
    use crate::signal::Plane;
    let mut m = ModelFile::default_for(plane);
    m.passive = Some(vec![
        PassiveJoint { joint: SegmentRef::Name("torso".into()), stiffness_nm_per_rad: 150.0, cubic_nm_per_rad3: 400.0, damping_nms_per_rad: 10.0 },
        PassiveJoint { joint: SegmentRef::Name("head".into()), stiffness_nm_per_rad: 10.0, cubic_nm_per_rad3: 30.0, damping_nms_per_rad: 0.5 },
    ]);
    m.contacts = Some(match plane {
        Plane::Sagittal => vec![Contact {
            name: Some("backrest".into()),
            segment: SegmentRef::Name("torso".into()),
            at_m: 0.30,
            offset_m: -0.10,
            toward_deg: 180.0,
            gap_m: 0.0,
            stiffness_n_per_m: 20000.0,
            damping_ns_per_m: 400.0,
        }],
        Plane::Lateral => ["bolster_right", "bolster_left"]
            .into_iter()
            .enumerate()
            .map(|(i, name)| Contact {
                name: Some(name.into()),
                segment: SegmentRef::Name("torso".into()),
                at_m: 0.25,
                offset_m: if i == 0 { 0.17 } else { -0.17 },
                toward_deg: if i == 0 { 0.0 } else { 180.0 },
                gap_m: 0.01,
                stiffness_n_per_m: 15000.0,
                damping_ns_per_m: 300.0,
            })
            .collect(),
    });
    m.belt = Some(Belt {
        segment: SegmentRef::Name("torso".into()),
        at_m: 0.38,
        offset_m: 0.10,
        anchor_m: vec![-0.20, 0.55],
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

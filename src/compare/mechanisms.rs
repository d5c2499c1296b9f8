//! The mechanisms a structure can add to the base model, for the forward selection of
//! `occufit compare`. Each one adds a block of `extensions.md` at its no-effect value (a lag or
//! delay of 0, a reference weight of 0, a stiffness and damping of 0) and frees its numbers with
//! bounds whose lower end is that value, so that every structure contains its parent exactly: the
//! parent's optimum, with the added numbers at no effect, is a point of the child's search with
//! the parent's cost, bit for bit (`ModelFile::without_inert_blocks`).
//!
//! A structure is a set of mechanisms; its template is the base model with the set's blocks
//! added in the canonical order of [`Mechanism::ALL`], whatever order the selection added them in.

use crate::data::Dataset;
use crate::modelfile::{Activation, Belt, Contact, ModelFile, PassiveJoint, SegmentRef};
use crate::signal::Plane;
use serde_json::{json, Map, Value};

/// Gain and reaction-time bounds of every structure above the base: wider than `occufit fit`'s
/// defaults, because with a seat and muscles that take time the fitted gains of the volunteers
/// of the shipped series leave the defaults' box (a head held stiffly before the reaction, a
/// reaction time below 30 ms after a trigger that fires late).
pub fn wide_bounds() -> Value {
    json!({"kp": [0.5, 2000.0], "kd": [0.5, 100.0], "reaction_time_s": [0.02, 0.40]})
}

/// Whether the dataset's occupants wear a shoulder belt (`restraint` names a three-point or
/// shoulder belt, or a trial records `belt_force_kN`).
pub fn has_shoulder_belt(ds: &Dataset) -> bool {
    let r = ds.restraint.as_deref().unwrap_or("").to_ascii_lowercase();
    r.contains("three") || r.contains("3-point") || r.contains("3_point") || r.contains("shoulder") || ds.trials.iter().any(|t| t.belt_force_kn.is_some())
}

/// One mechanism of the body or the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Mechanism {
    /// One activation lag on every joint torque.
    Lag,
    /// A second activation lag in series (second-order activation); needs [`Mechanism::Lag`].
    Lag2,
    /// The head's reference weight (what the head holds: 0 in space, 1 the neck angle).
    HeadWeight,
    /// Passive stiffness of the L4/L5 joint (lateral: stiffness and damping).
    Lumbar,
    /// Passive stiffness and damping of the C7/T1 joint.
    Neck,
    /// The backrest (sagittal): a wall behind the torso, stiffness and damping.
    Backrest,
    /// Lateral supports (lateral): walls on both sides of the torso, stiffness and damping.
    Supports,
    /// A shoulder belt from a D-ring to the torso (only with a shoulder belt).
    Belt,
    /// The neural delay of the sensed state.
    Delay,
}

impl Mechanism {
    /// Every mechanism, in the canonical order of templates and names.
    pub const ALL: [Mechanism; 9] = [
        Mechanism::Lag,
        Mechanism::Lag2,
        Mechanism::HeadWeight,
        Mechanism::Lumbar,
        Mechanism::Neck,
        Mechanism::Backrest,
        Mechanism::Supports,
        Mechanism::Belt,
        Mechanism::Delay,
    ];

    /// The mechanism's name in structure names (`lag+backrest`).
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::Lag => "lag",
            Mechanism::Lag2 => "lag2",
            Mechanism::HeadWeight => "head-weight",
            Mechanism::Lumbar => "lumbar",
            Mechanism::Neck => "neck",
            Mechanism::Backrest => "backrest",
            Mechanism::Supports => "supports",
            Mechanism::Belt => "belt",
            Mechanism::Delay => "delay",
        }
    }

    /// What it adds, in words, for `plane`.
    pub fn description(self, plane: Plane) -> &'static str {
        match (self, plane) {
            (Mechanism::Lag, _) => "one activation lag on every joint torque (activation_tau_s, 0 to 200 ms)",
            (Mechanism::Lag2, _) => "a second activation lag in series, second-order activation (excitation_tau_s, 0 to 100 ms)",
            (Mechanism::HeadWeight, _) => "the head's reference weight w (0 holds the head in space, 1 the neck angle)",
            (Mechanism::Lumbar, Plane::Sagittal) => "passive stiffness of the L4/L5 joint (0 to 400 N m/rad)",
            (Mechanism::Lumbar, Plane::Lateral) => "passive stiffness (0 to 400 N m/rad) and damping (0 to 40 N m s/rad) of the L4/L5 joint",
            (Mechanism::Neck, _) => "passive stiffness (0 to 100 N m/rad) and damping (0 to 10 N m s/rad) of the C7/T1 joint",
            (Mechanism::Backrest, _) => "the backrest, 0.30 m up the torso and 0.10 m behind its axis, no gap: stiffness (0 to 5e5 N/m, the top rigid) and damping (0 to 3000 N s/m)",
            (Mechanism::Supports, _) => "lateral supports on both sides of the torso, 0.25 m up and 0.17 m to either side of its axis, 10 mm gap: stiffness (0 to 5e5 N/m) and damping (0 to 3000 N s/m)",
            (Mechanism::Belt, _) => "a shoulder belt from a D-ring 0.20 m behind and 0.55 m above L4/L5 to the torso at 0.38 m, 10 mm slack: stiffness (0 to 1e5 N/m)",
            (Mechanism::Delay, _) => "a neural delay of the sensed state (0 to 60 ms)",
        }
    }

    /// Whether the mechanism is offered for `plane` and dataset `ds` (a belt only with a shoulder
    /// belt; the backrest sagittal, the supports lateral), with the reason when not.
    pub fn offered(self, plane: Plane, ds: &Dataset) -> Result<(), String> {
        match (self, plane) {
            (Mechanism::Backrest, Plane::Lateral) => Err("a backrest acts in the sagittal plane".into()),
            (Mechanism::Supports, Plane::Sagittal) => Err("lateral supports act in the lateral plane".into()),
            (Mechanism::Belt, _) if !has_shoulder_belt(ds) => Err(format!(
                "the dataset's restraint is `{}`: no shoulder belt, and no trial records belt_force_kN",
                ds.restraint.as_deref().unwrap_or("not given")
            )),
            _ => Ok(()),
        }
    }

    /// The mechanisms that must be in a structure before this one can be added.
    pub fn requires(self) -> &'static [Mechanism] {
        match self {
            Mechanism::Lag2 => &[Mechanism::Lag],
            _ => &[],
        }
    }

    /// Add the mechanism's block at no effect to `m` (a two-segment torso and head chain) and
    /// its free numbers with their bounds to `free`.
    pub fn add(self, m: &mut ModelFile, free: &mut Map<String, Value>, plane: Plane) {
        let torso = || SegmentRef::Name("torso".into());
        let head = || SegmentRef::Name("head".into());
        let joint = |m: &mut ModelFile, j: SegmentRef| {
            m.passive.get_or_insert_with(Vec::new).push(PassiveJoint { joint: j, stiffness_nm_per_rad: 0.0, cubic_nm_per_rad3: 0.0, damping_nms_per_rad: 0.0 })
        };
        let wall = |name: &str, at_m: f64, offset_m: f64, toward_deg: f64, gap_m: f64| Contact {
            name: Some(name.into()),
            segment: torso(),
            at_m,
            offset_m,
            toward_deg,
            gap_m,
            stiffness_n_per_m: 0.0,
            damping_ns_per_m: 0.0,
        };
        match self {
            Mechanism::Lag => {
                let a = m.controller.activation.get_or_insert(Activation { excitation_tau_s: 0.0, activation_tau_s: 0.0 });
                a.activation_tau_s = 0.0;
                free.insert("controller.activation.activation_tau_s".into(), json!([0.0, 0.2]));
            }
            Mechanism::Lag2 => {
                let a = m.controller.activation.get_or_insert(Activation { excitation_tau_s: 0.0, activation_tau_s: 0.0 });
                a.excitation_tau_s = 0.0;
                free.insert("controller.activation.excitation_tau_s".into(), json!([0.0, 0.1]));
            }
            Mechanism::HeadWeight => {
                m.controller.reference_weights = Some(vec![0.0; m.segments.len()]);
                free.insert("controller.reference_weights.1".into(), json!([0.0, 1.0]));
            }
            Mechanism::Lumbar => {
                joint(m, torso());
                free.insert("passive.torso.stiffness_nm_per_rad".into(), json!([0.0, 400.0]));
                if plane == Plane::Lateral {
                    free.insert("passive.torso.damping_nms_per_rad".into(), json!([0.0, 40.0]));
                }
            }
            Mechanism::Neck => {
                joint(m, head());
                free.insert("passive.head.stiffness_nm_per_rad".into(), json!([0.0, 100.0]));
                free.insert("passive.head.damping_nms_per_rad".into(), json!([0.0, 10.0]));
            }
            Mechanism::Backrest => {
                m.contacts.get_or_insert_with(Vec::new).push(wall("backrest", 0.30, -0.10, 180.0, 0.0));
                free.insert("contacts.backrest.stiffness_n_per_m".into(), json!([0.0, 500000.0]));
                free.insert("contacts.backrest.damping_ns_per_m".into(), json!([0.0, 3000.0]));
            }
            Mechanism::Supports => {
                let c = m.contacts.get_or_insert_with(Vec::new);
                // The geometry of `occufit model --example --plane lateral`'s bolsters.
                c.push(wall("support_right", 0.25, 0.17, 0.0, 0.01));
                c.push(wall("support_left", 0.25, -0.17, 180.0, 0.01));
                for side in ["support_left", "support_right"] {
                    free.insert(format!("contacts.{side}.stiffness_n_per_m"), json!([0.0, 500000.0]));
                }
                free.insert("contacts.support_left.damping_ns_per_m".into(), json!([0.0, 3000.0]));
                free.insert("contacts.support_right.damping_ns_per_m".into(), json!([0.0, 3000.0]));
            }
            Mechanism::Belt => {
                m.belt = Some(Belt {
                    segment: torso(),
                    at_m: 0.38,
                    offset_m: 0.10,
                    anchor_m: vec![-0.20, 0.55],
                    stiffness_n_per_m: 0.0,
                    damping_ns_per_m: 0.0,
                    slack_m: 0.01,
                    retraction_m: Vec::new(),
                });
                free.insert("belt.stiffness_n_per_m".into(), json!([0.0, 100000.0]));
            }
            Mechanism::Delay => {
                m.controller.neural_delay_s = Some(0.0);
                free.insert("controller.neural_delay_s".into(), json!([0.0, 0.06]));
            }
        }
    }
}

/// A structure's name: `base`, or its mechanisms' names in canonical order joined by `+`.
pub fn structure_name(set: &[Mechanism]) -> String {
    let mut v = set.to_vec();
    v.sort();
    if v.is_empty() {
        "base".into()
    } else {
        v.iter().map(|m| m.name()).collect::<Vec<_>>().join("+")
    }
}

/// The template of a structure in `plane`: the base model with the set's blocks at no effect,
/// their numbers freed, and the wide gain bounds (the base model alone: `occufit fit`'s
/// defaults, exactly).
pub fn template(set: &[Mechanism], plane: Plane) -> ModelFile {
    let mut m = ModelFile::default_for(plane);
    if set.is_empty() {
        return m;
    }
    let mut v = set.to_vec();
    v.sort();
    let mut free = Map::new();
    for k in v {
        k.add(&mut m, &mut free, plane);
    }
    m.fit = Some(json!({"bounds": wide_bounds(), "free": free}));
    m
}

/// The search bounds a structure's template frees the number `path` with in `plane` (a
/// mechanism's number: `passive.torso.stiffness_nm_per_rad`), or `None` when no mechanism
/// frees it.
pub fn free_bounds(path: &str, plane: Plane) -> Option<[f64; 2]> {
    let t = template(&Mechanism::ALL, plane);
    let b = t.fit.as_ref()?.get("free")?.get(path)?.as_array()?;
    Some([b.first()?.as_f64()?, b.get(1)?.as_f64()?])
}

/// A description of a structure in words.
pub fn describe(set: &[Mechanism], plane: Plane) -> String {
    if set.is_empty() {
        return "the base model of model.md: two pendulums, computed torque with a perfect internal model, low gains before tp and high gains after (occufit fit's defaults)".into();
    }
    let mut v = set.to_vec();
    v.sort();
    format!("the base model + {}", v.iter().map(|m| m.description(plane)).collect::<Vec<_>>().join("; + "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_templates_do_not_depend_on_the_order_of_addition() {
        let a = [Mechanism::Delay, Mechanism::Lag, Mechanism::Backrest];
        let b = [Mechanism::Backrest, Mechanism::Delay, Mechanism::Lag];
        assert_eq!(structure_name(&a), "lag+backrest+delay");
        assert_eq!(structure_name(&a), structure_name(&b));
        assert_eq!(template(&a, Plane::Sagittal), template(&b, Plane::Sagittal));
        assert_eq!(structure_name(&[]), "base");
        // At no effect the template is the base model without its inert blocks.
        let t = template(&Mechanism::ALL, Plane::Sagittal);
        t.validate(std::path::Path::new("t.json")).unwrap();
        let mut plain = t.without_inert_blocks();
        plain.fit = None;
        plain.controller.reference_weights = None;
        plain.controller.neural_delay_s = None;
        assert_eq!(plain, ModelFile::default_for(Plane::Sagittal));
    }
}

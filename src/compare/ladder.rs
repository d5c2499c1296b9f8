//! The built-in ladder of model structures: the base model, then one mechanism at a time, each
//! step holding everything of the step before. Every added parameter starts at (or, for a
//! time constant searched in log space, next to) the value at which it has no effect, so the
//! previous step's optimum is a warm start of the next that is at most as costly.

use super::Candidate;
use crate::data::Dataset;
use crate::modelfile::{Activation, Belt, Contact, ModelFile, PassiveJoint, SegmentRef};
use crate::signal::Plane;
use serde_json::json;

/// Gain and reaction-time bounds of every step above the base: wider than `occufit fit`'s
/// defaults, because with a seat and muscles that take time the fitted gains of the volunteers
/// of the shipped series leave the defaults' box (a head held stiffly before the reaction, a
/// reaction time below 30 ms after a trigger that fires late).
pub fn wide_bounds() -> serde_json::Value {
    json!({"kp": [0.5, 2000.0], "kd": [0.5, 100.0], "reaction_time_s": [0.02, 0.40]})
}

fn torso() -> SegmentRef {
    SegmentRef::Name("torso".into())
}

/// Whether the dataset's occupants wear a shoulder belt (`restraint` names a three-point or
/// shoulder belt, or a trial records `belt_force_kN`).
pub fn has_shoulder_belt(ds: &Dataset) -> bool {
    let r = ds.restraint.as_deref().unwrap_or("").to_ascii_lowercase();
    r.contains("three") || r.contains("3-point") || r.contains("3_point") || r.contains("shoulder") || ds.trials.iter().any(|t| t.belt_force_kn.is_some())
}

/// The ladder for `plane` (two-segment torso and head chain of the defaults) and the steps left
/// out with the reason.
pub fn ladder(ds: &Dataset, plane: Plane) -> (Vec<Candidate>, super::Skipped) {
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    let base = ModelFile::default_for(plane);
    out.push(Candidate {
        name: "base".into(),
        description: "the base model of model.md: two pendulums, computed torque with a perfect internal model, low gains before tp and high gains after (occufit fit's defaults)".into(),
        template: base.clone(),
    });
    let mut m = base;
    let mut free = serde_json::Map::new();
    let step = |name: &str, description: &str, m: &ModelFile, free: &serde_json::Map<String, serde_json::Value>| {
        let mut t = m.clone();
        t.fit = Some(json!({"bounds": wide_bounds(), "free": free}));
        Candidate { name: name.into(), description: description.into(), template: t }
    };
    // 1. Activation lag.
    m.controller.activation = Some(Activation { excitation_tau_s: 0.0, activation_tau_s: 0.005 });
    free.insert("controller.activation.activation_tau_s".into(), json!([0.005, 0.2]));
    out.push(step("lag", "+ one activation lag on every joint torque (activation_tau_s, 5 to 200 ms, log)", &m, &free));
    // 2. Head reference weight.
    m.controller.reference_weights = Some(vec![0.0, 0.0]);
    free.insert("controller.reference_weights.1".into(), json!([0.0, 1.0]));
    out.push(step("head-weight", "+ the head's reference weight w (0 holds the head in space, 1 the neck angle)", &m, &free));
    // 3. Passive joints and the seat.
    m.passive = Some(vec![PassiveJoint { joint: torso(), stiffness_nm_per_rad: 0.0, cubic_nm_per_rad3: 0.0, damping_nms_per_rad: 0.0 }]);
    free.insert("passive.torso.stiffness_nm_per_rad".into(), json!([0.0, 400.0]));
    let seat_desc = match plane {
        Plane::Sagittal => {
            m.contacts = Some(vec![Contact {
                name: Some("backrest".into()),
                segment: torso(),
                at_m: 0.30,
                offset_m: -0.10,
                toward_deg: 180.0,
                gap_m: 0.0,
                stiffness_n_per_m: 0.0,
                damping_ns_per_m: 0.0,
            }]);
            free.insert("contacts.backrest.stiffness_n_per_m".into(), json!([0.0, 500000.0]));
            free.insert("contacts.backrest.damping_ns_per_m".into(), json!([0.0, 3000.0]));
            "+ passive stiffness of the L4/L5 joint and the backrest (stiffness, damping; at 0.30 m up the torso, 0.10 m behind its axis)"
        }
        Plane::Lateral => {
            // The lateral supports of the example model (10 mm gap, 0.25 m up the torso) fitted
            // to no stiffness in 16 of the 21 shipped lane-change trials: they are a `--models`
            // candidate, not a ladder step; the joint's damping is what the data use.
            free.insert("passive.torso.damping_nms_per_rad".into(), json!([0.0, 40.0]));
            "+ passive stiffness and damping of the L4/L5 joint"
        }
    };
    out.push(step("seat", seat_desc, &m, &free));
    // 4. Belt.
    if has_shoulder_belt(ds) {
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
        out.push(step(
            "belt",
            "+ a shoulder belt from a D-ring 0.20 m behind and 0.55 m above L4/L5 to the torso at 0.38 m (stiffness; 10 mm slack)",
            &m,
            &free,
        ));
    } else {
        skipped.push((
            "belt".into(),
            format!("the dataset's restraint is `{}`: no shoulder belt, and no trial records belt_force_kN", ds.restraint.as_deref().unwrap_or("not given")),
        ));
    }
    // 5. Neural delay.
    m.controller.neural_delay_s = Some(0.005);
    free.insert("controller.neural_delay_s".into(), json!([0.005, 0.06]));
    out.push(step("delay", "+ a neural delay of the sensed state (5 to 60 ms)", &m, &free));
    (out, skipped)
}

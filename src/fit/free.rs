//! Free parameters of a template beyond the gains and the reaction time: the `fit.free` block of
//! `../shared/spec/extensions.md`, `{"<path>": [lower, upper], ...}`. A path names a number of
//! the model file by its keys, separated by dots; list entries are selected by their `name`,
//! `joint` or `segment` value, or by a 0-based index (`passive.torso.stiffness_nm_per_rad`,
//! `contacts.backrest.stiffness_n_per_m`, `controller.reference_weights.1`).
//!
//! Values are written into the model file's JSON form and the model is parsed and validated
//! again, so a free parameter can be any number of the file, and a value the file's validation
//! refuses makes that candidate infeasible rather than wrong.

use crate::error::{Diagnostic, Error, Result};
use crate::modelfile::ModelFile;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// One freed number with its search bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FreeParam {
    /// The number's path in the model file.
    pub path: String,
    /// Lower and upper search bound, in the number's own unit.
    pub bounds: [f64; 2],
}

impl FreeParam {
    /// Whether the search runs in ln(value): the lower bound is positive and the range spans at
    /// least a factor 10 (stiffnesses, time constants); otherwise linearly (weights, gaps).
    pub fn log_scale(&self) -> bool {
        self.bounds[0] > 0.0 && self.bounds[1] >= 10.0 * self.bounds[0]
    }
}

/// The `fit.free` block of `template` (read from the file at `path`, named in errors), in the
/// order of the paths sorted (a JSON object's keys carry no order, so the file's order is not
/// kept: the same block gives the same parameter order however it is written). Every path must name a number of the template and every bound pair be finite
/// with lower < upper.
pub fn free_params(template: &ModelFile, path: &Path) -> Result<Vec<FreeParam>> {
    let mut json = serde_json::to_value(template).map_err(|e| Error::Invalid(e.to_string()))?;
    free_entries(template.fit.as_ref(), path, |p| match lookup(&mut json, p) {
        Ok(v) if v.is_number() => Ok(()),
        Ok(v) => Err(format!("`{p}` is {v}, not a number; expected the path of a number of the model file")),
        Err(m) => Err(m),
    })
}

/// The `fit.free` block of a combined (2.5D) template, as [`free_params`]: every path must be
/// one a 2.5D fit frees ([`is_free_path`]) of an entry the template has ([`has_free`]).
pub fn free_params_combined(template: &crate::modelfile::combined::CombinedFile, path: &Path) -> Result<Vec<FreeParam>> {
    free_entries(template.fit.as_ref(), path, |p| {
        if is_free_path(p) && has_free(template, p) {
            Ok(())
        } else if is_free_path(p) {
            Err(format!("the template has no entry for `{p}`; add the block (its joint acting in both planes, the named contact, the belt) first"))
        } else {
            Err(format!(
                "`{p}` is not a number a 2.5D fit frees; expected {}, controller.reference_weights.<segment index>, passive.<joint>.{{stiffness_nm_per_rad, cubic_nm_per_rad3, damping_nms_per_rad}}, contacts.<name>.{{stiffness_n_per_m, damping_ns_per_m}} or belt.{{{}}}",
                FREE_PATHS.join(", "),
                BELT_FREE_FIELDS.join(", ")
            ))
        }
    })
}

/// The entries of a `fit.free` block (`fit`: the template's `fit`), each path accepted by
/// `check` (else its message is the error) with finite bounds, lower < upper; the gains and the
/// reaction time are refused (they are always fitted). Every bad entry is reported.
fn free_entries(fit: Option<&Value>, path: &Path, mut check: impl FnMut(&str) -> std::result::Result<(), String>) -> Result<Vec<FreeParam>> {
    let Some(fit) = fit else { return Ok(Vec::new()) };
    let Some(free) = fit.get("free") else { return Ok(Vec::new()) };
    let Some(obj) = free.as_object() else {
        return Err(Error::input(Diagnostic::new(path, "expected an object {\"<path>\": [lower, upper], ...}").field("fit.free")));
    };
    let mut out = Vec::new();
    let mut errs = Vec::new();
    for (p, b) in obj {
        let field = format!("fit.free.{p}");
        let bounds: Option<[f64; 2]> = serde_json::from_value(b.clone()).ok();
        match bounds {
            Some([lo, hi]) if lo.is_finite() && hi.is_finite() && lo < hi => {
                if matches!(p.as_str(), "reaction_time_s" | "controller.reaction_time_s") || p.starts_with("controller.gains") {
                    errs.push(Diagnostic::new(path, "the gains and the reaction time are always fitted; set their bounds in fit.bounds").field(field));
                    continue;
                }
                match check(p) {
                    Ok(()) => out.push(FreeParam { path: p.clone(), bounds: [lo, hi] }),
                    Err(m) => errs.push(Diagnostic::new(path, m).field(field)),
                }
            }
            _ => errs.push(Diagnostic::new(path, format!("{b}; expected [lower, upper], finite, lower < upper")).field(field)),
        }
    }
    if errs.is_empty() {
        Ok(out)
    } else {
        Err(Error::Input(errs))
    }
}

/// The value at `path` in a model file's JSON, as a mutable reference.
pub fn lookup<'a>(json: &'a mut Value, path: &str) -> std::result::Result<&'a mut Value, String> {
    let mut cur = json;
    let mut walked = String::new();
    for key in path.split('.') {
        let here = if walked.is_empty() { "the model file".to_string() } else { format!("`{walked}`") };
        cur = match cur {
            Value::Object(m) => m.get_mut(key).ok_or_else(|| format!("{here} has no key `{key}`"))?,
            Value::Array(a) => {
                let idx = match key.parse::<usize>() {
                    Ok(i) if i < a.len() => i,
                    Ok(i) => return Err(format!("{here} has {} entries; index {i} is past its end", a.len())),
                    Err(_) => a
                        .iter()
                        .position(|e| ["name", "joint", "segment"].iter().any(|k| e.get(k).and_then(Value::as_str) == Some(key)))
                        .ok_or_else(|| format!("{here} has no entry whose name, joint or segment is `{key}`"))?,
                };
                &mut a[idx]
            }
            other => return Err(format!("{here} is {other}, which has no `{key}`")),
        };
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(key);
    }
    Ok(cur)
}

/// Time constants and delays below this, s, are no lag or delay at all when fitted: their effect
/// on recordings sampled at 1 kHz or less is below the marker noise, and the integrator's step,
/// bounded by the shortest lag and by the delay, would become the cost of the fit. With a
/// lower search bound of 0 the no-effect value (0) is then reachable exactly.
pub const MIN_EFFECTIVE_TIME_S: f64 = 1e-3;

/// Whether the number at `path` is an activation time constant or the neural delay.
pub fn is_time_constant(path: &str) -> bool {
    path.ends_with("_tau_s") || path == "controller.neural_delay_s"
}

/// The value a fitted free parameter takes in the model: `v`, except that a time constant or
/// delay below [`MIN_EFFECTIVE_TIME_S`] is 0.
pub fn effective_value(path: &str, v: f64) -> f64 {
    if is_time_constant(path) && v.abs() < MIN_EFFECTIVE_TIME_S {
        0.0
    } else {
        v
    }
}

/// A contact or belt stiffness searched up to at least this, N/m, is rigid at its upper bound:
/// under the whole occupant's weight (about 700 N) it yields less than 3.5 mm, below what
/// markers resolve, so a fit there says "as stiff as a wall", a physical limit.
pub const RIGID_N_PER_M: f64 = 2e5;

/// Whether `p`'s lower and upper search bounds are physical limits of the number: 0 for the
/// non-negative numbers of the blocks (stiffness, cubic stiffness, damping, lags, the delay,
/// gaps, slack), 0 and 1 for a reference weight, an upper bound of at least [`RIGID_N_PER_M`]
/// for a contact's or the belt's stiffness. Other bounds are the search's own.
pub fn physical_limits(p: &FreeParam) -> [bool; 2] {
    let path = p.path.as_str();
    let last = path.rsplit('.').next().unwrap_or(path);
    let weight = path.starts_with("controller.reference_weights");
    let nonneg = weight
        || is_time_constant(path)
        || last.starts_with("stiffness_")
        || last.starts_with("cubic_")
        || last.starts_with("damping_")
        || last == "gap_m"
        || last == "slack_m";
    let lo = nonneg && p.bounds[0] == 0.0;
    let rigid = (path.starts_with("contacts.") || path.starts_with("belt.")) && last == "stiffness_n_per_m" && p.bounds[1] >= RIGID_N_PER_M;
    let hi = (weight && p.bounds[1] == 1.0) || rigid;
    [lo, hi]
}

/// The number at `path` of a typed model file, for the paths of the blocks' numbers
/// (`controller.neural_delay_s`, `controller.activation.*_tau_s`,
/// `controller.reference_weights.<i>`, `passive.<joint>.*`, `contacts.<name>.*`, `belt.*`,
/// `segments.<segment>.*`, `gravity_mps2`), list entries selected as [`lookup`] does; `None` for
/// any other path (or a block the model lacks), which [`with_values`] then reaches through the
/// model's JSON. Setting a number here gives the same model as [`with_values`], without the JSON
/// round trip that was a third of a rich fit's time.
pub fn typed_number_mut<'a>(m: &'a mut ModelFile, path: &str) -> Option<&'a mut f64> {
    use crate::modelfile::SegmentRef;
    let mut it = path.split('.');
    let first = it.next()?;
    let matches = |r: &SegmentRef, key: &str, pos: usize| match r {
        SegmentRef::Name(n) => n == key,
        SegmentRef::Index(_) => key.parse::<usize>() == Ok(pos),
    };
    let pick = |key: &str, len: usize, hit: &dyn Fn(usize) -> bool| -> Option<usize> {
        match key.parse::<usize>() {
            Ok(i) if i < len => Some(i),
            Ok(_) => None,
            Err(_) => (0..len).find(|&i| hit(i)),
        }
    };
    let out: &mut f64 = match first {
        "gravity_mps2" => &mut m.gravity_mps2,
        "controller" => {
            let c = &mut m.controller;
            match it.next()? {
                "neural_delay_s" => c.neural_delay_s.as_mut()?,
                "activation" => {
                    let a = c.activation.as_mut()?;
                    match it.next()? {
                        "excitation_tau_s" => &mut a.excitation_tau_s,
                        "activation_tau_s" => &mut a.activation_tau_s,
                        _ => return None,
                    }
                }
                "reference_weights" => {
                    let w = c.reference_weights.as_mut()?;
                    let i: usize = it.next()?.parse().ok()?;
                    w.get_mut(i)?
                }
                _ => return None,
            }
        }
        "passive" => {
            let v = m.passive.as_mut()?;
            let key = it.next()?;
            let i = pick(key, v.len(), &|i| matches(&v[i].joint, key, usize::MAX))?;
            let j = &mut v[i];
            match it.next()? {
                "stiffness_nm_per_rad" => &mut j.stiffness_nm_per_rad,
                "cubic_nm_per_rad3" => &mut j.cubic_nm_per_rad3,
                "damping_nms_per_rad" => &mut j.damping_nms_per_rad,
                _ => return None,
            }
        }
        "contacts" => {
            let v = m.contacts.as_mut()?;
            let key = it.next()?;
            let i = pick(key, v.len(), &|i| v[i].name.as_deref() == Some(key) || (v[i].name.is_none() && matches(&v[i].segment, key, usize::MAX)))?;
            let c = &mut v[i];
            match it.next()? {
                "at_m" => &mut c.at_m,
                "offset_m" => &mut c.offset_m,
                "toward_deg" => &mut c.toward_deg,
                "gap_m" => &mut c.gap_m,
                "stiffness_n_per_m" => &mut c.stiffness_n_per_m,
                "damping_ns_per_m" => &mut c.damping_ns_per_m,
                _ => return None,
            }
        }
        "belt" => {
            let b = m.belt.as_mut()?;
            match it.next()? {
                "at_m" => &mut b.at_m,
                "offset_m" => &mut b.offset_m,
                "stiffness_n_per_m" => &mut b.stiffness_n_per_m,
                "damping_ns_per_m" => &mut b.damping_ns_per_m,
                "slack_m" => &mut b.slack_m,
                _ => return None,
            }
        }
        "segments" => {
            let v = &mut m.segments;
            let key = it.next()?;
            let i = pick(key, v.len(), &|i| v[i].name == key)?;
            let sgm = &mut v[i];
            match it.next()? {
                "mass_kg" => &mut sgm.mass_kg,
                "length_m" => &mut sgm.length_m,
                "com_m" => &mut sgm.com_m,
                "inertia_kgm2" => &mut sgm.inertia_kgm2,
                "initial_angle_deg" => &mut sgm.initial_angle_deg,
                _ => return None,
            }
        }
        _ => return None,
    };
    if it.next().is_some() {
        return None;
    }
    Some(out)
}

/// Whether every free parameter of `free` is reached by [`typed_number_mut`] on `template`.
pub fn all_typed(template: &ModelFile, free: &[FreeParam]) -> bool {
    let mut m = template.clone();
    free.iter().all(|f| typed_number_mut(&mut m, &f.path).is_some())
}

/// [`with_values`] on the typed template (every path reached by [`typed_number_mut`], see
/// [`all_typed`]): the same model, validated the same way.
pub fn with_values_typed(template: &ModelFile, free: &[FreeParam], values: &[f64]) -> std::result::Result<ModelFile, String> {
    let mut m = template.clone();
    for (f, &v) in free.iter().zip(values) {
        let v = effective_value(&f.path, v);
        if !v.is_finite() {
            return Err(format!("{} = {v} is not finite", f.path));
        }
        *typed_number_mut(&mut m, &f.path).ok_or_else(|| format!("{}: no such number", f.path))? = v;
    }
    m.validate(Path::new("<candidate>")).map_err(|e| e.to_string())?;
    Ok(m)
}

/// A template's JSON with the free parameters set: the model it stands for, or the reason the
/// values make no valid model file.
pub fn with_values(template_json: &Value, free: &[FreeParam], values: &[f64]) -> std::result::Result<ModelFile, String> {
    let mut json = template_json.clone();
    for (f, &v) in free.iter().zip(values) {
        let v = effective_value(&f.path, v);
        *lookup(&mut json, &f.path)? = serde_json::Number::from_f64(v).map(Value::Number).ok_or_else(|| format!("{} = {v} is not finite", f.path))?;
    }
    let m: ModelFile = serde_json::from_value(json).map_err(|e| e.to_string())?;
    m.validate(Path::new("<candidate>")).map_err(|e| e.to_string())?;
    Ok(m)
}

// The freed numbers of a combined (2.5D) model, set on the typed file.

/// The numbers of a combined model that a fit may free besides the gains and `Tr`: the neural
/// delay, the two activation time constants and the reference weights
/// (`controller.reference_weights.K`).
pub const FREE_PATHS: &[&str] = &["controller.neural_delay_s", "controller.activation.excitation_tau_s", "controller.activation.activation_tau_s"];

/// The belt's numbers a combined fit may free (`belt.<field>`).
pub const BELT_FREE_FIELDS: &[&str] = &["stiffness_n_per_m", "damping_ns_per_m", "slack_m"];

/// Whether `path` is a number [`set_free`] sets: the controller's above,
/// `controller.reference_weights.K`, `passive.<joint>.{stiffness_nm_per_rad,
/// damping_nms_per_rad, cubic_nm_per_rad3}` (an entry acting in both planes),
/// `contacts.<name>.{stiffness_n_per_m, damping_ns_per_m}` and
/// `belt.{stiffness_n_per_m, damping_ns_per_m, slack_m}`.
pub fn is_free_path(path: &str) -> bool {
    FREE_PATHS.contains(&path) || path.strip_prefix("controller.reference_weights.").is_some_and(|k| k.parse::<usize>().is_ok()) || block_path(path).is_some()
}

/// Whether the combined model `m` has the number `path` ([`is_free_path`]) names: its block
/// entry (the joint acting in both planes, the named contact, the belt) or the reference weight
/// of an existing segment; the controller's numbers always.
pub fn has_free(m: &crate::modelfile::combined::CombinedFile, path: &str) -> bool {
    if block_path(path).is_some() {
        return block_number(&mut m.clone(), path).is_some();
    }
    match path.strip_prefix("controller.reference_weights.") {
        Some(k) => k.parse::<usize>().is_ok_and(|k| k < m.segments.len()),
        None => FREE_PATHS.contains(&path),
    }
}

/// `(block, entry name, field)` of a `passive.`, `contacts.` or `belt.` path (the belt's entry
/// name is empty).
fn block_path(path: &str) -> Option<(&str, &str, &str)> {
    if let Some(field) = path.strip_prefix("belt.") {
        return BELT_FREE_FIELDS.contains(&field).then_some(("belt", "", field));
    }
    let mut it = path.splitn(3, '.');
    let (b, name, field) = (it.next()?, it.next()?, it.next()?);
    let ok = match b {
        "passive" => matches!(field, "stiffness_nm_per_rad" | "damping_nms_per_rad" | "cubic_nm_per_rad3"),
        "contacts" => matches!(field, "stiffness_n_per_m" | "damping_ns_per_m"),
        _ => false,
    };
    ok.then_some((b, name, field))
}

/// The number a block path names, if the model has that entry.
fn block_number<'m>(m: &'m mut crate::modelfile::combined::CombinedFile, path: &str) -> Option<&'m mut f64> {
    let (b, name, field) = block_path(path)?;
    let names: Vec<String> = m.segments.iter().map(|s| s.name.clone()).collect();
    let names: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    match b {
        "passive" => {
            let k = names.iter().position(|n| *n == name)?;
            let p = m.passive.as_mut()?.iter_mut().find(|p| p.plane.is_none() && p.joint.resolve(&names) == Some(k))?;
            Some(match field {
                "stiffness_nm_per_rad" => &mut p.stiffness_nm_per_rad,
                "damping_nms_per_rad" => &mut p.damping_nms_per_rad,
                _ => &mut p.cubic_nm_per_rad3,
            })
        }
        "belt" => {
            let b = m.belt.as_mut()?;
            Some(match field {
                "stiffness_n_per_m" => &mut b.stiffness_n_per_m,
                "damping_ns_per_m" => &mut b.damping_ns_per_m,
                _ => &mut b.slack_m,
            })
        }
        _ => {
            let c = m.contacts.as_mut()?.iter_mut().find(|c| c.name.as_deref() == Some(name))?;
            Some(if field == "stiffness_n_per_m" { &mut c.stiffness_n_per_m } else { &mut c.damping_ns_per_m })
        }
    }
}

/// Set the freed number `path` ([`is_free_path`]) of a combined model to `v`; other paths (and
/// block entries the model does not have) are left alone.
pub fn set_free(m: &mut crate::modelfile::combined::CombinedFile, path: &str, v: f64) {
    if let Some(x) = block_number(m, path) {
        *x = v;
        return;
    }
    let c = &mut m.controller;
    match path {
        "controller.neural_delay_s" => c.neural_delay_s = Some(v),
        "controller.activation.excitation_tau_s" => c.activation.get_or_insert_with(Default::default).excitation_tau_s = v,
        "controller.activation.activation_tau_s" => c.activation.get_or_insert_with(Default::default).activation_tau_s = v,
        _ => {
            if let Some(k) = path.strip_prefix("controller.reference_weights.").and_then(|k| k.parse::<usize>().ok()) {
                let n = m.segments.len();
                let w = m.controller.reference_weights.get_or_insert_with(|| vec![0.0; n]);
                if k < w.len() {
                    w[k] = v;
                }
            }
        }
    }
}

/// The freed number `path` of a combined model (0 where absent).
pub fn get_free(m: &crate::modelfile::combined::CombinedFile, path: &str) -> f64 {
    if block_path(path).is_some() {
        let mut c = m.clone();
        return block_number(&mut c, path).map_or(0.0, |x| *x);
    }
    let c = &m.controller;
    match path {
        "controller.neural_delay_s" => c.neural_delay_s.unwrap_or(0.0),
        "controller.activation.excitation_tau_s" => c.activation.map_or(0.0, |a| a.excitation_tau_s),
        "controller.activation.activation_tau_s" => c.activation.map_or(0.0, |a| a.activation_tau_s),
        _ => path
            .strip_prefix("controller.reference_weights.")
            .and_then(|k| k.parse::<usize>().ok())
            .and_then(|k| c.reference_weights.as_ref().and_then(|w| w.get(k).copied()))
            .unwrap_or(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::Plane;

    #[test]
    fn paths_reach_numbers_by_key_name_and_index() {
        let m = ModelFile::default_for(Plane::Sagittal);
        let mut j = serde_json::to_value(&m).unwrap();
        assert_eq!(lookup(&mut j, "segments.head.mass_kg").unwrap().as_f64(), Some(7.60));
        assert_eq!(lookup(&mut j, "segments.0.length_m").unwrap().as_f64(), Some(0.40));
        assert!(lookup(&mut j, "segments.neck.mass_kg").unwrap_err().contains("no entry"));
        assert!(lookup(&mut j, "segments.5").unwrap_err().contains("past its end"));
        let free = vec![FreeParam { path: "segments.head.mass_kg".into(), bounds: [1.0, 20.0] }];
        let m2 = with_values(&j, &free, &[9.5]).unwrap();
        assert_eq!(m2.segments[1].mass_kg, 9.5);
        assert!(with_values(&j, &free, &[-1.0]).is_err(), "a negative mass is refused by the model file's validation");
        assert!(free[0].log_scale());
    }

    #[test]
    fn typed_setter_gives_the_json_round_trips_model() {
        let mut m = crate::modelfile::blocks::example_model(Plane::Sagittal);
        m.contacts.as_mut().unwrap()[0].name = None;
        let j = serde_json::to_value(&m).unwrap();
        let paths = [
            "controller.neural_delay_s",
            "controller.activation.excitation_tau_s",
            "controller.reference_weights.1",
            "passive.head.damping_nms_per_rad",
            "passive.0.stiffness_nm_per_rad",
            "contacts.0.stiffness_n_per_m",
            "belt.slack_m",
            "segments.head.mass_kg",
        ];
        let free: Vec<FreeParam> = paths.iter().map(|p| FreeParam { path: p.to_string(), bounds: [0.0, 1.0] }).collect();
        assert!(all_typed(&m, &free));
        let vals = [0.0005, 0.013, 0.7, 1.25, 99.0, 12345.0, 0.02, 8.5];
        let a = with_values(&j, &free, &vals).unwrap();
        let b = with_values_typed(&m, &free, &vals).unwrap();
        assert_eq!(a, b);
        assert_eq!(b.controller.neural_delay_s, Some(0.0), "a delay below 1 ms is none");
        assert!(with_values_typed(&m, &free, &[0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 8.0]).is_err(), "a weight above 1 is refused");
        let mut mm = m.clone();
        assert!(typed_number_mut(&mut mm, "segments.neck.mass_kg").is_none());
        assert!(typed_number_mut(&mut mm, "controller.gains.0.kp_low").is_none());
    }
}

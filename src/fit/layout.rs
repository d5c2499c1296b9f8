//! The parameter vector of a fit as one type: named slots in a fixed order, with pack and
//! unpack, lookup by name, and the profile's split into outer and inner coordinates. Nothing
//! else in the crate computes a parameter's position.
//!
//! Order (the order of every fit file's `parameters` and of `summary.csv`): per segment, base
//! first, `<segment>.kp_low`, `<segment>.kd_low`, `<segment>.kp_high`, `<segment>.kd_high`;
//! then `reaction_time_s`; then the template's free parameters (`fit.free`, by path) in the
//! order of their paths sorted.

use super::free::FreeParam;
use crate::modelfile::{Gains, ModelFile};

/// The kind of a fitted parameter (its unit and search coordinate).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// A proportional gain, 1/s^2, searched in ln.
    Kp,
    /// A derivative gain, 1/s, searched in ln.
    Kd,
    /// The reaction time, s, searched linearly.
    ReactionTime,
    /// A free parameter searched linearly (its own unit).
    FreeLinear,
    /// A free parameter searched in ln (positive, spanning a factor 10 or more).
    FreeLog,
}

impl ParamKind {
    /// Whether the search coordinate is ln(value).
    pub fn is_log(self) -> bool {
        matches!(self, ParamKind::Kp | ParamKind::Kd | ParamKind::FreeLog)
    }
}

/// One of a segment's four gains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GainField {
    /// `kp_low`, before perception.
    KpLow,
    /// `kd_low`, before perception.
    KdLow,
    /// `kp_high`, from perception on.
    KpHigh,
    /// `kd_high`, from perception on.
    KdHigh,
}

impl GainField {
    /// The four fields in slot order.
    pub const ALL: [GainField; 4] = [GainField::KpLow, GainField::KdLow, GainField::KpHigh, GainField::KdHigh];

    /// The field's key in a model file (`kp_low`, ...).
    pub fn key(self) -> &'static str {
        match self {
            GainField::KpLow => "kp_low",
            GainField::KdLow => "kd_low",
            GainField::KpHigh => "kp_high",
            GainField::KdHigh => "kd_high",
        }
    }

    /// The parameter kind of this field.
    pub fn kind(self) -> ParamKind {
        match self {
            GainField::KpLow | GainField::KpHigh => ParamKind::Kp,
            GainField::KdLow | GainField::KdHigh => ParamKind::Kd,
        }
    }

    /// This field of `g`.
    pub fn get(self, g: &Gains) -> f64 {
        match self {
            GainField::KpLow => g.kp_low,
            GainField::KdLow => g.kd_low,
            GainField::KpHigh => g.kp_high,
            GainField::KdHigh => g.kd_high,
        }
    }

    /// Set this field of `g` to `v`.
    pub fn set(self, g: &mut Gains, v: f64) {
        match self {
            GainField::KpLow => g.kp_low = v,
            GainField::KdLow => g.kd_low = v,
            GainField::KpHigh => g.kp_high = v,
            GainField::KdHigh => g.kd_high = v,
        }
    }
}

/// What a slot of the parameter vector holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// A gain of segment `segment` (0-based, base first).
    Gain {
        /// The segment's index.
        segment: usize,
        /// Which of its gains.
        field: GainField,
    },
    /// `controller.reaction_time_s`.
    ReactionTime,
    /// Free parameter `index` of [`ParamLayout::free`].
    Free {
        /// Its position in the free list.
        index: usize,
    },
}

/// The fitted parameters of a model: names, kinds and positions.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamLayout {
    slots: Vec<Slot>,
    names: Vec<String>,
    n_segments: usize,
    free: Vec<FreeParam>,
}

impl ParamLayout {
    /// The base layout for segments named `segment_names`: four gains each, then `Tr`.
    pub fn base(segment_names: &[String]) -> ParamLayout {
        let mut slots = Vec::with_capacity(4 * segment_names.len() + 1);
        let mut names = Vec::with_capacity(slots.capacity());
        for (segment, s) in segment_names.iter().enumerate() {
            for field in GainField::ALL {
                slots.push(Slot::Gain { segment, field });
                names.push(format!("{s}.{}", field.key()));
            }
        }
        slots.push(Slot::ReactionTime);
        names.push("reaction_time_s".into());
        ParamLayout { slots, names, n_segments: segment_names.len(), free: Vec::new() }
    }

    /// The base layout followed by the free parameters `free`, named by their paths.
    pub fn with_free(segment_names: &[String], free: &[FreeParam]) -> ParamLayout {
        let mut l = Self::base(segment_names);
        for (index, f) in free.iter().enumerate() {
            l.slots.push(Slot::Free { index });
            l.names.push(f.path.clone());
        }
        l.free = free.to_vec();
        l
    }

    /// The free parameters (empty for the base layout).
    pub fn free(&self) -> &[FreeParam] {
        &self.free
    }

    /// Whether any free parameter is fitted.
    pub fn has_free(&self) -> bool {
        !self.free.is_empty()
    }

    /// The values of the free parameters within a full parameter vector, in free-list order.
    pub fn free_values(&self, values: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.free.len()];
        for (s, &v) in self.slots.iter().zip(values) {
            if let Slot::Free { index } = *s {
                out[index] = v;
            }
        }
        out
    }

    /// The base layout of `model`'s segments.
    pub fn of_model(model: &ModelFile) -> ParamLayout {
        let names: Vec<String> = model.segments.iter().map(|s| s.name.clone()).collect();
        Self::base(&names)
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether there are no parameters (never, for a valid model).
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Parameter names in slot order (`torso.kp_low`, ..., `reaction_time_s`).
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The slots in order.
    pub fn slots(&self) -> &[Slot] {
        &self.slots
    }

    /// Kind of parameter `i`.
    pub fn kind(&self, i: usize) -> ParamKind {
        match self.slots[i] {
            Slot::Gain { field, .. } => field.kind(),
            Slot::ReactionTime => ParamKind::ReactionTime,
            Slot::Free { index } if self.free[index].log_scale() => ParamKind::FreeLog,
            Slot::Free { .. } => ParamKind::FreeLinear,
        }
    }

    /// Kinds of every parameter, in slot order.
    pub fn kinds(&self) -> Vec<ParamKind> {
        (0..self.len()).map(|i| self.kind(i)).collect()
    }

    /// Position of the parameter named `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Position of gain `field` of segment `segment`.
    pub fn gain_index(&self, segment: usize, field: GainField) -> usize {
        self.slots.iter().position(|s| *s == Slot::Gain { segment, field }).expect("segment within the layout")
    }

    /// Positions of every segment's `kp_high` and `kd_high`.
    pub fn high_gain_indices(&self) -> Vec<usize> {
        (0..self.n_segments).flat_map(|k| [self.gain_index(k, GainField::KpHigh), self.gain_index(k, GainField::KdHigh)]).collect()
    }

    /// Position of the reaction time.
    pub fn reaction_time_index(&self) -> usize {
        self.slots.iter().position(|s| *s == Slot::ReactionTime).expect("every layout has a reaction time")
    }

    /// The parameter vector of `gains` (one per segment) and `reaction_time_s` (free
    /// parameters, if any, at the midpoints of their bounds).
    pub fn pack(&self, gains: &[Gains], reaction_time_s: f64) -> Vec<f64> {
        self.slots
            .iter()
            .map(|s| match *s {
                Slot::Gain { segment, field } => field.get(&gains[segment]),
                Slot::ReactionTime => reaction_time_s,
                Slot::Free { index } => 0.5 * (self.free[index].bounds[0] + self.free[index].bounds[1]),
            })
            .collect()
    }

    /// The parameter vector of a model: its gains, reaction time and the free parameters' values.
    pub fn pack_model(&self, model: &ModelFile) -> Vec<f64> {
        let mut v = self.pack(&model.controller.gains, model.controller.reaction_time_s);
        if self.has_free() {
            let mut json = serde_json::to_value(model).unwrap_or_default();
            for (s, x) in self.slots.iter().zip(v.iter_mut()) {
                if let Slot::Free { index } = *s {
                    if let Some(y) = super::free::lookup(&mut json, &self.free[index].path).ok().and_then(|y| y.as_f64()) {
                        *x = y;
                    }
                }
            }
        }
        v
    }

    /// The parameter vector of `model` where it has the parameter, else of `fallback` (a warm
    /// start from a simpler structure: its gains and `Tr`, the free parameters it lacks at the
    /// template's values).
    pub fn pack_model_or(&self, model: &ModelFile, fallback: &ModelFile) -> Vec<f64> {
        let mut v = self.pack(&model.controller.gains, model.controller.reaction_time_s);
        if self.has_free() {
            let mut json = serde_json::to_value(model).unwrap_or_default();
            let mut fb = serde_json::to_value(fallback).unwrap_or_default();
            for (s, x) in self.slots.iter().zip(v.iter_mut()) {
                if let Slot::Free { index } = *s {
                    let p = &self.free[index].path;
                    let got = super::free::lookup(&mut json, p).ok().and_then(|y| y.as_f64());
                    if let Some(y) = got.or_else(|| super::free::lookup(&mut fb, p).ok().and_then(|y| y.as_f64())) {
                        *x = y;
                    }
                }
            }
        }
        v
    }

    /// Gains per segment and the reaction time from a parameter vector.
    pub fn unpack(&self, values: &[f64]) -> (Vec<Gains>, f64) {
        let mut gains = vec![Gains { kp_low: 0.0, kd_low: 0.0, kp_high: 0.0, kd_high: 0.0 }; self.n_segments];
        let mut tr = 0.0;
        for (s, &v) in self.slots.iter().zip(values) {
            match *s {
                Slot::Gain { segment, field } => field.set(&mut gains[segment], v),
                Slot::ReactionTime => tr = v,
                Slot::Free { .. } => {}
            }
        }
        (gains, tr)
    }

    /// Write the gains and the reaction time of a parameter vector into `model`'s controller
    /// (free parameters go through [`super::free::with_values`]).
    pub fn apply(&self, values: &[f64], model: &mut ModelFile) {
        let (gains, tr) = self.unpack(values);
        model.controller.gains = gains;
        model.controller.reaction_time_s = tr;
    }

    /// The split of the profiled cost: outer coordinates searched by the optimiser (per segment
    /// `kp_low`, `kd_low`, then `Tr`) and, per segment, the inner pair (`kp_high`, `kd_high`)
    /// solved inside every outer evaluation.
    pub fn profile(&self) -> ProfileLayout {
        let mut outer = Vec::with_capacity(2 * self.n_segments + 1);
        let mut kp_low_outer = Vec::with_capacity(self.n_segments);
        let mut kd_low_outer = Vec::with_capacity(self.n_segments);
        let mut inner = Vec::with_capacity(self.n_segments);
        for k in 0..self.n_segments {
            kp_low_outer.push(outer.len());
            outer.push(self.gain_index(k, GainField::KpLow));
            kd_low_outer.push(outer.len());
            outer.push(self.gain_index(k, GainField::KdLow));
            inner.push((self.gain_index(k, GainField::KpHigh), self.gain_index(k, GainField::KdHigh)));
        }
        let reaction_time_outer = outer.len();
        outer.push(self.reaction_time_index());
        ProfileLayout { outer, kp_low_outer, kd_low_outer, reaction_time_outer, inner }
    }
}

/// Positions of the profile's coordinates (see [`ParamLayout::profile`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProfileLayout {
    /// For each outer coordinate, its position in the full parameter vector.
    pub outer: Vec<usize>,
    /// Per segment, the outer position of its `kp_low`.
    pub kp_low_outer: Vec<usize>,
    /// Per segment, the outer position of its `kd_low`.
    pub kd_low_outer: Vec<usize>,
    /// The outer position of the reaction time.
    pub reaction_time_outer: usize,
    /// Per segment, the full positions of its (`kp_high`, `kd_high`).
    pub inner: Vec<(usize, usize)>,
}

impl ProfileLayout {
    /// Number of outer coordinates.
    pub fn outer_dim(&self) -> usize {
        self.outer.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_inverts_unpack_and_names_index() {
        let l = ParamLayout::base(&["torso".into(), "head".into()]);
        assert_eq!(l.len(), 9);
        let v: Vec<f64> = (0..9).map(|i| 1.0 + i as f64).collect();
        let (g, tr) = l.unpack(&v);
        assert_eq!(l.pack(&g, tr), v);
        assert_eq!(l.index("head.kd_high"), Some(7));
        assert_eq!(l.gain_index(1, GainField::KdHigh), 7);
        assert_eq!(l.reaction_time_index(), 8);
        let p = l.profile();
        assert_eq!(p.outer, vec![0, 1, 4, 5, 8]);
        assert_eq!(p.inner, vec![(2, 3), (6, 7)]);
        assert_eq!((p.kp_low_outer.clone(), p.reaction_time_outer), (vec![0, 2], 4));
    }
}

//! Signals at the bottom of every layer: the plane a model lives in, the vehicle's in-plane
//! acceleration (the pulse), standard gravity, onset detection as `../shared/spec/model.md`
//! defines it, and the one linear interpolation every resampler builds on.
//!
//! Nothing here knows about models, controllers, datasets or fits.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Standard gravity, the unit `g` of the acceleration columns (m/s^2).
pub const G0_MPS2: f64 = 9.80665;

/// The plane a planar model lives in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Plane {
    /// Rotation about +y; positive angle = forward flexion; `a_h = a_x`.
    Sagittal,
    /// Rotation about +x; positive angle = lean to the occupant's right; `a_h = -a_y`.
    Lateral,
}

impl Plane {
    /// The model-file spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Plane::Sagittal => "sagittal",
            Plane::Lateral => "lateral",
        }
    }
    /// The angle column suffix: `pitch` (sagittal) or `roll` (lateral).
    pub fn angle_word(self) -> &'static str {
        match self {
            Plane::Sagittal => "pitch",
            Plane::Lateral => "roll",
        }
    }
    /// Column name of a segment's relative angle, e.g. `torso_pitch_deg`.
    pub fn angle_column(self, segment: &str) -> String {
        format!("{segment}_{}_deg", self.angle_word())
    }
}

/// The vehicle's in-plane horizontal acceleration `a_h` (m/s^2), linear between samples and held
/// outside them.
#[derive(Debug, Clone, PartialEq)]
pub struct Pulse {
    /// Sample times, s, strictly increasing.
    pub time_s: Vec<f64>,
    /// In-plane horizontal acceleration `a_h`, m/s^2.
    pub a_h_mps2: Vec<f64>,
}

impl Pulse {
    /// A pulse from strictly increasing sample times and values of equal length (at least one).
    pub fn new(time_s: Vec<f64>, a_h_mps2: Vec<f64>) -> Result<Pulse> {
        if time_s.is_empty() || time_s.len() != a_h_mps2.len() {
            return Err(Error::Invalid(format!(
                "a pulse needs at least one sample and as many accelerations as times ({} times, {} accelerations)",
                time_s.len(),
                a_h_mps2.len()
            )));
        }
        if let Some(i) = time_s.windows(2).position(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater)) {
            return Err(Error::Invalid(format!("pulse times must increase strictly (sample {} at {} s)", i + 2, time_s[i + 1])));
        }
        if time_s.iter().chain(&a_h_mps2).any(|v| !v.is_finite()) {
            return Err(Error::Invalid("pulse values must be finite".into()));
        }
        Ok(Pulse { time_s, a_h_mps2 })
    }

    /// `a_h(t)`: linear interpolation, held at the first/last value outside the samples.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        interp_clamped(&self.time_s, &self.a_h_mps2, t)
    }

    /// The input on the interval `[t, b]` between two integration knots, as `(a0, slope)` with
    /// `a_h(x) = a0 + slope (x - t)`: the pulse segment holding the interval's midpoint (knots
    /// and sample times may differ by rounding), held outside the samples. `cursor` is the index
    /// of that segment's first sample, advanced monotonically between calls.
    #[inline]
    pub fn segment_on(&self, t: f64, b: f64, cursor: &mut usize) -> (f64, f64) {
        let (ts, av) = (&self.time_s, &self.a_h_mps2);
        let mid = 0.5 * (t + b);
        while *cursor + 1 < ts.len() && ts[*cursor + 1] <= mid {
            *cursor += 1;
        }
        if mid < ts[0] || *cursor + 1 >= ts.len() {
            (self.at(t), 0.0)
        } else {
            let c = *cursor;
            let sl = (av[c + 1] - av[c]) / (ts[c + 1] - ts[c]);
            (av[c] + sl * (t - ts[c]), sl)
        }
    }

    /// The first sample time, where every simulation starts, s.
    pub fn t_start(&self) -> f64 {
        self.time_s[0]
    }

    /// The onset as the spec defines it (0.05 g held for 20 ms), if any.
    pub fn detect_onset(&self) -> Option<f64> {
        detect_onset(&self.time_s, &self.a_h_mps2)
    }
}

/// The vehicle's acceleration in both directions, m/s^2, on one time base.
#[derive(Debug, Clone, PartialEq)]
pub struct Loads {
    /// `a_x(t)`, forward positive.
    pub x: Pulse,
    /// `a_y(t)`, to the occupant's left positive.
    pub y: Pulse,
}

impl Loads {
    /// Both components from one time base (validated like a pulse).
    pub fn new(time_s: Vec<f64>, a_x_mps2: Vec<f64>, a_y_mps2: Vec<f64>) -> Result<Loads> {
        Ok(Loads { x: Pulse::new(time_s.clone(), a_x_mps2)?, y: Pulse::new(time_s, a_y_mps2)? })
    }
    /// The onset of `combined.md`: `model.md`'s rule on `max(|a_x|, |a_y|)`.
    pub fn detect_onset(&self) -> Option<f64> {
        let m: Vec<f64> = self.x.a_h_mps2.iter().zip(&self.y.a_h_mps2).map(|(a, b)| a.abs().max(b.abs())).collect();
        detect_onset(&self.x.time_s, &m)
    }
    /// The first sample time.
    pub fn t_start(&self) -> f64 {
        self.x.t_start()
    }
}

/// Linear interpolation between `(t0, a)` and `(t1, b)` at `t` (`t0 != t1`; `t` outside
/// `[t0, t1]` extrapolates): `a + (b - a) (t - t0) / (t1 - t0)`, the one formula behind every
/// resampler of the crate (pulse, channels, corridors, ratings, ARCGen).
#[inline]
pub fn lerp(t0: f64, t1: f64, a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * (t - t0) / (t1 - t0)
}

/// Linear interpolation of `(ts, vs)` at `t`, held at the first and last value outside the
/// samples (as `np.interp`). `ts` strictly increasing and not empty, `vs` as long.
#[inline]
pub fn interp_clamped(ts: &[f64], vs: &[f64], t: f64) -> f64 {
    let n = ts.len().min(vs.len());
    if t <= ts[0] {
        return vs[0];
    }
    if t >= ts[n - 1] {
        return vs[n - 1];
    }
    let i = ts[..n].partition_point(|&x| x <= t); // ts[i-1] <= t < ts[i]
    lerp(ts[i - 1], ts[i], vs[i - 1], vs[i], t)
}

/// Linear interpolation of `(ts, vs)` at `t`, extrapolated with the end segments outside the
/// samples (as SciPy's `interp1d(kind="linear", fill_value="extrapolate")`). `ts` strictly
/// increasing and not empty, `vs` as long; one sample gives its value everywhere.
#[inline]
pub fn interp_extrapolated(ts: &[f64], vs: &[f64], t: f64) -> f64 {
    let n = ts.len().min(vs.len());
    if n == 1 {
        return vs[0];
    }
    // searchsorted(ts, t, side="left"), clipped to 1 ..= n - 1
    let i = ts[..n].partition_point(|&x| x < t).clamp(1, n - 1);
    lerp(ts[i - 1], ts[i], vs[i - 1], vs[i], t)
}

/// Threshold on `|a_h|`: 0.05 g.
pub const ONSET_THRESHOLD_G: f64 = 0.05;
/// How long `|a_h|` must stay at or above the threshold: 20 ms.
pub const ONSET_HOLD_S: f64 = 0.020;

/// The first sample time `t_i` such that every sample in `[t_i, t_i + 20 ms]` (inclusive) has
/// `|a_h| >= 0.05 g`. `None` if there is no such time (including when the record ends before
/// `t_i + 20 ms` is reached).
pub fn detect_onset(time_s: &[f64], a_h_mps2: &[f64]) -> Option<f64> {
    let thr = ONSET_THRESHOLD_G * G0_MPS2;
    let n = time_s.len().min(a_h_mps2.len());
    // Tolerance for the 20 ms comparison on sample times written with rounding (e.g. 0.01 steps).
    let eps = 1e-9;
    let mut i = 0;
    while i < n {
        if a_h_mps2[i].abs() < thr {
            i += 1;
            continue;
        }
        let end = time_s[i] + ONSET_HOLD_S + eps;
        let mut j = i;
        let mut ok = true;
        while j < n && time_s[j] <= end {
            if a_h_mps2[j].abs() < thr {
                ok = false;
                break;
            }
            j += 1;
        }
        if ok {
            // The window must be covered by the record.
            if j == n && time_s[n - 1] < time_s[i] + ONSET_HOLD_S - eps {
                return None;
            }
            return Some(time_s[i]);
        }
        // Restart after the failing sample.
        i = j + 1;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn onset_needs_20_ms_above_threshold() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let mut a = vec![0.0; 100];
        // a spike at 0.10 (one sample) is not an onset
        a[10] = -1.0;
        // sustained from 0.30
        for v in a.iter_mut().skip(30) {
            *v = -0.06 * G0_MPS2;
        }
        assert_eq!(detect_onset(&t, &a), Some(0.30));
        // two samples (0.10, 0.11) are 10 ms: not enough; three samples (0.10..0.12) are 20 ms
        let mut b = vec![0.0; 100];
        b[10] = 1.0;
        b[11] = 1.0;
        assert_eq!(detect_onset(&t, &b), None);
        b[12] = 1.0;
        assert_eq!(detect_onset(&t, &b), Some(0.10));
    }
}

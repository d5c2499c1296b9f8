//! The 2.5D controller (`../shared/spec/combined.md`, "The controller"): computed torque in the
//! `2n` generalised coordinates, each with its own gains (the sagittal set on the `theta` rows,
//! the lateral set on the `psi` rows), low before its plane's perception time and high after,
//! with the perceived disturbance `(a^_x, a^_y)` of each plane from its own `tp`. Two internal
//! models: `coupled` (`E = M^ v + b^ - Q^_field(q, a^)` with the 2.5D chain) and `planar` (two
//! planar laws superposed, each on its own plane's angles). Reference weights, a neural delay
//! and activation lags as `extensions.md`, coordinate by coordinate with the same numbers in both
//! planes. Like the planar controller it meets the plant at sensed angles, rates and time in,
//! generalised torques out.

// The numeric kernels follow the spec's sums over segment indices.
#![allow(clippy::needless_range_loop)]

use crate::model::combined::{all_axes, Chain25, Trig25};
use crate::modelfile::combined::{CombinedFile, InternalModel};
use crate::modelfile::{Feedforward, Gains};
use crate::signal::Loads;
use nalgebra::{SMatrix, SVector};

/// Gains and timing per coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule25<const Q: usize> {
    /// `kp` before the row's `tp`.
    pub kp_low: SVector<f64, Q>,
    /// `kd` before.
    pub kd_low: SVector<f64, Q>,
    /// `kp` from `tp` on.
    pub kp_high: SVector<f64, Q>,
    /// `kd` from `tp` on.
    pub kd_high: SVector<f64, Q>,
    /// `[tp_sagittal, tp_lateral]`, s.
    pub tp_s: [f64; 2],
    /// `[Tr_sagittal, Tr_lateral]`, s.
    pub reaction_time_s: [f64; 2],
    /// How the maneuver is perceived.
    pub feedforward: Feedforward,
}

impl<const Q: usize> Schedule25<Q> {
    /// From the gains per plane (`sag`, `lat`: one set per segment), the onset and `Tr` per plane.
    pub fn new(sag: &[Gains], lat: &[Gains], onset_s: f64, tr: [f64; 2], feedforward: Feedforward) -> Self {
        let n = Q / 2;
        let g = |i: usize| if i < n { &sag[i] } else { &lat[i - n] };
        Schedule25 {
            kp_low: SVector::from_fn(|i, _| g(i).kp_low),
            kd_low: SVector::from_fn(|i, _| g(i).kd_low),
            kp_high: SVector::from_fn(|i, _| g(i).kp_high),
            kd_high: SVector::from_fn(|i, _| g(i).kd_high),
            tp_s: [onset_s + tr[0], onset_s + tr[1]],
            reaction_time_s: tr,
            feedforward,
        }
    }
    /// The later perception time.
    pub fn tp_late(&self) -> f64 {
        self.tp_s[0].max(self.tp_s[1])
    }
}

/// The 2.5D controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Controller25<const Q: usize> {
    /// The internal model's chain.
    pub internal: Chain25<Q>,
    /// Which law.
    pub kind: InternalModel,
    /// Gains and timing.
    pub schedule: Schedule25<Q>,
    /// Demand posture: the plant's initial coordinates.
    pub q0: SVector<f64, Q>,
    /// Reference weights per segment (first n entries).
    pub weights: SVector<f64, Q>,
    /// Neural delay, s.
    pub delay_s: f64,
    /// Lag time constants in series.
    pub lags: [f64; 2],
    /// Number of lags.
    pub n_lags: usize,
}

impl<const Q: usize> Controller25<Q> {
    /// The controller of a (validated) combined model file with the given schedule.
    pub fn new(m: &CombinedFile, schedule: Schedule25<Q>) -> Self {
        let n = m.segments.len();
        let internal = Chain25::<Q>::new(m.internal_segments.as_deref().unwrap_or(&m.segments), m.gravity_mps2);
        let q0 = SVector::<f64, Q>::from_fn(|i, _| if i < n { m.segments[i].initial_deg()[0] } else { m.segments[i - n].initial_deg()[1] }.to_radians());
        let c = &m.controller;
        let weights = SVector::<f64, Q>::from_fn(|k, _| if k < n { c.reference_weights.as_ref().map_or(0.0, |w| w[k]) } else { 0.0 });
        let lv = c.activation.map(|a| a.lags()).unwrap_or_default();
        let mut lags = [0.0; 2];
        lags[..lv.len()].copy_from_slice(&lv);
        Controller25 { internal, kind: c.internal_model, schedule, q0, weights, delay_s: c.neural_delay_s.unwrap_or(0.0), lags, n_lags: lv.len() }
    }

    /// The perceived disturbance `(a^_x, a^_y)` at the present time `t`, given `a(t)`.
    #[inline]
    pub fn perceived(&self, t: f64, a_now: [f64; 2], loads: &Loads) -> [f64; 2] {
        let s = &self.schedule;
        let mut out = [0.0; 2];
        for p in 0..2 {
            if t < s.tp_s[p] {
                continue;
            }
            out[p] = match s.feedforward {
                Feedforward::Perceived => a_now[p],
                Feedforward::Delayed => (if p == 0 { &loads.x } else { &loads.y }).at(t - s.reaction_time_s[p]),
                Feedforward::None => 0.0,
            };
        }
        out
    }

    /// Commanded accelerations `v`, plane by plane with the reference weights.
    #[inline]
    pub fn demand(&self, t: f64, q: &SVector<f64, Q>, w: &SVector<f64, Q>) -> SVector<f64, Q> {
        let n = Q / 2;
        let s = &self.schedule;
        let mut v = SVector::<f64, Q>::zeros();
        for p in 0..2 {
            let high = t >= s.tp_s[p];
            for k in 0..n {
                let r = p * n + k;
                let (kp, kd) = if high { (s.kp_high[r], s.kd_high[r]) } else { (s.kp_low[r], s.kd_low[r]) };
                let (e, ed, below) = if k == 0 {
                    (q[r] - self.q0[r], w[r], 0.0)
                } else {
                    let wk = self.weights[k];
                    (q[r] - wk * q[r - 1] - (self.q0[r] - wk * self.q0[r - 1]), w[r] - wk * w[r - 1], wk * v[r - 1])
                };
                v[r] = below - kd * ed - kp * e;
            }
        }
        v
    }

    /// Generalised command torques for the sensed state `(q, w)` (sines and cosines `tr`) at
    /// time `t` with the perceived disturbance `a_hat`.
    #[inline(always)]
    pub fn command(&self, t: f64, tr: &Trig25<Q>, q: &SVector<f64, Q>, w: &SVector<f64, Q>, a_hat: [f64; 2]) -> SVector<f64, Q> {
        let v = self.demand(t, q, w);
        let ch = &self.internal;
        let n = Q / 2;
        match self.kind {
            InternalModel::Coupled => ch.inverse_dynamics(tr, &all_axes(tr, n), w, &v, [-a_hat[0], -a_hat[1], -ch.gravity_mps2]),
            InternalModel::Planar => {
                // The sagittal law on the theta rows (a^_h = a^_x), the lateral one on the psi
                // rows (a^_h = -a^_y): M(phi) v + b(phi, phi') - G (g sin phi - a^_h cos phi).
                let mut e = SVector::<f64, Q>::zeros();
                for (p, a_h) in [(0usize, a_hat[0]), (1usize, -a_hat[1])] {
                    let o = p * n;
                    let mut m = SMatrix::<f64, Q, Q>::zeros();
                    for j in 0..n {
                        let (sj, cj) = (tr.s[o + j], tr.c[o + j]);
                        e[o + j] -= ch.gamma[j] * (ch.gravity_mps2 * sj - a_h * cj);
                        m[(j, j)] = ch.mu[(j, j)] + if p == 0 { ch.j_sag[j] } else { ch.j_lat[j] };
                        for k in (j + 1)..n {
                            let (sk, ck) = (tr.s[o + k], tr.c[o + k]);
                            let cjk = ch.mu[(j, k)];
                            let cos = cj * ck + sj * sk;
                            let sin = sj * ck - cj * sk;
                            m[(j, k)] = cjk * cos;
                            m[(k, j)] = cjk * cos;
                            e[o + j] += cjk * sin * w[o + k] * w[o + k];
                            e[o + k] -= cjk * sin * w[o + j] * w[o + j];
                        }
                    }
                    for j in 0..n {
                        let mut s = 0.0;
                        for k in 0..n {
                            s += m[(j, k)] * v[o + k];
                        }
                        e[o + j] += s;
                    }
                }
                e
            }
        }
    }
}

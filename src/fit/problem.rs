//! One trial in one plane as an optimisation problem: parameters in a unit cube, the cost of the
//! spec (sum over angle channels of w_c RMSE / max(peak, 1 deg)), and the per-channel residuals
//! (simulated - measured, deg) that the local identifiability analysis weights itself.

pub use super::layout::ParamKind;
use super::layout::{ParamLayout, Slot};
use crate::control::Schedule;
use crate::signal::Pulse;
use crate::sim::closed_form::{sse_lanes, sse_uniform, sweep, transition, SSE_LANES};
use crate::sim::{Prepared, SimOptions};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};

/// Search bounds. Gains are searched in log space, the reaction time linearly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    /// Proportional gains, 1/s^2.
    pub kp: [f64; 2],
    /// Derivative gains, 1/s.
    pub kd: [f64; 2],
    /// Reaction time, s.
    pub reaction_time_s: [f64; 2],
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds { kp: [1.0, 250.0], kd: [0.5, 40.0], reaction_time_s: [0.03, 0.25] }
    }
}

impl Bounds {
    /// Check that each range is finite with lower < upper, and that gain lower bounds are positive
    /// (log space) and the reaction time's non-negative.
    ///
    /// Errors: a message naming the offending bound and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        for (name, b, positive) in [("kp", self.kp, true), ("kd", self.kd, true), ("reaction_time_s", self.reaction_time_s, false)] {
            let ok = b[0].is_finite() && b[1].is_finite() && b[0] < b[1] && (!positive || b[0] > 0.0) && b[0] >= 0.0;
            if !ok {
                return Err(format!(
                    "bounds `{name}` = [{}, {}]; expected finite lower < upper{}",
                    b[0],
                    b[1],
                    if positive { ", lower > 0 (log space)" } else { ", lower >= 0" }
                ));
            }
        }
        Ok(())
    }
}

/// Map between the unit cube and physical parameter values.
#[derive(Debug, Clone)]
pub struct ParamSpace {
    /// What each coordinate is.
    pub layout: ParamLayout,
    /// The search bounds by kind.
    pub bounds: Bounds,
}

impl ParamSpace {
    /// Number of parameters.
    pub fn dim(&self) -> usize {
        self.layout.len()
    }
    /// Search bounds of parameter `i`, in its own unit.
    fn range(&self, i: usize) -> [f64; 2] {
        match self.layout.slots()[i] {
            Slot::Free { index } => self.layout.free()[index].bounds,
            _ => match self.layout.kind(i) {
                ParamKind::Kp => self.bounds.kp,
                ParamKind::Kd => self.bounds.kd,
                _ => self.bounds.reaction_time_s,
            },
        }
    }
    /// "Natural" coordinate: ln(value) for gains and log-scaled free parameters, else the value.
    pub fn natural_from_value(&self, i: usize, v: f64) -> f64 {
        if self.layout.kind(i).is_log() {
            v.ln()
        } else {
            v
        }
    }
    /// Inverse of [`ParamSpace::natural_from_value`]: exp(z) for gains and log-scaled free
    /// parameters, else `z` itself.
    pub fn value_from_natural(&self, i: usize, z: f64) -> f64 {
        if self.layout.kind(i).is_log() {
            z.exp()
        } else {
            z
        }
    }
    /// Natural coordinate range of parameter `i`.
    pub fn natural_range(&self, i: usize) -> [f64; 2] {
        let r = self.range(i);
        [self.natural_from_value(i, r[0]), self.natural_from_value(i, r[1])]
    }
    /// Physical value of unit coordinate `u` (clamped to [0, 1]).
    pub fn value(&self, i: usize, u: f64) -> f64 {
        let [a, b] = self.natural_range(i);
        self.value_from_natural(i, a + (b - a) * u.clamp(0.0, 1.0))
    }
    /// Unit coordinate of the physical value `v` of parameter `i` (outside [0, 1] when `v` is
    /// outside the bounds).
    pub fn unit(&self, i: usize, v: f64) -> f64 {
        let [a, b] = self.natural_range(i);
        (self.natural_from_value(i, v) - a) / (b - a)
    }
    /// Physical values of the unit coordinates `u` (each clamped to [0, 1]).
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        u.iter().enumerate().map(|(i, &x)| self.value(i, x)).collect()
    }
}

/// One measured angle channel restricted to the window: valid samples only.
#[derive(Debug, Clone)]
pub struct Target {
    /// Channel name, e.g. `head_pitch_deg`.
    pub name: String,
    /// Index into the output times for each valid sample.
    pub index: Vec<usize>,
    /// Measured relative angle of each valid sample, deg.
    pub value_deg: Vec<f64>,
    /// max(peak |y| over the window, 1 deg).
    pub scale_deg: f64,
    /// Weight `w_c` of the channel in the cost.
    pub weight: f64,
}

/// The fit problem of one trial in one plane, for a chain of `N` segments.
pub struct TrialProblem<const N: usize> {
    /// The model with its internal model and schedule, ready to simulate.
    pub prepared: Prepared<N>,
    /// The trial's in-plane acceleration pulse.
    pub pulse: Pulse,
    /// Onset, s on the trial's time base.
    pub onset_s: f64,
    /// Sample times of the window (absolute, s).
    pub out_times: Vec<f64>,
    /// One target per segment, in segment order, then the belt force (kN) when the trial records
    /// it and the model has a belt.
    pub targets: Vec<Target>,
    /// Search space of the parameters.
    pub space: ParamSpace,
    /// Integration options.
    pub opts: SimOptions,
    /// Number of cost evaluations (simulations) so far; read with [`TrialProblem::evaluations`].
    pub evaluations: AtomicU64,
    /// The output times' spacing when it is uniform (within 1e-9 s), for the profile.
    pub uniform_dt_s: Option<f64>,
    /// Per target, the measured values at every output time, NaN where missing.
    pub dense_deg: Vec<Vec<f64>>,
    /// The inner grid of the profile with its transition matrices over the uniform spacing
    /// (the same for every segment: all segments share the gain bounds).
    pub grid: Option<Vec<GridPoint>>,
    /// The template as JSON, into which free parameters are written (`None` without them).
    pub template_json: Option<serde_json::Value>,
}

/// One point of the profile's inner grid.
#[derive(Debug, Clone, Copy)]
pub struct GridPoint {
    /// Unit coordinate of the grid point's Kp.
    pub a: f64,
    /// Unit coordinate of the grid point's Kd.
    pub b: f64,
    /// Kp of the grid point, 1/s^2.
    pub kp: f64,
    /// Kd of the grid point, 1/s.
    pub kd: f64,
    /// Exact transition matrix of `e'' + kd e' + kp e = 0` over the uniform output spacing.
    pub p_dt: [[f64; 2]; 2],
}

/// What one simulation gives the cost: per channel the residuals (sim - measured, deg).
pub struct Evaluation {
    /// Per channel, simulated - measured at the valid samples, deg.
    pub residuals_deg: Vec<Vec<f64>>,
    /// Per channel, the simulated angle at every output time, deg.
    pub simulated_deg: Vec<Vec<f64>>,
}

impl<const N: usize> TrialProblem<N> {
    /// Assemble a problem (derives the profile's dense targets and the uniform spacing).
    pub fn new(prepared: Prepared<N>, pulse: Pulse, onset_s: f64, out_times: Vec<f64>, targets: Vec<Target>, space: ParamSpace, opts: SimOptions) -> Self {
        let dense_deg = targets
            .iter()
            .map(|tg| {
                let mut v = vec![f64::NAN; out_times.len()];
                for (&i, &y) in tg.index.iter().zip(&tg.value_deg) {
                    v[i] = y;
                }
                v
            })
            .collect();
        let uniform_dt_s = if out_times.len() >= 2 {
            let h = out_times[1] - out_times[0];
            out_times.windows(2).all(|w| ((w[1] - w[0]) - h).abs() <= 1e-9).then_some(h)
        } else {
            None
        };
        let grid = uniform_dt_s.map(|h| {
            let mut g = Vec::with_capacity(INNER_GRID * INNER_GRID);
            for ia in 0..INNER_GRID {
                for ib in 0..INNER_GRID {
                    let a = (ia as f64 + 0.5) / INNER_GRID as f64;
                    let b = (ib as f64 + 0.5) / INNER_GRID as f64;
                    // Kp and Kd bounds are shared by all segments: use segment 0's coordinates.
                    let (ikp, ikd) = space.layout.profile().inner[0];
                    let kp = space.value(ikp, a);
                    let kd = space.value(ikd, b);
                    g.push(GridPoint { a, b, kp, kd, p_dt: transition(kp, kd, h) });
                }
            }
            g
        });
        TrialProblem {
            prepared,
            pulse,
            onset_s,
            out_times,
            targets,
            space,
            opts,
            evaluations: AtomicU64::new(0),
            uniform_dt_s,
            dense_deg,
            grid,
            template_json: None,
        }
    }

    /// Simulate at physical parameter values.
    pub fn evaluate_values(&self, values: &[f64]) -> Evaluation {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let (gains, tr) = self.space.layout.unpack(values);
        let rebuilt;
        let prepared = match &self.template_json {
            Some(json) => match super::free::with_values(json, self.space.layout.free(), &self.space.layout.free_values(values)) {
                Ok(m) => {
                    rebuilt = Prepared::<N>::new(&m);
                    &rebuilt
                }
                Err(_) => return self.infeasible(),
            },
            None => &self.prepared,
        };
        let sch = Schedule::<N>::new(&gains, self.onset_s, tr, prepared.feedforward);
        let mut out = vec![SVector::<f64, N>::zeros(); self.out_times.len()];
        let belt = self.targets.len() > N;
        let mut tension = vec![0.0; if belt { self.out_times.len() } else { 0 }];
        if belt {
            prepared.run_with_belt(&sch, &self.pulse, &self.out_times, &self.opts, &mut out, Some(&mut tension));
        } else {
            prepared.run(&sch, &self.pulse, &self.out_times, &self.opts, &mut out);
        }
        let mut residuals = Vec::with_capacity(self.targets.len());
        let mut simulated = Vec::with_capacity(self.targets.len());
        for (k, tg) in self.targets.iter().enumerate() {
            // Segment channels in deg; the belt channel (after them) in kN.
            let sim: Vec<f64> =
                if k < N { out.iter().map(|p| (p[k] - prepared.phi0[k]).to_degrees()).collect() } else { tension.iter().map(|t| t / 1000.0).collect() };
            residuals.push(tg.index.iter().zip(&tg.value_deg).map(|(&i, &y)| sim[i] - y).collect());
            simulated.push(sim);
        }
        Evaluation { residuals_deg: residuals, simulated_deg: simulated }
    }

    /// The evaluation of parameters that make no valid model (a free parameter outside what
    /// the model file allows): infinite residuals, so the cost is the largest number.
    fn infeasible(&self) -> Evaluation {
        Evaluation {
            residuals_deg: self.targets.iter().map(|t| vec![f64::INFINITY; t.index.len()]).collect(),
            simulated_deg: self.targets.iter().map(|_| vec![f64::NAN; self.out_times.len()]).collect(),
        }
    }

    /// The cost of the spec from residuals: `sum_c w_c RMSE_c / max(peak_c, 1 deg)`.
    pub fn cost_of(&self, ev: &Evaluation) -> f64 {
        let mut c = 0.0;
        for (tg, r) in self.targets.iter().zip(&ev.residuals_deg) {
            if r.is_empty() {
                continue;
            }
            let rmse = (r.iter().map(|e| e * e).sum::<f64>() / r.len() as f64).sqrt();
            c += tg.weight * rmse / tg.scale_deg;
        }
        if c.is_finite() {
            c
        } else {
            f64::MAX
        }
    }

    /// Cost at a point of the unit cube. Outside the cube the point is clamped and a quadratic
    /// penalty added, so that unbounded local searches (Nelder-Mead) are pulled back inside.
    pub fn cost_unit(&self, u: &[f64]) -> f64 {
        let mut pen = 0.0;
        for &x in u {
            let d = if x < 0.0 {
                -x
            } else if x > 1.0 {
                x - 1.0
            } else {
                0.0
            };
            pen += d * d;
        }
        let values = self.space.values(u);
        self.cost_of(&self.evaluate_values(&values)) + 10.0 * pen
    }

    /// Number of cost evaluations (simulations) so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations.load(Ordering::Relaxed)
    }
}

const RAD_TO_DEG: f64 = 180.0 / std::f64::consts::PI;

/// Grid points per axis of the inner (high-gain) search.
const INNER_GRID: usize = 6;
/// Nelder-Mead evaluations of the inner search after the grid.
const INNER_NM_EVALS: usize = 45;

/// A small bounded Nelder-Mead in two dimensions (points clamped to the unit square), for the
/// inner problem of the profile: cheap enough to run inside every outer evaluation.
fn nm2(f: &mut impl FnMut(f64, f64) -> f64, start: (f64, f64), step: f64, max_evals: usize) -> ((f64, f64), f64) {
    let c = |x: f64| x.clamp(0.0, 1.0);
    let mut pts = [
        (c(start.0), c(start.1)),
        (c(if start.0 + step <= 1.0 { start.0 + step } else { start.0 - step }), c(start.1)),
        (c(start.0), c(if start.1 + step <= 1.0 { start.1 + step } else { start.1 - step })),
    ];
    let mut val = [f(pts[0].0, pts[0].1), f(pts[1].0, pts[1].1), f(pts[2].0, pts[2].1)];
    let mut evals = 3;
    while evals < max_evals {
        // order
        let mut idx = [0, 1, 2];
        idx.sort_by(|&a, &b| val[a].total_cmp(&val[b]));
        pts = [pts[idx[0]], pts[idx[1]], pts[idx[2]]];
        val = [val[idx[0]], val[idx[1]], val[idx[2]]];
        if (val[2] - val[0]).abs() <= 1e-14 * val[0].abs().max(1e-300) {
            break;
        }
        let cen = ((pts[0].0 + pts[1].0) / 2.0, (pts[0].1 + pts[1].1) / 2.0);
        let refl = (c(cen.0 + (cen.0 - pts[2].0)), c(cen.1 + (cen.1 - pts[2].1)));
        let fr = f(refl.0, refl.1);
        evals += 1;
        if fr < val[0] {
            let exp = (c(cen.0 + 2.0 * (cen.0 - pts[2].0)), c(cen.1 + 2.0 * (cen.1 - pts[2].1)));
            let fe = f(exp.0, exp.1);
            evals += 1;
            if fe < fr {
                pts[2] = exp;
                val[2] = fe;
            } else {
                pts[2] = refl;
                val[2] = fr;
            }
        } else if fr < val[1] {
            pts[2] = refl;
            val[2] = fr;
        } else {
            let con = ((cen.0 + pts[2].0) / 2.0, (cen.1 + pts[2].1) / 2.0);
            let fc = f(con.0, con.1);
            evals += 1;
            if fc < val[2] {
                pts[2] = con;
                val[2] = fc;
            } else {
                for i in 1..3 {
                    pts[i] = ((pts[0].0 + pts[i].0) / 2.0, (pts[0].1 + pts[i].1) / 2.0);
                    val[i] = f(pts[i].0, pts[i].1);
                }
                evals += 2;
            }
        }
    }
    let mut b = 0;
    for i in 1..3 {
        if val[i] < val[b] {
            b = i;
        }
    }
    (pts[b], val[b])
}

impl<const N: usize> TrialProblem<N> {
    /// Whether the profile (closed-form high-gain phase) applies: perfect internal model and
    /// `perceived` feedforward.
    pub fn has_profile(&self) -> bool {
        self.prepared.closed_form(&self.opts) && !self.space.layout.has_free()
    }

    /// Dimension of the outer problem of the profile: two low gains per segment and Tr.
    pub fn outer_dim(&self) -> usize {
        self.space.layout.profile().outer_dim()
    }

    /// The profiled cost: for outer unit coordinates (per segment kp_low, kd_low; then Tr) the
    /// pre-perception motion is integrated once; after `tp` each segment follows its own
    /// decoupled error dynamics in closed form, so each segment's high gains are chosen by a
    /// separate two-dimensional search (grid, then Nelder-Mead) that minimises that channel's
    /// squared error, which minimises the whole cost for these outer values. Returns the cost
    /// (with the out-of-cube penalty) and the full unit vector.
    pub fn profile(&self, outer: &[f64]) -> (f64, Vec<f64>) {
        use crate::control::ComputedTorque;
        let lay = self.space.layout.profile();
        let mut pen = 0.0;
        for &x in outer {
            let d = if x < 0.0 {
                -x
            } else if x > 1.0 {
                x - 1.0
            } else {
                0.0
            };
            pen += d * d;
        }
        let mut full = vec![0.5; self.space.dim()];
        for (o, &i) in lay.outer.iter().enumerate() {
            full[i] = outer[o].clamp(0.0, 1.0);
        }
        let values = self.space.values(&full);
        let (gains, tr) = self.space.layout.unpack(&values);
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let sch = Schedule::<N>::new(&gains, self.onset_s, tr, self.prepared.feedforward);
        let ctrl = ComputedTorque { internal: self.prepared.internal, schedule: sch, phi_d: self.prepared.phi0 };
        let mut out = vec![SVector::<f64, N>::zeros(); self.out_times.len()];
        let pre = crate::sim::run_fast_pre(&ctrl, self.prepared.phi0, &self.pulse, &self.out_times, &self.opts, &mut out);
        let n_pre = pre.n_pre;
        let mut cost = 0.0;
        for (k, tg) in self.targets.iter().enumerate() {
            let (ikp, ikd) = lay.inner[k];
            let mut sse_pre = 0.0;
            let split = tg.index.partition_point(|&j| j < n_pre);
            for (&j, &y) in tg.index[..split].iter().zip(&tg.value_deg[..split]) {
                let d = (out[j][k] - self.prepared.phi0[k]).to_degrees() - y;
                sse_pre += d * d;
            }
            let post_idx = &tg.index[split..];
            let n = tg.index.len();
            if n == 0 {
                continue;
            }
            let (best_ab, sse_post) = if post_idx.is_empty() {
                ((0.5, 0.5), 0.0)
            } else {
                let e0 = pre.phi_tp[k] - self.prepared.phi0[k];
                let de0 = pre.w_tp[k];
                let first = n_pre;
                let last = *post_idx.last().unwrap();
                let times = &self.out_times[first..=last];
                let tau0 = times[0] - pre.tp_s;
                let dt = self.uniform_dt_s;
                let y = &self.dense_deg[k][first..=last];
                let [kp_lo, kp_hi] = self.space.natural_range(ikp);
                let [kd_lo, kd_hi] = self.space.natural_range(ikd);
                // The squared error of this channel after tp for inner unit coordinates (a, b),
                // missing samples (NaN) left out. With uniform spacing the sum is taken inside the
                // recurrence (four interleaved accumulators over its four-sample chunks).
                let mut sse = |a: f64, b: f64| -> f64 {
                    let kp = (kp_lo + (kp_hi - kp_lo) * a.clamp(0.0, 1.0)).exp();
                    let kd = (kd_lo + (kd_hi - kd_lo) * b.clamp(0.0, 1.0)).exp();
                    match dt {
                        Some(h) => sse_uniform(kp, kd, e0, de0, tau0, h, y, RAD_TO_DEG),
                        None => {
                            let mut s = 0.0;
                            sweep(kp, kd, e0, de0, tau0, times, None, |i, e| {
                                let d = e * RAD_TO_DEG - y[i];
                                if !d.is_nan() {
                                    s += d * d;
                                }
                            });
                            s
                        }
                    }
                };
                let mut best = ((0.5, 0.5), f64::INFINITY);
                match (&self.grid, dt) {
                    (Some(grid), Some(_)) => {
                        // Grid phase, SSE_LANES candidates at a time: their transition matrices over
                        // the uniform spacing are precomputed, and the independent recurrences
                        // interleave in one loop.
                        for chunk in grid.chunks(SSE_LANES) {
                            let mut kk = [(0.0f64, 0.0f64); SSE_LANES];
                            let mut pm = [[[0.0f64; 2]; 2]; SSE_LANES];
                            for (l, g) in chunk.iter().enumerate() {
                                kk[l] = (g.kp, g.kd);
                                pm[l] = g.p_dt;
                            }
                            let acc = sse_lanes::<SSE_LANES>(&kk[..chunk.len()], &pm[..chunk.len()], e0, de0, tau0, y, RAD_TO_DEG);
                            for l in 0..chunk.len() {
                                if acc[l] < best.1 {
                                    best = ((chunk[l].a, chunk[l].b), acc[l]);
                                }
                            }
                        }
                    }
                    _ => {
                        for ia in 0..INNER_GRID {
                            for ib in 0..INNER_GRID {
                                let a = (ia as f64 + 0.5) / INNER_GRID as f64;
                                let b = (ib as f64 + 0.5) / INNER_GRID as f64;
                                let v = sse(a, b);
                                if v < best.1 {
                                    best = ((a, b), v);
                                }
                            }
                        }
                    }
                }
                nm2(&mut sse, best.0, 0.5 / INNER_GRID as f64, INNER_NM_EVALS)
            };
            full[ikp] = best_ab.0;
            full[ikd] = best_ab.1;
            cost += tg.weight * ((sse_pre + sse_post) / n as f64).sqrt() / tg.scale_deg;
        }
        if !cost.is_finite() {
            cost = f64::MAX;
        }
        (cost + 10.0 * pen, full)
    }
}

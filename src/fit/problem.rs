//! One trial in one plane as an optimisation problem: parameters in a unit cube, the cost of the
//! spec (sum over angle channels of w_c RMSE / max(peak, 1 deg)), and the per-channel residuals
//! (simulated - measured, deg) that the local identifiability analysis weights itself.

pub use super::layout::ParamKind;
use super::layout::{ParamLayout, Slot};
use crate::control::Schedule;
use crate::signal::Pulse;
use crate::sim::closed_form::{gn_sums, sse_lanes, sweep, transition, GnSums, SSE_LANES};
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
    /// Whether parameter `i`'s lower and upper search bounds are physical limits of it
    /// ([`super::free::physical_limits`] for a free parameter; a gain's and the reaction time's
    /// bounds are search bounds).
    pub fn physical_limits(&self, i: usize) -> [bool; 2] {
        match self.layout.slots()[i] {
            Slot::Free { index } => super::free::physical_limits(&self.layout.free()[index]),
            _ => [false, false],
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
    /// The inner grid of the profile (the same for every segment: all segments share the gain
    /// bounds).
    pub grid: InnerGrid,
    /// The finer inner grid of [`TrialProblem::profile_fine`].
    pub grid_fine: InnerGrid,
    /// The template as JSON, into which free parameters are written (`None` without them).
    pub template_json: Option<serde_json::Value>,
    /// The template itself, when every free parameter is one of the numbers
    /// `free::typed_number_mut` reaches: free parameters are then set on it directly (the same
    /// model as through `template_json`, without the JSON round trip).
    pub template_model: Option<crate::modelfile::ModelFile>,
    /// For a combined (2.5D) trial fitted as one problem: the 2.5D model and both accelerations
    /// (`N` is then the number of coordinates, `2n`, and `prepared` only a stand-in that is never
    /// run). The targets are the angle channels in the order of
    /// `CombinedFile::angle_columns`, then the belt force.
    pub combined: Option<Box<CombinedEngine<N>>>,
}

/// The 2.5D model of a combined trial's problem (see [`TrialProblem::combined`]).
#[derive(Debug, Clone)]
pub struct CombinedEngine<const Q: usize> {
    /// The plant and controller.
    pub prep: crate::sim::combined::CombinedPrepared<Q>,
    /// Both accelerations of the trial.
    pub loads: crate::signal::Loads,
    /// The layout index of the lateral plane's own `Tr` (`controller.reaction_time_s.lateral`),
    /// when the planes have one each; else `reaction_time_s` is both planes'.
    pub lateral_tr_index: Option<usize>,
    /// The template, when the layout frees numbers of it beyond the gains and `Tr`
    /// (`free`: layout index and path, set by [`crate::fit::free::set_free`]).
    pub template: Option<crate::modelfile::combined::CombinedFile>,
    /// The freed numbers: layout index and path.
    pub free: Vec<(usize, String)>,
}

impl<const Q: usize> CombinedEngine<Q> {
    /// The simulated channels at `values` (angles in deg, then the belt force in kN when
    /// `belt`).
    fn simulate(&self, layout: &super::layout::ParamLayout, values: &[f64], onset_s: f64, out_times: &[f64], opts: &SimOptions, belt: bool) -> Vec<Vec<f64>> {
        let (gains, tr) = layout.unpack(values);
        let n = Q / 2;
        let tr_lat = self.lateral_tr_index.map_or(tr, |i| values[i]);
        let rebuilt;
        let prep = match &self.template {
            Some(t) if !self.free.is_empty() => {
                let mut m = t.clone();
                for (i, path) in &self.free {
                    crate::fit::free::set_free(&mut m, path, super::free::effective_value(path, values[*i]));
                }
                rebuilt = crate::sim::combined::CombinedPrepared::<Q>::new(&m);
                &rebuilt
            }
            _ => &self.prep,
        };
        let sch = prep.schedule(&gains[..n], &gains[n..], onset_s, [tr, tr_lat]);
        let mut q = vec![SVector::<f64, Q>::zeros(); out_times.len()];
        let mut tension = vec![0.0; if belt { out_times.len() } else { 0 }];
        prep.run(&sch, &self.loads, out_times, opts, &mut q, belt.then_some(&mut tension[..]));
        let mut ch = prep.relative_deg(&q);
        if belt {
            ch.push(tension.iter().map(|t| t / 1000.0).collect());
        }
        ch
    }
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
    /// Exact transition matrix of `e'' + kd e' + kp e = 0` over the uniform output spacing
    /// (the identity without one).
    pub p_dt: [[f64; 2]; 2],
}

/// The grid of the profile's inner search: `kp_lines` Kp values (evenly spaced in
/// `sqrt(kp) + GRID_LOG_WEIGHT ln(kp)`, bounds included: in the frequency where it is high, since
/// the squared error ripples in the frequency when the damping is light; in its log where it is
/// low, a basin of its own for slow motions), each with `kd_points` Kd values evenly spaced in
/// log Kd, bounds included; point `ia * kd_points + ib`. With the transition matrices over the
/// uniform output spacing when there is one.
#[derive(Debug, Clone)]
pub struct InnerGrid {
    /// Number of Kp values.
    pub kp_lines: usize,
    /// Number of Kd values per Kp value.
    pub kd_points: usize,
    /// The points.
    pub points: Vec<GridPoint>,
}

impl InnerGrid {
    fn new(space: &ParamSpace, uniform_dt_s: Option<f64>, kp_lines: usize, kd_points: usize) -> InnerGrid {
        // Kp and Kd bounds are shared by all segments: the grid in segment 0's coordinates.
        let (ikp, ikd) = space.layout.profile().inner[0];
        let kp_range = [space.value(ikp, 0.0), space.value(ikp, 1.0)];
        let x = |kp: f64| kp.sqrt() + GRID_LOG_WEIGHT * kp.ln();
        let mut points = Vec::with_capacity(kp_lines * kd_points);
        for ia in 0..kp_lines {
            let f = ia as f64 / (kp_lines - 1) as f64;
            let target = x(kp_range[0]) + f * (x(kp_range[1]) - x(kp_range[0]));
            let (mut lo, mut hi) = (kp_range[0], kp_range[1]);
            for _ in 0..80 {
                let mid = (lo * hi).sqrt();
                if x(mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let kp = if ia == 0 {
                kp_range[0]
            } else if ia + 1 == kp_lines {
                kp_range[1]
            } else {
                (lo * hi).sqrt()
            };
            let a = space.unit(ikp, kp).clamp(0.0, 1.0);
            let kp = space.value(ikp, a);
            for ib in 0..kd_points {
                let b = ib as f64 / (kd_points - 1) as f64;
                let kd = space.value(ikd, b);
                let p_dt = uniform_dt_s.map(|h| transition(kp, kd, h)).unwrap_or([[1.0, 0.0], [0.0, 1.0]]);
                points.push(GridPoint { a, b, kp, kd, p_dt });
            }
        }
        InnerGrid { kp_lines, kd_points, points }
    }

    /// The `k` lowest local minima of `vals` over the grid (a point is a minimum when none of its
    /// up to eight neighbours is lower; ties to the lower index), lowest first; at least the
    /// grid's lowest point.
    fn minima(&self, vals: &[f64], k: usize) -> Vec<usize> {
        let (na, nb) = (self.kp_lines as isize, self.kd_points as isize);
        let mut mins: Vec<usize> = (0..vals.len())
            .filter(|&i| {
                let (ia, ib) = (i as isize / nb, i as isize % nb);
                (-1..=1).all(|da: isize| {
                    (-1..=1).all(|db: isize| {
                        let (x, y) = (ia + da, ib + db);
                        (da == 0 && db == 0) || x < 0 || y < 0 || x >= na || y >= nb || {
                            let j = (x * nb + y) as usize;
                            vals[j] > vals[i] || (vals[j] == vals[i] && j > i)
                        }
                    })
                })
            })
            .collect();
        if mins.is_empty() {
            let lowest = (0..vals.len()).min_by(|&a, &b| vals[a].total_cmp(&vals[b])).unwrap_or(0);
            mins.push(lowest);
        }
        mins.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]).then(a.cmp(&b)));
        mins.truncate(k.max(1));
        mins
    }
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
        let grid = InnerGrid::new(&space, uniform_dt_s, INNER_GRID_KP, INNER_GRID_KD);
        let grid_fine = InnerGrid::new(&space, uniform_dt_s, FINE_GRID_KP, FINE_GRID_KD);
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
            grid_fine,
            template_json: None,
            template_model: None,
            combined: None,
        }
    }

    /// Simulate at physical parameter values.
    pub fn evaluate_values(&self, values: &[f64]) -> Evaluation {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        if let Some(c) = &self.combined {
            let sim = c.simulate(&self.space.layout, values, self.onset_s, &self.out_times, &self.opts, self.targets.len() > N);
            let residuals = self.targets.iter().zip(&sim).map(|(tg, s)| tg.index.iter().zip(&tg.value_deg).map(|(&i, &y)| s[i] - y).collect()).collect();
            return Evaluation { residuals_deg: residuals, simulated_deg: sim };
        }
        let (gains, tr) = self.space.layout.unpack(values);
        let rebuilt;
        let free = self.space.layout.free();
        let built = match (&self.template_model, &self.template_json) {
            (Some(m), _) => Some(super::free::with_values_typed(m, free, &self.space.layout.free_values(values))),
            (None, Some(json)) => Some(super::free::with_values(json, free, &self.space.layout.free_values(values))),
            (None, None) => None,
        };
        let prepared = match built {
            Some(m) => match m {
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
        self.evaluation_of(&out, prepared.phi0, &tension)
    }

    /// The evaluation of a simulated run: absolute angles `out` at the output times (relative to
    /// `phi0`) and, with a belt channel, the belt tension in N.
    fn evaluation_of(&self, out: &[SVector<f64, N>], phi0: SVector<f64, N>, tension_n: &[f64]) -> Evaluation {
        let mut residuals = Vec::with_capacity(self.targets.len());
        let mut simulated = Vec::with_capacity(self.targets.len());
        for (k, tg) in self.targets.iter().enumerate() {
            // Segment channels in deg; the belt channel (after them) in kN.
            let sim: Vec<f64> =
                if k < N { out.iter().map(|p| (p[k] - phi0[k]).to_degrees()).collect() } else { tension_n.iter().map(|t| t / 1000.0).collect() };
            residuals.push(tg.index.iter().zip(&tg.value_deg).map(|(&i, &y)| sim[i] - y).collect());
            simulated.push(sim);
        }
        Evaluation { residuals_deg: residuals, simulated_deg: simulated }
    }

    /// The computed-torque controller of the fast path at physical parameter values.
    fn fast_controller(&self, values: &[f64]) -> crate::control::ComputedTorque<N> {
        let (gains, tr) = self.space.layout.unpack(values);
        let sch = Schedule::<N>::new(&gains, self.onset_s, tr, self.prepared.feedforward);
        crate::control::ComputedTorque { internal: self.prepared.internal, schedule: sch, phi_d: self.prepared.phi0 }
    }

    /// The fast path's motion up to perception for `ctrl`: the state there, and the absolute
    /// angles at the output times up to it (the rest of the vector zero).
    fn fast_pre(&self, ctrl: &crate::control::ComputedTorque<N>) -> (crate::sim::PreState<N>, Vec<SVector<f64, N>>) {
        let mut out = vec![SVector::<f64, N>::zeros(); self.out_times.len()];
        let pre = crate::sim::run_fast_pre(ctrl, self.prepared.phi0, &self.pulse, &self.out_times, &self.opts, &mut out);
        (pre, out)
    }

    /// For a problem on the fast path without free parameters or a belt channel: the motion up to
    /// perception at `values` (angles at the output times up to `tp`, and the state there), which
    /// [`TrialProblem::evaluate_with_pre`] reuses for parameter vectors that differ from `values`
    /// only in high gains. `None` for other problems.
    pub fn pre_perception(&self, values: &[f64]) -> Option<(crate::sim::PreState<N>, Vec<SVector<f64, N>>)> {
        if !self.has_profile() || self.targets.len() > N {
            return None;
        }
        Some(self.fast_pre(&self.fast_controller(values)))
    }

    /// [`TrialProblem::evaluate_values`] with the motion up to perception from
    /// [`TrialProblem::pre_perception`] of a parameter vector with the same low gains and `Tr`:
    /// only the closed-form part is computed (the same numbers, bit for bit, as a whole run).
    pub fn evaluate_with_pre(&self, values: &[f64], pre: &(crate::sim::PreState<N>, Vec<SVector<f64, N>>)) -> Evaluation {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let mut out = pre.1.clone();
        crate::sim::run_fast_post(&self.fast_controller(values), &pre.0, &self.out_times, &mut out);
        self.evaluation_of(&out, self.prepared.phi0, &[])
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

    /// The search's stand-in for a densely sampled trial: for uniformly spaced output times at
    /// most half of [`SEARCH_DT_S`] apart, the same problem on every `k`-th output time and
    /// pulse sample (`k = floor(SEARCH_DT_S / dt)`; the pulse's last sample kept), with the
    /// targets' scales and weights of the full problem, so that its cost estimates the same
    /// RMSE-based cost. `None` for sparser or non-uniform sampling, or when a channel would keep
    /// no sample.
    pub fn coarsened(&self) -> Option<TrialProblem<N>> {
        let dt = self.uniform_dt_s?;
        let k = (SEARCH_DT_S / dt + 1e-9).floor() as usize;
        if k < 2 {
            return None;
        }
        let out_times: Vec<f64> = self.out_times.iter().step_by(k).copied().collect();
        if out_times.len() < 3 {
            return None;
        }
        let mut targets = Vec::with_capacity(self.targets.len());
        for tg in &self.targets {
            let (index, value_deg): (Vec<usize>, Vec<f64>) = tg.index.iter().zip(&tg.value_deg).filter(|(i, _)| *i % k == 0).map(|(i, v)| (i / k, *v)).unzip();
            if index.is_empty() && !tg.index.is_empty() {
                return None;
            }
            targets.push(Target { name: tg.name.clone(), index, value_deg, scale_deg: tg.scale_deg, weight: tg.weight });
        }
        let n = self.pulse.time_s.len();
        let mut keep: Vec<usize> = (0..n).step_by(k).collect();
        if keep.last() != Some(&(n - 1)) {
            keep.push(n - 1);
        }
        let pulse = Pulse::new(keep.iter().map(|&i| self.pulse.time_s[i]).collect(), keep.iter().map(|&i| self.pulse.a_h_mps2[i]).collect()).ok()?;
        let mut p = TrialProblem::new(self.prepared.clone(), pulse, self.onset_s, out_times, targets, self.space.clone(), self.opts);
        p.template_json = self.template_json.clone();
        p.template_model = self.template_model.clone();
        if let Some(c) = &self.combined {
            let l = &c.loads;
            let loads = crate::signal::Loads::new(
                keep.iter().map(|&i| l.x.time_s[i]).collect(),
                keep.iter().map(|&i| l.x.a_h_mps2[i]).collect(),
                keep.iter().map(|&i| l.y.a_h_mps2[i]).collect(),
            )
            .ok()?;
            p.combined = Some(Box::new(CombinedEngine { loads, ..(**c).clone() }));
        }
        Some(p)
    }
}

/// Output spacing, s, at which the fit searches a densely sampled trial
/// ([`TrialProblem::coarsened`]): 100 Hz, the shipped series' rate, resolves the occupant's
/// motion (its content lies below 10 Hz), and the search of a 1 kHz trial costs a tenth of one
/// on every sample (most of a search is integrating the motion up to perception, whose knots
/// are the pulse's samples). The result is then finished on every sample.
pub const SEARCH_DT_S: f64 = 0.01;

const RAD_TO_DEG: f64 = 180.0 / std::f64::consts::PI;

/// Kp lines of the inner (high-gain) search's grid, bounds included.
const INNER_GRID_KP: usize = 12;
/// Weight of `ln(kp)` in the coordinate in which the inner grid's Kp lines are evenly spaced.
const GRID_LOG_WEIGHT: f64 = 2.0;
/// Kd points per Kp line of the inner grid (evenly spaced in log Kd), bounds included.
const INNER_GRID_KD: usize = 6;
/// Kp values of the fine inner grid ([`TrialProblem::profile_fine`]).
const FINE_GRID_KP: usize = 30;
/// Kd values per Kp value of the fine inner grid.
const FINE_GRID_KD: usize = 12;
/// Local minima of the fine grid from which its inner search starts.
const FINE_STARTS: usize = 4;
/// Points of the largest inner grid.
const MAX_GRID_LEN: usize = FINE_GRID_KP * FINE_GRID_KD;
/// Local minima of the inner grid from which the inner search starts.
const INNER_STARTS: usize = 2;
/// The inner search in words: Kp lines, Kd points per line, starts (for the fit file).
pub const INNER_GRID_DESCRIPTION: (usize, usize, usize) = (INNER_GRID_KP, INNER_GRID_KD, INNER_STARTS);
/// The fine inner grid in words: Kp values, Kd values per Kp value, starts (for the fit file).
pub const FINE_GRID_DESCRIPTION: (usize, usize, usize) = (FINE_GRID_KP, FINE_GRID_KD, FINE_STARTS);
/// The inner search stops when a step lowers the squared error by less than this fraction.
const INNER_TOL: f64 = 1e-9;
/// The same for [`TrialProblem::profile_coarse`].
const INNER_TOL_COARSE: f64 = 1e-6;
/// Forward-difference step of the inner search's sensitivities, in unit coordinates.
const INNER_FD_STEP: f64 = 1e-7;
/// Levenberg-Marquardt iterations of the inner search, at most.
const INNER_LM_ITERS: usize = 30;

/// A bounded quasi-Newton search in two dimensions (the unit square) for the inner problem of the
/// profile: `sums(a, b)` gives the squared error, its gradient `J^T r` and the Gauss-Newton matrix
/// `J^T J` at a point. The curvature starts from `J^T J` at the start and is corrected by BFGS
/// updates from the gradients along the accepted steps (with large residuals, as here where the
/// body differs from the model, `J^T J` alone underestimates it and the steps zigzag), damped
/// Levenberg-Marquardt fashion. A coordinate on a bound whose gradient points outwards is held
/// there (active set); a step is taken only when the squared error falls; stops when it falls by
/// less than `tol` (relative), the step vanishes or the damping grows past 1e8. Returns the point
/// and its squared error.
fn lm2(sums: &mut impl FnMut(f64, f64) -> GnSums, start: (f64, f64), tol: f64) -> ((f64, f64), f64) {
    let mut x = (start.0.clamp(0.0, 1.0), start.1.clamp(0.0, 1.0));
    let mut s = sums(x.0, x.1);
    let mut hm = s.jtj;
    let mut lam = 1e-3;
    for _ in 0..INNER_LM_ITERS {
        let g = s.jtr;
        let hold0 = (x.0 <= 0.0 && g[0] > 0.0) || (x.0 >= 1.0 && g[0] < 0.0);
        let hold1 = (x.1 <= 0.0 && g[1] > 0.0) || (x.1 >= 1.0 && g[1] < 0.0);
        let (h11, h22) = (hm[0] * (1.0 + lam) + 1e-300, hm[2] * (1.0 + lam) + 1e-300);
        let d = match (hold0, hold1) {
            (true, true) => break,
            (true, false) => (0.0, -g[1] / h22),
            (false, true) => (-g[0] / h11, 0.0),
            (false, false) => {
                let det = h11 * h22 - hm[1] * hm[1];
                ((-g[0] * h22 + g[1] * hm[1]) / det, (-g[1] * h11 + g[0] * hm[1]) / det)
            }
        };
        if !(d.0.is_finite() && d.1.is_finite()) {
            break;
        }
        let xn = ((x.0 + d.0).clamp(0.0, 1.0), (x.1 + d.1).clamp(0.0, 1.0));
        if (xn.0 - x.0).abs() + (xn.1 - x.1).abs() < 1e-13 {
            break;
        }
        let sn = sums(xn.0, xn.1);
        if sn.sse < s.sse {
            let fall = (s.sse - sn.sse) / s.sse.max(1e-300);
            // BFGS update of the curvature from the step and the change of the gradient.
            let sv = [xn.0 - x.0, xn.1 - x.1];
            let yv = [sn.jtr[0] - g[0], sn.jtr[1] - g[1]];
            let sy = sv[0] * yv[0] + sv[1] * yv[1];
            let hs = [hm[0] * sv[0] + hm[1] * sv[1], hm[1] * sv[0] + hm[2] * sv[1]];
            let shs = sv[0] * hs[0] + sv[1] * hs[1];
            if sy > 1e-12 * (sv[0].hypot(sv[1]) * yv[0].hypot(yv[1])) && shs > 0.0 {
                hm = [
                    hm[0] - hs[0] * hs[0] / shs + yv[0] * yv[0] / sy,
                    hm[1] - hs[0] * hs[1] / shs + yv[0] * yv[1] / sy,
                    hm[2] - hs[1] * hs[1] / shs + yv[1] * yv[1] / sy,
                ];
            }
            x = xn;
            s = sn;
            lam = (lam * 0.25).max(1e-12);
            if fall < tol {
                break;
            }
        } else {
            lam *= 8.0;
            if lam > 1e8 {
                break;
            }
        }
    }
    (x, s.sse)
}

impl<const N: usize> TrialProblem<N> {
    /// Whether the profile (closed-form high-gain phase) applies: perfect internal model and
    /// `perceived` feedforward.
    pub fn has_profile(&self) -> bool {
        self.combined.is_none() && self.prepared.closed_form(&self.opts) && !self.space.layout.has_free()
    }

    /// Dimension of the outer problem of the profile: two low gains per segment and Tr.
    pub fn outer_dim(&self) -> usize {
        self.space.layout.profile().outer_dim()
    }

    /// The profiled cost: for outer unit coordinates (per segment kp_low, kd_low; then Tr) the
    /// pre-perception motion is integrated once; after `tp` each segment follows its own
    /// decoupled error dynamics in closed form, so each segment's high gains are chosen by a
    /// separate two-dimensional search that minimises that channel's squared error, which
    /// minimises the whole cost for these outer values: a grid (Kp evenly spaced in its square
    /// root, where the squared error ripples when the damping is light; Kd in its log; bounds
    /// included), then a bounded quasi-Newton search from the grid's two lowest local minima.
    /// Returns the cost (with the out-of-cube penalty) and the full unit vector.
    pub fn profile(&self, outer: &[f64]) -> (f64, Vec<f64>) {
        self.profile_effort(outer, &self.grid, INNER_STARTS, INNER_TOL)
    }

    /// [`TrialProblem::profile`] with a finer inner grid (30 x 12) and four starts: for the few
    /// points the search finishes from (a narrow basin of the high gains can fall between the
    /// search grid's lines).
    pub fn profile_fine(&self, outer: &[f64]) -> (f64, Vec<f64>) {
        self.profile_effort(outer, &self.grid_fine, FINE_STARTS, INNER_TOL)
    }

    /// [`TrialProblem::profile`] with a cheaper inner search (one start, stopped at a relative
    /// fall of 1e-6): for the global search, which needs the cost's landscape, not its last digits.
    pub fn profile_coarse(&self, outer: &[f64]) -> (f64, Vec<f64>) {
        self.profile_effort(outer, &self.grid, 1, INNER_TOL_COARSE)
    }

    fn profile_effort(&self, outer: &[f64], grid: &InnerGrid, starts: usize, tol: f64) -> (f64, Vec<f64>) {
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
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let (pre, out) = self.fast_pre(&self.fast_controller(&self.space.values(&full)));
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
                let kp_of = |a: f64| (kp_lo + (kp_hi - kp_lo) * a).exp();
                let kd_of = |b: f64| (kd_lo + (kd_hi - kd_lo) * b).exp();
                // The grid: the squared error of this channel after tp at every grid point (inner
                // unit coordinates, bounds included), missing samples (NaN) left out.
                let mut gvals_buf = [f64::INFINITY; MAX_GRID_LEN];
                let gvals = &mut gvals_buf[..grid.points.len()];
                match dt {
                    Some(_) => {
                        // SSE_LANES candidates at a time: their transition matrices over the
                        // uniform spacing are precomputed, and the independent recurrences
                        // interleave in one loop.
                        for (c, chunk) in grid.points.chunks(SSE_LANES).enumerate() {
                            let mut kk = [(0.0f64, 0.0f64); SSE_LANES];
                            let mut pm = [[[0.0f64; 2]; 2]; SSE_LANES];
                            for (l, g) in chunk.iter().enumerate() {
                                kk[l] = (g.kp, g.kd);
                                pm[l] = g.p_dt;
                            }
                            let acc = sse_lanes::<SSE_LANES>(&kk[..chunk.len()], &pm[..chunk.len()], e0, de0, tau0, y, RAD_TO_DEG);
                            gvals[c * SSE_LANES..c * SSE_LANES + chunk.len()].copy_from_slice(&acc[..chunk.len()]);
                        }
                    }
                    None => {
                        for (i, v) in gvals.iter_mut().enumerate() {
                            let (kp, kd) = (grid.points[i].kp, grid.points[i].kd);
                            let mut s = 0.0;
                            sweep(kp, kd, e0, de0, tau0, times, dt, |i, e| {
                                let d = e * RAD_TO_DEG - y[i];
                                if !d.is_nan() {
                                    s += d * d;
                                }
                            });
                            *v = s;
                        }
                    }
                }
                // Then a bounded Levenberg-Marquardt from the best grid minima (the squared error
                // is multimodal in the gains when the damping is light).
                let mut gn = |a: f64, b: f64| -> GnSums {
                    let da = if a + INNER_FD_STEP <= 1.0 { INNER_FD_STEP } else { -INNER_FD_STEP };
                    let db = if b + INNER_FD_STEP <= 1.0 { INNER_FD_STEP } else { -INNER_FD_STEP };
                    let (kp, kd) = (kp_of(a), kd_of(b));
                    gn_sums([(kp, kd), (kp_of(a + da), kd), (kp, kd_of(b + db))], [1.0 / da, 1.0 / db], e0, de0, tau0, times, dt, y, RAD_TO_DEG)
                };
                let mut best = ((0.5, 0.5), f64::INFINITY);
                for i in grid.minima(gvals, starts) {
                    let r = lm2(&mut gn, (grid.points[i].a, grid.points[i].b), tol);
                    if r.1 < best.1 {
                        best = r;
                    }
                }
                best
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

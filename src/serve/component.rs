//! The interface of the stepping components (`occufit serve`'s controller and occupant modes,
//! the FMUs) and what the base and the extended components share: the time rule's history and
//! timing state, the online onset detector. Both `stepper` (the base model) and `stepper_ext`
//! (extension blocks) build on it; the rule for time is said in `stepper`.

use crate::error::{Error, Result};
use crate::signal::Plane;
use crate::signal::Pulse;
use crate::signal::{G0_MPS2, ONSET_HOLD_S, ONSET_THRESHOLD_G};
use crate::sim::SimOptions;
use nalgebra::SVector;
use serde::Deserialize;

/// The vehicle acceleration in the vehicle frame (ISO 8855), m/s^2.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Accel {
    /// Longitudinal, forward positive (braking negative).
    pub x_mps2: f64,
    /// Lateral, to the occupant's left positive.
    pub y_mps2: f64,
}

impl Accel {
    /// The in-plane horizontal acceleration `a_h` of `model.md` (`a_x` sagittal, `-a_y` lateral).
    pub fn in_plane(&self, plane: Plane) -> f64 {
        match plane {
            Plane::Sagittal => self.x_mps2,
            Plane::Lateral => -self.y_mps2,
        }
    }
}

/// Options of a stepping component, beyond the model file.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOptions {
    /// Overrides `controller.onset_s` of the model (s).
    pub onset_s: Option<f64>,
    /// Controller only: take the demand posture from the angles of the first step instead of the
    /// model's initial angles.
    pub demand_from_first_step: bool,
    /// Occupant only: the largest RK4 step (s); default [`crate::sim::DEFAULT_MAX_STEP_S`], as
    /// `occufit simulate`.
    pub max_step_s: Option<f64>,
    /// Occupant only: give up after this many located contact or belt switches in the session's
    /// run; default [`crate::sim::DEFAULT_MAX_SWITCHES`], as `occufit simulate`.
    pub max_switches: Option<u32>,
}

/// The integrator options of a stepping occupant: `occufit simulate`'s general path (no closed
/// form) with the session's step bound and switch limit.
pub(super) fn occupant_sim_options(opts: &StepOptions) -> Result<SimOptions> {
    let mut sim = SimOptions { allow_fast_path: false, ..SimOptions::default() };
    if let Some(h) = opts.max_step_s {
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::Invalid(format!("max_step_s {h}; expected a positive number of seconds")));
        }
        sim.max_step_s = h;
    }
    if let Some(n) = opts.max_switches {
        sim.max_switches = Some(n);
    }
    Ok(sim)
}

/// The maneuver timing as far as it is known.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timing {
    /// The maneuver onset `t0` (s), given or detected; `None` while not yet detected.
    pub onset_s: Option<f64>,
    /// The gain switch `tp` (s); `None` while the onset is unknown. Of a combined model: the
    /// `theta` rows' (sagittal) switch.
    pub tp_s: Option<f64>,
    /// Of a combined model only: the `psi` rows' (lateral) switch (s), equal to `tp_s` with one
    /// reaction time; `None` for a planar model or while the onset is unknown.
    pub tp_lateral_s: Option<f64>,
}

/// The answer of one controller step.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    /// `tau_k`: the torque of joint k (the joint below segment k) on segment k, N m, base first.
    pub joint_torques_nm: Vec<f64>,
    /// Whether the high (post-perception) gains were used.
    pub high_gains: bool,
    /// The timing after this step.
    pub timing: Timing,
}

/// The answer of one occupant advance.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupantState {
    /// Absolute segment angles from the vehicle vertical, rad, base first.
    pub angles_rad: Vec<f64>,
    /// Their rates, rad/s.
    pub rates_radps: Vec<f64>,
    /// Relative angles (change from the initial posture), deg: the columns of `occufit simulate`.
    pub relative_deg: Vec<f64>,
    /// Belt tension, kN, when the model has a belt.
    pub belt_force_kn: Option<f64>,
    /// The timing after this advance.
    pub timing: Timing,
}

/// Which limit in time of the control law a step evaluates. The law is continuous in time but
/// at the gain switch `tp`, where it jumps from the low gains (and no perceived acceleration) to
/// the high ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The law at `t` (from `tp` on: the high gains).
    #[default]
    Right,
    /// The limit from before `t`: the law at the largest double below `t`, as `occufit simulate`
    /// evaluates the last stage of a step ending on a knot (at `tp`: the low gains). For the
    /// stage at the end of a client's step.
    Left,
}

impl Side {
    /// The time at which the law is evaluated for a step at `t`.
    pub fn eval_time(self, t: f64) -> f64 {
        match self {
            Side::Right => t,
            Side::Left => t.next_down(),
        }
    }
}

/// A controller that keeps its state between steps.
pub trait SteppingController: Send {
    /// Joint torques at time `t` for the measured absolute angles (rad) and rates (rad/s).
    fn step(&mut self, t: f64, accel: Accel, angles_rad: &[f64], rates_radps: &[f64]) -> Result<ControlOutput> {
        self.step_on(t, accel, angles_rad, rates_radps, Side::Right)
    }
    /// [`SteppingController::step`] with the law's limit from `side` at `t` (the time rule is
    /// the same: the step is an evaluation at `t`).
    fn step_on(&mut self, t: f64, accel: Accel, angles_rad: &[f64], rates_radps: &[f64], side: Side) -> Result<ControlOutput>;
    /// The timing known so far.
    fn timing(&self) -> Timing;
}

/// An occupant that integrates itself between calls.
pub trait SteppingOccupant: Send {
    /// Integrate to time `t` with the acceleration `accel` at `t` (linear from the previous one).
    fn advance_to(&mut self, t: f64, accel: Accel) -> Result<OccupantState>;
    /// The timing known so far.
    fn timing(&self) -> Timing;
    /// Output column names, as `occufit simulate` writes them (without `time_s`).
    fn columns(&self) -> Vec<String>;
}

/// The online onset detector (`model.md`, "Onset"), fed one sample at a time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OnsetDetector {
    candidate: Option<f64>,
    onset: Option<f64>,
}

impl OnsetDetector {
    /// Feed the sample `(t, a_h)`; returns the onset once it is known.
    pub fn push(&mut self, t: f64, a_h_mps2: f64) -> Option<f64> {
        if self.onset.is_some() {
            return self.onset;
        }
        // The same tolerance as `data::detect_onset` for sample times written with rounding.
        let eps = 1e-9;
        let above = a_h_mps2.abs() >= ONSET_THRESHOLD_G * G0_MPS2;
        match self.candidate {
            Some(c) if t > c + ONSET_HOLD_S + eps => self.onset = Some(c),
            Some(_) if !above => self.candidate = None,
            Some(c) if t >= c + ONSET_HOLD_S - eps => self.onset = Some(c),
            Some(_) => {}
            None if above => self.candidate = Some(t),
            None => {}
        }
        self.onset
    }
}

/// Timing state: given onset, or the detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct TimingState {
    pub(super) tr: f64,
    /// A combined model's lateral `Tr` (the `psi` rows'), s.
    tr_lateral: Option<f64>,
    detector: OnsetDetector,
    pub(super) timing: Timing,
}

impl TimingState {
    pub(super) fn new(onset: Option<f64>, tr: f64) -> Self {
        TimingState {
            tr,
            tr_lateral: None,
            detector: OnsetDetector::default(),
            timing: Timing { onset_s: onset, tp_s: onset.map(|o| o + tr), tp_lateral_s: None },
        }
    }
    /// A combined model's: `Tr` per plane `[sagittal, lateral]`; the detector is fed
    /// `max(|a_x|, |a_y|)`.
    pub(super) fn per_plane(onset: Option<f64>, tr: [f64; 2]) -> Self {
        let timing = Timing { onset_s: onset, tp_s: onset.map(|o| o + tr[0]), tp_lateral_s: onset.map(|o| o + tr[1]) };
        TimingState { tr: tr[0], tr_lateral: Some(tr[1]), detector: OnsetDetector::default(), timing }
    }
    pub(super) fn observe(&mut self, t: f64, a_h: f64) {
        if self.timing.onset_s.is_some() {
            return;
        }
        if let Some(o) = self.detector.push(t, a_h) {
            self.timing = Timing { onset_s: Some(o), tp_s: Some((o + self.tr).max(t)), tp_lateral_s: self.tr_lateral.map(|l| (o + l).max(t)) };
        }
    }
    pub(super) fn tp(&self) -> f64 {
        self.timing.tp_s.unwrap_or(f64::INFINITY)
    }
    /// `[tp_sagittal, tp_lateral]` (infinite while unknown).
    pub(super) fn tp_per_plane(&self) -> [f64; 2] {
        [self.tp(), self.timing.tp_lateral_s.or(self.timing.tp_s).unwrap_or(f64::INFINITY)]
    }
}

/// How far back a stepping occupant keeps its samples and delay records, s: a `delayed`
/// feedforward looks `Tr` back (the longest `Tr` of a model with one per plane), the neural
/// delay `d` (and the knots `sample + d`), with half a second to spare.
pub(super) fn occupant_keep_s(tr_s: f64, delay_s: f64) -> f64 {
    tr_s + delay_s + 0.5
}

/// The acceleration history: committed samples, then possibly one pending sample at the end.
#[derive(Debug, Clone)]
pub(super) struct History {
    pub(super) pulse: Pulse,
    pub(super) pending: bool,
    pub(super) keep_s: f64,
}

impl History {
    pub(super) fn new(keep_s: f64) -> Self {
        History { pulse: Pulse { time_s: Vec::new(), a_h_mps2: Vec::new() }, pending: false, keep_s }
    }
    pub(super) fn committed_last(&self) -> Option<(f64, f64)> {
        let n = self.pulse.time_s.len() - usize::from(self.pending);
        (n > 0).then(|| (self.pulse.time_s[n - 1], self.pulse.a_h_mps2[n - 1]))
    }
    pub(super) fn drop_pending(&mut self) {
        if self.pending {
            self.pulse.time_s.pop();
            self.pulse.a_h_mps2.pop();
            self.pending = false;
        }
    }
    pub(super) fn push_pending(&mut self, t: f64, a: f64) {
        self.pulse.time_s.push(t);
        self.pulse.a_h_mps2.push(a);
        self.pending = true;
    }
    /// Forget samples older than needed (delayed feedforward reaches back `Tr`), in batches.
    pub(super) fn prune(&mut self, t_now: f64) {
        let ts = &self.pulse.time_s;
        if ts.len() < 8192 {
            return;
        }
        let cut = ts.partition_point(|&t| t < t_now - self.keep_s).min(ts.len().saturating_sub(4));
        if cut > 0 {
            self.pulse.time_s.drain(..cut);
            self.pulse.a_h_mps2.drain(..cut);
        }
    }
}

pub(super) fn check_time(t: f64, hist: &History, what: &str) -> Result<()> {
    check_time_after(t, hist.committed_last().map(|c| c.0), what)
}

/// The longest stretch of simulated time one occupant `advance` integrates (s): a session is
/// answered within a bounded time whatever time a client sends (600 s is 60,000 steps of the
/// default 10 ms, a fraction of a second with every block).
pub const MAX_ADVANCE_S: f64 = 600.0;

/// The time rule's check of a new time `t` against the last committed time `last`; an
/// `advance` may also not reach more than [`MAX_ADVANCE_S`] beyond it.
pub(super) fn check_time_after(t: f64, last: Option<f64>, what: &str) -> Result<()> {
    if !t.is_finite() {
        return Err(Error::Invalid(format!("{what}: time {t} is not a finite number of seconds")));
    }
    if let Some(tc) = last {
        if t <= tc {
            return Err(Error::Invalid(format!(
                "{what}: time {t} s is not after the last committed time {tc} s (a time may repeat the previous call's, to re-evaluate it, but not go back further)"
            )));
        }
        if what == "advance" && t - tc > MAX_ADVANCE_S {
            return Err(Error::Invalid(format!(
                "{what}: time {t} s is {} s after the last committed time {tc} s; one advance may span at most {MAX_ADVANCE_S} s (send times in between)",
                t - tc
            )));
        }
    }
    Ok(())
}

/// What a step commits: a new time commits the previous pending one.
pub(super) fn advance_history(hist: &mut History, committed: &mut TimingState, pending: &mut Option<(f64, TimingState)>, t: f64) {
    if let Some((tp, ts)) = *pending {
        if t > tp {
            hist.pending = false; // the pending sample becomes committed
            *committed = ts;
        } else {
            hist.drop_pending();
        }
        *pending = None;
    }
}

/// Joint torques from generalised torques: `E_j = tau_j - tau_(j+1)`, so `tau_k = sum_(j>=k) E_j`.
pub fn joint_torques<const N: usize>(e: &SVector<f64, N>) -> Vec<f64> {
    joint_torques_of(e.as_slice())
}

/// [`joint_torques`] of one chain's generalised torques given as a slice (a combined model's
/// `theta` rows or its `psi` rows).
pub fn joint_torques_of(e: &[f64]) -> Vec<f64> {
    let mut tau = vec![0.0; e.len()];
    let mut acc = 0.0;
    for k in (0..e.len()).rev() {
        acc += e[k];
        tau[k] = acc;
    }
    tau
}

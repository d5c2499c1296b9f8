//! The two running components that `occufit serve` and the FMUs hand out, each behind one narrow
//! interface built from a [`ModelFile`]:
//!
//! - [`SteppingController`]: `step(t, accel, angles, rates) -> joint torques`, the controller of
//!   `model.md` driving somebody else's body;
//! - [`SteppingOccupant`]: `advance_to(t, accel) -> angles, rates, belt force`, the whole surrogate
//!   (plant and controller) integrated by occufit.
//!
//! Both keep their state between calls with one rule for time (docs/protocol.md, "Time"): the
//! state is *committed* at a time only when a later time arrives; a call at the same time as the
//! previous one (or between the last committed time and it) re-evaluates from the last committed
//! state, so the sub-steps of an implicit solver, rejected steps and repeated stage times do not
//! disturb it. A time at or before the last committed time is an error.
//!
//! The maneuver onset is the model's `controller.onset_s` (or the session's override); when
//! neither is given it is detected online, as `model.md` defines it, from the accelerations
//! received: every received time is a sample, and the onset `t_i` is known once a sample at or
//! after `t_i + 20 ms` has arrived. The gain switch happens at `tp = max(t_i + Tr, t_detect)`,
//! `t_detect` the time of the sample that revealed the onset: exactly `model.md`'s `tp` whenever
//! `Tr >= 20 ms` (every fitted `Tr` is), as late as possible otherwise.
//!
//! A model with extension blocks (delay, activation lags, reference weights, passive joints,
//! contacts, belt) runs on the components of [`super::stepper_ext`], built on the simulator's own
//! extension code (`control::muscles`, `sim::ext`); what each block does in each mode is said
//! there. The base model runs on the components here.

use super::component::{advance_history, check_time, occupant_sim_options, History, TimingState};
pub use super::component::{
    joint_torques, Accel, ControlOutput, OccupantState, OnsetDetector, Side, StepOptions, SteppingController, SteppingOccupant, Timing,
};
use super::stepper_ext::{ControllerExt, OccupantExt};
use crate::control::{ComputedTorque, Controller, Schedule};
use crate::error::{Error, Result};
use crate::model::Chain;
use crate::modelfile::{AnyModel, ModelFile};
use crate::signal::Plane;
use crate::signal::Pulse;
use crate::sim::{no_finite_motion, run_general_states, SimOptions};
use crate::with_chain_size;
use nalgebra::SVector;

/// The base controller law of `model.md`: the only place the controller extensions plug in.
#[derive(Debug, Clone, Copy)]
struct ControllerCore<const N: usize> {
    ct: ComputedTorque<N>,
}

impl<const N: usize> ControllerCore<N> {
    /// Generalised torques `E` at `t` for the sensed state, with the gain switch at `tp`.
    #[inline]
    fn generalised(&self, tp: f64, t: f64, phi: &SVector<f64, N>, w: &SVector<f64, N>, hist: &Pulse) -> SVector<f64, N> {
        let mut ct = self.ct;
        ct.schedule.tp_s = tp;
        ct.torque(t, phi, w, hist)
    }
}

fn core_for<const N: usize>(model: &ModelFile) -> ControllerCore<N> {
    let internal = Chain::<N>::from_internal(&model.internal(), model.gravity_mps2);
    let c = &model.controller;
    let mut schedule = Schedule::<N>::new(&c.gains, 0.0, c.reaction_time_s, c.feedforward);
    schedule.tp_s = f64::INFINITY;
    let phi_d = SVector::<f64, N>::from_fn(|k, _| model.segments[k].initial_angle_deg.to_radians());
    ControllerCore { ct: ComputedTorque { internal, schedule, phi_d } }
}

/// The stepping controller for a chain of `N` segments.
struct ControllerN<const N: usize> {
    core: ControllerCore<N>,
    plane: Plane,
    hist: History,
    committed: TimingState,
    pending: Option<(f64, TimingState)>,
    demand_from_first: bool,
}

impl<const N: usize> SteppingController for ControllerN<N> {
    fn step_on(&mut self, t: f64, accel: Accel, angles_rad: &[f64], rates_radps: &[f64], side: Side) -> Result<ControlOutput> {
        if angles_rad.len() != N || rates_radps.len() != N {
            return Err(Error::Invalid(format!("{} angles and {} rates; expected {N} of each, one per segment", angles_rad.len(), rates_radps.len())));
        }
        if angles_rad.iter().chain(rates_radps).any(|v| !v.is_finite()) {
            return Err(Error::Invalid("angles and rates must be finite numbers".into()));
        }
        let a_h = accel.in_plane(self.plane);
        if !a_h.is_finite() {
            return Err(Error::Invalid("the acceleration must be a finite number".into()));
        }
        let pending_t = self.pending.map(|p| p.0);
        if pending_t != Some(t) {
            check_time(t, &self.hist, "step")?;
        }
        advance_history(&mut self.hist, &mut self.committed, &mut self.pending, t);
        let phi = SVector::<f64, N>::from_column_slice(angles_rad);
        let w = SVector::<f64, N>::from_column_slice(rates_radps);
        if self.demand_from_first && self.hist.pulse.time_s.is_empty() {
            self.core.ct.phi_d = phi;
        }
        let mut timing = self.committed;
        timing.observe(t, a_h);
        self.hist.push_pending(t, a_h);
        let tp = timing.tp();
        let te = side.eval_time(t);
        let e = self.core.generalised(tp, te, &phi, &w, &self.hist.pulse);
        self.pending = Some((t, timing));
        self.hist.prune(t);
        let tau = joint_torques(&e);
        if tau.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid("the torques are not finite for this state".into()));
        }
        Ok(ControlOutput { joint_torques_nm: tau, high_gains: te >= tp, timing: timing.timing })
    }

    fn timing(&self) -> Timing {
        self.pending.map(|p| p.1).unwrap_or(self.committed).timing
    }
}

/// The controller as seen by the integrator of the occupant: the law on the session's history.
struct HistoryController<'a, const N: usize> {
    core: &'a ControllerCore<N>,
    tp: f64,
    hist: &'a Pulse,
}

impl<const N: usize> Controller<N> for HistoryController<'_, N> {
    #[inline]
    fn torque(&self, t: f64, phi: &SVector<f64, N>, dphi: &SVector<f64, N>, _pulse: &Pulse) -> SVector<f64, N> {
        self.core.generalised(self.tp, t, phi, dphi, self.hist)
    }
    fn breakpoints(&self, _pulse: &Pulse, t_start: f64, t_end: f64) -> Vec<f64> {
        let mut ct = self.core.ct;
        ct.schedule.tp_s = self.tp;
        ct.breakpoints(self.hist, t_start, t_end)
    }
}

/// The stepping occupant for a chain of `N` segments.
struct OccupantN<const N: usize> {
    plant: Chain<N>,
    core: ControllerCore<N>,
    plane: Plane,
    columns: Vec<String>,
    opts: SimOptions,
    phi0: SVector<f64, N>,
    hist: History,
    /// Committed state: (phi, w) at the last committed time.
    state: (SVector<f64, N>, SVector<f64, N>),
    committed: TimingState,
    pending: Option<(f64, TimingState)>,
    pending_state: (SVector<f64, N>, SVector<f64, N>),
    given_onset: Option<f64>,
}

impl<const N: usize> OccupantN<N> {
    /// Integrate the committed state from the last committed sample to the pending one (the last
    /// sample of the history), with the acceleration linear in between: the RK4 integrator of
    /// `occufit simulate`, on the same knots (the interval's ends, `tp`, a delayed input's kinks).
    fn integrate(&self, tp: f64) -> (SVector<f64, N>, SVector<f64, N>) {
        let ts = &self.hist.pulse.time_s;
        let n = ts.len();
        let seg = Pulse { time_s: vec![ts[n - 2], ts[n - 1]], a_h_mps2: vec![self.hist.pulse.a_h_mps2[n - 2], self.hist.pulse.a_h_mps2[n - 1]] };
        let ctrl = HistoryController { core: &self.core, tp, hist: &self.hist.pulse };
        let mut out = [SVector::<f64, N>::zeros()];
        let mut rates = [SVector::<f64, N>::zeros()];
        run_general_states(&self.plant, &ctrl, self.state.0, self.state.1, &seg, &[ts[n - 1]], &self.opts, &mut out, Some(&mut rates));
        (out[0], rates[0])
    }
}

impl<const N: usize> SteppingOccupant for OccupantN<N> {
    fn advance_to(&mut self, t: f64, accel: Accel) -> Result<OccupantState> {
        let a_h = accel.in_plane(self.plane);
        if !a_h.is_finite() {
            return Err(Error::Invalid("the acceleration must be a finite number".into()));
        }
        let restart = self.hist.pulse.time_s.len() == 1 && self.pending.is_none() && self.hist.pulse.time_s[0] == t;
        if self.hist.pulse.time_s.is_empty() || restart {
            // The start (or a repeat of it): at rest in the initial posture.
            if !t.is_finite() {
                return Err(Error::Invalid(format!("advance: time {t} is not a finite number of seconds")));
            }
            self.hist = History::new(self.hist.keep_s);
            let mut timing = TimingState::new(self.given_onset, self.committed.tr);
            timing.observe(t, a_h);
            self.hist.push_pending(t, a_h);
            self.hist.pending = false;
            self.committed = timing;
            self.state = (self.phi0, SVector::zeros());
            return Ok(self.output(self.state, timing.timing));
        }
        let pending_t = self.pending.map(|p| p.0);
        if pending_t != Some(t) {
            check_time(t, &self.hist, "advance")?;
        }
        if let Some((tp, _)) = self.pending {
            if t > tp {
                self.state = self.pending_state;
            }
        }
        advance_history(&mut self.hist, &mut self.committed, &mut self.pending, t);
        let mut timing = self.committed;
        timing.observe(t, a_h);
        self.hist.push_pending(t, a_h);
        let st = self.integrate(timing.tp());
        if st.0.iter().chain(st.1.iter()).any(|v| !v.is_finite()) {
            self.hist.drop_pending();
            return Err(no_finite_motion(t, &self.opts));
        }
        self.pending = Some((t, timing));
        self.pending_state = st;
        self.hist.prune(t);
        Ok(self.output(st, timing.timing))
    }

    fn timing(&self) -> Timing {
        self.pending.map(|p| p.1).unwrap_or(self.committed).timing
    }

    fn columns(&self) -> Vec<String> {
        self.columns.clone()
    }
}

impl<const N: usize> OccupantN<N> {
    fn output(&self, (phi, w): (SVector<f64, N>, SVector<f64, N>), timing: Timing) -> OccupantState {
        OccupantState {
            angles_rad: phi.iter().copied().collect(),
            rates_radps: w.iter().copied().collect(),
            relative_deg: (0..N).map(|k| (phi[k] - self.phi0[k]).to_degrees()).collect(),
            belt_force_kn: None,
            timing,
        }
    }
}

/// Whether the model has an active extension block (`ModelFile::has_extensions`): then the
/// components of [`super::stepper_ext`] run it, on the simulator's own extension code. Every field
/// of the model file is destructured here without `..`, so that a block added to the model file
/// later does not compile until it is decided here how the stepping components handle it.
fn uses_extension_path(model: &ModelFile) -> bool {
    // Base model: plane, gravity, segments, internal model, gains, timing, feedforward.
    // Plant blocks (passive, contacts, belt): the occupant integrates them (sim::ext); in
    // controller mode they are the client's body. Controller blocks (delay, activation, reference
    // weights): both components. `subject` is a record, `fit` the template's settings.
    let ModelFile { plane: _, gravity_mps2: _, segments: _, internal_segments: _, controller, passive: _, contacts: _, belt: _, subject: _, fit: _ } = model;
    let crate::modelfile::ControllerSpec { feedforward: _, reaction_time_s: _, onset_s: _, gains: _, neural_delay_s: _, activation: _, reference_weights: _ } =
        controller;
    model.has_extensions()
}

fn onset_of(model: &ModelFile, opts: &StepOptions) -> Result<Option<f64>> {
    let onset = opts.onset_s.or(model.controller.onset_s);
    if let Some(o) = onset {
        if !o.is_finite() {
            return Err(Error::Invalid(format!("onset {o} s is not a finite number")));
        }
    }
    Ok(onset)
}

/// How far back the history must reach: a delayed perception looks `Tr` back.
fn keep_s(model: &ModelFile) -> f64 {
    model.controller.reaction_time_s + 0.5
}

/// A stepping controller for a (validated) model file.
pub fn controller_from_model(model: &ModelFile, opts: &StepOptions) -> Result<Box<dyn SteppingController>> {
    let onset = onset_of(model, opts)?;
    let n = model.segments.len();
    if n == 0 || n > crate::modelfile::MAX_SEGMENTS {
        return Err(Error::Invalid(format!("{n} segments; occufit supports 1 to {}", crate::modelfile::MAX_SEGMENTS)));
    }
    let tr = model.controller.reaction_time_s;
    if uses_extension_path(model) {
        let committed = TimingState::new(onset, tr);
        return Ok(
            with_chain_size!(n, N => Box::new(ControllerExt::<N>::new(model, committed, keep_s(model), opts.demand_from_first_step)) as Box<dyn SteppingController>),
        );
    }
    Ok(with_chain_size!(n, N => Box::new(ControllerN::<N> {
        core: core_for::<N>(model),
        plane: model.plane,
        hist: History::new(keep_s(model)),
        committed: TimingState::new(onset, tr),
        pending: None,
        demand_from_first: opts.demand_from_first_step,
    }) as Box<dyn SteppingController>))
}

/// A stepping occupant for a (validated) model file.
pub fn occupant_from_model(model: &ModelFile, opts: &StepOptions) -> Result<Box<dyn SteppingOccupant>> {
    let onset = onset_of(model, opts)?;
    let n = model.segments.len();
    if n == 0 || n > crate::modelfile::MAX_SEGMENTS {
        return Err(Error::Invalid(format!("{n} segments; occufit supports 1 to {}", crate::modelfile::MAX_SEGMENTS)));
    }
    let sim = occupant_sim_options(opts)?;
    if uses_extension_path(model) {
        return Ok(with_chain_size!(n, N => Box::new(OccupantExt::<N>::new(model, onset, sim)) as Box<dyn SteppingOccupant>));
    }
    let tr = model.controller.reaction_time_s;
    Ok(with_chain_size!(n, N => {
        let phi0 = SVector::<f64, N>::from_fn(|k, _| model.segments[k].initial_angle_deg.to_radians());
        Box::new(OccupantN::<N> {
            plant: Chain::<N>::from_segments(&model.segments, model.gravity_mps2),
            core: core_for::<N>(model),
            plane: model.plane,
            columns: model.angle_columns(),
            opts: sim,
            phi0,
            hist: History::new(keep_s(model)),
            state: (phi0, SVector::zeros()),
            committed: TimingState::new(onset, tr),
            pending: None,
            pending_state: (phi0, SVector::zeros()),
            given_onset: onset,
        }) as Box<dyn SteppingOccupant>
    }))
}

/// A stepping occupant for a (validated) planar or combined model file.
pub fn occupant_from_any(model: &AnyModel, opts: &StepOptions) -> Result<Box<dyn SteppingOccupant>> {
    match model {
        AnyModel::Planar(m) => occupant_from_model(m, opts),
        AnyModel::Combined(m) => super::stepper_combined::occupant_from_combined(m, opts),
    }
}

/// A stepping controller for a (validated) planar or combined model file.
pub fn controller_from_any(model: &AnyModel, opts: &StepOptions) -> Result<Box<dyn SteppingController>> {
    match model {
        AnyModel::Planar(m) => controller_from_model(m, opts),
        AnyModel::Combined(m) => super::stepper_combined::controller_from_combined(m, opts),
    }
}

/// [`model_hash`] of a planar or a combined model file (a combined file's canonical JSON).
pub fn model_hash_any(model: &AnyModel) -> String {
    let json = match model {
        AnyModel::Planar(m) => serde_json::to_string(m),
        AnyModel::Combined(m) => serde_json::to_string(m),
    };
    format!("{:016x}", crate::fit::fnv1a(&[json.unwrap_or_default().as_bytes()]))
}

/// The model hash of the handshake and the FMU: FNV-1a 64 (as `occufit fit` hashes) of the model
/// file's canonical JSON (occufit's own compact serialisation of the parsed, defaulted model), as
/// 16 lowercase hex digits.
pub fn model_hash(model: &ModelFile) -> String {
    model_hash_any(&AnyModel::Planar(model.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pulse() -> Pulse {
        let t: Vec<f64> = (0..201).map(|i| -0.2 + i as f64 * 0.01).collect();
        let a = t.iter().map(|&x| if x <= 0.0 { 0.0 } else { -9.0 * (x / 0.15).min(1.0) }).collect();
        Pulse::new(t, a).unwrap()
    }

    #[test]
    fn online_onset_equals_offline() {
        let p = pulse();
        let mut d = OnsetDetector::default();
        let mut found = None;
        for (&t, &a) in p.time_s.iter().zip(&p.a_h_mps2) {
            found = d.push(t, a);
        }
        assert_eq!(found, p.detect_onset());
        assert!(found.is_some());
    }

    #[test]
    fn occupant_reproduces_general_simulation() {
        let p = pulse();
        let mut m = ModelFile::default_for(Plane::Sagittal);
        for ff in [crate::modelfile::Feedforward::Perceived, crate::modelfile::Feedforward::Delayed] {
            m.controller.feedforward = ff;
            let mut occ = occupant_from_model(&m, &StepOptions::default()).unwrap();
            let mut got = vec![Vec::new(); 2];
            for (&t, &a) in p.time_s.iter().zip(&p.a_h_mps2) {
                let s = occ.advance_to(t, Accel { x_mps2: a, y_mps2: 0.0 }).unwrap();
                got[0].push(s.relative_deg[0]);
                got[1].push(s.relative_deg[1]);
            }
            let opts = SimOptions { allow_fast_path: false, ..SimOptions::default() };
            let want = crate::sim::simulate(&m, &p, &p.time_s, &opts).unwrap();
            for (g, w) in got.iter().zip(&want.angles_deg) {
                for (a, b) in g.iter().zip(w) {
                    assert!((a - b).abs() < 1e-9, "{ff:?}: {a} vs {b}");
                }
            }
        }
    }
}

//! The stepping components for a combined (2.5D) model (`../shared/spec/combined.md`), built on
//! the simulator's own code: the plant [`Body25`](crate::model::combined::Body25), the
//! controller [`Controller25`], the integrator `sim::combined` made resumable
//! ([`Stepper25`]).
//!
//! Both accelerations are inputs (`a_x` and `a_y` act on the body at once). The state is the
//! `2N` generalised coordinates of combined.md, `q = (theta_1, ..., theta_N, psi_1, ..., psi_N)`
//! (absolute pitch and roll, rad) and their rates; the occupant's output columns are the
//! projected relative angles `<segment>_pitch_deg`, `<segment>_roll_deg` of `occufit simulate`
//! (then `belt_force_kN` with a belt). The onset is the model's `controller.onset_s` (or the
//! session's) or detected online from `max(|a_x|, |a_y|)`; with one `Tr` both planes switch at
//! `tp = max(t_i + Tr, t_detect)`, with two each plane at its own (`Timing::tp_s` the `theta`
//! rows', `Timing::tp_lateral_s` the `psi` rows'). The time rule is that of the planar
//! components (`serve::stepper`).
//!
//! Occupant mode: every block of combined.md (passive joints, contacts, belt, delay, lags,
//! reference weights), integrated as `occufit simulate` integrates it: each advance continues the
//! same walk over the samples received, with the same steps in the same order, so that the
//! state after each advance is `occufit simulate`'s on that pulse (the general path: the closed
//! form after perception is a batch fast path, never taken here).
//!
//! Controller mode (somebody else's body): the law of `Controller25` on the received
//! coordinates and rates (both internal models, reference weights, every feedforward); passive
//! joints, contacts and the belt belong to the client's body and are not applied. A neural delay
//! and activation lags as the planar controller with extension blocks has them
//! (`serve::stepper_ext`, the same code): the sensed state `q(t - d)`, `q'(t - d)` interpolated
//! from the states received, the lags integrated exactly between steps (the command linear in
//! time, the interval split at each plane's gain switch it crosses).

use super::component::{
    check_time_after, joint_torques_of, occupant_keep_s, occupant_sim_options, Accel, ControlOutput, OccupantState, Side, StepOptions, SteppingController,
    SteppingOccupant, Timing, TimingState,
};
use super::stepper_ext::{torques_at, Lags, Received};
use crate::control::combined::Controller25;
use crate::error::{Error, Result};
use crate::model::combined::{projected, Trig25};
use crate::modelfile::combined::CombinedFile;
use crate::signal::{Loads, Pulse};
use crate::sim::combined::stepping::{Checkpoint25, Stepper25};
use crate::sim::combined::CombinedPrepared;
use crate::sim::{no_finite_motion, SimOptions};
use crate::with_combined_size;
use nalgebra::SVector;

/// The names of a combined model's coordinates, in the order of `q`: `<segment>_theta_rad` for
/// every segment, then `<segment>_psi_rad` (combined.md's absolute pitch and roll).
pub fn coordinate_names(model: &CombinedFile) -> Vec<String> {
    let n = model.names();
    n.iter().map(|s| format!("{s}_theta_rad")).chain(n.iter().map(|s| format!("{s}_psi_rad"))).collect()
}

/// The names of their rates, in the same order: `<segment>_theta_rate_radps`, then
/// `<segment>_psi_rate_radps`.
pub fn rate_names(model: &CombinedFile) -> Vec<String> {
    let n = model.names();
    n.iter().map(|s| format!("{s}_theta_rate_radps")).chain(n.iter().map(|s| format!("{s}_psi_rate_radps"))).collect()
}

/// The names of the controller's torques, in the order of `ControlOutput::joint_torques_nm`:
/// `<segment>_pitch_joint_torque_nm` for every segment (the `theta` rows' generalised torques as
/// joint torques), then `<segment>_roll_joint_torque_nm` (the `psi` rows').
pub fn torque_names(model: &CombinedFile) -> Vec<String> {
    let n = model.names();
    n.iter().map(|s| format!("{s}_pitch_joint_torque_nm")).chain(n.iter().map(|s| format!("{s}_roll_joint_torque_nm"))).collect()
}

/// Both accelerations: committed samples, then possibly one pending sample at the end.
#[derive(Debug, Clone)]
struct LoadsHistory {
    loads: Loads,
    pending: bool,
    keep_s: f64,
}

impl LoadsHistory {
    fn new(keep_s: f64) -> Self {
        let empty = || Pulse { time_s: Vec::new(), a_h_mps2: Vec::new() };
        LoadsHistory { loads: Loads { x: empty(), y: empty() }, pending: false, keep_s }
    }
    fn is_empty(&self) -> bool {
        self.loads.x.time_s.is_empty()
    }
    fn committed_last(&self) -> Option<f64> {
        let n = self.loads.x.time_s.len() - usize::from(self.pending);
        (n > 0).then(|| self.loads.x.time_s[n - 1])
    }
    fn drop_pending(&mut self) {
        if self.pending {
            for p in [&mut self.loads.x, &mut self.loads.y] {
                p.time_s.pop();
                p.a_h_mps2.pop();
            }
            self.pending = false;
        }
    }
    fn push_pending(&mut self, t: f64, a: Accel) {
        for (p, v) in [(&mut self.loads.x, a.x_mps2), (&mut self.loads.y, a.y_mps2)] {
            p.time_s.push(t);
            p.a_h_mps2.push(v);
        }
        self.pending = true;
    }
    /// Forget samples older than needed (a delayed perception reaches back `Tr`), in batches.
    fn prune(&mut self, t_now: f64) {
        let ts = &self.loads.x.time_s;
        if ts.len() < 8192 {
            return;
        }
        let cut = ts.partition_point(|&t| t < t_now - self.keep_s).min(ts.len().saturating_sub(4));
        if cut > 0 {
            for p in [&mut self.loads.x, &mut self.loads.y] {
                p.time_s.drain(..cut);
                p.a_h_mps2.drain(..cut);
            }
        }
    }
}

/// What the onset detector of combined.md is fed: `max(|a_x|, |a_y|)`.
fn onset_signal(a: Accel) -> f64 {
    a.x_mps2.abs().max(a.y_mps2.abs())
}

fn finite_accel(a: Accel) -> Result<()> {
    if !(a.x_mps2.is_finite() && a.y_mps2.is_finite()) {
        return Err(Error::Invalid("the acceleration must be a finite number".into()));
    }
    Ok(())
}

/// The time rule's commit: a later time commits the pending sample and timing, the same time
/// drops them.
fn commit_or_drop(hist: &mut LoadsHistory, committed: &mut TimingState, pending: &mut Option<(f64, TimingState)>, t: f64) {
    if let Some((tp, ts)) = *pending {
        if t > tp {
            hist.pending = false;
            *committed = ts;
        } else {
            hist.drop_pending();
        }
        *pending = None;
    }
}

/// The stepping occupant of a combined model of `Q = 2N` coordinates.
struct Occupant25<const Q: usize> {
    prep: CombinedPrepared<Q>,
    /// The controller, its `tp` set per advance.
    ctl: Controller25<Q>,
    columns: Vec<String>,
    opts: SimOptions,
    /// The samples received back to the reach of the delays (the integrator's knots are the
    /// sample times).
    hist: LoadsHistory,
    committed: TimingState,
    pending: Option<(f64, TimingState)>,
    given_onset: Option<f64>,
    tr: [f64; 2],
    /// The integrator (at the pending time after an advance) and its checkpoint at the last
    /// committed time.
    run: Option<(Stepper25<Q>, Checkpoint25<Q>)>,
}

impl<const Q: usize> Occupant25<Q> {
    fn new(model: &CombinedFile, given_onset: Option<f64>, opts: SimOptions) -> Self {
        let prep = CombinedPrepared::<Q>::new(model);
        let tr = model.controller.reaction_time_s.per_plane();
        let ctl = prep.ctl.clone();
        Occupant25 {
            hist: LoadsHistory::new(occupant_keep_s(tr[0].max(tr[1]), ctl.delay_s)),
            prep,
            ctl,
            columns: model.angle_columns(),
            opts,
            committed: TimingState::per_plane(given_onset, tr),
            pending: None,
            given_onset,
            tr,
            run: None,
        }
    }

    fn output(&self, t: f64, q: SVector<f64, Q>, w: SVector<f64, Q>, timing: Timing) -> OccupantState {
        let (p, p0) = (projected(&q), projected(&self.prep.body.q0));
        OccupantState {
            angles_rad: q.iter().copied().collect(),
            rates_radps: w.iter().copied().collect(),
            relative_deg: (0..Q).map(|c| (p[c] - p0[c]).to_degrees()).collect(),
            belt_force_kn: self.prep.body.belt.as_ref().map(|_| self.prep.body.belt_tension(t, &q, &w) / 1000.0),
            timing,
        }
    }

    /// The perfect-model shortcut, as the batch run with the same options takes it.
    fn perfect(&self) -> bool {
        self.prep.perfect_model && self.opts.allow_fast_path
    }
}

impl<const Q: usize> SteppingOccupant for Occupant25<Q> {
    fn advance_to(&mut self, t: f64, accel: Accel) -> Result<OccupantState> {
        finite_accel(accel)?;
        let restart = self.hist.loads.x.time_s.len() == 1 && self.pending.is_none() && self.hist.loads.x.time_s[0] == t;
        if self.hist.is_empty() || restart {
            // The start (or a repeat of it): at rest in the initial posture.
            if !t.is_finite() {
                return Err(Error::Invalid(format!("advance: time {t} is not a finite number of seconds")));
            }
            self.hist = LoadsHistory::new(self.hist.keep_s);
            let mut timing = TimingState::per_plane(self.given_onset, self.tr);
            timing.observe(t, onset_signal(accel));
            self.hist.push_pending(t, accel);
            self.hist.pending = false;
            self.committed = timing;
            self.ctl.schedule.tp_s = timing.tp_per_plane();
            let stepper = Stepper25::new(&self.prep.body, &self.ctl, &self.hist.loads, self.perfect());
            let cp = stepper.checkpoint();
            self.run = Some((stepper, cp));
            return Ok(self.output(t, self.prep.body.q0, SVector::zeros(), timing.timing));
        }
        let pending_t = self.pending.map(|p| p.0);
        if pending_t != Some(t) {
            check_time_after(t, self.hist.committed_last(), "advance")?;
        }
        let Some((mut stepper, mut cp)) = self.run.take() else {
            return Err(Error::Invalid("advance: the occupant has no state; start again".into()));
        };
        match pending_t {
            Some(pt) if t > pt => cp = stepper.checkpoint(),
            Some(_) => stepper.restore(&cp),
            None => {}
        }
        commit_or_drop(&mut self.hist, &mut self.committed, &mut self.pending, t);
        if let Some(tc) = self.hist.committed_last() {
            // A restore goes back to `tc`: it senses no earlier than `tc - d` and looks the
            // loads up no earlier than `tc - Tr` (`keep_s` reaches beyond both).
            self.hist.prune(tc);
            stepper.forget_before(tc - self.hist.keep_s);
        }
        let mut timing = self.committed;
        timing.observe(t, onset_signal(accel));
        self.hist.push_pending(t, accel);
        self.ctl.schedule.tp_s = timing.tp_per_plane();
        let finished = stepper.advance(&self.prep.body, &self.ctl, &self.hist.loads, t, &self.opts);
        let (q, w) = stepper.state();
        if !finished || q.iter().chain(w.iter()).any(|v| !v.is_finite()) {
            // Gave up (the switch limit) or diverged: back to the last committed state.
            self.hist.drop_pending();
            stepper.restore(&cp);
            self.run = Some((stepper, cp));
            return Err(no_finite_motion(t, &self.opts));
        }
        self.run = Some((stepper, cp));
        self.pending = Some((t, timing));
        Ok(self.output(t, q, w, timing.timing))
    }

    fn timing(&self) -> Timing {
        self.pending.map(|p| p.1).unwrap_or(self.committed).timing
    }

    fn columns(&self) -> Vec<String> {
        self.columns.clone()
    }
}

/// The stepping controller of a combined model of `Q = 2N` coordinates.
struct Controller25Stepping<const Q: usize> {
    ctl: Controller25<Q>,
    received: Received<Q>,
    lags: Lags<Q>,
    hist: LoadsHistory,
    committed: TimingState,
    pending: Option<(f64, TimingState)>,
    demand_from_first: bool,
}

impl<const Q: usize> SteppingController for Controller25Stepping<Q> {
    fn step_on(&mut self, t: f64, accel: Accel, angles_rad: &[f64], rates_radps: &[f64], side: Side) -> Result<ControlOutput> {
        if angles_rad.len() != Q || rates_radps.len() != Q {
            return Err(Error::Invalid(format!(
                "{} angles and {} rates; expected {Q} of each for this combined model: theta_1..theta_{n}, psi_1..psi_{n} (rad) and their rates (rad/s)",
                angles_rad.len(),
                rates_radps.len(),
                n = Q / 2
            )));
        }
        if angles_rad.iter().chain(rates_radps).any(|v| !v.is_finite()) {
            return Err(Error::Invalid("angles and rates must be finite numbers".into()));
        }
        finite_accel(accel)?;
        let pending_t = self.pending.map(|p| p.0);
        if pending_t != Some(t) {
            check_time_after(t, self.hist.committed_last(), "step")?;
        }
        commit_or_drop(&mut self.hist, &mut self.committed, &mut self.pending, t);
        let q = SVector::<f64, Q>::from_column_slice(angles_rad);
        let w = SVector::<f64, Q>::from_column_slice(rates_radps);
        let first = self.hist.is_empty();
        if self.demand_from_first && first {
            self.ctl.q0 = q;
        }
        let mut timing = self.committed;
        timing.observe(t, onset_signal(accel));
        self.hist.push_pending(t, accel);
        let tp = timing.tp_per_plane();
        self.ctl.schedule.tp_s = tp;
        let te = side.eval_time(t);
        let (ctl, loads) = (&self.ctl, &self.hist.loads);
        let cmd = |rec: &Received<Q>, s: f64, left: bool| {
            // Without a delay the sensed state is the one received at `s`.
            let (q, w) = rec.state_at(s - ctl.delay_s);
            let te = if left { s.next_down() } else { s };
            let a_hat = ctl.perceived(te, [loads.x.at(s), loads.y.at(s)], loads);
            ctl.command(te, &Trig25::of(&q), &q, &w, a_hat)
        };
        let committed = self.hist.committed_last();
        let e = torques_at(&mut self.received, &mut self.lags, pending_t, t, (q, w, first), &tp, side, committed, cmd);
        self.pending = Some((t, timing));
        self.hist.prune(t);
        let n = Q / 2;
        let mut tau = joint_torques_of(&e.as_slice()[..n]);
        tau.extend(joint_torques_of(&e.as_slice()[n..]));
        if tau.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid("the torques are not finite for this state".into()));
        }
        Ok(ControlOutput { joint_torques_nm: tau, high_gains: te >= tp[0].max(tp[1]), timing: timing.timing })
    }

    fn timing(&self) -> Timing {
        self.pending.map(|p| p.1).unwrap_or(self.committed).timing
    }
}

fn onset_of(model: &CombinedFile, opts: &StepOptions) -> Result<Option<f64>> {
    let onset = opts.onset_s.or(model.controller.onset_s);
    if let Some(o) = onset {
        if !o.is_finite() {
            return Err(Error::Invalid(format!("onset {o} s is not a finite number")));
        }
    }
    Ok(onset)
}

fn segments_supported(model: &CombinedFile) -> Result<usize> {
    let n = model.segments.len();
    if n == 0 || n > 4 {
        return Err(Error::Invalid(format!("{n} segments; occufit supports 1 to 4 in a combined model")));
    }
    Ok(n)
}

/// A stepping occupant for a (validated) combined model file.
pub fn occupant_from_combined(model: &CombinedFile, opts: &StepOptions) -> Result<Box<dyn SteppingOccupant>> {
    let onset = onset_of(model, opts)?;
    let n = segments_supported(model)?;
    let sim = occupant_sim_options(opts)?;
    Ok(with_combined_size!(n, Q => Box::new(Occupant25::<Q>::new(model, onset, sim)) as Box<dyn SteppingOccupant>))
}

/// A stepping controller for a (validated) combined model file.
pub fn controller_from_combined(model: &CombinedFile, opts: &StepOptions) -> Result<Box<dyn SteppingController>> {
    let onset = onset_of(model, opts)?;
    let n = segments_supported(model)?;
    let tr = model.controller.reaction_time_s.per_plane();
    Ok(with_combined_size!(n, Q => {
        let mut ctl = CombinedPrepared::<Q>::new(model).ctl;
        ctl.schedule.tp_s = [f64::INFINITY; 2];
        Box::new(Controller25Stepping::<Q> {
            received: Received::new(ctl.delay_s),
            lags: Lags::new(&ctl.lags[..ctl.n_lags]),
            ctl,
            hist: LoadsHistory::new(tr[0].max(tr[1]) + 0.5),
            committed: TimingState::per_plane(onset, tr),
            pending: None,
            demand_from_first: opts.demand_from_first_step,
        }) as Box<dyn SteppingController>
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_session_keeps_bounded_memory_and_the_batch_motion() {
        // 14 s at 1 kHz of a combined pulse repeated every 4 s, every block (20 ms delay, two
        // lags, belt, contacts): the occupant drops old samples and delay records and still
        // moves exactly as the batch run on the whole pulse (the general path).
        let m = CombinedFile::example_model();
        let t: Vec<f64> = (0..14_000).map(|i| i as f64 * 0.001).collect();
        let on = |x: f64| (0.5..2.0).contains(&(x % 4.0));
        let ax: Vec<f64> = t.iter().map(|&x| if on(x) { -5.0 } else { 0.0 }).collect();
        let ay: Vec<f64> = t.iter().map(|&x| if on(x) { 4.0 } else { 0.0 }).collect();
        let loads = Loads::new(t.clone(), ax.clone(), ay.clone()).unwrap();
        let opts = occupant_sim_options(&StepOptions::default()).unwrap();
        let prep = CombinedPrepared::<4>::new(&m);
        let g = &m.controller.gains;
        let sch = prep.schedule(&g.sagittal, &g.lateral, 0.5, m.controller.reaction_time_s.per_plane());
        let mut q = vec![SVector::<f64, 4>::zeros(); t.len()];
        prep.run(&sch, &loads, &t, &opts, &mut q, None);
        let mut occ = Occupant25::<4>::new(&m, Some(0.5), opts);
        let (mut max_samples, mut max_recs) = (0, 0);
        for i in 0..t.len() {
            if i % 7 == 3 {
                // A probe with another acceleration, re-evaluated away (a restore).
                occ.advance_to(t[i], Accel { x_mps2: ax[i] + 2.0, y_mps2: ay[i] }).unwrap();
            }
            let s = occ.advance_to(t[i], Accel { x_mps2: ax[i], y_mps2: ay[i] }).unwrap();
            if i + 1 < t.len() {
                assert_eq!(s.angles_rad, q[i].as_slice().to_vec(), "at {} s", t[i]);
            }
            max_samples = max_samples.max(occ.hist.loads.x.time_s.len());
            max_recs = max_recs.max(occ.run.as_ref().unwrap().0.records_held());
        }
        // Samples: pruned in batches once 8192 are held. Records (one per 1 ms step, a few more
        // at switches): dropped in batches of FORGET_BATCH behind `keep_s` (0.62 s).
        assert!(max_samples <= 8192, "{max_samples} samples held");
        let bound = crate::sim::ext::stepping::FORGET_BATCH + 1000;
        assert!(max_recs <= bound, "{max_recs} records held (bound {bound})");
    }
}

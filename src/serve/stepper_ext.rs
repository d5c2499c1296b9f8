//! The stepping components for a model with extension blocks (`extensions.md`), built on the
//! simulator's own code: the controller law is [`Muscles`] (`control::muscles`, reference
//! weights included), the occupant is integrated by `sim::ext`'s integrator ([`ExtStepper`]:
//! passive joints, contacts, belt, delay, lags, switch location).
//!
//! Controller mode (somebody else's body):
//! - *Passive joints, contacts, belt* belong to the client's body: the controller's internal
//!   model knows only the chain (`extensions.md`), so they do not enter the torques at all.
//! - *Neural delay* `d`: the law is evaluated on the sensed state `phi(t - d)`, `phi'(t - d)`,
//!   taken from the session's history of received states: the committed samples plus the
//!   message's own, interpolated by the cubic Hermite polynomial of the angles through the two
//!   samples around `t - d` with the rates as its slopes (angles to O(h^4), rates, its
//!   derivative, to O(h^3) in the client's step `h`). Before the first time `t_start` the body is
//!   at rest in the posture of the first sample.
//! - *Activation lags*: the lag states are integrated from the last committed time to the
//!   message's time exactly (the matrix exponential of the lag ODE augmented by its input), with
//!   the command `tau_cmd` linear between its values at the two times. When `tp` falls inside the
//!   interval the command jumps there: the interval is split at `tp`, with the command's left
//!   (low-gain) and right (high-gain) values at `tp`. At `t_start` every lag holds the command.
//! - *Reference weights*: part of the law ([`Muscles::demand`]).
//! - The time rule of the module docs holds: samples, lag states and the acceleration are
//!   committed only when a later time arrives.
//!
//! Occupant mode: the simulator's extension integrator, resumable (`sim::ext::stepping`, the
//! same steps as `run_ext` in the same order), is advanced from the last committed time to the
//! message's time over the samples received (linear in between); a checkpoint at the committed
//! time serves repeated times. The state after each advance is `occufit simulate`'s on that pulse
//! (the same knots: sample times, `tp`, the delayed kinks, the retraction table, located contact
//! and belt switches), and an advance integrates its own interval only.

use super::component::{
    advance_history, check_time, joint_torques, occupant_keep_s, Accel, ControlOutput, History, OccupantState, Side, SteppingController, SteppingOccupant,
    Timing, TimingState,
};
use crate::control::muscles::Muscles;
use crate::control::Schedule;
use crate::error::{Error, Result};
use crate::model::body::{Body, Trig};
use crate::model::Chain;
use crate::modelfile::ModelFile;
use crate::signal::Plane;
use crate::sim::ext::stepping::{Checkpoint, ExtStepper};
use crate::sim::{no_finite_motion, SimOptions};
use nalgebra::{SMatrix, SVector};

/// The model's controller with its extension blocks; `tp` is set per evaluation.
pub(super) fn muscles_for<const N: usize>(model: &ModelFile) -> Muscles<N> {
    let internal = Chain::<N>::from_internal(&model.internal(), model.gravity_mps2);
    let c = &model.controller;
    let mut schedule = Schedule::<N>::new(&c.gains, 0.0, c.reaction_time_s, c.feedforward);
    schedule.tp_s = f64::INFINITY;
    Muscles::new(model, internal, schedule)
}

/// One received body state.
#[derive(Debug, Clone, Copy)]
struct Sample<const N: usize> {
    t: f64,
    phi: SVector<f64, N>,
    w: SVector<f64, N>,
}

/// The lag states at a time, with the command there.
#[derive(Debug, Clone, Copy)]
struct LagState<const N: usize> {
    t: f64,
    u: SVector<f64, N>,
    x1: SVector<f64, N>,
    x2: SVector<f64, N>,
}

/// The exact propagator of the lags over `h` for an input linear in time: the state
/// `(x1, x2, u, u')` obeys `y' = M y` with `x1' = (u - x1) / tau_1`, `x2' = (x1 - x2) / tau_2`
/// (one lag: `x2` is unused), `u' = const`; `exp(M h)` (nalgebra's Pade approximant with scaling
/// and squaring, accurate to rounding) propagates it. The last two step lengths are cached.
#[derive(Debug, Clone)]
struct LagPropagator {
    m: SMatrix<f64, 4, 4>,
    cache: [(f64, SMatrix<f64, 4, 4>); 2],
    next: usize,
}

impl LagPropagator {
    fn new(lags: &[f64]) -> Self {
        let mut m = SMatrix::<f64, 4, 4>::zeros();
        if let Some(&t1) = lags.first() {
            m[(0, 0)] = -1.0 / t1;
            m[(0, 2)] = 1.0 / t1;
        }
        if let Some(&t2) = lags.get(1) {
            m[(1, 0)] = 1.0 / t2;
            m[(1, 1)] = -1.0 / t2;
        }
        m[(2, 3)] = 1.0;
        LagPropagator { m, cache: [(f64::NAN, SMatrix::zeros()); 2], next: 0 }
    }

    fn exp(&mut self, h: f64) -> SMatrix<f64, 4, 4> {
        if let Some((_, e)) = self.cache.iter().find(|(hc, _)| *hc == h) {
            return *e;
        }
        let e = (self.m * h).exp();
        self.cache[self.next] = (h, e);
        self.next = 1 - self.next;
        e
    }

    /// Lag states after `h` from `(x1, x2)` with the input linear from `u0` to `u1`.
    fn advance<const N: usize>(
        &mut self,
        x1: &SVector<f64, N>,
        x2: &SVector<f64, N>,
        u0: &SVector<f64, N>,
        u1: &SVector<f64, N>,
        h: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        if h <= 0.0 {
            return (*x1, *x2);
        }
        let e = self.exp(h);
        let slope = (u1 - u0) / h;
        let row = |r: usize| x1 * e[(r, 0)] + x2 * e[(r, 1)] + u0 * e[(r, 2)] + slope * e[(r, 3)];
        (row(0), row(1))
    }
}

/// Pieces of a client step over which a delayed command is taken linear.
const LAG_PIECES: usize = 8;

/// The states a stepping controller received, for the delayed sensed state: the committed
/// ones, then the pending one. Shared by the planar and the combined controllers.
#[derive(Debug, Clone)]
pub(super) struct Received<const N: usize> {
    delay_s: f64,
    samples: Vec<Sample<N>>,
    /// The first time and the rest posture before it.
    start: Option<(f64, SVector<f64, N>)>,
}

impl<const N: usize> Received<N> {
    pub(super) fn new(delay_s: f64) -> Self {
        Received { delay_s, samples: Vec::new(), start: None }
    }

    /// The state at `ts` from the samples: rest before the start, else the cubic Hermite
    /// interpolant of the angles (slopes: the rates) and its derivative.
    pub(super) fn state_at(&self, ts: f64) -> (SVector<f64, N>, SVector<f64, N>) {
        let (t0, rest) = self.start.expect("a sample was received");
        if ts < t0 {
            return (rest, SVector::zeros());
        }
        let s = &self.samples;
        let i = s.partition_point(|x| x.t <= ts);
        if i == 0 {
            // Older than the samples kept (never: pruning keeps the interval's reach).
            return (s[0].phi, s[0].w);
        }
        if i == s.len() || s[i - 1].t == ts {
            let l = &s[i - 1];
            return (l.phi, l.w);
        }
        let (a, b) = (&s[i - 1], &s[i]);
        let h = b.t - a.t;
        let th = (ts - a.t) / h;
        let (t2, t3) = (th * th, th * th * th);
        let (h00, h10, h01, h11) = (2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + th, -2.0 * t3 + 3.0 * t2, t3 - t2);
        let (d00, d10, d01, d11) = (6.0 * t2 - 6.0 * th, 3.0 * t2 - 4.0 * th + 1.0, -6.0 * t2 + 6.0 * th, 3.0 * t2 - 2.0 * th);
        let phi = a.phi * h00 + a.w * (h * h10) + b.phi * h01 + b.w * (h * h11);
        let w = (a.phi * d00 + b.phi * d01) / h + a.w * d10 + b.w * d11;
        (phi, w)
    }

    /// Forget samples the next intervals cannot reach (`t_c - d` and later are kept), in batches;
    /// `committed`: the last committed time.
    fn prune(&mut self, committed: Option<f64>) {
        if self.samples.len() < 4096 {
            return;
        }
        let reach = committed.unwrap_or(f64::NEG_INFINITY) - self.delay_s;
        let cut = self.samples.partition_point(|x| x.t <= reach).saturating_sub(1);
        if cut > 0 {
            self.samples.drain(..cut);
        }
    }
}

/// The activation lags of a stepping controller: their states at the last committed time and
/// after the pending step, and their exact propagator.
#[derive(Debug, Clone)]
pub(super) struct Lags<const N: usize> {
    n_lags: usize,
    lag: Option<LagState<N>>,
    lag_pending: Option<LagState<N>>,
    prop: LagPropagator,
}

impl<const N: usize> Lags<N> {
    pub(super) fn new(lags: &[f64]) -> Self {
        Lags { n_lags: lags.len(), lag: None, lag_pending: None, prop: LagPropagator::new(lags) }
    }

    /// The lag states over `[ta, tb]` from `(x1, x2)`, the command going from `ua` to `ub`.
    /// Without a delay the command inside the interval is not known (it depends on the body's
    /// state there) and is taken linear; with a delay `d >= tb - ta` it is a function of the
    /// committed history only, evaluated at `LAG_PIECES - 1` inner points, linear between them.
    #[allow(clippy::too_many_arguments)]
    fn lag_over(
        &mut self,
        rec: &Received<N>,
        cmd: &impl Fn(&Received<N>, f64, bool) -> SVector<f64, N>,
        x1: SVector<f64, N>,
        x2: SVector<f64, N>,
        ta: f64,
        ua: SVector<f64, N>,
        tb: f64,
        ub: SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let d = rec.delay_s;
        if !(d > 0.0 && tb - ta <= d) || LAG_PIECES == 1 {
            return self.prop.advance(&x1, &x2, &ua, &ub, tb - ta);
        }
        let (mut x1, mut x2, mut s0, mut u0) = (x1, x2, ta, ua);
        let hp = (tb - ta) / LAG_PIECES as f64;
        for i in 1..=LAG_PIECES {
            let (s1, u1) = if i == LAG_PIECES {
                (tb, ub)
            } else {
                let s1 = ta + i as f64 * hp;
                (s1, cmd(rec, s1, false))
            };
            (x1, x2) = self.prop.advance(&x1, &x2, &u0, &u1, s1 - s0);
            (s0, u0) = (s1, u1);
        }
        (x1, x2)
    }
}

/// The controller's received states and lags at a new time `t` of a step (the time rule: a time
/// after the pending one commits its sample and lag states, the same time drops them), the
/// state `(phi, w)` received at `t` recorded (`first`: the session's first time, the start: at
/// rest in this posture before it). Then the generalised torques at `t`: the command
/// `cmd(received, s, left)` (the law at `s` on the sensed state, `left`: its limit from before
/// `s`) through the lags, integrated from the last committed time with the command linear in
/// time, the interval split at every gain switch in `tps` it crosses (the command jumps there:
/// its left and right values). The left limit differs from the law at `t` only at a switch; the
/// lagged torque is continuous there (the lags integrate the command up to `t` from the left),
/// so only the unlagged command has a left limit of its own.
#[allow(clippy::too_many_arguments)]
pub(super) fn torques_at<const N: usize>(
    rec: &mut Received<N>,
    lags: &mut Lags<N>,
    pending_t: Option<f64>,
    t: f64,
    (phi, w, first): (SVector<f64, N>, SVector<f64, N>, bool),
    tps: &[f64],
    side: Side,
    committed: Option<f64>,
    cmd: impl Fn(&Received<N>, f64, bool) -> SVector<f64, N>,
) -> SVector<f64, N> {
    if let Some(pt) = pending_t {
        if t > pt {
            lags.lag = lags.lag_pending;
        } else {
            rec.samples.pop();
        }
        lags.lag_pending = None;
    }
    if first {
        rec.start = Some((t, phi));
    }
    rec.samples.push(Sample { t, phi, w });
    let u = cmd(rec, t, false);
    let e = if lags.n_lags == 0 {
        if side == Side::Left {
            cmd(rec, t, true)
        } else {
            u
        }
    } else {
        // The lag state keeps the command's value from `t` on, with which the next interval
        // starts.
        let next = match lags.lag {
            None => LagState { t, u, x1: u, x2: u },
            Some(c) => {
                let (mut x1, mut x2, mut ta, mut ua) = (c.x1, c.x2, c.t, c.u);
                let mut crossed: Vec<f64> = tps.iter().copied().filter(|&tp| c.t < tp && tp <= t).collect();
                crossed.sort_by(f64::total_cmp);
                for tp in crossed {
                    let ul = cmd(rec, tp, true);
                    (x1, x2) = lags.lag_over(rec, &cmd, x1, x2, ta, ua, tp, ul);
                    ta = tp;
                    ua = if tp == t { u } else { cmd(rec, tp, false) };
                }
                (x1, x2) = lags.lag_over(rec, &cmd, x1, x2, ta, ua, t, u);
                LagState { t, u, x1, x2 }
            }
        };
        lags.lag_pending = Some(next);
        if lags.n_lags == 1 {
            next.x1
        } else {
            next.x2
        }
    };
    rec.prune(committed);
    e
}

/// The stepping controller of a model with extension blocks.
pub(super) struct ControllerExt<const N: usize> {
    mus: Muscles<N>,
    plane: Plane,
    hist: History,
    committed: TimingState,
    pending: Option<(f64, TimingState)>,
    demand_from_first: bool,
    received: Received<N>,
    lags: Lags<N>,
}

impl<const N: usize> ControllerExt<N> {
    pub(super) fn new(model: &ModelFile, committed: TimingState, keep_s: f64, demand_from_first: bool) -> Self {
        let mus = muscles_for::<N>(model);
        let lags = Lags::new(&mus.lags[..mus.n_lags]);
        ControllerExt {
            received: Received::new(mus.delay_s),
            mus,
            plane: model.plane,
            hist: History::new(keep_s),
            committed,
            pending: None,
            demand_from_first,
            lags,
        }
    }
}

impl<const N: usize> SteppingController for ControllerExt<N> {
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
        let first = self.hist.pulse.time_s.is_empty();
        if first && self.demand_from_first {
            self.mus.phi0 = phi;
        }
        let mut timing = self.committed;
        timing.observe(t, a_h);
        self.hist.push_pending(t, a_h);
        let tp = timing.tp();
        self.mus.schedule.tp_s = tp;
        let (mus, pulse) = (&self.mus, &self.hist.pulse);
        let cmd = |rec: &Received<N>, s: f64, left: bool| {
            let (phi, w) = rec.state_at(s - mus.delay_s);
            let te = if left { s.next_down() } else { s };
            let a_hat = mus.perceived(te, pulse.at(s), pulse);
            mus.command(te, &Trig::of(&phi), &phi, &w, a_hat)
        };
        let committed = self.hist.committed_last().map(|c| c.0);
        let e = torques_at(&mut self.received, &mut self.lags, pending_t, t, (phi, w, first), &[tp], side, committed, cmd);
        self.pending = Some((t, timing));
        self.hist.prune(t);
        let tau = joint_torques(&e);
        if tau.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid("the torques are not finite for this state".into()));
        }
        Ok(ControlOutput { joint_torques_nm: tau, high_gains: side.eval_time(t) >= tp, timing: timing.timing })
    }

    fn timing(&self) -> Timing {
        self.pending.map(|p| p.1).unwrap_or(self.committed).timing
    }
}

/// The stepping occupant of a model with extension blocks.
pub(super) struct OccupantExt<const N: usize> {
    body: Body<N>,
    mus: Muscles<N>,
    plane: Plane,
    columns: Vec<String>,
    opts: SimOptions,
    /// Every sample received (the integrator's knot lists are the pulse's sample times).
    hist: History,
    committed: TimingState,
    pending: Option<(f64, TimingState)>,
    given_onset: Option<f64>,
    tr: f64,
    /// The integrator (at the pending time after an advance), and its checkpoint at the last
    /// committed time.
    run: Option<(ExtStepper<N>, Checkpoint<N>)>,
}

impl<const N: usize> OccupantExt<N> {
    pub(super) fn new(model: &ModelFile, given_onset: Option<f64>, opts: SimOptions) -> Self {
        let tr = model.controller.reaction_time_s;
        let mus = muscles_for::<N>(model);
        OccupantExt {
            body: Body::new(model),
            hist: History::new(occupant_keep_s(tr, mus.delay_s)),
            mus,
            plane: model.plane,
            columns: model.angle_columns(),
            opts,
            committed: TimingState::new(given_onset, tr),
            pending: None,
            given_onset,
            tr,
            run: None,
        }
    }

    fn output(&self, phi: SVector<f64, N>, w: SVector<f64, N>, tension_n: f64, timing: Timing) -> OccupantState {
        OccupantState {
            angles_rad: phi.iter().copied().collect(),
            rates_radps: w.iter().copied().collect(),
            relative_deg: (0..N).map(|k| (phi[k] - self.body.phi0[k]).to_degrees()).collect(),
            belt_force_kn: self.body.belt.as_ref().map(|_| tension_n / 1000.0),
            timing,
        }
    }

    fn ctl(&self, tp: f64) -> Muscles<N> {
        Muscles { schedule: Schedule { tp_s: tp, ..self.mus.schedule }, ..self.mus }
    }
}

impl<const N: usize> SteppingOccupant for OccupantExt<N> {
    fn advance_to(&mut self, t: f64, accel: Accel) -> Result<OccupantState> {
        let a_h = accel.in_plane(self.plane);
        if !a_h.is_finite() {
            return Err(Error::Invalid("the acceleration must be a finite number".into()));
        }
        let restart = self.hist.pulse.time_s.len() == 1 && self.pending.is_none() && self.hist.pulse.time_s[0] == t;
        if self.hist.pulse.time_s.is_empty() || restart {
            if !t.is_finite() {
                return Err(Error::Invalid(format!("advance: time {t} is not a finite number of seconds")));
            }
            self.hist = History::new(self.hist.keep_s);
            let mut timing = TimingState::new(self.given_onset, self.tr);
            timing.observe(t, a_h);
            self.hist.push_pending(t, a_h);
            self.hist.pending = false;
            self.committed = timing;
            let stepper = ExtStepper::new(&self.body, &self.ctl(timing.tp()), &self.hist.pulse);
            let cp = stepper.checkpoint();
            self.run = Some((stepper, cp));
            let (phi0, zero) = (self.body.phi0, SVector::<f64, N>::zeros());
            let tension = self.body.belt_tension(t, &phi0, &zero);
            return Ok(self.output(phi0, zero, tension, timing.timing));
        }
        let pending_t = self.pending.map(|p| p.0);
        if pending_t != Some(t) {
            check_time(t, &self.hist, "advance")?;
        }
        let Some((mut stepper, mut cp)) = self.run.take() else {
            return Err(Error::Invalid("advance: the occupant has no state; start again".into()));
        };
        match pending_t {
            Some(pt) if t > pt => cp = stepper.checkpoint(),
            Some(_) => stepper.restore(&cp),
            None => {}
        }
        advance_history(&mut self.hist, &mut self.committed, &mut self.pending, t);
        if let Some((tc, _)) = self.hist.committed_last() {
            // A restore goes back to `tc`: it senses no earlier than `tc - d` and looks the
            // pulse up no earlier than `tc - Tr` (`keep_s` reaches beyond both).
            self.hist.prune(tc);
            stepper.forget_before(tc - self.hist.keep_s);
        }
        let mut timing = self.committed;
        timing.observe(t, a_h);
        self.hist.push_pending(t, a_h);
        let ctl = self.ctl(timing.tp());
        let finished = stepper.advance(&self.body, &ctl, &self.hist.pulse, t, &self.opts);
        let (phi, w) = stepper.state();
        if !finished || phi.iter().chain(w.iter()).any(|v| !v.is_finite()) {
            // Gave up (the switch limit) or diverged: back to the last committed state, as
            // `occufit simulate` reports it.
            self.hist.drop_pending();
            stepper.restore(&cp);
            self.run = Some((stepper, cp));
            return Err(no_finite_motion(t, &self.opts));
        }
        let tension = self.body.belt_tension(t, &phi, &w);
        self.run = Some((stepper, cp));
        self.pending = Some((t, timing));
        Ok(self.output(phi, w, tension, timing.timing))
    }

    fn timing(&self) -> Timing {
        self.pending.map(|p| p.1).unwrap_or(self.committed).timing
    }

    fn columns(&self) -> Vec<String> {
        self.columns.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn occupant_advances_equal_run_ext_at_every_sample() {
        use crate::sim::ext::{run_ext, ExtOut};
        for ff in [crate::modelfile::Feedforward::Perceived, crate::modelfile::Feedforward::Delayed] {
            for plane in [Plane::Sagittal, Plane::Lateral] {
                let mut m = crate::modelfile::blocks::example_model(plane);
                m.controller.onset_s = Some(0.0);
                m.controller.feedforward = ff;
                let t: Vec<f64> = (0..171).map(|i| -0.2 + i as f64 * 0.01).collect();
                let sign = if plane == Plane::Sagittal { -1.0 } else { 1.0 };
                let a: Vec<f64> = t.iter().map(|&x| if x <= 0.0 { 0.0 } else { 7.0 * sign * (x / 0.15).min(1.0) }).collect();
                let pulse = crate::signal::Pulse::new(t.clone(), a.clone()).unwrap();
                let mut occ = OccupantExt::<2>::new(&m, Some(0.0), SimOptions::default());
                let body = Body::<2>::new(&m);
                let mut ctl = muscles_for::<2>(&m);
                ctl.schedule.tp_s = m.controller.reaction_time_s;
                let mut phi = vec![SVector::<f64, 2>::zeros(); t.len()];
                let mut tension = vec![0.0; t.len()];
                run_ext(&body, &ctl, &pulse, &t, &SimOptions::default(), ExtOut { phi: &mut phi, tension_n: Some(&mut tension), rates: None });
                let acc = |x: f64| if plane == Plane::Sagittal { Accel { x_mps2: x, y_mps2: 0.0 } } else { Accel { x_mps2: 0.0, y_mps2: -x } };
                for i in 0..t.len() {
                    if i % 4 == 2 {
                        // A probe at this time with another acceleration, re-evaluated away.
                        occ.advance_to(t[i], acc(a[i] + 3.0)).unwrap();
                    }
                    let s = occ.advance_to(t[i], acc(a[i])).unwrap();
                    // The same steps in the same order: equal, but at the last sample, where
                    // `run_ext` ends its run on the output time rather than on a knot within
                    // 1e-12 s of it (a delayed kink): there to rounding.
                    if i + 1 < t.len() {
                        assert_eq!(s.angles_rad, vec![phi[i][0], phi[i][1]], "{ff:?} {plane:?} at {}", t[i]);
                        assert_eq!(s.belt_force_kn, Some(tension[i] / 1000.0));
                    } else {
                        assert!((s.angles_rad[0] - phi[i][0]).abs() < 1e-12 && (s.angles_rad[1] - phi[i][1]).abs() < 1e-12);
                    }
                }
            }
        }
    }

    #[test]
    fn a_long_session_keeps_bounded_memory_and_the_batch_motion() {
        // 14 s at 1 kHz of a braking pulse repeated every 4 s, `delayed` feedforward (the
        // longest reach back): the occupant drops old samples and delay records and still moves
        // exactly as `run_ext` on the whole pulse.
        use crate::sim::ext::{run_ext, ExtOut};
        let mut m = crate::modelfile::blocks::example_model(Plane::Sagittal);
        m.controller.onset_s = Some(0.5);
        m.controller.feedforward = crate::modelfile::Feedforward::Delayed;
        let t: Vec<f64> = (0..14_000).map(|i| i as f64 * 0.001).collect();
        let a: Vec<f64> = t.iter().map(|&x| if (0.5..2.0).contains(&(x % 4.0)) { -6.0 } else { 0.0 }).collect();
        let pulse = crate::signal::Pulse::new(t.clone(), a.clone()).unwrap();
        let mut occ = OccupantExt::<2>::new(&m, Some(0.5), SimOptions::default());
        let body = Body::<2>::new(&m);
        let mut ctl = muscles_for::<2>(&m);
        ctl.schedule.tp_s = 0.5 + m.controller.reaction_time_s;
        let mut phi = vec![SVector::<f64, 2>::zeros(); t.len()];
        run_ext(&body, &ctl, &pulse, &t, &SimOptions::default(), ExtOut { phi: &mut phi, tension_n: None, rates: None });
        let (mut max_samples, mut max_recs) = (0, 0);
        for i in 0..t.len() {
            if i % 7 == 3 {
                // A probe with another acceleration, re-evaluated away (a restore).
                occ.advance_to(t[i], Accel { x_mps2: a[i] - 2.0, y_mps2: 0.0 }).unwrap();
            }
            let s = occ.advance_to(t[i], Accel { x_mps2: a[i], y_mps2: 0.0 }).unwrap();
            if i + 1 < t.len() {
                assert_eq!(s.angles_rad, vec![phi[i][0], phi[i][1]], "at {} s", t[i]);
            }
            max_samples = max_samples.max(occ.hist.pulse.time_s.len());
            max_recs = max_recs.max(occ.run.as_ref().unwrap().0.records_held());
        }
        // Samples: pruned in batches once 8192 are held. Records (one per 1 ms step): dropped in
        // batches of FORGET_BATCH behind `keep_s` (Tr + d + 0.5 s, some 700 records).
        assert!(max_samples <= 8192, "{max_samples} samples held");
        let bound = crate::sim::ext::stepping::FORGET_BATCH + 1000;
        assert!(max_recs <= bound, "{max_recs} records held (bound {bound})");
    }

    #[test]
    fn lag_propagator_is_exact_for_a_linear_input() {
        // One lag, tau = 0.04, from x0 with u linear: x(h) = x0 E + u0 (1 - E) + (u1 - u0)(1 - tau (1 - E)/h).
        let mut p = LagPropagator::new(&[0.04]);
        let (x0, u0, u1, h) = (SVector::<f64, 1>::new(2.0), SVector::<f64, 1>::new(-1.0), SVector::<f64, 1>::new(3.0), 0.013);
        let (x1, _) = p.advance(&x0, &x0, &u0, &u1, h);
        let e = (-h / 0.04f64).exp();
        let want = 2.0 * e - (1.0 - e) + 4.0 * (1.0 - 0.04 * (1.0 - e) / h);
        assert!((x1[0] - want).abs() < 1e-13, "{} vs {want}", x1[0]);
        // Two equal lags with a constant input: x2 = u + (x0 - u)(1 + h/tau) e^(-h/tau) from x1 = x2 = x0.
        let mut p = LagPropagator::new(&[0.02, 0.02]);
        let (_, x2) = p.advance(&x0, &x0, &u0, &u0, h);
        let r = h / 0.02;
        let want = -1.0 + 3.0 * (1.0 + r) * (-r).exp();
        assert!((x2[0] - want).abs() < 1e-13, "{} vs {want}", x2[0]);
    }
}

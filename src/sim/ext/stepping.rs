//! [`run_ext`](super::run_ext) resumable: the same integrator (the same knots, steps, rest skip,
//! switch location and delay records, in the same order), advanced to one time after another
//! over a pulse that grows at its end, with checkpoints to go back to. The stepping occupant of
//! `occufit serve` and of the occupant FMU runs on it: an advance integrates its own interval
//! only.
//!
//! Contract: the samples of the pulse up to the time reached are never changed; a later call may
//! append samples, and samples older than the reach of the delays (`Tr` of a `delayed`
//! feedforward, the neural delay) may be dropped from its front. A checkpoint restores the
//! integrator exactly where it was taken. [`ExtStepper::forget_before`] bounds the records a long
//! run keeps.

pub use crate::sim::rk4::FORGET_BATCH;

use super::{static_knots, walk, End, KnotStream, Rhs, Walk, Y};
use crate::control::muscles::Muscles;
use crate::model::body::{Body, TrigCache};
use crate::signal::Pulse;
use crate::sim::rk4::Records;
use crate::sim::SimOptions;
use nalgebra::SVector;

/// Everything of the integration at one time but the delay records (which only grow, but for
/// those forgotten).
#[derive(Clone)]
pub struct Checkpoint<const N: usize> {
    walk: Walk<Y<N>>,
    rest_until: f64,
    /// Records up to this checkpoint, forgotten ones included.
    n_recs: usize,
    trig: TrigCache<N>,
    trig_sensed: TrigCache<N>,
    cache_t: f64,
    cache_u: SVector<f64, N>,
}

/// A run of the extended model from rest at `t_start`, advanced in pieces.
pub struct ExtStepper<const N: usize> {
    t_start: f64,
    cp: Checkpoint<N>,
    records: Records<N>,
}

impl<const N: usize> ExtStepper<N> {
    /// At rest in the initial posture at the pulse's first sample (the lags holding the command
    /// for the body at rest), as `run_ext` starts.
    pub fn new(body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse) -> Self {
        let t_start = pulse.t_start();
        ExtStepper {
            t_start,
            cp: Checkpoint {
                walk: Walk::at_start(body, ctl, pulse),
                rest_until: t_start,
                n_recs: 0,
                trig: TrigCache::new(),
                trig_sensed: TrigCache::new(),
                cache_t: f64::NAN,
                cache_u: SVector::zeros(),
            },
            records: Records::default(),
        }
    }

    /// Angles and rates at the time reached.
    pub fn state(&self) -> (SVector<f64, N>, SVector<f64, N>) {
        (self.cp.walk.y.q, self.cp.walk.y.w)
    }

    /// The integrator where it is.
    pub fn checkpoint(&self) -> Checkpoint<N> {
        Checkpoint { n_recs: self.records.count(), ..self.cp.clone() }
    }

    /// Back to a checkpoint of this run, taken after the records it needs were last forgotten
    /// (panics otherwise: its records are gone).
    pub fn restore(&mut self, cp: &Checkpoint<N>) {
        self.records.truncate_to(cp.n_recs);
        self.cp = cp.clone();
    }

    /// Drop the delay records that end before `t` (s), in batches of at least
    /// [`FORGET_BATCH`]: a run that is to sense no earlier time than `t` again (the neural delay
    /// looks `d` back from the time reached) keeps bounded memory, with the same results.
    /// Checkpoints taken before the records they need were forgotten cannot be restored.
    pub fn forget_before(&mut self, t: f64) {
        self.records.forget_before(t);
    }

    /// Delay records held (the memory a run keeps besides its pulse).
    pub fn records_held(&self) -> usize {
        self.records.recs.len()
    }

    /// Integrate to the sample time `t_end` of `pulse` with `ctl` (its `tp` may have become
    /// known since the last call, at or after the time reached), as `run_ext` does on the same
    /// pulse with `t_end` among its output times (the same walk over the same knots; the output
    /// times' knot list is the pulse's sample times). Returns `false` when the run gave up after
    /// more than `opts.max_switches` contact or belt switches (the state is then NaN; restore a
    /// checkpoint to go on from before).
    pub fn advance(&mut self, body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse, t_end: f64, opts: &SimOptions) -> bool {
        // The knot lists of `run_ext`, whole (the stream passes over what is behind).
        let extra = static_knots(body, ctl, pulse, self.cp.walk.t - 1e-6);
        let delayed_pts = [self.t_start, ctl.schedule.tp_s];
        let mut knots = KnotStream::new(pulse, ctl.delay_s, &delayed_pts, &pulse.time_s, &extra);
        // Start each list where `next_after` would have passed over to (the same positions).
        let t0 = self.cp.walk.t;
        for (i, (l, sh)) in knots.lists.iter().enumerate() {
            knots.idx[i] = l.partition_point(|&x| x + sh <= t0 + 1e-12);
        }
        let cp = &mut self.cp;
        let mut rhs = Rhs::new(body, ctl, pulse, std::mem::take(&mut self.records.recs));
        rhs.hist.rest_until = cp.rest_until;
        rhs.hist.cursor = self.records.cursor;
        (rhs.trig, rhs.trig_sensed, rhs.cache_t, rhs.cache_u) = (cp.trig, cp.trig_sensed, cp.cache_t, cp.cache_u);
        let finished = walk(&mut rhs, &mut knots, &mut cp.walk, t_end, End::OnKnot, opts, |_, _| {});
        cp.rest_until = rhs.hist.rest_until;
        (cp.trig, cp.trig_sensed, cp.cache_t, cp.cache_u) = (rhs.trig, rhs.trig_sensed, rhs.cache_t, rhs.cache_u);
        self.records.cursor = rhs.hist.cursor;
        self.records.recs = rhs.hist.recs;
        finished
    }
}

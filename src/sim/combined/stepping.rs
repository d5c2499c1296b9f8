//! The 2.5D integrator ([`super::integrate`]) resumable: the same walk (the same knots, steps,
//! rest skip, switch location and delay records, in the same order), advanced to one sample time
//! after another over a [`Loads`] that grows at its end, with checkpoints to go back to. The
//! stepping occupant of `occufit serve` and of the occupant FMU runs on it for combined models:
//! an advance integrates its own interval only (its knots are those of the window it crosses).
//!
//! Contract: the samples up to the time reached are never changed; a later call may append
//! samples, and samples older than the reach of the delays (`Tr` of a `delayed` feedforward, the
//! neural delay) may be dropped from its front. A checkpoint restores the integrator exactly where
//! it was taken. [`Stepper25::forget_before`] bounds the records a long run keeps. The closed form
//! after perception is a batch fast path and never taken here; the perfect-model shortcut (the
//! same ODE) is, when asked for.

use super::{knots, walk, walk_at_start, Rhs, Y};
use crate::control::combined::Controller25;
use crate::model::body::TrigCache;
use crate::model::combined::Body25;
use crate::signal::Loads;
use crate::sim::ext::{End, Walk};
use crate::sim::rk4::Records;
use crate::sim::SimOptions;
use nalgebra::SVector;

/// Everything of the integration at one time but the delay records (which only grow, but for
/// those forgotten).
#[derive(Debug, Clone)]
pub struct Checkpoint25<const Q: usize> {
    walk: Walk<Y<Q>>,
    /// Records up to this checkpoint, forgotten ones included.
    n_recs: usize,
    trig: TrigCache<Q>,
    trig_sensed: TrigCache<Q>,
    cache_t: f64,
    cache_u: SVector<f64, Q>,
}

/// A run of the 2.5D model from rest at the first sample, advanced in pieces.
pub struct Stepper25<const Q: usize> {
    /// The first sample's time, where the run started.
    t_start: f64,
    cp: Checkpoint25<Q>,
    records: Records<Q>,
    perfect: bool,
}

impl<const Q: usize> Stepper25<Q> {
    /// At rest in the initial posture at the first sample of `loads` (the lags holding the
    /// command for the body at rest), as the batch run starts. `perfect`: take the perfect-model
    /// shortcut ([`super::CombinedPrepared::perfect_model`] with the fast path allowed), as the
    /// batch run with the same options does.
    pub fn new(body: &Body25<Q>, ctl: &Controller25<Q>, loads: &Loads, perfect: bool) -> Self {
        Stepper25 {
            t_start: loads.t_start(),
            cp: Checkpoint25 {
                walk: walk_at_start(body, ctl, loads),
                n_recs: 0,
                trig: TrigCache::new(),
                trig_sensed: TrigCache::new(),
                cache_t: f64::NAN,
                cache_u: SVector::zeros(),
            },
            records: Records::default(),
            perfect,
        }
    }

    /// Coordinates and rates at the time reached.
    pub fn state(&self) -> (SVector<f64, Q>, SVector<f64, Q>) {
        (self.cp.walk.y.q, self.cp.walk.y.w)
    }

    /// The time reached, s.
    pub fn time_s(&self) -> f64 {
        self.cp.walk.t
    }

    /// The integrator where it is.
    pub fn checkpoint(&self) -> Checkpoint25<Q> {
        Checkpoint25 { n_recs: self.records.count(), ..self.cp.clone() }
    }

    /// Back to a checkpoint of this run, taken after the records it needs were last forgotten
    /// (panics otherwise: its records are gone).
    pub fn restore(&mut self, cp: &Checkpoint25<Q>) {
        self.records.truncate_to(cp.n_recs);
        self.cp = cp.clone();
    }

    /// As [`crate::sim::ext::stepping::ExtStepper::forget_before`]: the records that end before
    /// `t` (s) go, in batches; the run is not to sense an earlier time again.
    pub fn forget_before(&mut self, t: f64) {
        self.records.forget_before(t);
    }

    /// Delay records held (besides the loads, the memory a run keeps).
    pub fn records_held(&self) -> usize {
        self.records.recs.len()
    }

    /// Integrate to the sample time `t_end` of `loads` with `ctl` (its `tp` may have become known
    /// since the last call, at or after the time reached), as the batch run does on the same
    /// loads with the sample times as output times. Returns `false` when the run gave up after
    /// more than `opts.max_switches` switches or diverged (restore a checkpoint to go on).
    pub fn advance(&mut self, body: &Body25<Q>, ctl: &Controller25<Q>, loads: &Loads, t_end: f64, opts: &SimOptions) -> bool {
        let cp = &mut self.cp;
        // The batch run's knots in this advance's window (a margin behind the time reached,
        // far wider than the 1e-12 s merging, so that merged knots come out the same).
        let stat = knots(body, ctl, loads, self.t_start, &loads.x.time_s, cp.walk.t - 1e-6, t_end);
        let mut rhs = Rhs::new(body, ctl, loads, self.perfect);
        rhs.recs = std::mem::take(&mut self.records.recs);
        rhs.forgot = self.records.forgotten > 0;
        rhs.cursor = self.records.cursor;
        (rhs.trig, rhs.trig_sensed, rhs.cache_t, rhs.cache_u) = (cp.trig, cp.trig_sensed, cp.cache_t, cp.cache_u);
        let finished = walk(&mut rhs, &stat, &mut cp.walk, t_end, End::OnKnot, opts, |_, _| {});
        (cp.trig, cp.trig_sensed, cp.cache_t, cp.cache_u) = (rhs.trig, rhs.trig_sensed, rhs.cache_t, rhs.cache_u);
        self.records.cursor = rhs.cursor;
        self.records.recs = rhs.recs;
        finished
    }
}

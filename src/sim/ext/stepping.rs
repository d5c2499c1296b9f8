//! [`run_ext`](super::run_ext) resumable: the same integrator (the same knots, steps, rest skip,
//! switch location and delay records, in the same order), advanced to one time after another
//! over a pulse that grows at its end, with checkpoints to go back to. The stepping occupant of
//! `occufit serve` and of the occupant FMU runs on it: an advance integrates its own interval
//! only.
//!
//! Contract: the samples of the pulse up to the time reached are never changed; a later call may
//! append samples. A checkpoint restores the integrator exactly where it was taken.

use super::{locate, push_rec, step, step_bound, History, KnotStream, Rec, Rhs, Y};
use crate::control::muscles::Muscles;
use crate::model::body::{Body, Trig, TrigCache};
use crate::signal::Pulse;
use crate::sim::SimOptions;
use nalgebra::SVector;

/// Everything of the integration at one time but the delay records (which only grow).
#[derive(Clone)]
pub struct Checkpoint<const N: usize> {
    y: Y<N>,
    t: f64,
    modes: u64,
    at_rest: bool,
    rest_checked_until: f64,
    rest_until: f64,
    n_recs: usize,
    dyn_knots: Vec<f64>,
    trig: TrigCache<N>,
    trig_sensed: TrigCache<N>,
    cache_t: f64,
    cache_u: SVector<f64, N>,
    switches: u32,
}

/// A run of the extended model from rest at `t_start`, advanced in pieces.
pub struct ExtStepper<const N: usize> {
    t_start: f64,
    cp: Checkpoint<N>,
    recs: Vec<Rec<N>>,
    cursor: usize,
}

impl<const N: usize> ExtStepper<N> {
    /// At rest in the initial posture at the pulse's first sample (the lags holding the command
    /// for the body at rest), as `run_ext` starts.
    pub fn new(body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse) -> Self {
        let t_start = pulse.t_start();
        let phi0 = body.phi0;
        let trig0 = Trig::of(&phi0);
        let zero = SVector::<f64, N>::zeros();
        let u0 = if !ctl.active { zero } else { ctl.command(t_start, &trig0, &phi0, &zero, ctl.perceived(t_start, pulse.at(t_start), pulse)) };
        ExtStepper {
            t_start,
            cp: Checkpoint {
                y: Y { phi: phi0, w: zero, x1: u0, x2: u0 },
                t: t_start,
                modes: body.modes_of(t_start, &phi0, &zero),
                at_rest: true,
                rest_checked_until: f64::NAN,
                rest_until: t_start,
                n_recs: 0,
                dyn_knots: Vec::new(),
                trig: TrigCache::new(),
                trig_sensed: TrigCache::new(),
                cache_t: f64::NAN,
                cache_u: zero,
                switches: 0,
            },
            recs: Vec::new(),
            cursor: 0,
        }
    }

    /// Angles and rates at the time reached.
    pub fn state(&self) -> (SVector<f64, N>, SVector<f64, N>) {
        (self.cp.y.phi, self.cp.y.w)
    }

    /// The integrator where it is.
    pub fn checkpoint(&self) -> Checkpoint<N> {
        Checkpoint { n_recs: self.recs.len(), ..self.cp.clone() }
    }

    /// Back to a checkpoint of this run.
    pub fn restore(&mut self, cp: &Checkpoint<N>) {
        self.recs.truncate(cp.n_recs);
        self.cp = cp.clone();
        self.cursor = self.cursor.min(self.recs.len().saturating_sub(1));
    }

    /// Integrate to the sample time `t_end` of `pulse` with `ctl` (its `tp` may have become
    /// known since the last call, at or after the time reached), as `run_ext` does on the same
    /// pulse with `t_end` among its output times.
    pub fn advance(&mut self, body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse, t_end: f64, opts: &SimOptions) {
        let t_start = self.t_start;
        let d = ctl.delay_s;
        let h_max = step_bound(ctl, opts);
        let sch = &ctl.schedule;
        // The knot lists of `run_ext`, whole (the stream passes over what is behind).
        let mut extra = vec![sch.tp_s];
        if sch.feedforward == crate::modelfile::Feedforward::Delayed {
            extra.extend(pulse.time_s.iter().map(|t| t + sch.reaction_time_s).filter(|&t| t > sch.tp_s));
        }
        if let Some(b) = &body.belt {
            extra.extend(b.table.iter().map(|p| p[0]));
        }
        extra.sort_by(|a, b| a.total_cmp(b));
        let delayed_pts = [t_start, sch.tp_s];
        let none: &[f64] = &[];
        let mut knots = KnotStream {
            lists: [
                (if d > 0.0 { &pulse.time_s } else { none }, d),
                (if d > 0.0 { &delayed_pts } else { none }, d),
                (&pulse.time_s, 0.0),
                (&pulse.time_s, 0.0),
                (&extra, 0.0),
            ],
            idx: [0; 5],
        };
        // Start each list where `next_after` would have passed over to (the same positions).
        let t0 = self.cp.t;
        for (i, (l, sh)) in knots.lists.iter().enumerate() {
            knots.idx[i] = l.partition_point(|&x| x + sh <= t0 + 1e-12);
        }
        let phi0 = body.phi0;
        let trig0 = Trig::of(&phi0);
        let zero = SVector::<f64, N>::zeros();
        let mut inv_tau = [0.0; 2];
        for (inv, tau) in inv_tau.iter_mut().zip(&ctl.lags[..ctl.n_lags]) {
            *inv = 1.0 / tau;
        }
        let cp = &mut self.cp;
        let mut rhs = Rhs {
            body,
            ctl,
            pulse,
            hist: History { rest_until: cp.rest_until, phi0, recs: std::mem::take(&mut self.recs), cursor: self.cursor },
            trig0,
            trig: cp.trig,
            trig_sensed: cp.trig_sensed,
            inv_tau,
            cache_t: cp.cache_t,
            cache_u: cp.cache_u,
        };
        let n_el = body.elements();
        let (mut y, mut modes, mut at_rest, mut rest_checked_until, mut t) = (cp.y, cp.modes, cp.at_rest, cp.rest_checked_until, cp.t);
        let dyn_knots = &mut cp.dyn_knots;
        let ts = &pulse.time_s;
        let mut cursor = ts.partition_point(|&x| x <= t).saturating_sub(1);
        loop {
            let bs = knots.next_after(t);
            while dyn_knots.first().is_some_and(|&x| x <= t + 1e-12) {
                dyn_knots.remove(0);
            }
            let bd = dyn_knots.first().copied().unwrap_or(f64::INFINITY);
            let b = if bd < bs - 1e-12 { bd } else { bs };
            if b.partial_cmp(&t) != Some(std::cmp::Ordering::Greater) || t > t_end + 1e-12 {
                break;
            }
            if b > t_end + 1e-12 {
                break;
            }
            let b_is_switch = (b - sch.tp_s).abs() <= 1e-12;
            let (a0, slope) = pulse.segment_on(t, b, &mut cursor);
            let t_int = t;
            let ah = |x: f64| a0 + slope * (x - t_int);
            if at_rest {
                let z = |f: &Y<N>| f.phi.iter().chain(f.w.iter()).chain(f.x1.iter()).chain(f.x2.iter()).all(|&v| v == 0.0);
                let f0_zero = if rest_checked_until == t && (t - sch.tp_s).abs() > 1e-12 { true } else { z(&rhs.eval(t, ah(t), &y, modes)) };
                let bl = b.next_down();
                let f1 = rhs.eval(bl, ah(bl), &y, modes);
                let consistent = (0..n_el).all(|i| {
                    let on = modes & (1 << i) != 0;
                    [t, bl].iter().all(|&x| (body.switching(i, x, &trig0, &zero) > 0.0) == on)
                });
                if consistent && f0_zero && z(&f1) {
                    t = b;
                    rest_checked_until = b;
                    rhs.hist.rest_until = t;
                    continue;
                }
                at_rest = false;
            }
            'interval: loop {
                let dt = b - t;
                let n = (dt / h_max - 1e-9).ceil().max(1.0) as usize;
                let h = dt / n as f64;
                for s in 0..n {
                    let ta = t;
                    let last = s + 1 == n;
                    let hh = if last { b - ta } else { h };
                    let tb_eval = if last && b_is_switch {
                        b.next_down()
                    } else if last {
                        b
                    } else {
                        ta + hh
                    };
                    let (yn, k) = step(&mut rhs, &ah, &y, ta, hh, tb_eval, modes);
                    let mut first: Option<(f64, usize)> = None;
                    if n_el > 0 {
                        let trn = rhs.trig.get(&yn.phi);
                        for i in 0..n_el {
                            let on = modes & (1 << i) != 0;
                            if (body.switching(i, ta + hh, &trn, &yn.w) > 0.0) != on {
                                let th = locate(body, i, on, ta, hh, &y, &k);
                                if first.is_none_or(|(f, _)| th < f) {
                                    first = Some((th, i));
                                }
                            }
                        }
                    }
                    if let Some((th, i)) = first {
                        let hs = th * hh;
                        let te = ta + hs;
                        let (ys, ks) = step(&mut rhs, &ah, &y, ta, hs, te, modes);
                        if d > 0.0 {
                            push_rec(&mut rhs.hist, ta, hs, &y, &ks);
                            let tk = te + d;
                            let pos = dyn_knots.partition_point(|&x| x < tk);
                            dyn_knots.insert(pos, tk);
                        }
                        y = ys;
                        t = te;
                        modes ^= 1 << i;
                        // As `run_ext`: beyond `max_switches` switches the run gives up (NaN).
                        cp.switches += 1;
                        if opts.max_switches.is_some_and(|m| cp.switches > m) {
                            y.phi = SVector::repeat(f64::NAN);
                            break 'interval;
                        }
                        continue 'interval;
                    }
                    if d > 0.0 {
                        push_rec(&mut rhs.hist, ta, hh, &y, &k);
                    }
                    y = yn;
                    t = if last { b } else { ta + hh };
                }
                break;
            }
        }
        cp.y = y;
        cp.t = t;
        cp.modes = modes;
        cp.at_rest = at_rest;
        cp.rest_checked_until = rest_checked_until;
        cp.rest_until = rhs.hist.rest_until;
        cp.trig = rhs.trig;
        cp.trig_sensed = rhs.trig_sensed;
        cp.cache_t = rhs.cache_t;
        cp.cache_u = rhs.cache_u;
        self.cursor = rhs.hist.cursor;
        self.recs = rhs.hist.recs;
    }
}

//! Integration of a model with extension blocks (`../shared/spec/extensions.md`): the plant
//! ([`Body`]: chain, passive joints, contacts, belt) and the controller ([`Muscles`]: computed
//! torque with reference weights, neural delay, activation lags) meet here.
//!
//! The scheme (classical RK4 on the state `(phi, phi', lag states)`):
//! - *Knots*: every step ends exactly on each time where the right-hand side is not smooth: the
//!   pulse's sample times, the output times, `tp`, the kinks of a `delayed` feedforward, the
//!   retraction table's times and, with a neural delay `d`, `t_start + d`, `tp + d`, the pulse's
//!   sample times `+ d` and every located contact/belt switch `+ d` (where the sensed state has a
//!   kink). Between knots, equal steps of at most `h = min(max_step_s, d, tau_min)`
//!   (`tau_min` the shortest activation time constant: at least one step per time constant;
//!   two time constants a step left a 5 ms lag 2e-3 deg off on a 100 Hz pulse, docs/blocks.md).
//! - *Switches*: each contact and the belt keep a fixed mode (on/off) over a step, so the
//!   right-hand side is smooth within it. After each step the switching functions
//!   `min(delta, k delta + c delta')` (belt: `min(eps, k eps + c L')`) are checked; where one
//!   changed sign, its root is located on the step's continuous extension (Illinois method, to
//!   [`LOCATE_TOL_S`] = 1e-10 s), the step is redone up to the root, the element's mode flips, and integration
//!   goes on from there. A damped contact's force jump at its onset is thus taken exactly.
//! - *Delay*: every accepted step is stored with its stages; the sensed state `phi(t - d)`,
//!   `phi'(t - d)` is the step's third-order continuous extension (exact at the step ends).
//!   Steps never exceed `d`, so a stage never needs the step being taken. Before `t_start` the
//!   sensed state is the rest posture.
//! - *Rest*: while the state is still exactly the initial rest state and the right-hand side is
//!   exactly zero at both ends of a knot interval (it is affine in the inputs, which are linear
//!   there), the interval is skipped: the exact solution is constant.

use crate::control::muscles::Muscles;
use crate::model::body::{Body, Trig, TrigCache};
use crate::signal::Pulse;
use crate::sim::rk4::{self, Rec, Y};
use crate::sim::SimOptions;
use nalgebra::SVector;

pub mod stepping;

/// The stored past of the integration, for the delayed sensed state.
struct History<const N: usize> {
    /// Up to this time the body was exactly at rest.
    rest_until: f64,
    phi0: SVector<f64, N>,
    recs: Vec<Rec<N>>,
    cursor: usize,
}

impl<const N: usize> History<N> {
    /// `(phi, phi', at_rest)` at time `ts`.
    #[inline]
    fn at(&mut self, ts: f64) -> (SVector<f64, N>, SVector<f64, N>, bool) {
        if ts <= self.rest_until || self.recs.is_empty() {
            return (self.phi0, SVector::zeros(), true);
        }
        let r = &self.recs;
        let mut c = self.cursor.min(r.len() - 1);
        while c > 0 && r[c].t > ts {
            c -= 1;
        }
        while c + 1 < r.len() && r[c + 1].t <= ts {
            c += 1;
        }
        self.cursor = c;
        let rec = &r[c];
        let th = ((ts - rec.t) / rec.h).clamp(0.0, 1.0);
        let (p, w) = rec.at(th);
        (p, w, false)
    }
}

/// The knots of a run, produced in ascending order from several ascending lists (each with an
/// optional constant shift) without building their union: the next knot is the smallest head;
/// heads within 1e-12 s of it are consumed with it, and of those the one from the list with
/// the highest priority (the last list: exact breakpoints such as `tp`) is the knot.
struct KnotStream<'a> {
    lists: [(&'a [f64], f64); 5],
    idx: [usize; 5],
}

impl KnotStream<'_> {
    /// The next knot after `t` (`INFINITY` when none is left); it is passed over by the next call
    /// with a later `t`.
    #[inline]
    fn next_after(&mut self, t: f64) -> f64 {
        let mut b = f64::INFINITY;
        for (i, (l, sh)) in self.lists.iter().enumerate() {
            while self.idx[i] < l.len() && l[self.idx[i]] + sh <= t + 1e-12 {
                self.idx[i] += 1;
            }
            if let Some(&x) = l.get(self.idx[i]) {
                b = b.min(x + sh);
            }
        }
        let mut best = b;
        for (i, (l, sh)) in self.lists.iter().enumerate() {
            if let Some(&x) = l.get(self.idx[i]) {
                if x + sh <= b + 1e-12 {
                    best = x + sh;
                }
            }
        }
        best
    }
}

/// What the integrator writes at each output time.
pub struct ExtOut<'a, const N: usize> {
    /// Absolute angles, rad.
    pub phi: &'a mut [SVector<f64, N>],
    /// Belt tension, N (spec formula, clipped at 0), when asked.
    pub tension_n: Option<&'a mut [f64]>,
    /// Absolute rates, rad/s, when asked.
    pub rates: Option<&'a mut [SVector<f64, N>]>,
}

/// The largest step of a model: `min(max_step_s, d, tau_min)`.
pub fn step_bound<const N: usize>(ctl: &Muscles<N>, opts: &SimOptions) -> f64 {
    step_bound_of(opts.max_step_s, ctl.delay_s, &ctl.lags[..ctl.n_lags])
}

/// `min(max_step_s, d, tau_min)` of a delay `d` (none when 0) and lag time constants `lags`
/// (the 2.5D integrator's bound too).
pub(super) fn step_bound_of(max_step_s: f64, delay_s: f64, lags: &[f64]) -> f64 {
    let mut h = max_step_s;
    if delay_s > 0.0 {
        h = h.min(delay_s);
    }
    for &tau in lags {
        h = h.min(LAG_STEP_FACTOR * tau);
    }
    h
}

pub use super::rk4::LOCATE_TOL_S;

/// Steps are at most this many times the shortest activation time constant (RK4 on a lag at
/// `h = tau` damps its transient by 0.375 per step against the exact 0.368; at `2 tau`, 0.33
/// against 0.14).
pub const LAG_STEP_FACTOR: f64 = 1.0;

struct Rhs<'a, const N: usize> {
    body: &'a Body<N>,
    ctl: &'a Muscles<N>,
    pulse: &'a Pulse,
    hist: History<N>,
    trig0: Trig<N>,
    /// Sines and cosines of the integrated and of the sensed angles.
    trig: TrigCache<N>,
    trig_sensed: TrigCache<N>,
    inv_tau: [f64; 2],
    /// Cache of the last delayed command (it depends on time only).
    cache_t: f64,
    cache_u: SVector<f64, N>,
}

impl<'a, const N: usize> Rhs<'a, N> {
    /// At the start of a run (no cached command), with the records `recs` (empty: a capacity).
    fn new(body: &'a Body<N>, ctl: &'a Muscles<N>, pulse: &'a Pulse, recs: Vec<Rec<N>>) -> Self {
        let mut inv_tau = [0.0; 2];
        for (inv, tau) in inv_tau.iter_mut().zip(&ctl.lags[..ctl.n_lags]) {
            *inv = 1.0 / tau;
        }
        Rhs {
            body,
            ctl,
            pulse,
            hist: History { rest_until: pulse.t_start(), phi0: body.phi0, recs, cursor: 0 },
            trig0: Trig::of(&body.phi0),
            trig: TrigCache::new(),
            trig_sensed: TrigCache::new(),
            inv_tau,
            cache_t: f64::NAN,
            cache_u: SVector::zeros(),
        }
    }

    #[inline]
    fn command_at(&mut self, t: f64, a_h: f64, tr: &Trig<N>, y: &Y<N>) -> SVector<f64, N> {
        if !self.ctl.active {
            return SVector::zeros();
        }
        let a_hat = self.ctl.perceived(t, a_h, self.pulse);
        if self.ctl.delay_s > 0.0 {
            if t == self.cache_t {
                return self.cache_u;
            }
            let (p, w, rest) = self.hist.at(t - self.ctl.delay_s);
            let trs = if rest { self.trig0 } else { self.trig_sensed.get(&p) };
            let u = self.ctl.command(t, &trs, &p, &w, a_hat);
            self.cache_t = t;
            self.cache_u = u;
            u
        } else {
            self.ctl.command(t, tr, &y.q, &y.w, a_hat)
        }
    }

    #[inline]
    fn eval(&mut self, t: f64, a_h: f64, y: &Y<N>, modes: u64) -> Y<N> {
        let tr = self.trig.get(&y.q);
        let u = self.command_at(t, a_h, &tr, y);
        let (e, dx1, dx2) = match self.ctl.n_lags {
            0 => (u, SVector::zeros(), SVector::zeros()),
            1 => (y.x1, (u - y.x1) * self.inv_tau[0], SVector::zeros()),
            _ => (y.x2, (u - y.x1) * self.inv_tau[0], (y.x1 - y.x2) * self.inv_tau[1]),
        };
        let acc = self.body.acceleration(t, &tr, &y.q, &y.w, a_h, &e, modes);
        Y { q: y.w, w: acc, x1: dx1, x2: dx2 }
    }
}

/// The static knots of a run besides the pulse's and the output times (ascending): `tp`, the
/// kinks of a `delayed` feedforward after it (those after `lo` only: a stepper's advance looks
/// ahead of the time reached, and its pulse can be long), the retraction table's times.
fn static_knots<const N: usize>(body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse, lo: f64) -> Vec<f64> {
    let sch = &ctl.schedule;
    let mut extra = vec![sch.tp_s];
    if sch.feedforward == crate::modelfile::Feedforward::Delayed {
        let tr = sch.reaction_time_s;
        let from = pulse.time_s.partition_point(|&t| t + tr <= lo);
        extra.extend(pulse.time_s[from..].iter().map(|t| t + tr).filter(|&t| t > sch.tp_s));
    }
    if let Some(b) = &body.belt {
        extra.extend(b.table.iter().map(|p| p[0]));
    }
    extra.sort_by(|a, b| a.total_cmp(b));
    extra
}

impl<'a> KnotStream<'a> {
    /// The knots of a run with neural delay `d`: the pulse's sample times (and, with a delay,
    /// those `+ d` and `delayed_pts + d`), the `outputs` and the `extra` breakpoints.
    fn new(pulse: &'a Pulse, d: f64, delayed_pts: &'a [f64; 2], outputs: &'a [f64], extra: &'a [f64]) -> Self {
        let none: &[f64] = &[];
        KnotStream {
            lists: [
                (if d > 0.0 { &pulse.time_s } else { none }, d),
                (if d > 0.0 { delayed_pts } else { none }, d),
                (&pulse.time_s, 0.0),
                (outputs, 0.0),
                (extra, 0.0),
            ],
            idx: [0; 5],
        }
    }
}

/// Where a run is: the state `y` at a knot and what the next interval needs to go on exactly as
/// an uninterrupted run would (the right-hand side's caches and records are in [`Rhs`]); the
/// 2.5D integrator's walk too, with its own state.
#[derive(Debug, Clone)]
pub(super) struct Walk<S> {
    pub(super) y: S,
    pub(super) t: f64,
    /// Contact/belt modes (bit `i`: element `i` on).
    pub(super) modes: u64,
    /// Still exactly in the initial rest state.
    pub(super) at_rest: bool,
    /// The right-hand side was found exactly zero at rest up to this time.
    pub(super) rest_checked_until: f64,
    /// Located switches `+ d`, ascending, not yet passed.
    pub(super) dyn_knots: Vec<f64>,
    pub(super) switches: u32,
}

impl<S> Walk<S> {
    /// At rest in `y` at the first sample `t_start`, with the elements' `modes` there.
    pub(super) fn resting(y: S, t_start: f64, modes: u64) -> Self {
        Walk { y, t: t_start, modes, at_rest: true, rest_checked_until: f64::NAN, dyn_knots: Vec::new(), switches: 0 }
    }
}

impl<const N: usize> Walk<Y<N>> {
    /// At rest in the initial posture at the pulse's first sample, the lags holding the command
    /// for the body at rest.
    fn at_start(body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse) -> Self {
        let t_start = pulse.t_start();
        let phi0 = body.phi0;
        let zero = SVector::<f64, N>::zeros();
        let u0 = if !ctl.active { zero } else { ctl.command(t_start, &Trig::of(&phi0), &phi0, &zero, ctl.perceived(t_start, pulse.at(t_start), pulse)) };
        Walk::resting(Y { q: phi0, w: zero, x1: u0, x2: u0 }, t_start, body.modes_of(t_start, &phi0, &zero))
    }
}

/// How [`walk`] (and the 2.5D integrator's walk) ends at `t_end`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum End {
    /// Exactly at `t_end` (a run's last output time), even where a knot within 1e-12 s of it
    /// was taken instead of it.
    OnTime,
    /// At the last knot within 1e-12 s of `t_end`, as an uninterrupted run passes there.
    OnKnot,
}

/// Integrate `w` from its time over `knots` to `t_end` (as `end` says), calling
/// `reached(b, &y)` at every knot `b` reached (those skipped at rest included). Returns `false`
/// when the run gives up after more than `opts.max_switches` switches (the angles are then NaN).
fn walk<const N: usize>(
    rhs: &mut Rhs<'_, N>,
    knots: &mut KnotStream<'_>,
    w: &mut Walk<Y<N>>,
    t_end: f64,
    end: End,
    opts: &SimOptions,
    mut reached: impl FnMut(f64, &Y<N>),
) -> bool {
    if opts.max_switches.is_some_and(|m| w.switches > m) {
        return false;
    }
    let (body, ctl, pulse) = (rhs.body, rhs.ctl, rhs.pulse);
    let d = ctl.delay_s;
    let h_max = step_bound(ctl, opts);
    let tp = ctl.schedule.tp_s;
    let trig0 = rhs.trig0;
    let zero = SVector::<f64, N>::zeros();
    let n_el = body.elements();
    let (mut y, mut modes, mut at_rest, mut rest_checked_until, mut t) = (w.y, w.modes, w.at_rest, w.rest_checked_until, w.t);
    let mut cursor = pulse.time_s.partition_point(|&x| x <= t).saturating_sub(1);
    let finished = 'run: loop {
        // Next knot: the earlier of the static and the dynamic lists.
        let bs = knots.next_after(t);
        while w.dyn_knots.first().is_some_and(|&x| x <= t + 1e-12) {
            w.dyn_knots.remove(0);
        }
        let bd = w.dyn_knots.first().copied().unwrap_or(f64::INFINITY);
        let b = match end {
            _ if bd < bs - 1e-12 => bd,
            End::OnTime => bs.min(t_end),
            End::OnKnot => bs,
        };
        let past_end = match end {
            End::OnTime => t >= t_end,
            End::OnKnot => t > t_end + 1e-12 || b > t_end + 1e-12,
        };
        if b.partial_cmp(&t) != Some(std::cmp::Ordering::Greater) || past_end {
            break 'run true;
        }
        let b_is_switch = (b - tp).abs() <= 1e-12;
        // Input linear on [t, b].
        let (a0, slope) = pulse.segment_on(t, b, &mut cursor);
        let t_int = t;
        let ah = |x: f64| a0 + slope * (x - t_int);

        if at_rest {
            // f(t) equals the previous interval's f(b-) (the inputs are continuous) unless the
            // perceived disturbance jumps at t (t = tp).
            let f0_zero = if rest_checked_until == t && (t - tp).abs() > 1e-12 { true } else { rhs.eval(t, ah(t), &y, modes).is_zero() };
            let bl = b.next_down();
            let f1 = rhs.eval(bl, ah(bl), &y, modes);
            let consistent = (0..n_el).all(|i| {
                let on = modes & (1 << i) != 0;
                [t, bl].iter().all(|&x| (body.switching(i, x, &trig0, &zero) > 0.0) == on)
            });
            if consistent && f0_zero && f1.is_zero() {
                t = b;
                rest_checked_until = b;
                rhs.hist.rest_until = t;
                reached(b, &y);
                continue;
            }
            at_rest = false;
        }

        // Equal steps from t to b; restarted after a located switch.
        'interval: loop {
            let dt = b - t;
            let n = (dt / h_max - 1e-9).ceil().max(1.0) as usize;
            let h = dt / n as f64;
            for s in 0..n {
                let ta = t;
                let last = s + 1 == n;
                let hh = if last { b - ta } else { h };
                // The law switches at tp: a step ending there sees it from the left. Elsewhere the
                // right-hand side is continuous at the knot, and the delayed command of the last
                // stage is the next step's first.
                let tb_eval = if last && b_is_switch {
                    b.next_down()
                } else if last {
                    b
                } else {
                    ta + hh
                };
                let (yn, k) = step(rhs, &ah, &y, ta, hh, tb_eval, modes);
                // Switches inside the step?
                let mut first: Option<(f64, usize)> = None;
                if n_el > 0 {
                    let trn = rhs.trig.get(&yn.q);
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
                    w.switches += 1;
                    if opts.max_switches.is_some_and(|m| w.switches > m) {
                        y.q = SVector::repeat(f64::NAN);
                        break 'run false;
                    }
                    let hs = th * hh;
                    let te = ta + hs;
                    let (ys, ks) = step(rhs, &ah, &y, ta, hs, te, modes);
                    if d > 0.0 {
                        push_rec(&mut rhs.hist, ta, hs, &y, &ks);
                        let tk = te + d;
                        let pos = w.dyn_knots.partition_point(|&x| x < tk);
                        w.dyn_knots.insert(pos, tk);
                    }
                    y = ys;
                    t = te;
                    modes ^= 1 << i;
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
        reached(b, &y);
    };
    (w.y, w.modes, w.at_rest, w.rest_checked_until, w.t) = (y, modes, at_rest, rest_checked_until, t);
    finished
}

/// Run the extended model from rest at the pulse's first sample; writes the absolute angles
/// (and the belt tension) at `out_times` (ascending).
pub fn run_ext<const N: usize>(body: &Body<N>, ctl: &Muscles<N>, pulse: &Pulse, out_times: &[f64], opts: &SimOptions, out: ExtOut<'_, N>) {
    let ExtOut { phi: out_phi, tension_n: mut out_t, rates: mut out_w } = out;
    let t_start = pulse.t_start();
    let t_end = out_times.last().copied().unwrap_or(t_start).max(t_start);
    let d = ctl.delay_s;
    let extra = static_knots(body, ctl, pulse, f64::NEG_INFINITY);
    let delayed_pts = [t_start, ctl.schedule.tp_s];
    let mut knots = KnotStream::new(pulse, d, &delayed_pts, out_times, &extra);
    let cap = if d > 0.0 { ((t_end - t_start) / step_bound(ctl, opts)) as usize + 3 * pulse.time_s.len() + 16 } else { 0 };
    let mut rhs = Rhs::new(body, ctl, pulse, Vec::with_capacity(cap));
    let mut w = Walk::at_start(body, ctl, pulse);
    let mut oi = 0;
    let mut record = |b: f64, y: &Y<N>| {
        while oi < out_times.len() && out_times[oi] <= b + 1e-12 {
            out_phi[oi] = y.q;
            if let Some(r) = out_w.as_deref_mut() {
                r[oi] = y.w;
            }
            if let Some(tt) = out_t.as_deref_mut() {
                tt[oi] = body.belt_tension(out_times[oi].max(t_start), &y.q, &y.w);
            }
            oi += 1;
        }
    };
    record(t_start, &w.y);
    let finished = walk(&mut rhs, &mut knots, &mut w, t_end, End::OnTime, opts, &mut record);
    // Output times beyond the last knot (none in practice) keep the last state; after giving
    // up, NaN.
    while oi < out_times.len() {
        out_phi[oi] = if finished { w.y.q } else { SVector::repeat(f64::NAN) };
        if finished {
            if let Some(r) = out_w.as_deref_mut() {
                r[oi] = w.y.w;
            }
            if let Some(tt) = out_t.as_deref_mut() {
                tt[oi] = body.belt_tension(w.t, &w.y.q, &w.y.w);
            }
        }
        oi += 1;
    }
}

#[inline]
fn push_rec<const N: usize>(h: &mut History<N>, t: f64, hh: f64, y: &Y<N>, k: &[Y<N>; 4]) {
    h.recs.push(Rec::of(t, hh, y, k));
}

/// One RK4 step of length `hh` from `ta`; the last stage is evaluated at `tb_eval`.
#[inline]
fn step<const N: usize>(rhs: &mut Rhs<'_, N>, ah: &impl Fn(f64) -> f64, y: &Y<N>, ta: f64, hh: f64, tb_eval: f64, modes: u64) -> (Y<N>, [Y<N>; 4]) {
    rk4::step(|t, y| rhs.eval(t, ah(t), y, modes), y, ta, hh, tb_eval)
}

/// The fraction of the step at which element `i`'s switching function leaves its mode's side
/// (`on`: positive), on the step's continuous extension; returned on the new side.
fn locate<const N: usize>(body: &Body<N>, i: usize, on: bool, ta: f64, hh: f64, y: &Y<N>, k: &[Y<N>; 4]) -> f64 {
    let mut cache = TrigCache::<N>::new();
    rk4::locate(on, ta, hh, y, k, |t, p, w| body.switching(i, t, &cache.get(p), w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{ComputedTorque, Controller, Schedule};
    use crate::model::Plant;
    use crate::modelfile::ModelFile;
    use crate::signal::Plane;

    #[test]
    fn plant_and_controller_equal_the_base_model_without_blocks() {
        let m = ModelFile::default_for(Plane::Sagittal);
        let body = Body::<2>::new(&m);
        let c = &m.controller;
        let sch = Schedule::<2>::new(&c.gains, 0.0, c.reaction_time_s, c.feedforward);
        let internal = crate::model::Chain::<2>::from_internal(&m.internal(), m.gravity_mps2);
        let mus = Muscles::new(&m, internal, sch);
        let ct = ComputedTorque { internal, schedule: sch, phi_d: body.phi0 };
        let pulse = Pulse::new(vec![0.0, 1.0], vec![-3.0, -3.0]).unwrap();
        let phi = SVector::<f64, 2>::new(0.3, -0.5);
        let w = SVector::<f64, 2>::new(1.5, -2.5);
        for t in [0.05, 0.5] {
            let tr = Trig::of(&phi);
            let e1 = mus.command(t, &tr, &phi, &w, mus.perceived(t, -3.0, &pulse));
            let e0 = ct.torque(t, &phi, &w, &pulse);
            assert!((e1 - e0).norm() < 1e-9, "{:?} vs {:?}", e1, e0);
            let a1 = body.acceleration(t, &tr, &phi, &w, -3.0, &e1, 0);
            let a0 = body.chain.acceleration(&phi, &w, -3.0, &e0);
            assert!((a1 - a0).norm() < 1e-9, "{:?} vs {:?}", a1, a0);
        }
    }
}

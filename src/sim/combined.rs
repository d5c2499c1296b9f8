//! Integration of the 2.5D occupant (`../shared/spec/combined.md`): the plant
//! ([`Body25`]) and the controller ([`Controller25`]) meet here, as in the planar extension
//! integrator (`sim::ext`), whose scheme this follows:
//! - classical RK4 on `(q, q', lag states)` with steps that end exactly on every knot where the
//!   right-hand side is not smooth: the pulse's sample times, the output times, both perception
//!   times, the kinks of a `delayed` feedforward, the retraction table's times and, with a neural
//!   delay `d`, the pulse's sample times, `t_start`, both `tp` and every located switch `+ d`;
//!   between knots equal steps of at most `min(max_step_s, d, tau_min)`;
//! - contacts and the belt keep a fixed mode over a step; a sign change of a switching function
//!   is located on the step's continuous extension (Illinois, to [`rk4::LOCATE_TOL_S`]), the step is
//!   redone up to it and the mode flips;
//! - the delayed sensed state is the third-order continuous extension of the stored steps;
//! - the switch check at a step's end computes the posture and the elements' geometry there, and
//!   the next step's first evaluation (at that state) takes them;
//! - the fast path ([`CombinedPrepared::closed_form`]): with the `coupled` internal model equal
//!   to the plant, `perceived` feedforward and no block, the closed loop after the later `tp` is
//!   `q'' = v_high`, decoupled, and is evaluated in closed form at the output times;
//! - two builds of the batch run's call tree (`integrate`): portable, and AVX2 where the CPU has
//!   it ([`crate::sim::dispatch`]; about 1.25x faster with every block). The hot functions are
//!   `#[inline(always)]` so that they are compiled into each; the builds give the same numbers
//!   bit for bit (`tests/combined.rs`; `SimOptions::portable_code` forces the portable one).

use crate::control::combined::{Controller25, Schedule25};
use crate::error::{Error, Result};
use crate::model::body::TrigCache;
use crate::model::combined::{all_axes, projected, Body25, ElementGeo, Posture, Trig25};
use crate::modelfile::combined::CombinedFile;
use crate::modelfile::Gains;
use crate::signal::Loads;
use crate::sim::ext::{step_bound_of, End, Walk};
use crate::sim::rk4::{self, Rec, Y};
use crate::sim::{no_finite_motion, SimOptions, Trace};
use nalgebra::SVector;

pub mod stepping;

struct Rhs<'a, const Q: usize> {
    body: &'a Body25<Q>,
    ctl: &'a Controller25<Q>,
    loads: &'a Loads,
    q0: SVector<f64, Q>,
    recs: Vec<Rec<Q>>,
    /// Records were dropped from the front of `recs` (a long stepped run): the first one held
    /// is not where the body left rest.
    forgot: bool,
    cursor: usize,
    inv_tau: [f64; 2],
    cache_t: f64,
    cache_u: SVector<f64, Q>,
    /// Sines and cosines of the integrated and of the sensed coordinates (most evaluations
    /// need no libm call: `TrigCache`'s angle-addition series).
    trig: TrigCache<Q>,
    trig_sensed: TrigCache<Q>,
    /// The posture and the switching elements' geometry at `at_q`, from a step's switch check:
    /// the next step's first evaluation, at that state, takes them rather than compute them
    /// again (they are functions of `q` alone).
    at_q: SVector<f64, Q>,
    at_pos: Option<Posture<Q>>,
    at_geo: Vec<ElementGeo<Q>>,
    /// The `coupled` internal model equals the plant and no block, delay or lag acts: the
    /// closed loop is `q'' = v + M^-1 Q_a(a - a^)` (the bias and the gravity cancel), so one
    /// mass matrix and no bias per evaluation.
    perfect: bool,
}

#[inline]
fn trig_of<const Q: usize>(cache: &mut TrigCache<Q>, q: &SVector<f64, Q>) -> Trig25<Q> {
    let t = cache.get(q);
    Trig25 { s: t.s, c: t.c }
}

impl<const Q: usize> Rhs<'_, Q> {
    /// The sensed state at `ts` (the rest posture before the first step).
    #[inline(always)]
    fn sensed(&mut self, ts: f64) -> (SVector<f64, Q>, SVector<f64, Q>) {
        if self.recs.is_empty() || (ts <= self.recs[0].t && !self.forgot) {
            return (self.q0, SVector::zeros());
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
        let th = ((ts - r[c].t) / r[c].h).clamp(0.0, 1.0);
        r[c].at(th)
    }

    #[inline(always)]
    fn command_at(&mut self, t: f64, a: [f64; 2], tr: &Trig25<Q>, y: &Y<Q>) -> SVector<f64, Q> {
        let a_hat = self.ctl.perceived(t, a, self.loads);
        if self.ctl.delay_s > 0.0 {
            if t == self.cache_t {
                return self.cache_u;
            }
            let (p, w) = self.sensed(t - self.ctl.delay_s);
            let trs = trig_of(&mut self.trig_sensed, &p);
            let u = self.ctl.command(t, &trs, &p, &w, a_hat);
            self.cache_t = t;
            self.cache_u = u;
            u
        } else {
            self.ctl.command(t, tr, &y.q, &y.w, a_hat)
        }
    }

    #[inline(always)]
    fn eval(&mut self, t: f64, a: [f64; 2], y: &Y<Q>, modes: u64) -> Y<Q> {
        if y.q == self.at_q {
            if let Some(pos) = self.at_pos {
                return self.eval_at(t, a, y, modes, &pos, true);
            }
        }
        let tr = trig_of(&mut self.trig, &y.q);
        if self.perfect {
            let a_hat = self.ctl.perceived(t, a, self.loads);
            let mut acc = self.ctl.demand(t, &y.q, &y.w);
            let (dx, dy) = (a[0] - a_hat[0], a[1] - a_hat[1]);
            if dx != 0.0 || dy != 0.0 {
                acc += self.body.load_response(&tr, dx, dy);
            }
            return Y { q: y.w, w: acc, x1: SVector::zeros(), x2: SVector::zeros() };
        }
        let pos = Posture { tr, ax: all_axes(&tr, Q / 2) };
        self.eval_at(t, a, y, modes, &pos, false)
    }

    /// The general path's evaluation at a posture at hand, with the elements' geometry from
    /// the switch check where `held`.
    #[inline(always)]
    fn eval_at(&mut self, t: f64, a: [f64; 2], y: &Y<Q>, modes: u64, pos: &Posture<Q>, held: bool) -> Y<Q> {
        let u = self.command_at(t, a, &pos.tr, y);
        let (e, dx1, dx2) = match self.ctl.n_lags {
            0 => (u, SVector::zeros(), SVector::zeros()),
            1 => (y.x1, (u - y.x1) * self.inv_tau[0], SVector::zeros()),
            _ => (y.x2, (u - y.x1) * self.inv_tau[0], (y.x1 - y.x2) * self.inv_tau[1]),
        };
        let geo = if held { Some(&self.at_geo[..]) } else { None };
        let acc = self.body.acceleration_at(t, pos, geo, &y.q, &y.w, a[0], a[1], &e, modes);
        Y { q: y.w, w: acc, x1: dx1, x2: dx2 }
    }
}

/// The largest step: `min(max_step_s, d, tau_min)`.
fn step_bound<const Q: usize>(ctl: &Controller25<Q>, opts: &SimOptions) -> f64 {
    step_bound_of(opts.max_step_s, ctl.delay_s, &ctl.lags[..ctl.n_lags])
}

/// Every static knot of a run started at `t0` in `(lo, hi]` (to 1e-12 s), ascending, merged within 1e-12 s: the
/// pulse's sample times, the output times, both `tp`, the delayed feedforward's kinks, the
/// retraction table's times and, with a delay `d`, the sample times, `t_start` and both `tp`
/// `+ d`. A batch run takes `(t_start, t_end]`; the stepper the window of one advance.
fn knots<'r, const Q: usize>(body: &Body25<Q>, ctl: &Controller25<Q>, loads: &'r Loads, t0: f64, out_times: &'r [f64], lo: f64, hi: f64) -> Vec<f64> {
    let s = &ctl.schedule;
    let top = hi + 1e-12;
    let ts = &loads.x.time_s;
    let after = lo.max(t0);
    let d = ctl.delay_s;
    let mut few: Vec<f64> = s.tp_s.to_vec();
    if let Some(b) = &body.belt {
        few.extend(b.table.iter().map(|p| p[0]));
    }
    if d > 0.0 {
        few.extend([t0].iter().chain(&s.tp_s).map(|t| t + d));
    }
    few.retain(|&t| t > after && t <= top);
    few.sort_by(|a, b| a.total_cmp(b));
    // The ascending runs, each the range of an ascending list shifted by a constant that lies in
    // `(after, top]` (an index range: `x + sh` is monotone in `x`), and the few single knots,
    // merged (building their union and sorting it was a twentieth of a run with every block).
    let part = |v: &'r [f64], sh: f64, after: f64| {
        let b = v.partition_point(|&t| t + sh <= top);
        (&v[v.partition_point(|&t| t + sh <= after).min(b)..b], sh)
    };
    let mut runs: Vec<(&[f64], f64)> = Vec::with_capacity(6);
    runs.push(part(ts, 0.0, after));
    if out_times != ts.as_slice() {
        runs.push(part(out_times, 0.0, after));
    }
    if s.feedforward == crate::modelfile::Feedforward::Delayed {
        for p in 0..2 {
            runs.push(part(ts, s.reaction_time_s[p], after.max(s.tp_s[p])));
        }
    }
    if d > 0.0 {
        runs.push(part(ts, d, after));
    }
    runs.push((&few, 0.0));
    // Merged two at a time (a tight loop each), then the knots within 1e-12 s of the last one
    // kept are dropped.
    let total = runs.iter().map(|r| r.0.len()).sum();
    let (mut acc, mut tmp) = (Vec::<f64>::with_capacity(total), Vec::<f64>::with_capacity(total));
    for (v, sh) in runs {
        tmp.clear();
        let mut i = 0;
        for (j, &x) in v.iter().enumerate() {
            let b = x + sh;
            if i == acc.len() {
                tmp.extend(v[j..].iter().map(|x| x + sh));
                break;
            }
            while i < acc.len() && acc[i].total_cmp(&b).is_le() {
                tmp.push(acc[i]);
                i += 1;
            }
            tmp.push(b);
        }
        tmp.extend_from_slice(&acc[i..]);
        std::mem::swap(&mut acc, &mut tmp);
    }
    let mut out: Vec<f64> = Vec::with_capacity(acc.len());
    for t in acc {
        match out.last() {
            Some(&l) if t - l <= 1e-12 => {
                // Keep the exact switching times (tp) where two knots merge.
                if s.tp_s.contains(&t) {
                    *out.last_mut().expect("non-empty") = t;
                }
            }
            _ => out.push(t),
        }
    }
    out
}

/// What a run writes at each output time.
pub struct Out25<'a, const Q: usize> {
    /// Coordinates `q`, rad.
    pub q: &'a mut [SVector<f64, Q>],
    /// Rates, rad/s, when asked.
    pub w: Option<&'a mut [SVector<f64, Q>]>,
    /// Belt tension, N, when asked.
    pub tension_n: Option<&'a mut [f64]>,
}

/// At rest in the initial posture at the first sample, the lags holding the command for the body
/// at rest.
fn walk_at_start<const Q: usize>(body: &Body25<Q>, ctl: &Controller25<Q>, loads: &Loads) -> Walk<Y<Q>> {
    let t_start = loads.t_start();
    let zero = SVector::<f64, Q>::zeros();
    let a0 = [loads.x.at(t_start), loads.y.at(t_start)];
    let u0 = ctl.command(t_start, &Trig25::of(&body.q0), &body.q0, &zero, ctl.perceived(t_start, a0, loads));
    Walk::resting(Y { q: body.q0, w: zero, x1: u0, x2: u0 }, t_start, body.modes_of(t_start, &body.q0, &zero))
}

impl<'a, const Q: usize> Rhs<'a, Q> {
    /// At the start of a run (no cached command, no records).
    fn new(body: &'a Body25<Q>, ctl: &'a Controller25<Q>, loads: &'a Loads, perfect: bool) -> Self {
        let mut inv_tau = [0.0; 2];
        for (inv, tau) in inv_tau.iter_mut().zip(&ctl.lags[..ctl.n_lags]) {
            *inv = 1.0 / tau;
        }
        Rhs {
            body,
            ctl,
            loads,
            q0: body.q0,
            recs: Vec::new(),
            forgot: false,
            cursor: 0,
            inv_tau,
            cache_t: f64::NAN,
            cache_u: SVector::zeros(),
            trig: TrigCache::new(),
            trig_sensed: TrigCache::new(),
            at_q: SVector::repeat(f64::NAN),
            at_pos: None,
            at_geo: Vec::with_capacity(body.elements()),
            perfect,
        }
    }
}

/// Integrate `w` from its time over the static `stat` knots (ascending) to `t_end` (as `end`
/// says), calling `reached(b, &y)` at every knot `b` reached (those skipped at rest included).
/// Returns `false` when the run gave up (more than `opts.max_switches` switches: `q` is NaN) or
/// diverged. The one stepping loop of both the batch run and the stepper.
#[inline(always)]
fn walk<const Q: usize>(
    rhs: &mut Rhs<'_, Q>,
    stat: &[f64],
    w: &mut Walk<Y<Q>>,
    t_end: f64,
    end: End,
    opts: &SimOptions,
    mut reached: impl FnMut(f64, &Y<Q>),
) -> bool {
    if opts.max_switches.is_some_and(|m| w.switches > m) {
        return false;
    }
    let (body, ctl, loads) = (rhs.body, rhs.ctl, rhs.loads);
    let d = ctl.delay_s;
    let h_max = step_bound(ctl, opts);
    let zero = SVector::<f64, Q>::zeros();
    let (mut y, mut modes, mut at_rest, mut rest_checked_until, mut t) = (w.y, w.modes, w.at_rest, w.rest_checked_until, w.t);
    let start_cursor = |p: &crate::signal::Pulse| p.time_s.partition_point(|&x| x <= t).saturating_sub(1);
    let (mut cx, mut cy) = (start_cursor(&loads.x), start_cursor(&loads.y));
    let tps = ctl.schedule.tp_s;
    let mut ki = 0;
    let n_el = body.elements();
    let trig0 = Trig25::of(&body.q0);
    let finished = 'run: loop {
        while ki < stat.len() && stat[ki] <= t + 1e-12 {
            ki += 1;
        }
        while w.dyn_knots.first().is_some_and(|&x| x <= t + 1e-12) {
            w.dyn_knots.remove(0);
        }
        let next = stat.get(ki).copied().unwrap_or(f64::INFINITY);
        let bs = match end {
            End::OnTime => next.min(t_end.max(t)),
            End::OnKnot => next,
        };
        let bd = w.dyn_knots.first().copied().unwrap_or(f64::INFINITY);
        let b = if bd < bs - 1e-12 { bd } else { bs };
        let past_end = match end {
            End::OnTime => t >= t_end,
            End::OnKnot => t > t_end + 1e-12 || b > t_end + 1e-12,
        };
        if b <= t || past_end {
            break 'run true;
        }
        let b_is_switch = tps.iter().any(|&tp| (b - tp).abs() <= 1e-12);
        let (ax0, axs) = loads.x.segment_on(t, b, &mut cx);
        let (ay0, ays) = loads.y.segment_on(t, b, &mut cy);
        let t_int = t;
        let a_at = |x: f64| [ax0 + axs * (x - t_int), ay0 + ays * (x - t_int)];
        if at_rest {
            // Still exactly the initial rest state: the right-hand side is affine in time on
            // [t, b] (the inputs are linear there), so zero at both ends means the exact
            // solution is constant and the interval is skipped. f(t) equals the previous
            // interval's f(b-) unless the perceived load jumps at t (t = tp).
            let at_tp = tps.iter().any(|&tp| (t - tp).abs() <= 1e-12);
            let f0_zero = (rest_checked_until == t && !at_tp) || rhs.eval(t, a_at(t), &y, modes).is_zero();
            let bl = b.next_down();
            let consistent = (0..n_el).all(|i| {
                let on = modes & (1 << i) != 0;
                [t, bl].iter().all(|&x| (body.switching(i, x, &trig0, &zero) > 0.0) == on)
            });
            if f0_zero && consistent && rhs.eval(bl, a_at(bl), &y, modes).is_zero() {
                t = b;
                rest_checked_until = b;
                reached(b, &y);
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
                let (yn, k) = step(rhs, &a_at, &y, ta, hh, tb_eval, modes);
                let mut first: Option<(f64, usize)> = None;
                if n_el > 0 {
                    let trn = trig_of(&mut rhs.trig, &yn.q);
                    let pos = Posture { tr: trn, ax: all_axes(&trn, Q / 2) };
                    rhs.at_geo.clear();
                    for i in 0..n_el {
                        rhs.at_geo.push(body.element_geo(i, &pos.tr, &pos.ax));
                    }
                    (rhs.at_q, rhs.at_pos) = (yn.q, (!rhs.perfect).then_some(pos));
                    for i in 0..n_el {
                        let on = modes & (1 << i) != 0;
                        if (body.switching_of(i, ta + hh, &rhs.at_geo[i], &yn.w) > 0.0) != on {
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
                    let (ys, ks) = step(rhs, &a_at, &y, ta, hs, te, modes);
                    if d > 0.0 {
                        rhs.recs.push(Rec::of(ta, hs, &y, &ks));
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
                    rhs.recs.push(Rec::of(ta, hh, &y, &k));
                }
                y = yn;
                t = if last { b } else { ta + hh };
            }
            break;
        }
        if !y.q.iter().all(|v| v.is_finite()) {
            break 'run false;
        }
        reached(b, &y);
    };
    (w.y, w.modes, w.at_rest, w.rest_checked_until, w.t) = (y, modes, at_rest, rest_checked_until, t);
    finished
}

/// Integrate from rest at the first sample up to `t_stop` (the last output time when `None`):
/// the coordinates (and rates, tension) at `out_times` up to it. Returns the final state and
/// whether the run finished (it gives up, writing NaN, after `opts.max_switches` switches).
/// Compiled for AVX2 too, taken where the CPU has it ([`crate::sim::dispatch`]).
#[allow(clippy::too_many_arguments)]
fn integrate<const Q: usize>(
    body: &Body25<Q>,
    ctl: &Controller25<Q>,
    loads: &Loads,
    out_times: &[f64],
    t_stop: Option<f64>,
    opts: &SimOptions,
    perfect: bool,
    out: &mut Out25<'_, Q>,
) -> (SVector<f64, Q>, SVector<f64, Q>, bool) {
    crate::sim::dispatch::avx2_or_portable(
        opts.portable_code,
        #[inline(always)]
        || {
            let t_start = loads.t_start();
            let t_end = t_stop.unwrap_or_else(|| out_times.last().copied().unwrap_or(t_start)).max(t_start);
            let stat = knots(body, ctl, loads, t_start, out_times, t_start, t_end);
            let mut rhs = Rhs::new(body, ctl, loads, perfect);
            let mut w = walk_at_start(body, ctl, loads);
            let mut oi = 0;
            let mut record = |b: f64, y: &Y<Q>| {
                while oi < out_times.len() && out_times[oi] <= b + 1e-12 {
                    out.q[oi] = y.q;
                    if let Some(w) = out.w.as_deref_mut() {
                        w[oi] = y.w;
                    }
                    if let Some(tt) = out.tension_n.as_deref_mut() {
                        tt[oi] = body.belt_tension(out_times[oi].max(t_start), &y.q, &y.w);
                    }
                    oi += 1;
                }
            };
            record(t_start, &w.y);
            let finished = walk(&mut rhs, &stat, &mut w, t_end, End::OnTime, opts, &mut record);
            let stop = t_stop.is_some();
            while oi < out_times.len() && !(stop && out_times[oi] > t_end + 1e-12) {
                out.q[oi] = if finished { w.y.q } else { SVector::repeat(f64::NAN) };
                oi += 1;
            }
            let q = if finished { w.y.q } else { SVector::repeat(f64::NAN) };
            (q, w.y.w, finished)
        },
    )
}

/// One RK4 step of length `hh` from `ta`; the last stage is evaluated at `tb_eval`.
#[inline(always)]
fn step<const Q: usize>(rhs: &mut Rhs<'_, Q>, a: &impl Fn(f64) -> [f64; 2], y: &Y<Q>, ta: f64, hh: f64, tb_eval: f64, modes: u64) -> (Y<Q>, [Y<Q>; 4]) {
    rk4::step(
        #[inline(always)]
        |t, y| rhs.eval(t, a(t), y, modes),
        y,
        ta,
        hh,
        tb_eval,
    )
}

/// The fraction of the step at which element `i`'s switching function leaves its mode's side
/// (`on`: positive), on the step's continuous extension; returned on the new side.
fn locate<const Q: usize>(body: &Body25<Q>, i: usize, on: bool, ta: f64, hh: f64, y: &Y<Q>, k: &[Y<Q>; 4]) -> f64 {
    let mut cache = TrigCache::<Q>::new();
    rk4::locate(on, ta, hh, y, k, |t, p, w| body.switching(i, t, &trig_of(&mut cache, p), w))
}

/// A combined model file turned into its plant and controller of `Q = 2n` coordinates, ready
/// to be run many times with other gains and reaction times.
#[derive(Debug, Clone)]
pub struct CombinedPrepared<const Q: usize> {
    /// The plant.
    pub body: Body25<Q>,
    /// The controller (its schedule is replaced by each run's).
    pub ctl: Controller25<Q>,
    /// Whether the closed form after perception holds ([`CombinedFile::closed_form_after_perception`]).
    pub closed_form_capable: bool,
    /// The `coupled` internal model equals the plant and no block, delay or lag acts, so that
    /// (with the fast path allowed) the integrator uses `q'' = v + M^-1 Q_a(a - a^)`.
    pub perfect_model: bool,
}

impl<const Q: usize> CombinedPrepared<Q> {
    /// Prepare a (validated) combined model; inert blocks are left out.
    pub fn new(model: &CombinedFile) -> Self {
        let m = model.without_inert_blocks();
        let c = &m.controller;
        let sch = Schedule25::<Q>::new(&c.gains.sagittal, &c.gains.lateral, c.onset_s.unwrap_or(0.0), c.reaction_time_s.per_plane(), c.feedforward);
        let c = &m.controller;
        let perfect_model = c.internal_model == crate::modelfile::combined::InternalModel::Coupled
            && m.perfect_internal()
            && m.passive.as_ref().is_none_or(|v| v.is_empty())
            && m.contacts.as_ref().is_none_or(|v| v.is_empty())
            && m.belt.is_none()
            && c.neural_delay_s.is_none_or(|d| d == 0.0)
            && c.activation.is_none_or(|a| a.lags().is_empty());
        CombinedPrepared { body: Body25::new(&m), ctl: Controller25::new(&m, sch), closed_form_capable: m.closed_form_after_perception(), perfect_model }
    }

    /// Whether runs with `opts` take the closed form after perception.
    pub fn closed_form(&self, opts: &SimOptions) -> bool {
        opts.allow_fast_path && self.closed_form_capable
    }

    /// The schedule of gains per plane (one set per segment each), `onset_s` and `Tr` per plane.
    pub fn schedule(&self, sag: &[Gains], lat: &[Gains], onset_s: f64, tr: [f64; 2]) -> Schedule25<Q> {
        Schedule25::new(sag, lat, onset_s, tr, self.ctl.schedule.feedforward)
    }

    /// Coordinates `q` (rad) at `out_times` (ascending) for schedule `sch`, into `q_out`; the
    /// belt tension (N) too when asked.
    pub fn run(&self, sch: &Schedule25<Q>, loads: &Loads, out_times: &[f64], opts: &SimOptions, q_out: &mut [SVector<f64, Q>], tension_n: Option<&mut [f64]>) {
        let ctl = Controller25 { schedule: *sch, ..self.ctl.clone() };
        let perfect = self.perfect_model && opts.allow_fast_path;
        if self.closed_form(opts) && tension_n.is_none() {
            let tp = sch.tp_late();
            let mut out = Out25 { q: q_out, w: None, tension_n: None };
            let (qp, wp, ok) = integrate(&self.body, &ctl, loads, out_times, Some(tp), opts, perfect, &mut out);
            let first = out_times.partition_point(|&t| t < tp - 1e-12);
            if !ok {
                q_out[first..].fill(SVector::repeat(f64::NAN));
                return;
            }
            let times = &out_times[first..];
            if times.is_empty() {
                return;
            }
            let tau0 = times[0] - tp;
            for i in 0..Q {
                let (e0, de0) = (qp[i] - self.body.q0[i], wp[i]);
                let q0 = self.body.q0[i];
                crate::sim::closed_form::sweep(sch.kp_high[i], sch.kd_high[i], e0, de0, tau0, times, None, |j, e| q_out[first + j][i] = q0 + e);
            }
        } else {
            let mut out = Out25 { q: q_out, w: None, tension_n };
            integrate(&self.body, &ctl, loads, out_times, None, opts, perfect, &mut out);
        }
    }

    /// The measured angle changes, deg, `[channel][time]` with the channels of
    /// [`CombinedFile::angle_columns`] (per segment pitch then roll), from the coordinates.
    pub fn relative_deg(&self, q: &[SVector<f64, Q>]) -> Vec<Vec<f64>> {
        let p0 = projected(&self.body.q0);
        let proj: Vec<SVector<f64, Q>> = q.iter().map(projected).collect();
        (0..Q).map(|c| proj.iter().map(|p| (p[c] - p0[c]).to_degrees()).collect()).collect()
    }
}

/// The onset a combined model uses on `loads`: `controller.onset_s`, else detected.
pub fn onset_for(model: &CombinedFile, loads: &Loads) -> Result<f64> {
    match model.controller.onset_s {
        Some(t) => Ok(t),
        None => loads.detect_onset().ok_or_else(|| {
            Error::Invalid(
                "no maneuver onset in the pulse: max(|a_x|, |a_y|) never stays at or above 0.05 g for 20 ms; give controller.onset_s in the model file".into(),
            )
        }),
    }
}

/// Run `$body` with a const `$q` = 2 x the runtime segment count `$n` (1 ..= 4).
#[macro_export]
macro_rules! with_combined_size {
    ($n:expr, $q:ident => $body:expr) => {
        match $n {
            1 => {
                const $q: usize = 2;
                $body
            }
            2 => {
                const $q: usize = 4;
                $body
            }
            3 => {
                const $q: usize = 6;
                $body
            }
            4 => {
                const $q: usize = 8;
                $body
            }
            other => panic!("combined chain of {other} segments outside 1..=4 (validated earlier)"),
        }
    };
}

/// Simulate a (validated) combined model: per segment `<name>_pitch_deg`, `<name>_roll_deg`
/// (the projected angle changes) at `out_times`, and the belt force with a belt.
pub fn simulate(model: &CombinedFile, loads: &Loads, out_times: &[f64], opts: &SimOptions) -> Result<Trace> {
    if out_times.windows(2).any(|w| w[1] < w[0]) {
        return Err(Error::Invalid("output times must be ascending".into()));
    }
    let onset = onset_for(model, loads)?;
    let n = model.segments.len();
    let (angles_deg, belt_force_kn) = with_combined_size!(n, Q => {
        let prep = CombinedPrepared::<Q>::new(model);
        let c = &model.controller;
        let sch = prep.schedule(&c.gains.sagittal, &c.gains.lateral, onset, c.reaction_time_s.per_plane());
        let mut q = vec![SVector::<f64, Q>::zeros(); out_times.len()];
        let mut tension = vec![0.0; out_times.len()];
        let belt = model.belt.is_some();
        prep.run(&sch, loads, out_times, opts, &mut q, belt.then_some(&mut tension[..]));
        (prep.relative_deg(&q), belt.then(|| tension.iter().map(|t| t / 1000.0).collect::<Vec<f64>>()))
    });
    if let Some(i) = (0..out_times.len()).find(|&i| angles_deg.iter().any(|a| !a[i].is_finite())) {
        return Err(no_finite_motion(out_times[i], opts));
    }
    Ok(Trace { time_s: out_times.to_vec(), columns: model.angle_columns(), angles_deg, belt_force_kn })
}

//! Where plant and controller meet: integration of the closed loop.
//!
//! Two paths, checked against each other in the tests:
//! - the general path: the plant (`model::Plant`) and the controller (`control::Controller`) are
//!   evaluated separately at every stage of a classical fourth-order Runge-Kutta scheme that steps
//!   exactly onto every knot where the right-hand side is not smooth: the pulse's sample times (the
//!   input is piecewise linear), the perception time `tp = t0 + Tr`, the kinks of a delayed input,
//!   and the output times; each interval between knots is split into equal steps of at most
//!   `SimOptions::max_step_s`. Stepping onto `tp` makes the trajectory a continuous function of
//!   `Tr` and of every gain.
//! - the fast path, for a perfect internal model with `perceived` feedforward (the default):
//!   before `tp` the closed loop `phi'' = v_low - M^-1 G a_h cos(phi)` is integrated as above
//!   (the bias terms cancel exactly); from `tp` on the closed loop is `phi'' = v_high`, linear
//!   and decoupled, and is evaluated in closed form at the output times.

use crate::control::{ComputedTorque, Controller, Schedule};
use crate::error::{Error, Result};
use crate::model::{Chain, Plant};
use crate::modelfile::{ControllerSpec, Feedforward, InternalSegment, ModelFile, Segment};
use crate::signal::Pulse;
use nalgebra::SVector;

pub mod closed_form;
pub use closed_form::transition;

pub mod combined;
pub mod dispatch;
pub mod ext;
pub mod rk4;

/// Integration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Largest RK4 step between knots, in s.
    pub max_step_s: f64,
    /// Use the closed-form fast path when the configuration allows it.
    pub allow_fast_path: bool,
    /// Give up after this many located contact or belt switches: the outputs from there on are
    /// NaN. A contact can chatter without end (a damper-dominated wall touched and left ever
    /// faster, a neural delay feeding a contact back: a model fitted on one pulse can do it
    /// under another), so the default is [`DEFAULT_MAX_SWITCHES`] and [`simulate`] reports such
    /// a run as an error; the fit sets its own `MAX_SWITCHES` (400), so that a candidate that
    /// chatters costs the most instead of minutes; `None` never gives up.
    pub max_switches: Option<u32>,
    /// Run the portable build of the 2.5D integrator even where the CPU has AVX2 (`combined`
    /// runs take an AVX2 build of their call tree where the CPU has it): the results are the
    /// same bit for bit; this is for the tests that show it, and for timing both.
    pub portable_code: bool,
}

/// Located contact/belt switches after which a run gives up by default: ten thousand in one
/// run is chatter, not motion (the shipped fits switch at most a few dozen times).
pub const DEFAULT_MAX_SWITCHES: u32 = 10_000;

/// Default RK4 step bound: 10 ms, one step per sample interval of 100 Hz data. Against a
/// reference at 0.01 ms, relative angles stay within 6e-4 deg over 2.5 s of a 1 g pulse, gains at
/// the bounds of the search included (tests/sim_accuracy.rs), 15 times inside the 0.01 deg
/// contract; RK4's error falls as h^4, so a user wanting more passes a smaller step.
pub const DEFAULT_MAX_STEP_S: f64 = 0.01;

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions { max_step_s: DEFAULT_MAX_STEP_S, allow_fast_path: true, max_switches: Some(DEFAULT_MAX_SWITCHES), portable_code: false }
    }
}

/// How the message of a run that gave no finite motion begins ([`no_finite_motion`]).
pub const NO_FINITE_MOTION: &str = "the simulation gave no finite angles";

/// The error of a run (or of a stepping occupant's advance) that gave no finite motion from
/// `t_s` on: it gave up after `opts.max_switches` contact or belt switches, or it diverged.
pub fn no_finite_motion(t_s: f64, opts: &SimOptions) -> Error {
    Error::Invalid(format!(
        "{NO_FINITE_MOTION} from t = {t_s:.4} s on: {}",
        match opts.max_switches {
            Some(n) => format!("more than {n} contact or belt switches (an element chattering: a stiff or damper-dominated contact or belt, or a delay feeding one back), or a motion that diverges"),
            None => "a motion that diverges".into(),
        }
    ))
}

/// A simulated trajectory: relative angles in degrees at the requested times.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Sample times, s, strictly increasing.
    pub time_s: Vec<f64>,
    /// Output column names (`torso_pitch_deg`, ...).
    pub columns: Vec<String>,
    /// `angles_deg[k][i]`: relative angle of segment k at `time_s[i]`.
    pub angles_deg: Vec<Vec<f64>>,
    /// Belt tension at `time_s` in kN, for a model with a belt (`belt_force_kN` column).
    pub belt_force_kn: Option<Vec<f64>>,
}

impl Trace {
    /// CSV text: `time_s` and one column per segment.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.time_s.len() * 12 * (1 + self.columns.len()));
        s.push_str("time_s");
        for c in &self.columns {
            s.push(',');
            s.push_str(c);
        }
        if self.belt_force_kn.is_some() {
            s.push_str(",belt_force_kN");
        }
        s.push('\n');
        for (i, t) in self.time_s.iter().enumerate() {
            s.push_str(&format!("{t:.6}"));
            for k in 0..self.columns.len() {
                s.push_str(&format!(",{:.6}", self.angles_deg[k][i]));
            }
            if let Some(b) = &self.belt_force_kn {
                s.push_str(&format!(",{:.6}", b[i]));
            }
            s.push('\n');
        }
        s
    }
}

/// Merge two ascending sequences into `out`, keeping values in `(lo, hi]` and dropping
/// duplicates within 1e-12 s; where `a` and `b` nearly coincide the value of `b` is kept (it is
/// the exact breakpoint, e.g. `tp`, while `a` may be a sample time written with rounding).
fn merge_knots(a: &[f64], b: &[f64], lo: f64, hi: f64, out: &mut Vec<f64>) {
    out.clear();
    let (mut i, mut j) = (0, 0);
    while i < a.len() || j < b.len() {
        let (v, from_b) = if j >= b.len() || (i < a.len() && a[i] <= b[j]) {
            i += 1;
            (a[i - 1], false)
        } else {
            j += 1;
            (b[j - 1], true)
        };
        if !(v > lo && v <= hi) {
            continue;
        }
        match out.last_mut() {
            Some(l) if (v - *l).abs() <= 1e-12 => {
                if from_b {
                    *l = v;
                }
            }
            _ => out.push(v),
        }
    }
}

/// All knots in `(t_start, t_end]`: pulse samples, output times and extra breakpoints, ascending.
fn knots(pulse: &Pulse, out_times: &[f64], extra: &mut [f64], t_start: f64, t_end: f64) -> Vec<f64> {
    extra.sort_by(|a, b| a.total_cmp(b));
    let mut k1 = Vec::with_capacity(pulse.time_s.len() + out_times.len());
    merge_knots(&pulse.time_s, out_times, t_start, t_end, &mut k1);
    let mut k2 = Vec::with_capacity(k1.len() + extra.len());
    merge_knots(&k1, extra, t_start, t_end, &mut k2);
    k2
}

/// Integrate `phi'' = f(t, phi, phi')` with RK4 over the knots, writing the state at each output
/// time. Within the interval ending at knot `b` the last stage is evaluated at the float just below
/// `b`, so a law that switches at `b` is seen from the left.
#[inline]
#[allow(clippy::too_many_arguments)] // the integrator's whole state, passed as plain values
fn integrate<const N: usize, F>(
    mut f: F,
    pulse: &Pulse,
    phi0: SVector<f64, N>,
    w0: SVector<f64, N>,
    t_start: f64,
    knots: &[f64],
    out_times: &[f64],
    max_step_s: f64,
    out: &mut [SVector<f64, N>],
    mut out_rates: Option<&mut [SVector<f64, N>]>,
) -> (SVector<f64, N>, SVector<f64, N>, usize)
where
    F: FnMut(f64, f64, &SVector<f64, N>, &SVector<f64, N>) -> SVector<f64, N>,
{
    let mut cursor = 0usize; // ts[cursor] <= start of the current interval (or cursor == 0)
    let mut phi = phi0;
    let mut w = w0;
    let mut t = t_start;
    let mut oi = 0;
    while oi < out_times.len() && out_times[oi] <= t_start {
        out[oi] = phi;
        if let Some(r) = out_rates.as_deref_mut() {
            r[oi] = w;
        }
        oi += 1;
    }
    for &b in knots {
        // The input is linear on [t, b]: a_h(x) = a0 + slope (x - t). The pulse segment is the one
        // holding the interval's midpoint (knots and sample times may differ by rounding).
        let (a0, slope) = pulse.segment_on(t, b, &mut cursor);
        let t_int = t;
        let ah = |x: f64| a0 + slope * (x - t_int);
        let dt = b - t;
        // A tolerance keeps sample spacings written with rounding (0.01 +- 1e-17) at one step.
        let n = (dt / max_step_s - 1e-9).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for s in 0..n {
            let ta = t + s as f64 * h;
            let last = s + 1 == n;
            let hh = if last { b - ta } else { h };
            let tb = if last { b.next_down() } else { ta + hh };
            let tm = ta + 0.5 * hh;
            let a1 = f(ta, ah(ta), &phi, &w);
            let p2 = phi + w * (0.5 * hh);
            let w2 = w + a1 * (0.5 * hh);
            let a2 = f(tm, ah(tm), &p2, &w2);
            let p3 = phi + w2 * (0.5 * hh);
            let w3 = w + a2 * (0.5 * hh);
            let a3 = f(tm, ah(tm), &p3, &w3);
            let p4 = phi + w3 * hh;
            let w4 = w + a3 * hh;
            let a4 = f(tb, ah(tb), &p4, &w4);
            phi += (w + (w2 + w3) * 2.0 + w4) * (hh / 6.0);
            w += (a1 + (a2 + a3) * 2.0 + a4) * (hh / 6.0);
        }
        t = b;
        while oi < out_times.len() && out_times[oi] <= b + 1e-12 {
            out[oi] = phi;
            if let Some(r) = out_rates.as_deref_mut() {
                r[oi] = w;
            }
            oi += 1;
        }
    }
    (phi, w, oi)
}

/// General path: plant and controller evaluated separately, starting at rest.
pub fn run_general<const N: usize, P: Plant<N>, C: Controller<N>>(
    plant: &P,
    controller: &C,
    phi0: SVector<f64, N>,
    pulse: &Pulse,
    out_times: &[f64],
    opts: &SimOptions,
    out: &mut [SVector<f64, N>],
) {
    run_general_states(plant, controller, phi0, SVector::zeros(), pulse, out_times, opts, out, None);
}

/// General path from any initial state `(phi0, w0)` at the pulse's first sample time; writes the
/// absolute angles and, when asked, the rates at `out_times` (ascending).
#[allow(clippy::too_many_arguments)]
pub fn run_general_states<const N: usize, P: Plant<N>, C: Controller<N>>(
    plant: &P,
    controller: &C,
    phi0: SVector<f64, N>,
    w0: SVector<f64, N>,
    pulse: &Pulse,
    out_times: &[f64],
    opts: &SimOptions,
    out: &mut [SVector<f64, N>],
    out_rates: Option<&mut [SVector<f64, N>]>,
) {
    let t_start = pulse.t_start();
    let t_end = out_times.last().copied().unwrap_or(t_start);
    let mut extra = controller.breakpoints(pulse, t_start, t_end);
    let ks = knots(pulse, out_times, &mut extra, t_start, t_end);
    integrate(
        |t, ah, phi, w| {
            let e = controller.torque(t, phi, w, pulse);
            plant.acceleration(phi, w, ah, &e)
        },
        pulse,
        phi0,
        w0,
        t_start,
        &ks,
        out_times,
        opts.max_step_s,
        out,
        out_rates,
    );
}

/// Fast path for a perfect internal model with `perceived` feedforward.
pub fn run_fast<const N: usize>(
    ctrl: &ComputedTorque<N>,
    phi0: SVector<f64, N>,
    pulse: &Pulse,
    out_times: &[f64],
    opts: &SimOptions,
    out: &mut [SVector<f64, N>],
) {
    let pre = run_fast_pre(ctrl, phi0, pulse, out_times, opts, out);
    run_fast_post(ctrl, &pre, out_times, out);
}

/// The closed-form part of the fast path: from the state `pre` (of [`run_fast_pre`] with the same
/// low gains and `Tr`) on, with `ctrl`'s high gains, writing `out[pre.n_pre..]`.
pub fn run_fast_post<const N: usize>(ctrl: &ComputedTorque<N>, pre: &PreState<N>, out_times: &[f64], out: &mut [SVector<f64, N>]) {
    let (n_pre, phi_p, w_p, t_int_end) = (pre.n_pre, pre.phi_tp, pre.w_tp, pre.tp_s);
    let sch = &ctrl.schedule;
    let times = &out_times[n_pre..];
    for k in 0..N {
        let base = ctrl.phi_d[k];
        closed_form::sweep(sch.kp_high[k], sch.kd_high[k], phi_p[k] - base, w_p[k], times.first().map_or(0.0, |t| t - t_int_end), times, None, |i, e| {
            out[n_pre + i][k] = base + e;
        });
    }
}

/// Sines and cosines of slowly changing angles: exact `sin_cos` at a reference angle, and the
/// angle-addition formulas with Taylor series of the small offset (|d| <= 0.05 rad, truncation
/// below 1e-19) in between. The pre-perception motion moves a few degrees over many RK4 stages,
/// so most stages need no transcendental call.
struct TrigCache<const N: usize> {
    phi: [f64; N],
    s: [f64; N],
    c: [f64; N],
}

impl<const N: usize> TrigCache<N> {
    fn new() -> Self {
        TrigCache { phi: [f64::NAN; N], s: [0.0; N], c: [1.0; N] }
    }
    #[inline]
    fn sin_cos(&mut self, phi: &SVector<f64, N>) -> (SVector<f64, N>, SVector<f64, N>) {
        let mut sn = SVector::<f64, N>::zeros();
        let mut cs = SVector::<f64, N>::zeros();
        for j in 0..N {
            let d = phi[j] - self.phi[j];
            if d.abs() <= 0.05 {
                let d2 = d * d;
                let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)));
                let sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0))));
                sn[j] = self.s[j] * cd + self.c[j] * sd;
                cs[j] = self.c[j] * cd - self.s[j] * sd;
            } else {
                let (a, b) = phi[j].sin_cos();
                self.phi[j] = phi[j];
                self.s[j] = a;
                self.c[j] = b;
                sn[j] = a;
                cs[j] = b;
            }
        }
        (sn, cs)
    }
}

/// The state at the end of the integrated (pre-perception) part of the fast path.
#[derive(Debug, Clone, Copy)]
pub struct PreState<const N: usize> {
    /// Output times up to `tp_s` (inclusive) were written; the rest follow in closed form.
    pub n_pre: usize,
    /// Angles at the end of the integration, rad.
    pub phi_tp: SVector<f64, N>,
    /// Rates at the end of the integration, rad/s.
    pub w_tp: SVector<f64, N>,
    /// The time the integration ended: `tp`, clamped into [t_start, last output time].
    pub tp_s: f64,
}

/// The integrated part of the fast path: from the first sample to `tp` (low gains, `a^ = 0`),
/// writing `out[..n_pre]`.
pub fn run_fast_pre<const N: usize>(
    ctrl: &ComputedTorque<N>,
    phi0: SVector<f64, N>,
    pulse: &Pulse,
    out_times: &[f64],
    opts: &SimOptions,
    out: &mut [SVector<f64, N>],
) -> PreState<N> {
    let t_start = pulse.t_start();
    let t_end = out_times.last().copied().unwrap_or(t_start);
    let sch = &ctrl.schedule;
    let tp = sch.tp_s;
    let t_int_end = tp.min(t_end).max(t_start);
    let n_pre = out_times.partition_point(|&t| t <= t_int_end);
    let mut extra = vec![t_int_end];
    let ks = knots(pulse, &out_times[..n_pre], &mut extra, t_start, t_int_end);
    let mut trig = TrigCache::<N>::new();
    let (phi_p, w_p, _) = integrate(
        |_t, ah, phi, w| {
            let v = -sch.kd_low.component_mul(w) - sch.kp_low.component_mul(&(phi - ctrl.phi_d));
            if ah == 0.0 {
                return v;
            }
            let (sn, cs) = trig.sin_cos(phi);
            let m = ctrl.internal.mass_matrix_sc(&sn, &cs);
            let q = SVector::<f64, N>::from_fn(|j, _| ctrl.internal.g[j] * ah * cs[j]);
            v - crate::model::solve_spd(m, q)
        },
        pulse,
        phi0,
        SVector::zeros(),
        t_start,
        &ks,
        &out_times[..n_pre],
        opts.max_step_s,
        &mut out[..n_pre],
        None,
    );
    PreState { n_pre, phi_tp: phi_p, w_tp: w_p, tp_s: t_int_end }
}

/// How a model may be simulated, decided once from the whole model file by [`Capability::of`]:
/// the one place that knows when the base model's closed form after perception holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Capability {
    /// The internal model equals the plant, feedforward is `perceived` and nothing but the
    /// chain and its controller acts: after `tp` the closed loop is `phi'' = v_high`, linear and
    /// decoupled, and is evaluated in closed form ([`closed_form`]); only the motion up to `tp`
    /// is integrated. The fit profiles its cost on this.
    ClosedFormAfterPerception,
    /// Everything else: plant and controller integrated together over the whole run.
    General,
}

impl Capability {
    /// The capability of `model`. Every field of the model file is destructured here without
    /// `..`, so that a field added to it later (a plant feature, a controller option) does not
    /// compile until this function decides whether the closed form still holds with it.
    pub fn of(model: &ModelFile) -> Capability {
        // The extension blocks (plant: passive, contacts, belt; controller: delay, activation,
        // reference weights) make the closed loop differ from `phi'' = v`: any active one
        // (`ModelFile::has_extensions`) means the general path. `subject` is a record only.
        let ModelFile { plane: _, gravity_mps2: _, segments, internal_segments, controller, passive: _, contacts: _, belt: _, subject: _, fit: _ } = model;
        let ControllerSpec { feedforward, reaction_time_s: _, onset_s: _, gains: _, neural_delay_s: _, activation: _, reference_weights: _ } = controller;
        if model.has_extensions() {
            return Capability::General;
        }
        let same_body = |s: &Segment, i: &InternalSegment| {
            let Segment { name: _, mass_kg, length_m, com_m, inertia_kgm2, initial_angle_deg: _ } = s;
            let InternalSegment { name: _, mass_kg: im, length_m: il, com_m: ic, inertia_kgm2: ij, initial_angle_deg: _ } = i;
            mass_kg == im && length_m == il && com_m == ic && inertia_kgm2 == ij
        };
        let perfect_internal = match internal_segments {
            None => true,
            Some(int) => int.len() == segments.len() && segments.iter().zip(int).all(|(s, i)| same_body(s, i)),
        };
        if perfect_internal && *feedforward == Feedforward::Perceived {
            Capability::ClosedFormAfterPerception
        } else {
            Capability::General
        }
    }
}

/// A model file turned into the typed plant and controller of chain size `N`, ready to be run
/// many times with other gains and reaction times.
#[derive(Debug, Clone)]
pub struct Prepared<const N: usize> {
    /// The plant's chain.
    pub plant: Chain<N>,
    /// The controller's internal model.
    pub internal: Chain<N>,
    /// How this model may be simulated ([`Capability::of`]).
    pub capability: Capability,
    /// How the maneuver is perceived after `tp`.
    pub feedforward: Feedforward,
    /// Initial absolute angles, rad.
    pub phi0: SVector<f64, N>,
    /// The extension blocks (plant and controller parts), when any is active
    /// ([`ModelFile::has_extensions`]); such a model always takes the general path.
    pub ext: Option<Box<Extended<N>>>,
}

/// The extension blocks of a prepared model: the full plant, and the model's controller
/// (its schedule is replaced by the one each run is given).
#[derive(Debug, Clone)]
pub struct Extended<const N: usize> {
    /// Chain, passive joints, contacts, belt.
    pub body: crate::model::body::Body<N>,
    /// Reference weights, delay and lags (with the model's own schedule).
    pub muscles: crate::control::muscles::Muscles<N>,
}

impl<const N: usize> Prepared<N> {
    /// Prepare a (validated) model. A model with an active extension block carries its full
    /// plant and controller in `ext` and always runs on `sim_ext`'s general path
    /// ([`Capability::of`] is `General` for it, which also keeps the fit's profile off).
    ///
    /// Inert blocks (zero stiffness and damping, lags of 0 s) are left out
    /// ([`ModelFile::without_inert_blocks`]): they exert nothing, and a model whose blocks are
    /// all inert runs on the base model's path.
    pub fn new(model: &ModelFile) -> Self {
        let model = &model.without_inert_blocks();
        let plant = Chain::<N>::from_segments(&model.segments, model.gravity_mps2);
        let internal = Chain::<N>::from_internal(&model.internal(), model.gravity_mps2);
        let phi0 = SVector::<f64, N>::from_fn(|k, _| model.segments[k].initial_angle_deg.to_radians());
        let ext = model.has_extensions().then(|| {
            let c = &model.controller;
            let sch = Schedule::<N>::new(&c.gains, c.onset_s.unwrap_or(0.0), c.reaction_time_s, c.feedforward);
            Box::new(Extended { body: crate::model::body::Body::new(model), muscles: crate::control::muscles::Muscles::new(model, internal, sch) })
        });
        Prepared { plant, internal, capability: Capability::of(model), feedforward: model.controller.feedforward, phi0, ext }
    }

    /// Like [`Prepared::run`], also writing the belt tension (N) at `out_times` when asked.
    pub fn run_with_belt(
        &self,
        sch: &Schedule<N>,
        pulse: &Pulse,
        out_times: &[f64],
        opts: &SimOptions,
        out: &mut [SVector<f64, N>],
        tension_n: Option<&mut [f64]>,
    ) {
        match &self.ext {
            Some(x) => {
                let ctl = crate::control::muscles::Muscles { schedule: *sch, ..x.muscles };
                crate::sim::ext::run_ext(&x.body, &ctl, pulse, out_times, opts, crate::sim::ext::ExtOut { phi: out, tension_n, rates: None });
            }
            None => {
                self.run(sch, pulse, out_times, opts, out);
                if let Some(t) = tension_n {
                    t.fill(0.0);
                }
            }
        }
    }

    /// Whether runs with `opts` take the closed form after perception: the model's
    /// [`Capability`] allows it and `opts` do not forbid it.
    pub fn closed_form(&self, opts: &SimOptions) -> bool {
        opts.allow_fast_path && self.capability == Capability::ClosedFormAfterPerception
    }

    /// Absolute angles (rad) at `out_times` for the schedule `sch`, into `out`.
    pub fn run(&self, sch: &Schedule<N>, pulse: &Pulse, out_times: &[f64], opts: &SimOptions, out: &mut [SVector<f64, N>]) {
        if self.ext.is_some() {
            return self.run_with_belt(sch, pulse, out_times, opts, out, None);
        }
        let ctrl = ComputedTorque { internal: self.internal, schedule: *sch, phi_d: self.phi0 };
        debug_assert_eq!(sch.feedforward, self.feedforward, "the schedule is built from this model's controller");
        if self.closed_form(opts) {
            run_fast(&ctrl, self.phi0, pulse, out_times, opts, out);
        } else {
            run_general(&self.plant, &ctrl, self.phi0, pulse, out_times, opts, out);
        }
    }

    /// Relative angles in degrees, `[segment][time]`.
    pub fn run_relative_deg(&self, sch: &Schedule<N>, pulse: &Pulse, out_times: &[f64], opts: &SimOptions) -> Vec<Vec<f64>> {
        let mut out = vec![SVector::<f64, N>::zeros(); out_times.len()];
        self.run(sch, pulse, out_times, opts, &mut out);
        (0..N).map(|k| out.iter().map(|p| (p[k] - self.phi0[k]).to_degrees()).collect()).collect()
    }
}

/// Run `$body` with a const `$n` equal to the runtime value `$len` (1 ..= MAX_SEGMENTS).
#[macro_export]
macro_rules! with_chain_size {
    ($len:expr, $n:ident => $body:expr) => {
        match $len {
            1 => {
                const $n: usize = 1;
                $body
            }
            2 => {
                const $n: usize = 2;
                $body
            }
            3 => {
                const $n: usize = 3;
                $body
            }
            4 => {
                const $n: usize = 4;
                $body
            }
            5 => {
                const $n: usize = 5;
                $body
            }
            6 => {
                const $n: usize = 6;
                $body
            }
            7 => {
                const $n: usize = 7;
                $body
            }
            8 => {
                const $n: usize = 8;
                $body
            }
            other => panic!("chain size {other} outside 1..=8 (validated earlier)"),
        }
    };
}

/// The onset a model uses on a pulse: `controller.onset_s`, else detected.
pub fn onset_for(model: &ModelFile, pulse: &Pulse) -> Result<f64> {
    match model.controller.onset_s {
        Some(t) => Ok(t),
        None => pulse.detect_onset().ok_or_else(|| {
            Error::Invalid("no maneuver onset in the pulse: |a_h| never stays at or above 0.05 g for 20 ms; give controller.onset_s in the model file".into())
        }),
    }
}

/// Simulate a (validated) model under a pulse; relative angles at `out_times` (ascending).
pub fn simulate(model: &ModelFile, pulse: &Pulse, out_times: &[f64], opts: &SimOptions) -> Result<Trace> {
    if out_times.windows(2).any(|w| w[1] < w[0]) {
        return Err(Error::Invalid("output times must be ascending".into()));
    }
    let onset = onset_for(model, pulse)?;
    let n = model.segments.len();
    if n == 0 || n > crate::modelfile::MAX_SEGMENTS {
        return Err(Error::Invalid(format!("{n} segments; occufit supports 1 to {}", crate::modelfile::MAX_SEGMENTS)));
    }
    let (angles_deg, belt_force_kn) = with_chain_size!(n, N => {
        let prep = Prepared::<N>::new(model);
        let c = &model.controller;
        let sch = Schedule::<N>::new(&c.gains, onset, c.reaction_time_s, c.feedforward);
        if model.belt.is_some() {
            let mut out = vec![SVector::<f64, N>::zeros(); out_times.len()];
            let mut tension = vec![0.0; out_times.len()];
            prep.run_with_belt(&sch, pulse, out_times, opts, &mut out, Some(&mut tension));
            let ang: Vec<Vec<f64>> = (0..N).map(|k| out.iter().map(|p| (p[k] - prep.phi0[k]).to_degrees()).collect()).collect();
            (ang, Some(tension.iter().map(|t| t / 1000.0).collect()))
        } else {
            (prep.run_relative_deg(&sch, pulse, out_times, opts), None)
        }
    });
    if let Some(i) = (0..out_times.len()).find(|&i| angles_deg.iter().any(|a| !a[i].is_finite())) {
        return Err(no_finite_motion(out_times[i], opts));
    }
    Ok(Trace { time_s: out_times.to_vec(), columns: model.angle_columns(), angles_deg, belt_force_kn })
}

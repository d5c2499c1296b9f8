//! The numerics both extension integrators share (the planar one, `sim::ext`, and the
//! 2.5D one, `sim::combined`): the integrated state `(q, q', lag states)`, one classical
//! RK4 step over a right-hand side given as a closure, the step's third-order continuous
//! extension (the delay records) and the location of a switching function's sign change on it.
//! The walks over the knots, which differ in their inputs (one acceleration or two, one
//! perception time or two), stay with their integrators.

use nalgebra::SVector;

/// Switch times are located to this bracket width, s (an error of the impulse of a damped
/// contact's force jump of at most `c delta' * 1e-10` N s).
pub const LOCATE_TOL_S: f64 = 1e-10;

/// The integrated state: coordinates, rates and up to two lag states per joint torque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Y<const N: usize> {
    pub q: SVector<f64, N>,
    pub w: SVector<f64, N>,
    pub x1: SVector<f64, N>,
    pub x2: SVector<f64, N>,
}

impl<const N: usize> Y<N> {
    #[inline]
    pub fn axpy(&self, k: &Y<N>, h: f64) -> Y<N> {
        Y { q: self.q + k.q * h, w: self.w + k.w * h, x1: self.x1 + k.x1 * h, x2: self.x2 + k.x2 * h }
    }

    #[inline]
    pub fn rk4(&self, k: &[Y<N>; 4], h: f64) -> Y<N> {
        let c = h / 6.0;
        let f = |a: &SVector<f64, N>, b: &SVector<f64, N>, cc: &SVector<f64, N>, d: &SVector<f64, N>| (a + (b + cc) * 2.0 + d) * c;
        Y {
            q: self.q + f(&k[0].q, &k[1].q, &k[2].q, &k[3].q),
            w: self.w + f(&k[0].w, &k[1].w, &k[2].w, &k[3].w),
            x1: self.x1 + f(&k[0].x1, &k[1].x1, &k[2].x1, &k[3].x1),
            x2: self.x2 + f(&k[0].x2, &k[1].x2, &k[2].x2, &k[3].x2),
        }
    }

    /// Whether every component is exactly zero (a right-hand side at exact rest).
    #[inline]
    pub fn is_zero(&self) -> bool {
        self.q.iter().chain(self.w.iter()).chain(self.x1.iter()).chain(self.x2.iter()).all(|&v| v == 0.0)
    }
}

/// Weights of RK4's third-order continuous extension at `theta` in [0, 1].
#[inline]
pub(crate) fn dense_weights(th: f64) -> [f64; 4] {
    let t2 = th * th;
    let t3 = t2 * th;
    let mid = t2 - 2.0 * t3 / 3.0;
    [th - 1.5 * t2 + 2.0 * t3 / 3.0, mid, mid, -0.5 * t2 + 2.0 * t3 / 3.0]
}

/// One step, enough to rebuild `(q, q')` anywhere inside it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rec<const N: usize> {
    pub t: f64,
    pub h: f64,
    pub q: SVector<f64, N>,
    pub w: SVector<f64, N>,
    pub kq: [SVector<f64, N>; 4],
    pub kw: [SVector<f64, N>; 4],
}

impl<const N: usize> Rec<N> {
    /// The step of length `h` from `(t, y)` with stages `k`.
    #[inline]
    pub fn of(t: f64, h: f64, y: &Y<N>, k: &[Y<N>; 4]) -> Self {
        Rec { t, h, q: y.q, w: y.w, kq: [k[0].q, k[1].q, k[2].q, k[3].q], kw: [k[0].w, k[1].w, k[2].w, k[3].w] }
    }

    /// `(q, q')` at the fraction `th` of the step.
    #[inline(always)]
    pub fn at(&self, th: f64) -> (SVector<f64, N>, SVector<f64, N>) {
        let b = dense_weights(th);
        let mut p = self.q;
        let mut w = self.w;
        for ((kq, kw), bi) in self.kq.iter().zip(&self.kw).zip(b) {
            p += kq * (self.h * bi);
            w += kw * (self.h * bi);
        }
        (p, w)
    }
}

/// The fewest delay records [`Records::forget_before`] drops at once.
pub const FORGET_BATCH: usize = 4096;

/// The delay records a resumable run keeps between its advances (both extension steppers'):
/// the steps, those dropped from the front counted, and the lookup cursor.
#[derive(Debug, Clone, Default)]
pub(crate) struct Records<const N: usize> {
    pub recs: Vec<Rec<N>>,
    pub forgotten: usize,
    pub cursor: usize,
}

impl<const N: usize> Records<N> {
    /// Every record made, the forgotten ones included (what a checkpoint keeps).
    pub fn count(&self) -> usize {
        self.forgotten + self.recs.len()
    }

    /// Back to `count` records (a checkpoint's); panics when some of those were forgotten.
    pub fn truncate_to(&mut self, count: usize) {
        let keep = count.checked_sub(self.forgotten).expect("a checkpoint taken before its delay records were forgotten");
        self.recs.truncate(keep);
        self.cursor = self.cursor.min(self.recs.len().saturating_sub(1));
    }

    /// Drop the records that end before `t`, in batches of at least [`FORGET_BATCH`].
    pub fn forget_before(&mut self, t: f64) {
        let cut = self.recs.partition_point(|r| r.t + r.h < t);
        if cut >= FORGET_BATCH {
            self.recs.drain(..cut);
            self.forgotten += cut;
            self.cursor = self.cursor.saturating_sub(cut);
        }
    }
}

/// One RK4 step of length `hh` from `(ta, y)` of `y' = f(t, y)`; the last stage is evaluated at
/// `tb_eval` (the step's end, or just before it where the right-hand side jumps there).
#[inline(always)]
pub(crate) fn step<const N: usize>(mut f: impl FnMut(f64, &Y<N>) -> Y<N>, y: &Y<N>, ta: f64, hh: f64, tb_eval: f64) -> (Y<N>, [Y<N>; 4]) {
    // The stages as a loop: one call site of `f`, which keeps the copies of an inlined
    // right-hand side few (the 2.5D AVX2 build inlines its evaluation; written out as four calls,
    // the copies doubled and pushed parts of the plant out of that build).
    let tm = ta + 0.5 * hh;
    let times = [ta, tm, tm, tb_eval];
    let fractions = [0.5 * hh, 0.5 * hh, hh];
    let mut k = [*y; 4];
    let mut ys = *y;
    for i in 0..4 {
        k[i] = f(times[i], &ys);
        if i < 3 {
            ys = y.axpy(&k[i], fractions[i]);
        }
    }
    (y.rk4(&k, hh), k)
}

/// The fraction of the step `(ta, hh, y, k)` at which a switching function `s(t, q, q')` leaves
/// its mode's side (`on`: positive), on the step's continuous extension (Illinois false position
/// to [`LOCATE_TOL_S`], its trial points kept half the tolerance inside the bracket); returned
/// on the new side.
pub(crate) fn locate<const N: usize>(
    on: bool,
    ta: f64,
    hh: f64,
    y: &Y<N>,
    k: &[Y<N>; 4],
    mut s: impl FnMut(f64, &SVector<f64, N>, &SVector<f64, N>) -> f64,
) -> f64 {
    let rec = Rec::of(ta, hh, y, k);
    // g > 0 on the old side, <= 0 on the new one.
    let mut g = |th: f64| {
        let (p, w) = rec.at(th);
        let v = s(ta + th * hh, &p, &w);
        if on {
            v
        } else {
            -v
        }
    };
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let (mut glo, mut ghi) = (g(lo), g(hi));
    if glo <= 0.0 {
        // Already on the new side at the start (a switch exactly at a step end): switch there.
        return 0.0;
    }
    let mut side = 0i32;
    // The bracket width to reach, as a fraction of the step. A trial point keeps half of it
    // from either end: where false position creeps up on the root from one side, the point
    // just beyond it then lands on the other side and closes the bracket.
    let tol = LOCATE_TOL_S / hh;
    for _ in 0..100 {
        if hi - lo <= tol {
            break;
        }
        let mut x = ((lo * ghi - hi * glo) / (ghi - glo)).clamp(lo + 0.5 * tol, hi - 0.5 * tol);
        if !(x > lo && x < hi) {
            x = 0.5 * (lo + hi);
        }
        let gx = g(x);
        if gx > 0.0 {
            lo = x;
            glo = gx;
            if side == 1 {
                ghi *= 0.5;
            }
            side = 1;
        } else {
            hi = x;
            ghi = gx;
            if side == -1 {
                glo *= 0.5;
            }
            side = -1;
        }
    }
    hi
}

//! Arc-length corridors after ARCGen (Hartlen and Cronin 2022, "Arc-Length Re-Parametrization and
//! Signal Registration to Determine a Characteristic Average and Statistical Response Corridors
//! of Biomechanical Data", Front. Bioeng. Biotechnol. 10:843148). Our own implementation of the
//! published algorithm, checked against the `arcgen-python` package (tests/corridor_arcgen.rs).
//!
//! 1. Each signal (x = time, y = value) is re-parameterised by its normalised arc length in the
//!    plane whose axes are divided by the mean range of the signals (mean of the maxima minus
//!    mean of the minima), and resampled at `resample_points` equally spaced arc lengths.
//! 2. Optionally (`warp_control_points > 0`) the signals are registered: each signal gets a
//!    monotone piecewise-cubic (PCHIP) warp of its arc length through `warp_control_points`
//!    interior control points (bounded to [0.05, 0.95], successive points at least 0.05 apart),
//!    chosen to minimise `1 - mean pairwise correlation (mean of x and y) + mean penalty`, the
//!    penalty of one warp being `warping_penalty * sum_u (u - w(u))^2` over the resampling grid.
//!    The reference minimises with SciPy's SLSQP from the identity warp; we use BFGS with
//!    central-difference gradients from the same start, keeping iterates feasible.
//! 3. The characteristic average is the point-wise mean, and the point-wise standard deviations
//!    (ddof 1) in x and y define one ellipse per point (scaled by `ellipse_k`).
//! 4. The corridor is the outer boundary of the union of the ellipses: the level 1 isoline of
//!    `max_i 1 / ((x - mx_i)^2 / sx_i^2 + (y - my_i)^2 / sy_i^2)` on a `corridor_resolution`^2
//!    grid reaching 1.25 ellipse_k max(s) beyond the average (marching squares with linear
//!    interpolation, saddles resolved by the cell-centre mean). The longest closed contour is
//!    split where the average (extended along its end segments when it ends inside) crosses it:
//!    `inner` is the part on the right of the average's direction of travel (below a curve that
//!    runs forward in time), `outer` the part on its left. Both run from the average's start to
//!    its end and are resampled at `resample_points` equal arc lengths (each axis divided by the
//!    corridor's largest coordinate, as the reference does).
//!
//! Differences from the reference that are deliberate: the contour is split exactly at the
//! crossing points (the reference splits at the grid vertex before each crossing), and the
//! contour is traced by grid-edge identity rather than a 1e-12 coordinate tolerance.

// Negated float comparisons are deliberate: a NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{Error, Result};
use crate::signal::interp_extrapolated;
use serde::Serialize;

/// ARCGen options; [`Default`] gives the reference implementation's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArcgenOptions {
    /// Points of the re-parameterised signals, the average and each corridor (250).
    pub resample_points: usize,
    /// Grid points along each axis for extracting the envelope (250).
    pub corridor_resolution: usize,
    /// Interior warp control points; 0 disables registration (2).
    pub warp_control_points: usize,
    /// Penalty factor of the warps (0.01).
    pub warping_penalty: f64,
    /// Ellipse size in standard deviations (1).
    pub ellipse_k: f64,
    /// Normalise the axes by the mean range before computing arc lengths (true).
    pub normalize: bool,
}

impl Default for ArcgenOptions {
    fn default() -> Self {
        ArcgenOptions { resample_points: 250, corridor_resolution: 250, warp_control_points: 2, warping_penalty: 1e-2, ellipse_k: 1.0, normalize: true }
    }
}

/// Result of [`arcgen`]; every curve is a list of `[x, y]` = `[time_s, value]` points.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArcCorridor {
    /// The characteristic average, `resample_points` points.
    pub average: Vec<[f64; 2]>,
    /// The corridor boundary on the right of the average's direction of travel (below a curve that
    /// runs forward in time), from the average's start to its end, `resample_points` points.
    pub inner: Vec<[f64; 2]>,
    /// The corridor boundary on the left of the average's direction of travel (above a curve that
    /// runs forward in time), from the average's start to its end, `resample_points` points.
    pub outer: Vec<[f64; 2]>,
    /// Standard deviation in x and y at each average point.
    pub stdev: Vec<[f64; 2]>,
    /// Mean pairwise correlation score before registration.
    pub correlation_before: f64,
    /// Mean pairwise correlation score after registration (equal to `correlation_before`
    /// without registration).
    pub correlation_after: f64,
    /// Per signal, the warp control points `[original, warped]` normalised arc lengths,
    /// including (0, 0) and (1, 1). Empty without registration.
    pub warps: Vec<Vec<[f64; 2]>>,
}

/// One signal after arc-length parameterisation.
#[derive(Debug, Clone)]
struct Prepared {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Normalised arc length, strictly increasing from 0 to 1.
    s: Vec<f64>,
}

/// `n` numbers from `a` to `b` as NumPy's `linspace` (the last is exactly `b`).
pub fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![a],
        _ => {
            let step = (b - a) / (n - 1) as f64;
            let mut v: Vec<f64> = (0..n).map(|i| i as f64 * step + a).collect();
            v[n - 1] = b;
            v
        }
    }
}

/// Monotone piecewise cubic Hermite interpolation (Fritsch-Carlson, as SciPy's
/// `PchipInterpolator`).
struct Pchip {
    x: Vec<f64>,
    y: Vec<f64>,
    d: Vec<f64>,
}

impl Pchip {
    fn new(x: &[f64], y: &[f64]) -> Pchip {
        let n = x.len();
        let h: Vec<f64> = (0..n - 1).map(|k| x[k + 1] - x[k]).collect();
        let m: Vec<f64> = (0..n - 1).map(|k| (y[k + 1] - y[k]) / h[k]).collect();
        let mut d = vec![0.0; n];
        if n == 2 {
            d[0] = m[0];
            d[1] = m[0];
        } else {
            for k in 1..n - 1 {
                let (m0, m1) = (m[k - 1], m[k]);
                if m0 == 0.0 || m1 == 0.0 || np_sign(m0) != np_sign(m1) {
                    d[k] = 0.0;
                } else {
                    let w1 = 2.0 * h[k] + h[k - 1];
                    let w2 = h[k] + 2.0 * h[k - 1];
                    d[k] = (w1 + w2) / (w1 / m0 + w2 / m1);
                }
            }
            d[0] = Self::edge(h[0], h[1], m[0], m[1]);
            d[n - 1] = Self::edge(h[n - 2], h[n - 3], m[n - 2], m[n - 3]);
        }
        Pchip { x: x.to_vec(), y: y.to_vec(), d }
    }

    /// One-sided three-point end derivative with the monotonicity limits (SciPy's `_edge_case`).
    fn edge(h0: f64, h1: f64, m0: f64, m1: f64) -> f64 {
        let d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1);
        if np_sign(d) != np_sign(m0) {
            0.0
        } else if np_sign(m0) != np_sign(m1) && d.abs() > 3.0 * m0.abs() {
            3.0 * m0
        } else {
            d
        }
    }

    fn eval(&self, t: f64) -> f64 {
        let n = self.x.len();
        let k = self.x.partition_point(|&v| v <= t).clamp(1, n - 1) - 1;
        let h = self.x[k + 1] - self.x[k];
        let s = (t - self.x[k]) / h;
        let (y0, y1, d0, d1) = (self.y[k], self.y[k + 1], self.d[k], self.d[k + 1]);
        let s2 = s * s;
        let s3 = s2 * s;
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1
    }
}

/// NumPy's `sign`: -1, 0 or 1.
fn np_sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

fn check_signals(signals: &[(&[f64], &[f64])]) -> Result<()> {
    if signals.len() < 2 {
        return Err(Error::Invalid(format!("ARCGen needs at least 2 signals, got {}", signals.len())));
    }
    for (i, (x, y)) in signals.iter().enumerate() {
        if x.len() != y.len() {
            return Err(Error::Invalid(format!("signal {i}: {} times but {} values", x.len(), y.len())));
        }
        if x.len() < 2 {
            return Err(Error::Invalid(format!("signal {i}: needs at least 2 points, got {}", x.len())));
        }
        if let Some(k) = x.iter().chain(y.iter()).position(|v| !v.is_finite()) {
            let k = k % x.len();
            return Err(Error::Invalid(format!("signal {i}: point {k} is not a finite number")));
        }
    }
    Ok(())
}

fn prepare(signals: &[(&[f64], &[f64])], normalize: bool) -> Result<Vec<Prepared>> {
    let ns = signals.len() as f64;
    let (mut sx, mut sy) = (1.0, 1.0);
    if normalize {
        let mean_of = |f: &dyn Fn(&[f64]) -> f64, pick_x: bool| signals.iter().map(|(x, y)| f(if pick_x { x } else { y })).sum::<f64>() / ns;
        let max = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let min = |v: &[f64]| v.iter().cloned().fold(f64::INFINITY, f64::min);
        sx = mean_of(&max, true) - mean_of(&min, true);
        sy = mean_of(&max, false) - mean_of(&min, false);
        if !(sx > 0.0) || !(sy > 0.0) {
            return Err(Error::Invalid(format!("the signals have no mean extent to normalise by (x range {sx}, y range {sy})")));
        }
    }
    let mut out = Vec::with_capacity(signals.len());
    for (i, (x, y)) in signals.iter().enumerate() {
        let n = x.len();
        let mut alen = Vec::with_capacity(n);
        let mut acc = 0.0;
        alen.push(0.0);
        for k in 1..n {
            let dx = x[k - 1] / sx - x[k] / sx;
            let dy = y[k - 1] / sy - y[k] / sy;
            acc += (dx * dx + dy * dy).sqrt();
            alen.push(acc);
        }
        if !(acc > 0.0) {
            return Err(Error::Invalid(format!("signal {i} has zero arc length (all its points coincide)")));
        }
        let mut p = Prepared { x: Vec::with_capacity(n), y: Vec::with_capacity(n), s: Vec::with_capacity(n) };
        for k in 0..n {
            let s = alen[k] / acc;
            // keep the first of points with equal normalised arc length
            if p.s.last().is_some_and(|&last| s <= last) {
                continue;
            }
            p.s.push(s);
            p.x.push(x[k]);
            p.y.push(y[k]);
        }
        if p.s.len() < 2 {
            return Err(Error::Invalid(format!("signal {i} has fewer than 2 distinct points")));
        }
        out.push(p);
    }
    Ok(out)
}

/// Resample a prepared signal at `n` equal normalised arc lengths, through the warp `w` (the
/// warped arc length of each original point) when given.
fn resample(p: &Prepared, warped_s: Option<&[f64]>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let s = warped_s.unwrap_or(&p.s);
    let top = if warped_s.is_some() { 1.0 } else { *p.s.last().unwrap() };
    let q = linspace(0.0, top, n);
    (q.iter().map(|&u| interp_extrapolated(s, &p.x, u)).collect(), q.iter().map(|&u| interp_extrapolated(s, &p.y, u)).collect())
}

/// Pearson correlation of two equal-length vectors.
fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    let (mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        saa += dx * dx;
        sbb += dy * dy;
        sab += dx * dy;
    }
    (sab / (saa * sbb).sqrt()).clamp(-1.0, 1.0)
}

/// Mean pairwise correlation of the x components and of the y components, averaged.
fn correlation_score(xs: &[Vec<f64>], ys: &[Vec<f64>]) -> f64 {
    let n = xs.len();
    let mut cx = 0.0;
    let mut cy = 0.0;
    for i in 0..n {
        for j in i + 1..n {
            cx += pearson(&xs[i], &xs[j]);
            cy += pearson(&ys[i], &ys[j]);
        }
    }
    let pairs = (n * (n - 1) / 2) as f64;
    0.5 * (cx / pairs + cy / pairs)
}

fn mean_std(xs: &[Vec<f64>], ys: &[Vec<f64>], n: usize) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let m = xs.len() as f64;
    let mut avg = Vec::with_capacity(n);
    let mut sd = Vec::with_capacity(n);
    for k in 0..n {
        let mx = xs.iter().map(|v| v[k]).sum::<f64>() / m;
        let my = ys.iter().map(|v| v[k]).sum::<f64>() / m;
        let vx = xs.iter().map(|v| (v[k] - mx).powi(2)).sum::<f64>() / (m - 1.0);
        let vy = ys.iter().map(|v| (v[k] - my).powi(2)).sum::<f64>() / (m - 1.0);
        avg.push([mx, my]);
        sd.push([vx.sqrt(), vy.sqrt()]);
    }
    (avg, sd)
}

/// Warp parameters of all signals: `theta[(sig * 2 + which) * nw + k]`, `which` 0 = warped
/// position, 1 = original position of control point `k`.
struct Registration<'a> {
    prepared: &'a [Prepared],
    nw: usize,
    n: usize,
    penalty: f64,
    grid: Vec<f64>,
}

/// One warped signal as the correlation needs it: per component the deviations from the mean
/// and their sum of squares, as [`pearson`] computes them.
struct Centred {
    dx: Vec<f64>,
    dy: Vec<f64>,
    sxx: f64,
    syy: f64,
}

impl Centred {
    fn of((x, y): (Vec<f64>, Vec<f64>)) -> Centred {
        let centre = |v: Vec<f64>| {
            let n = v.len() as f64;
            let m = v.iter().sum::<f64>() / n;
            let d: Vec<f64> = v.iter().map(|a| a - m).collect();
            let mut s = 0.0;
            for a in &d {
                s += a * a;
            }
            (d, s)
        };
        let (dx, sxx) = centre(x);
        let (dy, syy) = centre(y);
        Centred { dx, dy, sxx, syy }
    }

    /// [`pearson`] of the x and of the y components against `other`'s (the same sums, in order).
    fn pearson(&self, other: &Centred) -> (f64, f64) {
        let cross = |a: &[f64], b: &[f64]| {
            let mut s = 0.0;
            for (x, y) in a.iter().zip(b) {
                s += x * y;
            }
            s
        };
        let rx = (cross(&self.dx, &other.dx) / (self.sxx * other.sxx).sqrt()).clamp(-1.0, 1.0);
        let ry = (cross(&self.dy, &other.dy) / (self.syy * other.syy).sqrt()).clamp(-1.0, 1.0);
        (rx, ry)
    }
}

/// The per-signal and per-pair parts of the registration objective at one point.
struct RegCache {
    penalties: Vec<f64>,
    signals: Vec<Centred>,
    /// `(pearson x, pearson y)` of pair `(i, j)`, `i < j`, at `i * ns + j`.
    pairs: Vec<(f64, f64)>,
}

const WARP_LO: f64 = 0.05;
const WARP_HI: f64 = 0.95;
const WARP_GAP: f64 = 0.05;

impl Registration<'_> {
    fn ctrl(&self, theta: &[f64], sig: usize, which: usize) -> Vec<f64> {
        let base = (sig * 2 + which) * self.nw;
        let mut v = Vec::with_capacity(self.nw + 2);
        v.push(0.0);
        v.extend_from_slice(&theta[base..base + self.nw]);
        v.push(1.0);
        v
    }

    fn feasible(&self, theta: &[f64]) -> bool {
        theta.iter().all(|&v| (WARP_LO..=WARP_HI).contains(&v)) && theta.chunks(self.nw).all(|c| c.windows(2).all(|w| w[0] - w[1] <= -WARP_GAP + 1e-12))
    }

    fn warp_one(&self, theta: &[f64], sig: usize) -> (Vec<f64>, Vec<f64>) {
        let p = &self.prepared[sig];
        let w = Pchip::new(&self.ctrl(theta, sig, 1), &self.ctrl(theta, sig, 0));
        let ws: Vec<f64> = p.s.iter().map(|&s| w.eval(s)).collect();
        resample(p, Some(&ws), self.n)
    }

    fn warped(&self, theta: &[f64]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        (0..self.prepared.len()).map(|i| self.warp_one(theta, i)).unzip()
    }

    fn objective(&self, theta: &[f64]) -> f64 {
        if !self.feasible(theta) {
            return f64::INFINITY;
        }
        let ns = self.prepared.len();
        let mut pen = 0.0;
        for sig in 0..ns {
            pen += self.penalty_one(theta, sig);
        }
        pen = self.penalty * pen / ns as f64;
        let (xs, ys) = self.warped(theta);
        let c = correlation_score(&xs, &ys);
        if !c.is_finite() {
            return f64::INFINITY;
        }
        1.0 - c + pen
    }

    /// `sum_u (u - w(u))^2` of one signal's warp.
    fn penalty_one(&self, theta: &[f64], sig: usize) -> f64 {
        let w = Pchip::new(&self.ctrl(theta, sig, 1), &self.ctrl(theta, sig, 0));
        self.grid.iter().map(|&u| (u - w.eval(u)).powi(2)).sum::<f64>()
    }

    /// Everything [`Self::objective`] computes per signal and per pair at `theta`, kept so that
    /// the objective with one signal's parameters changed needs only that signal and its pairs.
    fn cache(&self, theta: &[f64]) -> RegCache {
        let ns = self.prepared.len();
        let penalties = (0..ns).map(|s| self.penalty_one(theta, s)).collect();
        let signals: Vec<Centred> = (0..ns).map(|s| Centred::of(self.warp_one(theta, s))).collect();
        let mut pairs = vec![(0.0, 0.0); ns * ns];
        for i in 0..ns {
            for j in i + 1..ns {
                pairs[i * ns + j] = signals[i].pearson(&signals[j]);
            }
        }
        RegCache { penalties, signals, pairs }
    }

    /// [`Self::objective`] at `theta`, which differs from the cache's parameters only in those of
    /// signal `sig`: the same numbers in the same order, so the same result to the bit.
    fn objective_changed(&self, cache: &RegCache, theta: &[f64], sig: usize) -> f64 {
        if !self.feasible(theta) {
            return f64::INFINITY;
        }
        let ns = self.prepared.len();
        let mine = self.penalty_one(theta, sig);
        let mut pen = 0.0;
        for s in 0..ns {
            pen += if s == sig { mine } else { cache.penalties[s] };
        }
        pen = self.penalty * pen / ns as f64;
        let changed = Centred::of(self.warp_one(theta, sig));
        let (mut cx, mut cy) = (0.0, 0.0);
        for i in 0..ns {
            for j in i + 1..ns {
                let (px, py) = if i == sig {
                    changed.pearson(&cache.signals[j])
                } else if j == sig {
                    cache.signals[i].pearson(&changed)
                } else {
                    cache.pairs[i * ns + j]
                };
                cx += px;
                cy += py;
            }
        }
        let pairs = (ns * (ns - 1) / 2) as f64;
        let c = 0.5 * (cx / pairs + cy / pairs);
        if !c.is_finite() {
            return f64::INFINITY;
        }
        1.0 - c + pen
    }

    /// Central-difference gradient; one-sided next to the bounds. A coordinate moves one
    /// signal's warp only: each difference recomputes that signal and its pairs (from a cache of
    /// the rest at `theta`), and the coordinates run in parallel (results in order).
    fn gradient(&self, theta: &[f64], f0: f64) -> Vec<f64> {
        use rayon::prelude::*;
        let h = 1e-7;
        let cache = self.cache(theta);
        let per_signal = 2 * self.nw;
        (0..theta.len())
            .into_par_iter()
            .map(|i| {
                let sig = i / per_signal;
                let mut t = theta.to_vec();
                t[i] = theta[i] + h;
                let fp = self.objective_changed(&cache, &t, sig);
                t[i] = theta[i] - h;
                let fm = self.objective_changed(&cache, &t, sig);
                match (fp.is_finite(), fm.is_finite()) {
                    (true, true) => (fp - fm) / (2.0 * h),
                    (true, false) => (fp - f0) / h,
                    (false, true) => (f0 - fm) / h,
                    (false, false) => 0.0,
                }
            })
            .collect()
    }

    /// BFGS from the identity warp with a backtracking (Armijo) line search that rejects
    /// infeasible points.
    fn optimise(&self) -> Vec<f64> {
        let ns = self.prepared.len();
        let nw = self.nw;
        let dim = ns * 2 * nw;
        let mut x: Vec<f64> = (0..dim).map(|i| ((i % nw) + 1) as f64 / (nw + 1) as f64).collect();
        let mut f = self.objective(&x);
        let mut g = self.gradient(&x, f);
        let mut hinv = identity(dim);
        for _iter in 0..200 {
            let gnorm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
            if gnorm < 1e-9 {
                break;
            }
            let mut p: Vec<f64> = (0..dim).map(|i| -(0..dim).map(|j| hinv[i * dim + j] * g[j]).sum::<f64>()).collect();
            let mut slope: f64 = p.iter().zip(&g).map(|(a, b)| a * b).sum();
            if !(slope < 0.0) {
                hinv = identity(dim);
                p = g.iter().map(|v| -v).collect();
                slope = -gnorm * gnorm;
            }
            let mut step = 1.0;
            let mut accepted = None;
            for _ in 0..60 {
                let xn: Vec<f64> = x.iter().zip(&p).map(|(a, b)| a + step * b).collect();
                let fnew = self.objective(&xn);
                if fnew.is_finite() && fnew <= f + 1e-4 * step * slope {
                    accepted = Some((xn, fnew));
                    break;
                }
                step *= 0.5;
            }
            let Some((xn, fnew)) = accepted else { break };
            let gn = self.gradient(&xn, fnew);
            let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
            let yv: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
            let sy: f64 = s.iter().zip(&yv).map(|(a, b)| a * b).sum();
            let df = f - fnew;
            x = xn;
            f = fnew;
            g = gn;
            if sy > 1e-16 {
                bfgs_update(&mut hinv, &s, &yv, sy, dim);
            }
            if df.abs() < 1e-14 {
                break;
            }
        }
        x
    }
}

fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

/// `H <- (I - rho s y^T) H (I - rho y s^T) + rho s s^T`.
fn bfgs_update(h: &mut [f64], s: &[f64], y: &[f64], sy: f64, n: usize) {
    let rho = 1.0 / sy;
    let hy: Vec<f64> = (0..n).map(|i| (0..n).map(|j| h[i * n + j] * y[j]).sum()).collect();
    let yhy: f64 = y.iter().zip(&hy).map(|(a, b)| a * b).sum();
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] += -rho * (hy[i] * s[j] + s[i] * hy[j]) + (rho * rho * yhy + rho) * s[i] * s[j];
        }
    }
}

/// ARCGen characteristic average and corridors of `signals` = (x, y) pairs (time_s, value).
pub fn arcgen(signals: &[(&[f64], &[f64])], options: &ArcgenOptions) -> Result<ArcCorridor> {
    let n = options.resample_points;
    if n < 3 {
        return Err(Error::Invalid(format!("ARCGen needs at least 3 resampling points, got {n}")));
    }
    if options.corridor_resolution < 3 {
        return Err(Error::Invalid(format!("ARCGen needs a corridor grid of at least 3 points, got {}", options.corridor_resolution)));
    }
    if options.warp_control_points >= 15 {
        return Err(Error::Invalid("at most 14 interior warp control points are supported".into()));
    }
    let size_ok = options.ellipse_k.is_finite() && options.ellipse_k > 0.0;
    if !size_ok || !options.warping_penalty.is_finite() {
        return Err(Error::Invalid("ellipse size and warping penalty must be finite, the ellipse size positive".into()));
    }
    check_signals(signals)?;
    let prepared = prepare(signals, options.normalize)?;
    let (xs, ys): (Vec<Vec<f64>>, Vec<Vec<f64>>) = prepared.iter().map(|p| resample(p, None, n)).unzip();
    let correlation_before = correlation_score(&xs, &ys);
    let (xs, ys, correlation_after, warps) = if options.warp_control_points > 0 {
        let reg = Registration { prepared: &prepared, nw: options.warp_control_points, n, penalty: options.warping_penalty, grid: linspace(0.0, 1.0, n) };
        let theta = reg.optimise();
        let (wx, wy) = reg.warped(&theta);
        let after = correlation_score(&wx, &wy);
        let warps = (0..prepared.len()).map(|i| reg.ctrl(&theta, i, 1).into_iter().zip(reg.ctrl(&theta, i, 0)).map(|(a, b)| [a, b]).collect()).collect();
        (wx, wy, after, warps)
    } else {
        (xs, ys, correlation_before, Vec::new())
    };
    let (average, stdev) = mean_std(&xs, &ys, n);
    let (inner, outer) = envelope(&average, &stdev, options)?;
    Ok(ArcCorridor { average, inner, outer, stdev, correlation_before, correlation_after, warps })
}

/// [`arcgen`] of trials with missing samples: the missing samples are left out.
pub fn arcgen_series(series: &[super::corridor::Series], options: &ArcgenOptions) -> Result<ArcCorridor> {
    let owned: Vec<(Vec<f64>, Vec<f64>)> = series.iter().map(|s| s.time_s.iter().zip(&s.values).filter_map(|(t, v)| v.map(|v| (*t, v))).unzip()).collect();
    let refs: Vec<(&[f64], &[f64])> = owned.iter().map(|(t, v)| (t.as_slice(), v.as_slice())).collect();
    arcgen(&refs, options)
}

// ---------------------------------------------------------------------------------------------
// Envelope of the ellipses.

type P2 = [f64; 2];

/// Inner and outer corridors of the ellipses around `avg`.
fn envelope(avg: &[P2], sd: &[P2], options: &ArcgenOptions) -> Result<(Vec<P2>, Vec<P2>)> {
    let k = options.ellipse_k;
    let res = options.corridor_resolution;
    let max_sx = sd.iter().map(|s| s[0]).fold(0.0, f64::max);
    let max_sy = sd.iter().map(|s| s[1]).fold(0.0, f64::max);
    if !(max_sx > 0.0 && max_sy > 0.0) {
        return Err(Error::Invalid("the signals do not vary (zero standard deviation everywhere in x or y): no corridor".into()));
    }
    let scale = 1.25 * k;
    let (min_x, max_x) = avg.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[0]), b.max(p[0])));
    let (min_y, max_y) = avg.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[1]), b.max(p[1])));
    let gx = linspace(min_x - scale * max_sx, max_x + scale * max_sx, res);
    let gy = linspace(min_y - scale * max_sy, max_y + scale * max_sy, res);
    // z[i * res + j] at (gx[j], gy[i])
    let inv: Vec<(f64, f64, f64, f64)> = avg.iter().zip(sd).map(|(a, s)| (a[0], a[1], 1.0 / (s[0] * k).powi(2), 1.0 / (s[1] * k).powi(2))).collect();
    let mut z = vec![0.0f64; res * res];
    for i in 0..res {
        for j in 0..res {
            let (x, y) = (gx[j], gy[i]);
            let mut best = 0.0f64;
            for &(mx, my, ix, iy) in &inv {
                let q = (x - mx).powi(2) * ix + (y - my).powi(2) * iy;
                let v = 1.0 / q;
                if v > best {
                    best = v; // NaN (0 * inf) never wins
                }
            }
            z[i * res + j] = best;
        }
    }
    let contour = longest_contour(&z, &gx, &gy, res)?;
    split_contour(&contour, avg, n_points(options))
}

fn n_points(o: &ArcgenOptions) -> usize {
    o.resample_points
}

/// The longest closed level-1 contour of `z`, counter-clockwise.
fn longest_contour(z: &[f64], gx: &[f64], gy: &[f64], res: usize) -> Result<Vec<P2>> {
    let inside = |i: usize, j: usize| z[i * res + j] > 1.0;
    // Edge ids: horizontal edge (i, j)-(i, j+1) = 2 (i res + j); vertical (i, j)-(i+1, j) = 2 (i res + j) + 1.
    let h_id = |i: usize, j: usize| 2 * (i * res + j);
    let v_id = |i: usize, j: usize| 2 * (i * res + j) + 1;
    let cross = |id: usize| -> P2 {
        let cell = id / 2;
        let (i, j) = (cell / res, cell % res);
        if id.is_multiple_of(2) {
            let (z1, z2) = (z[i * res + j], z[i * res + j + 1]);
            [gx[j] + (gx[j + 1] - gx[j]) * (1.0 - z1) / (z2 - z1), gy[i]]
        } else {
            let (z1, z2) = (z[i * res + j], z[(i + 1) * res + j]);
            [gx[j], gy[i] + (gy[i + 1] - gy[i]) * (1.0 - z1) / (z2 - z1)]
        }
    };
    let mut segs: Vec<[usize; 2]> = Vec::new();
    for i in 0..res - 1 {
        for j in 0..res - 1 {
            // corners: 0 = (i, j) SW, 1 = (i, j+1) SE, 2 = (i+1, j+1) NE, 3 = (i+1, j) NW
            let c = [inside(i, j), inside(i, j + 1), inside(i + 1, j + 1), inside(i + 1, j)];
            // edges: S = h(i, j), E = v(i, j+1), N = h(i+1, j), W = v(i, j)
            let e = [h_id(i, j), v_id(i, j + 1), h_id(i + 1, j), v_id(i, j)];
            let count = c.iter().filter(|&&b| b).count();
            if count == 0 || count == 4 {
                continue;
            }
            // edge k joins corners k and k + 1 (S: SW-SE, E: SE-NE, N: NE-NW, W: NW-SW)
            let crossing: Vec<usize> = (0..4).filter(|&kk| c[kk] != c[(kk + 1) % 4]).collect();
            if crossing.len() == 2 {
                segs.push([e[crossing[0]], e[crossing[1]]]);
            } else {
                // saddle: isolate the corners that differ from the cell centre
                let centre = (z[i * res + j] + z[i * res + j + 1] + z[(i + 1) * res + j + 1] + z[(i + 1) * res + j]) / 4.0;
                let centre_in = centre >= 1.0;
                for corner in 0..4 {
                    if c[corner] != centre_in {
                        // the corner's two edges: the one before it (corner - 1) and its own (corner)
                        segs.push([e[(corner + 3) % 4], e[corner]]);
                    }
                }
            }
        }
    }
    if segs.is_empty() {
        return Err(Error::Invalid("no corridor boundary found on the grid".into()));
    }
    let mut by_edge: std::collections::HashMap<usize, Vec<usize>> = std::collections::HashMap::new();
    for (s, pair) in segs.iter().enumerate() {
        for &e in pair {
            by_edge.entry(e).or_default().push(s);
        }
    }
    let mut used = vec![false; segs.len()];
    let mut best: Option<Vec<usize>> = None;
    let mut best_closed = false;
    for start in 0..segs.len() {
        if used[start] {
            continue;
        }
        used[start] = true;
        // walk forward from segs[start][1]
        let mut chain = vec![segs[start][0], segs[start][1]];
        let mut closed = false;
        loop {
            let last = *chain.last().unwrap();
            let next = by_edge[&last].iter().copied().find(|&s| !used[s]);
            match next {
                Some(s) => {
                    used[s] = true;
                    let other = if segs[s][0] == last { segs[s][1] } else { segs[s][0] };
                    if other == chain[0] {
                        closed = true;
                        break;
                    }
                    chain.push(other);
                }
                None => break,
            }
        }
        if !closed {
            // extend backwards from the first edge
            loop {
                let first = chain[0];
                let next = by_edge[&first].iter().copied().find(|&s| !used[s]);
                match next {
                    Some(s) => {
                        used[s] = true;
                        let other = if segs[s][0] == first { segs[s][1] } else { segs[s][0] };
                        chain.insert(0, other);
                    }
                    None => break,
                }
            }
        }
        if best.as_ref().is_none_or(|b| chain.len() > b.len()) {
            best = Some(chain);
            best_closed = closed;
        }
    }
    let chain = best.unwrap_or_default();
    if !best_closed {
        return Err(Error::Invalid("the corridor boundary is not closed on the grid; the ellipses reach the grid edge".into()));
    }
    let mut pts: Vec<P2> = chain.iter().map(|&e| cross(e)).collect();
    if signed_area(&pts) < 0.0 {
        pts.reverse();
    }
    Ok(pts)
}

/// Shoelace signed area, positive counter-clockwise (y up).
fn signed_area(p: &[P2]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

fn point_in_polygon(poly: &[P2], q: P2) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > q[1]) != (b[1] > q[1]) && q[0] < (b[0] - a[0]) * (q[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Intersection of the line `p + t d` with segment `a b`: `(t, u)` with the point at `a + u (b - a)`.
fn line_seg(p: P2, d: P2, a: P2, b: P2) -> Option<(f64, f64)> {
    let e = [b[0] - a[0], b[1] - a[1]];
    let den = d[0] * e[1] - d[1] * e[0];
    if den == 0.0 {
        return None;
    }
    let w = [a[0] - p[0], a[1] - p[1]];
    let t = (w[0] * e[1] - w[1] * e[0]) / den;
    let u = (w[0] * d[1] - w[1] * d[0]) / den;
    if (0.0..=1.0).contains(&u) {
        Some((t, u))
    } else {
        None
    }
}

/// A position on the closed contour: edge `k` (vertex k to k+1) at fraction `u`.
#[derive(Clone, Copy, Debug)]
struct OnContour {
    k: usize,
    u: f64,
    p: P2,
}

/// The first crossing of the contour by `p + t d` with `t` in `(t_min, t_max]`, smallest `t`.
fn first_hit(contour: &[P2], p: P2, d: P2, t_min: f64, t_max: f64) -> Option<(f64, OnContour)> {
    let n = contour.len();
    let mut best: Option<(f64, OnContour)> = None;
    for k in 0..n {
        let (a, b) = (contour[k], contour[(k + 1) % n]);
        if let Some((t, u)) = line_seg(p, d, a, b) {
            if t > t_min && t <= t_max && best.as_ref().is_none_or(|(bt, _)| t < *bt) {
                let q = [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])];
                best = Some((t, OnContour { k, u, p: q }));
            }
        }
    }
    best
}

/// Where the average (walked from its start when `from_start`, else from its end) leaves the
/// contour: along the extension of its end segment when the end point is inside, else at its
/// first crossing.
fn split_point(contour: &[P2], avg: &[P2], from_start: bool) -> Option<OnContour> {
    let pts: Vec<P2> = if from_start { avg.to_vec() } else { avg.iter().rev().copied().collect() };
    let p0 = pts[0];
    if point_in_polygon(contour, p0) {
        // direction backwards along the first non-degenerate segment
        let q = pts.iter().skip(1).find(|q| q[0] != p0[0] || q[1] != p0[1])?;
        let d = [p0[0] - q[0], p0[1] - q[1]];
        return first_hit(contour, p0, d, 0.0, f64::INFINITY).map(|h| h.1);
    }
    for w in pts.windows(2) {
        let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
        if let Some(h) = first_hit(contour, w[0], d, -1e-12, 1.0) {
            return Some(h.1);
        }
    }
    None
}

/// The contour from `a` to `b` in its (counter-clockwise) order, both ends included.
fn arc_between(contour: &[P2], a: OnContour, b: OnContour) -> Vec<P2> {
    let n = contour.len();
    let mut out = vec![a.p];
    if a.k == b.k && a.u <= b.u {
        out.push(b.p);
        return out;
    }
    let mut v = (a.k + 1) % n;
    loop {
        out.push(contour[v]);
        if v == b.k {
            break;
        }
        v = (v + 1) % n;
    }
    out.push(b.p);
    out
}

/// Resample a polyline at `n` equal arc lengths, each axis divided by its largest coordinate
/// (as the reference does; by 1 when that is 0).
fn resample_polyline(poly: &[P2], n: usize) -> Vec<P2> {
    let mx = poly.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
    let my = poly.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
    let sx = if mx != 0.0 && mx.is_finite() { mx } else { 1.0 };
    let sy = if my != 0.0 && my.is_finite() { my } else { 1.0 };
    let mut s = vec![0.0];
    let mut kept = vec![poly[0]];
    for w in poly.windows(2) {
        let d = (((w[0][0] - w[1][0]) / sx).powi(2) + ((w[0][1] - w[1][1]) / sy).powi(2)).sqrt();
        if d > 0.0 {
            s.push(s.last().unwrap() + d);
            kept.push(w[1]);
        }
    }
    if kept.len() < 2 {
        return vec![poly[0]; n];
    }
    let xs: Vec<f64> = kept.iter().map(|p| p[0]).collect();
    let ys: Vec<f64> = kept.iter().map(|p| p[1]).collect();
    let top = *s.last().unwrap();
    linspace(0.0, top, n).into_iter().map(|u| [interp_extrapolated(&s, &xs, u), interp_extrapolated(&s, &ys, u)]).collect()
}

/// Split the counter-clockwise contour into (inner, outer), both from the average's start to
/// its end.
fn split_contour(contour: &[P2], avg: &[P2], n: usize) -> Result<(Vec<P2>, Vec<P2>)> {
    let no_split = || Error::Invalid("could not find where the average meets the corridor boundary".into());
    let start = split_point(contour, avg, true).ok_or_else(no_split)?;
    let end = split_point(contour, avg, false).ok_or_else(no_split)?;
    // Counter-clockwise from the start: the part on the right of the average's travel.
    let inner = arc_between(contour, start, end);
    let mut outer = arc_between(contour, end, start);
    outer.reverse();
    Ok((resample_polyline(&inner, n), resample_polyline(&outer, n)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pchip_matches_scipy() {
        // scipy.interpolate.PchipInterpolator([0, 0.3, 0.7, 1], [0, 0.4, 0.6, 1])(...)
        let p = Pchip::new(&[0.0, 0.3, 0.7, 1.0], &[0.0, 0.4, 0.6, 1.0]);
        let want = [(0.1, 0.16231680479468094), (0.5, 0.49999999999999994), (0.85, 0.7644832490518331), (1.0, 1.0)];
        for (t, w) in want {
            assert!((p.eval(t) - w).abs() < 1e-12, "{t}: {} vs {w}", p.eval(t));
        }
    }

    #[test]
    fn cached_objective_is_bit_identical() {
        // Five signals; every coordinate moved both ways: the objective from the cache equals the
        // full one to the bit.
        let sigs: Vec<(Vec<f64>, Vec<f64>)> = (0..5)
            .map(|s| {
                let x: Vec<f64> = (0..120).map(|k| k as f64 * 0.01).collect();
                let y = x.iter().map(|t| (1.0 + 0.1 * s as f64) * (-(t - 0.5 - 0.03 * s as f64).powi(2) / 0.05).exp()).collect();
                (x, y)
            })
            .collect();
        let refs: Vec<(&[f64], &[f64])> = sigs.iter().map(|(x, y)| (x.as_slice(), y.as_slice())).collect();
        let prepared = prepare(&refs, true).unwrap();
        let reg = Registration { prepared: &prepared, nw: 2, n: 250, penalty: 1e-2, grid: linspace(0.0, 1.0, 250) };
        let theta: Vec<f64> = (0..20).map(|i| [0.31, 0.68, 0.35, 0.66][i % 4] + 0.001 * i as f64).collect();
        let cache = reg.cache(&theta);
        for i in 0..theta.len() {
            for h in [1e-7, -1e-7, 0.02] {
                let mut t = theta.clone();
                t[i] += h;
                assert_eq!(reg.objective_changed(&cache, &t, i / 4).to_bits(), reg.objective(&t).to_bits(), "coordinate {i}, step {h}");
            }
        }
    }

    #[test]
    fn linspace_ends_exactly() {
        let v = linspace(0.0, 0.3, 7);
        assert_eq!(v[0], 0.0);
        assert_eq!(v[6], 0.3);
    }
}

//! ISO/TS 18571 objective rating of a comparison curve C against a reference curve T.
//!
//! Follows `/work/shared/spec/rating.md` and, where the spec leaves a detail open, the open
//! implementation of the Graz Vehicle Safety Institute (`objective-rating-metrics` 1.3 on PyPI):
//!
//! * Both curves are put on one 10 kHz grid over their common interval by linear interpolation
//!   ([`common_grid_10khz`]): `t_k = a + k * 1e-4 s`, `k = 0 ..= floor((b - a) / 1e-4 + 1e-9)`.
//! * Phase: `N` is the length of the (equal-length) sampled curves; shifts `m = 1 ..= floor(0.2 N)`,
//!   left (C advanced, `T[..N-m]` against `C[m..]`) before right at each `m`; a shift is kept only
//!   when its Pearson correlation (clipped to [-1, 1] like NumPy's `corrcoef`) is strictly greater
//!   than the best so far, starting from the unshifted correlation. A correlation that is not a
//!   number (a constant segment) never wins; when the unshifted one is not a number, no shift is
//!   taken (as in the package, where every comparison with NaN is false).
//! * Magnitude: the Sakoe-Chiba band of the package is `|i - j| <= ceil(0.1 L) - 1`, where `L` is
//!   the length of the shifted curves (the package passes `ceil(0.1 L) - 1` to `dtwalign`, whose
//!   window is `|i - j| <= size`). The warping path is traced back from `(L-1, L-1)`, choosing the
//!   predecessor with the smallest accumulated cost, ties broken in the order vertical `(-1, 0)`,
//!   horizontal `(0, -1)`, diagonal `(-1, -1)` (as `dtwalign`'s `argmin` over the step patterns).
//! * Slope: `np.gradient` (central differences inside, one-sided first-order at the ends), then
//!   the 9-point moving average with the 1, 3, 5, 7 end rules.
//!
//! Deviations from the package (which returns NaN there), chosen so that every score is a number:
//! a relative error `0 / 0` (reference and comparison both zero on the warped path, or both slopes
//! zero everywhere) counts as a perfect match (`e = 0`), and `x / 0` with `x > 0` as `e = inf`
//! (score 0, as the package gives). A reference that is zero everywhere cannot be rated (the
//! corridor widths `0.05 max|T|`, `0.5 max|T|` collapse) and is an error.

// Negated float comparisons are deliberate: a NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{Error, Result};
use crate::signal::{interp_clamped, lerp};
use serde::Serialize;

/// Sampling interval of the rating, 10 kHz.
pub const SAMPLE_INTERVAL_S: f64 = 1e-4;
/// Fewest samples on the common 10 kHz grid that can be rated (the shifted curves must keep at
/// least the 9 points of the slope's moving average: `N - floor(0.2 N) >= 9`).
pub const MIN_SAMPLES: usize = 11;

/// Weight of the corridor score Z in the overall rating.
pub const WEIGHT_CORRIDOR: f64 = 0.4;
/// Weight of the phase score E_P in the overall rating.
pub const WEIGHT_PHASE: f64 = 0.2;
/// Weight of the magnitude score E_M in the overall rating.
pub const WEIGHT_MAGNITUDE: f64 = 0.2;
/// Weight of the slope score E_S in the overall rating.
pub const WEIGHT_SLOPE: f64 = 0.2;

/// Verbal grade of an overall rating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Grade {
    /// Overall rating above 0.94.
    Excellent,
    /// Overall rating above 0.80, up to 0.94.
    Good,
    /// Overall rating above 0.58, up to 0.80.
    Fair,
    /// Overall rating 0.58 or below.
    Poor,
}

impl Grade {
    /// The grade of an overall rating: excellent above 0.94, good above 0.80, fair above 0.58,
    /// poor otherwise (a NaN is poor).
    pub fn from_overall(overall: f64) -> Grade {
        if overall > 0.94 {
            Grade::Excellent
        } else if overall > 0.80 {
            Grade::Good
        } else if overall > 0.58 {
            Grade::Fair
        } else {
            Grade::Poor
        }
    }

    /// The grade's name in lower case (`excellent`, `good`, `fair`, `poor`), as serialised.
    pub fn as_str(self) -> &'static str {
        match self {
            Grade::Excellent => "excellent",
            Grade::Good => "good",
            Grade::Fair => "fair",
            Grade::Poor => "poor",
        }
    }
}

impl std::fmt::Display for Grade {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The four ISO/TS 18571 scores, the overall rating and its grade (all scores in [0, 1]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Iso18571 {
    /// Corridor score Z.
    pub corridor: f64,
    /// Phase score E_P.
    pub phase: f64,
    /// Magnitude score E_M.
    pub magnitude: f64,
    /// Slope score E_S.
    pub slope: f64,
    /// `0.4 Z + 0.2 E_P + 0.2 E_M + 0.2 E_S`.
    pub overall: f64,
    /// Verbal grade of `overall`.
    pub grade: Grade,
    /// Best shift of C against T in samples: positive when C is advanced (left shift, C lags T),
    /// negative when C is delayed (right shift), 0 for none. Not serialised.
    #[serde(skip)]
    pub shift_samples: i64,
    /// Number of 10 kHz samples rated (N). Not serialised.
    #[serde(skip)]
    pub samples: usize,
}

/// The common 10 kHz grid of two time bases: `t_k = a + k * 1e-4`, `a = max(first times)`,
/// `b = min(last times)`, `k = 0 ..= floor((b - a) / 1e-4 + 1e-9)`. Empty when they do not overlap.
pub fn common_grid_10khz(reference_time_s: &[f64], comparison_time_s: &[f64]) -> Vec<f64> {
    let (Some(&r0), Some(&r1), Some(&c0), Some(&c1)) = (reference_time_s.first(), reference_time_s.last(), comparison_time_s.first(), comparison_time_s.last())
    else {
        return Vec::new();
    };
    let a = r0.max(c0);
    let b = r1.min(c1);
    if !(b >= a) {
        return Vec::new();
    }
    let k_max = ((b - a) / SAMPLE_INTERVAL_S + 1e-9).floor() as usize;
    (0..=k_max).map(|k| a + k as f64 * SAMPLE_INTERVAL_S).collect()
}

/// Linear interpolation of `(time_s, values)` at the increasing times `at_s` (like `np.interp`:
/// values outside the range are clamped to the end values). `time_s` must be strictly increasing.
pub fn interp_linear(time_s: &[f64], values: &[f64], at_s: &[f64]) -> Vec<f64> {
    if time_s.is_empty() || values.is_empty() {
        return vec![f64::NAN; at_s.len()];
    }
    // Increasing `at_s` (the 10 kHz grid): the bracketing index only moves forward, found by a
    // walk instead of a search per point; the same interval and formula as `interp_clamped`.
    let n = time_s.len().min(values.len());
    let increasing = at_s.windows(2).all(|w| w[0] <= w[1]);
    if !increasing || n < 2 {
        return at_s.iter().map(|&t| interp_clamped(time_s, values, t)).collect();
    }
    let mut i = 1;
    at_s.iter()
        .map(|&t| {
            if t <= time_s[0] {
                values[0]
            } else if t >= time_s[n - 1] {
                values[n - 1]
            } else {
                // time_s[i - 1] <= t < time_s[i], as partition_point(x <= t) gives
                while time_s[i] <= t {
                    i += 1;
                }
                lerp(time_s[i - 1], time_s[i], values[i - 1], values[i], t)
            }
        })
        .collect()
}

fn check_curve(name: &str, time_s: &[f64], values: &[f64]) -> Result<()> {
    if time_s.len() != values.len() {
        return Err(Error::Invalid(format!("{name} curve: {} times but {} values", time_s.len(), values.len())));
    }
    if time_s.len() < 2 {
        return Err(Error::Invalid(format!("{name} curve: needs at least 2 samples, got {}", time_s.len())));
    }
    for (i, (&t, &y)) in time_s.iter().zip(values).enumerate() {
        if !t.is_finite() {
            return Err(Error::Invalid(format!("{name} curve: time_s[{i}] = {t} is not a finite number")));
        }
        if !y.is_finite() {
            return Err(Error::Invalid(format!("{name} curve: value[{i}] = {y} is not a finite number")));
        }
        if i > 0 && !(t > time_s[i - 1]) {
            return Err(Error::Invalid(format!("{name} curve: time_s must increase strictly, but time_s[{i}] = {t} follows {}", time_s[i - 1])));
        }
    }
    Ok(())
}

/// Rate `comparison` = (time_s, values) against `reference` = (time_s, values): both are
/// interpolated linearly onto the common 10 kHz grid ([`common_grid_10khz`]) and rated by
/// [`rate_sampled`].
///
/// Errors: [`Error::Invalid`] when a curve has fewer than 2 samples, times and values of different
/// lengths, a value or time that is not finite, or times that do not increase strictly; when the
/// curves overlap on fewer than [`MIN_SAMPLES`] grid points; or as [`rate_sampled`].
pub fn rate(reference: (&[f64], &[f64]), comparison: (&[f64], &[f64])) -> Result<Iso18571> {
    check_curve("reference", reference.0, reference.1)?;
    check_curve("comparison", comparison.0, comparison.1)?;
    let grid = common_grid_10khz(reference.0, comparison.0);
    if grid.len() < MIN_SAMPLES {
        return Err(Error::Invalid(format!(
            "the curves overlap on {} samples at 10 kHz (reference {} .. {} s, comparison {} .. {} s); \
             the rating needs at least {MIN_SAMPLES}",
            grid.len(),
            reference.0[0],
            reference.0[reference.0.len() - 1],
            comparison.0[0],
            comparison.0[comparison.0.len() - 1]
        )));
    }
    let t = interp_linear(reference.0, reference.1, &grid);
    let c = interp_linear(comparison.0, comparison.1, &grid);
    rate_sampled(&t, &c)
}

/// Rate `comparison` against `reference`, both already sampled at 10 kHz on the same times.
///
/// Errors: [`Error::Invalid`] when the lengths differ, there are fewer than [`MIN_SAMPLES`]
/// samples, a sample is not finite, or the reference is zero everywhere.
pub fn rate_sampled(reference: &[f64], comparison: &[f64]) -> Result<Iso18571> {
    let n = reference.len();
    if comparison.len() != n {
        return Err(Error::Invalid(format!("reference has {n} samples but comparison has {}; sample both on the same grid", comparison.len())));
    }
    if n < MIN_SAMPLES {
        return Err(Error::Invalid(format!("the rating needs at least {MIN_SAMPLES} samples, got {n}")));
    }
    if let Some(i) = reference.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!("reference sample {i} is not a finite number")));
    }
    if let Some(i) = comparison.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!("comparison sample {i} is not a finite number")));
    }
    if reference.iter().all(|&v| v == 0.0) {
        return Err(Error::Invalid("the reference curve is zero everywhere; ISO/TS 18571 scales its corridors by max |T| and cannot rate it".into()));
    }
    let corridor = corridor_score(reference, comparison);
    let shift = best_shift(reference, comparison);
    let phase = phase_score(shift.unsigned_abs() as usize, n);
    let (t_s, c_s) = shifted(reference, comparison, shift);
    let magnitude = magnitude_score(t_s, c_s);
    let slope = slope_score(t_s, c_s);
    let overall = WEIGHT_CORRIDOR * corridor + WEIGHT_PHASE * phase + WEIGHT_MAGNITUDE * magnitude + WEIGHT_SLOPE * slope;
    Ok(Iso18571 { corridor, phase, magnitude, slope, overall, grade: Grade::from_overall(overall), shift_samples: shift, samples: n })
}

/// Corridor score Z of equally sampled curves (spec step 1). NaN when max |T| = 0 and some
/// difference is 0 (use [`rate_sampled`], which rejects an all-zero reference).
pub fn corridor_score(reference: &[f64], comparison: &[f64]) -> f64 {
    let t_norm = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let d_i = 0.05 * t_norm;
    let d_o = 0.5 * t_norm;
    let mut sum = 0.0;
    for (t, c) in reference.iter().zip(comparison) {
        let d = (t - c).abs();
        sum += if d < d_i {
            1.0
        } else if d > d_o {
            0.0
        } else {
            let r = (d_o - d) / (d_o - d_i);
            r * r
        };
    }
    sum / reference.len() as f64
}

/// Pearson correlation of the equally long `x` and `y`, clipped to [-1, 1]; NaN when either is
/// constant.
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    if n == 0 {
        return f64::NAN;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    pearson_centred(&x[..n], &y[..n], mx, my)
}

/// Pearson correlation given the means, in one pass with four interleaved accumulators.
fn pearson_centred(x: &[f64], y: &[f64], mx: f64, my: f64) -> f64 {
    let mut sxx = [0.0f64; 4];
    let mut syy = [0.0f64; 4];
    let mut sxy = [0.0f64; 4];
    let xc = x.chunks_exact(4);
    let yc = y.chunks_exact(4);
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for k in 0..4 {
            let (da, db) = (a[k] - mx, b[k] - my);
            sxx[k] += da * da;
            syy[k] += db * db;
            sxy[k] += da * db;
        }
    }
    for (k, (a, b)) in xr.iter().zip(yr).enumerate() {
        let (da, db) = (a - mx, b - my);
        sxx[k] += da * da;
        syy[k] += db * db;
        sxy[k] += da * db;
    }
    let sum4 = |v: [f64; 4]| (v[0] + v[1]) + (v[2] + v[3]);
    let r = sum4(sxy) / sum4(sxx).sqrt() / sum4(syy).sqrt();
    if r.is_nan() {
        r
    } else {
        r.clamp(-1.0, 1.0)
    }
}

/// Best shift of the phase search (spec step 2): positive `m` = left shift (`T[..N-m]` against
/// `C[m..]`), negative = right shift (`T[m..]` against `C[..N-m]`), 0 = none.
///
/// Exactly the shift of the sequential search with [`pearson`]'s arithmetic on every overlap
/// (the first shift, in the order 0, +1, -1, +2, -2, ..., whose correlation is the largest
/// number), found without computing every overlap that way: every shift's correlation is first
/// computed from sums (prefix sums of the globally centred curves, and every lagged dot product
/// from one FFT), with a bound on how far that can be from the sequential search's own number; only the
/// shifts that can be within the bounds of the best are then computed exactly, in order.
pub fn best_shift(reference: &[f64], comparison: &[f64]) -> i64 {
    let n = reference.len().min(comparison.len());
    let (t, c) = (&reference[..n], &comparison[..n]);
    if n == 0 {
        return 0;
    }
    // Prefix sums of the raw curves give the means of every overlap (as the exact search uses).
    let prefix = |v: &[f64]| {
        let mut p = Vec::with_capacity(v.len() + 1);
        let mut acc = 0.0;
        p.push(0.0);
        for x in v {
            acc += x;
            p.push(acc);
        }
        p
    };
    let (pt, pc) = (prefix(t), prefix(c));
    let mean = |p: &[f64], a: usize, b: usize| (p[b] - p[a]) / (b - a) as f64;
    let exact = |ta: usize, ca: usize, len: usize| pearson_centred(&t[ta..ta + len], &c[ca..ca + len], mean(&pt, ta, ta + len), mean(&pc, ca, ca + len));
    let max_m = ((n as f64 * 0.2).floor() as usize).min(n.saturating_sub(2));
    // (ta, ca, len, shift) in the search's order.
    let order = |s: usize| -> (usize, usize, usize, i64) {
        if s == 0 {
            (0, 0, n, 0)
        } else {
            let m = s.div_ceil(2);
            if s % 2 == 1 {
                (0, m, n - m, m as i64)
            } else {
                (m, 0, n - m, -(m as i64))
            }
        }
    };
    let count = 1 + 2 * max_m;
    let r0 = exact(0, 0, n);
    if r0.is_nan() || max_m == 0 {
        return 0;
    }
    let bounds = approximate_correlations(t, c, max_m);
    // The best lower end of the approximations; every shift whose upper end is below it cannot be
    // the maximum.
    let lower = bounds.iter().filter(|b| b.0.is_finite() && b.1.is_finite()).map(|b| b.0 - b.1).fold(r0, f64::max);
    let mut best = r0;
    let mut shift = 0i64;
    for (s, &(r, e)) in bounds.iter().enumerate().take(count).skip(1) {
        if r.is_finite() && e.is_finite() && r + e < lower {
            continue;
        }
        let (ta, ca, len, sh) = order(s);
        let v = exact(ta, ca, len);
        if v > best {
            best = v;
            shift = sh;
        }
    }
    shift
}

/// For every shift of the phase search, in its order (0, +1, -1, +2, ...), an approximation of
/// the exact search's correlation and a bound on their difference (non-finite when the sums do
/// not allow one).
fn approximate_correlations(t: &[f64], c: &[f64], max_m: usize) -> Vec<(f64, f64)> {
    let n = t.len();
    let mt = t.iter().sum::<f64>() / n as f64;
    let mc = c.iter().sum::<f64>() / n as f64;
    let tc: Vec<f64> = t.iter().map(|v| v - mt).collect();
    let cc: Vec<f64> = c.iter().map(|v| v - mc).collect();
    let prefix2 = |v: &[f64]| {
        let mut p = Vec::with_capacity(v.len() + 1);
        let (mut a, mut b) = (0.0, 0.0);
        p.push((0.0, 0.0));
        for x in v {
            a += x;
            b += x * x;
            p.push((a, b));
        }
        p
    };
    let (pt, pc) = (prefix2(&tc), prefix2(&cc));
    let (ptt, pcc) = (pt[n].1, pc[n].1);
    let raw_t = t.iter().map(|v| v * v).sum::<f64>().sqrt();
    let raw_c = c.iter().map(|v| v * v).sum::<f64>().sqrt();
    // Rounding of a sum of n terms: at most n eps times the sum of their magnitudes; 8 for safety.
    let gamma = 8.0 * (n as f64 + 8.0) * f64::EPSILON;
    // Every lagged dot product at once by FFT: lagged[m] = sum_i tc[i] cc[i + m] (left shift m),
    // lagged[size - m] = sum_i tc[i + m] cc[i] (right shift m); zero padding to size >= 2 n makes
    // the circular correlation the linear one.
    let size = (2 * n).next_power_of_two();
    let lagged = cross_correlation(&tc, &cc, size);
    let one = |ta: usize, ca: usize, len: usize| -> (f64, f64) {
        let l = len as f64;
        let (st, stt) = (pt[ta + len].0 - pt[ta].0, pt[ta + len].1 - pt[ta].1);
        let (sc, scc) = (pc[ca + len].0 - pc[ca].0, pc[ca + len].1 - pc[ca].1);
        let stc = if ta == 0 { lagged[ca] } else { lagged[size - ta] };
        let sxx = stt - st * st / l;
        let syy = scc - sc * sc / l;
        let sxy = stc - st * sc / l;
        if !(sxx > 0.0 && syy > 0.0) {
            return (f64::NAN, f64::NAN);
        }
        let s = (sxx * syy).sqrt();
        let r = sxy / s;
        // the FFT's rounding: a few eps log2(size) times the norms' product, well inside 3 n eps.
        let e_xy = (stt * scc).sqrt() + 3.0 * (ptt * pcc).sqrt();
        let e_sq = 5.0 * (ptt / sxx + pcc / syy);
        let e_raw = raw_t / sxx.sqrt() + raw_c / syy.sqrt();
        let e = gamma * (e_xy / s + (r.abs() + 1.0) * e_sq + e_raw) + 4.0 * f64::EPSILON;
        (r.clamp(-1.0, 1.0), e)
    };
    let mut out = Vec::with_capacity(1 + 2 * max_m);
    out.push(one(0, 0, n));
    for m in 1..=max_m {
        out.push(one(0, m, n - m));
        out.push(one(m, 0, n - m));
    }
    out
}

/// `r[m] = sum_i a[i] b[(i + m) mod size]` for `a`, `b` zero-padded to `size` (a power of two),
/// by FFT: `r = IFFT(conj(FFT a) FFT b) / size`.
fn cross_correlation(a: &[f64], b: &[f64], size: usize) -> Vec<f64> {
    use rustfft::num_complex::Complex64;
    let mut planner = rustfft::FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(size);
    let inv = planner.plan_fft_inverse(size);
    // Both real signals in one complex transform: z = a + i b, A = (Z + conj Z(-k)) / 2,
    // B = (Z - conj Z(-k)) / (2 i).
    let mut z: Vec<Complex64> = (0..size).map(|k| Complex64::new(a.get(k).copied().unwrap_or(0.0), b.get(k).copied().unwrap_or(0.0))).collect();
    fwd.process(&mut z);
    let mut prod = vec![Complex64::new(0.0, 0.0); size];
    for k in 0..size {
        let zk = z[k];
        let zm = z[(size - k) % size].conj();
        let fa = (zk + zm) * 0.5;
        let fb = (zk - zm) * Complex64::new(0.0, -0.5);
        prod[k] = fa.conj() * fb;
    }
    inv.process(&mut prod);
    let scale = 1.0 / size as f64;
    prod.iter().map(|v| v.re * scale).collect()
}

/// The shifted, truncated (reference, comparison) pair of a [`best_shift`] result.
pub fn shifted<'a>(reference: &'a [f64], comparison: &'a [f64], shift: i64) -> (&'a [f64], &'a [f64]) {
    let n = reference.len().min(comparison.len());
    let m = (shift.unsigned_abs() as usize).min(n);
    if shift >= 0 {
        (&reference[..n - m], &comparison[m..n])
    } else {
        (&reference[m..n], &comparison[..n - m])
    }
}

/// Phase score E_P of a best shift of `shift_samples` (absolute) on `n` samples.
pub fn phase_score(shift_samples: usize, n: usize) -> f64 {
    let limit = n as f64 * 0.2;
    if shift_samples == 0 {
        1.0
    } else if shift_samples as f64 >= limit {
        0.0
    } else {
        (limit - shift_samples as f64) / limit
    }
}

fn relative_error(num: f64, den: f64) -> f64 {
    if den == 0.0 {
        if num == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    } else {
        num / den
    }
}

/// Half-width of the DTW band for curves of `len` samples: `ceil(0.1 len) - 1` (cells with
/// `|i - j| <= ` this are allowed).
pub fn dtw_band(len: usize) -> usize {
    ((0.1 * len as f64).ceil() as usize).saturating_sub(1)
}

/// L1 norms `(||C_w - T_w||_1, ||T_w||_1)` over the DTW-warped shifted curves (spec step 3).
///
/// The accumulated cost is computed along anti-diagonals `d = i + j` of the band (every cell of
/// one anti-diagonal depends only on the two before it, so a diagonal is one vectorisable loop),
/// keeping three diagonals and one byte per cell for the traceback; the byte buffer is kept per
/// thread and reused. Every cell does the same operations in the same order as a row-by-row
/// recurrence (vertical, then horizontal, then diagonal predecessor, strict `<`), so the path and
/// the norms are bit-identical to it.
pub fn dtw_norms(reference: &[f64], comparison: &[f64]) -> (f64, f64) {
    let len = reference.len().min(comparison.len());
    if len == 0 {
        return (0.0, 0.0);
    }
    let (t, c) = (&reference[..len], &comparison[..len]);
    let w = dtw_band(len).min(len - 1);
    DTW_DIRS.with(|buf| {
        let mut dirs = buf.borrow_mut();
        let (num, den) = dtw_with(t, c, w, &mut dirs);
        if dirs.len() > DTW_KEEP_BYTES {
            *dirs = Vec::new();
        }
        (num, den)
    })
}

/// Largest traceback buffer kept per thread between ratings (a 2 s curve at 10 kHz needs 80 MB).
const DTW_KEEP_BYTES: usize = 128 << 20;

thread_local! {
    static DTW_DIRS: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Cell `(i, j)` (comparison index i, reference index j, `|j - i| <= w`) on anti-diagonal
/// `d = i + j` at band offset `k = j - i + w`; the cells of a diagonal have `k` of one parity
/// `p = (d + w) mod 2` and are stored at `q = (k - p) / 2` (0 ..= w - p), so that along a
/// diagonal `j = h - w + p + q`, `i = h - q` with `h = (d + w - p) / 2`.
#[inline]
fn dtw_slot(i: usize, j: usize, w: usize) -> (usize, usize) {
    let d = i + j;
    let k = j + w - i;
    (d, (k - ((d + w) & 1)) / 2)
}

fn dtw_with(t: &[f64], c: &[f64], w: usize, dirs: &mut Vec<u8>) -> (f64, f64) {
    let len = t.len();
    let stride = w + 1;
    let n_diag = 2 * len - 1;
    if dirs.len() < n_diag * stride {
        dirs.resize(n_diag * stride, 0);
    }
    // The comparison reversed: along a diagonal i falls as j rises.
    let crev: Vec<f64> = c.iter().rev().copied().collect();
    // Three diagonals (d - 2, d - 1, d), each at positions q + 1 (position 0 and everything past
    // the cells of the diagonal hold infinity: outside the band or the matrix).
    let size = w + 3;
    let mut d2 = vec![f64::INFINITY; size];
    let mut d1 = vec![f64::INFINITY; size];
    let mut d0 = vec![f64::INFINITY; size];
    for d in 0..n_diag {
        let p = (d + w) & 1;
        let h = (d + w - p) / 2;
        // valid q: i = h - q in [0, len - 1], j = h - w + p + q in [0, len - 1], q in [0, w - p]
        let q_lo = h.saturating_sub(len - 1).max((w - p).saturating_sub(h));
        let q_hi = h.min(w - p).min((len - 1 + w - p).saturating_sub(h));
        // Only the positions outside this diagonal's cells need resetting (the rest is written).
        let (a, b) = if q_lo <= q_hi { (q_lo + 1, q_hi + 2) } else { (size, size) };
        d0[..a].iter_mut().for_each(|v| *v = f64::INFINITY);
        d0[b..].iter_mut().for_each(|v| *v = f64::INFINITY);
        if q_lo <= q_hi {
            let n = q_hi - q_lo + 1;
            let j0 = h + p + q_lo - w;
            let i0 = h - q_lo; // i of the first cell; crev index len - 1 - i rises with q
            let tj = &t[j0..j0 + n];
            let ci = &crev[len - 1 - i0..len - 1 - i0 + n];
            // vertical (i - 1, j) is at q + p of diagonal d - 1, horizontal (i, j - 1) at
            // q + p - 1, diagonal (i - 1, j - 1) at q of diagonal d - 2 (positions one further).
            let vs = &d1[q_lo + p + 1..q_lo + p + 1 + n];
            let hs = &d1[q_lo + p..q_lo + p + n];
            let gs = &d2[q_lo + 1..q_lo + 1 + n];
            let out = &mut d0[q_lo + 1..q_lo + 1 + n];
            let dr = &mut dirs[d * stride + q_lo..d * stride + q_lo + n];
            for q in 0..n {
                let diff = ci[q] - tj[q];
                let x = diff * diff;
                let mut best = vs[q];
                let mut dir = 0u8;
                let hv = hs[q];
                if hv < best {
                    best = hv;
                    dir = 1;
                }
                let g = gs[q];
                if g < best {
                    best = g;
                    dir = 2;
                }
                out[q] = best + x;
                dr[q] = dir;
            }
            if d == 0 {
                // (0, 0): the start of every path.
                let diff = c[0] - t[0];
                d0[q_lo + 1] = diff * diff;
            }
        }
        std::mem::swap(&mut d2, &mut d1);
        std::mem::swap(&mut d1, &mut d0);
    }
    let (mut i, mut j) = (len - 1, len - 1);
    let (mut num, mut den) = (0.0, 0.0);
    loop {
        num += (c[i] - t[j]).abs();
        den += t[j].abs();
        if i == 0 && j == 0 {
            break;
        }
        let (d, q) = dtw_slot(i, j, w);
        match dirs[d * stride + q] {
            0 => i -= 1,
            1 => j -= 1,
            _ => {
                i -= 1;
                j -= 1;
            }
        }
    }
    (num, den)
}

/// Magnitude score E_M of the shifted curves (spec step 3).
pub fn magnitude_score(reference: &[f64], comparison: &[f64]) -> f64 {
    let (num, den) = dtw_norms(reference, comparison);
    let e = relative_error(num, den);
    if e == 0.0 {
        1.0
    } else if e > 0.5 {
        0.0
    } else {
        (0.5 - e) / 0.5
    }
}

/// Derivative as `np.gradient(values, dt)`: central differences inside, one-sided at the ends.
pub fn gradient(values: &[f64], dt_s: f64) -> Vec<f64> {
    let n = values.len();
    let mut d = vec![0.0; n];
    if n < 2 {
        return d;
    }
    d[0] = (values[1] - values[0]) / dt_s;
    d[n - 1] = (values[n - 1] - values[n - 2]) / dt_s;
    for i in 1..n - 1 {
        d[i] = (values[i + 1] - values[i - 1]) / (2.0 * dt_s);
    }
    d
}

/// 9-point moving average with the ISO end rules: the first / last four points are the means of
/// the first / last 1, 3, 5 and 7 values. Inputs shorter than 9 are returned unchanged.
pub fn smooth9(d: &[f64]) -> Vec<f64> {
    let n = d.len();
    if n < 9 {
        return d.to_vec();
    }
    let mut s = vec![0.0; n];
    for (idx, nr) in [1usize, 3, 5, 7].into_iter().enumerate() {
        s[idx] = d[..nr].iter().sum::<f64>() / nr as f64;
        s[n - 1 - idx] = d[n - nr..].iter().sum::<f64>() / nr as f64;
    }
    for i in 4..n - 4 {
        s[i] = d[i - 4..=i + 4].iter().sum::<f64>() / 9.0;
    }
    s
}

/// Slope score E_S of the shifted curves (spec step 4).
pub fn slope_score(reference: &[f64], comparison: &[f64]) -> f64 {
    let dt = smooth9(&gradient(reference, SAMPLE_INTERVAL_S));
    let dc = smooth9(&gradient(comparison, SAMPLE_INTERVAL_S));
    let num: f64 = dc.iter().zip(&dt).map(|(a, b)| (a - b).abs()).sum();
    let den: f64 = dt.iter().map(|v| v.abs()).sum();
    let e = relative_error(num, den);
    if e <= 0.0 {
        1.0
    } else if e >= 2.0 {
        0.0
    } else {
        (2.0 - e) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sequential phase search as it was before the FFT (every overlap computed with
    /// `pearson_centred`): the reference of [`best_shift`].
    pub fn best_shift_reference(reference: &[f64], comparison: &[f64]) -> i64 {
        let n = reference.len().min(comparison.len());
        let (t, c) = (&reference[..n], &comparison[..n]);
        // Prefix sums give the means of every overlap in O(1).
        let prefix = |v: &[f64]| {
            let mut p = Vec::with_capacity(v.len() + 1);
            let mut acc = 0.0;
            p.push(0.0);
            for x in v {
                acc += x;
                p.push(acc);
            }
            p
        };
        let (pt, pc) = (prefix(t), prefix(c));
        let mean = |p: &[f64], a: usize, b: usize| (p[b] - p[a]) / (b - a) as f64;
        let corr = |ta: usize, ca: usize, len: usize| pearson_centred(&t[ta..ta + len], &c[ca..ca + len], mean(&pt, ta, ta + len), mean(&pc, ca, ca + len));
        let max_m = (n as f64 * 0.2).floor() as usize;
        let mut best = corr(0, 0, n);
        let mut shift = 0i64;
        for m in 1..=max_m.min(n.saturating_sub(2)) {
            let left = corr(0, m, n - m);
            if left > best {
                best = left;
                shift = m as i64;
            }
            let right = corr(m, 0, n - m);
            if right > best {
                best = right;
                shift = -(m as i64);
            }
        }
        shift
    }

    /// The row-by-row DTW as it was before the anti-diagonals: the reference of [`dtw_norms`].
    pub fn dtw_norms_rows(reference: &[f64], comparison: &[f64]) -> (f64, f64) {
        let len = reference.len().min(comparison.len());
        if len == 0 {
            return (0.0, 0.0);
        }
        let (t, c) = (&reference[..len], &comparison[..len]);
        let w = dtw_band(len).min(len - 1);
        let width = 2 * w + 1;
        // Row i (comparison index) holds columns j = i - w ..= i + w at offsets k = j + w - i, stored
        // at index k + 1 of the rolling rows (index 0 and width + 1 stay infinite), so that cells
        // outside the band or the matrix read as infinite without tests.
        // dirs: 0 = vertical (i-1, j), 1 = horizontal (i, j-1), 2 = diagonal (i-1, j-1).
        let mut dirs = vec![0u8; len * width];
        let mut prev = vec![f64::INFINITY; width + 2];
        let mut cur = vec![f64::INFINITY; width + 2];
        for i in 0..len {
            let j_lo = i.saturating_sub(w);
            let j_hi = (i + w).min(len - 1);
            let (k_lo, k_hi) = (j_lo + w - i, j_hi + w - i);
            cur[..=k_lo].iter_mut().for_each(|v| *v = f64::INFINITY);
            cur[k_hi + 2..].iter_mut().for_each(|v| *v = f64::INFINITY);
            let ci = c[i];
            let row = &mut dirs[i * width..(i + 1) * width];
            let tj = &t[j_lo..=j_hi];
            for (idx, &tv) in tj.iter().enumerate() {
                let k = k_lo + idx;
                let d = ci - tv;
                let x = d * d;
                // vertical (i-1, j) is offset k + 1 of the previous row, diagonal (i-1, j-1) offset k,
                // horizontal (i, j-1) offset k - 1 of this row; each stored one further on. Ties go
                // to vertical, then horizontal, then diagonal (dtwalign's argmin order).
                let mut best = prev[k + 2];
                let mut dir = 0u8;
                let h = cur[k];
                if h < best {
                    best = h;
                    dir = 1;
                }
                let g = prev[k + 1];
                if g < best {
                    best = g;
                    dir = 2;
                }
                cur[k + 1] = if i == 0 && k == w { x } else { best + x };
                row[k] = dir;
            }
            std::mem::swap(&mut prev, &mut cur);
        }
        let (mut i, mut j) = (len - 1, len - 1);
        let (mut num, mut den) = (0.0, 0.0);
        loop {
            num += (c[i] - t[j]).abs();
            den += t[j].abs();
            if i == 0 && j == 0 {
                break;
            }
            let k = j + w - i;
            match dirs[i * width + k] {
                0 => i -= 1,
                1 => j -= 1,
                _ => {
                    i -= 1;
                    j -= 1;
                }
            }
        }
        (num, den)
    }

    fn curve(kind: u8, n: usize, a: f64, b: f64, seed: u64) -> Vec<f64> {
        let mut s = seed | 1;
        let mut noise = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..n)
            .map(|k| {
                let x = k as f64 / n as f64;
                match kind % 6 {
                    0 => a * (-((x - 0.4 - 0.1 * b) / 0.15).powi(2)).exp() + 0.05 * a * noise(),
                    1 => a * x + b, // a ramp: every shift correlates perfectly
                    2 => {
                        if x < 0.5 {
                            a
                        } else {
                            b
                        }
                    } // a step: ties and constant overlaps
                    3 => (a * 20.0 * x).sin() * b + 3.0, // periodic: several equal maxima
                    4 => ((a * 1e3 * x).round() / 1e3) + b, // quantised
                    _ => a * noise() + b * 100.0, // noise on a large offset
                }
            })
            .collect()
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 160, ..Default::default() })]
        #[test]
        fn fast_phase_and_dtw_are_bit_identical(n in 11usize..1500, kt in 0u8..6, kc in 0u8..6, a in -5.0f64..5.0, b in -3.0f64..3.0, seed in 1u64..u64::MAX) {
            let t = curve(kt, n, a, b, seed);
            let c = curve(kc, n, 0.9 * a + 0.1, b - 0.2, seed.rotate_left(7));
            proptest::prop_assert_eq!(best_shift(&t, &c), best_shift_reference(&t, &c));
            proptest::prop_assert_eq!(best_shift(&t, &t), best_shift_reference(&t, &t));
            let (x, y) = dtw_norms(&t, &c);
            let (u, v) = dtw_norms_rows(&t, &c);
            proptest::prop_assert_eq!((x.to_bits(), y.to_bits()), (u.to_bits(), v.to_bits()));
        }

        #[test]
        fn resampling_walk_equals_search(n in 2usize..200, step in 0.0007f64..0.013, from in -0.05f64..0.05, seed in 1u64..u64::MAX) {
            let ts: Vec<f64> = (0..n).map(|k| k as f64 * step + (k * k) as f64 * 1e-6).collect();
            let vs = curve(0, n, 3.0, 0.1, seed);
            let grid: Vec<f64> = (0..(n as f64 * step / 1e-4) as usize + 300).map(|k| from + k as f64 * 1e-4).collect();
            let fast = interp_linear(&ts, &vs, &grid);
            for (g, f) in grid.iter().zip(&fast) {
                proptest::prop_assert_eq!(f.to_bits(), interp_clamped(&ts, &vs, *g).to_bits());
            }
        }
    }

    #[test]
    fn fast_paths_are_bit_identical_at_10khz() {
        // A 1 s pair at 10 kHz, as the report rates (the band is 1000 samples wide).
        for (n, seed) in [(10_001usize, 3u64), (4_321, 5), (12, 7)] {
            let t = curve(0, n, 12.0, 0.3, seed);
            let c = curve(0, n, 11.0, 0.6, seed + 1);
            assert_eq!(best_shift(&t, &c), best_shift_reference(&t, &c));
            let s = best_shift(&t, &c);
            let (ts, cs) = shifted(&t, &c, s);
            let (x, y) = dtw_norms(ts, cs);
            let (u, v) = dtw_norms_rows(ts, cs);
            assert_eq!((x.to_bits(), y.to_bits()), (u.to_bits(), v.to_bits()));
        }
    }

    #[test]
    fn identical_curves_are_excellent() {
        let t: Vec<f64> = (0..2000).map(|i| (i as f64 * 0.003).sin()).collect();
        let r = rate_sampled(&t, &t).unwrap();
        assert_eq!((r.corridor, r.phase, r.magnitude, r.slope, r.overall), (1.0, 1.0, 1.0, 1.0, 1.0));
        assert_eq!(r.grade, Grade::Excellent);
    }

    #[test]
    fn smoothing_end_rules() {
        let d: Vec<f64> = (0..12).map(|i| (i * i) as f64).collect();
        let s = smooth9(&d);
        assert_eq!(s[0], 0.0);
        assert_eq!(s[1], (0.0 + 1.0 + 4.0) / 3.0);
        assert_eq!(s[3], (0..7).map(|i| (i * i) as f64).sum::<f64>() / 7.0);
        assert_eq!(s[4], (0..9).map(|i| (i * i) as f64).sum::<f64>() / 9.0);
        assert_eq!(s[11], 121.0);
        assert_eq!(s[10], (100.0 + 81.0 + 121.0) / 3.0);
    }

    #[test]
    fn band_matches_package() {
        // The package passes ceil(0.1 L) - 1 to dtwalign, whose window is |i - j| <= size.
        assert_eq!(dtw_band(30), 2);
        assert_eq!(dtw_band(25), 2);
        assert_eq!(dtw_band(7), 0);
        assert_eq!(dtw_band(10000), 999);
    }

    #[test]
    fn grades() {
        assert_eq!(Grade::from_overall(0.94), Grade::Good);
        assert_eq!(Grade::from_overall(0.9400001), Grade::Excellent);
        assert_eq!(Grade::from_overall(0.80), Grade::Fair);
        assert_eq!(Grade::from_overall(0.58), Grade::Poor);
        assert_eq!(serde_json::to_string(&Grade::Excellent).unwrap(), "\"excellent\"");
    }

    #[test]
    fn rejects_bad_input() {
        assert!(rate_sampled(&[0.0; 20], &[1.0; 20]).is_err());
        assert!(rate_sampled(&[1.0; 5], &[1.0; 5]).is_err());
        assert!(rate_sampled(&[1.0; 20], &[1.0; 19]).is_err());
        let t = [0.0, 0.001, 0.001, 0.003];
        assert!(rate((&t, &[1.0; 4]), (&t, &[1.0; 4])).is_err());
        let t = [0.0, 0.01];
        let u = [0.02, 0.03];
        assert!(rate((&t, &[1.0, 2.0]), (&u, &[1.0, 2.0])).is_err());
    }

    #[test]
    fn constant_curves_rate_as_numbers() {
        let r = rate_sampled(&[2.0; 50], &[2.0; 50]).unwrap();
        assert_eq!(r.overall, 1.0);
        let r = rate_sampled(&[2.0; 50], &[2.5; 50]).unwrap();
        assert!(r.overall.is_finite());
        assert_eq!(r.slope, 1.0); // both slopes zero: 0 / 0 counts as a match
    }
}

//! The base model after perception, in closed form: with a perfect internal model and
//! `perceived` feedforward every segment's error `e = phi - phi_d` obeys
//! `e'' + kd e' + kp e = 0` from `tp` on (`../shared/spec/model.md`). This module is the one
//! place that evaluates it: the exact 2x2 transition matrix ([`transition`]) and the recurrence
//! over output times ([`sweep`], and [`sweep_lanes`] for several gain pairs at once; [`sse_lanes`] and
//! [`gn_sums`] sum squared differences to data inside the recurrence). Both the
//! simulator's fast path ([`super::run_fast`]) and the fit's profile use it.

/// Closed-form solution of `e'' + kd e' + kp e = 0` at time `tau` from `(e0, de0)`: `(e, e')`.
#[inline]
fn second_order_free(kp: f64, kd: f64, e0: f64, de0: f64, tau: f64) -> (f64, f64) {
    let a = 0.5 * kd;
    let disc = a * a - kp;
    // sh = sinh(g tau)/g or sin(b tau)/b; ch = cosh or cos; multiplied by exp(-a tau).
    let (ch, sh) = if disc.abs() * tau * tau < 1e-8 {
        let x = disc * tau * tau;
        (1.0 + x / 2.0 + x * x / 24.0, tau * (1.0 + x / 6.0 + x * x / 120.0))
    } else if disc > 0.0 {
        let g = disc.sqrt();
        let gt = g * tau;
        (gt.cosh(), gt.sinh() / g)
    } else {
        let b = (-disc).sqrt();
        let bt = b * tau;
        (bt.cos(), bt.sin() / b)
    };
    if disc > 0.0 && disc.sqrt() * tau > 30.0 {
        // Overdamped and long: combine exponentials to avoid overflow of cosh/sinh.
        let g = disc.sqrt();
        let l1 = -a + g; // slow root
        let l2 = -a - g;
        let c1 = (de0 - l2 * e0) / (l1 - l2);
        let c2 = (l1 * e0 - de0) / (l1 - l2);
        let (x1, x2) = ((l1 * tau).exp(), (l2 * tau).exp());
        return (c1 * x1 + c2 * x2, c1 * l1 * x1 + c2 * l2 * x2);
    }
    let ex = (-a * tau).exp();
    let e = ex * (e0 * (ch + a * sh) + de0 * sh);
    let de = ex * (-kp * e0 * sh + de0 * (ch - a * sh));
    (e, de)
}

/// The exact transition matrix of `e'' + kd e' + kp e = 0` over `tau`: `[e, e'](tau) = P [e, e'](0)`.
#[inline]
pub fn transition(kp: f64, kd: f64, tau: f64) -> [[f64; 2]; 2] {
    let a = 0.5 * kd;
    let disc = a * a - kp;
    if disc > 0.0 && disc.sqrt() * tau > 30.0 {
        let (e1, d1) = second_order_free(kp, kd, 1.0, 0.0, tau);
        let (e2, d2) = second_order_free(kp, kd, 0.0, 1.0, tau);
        return [[e1, e2], [d1, d2]];
    }
    let (ch, sh) = if disc.abs() * tau * tau < 1e-8 {
        let x = disc * tau * tau;
        (1.0 + x / 2.0 + x * x / 24.0, tau * (1.0 + x / 6.0 + x * x / 120.0))
    } else if disc > 0.0 {
        let g = disc.sqrt();
        let gt = g * tau;
        let ex = gt.exp();
        let inv = 1.0 / ex;
        (0.5 * (ex + inv), 0.5 * (ex - inv) / g)
    } else {
        let b = (-disc).sqrt();
        let (sn, cs) = (b * tau).sin_cos();
        (cs, sn / b)
    };
    let ex = (-a * tau).exp();
    [[ex * (ch + a * sh), ex * sh], [-ex * kp * sh, ex * (ch - a * sh)]]
}

/// `a b` for 2x2 matrices.
#[inline]
fn mat2_mul(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [
        [a[0][0] * b[0][0] + a[0][1] * b[1][0], a[0][0] * b[0][1] + a[0][1] * b[1][1]],
        [a[1][0] * b[0][0] + a[1][1] * b[1][0], a[1][0] * b[0][1] + a[1][1] * b[1][1]],
    ]
}

/// The error `e` of one segment at each of `times_s` (ascending, all at or after perception),
/// from `(e0, de0)` at perception, `tau0_s` before `times_s[0]`: `visit(i, e(times_s[i]))` in
/// order.
///
/// - `uniform_dt_s = Some(h)`: the times are `h` apart (the caller has checked it); four samples
///   per iteration from the same state with `P, P^2, P^3, P^4` (the dependency chain is a
///   quarter as long). The fit's profile uses this.
/// - `None`: the state is stepped from time to time with the transition matrix of each spacing,
///   recomputed only where the spacing changes by more than 1e-12 s (relative). The simulator's
///   fast path uses this.
#[inline]
#[allow(clippy::too_many_arguments)] // a numeric kernel: plain numbers keep it allocation-free
pub fn sweep(kp: f64, kd: f64, e0: f64, de0: f64, tau0_s: f64, times_s: &[f64], uniform_dt_s: Option<f64>, mut visit: impl FnMut(usize, f64)) {
    if times_s.is_empty() {
        return;
    }
    let p0 = transition(kp, kd, tau0_s);
    let mut e = p0[0][0] * e0 + p0[0][1] * de0;
    let mut de = p0[1][0] * e0 + p0[1][1] * de0;
    visit(0, e);
    match uniform_dt_s {
        Some(h) => {
            let p1 = transition(kp, kd, h);
            let p2 = mat2_mul(&p1, &p1);
            let p3 = mat2_mul(&p2, &p1);
            let p4 = mat2_mul(&p2, &p2);
            let n = times_s.len();
            let mut i = 1;
            while i + 4 <= n {
                let e1 = p1[0][0] * e + p1[0][1] * de;
                let e2 = p2[0][0] * e + p2[0][1] * de;
                let e3 = p3[0][0] * e + p3[0][1] * de;
                let e4 = p4[0][0] * e + p4[0][1] * de;
                de = p4[1][0] * e + p4[1][1] * de;
                e = e4;
                visit(i, e1);
                visit(i + 1, e2);
                visit(i + 2, e3);
                visit(i + 3, e4);
                i += 4;
            }
            while i < n {
                let e1 = p1[0][0] * e + p1[0][1] * de;
                de = p1[1][0] * e + p1[1][1] * de;
                e = e1;
                visit(i, e);
                i += 1;
            }
        }
        None => {
            let mut tau_prev = tau0_s;
            let mut p = p0;
            for i in 1..times_s.len() {
                let tau = times_s[i] - times_s[i - 1];
                if (tau - tau_prev).abs() > 1e-12 * tau.abs().max(1.0) {
                    p = transition(kp, kd, tau);
                    tau_prev = tau;
                }
                let e1 = p[0][0] * e + p[0][1] * de;
                de = p[1][0] * e + p[1][1] * de;
                e = e1;
                visit(i, e);
            }
        }
    }
}

/// Number of gain pairs [`sweep_lanes`] evaluates together.
pub const LANES: usize = 4;

/// [`sweep`] with uniform spacing for up to [`LANES`] gain pairs at once, their transition
/// matrices over the spacing precomputed (`p_dt`); the independent recurrences interleave in one
/// loop. `visit(lane, i, e)`; lanes past `kp_kd.len()` are not visited.
#[inline]
pub fn sweep_lanes(kp_kd: &[(f64, f64)], p_dt: &[[[f64; 2]; 2]], e0: f64, de0: f64, tau0_s: f64, n_times: usize, mut visit: impl FnMut(usize, usize, f64)) {
    let lanes = kp_kd.len().min(LANES);
    if n_times == 0 || lanes == 0 {
        return;
    }
    let mut st = [(0.0f64, 0.0f64); LANES];
    let mut pm = [[[0.0f64; 2]; 2]; LANES];
    for l in 0..lanes {
        let (kp, kd) = kp_kd[l];
        let p0 = transition(kp, kd, tau0_s);
        st[l] = (p0[0][0] * e0 + p0[0][1] * de0, p0[1][0] * e0 + p0[1][1] * de0);
        pm[l] = p_dt[l];
        visit(l, 0, st[l].0);
    }
    for i in 1..n_times {
        for l in 0..LANES {
            let p = &pm[l];
            let (e, de) = st[l];
            let e1 = p[0][0] * e + p[0][1] * de;
            st[l] = (e1, p[1][0] * e + p[1][1] * de);
            if l < lanes {
                visit(l, i, e1);
            }
        }
    }
}

/// `(e scale - y)^2`, or 0 where `y` is missing (NaN): adding it to a non-negative sum is the
/// same as leaving the sample out, without a branch.
#[inline(always)]
fn masked_sq(e: f64, y: f64, scale: f64) -> f64 {
    let d = e * scale - y;
    if d.is_nan() {
        0.0
    } else {
        d * d
    }
}

/// Number of gain pairs the fit's profile gives [`sse_lanes`] at once: six independent
/// recurrences hide the latency of each one's chain and still fit the SSE registers (twelve
/// spilled to the stack and were 30 % slower; `cargo bench --bench fit -- "profiled cost"`).
pub const SSE_LANES: usize = 6;

/// The sums of squared differences `sum_i (e(t_i) scale - y_i)^2` over uniform output times
/// `t_i = tau0_s + i dt` after perception, samples whose `y_i` is NaN left out, for `L` gain
/// pairs at once (their transition matrices over the spacing
/// precomputed in `p_dt`), each lane summed in sample order (`d_0^2` first, then each sample in
/// turn); lanes past `kp_kd.len()` give 0. Bit-identical to summing what [`sweep_lanes`] visits
/// in order, missing samples left out, whatever `L`.
#[inline]
pub fn sse_lanes<const L: usize>(kp_kd: &[(f64, f64)], p_dt: &[[[f64; 2]; 2]], e0: f64, de0: f64, tau0_s: f64, y: &[f64], scale: f64) -> [f64; L] {
    let lanes = kp_kd.len().min(L);
    let mut acc = [0.0f64; L];
    if y.is_empty() || lanes == 0 {
        return acc;
    }
    let mut se = [0.0f64; L];
    let mut sd = [0.0f64; L];
    let mut pm = [[[0.0f64; 2]; 2]; L];
    for l in 0..lanes {
        let (kp, kd) = kp_kd[l];
        let p0 = transition(kp, kd, tau0_s);
        se[l] = p0[0][0] * e0 + p0[0][1] * de0;
        sd[l] = p0[1][0] * e0 + p0[1][1] * de0;
        pm[l] = p_dt[l];
        acc[l] += masked_sq(se[l], y[0], scale);
    }
    for &yi in &y[1..] {
        for l in 0..L {
            let p = &pm[l];
            let (e, de) = (se[l], sd[l]);
            se[l] = p[0][0] * e + p[0][1] * de;
            sd[l] = p[1][0] * e + p[1][1] * de;
            acc[l] += masked_sq(se[l], yi, scale);
        }
    }
    for a in acc.iter_mut().skip(lanes) {
        *a = 0.0;
    }
    acc
}

/// What a Gauss-Newton step for the gains of one segment needs, from one pass over the samples
/// (see [`gn_sums`]): the sum of squared differences at the point, and with the forward-difference
/// sensitivities `J` of the scaled response to the two coordinates, `J^T J` (`[11, 12, 22]`) and
/// `J^T r` (`r` = scaled response - data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnSums {
    /// `sum_i r_i^2` at the point.
    pub sse: f64,
    /// `J^T J` as `[j11, j12, j22]`.
    pub jtj: [f64; 3],
    /// `J^T r`.
    pub jtr: [f64; 2],
}

/// [`GnSums`] for the gain pairs `kp_kd = [point, point moved in the first coordinate, point
/// moved in the second]` (the moves are `1 / inv_step[k]` in the caller's coordinates, either
/// sign): the three responses from `(e0, de0)`, `tau0_s` before `times_s[0]`, as in [`sweep`]
/// (with `uniform_dt_s = Some(h)` the three recurrences interleave in one loop), and the sums over
/// the samples whose `y` is not NaN.
#[allow(clippy::too_many_arguments)] // a numeric kernel: plain numbers keep it allocation-free
pub fn gn_sums(
    kp_kd: [(f64, f64); 3],
    inv_step: [f64; 2],
    e0: f64,
    de0: f64,
    tau0_s: f64,
    times_s: &[f64],
    uniform_dt_s: Option<f64>,
    y: &[f64],
    scale: f64,
) -> GnSums {
    let mut out = GnSums { sse: 0.0, jtj: [0.0; 3], jtr: [0.0; 2] };
    let mut add = |e: [f64; 3], yi: f64| {
        let r = e[0] * scale - yi;
        if r.is_nan() {
            return;
        }
        let j1 = (e[1] - e[0]) * scale * inv_step[0];
        let j2 = (e[2] - e[0]) * scale * inv_step[1];
        out.sse += r * r;
        out.jtj[0] += j1 * j1;
        out.jtj[1] += j1 * j2;
        out.jtj[2] += j2 * j2;
        out.jtr[0] += j1 * r;
        out.jtr[1] += j2 * r;
    };
    let n = y.len().min(times_s.len());
    if n == 0 {
        return out;
    }
    match uniform_dt_s {
        Some(h) => {
            let mut se = [0.0f64; 3];
            let mut sd = [0.0f64; 3];
            let mut pm = [[[0.0f64; 2]; 2]; 3];
            for l in 0..3 {
                let (kp, kd) = kp_kd[l];
                let p0 = transition(kp, kd, tau0_s);
                se[l] = p0[0][0] * e0 + p0[0][1] * de0;
                sd[l] = p0[1][0] * e0 + p0[1][1] * de0;
                pm[l] = transition(kp, kd, h);
            }
            add(se, y[0]);
            for &yi in &y[1..n] {
                for l in 0..3 {
                    let p = &pm[l];
                    let (e, de) = (se[l], sd[l]);
                    se[l] = p[0][0] * e + p[0][1] * de;
                    sd[l] = p[1][0] * e + p[1][1] * de;
                }
                add(se, yi);
            }
        }
        None => {
            let mut resp = vec![[0.0f64; 3]; n];
            for (l, &(kp, kd)) in kp_kd.iter().enumerate() {
                sweep(kp, kd, e0, de0, tau0_s, &times_s[..n], None, |i, e| resp[i][l] = e);
            }
            for (e, &yi) in resp.into_iter().zip(y) {
                add(e, yi);
            }
        }
    }
    out
}

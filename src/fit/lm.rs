//! A bounded Levenberg-Marquardt polish of the spec's cost, for problems without the closed-form
//! profile (free extension parameters, lags, contacts, an imperfect internal model).
//!
//! The cost `J = sum_c a_c sqrt(S_c)` (`a_c = w_c / scale_c`, `S_c` channel c's mean squared
//! residual) is not a sum of squares, but at a point `p_k` the weighted sum of squares
//! `F = sum_c a_c / (2 sqrt(S_c(p_k))) S_c` has the same gradient, and a Gauss-Newton model of it
//! is a good local model of `J`. Each iteration re-weights the channels at the current point
//! (iteratively re-weighted least squares), takes a Levenberg-Marquardt step with the Jacobian
//! from forward differences in the unit cube, and accepts it only when the true cost `J` falls;
//! a stationary point of the iteration is a stationary point of `J`. Bounds: the step is
//! projected onto the unit cube, and a coordinate at a bound whose gradient points outward is
//! held fixed for the step (an active set).

use super::problem::TrialProblem;
use nalgebra::{DMatrix, DVector};

/// The optimum found: unit-cube coordinates and cost.
#[derive(Debug, Clone)]
pub struct Optimum {
    /// Coordinates of the optimum in the unit cube, one per parameter in layout order.
    pub unit: Vec<f64>,
    /// Cost at the optimum.
    pub cost: f64,
}

/// Settings of one Levenberg-Marquardt polish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmSettings {
    /// Largest number of Jacobian evaluations.
    pub max_iters: usize,
    /// Forward-difference step in the unit cube.
    pub fd_step: f64,
    /// Stop when an accepted step lowers the cost by less than this fraction (twice in a row).
    pub rel_tol: f64,
}

impl Default for LmSettings {
    fn default() -> Self {
        LmSettings { max_iters: 40, fd_step: 1e-4, rel_tol: 1e-7 }
    }
}

/// Per channel, the weighted residual vector `sqrt(beta_c / n_c) r_ci` at unit point `u`, with
/// the channel weights `beta` given; and the spec's cost there.
fn residuals<const N: usize>(problem: &TrialProblem<N>, u: &[f64]) -> (Vec<Vec<f64>>, f64) {
    let ev = problem.evaluate_values(&problem.space.values(u));
    let cost = problem.cost_of(&ev);
    (ev.residuals_deg, cost)
}

fn stack(res: &[Vec<f64>], beta: &[f64]) -> DVector<f64> {
    let n: usize = res.iter().map(|r| r.len()).sum();
    let mut v = DVector::zeros(n);
    let mut k = 0;
    for (r, &b) in res.iter().zip(beta) {
        let s = if r.is_empty() { 0.0 } else { (b / r.len() as f64).sqrt() };
        for &e in r {
            v[k] = s * e;
            k += 1;
        }
    }
    v
}

/// The IRLS channel weights `a_c / (2 sqrt(S_c))` at residuals `res`.
fn weights<const N: usize>(problem: &TrialProblem<N>, res: &[Vec<f64>]) -> Vec<f64> {
    problem
        .targets
        .iter()
        .zip(res)
        .map(|(tg, r)| {
            if r.is_empty() {
                return 0.0;
            }
            let s = r.iter().map(|e| e * e).sum::<f64>() / r.len() as f64;
            tg.weight / tg.scale_deg / (2.0 * s.sqrt().max(1e-9))
        })
        .collect()
}

/// Polish `start` (unit cube) by bounded, re-weighted Levenberg-Marquardt; the result is never
/// worse than the start.
pub fn polish<const N: usize>(problem: &TrialProblem<N>, start: &[f64], s: &LmSettings) -> Optimum {
    polish_holding(problem, start, s, &[])
}

/// [`polish`] with the coordinates `hold` held at their start values.
pub fn polish_holding<const N: usize>(problem: &TrialProblem<N>, start: &[f64], s: &LmSettings, hold: &[usize]) -> Optimum {
    let d = start.len();
    let mut u: Vec<f64> = start.iter().map(|x| x.clamp(0.0, 1.0)).collect();
    let (mut res, mut cost) = residuals(problem, &u);
    if !cost.is_finite() || cost == f64::MAX {
        return Optimum { unit: u, cost };
    }
    let mut lambda = 1e-3;
    let mut small = 0;
    for _ in 0..s.max_iters {
        let beta = weights(problem, &res);
        let r0 = stack(&res, &beta);
        let m = r0.len();
        let mut jac = DMatrix::<f64>::zeros(m, d);
        // On the fast path the columns of the high gains share the point's motion up to
        // perception: integrated once (the same numbers as a whole run each).
        let pre = problem.pre_perception(&problem.space.values(&u));
        let high = problem.space.layout.high_gain_indices();
        for j in (0..d).filter(|j| !hold.contains(j)) {
            let h = if u[j] + s.fd_step <= 1.0 { s.fd_step } else { -s.fd_step };
            let mut up = u.clone();
            up[j] += h;
            let (rj, _) = match (&pre, high.contains(&j)) {
                (Some(pre), true) => {
                    let ev = problem.evaluate_with_pre(&problem.space.values(&up), pre);
                    let c = problem.cost_of(&ev);
                    (ev.residuals_deg, c)
                }
                _ => residuals(problem, &up),
            };
            let rj = stack(&rj, &beta);
            if rj.iter().any(|x| !x.is_finite()) {
                continue;
            }
            jac.set_column(j, &((rj - &r0) / h));
        }
        let jt = jac.transpose();
        let a = &jt * &jac;
        let g = &jt * &r0;
        // Active set: a coordinate on a bound whose descent direction leaves the cube.
        let free: Vec<usize> = (0..d).filter(|&j| !(hold.contains(&j) || (u[j] <= 0.0 && g[j] > 0.0) || (u[j] >= 1.0 && g[j] < 0.0))).collect();
        if free.is_empty() {
            break;
        }
        let mut accepted = false;
        while lambda < 1e10 {
            let nf = free.len();
            let mut af = DMatrix::<f64>::zeros(nf, nf);
            let mut gf = DVector::<f64>::zeros(nf);
            for (p, &i) in free.iter().enumerate() {
                gf[p] = g[i];
                for (q, &k) in free.iter().enumerate() {
                    af[(p, q)] = a[(i, k)];
                }
                af[(p, p)] += lambda * (a[(i, i)] + 1e-9);
            }
            let Some(step) = af.cholesky().map(|c| c.solve(&(-gf))) else {
                lambda *= 4.0;
                continue;
            };
            let mut un = u.clone();
            for (p, &i) in free.iter().enumerate() {
                un[i] = (u[i] + step[p]).clamp(0.0, 1.0);
            }
            let (rn, cn) = residuals(problem, &un);
            if cn < cost {
                let rel = (cost - cn) / cost.max(1e-300);
                u = un;
                res = rn;
                cost = cn;
                lambda = (lambda / 3.0).max(1e-9);
                accepted = true;
                small = if rel < s.rel_tol { small + 1 } else { 0 };
                break;
            }
            lambda *= 4.0;
        }
        if !accepted || small >= 2 {
            break;
        }
    }
    Optimum { unit: u, cost }
}

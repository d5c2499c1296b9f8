//! How well the data determine each parameter: a local, Jacobian-based analysis at the optimum.
//!
//! Assumptions (stated in every fit file): near the optimum the model is linear in the natural
//! coordinates (ln of each gain and log-scaled free parameter; Tr in s and linear free parameters
//! as they are); each angle channel's residuals are Gaussian with their
//! own variance, estimated from the residuals (SSE_c / (n_c - p n_c / n)); residual
//! autocorrelation is accounted for as an AR(1) process: channel c's information is scaled by
//! (1 - rho_c) / (1 + rho_c), rho_c its lag-1 autocorrelation (clamped to [0, 0.99]), which is the
//! effective-sample-size correction. The covariance is the inverse of the Fisher information
//! `sum_c (1 - rho_c)/(1 + rho_c) / sigma_c^2 J_c^T J_c`, with `J_c` from central differences
//! (one-sided at a bound). A 95 % interval is the natural coordinate +- 1.96 standard errors,
//! mapped back (exp for gains) and intersected with the search bounds.
//!
//! Rule for `identified`: not at a bound (unit coordinate within 0.5 % of either end), and the
//! unclipped 95 % interval's half-width at most 20 % of the value (for a gain: se(ln K) <= 0.1,
//! i.e. sinh(1.96 se) <= 0.2; for Tr: 1.96 se <= 0.2 Tr).

use super::problem::TrialProblem;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// How the 95 % intervals are computed, as written into every fit file (`interval_method`).
pub const INTERVAL_METHOD: &str = "local linearisation at the optimum in ln(gain) and Tr; per-channel Gaussian residual variance from the fit; AR(1) effective-sample-size correction from each channel's lag-1 residual autocorrelation; Fisher information from central-difference Jacobians; 95 % = +-1.96 se, mapped back and intersected with the search bounds";
/// The rule for `identified`, as written into every fit file (`identified_rule`).
pub const IDENTIFIED_RULE: &str =
    "identified = not within 0.5 % (of the search range, in search coordinates) of a bound AND the unclipped 95 % interval half-width <= 20 % of the value; at such a bound a parameter is at_limit when the bound is a physical limit of it (0 for a stiffness, damping, lag or delay, 0 or 1 for a reference weight, the rigid end of a contact or belt stiffness), at_bound otherwise";

/// Relative half-width threshold of the rule.
pub const MAX_REL_HALF_WIDTH: f64 = 0.2;
/// Unit-cube distance to a bound that counts as at the bound.
pub const AT_BOUND_UNIT: f64 = 0.005;

/// One fitted parameter with its 95 % interval and identifiability verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterReport {
    /// Parameter name: `<segment>.kp_low`, `<segment>.kd_low`, `<segment>.kp_high`,
    /// `<segment>.kd_high`, `reaction_time_s`, or a free parameter's path in the model file
    /// (`fit.free`).
    pub name: String,
    /// Fitted value: 1/s^2 for a Kp, 1/s for a Kd, s for Tr, the number's own unit for a free
    /// parameter.
    pub value: f64,
    /// Lower end of the 95 % interval, in the unit of `value`, clipped to the search bounds.
    pub lower_95: f64,
    /// Upper end of the 95 % interval, in the unit of `value`, clipped to the search bounds.
    pub upper_95: f64,
    /// Standard error in the natural coordinate (ln of a gain or of a log-scaled free parameter,
    /// else the value itself).
    pub se_natural: f64,
    /// Unclipped 95 % half-width relative to the value.
    pub rel_half_width_95: f64,
    /// `true` when the optimum lies within 0.5 % of the search range (unit coordinate) of a
    /// search bound that is not a physical limit of the parameter (an arbitrary end of the
    /// search: the data may want a value beyond it).
    pub at_bound: bool,
    /// `true` when the optimum lies at a bound that is a physical limit of the parameter (a
    /// stiffness, damping, lag or delay of 0, a reference weight of 0 or 1, a contact stiffness
    /// at the rigid end, see `fit::free::physical_limits`): a legitimate estimate, the mechanism
    /// off or at its extreme, not a search that stopped short.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub at_limit: bool,
    /// `true` when the trial does not determine it and it is held at the population's value:
    /// its own fit put it at a search bound, and holding it at the median of the trials that do
    /// determine it is supported by the trial's BIC (`FitSettings::population`); its interval is
    /// then the population's 16-84 % range.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub population: bool,
    /// `true` when not at a bound and `rel_half_width_95` is at most [`MAX_REL_HALF_WIDTH`].
    pub identified: bool,
}

/// The result of [`identify`]: every parameter's report and their correlations.
pub struct Identification {
    /// One report per parameter, in layout order.
    pub parameters: Vec<ParameterReport>,
    /// Correlation matrix of the parameters in natural coordinates (rounded to 6 decimals), rows and
    /// columns in the order of `parameters`.
    pub correlation: Vec<Vec<f64>>,
    /// Simulations the analysis ran (central differences).
    pub simulations: u64,
}

fn lag1(r: &[f64]) -> f64 {
    if r.len() < 3 {
        return 0.0;
    }
    let m = r.iter().sum::<f64>() / r.len() as f64;
    let den: f64 = r.iter().map(|x| (x - m) * (x - m)).sum();
    if den <= 0.0 {
        return 0.0;
    }
    let num: f64 = r.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum();
    (num / den).clamp(0.0, 0.99)
}

/// Analyse the optimum `unit` of `problem`; `names` in parameter order.
pub fn identify<const N: usize>(problem: &TrialProblem<N>, unit: &[f64], names: &[String]) -> Identification {
    let p = unit.len();
    let sp = &problem.space;
    let before = problem.evaluations();
    let values = sp.values(unit);
    let z0: Vec<f64> = (0..p).map(|i| sp.natural_from_value(i, values[i])).collect();
    let base = problem.evaluate_values(&values);
    let n_total: usize = base.residuals_deg.iter().map(|r| r.len()).sum();
    // Per-channel weights of the information.
    let chan_w: Vec<f64> = base
        .residuals_deg
        .iter()
        .map(|r| {
            let n = r.len() as f64;
            if n < 2.0 {
                return 0.0;
            }
            let dof = (n - p as f64 * n / n_total.max(1) as f64).max(1.0);
            let s2 = (r.iter().map(|e| e * e).sum::<f64>() / dof).max(1e-12);
            let rho = lag1(r);
            (1.0 - rho) / (1.0 + rho) / s2
        })
        .collect();
    // Central differences in natural coordinates.
    let steps: Vec<f64> = (0..p)
        .map(|i| match sp.layout.kind(i) {
            super::problem::ParamKind::ReactionTime => 1e-3,
            super::problem::ParamKind::FreeLinear => {
                let [lo, hi] = sp.natural_range(i);
                5e-3 * (hi - lo)
            }
            _ => 0.01,
        })
        .collect();
    let mut jac = DMatrix::<f64>::zeros(n_total, p);
    for i in 0..p {
        let [lo, hi] = sp.natural_range(i);
        let h = steps[i];
        let (zp, zm) = if z0[i] + h > hi {
            (z0[i], z0[i] - h)
        } else if z0[i] - h < lo {
            (z0[i] + h, z0[i])
        } else {
            (z0[i] + h, z0[i] - h)
        };
        let mut vp = values.clone();
        vp[i] = sp.value_from_natural(i, zp);
        let mut vm = values.clone();
        vm[i] = sp.value_from_natural(i, zm);
        let ep = problem.evaluate_values(&vp);
        let em = problem.evaluate_values(&vm);
        let mut row = 0;
        for (c, w) in chan_w.iter().enumerate().take(base.residuals_deg.len()) {
            let sw = w.sqrt();
            for k in 0..base.residuals_deg[c].len() {
                jac[(row, i)] = sw * (ep.residuals_deg[c][k] - em.residuals_deg[c][k]) / (zp - zm);
                row += 1;
            }
        }
    }
    let info = jac.transpose() * &jac;
    let ridge = 1e-12 * (info.trace() / p as f64).max(1e-300);
    let cov = (info + DMatrix::<f64>::identity(p, p) * ridge).try_inverse().unwrap_or_else(|| DMatrix::from_element(p, p, f64::INFINITY));
    let mut params = Vec::with_capacity(p);
    for i in 0..p {
        let se = cov[(i, i)].max(0.0).sqrt();
        let se_fin = if se.is_finite() { se.min(1e6) } else { 1e6 };
        let [lo, hi] = sp.natural_range(i);
        let v = values[i];
        let zl = z0[i] - 1.96 * se_fin;
        let zh = z0[i] + 1.96 * se_fin;
        let (ul, uh) = (sp.value_from_natural(i, zl.max(lo)), sp.value_from_natural(i, zh.min(hi)));
        let rel = if sp.layout.kind(i).is_log() { (1.96 * se_fin).min(700.0).sinh() } else { 1.96 * se_fin / v.abs().max(1e-12) };
        let (lo_end, hi_end) = (unit[i] <= AT_BOUND_UNIT, unit[i] >= 1.0 - AT_BOUND_UNIT);
        let [lo_limit, hi_limit] = sp.physical_limits(i);
        let at_limit = (lo_end && lo_limit) || (hi_end && hi_limit);
        let at_bound = (lo_end || hi_end) && !at_limit;
        params.push(ParameterReport {
            name: names[i].clone(),
            value: v,
            lower_95: ul.min(v),
            upper_95: uh.max(v),
            se_natural: se_fin,
            rel_half_width_95: rel.min(1e6),
            at_bound,
            at_limit,
            population: false,
            identified: !at_bound && !at_limit && rel <= MAX_REL_HALF_WIDTH,
        });
    }
    let corr = (0..p)
        .map(|i| {
            (0..p)
                .map(|j| {
                    let d = (cov[(i, i)] * cov[(j, j)]).sqrt();
                    let r = if d > 0.0 && d.is_finite() {
                        cov[(i, j)] / d
                    } else if i == j {
                        1.0
                    } else {
                        0.0
                    };
                    (r.clamp(-1.0, 1.0) * 1e6).round() / 1e6
                })
                .collect()
        })
        .collect();
    Identification { parameters: params, correlation: corr, simulations: problem.evaluations() - before }
}

/// How [`information_criteria`] computes its numbers (written into every fit file).
pub const INFORMATION_FORMULA: &str = "per angle channel c with n_c residuals r: sigma_c^2 = sum(r^2)/n_c, rho_c = lag-1 autocorrelation (clamped to [0, 0.99]), n_eff_c = n_c (1 - rho_c)/(1 + rho_c); ln L = sum_c -n_eff_c/2 (ln(2 pi sigma_c^2) + 1); k = fitted parameters + one variance per channel; n_eff = sum_c n_eff_c; AIC = 2k - 2 ln L; BIC = k ln(n_eff) - 2 ln L";

/// Gaussian information criteria of a fit's residuals, with the AR(1) effective sample size
/// of the identifiability analysis.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InformationCriteria {
    /// ln L of the residuals (effective samples).
    pub log_likelihood: f64,
    /// Number of estimated quantities: fitted parameters plus one variance per channel.
    pub k: usize,
    /// Effective number of samples, summed over the channels.
    pub n_effective: f64,
    /// Per channel (in order; channels with fewer than two residuals left out): residual
    /// variance sigma_c^2 (deg^2) and effective samples n_eff_c, so that a comparison can
    /// recompute the likelihood with another candidate's n_eff (absent in files of occufit
    /// before 0.2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub channels: Vec<ChannelInformation>,
    /// Akaike: `2k - 2 ln L`.
    pub aic: f64,
    /// Bayesian (Schwarz): `k ln(n_eff) - 2 ln L`.
    pub bic: f64,
    /// The formula, as [`INFORMATION_FORMULA`].
    pub formula: String,
}

/// One channel's part of [`InformationCriteria`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChannelInformation {
    /// The channel's name (`torso_pitch_deg`, `belt_force_kN`; absent in files of occufit
    /// before 0.3, whose channels are the angles in segment order, then the belt force).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Residual variance `sum(r^2)/n_c`, deg^2.
    pub variance_deg2: f64,
    /// Effective samples `n_c (1 - rho_c)/(1 + rho_c)`.
    pub n_effective: f64,
}

/// The Gaussian ln L of residual variances `own` (per channel) counted with the effective sample
/// sizes `n_eff` of another fit's residuals, `sum_c -n_eff_c/2 (ln(2 pi sigma_c^2) + 1)`: the
/// likelihood on which fits of one trial are compared (`occufit compare`'s criterion, the
/// population pass).
pub fn log_likelihood_with(own: &[ChannelInformation], n_eff: impl IntoIterator<Item = f64>) -> f64 {
    own.iter().zip(n_eff).map(|(c, ne)| -0.5 * ne * ((2.0 * std::f64::consts::PI * c.variance_deg2).ln() + 1.0)).sum()
}

/// The information criteria of residuals `residuals_deg` (one list per channel, named by
/// `names` where given) of a fit with `n_params` fitted parameters. Channels with fewer than two
/// residuals are left out.
pub fn information_criteria(residuals_deg: &[Vec<f64>], names: &[String], n_params: usize) -> InformationCriteria {
    let mut ll = 0.0;
    let mut n_eff = 0.0;
    let mut channels = 0;
    let mut per = Vec::new();
    for (c, r) in residuals_deg.iter().enumerate() {
        if r.len() < 2 {
            continue;
        }
        let n = r.len() as f64;
        let s2 = (r.iter().map(|e| e * e).sum::<f64>() / n).max(1e-300);
        let rho = lag1(r);
        let ne = n * (1.0 - rho) / (1.0 + rho);
        ll += -0.5 * ne * ((2.0 * std::f64::consts::PI * s2).ln() + 1.0);
        n_eff += ne;
        per.push(ChannelInformation { name: names.get(c).cloned(), variance_deg2: s2, n_effective: ne });
        channels += 1;
    }
    let k = n_params + channels;
    InformationCriteria {
        log_likelihood: ll,
        k,
        n_effective: n_eff,
        channels: per,
        aic: 2.0 * k as f64 - 2.0 * ll,
        bic: k as f64 * n_eff.max(1.0).ln() - 2.0 * ll,
        formula: INFORMATION_FORMULA.into(),
    }
}

#[cfg(test)]
mod information_tests {
    use super::*;

    #[test]
    fn white_residuals_give_the_textbook_likelihood() {
        // Alternating residuals have lag-1 autocorrelation -1, clamped to 0: n_eff = n.
        let r: Vec<f64> = (0..100).map(|i| if i % 2 == 0 { 0.5 } else { -0.5 }).collect();
        let ic = information_criteria(&[r], &[], 3);
        let expect = -50.0 * ((2.0 * std::f64::consts::PI * 0.25).ln() + 1.0);
        assert!((ic.log_likelihood - expect).abs() < 1e-9);
        assert_eq!(ic.k, 4);
        assert!((ic.aic - (8.0 - 2.0 * expect)).abs() < 1e-9);
        assert!((ic.bic - (4.0 * 100f64.ln() - 2.0 * expect)).abs() < 1e-9);
        // Smoother (correlated) residuals count as fewer samples.
        let s: Vec<f64> = (0..100).map(|i| (i as f64 / 10.0).sin()).collect();
        assert!(information_criteria(&[s], &[], 3).n_effective < 20.0);
    }
}

//! The optimiser: argmin's particle swarm (global phase, seeded, its cost evaluations spread
//! over rayon's pool), then local polish.
//!
//! Where the profile applies ([`TrialProblem::has_profile`]: perfect internal model,
//! `perceived` feedforward), the swarm searches the profiled cost over the outer coordinates
//! (low gains, Tr) in a box 15 % wider than the unit cube, clamped onto it, and a second, smaller
//! swarm the other half of Tr's range; a scan of Tr at five points (with the best low gains, and
//! with the low gains at their corners), the starts distinct in Tr, the other half's best, the
//! corner scan's best and corner starts (`kp_low`, `kd_low` at their bounds; each `kp_low` alone)
//! are polished by Nelder-Mead on the profile, and every distinct result is finished jointly in all parameters on the full cost by the bounded Levenberg-Marquardt of
//! [`super::lm`]
//! ([`optimize`]). Otherwise the swarm works on the full cost over the unit cube and its best
//! distinct particles, with any warm starts, are polished by the same Levenberg-Marquardt
//! ([`optimize_local`]).

pub use super::lm::Optimum;
use super::problem::{TrialProblem, FINE_GRID_DESCRIPTION, INNER_GRID_DESCRIPTION, SEARCH_DT_S};
use argmin::core::{CostFunction, Error as ArgminError, Executor, State};
use argmin::solver::neldermead::NelderMead;
use argmin::solver::particleswarm::ParticleSwarm;
use rand_xoshiro::rand_core::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Optimiser settings (stored in every fit's output).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerSettings {
    /// Particle swarm: number of particles.
    pub particles: usize,
    /// Particle swarm: iterations.
    pub iterations: u64,
    /// Local polish: number of distinct starting points taken from the swarm's candidates (on
    /// the profiled cost: distinct in Tr; the other half's best and the corner starts are added).
    pub polish_starts: usize,
    /// Local polish: on the profiled cost, Nelder-Mead runs half this many iterations, then a
    /// restart a quarter; without the profile, every start's Levenberg-Marquardt evaluates at
    /// most 1/10 this many Jacobians (at least 3) and the [`LOCAL_KEEP`] best 3/5 more (at least 5).
    pub polish_iterations: u64,
    /// Nelder-Mead: initial simplex edge in the unit cube.
    pub simplex_step: f64,
    /// Extra starts per warm start: the parameters the warm start's structure did not fit (the
    /// ones a richer structure adds) at `k / (probe_starts + 1)` of their search range (unit
    /// coordinate), `k = 1..=probe_starts`, besides their no-effect value. A local search from
    /// the no-effect value alone may not leave it (a lag below 1 ms is none, so the cost is flat
    /// there). 0 (the default): none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub probe_starts: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

impl Default for OptimizerSettings {
    fn default() -> Self {
        OptimizerSettings { particles: 64, iterations: 35, polish_starts: 2, polish_iterations: 100, simplex_step: 0.08, probe_starts: 0 }
    }
}

struct UnitCost<'a, const N: usize>(&'a TrialProblem<N>);

/// The profiled cost over the outer coordinates, clamped into the unit cube without a penalty:
/// the swarm searches a box 15 % wider than the cube on every side, so that points on the
/// bounds (where fits of weakly determined gains often sit) have a finite chance to be sampled.
struct ClampedProfileCost<'a, const N: usize>(&'a TrialProblem<N>);

impl<const N: usize> CostFunction for ClampedProfileCost<'_, N> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, ArgminError> {
        let c: Vec<f64> = p.iter().map(|x| x.clamp(0.0, 1.0)).collect();
        Ok(self.0.profile_coarse(&c).0)
    }
}

/// How far the swarm's box extends beyond the unit cube on each side.
const SWARM_MARGIN: f64 = 0.15;

/// The profiled cost over the outer coordinates (see `TrialProblem::profile`).
struct ProfileCost<'a, const N: usize>(&'a TrialProblem<N>);

impl<const N: usize> CostFunction for ProfileCost<'_, N> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, ArgminError> {
        Ok(self.0.profile(p).0)
    }
}

impl<const N: usize> CostFunction for UnitCost<'_, N> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, ArgminError> {
        Ok(self.0.cost_unit(p))
    }
}

fn nelder_mead_on<C>(cost: C, start: &[f64], step: f64, iters: u64, final_cost: impl Fn(&[f64]) -> f64) -> Result<Optimum, ArgminError>
where
    C: CostFunction<Param = Vec<f64>, Output = f64> + Sync,
{
    let d = start.len();
    let mut simplex = vec![start.to_vec()];
    for i in 0..d {
        let mut p = start.to_vec();
        // step inward from a face of the cube
        p[i] = if p[i] + step <= 1.0 { p[i] + step } else { p[i] - step };
        simplex.push(p);
    }
    let solver = NelderMead::new(simplex).with_sd_tolerance(1e-12)?;
    let res = Executor::new(cost, solver).configure(|s| s.max_iters(iters)).run()?;
    let st = res.state();
    let unit: Vec<f64> = st.get_best_param().cloned().unwrap_or_else(|| start.to_vec()).iter().map(|x| x.clamp(0.0, 1.0)).collect();
    let cost = final_cost(&unit);
    Ok(Optimum { unit, cost })
}

/// Global search then local polish. Deterministic for a given seed. Where the profile applies
/// (perfect internal model, `perceived`), the swarm and the first polish work on the profiled
/// cost over the 2N + 1 outer coordinates, and a final Nelder-Mead polishes all 4N + 1
/// parameters jointly; otherwise [`optimize_local`] without warm starts.
pub fn optimize<const N: usize>(problem: &TrialProblem<N>, settings: &OptimizerSettings, seed: u64) -> Result<Optimum, ArgminError> {
    if !problem.has_profile() {
        return optimize_local(problem, settings, seed, &[]);
    }
    let lay = problem.space.layout.profile();
    let d = lay.outer_dim();
    let tri = lay.reaction_time_outer;
    let swarm = |lo: Vec<f64>, hi: Vec<f64>, particles: usize, iterations: u64, seed: u64| -> Result<Vec<(f64, Vec<f64>)>, ArgminError> {
        let rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let pso = ParticleSwarm::new((lo, hi), particles).with_rng_generator(rng);
        let res = Executor::new(ClampedProfileCost(problem), pso).configure(|s| s.max_iters(iterations)).run()?;
        Ok(swarm_candidates(res.state()))
    };
    let best_of = |c: &[(f64, Vec<f64>)]| c.iter().min_by(|a, b| a.0.total_cmp(&b.0)).cloned();
    let mut cands = swarm(vec![-SWARM_MARGIN; d], vec![1.0 + SWARM_MARGIN; d], settings.particles, settings.iterations, seed)?;
    // A swarm collapses onto one basin of Tr. A second, smaller swarm searches the half of Tr's
    // range the first one's best is not in (the shipped lane change has a basin at Tr's upper
    // bound and one near 0.09 s, and either may be the better); its best is a start of its own.
    let mut other_half = None;
    if let Some((_, b)) = best_of(&cands) {
        let (mut lo, mut hi) = (vec![-SWARM_MARGIN; d], vec![1.0 + SWARM_MARGIN; d]);
        if b[tri] < 0.5 {
            lo[tri] = 0.5;
        } else {
            hi[tri] = 0.5;
        }
        let c = swarm(lo, hi, (settings.particles * 3 / 8).max(4), (settings.iterations * 4 / 7).max(1), seed ^ 0x9e37_79b9_7f4a_7c15)?;
        other_half = best_of(&c).map(|(_, p)| p.iter().map(|x| x.clamp(0.0, 1.0)).collect::<Vec<f64>>());
        cands.extend(c);
    }
    // A scan of Tr (the best low gains with Tr at five points of its range, bounds included)
    // keeps further basins of Tr among the candidates.
    if let Some((_, best)) = best_of(&cands) {
        let scan: Vec<Vec<f64>> = [0.0, 0.25, 0.5, 0.75, 1.0]
            .iter()
            .map(|&tr| {
                let mut p: Vec<f64> = best.iter().map(|x| x.clamp(0.0, 1.0)).collect();
                p[tri] = tr;
                p
            })
            .collect();
        let costs: Vec<f64> = scan.par_iter().map(|p| problem.profile(p).0).collect();
        cands.extend(costs.into_iter().zip(scan));
    }
    // And the corners of the low gains (every kp_low at one bound, every kd_low at one bound)
    // at the same five Tr: fits sit there, and a swarm rarely reaches a corner in all
    // coordinates at once; the best of them is a start of its own.
    let mut corner_scan = Vec::new();
    for vp in [0.0, 1.0] {
        for vd in [0.0, 1.0] {
            for tr in [0.0, 0.25, 0.5, 0.75, 1.0] {
                let mut p = vec![0.0; d];
                for &i in &lay.kp_low_outer {
                    p[i] = vp;
                }
                for &i in &lay.kd_low_outer {
                    p[i] = vd;
                }
                p[tri] = tr;
                corner_scan.push(p);
            }
        }
    }
    let costs: Vec<f64> = corner_scan.par_iter().map(|p| problem.profile(p).0).collect();
    let corner_best = costs.iter().zip(&corner_scan).min_by(|a, b| a.0.total_cmp(b.0)).map(|(_, p)| p.clone());
    cands.extend(costs.into_iter().zip(corner_scan));
    // The cost is multimodal mainly in Tr (the low gains lie in flat valleys): the starts are the
    // best candidate and the best ones whose Tr differs from every chosen start's, and the other
    // half's best.
    let mut starts = distinct_in(cands, settings.polish_starts, |p| vec![p[p.len() - 1]], 0.12);
    for p in other_half.iter().chain(&corner_best) {
        if starts.iter().all(|q| dist(q, p) > 0.0) {
            starts.push(p.clone());
        }
    }
    // Fits often sit on a bound of the weakly determined low gains (the thesis' tables show it
    // again and again): also start from the best point with low gains at their bounds (see
    // `corner_starts`).
    if let Some(b) = starts.first().cloned() {
        starts.extend(corner_starts(&b, &lay));
    }
    let mut unique: Vec<Vec<f64>> = Vec::with_capacity(starts.len());
    for s in starts {
        if unique.iter().all(|q| dist(q, &s) > 0.0) {
            unique.push(s);
        }
    }
    // Polish every start on the (exact) profile with Nelder-Mead, restarted once; the starts are
    // independent: polished in parallel (results in start order, so the outcome does not depend
    // on the thread count).
    let mut polished: Vec<Optimum> = unique
        .par_iter()
        .map(|s| -> Result<Optimum, ArgminError> {
            let a = nelder_mead_on(ProfileCost(problem), s, settings.simplex_step, settings.polish_iterations / 2, |u| problem.profile(u).0)?;
            // Restart with a fresh simplex: escapes a collapsed simplex in flat valleys.
            let b = nelder_mead_on(ProfileCost(problem), &a.unit, settings.simplex_step, settings.polish_iterations / 4, |u| problem.profile(u).0)?;
            Ok(if b.cost <= a.cost { b } else { a })
        })
        .collect::<Result<_, _>>()?;
    polished.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    // Starts that the polish took to the same point (within 1e-3 in the unit cube) are finished
    // once. Every other one is finished: on braking matched V11 the best fit came from a result
    // of the polish 2 % above the best one (the low gains' flat valleys).
    let mut distinct: Vec<Optimum> = Vec::with_capacity(polished.len());
    for o in polished {
        if distinct.iter().all(|k| dist(&k.unit, &o.unit) > DISTINCT_OPTIMA) {
            distinct.push(o);
        }
    }
    // Finish each (high gains from the fine inner grid) jointly in all parameters on the full cost
    // with the bounded, re-weighted Levenberg-Marquardt (it converges in the flat valleys of the low gains and onto bounds,
    // where Nelder-Mead stalls); the best is the fit.
    let finals: Vec<Optimum> = distinct.par_iter().map(|a| finish(problem, problem.profile_fine(&a.unit).1)).collect();
    let mut best: Option<Optimum> = None;
    for o in finals {
        if best.as_ref().is_none_or(|x| o.cost < x.cost) {
            best = Some(o);
        }
    }
    Ok(best.expect("at least one start"))
}

/// Corner starts from `b` (outer unit coordinates): every `kp_low` (and every `kd_low`) at its
/// lower and at its upper bound, the others as in `b`, and with several segments each `kp_low`
/// alone at either bound.
fn corner_starts(b: &[f64], lay: &super::layout::ProfileLayout) -> Vec<Vec<f64>> {
    let set = |idx: &[usize], v: f64| {
        let mut c = b.to_vec();
        for &i in idx {
            c[i] = v;
        }
        c
    };
    let mut out = Vec::new();
    for v in [0.0, 1.0] {
        out.push(set(&lay.kp_low_outer, v));
        out.push(set(&lay.kd_low_outer, v));
    }
    if lay.kp_low_outer.len() > 1 {
        for v in [0.0, 1.0] {
            for &i in &lay.kp_low_outer {
                out.push(set(&[i], v));
            }
        }
    }
    out
}

/// Euclidean distance of two points.
fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Polished optima closer than this (unit cube, outer coordinates) are one.
const DISTINCT_OPTIMA: f64 = 1e-3;
/// The final Levenberg-Marquardt of the profiled search: Jacobians at most.
const FINAL_LM_ITERS: usize = 40;
/// Its forward-difference step in the unit cube (the fast path is smooth in every parameter).
const FINAL_LM_FD_STEP: f64 = 1e-7;
/// Its stopping rule: two accepted steps in a row lowering the cost by less than this fraction.
const FINAL_LM_REL_TOL: f64 = 1e-13;

/// What [`optimize`] does with `s`, in words (written into every fit file).
pub fn describe(s: &OptimizerSettings, profiled: bool) -> String {
    if profiled {
        format!(
            "profiled cost: for given low gains and Tr the motion up to tp is integrated once and each segment's high gains are found by its own 2-D search on closed-form responses \
             (a {}x{} grid, Kp evenly spaced in its square root and Kd in its log, bounds included; then a bounded quasi-Newton search from the grid's {} lowest local minima); \
             argmin ParticleSwarm ({} particles, {} iterations, seeded Xoshiro256++) over the outer coordinates (low gains in log space, Tr) in a box {:.0} % wider than the bounds, clamped onto them, \
             and a second swarm ({} particles, {} iterations) over the half of Tr's range the first one's best is not in (both with a one-start inner search); \
             a scan of Tr at five points with the best low gains, and of the four corners of the low gains (every kp_low at one bound, every kd_low at one bound) at the same five Tr; \
             argmin NelderMead on the profile ({} + {} iterations, restarted once) from the {} best candidates with distinct Tr, the second swarm's best, the corner scan's best, \
             and corner starts from the best (every kp_low, and every kd_low, at its lower and at its upper bound; each kp_low alone at either bound), in parallel; \
             every distinct result, its high gains from a finer inner grid ({}x{}, {} starts), finished jointly in all parameters on the full cost by a bounded, re-weighted Levenberg-Marquardt (at most {} Jacobians, forward differences of {:e} in the unit cube); the best is kept",
            INNER_GRID_DESCRIPTION.0,
            INNER_GRID_DESCRIPTION.1,
            INNER_GRID_DESCRIPTION.2,
            s.particles,
            s.iterations,
            100.0 * SWARM_MARGIN,
            (s.particles * 3 / 8).max(4),
            (s.iterations * 4 / 7).max(1),
            s.polish_iterations / 2,
            s.polish_iterations / 4,
            s.polish_starts,
            FINE_GRID_DESCRIPTION.0,
            FINE_GRID_DESCRIPTION.1,
            FINE_GRID_DESCRIPTION.2,
            FINAL_LM_ITERS,
            FINAL_LM_FD_STEP
        )
    } else {
        let (particles, iterations) = local_swarm_size(s);
        let (short, long) = local_lm_iters(s);
        format!(
            "{} independent argmin ParticleSwarms ({} particles, {} iterations each, seeded Xoshiro256++) over the unit cube (gains in log space) for candidates; the warm starts (--warm-from) and each swarm's {} best distinct particles each polished briefly by a bounded, re-weighted Levenberg-Marquardt (channels weighted w_c / (2 RMSE_c scale_c) at each iterate, so that its Gauss-Newton model has the gradient of the cost; forward-difference Jacobian in the unit cube, steps projected onto the bounds with an active set, accepted only when the cost falls; at most {} Jacobians), the {} best distinct results polished on (at most {} Jacobians), in parallel; the best is kept",
            LOCAL_SWARMS,
            particles,
            iterations,
            s.polish_starts,
            short,
            LOCAL_KEEP,
            long
        )
    }
}

/// The swarm's best and the particles' current positions, as (cost, position).
fn swarm_candidates(st: &argmin::core::PopulationState<argmin::solver::particleswarm::Particle<Vec<f64>, f64>, f64>) -> Vec<(f64, Vec<f64>)> {
    let mut cands: Vec<(f64, Vec<f64>)> = Vec::new();
    if let Some(b) = st.get_best_param() {
        cands.push((b.cost, b.position.clone()));
    }
    if let Some(pop) = st.get_population() {
        for p in pop {
            cands.push((p.cost, p.position.clone()));
        }
    }
    cands
}

/// The best `n` candidates whose `key`s are at least `sep` apart (Euclidean), best first.
fn distinct_in(mut cands: Vec<(f64, Vec<f64>)>, n: usize, key: impl Fn(&[f64]) -> Vec<f64>, sep: f64) -> Vec<Vec<f64>> {
    cands.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut starts: Vec<Vec<f64>> = Vec::new();
    let mut keys: Vec<Vec<f64>> = Vec::new();
    for (_, p) in cands {
        let p: Vec<f64> = p.iter().map(|x| x.clamp(0.0, 1.0)).collect();
        let k = key(&p);
        if keys.iter().all(|q| q.iter().zip(&k).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt() > sep) {
            keys.push(k);
            starts.push(p);
        }
        if starts.len() >= n.max(1) {
            break;
        }
    }
    starts
}

fn distinct_starts(mut cands: Vec<(f64, Vec<f64>)>, n: usize) -> Vec<Vec<f64>> {
    cands.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut starts: Vec<Vec<f64>> = Vec::new();
    for (_, p) in cands {
        let far = starts.iter().all(|s| s.iter().zip(&p).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt() > 0.15);
        if far {
            starts.push(p.iter().map(|x| x.clamp(0.0, 1.0)).collect());
        }
        if starts.len() >= n.max(1) {
            break;
        }
    }
    starts
}

/// [`optimize_warm`] for a densely sampled trial: the search runs on the problem's
/// [`TrialProblem::coarsened`] stand-in, and its result is finished on every sample by the
/// final Levenberg-Marquardt (never worse on the full cost than the stand-in's optimum).
/// Without a stand-in, [`optimize_warm`] on the problem itself. Returns the optimum and, with a
/// stand-in, its sample stride and number of simulations.
pub fn optimize_dense<const N: usize>(
    problem: &TrialProblem<N>,
    settings: &OptimizerSettings,
    seed: u64,
    warm: &[Vec<f64>],
) -> Result<(Optimum, Option<StandIn>), ArgminError> {
    let Some(coarse) = problem.coarsened() else {
        return Ok((optimize_warm(problem, settings, seed, warm)?, None));
    };
    let o = optimize_warm(&coarse, settings, seed, warm)?;
    let stride = problem.out_times.len().div_ceil(coarse.out_times.len().max(1));
    Ok((finish(problem, o.unit), Some(StandIn { stride, simulations: coarse.evaluations() })))
}

/// The final Levenberg-Marquardt of every search from the unit point `unit`, on the full cost in
/// all parameters; never worse than `unit` itself.
fn finish<const N: usize>(problem: &TrialProblem<N>, unit: Vec<f64>) -> Optimum {
    let lm = super::lm::LmSettings { max_iters: FINAL_LM_ITERS, fd_step: FINAL_LM_FD_STEP, rel_tol: FINAL_LM_REL_TOL };
    let at = problem.cost_unit(&unit);
    let b = super::lm::polish(problem, &unit, &lm);
    if b.cost <= at {
        b
    } else {
        Optimum { cost: at, unit }
    }
}

/// The stand-in [`optimize_dense`] searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StandIn {
    /// Every `stride`-th sample.
    pub stride: usize,
    /// Its simulations.
    pub simulations: u64,
}

/// [`describe`] plus, for a search on a stand-in, what it was.
pub fn describe_dense(s: &OptimizerSettings, profiled: bool, stand_in: Option<StandIn>) -> String {
    let d = describe(s, profiled);
    match stand_in {
        None => d,
        Some(si) => format!(
            "{d}; the search ran on every {}-th sample of the trial and its pulse (a stand-in at about {:.0} Hz), and its result was finished on every sample by the same Levenberg-Marquardt (at most {} Jacobians)",
            si.stride,
            1.0 / SEARCH_DT_S,
            FINAL_LM_ITERS
        ),
    }
}

/// [`optimize`] with warm starts (unit-cube points, e.g. a simpler structure's optimum with the
/// added parameters at their no-effect values). Where the profile applies and no warm start is
/// given this is [`optimize`]; otherwise [`optimize_local`].
pub fn optimize_warm<const N: usize>(problem: &TrialProblem<N>, settings: &OptimizerSettings, seed: u64, warm: &[Vec<f64>]) -> Result<Optimum, ArgminError> {
    if problem.has_profile() && warm.is_empty() {
        optimize(problem, settings, seed)
    } else {
        optimize_local(problem, settings, seed, warm)
    }
}

/// Independent swarms of [`optimize_local`].
pub const LOCAL_SWARMS: u64 = 8;

/// Results of [`optimize_local`]'s short polish that are polished on.
pub const LOCAL_KEEP: usize = 3;

/// Per swarm of [`optimize_local`]: particles and iterations for `s` (a quarter of the particles
/// and 3/7 of the iterations of one swarm on the profile: 16 x 15 at the default, so that the
/// eight swarms together evaluate about as often as one 64 x 35 swarm).
fn local_swarm_size(s: &OptimizerSettings) -> (usize, u64) {
    ((s.particles / 4).max(4), (s.iterations * 3 / 7).max(1))
}

/// Jacobians of [`optimize_local`]'s short polish of every start and of the long polish of the
/// best: `polish_iterations` / 10 (at least 3) and x 3/5 (at least 5): 10 and 60 at the default.
fn local_lm_iters(s: &OptimizerSettings) -> (usize, usize) {
    ((s.polish_iterations / 10).max(3) as usize, (s.polish_iterations * 3 / 5).max(5) as usize)
}

/// The search of problems without the profile (free extension parameters, lags, contacts, an
/// imperfect internal model). The cost of a rich structure on a body it does not match has many
/// basins, and one swarm collapses onto one of them (on the shipped mismatched braking series
/// with the `seat` structure the fits of seeds 0, 1 and 2 summed to 2.03, 1.78 and 2.53 with one
/// 64 x 35 swarm and three polished starts; the best of all runs to 1.31). So: [`LOCAL_SWARMS`]
/// independent small swarms (argmin's particle swarm over the unit cube, seeds derived from
/// `seed`), each giving its `polish_starts` best distinct candidates; every start (the warm
/// starts first) polished briefly by the bounded, re-weighted Levenberg-Marquardt of
/// [`super::lm`]; the [`LOCAL_KEEP`] best distinct results polished on; the best is returned
/// (swarms and polishes in parallel, results in start order, so the outcome does not depend on
/// the thread count). The result is never worse than the best warm start.
pub fn optimize_local<const N: usize>(problem: &TrialProblem<N>, settings: &OptimizerSettings, seed: u64, warm: &[Vec<f64>]) -> Result<Optimum, ArgminError> {
    let d = problem.space.dim();
    let mut starts: Vec<Vec<f64>> = warm.iter().map(|w| w.iter().map(|x| x.clamp(0.0, 1.0)).collect()).collect();
    if settings.particles > 0 && settings.iterations > 0 {
        let (particles, iterations) = local_swarm_size(settings);
        let swarms: Vec<u64> = (0..LOCAL_SWARMS).collect();
        let found = swarms
            .par_iter()
            .map(|&k| -> Result<Vec<Vec<f64>>, ArgminError> {
                let rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed ^ k.wrapping_mul(0x9e37_79b9_7f4a_7c15));
                let pso = ParticleSwarm::new((vec![0.0; d], vec![1.0; d]), particles).with_rng_generator(rng);
                let res = Executor::new(UnitCost(problem), pso).configure(|s| s.max_iters(iterations)).run()?;
                Ok(distinct_starts(swarm_candidates(res.state()), settings.polish_starts))
            })
            .collect::<Result<Vec<_>, _>>()?;
        starts.extend(found.into_iter().flatten());
    }
    if starts.is_empty() {
        starts.push(vec![0.5; d]);
    }
    let (short, long) = local_lm_iters(settings);
    let lm = super::lm::LmSettings { max_iters: short, ..Default::default() };
    let mut brief: Vec<Optimum> = starts.par_iter().map(|s| super::lm::polish(problem, s, &lm)).collect();
    brief.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    let mut kept: Vec<Optimum> = Vec::with_capacity(LOCAL_KEEP);
    for o in brief {
        if kept.len() < LOCAL_KEEP && kept.iter().all(|k| dist(&k.unit, &o.unit) > DISTINCT_OPTIMA) {
            kept.push(o);
        }
    }
    let lm = super::lm::LmSettings { max_iters: long, ..Default::default() };
    let outs: Vec<Optimum> = kept.par_iter().map(|o| super::lm::polish(problem, &o.unit, &lm)).collect();
    let mut best: Option<Optimum> = None;
    for o in outs {
        if best.as_ref().is_none_or(|x| o.cost < x.cost) {
            best = Some(o);
        }
    }
    Ok(best.expect("at least one start"))
}

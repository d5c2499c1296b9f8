//! The optimiser: argmin's particle swarm (global phase, seeded, its cost evaluations spread
//! over rayon's pool), then argmin's Nelder-Mead (local polish, bounded by clamping plus a
//! quadratic penalty), each polish restarted once from its own result with a fresh simplex.
//!
//! Where the profile applies ([`TrialProblem::has_profile`]: perfect internal model,
//! `perceived` feedforward), the swarm searches the profiled cost over the outer coordinates
//! (low gains, Tr) in a box 15 % wider than the unit cube, clamped onto it; a scan of Tr at five
//! points and two corner starts (every `kp_low` at its lower and at its upper bound) join the
//! starts that are distinct in Tr; the polished best two are polished once more jointly in all
//! parameters on the full cost ([`optimize`]). Otherwise the swarm works on the full cost over
//! the unit cube and its best distinct particles, with any warm starts, are polished by the
//! bounded Levenberg-Marquardt of [`super::lm`] ([`optimize_local`]).

use super::problem::TrialProblem;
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
    /// Nelder-Mead: number of distinct starting points taken from the swarm's candidates (on the
    /// profiled cost: distinct in Tr, and two corner starts are added).
    pub polish_starts: usize,
    /// Nelder-Mead: iterations per run. Full cost: each start runs this many, then restarts with
    /// as many. Profiled cost: half of them, then a restart with a quarter, and this many in the
    /// final joint polish.
    pub polish_iterations: u64,
    /// Nelder-Mead: initial simplex edge in the unit cube.
    pub simplex_step: f64,
}

impl Default for OptimizerSettings {
    fn default() -> Self {
        OptimizerSettings { particles: 64, iterations: 35, polish_starts: 2, polish_iterations: 600, simplex_step: 0.08 }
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
        Ok(self.0.profile(&c).0)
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

/// The optimum found: unit-cube coordinates and cost.
#[derive(Debug, Clone)]
pub struct Optimum {
    /// Coordinates of the optimum in the unit cube, one per parameter in layout order.
    pub unit: Vec<f64>,
    /// Cost at the optimum.
    pub cost: f64,
}

fn nelder_mead<const N: usize>(problem: &TrialProblem<N>, start: &[f64], step: f64, iters: u64) -> Result<Optimum, ArgminError> {
    nelder_mead_on(UnitCost(problem), start, step, iters, |u| problem.cost_unit(u))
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
    let rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
    let pso = ParticleSwarm::new((vec![-SWARM_MARGIN; d], vec![1.0 + SWARM_MARGIN; d]), settings.particles).with_rng_generator(rng);
    let res = Executor::new(ClampedProfileCost(problem), pso).configure(|s| s.max_iters(settings.iterations)).run()?;
    let mut cands = swarm_candidates(res.state());
    // A swarm collapses onto one reaction time; a scan of Tr (the swarm's best low gains with Tr
    // at five points of its range, bounds included) keeps other basins of Tr among the starts.
    if let Some(best) = cands.iter().min_by(|a, b| a.0.total_cmp(&b.0)).map(|c| c.1.clone()) {
        let scan: Vec<Vec<f64>> = [0.0, 0.25, 0.5, 0.75, 1.0]
            .iter()
            .map(|&tr| {
                let mut p: Vec<f64> = best.iter().map(|x| x.clamp(0.0, 1.0)).collect();
                p[lay.reaction_time_outer] = tr;
                p
            })
            .collect();
        let costs: Vec<f64> = scan.par_iter().map(|p| problem.profile(p).0).collect();
        cands.extend(costs.into_iter().zip(scan));
    }
    // The cost is multimodal mainly in Tr (the low gains lie in flat valleys): the starts are the
    // best particle and the best ones whose Tr differs from every chosen start's.
    let mut starts = distinct_in(cands, settings.polish_starts, |p| vec![p[p.len() - 1]], 0.12);
    // Fits often sit on a bound of the weakly determined low gains (the thesis' tables show it
    // again and again): also start from the best point with every proportional low gain at its
    // lower and at its upper bound.
    if let Some(b) = starts.first().cloned() {
        for corner in [0.0, 1.0] {
            let mut c = b.clone();
            for &i in &lay.kp_low_outer {
                c[i] = corner;
            }
            starts.push(c);
        }
    }
    // Polish every start on the profile and restart each once, then polish the two best jointly in all
    // parameters.
    // The starts are independent: polished in parallel (results in start order, so the outcome
    // does not depend on the thread count).
    let mut polished: Vec<Optimum> = starts
        .par_iter()
        .map(|s| -> Result<Optimum, ArgminError> {
            let a = nelder_mead_on(ProfileCost(problem), s, settings.simplex_step, settings.polish_iterations / 2, |u| problem.profile(u).0)?;
            // Restart with a fresh simplex: escapes a collapsed simplex in flat valleys.
            let b = nelder_mead_on(ProfileCost(problem), &a.unit, settings.simplex_step, settings.polish_iterations / 4, |u| problem.profile(u).0)?;
            Ok(if b.cost <= a.cost { b } else { a })
        })
        .collect::<Result<_, _>>()?;
    polished.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    let finals: Vec<Optimum> = polished
        .par_iter()
        .take(2)
        .map(|a| -> Result<Optimum, ArgminError> {
            let full = problem.profile(&a.unit).1;
            let full_cost = problem.cost_unit(&full);
            let b = nelder_mead(problem, &full, settings.simplex_step * 0.25, settings.polish_iterations)?;
            Ok(if b.cost <= full_cost { b } else { Optimum { cost: full_cost, unit: full } })
        })
        .collect::<Result<_, _>>()?;
    let mut best: Option<Optimum> = None;
    for o in finals {
        if best.as_ref().is_none_or(|x| o.cost < x.cost) {
            best = Some(o);
        }
    }
    Ok(best.expect("at least one start"))
}

/// What [`optimize`] does with `s`, in words (written into every fit file).
pub fn describe(s: &OptimizerSettings, profiled: bool) -> String {
    if profiled {
        format!(
            "profiled cost: for given low gains and Tr the motion up to tp is integrated once and each segment's high gains are found by its own 2-D search (6x6 grid, then Nelder-Mead) on closed-form responses; \
             argmin ParticleSwarm ({} particles, {} iterations, seeded Xoshiro256++) over the outer coordinates (low gains in log space, Tr) in a box {:.0} % wider than the bounds, clamped onto them; \
             a scan of Tr at five points with the swarm's best low gains; argmin NelderMead on the profile ({} + {} iterations, restarted once) from the {} best candidates with distinct Tr and from two corner starts (every kp_low at its lower, and at its upper bound), in parallel; \
             a final NelderMead ({} iterations) on the full cost in all parameters from the two best; bounded by clamping plus a quadratic penalty",
            s.particles,
            s.iterations,
            100.0 * SWARM_MARGIN,
            s.polish_iterations / 2,
            s.polish_iterations / 4,
            s.polish_starts,
            s.polish_iterations
        )
    } else {
        format!(
            "argmin ParticleSwarm ({} particles, {} iterations, seeded Xoshiro256++) over the unit cube (gains in log space) for candidates; the warm starts (--warm-from) and the {} best distinct particles each polished by a bounded, re-weighted Levenberg-Marquardt (channels weighted w_c / (2 RMSE_c scale_c) at each iterate, so that its Gauss-Newton model has the gradient of the cost; forward-difference Jacobian in the unit cube, steps projected onto the bounds with an active set, accepted only when the cost falls; at most {} Jacobians), in parallel; the best is kept",
            s.particles,
            s.iterations,
            s.polish_starts,
            (s.polish_iterations / 15).max(5)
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

/// The search of problems without the profile (free extension parameters, lags, contacts, an
/// imperfect internal model): argmin's particle swarm over the unit cube gives candidates; the
/// warm starts and the `polish_starts` best distinct candidates are each polished by the bounded,
/// re-weighted Levenberg-Marquardt of [`super::lm`] (in parallel, results in start order); the
/// best is returned. The result is never worse than the best warm start.
pub fn optimize_local<const N: usize>(problem: &TrialProblem<N>, settings: &OptimizerSettings, seed: u64, warm: &[Vec<f64>]) -> Result<Optimum, ArgminError> {
    let d = problem.space.dim();
    let mut starts: Vec<Vec<f64>> = warm.iter().map(|w| w.iter().map(|x| x.clamp(0.0, 1.0)).collect()).collect();
    if settings.particles > 0 && settings.iterations > 0 {
        let rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let pso = ParticleSwarm::new((vec![0.0; d], vec![1.0; d]), settings.particles).with_rng_generator(rng);
        let res = Executor::new(UnitCost(problem), pso).configure(|s| s.max_iters(settings.iterations)).run()?;
        starts.extend(distinct_starts(swarm_candidates(res.state()), settings.polish_starts));
    }
    if starts.is_empty() {
        starts.push(vec![0.5; d]);
    }
    let lm = super::lm::LmSettings { max_iters: (settings.polish_iterations / 15).max(5) as usize, ..Default::default() };
    let outs: Vec<Optimum> = starts.par_iter().map(|s| super::lm::polish(problem, s, &lm)).collect();
    let mut best: Option<Optimum> = None;
    for o in outs {
        if best.as_ref().is_none_or(|x| o.cost < x.cost) {
            best = Some(o);
        }
    }
    Ok(best.expect("at least one start"))
}

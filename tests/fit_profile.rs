//! The profiled cost (closed-form high-gain phase, inner search per segment) equals the full
//! cost (the simulator's own fast path) at the profile's optimum, for several shipped trials of
//! both the matched and the mismatched series. Both go through `sim::closed_form`, but the
//! profile sums its four-sample chunks with `P^k` while the simulator steps `P` sample by sample,
//! and the RMSEs are summed in other orders: they agree to rounding, far inside 1e-9 relative.

use occufit::data::load_dataset;
use occufit::fit::optimize::{optimize, OptimizerSettings};
use occufit::fit::{build_problem, jobs, FitSettings, RunOptions};
use std::path::Path;

#[test]
fn profiled_cost_equals_full_cost_at_the_profile_optimum() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data");
    let settings = FitSettings {
        optimizer: OptimizerSettings { particles: 16, iterations: 8, polish_starts: 1, polish_iterations: 120, simplex_step: 0.08, probe_starts: 0 },
        ..Default::default()
    };
    let mut checked = 0;
    for (ds, ids) in [("seriesA-braking12-matched", ["V01", "V07", "V15"]), ("seriesA-braking12-mismatched", ["V03", "V11", "V20"])] {
        let ds = load_dataset(&root.join(ds)).unwrap();
        let opts = run_options(&settings, &ids);
        for job in jobs(&ds, &opts).unwrap() {
            let problem = build_problem::<2>(&job, &settings).unwrap();
            assert!(problem.has_profile(), "the default template has the closed form");
            let opt = optimize(&problem, &settings.optimizer, 7).unwrap();
            let lay = problem.space.layout.profile();
            let outer: Vec<f64> = lay.outer.iter().map(|&i| opt.unit[i]).collect();
            let (profiled, full) = problem.profile(&outer);
            let direct = problem.cost_unit(&full);
            let rel = (profiled - direct).abs() / direct;
            assert!(rel < 1e-9, "{}: profiled {profiled} vs full {direct} (rel {rel:e})", job.trial.id);
            // And away from the optimum: a point of the outer box that the optimiser did not choose.
            let other: Vec<f64> = outer.iter().enumerate().map(|(i, u)| (u + 0.37 * (i as f64 + 1.0)) % 1.0).collect();
            let (profiled, full) = problem.profile(&other);
            let direct = problem.cost_unit(&full);
            assert!((profiled - direct).abs() / direct < 1e-9, "{}: away from the optimum, profiled {profiled} vs full {direct}", job.trial.id);
            checked += 1;
        }
    }
    assert_eq!(checked, 6);
}

/// Options of a fit of the trials `ids` (nothing is written).
fn run_options(settings: &FitSettings, ids: &[&str]) -> RunOptions {
    RunOptions {
        out_dir: std::env::temp_dir(),
        template: None,
        template_path: None,
        settings: settings.clone(),
        threads: None,
        trials: Some(ids.iter().map(|s| s.to_string()).collect()),
        force: true,
        shard: None,
        merge: false,
        planes: None,
    }
}

fn problem_of(dataset: &str, id: &str) -> occufit::fit::problem::TrialProblem<2> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("volunteer_data");
    let ds = load_dataset(&root.join(dataset)).unwrap();
    let settings = FitSettings::default();
    let opts = run_options(&settings, &[id]);
    let job = &jobs(&ds, &opts).unwrap()[0];
    build_problem::<2>(job, &settings).unwrap()
}

/// The profile is the minimum over the high gains: at outer points spread over the box, no point
/// of a dense 41 x 41 grid over one segment's (kp_high, kd_high), bounds included, the other
/// segment's left at the profile's choice, is lower than the fine profile (beyond 1e-9 relative,
/// the inner search's stopping rule), and the search's profile is within 0.5 % of it and equal on
/// at least 90 % of the points. With light damping the squared error ripples in the frequency
/// and has several minima (the lane change's head): a grid-then-local search that starts from one
/// coarse cell missed the lowest by up to 1.4 %; narrow basins at low Kp (V14's head at Kp 3 to 4)
/// can still fall between the search grid's lines.
#[test]
fn the_profile_is_the_minimum_over_the_high_gains() {
    let (mut checked, mut equal) = (0, 0);
    for (ds, id) in [
        ("seriesB-lanechange50-mismatched", "V10"),
        ("seriesB-lanechange50-mismatched", "V14"),
        ("seriesB-lanechange50-mismatched", "V03"),
        ("seriesA-braking12-mismatched", "V05"),
        ("seriesA-braking12-mismatched", "V17"),
        ("seriesA-braking12-matched", "V11"),
    ] {
        let problem = problem_of(ds, id);
        let lay = problem.space.layout.profile();
        for k in 0..8 {
            // A fixed spread of outer points (low gains and Tr), faces of the box included.
            let outer: Vec<f64> = (0..lay.outer_dim()).map(|i| ((k as f64 * 0.618 + i as f64 * 0.377) % 1.0 * 1.2 - 0.1).clamp(0.0, 1.0)).collect();
            let (fine, full) = problem.profile_fine(&outer);
            let (fast, _) = problem.profile(&outer);
            for &(ikp, ikd) in &lay.inner {
                let mut best = (f64::INFINITY, 0.0, 0.0);
                for a in 0..=40 {
                    for b in 0..=40 {
                        let mut u = full.clone();
                        u[ikp] = a as f64 / 40.0;
                        u[ikd] = b as f64 / 40.0;
                        let c = problem.cost_unit(&u);
                        if c < best.0 {
                            best = (c, u[ikp], u[ikd]);
                        }
                    }
                }
                let v = problem.space.values(&full);
                assert!(
                    fine <= best.0 * (1.0 + 1e-9),
                    "{ds} {id} outer {outer:?}: fine profile {fine} (kp {}, kd {}) above the grid point (kp {}, kd {})'s cost {}",
                    v[ikp],
                    v[ikd],
                    problem.space.value(ikp, best.1),
                    problem.space.value(ikd, best.2),
                    best.0
                );
            }
            assert!(fast <= fine * 1.005, "{ds} {id} outer {outer:?}: search profile {fast} vs fine {fine}");
            equal += usize::from(fast <= fine * (1.0 + 1e-9));
            checked += 1;
        }
    }
    assert_eq!(checked, 48);
    assert!(equal * 10 >= checked * 9, "search profile equal to the fine one on {equal} of {checked} points");
}

/// At the SciPy reference's optimum of the lane change's V10 (`tools/scipy_ref/results`), the
/// profile at its low gains and Tr is the cost at its parameters (the head's high gains there,
/// kp 95.5 and kd on its lower bound, are the lowest of four minima of that channel's error).
#[test]
fn the_profile_finds_the_lane_change_v10_reference_high_gains() {
    let problem = problem_of("seriesB-lanechange50-mismatched", "V10");
    let values = [64.971145, 0.5, 23.830599, 0.5, 250.0, 11.216038, 95.51552, 0.5, 0.091484307];
    let u: Vec<f64> = values.iter().enumerate().map(|(i, &v)| problem.space.unit(i, v).clamp(0.0, 1.0)).collect();
    let at_reference = problem.cost_unit(&u);
    let lay = problem.space.layout.profile();
    let outer: Vec<f64> = lay.outer.iter().map(|&i| u[i]).collect();
    let (profiled, _) = problem.profile(&outer);
    assert!(profiled <= at_reference * (1.0 + 1e-9), "profile {profiled} vs the reference's parameters {at_reference}");
    assert!(at_reference - profiled < 1e-6 * at_reference, "profile {profiled} far below the reference's optimum {at_reference}: not the reference's point");
}

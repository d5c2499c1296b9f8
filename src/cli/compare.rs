//! `occufit compare <dataset> [--candidates forward | --models A.json,B.json] [--out DIR]`: let
//! the data choose the body: forward selection over the mechanisms (`compare`).

use super::flags::{RunFlags, SearchFlags};
use crate::compare::combined::Outcome25;
use crate::compare::{run_compare, Candidates, CompareFile, CompareOptions, Outcome};
use crate::error::Result;
use std::path::PathBuf;

/// Which built-in candidate set.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum CandidateSet {
    /// Forward selection from the base model over the mechanisms: activation lag, second lag,
    /// head reference weight, L4/L5 and C7/T1 passive joints, backrest or lateral supports,
    /// belt (with a shoulder belt), neural delay (`ladder` is accepted for it)
    #[value(alias = "ladder")]
    Forward,
}

/// Arguments of `occufit compare`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (dataset.json plus one CSV per trial)
    pub dataset: PathBuf,
    /// The built-in candidates
    #[arg(long, value_enum, default_value_t = CandidateSet::Forward, conflicts_with = "models")]
    pub candidates: CandidateSet,
    /// Candidate templates instead of the forward selection (comma separated model files, simplest first; each warm-started from the one before)
    #[arg(long, value_delimiter = ',')]
    pub models: Option<Vec<PathBuf>>,
    /// Output folder (default: fits/<dataset folder name>/compare/)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The search of every candidate's fits
    #[command(flatten)]
    pub search: SearchFlags,
    /// The run
    #[command(flatten)]
    pub run: RunFlags,
}

/// A plain-text table of the comparison.
pub fn table_text(f: &CompareFile) -> String {
    let mut s = format!(
        "{:<4} {:<30} {:>6} {:>10} {:>8} {:>8} {:>9}  {}\n",
        "step", "candidate", "params", "BIC", "cost", "at bound", "predicts", "median ISO/TS 18571 (share >= 0.8 / >= 0.7)"
    );
    let last = f.final_fits.as_ref().map(|c| (c, true));
    for (c, fin) in f.candidates.iter().map(|c| (c, false)).chain(last) {
        let t = &c.totals;
        let iso: Vec<String> = t
            .channels
            .iter()
            .map(|(n, x)| format!("{n} {:.3} ({:.0} % / {:.0} %)", x.median_iso18571, 100.0 * x.fraction_ge_0_8, 100.0 * x.fraction_ge_0_7))
            .collect();
        s.push_str(&format!(
            "{:<4} {:<30} {:>6} {:>10.1} {:>8.4} {:>7.0}% {:>9}  {}{}\n",
            if fin { "fin".to_string() } else { c.step.to_string() },
            c.name,
            t.n_params_per_trial,
            t.bic,
            t.median_cost,
            100.0 * t.at_bound_fraction,
            t.prediction_mean_cost.map(|p| format!("{p:.4}")).unwrap_or_else(|| "-".into()),
            iso.join("; "),
            match (c.name == f.chosen, fin || f.final_fits.is_none()) {
                (true, true) => "   <- chosen",
                (true, false) => "   (chosen; selection fit)",
                _ => "",
            }
        ));
    }
    s
}

/// The comparison of a combined series (`compare::combined::run`: planes-apart, the 2.5D
/// kernels and the forward selection over the 2.5D mechanisms) with the options of these
/// arguments, every structure searched within the planar selection's wide bounds. The Python
/// module's `compare` calls this too.
///
/// Errors: `--models` (a combined series is compared over its own structures), invalid
/// settings, failures of the fits, and I/O errors.
pub fn run_combined(ds: &crate::data::Dataset, args: &Args, opts: &CompareOptions, obs: &dyn crate::observe::Observer) -> Result<Outcome25> {
    if args.models.is_some() {
        return Err(crate::error::Error::Invalid(
            "--models: a combined series is compared over its own three structures (planes-apart, planar, coupled); --models takes planar templates".into(),
        ));
    }
    let mut settings = crate::fit::settings::fit_settings(&opts.fit, None)?;
    settings.scale_by_subject = opts.scale_by_subject;
    // The planar selection's wide search bounds for every structure.
    settings.bounds = serde_json::from_value(crate::compare::mechanisms::wide_bounds()).map_err(|e| crate::error::Error::Invalid(e.to_string()))?;
    let run = crate::fit::RunOptions {
        out_dir: opts.out_dir.clone(),
        template: None,
        template_path: None,
        settings,
        threads: opts.threads,
        trials: None,
        force: opts.force,
        shard: opts.shard,
        merge: opts.merge,
        planes: None,
    };
    crate::compare::combined::run(ds, &run, opts, obs)
}

/// Run the comparison, write its files and print the table to standard error.
///
/// Errors: the dataset's and the templates' input errors, a combined maneuver, failures of the
/// fits, and I/O errors.
pub fn run(args: Args) -> Result<()> {
    let ds = crate::data::load_dataset(&args.dataset)?;
    let opts = options(&args)?;
    let out_dir = opts.out_dir.clone();
    let start = std::time::Instant::now();
    if ds.maneuver == crate::data::Maneuver::Combined {
        let c = match run_combined(&ds, &args, &opts, &super::progress::Stderr::new(args.run.quiet))? {
            Outcome25::Done(c) => c,
            Outcome25::Waiting { stage, candidates, fitted } => return waiting(&stage, &candidates, fitted, start, opts.merge),
        };
        eprintln!(
            "{:<28} {:>4} {:>12} {:>10} {:>6} {:>12}  share of rated channels with ISO/TS 18571 >= 0.8",
            "structure", "k", "BIC", "dBIC", "best", "median cost"
        );
        for k in &c.candidates {
            let shares: Vec<String> = k.rated_0_8.iter().map(|(ch, (s, n))| format!("{ch} {:.0} % of {n}", 100.0 * s)).collect();
            eprintln!(
                "{:<28} {:>4} {:>12.1} {:>10.1} {:>6} {:>12.4}  {}{}",
                k.name,
                k.n_parameters,
                k.bic,
                k.delta_bic,
                k.trials_best,
                k.median_cost,
                shares.join("; "),
                match (k.name == c.chosen, c.chosen_fits_dir.is_some(), k.name.ends_with(crate::compare::combined::PASS_SUFFIX)) {
                    (true, true, _) => "   (chosen; selection fit)",
                    (true, false, _) | (_, _, true) => "   <- chosen",
                    _ => "",
                }
            );
        }
        for (name, d, better, taken) in &c.steps {
            eprintln!("step {name}: BIC {d:+.1} against its parent, lower in {better} trials: {}", if *taken { "added" } else { "not taken" });
        }
        if let Some(d) = c.final_delta_bic_vs_planes_apart {
            eprintln!("the selected 2.5D structure against planes-apart (common samples): BIC {d:+.1}");
        }
        if let Some(d) = c.final_delta_bic_vs_planes_apart_with_mechanisms {
            eprintln!("the selected 2.5D structure against planes-apart with its mechanisms (common samples): BIC {d:+.1}");
        }
        if let (Some(d), Some(sel)) = (c.final_delta_bic_vs_planes_apart_selected, &c.planes_apart_selection) {
            let per: Vec<String> = sel.iter().map(|(p, s)| format!("{p} {s}")).collect();
            eprintln!("the selected 2.5D structure against planes-apart-selected ({}; common samples): BIC {d:+.1}", per.join(", "));
        }
        eprintln!("chosen: {}; in {:.1} s; results in {}", c.chosen, start.elapsed().as_secs_f64(), out_dir.join("compare.json").display());
        return Ok(());
    }
    match run_compare(&ds, &opts, &super::progress::Stderr::new(args.run.quiet))? {
        Outcome::Done(f) => {
            eprint!("{}", table_text(&f));
            for st in &f.steps {
                eprintln!(
                    "step {}: from {} the best is {} (BIC {:+.1}, lower in {} of {} trials): {}",
                    st.step,
                    st.from,
                    st.best,
                    st.delta_bic,
                    st.trials_better,
                    f.candidates.first().map_or(0, |c| c.trials.len()),
                    if st.accepted { "added" } else { "not supported, the selection stops" }
                );
            }
            eprintln!("chosen: {}; in {:.1} s; results in {}", f.chosen, start.elapsed().as_secs_f64(), out_dir.join("compare.json").display());
            Ok(())
        }
        Outcome::Waiting { step, candidates, fitted } => waiting(&format!("step {step}"), &candidates, fitted, start, opts.merge),
    }
}

/// Say where a sharded comparison waits; a merge exits with status 3.
fn waiting(stage: &str, candidates: &[String], fitted: bool, start: std::time::Instant, merge: bool) -> Result<()> {
    eprintln!(
        "{} {stage} ({}) in {:.1} s; the comparison goes on once every shard of this stage is fitted: run the shards again, then `occufit compare --merge` (exit status 3 until the comparison is done)",
        if fitted { "fitted this shard of" } else { "no fits to merge yet for" },
        candidates.join(", "),
        start.elapsed().as_secs_f64()
    );
    if merge {
        std::process::exit(3);
    }
    Ok(())
}

/// The library's options of a comparison with these arguments (the Python module's `compare`
/// calls this too).
///
/// Errors: an invalid `--window-s`.
pub fn options(args: &Args) -> Result<CompareOptions> {
    if let Some(w) = args.search.window_s {
        super::flags::check_window(w)?;
    }
    let candidates = match (&args.models, args.candidates) {
        (Some(m), _) => Candidates::Models(m.clone()),
        (None, CandidateSet::Forward) => Candidates::Forward,
    };
    Ok(CompareOptions {
        out_dir: args.out.clone().unwrap_or_else(|| crate::fit::default_fits_dir(&args.dataset).join("compare")),
        candidates,
        fit: args.search.fit_options(),
        scale_by_subject: args.search.scale_by_subject,
        threads: args.run.threads,
        force: args.run.force,
        shard: args.run.shard,
        merge: args.run.merge,
    })
}

//! `occufit rate`: ISO/TS 18571 objective rating of one curve against another.

use crate::data::read_curve;
use crate::error::{Error, Result};
use crate::rating::{self, Iso18571};
use std::path::PathBuf;

/// Arguments of `occufit rate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reference curve T (CSV with `time_s` and one value column), e.g. the volunteer or a
    /// corridor median
    #[arg(long, value_name = "T.csv")]
    pub reference: PathBuf,
    /// Comparison curve C (CSV with `time_s` and one value column), e.g. the simulation
    #[arg(long, value_name = "C.csv")]
    pub comparison: PathBuf,
    /// Print JSON `{"corridor", "phase", "magnitude", "slope", "overall", "grade"}` instead of a table
    #[arg(long)]
    pub json: bool,
}

/// Read both curves, rate the comparison against the reference (ISO/TS 18571) and print the
/// rating as a table or JSON to standard output.
///
/// Errors: input errors of either CSV file; `Error::Invalid` when the curves cannot be rated
/// (e.g. no common time span).
pub fn run(args: Args) -> Result<()> {
    let (tt, tv, _) = read_curve(&args.reference)?;
    let (ct, cv, _) = read_curve(&args.comparison)?;
    let names = (args.reference.display().to_string(), args.comparison.display().to_string());
    let r = rate_named((&tt, &tv), (&ct, &cv), (&names.0, &names.1))?;
    let text = if args.json { json(&r)? } else { table(&r) };
    super::emit(None, &text)
}

/// Rate `comparison` against `reference` (time, values), naming them as `names` (reference,
/// comparison) when they cannot be rated. The Python module's `rate` calls this too.
///
/// Errors: `Error::Invalid` when the curves cannot be rated (e.g. no common time span).
pub fn rate_named(reference: (&[f64], &[f64]), comparison: (&[f64], &[f64]), names: (&str, &str)) -> Result<Iso18571> {
    rating::rate(reference, comparison).map_err(|e| match e {
        Error::Invalid(m) => Error::Invalid(format!("cannot rate {} against {}: {m}", names.1, names.0)),
        other => other,
    })
}

/// The JSON object of a rating, with a trailing newline.
pub fn json(r: &Iso18571) -> Result<String> {
    let mut s = serde_json::to_string_pretty(r).map_err(|e| Error::Invalid(format!("cannot serialise the rating: {e}")))?;
    s.push('\n');
    Ok(s)
}

/// The plain-text table of a rating.
pub fn table(r: &Iso18571) -> String {
    let mut s = String::new();
    s.push_str("ISO/TS 18571 rating\n");
    s.push_str(&format!("  corridor   Z    {:.3}  (weight 0.4)\n", r.corridor));
    s.push_str(&format!("  phase      E_P  {:.3}  (weight 0.2, shift {} samples at 10 kHz)\n", r.phase, r.shift_samples));
    s.push_str(&format!("  magnitude  E_M  {:.3}  (weight 0.2)\n", r.magnitude));
    s.push_str(&format!("  slope      E_S  {:.3}  (weight 0.2)\n", r.slope));
    s.push_str(&format!("  overall    R    {:.3}  {}\n", r.overall, r.grade));
    s
}

//! The report's section on model structures: the candidates `occufit compare` fitted, a plot
//! of the criterion and the ratings per step, and the chosen structure.

use super::markup::esc;
use super::plot::{render, Line, Plot};
use crate::compare::{CandidateEntry, CompareFile};
use crate::error::Result;

/// Colours of the ratings' lines, one per channel.
const COLORS: [(u8, u8, u8); 4] = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189)];

/// The HTML of the section (heading `id="structures"`).
pub fn section(f: &CompareFile) -> Result<String> {
    let mut h = String::from("<h2 id=\"structures\">Model structures</h2>\n");
    h.push_str(&format!(
        "<p class=\"note\">Every candidate was fitted to every trial (<code>occufit compare</code>). Chosen: <b>{}</b>. Rule: {}. Criteria: {}. Rated channels: {}.</p>\n",
        esc(&f.chosen),
        esc(&f.rule),
        esc(&f.information_formula),
        esc(&f.rated_channels)
    ));
    // Plot: the path of the selection (base, then each accepted step; with --models every
    // model in order) on a category axis: median ratings and the BIC change per trial.
    let path: Vec<&CandidateEntry> = if f.steps.is_empty() {
        f.candidates.iter().collect()
    } else {
        let mut v: Vec<&CandidateEntry> = f.candidates.iter().filter(|c| c.step == 0).take(1).collect();
        for st in f.steps.iter().filter(|s| s.accepted) {
            if let Some(c) = f.candidates.iter().find(|c| c.name == st.best) {
                v.push(c);
            }
        }
        v
    };
    let trials = f.candidates.first().map(|c| c.trials.len()).unwrap_or(1).max(1) as f64;
    let labels: Vec<String> = path
        .iter()
        .enumerate()
        .map(|(i, c)| match (i, c.parent.as_ref()) {
            (0, _) | (_, None) => c.name.clone(),
            (_, Some(p)) => {
                let added: Vec<&str> = c.name.split('+').filter(|m| !p.split('+').any(|x| x == *m)).collect();
                format!("+{}", added.join("+"))
            }
        })
        .collect();
    let mut p = Plot {
        title: if f.steps.is_empty() { "the given models in order".into() } else { "the forward selection, step by step".into() },
        x_label: "structure (each step adds the mechanism named)".into(),
        y_label: "median ISO/TS 18571; BIC change per trial / 100".into(),
        width: 1000,
        height: 360,
        x_categories: Some(labels),
        ..Default::default()
    };
    let steps_delta: Vec<(f64, f64)> = f.steps.iter().filter(|s| s.accepted).enumerate().map(|(i, s)| ((i + 1) as f64, s.delta_bic / trials / 100.0)).collect();
    if !steps_delta.is_empty() {
        p.lines.push(Line { points: steps_delta, color: (0, 0, 0), width: 2, dashed: true, label: Some("BIC change of the step per trial / 100".into()) });
    }
    let channels: Vec<String> = f.candidates.first().map(|c| c.totals.channels.keys().cloned().collect()).unwrap_or_default();
    for (k, ch) in channels.iter().enumerate() {
        p.lines.push(Line {
            points: path.iter().enumerate().filter_map(|(i, c)| c.totals.channels.get(ch).map(|x| (i as f64, x.median_iso18571))).collect(),
            color: COLORS[k % COLORS.len()],
            width: 2,
            dashed: false,
            label: Some(format!("{ch} median rating")),
        });
    }
    h.push_str(&render(&p)?);
    h.push_str("<table>\n<tr><th>step</th><th>candidate</th><th>added to</th><th>what it is</th><th>parameters per trial</th><th>total BIC</th><th>total AIC</th><th>median cost</th><th>at a search bound</th><th>at a physical limit</th><th>identified</th><th>prediction cost (same subject)</th>");
    for ch in &channels {
        h.push_str(&format!("<th>{} median rating (&ge; 0.8 / &ge; 0.7)</th>", esc(ch)));
    }
    h.push_str("<th>recorded belt force against the candidate's (median RMSE, rating; a check, not in the criterion)</th></tr>\n");
    let rows = f.candidates.iter().map(|c| (c, false)).chain(f.final_fits.iter().map(|c| (c, true)));
    for (c, fin) in rows {
        let t = &c.totals;
        let style = if c.name == f.chosen && (fin || f.final_fits.is_none()) { " style=\"font-weight:bold;background:#eef6ee\"" } else { "" };
        h.push_str(&format!(
            "<tr{style}><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.4}</td><td>{:.0} %</td><td>{:.0} %</td><td>{:.0} %</td><td>{}</td>",
            if fin { "final".to_string() } else { c.step.to_string() },
            esc(&c.name),
            esc(c.parent.as_deref().unwrap_or("-")),
            esc(&c.description),
            t.n_params_per_trial,
            t.bic,
            t.aic,
            t.median_cost,
            100.0 * t.at_bound_fraction,
            100.0 * t.at_limit_fraction,
            100.0 * t.identified_fraction,
            t.prediction_mean_cost.map(|x| format!("{x:.4} ({} trials)", t.prediction_trials)).unwrap_or_else(|| "no subject repeats".into())
        ));
        for ch in &channels {
            match t.channels.get(ch) {
                Some(x) => h.push_str(&format!("<td>{:.3} ({:.0} % / {:.0} %)</td>", x.median_iso18571, 100.0 * x.fraction_ge_0_8, 100.0 * x.fraction_ge_0_7)),
                None => h.push_str("<td></td>"),
            }
        }
        h.push_str(&match &t.belt_force_check {
            Some(b) => format!("<td>{:.3} kN, {:.2} ({} trials)</td>", b.median_rmse_kn, b.median_iso18571, b.trials),
            None => "<td></td>".into(),
        });
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    if !f.skipped.is_empty() {
        h.push_str("<p class=\"note\">Left out: ");
        h.push_str(&f.skipped.iter().map(|(n, why)| format!("<b>{}</b> ({})", esc(n), esc(why))).collect::<Vec<_>>().join("; "));
        h.push_str("</p>\n");
    }
    Ok(h)
}

//! The report's section on model structures: the candidates `occufit compare` fitted, a plot
//! of the criterion and the ratings per step, and the chosen structure.

use super::markup::esc;
use super::plot::{render, Line, Plot};
use crate::compare::CompareFile;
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
    // Plot: BIC relative to the lowest (per trial), and the median ratings, per step.
    let n = f.candidates.len();
    let min_bic = f.candidates.iter().map(|c| c.totals.bic).fold(f64::INFINITY, f64::min);
    let trials = f.candidates.first().map(|c| c.trials.len()).unwrap_or(1).max(1) as f64;
    let mut p = Plot {
        title: "criterion and ratings per candidate (x: step of the comparison)".into(),
        x_label: format!("candidate: {}", f.candidates.iter().enumerate().map(|(i, c)| format!("{i} {}", c.name)).collect::<Vec<_>>().join(", ")),
        y_label: "median ISO/TS 18571; BIC - min per trial / 100".into(),
        width: 1000,
        height: 360,
        ..Default::default()
    };
    p.lines.push(Line {
        points: f.candidates.iter().enumerate().map(|(i, c)| (i as f64, (c.totals.bic - min_bic) / trials / 100.0)).collect(),
        color: (0, 0, 0),
        width: 2,
        dashed: true,
        label: Some("(BIC - lowest BIC) per trial / 100".into()),
    });
    let channels: Vec<String> = f.candidates.first().map(|c| c.totals.channels.keys().cloned().collect()).unwrap_or_default();
    for (k, ch) in channels.iter().enumerate() {
        p.lines.push(Line {
            points: f.candidates.iter().enumerate().filter_map(|(i, c)| c.totals.channels.get(ch).map(|x| (i as f64, x.median_iso18571))).collect(),
            color: COLORS[k % COLORS.len()],
            width: 2,
            dashed: false,
            label: Some(format!("{ch} median rating")),
        });
    }
    p.x_range = Some((0.0, (n.max(2) - 1) as f64));
    h.push_str(&render(&p)?);
    h.push_str("<table>\n<tr><th>step</th><th>candidate</th><th>adds</th><th>parameters per trial</th><th>total BIC</th><th>total AIC</th><th>median cost</th><th>at a bound</th><th>identified</th><th>prediction cost (same subject)</th>");
    for ch in &channels {
        h.push_str(&format!("<th>{} median rating (&ge; 0.8 / &ge; 0.7)</th>", esc(ch)));
    }
    h.push_str("</tr>\n");
    for (i, c) in f.candidates.iter().enumerate() {
        let t = &c.totals;
        let style = if c.name == f.chosen { " style=\"font-weight:bold;background:#eef6ee\"" } else { "" };
        let desc = c.description.clone();
        h.push_str(&format!(
            "<tr{style}><td>{i}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.4}</td><td>{:.0} %</td><td>{:.0} %</td><td>{}</td>",
            esc(&c.name),
            esc(&desc),
            t.n_params_per_trial,
            t.bic,
            t.aic,
            t.median_cost,
            100.0 * t.at_bound_fraction,
            100.0 * t.identified_fraction,
            t.prediction_mean_cost.map(|x| format!("{x:.4} ({} trials)", t.prediction_trials)).unwrap_or_else(|| "no subject repeats".into())
        ));
        for ch in &channels {
            match t.channels.get(ch) {
                Some(x) => h.push_str(&format!("<td>{:.3} ({:.0} % / {:.0} %)</td>", x.median_iso18571, 100.0 * x.fraction_ge_0_8, 100.0 * x.fraction_ge_0_7)),
                None => h.push_str("<td></td>"),
            }
        }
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

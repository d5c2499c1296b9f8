//! Small SVG line plots with shaded bands (plotters, SVG backend, rendered to a string), for the
//! HTML report. Text is drawn as SVG `<text>` in the viewer's sans-serif font: no font file.

use crate::error::{Error, Result};
use plotters::prelude::*;

/// An RGB colour.
pub type Rgb = (u8, u8, u8);

/// A polyline.
#[derive(Debug, Clone)]
pub struct Line {
    /// Points `(x, y)` in data coordinates (time in s, angle in deg in the report), drawn in order.
    pub points: Vec<(f64, f64)>,
    /// Stroke colour.
    pub color: Rgb,
    /// Stroke width, px.
    pub width: u32,
    /// Draw dashed instead of solid.
    pub dashed: bool,
    /// Legend entry; `None`: not in the legend.
    pub label: Option<String>,
}

/// A shaded band between two curves on one time base; `None` cells break it.
#[derive(Debug, Clone)]
pub struct Band {
    /// Times of the bound samples (x).
    pub time_s: Vec<f64>,
    /// Lower bound at each time; `None` breaks the band.
    pub lower: Vec<Option<f64>>,
    /// Upper bound at each time; `None` breaks the band.
    pub upper: Vec<Option<f64>>,
    /// Fill colour.
    pub color: Rgb,
    /// Fill opacity, 0 (transparent) to 1 (opaque).
    pub opacity: f64,
    /// Legend entry; `None`: not in the legend.
    pub label: Option<String>,
}

/// A plot: bands first (in order), then lines.
#[derive(Debug, Clone, Default)]
pub struct Plot {
    /// Title above the plot.
    pub title: String,
    /// Label of the x axis (with its unit).
    pub x_label: String,
    /// Label of the y axis (with its unit).
    pub y_label: String,
    /// Width of the SVG, px.
    pub width: u32,
    /// Height of the SVG, px.
    pub height: u32,
    /// Shaded bands, drawn first, in order.
    pub bands: Vec<Band>,
    /// Lines, drawn over the bands, in order.
    pub lines: Vec<Line>,
    /// Fixed x range; default: the data's.
    pub x_range: Option<(f64, f64)>,
    /// A category axis: the x values 0, 1, 2, ... are these categories (ticks at the integers
    /// only, labelled by name); the x range is then (-0.5, n - 0.5).
    pub x_categories: Option<Vec<String>>,
}

impl Band {
    /// The contiguous runs where both bounds are known, as closed polygons.
    pub fn polygons(&self) -> Vec<Vec<(f64, f64)>> {
        let mut out = Vec::new();
        let mut run: Vec<(f64, f64, f64)> = Vec::new();
        let flush = |run: &mut Vec<(f64, f64, f64)>, out: &mut Vec<Vec<(f64, f64)>>| {
            if run.len() >= 2 {
                let mut p: Vec<(f64, f64)> = run.iter().map(|&(t, _, hi)| (t, hi)).collect();
                p.extend(run.iter().rev().map(|&(t, lo, _)| (t, lo)));
                out.push(p);
            }
            run.clear();
        };
        for ((t, lo), hi) in self.time_s.iter().zip(&self.lower).zip(&self.upper) {
            match (lo, hi) {
                (Some(lo), Some(hi)) if lo.is_finite() && hi.is_finite() => run.push((*t, *lo, *hi)),
                _ => flush(&mut run, &mut out),
            }
        }
        flush(&mut run, &mut out);
        out
    }
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

fn err<E: std::fmt::Display>(e: E) -> Error {
    Error::Invalid(format!("cannot draw a plot: {e}"))
}

/// The data range of a plot with a margin: ((x0, x1), (y0, y1)).
fn ranges(p: &Plot) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    let mut add = |x: f64, y: f64| {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    };
    for b in &p.bands {
        for poly in b.polygons() {
            for (x, y) in poly {
                add(x, y);
            }
        }
    }
    for l in &p.lines {
        for &(x, y) in &l.points {
            add(x, y);
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (-1.0, 1.0));
    }
    if let Some(r) = p.x_range {
        (x0, x1) = r;
    }
    if let Some(c) = &p.x_categories {
        (x0, x1) = (-0.5, c.len().max(1) as f64 - 0.5);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let (y0, y1) = if y1 - y0 < 1e-9 { (y0 - 1.0, y1 + 1.0) } else { (y0, y1) };
    let m = 0.06 * (y1 - y0);
    ((x0, x1), (y0 - m, y1 + m))
}

/// A legend entry: a band's swatch or a line's stroke, and its label.
struct Entry<'a> {
    label: &'a str,
    color: Rgb,
    /// A band's fill opacity; `None`: a line.
    fill: Option<f64>,
    width: u32,
    dashed: bool,
}

/// Legends of more entries than this are drawn below the plot, in columns, where they cover
/// no curve (a corridor plot has fifteen); shorter ones in the plot's upper left corner.
pub const LEGEND_INSIDE_MAX: usize = 4;
/// Width of a legend column below the plot, px.
const LEGEND_COLUMN_PX: u32 = 190;
/// Height of a legend row below the plot, px.
const LEGEND_ROW_PX: u32 = 18;

/// The legend below the plot: `(columns, rows, height px)` for `n` entries on a plot `width` wide.
pub fn legend_below(n: usize, width: u32) -> (u32, u32, u32) {
    if n <= LEGEND_INSIDE_MAX {
        return (0, 0, 0);
    }
    let cols = (width.saturating_sub(60) / LEGEND_COLUMN_PX).max(1).min(n as u32);
    let rows = (n as u32).div_ceil(cols);
    (cols, rows, rows * LEGEND_ROW_PX + 12)
}

/// Render `p` to an SVG document (a string starting with `<svg`): `p.height` for the plot, and
/// below it a legend of more than [`LEGEND_INSIDE_MAX`] entries.
pub fn render(p: &Plot) -> Result<String> {
    let mut entries: Vec<Entry> = Vec::new();
    for b in &p.bands {
        if let Some(l) = &b.label {
            entries.push(Entry { label: l, color: b.color, fill: Some(b.opacity), width: 0, dashed: false });
        }
    }
    for l in &p.lines {
        if let Some(lab) = &l.label {
            entries.push(Entry { label: lab, color: l.color, fill: None, width: l.width, dashed: l.dashed });
        }
    }
    let (_, rows, legend_h) = legend_below(entries.len(), p.width);
    let mut buf = String::new();
    {
        let whole = SVGBackend::with_string(&mut buf, (p.width, p.height + legend_h)).into_drawing_area();
        whole.fill(&WHITE).map_err(err)?;
        let (root, below) = whole.split_vertically(p.height);
        let ((x0, x1), (y0, y1)) = ranges(p);
        let mut chart = ChartBuilder::on(&root)
            .caption(&p.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        // Tick labels with as many decimals as the axis' span needs (a rating axis of 0 to 1
        // reads 0.2, 0.4, ..., not 0, 0, 1, 1).
        let y_dec = if y1 - y0 >= 20.0 {
            0
        } else if y1 - y0 >= 2.0 {
            1
        } else {
            2
        };
        let x_dec = if x1 - x0 >= 20.0 { 0 } else { 1 };
        let cats = p.x_categories.clone();
        let x_fmt = move |x: &f64| match &cats {
            Some(c) => {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < c.len() {
                    c[i as usize].clone()
                } else {
                    String::new()
                }
            }
            None => format!("{:.*}", x_dec, if x.abs() < 1e-9 { 0.0 } else { *x }),
        };
        let y_fmt = move |y: &f64| format!("{:.*}", y_dec, if y.abs() < 1e-9 { 0.0 } else { *y });
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(&p.x_label)
            .y_desc(&p.y_label)
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .label_style(("sans-serif", 12))
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt);
        if let Some(c) = &p.x_categories {
            mesh.x_labels(c.len().max(2));
        }
        mesh.draw().map_err(err)?;
        for b in &p.bands {
            let style = rgb(b.color).mix(b.opacity).filled();
            let polys: Vec<Polygon<(f64, f64)>> = b.polygons().into_iter().map(|pts| Polygon::new(pts, style)).collect();
            let anno = chart.draw_series(polys).map_err(err)?;
            if let Some(l) = &b.label {
                anno.label(l.as_str()).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], style));
            }
        }
        // The zero line.
        if y0 < 0.0 && y1 > 0.0 {
            chart.draw_series(LineSeries::new(vec![(x0, 0.0), (x1, 0.0)], RGBColor(160, 160, 160).stroke_width(1))).map_err(err)?;
        }
        for l in &p.lines {
            let style = rgb(l.color).stroke_width(l.width);
            let pts: Vec<(f64, f64)> = l.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite() && *x >= x0 && *x <= x1).collect();
            let anno = if l.dashed {
                chart.draw_series(DashedLineSeries::new(pts, 6, 4, style)).map_err(err)?
            } else {
                chart.draw_series(LineSeries::new(pts, style)).map_err(err)?
            };
            if let Some(lab) = &l.label {
                let (c, w, dashed) = (l.color, l.width, l.dashed);
                anno.label(lab.as_str()).legend(move |(x, y)| {
                    let end = if dashed { x + 8 } else { x + 18 };
                    PathElement::new(vec![(x, y), (end, y)], rgb(c).stroke_width(w))
                });
            }
        }
        if let Some(rows) = std::num::NonZeroU32::new(rows) {
            // Column by column, below the x axis' label.
            for (i, e) in entries.iter().enumerate() {
                let (c, r) = (i as u32 / rows, i as u32 % rows);
                let x = 60 + (c * LEGEND_COLUMN_PX) as i32;
                let y = 6 + (r * LEGEND_ROW_PX + LEGEND_ROW_PX / 2) as i32;
                match e.fill {
                    Some(o) => below.draw(&Rectangle::new([(x, y - 5), (x + 18, y + 5)], rgb(e.color).mix(o).filled())).map_err(err)?,
                    None => {
                        let st = rgb(e.color).stroke_width(e.width);
                        if e.dashed {
                            below.draw(&PathElement::new(vec![(x, y), (x + 7, y)], st)).map_err(err)?;
                            below.draw(&PathElement::new(vec![(x + 11, y), (x + 18, y)], st)).map_err(err)?;
                        } else {
                            below.draw(&PathElement::new(vec![(x, y), (x + 18, y)], st)).map_err(err)?;
                        }
                    }
                }
                below.draw(&Text::new(e.label.to_string(), (x + 24, y - 7), ("sans-serif", 12))).map_err(err)?;
            }
        } else if !entries.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(190, 190, 190))
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(err)?;
        }
        whole.present().map_err(err)?;
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_polygons_break_at_gaps() {
        let b = Band {
            time_s: vec![0.0, 1.0, 2.0, 3.0, 4.0],
            lower: vec![Some(0.0), Some(0.0), None, Some(1.0), Some(1.0)],
            upper: vec![Some(1.0), Some(2.0), Some(2.0), Some(3.0), Some(3.0)],
            color: (0, 0, 0),
            opacity: 0.5,
            label: None,
        };
        let p = b.polygons();
        assert_eq!(p.len(), 2);
        assert_eq!(p[0], vec![(0.0, 1.0), (1.0, 2.0), (1.0, 0.0), (0.0, 0.0)]);
    }

    #[test]
    fn long_legends_go_below_the_plot() {
        let lines = (0..6)
            .map(|i| Line { points: vec![(0.0, 0.0), (1.0, i as f64)], color: (0, 0, 200), width: 1, dashed: i % 2 == 0, label: Some(format!("entry {i}")) })
            .collect();
        let p = Plot { title: "t".into(), width: 600, height: 300, lines, ..Default::default() };
        let svg = render(&p).unwrap();
        let (cols, rows, h) = legend_below(6, 600);
        assert_eq!((cols, rows), (2, 3));
        assert!(svg.contains(&format!("height=\"{}\"", 300 + h)), "{}", &svg[..200]);
        for i in 0..6 {
            let at = svg.find(&format!(">\nentry {i}\n<")).expect("label drawn");
            let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
            let y: f64 = tag.split(" y=\"").nth(1).unwrap().split('"').next().unwrap().parse().unwrap();
            assert!(y > 300.0 && y < (300 + h) as f64, "entry {i} at y {y}");
        }
        // Four entries or fewer stay in the plot.
        assert_eq!(legend_below(4, 600), (0, 0, 0));
    }

    #[test]
    fn renders_svg() {
        let p = Plot {
            title: "t".into(),
            width: 300,
            height: 200,
            lines: vec![Line { points: vec![(0.0, 0.0), (1.0, 1.0)], color: (200, 0, 0), width: 2, dashed: true, label: Some("a".into()) }],
            ..Default::default()
        };
        let s = render(&p).unwrap();
        assert!(s.starts_with("<svg"), "{}", &s[..50]);
        assert!(s.contains("</svg>"));
    }
}

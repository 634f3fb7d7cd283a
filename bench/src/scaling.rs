//! The scaling figure of the N-mass chain: time per step against n for
//! every method and the plant period, the fitted log-log exponent, and
//! the table as CSV and as a log-log picture (PNG and SVG, drawn with
//! plotters and the DejaVu Sans font the `ctc` crate embeds).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

static FONT: &[u8] = include_bytes!("../../ctc/assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// One timed case of the report.
#[derive(Clone, Debug, PartialEq)]
pub struct Timed {
    pub case: String,
    /// One of [`SERIES`].
    pub series: &'static str,
    pub n: usize,
    /// Median over batches of the mean time per call, ns.
    pub optimized_ns: f64,
    pub baseline_ns: f64,
    pub iterations: Option<u32>,
    pub u_difference: Option<f64>,
}

/// The series of the scaling figure, in drawing order.
pub const SERIES: [&str; 5] = ["BE", "2-step", "1-step", "plant", "2-step rod-top"];

/// The column heading and legend name of a series.
fn heading(series: &str) -> &str {
    match series {
        "BE" => "BE, collocated",
        "2-step" => "2-step, collocated",
        "1-step" => "1-step, collocated",
        "plant" => "plant period",
        other => other,
    }
}

/// Least-squares slope of log t on log n; None with fewer than two distinct n.
pub fn fitted_exponent(points: &[(f64, f64)]) -> Option<f64> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|(n, t)| *n > 0.0 && *t > 0.0 && t.is_finite())
        .map(|(n, t)| (n.ln(), t.ln()))
        .collect();
    if logs.len() < 2 {
        return None;
    }
    let k = logs.len() as f64;
    let mx = logs.iter().map(|p| p.0).sum::<f64>() / k;
    let my = logs.iter().map(|p| p.1).sum::<f64>() / k;
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// (n, ns) of one series, optimized or baseline.
pub fn points(rows: &[Timed], series: &str, baseline: bool) -> Vec<(f64, f64)> {
    rows.iter()
        .filter(|r| r.series == series)
        .map(|r| {
            let t = if baseline {
                r.baseline_ns
            } else {
                r.optimized_ns
            };
            (r.n as f64, t)
        })
        .collect()
}

fn micros(ns: f64) -> String {
    let us = ns / 1000.0;
    if us < 10.0 {
        format!("{us:.2}")
    } else if us < 100.0 {
        format!("{us:.1}")
    } else {
        format!("{us:.0}")
    }
}

/// The scaling table in markdown: one row per n, optimized (baseline) µs
/// per series, then the fitted exponents.
pub fn markdown(rows: &[Timed]) -> String {
    let mut ns: Vec<usize> = rows.iter().map(|r| r.n).collect();
    ns.sort_unstable();
    ns.dedup();
    let mut s = String::new();
    let mut head = "| n |".to_string();
    let mut rule = "|---|".to_string();
    for series in SERIES {
        let _ = write!(head, " {} (µs) |", heading(series));
        rule.push_str("---|");
    }
    let _ = writeln!(s, "{head}\n{rule}");
    for n in &ns {
        let mut line = format!("| {n} |");
        for series in SERIES {
            match rows.iter().find(|r| r.series == series && r.n == *n) {
                Some(r) => {
                    let _ = write!(
                        line,
                        " {} (baseline {}) |",
                        micros(r.optimized_ns),
                        micros(r.baseline_ns)
                    );
                }
                None => line.push_str(" - |"),
            }
        }
        let _ = writeln!(s, "{line}");
    }
    let mut line = "| fitted exponent |".to_string();
    for series in SERIES {
        let e = |baseline| {
            fitted_exponent(&points(rows, series, baseline))
                .map_or("-".to_string(), |e| format!("{e:.2}"))
        };
        let _ = write!(line, " {} (baseline {}) |", e(false), e(true));
    }
    let _ = writeln!(s, "{line}");
    s
}

/// Every timed case as CSV.
pub fn csv(rows: &[Timed]) -> String {
    let mut s = String::from(
        "case,series,n,optimized_ns,baseline_ns,baseline_over_optimized,newton_iterations,u_relative_difference\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{:.1},{:.1},{:.2},{},{}",
            r.case,
            r.series,
            r.n,
            r.optimized_ns,
            r.baseline_ns,
            r.baseline_ns / r.optimized_ns,
            r.iterations.map_or(String::new(), |i| i.to_string()),
            r.u_difference.map_or(String::new(), |d| format!("{d:.1e}"))
        );
    }
    s
}

/// Reads rows back from [`csv`]'s output (to redraw a picture).
pub fn parse_csv(text: &str) -> Result<Vec<Timed>, String> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let bad = |what: &str| format!("line {}: {what}: `{line}`", i + 1);
        if f.len() < 5 {
            return Err(bad("fewer than 5 fields"));
        }
        let series = SERIES
            .iter()
            .find(|s| **s == f[1])
            .ok_or_else(|| bad("unknown series"))?;
        let number = |s: &str| s.parse::<f64>().map_err(|_| bad("not a number"));
        rows.push(Timed {
            case: f[0].to_string(),
            series,
            n: f[2].parse().map_err(|_| bad("n is not a count"))?,
            optimized_ns: number(f[3])?,
            baseline_ns: number(f[4])?,
            iterations: f.get(6).and_then(|s| s.parse().ok()),
            u_difference: f.get(7).and_then(|s| s.parse().ok()),
        });
    }
    Ok(rows)
}

const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
];

/// Registers the embedded font as plotters' "sans-serif" (once). The
/// workspace's plotters has the `ab_glyph` font backend, which knows no
/// system fonts: criterion's own plots need this too.
pub fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    ok.then_some(())
        .ok_or_else(|| "the embedded font is not a valid TrueType font".to_string())
}

fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

const SIZE: (u32, u32) = (900, 620);

/// Draws the scaling picture (N-mass chain rows only) to `stem.png` and `stem.svg`.
pub fn write_picture(rows: &[Timed], stem: &Path) -> Result<(), String> {
    register_font()?;
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        render(rows, &root).map_err(|e| format!("{}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        render(rows, &root).map_err(|e| format!("{}: {e}", svg.display()))?;
    }
    Ok(())
}

fn render<DB: DrawingBackend>(rows: &[Timed], root: &DrawingArea<DB, Shift>) -> Result<(), String> {
    root.fill(&WHITE).map_err(text)?;
    let values = rows
        .iter()
        .flat_map(|r| [r.optimized_ns, r.baseline_ns])
        .filter(|v| *v > 0.0 && v.is_finite())
        .map(|v| v / 1000.0);
    let (lo, hi) = values.fold((f64::INFINITY, 0.0_f64), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (lo, hi) = if lo.is_finite() && hi > 0.0 {
        (
            10f64.powf(lo.log10().floor()),
            10f64.powf(hi.log10().ceil()),
        )
    } else {
        (0.1, 1000.0)
    };
    let mut chart = ChartBuilder::on(root)
        .caption(
            "N-mass chain: time per step against n (log-log)",
            (FAMILY, 20),
        )
        .margin(12)
        .margin_right(30)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d((2.5..60.0_f64).log_scale(), (lo..hi).log_scale())
        .map_err(text)?;
    chart
        .configure_mesh()
        .x_desc("n (descriptor coordinates)")
        .y_desc("time per call  [µs]")
        .x_labels(16)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| {
            if *y >= 1.0 {
                format!("{y:.0}")
            } else {
                format!("{y}")
            }
        })
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(240, 240, 240))
        .draw()
        .map_err(text)?;
    for (i, series) in SERIES.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        for baseline in [false, true] {
            let pts: Vec<(f64, f64)> = points(rows, series, baseline)
                .into_iter()
                .map(|(n, t)| (n, t / 1000.0))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let exponent =
                fitted_exponent(&pts).map_or(String::new(), |e| format!(", slope {e:.2}"));
            let name = heading(series);
            let (style, label) = if baseline {
                (
                    color.mix(0.45).stroke_width(1),
                    format!("{name} baseline{exponent}"),
                )
            } else {
                (color.stroke_width(2), format!("{name}{exponent}"))
            };
            chart
                .draw_series(LineSeries::new(pts.clone(), style))
                .map_err(text)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
            // The rod-top 2-step series coincides with the collocated one
            // within noise: hollow, larger markers keep both visible.
            let hollow = series.ends_with("rod-top");
            let marker = match (baseline, hollow) {
                (false, false) => color.filled(),
                (true, false) => color.mix(0.45).filled(),
                (false, true) => color.stroke_width(2),
                (true, true) => color.mix(0.45).stroke_width(1),
            };
            let radius = if hollow { 6 } else { 3 };
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, radius, marker)))
                .map_err(text)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(text)?;
    root.present().map_err(text)
}

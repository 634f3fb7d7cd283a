//! What every picture shares: the embedded font, writing one drawing as both
//! PNG and SVG, and the errors of reading data and writing pictures.
//!
//! Text is laid out and rasterised with ab_glyph from DejaVu Sans, compiled
//! into the binary (`ctc/assets/fonts`, Bitstream Vera licence), so drawing
//! needs no system font and no fontconfig/freetype.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// DejaVu Sans, registered as plotters' "sans-serif".
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// The family every picture uses.
pub(crate) const FAMILY: &str = "sans-serif";

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{}: cannot read: {source}", file.display())]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}: {message}", file.display())]
    Parse {
        file: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: {message}", file.display())]
    Invalid { file: PathBuf, message: String },
    #[error("{}: cannot draw: {message}", file.display())]
    Draw { file: PathBuf, message: String },
    #[error("cannot plot: {0}")]
    Input(String),
}

/// The two files one picture was written to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Written {
    pub png: PathBuf,
    pub svg: PathBuf,
}

impl std::fmt::Display for Written {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} and {}", self.png.display(), self.svg.display())
    }
}

/// A drawing that can be rendered on any plotters backend.
pub(crate) trait Picture {
    /// Pixel size of the picture.
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Registers the embedded font once (plotters keeps a global font table).
pub(crate) fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err("the embedded font is not a valid TrueType font".to_string())
    }
}

/// `stem` with `.ext` appended (a dot already in the stem is kept).
pub fn with_suffix(stem: &Path, ext: &str) -> PathBuf {
    let mut name: OsString = stem.as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

/// Renders `picture` to `stem.png` and `stem.svg`.
pub(crate) fn write(picture: &impl Picture, stem: &Path) -> Result<Written, PlotError> {
    let png = with_suffix(stem, "png");
    let svg = with_suffix(stem, "svg");
    let draw_error = |file: &Path| {
        let file = file.to_path_buf();
        move |message: String| PlotError::Draw { file, message }
    };
    register_font().map_err(draw_error(&png))?;
    for path in [&png, &svg] {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            if !parent.is_dir() {
                return Err(PlotError::Draw {
                    file: path.clone(),
                    message: format!("folder {} does not exist", parent.display()),
                });
            }
        }
    }
    {
        let root = BitMapBackend::new(&png, picture.size()).into_drawing_area();
        render(picture, &root).map_err(draw_error(&png))?;
    }
    {
        let root = SVGBackend::new(&svg, picture.size()).into_drawing_area();
        render(picture, &root).map_err(draw_error(&svg))?;
    }
    Ok(Written { png, svg })
}

fn render<DB: DrawingBackend>(
    picture: &impl Picture,
    root: &DrawingArea<DB, Shift>,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    picture.draw(root)?;
    root.present().map_err(|e| e.to_string())
}

/// Plotters' error as text.
pub(crate) fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// At most about `2 * buckets` points that keep every bucket's extremes, so a
/// 15 000-sample trace draws the same envelope from a small file.
pub(crate) fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    let finite: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let buckets = buckets.max(1);
    if finite.len() <= 2 * buckets {
        return finite;
    }
    let size = finite.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(finite[0]);
    for chunk in finite.chunks(size) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        for p in [chunk[a], chunk[b]] {
            if out.last() != Some(&p) {
                out.push(p);
            }
        }
    }
    if let (Some(last), Some(end)) = (finite.last(), out.last()) {
        if last != end {
            out.push(*last);
        }
    }
    out
}

/// A range around the finite values, padded by 5 % (never empty).
pub(crate) fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    // A range that is flat up to rounding is drawn as flat.
    let flat = 1e-6 * lo.abs().max(hi.abs()).max(1e-9);
    if span <= flat {
        let mid = 0.5 * (lo + hi);
        let pad = 0.01 * mid.abs().max(1e-2);
        return (mid - pad, mid + pad);
    }
    let pad = 0.05 * span;
    (lo - pad, hi + pad)
}

/// The tick label of `v` on an axis spanning `span`: as many decimals as
/// the tick spacing needs, and never "-0".
pub(crate) fn tick_label(v: f64, span: f64) -> String {
    let step = (span / 10.0).abs();
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10()).ceil().clamp(0.0, 12.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".to_string()
    } else {
        s
    }
}

/// Three significant digits, no trailing zeros.
pub(crate) fn compact(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let magnitude = v.abs().log10().floor();
    if !(-3.0..6.0).contains(&magnitude) {
        return format!("{v:.2e}");
    }
    let decimals = (2.0 - magnitude).max(0.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_ends() {
        let points: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (i as f64, if i == 4321 { 7.0 } else { (i as f64).sin() }))
            .collect();
        let d = decimate(&points, 100);
        assert!(d.len() <= 202, "{}", d.len());
        assert!(d.contains(&(4321.0, 7.0)));
        assert_eq!(d.first(), points.first());
        assert_eq!(d.last(), points.last());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn ranges_are_never_empty() {
        assert_eq!(padded_range([f64::NAN].into_iter()), (-1.0, 1.0));
        let (lo, hi) = padded_range([2.0, 2.0].into_iter());
        assert!(lo < 2.0 && hi > 2.0);
    }

    #[test]
    fn tick_labels() {
        assert_eq!(tick_label(-0.0000001, 0.6), "0");
        assert_eq!(tick_label(0.25, 0.6), "0.25");
        assert_eq!(tick_label(0.2, 0.6), "0.2");
        assert_eq!(tick_label(0.025, 0.06), "0.025");
        assert_eq!(tick_label(29.4, 0.6), "29.4");
        assert_eq!(tick_label(5.0, 15.0), "5");
    }

    #[test]
    fn compact_numbers() {
        assert_eq!(compact(11.473684), "11.5");
        assert_eq!(compact(200.0), "200");
        assert_eq!(compact(1.5), "1.5");
        assert_eq!(compact(0.031622), "0.0316");
        assert_eq!(compact(10000.0), "10000");
    }

    #[test]
    fn suffix_is_appended() {
        assert_eq!(
            with_suffix(Path::new("out/fig2.v1"), "png"),
            PathBuf::from("out/fig2.v1.png")
        );
    }
}

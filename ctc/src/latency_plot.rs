//! Latency pictures: HdrHistogram percentile distributions (`.hgrm`, as
//! written by `ctc run --hgrm-dir`), latency against 1/(1-p) on a log axis,
//! several runs overlaid.

use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::picture::{self, compact, text, Picture, PlotError, Written, FAMILY};

const SIZE: (u32, u32) = (960, 600);
const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// One line of a percentile distribution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HgrmPoint {
    /// Latency (the file's unit: microseconds for ctc's histograms).
    pub value: f64,
    /// Quantile in [0, 1].
    pub percentile: f64,
    pub total_count: u64,
}

impl HgrmPoint {
    /// 1/(1-p); infinite at p = 1.
    pub fn inverse(&self) -> f64 {
        1.0 / (1.0 - self.percentile)
    }
}

/// A parsed `.hgrm` file.
#[derive(Clone, Debug, PartialEq)]
pub struct Hgrm {
    /// Legend label.
    pub label: String,
    pub file: PathBuf,
    pub points: Vec<HgrmPoint>,
    /// From the `#[Max = ..., Total count = ...]` footer when present.
    pub max: Option<f64>,
    pub total_count: Option<u64>,
}

impl Hgrm {
    /// Reads `path`; the label defaults to `parent-folder/file-stem`.
    pub fn load(path: &Path) -> Result<Hgrm, PlotError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlotError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let mut h = Hgrm::parse(&text, path)?;
        h.label = default_label(path);
        Ok(h)
    }

    /// Reads `LABEL=PATH` or `PATH` (an existing file is always taken as a path).
    pub fn load_labelled(argument: &str) -> Result<Hgrm, PlotError> {
        match argument.split_once('=') {
            Some((label, path)) if !label.is_empty() && !Path::new(argument).exists() => {
                let mut h = Hgrm::load(Path::new(path))?;
                h.label = label.to_string();
                Ok(h)
            }
            _ => Hgrm::load(Path::new(argument)),
        }
    }

    /// Parses the percentile-distribution text format: a header line
    /// (`Value Percentile TotalCount 1/(1-Percentile)`), rows of three or four
    /// numbers, `#` comment/footer lines. `path` names the input in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Hgrm, PlotError> {
        let file = path.to_path_buf();
        let error = |line: usize, message: String| PlotError::Parse {
            file: file.clone(),
            line,
            message,
        };
        let mut points: Vec<HgrmPoint> = Vec::new();
        let mut max = None;
        let mut total_count = None;
        let mut header_seen = false;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let content = raw.trim();
            if content.is_empty() {
                continue;
            }
            if let Some(footer) = content.strip_prefix('#') {
                for (key, value) in footer_fields(footer) {
                    match key {
                        "Max" => max = value.parse::<f64>().ok(),
                        "Total count" => total_count = value.parse::<u64>().ok(),
                        _ => {}
                    }
                }
                continue;
            }
            let fields: Vec<&str> = content.split_whitespace().collect();
            if fields.first() == Some(&"Value") {
                if header_seen || !points.is_empty() {
                    return Err(error(line, "header line after the data began".to_string()));
                }
                header_seen = true;
                continue;
            }
            if !(3..=4).contains(&fields.len()) {
                return Err(error(
                    line,
                    format!(
                        "expected `Value Percentile TotalCount [1/(1-Percentile)]`, found {} fields: `{content}`",
                        fields.len()
                    ),
                ));
            }
            let number = |k: usize, what: &str| -> Result<f64, PlotError> {
                match fields[k].parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    _ => Err(error(
                        line,
                        format!("{what} `{}` is not a finite number", fields[k]),
                    )),
                }
            };
            let value = number(0, "value")?;
            let percentile = number(1, "percentile")?;
            let count = fields[2]
                .parse::<u64>()
                .map_err(|_| error(line, format!("total count `{}` is not a count", fields[2])))?;
            if value < 0.0 {
                return Err(error(line, format!("negative latency {value}")));
            }
            if !(0.0..=1.0).contains(&percentile) {
                return Err(error(
                    line,
                    format!("percentile {percentile} is outside [0, 1]"),
                ));
            }
            if let Some(last) = points.last() {
                if percentile < last.percentile || value < last.value || count < last.total_count {
                    return Err(error(
                        line,
                        "values, percentiles and counts must not decrease".to_string(),
                    ));
                }
            }
            if fields.len() == 4 {
                let inverse = number(3, "1/(1-Percentile)")?;
                let expected = 1.0 / (1.0 - percentile);
                // The column is printed with two decimals.
                if (inverse - expected).abs() > 0.01 + 1e-6 * expected {
                    return Err(error(
                        line,
                        format!(
                            "1/(1-Percentile) {inverse} does not match percentile {percentile}"
                        ),
                    ));
                }
            }
            points.push(HgrmPoint {
                value,
                percentile,
                total_count: count,
            });
        }
        if points.is_empty() {
            return Err(PlotError::Invalid {
                file,
                message: "no percentile rows: not an .hgrm percentile distribution".to_string(),
            });
        }
        Ok(Hgrm {
            label: default_label(path),
            file,
            points,
            max,
            total_count,
        })
    }

    /// The points that have a finite 1/(1-p) (p < 1).
    fn plotted(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .filter(|p| p.percentile < 1.0)
            .map(|p| (p.inverse(), p.value))
    }

    fn max_value(&self) -> f64 {
        self.max
            .or_else(|| self.points.last().map(|p| p.value))
            .unwrap_or(0.0)
    }
}

/// `Max     = 12.3, Total count    = 5` → (Max, 12.3), (Total count, 5).
fn footer_fields(footer: &str) -> impl Iterator<Item = (&str, &str)> {
    footer
        .trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split(',')
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.trim(), v.trim()))
}

fn default_label(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    match path
        .parent()
        .and_then(Path::file_name)
        .map(|p| p.to_string_lossy().into_owned())
    {
        Some(parent) if !parent.is_empty() => format!("{parent}/{stem}"),
        _ => stem,
    }
}

/// The percentile text of 1/(1-p): 1 → "0%", 10 → "90%", 1000 → "99.9%".
pub fn percentile_label(inverse: f64) -> String {
    if inverse.is_nan() || inverse < 1.0 {
        return String::new();
    }
    let p = 100.0 * (1.0 - 1.0 / inverse);
    let nines = (inverse.log10() - 2.0).ceil().max(0.0) as usize;
    format!("{p:.nines$}%")
}

/// Writes the overlaid distributions to `stem.png` and `stem.svg`.
pub fn write_latency(histograms: &[Hgrm], title: &str, stem: &Path) -> Result<Written, PlotError> {
    if histograms.is_empty() {
        return Err(PlotError::Input("no histogram to plot".to_string()));
    }
    if let Some(h) = histograms.iter().find(|h| h.plotted().next().is_none()) {
        return Err(PlotError::Invalid {
            file: h.file.clone(),
            message: "no percentile below 100 % to plot".to_string(),
        });
    }
    picture::write(&LatencyFigure { histograms, title }, stem)
}

struct LatencyFigure<'a> {
    histograms: &'a [Hgrm],
    title: &'a str,
}

impl Picture for LatencyFigure<'_> {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (y_min, y_max) = self.value_range();
        // Latencies often span decades (a spinning peer preempted, an event
        // wake-up): a log axis then, a linear one when they do not.
        if y_max / y_min > LOG_Y_ABOVE {
            self.draw_on(
                root,
                (y_min / 1.2..y_max * 1.2).log_scale(),
                "latency  [µs]  (log)",
            )
        } else {
            self.draw_on(root, 0.0..1.05 * y_max, "latency  [µs]")
        }
    }
}

/// Ratio of the largest to the smallest latency above which the axis is logarithmic.
const LOG_Y_ABOVE: f64 = 30.0;

impl LatencyFigure<'_> {
    /// Smallest positive and largest latency over all histograms.
    fn value_range(&self) -> (f64, f64) {
        let max = self
            .histograms
            .iter()
            .map(Hgrm::max_value)
            .fold(0.0_f64, f64::max);
        let min = self
            .histograms
            .iter()
            .flat_map(|h| h.points.iter().map(|p| p.value))
            .filter(|v| *v > 0.0)
            .fold(f64::INFINITY, f64::min);
        if max > 0.0 && min.is_finite() {
            (min, max)
        } else {
            (1e-3, 1.0)
        }
    }

    fn draw_on<DB: DrawingBackend, Y>(
        &self,
        root: &DrawingArea<DB, Shift>,
        y: Y,
        y_desc: &str,
    ) -> Result<(), String>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let x_max = self
            .histograms
            .iter()
            .flat_map(|h| h.plotted())
            .map(|p| p.0)
            .fold(10.0_f64, f64::max);
        // Up to the next power of ten.
        let x_max = 10f64.powf(x_max.log10().ceil());
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FAMILY, 20))
            .margin(12)
            .margin_right(36)
            .x_label_area_size(44)
            .y_label_area_size(70)
            .build_cartesian_2d((1.0..x_max).log_scale(), y)
            .map_err(text)?;
        chart
            .configure_mesh()
            .x_desc("percentile  (log axis of 1/(1-p))")
            .y_desc(y_desc)
            .x_label_formatter(&|x| percentile_label(*x))
            .y_label_formatter(&|y| compact(*y))
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .light_line_style(RGBColor(244, 244, 244))
            .draw()
            .map_err(text)?;
        for (i, h) in self.histograms.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let label = format!(
                "{}  (n = {}, max {:.1} µs)",
                h.label,
                h.total_count
                    .or_else(|| h.points.last().map(|p| p.total_count))
                    .unwrap_or(0),
                h.max_value()
            );
            chart
                .draw_series(LineSeries::new(h.plotted(), color.stroke_width(2)))
                .map_err(text)?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FAMILY, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(text)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_labels() {
        assert_eq!(percentile_label(1.0), "0%");
        assert_eq!(percentile_label(10.0), "90%");
        assert_eq!(percentile_label(100.0), "99%");
        assert_eq!(percentile_label(1000.0), "99.9%");
        assert_eq!(percentile_label(1e5), "99.999%");
    }

    #[test]
    fn footer_is_read() {
        let text = "       Value     Percentile TotalCount 1/(1-Percentile)\n\n\
            1.000 0.000000000000 1 1.00\n\
            2.000 0.500000000000 2 2.00\n\
            3.000 1.000000000000 4\n\
            #[Mean    =        2.000, StdDeviation   =        1.000]\n\
            #[Max     =        3.000, Total count    =            4]\n";
        let h = Hgrm::parse(text, Path::new("x/y.hgrm")).expect("valid");
        assert_eq!(h.points.len(), 3);
        assert_eq!(h.max, Some(3.0));
        assert_eq!(h.total_count, Some(4));
        assert_eq!(h.label, "x/y");
        assert_eq!(h.plotted().count(), 2);
    }
}

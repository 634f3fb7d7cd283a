//! Gain maps: a grid over any two numeric scenario fields, every cell run
//! in-process and classified A/B/C, in parallel (rayon), written as CSV and
//! as a heat map.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicUsize, Ordering};

use plotters::coord::Shift;
use plotters::prelude::*;
use rayon::prelude::*;

use ctc_shared::classify::Ending;
use ctc_shared::scenario::{Letter, Scenario};

use crate::picture::{self, compact, text, Picture, PlotError, Written, FAMILY};
use crate::{DocumentError, ScenarioDocument};

/// How the values of an axis are spaced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    Linear,
    Log,
}

/// One axis of the grid: `KEY=FROM:TO:COUNT[:lin|:log]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// A dotted scenario field, e.g. `controller.kp`.
    pub key: String,
    pub from: f64,
    pub to: f64,
    pub count: usize,
    pub scale: Scale,
}

/// Why an axis could not be read.
#[derive(Debug, thiserror::Error)]
#[error(
    "axis `{spec}`: {message} (expected KEY=FROM:TO:COUNT[:lin|:log], e.g. controller.kp=1:200:20)"
)]
pub struct AxisError {
    pub spec: String,
    pub message: String,
}

impl FromStr for Axis {
    type Err = AxisError;

    fn from_str(spec: &str) -> Result<Axis, AxisError> {
        let error = |message: &str| AxisError {
            spec: spec.to_string(),
            message: message.to_string(),
        };
        let (key, range) = spec
            .split_once('=')
            .ok_or_else(|| error("no `=` between the field and its range"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(error("the field must be a dotted scenario key"));
        }
        let parts: Vec<&str> = range.split(':').map(str::trim).collect();
        if !(3..=4).contains(&parts.len()) {
            return Err(error(
                "expected FROM:TO:COUNT with an optional :lin or :log",
            ));
        }
        let number = |s: &str, what: &str| -> Result<f64, AxisError> {
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(error(&format!("{what} `{s}` is not a finite number"))),
            }
        };
        let from = number(parts[0], "FROM")?;
        let to = number(parts[1], "TO")?;
        let count = parts[2]
            .parse::<usize>()
            .ok()
            .filter(|&c| c >= 1)
            .ok_or_else(|| error(&format!("COUNT `{}` is not a positive count", parts[2])))?;
        if count > 1000 {
            return Err(error("COUNT above 1000"));
        }
        let scale = match parts.get(3).copied() {
            None | Some("lin") | Some("linear") => Scale::Linear,
            Some("log") => Scale::Log,
            Some(other) => return Err(error(&format!("scale `{other}` is not lin or log"))),
        };
        if scale == Scale::Log && (from <= 0.0 || to <= 0.0) {
            return Err(error("a log axis needs FROM and TO above zero"));
        }
        if count > 1 && from == to {
            return Err(error("FROM equals TO with more than one value"));
        }
        Ok(Axis {
            key: key.to_string(),
            from,
            to,
            count,
            scale,
        })
    }
}

impl std::fmt::Display for Axis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let scale = match self.scale {
            Scale::Linear => "lin",
            Scale::Log => "log",
        };
        write!(
            f,
            "{}={}:{}:{}:{scale}",
            self.key, self.from, self.to, self.count
        )
    }
}

impl Axis {
    /// The grid values, `from` first and `to` last.
    pub fn values(&self) -> Vec<f64> {
        if self.count == 1 {
            return vec![self.from];
        }
        let last = (self.count - 1) as f64;
        (0..self.count)
            .map(|i| {
                if i + 1 == self.count {
                    return self.to;
                }
                let s = i as f64 / last;
                let v = match self.scale {
                    Scale::Linear => self.from + (self.to - self.from) * s,
                    Scale::Log => self.from * (self.to / self.from).powf(s),
                };
                round_to_digits(v)
            })
            .collect()
    }

    /// Where a value sits on the picture's axis (log10 for a log axis).
    fn position(&self, v: f64) -> f64 {
        match self.scale {
            Scale::Linear => v,
            Scale::Log => v.log10(),
        }
    }

    fn value_at(&self, position: f64) -> f64 {
        match self.scale {
            Scale::Linear => position,
            Scale::Log => 10f64.powf(position),
        }
    }

    /// Cell edges on the picture's axis: midway between neighbours.
    fn edges(&self) -> Vec<f64> {
        let p: Vec<f64> = self.values().iter().map(|&v| self.position(v)).collect();
        if p.len() == 1 {
            return vec![p[0] - 0.5, p[0] + 0.5];
        }
        let mut edges = Vec::with_capacity(p.len() + 1);
        edges.push(p[0] - (p[1] - p[0]) / 2.0);
        for w in p.windows(2) {
            edges.push((w[0] + w[1]) / 2.0);
        }
        let n = p.len();
        edges.push(p[n - 1] + (p[n - 1] - p[n - 2]) / 2.0);
        edges
    }

    fn description(&self) -> String {
        match self.scale {
            Scale::Linear => self.key.clone(),
            Scale::Log => format!("{}  (log)", self.key),
        }
    }
}

/// `v` to 12 significant digits, so that 1:256:17:log gives 4 and not 4.000000000000001.
fn round_to_digits(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// The value as a scenario file would spell it (an integer when it is one,
/// so integer fields can be swept too).
fn toml_number(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// What one cell of the grid gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    pub x: f64,
    pub y: f64,
    pub letter: Letter,
    pub ending: Ending,
    pub tail_max_sigma: f64,
    pub final_sigma: f64,
    pub steps: usize,
    pub max_iterations: u32,
}

/// Why a sweep could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("both axes sweep `{0}`")]
    SameKey(String),
    #[error("cell {key}={value}: {source}")]
    Cell {
        key: String,
        value: String,
        source: Box<DocumentError>,
    },
    #[error("{}: cannot write the sweep: {source}", file.display())]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// A finished grid; cells row by row, `y` outer and `x` inner.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The base scenario (before the axes were applied).
    pub base: Scenario,
    pub x: Axis,
    pub y: Axis,
    pub cells: Vec<Cell>,
}

/// The scenario of every cell (y outer, x inner), each checked by the loader.
pub fn cell_scenarios(
    base: &ScenarioDocument,
    x: &Axis,
    y: &Axis,
) -> Result<Vec<(f64, f64, Scenario)>, SweepError> {
    if x.key == y.key {
        return Err(SweepError::SameKey(x.key.clone()));
    }
    let xs = x.values();
    let mut cells = Vec::with_capacity(x.count * y.count);
    for &yv in &y.values() {
        let mut row = base.clone();
        set(&mut row, &y.key, yv)?;
        for &xv in &xs {
            let mut cell = row.clone();
            set(&mut cell, &x.key, xv)?;
            cells.push((xv, yv, cell.scenario().clone()));
        }
    }
    Ok(cells)
}

fn set(document: &mut ScenarioDocument, key: &str, v: f64) -> Result<(), SweepError> {
    let value = toml_number(v);
    document
        .set(key, &value)
        .map_err(|source| SweepError::Cell {
            key: key.to_string(),
            value,
            source: Box::new(source),
        })
}

/// Runs every cell on all cores; `progress(done, total)` is called after each.
pub fn sweep(
    base: &ScenarioDocument,
    x: &Axis,
    y: &Axis,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Sweep, SweepError> {
    let scenarios = cell_scenarios(base, x, y)?;
    let total = scenarios.len();
    let done = AtomicUsize::new(0);
    let cells = scenarios
        .par_iter()
        .map(|(xv, yv, s)| {
            let r = crate::run(s);
            let cell = Cell {
                x: *xv,
                y: *yv,
                letter: r.letter,
                ending: r.ending,
                tail_max_sigma: r.tail_max_sigma,
                final_sigma: r.final_sigma,
                steps: r.steps,
                max_iterations: r.max_iterations,
            };
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            cell
        })
        .collect();
    Ok(Sweep {
        base: base.scenario().clone(),
        x: x.clone(),
        y: y.clone(),
        cells,
    })
}

impl Sweep {
    /// Cells with letter A, B and C.
    pub fn counts(&self) -> [usize; 3] {
        let n = |l: Letter| self.cells.iter().filter(|c| c.letter == l).count();
        [n(Letter::A), n(Letter::B), n(Letter::C)]
    }

    /// One line per cell: the two fields, the letter and how the run ended.
    pub fn write_csv(&self, path: &Path) -> Result<(), SweepError> {
        let write = || -> std::io::Result<()> {
            let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
            writeln!(
                w,
                "{},{},letter,ending,t_end,tail_max_sigma,final_sigma,steps,max_iterations",
                self.x.key, self.y.key
            )?;
            for c in &self.cells {
                let (ending, t) = match c.ending {
                    Ending::Completed => ("completed", String::new()),
                    Ending::Singular { t, .. } => ("singular", format!("{t}")),
                    Ending::Failed { t } => ("failed", format!("{t}")),
                };
                writeln!(
                    w,
                    "{},{},{},{ending},{t},{:e},{:e},{},{}",
                    c.x, c.y, c.letter, c.tail_max_sigma, c.final_sigma, c.steps, c.max_iterations
                )?;
            }
            w.flush()
        };
        write().map_err(|source| SweepError::Write {
            file: path.to_path_buf(),
            source,
        })
    }

    /// The heat map: one coloured rectangle per cell, to `stem.png` and `stem.svg`.
    pub fn write_picture(&self, stem: &Path) -> Result<Written, SweepError> {
        Ok(picture::write(&HeatMap { sweep: self }, stem)?)
    }

    /// The picture's title.
    pub fn title(&self) -> String {
        format!(
            "{}: {}, horizon {} s",
            self.base.name,
            crate::plot::describe(&self.base),
            self.base.horizon
        )
    }
}

/// The colours of the heat map: A, B that completed, B that diverged, C.
const KINDS: [(&str, RGBColor, &str); 4] = [
    ("A", RGBColor(44, 160, 44), "σ driven to zero"),
    (
        "B",
        RGBColor(253, 174, 97),
        "completed, σ not driven to zero",
    ),
    ("B", RGBColor(215, 48, 39), "diverged"),
    ("C", RGBColor(90, 90, 110), "singular system"),
];

/// Index into `KINDS`.
fn kind(c: &Cell) -> usize {
    match (c.letter, c.ending) {
        (Letter::A, _) => 0,
        (Letter::C, _) => 3,
        (Letter::B, Ending::Completed) => 1,
        (Letter::B, _) => 2,
    }
}

struct HeatMap<'a> {
    sweep: &'a Sweep,
}

const LEGEND_WIDTH: u32 = 250;

impl Picture for HeatMap<'_> {
    fn size(&self) -> (u32, u32) {
        (640 + LEGEND_WIDTH, 600)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let s = self.sweep;
        let title = s.title();
        let root = root.titled(&title, (FAMILY, 17)).map_err(text)?;
        let (width, _) = root.dim_in_pixel();
        let (plot, legend) = root.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
        let xe = s.x.edges();
        let ye = s.y.edges();
        let (x0, x1) = (xe[0], xe[xe.len() - 1]);
        let (y0, y1) = (ye[0], ye[ye.len() - 1]);
        let mut chart = ChartBuilder::on(&plot)
            .margin(10)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0.min(x1)..x0.max(x1), y0.min(y1)..y0.max(y1))
            .map_err(text)?;
        let (x_axis, y_axis) = (&s.x, &s.y);
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_axis.description())
            .y_desc(y_axis.description())
            .x_label_formatter(&|p| compact(x_axis.value_at(*p)))
            .y_label_formatter(&|p| compact(y_axis.value_at(*p)))
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .draw()
            .map_err(text)?;
        let nx = s.x.count;
        chart
            .draw_series(s.cells.iter().enumerate().map(|(k, c)| {
                let (i, j) = (k % nx, k / nx);
                Rectangle::new(
                    [(xe[i], ye[j]), (xe[i + 1], ye[j + 1])],
                    KINDS[kind(c)].1.filled(),
                )
            }))
            .map_err(text)?;
        // Thin white cell borders when the cells are large enough to show them.
        if s.x.count <= 40 && s.y.count <= 40 {
            chart
                .draw_series(s.cells.iter().enumerate().map(|(k, _)| {
                    let (i, j) = (k % nx, k / nx);
                    Rectangle::new(
                        [(xe[i], ye[j]), (xe[i + 1], ye[j + 1])],
                        WHITE.stroke_width(1),
                    )
                }))
                .map_err(text)?;
        }
        let mut counts = [0usize; 4];
        for c in &s.cells {
            counts[kind(c)] += 1;
        }
        let style = TextStyle::from((FAMILY, 14).into_font());
        let small = TextStyle::from((FAMILY, 12).into_font());
        legend
            .draw(&Text::new("letter per cell", (10, 40), style.clone()))
            .map_err(text)?;
        for (k, (letter, color, meaning)) in KINDS.iter().enumerate() {
            let y = 70 + 50 * k as i32;
            legend
                .draw(&Rectangle::new([(10, y), (32, y + 22)], color.filled()))
                .map_err(text)?;
            legend
                .draw(&Text::new(
                    format!("{letter}: {} cells", counts[k]),
                    (40, y + 2),
                    style.clone(),
                ))
                .map_err(text)?;
            legend
                .draw(&Text::new(meaning.to_string(), (40, y + 22), small.clone()))
                .map_err(text)?;
        }
        let grid = format!("{} × {} cells", s.x.count, s.y.count);
        legend
            .draw(&Text::new(grid, (10, 290), small.clone()))
            .map_err(text)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse() {
        let a: Axis = "controller.kp=1:200:20".parse().expect("valid");
        assert_eq!(a.count, 20);
        assert_eq!(a.scale, Scale::Linear);
        let v = a.values();
        assert_eq!((v[0], v[19]), (1.0, 200.0));
        let l: Axis = "controller.kd=1:100:3:log".parse().expect("valid");
        assert_eq!(l.values(), vec![1.0, 10.0, 100.0]);
        let d: Axis = "controller.kp=1:256:17:log".parse().expect("valid");
        assert_eq!(d.values()[4], 4.0);
        for bad in [
            "controller.kp",
            "controller.kp=1:2",
            "controller.kp=1:2:0",
            "controller.kp=a:2:3",
            "controller.kp=0:2:3:log",
            "controller.kp=1:2:3:cubic",
            "=1:2:3",
            "controller.=1:2:3",
        ] {
            assert!(bad.parse::<Axis>().is_err(), "{bad}");
        }
    }

    #[test]
    fn edges_bracket_the_values() {
        let a: Axis = "a.b=1:3:3".parse().expect("valid");
        assert_eq!(a.edges(), vec![0.5, 1.5, 2.5, 3.5]);
        let one: Axis = "a.b=2:2:1".parse().expect("valid");
        assert_eq!(one.edges(), vec![1.5, 2.5]);
    }

    #[test]
    fn numbers_for_toml() {
        assert_eq!(toml_number(4.0), "4");
        assert_eq!(toml_number(0.25), "2.5e-1");
        assert!("v = 2.5e-1".parse::<toml::Table>().is_ok());
    }
}

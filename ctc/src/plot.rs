//! Pictures of runs in the layout of the paper's Fig. 2: one column per run,
//! the descriptor coordinates q(t) on top, the servo error sigma(t) in the
//! middle and the control input u(t) at the bottom.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use ctc_shared::model::chain::{ChainCoordinates, ChainTask};
use ctc_shared::scenario::{CoordinateSet, Method, ModelSpec, Scenario};
use ctc_shared::trace::{Row, Trace};
use ctc_shared::{Coordinates, Inputs};

use crate::picture::{
    self, decimate, padded_range, text, tick_label, Picture, PlotError, Written, FAMILY,
};
use crate::RunReport;

/// Points per series after decimation (each bucket keeps its min and max).
const BUCKETS: usize = 800;
const COLUMN_WIDTH: u32 = 640;
const HEIGHT: u32 = 960;
// Tableau's ten: a longer chain repeats them.
const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One column of the figure: a run and how to name it.
#[derive(Clone, Debug)]
pub struct RunColumn {
    /// Caption above the column.
    pub title: String,
    /// Names of the n descriptor coordinates (legend of the top panel).
    pub coordinates: Vec<String>,
    pub trace: Trace,
}

impl RunColumn {
    /// A run of `scenario`, titled with its cell and letter.
    pub fn from_run(scenario: &Scenario, report: &RunReport) -> Self {
        RunColumn {
            title: format!("{}: {}", describe(scenario), report.letter),
            coordinates: coordinate_names(scenario),
            trace: report.trace.clone(),
        }
    }
}

/// "relative coordinates, 2-step MLM, non-collocated-1".
pub fn describe(s: &Scenario) -> String {
    let coordinates = match s.coordinate_set() {
        CoordinateSet::Absolute => "absolute coordinates",
        CoordinateSet::Relative => "relative coordinates",
        CoordinateSet::Natural => "crane",
        CoordinateSet::File | CoordinateSet::Joints => "",
    };
    let coordinates = match &s.model {
        ModelSpec::NChain { .. } => "N-mass chain".to_string(),
        ModelSpec::File { model } => model.name.clone(),
        ModelSpec::Robot { model } => model.name().to_string(),
        _ => coordinates.to_string(),
    };
    format!(
        "{coordinates}, {}, {}",
        s.controller.method.label(),
        s.task_key()
    )
}

/// Names of the descriptor coordinates of a scenario's model.
pub fn coordinate_names(s: &Scenario) -> Vec<String> {
    let n = s.sizes().n;
    let names: &[&str] = match s.coordinate_set() {
        CoordinateSet::Absolute if n != 3 => {
            return (1..=n).map(|i| format!("z{i}")).collect();
        }
        CoordinateSet::Absolute => &["z1", "z2", "z3"],
        CoordinateSet::Relative => &["z1", "ẑ2 = z2 − z1", "ẑ3 = z3 − z2"],
        CoordinateSet::Natural => &["xc", "xp", "yp"],
        CoordinateSet::File => {
            return match &s.model {
                ModelSpec::File { model } => model.coordinate_names.clone(),
                _ => (1..=n).map(|i| format!("q{i}")).collect(),
            }
        }
        CoordinateSet::Joints => {
            return match &s.model {
                ModelSpec::Robot { model } => model.coordinate_names(),
                _ => (1..=n).map(|i| format!("q{i}")).collect(),
            }
        }
    };
    names.iter().map(|s| s.to_string()).collect()
}

/// Fig. 2 of the paper: the base scenario's model and gains, non-collocated
/// type 1, 2-step MLM; left relative coordinates (an A), right absolute (a B).
pub fn fig2_columns(base: &Scenario) -> Vec<RunColumn> {
    [ChainCoordinates::Relative, ChainCoordinates::Absolute]
        .into_iter()
        .map(|coordinates| {
            let s = base.with_cell(coordinates, ChainTask::NonCollocated1, Method::TwoStepMlm);
            let report = crate::run(&s);
            RunColumn::from_run(&s, &report)
        })
        .collect()
}

/// Writes the columns side by side to `stem.png` and `stem.svg`.
pub fn write_runs(columns: &[RunColumn], stem: &Path) -> Result<Written, PlotError> {
    if columns.is_empty() {
        return Err(PlotError::Input("no run to plot".to_string()));
    }
    picture::write(&RunFigure { columns }, stem)
}

struct RunFigure<'a> {
    columns: &'a [RunColumn],
}

impl Picture for RunFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (COLUMN_WIDTH * self.columns.len() as u32, HEIGHT)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let areas = root.split_evenly((3, self.columns.len()));
        for (c, column) in self.columns.iter().enumerate() {
            let rows: Vec<Row> = column.trace.rows().collect();
            let t = |r: &Row| r.t;
            let n = rows.first().map_or(0, |r| r.q.len());
            let l = rows.first().map_or(0, |r| r.u.len());
            let coordinates: Vec<Series> = (0..n)
                .map(|i| Series {
                    label: column
                        .coordinates
                        .get(i)
                        .cloned()
                        .unwrap_or_else(|| format!("q{i}")),
                    points: rows.iter().map(|r| (t(r), r.q[i])).collect(),
                    color: COLORS[i % COLORS.len()],
                })
                .collect();
            let sigma = vec![Series {
                label: "σ".to_string(),
                points: rows.iter().map(|r| (t(r), r.sigma)).collect(),
                color: COLORS[0],
            }];
            let inputs: Vec<Series> = (0..l)
                .map(|i| Series {
                    label: if l == 1 {
                        "u".to_string()
                    } else {
                        format!("u{}", i + 1)
                    },
                    points: rows.iter().map(|r| (t(r), r.u[i])).collect(),
                    color: COLORS[(i + 1) % COLORS.len()],
                })
                .collect();
            let n = self.columns.len();
            let panels = [
                (Some(column.title.as_str()), "q  [m]", coordinates, true),
                (None, "σ  [m]", sigma, false),
                (None, "u  [N]", inputs, false),
            ];
            for (r, (caption, y_desc, series, legend)) in panels.into_iter().enumerate() {
                line_panel(&areas[r * n + c], caption, y_desc, &series, legend)?;
            }
        }
        Ok(())
    }
}

struct Series {
    label: String,
    points: Vec<(f64, f64)>,
    color: RGBColor,
}

fn line_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: Option<&str>,
    y_desc: &str,
    series: &[Series],
    legend: bool,
) -> Result<(), String> {
    let decimated: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| decimate(&s.points, BUCKETS))
        .collect();
    let (t0, t1) = decimated
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.0), hi.max(p.0))
        });
    let x = if t0 < t1 {
        (t0, t1)
    } else {
        padded_range([t0, t1].into_iter())
    };
    let y = padded_range(decimated.iter().flatten().map(|p| p.1));
    let (x_span, y_span) = (x.1 - x.0, y.1 - y.0);
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(64);
    if let Some(caption) = caption {
        builder.caption(caption, (FAMILY, 17));
    }
    let mut chart = builder
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(text)?;
    chart
        .configure_mesh()
        .x_desc("t  [s]")
        .y_desc(y_desc)
        .x_label_formatter(&|v| tick_label(*v, x_span))
        .y_label_formatter(&|v| tick_label(*v, y_span))
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(RGBColor(244, 244, 244))
        .draw()
        .map_err(text)?;
    for (s, points) in series.iter().zip(decimated) {
        let color = s.color;
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(text)?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if legend || series.len() > 1 {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(text)?;
    }
    Ok(())
}

/// Reads a trajectory CSV as written by `ctc run --csv` / `ctc simulate --csv`
/// (columns found by name in the header; `t`, `q0..`, `sigma` and `u0..`
/// are needed, the others are optional).
pub fn read_trace_csv(path: &Path) -> Result<Trace, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|source| PlotError::Read {
        file: path.to_path_buf(),
        source,
    })?;
    parse_trace_csv(&text, path)
}

/// Parses CSV text (see [`read_trace_csv`]); `path` names the input in errors.
pub fn parse_trace_csv(text: &str, path: &Path) -> Result<Trace, PlotError> {
    let file = path.to_path_buf();
    let parse_error = |line: usize, message: String| PlotError::Parse {
        file: file.clone(),
        line,
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let Some((header_line, header)) = lines.next() else {
        return Err(PlotError::Invalid {
            file,
            message: "empty file: expected a trajectory CSV".to_string(),
        });
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| -> Result<usize, PlotError> {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            parse_error(
                header_line,
                format!("no `{name}` column in the header (expected t,q0,..,sigma,u0,..)"),
            )
        })
    };
    let t_col = column("t")?;
    let optional = |name: &str| names.iter().position(|n| *n == name);
    // As many coordinates and inputs as the header has q0, q1, .. and u0, u1, ..
    let n = (0..)
        .take_while(|i| optional(&format!("q{i}")).is_some())
        .count();
    let l = (0..)
        .take_while(|i| optional(&format!("u{i}")).is_some())
        .count();
    if n == 0 || n > ctc_shared::capacity::MAX_N {
        column("q0")?;
        return Err(parse_error(
            header_line,
            format!("{n} coordinate columns: more than the capacity"),
        ));
    }
    if l == 0 || l > ctc_shared::capacity::MAX_L {
        column("u0")?;
        return Err(parse_error(
            header_line,
            format!("{l} input columns: more than the capacity"),
        ));
    }
    let q_cols: Vec<usize> = (0..n)
        .map(|i| column(&format!("q{i}")))
        .collect::<Result<_, _>>()?;
    let sigma_col = column("sigma")?;
    let u_cols: Vec<usize> = (0..l)
        .map(|i| column(&format!("u{i}")))
        .collect::<Result<_, _>>()?;
    let qd_cols: Vec<Option<usize>> = (0..n).map(|i| optional(&format!("qd{i}"))).collect();
    let iterations_col = optional("iterations");
    let residual_col = optional("residual");
    let condition_col = optional("condition");

    let mut trace = Trace::with_capacity(0, n, l);
    for (line, content) in lines {
        let fields: Vec<&str> = content.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(parse_error(
                line,
                format!("{} fields, the header has {}", fields.len(), names.len()),
            ));
        }
        let number = |col: usize| -> Result<f64, PlotError> {
            fields[col].parse::<f64>().map_err(|_| {
                parse_error(
                    line,
                    format!(
                        "`{}` is not a number (column `{}` = {:?})",
                        fields[col], names[col], fields[col]
                    ),
                )
            })
        };
        let maybe = |col: Option<usize>| col.map_or(Ok(f64::NAN), number);
        let mut q = Coordinates::zeros(n);
        let mut qd = Coordinates::zeros(n);
        for i in 0..n {
            q[i] = number(q_cols[i])?;
            qd[i] = maybe(qd_cols[i])?;
        }
        let mut u = Inputs::zeros(l);
        for i in 0..l {
            u[i] = number(u_cols[i])?;
        }
        let t = number(t_col)?;
        if !t.is_finite() {
            return Err(parse_error(
                line,
                format!("time `{}` is not finite", fields[t_col]),
            ));
        }
        let iterations = match iterations_col {
            Some(col) => fields[col].parse::<u32>().map_err(|_| {
                parse_error(
                    line,
                    format!("`{}` (iterations) is not a count", fields[col]),
                )
            })?,
            None => 0,
        };
        trace.push(&Row {
            t,
            q,
            qd,
            sigma: number(sigma_col)?,
            u,
            iterations,
            residual: maybe(residual_col)?,
            condition: maybe(condition_col)?,
        });
    }
    if trace.is_empty() {
        return Err(PlotError::Invalid {
            file,
            message: "no data rows after the header".to_string(),
        });
    }
    Ok(trace)
}

//! `ctc plot --timeline`: a realtime run's deadline timeline (the plant's
//! `--timeline` CSV): the plant's tick lateness and the round trip per
//! period on a log axis, against the deadline, with every missed period
//! marked (machine stalls of the plant, and of the controller where `ctc
//! run` marked them, apart).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use ctc_shared::deadline::{parse_timeline_csv, TimelinePoint};

use crate::picture::{self, decimate, text, Picture, PlotError, Written, FAMILY};

const SIZE: (u32, u32) = (1100, 560);
const BUCKETS: usize = 1000;
/// Values below this are drawn at it (log axis).
const FLOOR_US: f64 = 0.1;

/// A timeline read from a file.
#[derive(Clone, Debug)]
pub struct Timeline {
    pub file: PathBuf,
    pub points: Vec<TimelinePoint>,
}

impl Timeline {
    pub fn load(path: &Path) -> Result<Timeline, PlotError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlotError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let points = parse_timeline_csv(&text).map_err(|message| PlotError::Invalid {
            file: path.to_path_buf(),
            message,
        })?;
        if points.is_empty() {
            return Err(PlotError::Invalid {
                file: path.to_path_buf(),
                message: "no period recorded (was the run realtime?)".into(),
            });
        }
        Ok(Timeline {
            file: path.to_path_buf(),
            points,
        })
    }

    pub fn misses(&self) -> usize {
        self.points.iter().filter(|p| p.missed).count()
    }

    pub fn stalls(&self) -> usize {
        self.points.iter().filter(|p| p.machine_stall).count()
    }

    /// Misses marked as controller stalls (None: the file does not say).
    pub fn controller_stalls(&self) -> Option<usize> {
        self.points
            .iter()
            .any(|p| p.controller_stall.is_some())
            .then(|| {
                self.points
                    .iter()
                    .filter(|p| p.missed && p.controller_stall == Some(true))
                    .count()
            })
    }
}

/// Draws the timeline to `stem.png` and `stem.svg`; `deadline_us`, if
/// known, as a horizontal line.
pub fn write_timeline(
    timeline: &Timeline,
    deadline_us: Option<f64>,
    stem: &Path,
) -> Result<Written, PlotError> {
    picture::write(
        &TimelineFigure {
            timeline,
            deadline_us,
        },
        stem,
    )
}

struct TimelineFigure<'a> {
    timeline: &'a Timeline,
    deadline_us: Option<f64>,
}

impl Picture for TimelineFigure<'_> {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let points = &self.timeline.points;
        let t0 = points.first().map_or(0.0, |p| p.t);
        let t1 = points.last().map_or(1.0, |p| p.t).max(t0 + 1e-3);
        let at_floor = |v: f64| v.max(FLOOR_US);
        let y_max = points
            .iter()
            .flat_map(|p| [p.tick_lateness_us, p.round_trip_us])
            .chain(self.deadline_us)
            .filter(|v| v.is_finite())
            .fold(10.0_f64, f64::max)
            * 2.0;
        let title = format!(
            "{}: {} periods, {} missed ({} machine stalls{})",
            self.timeline
                .file
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            points.len(),
            self.timeline.misses(),
            self.timeline.stalls(),
            self.timeline
                .controller_stalls()
                .map_or_else(String::new, |c| format!(", {c} controller stalls"))
        );
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 18))
            .margin(12)
            .margin_right(30)
            .x_label_area_size(44)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, (FLOOR_US..y_max).log_scale())
            .map_err(text)?;
        chart
            .configure_mesh()
            .x_desc("plant time  [s]")
            .y_desc("[µs]  (log)")
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .light_line_style(RGBColor(244, 244, 244))
            .draw()
            .map_err(text)?;
        let series = |f: fn(&TimelinePoint) -> f64| -> Vec<(f64, f64)> {
            let raw: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| f(p).is_finite())
                .map(|p| (p.t, at_floor(f(p))))
                .collect();
            decimate(&raw, BUCKETS)
        };
        let tick = RGBColor(31, 119, 180);
        let trip = RGBColor(44, 160, 44);
        chart
            .draw_series(LineSeries::new(
                series(|p| p.round_trip_us),
                trip.stroke_width(1),
            ))
            .map_err(text)?
            .label("round trip (state sent to command received)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], trip.stroke_width(2))
            });
        chart
            .draw_series(LineSeries::new(
                series(|p| p.tick_lateness_us),
                tick.stroke_width(1),
            ))
            .map_err(text)?
            .label("plant tick lateness")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], tick.stroke_width(2))
            });
        if let Some(d) = self.deadline_us {
            let grey = RGBColor(90, 90, 90);
            chart
                .draw_series(LineSeries::new([(t0, d), (t1, d)], grey.stroke_width(1)))
                .map_err(text)?
                .label(format!("deadline ({d:.0} µs after the tick)"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], grey.stroke_width(2))
                });
        }
        // Every miss as a mark at the top of the picture: red when the
        // loop itself was late, purple when the machine stalled the
        // controller, orange when it stalled the plant.
        let top = y_max / 1.5;
        let miss = RGBColor(214, 39, 40);
        let stall = RGBColor(255, 127, 14);
        let controller_stall = RGBColor(148, 103, 189);
        let stalled_controller = |p: &TimelinePoint| p.controller_stall == Some(true);
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|p| p.missed && !p.machine_stall && !stalled_controller(p))
                    .map(|p| Circle::new((p.t, top), 3, miss.filled())),
            )
            .map_err(text)?
            .label(if self.timeline.controller_stalls().is_some() {
                "missed deadline (loop alone)"
            } else {
                "missed deadline (controller late)"
            })
            .legend(move |(x, y)| Circle::new((x + 9, y), 3, miss.filled()));
        if self.timeline.controller_stalls().is_some() {
            chart
                .draw_series(
                    points
                        .iter()
                        .filter(|p| p.missed && !p.machine_stall && stalled_controller(p))
                        .map(|p| {
                            Cross::new((p.t, top / 1.25), 4, controller_stall.stroke_width(2))
                        }),
                )
                .map_err(text)?
                .label("missed deadline, controller stall (held off its CPU)")
                .legend(move |(x, y)| Cross::new((x + 9, y), 4, controller_stall.stroke_width(2)));
        }
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|p| p.machine_stall)
                    .map(|p| TriangleMarker::new((p.t, top / 1.6), 4, stall.filled())),
            )
            .map_err(text)?
            .label("missed deadline, machine stall (plant itself late)")
            .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 4, stall.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(text)?;
        Ok(())
    }
}

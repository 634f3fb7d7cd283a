//! `ctc plot --model FILE`: a sketch of a model file's machine in its
//! reference configuration, on equal scales. Bars thick and blue with their
//! names and masses, rigid distances (cables, rods) thin and black, springs
//! as green zigzags (torsion springs as spirals) with their stiffness,
//! dampers dashed brown with their coefficient, rails and guide lines
//! dashed grey, point masses as discs (area proportional to mass), ground
//! points as hatched triangles, actuators as red arrows with their names
//! (a winch's cable, whose length is free, thin red). Every label is placed
//! where it covers nothing drawn: the first of eight places around its
//! anchor that keeps clear of every line, disc and earlier label. Below the
//! drawing: the descriptor coordinates q and a key of the elements drawn.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use ctc_shared::model::file::FileModel;
use ctc_shared::model::natural::{Actuator, Constraint, Coord, Force};

use crate::picture::{text, write, Picture, PlotError, Written, FAMILY};

struct Sketch<'a> {
    model: &'a FileModel,
    positions: Vec<[f64; 2]>,
    /// Each point's mass (0 for a point without one).
    masses: Vec<f64>,
    /// Each bar's mass.
    bar_masses: Vec<f64>,
}

/// Draws `model` to `stem.png` and `stem.svg`.
pub fn write_sketch(model: &FileModel, stem: &Path) -> Result<Written, PlotError> {
    let positions = model.equations.positions(&model.reference);
    let masses = (0..model.point_names.len())
        .map(|i| parameter(model, &format!("points[{i}].mass")))
        .collect();
    let bar_masses = (0..model.bars.len())
        .map(|b| parameter(model, &format!("bars[{b}].mass")))
        .collect();
    write(
        &Sketch {
            model,
            positions,
            masses,
            bar_masses,
        },
        stem,
    )
}

/// The value the file gave `field` (0 when it gave none).
fn parameter(model: &FileModel, field: &str) -> f64 {
    model
        .parameters
        .iter()
        .find(|(k, _)| k == field)
        .map_or(0.0, |(_, v)| *v)
}

const SIZE: (u32, u32) = (900, 760);
const MARGIN: u32 = 15;
const X_LABELS: u32 = 35;
const Y_LABELS: u32 = 50;
/// The strip below the drawing: the coordinates and the key.
const LEGEND: u32 = 64;

const BAR: [RGBColor; 2] = [RGBColor(80, 120, 190), RGBColor(25, 45, 105)];
const SPRING: RGBColor = RGBColor(0, 120, 0);
const DAMPER: RGBColor = RGBColor(150, 90, 0);
const RAIL: RGBColor = RGBColor(130, 130, 130);
const MASS: RGBColor = RGBColor(200, 60, 40);
const ACTUATOR: RGBColor = RGBColor(220, 0, 0);
const LABEL: RGBColor = RGBColor(0, 0, 0);

/// A pixel position on the picture.
type Px = (f64, f64);

/// What a label must keep clear of, in pixels.
#[derive(Default)]
struct Obstacles {
    /// Lines with their half widths.
    segments: Vec<(Px, Px, f64)>,
    /// Rails and guide lines: labels keep off them, arrows may lie along them.
    rails: Vec<(Px, Px, f64)>,
    discs: Vec<(Px, f64)>,
    boxes: Vec<[f64; 4]>,
}

impl Obstacles {
    fn polyline(&mut self, points: &[Px], width: f64) {
        for w in points.windows(2) {
            self.segments.push((w[0], w[1], 0.5 * width));
        }
    }

    fn line(&mut self, a: Px, b: Px, width: f64) {
        self.segments.push((a, b, 0.5 * width));
    }

    /// The distance from the box [x0, y0, x1, y1] to the nearest obstacle.
    fn clearance(&self, b: [f64; 4]) -> f64 {
        let mut d = f64::INFINITY;
        for (a, c, half) in self.segments.iter().chain(&self.rails) {
            d = d.min(segment_to_box(*a, *c, b) - half);
        }
        for (c, r) in &self.discs {
            d = d.min(point_to_box(*c, b) - r);
        }
        for o in &self.boxes {
            let dx = (o[0] - b[2]).max(b[0] - o[2]).max(0.0);
            let dy = (o[1] - b[3]).max(b[1] - o[3]).max(0.0);
            d = d.min(dx.hypot(dy));
        }
        d
    }
}

fn point_to_box(p: Px, b: [f64; 4]) -> f64 {
    let dx = (b[0] - p.0).max(p.0 - b[2]).max(0.0);
    let dy = (b[1] - p.1).max(p.1 - b[3]).max(0.0);
    dx.hypot(dy)
}

/// Sampled every 2 px: enough for placing labels.
fn segment_to_box(a: Px, c: Px, b: [f64; 4]) -> f64 {
    let steps = ((c.0 - a.0).hypot(c.1 - a.1) / 2.0).ceil().max(1.0) as usize;
    (0..=steps)
        .map(|k| {
            let s = k as f64 / steps as f64;
            point_to_box((a.0 + s * (c.0 - a.0), a.1 + s * (c.1 - a.1)), b)
        })
        .fold(f64::INFINITY, f64::min)
}

/// A label waiting to be placed.
struct Label {
    text: String,
    color: RGBColor,
    /// Where it belongs, in pixels, and how far from there it starts.
    anchor: Px,
    clear: f64,
    /// Only the place in this direction (an actuator's name at its arrow's end).
    toward: Option<[f64; 2]>,
}

/// The chart's data-to-pixel map (equal scales).
struct Frame {
    origin: Px,
    centre: [f64; 2],
    scale: f64,
}

impl Frame {
    fn px(&self, p: [f64; 2]) -> Px {
        (
            self.origin.0 + (p[0] - self.centre[0]) * self.scale,
            self.origin.1 - (p[1] - self.centre[1]) * self.scale,
        )
    }
}

impl Picture for Sketch<'_> {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let eq = &self.model.equations;
        let p = &self.positions;
        let (lo, hi) = bounds(p);
        // Equal scales on both axes, with a margin.
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(0.1);
        let (top, bottom) = root.split_vertically(SIZE.1 - LEGEND);
        let (n, m, l) = eq_sizes(self);
        let title = format!("{}  (n = {n}, m = {m}, l = {l})", self.model.name);
        let area = top
            .margin(8, 0, 0, 0)
            .titled(&title, (FAMILY, 22))
            .map_err(text)?;
        let (w, h) = area.dim_in_pixel();
        let plot = (
            f64::from(w.saturating_sub(2 * MARGIN + Y_LABELS).max(1)),
            f64::from(h.saturating_sub(2 * MARGIN + X_LABELS).max(1)),
        );
        let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
        let mut half_y = 0.75 * span;
        if (hi[0] - lo[0]) * 0.75 > half_y * plot.0 / plot.1 {
            half_y = 0.75 * (hi[0] - lo[0]) * plot.1 / plot.0;
        }
        let half_x = half_y * plot.0 / plot.1;
        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN)
            .x_label_area_size(X_LABELS)
            .y_label_area_size(Y_LABELS)
            .build_cartesian_2d(cx - half_x..cx + half_x, cy - half_y..cy + half_y)
            .map_err(text)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .bold_line_style(BLACK.mix(0.08))
            .x_desc("x (m)")
            .y_desc("y (m)")
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .label_style((FAMILY, 14))
            .draw()
            .map_err(text)?;
        let origin = chart.backend_coord(&(cx, cy));
        let frame = Frame {
            origin: (f64::from(origin.0), f64::from(origin.1)),
            centre: [cx, cy],
            scale: plot.1 / (2.0 * half_y),
        };
        // One unit of the drawing's furniture (arrows, zigzags, rings).
        let unit = span / 20.0;
        let unit_px = unit * frame.scale;
        let mut obstacles = Obstacles::default();
        let mut labels: Vec<Label> = Vec::new();
        let mut key = Key::default();
        let at = |i: usize| (p[i][0], p[i][1]);
        let seg = |a: [f64; 2], b: [f64; 2]| vec![(a[0], a[1]), (b[0], b[1])];

        // Guide lines, extended beyond their points.
        for c in &eq.constraints {
            if let Constraint::Slider { line: (a, b), .. } = c {
                let d = [p[*b][0] - p[*a][0], p[*b][1] - p[*a][1]];
                let s = 3.0 * span / d[0].hypot(d[1]).max(1e-12);
                let ends = vec![
                    (p[*a][0] - s * d[0], p[*a][1] - s * d[1]),
                    (p[*a][0] + s * d[0], p[*a][1] + s * d[1]),
                ];
                obstacles.rails.push((
                    frame.px([ends[0].0, ends[0].1]),
                    frame.px([ends[1].0, ends[1].1]),
                    0.5,
                ));
                dashed(&mut chart, ends, RAIL, 1, 6)?;
                key.rail = true;
            }
        }
        // A point whose only free coordinate is x (or y) runs on a rail.
        for (i, c) in eq.points.iter().enumerate() {
            let rail = match c {
                [Coord::Free(_), Coord::Fixed(_)] => {
                    Some(vec![(p[i][0] - span, p[i][1]), (p[i][0] + span, p[i][1])])
                }
                [Coord::Fixed(_), Coord::Free(_)] => {
                    Some(vec![(p[i][0], p[i][1] - span), (p[i][0], p[i][1] + span)])
                }
                _ => None,
            };
            if let Some(r) = rail {
                obstacles
                    .rails
                    .push((frame.px([r[0].0, r[0].1]), frame.px([r[1].0, r[1].1]), 0.5));
                dashed(&mut chart, r, RAIL, 1, 4)?;
                key.rail = true;
            }
        }
        // Ground: a triangle on a hatched base, on the side away from what
        // the point holds (under a pivot of upright bars, above one that
        // bars hang from).
        for (i, c) in eq.points.iter().enumerate() {
            if c.iter().all(|c| matches!(c, Coord::Fixed(_))) {
                let g = ground_side(self.model, p, i);
                let nrm = [-g[1], g[0]];
                let q = p[i];
                let along =
                    |s: f64, t: f64| (q[0] + s * g[0] + t * nrm[0], q[1] + s * g[1] + t * nrm[1]);
                let tri = vec![
                    along(0.0, 0.0),
                    along(unit, 0.7 * unit),
                    along(unit, -0.7 * unit),
                ];
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        tri.clone(),
                        BLACK.mix(0.25).filled(),
                    )))
                    .map_err(text)?;
                let mut closed = tri;
                closed.push(along(0.0, 0.0));
                chart
                    .draw_series(LineSeries::new(closed, BLACK.stroke_width(1)))
                    .map_err(text)?;
                let hatch = ShapeStyle::from(&BLACK).stroke_width(1);
                chart
                    .draw_series(LineSeries::new(
                        vec![along(unit, -1.1 * unit), along(unit, 1.1 * unit)],
                        hatch,
                    ))
                    .map_err(text)?;
                for k in 0..5 {
                    let t = -unit + 0.5 * unit * k as f64;
                    chart
                        .draw_series(LineSeries::new(
                            vec![along(unit, t), along(1.4 * unit, t + 0.4 * unit)],
                            hatch,
                        ))
                        .map_err(text)?;
                }
                let centre = along(0.7 * unit, 0.0);
                obstacles
                    .discs
                    .push((frame.px([centre.0, centre.1]), 0.9 * unit_px));
                key.ground = true;
            }
        }
        // Rigid distances that are not bars, and rods written as linear constraints.
        for c in &eq.constraints {
            let pair = match c {
                Constraint::Distance { points: (a, b), .. }
                    if !self.model.bars.iter().any(|(_, q)| q == &(*a, *b)) =>
                {
                    Some((*a, *b))
                }
                Constraint::Linear { terms, .. } => {
                    let involved: Vec<usize> = (0..p.len())
                        .filter(|i| {
                            eq.points[*i].iter().any(|c| {
                                matches!(c, Coord::Free(k) if terms.iter().any(|(t, _)| t == k))
                            })
                        })
                        .collect();
                    match involved[..] {
                        [a, b] => Some((a, b)),
                        _ => None,
                    }
                }
                _ => None,
            };
            if let Some((a, b)) = pair {
                chart
                    .draw_series(LineSeries::new(
                        seg(p[a], p[b]),
                        ShapeStyle::from(&BLACK).stroke_width(2),
                    ))
                    .map_err(text)?;
                obstacles.line(frame.px(p[a]), frame.px(p[b]), 2.0);
                key.rigid = true;
            }
        }
        // A winch's cable: the line a tension acts along.
        for a in &eq.actuators {
            if let Actuator::Tension { points: (a, b) } = a {
                chart
                    .draw_series(LineSeries::new(
                        seg(p[*a], p[*b]),
                        ShapeStyle::from(&ACTUATOR.mix(0.6)).stroke_width(1),
                    ))
                    .map_err(text)?;
                obstacles.line(frame.px(p[*a]), frame.px(p[*b]), 1.0);
            }
        }
        // Springs and dampers between two points: side by side when both
        // join the same pair.
        let both = |a: usize, b: usize| {
            let joins = |f: &Force, spring: bool| match f {
                Force::Spring { points, .. } if spring => same_pair(*points, (a, b)),
                Force::Damper { points, .. } if !spring => same_pair(*points, (a, b)),
                _ => false,
            };
            eq.forces.iter().any(|f| joins(f, true)) && eq.forces.iter().any(|f| joins(f, false))
        };
        for f in &eq.forces {
            match f {
                Force::Spring {
                    points: (a, b), k, ..
                } => {
                    let side = if both(*a, *b) { 0.8 * unit } else { 0.0 };
                    let o = offset(p[*a], p[*b], side);
                    let (pa, pb) = (shift(p[*a], o), shift(p[*b], o));
                    bracket(&mut chart, [p[*a], p[*b]], [pa, pb], SPRING)?;
                    let zig = zigzag(pa, pb, unit);
                    chart
                        .draw_series(LineSeries::new(
                            zig.clone(),
                            ShapeStyle::from(&SPRING).stroke_width(2),
                        ))
                        .map_err(text)?;
                    let zig_px: Vec<Px> = zig.iter().map(|q| frame.px([q.0, q.1])).collect();
                    obstacles.polyline(&zig_px, 2.0);
                    labels.push(Label {
                        text: format!("k = {} N/m", number(*k)),
                        color: SPRING,
                        anchor: frame.px(mid(pa, pb)),
                        clear: 0.4 * unit_px + 7.0,
                        toward: None,
                    });
                    key.spring = true;
                }
                Force::Damper { points: (a, b), c } => {
                    let side = if both(*a, *b) {
                        -0.8 * unit
                    } else {
                        0.6 * unit
                    };
                    let o = offset(p[*a], p[*b], side);
                    let (pa, pb) = (shift(p[*a], o), shift(p[*b], o));
                    bracket(&mut chart, [p[*a], p[*b]], [pa, pb], DAMPER)?;
                    dashed(&mut chart, seg(pa, pb), DAMPER, 3, 5)?;
                    obstacles.line(frame.px(pa), frame.px(pb), 3.0);
                    labels.push(Label {
                        text: format!("c = {} N s/m", number(*c)),
                        color: DAMPER,
                        anchor: frame.px(mid(pa, pb)),
                        clear: 7.0,
                        toward: None,
                    });
                    key.damper = true;
                }
                Force::CoordinateSpring { coordinate, k, .. }
                | Force::CoordinateDamper {
                    coordinate, c: k, ..
                } => {
                    // To the ground, along the coordinate's axis.
                    let Some((i, axis)) = natural_owner(eq, *coordinate) else {
                        continue;
                    };
                    let dir = if axis == 0 { [-1.0, 0.0] } else { [0.0, -1.0] };
                    let far = [p[i][0] + 3.0 * unit * dir[0], p[i][1] + 3.0 * unit * dir[1]];
                    let spring = matches!(f, Force::CoordinateSpring { .. });
                    let (color, unit_text) = if spring {
                        (SPRING, "N/m")
                    } else {
                        (DAMPER, "N s/m")
                    };
                    let line = if spring {
                        zigzag(p[i], far, unit)
                    } else {
                        seg(p[i], far)
                    };
                    chart
                        .draw_series(LineSeries::new(
                            line.clone(),
                            ShapeStyle::from(&color).stroke_width(2),
                        ))
                        .map_err(text)?;
                    let n = offset(p[i], far, 0.8 * unit);
                    chart
                        .draw_series(LineSeries::new(
                            vec![
                                (far[0] - n[0], far[1] - n[1]),
                                (far[0] + n[0], far[1] + n[1]),
                            ],
                            ShapeStyle::from(&BLACK).stroke_width(2),
                        ))
                        .map_err(text)?;
                    let line_px: Vec<Px> = line.iter().map(|q| frame.px([q.0, q.1])).collect();
                    obstacles.polyline(&line_px, 2.0);
                    labels.push(Label {
                        text: format!(
                            "{} = {} {unit_text}",
                            if spring { "k" } else { "c" },
                            number(*k)
                        ),
                        color,
                        anchor: frame.px(mid(p[i], far)),
                        clear: 0.5 * unit_px + 4.0,
                        toward: None,
                    });
                    if spring {
                        key.spring = true;
                    } else {
                        key.damper = true;
                    }
                }
                Force::TorsionSpring { bars, k, .. } => {
                    let joint = shared_point(bars).unwrap_or(bars[0].0);
                    let spiral: Vec<(f64, f64)> = (0..=96)
                        .map(|s| {
                            let t = s as f64 / 96.0;
                            let a = t * 2.0 * std::f64::consts::TAU;
                            let r = (0.35 + 0.65 * t) * unit;
                            (p[joint][0] + r * a.cos(), p[joint][1] + r * a.sin())
                        })
                        .collect();
                    chart
                        .draw_series(LineSeries::new(
                            spiral,
                            ShapeStyle::from(&SPRING).stroke_width(2),
                        ))
                        .map_err(text)?;
                    obstacles.discs.push((frame.px(p[joint]), unit_px + 1.0));
                    labels.push(Label {
                        text: format!("k = {} N m/rad", number(*k)),
                        color: SPRING,
                        anchor: frame.px(p[joint]),
                        clear: 2.0 * unit_px + 4.0,
                        toward: None,
                    });
                    key.spring = true;
                }
                Force::TorsionDamper { bars, c } => {
                    let joint = shared_point(bars).unwrap_or(bars[0].0);
                    let ring: Vec<(f64, f64)> = (0..=48)
                        .map(|s| {
                            let t = s as f64 / 48.0 * std::f64::consts::TAU;
                            (
                                p[joint][0] + 1.25 * unit * t.cos(),
                                p[joint][1] + 1.25 * unit * t.sin(),
                            )
                        })
                        .collect();
                    dashed(&mut chart, ring, DAMPER, 2, 3)?;
                    obstacles
                        .discs
                        .push((frame.px(p[joint]), 1.25 * unit_px + 1.0));
                    labels.push(Label {
                        text: format!("c = {} N m s/rad", number(*c)),
                        color: DAMPER,
                        anchor: frame.px(p[joint]),
                        clear: 2.0 * unit_px + 4.0,
                        toward: None,
                    });
                    key.damper = true;
                }
            }
        }
        // Bars, longest first, so a shorter bar along a longer one shows on top of it.
        let mut order: Vec<usize> = (0..self.model.bars.len()).collect();
        let length = |b: usize| {
            let (a, c) = self.model.bars[b].1;
            (p[c][0] - p[a][0]).hypot(p[c][1] - p[a][1])
        };
        order.sort_by(|x, y| length(*y).total_cmp(&length(*x)));
        for (k, b) in order.iter().enumerate() {
            let (name, (a, c)) = &self.model.bars[*b];
            chart
                .draw_series(LineSeries::new(
                    seg(p[*a], p[*c]),
                    ShapeStyle::from(&BAR[k % 2]).stroke_width(7),
                ))
                .map_err(text)?;
            obstacles.line(frame.px(p[*a]), frame.px(p[*c]), 7.0);
            let mass = self.bar_masses.get(*b).copied().unwrap_or(0.0);
            labels.push(Label {
                text: if mass > 0.0 {
                    format!("{name} ({} kg)", number(mass))
                } else {
                    name.clone()
                },
                color: BAR[1],
                anchor: frame.px(mid(p[*a], p[*c])),
                clear: 10.0,
                toward: None,
            });
            key.bar = true;
        }
        // Points: discs, and their names (with masses) first in line for a place.
        let mut point_labels = Vec::new();
        for (i, c) in eq.points.iter().enumerate() {
            let fixed = c.iter().all(|c| matches!(c, Coord::Fixed(_)));
            let m = self.masses.get(i).copied().unwrap_or(0.0);
            let radius = if m > 0.0 {
                (6.0 + 6.0 * m.sqrt()).min(30.0)
            } else {
                4.0
            };
            let style = if fixed {
                BLACK.filled()
            } else {
                MASS.mix(0.85).filled()
            };
            chart
                .draw_series(std::iter::once(Circle::new(at(i), radius as i32, style)))
                .map_err(text)?;
            obstacles.discs.push((frame.px(p[i]), radius));
            point_labels.push(Label {
                text: if m > 0.0 {
                    format!("{} ({} kg)", self.model.point_names[i], number(m))
                } else {
                    self.model.point_names[i].clone()
                },
                color: LABEL,
                anchor: frame.px(p[i]),
                clear: radius + 6.0,
                toward: None,
            });
            if m > 0.0 {
                key.mass = true;
            }
        }
        // Actuators: arrows (an arc for a torque), their names at the far end.
        let mut actuator_labels = Vec::new();
        for (k, a) in eq.actuators.iter().enumerate() {
            let name = self.model.actuator_names[k].clone();
            key.actuator = true;
            let (point, dir) = match a {
                Actuator::Force { coordinate } => {
                    let Some((i, axis)) = natural_owner(eq, *coordinate) else {
                        continue;
                    };
                    (i, if axis == 0 { [1.0, 0.0] } else { [0.0, 1.0] })
                }
                Actuator::Tension { points: (a, b) } => {
                    let d = [p[*a][0] - p[*b][0], p[*a][1] - p[*b][1]];
                    let r = d[0].hypot(d[1]).max(1e-12);
                    (*b, [d[0] / r, d[1] / r])
                }
                Actuator::Torque { bar: (a, b) } => {
                    // A torque on a rigid bar is the same wherever it is
                    // drawn: around a point a third along the bar, clear of
                    // the joint's springs and ground.
                    let r = 1.7 * unit;
                    let centre = [
                        p[*a][0] + 0.35 * (p[*b][0] - p[*a][0]),
                        p[*a][1] + 0.35 * (p[*b][1] - p[*a][1]),
                    ];
                    let arc: Vec<(f64, f64)> = (0..=32)
                        .map(|s| {
                            let t = s as f64 / 32.0 * 1.5 * std::f64::consts::PI;
                            (centre[0] + r * t.cos(), centre[1] + r * t.sin())
                        })
                        .collect();
                    let end = arc[arc.len() - 1];
                    let arc_px: Vec<Px> = arc.iter().map(|q| frame.px([q.0, q.1])).collect();
                    obstacles.polyline(&arc_px, 3.0);
                    chart
                        .draw_series(LineSeries::new(
                            arc,
                            ShapeStyle::from(&ACTUATOR).stroke_width(3),
                        ))
                        .map_err(text)?;
                    // Counter-clockwise: the tangent at 270 degrees points along +x.
                    arrow_head(&mut chart, [end.0, end.1], [1.0, 0.0], unit)?;
                    actuator_labels.push(Label {
                        text: name,
                        color: ACTUATOR,
                        anchor: frame.px([end.0 + 0.8 * unit, end.1]),
                        clear: 4.0,
                        toward: Some([1.0, 0.0]),
                    });
                    continue;
                }
            };
            // Pushing (the head on the point) or pulling (the tail on it):
            // whichever end lands further from everything else.
            let q = p[point];
            let push = [q[0] - 3.0 * unit * dir[0], q[1] - 3.0 * unit * dir[1]];
            let pull = [q[0] + 3.0 * unit * dir[0], q[1] + 3.0 * unit * dir[1]];
            let room = |e: [f64; 2]| {
                let e = frame.px(e);
                let b = [e.0 - 2.0, e.1 - 2.0, e.0 + 2.0, e.1 + 2.0];
                // Everything but the rails and the point's own disc.
                let others = Obstacles {
                    segments: obstacles.segments.clone(),
                    discs: obstacles
                        .discs
                        .iter()
                        .filter(|(c, _)| (c.0 - frame.px(q).0).hypot(c.1 - frame.px(q).1) > 1.0)
                        .copied()
                        .collect(),
                    ..Obstacles::default()
                };
                others.clearance(b)
            };
            let pulls = room(pull) > room(push) + 1.0;
            let (tail, head, far, out) = if pulls {
                (q, pull, pull, dir)
            } else {
                (push, q, push, [-dir[0], -dir[1]])
            };
            let shaft_end = [head[0] - 0.9 * unit * dir[0], head[1] - 0.9 * unit * dir[1]];
            chart
                .draw_series(LineSeries::new(
                    seg(tail, shaft_end),
                    ShapeStyle::from(&ACTUATOR).stroke_width(3),
                ))
                .map_err(text)?;
            arrow_head(&mut chart, head, dir, unit)?;
            obstacles.line(frame.px(tail), frame.px(head), 0.9 * unit_px);
            actuator_labels.push(Label {
                text: name,
                color: ACTUATOR,
                anchor: frame.px(far),
                clear: 4.0,
                toward: Some(out),
            });
        }
        // Labels: actuators' names, then points', then the rest.
        let area_px = {
            let (x0, y0) = frame.px([cx - half_x, cy + half_y]);
            let (x1, y1) = frame.px([cx + half_x, cy - half_y]);
            [x0, y0, x1, y1]
        };
        for label in actuator_labels
            .into_iter()
            .chain(point_labels)
            .chain(labels)
        {
            let style = TextStyle::from((FAMILY, 15).into_font())
                .color(&label.color)
                .pos(Pos::new(HPos::Left, VPos::Top));
            let (tw, th) = root.estimate_text_size(&label.text, &style).map_err(text)?;
            let b = place(&label, (f64::from(tw), f64::from(th)), &obstacles, area_px);
            root.draw_text(&label.text, &style, (b[0] as i32, b[1] as i32))
                .map_err(text)?;
            obstacles.boxes.push(b);
        }
        key.draw(&bottom, &self.model.coordinate_names)
    }
}

/// The box of the first of eight places around the label's anchor that
/// keeps 5 px clear of everything inside the plot, trying further out
/// when all eight are taken; else the clearest.
fn place(label: &Label, size: (f64, f64), obstacles: &Obstacles, area: [f64; 4]) -> [f64; 4] {
    let (w, h) = size;
    let (x, y) = label.anchor;
    let boxed = |o: [f64; 2]| [o[0], o[1], o[0] + w, o[1] + h];
    let inside =
        |b: [f64; 4]| b[0] >= area[0] && b[1] >= area[1] && b[2] <= area[2] && b[3] <= area[3];
    let score = |b: [f64; 4]| {
        let s = obstacles.clearance(b);
        if inside(b) {
            s
        } else {
            s - 1000.0
        }
    };
    let mut best = [x, y, x + w, y + h];
    let mut best_score = f64::NEG_INFINITY;
    for further in [0.0, 6.0, 12.0, 20.0, 30.0, 45.0] {
        let c = label.clear + further;
        let d = c * std::f64::consts::FRAC_1_SQRT_2;
        let around = [
            [x + c, y - 0.5 * h],     // right
            [x + d, y - d - h],       // above right
            [x + d, y + d],           // below right
            [x - c - w, y - 0.5 * h], // left
            [x - d - w, y - d - h],   // above left
            [x - d - w, y + d],       // below left
            [x - 0.5 * w, y - c - h], // above
            [x - 0.5 * w, y + c],     // below
        ];
        let candidates: Vec<[f64; 2]> = match label.toward {
            // Away from the arrow along its direction (pixel y points
            // down), else to either side of that.
            Some(t) if t[0].abs() >= t[1].abs() => {
                if t[0] > 0.0 {
                    vec![around[0], around[1], around[2]]
                } else {
                    vec![around[3], around[4], around[5]]
                }
            }
            Some(t) => {
                if t[1] > 0.0 {
                    vec![around[6], around[1], around[4]]
                } else {
                    vec![around[7], around[2], around[5]]
                }
            }
            None => around.to_vec(),
        };
        for o in candidates {
            let b = boxed(o);
            let s = score(b);
            if s >= 5.0 {
                return b;
            }
            if s > best_score + 0.5 {
                best = b;
                best_score = s;
            }
        }
    }
    best
}

/// Which kinds of element the key under the drawing shows.
#[derive(Default)]
struct Key {
    bar: bool,
    rigid: bool,
    spring: bool,
    damper: bool,
    rail: bool,
    ground: bool,
    mass: bool,
    actuator: bool,
}

impl Key {
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        coordinates: &[String],
    ) -> Result<(), String> {
        let font =
            TextStyle::from((FAMILY, 15).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
        let legend = format!("q = [{}]", coordinates.join(", "));
        area.draw_text(&legend, &font, (70, 16)).map_err(text)?;
        let items: [(bool, &str, RGBColor, u32, bool); 7] = [
            (self.bar, "bar", BAR[0], 7, false),
            (self.rigid, "rigid distance", BLACK, 2, false),
            (self.spring, "spring", SPRING, 2, false),
            (self.damper, "damper", DAMPER, 3, true),
            (self.rail, "rail / guide", RAIL, 1, true),
            (self.actuator, "actuator", ACTUATOR, 3, false),
            (self.mass, "point mass", MASS, 0, false),
        ];
        let mut x = 70;
        let y = 44;
        for (shown, name, color, width, dashes) in items {
            if !shown {
                continue;
            }
            if width == 0 {
                area.draw(&Circle::new((x + 12, y), 6, color.mix(0.85).filled()))
                    .map_err(text)?;
            } else if dashes {
                for k in 0..3 {
                    let x0 = x + 9 * k;
                    area.draw(&PathElement::new(
                        vec![(x0, y), (x0 + 5, y)],
                        ShapeStyle::from(&color).stroke_width(width),
                    ))
                    .map_err(text)?;
                }
            } else {
                area.draw(&PathElement::new(
                    vec![(x, y), (x + 24, y)],
                    ShapeStyle::from(&color).stroke_width(width),
                ))
                .map_err(text)?;
            }
            area.draw_text(name, &font, (x + 30, y)).map_err(text)?;
            let (tw, _) = area.estimate_text_size(name, &font).map_err(text)?;
            x += 30 + tw as i32 + 22;
        }
        if self.ground {
            area.draw(&Polygon::new(
                vec![(x + 12, y - 6), (x + 5, y + 6), (x + 19, y + 6)],
                BLACK.mix(0.25).filled(),
            ))
            .map_err(text)?;
            area.draw_text("ground", &font, (x + 30, y)).map_err(text)?;
        }
        Ok(())
    }
}

/// The axis direction with the most room at ground point `i`: against the
/// mean direction of everything attached to it (down when nothing is).
fn ground_side(model: &FileModel, p: &[[f64; 2]], i: usize) -> [f64; 2] {
    let eq = &model.equations;
    let mut pairs: Vec<(usize, usize)> = model.bars.iter().map(|(_, b)| *b).collect();
    for c in &eq.constraints {
        if let Constraint::Distance { points, .. } = c {
            pairs.push(*points);
        }
    }
    for f in &eq.forces {
        if let Force::Spring { points, .. } | Force::Damper { points, .. } = f {
            pairs.push(*points);
        }
    }
    for a in &eq.actuators {
        if let Actuator::Tension { points } = a {
            pairs.push(*points);
        }
    }
    let mut sum = [0.0, 0.0];
    for (a, b) in pairs {
        let other = if a == i {
            b
        } else if b == i {
            a
        } else {
            continue;
        };
        let d = [p[other][0] - p[i][0], p[other][1] - p[i][1]];
        let r = d[0].hypot(d[1]);
        if r > 1e-12 {
            sum = [sum[0] + d[0] / r, sum[1] + d[1] / r];
        }
    }
    let away = [-sum[0], -sum[1]];
    if away[0].hypot(away[1]) < 1e-9 {
        [0.0, -1.0]
    } else if away[1].abs() >= away[0].abs() {
        [0.0, away[1].signum()]
    } else {
        [away[0].signum(), 0.0]
    }
}

fn bounds(p: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for q in p {
        for a in 0..2 {
            lo[a] = lo[a].min(q[a]);
            hi[a] = hi[a].max(q[a]);
        }
    }
    if !(lo[0].is_finite() && lo[1].is_finite() && hi[0].is_finite() && hi[1].is_finite()) {
        return ([0.0; 2], [0.0; 2]);
    }
    (lo, hi)
}

fn eq_sizes(s: &Sketch) -> (usize, usize, usize) {
    use ctc_shared::Equations;
    let z = s.model.equations.sizes();
    (z.n, z.m, z.l)
}

/// The point and axis (0 x, 1 y) a natural coordinate belongs to.
fn natural_owner(
    eq: &ctc_shared::model::natural::NaturalModel,
    coordinate: usize,
) -> Option<(usize, usize)> {
    eq.points.iter().enumerate().find_map(|(i, c)| {
        c.iter()
            .position(|c| *c == Coord::Free(coordinate))
            .map(|axis| (i, axis))
    })
}

fn same_pair(a: (usize, usize), b: (usize, usize)) -> bool {
    a == b || a == (b.1, b.0)
}

fn shared_point(bars: &[(usize, usize); 2]) -> Option<usize> {
    let [a, b] = bars;
    [a.0, a.1].into_iter().find(|p| *p == b.0 || *p == b.1)
}

/// A tick label without "-0".
fn tick(v: f64) -> String {
    let v = if v.abs() < 1e-9 { 0.0 } else { v };
    number((v * 1e6).round() / 1e6)
}

/// A number as short as it reads: 100, 0.5, 0.005.
fn number(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

fn mid(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])]
}

fn shift(a: [f64; 2], by: [f64; 2]) -> [f64; 2] {
    [a[0] + by[0], a[1] + by[1]]
}

/// `by` along the left normal of a -> b.
fn offset(a: [f64; 2], b: [f64; 2], by: f64) -> [f64; 2] {
    let d = [b[0] - a[0], b[1] - a[1]];
    let r = d[0].hypot(d[1]).max(1e-12);
    [-d[1] / r * by, d[0] / r * by]
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn dashed<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    width: u32,
    dash: u32,
) -> Result<(), String> {
    chart
        .draw_series(DashedLineSeries::new(
            points,
            dash,
            dash,
            ShapeStyle::from(&color).stroke_width(width),
        ))
        .map_err(text)?;
    Ok(())
}

/// Thin lines from two points to an element drawn beside the line between them.
fn bracket<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    points: [[f64; 2]; 2],
    ends: [[f64; 2]; 2],
    color: RGBColor,
) -> Result<(), String> {
    for (p, e) in points.iter().zip(ends) {
        if (p[0] - e[0]).hypot(p[1] - e[1]) > 0.0 {
            chart
                .draw_series(LineSeries::new(
                    vec![(p[0], p[1]), (e[0], e[1])],
                    ShapeStyle::from(&color).stroke_width(1),
                ))
                .map_err(text)?;
        }
    }
    Ok(())
}

/// A filled arrow head with its tip at `tip`, pointing along the unit vector `dir`.
fn arrow_head<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    tip: [f64; 2],
    dir: [f64; 2],
    unit: f64,
) -> Result<(), String> {
    let back = [tip[0] - 1.0 * unit * dir[0], tip[1] - 1.0 * unit * dir[1]];
    let n = [-dir[1] * 0.45 * unit, dir[0] * 0.45 * unit];
    chart
        .draw_series(std::iter::once(Polygon::new(
            vec![
                (tip[0], tip[1]),
                (back[0] + n[0], back[1] + n[1]),
                (back[0] - n[0], back[1] - n[1]),
            ],
            ACTUATOR.filled(),
        )))
        .map_err(text)?;
    Ok(())
}

/// A zigzag from a to b, eight teeth of width `unit`.
fn zigzag(a: [f64; 2], b: [f64; 2], unit: f64) -> Vec<(f64, f64)> {
    let n = offset(a, b, 0.4 * unit);
    let teeth = 8;
    (0..=2 * teeth + 2)
        .map(|k| {
            let s = k as f64 / (2 * teeth + 2) as f64;
            let side = if k == 0 || k == 2 * teeth + 2 {
                0.0
            } else if k % 2 == 0 {
                1.0
            } else {
                -1.0
            };
            (
                a[0] + s * (b[0] - a[0]) + side * n[0],
                a[1] + s * (b[1] - a[1]) + side * n[1],
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_never_read_minus_zero() {
        assert_eq!(tick(-1e-17), "0");
        assert_eq!(tick(-0.2), "-0.2");
        assert_eq!(tick(1.0), "1");
        assert_eq!(number(0.005), "0.005");
        assert_eq!(number(2000.0), "2000");
    }

    #[test]
    fn a_label_takes_the_first_clear_place() {
        let label = Label {
            text: "m2".into(),
            color: LABEL,
            anchor: (100.0, 100.0),
            clear: 10.0,
            toward: None,
        };
        let area = [0.0, 0.0, 400.0, 400.0];
        let mut obstacles = Obstacles::default();
        // Nothing in the way: to the right.
        let b = place(&label, (20.0, 10.0), &obstacles, area);
        assert_eq!(b, [110.0, 95.0, 130.0, 105.0]);
        // A line through the right-hand places: it moves to the left.
        obstacles.line((100.0, 50.0), (150.0, 150.0), 0.0);
        obstacles.line((105.0, 50.0), (105.0, 150.0), 0.0);
        let b = place(&label, (20.0, 10.0), &obstacles, area);
        assert_eq!(b, [70.0, 95.0, 90.0, 105.0]);
        assert!(obstacles.clearance(b) >= 5.0);
    }
}

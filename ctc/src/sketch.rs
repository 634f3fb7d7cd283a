//! `ctc plot --model FILE`: a sketch of a model file's machine in its
//! reference configuration. Bars thick, rigid distances (cables, rods) thin,
//! springs as zigzags, dampers dashed, guide lines dotted, point masses as
//! discs (area proportional to mass), ground points as hatched triangles,
//! actuators in red with their names, every point labelled.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use ctc_shared::model::file::FileModel;
use ctc_shared::model::natural::{Actuator, Constraint, Coord, Force};

use crate::picture::{text, write, Picture, PlotError, Written, FAMILY};

struct Sketch<'a> {
    model: &'a FileModel,
    positions: Vec<[f64; 2]>,
    masses: Vec<f64>,
}

/// Draws `model` to `stem.png` and `stem.svg`.
pub fn write_sketch(model: &FileModel, stem: &Path) -> Result<Written, PlotError> {
    let positions = model.equations.positions(&model.reference);
    let masses = point_masses(model);
    write(
        &Sketch {
            model,
            positions,
            masses,
        },
        stem,
    )
}

/// The diagonal mass of each point's first free coordinate (0 for fixed points).
fn point_masses(model: &FileModel) -> Vec<f64> {
    model
        .parameters
        .iter()
        .filter(|(k, _)| k.starts_with("points[") && k.ends_with("].mass"))
        .map(|(_, v)| *v)
        .collect()
}

const SIZE: (u32, u32) = (900, 700);

impl Picture for Sketch<'_> {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let eq = &self.model.equations;
        let p = &self.positions;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for q in p {
            for a in 0..2 {
                lo[a] = lo[a].min(q[a]);
                hi[a] = hi[a].max(q[a]);
            }
        }
        // Equal scales on both axes, with a margin.
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(0.1);
        let pad = 0.25 * span;
        let aspect = (SIZE.0 - 60) as f64 / (SIZE.1 - 110) as f64;
        let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
        let half_y = 0.5 * span + pad;
        let half_x = half_y * aspect;
        let title = format!(
            "{}  (n = {}, m = {}, l = {})",
            self.model.name,
            eq_sizes(self).0,
            eq_sizes(self).1,
            eq_sizes(self).2
        );
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 22))
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(cx - half_x..cx + half_x, cy - half_y..cy + half_y)
            .map_err(text)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style((FAMILY, 14))
            .draw()
            .map_err(text)?;
        let unit = span / 20.0;
        let line = |a: usize, b: usize| vec![(p[a][0], p[a][1]), (p[b][0], p[b][1])];
        // Guide lines, extended beyond their points.
        for c in &eq.constraints {
            if let Constraint::Slider { line: (a, b), .. } = c {
                let d = [p[*b][0] - p[*a][0], p[*b][1] - p[*a][1]];
                let s = 3.0 * span / d[0].hypot(d[1]).max(1e-12);
                let ends = vec![
                    (p[*a][0] - s * d[0], p[*a][1] - s * d[1]),
                    (p[*a][0] + s * d[0], p[*a][1] + s * d[1]),
                ];
                chart
                    .draw_series(DashedLineSeries::new(
                        ends,
                        2,
                        6,
                        ShapeStyle::from(&BLACK.mix(0.4)).stroke_width(1),
                    ))
                    .map_err(text)?;
            }
        }
        // A point whose only free coordinate is x (or y) runs on a rail.
        for (i, c) in eq.points.iter().enumerate() {
            let rail = match c {
                [Coord::Free(_), Coord::Fixed(_)] => {
                    Some([(p[i][0] - span, p[i][1]), (p[i][0] + span, p[i][1])])
                }
                [Coord::Fixed(_), Coord::Free(_)] => {
                    Some([(p[i][0], p[i][1] - span), (p[i][0], p[i][1] + span)])
                }
                _ => None,
            };
            if let Some(r) = rail {
                chart
                    .draw_series(DashedLineSeries::new(
                        r.to_vec(),
                        4,
                        4,
                        ShapeStyle::from(&BLACK.mix(0.5)).stroke_width(1),
                    ))
                    .map_err(text)?;
            }
        }
        for (_, (a, b)) in &self.model.bars {
            chart
                .draw_series(LineSeries::new(
                    line(*a, *b),
                    ShapeStyle::from(&RGBColor(40, 70, 140)).stroke_width(7),
                ))
                .map_err(text)?;
        }
        for c in &eq.constraints {
            match c {
                Constraint::Distance { points: (a, b), .. }
                    if !self.model.bars.iter().any(|(_, q)| q == &(*a, *b)) =>
                {
                    chart
                        .draw_series(LineSeries::new(
                            line(*a, *b),
                            ShapeStyle::from(&BLACK).stroke_width(2),
                        ))
                        .map_err(text)?;
                }
                Constraint::Linear { terms, .. } => {
                    // A rod written as a linear constraint between two points' coordinates.
                    let involved: Vec<usize> = (0..p.len())
                        .filter(|i| eq.points[*i].iter().any(|c| matches!(c, Coord::Free(k) if terms.iter().any(|(t, _)| t == k))))
                        .collect();
                    if let [a, b] = involved[..] {
                        chart
                            .draw_series(LineSeries::new(
                                line(a, b),
                                ShapeStyle::from(&BLACK).stroke_width(3),
                            ))
                            .map_err(text)?;
                    }
                }
                _ => {}
            }
        }
        for f in &eq.forces {
            match f {
                Force::Spring { points: (a, b), .. } => {
                    chart
                        .draw_series(LineSeries::new(
                            zigzag(p[*a], p[*b], unit),
                            ShapeStyle::from(&RGBColor(0, 120, 0)).stroke_width(2),
                        ))
                        .map_err(text)?;
                }
                Force::Damper { points: (a, b), .. } => {
                    let off = offset(p[*a], p[*b], 0.6 * unit);
                    let ends = vec![
                        (p[*a][0] + off[0], p[*a][1] + off[1]),
                        (p[*b][0] + off[0], p[*b][1] + off[1]),
                    ];
                    chart
                        .draw_series(DashedLineSeries::new(
                            ends,
                            6,
                            4,
                            ShapeStyle::from(&RGBColor(150, 90, 0)).stroke_width(3),
                        ))
                        .map_err(text)?;
                }
                Force::TorsionSpring { bars, .. } | Force::TorsionDamper { bars, .. } => {
                    let joint = shared_point(bars).unwrap_or(bars[0].0);
                    let ring: Vec<(f64, f64)> = (0..=24)
                        .map(|k| {
                            let t = k as f64 / 24.0 * std::f64::consts::TAU;
                            (
                                p[joint][0] + 0.9 * unit * t.cos(),
                                p[joint][1] + 0.9 * unit * t.sin(),
                            )
                        })
                        .collect();
                    chart
                        .draw_series(LineSeries::new(
                            ring,
                            ShapeStyle::from(&RGBColor(0, 120, 0)).stroke_width(2),
                        ))
                        .map_err(text)?;
                }
                _ => {}
            }
        }
        for (i, c) in eq.points.iter().enumerate() {
            let fixed = c.iter().all(|c| matches!(c, Coord::Fixed(_)));
            let (x, y) = (p[i][0], p[i][1]);
            if fixed {
                let tri = vec![
                    (x, y),
                    (x - 0.6 * unit, y - unit),
                    (x + 0.6 * unit, y - unit),
                    (x, y),
                ];
                chart
                    .draw_series(std::iter::once(Polygon::new(tri, BLACK.mix(0.3).filled())))
                    .map_err(text)?;
            }
            let m = self.masses.get(i).copied().unwrap_or(0.0);
            let radius = if m > 0.0 {
                (6.0 + 6.0 * m.sqrt()).min(30.0) as i32
            } else {
                4
            };
            chart
                .draw_series(std::iter::once(Circle::new(
                    (x, y),
                    radius,
                    RGBColor(200, 60, 40).mix(0.8).filled(),
                )))
                .map_err(text)?;
            let label = if m > 0.0 {
                format!("{} ({} kg)", self.model.point_names[i], m)
            } else {
                self.model.point_names[i].clone()
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    label,
                    (x + 0.5 * unit, y + 0.5 * unit),
                    (FAMILY, 15),
                )))
                .map_err(text)?;
        }
        for (k, a) in eq.actuators.iter().enumerate() {
            let name = &self.model.actuator_names[k];
            let red = ShapeStyle::from(&RED).stroke_width(3);
            let (at, dir) = match a {
                Actuator::Force { coordinate } => {
                    let point = eq
                        .points
                        .iter()
                        .position(|c| c.contains(&Coord::Free(*coordinate)))
                        .unwrap_or(0);
                    let axis = if eq.points[point][0] == Coord::Free(*coordinate) {
                        [1.0, 0.0]
                    } else {
                        [0.0, 1.0]
                    };
                    (p[point], axis)
                }
                Actuator::Tension { points: (a, b) } => {
                    let d = [p[*a][0] - p[*b][0], p[*a][1] - p[*b][1]];
                    let r = d[0].hypot(d[1]).max(1e-12);
                    (p[*b], [d[0] / r, d[1] / r])
                }
                Actuator::Torque { bar: (a, _) } => {
                    let arc: Vec<(f64, f64)> = (0..=16)
                        .map(|k| {
                            let t = k as f64 / 16.0 * 1.5 * std::f64::consts::PI;
                            (
                                p[*a][0] + 1.5 * unit * t.cos(),
                                p[*a][1] + 1.5 * unit * t.sin(),
                            )
                        })
                        .collect();
                    let end = arc[arc.len() - 1];
                    chart.draw_series(LineSeries::new(arc, red)).map_err(text)?;
                    chart
                        .draw_series(std::iter::once(Text::new(
                            name.clone(),
                            (end.0 + 0.3 * unit, end.1),
                            (FAMILY, 16).into_font().color(&RED),
                        )))
                        .map_err(text)?;
                    continue;
                }
            };
            let tail = (at[0] - 3.0 * unit * dir[0], at[1] - 3.0 * unit * dir[1]);
            chart
                .draw_series(LineSeries::new(vec![tail, (at[0], at[1])], red))
                .map_err(text)?;
            chart
                .draw_series(std::iter::once(Circle::new(tail, 3, RED.filled())))
                .map_err(text)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    name.clone(),
                    (tail.0, tail.1 - 0.8 * unit),
                    (FAMILY, 16).into_font().color(&RED),
                )))
                .map_err(text)?;
        }
        let legend = format!("q = [{}]", self.model.coordinate_names.join(", "));
        root.draw(&Text::new(legend, (70, (SIZE.1 - 20) as i32), (FAMILY, 15)))
            .map_err(text)?;
        Ok(())
    }
}

fn eq_sizes(s: &Sketch) -> (usize, usize, usize) {
    use ctc_shared::Equations;
    let z = s.model.equations.sizes();
    (z.n, z.m, z.l)
}

fn shared_point(bars: &[(usize, usize); 2]) -> Option<usize> {
    let [a, b] = bars;
    [a.0, a.1].into_iter().find(|p| *p == b.0 || *p == b.1)
}

fn offset(a: [f64; 2], b: [f64; 2], by: f64) -> [f64; 2] {
    let d = [b[0] - a[0], b[1] - a[1]];
    let r = d[0].hypot(d[1]).max(1e-12);
    [-d[1] / r * by, d[0] / r * by]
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

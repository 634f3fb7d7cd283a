//! From the raw model file to a checked `FileModel`: every rule names its
//! field (`points[1].mass`, indices from 0) and the value.

// `!(x > 0.0)` on purpose: a NaN must fail every check, as it does there.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::raw::*;
use super::{FileModel, FileTask, Output};
use crate::capacity::{MAX_L, MAX_M, MAX_N};
use crate::model::linear::LinearModel;
use crate::model::natural::{
    bar_mass, Actuator, Constraint, Coord, Force, Inertia, NaturalModel, Pair, Transform,
};
use crate::model::{Equations, ModelData};
use crate::scenario::ScenarioError;

type Result<T> = std::result::Result<T, ScenarioError>;

/// The reference configuration meets the constraints to this (relative to its size).
const TOLERANCE: f64 = 1e-9;

/// The scenario loader's error builder, and the parameters read so far.
struct Check {
    errors: crate::scenario::validate::Check,
    parameters: Vec<(String, f64)>,
}

impl std::ops::Deref for Check {
    type Target = crate::scenario::validate::Check;
    fn deref(&self) -> &Self::Target {
        &self.errors
    }
}

impl Check {
    /// A finite number, recorded as a parameter of the model.
    fn number(&mut self, value: f64, field: &str) -> Result<f64> {
        if !value.is_finite() {
            return Err(self.invalid(field, value, "must be a finite number"));
        }
        self.parameters.push((field.to_string(), value));
        Ok(value)
    }

    fn non_negative(&mut self, value: f64, field: &str) -> Result<f64> {
        if self.number(value, field)? < 0.0 {
            return Err(self.invalid(field, value, "must not be negative"));
        }
        Ok(value)
    }

    fn positive(&mut self, value: f64, field: &str) -> Result<f64> {
        if self.number(value, field)? <= 0.0 {
            return Err(self.invalid(field, value, "must be positive"));
        }
        Ok(value)
    }

    fn name(&self, value: Option<&String>, field: &str, taken: &[String]) -> Result<String> {
        let name = self.required(value, field, "a name")?;
        if name.trim().is_empty() {
            return Err(self.invalid(field, "\"\"", "must not be empty"));
        }
        if taken.contains(name) {
            return Err(self.invalid(field, format!("\"{name}\""), "is used twice"));
        }
        Ok(name.clone())
    }
}

/// Names of points, coordinates and bars, resolved while building.
struct Names {
    points: Vec<String>,
    at: Vec<[f64; 2]>,
    coords: Vec<[Coord; 2]>,
    /// Natural coordinate names ("cart.x"), in order.
    natural: Vec<String>,
    bars: Vec<(String, Pair)>,
}

impl Names {
    fn point(&self, check: &Check, name: &str, field: &str) -> Result<usize> {
        self.points.iter().position(|p| p == name).ok_or_else(|| {
            check.invalid(
                field,
                format!("\"{name}\""),
                &format!("no point of that name (points: {})", self.points.join(", ")),
            )
        })
    }

    fn pair(&self, check: &Check, names: Option<&Vec<String>>, field: &str) -> Result<Pair> {
        let names = check.required(names, field, "two point names")?;
        if names.len() != 2 {
            return Err(check.invalid(field, format!("{names:?}"), "expected two point names"));
        }
        let a = self.point(check, &names[0], field)?;
        let b = self.point(check, &names[1], field)?;
        if a == b {
            return Err(check.invalid(field, format!("{names:?}"), "names one point twice"));
        }
        Ok((a, b))
    }

    fn natural(&self, check: &Check, name: &str, field: &str) -> Result<usize> {
        if let Some(i) = self.natural.iter().position(|c| c == name) {
            return Ok(i);
        }
        let reason = match name.rsplit_once('.') {
            Some((p, "x" | "y")) if self.points.iter().any(|q| q == p) => {
                "that coordinate of the point is fixed to the ground".to_string()
            }
            _ => format!(
                "not a moving coordinate (they are {})",
                self.natural.join(", ")
            ),
        };
        Err(check.invalid(field, format!("\"{name}\""), &reason))
    }

    fn bar(&self, check: &Check, name: &str, field: &str) -> Result<Pair> {
        self.bars
            .iter()
            .find(|(b, _)| b == name)
            .map(|(_, p)| *p)
            .ok_or_else(|| check.invalid(field, format!("\"{name}\""), "no bar of that name"))
    }

    fn distance(&self, (a, b): Pair) -> f64 {
        let (pa, pb) = (self.at[a], self.at[b]);
        (pb[0] - pa[0]).hypot(pb[1] - pa[1])
    }

    fn angle(&self, (a, b): Pair) -> f64 {
        let (pa, pb) = (self.at[a], self.at[b]);
        (pb[1] - pa[1]).atan2(pb[0] - pa[0])
    }

    fn fixed(&self, p: usize) -> bool {
        self.coords[p].iter().all(|c| matches!(c, Coord::Fixed(_)))
    }
}

fn parse(text: &str) -> std::result::Result<RawModelFile, String> {
    let deserializer = toml::Deserializer::parse(text).map_err(|e| e.to_string())?;
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let path = e.path().to_string();
        if path.is_empty() || path == "." {
            e.into_inner().to_string()
        } else {
            format!("field `{path}`: {}", e.into_inner())
        }
    })
}

pub(super) fn model_file(text: &str, file: &Path) -> Result<FileModel> {
    let mut check = Check {
        errors: crate::scenario::validate::Check {
            file: file.to_path_buf(),
        },
        parameters: Vec::new(),
    };
    let raw = parse(text).map_err(|message| ScenarioError::Parse {
        file: file.to_path_buf(),
        message,
    })?;
    let name = match &raw.name {
        Some(n) if n.trim().is_empty() => {
            return Err(check.invalid("name", "\"\"", "must not be empty"))
        }
        Some(n) => n.clone(),
        None => file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".to_string()),
    };
    let gravity = check.non_negative(raw.gravity.unwrap_or(9.81), "gravity")?;
    let mut names = points(&mut check, &raw)?;
    let n_natural = names.natural.len();
    let mut mass = DMatrix::<f64>::zeros(n_natural, n_natural);
    for (p, point) in raw.points.iter().enumerate() {
        let m = check.non_negative(point.mass.unwrap_or(0.0), &format!("points[{p}].mass"))?;
        for c in names.coords[p] {
            if let Coord::Free(i) = c {
                mass[(i, i)] += m;
            }
        }
    }
    let mut constraints = Vec::new();
    let mut gravity_force = vec![0.0; n_natural];
    bars(&mut check, &raw, &mut names, &mut mass, &mut constraints)?;
    // Gravity: the weight of every body does the work -g M (0, 1, 0, 1, ...) on
    // a vertical translation, so Q = -g M e_y (fixed coordinates included,
    // through the bars' couplings, which `bars` adds to `gravity_force`).
    for c in &names.coords {
        if let Coord::Free(i) = c[1] {
            for j in 0..n_natural {
                gravity_force[j] -= gravity * mass[(j, i)];
            }
        }
    }
    bar_gravity_through_fixed(&raw, &names, gravity, &mut gravity_force);
    other_constraints(&mut check, &raw, &names, &mut constraints)?;
    let forces = forces(&mut check, &raw, &names)?;
    let (actuators, actuator_names) = actuators(&mut check, &raw, &names)?;
    let (transform, coordinate_names) = transform(&mut check, &raw, &names)?;
    let n = coordinate_names.len();
    if n > MAX_N || n_natural > MAX_N {
        return Err(check.invalid(
            "points",
            format!("{} moving coordinates", n.max(n_natural)),
            &format!("more than the capacity of {MAX_N}"),
        ));
    }
    if constraints.len() > MAX_M {
        return Err(check.invalid(
            "bars",
            format!("{} constraints", constraints.len()),
            &format!("more than the capacity of {MAX_M}"),
        ));
    }
    if constraints.len() >= n {
        return Err(check.invalid(
            "bars",
            format!("{} constraints on {n} coordinates", constraints.len()),
            "leave the machine no motion: fewer constraints than coordinates needed",
        ));
    }
    let equations = NaturalModel::new(
        names.coords.clone(),
        n_natural,
        transform,
        &Inertia {
            mass,
            gravity: gravity_force,
        },
        constraints,
        forces,
        actuators,
    );
    let natural_reference: Vec<f64> = natural_reference(&names);
    let reference = descriptor(
        &check,
        &equations,
        &natural_reference,
        "coordinates.t",
        true,
    )?;
    reference_is_consistent(&check, &equations, &reference)?;
    let translation = translation(&mut check, &raw, &names, &equations, &reference)?;
    let outputs = outputs(&mut check, &raw, &names, &equations, &coordinate_names)?;
    let tasks = tasks(&check, &raw, outputs, equations.sizes().l)?;
    Ok(FileModel {
        path: file.to_path_buf(),
        name,
        description: raw.description.clone().unwrap_or_default(),
        linear: LinearModel::of(&equations),
        equations: Arc::new(equations),
        point_names: names.points.clone(),
        bars: names.bars.clone(),
        actuator_names,
        coordinate_names,
        reference,
        translation,
        tasks,
        parameters: check.parameters,
    })
}

fn points(check: &mut Check, raw: &RawModelFile) -> Result<Names> {
    if raw.points.is_empty() {
        return Err(check.missing("points", "at least one [[points]] table"));
    }
    let mut names = Names {
        points: Vec::new(),
        at: Vec::new(),
        coords: Vec::new(),
        natural: Vec::new(),
        bars: Vec::new(),
    };
    for (p, point) in raw.points.iter().enumerate() {
        let field = |f: &str| format!("points[{p}].{f}");
        let name = check.name(point.name.as_ref(), &field("name"), &names.points)?;
        if name.contains('.') {
            return Err(check.invalid(
                &field("name"),
                format!("\"{name}\""),
                "must not contain a dot",
            ));
        }
        let at = check.required(
            point.at.as_ref(),
            &field("at"),
            "the position [x, y] in the reference configuration",
        )?;
        if at.len() != 2 {
            return Err(check.invalid(&field("at"), format!("{at:?}"), "expected [x, y]"));
        }
        let at = [
            check.number(at[0], &field("at"))?,
            check.number(at[1], &field("at"))?,
        ];
        let free = point
            .free
            .clone()
            .unwrap_or_else(|| vec!["x".to_string(), "y".to_string()]);
        let mut coords = [Coord::Fixed(at[0]), Coord::Fixed(at[1])];
        for f in &free {
            let axis = match f.as_str() {
                "x" => 0,
                "y" => 1,
                _ => {
                    return Err(check.invalid(
                        &field("free"),
                        format!("{free:?}"),
                        "expected a list of \"x\" and \"y\"",
                    ))
                }
            };
            if matches!(coords[axis], Coord::Free(_)) {
                return Err(check.invalid(
                    &field("free"),
                    format!("{free:?}"),
                    "names a coordinate twice",
                ));
            }
            coords[axis] = Coord::Free(usize::MAX);
        }
        for (axis, c) in coords.iter_mut().enumerate() {
            if let Coord::Free(i) = c {
                *i = names.natural.len();
                names.natural.push(format!("{name}.{}", ["x", "y"][axis]));
            }
        }
        names.points.push(name);
        names.at.push(at);
        names.coords.push(coords);
    }
    if names.natural.is_empty() {
        return Err(check.invalid(
            "points",
            "every point fixed",
            "nothing moves: free at least one coordinate",
        ));
    }
    Ok(names)
}

fn natural_reference(names: &Names) -> Vec<f64> {
    let mut q = vec![0.0; names.natural.len()];
    for (p, coords) in names.coords.iter().enumerate() {
        for (axis, c) in coords.iter().enumerate() {
            if let Coord::Free(i) = c {
                q[*i] = names.at[p][axis];
            }
        }
    }
    q
}

fn bars(
    check: &mut Check,
    raw: &RawModelFile,
    names: &mut Names,
    mass: &mut DMatrix<f64>,
    constraints: &mut Vec<Constraint>,
) -> Result<()> {
    for (b, bar) in raw.bars.iter().enumerate() {
        let field = |f: &str| format!("bars[{b}].{f}");
        let taken: Vec<String> = names.bars.iter().map(|(n, _)| n.clone()).collect();
        let name = check.name(bar.name.as_ref(), &field("name"), &taken)?;
        let pair = names.pair(check, bar.points.as_ref(), &field("points"))?;
        let length = names.distance(pair);
        if !(length > 0.0) || !length.is_finite() {
            return Err(check.invalid(&field("points"), format!("{:?}", bar.points), &format!("the two points are {length} m apart in the reference configuration: a bar needs a length")));
        }
        if names.fixed(pair.0) && names.fixed(pair.1) {
            return Err(check.invalid(
                &field("points"),
                format!("{:?}", bar.points),
                "both points are fixed: the bar cannot move",
            ));
        }
        let m = check.non_negative(
            check_required_f64(check, bar.mass, &field("mass"), "the bar's mass in kg")?,
            &field("mass"),
        )?;
        let center = check.number(bar.center.unwrap_or(0.5), &field("center"))?;
        let inertia = check.non_negative(
            bar.inertia.unwrap_or(m * length * length / 12.0),
            &field("inertia"),
        )?;
        let block = bar_mass(m, inertia, center, length);
        if !block.iter().flatten().all(|v| v.is_finite()) {
            return Err(check.invalid(
                &field("mass"),
                m,
                "gives a non-finite mass matrix with this length, centre and inertia",
            ));
        }
        let ends = [pair.0, pair.1];
        for axis in 0..2 {
            for (r, pr) in ends.iter().enumerate() {
                for (c, pc) in ends.iter().enumerate() {
                    if let (Coord::Free(i), Coord::Free(j)) =
                        (names.coords[*pr][axis], names.coords[*pc][axis])
                    {
                        mass[(i, j)] += block[r][c];
                    }
                }
            }
        }
        constraints.push(Constraint::Distance {
            points: pair,
            length,
        });
        names.bars.push((name, pair));
    }
    Ok(())
}

fn check_required_f64(check: &Check, v: Option<f64>, field: &str, what: &str) -> Result<f64> {
    check.required(v, field, what)
}

/// The part of a bar's weight that its mass matrix couples to a fixed
/// coordinate (absent from M on the moving coordinates).
fn bar_gravity_through_fixed(raw: &RawModelFile, names: &Names, gravity: f64, out: &mut [f64]) {
    for (b, (_, pair)) in names.bars.iter().enumerate() {
        let bar = &raw.bars[b];
        let (m, length) = (bar.mass.unwrap_or(0.0), names.distance(*pair));
        let inertia = bar.inertia.unwrap_or(m * length * length / 12.0);
        let block = bar_mass(m, inertia, bar.center.unwrap_or(0.5), length);
        let ends = [pair.0, pair.1];
        for (r, pr) in ends.iter().enumerate() {
            for (c, pc) in ends.iter().enumerate() {
                if let (Coord::Free(i), Coord::Fixed(_)) =
                    (names.coords[*pr][1], names.coords[*pc][1])
                {
                    out[i] -= gravity * block[r][c];
                }
            }
        }
    }
}

fn other_constraints(
    check: &mut Check,
    raw: &RawModelFile,
    names: &Names,
    constraints: &mut Vec<Constraint>,
) -> Result<()> {
    for (k, d) in raw.distances.iter().enumerate() {
        let field = |f: &str| format!("distances[{k}].{f}");
        let pair = names.pair(check, d.points.as_ref(), &field("points"))?;
        let reference = names.distance(pair);
        let length = check.positive(d.length.unwrap_or(reference), &field("length"))?;
        if (length - reference).abs() > TOLERANCE * length.max(1.0) {
            return Err(check.invalid(
                &field("length"),
                length,
                &format!("the points are {reference} m apart in the reference configuration"),
            ));
        }
        constraints.push(Constraint::Distance {
            points: pair,
            length,
        });
    }
    for (k, s) in raw.sliders.iter().enumerate() {
        let field = |f: &str| format!("sliders[{k}].{f}");
        let point_name =
            check.required(s.point.as_ref(), &field("point"), "the point that slides")?;
        let point = names.point(check, point_name, &field("point"))?;
        let line = names.pair(check, s.line.as_ref(), &field("line"))?;
        let span = names.distance(line);
        if !(span > 0.0) {
            return Err(check.invalid(
                &field("line"),
                format!("{:?}", s.line),
                "the two points coincide: no line",
            ));
        }
        let (a, b, p) = (names.at[line.0], names.at[line.1], names.at[point]);
        let off = ((p[0] - a[0]) * (b[1] - a[1]) - (p[1] - a[1]) * (b[0] - a[0])) / span;
        if off.abs() > TOLERANCE * span.max(1.0) {
            return Err(check.invalid(
                &field("point"),
                format!("\"{point_name}\""),
                &format!("is {off:.3e} m off its guide line in the reference configuration"),
            ));
        }
        constraints.push(Constraint::Slider { point, line });
    }
    let reference = natural_reference(names);
    for (k, c) in raw.linear_constraints.iter().enumerate() {
        let field = |f: &str| format!("linear_constraints[{k}].{f}");
        let terms = combination(check, c.combination.as_ref(), &field("combination"), names)?;
        let at_reference: f64 = terms.iter().map(|(i, v)| reference[*i] * v).sum();
        let value = check.number(c.value.unwrap_or(at_reference), &field("value"))?;
        if (value - at_reference).abs() > TOLERANCE * value.abs().max(1.0) {
            return Err(check.invalid(
                &field("value"),
                value,
                &format!("the reference configuration gives {at_reference}"),
            ));
        }
        constraints.push(Constraint::Linear { terms, value });
    }
    Ok(())
}

/// A combination of natural coordinates by name.
fn combination(
    check: &mut Check,
    combination: Option<&BTreeMap<String, f64>>,
    field: &str,
    names: &Names,
) -> Result<Vec<(usize, f64)>> {
    let combination = check.required(
        combination,
        field,
        "coefficients by coordinate, e.g. { \"p.y\" = 1.0 }",
    )?;
    let mut terms = Vec::new();
    for (name, v) in combination {
        let i = names.natural(check, name, field)?;
        let v = check.number(*v, &format!("{field}.{name}"))?;
        if v != 0.0 {
            terms.push((i, v));
        }
    }
    if terms.is_empty() {
        return Err(check.invalid(
            field,
            format!("{combination:?}"),
            "has no non-zero coefficient",
        ));
    }
    Ok(terms)
}

fn forces(check: &mut Check, raw: &RawModelFile, names: &Names) -> Result<Vec<Force>> {
    let mut forces = Vec::new();
    let reference = natural_reference(names);
    for (k, s) in raw.springs.iter().enumerate() {
        let field = |f: &str| format!("springs[{k}].{f}");
        let stiffness = check.non_negative(
            check.required(s.k, &field("k"), "the stiffness in N/m")?,
            &field("k"),
        )?;
        match (&s.points, &s.coordinate) {
            (Some(_), None) => {
                if s.rest.is_some() {
                    return Err(check.invalid(
                        &field("rest"),
                        format!("{:?}", s.rest),
                        "not a field of a spring between points (its natural length is `length`)",
                    ));
                }
                let pair = names.pair(check, s.points.as_ref(), &field("points"))?;
                let length = check
                    .non_negative(s.length.unwrap_or(names.distance(pair)), &field("length"))?;
                if length > 0.0 && !(names.distance(pair) > 0.0) {
                    return Err(check.invalid(&field("points"), format!("{:?}", s.points), "coincide in the reference configuration: the spring's direction is undefined"));
                }
                forces.push(Force::Spring {
                    points: pair,
                    k: stiffness,
                    length,
                });
            }
            (None, Some(c)) => {
                if s.length.is_some() {
                    return Err(check.invalid(
                        &field("length"),
                        format!("{:?}", s.length),
                        "not a field of a coordinate spring (its relaxed value is `rest`)",
                    ));
                }
                let i = names.natural(check, c, &field("coordinate"))?;
                let rest = check.number(s.rest.unwrap_or(reference[i]), &field("rest"))?;
                forces.push(Force::CoordinateSpring {
                    coordinate: i,
                    k: stiffness,
                    rest,
                });
            }
            _ => {
                return Err(check.invalid(
                    &field("points"),
                    format!("points = {:?}, coordinate = {:?}", s.points, s.coordinate),
                    "give either `points` (two points) or `coordinate` (one coordinate)",
                ))
            }
        }
    }
    for (k, d) in raw.dampers.iter().enumerate() {
        let field = |f: &str| format!("dampers[{k}].{f}");
        let c = check.non_negative(
            check.required(d.c, &field("c"), "the damping in N s/m")?,
            &field("c"),
        )?;
        match (&d.points, &d.coordinate) {
            (Some(_), None) => {
                let pair = names.pair(check, d.points.as_ref(), &field("points"))?;
                if !(names.distance(pair) > 0.0) {
                    return Err(check.invalid(&field("points"), format!("{:?}", d.points), "coincide in the reference configuration: the damper's direction is undefined"));
                }
                forces.push(Force::Damper { points: pair, c });
            }
            (None, Some(coordinate)) => {
                let i = names.natural(check, coordinate, &field("coordinate"))?;
                forces.push(Force::CoordinateDamper { coordinate: i, c });
            }
            _ => {
                return Err(check.invalid(
                    &field("points"),
                    format!("points = {:?}, coordinate = {:?}", d.points, d.coordinate),
                    "give either `points` (two points) or `coordinate` (one coordinate)",
                ))
            }
        }
    }
    let bar_pair = |check: &Check, bars: Option<&Vec<String>>, field: &str| -> Result<[Pair; 2]> {
        let bars = check.required(bars, field, "two bar names")?;
        if bars.len() != 2 || bars[0] == bars[1] {
            return Err(check.invalid(
                field,
                format!("{bars:?}"),
                "expected two different bar names",
            ));
        }
        Ok([
            names.bar(check, &bars[0], field)?,
            names.bar(check, &bars[1], field)?,
        ])
    };
    let reference_angle = |bars: [Pair; 2]| {
        let a = names.angle(bars[1]) - names.angle(bars[0]);
        a.sin().atan2(a.cos())
    };
    for (k, s) in raw.torsion_springs.iter().enumerate() {
        let field = |f: &str| format!("torsion_springs[{k}].{f}");
        let bars = bar_pair(check, s.bars.as_ref(), &field("bars"))?;
        let stiffness = check.non_negative(
            check.required(s.k, &field("k"), "the stiffness in N m/rad")?,
            &field("k"),
        )?;
        let angle = check.number(s.angle.unwrap_or(reference_angle(bars)), &field("angle"))?;
        forces.push(Force::TorsionSpring {
            bars,
            k: stiffness,
            angle,
        });
    }
    for (k, d) in raw.torsion_dampers.iter().enumerate() {
        let field = |f: &str| format!("torsion_dampers[{k}].{f}");
        let bars = bar_pair(check, d.bars.as_ref(), &field("bars"))?;
        let c = check.non_negative(
            check.required(d.c, &field("c"), "the damping in N m s/rad")?,
            &field("c"),
        )?;
        forces.push(Force::TorsionDamper { bars, c });
    }
    Ok(forces)
}

fn actuators(
    check: &mut Check,
    raw: &RawModelFile,
    names: &Names,
) -> Result<(Vec<Actuator>, Vec<String>)> {
    if raw.actuators.is_empty() {
        return Err(check.missing("actuators", "at least one [[actuators]] table"));
    }
    if raw.actuators.len() > MAX_L {
        return Err(check.invalid(
            "actuators",
            raw.actuators.len(),
            &format!("more inputs than the capacity of {MAX_L}"),
        ));
    }
    let mut actuators = Vec::new();
    let mut labels = Vec::new();
    for (k, a) in raw.actuators.iter().enumerate() {
        let field = |f: &str| format!("actuators[{k}].{f}");
        let label = check.name(a.name.as_ref(), &field("name"), &labels)?;
        let actuator = match (&a.force, &a.along, &a.torque) {
            (Some(c), None, None) => Actuator::Force { coordinate: names.natural(check, c, &field("force"))? },
            (None, Some(_), None) => {
                let pair = names.pair(check, a.along.as_ref(), &field("along"))?;
                if !(names.distance(pair) > 0.0) {
                    return Err(check.invalid(&field("along"), format!("{:?}", a.along), "coincide in the reference configuration: no line between them"));
                }
                Actuator::Tension { points: pair }
            }
            (None, None, Some(bar)) => Actuator::Torque { bar: names.bar(check, bar, &field("torque"))? },
            _ => return Err(check.invalid(&field("force"), format!("force = {:?}, along = {:?}, torque = {:?}", a.force, a.along, a.torque), "give exactly one of `force` (a coordinate), `along` (two points) or `torque` (a bar)")),
        };
        actuators.push(actuator);
        labels.push(label);
    }
    Ok((actuators, labels))
}

fn transform(
    check: &mut Check,
    raw: &RawModelFile,
    names: &Names,
) -> Result<(Option<Transform>, Vec<String>)> {
    let Some(c) = &raw.coordinates else {
        return Ok((None, names.natural.clone()));
    };
    let n_natural = names.natural.len();
    let labels = check.required(
        c.names.as_ref(),
        "coordinates.names",
        "the names of the descriptor coordinates q",
    )?;
    let mut taken: Vec<String> = Vec::new();
    for (j, label) in labels.iter().enumerate() {
        let l = check.name(Some(label), &format!("coordinates.names[{j}]"), &taken)?;
        if names.natural.contains(&l) && names.natural.iter().position(|x| *x == l) != Some(j) {
            return Err(check.invalid(
                &format!("coordinates.names[{j}]"),
                format!("\"{l}\""),
                "is the name of another natural coordinate",
            ));
        }
        taken.push(l);
    }
    let n = labels.len();
    if n == 0 || n > MAX_N {
        return Err(check.invalid(
            "coordinates.names",
            format!("{labels:?}"),
            &format!("expected 1 to {MAX_N} names"),
        ));
    }
    let rows = check.required(
        c.t.as_ref(),
        "coordinates.t",
        "the matrix T of q_file = T q + c, one row per natural coordinate",
    )?;
    if rows.len() != n_natural {
        return Err(check.invalid(
            "coordinates.t",
            format!("{} rows", rows.len()),
            &format!(
                "expected one row per natural coordinate ({n_natural}: {})",
                names.natural.join(", ")
            ),
        ));
    }
    let mut t = DMatrix::zeros(n_natural, n);
    for (i, row) in rows.iter().enumerate() {
        if row.len() != n {
            return Err(check.invalid(
                &format!("coordinates.t[{i}]"),
                format!("{row:?}"),
                &format!("expected {n} entries, one per name in coordinates.names"),
            ));
        }
        for (j, v) in row.iter().enumerate() {
            t[(i, j)] = check.number(*v, &format!("coordinates.t[{i}]"))?;
        }
    }
    let offset = match &c.c {
        None => vec![0.0; n_natural],
        Some(v) if v.len() == n_natural => {
            for x in v {
                check.number(*x, "coordinates.c")?;
            }
            v.clone()
        }
        Some(v) => {
            return Err(check.invalid(
                "coordinates.c",
                format!("{v:?}"),
                &format!("expected {n_natural} entries, one per natural coordinate"),
            ))
        }
    };
    let svd = t.clone().svd(false, false);
    let (max, min) = (svd.singular_values.max(), svd.singular_values.min());
    if !(min > 1e-12 * max) {
        return Err(check.invalid(
            "coordinates.t",
            format!("{rows:?}"),
            "is rank deficient: q is not determined by the natural coordinates",
        ));
    }
    Ok((Some(Transform { t, c: offset }), labels.clone()))
}

/// The descriptor coordinates of natural coordinates `natural` (with the
/// offset c when `position`), which must be T q (+ c) for some q.
fn descriptor(
    check: &Check,
    model: &NaturalModel,
    natural: &[f64],
    field: &str,
    position: bool,
) -> Result<Vec<f64>> {
    let Some(tr) = &model.transform else {
        return Ok(natural.to_vec());
    };
    let mut rhs = DVector::from_column_slice(natural);
    if position {
        rhs -= DVector::from_column_slice(&tr.c);
    }
    let normal = (tr.t.transpose() * &tr.t).lu();
    let singular = || check.invalid(field, "T", "T^T T is singular");
    let mut q = normal
        .solve(&(tr.t.transpose() * &rhs))
        .ok_or_else(singular)?;
    // The normal equations square T's condition number: refine on the
    // residual of T q = rhs itself, so that q is what the natural
    // coordinates give to the last bit (z2^ = m2.y - m1.y = -0.1962 in
    // the relative chain, not -0.1962000000000001 as the first solve has it).
    for _ in 0..3 {
        let r = &rhs - &tr.t * &q;
        if r.amax() == 0.0 {
            break;
        }
        q += normal.solve(&(tr.t.transpose() * r)).ok_or_else(singular)?;
    }
    let residual = (&tr.t * &q - &rhs).amax();
    if !(residual <= TOLERANCE * rhs.amax().max(1.0)) {
        return Err(check.invalid(
            field,
            format!("{natural:?}"),
            &format!(
                "no q gives these natural coordinates as T q{} (residual {residual:.3e})",
                if position { " + c" } else { "" }
            ),
        ));
    }
    Ok(q.iter().copied().collect())
}

/// At the reference configuration: the constraints hold, their Jacobian
/// has full rank and the KKT matrix of the dynamics is regular.
fn reference_is_consistent(check: &Check, model: &NaturalModel, q: &[f64]) -> Result<()> {
    let sizes = model.sizes();
    let mut data = ModelData::new(model);
    data.dynamics(model, q, &vec![0.0; sizes.n]);
    let values = [
        data.mass.as_slice(),
        data.coupling.as_slice(),
        data.applied.as_slice(),
        data.input.as_slice(),
        data.constraint.as_slice(),
        data.constraint_jacobian.as_slice(),
    ];
    if !values.iter().all(|v| v.iter().all(|x| x.is_finite())) {
        return Err(check.invalid(
            "points",
            format!("{q:?}"),
            "the equations are not finite in the reference configuration",
        ));
    }
    let scale = q.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    let residual = crate::dense::amax(data.constraint.as_slice());
    if residual > TOLERANCE * scale * scale {
        return Err(check.invalid(
            "points",
            format!("{q:?}"),
            &format!("the reference configuration violates the constraints by {residual:.3e}"),
        ));
    }
    let (n, m) = (sizes.n, sizes.m);
    if m > 0 {
        let s = data.constraint_jacobian.clone().singular_values();
        if !(s.min() > 1e-9 * s.max()) {
            return Err(check.invalid("bars", format!("{m} constraints"), "are redundant in the reference configuration (their Jacobian is rank deficient): remove one"));
        }
    }
    let mut kkt = DMatrix::<f64>::zeros(n + m, n + m);
    kkt.view_mut((0, 0), (n, n)).copy_from(&data.mass);
    kkt.view_mut((0, n), (n, m))
        .copy_from(&data.constraint_jacobian.transpose());
    kkt.view_mut((n, 0), (m, n))
        .copy_from(&data.constraint_jacobian);
    let s = kkt.singular_values();
    if !(s.min() > 1e-12 * s.max()) {
        return Err(check.invalid("points", "the masses", "leave a motion of the machine without inertia (the constrained mass matrix is singular): give the moving points mass"));
    }
    Ok(())
}

fn translation(
    check: &mut Check,
    raw: &RawModelFile,
    names: &Names,
    model: &NaturalModel,
    reference: &[f64],
) -> Result<Vec<f64>> {
    let n = reference.len();
    let Some(t) = &raw.translation else {
        return Ok(vec![0.0; n]);
    };
    if t.len() != 2 {
        return Err(check.invalid("translation", format!("{t:?}"), "expected [dx, dy]"));
    }
    let d = [
        check.number(t[0], "translation")?,
        check.number(t[1], "translation")?,
    ];
    let mut natural = vec![0.0; names.natural.len()];
    for coords in &names.coords {
        for (axis, c) in coords.iter().enumerate() {
            if let Coord::Free(i) = c {
                natural[*i] = d[axis];
            }
        }
    }
    let direction = descriptor(check, model, &natural, "translation", false)?;
    let moved: Vec<f64> = reference
        .iter()
        .zip(&direction)
        .map(|(r, d)| r + d)
        .collect();
    let mut data = ModelData::new(model);
    data.constraint(model, &moved);
    let residual = crate::dense::amax(data.constraint.as_slice());
    if !(residual <= 1e-9 * (1.0 + d[0].abs() + d[1].abs()).powi(2)) {
        return Err(check.invalid("translation", format!("{t:?}"), &format!("moves the machine off its constraints (by {residual:.3e}): fixed points or guides do not allow it")));
    }
    Ok(direction)
}

fn outputs(
    check: &mut Check,
    raw: &RawModelFile,
    names: &Names,
    model: &NaturalModel,
    coordinate_names: &[String],
) -> Result<Vec<Output>> {
    if raw.outputs.is_empty() {
        return Err(check.missing("outputs", "at least one [[outputs]] table (a servo output)"));
    }
    let n = coordinate_names.len();
    let mut outputs: Vec<Output> = Vec::new();
    for (k, o) in raw.outputs.iter().enumerate() {
        let field = |f: &str| format!("outputs[{k}].{f}");
        let taken: Vec<String> = outputs.iter().map(|o| o.name.clone()).collect();
        let name = check.name(o.name.as_ref(), &field("name"), &taken)?;
        let single;
        let (combination, cfield) = match (&o.coordinate, &o.combination) {
            (Some(c), None) => {
                single = BTreeMap::from([(c.clone(), 1.0)]);
                (&single, field("coordinate"))
            }
            (None, Some(c)) => (c, field("combination")),
            _ => {
                return Err(check.invalid(
                    &field("coordinate"),
                    format!(
                        "coordinate = {:?}, combination = {:?}",
                        o.coordinate, o.combination
                    ),
                    "give either `coordinate` or `combination`",
                ))
            }
        };
        let mut row = vec![0.0; n];
        for (label, v) in combination {
            let v = check.number(*v, &format!("{cfield}.{label}"))?;
            if let Some(j) = coordinate_names.iter().position(|c| c == label) {
                row[j] += v;
                continue;
            }
            let i = names.natural(check, label, &cfield)?;
            match &model.transform {
                None => row[i] += v,
                Some(tr) => {
                    for (j, r) in row.iter_mut().enumerate() {
                        *r += v * tr.t[(i, j)];
                    }
                }
            }
        }
        if row.iter().all(|v| *v == 0.0) {
            return Err(check.invalid(
                &cfield,
                format!("{combination:?}"),
                "has no non-zero coefficient",
            ));
        }
        let hold = o
            .hold
            .map(|h| check.number(h, &field("hold")))
            .transpose()?;
        if hold.is_some() && o.weight.is_some() {
            return Err(check.invalid(&field("weight"), format!("{:?}", o.weight), "an output that holds a value follows no trajectory: give `hold` or `weight`, not both"));
        }
        let weight = check.number(o.weight.unwrap_or(1.0), &field("weight"))?;
        if weight == 0.0 {
            return Err(check.invalid(&field("weight"), weight, "must not be zero"));
        }
        outputs.push(Output {
            frame: None,
            name,
            row,
            weight,
            hold,
        });
    }
    Ok(outputs)
}

fn tasks(
    check: &Check,
    raw: &RawModelFile,
    outputs: Vec<Output>,
    l: usize,
) -> Result<Vec<FileTask>> {
    if raw.tasks.is_empty() {
        if l != 1 {
            return Err(check.missing(
                "tasks",
                &format!("[[tasks]] tables of {l} outputs each (the machine has {l} inputs)"),
            ));
        }
        return Ok(outputs
            .into_iter()
            .map(|o| FileTask {
                name: o.name.clone(),
                outputs: vec![o],
            })
            .collect());
    }
    let mut tasks: Vec<FileTask> = Vec::new();
    for (k, t) in raw.tasks.iter().enumerate() {
        let field = |f: &str| format!("tasks[{k}].{f}");
        let taken: Vec<String> = tasks.iter().map(|t| t.name.clone()).collect();
        let name = check.name(t.name.as_ref(), &field("name"), &taken)?;
        let list = check.required(
            t.outputs.as_ref(),
            &field("outputs"),
            "the names of its outputs",
        )?;
        if list.len() != l {
            return Err(check.invalid(
                &field("outputs"),
                format!("{list:?}"),
                &format!("expected {l} outputs, one per input"),
            ));
        }
        let mut chosen: Vec<Output> = Vec::new();
        for o in list {
            let output = outputs.iter().find(|x| &x.name == o).ok_or_else(|| {
                check.invalid(
                    &field("outputs"),
                    format!("\"{o}\""),
                    "no output of that name",
                )
            })?;
            if chosen.iter().any(|c| &c.name == o) {
                return Err(check.invalid(
                    &field("outputs"),
                    format!("{list:?}"),
                    "names an output twice",
                ));
            }
            chosen.push(output.clone());
        }
        let rows = DMatrix::from_fn(l, chosen[0].row.len(), |i, j| chosen[i].row[j]);
        let s = rows.singular_values();
        if !(s.min() > 1e-12 * s.max()) {
            return Err(check.invalid(
                &field("outputs"),
                format!("{list:?}"),
                "are linearly dependent",
            ));
        }
        tasks.push(FileTask {
            name,
            outputs: chosen,
        });
    }
    Ok(tasks)
}

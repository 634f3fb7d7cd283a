//! A planar multibody machine in natural coordinates (García de Jalón's
//! basic points): the x and y of every point that moves are the natural
//! coordinates. Point masses and rigid bars give a constant mass matrix;
//! bars and distances are quadratic constraints, sliders bilinear (linear on
//! a fixed guide), linear constraints affine. Springs, dampers, torsion
//! springs and dampers go into C (left-hand side), gravity into Q, the
//! actuators into H. An optional constant change of coordinates
//! q_natural = T q + c gives the descriptor coordinates q (the paper's
//! relative coordinates): every term is evaluated in natural coordinates and
//! mapped with T (M = T^T M_nat T, C = T^T C_nat, phi(q) = phi_nat(T q + c)).
//! Written once over the scalar type: every derivative is automatic.

use nalgebra::DMatrix;

use super::{Equations, Real, Sizes, Structure};
use crate::capacity::MAX_N;

/// One coordinate of a point: a natural coordinate, or fixed to the ground.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Coord {
    Free(usize),
    Fixed(f64),
}

/// A bar or a pair of points: (first, second) point indices.
pub type Pair = (usize, usize);

#[derive(Clone, Debug, PartialEq)]
pub enum Constraint {
    /// |p_b - p_a|^2 - length^2 (rigid bars and distances).
    Distance { points: Pair, length: f64 },
    /// (p - a) x (b - a): the point on the line through a and b.
    Slider { point: usize, line: Pair },
    /// sum c_i q_natural_i - value.
    Linear {
        terms: Vec<(usize, f64)>,
        value: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub enum Force {
    /// k (|p_a - p_b| - length) along the line; length 0 is k (p_a - p_b).
    Spring {
        points: Pair,
        k: f64,
        length: f64,
    },
    /// k (q_i - rest) on one natural coordinate.
    CoordinateSpring {
        coordinate: usize,
        k: f64,
        rest: f64,
    },
    /// c times the rate of change of the distance, along the line.
    Damper {
        points: Pair,
        c: f64,
    },
    CoordinateDamper {
        coordinate: usize,
        c: f64,
    },
    /// k (theta - angle), theta the angle from bar a to bar b.
    TorsionSpring {
        bars: [Pair; 2],
        k: f64,
        angle: f64,
    },
    TorsionDamper {
        bars: [Pair; 2],
        c: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub enum Actuator {
    /// A force on one natural coordinate.
    Force { coordinate: usize },
    /// A tension pulling the two points toward each other.
    Tension { points: Pair },
    /// A torque on a bar (counter-clockwise positive).
    Torque { bar: Pair },
}

/// q_natural = t q + c.
#[derive(Clone, Debug, PartialEq)]
pub struct Transform {
    /// n_natural x n.
    pub t: DMatrix<f64>,
    pub c: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NaturalModel {
    /// The x and y of every point.
    pub points: Vec<[Coord; 2]>,
    pub n_natural: usize,
    pub transform: Option<Transform>,
    pub constraints: Vec<Constraint>,
    pub forces: Vec<Force>,
    pub actuators: Vec<Actuator>,
    /// M in descriptor coordinates: (row, column, value) of its non-zero entries.
    mass: Vec<(usize, usize, f64)>,
    /// Q (gravity) in descriptor coordinates.
    applied: Vec<f64>,
    n: usize,
}

/// The inertia of the machine in natural coordinates, built by `inertia`.
pub struct Inertia {
    pub mass: DMatrix<f64>,
    pub gravity: Vec<f64>,
}

/// A bar's mass matrix on (x_a, y_a, x_b, y_b) with its centre of mass on
/// the bar, a fraction `center` of its `length` from a, and `inertia` about
/// the centre of mass: r = (1 - s) r_a + s r_b gives
/// [[m - 2 m c + J, m c - J], [m c - J, J]] (x and y alike),
/// J = (inertia + m (c L)^2) / L^2.
pub fn bar_mass(mass: f64, inertia: f64, center: f64, length: f64) -> [[f64; 2]; 2] {
    let a = mass * center;
    let j = (inertia + mass * (center * length).powi(2)) / (length * length);
    [[mass - 2.0 * a + j, a - j], [a - j, j]]
}

impl NaturalModel {
    /// The model from its parts; `inertia` is in natural coordinates.
    pub fn new(
        points: Vec<[Coord; 2]>,
        n_natural: usize,
        transform: Option<Transform>,
        inertia: &Inertia,
        constraints: Vec<Constraint>,
        forces: Vec<Force>,
        actuators: Vec<Actuator>,
    ) -> Self {
        let (mass, applied, n) = match &transform {
            None => (inertia.mass.clone(), inertia.gravity.clone(), n_natural),
            Some(tr) => {
                let g = nalgebra::DVector::from_column_slice(&inertia.gravity);
                (
                    tr.t.transpose() * &inertia.mass * &tr.t,
                    (tr.t.transpose() * g).iter().copied().collect(),
                    tr.t.ncols(),
                )
            }
        };
        let mut entries = Vec::new();
        for j in 0..n {
            for i in 0..n {
                if mass[(i, j)] != 0.0 {
                    entries.push((i, j, mass[(i, j)]));
                }
            }
        }
        NaturalModel {
            points,
            n_natural,
            transform,
            constraints,
            forces,
            actuators,
            mass: entries,
            applied,
            n,
        }
    }

    /// True when every equation is linear in (q, q'): constant M and H,
    /// affine constraints, and forces that are linear (zero-length springs,
    /// coordinate springs and dampers, dampers between points that move
    /// along one common axis only).
    pub fn is_linear(&self) -> bool {
        let s = self.structure();
        s.constant_input && s.affine_constraints && s.linear_forces
    }

    /// The one axis (0: x, 1: y) along which both points move, if any.
    fn common_axis(&self, (a, b): Pair) -> Option<usize> {
        let axis = |p: usize| match self.points[p] {
            [Coord::Free(_), Coord::Fixed(_)] => Some(0),
            [Coord::Fixed(_), Coord::Free(_)] => Some(1),
            _ => None,
        };
        axis(a).filter(|x| axis(b) == Some(*x))
    }

    /// Every force is linear in (q, q') everywhere: zero-length springs,
    /// coordinate springs and dampers, dampers between points that move
    /// along one common axis only.
    fn linear_forces(&self) -> bool {
        self.forces.iter().all(|f| match f {
            Force::Spring { length, .. } => *length == 0.0,
            Force::CoordinateSpring { .. } | Force::CoordinateDamper { .. } => true,
            Force::Damper { points, .. } => self.common_axis(*points).is_some(),
            Force::TorsionSpring { .. } | Force::TorsionDamper { .. } => false,
        })
    }

    /// The natural coordinates of descriptor coordinates q (f64).
    pub fn natural(&self, q: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.n_natural];
        self.to_natural(q, &mut out, true);
        out
    }

    /// Every point's [x, y] at descriptor coordinates q.
    pub fn positions(&self, q: &[f64]) -> Vec<[f64; 2]> {
        let qn = self.natural(q);
        (0..self.points.len())
            .map(|p| self.position(&qn, p))
            .collect()
    }

    /// T q (+ c for positions) into the first n_natural entries of `out`.
    fn to_natural<T: Real>(&self, q: &[T], out: &mut [T], offset: bool) {
        match &self.transform {
            None => out[..self.n].copy_from_slice(&q[..self.n]),
            Some(tr) => {
                for i in 0..self.n_natural {
                    let mut v = T::from(if offset { tr.c[i] } else { 0.0 });
                    for (j, qj) in q.iter().enumerate() {
                        let t = tr.t[(i, j)];
                        if t != 0.0 {
                            v += *qj * t;
                        }
                    }
                    out[i] = v;
                }
            }
        }
    }

    /// Adds T^T f (f in natural coordinates) to `out`.
    fn add_from_natural<T: Real>(&self, f: &[T], out: &mut [T]) {
        match &self.transform {
            None => {
                for (o, v) in out.iter_mut().zip(f) {
                    *o += *v;
                }
            }
            Some(tr) => {
                for (j, o) in out.iter_mut().enumerate() {
                    for (i, fi) in f.iter().enumerate().take(self.n_natural) {
                        let t = tr.t[(i, j)];
                        if t != 0.0 {
                            *o += *fi * t;
                        }
                    }
                }
            }
        }
    }

    fn position<T: Real>(&self, qn: &[T], p: usize) -> [T; 2] {
        self.points[p].map(|c| match c {
            Coord::Free(i) => qn[i],
            Coord::Fixed(v) => T::from(v),
        })
    }

    fn velocity<T: Real>(&self, qdn: &[T], p: usize) -> [T; 2] {
        self.points[p].map(|c| match c {
            Coord::Free(i) => qdn[i],
            Coord::Fixed(_) => T::from(0.0),
        })
    }

    /// Adds f to the free coordinates of point p.
    fn add<T: Real>(&self, out: &mut [T], p: usize, f: [T; 2]) {
        for (c, f) in self.points[p].iter().zip(f) {
            if let Coord::Free(i) = c {
                out[*i] += f;
            }
        }
    }

    /// The relative vector p_b - p_a.
    fn difference<T: Real>(&self, qn: &[T], (a, b): Pair) -> [T; 2] {
        let (pa, pb) = (self.position(qn, a), self.position(qn, b));
        [pb[0] - pa[0], pb[1] - pa[1]]
    }

    fn rate<T: Real>(&self, qdn: &[T], (a, b): Pair) -> [T; 2] {
        let (va, vb) = (self.velocity(qdn, a), self.velocity(qdn, b));
        [vb[0] - va[0], vb[1] - va[1]]
    }

    /// Adds s * d(angle of bar)/dq: the angle of u = p_b - p_a has
    /// gradient (-u_y, u_x)/|u|^2 with respect to p_b (the opposite to p_a).
    fn add_angle_gradient<T: Real>(&self, out: &mut [T], bar: Pair, u: [T; 2], s: T) {
        let w = s / (u[0] * u[0] + u[1] * u[1]);
        self.add(out, bar.1, [-u[1] * w, u[0] * w]);
        self.add(out, bar.0, [u[1] * w, -u[0] * w]);
    }

    /// The angle from bar a to bar b, and its rate.
    fn relative_angle<T: Real>(&self, qn: &[T], qdn: &[T], bars: [Pair; 2]) -> (T, T, [[T; 2]; 2]) {
        let u = self.difference(qn, bars[0]);
        let v = self.difference(qn, bars[1]);
        let cross = u[0] * v[1] - u[1] * v[0];
        let dot = u[0] * v[0] + u[1] * v[1];
        let angle = cross.atan2(dot);
        let (du, dv) = (self.rate(qdn, bars[0]), self.rate(qdn, bars[1]));
        // d(angle)/dt = d(angle of v)/dt - d(angle of u)/dt.
        let spin =
            |w: [T; 2], dw: [T; 2]| (w[0] * dw[1] - w[1] * dw[0]) / (w[0] * w[0] + w[1] * w[1]);
        (angle, spin(v, dv) - spin(u, du), [u, v])
    }

    /// Adds s * d(angle from bar a to bar b)/dq.
    fn add_relative_gradient<T: Real>(
        &self,
        out: &mut [T],
        bars: [Pair; 2],
        uv: [[T; 2]; 2],
        s: T,
    ) {
        self.add_angle_gradient(out, bars[1], uv[1], s);
        self.add_angle_gradient(out, bars[0], uv[0], -s);
    }
}

fn zeros<T: Real>() -> [T; MAX_N] {
    [T::from(0.0); MAX_N]
}

impl Equations for NaturalModel {
    fn sizes(&self) -> Sizes {
        Sizes {
            n: self.n,
            m: self.constraints.len(),
            l: self.actuators.len(),
        }
    }

    fn structure(&self) -> Structure {
        let fixed = |p: usize| self.points[p].iter().all(|c| matches!(c, Coord::Fixed(_)));
        Structure {
            constant_mass: true,
            constant_input: self
                .actuators
                .iter()
                .all(|a| matches!(a, Actuator::Force { .. })),
            affine_constraints: self.constraints.iter().all(|c| match c {
                Constraint::Linear { .. } => true,
                Constraint::Slider { line, .. } => fixed(line.0) && fixed(line.1),
                Constraint::Distance { .. } => false,
            }),
            // |p_b - p_a|^2 - L^2, (p - a) x (b - a) and sums of
            // coordinates, of q_natural = T q + c: degree 2 at most.
            quadratic_constraints: true,
            // Their derivatives are taken once, at q = q' = 0.
            linear_forces: self.linear_forces(),
            recursive_inverse_dynamics: false,
        }
    }

    fn mass<T: Real>(&self, _q: &[T], out: &mut [T]) {
        for &(i, j, v) in &self.mass {
            out[j * self.n + i] = T::from(v);
        }
    }

    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        let (mut qn, mut qdn, mut f) = (zeros::<T>(), zeros::<T>(), zeros::<T>());
        self.to_natural(q, &mut qn, true);
        self.to_natural(qd, &mut qdn, false);
        for force in &self.forces {
            match *force {
                Force::Spring { points, k, length } => {
                    // V = k (|d| - length)^2 / 2 with d = p_b - p_a: dV/dp_b = scale d.
                    let d = self.difference(&qn, points);
                    let scale = if length == 0.0 {
                        T::from(k)
                    } else {
                        let r = (d[0] * d[0] + d[1] * d[1]).sqrt();
                        (r - length) / r * k
                    };
                    // C is the left-hand side: dV/dq, minus the force.
                    self.add(&mut f, points.1, [d[0] * scale, d[1] * scale]);
                    self.add(&mut f, points.0, [-d[0] * scale, -d[1] * scale]);
                }
                Force::CoordinateSpring {
                    coordinate,
                    k,
                    rest,
                } => {
                    f[coordinate] += (qn[coordinate] - rest) * k;
                }
                Force::Damper { points, c } => {
                    let v = self.rate(&qdn, points);
                    let along = if let Some(axis) = self.common_axis(points) {
                        // Both points move along one axis: the line between
                        // them is that axis, and the force is linear (also
                        // where the points meet and the line is undefined).
                        let mut along = [T::from(0.0); 2];
                        along[axis] = v[axis] * c;
                        along
                    } else {
                        let d = self.difference(&qn, points);
                        let scale = (d[0] * v[0] + d[1] * v[1]) / (d[0] * d[0] + d[1] * d[1]) * c;
                        [d[0] * scale, d[1] * scale]
                    };
                    self.add(&mut f, points.1, along);
                    self.add(&mut f, points.0, [-along[0], -along[1]]);
                }
                Force::CoordinateDamper { coordinate, c } => {
                    f[coordinate] += qdn[coordinate] * c;
                }
                Force::TorsionSpring { bars, k, angle } => {
                    let (theta, _, uv) = self.relative_angle(&qn, &qdn, bars);
                    self.add_relative_gradient(&mut f, bars, uv, (theta - angle) * k);
                }
                Force::TorsionDamper { bars, c } => {
                    let (_, rate, uv) = self.relative_angle(&qn, &qdn, bars);
                    self.add_relative_gradient(&mut f, bars, uv, rate * c);
                }
            }
        }
        self.add_from_natural(&f[..self.n_natural], out);
    }

    fn applied<T: Real>(&self, _q: &[T], out: &mut [T]) {
        for (o, v) in out.iter_mut().zip(&self.applied) {
            *o = T::from(*v);
        }
    }

    fn input<T: Real>(&self, q: &[T], out: &mut [T]) {
        let mut qn = zeros::<T>();
        self.to_natural(q, &mut qn, true);
        for (k, actuator) in self.actuators.iter().enumerate() {
            let mut column = zeros::<T>();
            match *actuator {
                Actuator::Force { coordinate } => column[coordinate] = T::from(1.0),
                Actuator::Tension { points } => {
                    let d = self.difference(&qn, points);
                    let r = (d[0] * d[0] + d[1] * d[1]).sqrt();
                    let e = [d[0] / r, d[1] / r];
                    self.add(&mut column, points.0, e);
                    self.add(&mut column, points.1, [-e[0], -e[1]]);
                }
                Actuator::Torque { bar } => {
                    let u = self.difference(&qn, bar);
                    self.add_angle_gradient(&mut column, bar, u, T::from(1.0));
                }
            }
            self.add_from_natural(
                &column[..self.n_natural],
                &mut out[k * self.n..(k + 1) * self.n],
            );
        }
    }

    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        let mut qn = zeros::<T>();
        self.to_natural(q, &mut qn, true);
        for (o, constraint) in out.iter_mut().zip(&self.constraints) {
            *o = match constraint {
                Constraint::Distance { points, length } => {
                    let d = self.difference(&qn, *points);
                    d[0] * d[0] + d[1] * d[1] - length * length
                }
                Constraint::Slider { point, line } => {
                    let a = self.position(&qn, line.0);
                    let b = self.position(&qn, line.1);
                    let p = self.position(&qn, *point);
                    (p[0] - a[0]) * (b[1] - a[1]) - (p[1] - a[1]) * (b[0] - a[0])
                }
                Constraint::Linear { terms, value } => {
                    let mut v = T::from(-value);
                    for &(i, c) in terms {
                        v += qn[i] * c;
                    }
                    v
                }
            };
        }
    }
}

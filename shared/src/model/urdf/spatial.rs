//! 3D rotations, rigid transforms, spatial motions, forces and inertias over
//! the generic scalar, in Pinocchio's conventions: a motion or force is
//! (linear, angular); a transform aMb maps b's coordinates into a's,
//! x_a = R x_b + p; an inertia is kept about its frame's origin.

use crate::model::Real;

pub type V3<T> = [T; 3];

pub fn zero<T: Real>() -> T {
    T::from(0.0)
}

pub fn v0<T: Real>() -> V3<T> {
    [zero(); 3]
}

pub fn add<T: Real>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn sub<T: Real>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn scale<T: Real>(s: T, a: V3<T>) -> V3<T> {
    [s * a[0], s * a[1], s * a[2]]
}

pub fn dot<T: Real>(a: V3<T>, b: V3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross<T: Real>(a: V3<T>, b: V3<T>) -> V3<T> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn cast3<T: Real>(a: V3<f64>) -> V3<T> {
    [T::from(a[0]), T::from(a[1]), T::from(a[2])]
}

/// A 3 x 3 matrix, row-major: `0[i][j]` is row i, column j.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mat3<T>(pub [[T; 3]; 3]);

impl<T: Real> Mat3<T> {
    pub fn zero() -> Self {
        Mat3([[zero(); 3]; 3])
    }

    pub fn identity() -> Self {
        let mut m = Self::zero();
        for i in 0..3 {
            m.0[i][i] = T::from(1.0);
        }
        m
    }

    pub fn cast(a: &Mat3<f64>) -> Self {
        Mat3(a.0.map(cast3))
    }

    /// [a]x: the cross product a x . as a matrix.
    pub fn skew(a: V3<T>) -> Self {
        let z = zero();
        Mat3([[z, -a[2], a[1]], [a[2], z, -a[0]], [-a[1], a[0], z]])
    }

    /// The rotation by `angle` about the unit `axis` (Rodrigues).
    pub fn about(axis: V3<T>, angle: T) -> Self {
        let (s, c) = angle.sin_cos();
        let k = Self::skew(axis);
        let k2 = k.mul(&k);
        let one_c = T::from(1.0) - c;
        let mut r = Self::identity();
        for i in 0..3 {
            for j in 0..3 {
                r.0[i][j] += s * k.0[i][j] + one_c * k2.0[i][j];
            }
        }
        r
    }

    pub fn transpose(&self) -> Self {
        let a = &self.0;
        Mat3([
            [a[0][0], a[1][0], a[2][0]],
            [a[0][1], a[1][1], a[2][1]],
            [a[0][2], a[1][2], a[2][2]],
        ])
    }

    pub fn mul(&self, b: &Self) -> Self {
        let mut m = Self::zero();
        for i in 0..3 {
            for j in 0..3 {
                m.0[i][j] =
                    self.0[i][0] * b.0[0][j] + self.0[i][1] * b.0[1][j] + self.0[i][2] * b.0[2][j];
            }
        }
        m
    }

    pub fn add(&self, b: &Self) -> Self {
        let mut m = *self;
        for i in 0..3 {
            for j in 0..3 {
                m.0[i][j] += b.0[i][j];
            }
        }
        m
    }

    pub fn sub(&self, b: &Self) -> Self {
        let mut m = *self;
        for i in 0..3 {
            for j in 0..3 {
                m.0[i][j] -= b.0[i][j];
            }
        }
        m
    }

    pub fn scaled(&self, s: T) -> Self {
        Mat3(self.0.map(|row| row.map(|x| s * x)))
    }

    /// R v.
    pub fn apply(&self, v: V3<T>) -> V3<T> {
        self.0.map(|row| dot(row, v))
    }

    /// R^T v.
    pub fn apply_transposed(&self, v: V3<T>) -> V3<T> {
        let a = &self.0;
        [
            a[0][0] * v[0] + a[1][0] * v[1] + a[2][0] * v[2],
            a[0][1] * v[0] + a[1][1] * v[1] + a[2][1] * v[2],
            a[0][2] * v[0] + a[1][2] * v[1] + a[2][2] * v[2],
        ]
    }
}

impl Mat3<f64> {
    /// URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
    pub fn from_rpy(rpy: V3<f64>) -> Self {
        let rx = Mat3::about([1.0, 0.0, 0.0], rpy[0]);
        let ry = Mat3::about([0.0, 1.0, 0.0], rpy[1]);
        let rz = Mat3::about([0.0, 0.0, 1.0], rpy[2]);
        rz.mul(&ry).mul(&rx)
    }
}

/// A rigid transform aMb: x_a = rot x_b + pos.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform<T> {
    pub rot: Mat3<T>,
    pub pos: V3<T>,
}

impl<T: Real> Transform<T> {
    pub fn identity() -> Self {
        Transform {
            rot: Mat3::identity(),
            pos: v0(),
        }
    }

    pub fn cast(a: &Transform<f64>) -> Self {
        Transform {
            rot: Mat3::cast(&a.rot),
            pos: cast3(a.pos),
        }
    }

    /// aMb bMc = aMc.
    pub fn compose(&self, b: &Self) -> Self {
        Transform {
            rot: self.rot.mul(&b.rot),
            pos: add(self.rot.apply(b.pos), self.pos),
        }
    }

    /// A motion in b's frame, in a's.
    pub fn act_motion(&self, m: &Motion<T>) -> Motion<T> {
        let ang = self.rot.apply(m.ang);
        Motion {
            lin: add(self.rot.apply(m.lin), cross(self.pos, ang)),
            ang,
        }
    }

    /// A motion in a's frame, in b's.
    pub fn inverse_act_motion(&self, m: &Motion<T>) -> Motion<T> {
        Motion {
            lin: self
                .rot
                .apply_transposed(sub(m.lin, cross(self.pos, m.ang))),
            ang: self.rot.apply_transposed(m.ang),
        }
    }

    /// A force in b's frame, in a's.
    pub fn act_force(&self, f: &Force<T>) -> Force<T> {
        let lin = self.rot.apply(f.lin);
        Force {
            lin,
            ang: add(self.rot.apply(f.ang), cross(self.pos, lin)),
        }
    }
}

/// A spatial velocity or acceleration (linear, angular).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion<T> {
    pub lin: V3<T>,
    pub ang: V3<T>,
}

impl<T: Real> Motion<T> {
    pub fn zero() -> Self {
        Motion {
            lin: v0(),
            ang: v0(),
        }
    }

    pub fn add(&self, b: &Self) -> Self {
        Motion {
            lin: add(self.lin, b.lin),
            ang: add(self.ang, b.ang),
        }
    }

    pub fn scaled(&self, s: T) -> Self {
        Motion {
            lin: scale(s, self.lin),
            ang: scale(s, self.ang),
        }
    }

    /// self x m (the motion cross product).
    pub fn cross_motion(&self, m: &Motion<T>) -> Motion<T> {
        Motion {
            lin: add(cross(self.ang, m.lin), cross(self.lin, m.ang)),
            ang: cross(self.ang, m.ang),
        }
    }

    /// self x* f (the force cross product).
    pub fn cross_force(&self, f: &Force<T>) -> Force<T> {
        Force {
            lin: cross(self.ang, f.lin),
            ang: add(cross(self.ang, f.ang), cross(self.lin, f.lin)),
        }
    }

    /// The power pairing m . f.
    pub fn dot(&self, f: &Force<T>) -> T {
        dot(self.lin, f.lin) + dot(self.ang, f.ang)
    }
}

/// A spatial force (linear force, moment about the frame's origin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Force<T> {
    pub lin: V3<T>,
    pub ang: V3<T>,
}

impl<T: Real> Force<T> {
    pub fn zero() -> Self {
        Force {
            lin: v0(),
            ang: v0(),
        }
    }

    pub fn add(&self, b: &Self) -> Self {
        Force {
            lin: add(self.lin, b.lin),
            ang: add(self.ang, b.ang),
        }
    }
}

/// A rigid body's spatial inertia about its frame's origin: the mass, the
/// first moment h = m c, and the rotational inertia about the origin. In
/// this form two inertias add entry by entry (no division by a total mass,
/// which may be zero).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia<T> {
    pub mass: T,
    pub first: V3<T>,
    pub rot: Mat3<T>,
}

impl<T: Real> Inertia<T> {
    pub fn zero() -> Self {
        Inertia {
            mass: zero(),
            first: v0(),
            rot: Mat3::zero(),
        }
    }

    pub fn cast(a: &Inertia<f64>) -> Self {
        Inertia {
            mass: T::from(a.mass),
            first: cast3(a.first),
            rot: Mat3::cast(&a.rot),
        }
    }

    pub fn add(&self, b: &Self) -> Self {
        Inertia {
            mass: self.mass + b.mass,
            first: add(self.first, b.first),
            rot: self.rot.add(&b.rot),
        }
    }

    /// I v: f = m v - h x w, n = I_o w + h x v.
    pub fn times(&self, v: &Motion<T>) -> Force<T> {
        Force {
            lin: sub(scale(self.mass, v.lin), cross(self.first, v.ang)),
            ang: add(self.rot.apply(v.ang), cross(self.first, v.lin)),
        }
    }

    /// This inertia (in b's frame) in a's frame, by aMb = (R, p): h' = R h +
    /// m p and I_o' = R I_o R^T - ([R h][p] + [p][R h]) - m [p]^2.
    pub fn transformed(&self, x: &Transform<T>) -> Self {
        let rh = x.rot.apply(self.first);
        let rot = x.rot.mul(&self.rot).mul(&x.rot.transpose());
        let (sh, sp) = (Mat3::skew(rh), Mat3::skew(x.pos));
        let cross_terms = sh.mul(&sp).add(&sp.mul(&sh));
        Inertia {
            mass: self.mass,
            first: add(rh, scale(self.mass, x.pos)),
            rot: rot.sub(&cross_terms).sub(&sp.mul(&sp).scaled(self.mass)),
        }
    }
}

impl Inertia<f64> {
    /// From URDF's `<inertial>`: the mass, the centre of mass `com` in the
    /// link's frame and the tensor `at_com` about it, in axes rotated by
    /// `axes` from the link's.
    pub fn from_com(mass: f64, com: V3<f64>, axes: &Mat3<f64>, at_com: &Mat3<f64>) -> Self {
        let central = Inertia {
            mass,
            first: [0.0; 3],
            rot: *at_com,
        };
        central.transformed(&Transform {
            rot: *axes,
            pos: com,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Mat3<f64>, b: &Mat3<f64>) -> bool {
        (0..3).all(|i| (0..3).all(|j| (a.0[i][j] - b.0[i][j]).abs() < 1e-12))
    }

    #[test]
    fn rpy_is_z_then_y_then_x_about_fixed_axes() {
        // Yaw a quarter turn: x goes to y.
        let r = Mat3::from_rpy([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let x = r.apply([1.0, 0.0, 0.0]);
        assert!((x[1] - 1.0).abs() < 1e-15 && x[0].abs() < 1e-15);
        // Roll then yaw: y -> z (roll), z stays z under yaw.
        let r = Mat3::from_rpy([
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ]);
        let y = r.apply([0.0, 1.0, 0.0]);
        assert!((y[2] - 1.0).abs() < 1e-15, "{y:?}");
        assert!(close(&r.mul(&r.transpose()), &Mat3::identity()));
    }

    #[test]
    fn a_point_mass_moved_has_the_parallel_axis_inertia() {
        let point = Inertia {
            mass: 2.0,
            first: [0.0; 3],
            rot: Mat3::zero(),
        };
        let x = Transform {
            rot: Mat3::from_rpy([0.3, -0.2, 0.9]),
            pos: [1.0, 2.0, 3.0],
        };
        let moved = point.transformed(&x);
        // -m [p]^2 = m (|p|^2 I - p p^T).
        let p = [1.0, 2.0, 3.0];
        let mut expected = Mat3::zero();
        for i in 0..3 {
            for j in 0..3 {
                expected.0[i][j] = 2.0 * ((if i == j { 14.0 } else { 0.0 }) - p[i] * p[j]);
            }
        }
        assert!(close(&moved.rot, &expected), "{moved:?}");
        assert_eq!(moved.first, [2.0, 4.0, 6.0]);
        // Moving twice is moving by the composition.
        let y = Transform {
            rot: Mat3::from_rpy([-1.0, 0.4, 0.1]),
            pos: [-0.5, 0.0, 0.7],
        };
        let body = Inertia::from_com(
            1.5,
            [0.1, -0.2, 0.3],
            &Mat3::from_rpy([0.2, 0.1, 0.0]),
            &Mat3([[0.3, 0.01, 0.02], [0.01, 0.2, 0.03], [0.02, 0.03, 0.1]]),
        );
        let twice = body.transformed(&x).transformed(&y);
        let once = body.transformed(&y.compose(&x));
        assert!(close(&twice.rot, &once.rot));
        assert!((0..3).all(|i| (twice.first[i] - once.first[i]).abs() < 1e-12));
    }
}

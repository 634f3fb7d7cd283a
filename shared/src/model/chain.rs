//! The paper's benchmark (section 4, SPEC §3): three blocks on a vertical line,
//! force F on m1, spring k and damper d between m1 and m2, rigid rod l23
//! between m2 and m3, gravity along -z.

use serde::{Deserialize, Serialize};

use nalgebra::{DMatrix, DVector};

use super::linear::LinearModel;
use crate::linalg::Vector;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainParameters {
    pub m1: f64,
    pub m2: f64,
    pub m3: f64,
    pub k: f64,
    pub d: f64,
    pub l23: f64,
    pub g: f64,
}

impl ChainParameters {
    /// The canonical values of SPEC §3.
    pub const CANONICAL: ChainParameters = ChainParameters {
        m1: 1.0,
        m2: 1.0,
        m3: 1.0,
        k: 100.0,
        d: 10.0,
        l23: 0.5,
        g: 9.81,
    };
}

/// The descriptor coordinate sets of the benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChainCoordinates {
    /// q = [z1, z2, z3] (paper 25-33).
    Absolute,
    /// q = [z1, z2 - z1, z3 - z2] (paper 34-41).
    Relative,
}

/// The benchmark tasks (paper 58-64).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChainTask {
    Collocated,
    NonCollocated1,
    NonCollocated2,
    General,
}

impl ChainTask {
    pub const ALL: [ChainTask; 4] = [
        ChainTask::Collocated,
        ChainTask::NonCollocated1,
        ChainTask::NonCollocated2,
        ChainTask::General,
    ];

    /// (row S of sigma = S q - w zd, weight w) in the given coordinates.
    pub fn servo_row(self, coordinates: ChainCoordinates) -> ([f64; 3], f64) {
        use ChainCoordinates::*;
        use ChainTask::*;
        let (s, w) = match (coordinates, self) {
            (_, Collocated) => ([1.0, 0.0, 0.0], 1.0),
            (Absolute, NonCollocated1) => ([0.0, 1.0, 0.0], 1.0),
            (Relative, NonCollocated1) => ([1.0, 1.0, 0.0], 1.0),
            (Absolute, NonCollocated2) => ([0.0, 0.0, 1.0], 1.0),
            (Relative, NonCollocated2) => ([1.0, 1.0, 1.0], 1.0),
            (Absolute, General) => ([1.0, 1.0, 0.0], 2.0),
            (Relative, General) => ([2.0, 1.0, 0.0], 2.0),
        };
        (s, w)
    }
}

impl ChainCoordinates {
    /// Descriptor coordinates from absolute positions [z1, z2, z3].
    pub fn from_absolute(self, z: &Vector<3>) -> Vector<3> {
        match self {
            ChainCoordinates::Absolute => *z,
            ChainCoordinates::Relative => Vector::<3>::new(z[0], z[1] - z[0], z[2] - z[1]),
        }
    }

    /// Absolute positions [z1, z2, z3] from descriptor coordinates.
    pub fn to_absolute(self, q: &Vector<3>) -> Vector<3> {
        match self {
            ChainCoordinates::Absolute => *q,
            ChainCoordinates::Relative => Vector::<3>::new(q[0], q[0] + q[1], q[0] + q[1] + q[2]),
        }
    }

    /// The model matrices in these coordinates.
    pub fn model(self, p: &ChainParameters) -> LinearModel {
        let (k, d, g) = (p.k, p.d, p.g);
        let m3 = |rows: [f64; 9]| DMatrix::from_row_slice(3, 3, &rows);
        let input = DMatrix::from_column_slice(3, 1, &[1.0, 0.0, 0.0]);
        match self {
            ChainCoordinates::Absolute => LinearModel::new(
                m3([p.m1, 0.0, 0.0, 0.0, p.m2, 0.0, 0.0, 0.0, p.m3]),
                m3([k, -k, 0.0, -k, k, 0.0, 0.0, 0.0, 0.0]),
                m3([d, -d, 0.0, -d, d, 0.0, 0.0, 0.0, 0.0]),
                DVector::from_column_slice(&[-p.m1 * g, -p.m2 * g, -p.m3 * g]),
                input,
                DMatrix::from_row_slice(1, 3, &[0.0, 1.0, -1.0]),
                DVector::from_element(1, -p.l23),
            ),
            ChainCoordinates::Relative => {
                let m23 = p.m2 + p.m3;
                let m123 = p.m1 + m23;
                let m3v = p.m3;
                LinearModel::new(
                    m3([m123, m23, m3v, m23, m23, m3v, m3v, m3v, m3v]),
                    m3([0.0, 0.0, 0.0, 0.0, k, 0.0, 0.0, 0.0, 0.0]),
                    m3([0.0, 0.0, 0.0, 0.0, d, 0.0, 0.0, 0.0, 0.0]),
                    DVector::from_column_slice(&[-m123 * g, -m23 * g, -m3v * g]),
                    input,
                    DMatrix::from_row_slice(1, 3, &[0.0, 0.0, 1.0]),
                    DVector::from_element(1, p.l23),
                )
            }
        }
    }
}

/// Absolute positions at rest with the spring at its static deflection and z1 = 0.
pub fn rest_configuration(p: &ChainParameters) -> Vector<3> {
    let z2 = -(p.m2 + p.m3) * p.g / p.k;
    Vector::<3>::new(0.0, z2, z2 - p.l23)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Equations, ModelData};

    /// Both coordinate sets describe the same physics: the relative model is
    /// the absolute one under q_abs = T q_rel (M_rel = T^T M T, and so on).
    #[test]
    fn relative_model_is_the_transformed_absolute_model() {
        let p = ChainParameters::CANONICAL;
        let abs = ChainCoordinates::Absolute.model(&p);
        let rel = ChainCoordinates::Relative.model(&p);
        let t = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0]);
        assert!((t.transpose() * &abs.mass * &t - &rel.mass).norm() < 1e-12);
        assert!((t.transpose() * &abs.stiffness * &t - &rel.stiffness).norm() < 1e-12);
        assert!((t.transpose() * &abs.damping * &t - &rel.damping).norm() < 1e-12);
        assert!((t.transpose() * &abs.applied - &rel.applied).norm() < 1e-12);
        assert!((t.transpose() * &abs.input - &rel.input).norm() < 1e-12);
        let q = Vector::<3>::new(0.3, -0.4, -0.9);
        let z = ChainCoordinates::Relative.to_absolute(&q);
        let (mut phi_abs, mut phi_rel) = ([0.0], [0.0]);
        abs.constraint(z.as_slice(), &mut phi_abs);
        rel.constraint(q.as_slice(), &mut phi_rel);
        // Paper (37) writes the rod as z3^ + l23 = -(z2 - z3 - l23), paper
        // (29): the same constraint with the opposite sign (so lambda_rel =
        // -lambda_abs), not the transformed function itself.
        assert!((phi_abs[0] + phi_rel[0]).abs() < 1e-12);
        assert!(
            (&abs.constraint_matrix * &t + &rel.constraint_matrix).norm() < 1e-12,
            "phi_q transforms with the same sign flip"
        );
        assert!((ChainCoordinates::Relative.from_absolute(&z) - q).norm() < 1e-15);
    }

    #[test]
    fn rest_configuration_is_static_under_total_weight() {
        let p = ChainParameters::CANONICAL;
        let m = ChainCoordinates::Absolute.model(&p);
        let z = rest_configuration(&p);
        let mut data = ModelData::new(&m);
        data.dynamics(&m, z.as_slice(), &[0.0; 3]);
        assert!(data.constraint.amax() < 1e-15);
        // With F = (m1+m2+m3) g and lambda = m3 g (rod tension) all forces balance.
        let u = (p.m1 + p.m2 + p.m3) * p.g;
        let lambda = p.m3 * p.g;
        let residual = &data.applied + &data.input * u
            - &data.coupling
            - data.constraint_jacobian.transpose() * lambda;
        assert!(residual.norm() < 1e-12, "{residual}");
    }
}

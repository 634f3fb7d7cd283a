//! The N-mass chain: the paper's benchmark generalised (issue 9). N masses
//! on a vertical line in absolute coordinates q = [z1..zN]; between masses
//! i and i+1 for i = 1..N-2 a spring k and a damper d; masses N-1 and N
//! joined by a rigid rod, phi = z_(N-1) - z_N - rod; gravity along -z; the
//! force u on mass 1. With N = 3 it is the paper's chain in absolute
//! coordinates.

use nalgebra::{DMatrix, DVector};

use super::linear::LinearModel;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NChainParameters {
    /// N >= 3.
    pub masses: usize,
    /// Every mass (kg).
    pub mass: f64,
    pub k: f64,
    pub d: f64,
    /// Rod length between masses N-1 and N (m).
    pub rod: f64,
    pub g: f64,
}

impl NChainParameters {
    /// The values of issue 9 for `masses` masses.
    pub fn canonical(masses: usize) -> Self {
        NChainParameters {
            masses,
            mass: 1.0,
            k: 100.0,
            d: 10.0,
            rod: 0.5,
            g: 9.81,
        }
    }

    pub fn model(&self) -> LinearModel {
        let n = self.masses;
        let mut stiffness = DMatrix::zeros(n, n);
        let mut damping = DMatrix::zeros(n, n);
        for i in 0..n - 2 {
            for (matrix, c) in [(&mut stiffness, self.k), (&mut damping, self.d)] {
                matrix[(i, i)] += c;
                matrix[(i, i + 1)] -= c;
                matrix[(i + 1, i)] -= c;
                matrix[(i + 1, i + 1)] += c;
            }
        }
        let mut input = DMatrix::zeros(n, 1);
        input[(0, 0)] = 1.0;
        let mut constraint = DMatrix::zeros(1, n);
        constraint[(0, n - 2)] = 1.0;
        constraint[(0, n - 1)] = -1.0;
        LinearModel::new(
            DMatrix::from_diagonal_element(n, n, self.mass),
            stiffness,
            damping,
            DVector::from_element(n, -self.mass * self.g),
            input,
            constraint,
            DVector::from_element(1, -self.rod),
        )
    }

    /// At rest in static equilibrium with z1 = 0: spring i carries the
    /// weight of the masses below it.
    pub fn rest_configuration(&self) -> Vec<f64> {
        let n = self.masses;
        let mut z = vec![0.0; n];
        for i in 1..n - 1 {
            let below = (n - i) as f64 * self.mass * self.g;
            z[i] = z[i - 1] - below / self.k;
        }
        z[n - 1] = z[n - 2] - self.rod;
        z
    }

    /// The task s = z_(N-1): its selection row.
    pub fn task_row(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.masses];
        s[self.masses - 2] = 1.0;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::chain::{rest_configuration, ChainCoordinates, ChainParameters};

    #[test]
    fn three_masses_are_the_paper_chain_in_absolute_coordinates() {
        let chain = ChainCoordinates::Absolute.model(&ChainParameters::CANONICAL);
        assert_eq!(NChainParameters::canonical(3).model(), chain);
        let rest = rest_configuration(&ChainParameters::CANONICAL);
        assert_eq!(
            NChainParameters::canonical(3).rest_configuration(),
            rest.as_slice()
        );
    }

    #[test]
    fn rest_configuration_balances_springs_rod_and_gravity() {
        let p = NChainParameters::canonical(7);
        let model = p.model();
        let z = DVector::from_vec(p.rest_configuration());
        // Supported by u = total weight on mass 1 and the rod tension on mass N.
        let u = 7.0 * p.mass * p.g;
        let lambda = p.mass * p.g;
        let residual = &model.applied + &model.input * u
            - &model.stiffness * &z
            - model.constraint_matrix.transpose() * lambda;
        assert!(residual.amax() < 1e-12, "{residual}");
        assert!((&model.constraint_matrix * &z + &model.constraint_offset).amax() < 1e-15);
    }
}

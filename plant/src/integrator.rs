//! Index-1 constrained dynamics, RK4 sub-steps, projection onto G = 0 and G_x v = 0.
//!
//! Acceleration: [diag(m) G_x^T; G_x 0] [a; mu] = [f; -bias], solved through
//! the C x C Schur complement G_x M^-1 G_x^T (M is diagonal).

use ctc_shared::{Matrix, Vector};

use crate::physics::Physics;

/// Position projection stops below this |G(x)| (m).
const POSITION_TOLERANCE: f64 = 1e-14;
const PROJECTION_ITERATIONS: usize = 8;

/// The constrained acceleration at (x, v) under input u.
pub fn acceleration<Ph, const P: usize, const C: usize, const L: usize>(
    physics: &Ph,
    x: &Vector<P>,
    v: &Vector<P>,
    u: &Vector<L>,
) -> Vector<P>
where
    Ph: Physics<P, C, L>,
{
    let inv_m = physics.masses().map(|m| 1.0 / m);
    let g = physics.constraint_jacobian(x);
    let f = physics.forces(x, v, u);
    let g_minv: Matrix<C, P> = Matrix::from_fn(|i, j| g[(i, j)] * inv_m[j]);
    let schur: Matrix<C, C> = g_minv * g.transpose();
    let rhs = g_minv * f + physics.constraint_bias(x, v);
    let mu = schur
        .try_inverse()
        .map(|s| s * rhs)
        .unwrap_or_else(Vector::zeros);
    (f - g.transpose() * mu).component_mul(&inv_m)
}

/// Mass-weighted projection of (x, v) onto the constraint manifold.
pub fn project<Ph, const P: usize, const C: usize, const L: usize>(
    physics: &Ph,
    x: &mut Vector<P>,
    v: &mut Vector<P>,
) where
    Ph: Physics<P, C, L>,
{
    let inv_m = physics.masses().map(|m| 1.0 / m);
    let correction = |g: &Matrix<C, P>, residual: &Vector<C>| -> Option<Vector<P>> {
        let g_minv: Matrix<C, P> = Matrix::from_fn(|i, j| g[(i, j)] * inv_m[j]);
        let schur: Matrix<C, C> = g_minv * g.transpose();
        schur
            .try_inverse()
            .map(|s| g_minv.transpose() * (s * residual))
    };
    for _ in 0..PROJECTION_ITERATIONS {
        let phi = physics.constraint(x);
        if phi.amax() <= POSITION_TOLERANCE {
            break;
        }
        match correction(&physics.constraint_jacobian(x), &phi) {
            Some(dx) => *x -= dx,
            None => break,
        }
    }
    let g = physics.constraint_jacobian(x);
    if let Some(dv) = correction(&g, &(g * *v)) {
        *v -= dv;
    }
}

/// One RK4 step of length dt with u held, then projection.
pub fn rk4_step<Ph, const P: usize, const C: usize, const L: usize>(
    physics: &Ph,
    x: &mut Vector<P>,
    v: &mut Vector<P>,
    u: &Vector<L>,
    dt: f64,
) where
    Ph: Physics<P, C, L>,
{
    let a = |x: &Vector<P>, v: &Vector<P>| acceleration(physics, x, v, u);
    let (x0, v0) = (*x, *v);
    let k1v = a(&x0, &v0);
    let k1x = v0;
    let k2x = v0 + k1v * (0.5 * dt);
    let k2v = a(&(x0 + k1x * (0.5 * dt)), &k2x);
    let k3x = v0 + k2v * (0.5 * dt);
    let k3v = a(&(x0 + k2x * (0.5 * dt)), &k3x);
    let k4x = v0 + k3v * dt;
    let k4v = a(&(x0 + k3x * dt), &k4x);
    *x = x0 + (k1x + k2x * 2.0 + k3x * 2.0 + k4x) * (dt / 6.0);
    *v = v0 + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
    project(physics, x, v);
}

//! The linearisation of a model's constrained dynamics and the relative
//! degree of a task, for `check`. Plain math on the model's equations (no
//! hand derivatives: the state derivatives are central differences of the
//! forward dynamics, the input derivative is exact because the
//! accelerations are affine in u).
//!
//! Forward dynamics at (q, q', u): the accelerations of
//!
//! ```text
//! [ M      phi_q^T ] [q''   ]   [ Q - C + H u ]
//! [ phi_q  0       ] [lambda] = [ -gamma      ]
//! ```
//!
//! Linearised, x = (q, q'): dx' = A dx + B du with A = [0, I; dq''/dq,
//! dq''/dq'] and B = [0; dq''/du]. Servo row i reads y_i = S_i q, i.e.
//! y_i = c_i x with c_i = [S_i, 0].
//!
//! **Relative degree** of row i (the criterion `check` states): the
//! smallest k with c_i A^(k-1) B != 0, "non-zero" meaning above
//! [`MARKOV_TOLERANCE`] times |c_i| |A|^(k-1) |B| (the size the product
//! would have without cancellation; finite-difference rounding is about
//! 1e-10 of it). y_i^(k) is then the first derivative of the output that
//! the input moves directly, so the exact inverse dynamics needs z_d^(k).

use ctc_shared::{AnyModel, Equations, ModelData, Sizes};
use nalgebra::{DMatrix, DVector};

/// Relative size below which a Markov parameter c A^(k-1) B counts as zero.
pub const MARKOV_TOLERANCE: f64 = 1e-7;

/// The accelerations q'' of the constrained dynamics at (q, q', u); None if
/// the constrained mass matrix is singular there.
pub fn accelerations(
    model: &AnyModel,
    data: &mut ModelData,
    q: &[f64],
    qd: &[f64],
    u: &[f64],
) -> Option<DVector<f64>> {
    let Sizes { n, m, .. } = model.sizes();
    data.acceleration_terms(model, q, qd);
    let mut k = DMatrix::<f64>::zeros(n + m, n + m);
    k.view_mut((0, 0), (n, n)).copy_from(&data.mass);
    k.view_mut((n, 0), (m, n))
        .copy_from(&data.constraint_jacobian);
    k.view_mut((0, n), (n, m))
        .copy_from(&data.constraint_jacobian.transpose());
    let mut rhs = DVector::<f64>::zeros(n + m);
    let force = &data.applied - &data.coupling + &data.input * DVector::from_column_slice(u);
    rhs.rows_mut(0, n).copy_from(&force);
    rhs.rows_mut(n, m).copy_from(&(-&data.constraint_bias));
    let x = k.lu().solve(&rhs)?;
    Some(x.rows(0, n).into_owned())
}

/// The input and multipliers that hold (q, q') with zero acceleration,
/// least squares: H u - phi_q^T lambda = C - Q (the gravity compensation
/// of `Scenario::gravity_compensation`, at any state).
pub fn holding_input(model: &AnyModel, q: &[f64], qd: &[f64]) -> Vec<f64> {
    let Sizes { m, l, .. } = model.sizes();
    let mut data = ModelData::new(model);
    data.dynamics(model, q, qd);
    let n = q.len();
    let mut a = DMatrix::<f64>::zeros(n, l + m);
    a.columns_mut(0, l).copy_from(&data.input);
    a.columns_mut(l, m)
        .copy_from(&(-data.constraint_jacobian.transpose()));
    let rhs: DVector<f64> = &data.coupling - &data.applied;
    let x = a
        .svd(true, true)
        .solve(&rhs, 1e-12)
        .unwrap_or_else(|_| DVector::zeros(l + m));
    x.rows(0, l).iter().copied().collect()
}

/// The linearised dynamics dx' = A dx + B du at (q, q', u).
#[derive(Clone, Debug)]
pub struct Linearisation {
    /// 2n x 2n.
    pub a: DMatrix<f64>,
    /// 2n x l.
    pub b: DMatrix<f64>,
}

/// A and B at (q, q', u); None where the forward dynamics is singular.
pub fn linearise(model: &AnyModel, q: &[f64], qd: &[f64], u: &[f64]) -> Option<Linearisation> {
    let Sizes { n, l, .. } = model.sizes();
    let mut data = ModelData::new(model);
    let mut a = DMatrix::<f64>::zeros(2 * n, 2 * n);
    let mut b = DMatrix::<f64>::zeros(2 * n, l);
    for i in 0..n {
        a[(i, n + i)] = 1.0;
    }
    let x: Vec<f64> = q.iter().chain(qd).copied().collect();
    for j in 0..2 * n {
        let eps = 1e-6 * x[j].abs().max(1.0);
        let (mut plus, mut minus) = (x.clone(), x.clone());
        plus[j] += eps;
        minus[j] -= eps;
        let fp = accelerations(model, &mut data, &plus[..n], &plus[n..], u)?;
        let fm = accelerations(model, &mut data, &minus[..n], &minus[n..], u)?;
        let column = (fp - fm) / (2.0 * eps);
        a.view_mut((n, j), (n, 1)).copy_from(&column);
    }
    let base = accelerations(model, &mut data, q, qd, u)?;
    for k in 0..l {
        let mut pushed = u.to_vec();
        pushed[k] += 1.0;
        let f = accelerations(model, &mut data, q, qd, &pushed)?;
        b.view_mut((n, k), (n, 1)).copy_from(&(f - &base));
    }
    Some(Linearisation { a, b })
}

/// The relative degree of one output row y = s q and its Markov parameter
/// c A^(k-1) B (1 x l).
#[derive(Clone, Debug, PartialEq)]
pub struct RelativeDegree {
    pub degree: usize,
    /// |c A^(k-1) B|: d y^(k) / d u.
    pub gain: f64,
}

/// The relative degree of y = s q (s: n entries) for `lin`; None if no
/// derivative up to 2n is moved by the input (the output is not
/// controllable from u).
pub fn relative_degree(lin: &Linearisation, s: &[f64]) -> Option<RelativeDegree> {
    let n2 = lin.a.nrows();
    let mut c = DVector::<f64>::zeros(n2);
    for (i, v) in s.iter().enumerate() {
        c[i] = *v;
    }
    // Balanced: x = (q, q'/w) with w = sqrt(|dq''/dq|), so that the
    // identity block and the stiffness block are of one size and the
    // reference size below does not grow with a stiff spring alone.
    let n = n2 / 2;
    let w = lin.a.view((n, 0), (n, n)).norm().sqrt().max(1e-6);
    let mut a = lin.a.clone();
    let mut b = lin.b.clone();
    for i in 0..n {
        for j in 0..n {
            a[(i, n + j)] *= w;
            a[(n + i, j)] /= w;
        }
    }
    b.rows_mut(n, n).scale_mut(1.0 / w);
    let lin = Linearisation { a, b };
    let norm_a = lin.a.norm();
    let norm_b = lin.b.norm();
    let mut row = c.transpose();
    let mut scale = c.norm();
    for k in 1..=n2 {
        let markov = &row * &lin.b;
        let size = scale * norm_b;
        if size > 0.0 && markov.norm() > MARKOV_TOLERANCE * size {
            // A similarity: c A^(k-1) B is the same balanced or not.
            return Some(RelativeDegree {
                degree: k,
                gain: markov.norm(),
            });
        }
        row = &row * &lin.a;
        scale *= norm_a;
    }
    None
}

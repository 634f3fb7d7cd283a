//! Servo constraints sigma(q, t) = S q + s(q) - w zd(t) = 0: the control
//! task (paper 16, 43, 44). Every task of the paper, of the crane and of the
//! N-mass chain is a linear combination of coordinates following a weighted
//! desired trajectory (s = 0), so sigma_q = S and its rate are exact by
//! construction. A robot's task may also follow a frame's coordinate, a
//! nonlinear s(q) ([`FrameOutputs`], its rows of S zero), whose s_q and
//! (d/dt s_q) q' come from automatic differentiation.

mod frames;

use nalgebra::DMatrix;

pub use frames::{FrameCoordinate, FrameOutputs};

use crate::capacity::MAX_L;
use crate::trajectory::Trajectory;

/// One servo output: sigma = row q + s(q) - weight z_d(t), or the same - hold.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    pub name: String,
    /// In descriptor coordinates, n (zero for a frame's coordinate).
    pub row: Vec<f64>,
    /// s(q): a frame's coordinate (a robot's output), or none.
    pub frame: Option<FrameCoordinate>,
    pub weight: f64,
    pub hold: Option<f64>,
}

/// l servo constraints on n coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Servo {
    /// S, l x n: the linear part.
    pub selection: DMatrix<f64>,
    /// w, l.
    pub weights: Vec<f64>,
    /// zd of each row, l.
    pub desired: Vec<Trajectory>,
    /// The nonlinear part s(q) of the rows that are frame coordinates.
    pub frames: Option<FrameOutputs>,
}

impl Servo {
    /// One row s q - w zd(t).
    pub fn single(row: &[f64], weight: f64, desired: Trajectory) -> Self {
        Servo {
            selection: DMatrix::from_row_slice(1, row.len(), row),
            weights: vec![weight],
            desired: vec![desired],
            frames: None,
        }
    }

    /// The outputs of a task: each follows `desired` with its weight, or
    /// holds its value.
    pub fn of_outputs(outputs: &[Output], n: usize, desired: Trajectory) -> Self {
        let l = outputs.len();
        let mut selection = DMatrix::zeros(l, n);
        let mut weights = Vec::with_capacity(l);
        let mut trajectories = Vec::with_capacity(l);
        for (i, o) in outputs.iter().enumerate() {
            for (j, v) in o.row.iter().enumerate() {
                selection[(i, j)] = *v;
            }
            match o.hold {
                Some(value) => {
                    weights.push(1.0);
                    trajectories.push(Trajectory::Constant { value });
                }
                None => {
                    weights.push(o.weight);
                    trajectories.push(desired);
                }
            }
        }
        Servo {
            selection,
            weights,
            desired: trajectories,
            frames: None,
        }
    }

    /// The same outputs with their frame coordinates measured on `robot`
    /// (the robot the outputs' frames index).
    pub fn with_frames(
        mut self,
        robot: std::sync::Arc<crate::model::urdf::Robot>,
        outputs: &[Output],
    ) -> Self {
        let rows: Vec<_> = outputs
            .iter()
            .enumerate()
            .filter_map(|(i, o)| o.frame.map(|f| (i, f)))
            .collect();
        self.frames = (!rows.is_empty()).then_some(FrameOutputs { robot, rows });
        self
    }

    /// sigma = S q - w zd exactly: no row is a frame's coordinate.
    pub fn is_linear(&self) -> bool {
        self.frames.is_none()
    }

    /// sigma_q = S + s_q (l x n, column-major) and (d/dt sigma_q) q' (l) at
    /// (q, q'): S and zeros for a linear servo.
    pub fn jacobian_and_bias(&self, q: &[f64], qd: &[f64], jacobian: &mut [f64], bias: &mut [f64]) {
        jacobian.copy_from_slice(self.selection.as_slice());
        bias.fill(0.0);
        if let Some(frames) = &self.frames {
            frames.jacobian_and_bias(q, qd, jacobian, bias);
        }
    }

    /// sigma_q at q as a matrix (for analysis; allocates).
    pub fn jacobian(&self, q: &[f64]) -> DMatrix<f64> {
        let (l, n) = self.selection.shape();
        let mut jacobian = DMatrix::zeros(l, n);
        let mut bias = vec![0.0; l];
        self.jacobian_and_bias(q, &vec![0.0; n], jacobian.as_mut_slice(), &mut bias);
        jacobian
    }

    /// What sigma_q q'' must equal for sigma'' + K_D sigma' + K_P sigma = 0,
    /// from sigma_q and the bias of `jacobian_and_bias` at (q, q'):
    /// w zd'' - (d/dt sigma_q) q' - K_D sigma' - K_P sigma with
    /// sigma' = sigma_q q' - w zd'. Linear rows give `target_acceleration`'s value.
    #[allow(clippy::too_many_arguments)]
    pub fn stabilised_acceleration(
        &self,
        q: &[f64],
        qd: &[f64],
        t: f64,
        kp: f64,
        kd: f64,
        jacobian: &[f64],
        bias: &[f64],
        out: &mut [f64],
    ) {
        let l = self.rows();
        let mut sigma = [0.0; MAX_L];
        self.sigma(q, t, &mut sigma[..l]);
        for (i, o) in out.iter_mut().enumerate() {
            let (w, zd) = (self.weights[i], &self.desired[i]);
            let rate = row_dot(jacobian, l, i, qd) - w * zd.velocity(t);
            *o = w * zd.acceleration(t) - kd * rate - kp * sigma[i] - bias[i];
        }
    }

    pub fn rows(&self) -> usize {
        self.selection.nrows()
    }

    /// sigma(q, t) into `out` (l).
    pub fn sigma(&self, q: &[f64], t: f64, out: &mut [f64]) {
        self.combine(q, t, out, Trajectory::position);
        self.add_nonlinear(q, out);
    }

    /// s(q) added to the frame rows of `out`.
    fn add_nonlinear(&self, q: &[f64], out: &mut [f64]) {
        if let Some(frames) = &self.frames {
            let mut s = [0.0; MAX_L];
            frames.evaluate(q, &mut s[..out.len()]);
            for (row, _) in &frames.rows {
                out[*row] += s[*row];
            }
        }
    }

    /// sigma' = S q' - w zd'(t) into `out` (a linear servo's rate).
    pub fn rate(&self, qd: &[f64], t: f64, out: &mut [f64]) {
        self.combine(qd, t, out, Trajectory::velocity);
    }

    /// w zd''(t): what S q'' must equal when sigma stays zero.
    pub fn desired_acceleration(&self, t: f64, out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.weights[i] * self.desired[i].acceleration(t);
        }
    }

    /// What S q'' must equal for the servo error of a linear servo to
    /// follow sigma'' + K_D sigma' + K_P sigma = 0: w zd'' - K_D sigma' - K_P sigma.
    pub fn target_acceleration(
        &self,
        q: &[f64],
        qd: &[f64],
        t: f64,
        kp: f64,
        kd: f64,
        out: &mut [f64],
    ) {
        for (i, o) in out.iter_mut().enumerate() {
            let sigma = self.row_value(i, q, t, Trajectory::position);
            let rate = self.row_value(i, qd, t, Trajectory::velocity);
            *o = self.weights[i] * self.desired[i].acceleration(t) - kd * rate - kp * sigma;
        }
    }

    /// w zd(t), w zd'(t) and w zd''(t) of every row: what `sigma`, `rate`
    /// and `desired_acceleration` take from the trajectory at t, for a
    /// caller that evaluates them at one t several times (`deviation`).
    pub fn desired(
        &self,
        t: f64,
        position: &mut [f64],
        velocity: &mut [f64],
        acceleration: &mut [f64],
    ) {
        for (i, ((p, v), a)) in position
            .iter_mut()
            .zip(velocity.iter_mut())
            .zip(acceleration.iter_mut())
            .enumerate()
        {
            let (w, zd) = (self.weights[i], &self.desired[i]);
            *p = w * zd.position(t);
            *v = w * zd.velocity(t);
            *a = w * zd.acceleration(t);
        }
    }

    /// S x - desired into `out`: the linear part of sigma(q, t) for x = q
    /// and desired = w zd(t), of its rate for x = q' and desired = w zd'(t)
    /// (the same values as `sigma` and `rate` of a linear servo).
    pub fn deviation(&self, x: &[f64], desired: &[f64], out: &mut [f64]) {
        let l = self.rows();
        let s = self.selection.as_slice();
        for (i, (o, d)) in out.iter_mut().zip(desired).enumerate() {
            *o = row_dot(s, l, i, x) - d;
        }
    }

    /// -w zd'(t): the explicit time derivative c of sigma.
    pub fn time_rate(&self, t: f64, out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = -self.weights[i] * self.desired[i].velocity(t);
        }
    }

    /// The servo error of a record: sigma itself for one row, else the row
    /// of largest magnitude (with its sign).
    pub fn error(&self, q: &[f64], t: f64) -> f64 {
        let mut sigma = [0.0; MAX_L];
        self.sigma(q, t, &mut sigma[..self.rows()]);
        let mut worst = 0.0_f64;
        for (i, &s) in sigma[..self.rows()].iter().enumerate() {
            if i == 0 || s.abs() > worst.abs() || s.is_nan() {
                worst = s;
            }
        }
        worst
    }

    fn combine(&self, x: &[f64], t: f64, out: &mut [f64], zd: impl Fn(&Trajectory, f64) -> f64) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.row_value(i, x, t, &zd);
        }
    }

    fn row_value(&self, i: usize, x: &[f64], t: f64, zd: impl Fn(&Trajectory, f64) -> f64) -> f64 {
        let l = self.rows();
        let s = self.selection.as_slice();
        row_dot(s, l, i, x) - self.weights[i] * zd(&self.desired[i], t)
    }
}

/// The servo rows of the MLMs' systems at a state, sigma_q, and their
/// target, what sigma_q q'' must equal: S and `Servo::target_acceleration`
/// for a linear servo, sigma_q(q) and `Servo::stabilised_acceleration` for
/// one with frame coordinates, whose sigma_q and bias are kept here
/// (allocated once).
#[derive(Clone, Debug)]
pub struct ServoRows {
    jacobian: Vec<f64>,
    bias: Vec<f64>,
}

impl ServoRows {
    pub fn new(servo: &Servo) -> Self {
        ServoRows {
            jacobian: servo.selection.as_slice().to_vec(),
            bias: vec![0.0; servo.rows()],
        }
    }

    /// sigma_q at (q, q') (l x n, column-major), with the target into `target` (l).
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate<'a>(
        &'a mut self,
        servo: &'a Servo,
        q: &[f64],
        qd: &[f64],
        t: f64,
        kp: f64,
        kd: f64,
        target: &mut [f64],
    ) -> &'a [f64] {
        if servo.is_linear() {
            servo.target_acceleration(q, qd, t, kp, kd, target);
            return servo.selection.as_slice();
        }
        servo.jacobian_and_bias(q, qd, &mut self.jacobian, &mut self.bias);
        servo.stabilised_acceleration(q, qd, t, kp, kd, &self.jacobian, &self.bias, target);
        &self.jacobian
    }

    /// The rows of the last `evaluate` (S for a linear servo).
    pub fn rows<'a>(&'a self, servo: &'a Servo) -> &'a [f64] {
        if servo.is_linear() {
            servo.selection.as_slice()
        } else {
            &self.jacobian
        }
    }
}

/// Row i of the column-major l x n `s` times x, summed in column order (a
/// contiguous row for l = 1).
#[inline]
pub fn row_dot(s: &[f64], l: usize, i: usize, x: &[f64]) -> f64 {
    if l == 1 {
        return s.iter().zip(x).fold(0.0, |v, (s, x)| v + s * x);
    }
    let mut v = 0.0;
    for (j, xj) in x.iter().enumerate() {
        v += s[j * l + i] * xj;
    }
    v
}

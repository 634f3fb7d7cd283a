//! What one controller step returns.

use ctc_shared::Inputs;

/// Solver diagnostics of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Newton iterations (backward Euler); 0 for the direct methods.
    pub iterations: u32,
    /// Final residual: the Newton residual (BE) or the least-squares residual (2-step).
    pub residual: f64,
    /// Estimated condition number of the matrix that was solved.
    pub condition: f64,
    /// Numerical rank of the solved matrix.
    pub rank: u32,
    /// Backward Euler fell back to the SVD in at least one iteration.
    pub used_svd: bool,
}

/// The command of one step: the input u and how it was found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub u: Inputs,
    pub diagnostics: Diagnostics,
}

/// A step that produced no usable command. It never carries a made-up force.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum StepError {
    #[error("singular system (condition estimate {condition:.3e})")]
    Singular { condition: f64 },
    #[error(
        "Newton-Raphson did not converge in {iterations} iterations (residual {residual:.3e})"
    )]
    NotConverged { iterations: u32, residual: f64 },
    #[error("the measured state is not finite")]
    NonFiniteInput,
    #[error("the solution is not finite")]
    NonFiniteOutput,
}

/// One computed torque controller: a fixed loop calls `step` once per period.
pub trait Controller {
    /// The command for the measured state (q, q') at time t (n entries each).
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError>;
    /// Forget warm-start data (for a new run).
    fn reset(&mut self);
}

/// True when the state has the model's size and every entry is finite.
pub(crate) fn usable(q: &[f64], qd: &[f64], t: f64, n: usize) -> bool {
    q.len() == n
        && qd.len() == n
        && t.is_finite()
        && q.iter().chain(qd.iter()).all(|x| x.is_finite())
}

//! The paper's letters for one run (SPEC §3).

use crate::scenario::Letter;

/// |sigma| below this over the last 20 % of the horizon counts as driven to zero (m).
pub const SIGMA_TOLERANCE: f64 = 1e-3;
/// Beyond this |q| (m) or |q'| (m/s) a state is outside the models' range:
/// the run counts as diverged, and a controller rejects such a state.
pub const STATE_BOUND: f64 = 1e6;
/// Fraction of the horizon at its end that is judged.
pub const TAIL_FRACTION: f64 = 0.2;

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ending {
    Completed,
    /// A controller step reported a singular system at time t.
    Singular {
        t: f64,
        condition: f64,
    },
    /// A step failed otherwise, or the state left any sensible range.
    Failed {
        t: f64,
    },
}

/// True when every coordinate and velocity is finite and within `STATE_BOUND`.
pub fn within_bounds(q: &[f64], qd: &[f64]) -> bool {
    q.iter().chain(qd.iter()).all(|x| x.abs() <= STATE_BOUND)
}

/// Letter from how the run ended and max |sigma| over the tail.
pub fn classify(ending: Ending, tail_max_sigma: f64) -> Letter {
    match ending {
        Ending::Singular { .. } => Letter::C,
        Ending::Failed { .. } => Letter::B,
        Ending::Completed if tail_max_sigma < SIGMA_TOLERANCE => Letter::A,
        Ending::Completed => Letter::B,
    }
}

//! The per-period judge of a run, one for the in-process runner
//! (`ctc/src/runner.rs`) and the plant loop (`serve.rs`), which must agree
//! bit for bit: each measured state's servo error sigma, its trace row,
//! whether it left the models' range, the largest constraint drift and the
//! largest |sigma| over the judged tail, and from them the letter.

use ctc_shared::classify::{classify, within_bounds, Ending, TAIL_FRACTION};
use ctc_shared::scenario::{Letter, Scenario};
use ctc_shared::trace::Row;
use ctc_shared::{Inputs, Servo};

use crate::Measurement;

/// Judges the measured states of one run, period after period.
pub struct PeriodJudge {
    servo: Servo,
    /// The number of inputs (the NaN input of a row without a command).
    l: usize,
    /// Plant time from which |sigma| is judged (the last `TAIL_FRACTION` of the horizon).
    tail_start: f64,
    tail_max_sigma: f64,
    max_drift: f64,
}

/// One measured state, judged.
#[derive(Clone, Copy, Debug)]
pub struct Judged {
    /// The state's trace row: sigma, no command yet (u NaN, no iterations).
    pub row: Row,
    /// The state is outside the models' range (`within_bounds`): the run has failed.
    pub diverged: bool,
}

impl PeriodJudge {
    pub fn new(scenario: &Scenario) -> Self {
        PeriodJudge {
            servo: scenario.servo(),
            l: scenario.sizes().l,
            tail_start: scenario.horizon * (1.0 - TAIL_FRACTION),
            tail_max_sigma: 0.0,
            max_drift: 0.0,
        }
    }

    /// Judges the state `m`, measured when the plant's constraint drift was `drift`.
    pub fn judge(&mut self, m: &Measurement, drift: f64) -> Judged {
        let sigma = self.servo.error(&m.q, m.t);
        self.max_drift = self.max_drift.max(drift);
        if m.t >= self.tail_start - 1e-12 {
            self.tail_max_sigma = self.tail_max_sigma.max(sigma.abs());
        }
        let row = Row {
            t: m.t,
            q: m.q,
            qd: m.qd,
            sigma,
            u: Inputs::repeat(self.l, f64::NAN),
            iterations: 0,
            residual: f64::NAN,
            condition: f64::NAN,
        };
        Judged {
            row,
            diverged: !within_bounds(&m.q, &m.qd),
        }
    }

    /// The largest |sigma| over the judged tail so far.
    pub fn tail_max_sigma(&self) -> f64 {
        self.tail_max_sigma
    }

    /// The largest constraint drift so far.
    pub fn max_drift(&self) -> f64 {
        self.max_drift
    }

    /// The run's letter, had it ended so.
    pub fn letter(&self, ending: Ending) -> Letter {
        classify(ending, self.tail_max_sigma)
    }
}

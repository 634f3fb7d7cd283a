//! The controller a scenario selects, for the scenario's model at its own size.

use ctc_shared::scenario::{Method, Scenario};
use ctc_shared::Servo;

use crate::backward_euler::BackwardEuler;
use crate::command::{Command, Controller, StepError};
use crate::one_step::OneStepMlm;
use crate::two_step::TwoStepMlm;

/// One of the three controllers, built from a scenario. Everything it needs
/// per step is allocated here, once.
// Inline on purpose: the controller lives on the loop's stack, no Box.
#[allow(clippy::large_enum_variant)]
pub enum AnyController {
    BackwardEuler(BackwardEuler),
    TwoStep(TwoStepMlm),
    OneStep(OneStepMlm),
}

impl AnyController {
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_servo(scenario, scenario.servo())
    }

    /// The scenario's controller with another servo constraint (a task the
    /// scenario format does not name, as the benchmarks use).
    pub fn with_servo(scenario: &Scenario, servo: Servo) -> Self {
        let model = scenario.model();
        let c = &scenario.controller;
        match c.method {
            Method::BackwardEuler => AnyController::BackwardEuler(BackwardEuler::new(
                model, servo, c.kp, c.kd, scenario.h, c.newton,
            )),
            Method::TwoStepMlm => {
                AnyController::TwoStep(TwoStepMlm::new(model, servo, c.kp, c.kd, c.rank_tolerance))
            }
            Method::OneStepMlm => AnyController::OneStep(OneStepMlm::new(
                model,
                servo,
                c.kp,
                c.kd,
                c.singular_condition,
            )),
        }
    }
}

/// What a controller carries from one step to the next: backward Euler's
/// warm start (u, lambda); the MLM methods carry nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct Carried {
    pub u: Vec<f64>,
    pub lambda: Vec<f64>,
}

impl AnyController {
    /// What the next step carries over (None: each step depends on its state alone).
    pub fn carried(&self) -> Option<Carried> {
        match self {
            AnyController::BackwardEuler(c) => {
                let (u, lambda) = c.warm_start();
                Some(Carried {
                    u: u.to_vec(),
                    lambda: lambda.to_vec(),
                })
            }
            AnyController::TwoStep(_) | AnyController::OneStep(_) => None,
        }
    }

    /// Restores what `carried` returned.
    pub fn restore(&mut self, carried: &Carried) {
        if let AnyController::BackwardEuler(c) = self {
            c.set_warm_start(&carried.u, &carried.lambda);
        }
    }
}

impl Controller for AnyController {
    #[inline]
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError> {
        match self {
            AnyController::BackwardEuler(c) => c.step(q, qd, t),
            AnyController::TwoStep(c) => c.step(q, qd, t),
            AnyController::OneStep(c) => c.step(q, qd, t),
        }
    }

    fn reset(&mut self) {
        match self {
            AnyController::BackwardEuler(c) => c.reset(),
            AnyController::TwoStep(c) => c.reset(),
            AnyController::OneStep(c) => c.reset(),
        }
    }
}

//! The simulated plant: integrates the scenario's plant model (the model,
//! or its `[plant.model]` overrides) with u held over each control period
//! and reports the measured state in the model's descriptor coordinates,
//! as sensors would.

use ctc_shared::scenario::Scenario;
use ctc_shared::{Coordinates, Sizes};

use crate::integrator::Integrator;
use crate::period_map::PeriodMap;
use crate::small::SmallPeriod;

/// Descriptor state as measured: (q, q') at time t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    pub t: f64,
    pub q: Coordinates,
    pub qd: Coordinates,
}

/// Further projections of a starting state still off its manifold by more than `START_DRIFT`.
const START_PROJECTIONS: usize = 16;
const START_DRIFT: f64 = 1e-12;
/// Above this drift after a period of the affine map, the state is projected.
const MAP_DRIFT: f64 = 1e-12;

pub struct Simulator {
    integrator: Integrator,
    q: Vec<f64>,
    qd: Vec<f64>,
    /// Time as step count times h, so that it never drifts.
    step: u64,
    h: f64,
    substeps: u32,
    /// max(|phi|, |phi_q q'|) after the last period.
    drift: f64,
    /// The period as one affine map, for a model whose equations are affine.
    period_map: Option<PeriodMap>,
    /// Otherwise the period compiled for a small model's sizes, where it applies.
    small: Option<Box<dyn SmallPeriod>>,
}

impl Simulator {
    /// The plant of a scenario, at the scenario's initial state.
    pub fn new(scenario: &Scenario) -> Self {
        Self::build(scenario, true)
    }

    /// The plant of a scenario with every period by the general path (no
    /// period compiled for the model's sizes): what the fast path is
    /// compared with. The affine map of a linear model is kept.
    pub fn general(scenario: &Scenario) -> Self {
        Self::build(scenario, false)
    }

    /// Whether periods are taken by the path compiled for the model's sizes.
    pub fn has_small_path(&self) -> bool {
        self.small.is_some()
    }

    fn build(scenario: &Scenario, small_path: bool) -> Self {
        let mut integrator = Integrator::new(scenario.plant_equations());
        let n = integrator.sizes().n;
        let dt = scenario.h / scenario.plant_substeps as f64;
        let period_map = if integrator.is_affine() {
            PeriodMap::new(&mut integrator, dt, scenario.plant_substeps)
        } else {
            None
        };
        let small = if period_map.is_none() && small_path {
            integrator.small_period()
        } else {
            None
        };
        let mut sim = Simulator {
            integrator,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            step: 0,
            h: scenario.h,
            substeps: scenario.plant_substeps,
            drift: 0.0,
            period_map,
            small,
        };
        let (q, qd) = scenario.initial_state();
        sim.set_descriptor_state(&q, &qd);
        sim
    }

    pub fn sizes(&self) -> Sizes {
        self.integrator.sizes()
    }

    /// Puts the plant at a descriptor state (it is projected onto the constraints).
    pub fn set_descriptor_state(&mut self, q: &[f64], qd: &[f64]) {
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        self.integrator.project(&mut self.q, &mut self.qd);
        self.drift = self.integrator.drift(&self.q, &self.qd);
        // A state far from this model's manifold (one computed with other
        // parameters: a [plant.model] cable 100 times shorter) needs more
        // Newton steps than one projection takes; an ordinary start is
        // already there and is left as it is.
        for _ in 0..START_PROJECTIONS {
            if self.drift <= START_DRIFT || self.drift.is_nan() {
                break;
            }
            self.integrator.project(&mut self.q, &mut self.qd);
            self.drift = self.integrator.drift(&self.q, &self.qd);
        }
    }

    pub fn time(&self) -> f64 {
        self.step as f64 * self.h
    }

    /// The measured state.
    pub fn measure(&self) -> Measurement {
        let fixed = |v: &[f64]| Coordinates::from_slice(v).unwrap_or(Coordinates::zeros(0));
        Measurement {
            t: self.time(),
            q: fixed(&self.q),
            qd: fixed(&self.qd),
        }
    }

    /// Advances one control period with u held (zero-order hold).
    pub fn advance(&mut self, u: &[f64]) {
        if let Some(map) = self.period_map.as_mut() {
            map.advance(&mut self.q, &mut self.qd, u);
            self.drift = self.integrator.drift(&self.q, &self.qd);
            // The map's rounding grows with the state: a state far from the
            // origin (a diverging run) is put back onto the manifold.
            if self.drift > MAP_DRIFT {
                self.integrator.project(&mut self.q, &mut self.qd);
                self.drift = self.integrator.drift(&self.q, &self.qd);
            }
        } else if let Some(small) = self.small.as_mut() {
            let dt = self.h / self.substeps as f64;
            self.drift = small.period(
                &mut self.integrator,
                &mut self.q,
                &mut self.qd,
                u,
                dt,
                self.substeps,
            );
        } else {
            let dt = self.h / self.substeps as f64;
            for _ in 0..self.substeps {
                self.integrator.rk4_step(&mut self.q, &mut self.qd, u, dt);
            }
            self.drift = self.integrator.drift(&self.q, &self.qd);
        }
        self.step += 1;
    }

    /// max(|phi(q)|, |phi_q q'|) now: how far the state is from the constraint manifold.
    pub fn constraint_drift(&self) -> f64 {
        self.drift
    }

    /// 1/2 q'^T M q' now (a test adds the potential of its model).
    pub fn kinetic_energy(&mut self) -> f64 {
        self.integrator.kinetic_energy(&self.q, &self.qd)
    }

    /// The state (q, q').
    pub fn state(&self) -> (&[f64], &[f64]) {
        (&self.q, &self.qd)
    }
}

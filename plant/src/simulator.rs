//! The simulated plant: integrates the physical system with u held over each
//! control period and reports the measured state in the scenario's
//! descriptor coordinates, as sensors would.

use ctc_shared::benchmark::ChainCoordinates;
use ctc_shared::scenario::{ModelSpec, Scenario};
use ctc_shared::system::{L, N};
use ctc_shared::Vector;

use crate::integrator::rk4_step;
use crate::physics::{Chain, CraneRig, Physics};

#[derive(Clone, Copy, Debug)]
enum Rig {
    Chain(Chain, ChainCoordinates),
    Crane(CraneRig),
}

/// Descriptor state as measured: (q, q') at time t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    pub t: f64,
    pub q: Vector<N>,
    pub qd: Vector<N>,
}

#[derive(Clone, Debug)]
pub struct Simulator {
    rig: Rig,
    /// Physical positions and velocities.
    x: Vector<3>,
    v: Vector<3>,
    /// Time as step count times h, so that it never drifts.
    step: u64,
    h: f64,
    substeps: u32,
}

impl Simulator {
    /// The plant of a scenario, at the scenario's initial state.
    pub fn new(scenario: &Scenario) -> Self {
        let rig = match scenario.model {
            ModelSpec::Chain {
                params,
                coordinates,
            } => Rig::Chain(Chain(params), coordinates),
            ModelSpec::Crane { params } => Rig::Crane(CraneRig(params)),
        };
        let mut sim = Simulator {
            rig,
            x: Vector::zeros(),
            v: Vector::zeros(),
            step: 0,
            h: scenario.h,
            substeps: scenario.plant_substeps,
        };
        let (q, qd) = scenario.initial_state();
        sim.set_descriptor_state(&q, &qd);
        sim
    }

    /// Puts the plant at a descriptor state (it is projected onto the constraints).
    pub fn set_descriptor_state(&mut self, q: &Vector<N>, qd: &Vector<N>) {
        (self.x, self.v) = match self.rig {
            Rig::Chain(_, c) => (c.to_absolute(q), c.to_absolute(qd)),
            Rig::Crane(_) => (*q, *qd),
        };
        match &self.rig {
            Rig::Chain(p, _) => crate::integrator::project(p, &mut self.x, &mut self.v),
            Rig::Crane(p) => crate::integrator::project(p, &mut self.x, &mut self.v),
        }
    }

    pub fn time(&self) -> f64 {
        self.step as f64 * self.h
    }

    /// The measured state in the scenario's descriptor coordinates.
    pub fn measure(&self) -> Measurement {
        let (q, qd) = match self.rig {
            Rig::Chain(_, c) => (c.from_absolute(&self.x), c.from_absolute(&self.v)),
            Rig::Crane(_) => (self.x, self.v),
        };
        Measurement {
            t: self.time(),
            q,
            qd,
        }
    }

    /// Advances one control period with u held (zero-order hold).
    pub fn advance(&mut self, u: &Vector<L>) {
        let dt = self.h / self.substeps as f64;
        for _ in 0..self.substeps {
            match &self.rig {
                Rig::Chain(p, _) => rk4_step(p, &mut self.x, &mut self.v, u, dt),
                Rig::Crane(p) => rk4_step(p, &mut self.x, &mut self.v, u, dt),
            }
        }
        self.step += 1;
    }

    /// max(|G(x)|, |G_x v|): how far the state is from the constraint manifold.
    pub fn constraint_drift(&self) -> f64 {
        fn drift<Ph: Physics<3, 1, 1>>(p: &Ph, x: &Vector<3>, v: &Vector<3>) -> f64 {
            p.constraint(x)
                .amax()
                .max((p.constraint_jacobian(x) * v).amax())
        }
        match &self.rig {
            Rig::Chain(p, _) => drift(p, &self.x, &self.v),
            Rig::Crane(p) => drift(p, &self.x, &self.v),
        }
    }

    /// Total mechanical energy.
    pub fn energy(&self) -> f64 {
        match &self.rig {
            Rig::Chain(p, _) => p.energy(&self.x, &self.v),
            Rig::Crane(p) => p.energy(&self.x, &self.v),
        }
    }

    /// Physical state (x, v).
    pub fn physical_state(&self) -> (Vector<3>, Vector<3>) {
        (self.x, self.v)
    }
}

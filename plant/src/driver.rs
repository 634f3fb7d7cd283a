//! The plant side of the loop talks to a `PlantDriver`: read the sensors,
//! apply a command. The simulator is one driver; a hardware driver is
//! another implementation and nothing else changes.

use crate::{Measurement, Simulator};

pub trait PlantDriver {
    /// The measured descriptor state now.
    fn read_state(&mut self) -> Measurement;
    /// Applies u (l entries, held until the next call). For the simulator this advances one period.
    fn apply_command(&mut self, u: &[f64]);
    /// How far the physical state is from its constraints, when the driver knows (else 0).
    fn constraint_drift(&self) -> f64 {
        0.0
    }
}

/// The simulator as a driver.
pub struct SimulatedPlant(pub Simulator);

impl PlantDriver for SimulatedPlant {
    fn read_state(&mut self) -> Measurement {
        self.0.measure()
    }
    fn apply_command(&mut self, u: &[f64]) {
        self.0.advance(u);
    }
    fn constraint_drift(&self) -> f64 {
        self.0.constraint_drift()
    }
}

//! The plant: the physical system the controller acts on. The simulator has
//! its own formulation (Cartesian point masses, index-1 constrained
//! dynamics, RK4 sub-steps, projection) independent of the controllers'
//! descriptor models.

pub mod integrator;
pub mod physics;
pub mod simulator;

pub use simulator::{Measurement, Simulator};
pub mod driver;
pub mod serve;

//! `emslev-core`: the physics, control, integrators, linear analysis and monolithic simulator
//! of the emslev EMS levitation tool. Nodes and the front door are thin layers over this crate.
#![warn(missing_docs)]

pub mod analysis;
pub mod control;
pub mod integrate;
pub mod model;
pub mod params;
pub mod poly;
pub mod scenario;
pub mod sim;
pub mod study;

pub use scenario::{ConfigError, Feedback, ModelKind, Scenario};
#[cfg(test)]
mod thesis_tests;

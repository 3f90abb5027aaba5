//! `emslev-core`: the physics, control, integrators, linear analysis and monolithic simulator
//! of the emslev EMS levitation tool. Nodes and the front door are thin layers over this crate.
#![warn(missing_docs)]

pub mod analysis;
pub mod block;
pub mod codec;
pub mod control;
pub mod graph;
pub mod integrate;
pub mod latency;
pub mod log;
pub mod model;
pub mod msg;
pub mod node;
pub mod pacing;
pub mod params;
pub mod poly;
pub mod replay;
pub mod runner;
pub mod scenario;
pub mod sim;
pub mod study;
pub mod transport;

pub use scenario::{ConfigError, Feedback, ModelKind, Scenario};
#[cfg(test)]
mod thesis_tests;

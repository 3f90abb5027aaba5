//! `emslev-model`: the physics and its mathematics — parameters, scenario, the EMS model,
//! control law, integrators, polynomials, linear analysis and the reference simulator. No
//! IPC, record or command-line crate: a user who wants the physics alone takes this crate.
#![warn(missing_docs)]

pub mod actuator;
pub mod alignment;
pub mod alignment_response;
pub mod analysis;
pub mod body;
pub mod control;
pub mod coupled;
pub mod curve;
pub mod cycles;
pub mod delay;
pub mod guidance;
pub mod guideway;
pub mod integrate;
pub mod irregularity;
pub mod lateral_spans;
pub mod linalg;
pub mod model;
pub mod offset_magnet;
pub mod params;
pub mod poly;
pub mod riccati;
pub mod ride;
pub mod roll;
pub mod sampled;
pub mod scenario;
pub mod setup;
pub mod sim;
pub mod vehicle;
pub mod yaw;

pub use scenario::{ConfigError, Feedback, ModelKind, Scenario};

//! `emslev-cosim`: the co-simulation of the emslev EMS levitation tool — messages (declared
//! once), codec, the graph of blocks and its runners (processes, threads, tick engine,
//! replay), transports (in-process, iceoryx2), latency, the MCAP record, replay, and the
//! studies built on runs. The physics is `emslev-model`, re-exported here.
#![warn(missing_docs)]

#[cfg(feature = "zenoh")]
pub mod agent;
pub mod block;
pub mod codec;
pub mod credentials;
pub mod graph;
pub mod handshake;
pub mod latency;
pub mod launch_spec;
#[cfg(feature = "live")]
pub mod live;
pub mod lockstep;
pub mod log;
pub mod mcap_write;
pub mod models;
pub mod msg;
pub mod node;
pub mod pacing;
pub mod placement;
pub mod replay;
pub mod runner;
pub mod scenario;
pub mod sim;
pub mod study;
pub mod table;
pub mod transport;
pub mod tune;

pub use emslev_model::{
    actuator, alignment, alignment_response, analysis, control, coupled, curve, cycles, delay,
    guidance, guideway, integrate, irregularity, lateral_spans, model, offset_magnet, params, poly,
    roll, sampled, vehicle, yaw,
};
pub use scenario::{ConfigError, Feedback, ModelKind, Scenario};
#[cfg(test)]
#[allow(clippy::disallowed_macros)] // test output
mod thesis_tests;

//! The plant node: vehicle and magnet. Its step logic is `emslev_core::model::PlantStep`
//! (a Moore machine: outputs at tick k from the state at t_k, then advance holding u_k and
//! w_k); this crate wires it to a transport.
pub use emslev_core::model::{PlantStep, SensorSample};

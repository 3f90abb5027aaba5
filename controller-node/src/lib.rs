//! The controller node: PD/PID on the coil voltage. Its step logic is
//! `emslev_core::control::ControllerStep` (a Mealy machine u_k = f(y_k)); this crate wires it
//! to a transport.
pub use emslev_core::control::{ControllerStep, Pid, PidOutput};

//! The controller node: PD/PID on the coil voltage, the block `emslev_cosim::models::controller::ControllerBlock` (a Mealy block u_k = f(y_k)) run in lockstep by `emslev_cosim::runner::run_node` over any transport.

pub use emslev_cosim::models::controller::ControllerBlock;
/// Runs instance `index` of the graph (a controller) for the whole scenario.
pub use emslev_cosim::models::run_standard as run;

//! The current-loop node: the voltage that makes a levitation coil follow its controller's
//! current command, the block `emslev_cosim::models::current::CurrentBlock` (a Mealy block) run
//! in lockstep by `emslev_cosim::runner::run_node` over any transport.

pub use emslev_cosim::models::current::CurrentBlock;
/// Runs instance `index` of the graph (a current loop) for the whole scenario.
pub use emslev_cosim::models::run_standard as run;

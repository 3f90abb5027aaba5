//! The chopper node: what a levitation coil gets of its controller's command within the supply,
//! the block `emslev_cosim::models::chopper::ChopperBlock` (a Mealy block) run in lockstep by
//! `emslev_cosim::runner::run_node` over any transport.

pub use emslev_cosim::models::chopper::ChopperBlock;
/// Runs instance `index` of the graph (a chopper) for the whole scenario.
pub use emslev_cosim::models::run_standard as run;

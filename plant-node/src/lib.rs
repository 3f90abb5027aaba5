//! The plant node: vehicle and magnet, the block `emslev_cosim::models::thesis::blocks::PlantBlock` (a Moore block) run in lockstep by `emslev_cosim::runner::run_node` over any transport.

pub use emslev_cosim::models::thesis::blocks::PlantBlock;
/// Runs instance `index` of the graph (a plant) for the whole scenario.
pub use emslev_cosim::runner::run_standard as run;

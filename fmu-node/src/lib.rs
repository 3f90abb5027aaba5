//! The FMU node: one co-simulation FMU instance, the block `emslev_fmu::FmuBlock`, run in lockstep by `emslev_cosim::runner::run_node` over any transport.

/// Runs instance `index` of the graph (an FMU block) for the whole scenario.
pub use emslev_cosim::models::run_standard as run;
pub use emslev_fmu::FmuBlock;

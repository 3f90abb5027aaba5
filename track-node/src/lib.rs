//! The track node: the rail's first bending mode, the block `emslev_cosim::models::thesis::blocks::TrackBlock` (a Moore block) run in lockstep by `emslev_cosim::runner::run_node` over any transport.

/// Runs instance `index` of the graph (a track) for the whole scenario.
pub use emslev_cosim::models::run_standard as run;
pub use emslev_cosim::models::thesis::blocks::TrackBlock;

//! The plant node: vehicle and magnet, the block `emslev_core::block::PlantBlock` (a Moore block) run in lockstep by `emslev_core::runner::run_node` over any transport.

use emslev_core::graph::Graph;
use emslev_core::node::{NodeError, NodeOptions, NodeReport};
use emslev_core::runner::{run_node, Clock};
use emslev_core::transport::Transport;
use emslev_core::Scenario;

pub use emslev_core::block::PlantBlock;

/// Runs instance `index` of the graph (a plant) for the whole scenario.
pub fn run<T: Transport>(
    t: &T,
    s: &Scenario,
    g: &Graph,
    index: usize,
    o: &NodeOptions,
) -> Result<NodeReport, NodeError> {
    let block = Box::new(PlantBlock::new(&g.blocks[index], s));
    run_node(t, g, index, block, Clock::of(s), o)
}

//! The plant node: vehicle and magnet, the block `emslev_cosim::block::PlantBlock` (a Moore block) run in lockstep by `emslev_cosim::runner::run_node` over any transport.

use emslev_cosim::graph::Graph;
use emslev_cosim::node::{NodeError, NodeOptions, NodeReport};
use emslev_cosim::runner::{run_node, Clock};
use emslev_cosim::transport::Transport;
use emslev_cosim::Scenario;

pub use emslev_cosim::block::PlantBlock;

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

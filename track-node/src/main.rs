//! `track-node`: the flexible rail as a process of an emslev run.

use clap::Parser;

/// Track node of an emslev co-simulation (SDOF beam, coupled model only). Subscribes to
/// /plant/force, publishes /track/deflection. Start it with the same scenario and run id as the
/// others.
#[derive(Debug, Parser)]
#[command(name = "track-node", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
}

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = Cli::parse();
    std::process::exit(emslev_cosim::node::node_main(
        Some("track"),
        &cli.node,
        emslev_cosim::node::StandardBody,
    ));
}

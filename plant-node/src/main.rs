//! `plant-node`: the vehicle and magnet as a process of an emslev run.

use clap::Parser;

/// Plant node of an emslev co-simulation (vehicle + magnet). Publishes /plant/sensor,
/// /plant/force, /plant/state and /events; subscribes to /controller/voltage and, for the
/// coupled model, /track/deflection. Start it with the same scenario and run id as the others.
#[derive(Debug, Parser)]
#[command(name = "plant-node", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
}

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = Cli::parse();
    std::process::exit(emslev_cosim::node::node_main(
        Some("plant"),
        &cli.node,
        emslev_cosim::node::StandardBody,
    ));
}

//! `chopper-node`: the chopper on one levitation coil as a process of an emslev run.

use clap::Parser;

/// Chopper node of an emslev co-simulation: what coil j gets of its controller's command
/// within the scenario's `[actuator]` supply. Subscribes to /magnet/j/command and
/// /magnet/j/sensor, publishes /magnet/j/voltage. Start it with the same scenario, run id and
/// instance (`--instance chopper/j`) as the others.
#[derive(Debug, Parser)]
#[command(name = "chopper-node", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
}

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = Cli::parse();
    std::process::exit(emslev_cosim::node::node_main(
        Some("chopper"),
        &cli.node,
        emslev_cosim::node::StandardBody,
    ));
}

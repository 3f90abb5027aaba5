//! `controller-node`: the voltage controller as a process of an emslev run.

use clap::Parser;

/// Controller node of an emslev co-simulation (PD/PID on the coil voltage). Subscribes to
/// /plant/sensor, publishes /controller/voltage. Start it with the same scenario and run id as
/// the others.
#[derive(Debug, Parser)]
#[command(name = "controller-node", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
}

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = Cli::parse();
    std::process::exit(emslev_cosim::node::node_main(
        Some("controller"),
        &cli.node,
        emslev_cosim::node::StandardBody,
    ));
}

//! `current-node`: the inner current loop of one levitation coil as a process of an emslev run.

use clap::Parser;

/// Current-loop node of an emslev co-simulation: the voltage that makes coil j follow its
/// controller's current command (`[actuator] current_kp_v_per_a`). Subscribes to
/// /magnet/j/current_command and /magnet/j/sensor, publishes /magnet/j/command (with a
/// chopper) or /magnet/j/voltage. Start it with the same scenario, run id and instance
/// (`--instance current/j`) as the others.
#[derive(Debug, Parser)]
#[command(name = "current-node", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
}

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = Cli::parse();
    std::process::exit(emslev_cosim::node::node_main(
        Some("current"),
        &cli.node,
        emslev_cosim::node::StandardBody,
    ));
}

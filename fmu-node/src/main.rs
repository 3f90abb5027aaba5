//! `fmu-node`: a co-simulation FMU block (`[blocks."NAME"]` with `fmu = …`) as a process of an
//! emslev run.

use clap::Parser;

/// FMU node of an emslev co-simulation: one FMU instance of the scenario's `[blocks."NAME"]`
/// (`--instance NAME`), its inputs and outputs the topics the entry maps. Start it with the same
/// scenario and run id as the others.
#[derive(Debug, Parser)]
#[command(name = "fmu-node", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
}

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = Cli::parse();
    std::process::exit(emslev_cosim::node::node_main(
        Some("fmu"),
        &cli.node,
        emslev_cosim::node::StandardBody,
    ));
}

//! `recorder`: writes every sample of an emslev run to MCAP.

use clap::Parser;
use std::path::PathBuf;

/// Recorder node of an emslev co-simulation: subscribes to every channel of the scenario's
/// graph (for the thesis's models /track/deflection, /plant/sensor, /plant/force, /events,
/// /plant/state, /controller/voltage) and writes them, losslessly, to an MCAP file (open it in
/// Foxglove; `cdr` channels decode there and in ROS 2 tools).
#[derive(Debug, Parser)]
#[command(name = "recorder", version)]
struct Cli {
    #[command(flatten)]
    node: emslev_cosim::node::NodeArgs,
    /// Output MCAP file.
    #[arg(long, value_name = "FILE", default_value = "run.mcap")]
    out: PathBuf,
    /// Payload encoding: cdr (ros2msg schemas; Foxglove, ROS 2, mcap-ros2-support) or bincode.
    #[arg(long, default_value = "cdr")]
    encoding: emslev_cosim::codec::Encoding,
    /// Chunk compression: lz4 (the least cost to the lockstep nodes: 0.73× their rate without
    /// a recorder vs 0.64× for zstd, coupled), zstd (files ~35 % smaller) or none (files ~3×
    /// the lz4 size, no faster).
    #[arg(long, default_value = "lz4")]
    compression: emslev_cosim::log::Compression,
    /// File to attach as `scenario.toml` (default: the --scenario file).
    #[arg(long, value_name = "FILE")]
    attach: Option<PathBuf>,
    /// The private file to write until the record is complete, then renamed to --out
    /// (`emslev run` makes it; by default one is made beside --out).
    #[arg(long, value_name = "FILE")]
    part: Option<PathBuf>,
    /// Simulated time per MCAP chunk [s]: a killed recorder loses at most this much.
    #[arg(long, default_value_t = 0.1)]
    chunk_s: f64,
    /// Also serve the run live to Foxglove (WebSocket protocol) on this address: same topics,
    /// schemas and encoding as the record, decimated to --live-rate-hz, simulated time as the
    /// clock. A port alone means loopback; 0 picks a free port.
    #[arg(long, value_name = "ADDR")]
    live: Option<String>,
    /// Live view: samples per channel per second of simulated time (the record stays complete).
    #[arg(long, default_value_t = emslev_cosim::live::DEFAULT_RATE_HZ, value_name = "HZ")]
    live_rate_hz: f64,
}

fn main() {
    let cli = Cli::parse();
    if !(cli.chunk_s.is_finite() && cli.chunk_s > 0.0) {
        eprintln!("error: --chunk-s = {}: must be positive", cli.chunk_s);
        std::process::exit(emslev_cosim::node::exit::USAGE);
    }
    let live = match cli.live.as_deref().map(emslev_cosim::live::parse_addr) {
        None => None,
        Some(Err(e)) => {
            eprintln!("error: --live: {e}");
            std::process::exit(emslev_cosim::node::exit::USAGE);
        }
        Some(Ok(addr)) => {
            if let Err(e) = emslev_cosim::live::check_rate(cli.live_rate_hz) {
                eprintln!("error: --live-rate-hz: {e}");
                std::process::exit(emslev_cosim::node::exit::USAGE);
            }
            // Started by `emslev run`, which has said it.
            let warn = cli.node.launcher_pid.is_none();
            if let Some(w) = emslev_cosim::live::exposure_warning(&addr).filter(|_| warn) {
                eprintln!("recorder: {w}");
            }
            Some(emslev_cosim::live::LiveOptions {
                addr,
                rate_hz: cli.live_rate_hz,
            })
        }
    };
    if let Err(e) = emslev_cosim::outfile::check(&cli.out, &[]) {
        eprintln!("error: {e}");
        std::process::exit(emslev_cosim::node::exit::USAGE);
    }
    let part = match cli.part.clone() {
        Some(p) => p,
        None => match emslev_cosim::outfile::create_part(&cli.out) {
            Ok(p) => p,
            Err(e) => {
                eprintln!(
                    "error: --out {}: cannot create a file beside it: {}",
                    cli.out.display(),
                    emslev_cosim::log::io_text(&e)
                );
                std::process::exit(emslev_cosim::node::exit::USAGE);
            }
        },
    };
    let ro = recorder::RecorderOptions {
        out: cli.out.clone(),
        part: Some(part.clone()),
        encoding: cli.encoding,
        compression: cli.compression,
        chunk_s: cli.chunk_s,
        run_id: cli.node.run_id.clone(),
        scenario_text: recorder::scenario_text(
            cli.attach.as_deref().or(cli.node.scenario.as_deref()),
        ),
        live,
    };
    let code = emslev_cosim::node::node_main(None, &cli.node, recorder::Body(&ro));
    // A record left unfinished by an error (a full disk): what reached the disk is kept
    // under its name, readable to its last chunk; an empty one is removed.
    if let Err(e) = emslev_cosim::outfile::settle_part(&part, &cli.out) {
        eprintln!("error: the partial record stays at {}: {e}", part.display());
    }
    std::process::exit(code);
}

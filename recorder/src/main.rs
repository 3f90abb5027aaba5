//! `recorder`: writes every sample of an emslev run to MCAP.

use clap::Parser;
use emslev_sys::errln;
use recorder::Cli;

fn main() {
    emslev_sys::proc::init();
    let cli = Cli::parse();
    if !(cli.chunk_s.is_finite() && cli.chunk_s > 0.0) {
        errln!("error: --chunk-s = {}: must be positive", cli.chunk_s);
        std::process::exit(emslev_cosim::node::exit::USAGE);
    }
    let live = match cli.live.as_deref().map(emslev_cosim::live::parse_addr) {
        None => None,
        Some(Err(e)) => {
            errln!("error: --live: {e}");
            std::process::exit(emslev_cosim::node::exit::USAGE);
        }
        Some(Ok(addr)) => {
            if let Err(e) = emslev_cosim::live::check_rate(cli.live_rate_hz) {
                errln!("error: --live-rate-hz: {e}");
                std::process::exit(emslev_cosim::node::exit::USAGE);
            }
            // Started by `emslev run`, which has said it.
            let warn = cli.node.launcher_pid.is_none();
            if let Some(w) = emslev_cosim::live::exposure_warning(&addr).filter(|_| warn) {
                errln!("recorder: {w}");
            }
            Some(emslev_cosim::live::LiveOptions {
                addr,
                rate_hz: cli.live_rate_hz,
            })
        }
    };
    // The scenario and the attachment are inputs: the record may not replace either.
    for p in [cli.node.scenario.as_deref(), cli.attach.as_deref()]
        .into_iter()
        .flatten()
    {
        emslev_sys::read::declare_input(p);
    }
    let scenario_text =
        match recorder::scenario_text(cli.attach.as_deref().or(cli.node.scenario.as_deref())) {
            Ok(t) => t,
            Err(e) => {
                errln!("error: {e}");
                std::process::exit(emslev_cosim::node::exit::USAGE);
            }
        };
    // Started by hand: the record's part is made here, checked like every output. Started by
    // `emslev run`: the launcher made it (and settles it); the recorder adopts it.
    let own = match &cli.part {
        Some(_) => None,
        None => match emslev_sys::Output::create_record(&cli.out, "--out") {
            Ok((_, pending)) => Some(pending),
            Err(e) => {
                errln!("error: {e}");
                std::process::exit(emslev_cosim::node::exit::USAGE);
            }
        },
    };
    let part = cli
        .part
        .clone()
        .or_else(|| own.as_ref().map(|p| p.part_path()));
    let ro = recorder::RecorderOptions {
        out: cli.out.0.clone(),
        part,
        encoding: cli.encoding,
        compression: cli.compression,
        chunk_s: cli.chunk_s,
        run_id: cli.node.run_id.clone(),
        scenario_text,
        live,
    };
    let code = emslev_cosim::node::node_main(None, &cli.node, recorder::Body(&ro));
    // A record left unfinished by an error the recorder did not see through (a panic): what
    // reached the disk is kept under its name, readable to its last chunk; an empty one is
    // removed.
    if let Some(p) = own {
        if let Err(e) = p.settle() {
            errln!(
                "error: the partial record stays beside {}: {e}",
                cli.out.display()
            );
        }
    }
    std::process::exit(code);
}

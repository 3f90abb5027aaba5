//! `emslev`: parses the command line and hands over to the launch library.

use clap::Parser;

fn main() {
    emslev_sys::proc::init();
    emslev_fmu::register();
    let cli = emslev_launch::Cli::parse();
    match emslev_launch::run(cli) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            std::process::exit(emslev_launch::exit_code(&e));
        }
    }
}

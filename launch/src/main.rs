//! `emslev`: parses the command line and hands over to the launch library.

use clap::Parser;

fn main() {
    let cli = emslev_launch::Cli::parse();
    if let Err(e) = emslev_launch::run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(emslev_launch::exit_code(&e));
    }
}

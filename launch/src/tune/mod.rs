//! `emslev tune`: gain tuning — of the thesis's standing loop ([`standing`], thesis §10.2),
//! or of a guideway vehicle at speed ([`speed`], `--speeds`).

mod args;
mod speed;
mod standing;

pub use args::TuneArgs;

/// Runs `emslev tune`: at speed with `--speeds`, else the standing loop.
pub fn run(a: TuneArgs) -> anyhow::Result<()> {
    if a.speeds.is_empty() {
        standing::run(a)
    } else {
        speed::run(a)
    }
}

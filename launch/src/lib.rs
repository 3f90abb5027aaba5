//! The `emslev` front door: argument parsing, progress and output formatting over
//! `emslev-cosim`. What a command computes lives in the core library.

// outln!, out!, errln!, err!: output that never panics on a closed stdout or stderr.
#[macro_use]
extern crate emslev_sys;

pub mod agent;
pub mod analyze;
pub mod clean;
pub mod design;
pub mod export;
pub mod plot;
pub mod replay;
pub mod reproduce;
pub mod republish;
pub mod run;
pub mod simulate;
pub mod study;
mod tracks;
pub mod tune;

pub use analyze::Analyze;
pub use replay::Replay;
pub use simulate::{summary_text, EngineArg, SimulateArgs};
pub use study::Study;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use emslev_cosim::{ConfigError, Scenario};
use emslev_sys::{InFile, OutFile};
use serde_json::Value;

/// Electromagnetic-suspension (EMS) levitation of a Hyperloop vehicle: analysis and simulation
/// of the magnet, vehicle and flexible track under PD/PID voltage control.
#[derive(Debug, Parser)]
#[command(name = "emslev", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Linear analysis at the fixed point: equilibrium, eigenvalues, stability, delay, Hopf.
    Analyze {
        /// Which analysis.
        #[command(subcommand)]
        what: Analyze,
    },
    /// Run a scenario in one process (reference integrator or the co-simulation's tick).
    Simulate(SimulateArgs),
    /// The co-simulation: plant, track, controller and recorder as processes over iceoryx2
    /// shared memory, in lockstep at the scenario's tick; records MCAP, prints the summary.
    Run(run::RunArgs),
    /// Studies built on co-simulation runs: the critical delay.
    Study {
        /// Which study.
        #[command(subcommand)]
        what: Study,
    },
    /// Gain tuning (thesis §10.2): the K_p, K_d (K_i) that minimise an objective over a set
    /// of initial disturbances subject to delay-margin, stability-distance, voltage and
    /// held-from-every-start constraints (COBYLA), beside the scenario's gains, checked in the
    /// fixed-tick engine.
    Tune(tune::TuneArgs),
    /// Controllers computed from the model: `design lqr` (state feedback with an observer).
    Design {
        /// What to design.
        #[command(subcommand)]
        what: design::Design,
    },
    /// A block of a scenario's graph as an FMI 3.0 / 2.0 co-simulation FMU for other tools:
    /// `export fmu SCENARIO --block plant --out plant.fmu`.
    Export {
        /// What to export.
        #[command(subcommand)]
        what: export::Export,
    },
    /// Regenerate every quantitative result of a source: `reproduce thesis --out DIR` writes
    /// a Markdown report (thesis value, emslev value, difference, command, verdict per item)
    /// and its figures; exits 1 if a row's verdict regresses.
    Reproduce {
        /// Which source.
        #[command(subcommand)]
        what: reproduce::Reproduce,
    },
    /// Replay recorded MCAP runs: summary, recover, export, drive one node, re-simulate.
    Replay {
        /// Which verb.
        #[command(subcommand)]
        what: Replay,
    },
    /// Draw a recorded run: gap, current, voltage, force, beam deflection against time with
    /// the equilibrium marked, and the phase portrait gap vs gap rate.
    Plot {
        /// Recorded MCAP file.
        mcap: InFile,
        /// Output PNG.
        #[arg(long, value_name = "FILE", default_value = "run.png")]
        out: OutFile,
    },
    /// On a host of a placed run: start the node processes `[placement]` puts on this host
    /// when an authenticated `emslev run` asks (node binaries only, a validated scenario),
    /// stream their output, stop them when the launcher goes.
    Agent(agent::AgentArgs),
    /// Remove what a run left in /dev/shm and iceoryx2's directories (for nodes started by
    /// hand; `emslev run` cleans up by itself). Refuses while a node of the run is alive.
    Clean {
        /// The run id given to the nodes.
        #[arg(long, value_name = "ID")]
        run_id: String,
    },
}

/// The scenario and its overrides, common to every command.
#[derive(Debug, Clone, Args)]
pub struct ScenarioArgs {
    /// Scenario TOML file; without one, the thesis defaults (rigid rail, K_p 20000, K_d 28000).
    #[arg(value_name = "SCENARIO")]
    pub scenario: Option<InFile>,
    /// Override one scenario value, validated like the file (repeatable), e.g.
    /// `--set vehicle.mass_kg=12000 --set model.kind=coupled`.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub set: Vec<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

impl ScenarioArgs {
    /// Loads and validates the scenario.
    pub fn load(&self) -> Result<Scenario, ConfigError> {
        emslev_cosim::models::load_scenario(self.scenario.as_deref(), &self.set)
    }

    /// Loads and validates the scenario, with the graph its check built.
    pub fn load_with_graph(&self) -> Result<(Scenario, emslev_cosim::graph::Graph), ConfigError> {
        emslev_cosim::models::load(self.scenario.as_deref(), &self.set)
    }
}

/// Input the user must fix: reported in one line, exit status 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

pub(crate) fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(UsageError(e.to_string()))
}

/// A file that cannot be read or written as asked: a refusal is input to fix (exit 2), a
/// failed read or write (a full disk) exit 1.
pub(crate) fn file_err(e: emslev_sys::FileError) -> anyhow::Error {
    if e.refused {
        usage(e)
    } else {
        anyhow::Error::new(e)
    }
}

/// Opens an output given on the command line, before the work starts (so a path that cannot
/// be written is refused at once, exit 2); `what` names the option.
pub(crate) fn create_out(p: Option<&OutFile>, what: &str) -> Result<Option<emslev_sys::Output>> {
    p.map(|p| p.create(what)).transpose().map_err(file_err)
}

/// Exit status for an error: 2 for bad input, 1 otherwise.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    if e.downcast_ref::<UsageError>().is_some() {
        2
    } else {
        1
    }
}

/// Runs a parsed command line; returns the exit code.
pub fn run(cli: Cli) -> Result<i32> {
    match cli.command {
        Command::Analyze { what } => analyze::analyze(what).map(|_| 0),
        Command::Simulate(a) => simulate::simulate(a).map(|_| 0),
        Command::Run(a) => run::run(a),
        Command::Agent(a) => agent::agent(a),
        Command::Clean { run_id } => clean::clean(&run_id).map(|_| 0),
        Command::Study { what } => study::study(what).map(|_| 0),
        Command::Replay { what } => replay::replay(what),
        Command::Tune(a) => tune::run(a).map(|_| 0),
        Command::Design { what } => design::design(what).map(|_| 0),
        Command::Export { what } => export::export(what).map(|_| 0),
        Command::Reproduce { what } => reproduce::run(what),
        Command::Plot { mcap, out } => plot::command(&mcap, &out).map(|_| 0),
    }
}

pub(crate) fn print(json_mode: bool, v: &Value, text: impl FnOnce() -> String) -> Result<()> {
    if json_mode {
        outln!("{}", serde_json::to_string_pretty(v)?);
    } else {
        out!("{}", text());
    }
    Ok(())
}

pub(crate) fn load(s: &ScenarioArgs) -> Result<Scenario> {
    s.load().map_err(usage)
}

/// Loads a scenario for a command that analyses the model's own equations (linearisation,
/// tuning, design): a scenario whose `[blocks]` put an FMU in place of a block of the model is
/// refused by key, since the analysis would be of the block the FMU replaced.
pub(crate) fn load_model(s: &ScenarioArgs, command: &str) -> Result<Scenario> {
    let sc = load(s)?;
    refuse_replaced(&sc, command)?;
    Ok(sc)
}

fn refuse_replaced(sc: &Scenario, command: &str) -> Result<()> {
    if let Some(name) = emslev_cosim::models::fmu::replacing(sc).first() {
        return Err(usage(format!(
            "blocks.{name}: {command} analyses the model's own {name} block, which this scenario replaces with an FMU; run it with `emslev simulate --engine tick`, `emslev run` or a study"
        )));
    }
    Ok(())
}

/// Loads a scenario for a command built on the thesis's one-magnet model; the guideway model
/// (several magnets, a modal track) is refused by name with the commands that take it.
pub(crate) fn load_thesis(s: &ScenarioArgs, command: &str) -> Result<Scenario> {
    let sc = load(s)?;
    if command.starts_with("analyze") || command.starts_with("tune") {
        refuse_replaced(&sc, command)?;
    }
    if !sc.model.kind.is_thesis() {
        let other = if sc.model.kind == emslev_cosim::ModelKind::Guideway {
            "`emslev simulate --engine tick`, `emslev run`, `emslev study speed` or `emslev analyze guideway`"
        } else {
            "`emslev simulate --engine tick` or `emslev run`"
        };
        return Err(usage(format!(
            "{command} works on the thesis's models (rigid-fixed-current, rigid, coupled); for model.kind = \"{}\" use {other}",
            sc.model.kind.name()
        )));
    }
    Ok(sc)
}

//! The `emslev` front door: argument parsing, progress and output formatting over
//! `emslev-core`. What a command computes lives in the core library.

pub mod plot;
pub mod run;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use emslev_core::analysis::{self, Gains, GridRange, Interval, Linear};
use emslev_core::model::Model;
use emslev_core::sim::{self, Engine, SimOptions, Summary};
use emslev_core::{ConfigError, Scenario};
use serde_json::{json, Value};
use std::path::PathBuf;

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
        mcap: PathBuf,
        /// Output PNG.
        #[arg(long, value_name = "FILE", default_value = "run.png")]
        out: PathBuf,
    },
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
    pub scenario: Option<PathBuf>,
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
        Scenario::load(self.scenario.as_deref(), &self.set)
    }
}

/// `emslev analyze …`
#[derive(Debug, Subcommand)]
pub enum Analyze {
    /// The fixed point: gap, current, voltage, beam deflection, vehicle position.
    Equilibrium(ScenarioArgs),
    /// Eigenvalues of the loop linearised at the fixed point, at the scenario's gains.
    Eigen {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Open loop: the voltage held at u₀ (gains ignored).
        #[arg(long)]
        open_loop: bool,
    },
    /// The exact stable K_p interval at a K_d (Routh–Hurwitz/Liénard–Chipart, checked by
    /// eigenvalues).
    Stability {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// K_d of the line [V·s/m] (default: the scenario's).
        #[arg(long)]
        kd: Option<f64>,
    },
    /// Stability over a K_p–K_d grid with the exact boundaries and Hopf markers.
    StabilityMap {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// K_p grid START:END:N.
        #[arg(long, value_name = "A:B:N", default_value = "0:120000:121")]
        kp: GridRange,
        /// K_d grid START:END:N.
        #[arg(long, value_name = "A:B:N", default_value = "0:100000:101")]
        kd: GridRange,
        /// Number of K_d lines on which the boundary is computed exactly (default: the K_d
        /// grid's N, at least 200).
        #[arg(long)]
        lines: Option<usize>,
        /// Write the grid as CSV (kp, kd, stable, spectral_abscissa).
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// Write the map as PNG.
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
    },
    /// Exact delay margin of the linearised loop with the delay on the controller output,
    /// beside the chapter-9 Taylor approximation.
    DelayMargin(ScenarioArgs),
    /// The Hopf point on a K_d line and the limit cycle just past it (nonlinear simulation).
    Hopf {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// K_d of the line [V·s/m] (default: the scenario's).
        #[arg(long)]
        kd: Option<f64>,
        /// Simulate at K_p = K_p,Hopf · (1 + PAST).
        #[arg(long, default_value_t = 0.01)]
        past: f64,
        /// Longest simulated time [s].
        #[arg(long, default_value_t = 2000.0)]
        max_duration_s: f64,
    },
}

/// `emslev study …`
#[derive(Debug, Subcommand)]
pub enum Study {
    /// Critical injected latency by bisection over co-simulation runs (tick engine, the
    /// co-simulation's exact semantics), each judged by the growth of its gap oscillation;
    /// compared with the exact delay margin of the linearised loop.
    Delay {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Which link gets the delay: actuator, sensor or both.
        #[arg(long, default_value = "actuator")]
        link: emslev_core::study::DelayLink,
        /// Simulated time per run [s] (growth rates near the margin are small).
        #[arg(long, default_value_t = 30.0)]
        duration_s: f64,
        /// Draw growth rate against delay with the margins marked.
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
    },
    /// The coupled model's vehicle–track interplay from a run: gap vs vehicle displacement vs
    /// beam deflection, force on the beam, dominant frequencies (FFT), and the difference
    /// from the same gains on a rigid track.
    Interaction {
        /// Scenario (run as coupled and as rigid).
        #[command(flatten)]
        s: ScenarioArgs,
        /// Sample interval of the analysed signals [s].
        #[arg(long, default_value_t = 1e-3)]
        sample_s: f64,
        /// Draw the time series.
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
    },
    /// Region of initial conditions (gap, gap rate) from which the vehicle is caught and held
    /// (thesis Fig. 6.27/6.28/7.3), computed in parallel in-process.
    Basin {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Initial gaps START:END:N [m].
        #[arg(long, value_name = "A:B:N", default_value = "0.003:0.035:33")]
        gap: GridRange,
        /// Initial gap rates START:END:N [m/s] (negative start: --gap-rate=-1.2:1.2:25).
        #[arg(
            long,
            value_name = "A:B:N",
            default_value = "-1.2:1.2:25",
            allow_hyphen_values = true
        )]
        gap_rate: GridRange,
        /// Solver.
        #[arg(long, value_enum, default_value_t = EngineArg::Reference)]
        engine: EngineArg,
        /// Draw the map with its outer boundary.
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
    },
    /// Batch runs over a grid of any scenario keys; one CSV row of metrics per point.
    /// Resumable (points already in the CSV are skipped) and shardable for a batch scheduler.
    Sweep {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// An axis KEY=START:END:N (repeatable), e.g. --grid controller.kp=17000:24000:20.
        #[arg(long, value_name = "KEY=A:B:N", required = true)]
        grid: Vec<emslev_core::study::SweepAxis>,
        /// CSV file (appended to; existing points are skipped).
        #[arg(long, value_name = "FILE")]
        csv: PathBuf,
        /// Run only the points with index % N == I.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Solver.
        #[arg(long, value_enum, default_value_t = EngineArg::Reference)]
        engine: EngineArg,
    },
}

/// `emslev replay …`
#[derive(Debug, Subcommand)]
pub enum Replay {
    /// Channels, counts, duration, scenario, latency plan, events, metrics; also for a file
    /// cut short by a crash (reports what it recovered).
    Summary {
        /// Recorded MCAP file.
        mcap: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Publish the recorded samples on iceoryx2 under a new run id at the recorded cadence
    /// (times --speed), or as fast as possible (--max), for an external process to consume.
    Republish {
        /// Recorded MCAP file.
        mcap: PathBuf,
        /// Run id to publish under (default: a fresh one, printed).
        #[arg(long, value_name = "ID")]
        run_id: Option<String>,
        /// Multiple of the recorded cadence.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// As fast as the subscribers take the samples (a full 8192-sample queue holds the
        /// publisher back).
        #[arg(long)]
        max: bool,
        /// Wait for this many subscribers on /plant/state before the first sample.
        #[arg(long, default_value_t = 0)]
        wait_subscribers: usize,
        /// After the last sample, wait up to this long for the subscribers to leave (samples
        /// not yet taken are lost when the publisher goes away).
        #[arg(long, value_name = "S", default_value_t = 10.0)]
        linger_s: f64,
    },
    /// Rewrite a file cut short by a crash as a valid MCAP.
    Recover {
        /// Damaged file.
        input: PathBuf,
        /// New file.
        output: PathBuf,
    },
    /// The plant trajectory as CSV (t, z, ż, w, ẇ, i, u, gap, force per tick).
    Export {
        /// Recorded MCAP file.
        mcap: PathBuf,
        /// CSV file.
        #[arg(long, value_name = "FILE")]
        csv: PathBuf,
    },
    /// Run one node open loop on its recorded inputs and compare its outputs with the
    /// recorded ones (bit for bit with the recorded settings).
    Drive {
        /// Recorded MCAP file.
        mcap: PathBuf,
        /// The node to re-run: an instance name of the record's graph, or a type with one
        /// instance (plant, controller, track).
        #[arg(long, value_name = "NODE")]
        node: String,
        /// Override the recorded scenario (e.g. --set controller.kp=21000).
        #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
        set: Vec<String>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Re-run the whole scenario from the file's metadata (all nodes, in-process) and confirm
    /// the new run is identical, or name the first tick and channel that differ.
    Resim {
        /// Recorded MCAP file.
        mcap: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Engine names on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EngineArg {
    /// Adaptive Dormand–Prince 5(4), continuous controller.
    Reference,
    /// Fixed tick, zero-order holds, the nodes' step logic, no IPC.
    Tick,
}

/// `emslev simulate`
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario.
    #[command(flatten)]
    pub s: ScenarioArgs,
    /// Solver.
    #[arg(long, value_enum, default_value_t = EngineArg::Reference)]
    pub engine: EngineArg,
    /// Write t, z, ż, w, ẇ, i, u, gap, force as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// CSV sample interval [s] (rounded to whole ticks).
    #[arg(long, default_value_t = 1e-3)]
    pub sample_s: f64,
}

/// Input the user must fix: reported in one line, exit status 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

pub(crate) fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(UsageError(e.to_string()))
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
        Command::Analyze { what } => analyze(what).map(|_| 0),
        Command::Simulate(a) => simulate(a).map(|_| 0),
        Command::Run(a) => run::run(a),
        Command::Clean { run_id } => run::clean(&run_id).map(|_| 0),
        Command::Study { what } => study(what).map(|_| 0),
        Command::Replay { what } => replay(what),
        Command::Plot { mcap, out } => {
            let rec = emslev_core::log::Recording::read(&mcap).map_err(usage)?;
            let s = emslev_core::replay::scenario_of(&rec, &[]).map_err(usage)?;
            plot::run_png(&rec, &s, &out)?;
            println!(
                "{} drawn from {} ({} ticks)",
                out.display(),
                mcap.display(),
                rec.counts().get("/plant/state").copied().unwrap_or(0)
            );
            Ok(0)
        }
    }
}

fn print(json_mode: bool, v: &Value, text: impl FnOnce() -> String) -> Result<()> {
    if json_mode {
        println!("{}", serde_json::to_string_pretty(v)?);
    } else {
        print!("{}", text());
    }
    Ok(())
}

fn load(s: &ScenarioArgs) -> Result<Scenario> {
    s.load().map_err(usage)
}

fn controlled(s: &Scenario) -> Result<()> {
    if s.model.kind == emslev_core::ModelKind::RigidFixedCurrent {
        return Err(usage(analysis::AnalysisError::NoInput {
            kind: "rigid-fixed-current",
        }));
    }
    Ok(())
}

fn finite_arg(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(usage(format!("--{name} = {v}: must be a finite number")))
    }
}

fn crossing_json(c: Option<analysis::Crossing>) -> Value {
    match c {
        None => Value::Null,
        Some(c) => json!({
            "kp": c.value,
            "omega_rad_s": if c.omega_rad_s.is_finite() { json!(c.omega_rad_s) } else { Value::Null },
            "kind": if c.omega_rad_s == 0.0 { "real" } else if c.is_hopf() { "hopf" } else { "infinite" },
        }),
    }
}

fn interval_json(iv: &Interval) -> Value {
    json!({"lo": crossing_json(iv.lo), "hi": crossing_json(iv.hi)})
}

fn fmt_opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("none".to_string(), |x| format!("{x:.6} {unit}"))
}

fn analyze(what: Analyze) -> Result<()> {
    match what {
        Analyze::Equilibrium(a) => {
            let s = load(&a)?;
            let m = Model::from_scenario(&s);
            let x = m.equilibrium();
            let p = &m.params;
            let v = json!({
                "model": s.model.kind.name(),
                "gap_m": p.target_gap_m,
                "current_a": x[emslev_core::model::I],
                "voltage_v": p.eq_voltage_v(),
                "beam_deflection_m": x[emslev_core::model::W],
                "vehicle_position_m": x[emslev_core::model::Z],
                "magnet_constant_h_m": p.magnet_constant(),
                "force_n": m.force(&x),
            });
            print(a.json, &v, || {
                format!(
                    "equilibrium of the {} model\n  gap              {:.6} m\n  current          {:.6} A\n  voltage          {:.6} V\n  beam deflection  {:.6e} m\n  vehicle position {:.6} m\n  magnet constant  {:.6e} H·m\n  force            {:.3} N (= m g)\n",
                    s.model.kind.name(), p.target_gap_m, x[emslev_core::model::I], p.eq_voltage_v(),
                    x[emslev_core::model::W], x[emslev_core::model::Z], p.magnet_constant(), m.force(&x)
                )
            })
        }
        Analyze::Eigen { s: a, open_loop } => {
            let s = load(&a)?;
            let m = Model::from_scenario(&s);
            let l = Linear::of(&m);
            let g = if open_loop {
                Gains {
                    kp: 0.0,
                    kd: 0.0,
                    ki: 0.0,
                }
            } else {
                Gains::of(&m)
            };
            let e = analysis::eigenvalues(&l.closed_matrix(g));
            let stable = e.iter().all(|c| c.re < 0.0);
            let v = json!({
                "model": s.model.kind.name(),
                "open_loop": open_loop || !m.has_input(),
                "kp": g.kp, "kd": g.kd, "ki": g.ki,
                "eigenvalues": e.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
                "stable": stable,
            });
            print(a.json, &v, || {
                let mut t = format!(
                    "eigenvalues of the {} model{} (K_p {}, K_d {}, K_i {})\n",
                    s.model.kind.name(),
                    if open_loop || !m.has_input() {
                        ", open loop"
                    } else {
                        ""
                    },
                    g.kp,
                    g.kd,
                    g.ki
                );
                for c in &e {
                    t += &format!("  {:+.6} {:+.6}j\n", c.re, c.im);
                }
                t += &format!("  {}\n", if stable { "stable" } else { "unstable" });
                t
            })
        }
        Analyze::Stability { s: a, kd } => {
            let s = load(&a)?;
            controlled(&s)?;
            let kd = finite_arg("kd", kd.unwrap_or(s.controller.kd))?;
            let l = Linear::of(&Model::from_scenario(&s));
            let st = analysis::kp_stability(&l, kd, s.controller.ki)?;
            let main = st.main();
            let kp_min = main.and_then(|iv| iv.lo.map(|c| c.value));
            let kp_max = main.and_then(|iv| iv.hi.map(|c| c.value));
            let hopf = main.and_then(|iv| iv.hi).filter(|c| c.is_hopf());
            let v = json!({
                "model": s.model.kind.name(),
                "kd": kd,
                "ki": s.controller.ki,
                "kp_min": kp_min,
                "kp_max": kp_max,
                "hopf_kp": hopf.map(|c| c.value),
                "hopf_omega_rad_s": hopf.map(|c| c.omega_rad_s),
                "intervals": st.intervals.iter().map(interval_json).collect::<Vec<_>>(),
                "confirmed_by_eigenvalues": st.confirmed_by_eigenvalues,
            });
            print(a.json, &v, || {
                let mut t = format!(
                    "stable K_p at K_d = {kd} ({} model, K_i {}):\n",
                    s.model.kind.name(),
                    s.controller.ki
                );
                if st.intervals.is_empty() {
                    t += "  none: no K_p stabilises the loop at this K_d\n";
                }
                for iv in &st.intervals {
                    let end = |c: Option<analysis::Crossing>, inf: &str| match c {
                        None => inf.to_string(),
                        Some(c) if c.is_hopf() => {
                            format!("{:.4} (Hopf, ω = {:.4} rad/s)", c.value, c.omega_rad_s)
                        }
                        Some(c) if c.omega_rad_s == 0.0 => {
                            format!("{:.4} (real root through 0)", c.value)
                        }
                        Some(c) => format!("{:.4}", c.value),
                    };
                    t += &format!("  {} < K_p < {}\n", end(iv.lo, "-inf"), end(iv.hi, "+inf"));
                }
                t += &format!(
                    "  eigenvalue check: {}\n",
                    if st.confirmed_by_eigenvalues {
                        "agrees"
                    } else {
                        "DISAGREES"
                    }
                );
                t
            })
        }
        Analyze::StabilityMap {
            s: a,
            kp,
            kd,
            lines,
            csv,
            png,
        } => {
            let s = load(&a)?;
            controlled(&s)?;
            let l = Linear::of(&Model::from_scenario(&s));
            let lines = lines.unwrap_or(kd.n.max(200));
            let map = analysis::stability_map(&l, kp, kd, s.controller.ki, lines)?;
            if let Some(p) = &csv {
                let mut w = std::io::BufWriter::new(
                    std::fs::File::create(p)
                        .with_context(|| format!("creating {}", p.display()))?,
                );
                use std::io::Write;
                writeln!(w, "kp,kd,stable,spectral_abscissa")?;
                for c in &map.cells {
                    writeln!(
                        w,
                        "{},{},{},{}",
                        c.kp,
                        c.kd,
                        u8::from(c.stable),
                        c.spectral_abscissa
                    )?;
                }
                w.flush()?;
            }
            if let Some(p) = &png {
                plot::stability_map_png(&map, s.model.kind.name(), p)?;
            }
            let stable = map.cells.iter().filter(|c| c.stable).count();
            let v = json!({
                "model": s.model.kind.name(),
                "cells": map.cells.len(),
                "stable_cells": stable,
                "disagreements": map.disagreements,
                "boundaries": map.boundaries.iter().map(|b| json!({
                    "kd": b.kd,
                    "intervals": b.intervals.iter().map(interval_json).collect::<Vec<_>>(),
                })).collect::<Vec<_>>(),
                "csv": csv.as_ref().map(|p| p.display().to_string()),
                "png": png.as_ref().map(|p| p.display().to_string()),
            });
            print(a.json, &v, || {
                let mut t = format!(
                    "stability map of the {} model: {} of {} grid points stable; Liénard–Chipart and eigenvalues disagree on {}\n",
                    s.model.kind.name(), stable, map.cells.len(), map.disagreements
                );
                let n = map.boundaries.len();
                for b in map.boundaries.iter().step_by((n / 8).max(1)) {
                    let iv = b.intervals.first();
                    t += &format!(
                        "  K_d {:>10.1}: K_p from {} to {}\n",
                        b.kd,
                        iv.and_then(|i| i.lo)
                            .map_or("-".into(), |c| format!("{:.1}", c.value)),
                        iv.and_then(|i| i.hi).map_or("-".into(), |c| format!(
                            "{:.1}{}",
                            c.value,
                            if c.is_hopf() { " (Hopf)" } else { "" }
                        )),
                    );
                }
                if let Some(p) = &csv {
                    t += &format!("  grid written to {}\n", p.display());
                }
                if let Some(p) = &png {
                    t += &format!("  map drawn to {}\n", p.display());
                }
                t
            })
        }
        Analyze::DelayMargin(a) => {
            let s = load(&a)?;
            controlled(&s)?;
            let m = Model::from_scenario(&s);
            let l = Linear::of(&m);
            let g = Gains::of(&m);
            let d = analysis::delay_margin(&l, g).map_err(usage)?;
            let v = json!({
                "model": s.model.kind.name(),
                "kp": g.kp, "kd": g.kd, "ki": g.ki,
                "delay_margin_s": d.delay_margin_s,
                "crossover_rad_s": d.crossover_rad_s,
                "taylor_delay_margin_s": d.taylor_delay_margin_s,
                "tick_s": s.sim.tick_s,
                "delay_margin_ticks": d.delay_margin_s.map(|t| t / s.sim.tick_s),
            });
            print(a.json, &v, || {
                format!(
                    "delay margin of the {} loop (K_p {}, K_d {}, K_i {}), dead time on the controller output:\n  exact            {}\n  crossover        {}\n  Taylor (ch. 9)   {}\n  in ticks of {} s: {}\n",
                    s.model.kind.name(), g.kp, g.kd, g.ki,
                    d.delay_margin_s.map_or("none (no delay destabilises)".into(), |t| format!("{:.3} µs", t * 1e6)),
                    fmt_opt(d.crossover_rad_s, "rad/s"),
                    d.taylor_delay_margin_s.map_or("none".into(), |t| format!("{:.3} µs", t * 1e6)),
                    s.sim.tick_s,
                    d.delay_margin_s.map_or("-".into(), |t| format!("{:.2}", t / s.sim.tick_s)),
                )
            })
        }
        Analyze::Hopf {
            s: a,
            kd,
            past,
            max_duration_s,
        } => {
            let s = load(&a)?;
            controlled(&s)?;
            let kd = finite_arg("kd", kd.unwrap_or(s.controller.kd))?;
            if !(past.is_finite() && past > 0.0 && past < 1.0) {
                return Err(usage(format!("--past = {past}: must be between 0 and 1")));
            }
            if !(max_duration_s.is_finite() && max_duration_s > 0.0) {
                return Err(usage(format!(
                    "--max-duration-s = {max_duration_s}: must be positive"
                )));
            }
            let h =
                emslev_core::study::hopf_study(&s, kd, past, max_duration_s).map_err(
                    |e| match e {
                        emslev_core::study::StudyError::NoHopf { .. } => usage(e),
                        other => anyhow::Error::new(other),
                    },
                )?;
            let v = serde_json::to_value(&h)?;
            print(a.json, &v, || {
                let mut t = format!(
                    "Hopf point at K_d = {} ({} model):\n  K_p,Hopf         {:.4}\n  crossing         {:.4} rad/s ({:.4} Hz)\n  simulated at     K_p = {:.4} (linear growth {:.4} 1/s) for {:.1} s\n",
                    h.kd, s.model.kind.name(), h.kp_hopf, h.omega_rad_s, h.frequency_hz, h.kp_simulated, h.linear_growth_rate_per_s, h.duration_s
                );
                match (&h.limit_cycle, &h.event) {
                    (_, Some(e)) => {
                        t += &format!("  no bounded cycle: {:?} at t = {:.4} s\n", e.kind, e.t_s)
                    }
                    (Some(c), None) => {
                        t += &format!(
                            "  limit cycle      gap amplitude {:.4} mm, period {} ({})\n",
                            c.amplitude_m * 1e3,
                            c.period_s.map_or("-".into(), |p| format!("{p:.4} s")),
                            if c.settled {
                                "settled"
                            } else {
                                "still changing: raise --max-duration-s"
                            }
                        )
                    }
                    (None, None) => t += "  run too short to measure a cycle\n",
                }
                t
            })
        }
    }
}

#[allow(clippy::disallowed_methods)] // wall clock only for when to show the progress bar
fn progress_bar(total_s: f64) -> impl FnMut(f64) {
    let start = std::time::Instant::now();
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(1000),
        indicatif::ProgressDrawTarget::hidden(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{bar:40}] {percent:>3}% sim {msg} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let mut shown = false;
    move |t: f64| {
        if !shown && start.elapsed().as_secs_f64() > 1.0 {
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            shown = true;
        }
        bar.set_position((1000.0 * t / total_s).clamp(0.0, 1000.0) as u64);
        bar.set_message(format!("{t:.2}/{total_s:.2} s"));
        if t >= total_s {
            bar.finish_and_clear();
        }
    }
}

/// Text form of a run summary (shared with `emslev run` later).
pub fn summary_text(s: &Summary, target_gap_m: f64) -> String {
    let l = &s.last;
    let mut t = format!(
        "{} model, {} engine, {} ticks, t = {:.6} s\n  final   gap {:.6} mm (target {:.3}), gap rate {:.3e} m/s, current {:.4} A, voltage {:.3} V, force {:.1} N\n          z {:.6} mm, w {:.6} mm\n  max |gap - target| {:.6} mm (gap {:.6} .. {:.6} mm)\n  settling time      {} (band ±{:.4} µm = 2 % of max deviation)\n  current            peak {:.4} A, min {:.4} A\n",
        s.model,
        match s.engine { Engine::Reference => "reference", Engine::Tick => "tick", Engine::Cosim => "co-simulation" },
        s.ticks,
        l.t_s,
        l.gap_m * 1e3,
        target_gap_m * 1e3,
        l.zdot_m_s - l.wdot_m_s,
        l.current_a,
        l.voltage_v,
        l.force_n,
        l.z_m * 1e3,
        l.w_m * 1e3,
        s.max_gap_deviation_m * 1e3,
        s.min_gap_m * 1e3,
        s.max_gap_m * 1e3,
        s.settling_time_s.map_or("not settled".into(), |v| format!("{v:.4} s")),
        s.settle_band_m * 1e6,
        s.peak_current_a,
        s.min_current_a,
    );
    if s.events.is_empty() {
        t += "  events             none\n";
    }
    for e in &s.events {
        t += &format!("  event              {:?} at t = {:.6} s\n", e.kind, e.t_s);
    }
    t
}

fn simulate(a: SimulateArgs) -> Result<()> {
    let s = load(&a.s)?;
    if !(a.sample_s.is_finite() && a.sample_s > 0.0) {
        return Err(usage(format!(
            "--sample-s = {}: must be positive",
            a.sample_s
        )));
    }
    let engine = match a.engine {
        EngineArg::Reference => Engine::Reference,
        EngineArg::Tick => Engine::Tick,
    };
    let opts = SimOptions {
        engine,
        sample_s: a.csv.as_ref().map(|_| a.sample_s),
        actuator_delay_ticks: 0,
    };
    let mut progress = progress_bar(s.sim.duration_s);
    let res = sim::simulate(&s, &opts, &mut progress)?;
    progress(s.sim.duration_s);
    if let Some(p) = &a.csv {
        let f = std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
        sim::write_csv(std::io::BufWriter::new(f), &res.samples)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let mut v = serde_json::to_value(&res.summary)?;
    if let Some(p) = &a.csv {
        v["csv"] = json!(p.display().to_string());
    }
    print(a.s.json, &v, || {
        let mut t = summary_text(&res.summary, s.magnet.target_gap_m);
        if let Some(p) = &a.csv {
            t += &format!(
                "  csv                {} ({} rows)\n",
                p.display(),
                res.samples.len()
            );
        }
        t
    })
}

fn engine_of(e: EngineArg) -> Engine {
    match e {
        EngineArg::Reference => Engine::Reference,
        EngineArg::Tick => Engine::Tick,
    }
}

fn study(what: Study) -> Result<()> {
    match what {
        Study::Basin {
            s: a,
            gap,
            gap_rate,
            engine,
            png,
        } => {
            let s = load(&a)?;
            controlled(&s)?;
            let b = emslev_core::study::basin(&s, gap, gap_rate, engine_of(engine))?;
            if let Some(p) = &png {
                plot::basin_png(&b, &s, p)?;
            }
            print(a.json, &serde_json::to_value(&b)?, || {
                let mut t = format!(
                    "basin of attraction ({} model, K_p {}, K_d {}, force switch {}): {} of {} starts caught and held{}\n",
                    s.model.kind.name(), s.controller.kp, s.controller.kd, if s.model.force_switch { "on" } else { "off" },
                    b.caught_count, b.gaps_m.len() * b.gap_rates_m_s.len(),
                    if b.solver_failures > 0 { format!(" ({} solver failures counted as not caught)", b.solver_failures) } else { String::new() }
                );
                t += "  gap rate [m/s] ↓  gap [mm] → (# caught)\n";
                for (j, row) in b.caught.iter().enumerate().rev() {
                    t += &format!(
                        "  {:>+7.3} {}\n",
                        b.gap_rates_m_s[j],
                        row.iter()
                            .map(|c| if *c { '#' } else { '.' })
                            .collect::<String>()
                    );
                }
                if let Some(p) = &png {
                    t += &format!("  map drawn to {}\n", p.display());
                }
                t
            })
        }
        Study::Interaction {
            s: a,
            sample_s,
            png,
        } => {
            let s = load(&a)?;
            controlled(&s)?;
            if !(sample_s.is_finite() && sample_s >= s.sim.tick_s) {
                return Err(usage(format!(
                    "--sample-s = {sample_s}: must be at least sim.tick_s"
                )));
            }
            let r = emslev_core::study::interaction(&s, sample_s)?;
            if let Some(p) = &png {
                plot::interaction_png(&r, &s, p)?;
            }
            print(a.json, &serde_json::to_value(&r)?, || {
                let hz = |v: &[f64]| {
                    v.iter()
                        .map(|f| format!("{f:.2}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let mut t = format!(
                    "vehicle–track interaction (K_p {}, K_d {}, {} s):\n",
                    s.controller.kp, s.controller.kd, s.sim.duration_s
                );
                for (name, st, unit, sc) in [
                    ("gap δ−δ₀", &r.gap, "µm", 1e6),
                    ("vehicle z−z*", &r.vehicle, "µm", 1e6),
                    ("beam w−w*", &r.beam, "µm", 1e6),
                    ("force F−mg", &r.force, "N", 1.0),
                    ("rigid-track gap", &r.rigid_gap, "µm", 1e6),
                ] {
                    t += &format!(
                        "  {name:<16} rms {:>10.4} {unit}  peak {:>10.4} {unit}  dominant {} Hz\n",
                        st.rms * sc,
                        st.peak * sc,
                        hz(&st.dominant_hz)
                    );
                }
                t += &format!("  beam natural frequency {:.2} Hz\n  coupled/rigid gap rms  {:.4}\n  settling time          coupled {} / rigid {}\n  max |δ−δ₀|             coupled {:.4} µm / rigid {:.4} µm\n",
                    r.beam_natural_frequency_hz, r.gap_rms_ratio,
                    r.settling_time_s.0.map_or("-".into(), |v| format!("{v:.3} s")), r.settling_time_s.1.map_or("-".into(), |v| format!("{v:.3} s")),
                    r.max_gap_deviation_m.0 * 1e6, r.max_gap_deviation_m.1 * 1e6);
                if let Some(p) = &png {
                    t += &format!("  plot {}\n", p.display());
                }
                t
            })
        }
        Study::Sweep {
            s: a,
            grid,
            csv,
            shard,
            engine,
        } => sweep(&a, &grid, &csv, shard.as_deref(), engine_of(engine)),
        Study::Delay {
            s: a,
            link,
            duration_s,
            png,
        } => {
            let s = load(&a)?;
            controlled(&s)?;
            if !(duration_s.is_finite() && duration_s > 0.0) {
                return Err(usage(format!(
                    "--duration-s = {duration_s}: must be positive"
                )));
            }
            let d = emslev_core::study::delay_study(&s, link, duration_s).map_err(|e| match e {
                emslev_core::study::StudyError::Analysis(x) => usage(x),
                other => anyhow::Error::new(other),
            })?;
            if let Some(p) = &png {
                plot::delay_study_png(&d, p)?;
            }
            let mut v = serde_json::to_value(&d)?;
            v["growth_rate_per_delay"] = json!(d
                .growth_rate_per_delay
                .iter()
                .map(|(k, g)| json!([
                    k,
                    if g.is_finite() {
                        json!(g)
                    } else {
                        json!("inf")
                    }
                ]))
                .collect::<Vec<_>>());
            print(a.json, &v, || {
                let us =
                    |x: Option<f64>| x.map_or("none".to_string(), |t| format!("{:.3} µs", t * 1e6));
                let mut t = format!(
                    "delay study, {:?} link, tick {} µs, {} s per run:\n  critical injected delay  {} ticks ({})\n  loop delay at critical   {} (injected + h/2)\n  exact delay margin       {}\n  Taylor (ch. 9)           {}\n  runs (ticks: growth 1/s):",
                    d.link, d.tick_s * 1e6, d.duration_s,
                    d.critical_delay_ticks.map_or("-".into(), |c| c.to_string()), us(d.critical_delay_s), us(d.loop_delay_s), us(d.analytic_delay_margin_s), us(d.taylor_delay_margin_s)
                );
                for (k, g) in &d.growth_rate_per_delay {
                    t += &format!(" {k}: {g:+.4}");
                }
                t += "\n";
                if let Some(p) = &png {
                    t += &format!("  plot                     {}\n", p.display());
                }
                t
            })
        }
    }
}

fn replay(what: Replay) -> Result<i32> {
    use emslev_core::replay as rp;
    let read_err = |e: rp::ReplayError| match e {
        rp::ReplayError::Log(emslev_core::log::LogError::Io { .. })
        | rp::ReplayError::Config(_)
        | rp::ReplayError::Missing(_) => usage(e),
        other => anyhow::Error::new(other),
    };
    match what {
        Replay::Summary { mcap, json } => {
            let r = rp::summary(&mcap).map_err(read_err)?;
            let v = serde_json::to_value(&r)?;
            print(json, &v, || {
                let mut t = format!(
                    "{}: {} messages, {:.6} s simulated{}\n",
                    r.path,
                    r.messages,
                    r.duration_s,
                    if r.recovered {
                        " — RECOVERED: the file was cut short; this is what could be read"
                    } else {
                        ""
                    }
                );
                for (c, n) in &r.channels {
                    t += &format!("  {c:<22} {n}\n");
                }
                for (k, v) in &r.run {
                    t += &format!("  run.{k} = {v}\n");
                }
                t += &format!(
                    "  latency: {}\n",
                    r.latency.as_deref().unwrap_or("(not recorded)")
                );
                t += &format!(
                    "  complete: {}\n",
                    r.complete
                        .map_or("unknown (no result record)".into(), |c| c.to_string())
                );
                if let Some(m) = &r.metrics {
                    t += &summary_text(m, r.target_gap_m.unwrap_or(f64::NAN));
                }
                t
            })?;
            Ok(0)
        }
        Replay::Republish {
            mcap,
            run_id,
            speed,
            max,
            wait_subscribers,
            linger_s,
        } => run::republish(&mcap, run_id, speed, max, wait_subscribers, linger_s),
        Replay::Recover { input, output } => {
            let n = rp::recover(&input, &output).map_err(read_err)?;
            println!(
                "{}: {n} messages rewritten as a valid MCAP",
                output.display()
            );
            Ok(0)
        }
        Replay::Export { mcap, csv } => {
            let n = rp::export_csv(&mcap, &csv).map_err(read_err)?;
            println!("{}: {n} rows", csv.display());
            Ok(0)
        }
        Replay::Drive {
            mcap,
            node,
            set,
            json,
        } => {
            let r = rp::drive(&mcap, &node, &set).map_err(read_err)?;
            print(json, &serde_json::to_value(&r)?, || {
                format!(
                    "{} ({}) driven on the recorded inputs: {} ticks, {}\n",
                    r.node,
                    r.kind,
                    r.samples,
                    if r.identical {
                        "identical to the record, bit for bit".to_string()
                    } else {
                        format!(
                            "{} differ, first at tick {}, max |difference| {:.6e}",
                            r.differing_samples,
                            r.first_divergent_tick.map_or("-".into(), |t| t.to_string()),
                            r.max_abs_difference
                        )
                    }
                )
            })?;
            Ok(0)
        }
        Replay::Resim { mcap, json } => {
            let rec = emslev_core::log::Recording::read(&mcap).map_err(usage)?;
            let s = rp::scenario_of(&rec, &[]).map_err(read_err)?;
            let tmp =
                std::env::temp_dir().join(format!("emslev-resim-{}.mcap", std::process::id()));
            let enc = rec
                .channels
                .values()
                .next()
                .and_then(|c| emslev_core::codec::Encoding::from_message_encoding(&c.encoding))
                .unwrap_or_default();
            let run_id = rec
                .metadata
                .get("run")
                .and_then(|m| m.get("run_id"))
                .cloned()
                .unwrap_or_default();
            run::run_inprocess(&s, &tmp, enc, &run_id)?;
            let again = emslev_core::log::Recording::read(&tmp)?;
            let _ = std::fs::remove_file(&tmp);
            let c = rp::compare(&rec, &again);
            print(json, &serde_json::to_value(&c)?, || {
                match &c.first_difference {
                    None => format!(
                        "re-simulated from the record's metadata: identical ({} messages)\n",
                        c.messages
                    ),
                    Some((ch, k)) => format!("re-simulation differs: first at tick {k} on {ch}\n"),
                }
            })?;
            Ok(if c.identical { 0 } else { 1 })
        }
    }
}

fn sweep(
    a: &ScenarioArgs,
    axes: &[emslev_core::study::SweepAxis],
    csv: &std::path::Path,
    shard: Option<&str>,
    engine: Engine,
) -> Result<()> {
    use rayon::prelude::*;
    use std::io::Write;
    let base = load(a)?;
    let text = base.to_toml();
    let (si, sn) = match shard {
        None => (0, 1),
        Some(t) => {
            let bad = || usage(format!("--shard {t}: expected I/N with 0 <= I < N"));
            let (i, n) = t.split_once('/').ok_or_else(bad)?;
            let (i, n): (usize, usize) =
                (i.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
            if n == 0 || i >= n {
                return Err(bad());
            }
            (i, n)
        }
    };
    let total: usize = axes.iter().map(|x| x.range.n).product();
    // Validate every point before running any (bad keys fail fast, exit 2).
    for idx in [0, total.saturating_sub(1)] {
        emslev_core::study::sweep_point(&text, "sweep", &[], axes, idx).map_err(usage)?;
    }
    let header = format!(
        "index,{},stable,settling_time_s,peak_current_a,limit_cycle_amplitude_m,event,linear_stable",
        axes.iter().map(|x| x.key.as_str()).collect::<Vec<_>>().join(",")
    );
    let mut done = std::collections::HashSet::new();
    if let Ok(existing) = std::fs::read_to_string(csv) {
        let mut lines = existing.lines();
        if let Some(h) = lines.next() {
            if h != header {
                return Err(usage(format!(
                    "{}: exists with other columns ({h}); use another file",
                    csv.display()
                )));
            }
        }
        for l in lines {
            if let Some(i) = l.split(',').next().and_then(|x| x.parse::<usize>().ok()) {
                done.insert(i);
            }
        }
    }
    let todo: Vec<usize> = (0..total)
        .filter(|i| i % sn == si && !done.contains(i))
        .collect();
    let new_file = !csv.exists();
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(csv)
        .with_context(|| format!("opening {}", csv.display()))?;
    let w = std::sync::Mutex::new(std::io::BufWriter::new(f));
    if new_file {
        let mut g = w.lock().map_err(|_| anyhow::anyhow!("lock"))?;
        writeln!(g, "{header}")?;
        g.flush()?;
    }
    eprintln!(
        "sweep: {total} points, shard {si}/{sn}: {} to run, {} already in {}",
        todo.len(),
        done.len(),
        csv.display()
    );
    let counter = std::sync::atomic::AtomicUsize::new(0);
    let n_todo = todo.len();
    todo.par_iter().try_for_each(|&idx| -> Result<()> {
        let (s, vals) =
            emslev_core::study::sweep_point(&text, "sweep", &[], axes, idx).map_err(usage)?;
        let r = emslev_core::study::sweep_run(&s, engine, idx, vals)?;
        let row = format!(
            "{},{},{},{},{},{},{},{}",
            r.index,
            r.values
                .iter()
                .map(|v| format!("{v}"))
                .collect::<Vec<_>>()
                .join(","),
            u8::from(r.stable),
            r.settling_time_s.map_or(String::new(), |v| format!("{v}")),
            r.peak_current_a,
            r.limit_cycle_amplitude_m,
            r.event.unwrap_or(""),
            u8::from(r.linear_stable)
        );
        let mut g = w.lock().map_err(|_| anyhow::anyhow!("lock"))?;
        writeln!(g, "{row}")?;
        g.flush()?;
        let c = counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        if c.is_multiple_of(50) || c == n_todo {
            eprintln!("sweep: {c}/{n_todo}");
        }
        Ok(())
    })?;
    let v = json!({"points": total, "ran": n_todo, "skipped": done.len(), "csv": csv.display().to_string(), "shard": format!("{si}/{sn}")});
    print(a.json, &v, || {
        format!(
            "sweep: ran {n_todo} of {total} points ({} already done) into {}\n",
            done.len(),
            csv.display()
        )
    })
}

//! `emslev analyze`: its subcommands and the dispatch to them; each subcommand is a function of
//! its own, in the file of what it analyses (linear, nonlinear, delay, track).

mod delay;
mod guidance;
mod linear;
mod nonlinear;
mod periodic;
mod track;

use delay::*;
use guidance::*;
use linear::*;
use nonlinear::*;
use periodic::*;
use track::*;

/// Largest stability map: 16 M cells (each an eigenvalue problem; ~1 GB of output).
pub(super) const MAX_MAP_CELLS: usize = 16_000_000;

use crate::{create_out, file_err, load, load_thesis, plot, print, usage, ScenarioArgs};
use anyhow::Result;
use clap::Subcommand;
use emslev_cosim::analysis::{self, Gains, GridRange, Interval, Linear};
use emslev_cosim::model::Model;
use emslev_cosim::table::Table;
use emslev_cosim::Scenario;
use emslev_sys::OutFile;
use serde_json::{json, Value};
use std::fmt::Display;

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
        /// Also the eigenvectors over the model's states (z, ż, [w, ẇ,] i[, ∫e]), scaled so
        /// that the z component is 1 (or, where it is 0, the largest component).
        #[arg(long)]
        vectors: bool,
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
        csv: Option<OutFile>,
        /// Write the map as PNG.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
    },
    /// Exact delay margin of the linearised loop with the delay on the controller output,
    /// beside the chapter-9 Taylor approximation, and the same for the thesis's placement of
    /// the delay (eqs. 9.5–9.7).
    DelayMargin(ScenarioArgs),
    /// The lateral guidance loop of `[guidance]` (a differential pair of guidance magnets):
    /// its stiffness and current gain, the exact stable K_p interval at a K_d and the smallest
    /// K_d (D-decomposition, checked by eigenvalues), the eigenvalues and delay margin at the
    /// section's gains, and, in a steady curve, the offset and coil currents.
    Guidance {
        /// Scenario (with a `[guidance]` section).
        #[command(flatten)]
        s: ScenarioArgs,
        /// K_d of the stability line [V·s/m] (default: guidance.kd).
        #[arg(long)]
        kd: Option<f64>,
        /// A steady curve: speed [km/h] (with --radius-m).
        #[arg(long, requires = "radius_m")]
        speed_km_h: Option<f64>,
        /// A steady curve: radius [m] (with --speed-km-h; the cant is curve.cant_rad).
        #[arg(long, requires = "speed_km_h")]
        radius_m: Option<f64>,
        /// The linear loop's answer to the rails' `[alignment]` at each of these speeds,
        /// START:END:N [km/h] (default: vehicle.speed_m_s alone).
        #[arg(long, value_name = "A:B:N")]
        alignment_speeds: Option<emslev_cosim::analysis::GridRange>,
    },
    /// The digital controller's loop (`controller.period_ticks`): exact stable K_p range and
    /// delay margin of the discrete-time closed loop (continuous plant, controller sampling
    /// every n ticks with a zero-order hold, total loop delay in whole ticks), beside the
    /// continuous figures.
    Sampled {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Controller period n [ticks] (default: the scenario's controller.period_ticks).
        #[arg(long)]
        period_ticks: Option<u64>,
        /// Total loop delay d [ticks] (sensor + actuator; default: the scenario's fixed
        /// latency on the two links).
        #[arg(long)]
        delay_ticks: Option<u64>,
        /// K_d of the K_p line [V·s/m] (default: the scenario's).
        #[arg(long)]
        kd: Option<f64>,
        /// Search the critical delay up to this many ticks.
        #[arg(long, default_value_t = 2000)]
        max_delay_ticks: u64,
    },
    /// The rightmost characteristic roots of the loop with a dead time against the delay
    /// (thesis Figs. 9.3–9.5): Chebyshev collocation of the delay equation, each root refined
    /// by Newton on the quasi-polynomial; the delay where the rightmost root crosses the
    /// imaginary axis, bisected, beside the exact delay margin.
    DelaySpectrum {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Delays START:END:N [µs].
        #[arg(long, value_name = "A:B:N", default_value = "0:600:61")]
        delay_us: GridRange,
        /// Where the delay sits: output (the controller output, as the co-simulation's
        /// actuator link) or thesis (eqs. 9.5–9.7).
        #[arg(long, default_value = "output")]
        placement: emslev_cosim::delay::Placement,
        /// Roots reported per delay.
        #[arg(long, default_value_t = 4)]
        roots: usize,
        /// Chebyshev collocation points.
        #[arg(long, default_value_t = 40)]
        nodes: usize,
        /// Write delay_s, index, re, im per root.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
        /// Draw the real parts of the roots against the delay.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
    },
    /// The open-loop vehicle with its current held (thesis §4.1, Fig. 4.3): the saddle, its
    /// separatrices and the four behaviour classes over a grid of starts, decided exactly by
    /// the energy against the saddle's level.
    OpenLoop {
        /// Scenario (its parameters; the current is held at `initial.current_a` or i₀).
        #[command(flatten)]
        s: ScenarioArgs,
        /// Initial gaps START:END:N [m].
        #[arg(long, value_name = "A:B:N", default_value = "0.001:0.04:40")]
        gap: GridRange,
        /// Initial gap rates START:END:N [m/s].
        #[arg(
            long,
            value_name = "A:B:N",
            default_value = "-1:1:41",
            allow_hyphen_values = true
        )]
        gap_rate: GridRange,
        /// Write gap, gap rate and class per start.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
        /// Draw the phase portrait with the classes and the separatrices.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
    },
    /// Every fixed point of the closed loop — the operating point and the negative-current
    /// branch of the force law (thesis eq. 5.3) — with its eigenvalues and stability.
    FixedPoints(ScenarioArgs),
    /// Root locus: the closed loop's eigenvalues against any scenario value (the thesis's
    /// figures of eigenvalues against K_p and K_d), at each value's fixed point — the thesis
    /// models by their analytic Jacobian, the guideway model by its standing loop — with the
    /// values where the rightmost eigenvalue crosses the imaginary axis (bisected).
    Locus {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// The value to vary, KEY=A:B:N (e.g. --param controller.kp=15000:26000:45).
        #[arg(long, value_name = "KEY=A:B:N")]
        param: emslev_cosim::study::SweepAxis,
        /// Write value, index, re, im per eigenvalue.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
        /// Draw the eigenvalues in the complex plane, coloured by the value.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
    },
    /// Periodic orbits and the bifurcation diagram over one scenario value: every Hopf point
    /// of the equilibrium on KEY=A:B (located on N values, bisected), its first Lyapunov
    /// coefficient (super- or subcritical), and the branch of cycles born there found directly
    /// by shooting and continued by pseudo-arclength through any fold, each orbit with its
    /// Floquet multipliers (thesis models).
    Cycles {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// The value to vary, KEY=A:B:N (e.g. --param controller.kp=20000:30000:50).
        #[arg(long, value_name = "KEY=A:B:N")]
        param: emslev_cosim::study::SweepAxis,
        /// Most orbits per branch.
        #[arg(long, default_value_t = 200)]
        max_points: usize,
        /// Write branch, value, amplitude, gap range, period, largest multiplier, stable per orbit.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
        /// Draw the bifurcation diagram (gap amplitude against the value).
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
    },
    /// Linear stability of the guideway model's vehicle standing at `vehicle.entry_m`: the
    /// eigenvalues of the whole loop (body in heave and pitch, and in roll on magnets left and
    /// right, every magnet's current and controller, every mode of the beams it stands on) at
    /// its fixed point; with `--gain`,
    /// the intervals of one scenario value where the loop is stable (the spectral abscissa
    /// swept over the grid and bisected at every sign change).
    Standing {
        /// Scenario (`model.kind = "guideway"`).
        #[command(flatten)]
        s: ScenarioArgs,
        /// A scenario value KEY=A:B:N to sweep, e.g. --gain controller.kd=5000:100000:40.
        #[arg(long, value_name = "KEY=A:B:N")]
        gain: Option<emslev_cosim::study::SweepAxis>,
        /// How many eigenvalues to print (rightmost first).
        #[arg(long, default_value_t = 12)]
        show: usize,
    },
    /// The guideway of `[guideway]`: the section from the tube's geometry (EI, mass per
    /// metre), the natural frequencies of a simply supported span and of continuous beams
    /// over the layout's spans, the critical speeds 2·f₁·L/i of a moving load, and where the
    /// thesis's own arithmetic (§3.1) differs from its formulas.
    Guideway {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// How many critical speeds to list (i = 1 …).
        #[arg(long, default_value_t = 4)]
        speeds: usize,
    },
    /// An infinite beam of `[guideway]`'s section on a viscoelastic (Kelvin) bed
    /// (`guideway.bed_stiffness_n_m2`, `bed_damping_n_s_m2`) under a constant moving force: the
    /// critical speed (4kEI/m'²)^¼, the static deflection Pβ/(2k), and per speed and bed damping
    /// ratio the steady state in the moving frame: its largest deflection over the static one
    /// (the dynamic amplification) and where it lies behind the force.
    Bed {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Speeds START:END:N [km/h].
        #[arg(long, value_name = "A:B:N", default_value = "100:1500:15")]
        speed_kmh: GridRange,
        /// Bed damping ratios ζ = c/(2√(km')) to tabulate besides the scenario's (comma-separated).
        #[arg(
            long,
            value_delimiter = ',',
            value_name = "Z,…",
            allow_negative_numbers = true
        )]
        damping_ratio: Vec<f64>,
        /// The force [N].
        #[arg(long, default_value_t = 1.0e5)]
        force_n: f64,
        /// Write one CSV row per speed and damping ratio.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
    },
    /// The guideway as an infinite line on supports every `guideway.span_m` (rigid, or pillars
    /// of `guideway.pillar_stiffness_n_m` and `pillar_damping_n_s_m`): its free waves by
    /// Bloch–Floquet, the pass and stop bands, the critical speeds of a moving load (the load
    /// line touching a dispersion branch), and per speed the support-passing frequency v/L and
    /// its harmonics against the bands.
    Periodic {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Highest frequency [Hz] (default: the rigid line's third band, βL = 11.5).
        #[arg(long)]
        max_hz: Option<f64>,
        /// Branches μ + 2πn of the critical speeds: n = 0 ..= this.
        #[arg(long, default_value_t = 3)]
        harmonics: usize,
        /// Speeds START:END:N [km/h] for the support-passing table.
        #[arg(long, value_name = "A:B:N", default_value = "100:1500:8")]
        speed_kmh: GridRange,
        /// Write the dispersion (frequency, μ and attenuation of each wave) as CSV.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
    },
    /// The rail irregularity of `[irregularity]`: its rms (from the PSD's integral over the
    /// band, and sampled along the track), the band, and the profile as CSV.
    Irregularity {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Length of track sampled [m].
        #[arg(long, default_value_t = 10_000.0)]
        length_m: f64,
        /// Sample spacing [m].
        #[arg(long, default_value_t = 0.05)]
        step_m: f64,
        /// Write x, p as CSV.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
    },
    /// The Hopf point on a K_d line: its first Lyapunov coefficient (sub- or supercritical, the
    /// amplitude it predicts), the periodic orbits just past it and at the mirror point found by
    /// shooting with their Floquet multipliers, and the cycle a nonlinear simulation settles on.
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

pub(crate) fn controlled(s: &Scenario) -> Result<()> {
    if s.model.kind == emslev_cosim::ModelKind::RigidFixedCurrent {
        return Err(usage(analysis::AnalysisError::NoInput {
            kind: "rigid-fixed-current",
        }));
    }
    Ok(())
}

pub(crate) fn finite_arg(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(usage(format!("--{name} = {v}: must be a finite number")))
    }
}

pub(super) fn crossing_json(c: Option<analysis::Crossing>) -> Value {
    match c {
        None => Value::Null,
        Some(c) => json!({
            "kp": c.value,
            "omega_rad_s": if c.omega_rad_s.is_finite() { json!(c.omega_rad_s) } else { Value::Null },
            "kind": if c.omega_rad_s == 0.0 { "real" } else if c.is_hopf() { "hopf" } else { "infinite" },
        }),
    }
}

pub(super) fn interval_json(iv: &Interval) -> Value {
    json!({"lo": crossing_json(iv.lo), "hi": crossing_json(iv.hi)})
}

pub(super) fn fmt_opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("none".to_string(), |x| format!("{x:.6} {unit}"))
}

pub(crate) fn analyze(what: Analyze) -> Result<()> {
    match what {
        Analyze::Irregularity {
            s: a,
            length_m,
            step_m,
            csv,
        } => irregularity(&load(&a)?, a.json, length_m, step_m, csv),
        Analyze::Bed {
            s: a,
            speed_kmh,
            damping_ratio,
            force_n,
            csv,
        } => bed(&load(&a)?, a.json, speed_kmh, &damping_ratio, force_n, csv),
        Analyze::Periodic {
            s: a,
            max_hz,
            harmonics,
            speed_kmh,
            csv,
        } => periodic(&load(&a)?, a.json, max_hz, harmonics, speed_kmh, csv),
        Analyze::Guideway { s: a, speeds } => guideway(&load(&a)?, a.json, speeds.clamp(1, 50)),
        Analyze::Standing { s: a, gain, show } => standing(&a, gain, show),
        Analyze::Locus {
            s: a,
            param,
            csv,
            png,
        } => locus(&a, &param, csv, png),
        Analyze::Cycles {
            s: a,
            param,
            max_points,
            csv,
            png,
        } => cycles(&a, &param, max_points, csv, png),
        Analyze::OpenLoop {
            s: a,
            gap,
            gap_rate,
            csv,
            png,
        } => open_loop(&a, gap, gap_rate, csv, png),
        Analyze::DelaySpectrum {
            s: a,
            delay_us,
            placement,
            roots,
            nodes,
            csv,
            png,
        } => delay_spectrum(&a, delay_us, placement, roots, nodes, csv, png),
        Analyze::FixedPoints(a) => fixed_points(&a),
        Analyze::Equilibrium(a) => equilibrium(&a),
        Analyze::Eigen {
            s: a,
            open_loop,
            vectors,
        } => eigen(&a, open_loop, vectors),
        Analyze::Stability { s: a, kd } => stability(&a, kd),
        Analyze::StabilityMap {
            s: a,
            kp,
            kd,
            lines,
            csv,
            png,
        } => stability_map(&a, kp, kd, lines, csv, png),
        Analyze::Sampled {
            s: a,
            period_ticks,
            delay_ticks,
            kd,
            max_delay_ticks,
        } => sampled(&a, period_ticks, delay_ticks, kd, max_delay_ticks),
        Analyze::DelayMargin(a) => delay_margin(&a),
        Analyze::Guidance {
            s: a,
            kd,
            speed_km_h,
            radius_m,
            alignment_speeds,
        } => guidance(&a, kd, speed_km_h.zip(radius_m), alignment_speeds),
        Analyze::Hopf {
            s: a,
            kd,
            past,
            max_duration_s,
        } => hopf(&a, kd, past, max_duration_s),
    }
}

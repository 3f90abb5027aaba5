//! `emslev analyze`: the linear analysis at the fixed point.

/// Largest stability map: 16 M cells (each an eigenvalue problem; ~1 GB of output).
const MAX_MAP_CELLS: usize = 16_000_000;

use crate::{create_out, file_err, load, load_thesis, plot, print, usage, ScenarioArgs};
use anyhow::Result;
use clap::Subcommand;
use emslev_cosim::analysis::{self, Gains, GridRange, Interval, Linear};
use emslev_cosim::model::Model;
use emslev_cosim::Scenario;
use emslev_sys::OutFile;
use serde_json::{json, Value};
use std::io::Write as _;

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
    /// eigenvalues of the whole loop (body in heave and pitch, every magnet's current and
    /// controller, every mode of the beams it stands on) at its fixed point; with `--gain`,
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

pub(crate) fn analyze(what: Analyze) -> Result<()> {
    match what {
        Analyze::Irregularity {
            s: a,
            length_m,
            step_m,
            csv,
        } => irregularity(&load(&a)?, a.json, length_m, step_m, csv),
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
        Analyze::FixedPoints(a) => {
            let s = load_thesis(&a, "analyze fixed-points")?;
            let m = Model::from_scenario(&s);
            let fps = analysis::fixed_points(&m);
            let v = json!({
                "model": s.model.kind.name(),
                "force_switch": s.model.force_switch,
                "fixed_points": fps,
            });
            print(a.json, &v, || {
                let mut t = format!(
                    "fixed points of the {} model (K_p {}, K_d {}, K_i {}, force switch {}): {}\n",
                    s.model.kind.name(),
                    s.controller.kp,
                    s.controller.kd,
                    s.controller.ki,
                    if s.model.force_switch { "on" } else { "off" },
                    fps.len()
                );
                for f in &fps {
                    t += &format!(
                        "  {}: gap {:.6} mm, current {:+.6} A, voltage {:+.4} V, deflection {:.6} mm — {}\n",
                        f.branch,
                        f.gap_m * 1e3,
                        f.current_a,
                        f.voltage_v,
                        f.deflection_m * 1e3,
                        if f.unstable_count == 0 {
                            "stable".to_string()
                        } else {
                            format!("unstable ({} eigenvalues in the right half-plane)", f.unstable_count)
                        }
                    );
                    t += &format!(
                        "    eigenvalues: {}\n",
                        f.eigenvalues
                            .iter()
                            .map(|c| format!("{:+.4}{:+.4}j", c.re, c.im))
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                }
                t
            })
        }
        Analyze::Equilibrium(a) => {
            let s = load_thesis(&a, "analyze equilibrium")?;
            let m = Model::from_scenario(&s);
            let x = m.equilibrium();
            let p = &m.params;
            let v = json!({
                "model": s.model.kind.name(),
                "gap_m": p.target_gap_m,
                "current_a": x[emslev_cosim::model::I],
                "voltage_v": p.eq_voltage_v(),
                "beam_deflection_m": x[emslev_cosim::model::W],
                "vehicle_position_m": x[emslev_cosim::model::Z],
                "magnet_constant_h_m": p.magnet_constant(),
                "force_n": m.force(&x),
            });
            print(a.json, &v, || {
                format!(
                    "equilibrium of the {} model\n  gap              {:.6} m\n  current          {:.6} A\n  voltage          {:.6} V\n  beam deflection  {:.6e} m\n  vehicle position {:.6} m\n  magnet constant  {:.6e} H·m\n  force            {:.3} N (= m g)\n",
                    s.model.kind.name(), p.target_gap_m, x[emslev_cosim::model::I], p.eq_voltage_v(),
                    x[emslev_cosim::model::W], x[emslev_cosim::model::Z], p.magnet_constant(), m.force(&x)
                )
            })
        }
        Analyze::Eigen {
            s: a,
            open_loop,
            vectors,
        } => {
            let s = load_thesis(&a, "analyze eigen")?;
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
            let a_cl = l.closed_matrix(g);
            let e = analysis::eigenvalues(&a_cl);
            let stable = e.iter().all(|c| c.re < 0.0);
            let names: Vec<&str> = l
                .states
                .iter()
                .map(|&i| emslev_cosim::model::STATE_NAMES[i])
                .collect();
            let vecs: Vec<Vec<analysis::Complex<f64>>> = if vectors {
                e.iter()
                    .map(|&lam| {
                        let v = emslev_cosim::cycles::eigenvector(&a_cl, lam).unwrap_or_default();
                        let pivot = if !v.is_empty() && v[0].norm() > 1e-12 * v.norm() {
                            v[0]
                        } else {
                            v.iter()
                                .copied()
                                .max_by(|a, b| a.norm().total_cmp(&b.norm()))
                                .unwrap_or(analysis::Complex::new(1.0, 0.0))
                        };
                        // A real eigenvalue has a real vector: drop the rounding's imaginary parts.
                        v.iter()
                            .map(|c| c / pivot)
                            .map(|c| {
                                if lam.im == 0.0 {
                                    analysis::Complex::new(c.re, 0.0)
                                } else {
                                    c
                                }
                            })
                            .collect()
                    })
                    .collect()
            } else {
                Vec::new()
            };
            let mut v = json!({
                "model": s.model.kind.name(),
                "open_loop": open_loop || !m.has_input(),
                "kp": g.kp, "kd": g.kd, "ki": g.ki,
                "eigenvalues": e.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
                "stable": stable,
            });
            if vectors {
                v["states"] = json!(names);
                v["eigenvectors"] = json!(vecs
                    .iter()
                    .map(|v| v.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>())
                    .collect::<Vec<_>>());
            }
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
                for (k, c) in e.iter().enumerate() {
                    t += &format!("  {:+.6} {:+.6}j\n", c.re, c.im);
                    if let Some(v) = vecs.get(k) {
                        t += &format!(
                            "      vector [{}]\n",
                            v.iter()
                                .zip(&names)
                                .map(|(c, n)| if c.im == 0.0 {
                                    format!("{n} {:+.6}", c.re)
                                } else {
                                    format!("{n} {:+.6}{:+.6}j", c.re, c.im)
                                })
                                .collect::<Vec<_>>()
                                .join(", ")
                        );
                    }
                }
                t += &format!("  {}\n", if stable { "stable" } else { "unstable" });
                t
            })
        }
        Analyze::Stability { s: a, kd } => {
            let s = load_thesis(&a, "analyze stability")?;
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
            let s = load_thesis(&a, "analyze stability-map")?;
            controlled(&s)?;
            let (csv_out, png_out) = (
                create_out(csv.as_ref(), "--csv")?,
                create_out(png.as_ref(), "--png")?,
            );
            let l = Linear::of(&Model::from_scenario(&s));
            let cells = kp.n.saturating_mul(kd.n);
            if cells > MAX_MAP_CELLS {
                return Err(usage(format!(
                    "--kp/--kd: {} × {} = {cells} cells; a stability map holds at most {MAX_MAP_CELLS} (4 000 × 4 000)",
                    kp.n, kd.n
                )));
            }
            let lines = lines.unwrap_or(kd.n.max(200));
            if lines > 100_000 {
                return Err(usage(format!("--lines {lines}: at most 100000")));
            }
            let map = analysis::stability_map(&l, kp, kd, s.controller.ki, lines)?;
            if let Some(mut w) = csv_out {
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
                w.finish().map_err(file_err)?;
            }
            if let Some(o) = png_out {
                plot::stability_map_png(&map, s.model.kind.name(), o)?;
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
        Analyze::Sampled {
            s: a,
            period_ticks,
            delay_ticks,
            kd,
            max_delay_ticks,
        } => sampled(&a, period_ticks, delay_ticks, kd, max_delay_ticks),
        Analyze::DelayMargin(a) => {
            let s = load_thesis(&a, "analyze delay-margin")?;
            controlled(&s)?;
            let m = Model::from_scenario(&s);
            let l = Linear::of(&m);
            let g = Gains::of(&m);
            let d = analysis::delay_margin(&l, g).map_err(usage)?;
            let th = emslev_cosim::delay::DelayedLoop::new(
                &l,
                g,
                emslev_cosim::delay::Placement::Thesis,
            )
            .and_then(|t| t.margin())
            .map_err(usage)?;
            let v = json!({
                "model": s.model.kind.name(),
                "kp": g.kp, "kd": g.kd, "ki": g.ki,
                "placement": "output",
                "meaning": emslev_cosim::delay::Placement::Output.meaning(),
                "delay_margin_s": d.delay_margin_s,
                "crossover_rad_s": d.crossover_rad_s,
                "taylor_delay_margin_s": d.taylor_delay_margin_s,
                "tick_s": s.sim.tick_s,
                "delay_margin_ticks": d.delay_margin_s.map(|t| t / s.sim.tick_s),
                "thesis_placement": {
                    "meaning": emslev_cosim::delay::Placement::Thesis.meaning(),
                    "delay_margin_s": th.delay_margin_s,
                    "crossover_rad_s": th.crossover_rad_s,
                    "taylor_delay_margin_s": th.taylor_delay_margin_s,
                    "ratio_to_output": match (th.delay_margin_s, d.delay_margin_s) { (Some(a), Some(b)) => Some(a / b), _ => None },
                },
            });
            let us = |t: Option<f64>| {
                t.map_or("none (no delay destabilises)".to_string(), |t| {
                    format!("{:.3} µs", t * 1e6)
                })
            };
            print(a.json, &v, || {
                format!(
                    "delay margin of the {} loop (K_p {}, K_d {}, K_i {}), dead time on the controller output:\n  exact            {}\n  crossover        {}\n  Taylor (ch. 9)   {}\n  in ticks of {} s: {}\nwith the delay placed as the thesis does (eqs. 9.5–9.7: the current equation's gap and gap-rate terms delayed, back-EMF included):\n  exact            {}\n  crossover        {}\n  Taylor (eq. 9.8) {}\n  ratio to the output placement: {}\n",
                    s.model.kind.name(), g.kp, g.kd, g.ki,
                    us(d.delay_margin_s),
                    fmt_opt(d.crossover_rad_s, "rad/s"),
                    d.taylor_delay_margin_s.map_or("none".into(), |t| format!("{:.3} µs", t * 1e6)),
                    s.sim.tick_s,
                    d.delay_margin_s.map_or("-".into(), |t| format!("{:.2}", t / s.sim.tick_s)),
                    us(th.delay_margin_s),
                    fmt_opt(th.crossover_rad_s, "rad/s"),
                    th.taylor_delay_margin_s.map_or("none".into(), |t| format!("{:.3} µs", t * 1e6)),
                    match (th.delay_margin_s, d.delay_margin_s) { (Some(a), Some(b)) => format!("{:.3}", a / b), _ => "-".into() },
                )
            })
        }
        Analyze::Hopf {
            s: a,
            kd,
            past,
            max_duration_s,
        } => {
            let s = load_thesis(&a, "analyze hopf")?;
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
                emslev_cosim::study::hopf_study(&s, kd, past, max_duration_s).map_err(
                    |e| match e {
                        emslev_cosim::study::StudyError::NoHopf { .. } => usage(e),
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
                            "  simulated cycle  gap amplitude {:.4} mm, period {} ({})\n",
                            c.amplitude_m * 1e3,
                            c.period_s.map_or("-".into(), |p| format!("{p:.4} s")),
                            if c.settled {
                                "settled".to_string()
                            } else {
                                format!(
                                    "not settled: amplitude still grows at {:.4} 1/s; raise --max-duration-s",
                                    c.growth_rate_per_s
                                )
                            }
                        )
                    }
                    (None, None) => t += "  run too short to measure a cycle\n",
                }
                if let Some(nf) = &h.normal_form {
                    t += &format!(
                        "  normal form      l1 = {:.6e} ({}), Re c1 = {:.6e} 1/s, dα/dK_p = {:.4e}\n",
                        nf.l1, nf.kind, nf.re_c1, nf.dalpha_dkp
                    );
                    t += &match nf.predicted_amplitude_m {
                        Some(a) => format!("  predicted cycle  gap amplitude {:.4} mm at K_p = {:.4} (small-amplitude theory)\n", a * 1e3, h.kp_simulated),
                        None => format!("  predicted cycle  none at K_p = {:.4}: a subcritical point has its small cycle on the stable side\n", h.kp_simulated),
                    };
                }
                if let Some(c) = &h.cycles {
                    let list = |t: &mut String, kp: f64, os: &[emslev_cosim::cycles::Orbit]| {
                        if os.is_empty() {
                            *t += &format!(
                                "  periodic orbits  none on the branch at K_p = {kp:.4}\n"
                            );
                        }
                        for o in os {
                            let mu = o.multipliers.first().map_or(0.0, |m| m.norm());
                            *t += &format!(
                                "  periodic orbit   K_p = {kp:.4}: gap amplitude {:.4} mm (gap {:.4} … {:.4} mm), period {:.5} s, largest Floquet multiplier |μ| {:.5}: {}\n",
                                o.amplitude * 1e3, o.range[0] * 1e3, o.range[1] * 1e3, o.period_s, mu,
                                if o.stable { "stable" } else { "unstable" }
                            );
                        }
                    };
                    list(&mut t, h.kp_simulated, &c.at_simulated);
                    list(&mut t, c.kp_mirror, &c.at_mirror);
                    for f in &c.folds {
                        t += &format!(
                            "  fold of cycles   K_p = {:.4}, gap amplitude {:.4} mm\n",
                            f.p,
                            f.amplitude * 1e3
                        );
                    }
                    t += &format!(
                        "  branch           {} orbits by shooting from the Hopf point; ended: {}\n",
                        c.branch_points, c.branch_stopped
                    );
                }
                t
            })
        }
    }
}

/// `emslev analyze guideway`.
fn guideway(s: &Scenario, json_mode: bool, speeds: usize) -> Result<()> {
    use emslev_cosim::guideway::{
        continuous_modes, critical_speeds, rail_offset_for_inertia, simply_supported_omega,
    };
    let gw = &s.guideway;
    let geom = gw.geometry();
    let sec = geom.section();
    let given = gw.bending_stiffness_n_m2.is_some();
    let (ei, mp) = gw.beam();
    let l = gw.span_m;
    let two_pi = 2.0 * std::f64::consts::PI;
    let n = gw.modes;
    let ss: Vec<f64> = (1..=n)
        .map(|i| simply_supported_omega(i, l, ei, mp) / two_pi)
        .collect();
    // The layout's beams, or (simply supported) a continuous beam of spans_per_beam ≥ 2 spans
    // beside it for comparison.
    let k = match gw.layout {
        emslev_cosim::scenario::GuidewayLayout::Continuous => gw.spans_per_beam,
        emslev_cosim::scenario::GuidewayLayout::SimplySupported => gw.spans_per_beam.max(2),
    };
    let cont = continuous_modes(k, l, ei, mp, n * k);
    let f1 = ss[0];
    let v = critical_speeds(f1, l, speeds);
    // The thesis's arithmetic, recomputed from its own formulas (§3.1, eqs. 3.1–3.7).
    let sdof_k = 48.0 * ei / l.powi(3);
    let sdof_m = mp * 1.0;
    let sdof_f = (sdof_k / sdof_m).sqrt() / two_pi;
    let (b, h) = (gw.rail_width_m, gw.rail_height_m);
    let k_rail = 48.0 * gw.youngs_modulus_pa * (b * h.powi(3) / 12.0) / l.powi(3);
    let m_rail = b * h * gw.density_kg_m3;
    let c_beam = 2.0 * 0.005 * (k_rail * m_rail * l).sqrt();
    let c_tube =
        0.03 * sec.tube_area_m2 * l * 1.27 * (1.0 - gw.tube_wall_m / gw.tube_inner_radius_m);
    let c_eq = 2.0 * c_beam + c_tube;
    let c_eq_thesis = 2.0 * 32.2492 + 0.2250;
    let xi_eq = c_eq_thesis / (2.0 * (1.2892e8 * 1941.7f64).sqrt());
    let d_for_035 = rail_offset_for_inertia(&geom, 0.35);
    let value = json!({
        "section": if given { Value::Null } else { serde_json::to_value(sec)? },
        "bending_stiffness_n_m2": ei,
        "mass_per_m_kg": mp,
        "span_m": l,
        "layout": match gw.layout {
            emslev_cosim::scenario::GuidewayLayout::SimplySupported => "simply-supported",
            emslev_cosim::scenario::GuidewayLayout::Continuous => "continuous",
        },
        "simply_supported_hz": ss,
        "continuous": {
            "spans_per_beam": k,
            "frequencies_hz": cont.iter().map(|m| m.frequency_hz()).collect::<Vec<_>>(),
            "beta_l": cont.iter().map(|m| m.beta_l()).collect::<Vec<_>>(),
        },
        "critical_speeds_m_s": v,
        "thesis": {
            "sdof_stiffness_n_m": sdof_k,
            "sdof_mass_kg": sdof_m,
            "sdof_frequency_hz": sdof_f,
            "sdof_over_first_bending": sdof_f / f1,
            "c_beam_from_eq_3_4": c_beam,
            "c_beam_printed": 32.2492,
            "c_tube_from_eq_3_5": c_tube,
            "c_eq_from_its_parts": c_eq,
            "damping_ratio_from_eq_3_7_c_eq": xi_eq,
            "damping_ratio_printed": 0.01,
            "rail_offset_for_i_eq_0_35_m": d_for_035,
        },
    });
    print(json_mode, &value, || {
        let mut t = String::new();
        let list = |f: &[f64]| {
            f.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if given {
            t += &format!(
                "guideway: EI {ei:.5e} N·m², mass per metre {mp:.2} kg/m (given), span {l} m\n"
            );
        } else {
            t += &format!(
                "guideway: tube r {} m, wall {} m; two rails {} × {} m at {} m from the axis; E {:.4e} Pa, ρ {} kg/m³\n",
                geom.inner_radius_m, geom.wall_m, b, h, geom.rail_offset_m, geom.youngs_modulus_pa, geom.density_kg_m3
            );
            t += &format!(
                "  area        tube {:.6} m², rails {:.6} m² → mass per metre {:.2} kg/m\n  inertia     tube {:.5} m⁴, rails {:.5} m⁴ → I {:.5} m⁴, EI {:.5e} N·m²\n  span        {l} m\n",
                sec.tube_area_m2, sec.rail_area_m2, mp, sec.tube_inertia_m4, sec.rail_inertia_m4, sec.inertia_m4, ei
            );
        }
        t += &format!("simply supported span: f_n = {} Hz\n", list(&ss));
        t += &format!(
            "continuous over {k} spans: f = {} Hz (βL = {})\n",
            list(&cont.iter().map(|m| m.frequency_hz()).collect::<Vec<_>>()),
            list(&cont.iter().map(|m| m.beta_l()).collect::<Vec<_>>())
        );
        t += "critical speeds of a moving load, 2·f₁·L/i:";
        for (i, v) in v.iter().enumerate() {
            t += &format!("  i={} {:.1} m/s ({:.0} km/h)", i + 1, v, v * 3.6);
        }
        t += "\nthe thesis's arithmetic (§3.1), recomputed from its formulas:\n";
        t += &format!(
            "  SDOF beam: k_eq = 48EI/L³ = {sdof_k:.5e} N/m with M_eq = m' × 1 m = {sdof_m:.1} kg (eq. 3.1, l = 1 m, not a modal mass) → {sdof_f:.2} Hz, {:.2} × the span's first bending frequency {f1:.2} Hz\n",
            sdof_f / f1
        );
        t += &format!(
            "  c_beam (eq. 3.4) = 2·0.005·√(k_rail·M_rail·L) = {c_beam:.4} N·s/m; the thesis prints 32.2492\n  c_tube (eq. 3.5) = {c_tube:.4} N·s/m (printed 0.2250); c_eq = 2 c_beam + c_tube = {c_eq:.4} N·s/m\n"
        );
        t += &format!(
            "  ξ_eq: its own c_eq = 64.7234 N·s/m gives c_eq/(2√(k_eq M_eq)) = {xi_eq:.3e}; the thesis takes 0.01 (eq. 3.7 adds two damping ratios instead)\n"
        );
        t += &format!(
            "  I_eq: the rails' offset d is not stated; I_eq = 0.35 m⁴ (eq. 3.2) needs d = {} m, k_eq = 1.2892e8 N/m (eq. 3.3) needs 0.866 m (the default)\n",
            d_for_035.map_or("-".into(), |d| format!("{d:.4}"))
        );
        t
    })
}

/// Most samples `analyze irregularity` takes.
const MAX_PROFILE_SAMPLES: f64 = 1e8;

/// `emslev analyze irregularity`.
fn irregularity(
    s: &Scenario,
    json_mode: bool,
    length_m: f64,
    step_m: f64,
    csv: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::irregularity::psd_variance;
    use emslev_cosim::scenario::IrregularityKind;
    if !(length_m.is_finite() && length_m > 0.0 && step_m.is_finite() && step_m > 0.0) {
        return Err(usage(format!(
            "--length-m {length_m}, --step-m {step_m}: both must be positive"
        )));
    }
    let n = (length_m / step_m).floor();
    if n > MAX_PROFILE_SAMPLES {
        return Err(usage(format!(
            "--length-m / --step-m = {n:.3e} samples; at most 1e8"
        )));
    }
    let n = n as usize;
    let ir = &s.irregularity;
    let p = ir.profile(s.guideway.span_m);
    let mut out = create_out(csv.as_ref(), "--csv")?;
    if let Some(w) = out.as_mut() {
        writeln!(w, "x_m,p_m")?;
    }
    let (mut sum2, mut peak) = (0.0f64, 0.0f64);
    for i in 0..=n {
        let x = i as f64 * step_m;
        let v = p.at(x);
        sum2 += v * v;
        peak = peak.max(v.abs());
        if let Some(w) = out.as_mut() {
            writeln!(w, "{x},{v}")?;
        }
    }
    if let Some(w) = out {
        w.finish().map_err(file_err)?;
    }
    let sampled_rms = (sum2 / (n + 1) as f64).sqrt();
    let two_pi = 2.0 * std::f64::consts::PI;
    let band = (two_pi / ir.max_wavelength_m, two_pi / ir.min_wavelength_m);
    let psd_rms = (ir.kind == IrregularityKind::Random)
        .then(|| psd_variance(ir.a_v(), band.0, band.1).sqrt());
    let kind = match ir.kind {
        IrregularityKind::None => "none",
        IrregularityKind::Sine => "sine",
        IrregularityKind::JointStep => "joint-step",
        IrregularityKind::Random => "random",
    };
    let v = json!({
        "kind": kind,
        "rms_m": p.variance().sqrt(),
        "psd_rms_m": psd_rms,
        "sampled_rms_m": sampled_rms,
        "peak_m": peak,
        "a_v_m_rad": (ir.kind == IrregularityKind::Random).then(|| ir.a_v()),
        "band_rad_m": (ir.kind == IrregularityKind::Random).then_some([band.0, band.1]),
        "samples": n + 1,
    });
    print(json_mode, &v, || {
        let mut t = format!("rail irregularity: {kind}\n");
        if let Some(r) = psd_rms {
            t += &format!(
                "  PSD S(Ω) = A_v Ω_c²/((Ω²+Ω_c²)Ω²), A_v {:.4e} m·rad, Ω_c 0.8242 rad/m; band {:.4}–{:.4} rad/m (wavelengths {}–{} m), {} cosines, seed {}\n  rms from the PSD's integral over the band {:.4} mm\n",
                ir.a_v(), band.0, band.1, ir.min_wavelength_m, ir.max_wavelength_m, ir.components, ir.seed, r * 1e3
            );
        }
        t += &format!(
            "  rms of the profile {:.4} mm; sampled over {length_m} m every {step_m} m: rms {:.4} mm, peak {:.4} mm\n",
            p.variance().sqrt() * 1e3,
            sampled_rms * 1e3,
            peak * 1e3
        );
        t
    })
}

/// The spectral abscissa of the standing loop of a scenario (`None`: no fixed point).
fn standing_abscissa(s: &emslev_cosim::Scenario) -> Option<f64> {
    let l = emslev_cosim::vehicle::StandingLoop::of(s);
    let e = l.eigenvalues().ok()?;
    e.iter().map(|c| c.re).reduce(f64::max)
}

/// `analyze standing`.
fn standing(
    a: &crate::ScenarioArgs,
    gain: Option<emslev_cosim::study::SweepAxis>,
    show: usize,
) -> Result<()> {
    use emslev_cosim::vehicle::StandingLoop;
    let s = load(a)?;
    if s.model.kind != emslev_cosim::ModelKind::Guideway {
        return Err(usage(format!(
            "analyze standing analyses the guideway model; this scenario's model.kind is `{}` (analyze eigen and analyze stability cover it)",
            s.model.kind.name()
        )));
    }
    let l = StandingLoop::of(&s);
    let eig = l.eigenvalues().map_err(anyhow::Error::msg)?;
    let abscissa = eig.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    let mut right: Vec<_> = eig.clone();
    right.sort_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
    let text_base = s.to_toml();
    let mut sweep = Vec::new();
    let mut intervals: Vec<(Option<f64>, Option<f64>)> = Vec::new();
    if let Some(g) = &gain {
        if g.range.n > 2000 {
            return Err(usage(format!("--gain: {} points; at most 2000", g.range.n)));
        }
        let at = |v: f64| -> Result<Option<f64>> {
            let sc = emslev_cosim::Scenario::from_toml_str(
                &text_base,
                "the scenario",
                &[format!("{}={v}", g.key)],
            )
            .map_err(usage)?;
            Ok(standing_abscissa(&sc))
        };
        let vals = g.range.values();
        for &v in &vals {
            sweep.push((v, at(v)?));
        }
        // Bisect every sign change of the spectral abscissa between neighbours.
        let mut start: Option<f64> = sweep
            .first()
            .and_then(|p| p.1)
            .filter(|x| *x < 0.0)
            .map(|_| f64::NEG_INFINITY);
        for w in sweep.windows(2) {
            let ((x0, a0), (x1, a1)) = (w[0], w[1]);
            let (Some(a0), Some(a1)) = (a0, a1) else {
                continue;
            };
            if (a0 < 0.0) == (a1 < 0.0) {
                continue;
            }
            let (mut lo, mut hi) = (x0, x1);
            for _ in 0..60 {
                // At a real root through 0 the fixed point's Jacobian is singular: where
                // Newton fails at the middle, try beside it.
                let mut probe = None;
                for f in [0.5, 0.3, 0.7] {
                    let mid = lo + f * (hi - lo);
                    if let Some(am) = at(mid)? {
                        probe = Some((mid, am));
                        break;
                    }
                }
                match probe {
                    Some((mid, am)) if (am < 0.0) == (a0 < 0.0) => lo = mid,
                    Some((mid, _)) => hi = mid,
                    None => break,
                }
                if (hi - lo).abs() <= 1e-9 * hi.abs().max(lo.abs()).max(1e-300) {
                    break;
                }
            }
            let b = 0.5 * (lo + hi);
            if a0 >= 0.0 {
                start = Some(b);
            } else {
                intervals.push((start.filter(|x| x.is_finite()), Some(b)));
                start = None;
            }
        }
        if let Some(st) = start {
            intervals.push((Some(st).filter(|x| x.is_finite()), None));
        }
    }
    let names = l.state_names();
    let v = json!({
        "states": l.dim(),
        "state_names": names,
        "spectral_abscissa_per_s": abscissa,
        "stable": abscissa < 0.0,
        "eigenvalues": right.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
        "gain": gain.as_ref().map(|g| g.key.clone()),
        "sweep": sweep.iter().map(|(v, a)| json!({"value": v, "spectral_abscissa_per_s": a})).collect::<Vec<_>>(),
        "stable_intervals": intervals.iter().map(|(lo, hi)| json!({"from": lo, "to": hi})).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "standing vehicle: {} magnets at x = {:.3} m over {} ({} modes per beam): {} states\n  spectral abscissa {:.6} 1/s: {}\n  rightmost eigenvalues (1/s; frequency Hz, damping ratio):\n",
            s.vehicle.magnets_m.len(),
            emslev_cosim::vehicle::Vehicle::of(&s).entry_m,
            match s.guideway.layout {
                emslev_cosim::scenario::GuidewayLayout::SimplySupported => "simply supported spans".to_string(),
                emslev_cosim::scenario::GuidewayLayout::Continuous => format!("continuous beams of {} spans", s.guideway.spans_per_beam),
            },
            s.guideway.modes,
            l.dim(),
            abscissa,
            if abscissa < 0.0 { "stable" } else { "UNSTABLE" }
        );
        for c in right.iter().filter(|c| c.im >= 0.0).take(show) {
            let w = c.norm();
            t += &format!(
                "    {:>+14.6} {:>+14.6}i   {:>9.3} Hz  ζ {:>+.5}\n",
                c.re,
                c.im,
                c.im / (2.0 * std::f64::consts::PI),
                if w > 0.0 { -c.re / w } else { 0.0 }
            );
        }
        if let Some(g) = &gain {
            t += &format!("  {} swept over {} points:\n", g.key, sweep.len());
            if intervals.is_empty() {
                t += "    no stable value on the grid\n";
            }
            for (lo, hi) in &intervals {
                t += &format!(
                    "    stable for {} < {} < {}\n",
                    lo.map_or("(below the grid)".to_string(), |x| format!("{x:.6}")),
                    g.key,
                    hi.map_or("(above the grid)".to_string(), |x| format!("{x:.6}"))
                );
            }
        }
        t
    })
}

/// Closed-loop eigenvalues of a scenario at its fixed point (thesis models: analytic Jacobian
/// at the equilibrium; guideway: the standing loop).
fn closed_eigenvalues(
    s: &emslev_cosim::Scenario,
) -> std::result::Result<Vec<emslev_cosim::analysis::Complex<f64>>, String> {
    if s.model.kind == emslev_cosim::ModelKind::Guideway {
        return emslev_cosim::vehicle::StandingLoop::of(s).eigenvalues();
    }
    let m = Model::from_scenario(s);
    let l = Linear::of(&m);
    Ok(analysis::eigenvalues(&l.closed_matrix(Gains::of(&m))))
}

/// Bisects a sign change of `f` between `lo` (sign of `f_lo`) and `hi` to 1e-10 relative.
fn bisect_sign(
    f: &dyn Fn(f64) -> Result<Option<f64>>,
    mut lo: f64,
    mut hi: f64,
    f_lo_negative: bool,
) -> Result<f64> {
    for _ in 0..80 {
        let mut probe = None;
        for frac in [0.5, 0.3, 0.7] {
            let mid = lo + frac * (hi - lo);
            if let Some(v) = f(mid)? {
                probe = Some((mid, v));
                break;
            }
        }
        match probe {
            Some((mid, v)) if (v < 0.0) == f_lo_negative => lo = mid,
            Some((mid, _)) => hi = mid,
            None => break,
        }
        if (hi - lo).abs() <= 1e-10 * hi.abs().max(lo.abs()).max(1e-300) {
            break;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// `analyze locus`.
fn locus(
    a: &crate::ScenarioArgs,
    param: &emslev_cosim::study::SweepAxis,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    let base = load(a)?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    if param.range.n > 5000 {
        return Err(usage(format!(
            "--param: {} values; at most 5000",
            param.range.n
        )));
    }
    let text = base.to_toml();
    let scenario_at = |v: f64| -> Result<emslev_cosim::Scenario> {
        emslev_cosim::Scenario::from_toml_str(
            &text,
            "the scenario",
            &[format!("{}={v}", param.key)],
        )
        .map_err(usage)
    };
    let values = param.range.values();
    let mut rows: Vec<(f64, Vec<emslev_cosim::analysis::Complex<f64>>)> = Vec::new();
    for &v in &values {
        let sc = scenario_at(v)?;
        let e = closed_eigenvalues(&sc).unwrap_or_default();
        rows.push((v, e));
    }
    let abscissa = |v: f64| -> Result<Option<f64>> {
        let sc = scenario_at(v)?;
        Ok(closed_eigenvalues(&sc)
            .ok()
            .and_then(|e| e.iter().map(|c| c.re).reduce(f64::max)))
    };
    let mut crossings = Vec::new();
    for w in rows.windows(2) {
        let a0 = w[0].1.iter().map(|c| c.re).reduce(f64::max);
        let a1 = w[1].1.iter().map(|c| c.re).reduce(f64::max);
        let (Some(a0), Some(a1)) = (a0, a1) else {
            continue;
        };
        if (a0 < 0.0) != (a1 < 0.0) {
            let x = bisect_sign(&abscissa, w[0].0, w[1].0, a0 < 0.0)?;
            let e = closed_eigenvalues(&scenario_at(x)?).unwrap_or_default();
            let omega = e
                .iter()
                .max_by(|p, q| p.re.total_cmp(&q.re))
                .map_or(0.0, |c| c.im.abs());
            crossings.push((
                x,
                omega,
                if a0 < 0.0 {
                    "becomes unstable"
                } else {
                    "becomes stable"
                },
            ));
        }
    }
    if let Some(mut csv_w) = csv_out {
        let mut t = format!("{},index,re,im\n", param.key);
        for (v, e) in &rows {
            for (i, c) in e.iter().enumerate() {
                t += &format!("{v},{i},{},{}\n", c.re, c.im);
            }
        }
        csv_w.write_all(t.as_bytes())?;
        csv_w.finish().map_err(file_err)?;
    }
    if let Some(p) = png_out {
        plot::locus_png(
            &param.key,
            &rows,
            &crossings.iter().map(|c| c.0).collect::<Vec<_>>(),
            p,
        )?;
    }
    let v = json!({
        "model": base.model.kind.name(),
        "param": param.key,
        "points": rows.iter().map(|(v, e)| json!({
            "value": v,
            "eigenvalues": e.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
            "spectral_abscissa_per_s": e.iter().map(|c| c.re).reduce(f64::max),
        })).collect::<Vec<_>>(),
        "crossings": crossings.iter().map(|(x, w, k)| json!({"value": x, "omega_rad_s": w, "what": k})).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "root locus of the {} model over {} = {} … {} ({} values)\n  {:>14}  {:>14}  rightmost eigenvalue\n",
            base.model.kind.name(),
            param.key,
            param.range.start,
            param.range.end,
            rows.len(),
            param.key,
            "abscissa 1/s"
        );
        for (v, e) in &rows {
            match e.iter().max_by(|p, q| {
                p.re.total_cmp(&q.re)
                    .then(p.im.abs().total_cmp(&q.im.abs()))
            }) {
                Some(c) => {
                    t += &format!(
                        "  {v:>14.6}  {:>+14.6}  {:+.6} {:+.6}j\n",
                        c.re,
                        c.re,
                        c.im.abs()
                    )
                }
                None => t += &format!("  {v:>14.6}  no fixed point\n"),
            }
        }
        for (x, w, k) in &crossings {
            t += &format!("  {} = {x:.6}: {k} (ω = {w:.4} rad/s)\n", param.key);
        }
        if let Some(p) = &csv {
            t += &format!("csv: {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("png: {}\n", p.display());
        }
        t
    })
}

/// `analyze cycles`.
fn cycles(
    a: &crate::ScenarioArgs,
    param: &emslev_cosim::study::SweepAxis,
    max_points: usize,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::cycles::{
        continue_from_hopf, lyapunov, ContinueOptions, Flow, ModelFlow, ShootOptions,
    };
    let base = load_thesis(a, "analyze cycles")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    controlled(&base)?;
    if !(2..=5000).contains(&param.range.n) {
        return Err(usage(format!(
            "--param: {} values; between 2 and 5000",
            param.range.n
        )));
    }
    if !(3..=5000).contains(&max_points) {
        return Err(usage(format!(
            "--max-points {max_points}: between 3 and 5000"
        )));
    }
    let text = base.to_toml();
    let scenario_at = |v: f64| -> Result<emslev_cosim::Scenario> {
        emslev_cosim::Scenario::from_toml_str(
            &text,
            "the scenario",
            &[format!("{}={v}", param.key)],
        )
        .map_err(usage)
    };
    let values = param.range.values();
    // Every value of the grid must be a valid scenario (the constraints are intervals, so the
    // values between them are too).
    let layout = Model::from_scenario(&base).active();
    for &v in &values {
        if Model::from_scenario(&scenario_at(v)?).active() != layout {
            return Err(usage(format!(
                "{} = {v} changes the model's state (K_i from 0 adds the integral); vary another value",
                param.key
            )));
        }
    }
    let make = |v: f64| Model::from_scenario(&scenario_at(v).expect("validated over the range"));
    let p0 = values[0];
    let f = ModelFlow::new(make, p0);
    let abscissa = |v: f64| -> Option<f64> {
        let x = f.equilibrium(v);
        analysis::eigenvalues(&f.jacobian(v, &x))
            .iter()
            .map(|c| c.re)
            .reduce(f64::max)
    };
    let eq: Vec<(f64, Option<f64>)> = values.iter().map(|&v| (v, abscissa(v))).collect();
    let mut hopfs = Vec::new();
    for w in eq.windows(2) {
        let (Some(a0), Some(a1)) = (w[0].1, w[1].1) else {
            continue;
        };
        if (a0 < 0.0) == (a1 < 0.0) {
            continue;
        }
        let g = |v: f64| -> Result<Option<f64>> { Ok(abscissa(v)) };
        let x = bisect_sign(&g, w[0].0, w[1].0, a0 < 0.0)?;
        let xe = f.equilibrium(x);
        match lyapunov(&f, x, &xe, &|p| f.alpha(p)) {
            Ok(nf) if nf.re_lambda.abs() < 1e-6 * nf.omega_rad_s.max(1.0) => hopfs.push(nf),
            // A real eigenvalue crossed: a fold of equilibria or a transcritical point, no cycle.
            _ => {}
        }
    }
    let (lo, hi) = (
        param.range.start.min(param.range.end),
        param.range.start.max(param.range.end),
    );
    let d0 = base.magnet.target_gap_m;
    let bar = indicatif::ProgressBar::new((hopfs.len() * max_points) as u64);
    if a.json || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let branches: Vec<_> = hopfs
        .into_iter()
        .map(|nf| {
            continue_from_hopf(
                &f,
                nf,
                &ContinueOptions {
                    p_range: [lo, hi],
                    observe_range: [0.02 * d0, 3.0 * d0],
                    max_points,
                    first_r: 1e-3,
                    shoot: ShootOptions::default(),
                },
                &mut |_| bar.inc(1),
            )
        })
        .collect();
    bar.finish_and_clear();
    if let Some(mut csv_w) = csv_out {
        let mut t = format!(
            "branch,{},amplitude_m,gap_min_m,gap_max_m,period_s,max_multiplier,stable\n",
            param.key
        );
        for (k, b) in branches.iter().enumerate() {
            for o in &b.orbits {
                t += &format!(
                    "{k},{},{},{},{},{},{},{}\n",
                    o.p,
                    o.amplitude,
                    o.range[0],
                    o.range[1],
                    o.period_s,
                    o.multipliers.first().map_or(0.0, |m| m.norm()),
                    o.stable
                );
            }
        }
        csv_w.write_all(t.as_bytes())?;
        csv_w.finish().map_err(file_err)?;
    }
    if let Some(p) = png_out {
        plot::bifurcation_png(&param.key, &eq, &branches, p)?;
    }
    let v = json!({
        "model": base.model.kind.name(),
        "param": param.key,
        "equilibrium": eq.iter().map(|(v, a)| json!({"value": v, "spectral_abscissa_per_s": a})).collect::<Vec<_>>(),
        "branches": branches.iter().map(|b| json!({
            "hopf": {"value": b.hopf.p, "omega_rad_s": b.hopf.omega_rad_s, "l1": b.hopf.l1,
                     "re_c1": b.hopf.re_c1, "dalpha_dp": b.hopf.dalpha_dp, "kind": b.hopf.kind},
            "orbits": b.orbits,
            "folds": b.folds,
            "stopped": b.stopped,
        })).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "periodic orbits of the {} model over {} = {} … {}\n",
            base.model.kind.name(),
            param.key,
            param.range.start,
            param.range.end
        );
        if branches.is_empty() {
            t += "  no Hopf point of the equilibrium in the range\n";
        }
        for (k, b) in branches.iter().enumerate() {
            let h = &b.hopf;
            t += &format!(
                "branch {k}: Hopf point at {} = {:.6} (ω = {:.4} rad/s), l1 = {:.4e}: {}\n",
                param.key, h.p, h.omega_rad_s, h.l1, h.kind
            );
            t += &format!(
                "  {:>14}  {:>12}  {:>19}  {:>10}  {:>9}  stability\n",
                param.key, "amplitude mm", "gap range mm", "period s", "max |μ|"
            );
            let step = (b.orbits.len() / 25).max(1);
            for (i, o) in b.orbits.iter().enumerate() {
                if i % step != 0 && i + 1 != b.orbits.len() {
                    continue;
                }
                t += &format!(
                    "  {:>14.4}  {:>12.5}  {:>8.4} … {:>8.4}  {:>10.6}  {:>9.5}  {}\n",
                    o.p,
                    o.amplitude * 1e3,
                    o.range[0] * 1e3,
                    o.range[1] * 1e3,
                    o.period_s,
                    o.multipliers.first().map_or(0.0, |m| m.norm()),
                    if o.stable { "stable" } else { "unstable" }
                );
            }
            for fo in &b.folds {
                t += &format!(
                    "  fold of cycles at {} = {:.4}, amplitude {:.4} mm\n",
                    param.key,
                    fo.p,
                    fo.amplitude * 1e3
                );
            }
            t += &format!("  {} orbits; ended: {}\n", b.orbits.len(), b.stopped);
        }
        if let Some(p) = &csv {
            t += &format!("csv: {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("png: {}\n", p.display());
        }
        t
    })
}

/// `analyze delay-spectrum`.
fn delay_spectrum(
    a: &crate::ScenarioArgs,
    delays: GridRange,
    placement: emslev_cosim::delay::Placement,
    roots: usize,
    nodes: usize,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    let s = load_thesis(a, "analyze delay-spectrum")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    controlled(&s)?;
    if !(1..=20).contains(&roots) {
        return Err(usage(format!("--roots {roots}: between 1 and 20")));
    }
    if !(8..=200).contains(&nodes) {
        return Err(usage(format!("--nodes {nodes}: between 8 and 200")));
    }
    if delays.start < 0.0 || delays.end < 0.0 || delays.n > 5000 {
        return Err(usage("--delay-us: delays ≥ 0, at most 5000 values"));
    }
    let m = Model::from_scenario(&s);
    let l = Linear::of(&m);
    let g = Gains::of(&m);
    let dl = emslev_cosim::delay::DelayedLoop::new(&l, g, placement).map_err(usage)?;
    // An unstable loop has no margin, but its roots against the delay still show how far.
    let margin = match dl.margin() {
        Ok(m) => m,
        Err(analysis::AnalysisError::UnstableWithoutDelay { .. }) => analysis::DelayMargin {
            delay_margin_s: None,
            crossover_rad_s: None,
            taylor_delay_margin_s: None,
        },
        Err(e) => return Err(usage(e)),
    };
    let taus: Vec<f64> = delays.values().iter().map(|us| us * 1e-6).collect();
    let rows: Vec<(f64, Vec<analysis::Complex<f64>>)> = taus
        .iter()
        .map(|&t| (t, dl.rightmost_roots(t, nodes, roots)))
        .collect();
    // The first sign change of the rightmost root's real part, bisected.
    let mut crossing = None;
    for w in rows.windows(2) {
        let (Some(a0), Some(a1)) = (w[0].1.first(), w[1].1.first()) else {
            continue;
        };
        if (a0.re < 0.0) != (a1.re < 0.0) {
            let f = |t: f64| -> Result<Option<f64>> { Ok(dl.abscissa(t, nodes)) };
            let t = bisect_sign(&f, w[0].0, w[1].0, a0.re < 0.0)?;
            let w = dl
                .rightmost_roots(t, nodes, 1)
                .first()
                .map_or(0.0, |c| c.im.abs());
            crossing = Some((t, w));
            break;
        }
    }
    if let Some(mut csv_w) = csv_out {
        let mut t = String::from("delay_s,index,re,im\n");
        for (tau, r) in &rows {
            for (i, c) in r.iter().enumerate() {
                t += &format!("{tau},{i},{},{}\n", c.re, c.im);
            }
        }
        csv_w.write_all(t.as_bytes())?;
        csv_w.finish().map_err(file_err)?;
    }
    if let Some(p) = png_out {
        plot::delay_spectrum_png(
            &rows,
            crossing.map(|c| c.0),
            margin.delay_margin_s,
            placement,
            p,
        )?;
    }
    let v = json!({
        "model": s.model.kind.name(),
        "kp": g.kp, "kd": g.kd, "ki": g.ki,
        "placement": placement,
        "meaning": placement.meaning(),
        "nodes": nodes,
        "points": rows.iter().map(|(t, r)| json!({
            "delay_s": t,
            "roots": r.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "crossing_delay_s": crossing.map(|c| c.0),
        "crossing_omega_rad_s": crossing.map(|c| c.1),
        "exact_delay_margin_s": margin.delay_margin_s,
        "exact_crossover_rad_s": margin.crossover_rad_s,
    });
    print(a.json, &v, || {
        let mut t = format!(
            "rightmost roots of the {} loop (K_p {}, K_d {}, K_i {}) against the delay\n  placement: {}\n  {:>10}  rightmost roots (re ± im j, 1/s)\n",
            s.model.kind.name(), g.kp, g.kd, g.ki, placement.meaning(), "delay µs"
        );
        for (tau, r) in &rows {
            t += &format!(
                "  {:>10.3}  {}\n",
                tau * 1e6,
                r.iter()
                    .filter(|c| c.im >= 0.0)
                    .map(|c| if c.im > 0.0 {
                        format!("{:+.4} ± {:.4}j", c.re, c.im)
                    } else {
                        format!("{:+.4}", c.re)
                    })
                    .collect::<Vec<_>>()
                    .join(",  ")
            );
        }
        t += &match crossing {
            Some((d, w)) => format!(
                "  the rightmost root crosses the imaginary axis at {:.4} µs (ω = {:.4} rad/s)\n",
                d * 1e6,
                w
            ),
            None => "  no crossing in the range\n".into(),
        };
        t += &format!(
            "  exact delay margin (|p(jω)| = |n(jω)|): {}\n",
            margin.delay_margin_s.map_or(
                if rows
                    .first()
                    .and_then(|r| r.1.first())
                    .is_some_and(|c| c.re > 0.0)
                {
                    "none: unstable without delay".to_string()
                } else {
                    "none".to_string()
                },
                |m| format!(
                    "{:.4} µs (ω = {:.4} rad/s)",
                    m * 1e6,
                    margin.crossover_rad_s.unwrap_or(0.0)
                )
            )
        );
        if let Some(p) = &csv {
            t += &format!("csv: {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("png: {}\n", p.display());
        }
        t
    })
}

/// `analyze open-loop`.
fn open_loop(
    a: &crate::ScenarioArgs,
    gaps: GridRange,
    rates: GridRange,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    use analysis::{OpenLoopClass, OpenLoopPortrait};
    let s = load_thesis(a, "analyze open-loop")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    if gaps.n * rates.n > 4_000_000 {
        return Err(usage("--gap × --gap-rate: at most 4 000 000 starts"));
    }
    let p = s.params();
    let current = s.initial.current_a.unwrap_or(p.eq_current_a());
    if !(current.is_finite() && current != 0.0) {
        return Err(usage(format!(
            "held current {current} A: must be finite and non-zero"
        )));
    }
    let op = OpenLoopPortrait::new(&p, current);
    let classes: Vec<Vec<OpenLoopClass>> = (0..rates.n)
        .map(|j| {
            (0..gaps.n)
                .map(|i| op.classify(gaps.at(i), rates.at(j), 1e-12))
                .collect()
        })
        .collect();
    let all = [
        OpenLoopClass::FallsAway,
        OpenLoopClass::FallsThrough,
        OpenLoopClass::PulledToRail,
        OpenLoopClass::StuckAtRail,
        OpenLoopClass::Separatrix,
    ];
    let count = |c: OpenLoopClass| classes.iter().flatten().filter(|&&x| x == c).count();
    if let Some(mut csv_w) = csv_out {
        let mut t = String::from("gap_m,gap_rate_m_s,class,region\n");
        for (j, row) in classes.iter().enumerate() {
            for (i, c) in row.iter().enumerate() {
                t += &format!(
                    "{},{},{},{}\n",
                    gaps.at(i),
                    rates.at(j),
                    serde_json::to_value(c)?.as_str().unwrap_or(""),
                    c.number()
                );
            }
        }
        csv_w.write_all(t.as_bytes())?;
        csv_w.finish().map_err(file_err)?;
    }
    if let Some(path) = png_out {
        plot::open_loop_png(&op, &gaps, &rates, &classes, path)?;
    }
    let v = json!({
        "model": "single degree of freedom, current held",
        "current_a": current,
        "saddle_gap_m": op.saddle_m,
        "saddle_energy_m2_s2": op.saddle_energy,
        "eigenvalues_per_s": [-op.eigenvalue_per_s, op.eigenvalue_per_s],
        "eigenvectors": [[1.0, -op.eigenvalue_per_s], [1.0, op.eigenvalue_per_s]],
        "counts": all.iter().map(|&c| (serde_json::to_value(c).unwrap_or_default().as_str().unwrap_or("").to_string(), count(c))).collect::<std::collections::BTreeMap<_, _>>(),
        "gaps_m": gaps.values(),
        "gap_rates_m_s": rates.values(),
        "regions": classes.iter().map(|r| r.iter().map(|c| c.number()).collect::<Vec<_>>()).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "open-loop vehicle, current held at {current:.4} A (thesis §4.1): z̈ = g − K/z², K = C i²/m = {:.6e} m³/s²\n  saddle at gap {:.4} mm, eigenvalues ±{:.4} 1/s, eigenvectors [1, ∓{:.4}] (z, ż)\n  separatrices: ż = ±√(2(E* − V(z))), V(z) = −g z − K/z, E* = V(z*) = {:.6} m²/s²\n",
            op.k, op.saddle_m * 1e3, op.eigenvalue_per_s, op.eigenvalue_per_s, op.saddle_energy
        );
        for (c, what) in [
            (
                OpenLoopClass::FallsAway,
                "below the saddle's energy on the far side: falls away (weight wins)",
            ),
            (
                OpenLoopClass::FallsThrough,
                "above the saddle's energy moving away from the rail: falls away (speed wins)",
            ),
            (
                OpenLoopClass::PulledToRail,
                "carried up over the barrier, strikes the rail",
            ),
            (
                OpenLoopClass::StuckAtRail,
                "trapped on the rail side (or above the rail), strikes it",
            ),
        ] {
            t += &format!("  region {}: {:>7} starts — {what}\n", c.number(), count(c));
        }
        if count(OpenLoopClass::Separatrix) > 0 {
            t += &format!("  on a separatrix: {}\n", count(OpenLoopClass::Separatrix));
        }
        t += "  gap rate [m/s] ↓  gap [mm] → (region number)\n";
        let step_j = (rates.n / 25).max(1);
        let step_i = (gaps.n / 70).max(1);
        for (j, row) in classes.iter().enumerate().rev() {
            if j % step_j != 0 {
                continue;
            }
            t += &format!(
                "  {:>+7.3} {}\n",
                rates.at(j),
                row.iter()
                    .step_by(step_i)
                    .map(|c| char::from(b'0' + c.number()))
                    .collect::<String>()
            );
        }
        if let Some(p) = &csv {
            t += &format!("csv: {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("png: {}\n", p.display());
        }
        t
    })
}

/// `analyze sampled`: the digital controller's loop.
fn sampled(
    a: &ScenarioArgs,
    period_ticks: Option<u64>,
    delay_ticks: Option<u64>,
    kd: Option<f64>,
    max_delay_ticks: u64,
) -> Result<()> {
    use emslev_cosim::sampled;
    let s = load_thesis(a, "analyze sampled")?;
    controlled(&s)?;
    let n = period_ticks.unwrap_or(s.controller.period_ticks);
    if n == 0 || n > emslev_cosim::scenario::MAX_CONTROLLER_PERIOD_TICKS {
        return Err(usage(format!(
            "--period-ticks {n}: must be 1 to {}",
            emslev_cosim::scenario::MAX_CONTROLLER_PERIOD_TICKS
        )));
    }
    if max_delay_ticks == 0 || max_delay_ticks > 20_000 {
        return Err(usage(format!(
            "--max-delay-ticks {max_delay_ticks}: must be 1 to 20000 (each tick of delay is one more state)"
        )));
    }
    let plan = emslev_cosim::latency::LatencyPlan::of(&s);
    let d = delay_ticks.unwrap_or(plan.loop_delay_ticks());
    if d > max_delay_ticks {
        return Err(usage(format!(
            "--delay-ticks {d}: must not exceed --max-delay-ticks {max_delay_ticks}"
        )));
    }
    let kd = finite_arg("kd", kd.unwrap_or(s.controller.kd))?;
    let m = Model::from_scenario(&s);
    let l = Linear::of(&m);
    let h = s.sim.tick_s;
    let t = n as f64 * h;
    let st = sampled::sampled_kp_stability(&l, h, n, d, kd, s.controller.ki).map_err(usage)?;
    let cont = analysis::kp_stability(&l, kd, s.controller.ki).map_err(usage)?;
    let g = Gains::of(&m);
    let sl = sampled::SampledLoop::new(&l, h, n, d).map_err(usage)?;
    let radius = sl.spectral_radius(g);
    let margin = match sampled::sampled_delay_margin(&l, h, n, g, max_delay_ticks) {
        Ok(m) => Some(m),
        Err(analysis::AnalysisError::UnstableWithoutDelay { .. }) => None,
        Err(e) => return Err(usage(e)),
    };
    let cont_margin = analysis::delay_margin(&l, g).ok();
    // Where a root crosses the unit circle: z = 1, z = −1, or a pair at angle ωT.
    let end_json = |c: Option<analysis::Crossing>| match c {
        None => Value::Null,
        Some(c) => json!({
            "kp": c.value,
            "omega_rad_s": c.omega_rad_s,
            "z": if c.omega_rad_s == 0.0 { "1" } else if (c.omega_rad_s * t - std::f64::consts::PI).abs() < 1e-9 { "-1" } else { "pair" },
        }),
    };
    let v = json!({
        "model": s.model.kind.name(),
        "period_ticks": n,
        "period_s": t,
        "sample_rate_hz": 1.0 / t,
        "delay_ticks": d,
        "tick_s": h,
        "kd": kd,
        "ki": s.controller.ki,
        "intervals": st.intervals.iter().map(|iv| json!({"lo": end_json(iv.lo), "hi": end_json(iv.hi)})).collect::<Vec<_>>(),
        "confirmed_by_eigenvalues": st.confirmed_by_eigenvalues,
        "continuous_intervals": cont.intervals.iter().map(interval_json).collect::<Vec<_>>(),
        "gains": {"kp": g.kp, "kd": g.kd, "ki": g.ki},
        "spectral_radius": radius,
        "stable": radius < 1.0,
        "equivalent_abscissa_per_s": radius.ln() / t,
        "critical_delay_ticks": margin.and_then(|m| m.critical_delay_ticks),
        "critical_delay_s": margin.and_then(|m| m.critical_delay_ticks).map(|d| d as f64 * h),
        "delay_searched_to_ticks": margin.map(|m| m.searched_to_ticks),
        "continuous_delay_margin_s": cont_margin.and_then(|m| m.delay_margin_s),
    });
    print(a.json, &v, || {
        let mut o = format!(
            "sampled loop of the {} model: controller every {n} ticks (T = {:.3} µs, {:.1} Hz), zero-order hold, total loop delay {d} ticks ({:.3} µs)\n",
            s.model.kind.name(),
            t * 1e6,
            1.0 / t,
            d as f64 * h * 1e6
        );
        o += &format!("stable K_p at K_d = {kd} (K_i {}):\n", s.controller.ki);
        if st.intervals.is_empty() {
            o += "  none: no K_p stabilises the sampled loop at this K_d\n";
        }
        let end = |c: Option<analysis::Crossing>, inf: &str| match c {
            None => inf.to_string(),
            Some(c) if c.omega_rad_s == 0.0 => format!("{:.4} (z = 1)", c.value),
            Some(c) if (c.omega_rad_s * t - std::f64::consts::PI).abs() < 1e-9 => {
                format!("{:.4} (z = -1)", c.value)
            }
            Some(c) => format!("{:.4} (pair at {:.4} rad/s)", c.value, c.omega_rad_s),
        };
        for iv in &st.intervals {
            o += &format!("  {} < K_p < {}\n", end(iv.lo, "-inf"), end(iv.hi, "+inf"));
        }
        for iv in &cont.intervals {
            o += &format!(
                "  continuous loop, no delay: {} < K_p < {}\n",
                iv.lo.map_or("-inf".into(), |c| format!("{:.4}", c.value)),
                iv.hi.map_or("+inf".into(), |c| format!("{:.4}", c.value))
            );
        }
        o += &format!(
            "  eigenvalue check: {}\n",
            if st.confirmed_by_eigenvalues {
                "agrees"
            } else {
                "DISAGREES"
            }
        );
        o += &format!(
            "at the scenario's gains (K_p {}, K_d {}, K_i {}): spectral radius {:.9} ({}; ln ρ / T = {:.4} 1/s)\n",
            g.kp, g.kd, g.ki, radius,
            if radius < 1.0 { "stable" } else { "unstable" },
            radius.ln() / t
        );
        o += &match margin {
            None => "delay margin: the sampled loop is unstable without delay\n".to_string(),
            Some(m) => match m.critical_delay_ticks {
                Some(c) => format!(
                    "delay margin: unstable from a total loop delay of {c} ticks ({:.3} µs); stable up to {} ticks\n",
                    c as f64 * h * 1e6,
                    c - 1
                ),
                None => format!("delay margin: stable for every total loop delay up to {} ticks\n", m.searched_to_ticks),
            },
        };
        if let Some(cm) = cont_margin.and_then(|m| m.delay_margin_s) {
            o += &format!(
                "  continuous controller: {:.3} µs of dead time on the output ({:.2} ticks)\n",
                cm * 1e6,
                cm / h
            );
        }
        o
    })
}

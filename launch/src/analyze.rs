//! `emslev analyze`: the linear analysis at the fixed point.

/// Largest stability map: 16 M cells (each an eigenvalue problem; ~1 GB of output).
const MAX_MAP_CELLS: usize = 16_000_000;

use crate::{load, plot, print, usage, ScenarioArgs};
use anyhow::{Context, Result};
use clap::Subcommand;
use emslev_cosim::analysis::{self, Gains, GridRange, Interval, Linear};
use emslev_cosim::model::Model;
use emslev_cosim::Scenario;
use serde_json::{json, Value};
use std::path::PathBuf;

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
        Analyze::Equilibrium(a) => {
            let s = load(&a)?;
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

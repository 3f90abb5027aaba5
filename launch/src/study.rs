//! `emslev study`: studies built on many runs (delay, interaction, basin, sweep).

use crate::analyze::controlled;
use crate::simulate::{engine_of, EngineArg};
use crate::{create_out, file_err, load, load_thesis, plot, print, usage, ScenarioArgs};
use anyhow::Result;
use clap::Subcommand;
use emslev_cosim::analysis::GridRange;
use emslev_cosim::table::{Opt, Table};
use std::fmt::Display;

/// Largest sweep grid (points over all axes): 10 M points of a second's run is days of CPU.
pub const MAX_SWEEP_POINTS: usize = 10_000_000;
use emslev_cosim::sim::Engine;
use emslev_sys::{InFile, OutFile};
use serde_json::json;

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
        link: emslev_cosim::study::DelayLink,
        /// Simulated time per run [s] (growth rates near the margin are small).
        #[arg(long, default_value_t = 30.0)]
        duration_s: f64,
        /// Draw growth rate against delay with the margins marked.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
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
        png: Option<OutFile>,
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
        png: Option<OutFile>,
        /// Also trace the edge of the region (bisected between differing neighbours) and name
        /// what lies on it: the negative-current saddle's or an unstable cycle's stable
        /// manifold (thesis §6–7); the unstable cycles at the scenario's gains are drawn.
        #[arg(long)]
        edge: bool,
    },
    /// A constant force crossing the guideway of `[guideway]` (one beam: a simply supported
    /// span, or a continuous beam over `spans_per_beam` spans) at each speed: the dynamic
    /// amplification of the deflection at the first span's middle and the free vibration
    /// left behind (Frýba's moving-load problem, the guideway's validation case).
    MovingLoad {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// Speeds START:END:N [km/h].
        #[arg(long, value_name = "A:B:N", default_value = "50:2500:50")]
        speed_kmh: GridRange,
        /// The force [N].
        #[arg(long, default_value_t = 1.0e5)]
        force_n: f64,
        /// Time step [s] (each mode is stepped exactly; the force's position is held over a
        /// step).
        #[arg(long, default_value_t = 1e-5)]
        step_s: f64,
        /// Write one CSV row per speed.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
    },
    /// A vehicle of the guideway model (`model.kind = "guideway"`) at each speed, in the tick
    /// engine (the co-simulation's exact semantics), in parallel: the guideway's dynamic
    /// amplification of the watched span's mid-span deflection, per magnet the largest gap
    /// deviation and peak current, the car body's vertical acceleration (rms, peak,
    /// Sperling's W_z) and any event (rail contact, falling away). Shardable like `sweep`.
    Speed {
        /// Scenario (`model.kind = "guideway"`).
        #[command(flatten)]
        s: ScenarioArgs,
        /// Speeds START:END:N [km/h].
        #[arg(long, value_name = "A:B:N", default_value = "0:1000:11")]
        speed: GridRange,
        /// Write one CSV row per speed.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
        /// Draw amplification and gap deviation against speed, critical speeds marked.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
        /// Run only the speeds with index % N == I.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
    },
    /// The same vehicle at the same speeds over each track model (docs/GUIDEWAY-MODEL.md,
    /// "Which track model"): the thesis's SDOF beam as one mode per span, simply supported and
    /// continuous Euler–Bernoulli spans, continuous Timoshenko spans, the endless line on
    /// periodic supports (rigid, or `guideway.pillar_*`) and, with `guideway.bed_stiffness_n_m2`,
    /// on its bed: per track and speed the worst gap deviation, peak current, the watched
    /// mid-span's deflection, the ride (acc rms, W_z) and any event, in the tick engine.
    Tracks {
        /// Scenario (`model.kind = "guideway"`).
        #[command(flatten)]
        s: ScenarioArgs,
        /// Speeds START:END:N [km/h].
        #[arg(long, value_name = "A:B:N", default_value = "100:700:4")]
        speed: GridRange,
        /// Write one CSV row per track and speed.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
        /// Draw the worst gap deviation against speed, a line per track.
        #[arg(long, value_name = "FILE")]
        png: Option<OutFile>,
    },
    /// The lateral guidance pair of `[guidance]` through the curve of `[curve]` at each speed
    /// and radius (its transitions and cant as the file says): the largest lateral gap change,
    /// the coil currents, the passenger's lateral acceleration and jerk, the state at the
    /// arc's middle; with `[gust]`, a lateral gust on the body during each run. The nonlinear
    /// lateral loop (docs/LATERAL-MODEL.md), RK4 at sim.tick_s with the voltage held over each
    /// tick, in parallel.
    Curve {
        /// Scenario (with `[guidance]` and `[curve]`).
        #[command(flatten)]
        s: ScenarioArgs,
        /// Speeds START:END:N [km/h].
        #[arg(long, value_name = "A:B:N", default_value = "200:600:5")]
        speed: GridRange,
        /// Radii START:END:N [m] (default: the file's curve.radius_m).
        #[arg(long, value_name = "A:B:N")]
        radius: Option<GridRange>,
        /// Write one CSV row per (speed, radius).
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
    },
    /// The vehicle through the lane switch of `[switch]` at each speed, heave and sway
    /// together in the tick engine (the co-simulation's exact semantics; the levitation
    /// magnets' coupling with `guidance.lev_pole_width_m`), in parallel: the levitation gap,
    /// the lateral gaps to the rails that are there, the coil currents, the passenger's
    /// lateral acceleration, any event; and the highest speed of the sweep up to which every
    /// gap stays within its limit. Each run goes to the end of the switch, its coils' return
    /// and `[curve]`, then --settle-s more.
    Switch {
        /// Scenario (with `[guidance]` and `[switch]`).
        #[command(flatten)]
        s: ScenarioArgs,
        /// Speeds START:END:N [km/h].
        #[arg(long, value_name = "A:B:N", default_value = "120:480:7")]
        speed: GridRange,
        /// Simulated time after the switch and the curve [s].
        #[arg(long, default_value_t = 1.0)]
        settle_s: f64,
        /// The smallest lateral gap allowed [mm] (default: half of guidance.gap_m).
        #[arg(long)]
        min_lateral_gap_mm: Option<f64>,
        /// The largest levitation gap deviation allowed [mm] (default: a third of
        /// magnet.target_gap_m).
        #[arg(long)]
        max_gap_deviation_mm: Option<f64>,
        /// Write one CSV row per speed.
        #[arg(long, value_name = "FILE")]
        csv: Option<OutFile>,
    },
    /// Batch runs over a grid of any scenario keys; one CSV row of metrics per point.
    /// Resumable (points already in the CSV are skipped) and shardable for a batch scheduler.
    Sweep {
        /// Scenario.
        #[command(flatten)]
        s: ScenarioArgs,
        /// An axis KEY=START:END:N (repeatable), e.g. --grid controller.kp=17000:24000:20.
        #[arg(long, value_name = "KEY=A:B:N", required = true)]
        grid: Vec<emslev_cosim::study::SweepAxis>,
        /// CSV file (appended to; existing points are skipped).
        #[arg(long, value_name = "FILE")]
        csv: OutFile,
        /// Run only the points with index % N == I.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Solver.
        #[arg(long, value_enum, default_value_t = EngineArg::Reference)]
        engine: EngineArg,
    },
    /// Merges the CSVs of a sharded `study sweep` or `study speed` (`--shard I/N`, e.g. a
    /// Slurm job array) into one, sorted by point index, after checking that every shard has
    /// the same columns and that no point is missing or doubled.
    Merge {
        /// The merged CSV (written beside itself under a temporary name, then renamed).
        #[arg(long, value_name = "FILE")]
        out: OutFile,
        /// The shards' CSVs.
        #[arg(required = true, value_name = "SHARD.csv")]
        shards: Vec<InFile>,
        /// The sweep's axes as given to `study sweep` (repeatable): the number of points, and
        /// every row's axis values are checked against its index.
        #[arg(long, value_name = "KEY=A:B:N")]
        grid: Vec<emslev_cosim::study::SweepAxis>,
        /// The number of points (instead of --grid; for `study speed`: its --speed N).
        #[arg(long)]
        points: Option<usize>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub(crate) fn study(what: Study) -> Result<()> {
    match what {
        Study::Curve {
            s: a,
            speed,
            radius,
            csv,
        } => curve_study(&a, speed, radius, csv),
        Study::Speed {
            s: a,
            speed,
            csv,
            png,
            shard,
        } => speed_study(&a, speed, csv, png, shard.as_deref()),
        Study::Tracks {
            s: a,
            speed,
            csv,
            png,
        } => crate::tracks::tracks_study(&load(&a)?, a.json, speed, csv, png),
        Study::Switch {
            s: a,
            speed,
            settle_s,
            min_lateral_gap_mm,
            max_gap_deviation_mm,
            csv,
        } => switch_study(
            &a,
            speed,
            settle_s,
            (min_lateral_gap_mm, max_gap_deviation_mm),
            csv,
        ),
        Study::MovingLoad {
            s: a,
            speed_kmh,
            force_n,
            step_s,
            csv,
        } => moving_load(&load(&a)?, a.json, speed_kmh, force_n, step_s, csv),
        Study::Basin {
            s: a,
            gap,
            gap_rate,
            engine,
            png,
            edge,
        } => {
            let s = load_thesis(&a, "study basin")?;
            controlled(&s)?;
            let png_out = create_out(png.as_ref(), "--png")?;
            let b = emslev_cosim::study::basin(&s, gap, gap_rate, engine_of(engine))?;
            let e = edge.then(|| emslev_cosim::study::basin_edge(&s, &b, engine_of(engine)));
            if let Some(o) = png_out {
                plot::basin_png(&b, &s, e.as_ref(), o)?;
            }
            let mut v = serde_json::to_value(&b)?;
            if let Some(e) = &e {
                v["edge"] = serde_json::to_value(e)?;
            }
            print(a.json, &v, || {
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
                if let Some(e) = &e {
                    t += &format!("  edge: {} points bisected; runs from just inside pass the negative-current saddle: {}, follow an unstable cycle: {}, neither: {}\n", e.points.len(), e.via_saddle, e.via_cycle, e.via_neither);
                    if let Some(sd) = e.saddle {
                        t += &format!("  saddle (negative-current fixed point): gap {:.4} mm, current {:+.4} A\n", sd[0] * 1e3, sd[1]);
                    }
                    for c in &e.unstable_cycles {
                        t += &format!("  unstable cycle at these gains: gap amplitude {:.4} mm, period {:.4} s\n", c.amplitude_m * 1e3, c.period_s);
                    }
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
            let s = load_thesis(&a, "study interaction")?;
            controlled(&s)?;
            if !(sample_s.is_finite() && sample_s >= s.sim.tick_s) {
                return Err(usage(format!(
                    "--sample-s = {sample_s}: must be at least sim.tick_s"
                )));
            }
            let png_out = create_out(png.as_ref(), "--png")?;
            let r = emslev_cosim::study::interaction(&s, sample_s)?;
            if let Some(o) = png_out {
                plot::interaction_png(&r, &s, o)?;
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
        Study::Merge {
            out,
            shards,
            grid,
            points,
            json,
        } => merge(&out, &shards, &grid, points, json),
        Study::Delay {
            s: a,
            link,
            duration_s,
            png,
        } => {
            let s = load_thesis(&a, "study delay")?;
            controlled(&s)?;
            if !(duration_s.is_finite() && duration_s > 0.0) {
                return Err(usage(format!(
                    "--duration-s = {duration_s}: must be positive"
                )));
            }
            let png_out = create_out(png.as_ref(), "--png")?;
            let d =
                emslev_cosim::study::delay_study(&s, link, duration_s).map_err(|e| match e {
                    emslev_cosim::study::StudyError::Analysis(x) => usage(x),
                    other => anyhow::Error::new(other),
                })?;
            if let Some(o) = png_out {
                plot::delay_study_png(&d, o)?;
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
                    "delay study, {:?} link, tick {} µs, controller every {} ticks, {} s per run:\n  critical injected delay  {} ticks ({})\n  sampled loop (exact)     {} ticks (analyze sampled)\n  loop delay at critical   {} (injected + half the hold)\n  exact delay margin       {} (continuous controller)\n  Taylor (ch. 9)           {}\n  runs (ticks: growth 1/s):",
                    d.link, d.tick_s * 1e6, d.period_ticks, d.duration_s,
                    d.critical_delay_ticks.map_or("-".into(), |c| c.to_string()), us(d.critical_delay_s),
                    d.sampled_critical_delay_ticks.map_or("-".into(), |c| c.to_string()),
                    us(d.loop_delay_s), us(d.analytic_delay_margin_s), us(d.taylor_delay_margin_s)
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

/// `--shard I/N` as (I, N).
pub(crate) fn parse_shard(shard: Option<&str>) -> Result<(usize, usize)> {
    match shard {
        None => Ok((0, 1)),
        Some(t) => {
            let bad = || usage(format!("--shard {t}: expected I/N with 0 <= I < N"));
            let (i, n) = t.split_once('/').ok_or_else(bad)?;
            let (i, n): (usize, usize) =
                (i.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
            if n == 0 || i >= n {
                return Err(bad());
            }
            Ok((i, n))
        }
    }
}

/// Most speeds of one speed study.
const MAX_SPEEDS: usize = 10_000;

/// `emslev study speed`.
fn speed_study(
    a: &ScenarioArgs,
    speeds: GridRange,
    csv: Option<OutFile>,
    png: Option<OutFile>,
    shard: Option<&str>,
) -> Result<()> {
    use rayon::prelude::*;
    let s = load(a)?;
    if s.model.kind != emslev_cosim::ModelKind::Guideway {
        return Err(usage(format!(
            "study speed runs the guideway model; this scenario's model.kind is `{}` (set model.kind = \"guideway\")",
            s.model.kind.name()
        )));
    }
    let (si, sn) = parse_shard(shard)?;
    if speeds.n > MAX_SPEEDS {
        return Err(usage(format!(
            "--speed: {} speeds; at most {MAX_SPEEDS}",
            speeds.n
        )));
    }
    let v: Vec<(usize, f64)> = (0..speeds.n)
        .filter(|i| i % sn == si)
        .map(|i| (i, speeds.at(i) / 3.6))
        .collect();
    for &(_, x) in &v {
        if !(x.is_finite() && (0.0..=2000.0).contains(&x)) {
            return Err(usage(format!(
                "--speed: {} km/h is outside 0 to 7200 km/h",
                x * 3.6
            )));
        }
        let mut t = s.clone();
        t.vehicle.speed_m_s = x;
        t.validate().map_err(usage)?;
    }
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    let total = v.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let rows: Vec<(usize, emslev_cosim::study::SpeedRow)> = v
        .par_iter()
        .map(|&(i, x)| -> Result<_> {
            let r = emslev_cosim::study::speed_point(&s, x)?;
            let c = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            errln!(
                "speed: {c}/{total} done ({:.1} km/h: amplification {:.4}{})",
                r.speed_kmh,
                r.amplification,
                r.event
                    .as_ref()
                    .map_or(String::new(), |(e, t)| format!(", {e} at {t:.4} s"))
            );
            Ok((i, r))
        })
        .collect::<Result<_>>()?;
    let n = s.vehicle.magnets_m.len();
    let f1 =
        emslev_cosim::vehicle::TrackModes::of(&s).omega_rad_s[0] / (2.0 * std::f64::consts::PI);
    let (critical_what, critical) = emslev_cosim::study::critical_speeds_of(&s);
    let (lo, hi) = (0..speeds.n)
        .map(|i| speeds.at(i))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    let resonances = emslev_cosim::study::passing_resonances(
        &s,
        emslev_cosim::study::LIGHT_DAMPING,
        3,
        (0.9 * lo, 1.1 * hi),
    )?;
    let limit = emslev_cosim::study::voltage_bound(&s);
    if let Some(w) = csv_out {
        let mut cols: Vec<String> = [
            "index",
            "speed_kmh",
            "speed_m_s",
            "max_deflection_m",
            "static_deflection_m",
            "amplification",
        ]
        .map(String::from)
        .to_vec();
        for j in 1..=n {
            cols.push(format!("max_gap_deviation_{j}_m"));
            cols.push(format!("peak_current_{j}_a"));
            cols.push(format!("peak_voltage_{j}_v"));
            cols.push(format!("at_limit_share_{j}"));
        }
        for c in [
            "acc_rms_m_s2",
            "acc_peak_m_s2",
            "sperling_wz",
            "max_stroke_m",
            "event",
            "event_t_s",
            "duration_s",
        ] {
            cols.push(c.into());
        }
        let mut t = Table::new(w, &cols)?;
        for (i, r) in &rows {
            let mut f: Vec<&dyn Display> = vec![
                i,
                &r.speed_kmh,
                &r.speed_m_s,
                &r.max_deflection_m,
                &r.static_deflection_m,
                &r.amplification,
            ];
            for j in 0..n {
                f.push(&r.max_gap_deviation_m[j]);
                f.push(&r.peak_current_a[j]);
                f.push(&r.peak_voltage_v[j]);
                f.push(&r.at_limit_share[j]);
            }
            let event = Opt(r.event.as_ref().map(|e| e.0.as_str()));
            let event_t = Opt(r.event.as_ref().map(|e| e.1));
            let stroke = Opt(r.max_stroke_m);
            f.extend([
                &r.acc_rms_m_s2 as &dyn Display,
                &r.acc_peak_m_s2,
                &r.sperling_wz,
                &stroke,
                &event,
                &event_t,
                &r.duration_s,
            ]);
            t.row(f)?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(o) = png_out {
        plot::speed_study_png(
            &rows.iter().map(|r| r.1.clone()).collect::<Vec<_>>(),
            &critical,
            o,
        )?;
    }
    let value = json!({
        "magnets": n,
        "span_m": s.guideway.span_m,
        "spans": s.guideway.spans,
        "layout": format!("{:?}", s.guideway.layout),
        "modes": s.guideway.modes,
        "first_frequency_hz": f1,
        "critical_speeds_kmh": critical.iter().map(|c| c * 3.6).collect::<Vec<_>>(),
        "voltage_limit_v": limit,
        "resonances": resonances,
        "shard": format!("{si}/{sn}"),
        "points": rows.iter().map(|r| &r.1).collect::<Vec<_>>(),
    });
    print(a.json, &value, || {
        let mut t = format!(
            "vehicle of {n} magnets over {} spans of {} m ({:?}, {}; f₁ {:.3} Hz; critical speeds {critical_what}: {})\n",
            s.guideway.spans,
            s.guideway.span_m,
            s.guideway.layout,
            if s.guideway.layout.is_line() {
                "a moving window of finite elements".to_string()
            } else {
                format!("{} modes", s.guideway.modes)
            },
            f1,
            critical.iter().map(|c| format!("{:.0}", c * 3.6)).collect::<Vec<_>>().join(", ") + " km/h"
        );
        t += &format!(
            "supply: {}\n",
            limit.map_or(
                "no voltage limit (an ideal supply: set actuator.supply_v, or controller.voltage_limit_v)".into(),
                |l| format!("|u| ≤ {l} V")
            )
        );
        if resonances.is_empty() {
            t += &format!(
                "resonances: no standing-loop mode with ζ < {:.0} % meets n·v/L (n = 1…3) near these speeds\n",
                emslev_cosim::study::LIGHT_DAMPING * 100.0
            );
        } else {
            t += &format!(
                "resonances: standing-loop modes (analyze standing) with ζ < {:.0} % met by the span-passing frequency n·v/L:\n",
                emslev_cosim::study::LIGHT_DAMPING * 100.0
            );
            for r in &resonances {
                t += &format!(
                    "  {:.3} Hz, ζ {:.2} %: n = {} at {:.0} km/h\n",
                    r.frequency_hz,
                    r.damping_ratio * 100.0,
                    r.harmonic,
                    r.speed_kmh
                );
            }
        }
        let built = rows.iter().any(|r| r.1.max_stroke_m.is_some());
        t += &format!(
            "  speed km/h  amplification  max gap dev mm (worst magnet)  peak A  peak |u| V  at limit %  acc rms  acc peak m/s²   Wz  {}event (peaks: while every gap was in δ₀/2…2δ₀)\n",
            if built { "stroke mm  " } else { " " }
        );
        for (_, r) in &rows {
            let (jw, dw) = r
                .max_gap_deviation_m
                .iter()
                .enumerate()
                .fold((0, 0.0f64), |b, (j, &d)| if d > b.1 { (j, d) } else { b });
            t +=
                &format!(
                "  {:>9.1} {:>13.4} {:>14.4} (magnet {}) {:>12.3} {:>11.1} {:>11} {:>8.4} {:>10.4} {:>6.3}   {}{}{}\n",
                r.speed_kmh,
                r.amplification,
                dw * 1e3,
                jw + 1,
                r.peak_current_a.iter().copied().fold(0.0, f64::max),
                r.peak_voltage_v.iter().copied().fold(0.0, f64::max),
                if limit.is_some() {
                    format!("{:.2}", 100.0 * r.at_limit_share.iter().copied().fold(0.0, f64::max))
                } else {
                    "-".into()
                },
                r.acc_rms_m_s2,
                r.acc_peak_m_s2,
                r.sperling_wz,
                r.max_stroke_m.map_or(String::new(), |x| format!("{:>9.3}  ", x * 1e3)),
                r.event.as_ref().map_or("none".to_string(), |(e, t)| match r.out_of_band_s {
                    Some(b) => format!("{e} at {t:.4} s (out of the band from {b:.4} s)"),
                    None => format!("{e} at {t:.4} s"),
                }),
                resonances
                    .iter()
                    .find(|x| (x.speed_kmh - r.speed_kmh).abs() <= 0.05 * r.speed_kmh)
                    .map_or(String::new(), |x| format!(
                        " (near the {:.2} Hz mode's n = {} resonance, {:.0} km/h)",
                        x.frequency_hz, x.harmonic, x.speed_kmh
                    ))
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

fn sweep(
    a: &ScenarioArgs,
    axes: &[emslev_cosim::study::SweepAxis],
    csv: &OutFile,
    shard: Option<&str>,
    engine: Engine,
) -> Result<()> {
    use rayon::prelude::*;
    let base = load_thesis(a, "study sweep")?;
    let text = base.to_toml();
    let (si, sn) = parse_shard(shard)?;
    let total = axes
        .iter()
        .try_fold(1usize, |t, x| t.checked_mul(x.range.n))
        .filter(|t| *t <= MAX_SWEEP_POINTS)
        .ok_or_else(|| {
            usage(format!(
                "--grid: {} points; a sweep holds at most {MAX_SWEEP_POINTS} (split it into several sweeps or coarser axes)",
                axes.iter()
                    .map(|x| x.range.n.to_string())
                    .collect::<Vec<_>>()
                    .join(" × ")
            ))
        })?;
    // Validate every point before running any (bad keys fail fast, exit 2).
    for idx in [0, total.saturating_sub(1)] {
        emslev_cosim::study::sweep_point(&text, "sweep", &[], axes, idx).map_err(usage)?;
    }
    let columns: Vec<&str> = std::iter::once("index")
        .chain(axes.iter().map(|x| x.key.as_str()))
        .chain([
            "stable",
            "settling_time_s",
            "peak_current_a",
            "limit_cycle_amplitude_m",
            "event",
            "linear_stable",
        ])
        .collect();
    let header = columns.join(",");
    // The CSV is the sweep's progress: appended to in place, row by row. What is there is
    // read and checked before a byte is written (its columns must be this sweep's); a device
    // or a pipe is written directly, with nothing to resume.
    let (mut out, existing) =
        emslev_sys::Output::append(csv, "--csv", emslev_sys::Kind::SWEEP_CSV).map_err(file_err)?;
    let mut done = std::collections::HashSet::new();
    let mut fresh = true;
    if let Some(existing) = existing.filter(|t| !t.is_empty()) {
        let first = existing.lines().next().unwrap_or("");
        if first != header {
            return Err(usage(format!(
                "{}: exists with other columns ({first}); use another file",
                csv.display()
            )));
        }
        fresh = !existing.contains('\n');
        let rows = emslev_cosim::table::read_rows(&existing)
            .map_err(|e| usage(format!("{}: {e}; use another file", csv.display())))?;
        if rows.cut > 0 {
            // A row cut short by a crash mid-write: drop it (its point runs again).
            errln!(
                "sweep: {}: dropping a last row cut short ({} bytes); its point runs again",
                csv.display(),
                rows.cut
            );
            out.truncate((existing.len() - rows.cut) as u64)
                .map_err(file_err)?;
        }
        for r in &rows.rows {
            if let Some(i) = r.first().and_then(|x| x.parse::<usize>().ok()) {
                done.insert(i);
            }
        }
    }
    let todo: Vec<usize> = (0..total)
        .filter(|i| i % sn == si && !done.contains(i))
        .collect();
    let mut table = if fresh {
        Table::new(out, &columns)?
    } else {
        Table::without_header(out, columns.len())
    };
    table.flush()?;
    let w = std::sync::Mutex::new(table);
    errln!(
        "sweep: {total} points, shard {si}/{sn}: {} to run, {} already in {}",
        todo.len(),
        done.len(),
        csv.display()
    );
    let counter = std::sync::atomic::AtomicUsize::new(0);
    let n_todo = todo.len();
    todo.par_iter().try_for_each(|&idx| -> Result<()> {
        let (s, vals) =
            emslev_cosim::study::sweep_point(&text, "sweep", &[], axes, idx).map_err(usage)?;
        let r = emslev_cosim::study::sweep_run(&s, engine, idx, vals)?;
        let (stable, linear) = (u8::from(r.stable), u8::from(r.linear_stable));
        let settling = Opt(r.settling_time_s);
        let event = r.event.unwrap_or("");
        let mut f: Vec<&dyn Display> = vec![&r.index];
        f.extend(r.values.iter().map(|v| v as &dyn Display));
        f.extend([
            &stable as &dyn Display,
            &settling,
            &r.peak_current_a,
            &r.limit_cycle_amplitude_m,
            &event,
            &linear,
        ]);
        let mut g = w.lock().map_err(|_| anyhow::anyhow!("lock"))?;
        g.row(f)?;
        g.flush()?;
        let c = counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        if c.is_multiple_of(50) || c == n_todo {
            errln!("sweep: {c}/{n_todo}");
        }
        Ok(())
    })?;
    w.into_inner()
        .map_err(|_| anyhow::anyhow!("lock"))?
        .into_inner()?
        .finish()
        .map_err(file_err)?;
    let v = json!({"points": total, "ran": n_todo, "skipped": done.len(), "csv": csv.display().to_string(), "shard": format!("{si}/{sn}")});
    print(a.json, &v, || {
        format!(
            "sweep: ran {n_todo} of {total} points ({} already done) into {}\n",
            done.len(),
            csv.display()
        )
    })
}

/// `emslev study merge`: shard CSVs → one, every point exactly once.
fn merge(
    out: &OutFile,
    shards: &[InFile],
    axes: &[emslev_cosim::study::SweepAxis],
    points: Option<usize>,
    json_mode: bool,
) -> Result<()> {
    use std::io::Write;
    let total = match (axes.is_empty(), points) {
        (false, Some(_)) => return Err(usage("give --grid or --points, not both")),
        (true, None) => {
            return Err(usage(
                "give the sweep's --grid (as given to study sweep) or --points N: without them a missing last point cannot be seen",
            ))
        }
        (true, Some(n)) => n,
        (false, None) => axes
            .iter()
            .try_fold(1usize, |t, x| t.checked_mul(x.range.n))
            .filter(|t| *t <= MAX_SWEEP_POINTS)
            .ok_or_else(|| usage(format!("--grid: more than {MAX_SWEEP_POINTS} points")))?,
    };
    if total == 0 || total > MAX_SWEEP_POINTS {
        return Err(usage(format!(
            "--points {total}: must be 1 to {MAX_SWEEP_POINTS}"
        )));
    }
    for (i, p) in shards.iter().enumerate() {
        if shards[..i].contains(p) {
            return Err(usage(format!("{}: given twice", p.display())));
        }
        // Inputs before the output is opened: --out may be none of them, by any name.
        emslev_sys::read::declare_input(p);
    }
    let mut w = out.create("--out").map_err(file_err)?;
    let mut header: Option<(String, std::path::PathBuf)> = None;
    // index → (line, file, line number)
    let mut rows: std::collections::BTreeMap<usize, (String, usize, usize)> = Default::default();
    let mut axis_cols: Vec<usize> = Vec::new();
    for (fi, p) in shards.iter().enumerate() {
        let text = emslev_sys::read::read_text(p, emslev_sys::Kind::SHARD).map_err(file_err)?;
        let mut lines = text.lines();
        let Some(h) = lines.next() else {
            return Err(usage(format!(
                "{}: empty (not even a header): did this shard start?",
                p.display()
            )));
        };
        match &header {
            None => {
                let cols: Vec<&str> = h.split(',').collect();
                if cols.first() != Some(&"index") {
                    return Err(usage(format!(
                        "{}: the first column is `{}`, not `index`: not a sweep or speed CSV",
                        p.display(),
                        cols.first().unwrap_or(&"")
                    )));
                }
                for a in axes {
                    let c = cols.iter().position(|c| *c == a.key).ok_or_else(|| {
                        usage(format!(
                            "{}: no column `{}` of --grid (columns: {h})",
                            p.display(),
                            a.key
                        ))
                    })?;
                    axis_cols.push(c);
                }
                header = Some((h.to_string(), p.0.clone()));
            }
            Some((h0, p0)) if h0 != h => {
                return Err(usage(format!(
                    "{}: other columns than {}:\n  {h}\n  {h0}",
                    p.display(),
                    p0.display()
                )))
            }
            Some(_) => {}
        }
        let width = h.split(',').count();
        if !text.ends_with('\n') {
            return Err(usage(format!(
                "{}:{}: the last row is cut short (no line end: a crash mid-write?); re-run that shard: it resumes",
                p.display(),
                text.lines().count()
            )));
        }
        for (ln, l) in lines.enumerate() {
            let ln = ln + 2;
            if l.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != width {
                return Err(usage(format!(
                    "{}:{ln}: {} fields, the header has {width} (a row cut short by a crash? re-run that shard: it resumes)",
                    p.display(),
                    f.len()
                )));
            }
            let idx: usize = f[0].parse().map_err(|_| {
                usage(format!(
                    "{}:{ln}: index `{}` is not a number",
                    p.display(),
                    f[0]
                ))
            })?;
            if idx >= total {
                return Err(usage(format!(
                    "{}:{ln}: point {idx} is outside the sweep's {total} points",
                    p.display()
                )));
            }
            if !axes.is_empty() {
                let mut rem = idx;
                let mut want = vec![0.0; axes.len()];
                for (i, a) in axes.iter().enumerate().rev() {
                    want[i] = a.range.at(rem % a.range.n);
                    rem /= a.range.n;
                }
                for ((a, &c), w) in axes.iter().zip(&axis_cols).zip(&want) {
                    let got: f64 = f[c].parse().unwrap_or(f64::NAN);
                    if got != *w {
                        return Err(usage(format!(
                            "{}:{ln}: point {idx} has {} = {}, the grid says {w}: a shard of another sweep?",
                            p.display(),
                            a.key,
                            f[c]
                        )));
                    }
                }
            }
            if let Some((_, f0, l0)) = rows.get(&idx) {
                return Err(usage(format!(
                    "point {idx} is doubled: {}:{l0} and {}:{ln} (overlapping --shard values?)",
                    shards[*f0].display(),
                    p.display()
                )));
            }
            rows.insert(idx, (l.to_string(), fi, ln));
        }
    }
    let missing: Vec<usize> = (0..total).filter(|i| !rows.contains_key(i)).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(20).map(|i| i.to_string()).collect();
        return Err(usage(format!(
            "{} of {total} points missing: {}{} (a shard not run, or cut short: re-run it, it resumes)",
            missing.len(),
            shown.join(", "),
            if missing.len() > 20 { ", …" } else { "" }
        )));
    }
    let (h, _) = header.ok_or_else(|| usage("no shard given"))?;
    writeln!(w, "{h}")?;
    for (l, _, _) in rows.values() {
        writeln!(w, "{l}")?;
    }
    w.finish().map_err(file_err)?;
    let v = json!({"points": total, "shards": shards.len(), "out": out.display().to_string()});
    print(json_mode, &v, || {
        format!(
            "merge: {total} points from {} shards, none missing or doubled, into {}\n",
            shards.len(),
            out.display()
        )
    })
}

/// Largest number of time steps of one moving-load crossing.
const MAX_CROSSING_STEPS: f64 = 1e8;

/// `emslev study moving-load`.
fn moving_load(
    s: &emslev_cosim::Scenario,
    json_mode: bool,
    speeds: GridRange,
    force_n: f64,
    step_s: f64,
    csv: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::guideway::continuous_modes;
    if !(force_n.is_finite() && force_n > 0.0) {
        return Err(usage(format!("--force-n = {force_n}: must be positive")));
    }
    if !(step_s.is_finite() && step_s > 0.0 && step_s <= 0.01) {
        return Err(usage(format!(
            "--step-s = {step_s}: must be positive and at most 0.01 s"
        )));
    }
    let g = &s.guideway;
    if g.layout.is_line() {
        return Err(usage(
            "study moving-load crosses modal spans; guideway.layout = \"periodic\" or \"bed\" is an endless line: its moving force is `analyze bed` (the steady state) and `analyze periodic` (the critical speeds), and `simulate`, `run` and `study speed` run the vehicle over it",
        ));
    }
    let csv_out = create_out(csv.as_ref(), "--csv")?;
    let (ei, mp) = g.beam();
    let k = g.spans_per_beam();
    let length = g.span_m * k as f64;
    let v: Vec<f64> = (0..speeds.n).map(|i| speeds.at(i) / 3.6).collect();
    for &x in &v {
        if !(x.is_finite() && x > 0.0) {
            return Err(usage(format!(
                "--speed-kmh: every speed must be positive (got {} km/h)",
                x * 3.6
            )));
        }
        let steps = length / x / step_s;
        if steps > MAX_CROSSING_STEPS {
            return Err(usage(format!(
                "--speed-kmh {:.3}: a crossing of {length} m takes {steps:.3e} steps of {step_s} s; at most 1e8 (a faster speed or a longer --step-s)",
                x * 3.6
            )));
        }
    }
    // Euler–Bernoulli modes, or Timoshenko ones with guideway.theory = "timoshenko".
    let (z, mid) = (g.damping_ratio, g.span_m / 2.0);
    let (rows, mode_count, first_hz) = match g.shear() {
        None => crossings(
            &continuous_modes(k, g.span_m, ei, mp, g.modes * k),
            mp,
            z,
            force_n,
            &v,
            mid,
            step_s,
        ),
        Some(sh) => crossings(
            &emslev_cosim::guideway::timoshenko::continuous_modes(
                k,
                g.span_m,
                ei,
                mp,
                &sh,
                g.modes * k,
            ),
            mp,
            z,
            force_n,
            &v,
            mid,
            step_s,
        ),
    };
    let timoshenko = g.shear().is_some();
    if let Some(w) = csv_out {
        let mut t = Table::new(
            w,
            &[
                "speed_kmh",
                "speed_m_s",
                "alpha",
                "max_deflection_m",
                "static_deflection_m",
                "amplification",
                "residual_m",
            ],
        )?;
        for r in &rows {
            t.row([
                r.speed_m_s * 3.6,
                r.speed_m_s,
                r.alpha,
                r.max_deflection_m,
                r.static_deflection_m,
                r.amplification,
                r.residual_m,
            ])?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    let peak = rows
        .iter()
        .max_by(|a, b| a.amplification.total_cmp(&b.amplification));
    let value = json!({
        "force_n": force_n,
        "span_m": g.span_m,
        "spans_per_beam": k,
        "modes": mode_count,
        "theory": if timoshenko { "timoshenko" } else { "euler-bernoulli" },
        "damping_ratio": g.damping_ratio,
        "first_frequency_hz": first_hz,
        "points": rows,
    });
    print(json_mode, &value, || {
        let mut t = format!(
            "moving force {force_n} N over {} ({} m spans, {} {}modes, ζ {}; f₁ {:.3} Hz); deflection at x = {} m\n  speed km/h    α      max mm    static mm   amplification   residual mm\n",
            if k == 1 { "a simply supported span".to_string() } else { format!("a continuous beam of {k} spans") },
            g.span_m,
            mode_count,
            if timoshenko { "Timoshenko " } else { "" },
            g.damping_ratio,
            first_hz.unwrap_or(0.0),
            g.span_m / 2.0
        );
        for r in &rows {
            t += &format!(
                "  {:>9.1} {:>7.4} {:>10.4} {:>10.4} {:>12.4} {:>14.4}\n",
                r.speed_m_s * 3.6,
                r.alpha,
                r.max_deflection_m * 1e3,
                r.static_deflection_m * 1e3,
                r.amplification,
                r.residual_m * 1e3
            );
        }
        if let Some(p) = peak {
            t += &format!(
                "largest amplification {:.4} at {:.1} km/h (α {:.4})\n",
                p.amplification,
                p.speed_m_s * 3.6,
                p.alpha
            );
        }
        t
    })
}

/// A constant force crossing `modes` at each speed `v` (in parallel), observed at `x_obs`;
/// with the number of modes and the first one's frequency  [Hz].
fn crossings<M: emslev_cosim::guideway::CrossingMode + Sync>(
    modes: &[M],
    mass_per_m: f64,
    zeta: f64,
    force_n: f64,
    v: &[f64],
    x_obs: f64,
    step_s: f64,
) -> (Vec<emslev_cosim::guideway::MovingForce>, usize, Option<f64>) {
    use rayon::prelude::*;
    let rows = v
        .par_iter()
        .map(|&x| {
            emslev_cosim::guideway::moving_force(modes, mass_per_m, zeta, force_n, x, x_obs, step_s)
        })
        .collect();
    let first = modes
        .first()
        .map(|m| m.omega() / (2.0 * std::f64::consts::PI));
    (rows, modes.len(), first)
}

/// Most speeds of `study switch`.
const MAX_SWITCH_SPEEDS: usize = 1_000;

fn switch_study(
    a: &ScenarioArgs,
    speeds: GridRange,
    settle_s: f64,
    (min_lat_mm, max_dev_mm): (Option<f64>, Option<f64>),
    csv: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::study::{highest_holding, switch_point, SwitchLimits, SwitchRow};
    use rayon::prelude::*;
    let s = load(a)?;
    let Some(g) = s.guidance.clone() else {
        return Err(usage(
            "study switch: the scenario has no [guidance] section (the lateral guidance pair; \
             docs/LATERAL-MODEL.md)",
        ));
    };
    let Some(w) = s.switch.clone() else {
        return Err(usage(
            "study switch: the scenario has no [switch] section (at_m, length_m, follow, \
             off_lead_m, on_lag_m; docs/LATERAL-MODEL.md, \"A lane switch\")",
        ));
    };
    if speeds.n > MAX_SWITCH_SPEEDS {
        return Err(usage(format!(
            "--speed: {} speeds; at most {MAX_SWITCH_SPEEDS}",
            speeds.n
        )));
    }
    if !(settle_s.is_finite() && (0.0..=600.0).contains(&settle_s)) {
        return Err(usage(format!("--settle-s: {settle_s}; 0 to 600 s")));
    }
    let limits = SwitchLimits {
        min_lateral_gap_m: min_lat_mm.map_or(0.5 * g.gap_m, |x| x * 1e-3),
        max_gap_deviation_m: max_dev_mm.map_or(s.magnet.target_gap_m / 3.0, |x| x * 1e-3),
    };
    for (flag, v, most) in [
        ("--min-lateral-gap-mm", limits.min_lateral_gap_m, g.gap_m),
        (
            "--max-gap-deviation-mm",
            limits.max_gap_deviation_m,
            s.magnet.target_gap_m,
        ),
    ] {
        if !(v.is_finite() && v >= 0.0 && v <= most) {
            return Err(usage(format!(
                "{flag}: {} mm; 0 to the nominal gap ({} mm)",
                v * 1e3,
                most * 1e3
            )));
        }
    }
    let mut v = Vec::with_capacity(speeds.n);
    for i in 0..speeds.n {
        let x = speeds.at(i);
        if !(x.is_finite() && x > 0.0 && x <= 7200.0) {
            return Err(usage(format!(
                "--speed: {x} km/h; a speed above 0 and at most 7200 km/h"
            )));
        }
        v.push(x / 3.6);
    }
    let csv_out = create_out(csv.as_ref(), "--csv")?;
    let total = v.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let rows: Vec<SwitchRow> = v
        .par_iter()
        .map(|&x| -> Result<SwitchRow> {
            let r = switch_point(&s, x, settle_s, &limits).map_err(usage)?;
            let c = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            errln!(
                "switch: {c}/{total} done ({:.1} km/h: lateral gap ≥ {:.3} mm, gap deviation {:.3} mm{})",
                r.speed_kmh,
                r.min_lateral_gap_m * 1e3,
                r.max_gap_deviation_m * 1e3,
                r.event
                    .as_ref()
                    .map_or(String::new(), |(e, t)| format!(", {e} at {t:.4} s"))
            );
            Ok(r)
        })
        .collect::<Result<_>>()?;
    let (best, fail) = highest_holding(&rows);
    if let Some(o) = csv_out {
        let cols = [
            "speed_kmh",
            "duration_s",
            "min_gap_m",
            "max_gap_m",
            "max_gap_deviation_m",
            "min_lateral_gap_m",
            "max_offset_m",
            "max_guidance_current_a",
            "peak_current_a",
            "peak_guidance_voltage_v",
            "peak_passenger_acc_m_s2",
            "peak_jerk_m_s3",
            "ride_index_wy",
            "event",
            "event_s",
            "holds",
        ];
        let mut t = Table::new(o, &cols)?;
        for r in &rows {
            let (e, es) = match &r.event {
                Some((e, t)) => (e.clone(), Opt(Some(*t))),
                None => (String::new(), Opt(None)),
            };
            t.row([
                &r.speed_kmh as &dyn Display,
                &r.duration_s,
                &r.min_gap_m,
                &r.max_gap_m,
                &r.max_gap_deviation_m,
                &r.min_lateral_gap_m,
                &r.max_offset_m,
                &r.max_guidance_current_a,
                &r.peak_current_a,
                &r.peak_guidance_voltage_v,
                &r.peak_passenger_acc_m_s2,
                &r.peak_jerk_m_s3,
                &r.ride_index_wy,
                &e,
                &es,
                &r.holds,
            ])?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    let j = json!({
        "limits": limits,
        "rows": rows,
        "highest_holding_kmh": best,
        "first_failing_kmh": fail,
    });
    print(a.json, &j, || {
        let mut t = format!(
            "lane switch at {} m, one-sided over {} m following the {} rail (other coils off {} m before, on {} m after); limits: lateral gap ≥ {:.3} mm, levitation gap deviation ≤ {:.3} mm\n",
            w.at_m,
            w.length_m,
            w.follow.name(),
            w.off_lead_m,
            w.on_lag_m,
            limits.min_lateral_gap_m * 1e3,
            limits.max_gap_deviation_m * 1e3
        );
        t += "   km/h  lev gap mm (min–max)  lateral gap mm  max |y| mm  guid. A  passenger m/s²  jerk m/s³   W_y  holds\n";
        for r in &rows {
            t += &format!(
                "  {:>5.1}  {:>8.4}–{:<8.4}     {:>10.4}  {:>10.4}  {:>7.3}  {:>14.4}  {:>9.2}  {:>4.2}  {}{}\n",
                r.speed_kmh,
                r.min_gap_m * 1e3,
                r.max_gap_m * 1e3,
                r.min_lateral_gap_m * 1e3,
                r.max_offset_m * 1e3,
                r.max_guidance_current_a,
                r.peak_passenger_acc_m_s2,
                r.peak_jerk_m_s3,
                r.ride_index_wy,
                if r.holds { "yes" } else { "no" },
                r.event
                    .as_ref()
                    .map_or(String::new(), |(e, t)| format!("  {e} at {t:.4} s"))
            );
        }
        t += &match (best, fail) {
            (Some(b), Some(f)) => {
                format!("holds every gap up to {b:.1} km/h; at {f:.1} km/h it does not\n")
            }
            (Some(b), None) => format!("holds every gap at every speed up to {b:.1} km/h\n"),
            (None, Some(f)) => format!("does not hold at the first speed, {f:.1} km/h\n"),
            (None, None) => String::new(),
        };
        t
    })
}

/// Most points of `study curve`.
const MAX_CURVE_POINTS: usize = 10_000;

fn curve_study(
    a: &ScenarioArgs,
    speeds: GridRange,
    radii: Option<GridRange>,
    csv: Option<OutFile>,
) -> Result<()> {
    use rayon::prelude::*;
    let s = load(a)?;
    let Some((pair, g)) = emslev_cosim::guidance::GuidancePair::of(&s) else {
        return Err(usage(
            "study curve: the scenario has no [guidance] section (the lateral guidance pair; \
             docs/LATERAL-MODEL.md)",
        ));
    };
    let Some(section) = s.curve.clone() else {
        return Err(usage(
            "study curve: the scenario has no [curve] section (radius_m, length_m, \
             transition_m, cant_rad, entry_m; docs/LATERAL-MODEL.md)",
        ));
    };
    let radii = radii.unwrap_or(GridRange {
        start: section.radius_m,
        end: section.radius_m,
        n: 1,
    });
    if speeds.n * radii.n > MAX_CURVE_POINTS {
        return Err(usage(format!(
            "--speed × --radius: {} points; at most {MAX_CURVE_POINTS}",
            speeds.n * radii.n
        )));
    }
    let mut points = Vec::new();
    for i in 0..speeds.n {
        let v = speeds.at(i);
        if !(v.is_finite() && v > 0.0 && v <= 7200.0) {
            return Err(usage(format!(
                "--speed: {v} km/h; a speed above 0 and at most 7200 km/h"
            )));
        }
        for j in 0..radii.n {
            let mut c = section.curve();
            c.radius_m = radii.at(j);
            c.check()
                .map_err(|(key, x, reason)| usage(format!("--radius: {key} = {x}: {reason}")))?;
            points.push((v, c));
        }
    }
    let csv_out = create_out(csv.as_ref(), "--csv")?;
    let total = points.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let h = s.sim.tick_s;
    let gust = s.gust.as_ref().map(|x| x.gust());
    // With guidance.lev_pole_width_m the levitation magnets, carrying the body's weight at
    // their target gap, pull it back toward their rails.
    let along = emslev_cosim::guidance::Along {
        levitation: emslev_cosim::guidance::SwayStep::of(&s).and_then(|b| b.levitation),
        alignment: emslev_cosim::alignment::Alignment::profile_of(&s),
    };
    // Several pairs along the body (guidance.pairs_at_m): the body sways and yaws.
    let pairs = emslev_cosim::yaw::PairsBody::of(&s);
    let lever = s.gust.as_ref().map_or(0.0, |x| x.lever_m);
    let rows: Vec<(
        emslev_cosim::guidance::CurveRun,
        f64,
        Option<emslev_cosim::yaw::YawRun>,
    )> = points
        .par_iter()
        .map(|(v, c)| {
            let (r, yaw) = match &pairs {
                None => (
                    pair.through_curve(g, c, v / 3.6, s.sim.gravity_m_s2, h, gust.as_ref(), &along),
                    None,
                ),
                Some(b) => {
                    let (r, y) = b.through_curve(
                        g,
                        c,
                        v / 3.6,
                        s.sim.gravity_m_s2,
                        h,
                        gust.as_ref(),
                        lever,
                        &along,
                    );
                    (r, Some(y))
                }
            };
            let k = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            errln!(
                "curve: {k}/{total} done ({v:.1} km/h, R {:.0} m: offset {:.3} mm{})",
                c.radius_m,
                r.max_offset_m * 1e3,
                r.contact_s
                    .map_or(String::new(), |t| format!(", rail contact at {t:.3} s"))
            );
            let wy = emslev_cosim::study::sperling_wy(
                &r.passenger_acc,
                emslev_cosim::guidance::ACC_SAMPLE_S,
            );
            (r, wy, yaw)
        })
        .collect();
    let mut cols = vec![
        "speed_kmh",
        "radius_m",
        "track_acc_m_s2",
        "max_offset_m",
        "min_gap_m",
        "max_current_a",
        "min_current_a",
        "peak_passenger_acc_m_s2",
        "peak_jerk_m_s3",
        "sperling_wy",
        "arc_offset_m",
        "arc_current_right_a",
        "arc_current_left_a",
        "end_offset_m",
        "contact_s",
        "duration_s",
    ];
    if pairs.is_some() {
        cols.extend([
            "peak_yaw_rad",
            "peak_yaw_rate_rad_s",
            "arc_yaw_rad",
            "arc_centre_offset_m",
        ]);
    }
    if let Some(w) = csv_out {
        let mut t = Table::new(w, &cols)?;
        for (r, wy, yaw) in &rows {
            let kmh = r.speed_m_s * 3.6;
            let contact = Opt(r.contact_s);
            let y = yaw.map(|y| {
                [
                    y.peak_yaw_rad,
                    y.peak_yaw_rate_rad_s,
                    y.arc_yaw_rad,
                    y.arc_centre_offset_m,
                ]
            });
            let extra: Vec<&dyn Display> = match &y {
                Some(v) => v.iter().map(|x| x as &dyn Display).collect(),
                None => Vec::new(),
            };
            let base: [&dyn Display; 16] = [
                &kmh as &dyn Display,
                &r.radius_m,
                &r.track_acc_m_s2,
                &r.max_offset_m,
                &r.min_gap_m,
                &r.max_current_a,
                &r.min_current_a,
                &r.peak_passenger_acc_m_s2,
                &r.peak_jerk_m_s3,
                wy,
                &r.arc_offset_m,
                &r.arc_current_right_a,
                &r.arc_current_left_a,
                &r.end_offset_m,
                &contact,
                &r.duration_s,
            ];
            t.row(base.into_iter().chain(extra))?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    let v = json!({ "points": rows.iter().map(|(r, wy, yaw)| {
        let mut p = serde_json::to_value(r).unwrap_or_default();
        p["sperling_wy"] = json!(wy);
        if let Some(y) = yaw {
            p["yaw"] = serde_json::to_value(y).unwrap_or_default();
        }
        p
    }).collect::<Vec<_>>() });
    print(a.json, &v, || {
        let mut t = format!(
            "guidance pair through a curve: length {} m, transitions {} m, cant {} rad (gap {} mm, bias {} A)\n",
            section.length_m,
            section.transition_m,
            section.cant_rad,
            pair.gap_m * 1e3,
            pair.bias_current_a
        );
        if let Some(w) = &gust {
            t += &format!(
                "  gust: {} N from {} s for {} s\n",
                w.force_n, w.start_s, w.duration_s
            );
        }
        if let Some(p) = &along.alignment {
            t += &format!(
                "  rails' alignment: rms {:.4} mm ([alignment]; track m/s² is the curve's alone)\n",
                p.variance().sqrt() * 1e3
            );
        }
        if let Some(b) = &pairs {
            t += &format!(
                "  {} pairs at {} m along a body of {:.1} kg, yaw inertia {:.1} kg·m² (offsets: the worst pair's from its rails; jerk: the largest at a pair's place, W_y: the place that rides worst){}\n",
                b.places_m.len(),
                b.places_m.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(", "),
                b.mass_kg,
                b.inertia_kg_m2,
                if lever != 0.0 { format!("; the gust {lever} m ahead of the centre") } else { String::new() }
            );
        }
        t += "  km/h   radius m  track m/s²  max offset mm  currents A (min–max)  passenger m/s²  jerk m/s³  W_y";
        t += if pairs.is_some() {
            "   peak yaw mrad  arc yaw mrad  arc centre mm\n"
        } else {
            "\n"
        };
        for (r, wy, yaw) in &rows {
            t += &format!(
                "  {:>5.1}  {:>9.1}  {:>10.4}  {:>13.4}  {:>8.3}–{:<8.3}     {:>14.4}  {:>9.4}  {:>4.2}{}{}\n",
                r.speed_m_s * 3.6,
                r.radius_m,
                r.track_acc_m_s2,
                r.max_offset_m * 1e3,
                r.min_current_a,
                r.max_current_a,
                r.peak_passenger_acc_m_s2,
                r.peak_jerk_m_s3,
                wy,
                yaw.map_or(String::new(), |y| format!(
                    "   {:>13.5}  {:>12.5}  {:>13.4}",
                    y.peak_yaw_rad * 1e3,
                    y.arc_yaw_rad * 1e3,
                    y.arc_centre_offset_m * 1e3
                )),
                r.contact_s
                    .map_or(String::new(), |t| format!("  RAIL CONTACT at {t:.3} s"))
            );
        }
        t
    })
}

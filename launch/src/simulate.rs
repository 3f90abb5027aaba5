//! `emslev simulate`: a scenario in one process, and the summary text every command prints.

use crate::{load, print, usage, ScenarioArgs};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use emslev_cosim::sim::{self, Engine, SimOptions, Summary};
use serde_json::json;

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
    /// Solver (default: reference; tick for the guideway model, a digital controller and a
    /// scenario with `[guidance]`, which only the tick engine and the co-simulation run).
    #[arg(long, value_enum)]
    pub engine: Option<EngineArg>,
    /// Write t, z, ż, w, ẇ, i, u, gap, force as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<emslev_sys::OutFile>,
    /// CSV sample interval [s] (rounded to whole ticks).
    #[arg(long, default_value_t = 1e-3)]
    pub sample_s: f64,
}

#[allow(clippy::disallowed_methods)] // wall clock only for when to show the progress bar
pub(crate) fn progress_bar(total_s: f64) -> impl FnMut(f64) {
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
    if let Some(w) = &s.sway {
        t += &format!(
            "  sway               max |y| {:.4} mm (lateral gap ≥ {:.4} mm), end y {:.4} mm, peak |Δu| {:.3} V, currents {:.3} .. {:.3} A\n  passenger lateral  peak {:.4} m/s², jerk {:.2} m/s³ (1 ms means over 10 ms), Sperling W_y {:.3}\n",
            w.max_offset_m * 1e3,
            w.min_lateral_gap_m * 1e3,
            w.end_offset_m * 1e3,
            w.peak_voltage_v,
            w.min_current_a,
            w.max_current_a,
            w.peak_passenger_acc_m_s2,
            w.peak_jerk_m_s3,
            w.ride_index_wy,
        );
    }
    if let Some(y) = &s.yaw {
        t += &format!(
            "  yaw                max |ψ| {:.4} mrad, |ψ̇| {:.4} mrad/s, end ψ {:.4} mrad, pairs' moment ≤ {:.1} N·m (sway: the worst pair's)\n",
            y.peak_yaw_rad * 1e3,
            y.peak_yaw_rate_rad_s * 1e3,
            y.end_yaw_rad * 1e3,
            y.peak_moment_n_m
        );
    }
    if let Some(r) = &s.roll {
        t += &format!(
            "  roll               max |φ| {:.4} mrad, |φ̇| {:.4} mrad/s, end φ {:.4} mrad, guidance's roll moment ≤ {:.1} N·m\n",
            r.peak_roll_rad * 1e3,
            r.peak_roll_rate_rad_s * 1e3,
            r.end_roll_rad * 1e3,
            r.peak_guidance_moment_n_m
        );
    }
    if let Some(r) = &s.rails_lateral {
        t += &format!(
            "  rails lateral      largest deflection under the pair {:.4} mm, at the watched mid-span {:.4} mm\n",
            r.max_deflection_m * 1e3,
            r.max_watch_m * 1e3
        );
    }

    if s.events.is_empty() {
        t += "  events             none\n";
    }
    for e in &s.events {
        t += &format!("  event              {:?} at t = {:.6} s\n", e.kind, e.t_s);
    }
    t
}

pub(crate) fn simulate(a: SimulateArgs) -> Result<()> {
    let s = load(&a.s)?;
    if !(a.sample_s.is_finite() && a.sample_s > 0.0) {
        return Err(usage(format!(
            "--sample-s = {}: must be positive",
            a.sample_s
        )));
    }
    let thesis = s.model.kind.is_thesis();
    let engine = match a.engine {
        Some(EngineArg::Reference) => Engine::Reference,
        Some(EngineArg::Tick) => Engine::Tick,
        // The sway under [guidance] runs in the tick engine (and the co-simulation).
        None if !thesis || s.controller.period_ticks > 1 || s.guidance.is_some() => Engine::Tick,
        None => Engine::Reference,
    };
    if engine == Engine::Reference && s.controller.period_ticks > 1 {
        return Err(usage(format!(
            "controller.period_ticks = {}: the reference engine integrates a continuous controller; a digital controller runs in the tick engine (--engine tick) and the co-simulation (emslev run)",
            s.controller.period_ticks
        )));
    }
    if engine == Engine::Reference && !thesis {
        return Err(usage(format!(
            "the reference engine integrates the thesis's models; model.kind = \"{}\" runs in the tick engine (--engine tick) and the co-simulation (emslev run)",
            s.model.kind.name()
        )));
    }
    if engine == Engine::Reference && s.guidance.is_some() {
        emslev_sys::errln!(
            "note: the reference engine integrates the heave only; the body's sway under [guidance] runs in the tick engine (--engine tick) and the co-simulation (emslev run)"
        );
    }
    let opts = SimOptions {
        engine,
        sample_s: a.csv.as_ref().map(|_| a.sample_s),
        actuator_delay_ticks: 0,
    };
    let csv = crate::create_out(a.csv.as_ref(), "--csv")?;
    let mut progress = progress_bar(s.sim.duration_s);
    let res = sim::simulate(&s, &opts, &mut progress)?;
    progress(s.sim.duration_s);
    if let Some(mut w) = csv {
        let path = w.path().display().to_string();
        emslev_cosim::table::write_samples(&mut w, &res.samples)
            .map(|_| ())
            .with_context(|| format!("writing {path}"))?;
        w.finish().map_err(crate::file_err)?;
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

pub(crate) fn engine_of(e: EngineArg) -> Engine {
    match e {
        EngineArg::Reference => Engine::Reference,
        EngineArg::Tick => Engine::Tick,
    }
}

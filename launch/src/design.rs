//! `emslev design`: controllers computed from the model — `design lqr`, the state feedback's
//! gains from the linearised vehicle (and guideway) by the Riccati equation, written into a
//! scenario.

use crate::{create_out, file_err, print, usage, ScenarioArgs};
use anyhow::Result;
use clap::{Args, Subcommand, ValueEnum};
use emslev_cosim::scenario::{ControllerLaw, LqrSection, LqrTrack};
use emslev_cosim::vehicle::{design_lqr, LqrWeights, StandingLoop, StateFeedback};
use emslev_cosim::Scenario;
use emslev_sys::OutFile;
use serde_json::json;
use std::io::Write as _;

/// `emslev design …`
#[derive(Debug, Subcommand)]
pub enum Design {
    /// State-feedback gains K (u = u₀ − K x̂) that minimise ∫(xᵀQx + uᵀRu)dt on the standing
    /// vehicle linearised at its fixed point (the continuous Riccati equation), with the
    /// Kalman observer the controllers run; prints K, the regulator's and observer's
    /// eigenvalues and the resulting loop's spectral abscissa and delay margin on the
    /// scenario's own track; `--write-scenario` writes the scenario with `controller.law =
    /// "lqr"` and the gains (guideway model).
    Lqr(LqrArgs),
}

/// The design model's track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrackArg {
    /// A rigid, straight rail: the body and the coils (for a vehicle at speed).
    Rigid,
    /// The modes of the beams under the standing vehicle as well (a standing vehicle only).
    Flexible,
}

/// `design lqr` options.
#[derive(Debug, Args)]
pub struct LqrArgs {
    /// Scenario (guideway model).
    #[command(flatten)]
    pub s: ScenarioArgs,
    /// A weight of Q (repeatable): `gap=W` on every magnet's gap deviation, `gap_rate=W` on
    /// its rate, or a design state by name (`zdot=W`, `i3=W`) or prefix (`qdot*=W`) [1/unit²].
    /// Default: `gap=1e6 i*=1/(0.05 i₀)²` (Bryson's rule: 1 mm of gap, 5 % of the
    /// equilibrium current).
    #[arg(long = "q", value_name = "STATE=WEIGHT")]
    pub q: Vec<String>,
    /// R = r·I on the coil voltages [1/V²] (default: Bryson's rule for the supply voltage
    /// `actuator.supply_v`, or for 10 u₀ with an ideal supply).
    #[arg(long, value_name = "R")]
    pub r: Option<f64>,
    /// The design model's track.
    #[arg(long, value_enum, default_value = "rigid")]
    pub track: TrackArg,
    /// Write the scenario with the designed state feedback here (`controller.law = "lqr"`,
    /// `[controller.lqr]`; the PD/PID-only gains K_i, K_v, K_a set to 0).
    #[arg(long, value_name = "FILE")]
    pub write_scenario: Option<OutFile>,
}

/// Runs `emslev design`.
pub fn design(d: Design) -> Result<()> {
    match d {
        Design::Lqr(a) => lqr(a),
    }
}

fn fmt_eig(l: &emslev_cosim::analysis::Complex<f64>) -> String {
    if l.im == 0.0 {
        format!("{:.4}", l.re)
    } else {
        format!(
            "{:.4} {} {:.4}i",
            l.re,
            if l.im < 0.0 { '-' } else { '+' },
            l.im.abs()
        )
    }
}

fn lqr(a: LqrArgs) -> Result<()> {
    let s = crate::load_model(&a.s, "design lqr")?;
    if s.model.kind != emslev_cosim::ModelKind::Guideway {
        return Err(usage(format!(
            "design lqr designs the guideway model's state feedback; this scenario's model.kind is `{}`",
            s.model.kind.name()
        )));
    }
    if s.vehicle.kind != emslev_cosim::scenario::VehicleKind::Levitated {
        return Err(usage(
            "design lqr: the vehicle has no coils to control (vehicle.kind is not levitated)",
        ));
    }
    let track = match a.track {
        TrackArg::Rigid => LqrTrack::Rigid,
        TrackArg::Flexible => LqrTrack::Flexible,
    };
    if track == LqrTrack::Flexible && s.vehicle.speed_m_s != 0.0 {
        return Err(usage(format!(
            "--track flexible: the design model holds the beams under a standing vehicle; this one moves at {} m/s (use --track rigid, or --set vehicle.speed_m_s=0)",
            s.vehicle.speed_m_s
        )));
    }
    let mut q = Vec::new();
    for entry in &a.q {
        let (k, v) = entry
            .split_once('=')
            .ok_or_else(|| usage(format!("--q {entry}: expected STATE=WEIGHT")))?;
        let w: f64 = v
            .trim()
            .parse()
            .map_err(|_| usage(format!("--q {entry}: `{v}` is not a number")))?;
        if !w.is_finite() || w < 0.0 {
            return Err(usage(format!(
                "--q {entry}: a weight must be finite and not negative"
            )));
        }
        q.push((k.trim().to_string(), w));
    }
    if q.is_empty() {
        // Bryson's rule: 1 mm of gap, 5 % of the equilibrium current.
        let i0 = s.params().eq_current_a();
        q.push(("gap".into(), 1e6));
        q.push(("i*".into(), 1.0 / (0.05 * i0).powi(2)));
    }
    let u0 = s.params().eq_voltage_v();
    let r = match a.r {
        Some(r) => r,
        None => 1.0 / s.actuator.supply_v.unwrap_or(10.0 * u0).powi(2),
    };
    if !r.is_finite() || r <= 0.0 {
        return Err(usage(format!("--r {r}: must be greater than zero")));
    }
    let weights = LqrWeights { q, r };
    let out = create_out(a.write_scenario.as_ref(), "--write-scenario")?;
    // The design model without any state feedback the scenario already has.
    let lin = StateFeedback::design_model_of(&s, track).map_err(usage)?;
    let qm = weights.q_matrix(&lin).map_err(usage)?;
    let k = design_lqr(&lin, &weights).map_err(usage)?;
    // The scenario with this feedback, its observer as the controllers will run it.
    let mut designed = s.clone();
    let old = s.controller.lqr.clone().unwrap_or_default();
    designed.controller.law = ControllerLaw::Lqr;
    designed.controller.ki = 0.0;
    designed.controller.kv = 0.0;
    designed.controller.ka = 0.0;
    designed.controller.lqr = Some(LqrSection {
        track,
        states: lin.names.clone(),
        gains: (0..k.nrows())
            .map(|r| (0..k.ncols()).map(|c| k[(r, c)]).collect())
            .collect(),
        ..old
    });
    let text = designed.to_toml();
    let designed = Scenario::from_toml_str(&text, "the designed scenario", &[]).map_err(usage)?;
    emslev_cosim::models::validate(&designed).map_err(usage)?;
    let f = StateFeedback::of(&designed)
        .map_err(usage)?
        .ok_or_else(|| usage("the designed scenario has no state feedback"))?;
    let reg = f.regulator_eigenvalues();
    let obs = f.observer_eigenvalues();
    let lp = StandingLoop::of(&designed).map_err(usage)?;
    let eig = lp.eigenvalues().map_err(anyhow::Error::msg)?;
    let abscissa = eig.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    let margin = if abscissa < 0.0 {
        lp.delay_margin().map_err(anyhow::Error::msg)?
    } else {
        None
    };
    let mat = |m: &nalgebra::DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|r| (0..m.ncols()).map(|c| m[(r, c)]).collect())
            .collect()
    };
    let cplx = |v: &[emslev_cosim::analysis::Complex<f64>]| -> Vec<[f64; 2]> {
        v.iter().map(|l| [l.re, l.im]).collect()
    };
    let v = json!({
        "track": match track { LqrTrack::Rigid => "rigid", LqrTrack::Flexible => "flexible" },
        "states": lin.names,
        "weights": weights,
        "a": mat(&lin.a),
        "b": mat(&lin.b),
        "q": mat(&qm),
        "r": r,
        "k": mat(&k),
        "observer_gain": mat(&f.l),
        "observer_w": mat(&f.w),
        "observer_v": mat(&f.v),
        "c": mat(&lin.c),
        "regulator_eigenvalues": cplx(&reg),
        "observer_eigenvalues": cplx(&obs),
        "loop_eigenvalues": cplx(&eig),
        "loop_spectral_abscissa": abscissa,
        "delay_margin_s": margin.map(|m| m.delay_s),
        "delay_crossover_rad_s": margin.map(|m| m.crossover_rad_s),
        "scenario": a.write_scenario.as_ref().map(|p| p.display().to_string()),
    });
    print(a.s.json, &v, || {
        let mut t = format!(
            "LQR on the standing vehicle, {} rail: {} states, {} coil voltages\n  Q: {}; R = {r:e} I [1/V²]\n\nK [V per state unit] (u = u₀ − K x̂):\n",
            match track { LqrTrack::Rigid => "a rigid", LqrTrack::Flexible => "the flexible" },
            lin.names.len(),
            k.nrows(),
            weights.q.iter().map(|(n, w)| format!("{n} {w:e}")).collect::<Vec<_>>().join(", "),
        );
        t += &format!("  {:>8}", "magnet");
        for n in &lin.names {
            t += &format!(" {n:>11}");
        }
        t += "\n";
        for row in 0..k.nrows() {
            t += &format!("  {:>8}", row + 1);
            for c in 0..k.ncols() {
                t += &format!(" {:>11.4e}", k[(row, c)]);
            }
            t += "\n";
        }
        let slowest = |v: &[emslev_cosim::analysis::Complex<f64>]| -> String {
            let mut w: Vec<_> = v.iter().filter(|l| l.im >= 0.0).collect();
            w.sort_by(|x, y| y.re.total_cmp(&x.re));
            w.iter()
                .take(4)
                .map(|l| fmt_eig(l))
                .collect::<Vec<_>>()
                .join(", ")
        };
        t += &format!("\nregulator A − BK: slowest {}\n", slowest(&reg));
        t += &format!("observer  A − LC: slowest {}\n", slowest(&obs));
        t += &format!(
            "the loop on the scenario's track (plant, observer, feedback; {} states): spectral abscissa {abscissa:.4} /s ({})\n",
            eig.len(),
            if abscissa < 0.0 { "stable" } else { "UNSTABLE" }
        );
        t += &match margin {
            Some(m) => format!(
                "delay margin {:.1} µs (crossing at {:.1} Hz)\n",
                m.delay_s * 1e6,
                m.crossover_rad_s / (2.0 * std::f64::consts::PI)
            ),
            None if abscissa < 0.0 => "delay margin: no crossing found\n".into(),
            None => String::new(),
        };
        if let Some(p) = &a.write_scenario {
            t += &format!("written: {}\n", p.display());
        }
        t
    })?;
    if let Some(mut w) = out {
        write!(
            w,
            "# State feedback by `emslev design lqr` ({} rail; Q: {}; R = {r:e} I).\n# Regulator's slowest eigenvalue {:.3} /s; loop's spectral abscissa {abscissa:.3} /s.\n{text}",
            match track { LqrTrack::Rigid => "rigid", LqrTrack::Flexible => "flexible" },
            weights.q.iter().map(|(n, w)| format!("{n}={w:e}")).collect::<Vec<_>>().join(", "),
            reg.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max),
        )
        .map_err(|e| anyhow::anyhow!("--write-scenario: {e}"))?;
        w.finish().map_err(file_err)?;
    }
    if abscissa >= 0.0 {
        emslev_sys::errln!(
            "design lqr: the loop on the scenario's own track is unstable (abscissa {abscissa:.4} /s): the design model leaves out what destabilises it (try --track flexible standing, or other weights)"
        );
    }
    Ok(())
}

//! `emslev tune SCENARIO`: gain tuning of the thesis's standing loop (thesis §10.2).

use super::args::TuneArgs;
use crate::{load_thesis, print, usage};
use anyhow::Result;
use emslev_cosim::tune::{tune, Evaluation, Objective, TuneSpec};
use serde_json::json;

fn parse_disturbance(s: &str) -> Result<(f64, f64)> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| usage(format!("--disturbance `{s}`: expected OFFSET,RATE")))?;
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|e| usage(format!("--disturbance `{s}`: {e}")))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|e| usage(format!("--disturbance `{s}`: {e}")))?;
    if !(a.is_finite() && b.is_finite()) || (a == 0.0 && b == 0.0) {
        return Err(usage(format!("--disturbance `{s}`: finite, not both 0")));
    }
    Ok((a, b))
}

fn line(name: &str, e: &Evaluation) -> String {
    format!(
        "  {name:<9} K_p {:>10.1}  K_d {:>10.1}  K_i {:>8.1} | settling {}  overshoot {:>6.1} %  peak {:>7.2} A  |u| ≤ {:>8.1} V  delay margin {}  boundary {:>5.1} %  {}\n",
        e.gains.kp,
        e.gains.kd,
        e.gains.ki,
        e.settling_s.map_or("   never".into(), |t| format!("{t:>6.3} s")),
        e.overshoot * 100.0,
        e.peak_current_a,
        e.peak_voltage_v,
        e.delay_margin_s.map_or("   none".into(), |d| format!("{:>7.1} µs", d * 1e6)),
        e.boundary_distance * 100.0,
        if e.feasible { "feasible".to_string() } else { format!("infeasible: {}", e.violations.join("; ")) }
    )
}

/// Runs `emslev tune` without `--speeds`.
pub fn run(a: TuneArgs) -> Result<()> {
    for (flag, given) in [
        ("--seeds", !a.seeds.is_empty()),
        ("--param", !a.params.is_empty()),
        ("--max-gap-deviation-mm", a.max_gap_deviation_mm.is_some()),
        ("--max-current-a", a.max_current_a.is_some()),
        ("--max-wz", a.max_wz.is_some()),
        ("--max-stroke-mm", a.max_stroke_mm.is_some()),
        ("--journal", a.journal.is_some()),
        ("--write-scenario", a.write_scenario.is_some()),
        ("--shard", a.shard.is_some()),
        ("--journal-from", !a.journal_from.is_empty()),
    ] {
        if given {
            return Err(usage(format!("{flag} tunes at speed: give --speeds too")));
        }
    }
    let objective = Objective::parse(a.objective.as_deref().unwrap_or("settling"))
        .map_err(|e| usage(format!("--objective {e}")))?;
    let starts = a.starts.unwrap_or(4);
    let s = load_thesis(&a.s, "tune")?;
    crate::analyze::controlled(&s)?;
    if s.controller.period_ticks > 1 {
        return Err(usage(format!(
            "controller.period_ticks = {}: tune's runs and constraints (delay margin, distance to the boundary) are the continuous controller's; for a digital controller check gains with `emslev analyze sampled` and `study delay`",
            s.controller.period_ticks
        )));
    }
    if !(s.controller.kp > 0.0 && s.controller.kd > 0.0) {
        return Err(usage(
            "tune starts from the scenario's gains: K_p and K_d must be positive",
        ));
    }
    if !(10..=2000).contains(&a.max_evals) || !(1..=12).contains(&starts) {
        return Err(usage("--max-evals 10…2000, --starts 1…12"));
    }
    if !(a.min_boundary_distance.is_finite() && (0.0..0.5).contains(&a.min_boundary_distance)) {
        return Err(usage("--min-boundary-distance: between 0 and 0.5"));
    }
    for (n, v) in [
        ("--min-delay-margin-us", a.min_delay_margin_us),
        ("--voltage-limit-v", a.voltage_limit_v),
    ] {
        if v.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
            return Err(usage(format!("{n}: must be positive")));
        }
    }
    let disturbances = if a.disturbances.is_empty() {
        vec![(1e-4, 0.0), (-1e-4, 0.0), (1e-3, 0.0), (-3e-4, 0.0)]
    } else {
        a.disturbances
            .iter()
            .map(|d| parse_disturbance(d))
            .collect::<Result<_>>()?
    };
    let spec = TuneSpec {
        objective,
        min_delay_margin_s: a.min_delay_margin_us.map(|u| u * 1e-6),
        min_boundary_distance: a.min_boundary_distance,
        voltage_limit_v: a.voltage_limit_v,
        disturbances,
        max_evals: a.max_evals,
        starts,
    };
    let bar = indicatif::ProgressBar::new((spec.max_evals * spec.starts) as u64);
    if a.s.json || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_message("evaluations");
    let r = tune(&s, &spec, &|n| bar.set_position(n as u64));
    bar.finish_and_clear();
    // The check: the tuned gains in the co-simulation's fixed-tick engine (another integrator
    // on the tick grid) must hold from every start and settle within 2 % of the reference's.
    let check = r.best.as_ref().map(|b| {
        let mut sc = s.clone();
        sc.controller.kp = b.gains.kp;
        sc.controller.kd = b.gains.kd;
        sc.controller.ki = b.gains.ki;
        let dur = b.settling_s.unwrap_or(1.0) * 1.5 + 1.0;
        spec.disturbances
            .iter()
            .map(|&(off, rate)| {
                let mut c = sc.clone();
                c.initial.gap_m = Some(s.magnet.target_gap_m + off);
                c.initial.gap_rate_m_s = Some(rate);
                c.initial.current_a = None;
                c.sim.duration_s = dur;
                let res = emslev_cosim::sim::simulate(
                    &c,
                    &emslev_cosim::sim::SimOptions {
                        engine: emslev_cosim::sim::Engine::Tick,
                        sample_s: None,
                        actuator_delay_ticks: 0,
                    },
                    &mut |_| {},
                );
                match res {
                    Ok(r) if r.summary.events.is_empty() => {
                        let dev = (r.summary.last.gap_m - s.magnet.target_gap_m).abs();
                        (off, rate, dev <= 0.02 * off.abs().max(1e-6), dev)
                    }
                    _ => (off, rate, false, f64::NAN),
                }
            })
            .collect::<Vec<_>>()
    });
    let v = json!({
        "objective": spec.objective,
        "constraints": {
            "min_delay_margin_s": spec.min_delay_margin_s,
            "min_boundary_distance": spec.min_boundary_distance,
            "voltage_limit_v": spec.voltage_limit_v,
            "disturbances": spec.disturbances,
        },
        "scenario": r.scenario,
        "best": r.best,
        "improvement": r.best.as_ref().map(|b| 1.0 - b.objective / r.scenario.objective),
        "evaluations": r.evaluations,
        "starts": r.starts.iter().map(|(g, o)| json!({"gains": g, "objective": if o.is_finite() { json!(o) } else { json!(null) }})).collect::<Vec<_>>(),
        "tick_engine_check": check.as_ref().map(|c| c.iter().map(|(o, r, ok, dev)| json!({"offset_m": o, "rate_m_s": r, "held": ok, "final_deviation_m": dev})).collect::<Vec<_>>()),
    });
    print(a.s.json, &v, || {
        let mut t = format!(
            "gain tuning of the {} model: minimise {:?} from {} initial disturbances, {} evaluations\n",
            s.model.kind.name(),
            spec.objective,
            spec.disturbances.len(),
            r.evaluations
        );
        t += &line("scenario", &r.scenario);
        match &r.best {
            Some(b) => {
                t += &line("tuned", b);
                if r.scenario.objective.is_finite() {
                    t += &format!(
                        "  objective {:.6} → {:.6} ({:+.1} %)\n",
                        r.scenario.objective,
                        b.objective,
                        (b.objective / r.scenario.objective - 1.0) * 100.0
                    );
                }
            }
            None => t += "  no feasible gains found: relax a constraint or add --starts\n",
        }
        if let Some(c) = &check {
            let ok = c.iter().all(|x| x.2);
            t += &format!(
                "  check in the fixed-tick engine: {}\n",
                if ok {
                    "held and settled from every start".to_string()
                } else {
                    format!(
                        "FAILED for {:?}",
                        c.iter()
                            .filter(|x| !x.2)
                            .map(|x| (x.0, x.1))
                            .collect::<Vec<_>>()
                    )
                }
            );
        }
        t
    })?;
    Ok(())
}

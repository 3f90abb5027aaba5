//! `emslev tune SCENARIO --speeds …`: tuning a guideway vehicle at speed (issue 27, item 4) —
//! the arguments checked, the journal opened, progress shown, the result and what binds
//! printed, the tuned scenario written.

use super::args::TuneArgs;
use crate::{create_out, file_err, print, usage};
use anyhow::Result;
use emslev_cosim::tune::speed::{
    scenario_at, tune, value_of, Journal, Param, SpeedEvaluation, SpeedObjective, SpeedSpec,
};
use serde_json::json;
use std::io::Write;

/// Most runs of one point (speeds × seeds).
const MAX_RUNS: usize = 1000;

fn point(name: &str, params: &[Param], e: &SpeedEvaluation) -> String {
    let vals: Vec<String> = params
        .iter()
        .zip(&e.values)
        .map(|(p, v)| format!("{} {v:.6}", p.key))
        .collect();
    let mut t = format!("  {name}: {}\n", vals.join(", "));
    for r in &e.runs {
        t += &format!(
            "    {:>7.1} km/h seed {:<4} gap dev {:>8.4} mm  peak |u| {:>9.1} V ({:>5.1} % at the bound)  peak {:>7.2} A  W_z {:>6.3}  {}{}\n",
            r.speed_kmh,
            r.seed,
            r.gap_deviation_m * 1e3,
            r.peak_voltage_v,
            r.at_limit_share * 100.0,
            r.peak_current_a,
            r.ride_index,
            r.stroke_m.map_or(String::new(), |x| format!("stroke {:>6.3} mm  ", x * 1e3)),
            r.event.as_ref().map_or("held".to_string(), |(k, t)| format!("{k} at {t:.3} s"))
        );
    }
    t += &format!(
        "    standing loop: spectral abscissa {}{}; {}\n",
        e.abscissa_per_s
            .map_or("(no fixed point)".into(), |a| format!("{a:.4} 1/s")),
        e.delay_margin_s.map_or(String::new(), |d| format!(
            ", delay margin {:.1} µs",
            d * 1e6
        )),
        if e.feasible() {
            "every constraint met".to_string()
        } else {
            format!("misses: {}", e.violations.join("; "))
        }
    );
    t
}

/// Runs the tuner at speed.
pub fn run(a: TuneArgs) -> Result<()> {
    let s = crate::load_model(&a.s, "tune --speeds")?;
    if s.model.kind != emslev_cosim::ModelKind::Guideway {
        return Err(usage(format!(
            "tune --speeds runs the guideway model; this scenario's model.kind is `{}` (without --speeds, tune tunes the thesis's standing loop)",
            s.model.kind.name()
        )));
    }
    if a.max_stroke_mm.is_some() && s.vehicle.modules.is_none() {
        return Err(usage(
            "--max-stroke-mm bounds the secondary suspension of a vehicle as built ([vehicle.modules]); this vehicle is one rigid body",
        ));
    }
    if !a.disturbances.is_empty() {
        return Err(usage(
            "--disturbance is the standing tuner's; at speed the runs are the speed study's",
        ));
    }
    if a.min_delay_margin_us
        .is_some_and(|v| !(v.is_finite() && v > 0.0))
    {
        return Err(usage("--min-delay-margin-us: a positive number of µs"));
    }
    let objective = SpeedObjective::parse(a.objective.as_deref().unwrap_or("ride-index"))
        .map_err(|e| usage(format!("--objective {e}")))?;
    let starts = a.starts.unwrap_or(1);
    if !(10..=2000).contains(&a.max_evals) || !(1..=12).contains(&starts) {
        return Err(usage("--max-evals 10…2000, --starts 1…12"));
    }
    let shard = crate::study::parse_shard(a.shard.as_deref())?;
    if a.shard.is_some() {
        if a.journal.is_none() {
            return Err(usage(
                "--shard: give each shard its own --journal (the merge replays them)",
            ));
        }
        if shard.1 > starts {
            return Err(usage(format!(
                "--shard {}: {} shards of {starts} starts (--starts) leave shards with nothing to run",
                a.shard.as_deref().unwrap_or_default(),
                shard.1
            )));
        }
    }
    for &v in &a.speeds {
        if !(v.is_finite() && (0.0..=7200.0).contains(&v)) {
            return Err(usage(format!(
                "--speeds: {v} km/h is outside 0 to 7200 km/h"
            )));
        }
    }
    let seeds = if a.seeds.is_empty() {
        vec![s.irregularity.seed]
    } else {
        a.seeds.clone()
    };
    if a.speeds.len() * seeds.len() > MAX_RUNS {
        return Err(usage(format!(
            "--speeds × --seeds: {} runs a point; at most {MAX_RUNS}",
            a.speeds.len() * seeds.len()
        )));
    }
    let params: Vec<Param> = if a.params.is_empty() {
        ["controller.kp", "controller.kd"]
            .iter()
            .map(|k| {
                let v = value_of(&s, k).unwrap_or(0.0);
                if v > 0.0 {
                    Ok(Param {
                        key: k.to_string(),
                        lo: v / 4.0,
                        hi: v * 4.0,
                    })
                } else {
                    Err(usage(format!(
                        "{k} = {v}: the default ranges are ¼ to 4 times the scenario's gains; give --param {k}=LO:HI"
                    )))
                }
            })
            .collect::<Result<_>>()?
    } else {
        a.params
            .iter()
            .map(|p| Param::parse(p).map_err(|e| usage(format!("--param {e}"))))
            .collect::<Result<_>>()?
    };
    for p in &params {
        // A key the scenario does not have, or a value of another type, is refused now.
        if let Err(e) = scenario_at(&s, std::slice::from_ref(p), &[p.at(0.5)]) {
            if matches!(
                e,
                emslev_cosim::ConfigError::Schema { .. }
                    | emslev_cosim::ConfigError::Override { .. }
            ) {
                return Err(usage(format!("--param {}: {e}", p.key)));
            }
        }
    }
    for (n, v) in [
        ("--voltage-limit-v", a.voltage_limit_v),
        ("--max-gap-deviation-mm", a.max_gap_deviation_mm),
        ("--max-current-a", a.max_current_a),
        ("--max-wz", a.max_wz),
        ("--max-stroke-mm", a.max_stroke_mm),
    ] {
        if v.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
            return Err(usage(format!("{n}: must be positive")));
        }
    }
    let spec = SpeedSpec {
        params,
        speeds_m_s: a.speeds.iter().map(|v| v / 3.6).collect(),
        seeds,
        objective,
        max_gap_deviation_m: a
            .max_gap_deviation_mm
            .map_or(0.4 * s.magnet.target_gap_m, |m| m * 1e-3),
        max_voltage_v: a.voltage_limit_v,
        max_current_a: a.max_current_a,
        max_ride_index: a.max_wz,
        min_delay_margin_s: a.min_delay_margin_us.map(|u| u * 1e-6),
        max_stroke_m: a.max_stroke_mm.map(|v| v * 1e-3),
        max_evals: a.max_evals,
        starts,
    };
    let write_out = create_out(a.write_scenario.as_ref(), "--write-scenario")?;
    let mut journal = match &a.journal {
        None => Journal::none(),
        Some(p) => {
            let (mut out, existing) =
                emslev_sys::Output::append(p, "--journal", emslev_sys::Kind::JOURNAL)
                    .map_err(file_err)?;
            let mut text = existing.unwrap_or_default();
            if !text.is_empty() && !text.ends_with('\n') {
                // A line cut short by a crash mid-write: dropped (its point runs again).
                let keep = text.rfind('\n').map_or(0, |i| i + 1);
                emslev_sys::errln!(
                    "tune: {}: dropping a last line cut short ({} bytes); its point runs again",
                    p.display(),
                    text.len() - keep
                );
                out.truncate(keep as u64).map_err(file_err)?;
                text.truncate(keep);
            }
            Journal::resume(&text, Box::new(out), &spec)
                .map_err(|e| usage(format!("--journal {}: {e}", p.display())))?
        }
    };
    for p in &a.journal_from {
        let text = emslev_sys::read::read_text(p, emslev_sys::Kind::JOURNAL).map_err(file_err)?;
        // A last line cut short by a crash mid-write: its point is not taken.
        let keep = if text.ends_with('\n') || text.is_empty() {
            text.as_str()
        } else {
            &text[..text.rfind('\n').map_or(0, |i| i + 1)]
        };
        let n = journal
            .absorb(keep, &spec)
            .map_err(|e| usage(format!("--journal-from {}: {e}", p.display())))?;
        emslev_sys::errln!("tune: {}: {n} evaluations taken in", p.display());
    }
    if journal.resumed > 0 {
        emslev_sys::errln!(
            "tune: {} evaluations in the journal: replayed, not run again",
            journal.resumed
        );
    }
    let runs = spec.speeds_m_s.len() * spec.seeds.len();
    let bar = indicatif::ProgressBar::new((spec.max_evals * spec.starts) as u64);
    if a.s.json || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_message(format!("points ({runs} runs each)"));
    let mut started = emslev_cosim::pacing::Stopwatch::start();
    let r = tune(&s, &spec, &mut journal, shard, &|made, replayed| {
        bar.set_position((made + replayed) as u64);
        if bar.is_hidden() && made > 0 && made.is_multiple_of(10) {
            emslev_sys::errln!("tune: {made} points evaluated ({replayed} replayed)");
        }
    })?;
    bar.finish_and_clear();
    let secs = started.elapsed_s();
    let chosen = r.best.as_ref();
    if let (Some(mut w), Some(b)) = (write_out, chosen) {
        let sc = scenario_at(&s, &spec.params, &b.values).map_err(usage)?;
        let head: String = spec
            .params
            .iter()
            .zip(&b.values)
            .map(|(p, v)| format!("#   {} = {v:?}\n", p.key))
            .collect();
        write!(
            w,
            "# Tuned at speed by `emslev tune --speeds`: {} at {:?} km/h, seeds {:?}\n{head}{}",
            match spec.objective {
                SpeedObjective::RideIndex => "least W_z",
                SpeedObjective::GapDeviation => "least gap deviation",
                SpeedObjective::PeakVoltage => "least peak |u|",
                SpeedObjective::PeakCurrent => "least peak current",
            },
            a.speeds,
            spec.seeds,
            sc.to_toml()
        )
        .map_err(|e| anyhow::anyhow!("--write-scenario: {e}"))?;
        w.finish().map_err(file_err)?;
    }
    if let (None, Some(p)) = (&r.best, &a.write_scenario) {
        emslev_sys::errln!(
            "tune: no point met every constraint: {} not written",
            p.display()
        );
    }
    let v = json!({
        "spec": spec,
        "scenario": r.scenario,
        "best": r.best,
        "nearest": r.nearest,
        "evaluations": r.evaluations,
        "replayed": r.replayed,
        "seconds": secs,
        "written": chosen.and(a.write_scenario.as_ref()).map(|p| p.display().to_string()),
    });
    print(a.s.json, &v, || {
        let mut t = format!(
            "tuning at speed: {} over {:?} km/h × seeds {:?} ({} runs a point), minimise {:?}; {} points evaluated, {} replayed, {:.1} s\n",
            spec.params.iter().map(|p| format!("{} in [{}, {}]", p.key, p.lo, p.hi)).collect::<Vec<_>>().join(", "),
            a.speeds,
            spec.seeds,
            runs,
            spec.objective,
            r.evaluations,
            r.replayed,
            secs
        );
        t += &point("scenario", &spec.params, &r.scenario);
        match (&r.best, &r.nearest) {
            (Some(b), _) => t += &point("tuned", &spec.params, b),
            (None, Some(n)) => {
                t += "  no point met every constraint; the nearest one found, and what binds there:\n";
                t += &point("nearest", &spec.params, n);
            }
            (None, None) => t += "  nothing evaluated\n",
        }
        if let (Some(_), Some(p)) = (&r.best, &a.write_scenario) {
            t += &format!("scenario: {}\n", p.display());
        }
        t
    })
}

//! `emslev study tracks`: the same vehicle at the same speeds over each track model.

use crate::{create_out, file_err, plot, print, usage};
use anyhow::Result;
use emslev_cosim::analysis::GridRange;
use emslev_cosim::study::{speed_point, track_models, SpeedRow};
use emslev_cosim::table::{Opt, Table};
use emslev_cosim::Scenario;
use emslev_sys::{errln, OutFile};
use serde_json::json;

/// Most runs of one comparison (tracks × speeds).
const MAX_RUNS: usize = 2000;

/// The worst magnet's largest gap deviation  [m].
fn worst(r: &SpeedRow) -> f64 {
    r.max_gap_deviation_m.iter().copied().fold(0.0, f64::max)
}

/// `emslev study tracks`.
pub(crate) fn tracks_study(
    s: &Scenario,
    json_mode: bool,
    speeds: GridRange,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    use rayon::prelude::*;
    if s.model.kind != emslev_cosim::ModelKind::Guideway {
        return Err(usage(format!(
            "study tracks runs the guideway model; this scenario's model.kind is `{}` (set model.kind = \"guideway\")",
            s.model.kind.name()
        )));
    }
    let models = track_models(s).map_err(usage)?;
    let v: Vec<f64> = (0..speeds.n).map(|i| speeds.at(i) / 3.6).collect();
    for &x in &v {
        if !(x.is_finite() && (0.0..=2000.0).contains(&x)) {
            return Err(usage(format!(
                "--speed: {} km/h is outside 0 to 7200 km/h",
                x * 3.6
            )));
        }
    }
    if v.len() * models.len() > MAX_RUNS {
        return Err(usage(format!(
            "--speed: {} speeds × {} tracks; at most {MAX_RUNS} runs",
            v.len(),
            models.len()
        )));
    }
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    let jobs: Vec<(usize, usize)> = (0..models.len())
        .flat_map(|m| (0..v.len()).map(move |i| (m, i)))
        .collect();
    let total = jobs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let rows: Vec<(usize, usize, SpeedRow)> = jobs
        .par_iter()
        .map(|&(m, i)| -> Result<_> {
            let r = speed_point(&models[m].scenario, v[i])?;
            let c = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            errln!(
                "tracks: {c}/{total} done ({} at {:.1} km/h)",
                models[m].name,
                r.speed_kmh
            );
            Ok((m, i, r))
        })
        .collect::<Result<_>>()?;
    if let Some(w) = csv_out {
        let mut t = Table::new(
            w,
            &[
                "track",
                "speed_kmh",
                "max_gap_deviation_m",
                "peak_current_a",
                "max_deflection_m",
                "acc_rms_m_s2",
                "sperling_wz",
                "event",
            ],
        )?;
        for (m, _, r) in &rows {
            let peak = r.peak_current_a.iter().copied().fold(0.0, f64::max);
            let event = Opt(r.event.as_ref().map(|e| e.0.as_str()));
            t.row([
                &models[*m].name as &dyn std::fmt::Display,
                &r.speed_kmh,
                &worst(r),
                &peak,
                &r.max_deflection_m,
                &r.acc_rms_m_s2,
                &r.sperling_wz,
                &event,
            ])?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(o) = png_out {
        let series: Vec<(&str, Vec<(f64, f64)>)> = models
            .iter()
            .enumerate()
            .map(|(m, tm)| {
                (
                    tm.name,
                    rows.iter()
                        .filter(|r| r.0 == m && r.2.event.is_none())
                        .map(|r| (r.2.speed_kmh, worst(&r.2) * 1e3))
                        .collect(),
                )
            })
            .collect();
        plot::tracks_png(&series, o)?;
    }
    let value = json!({
        "tracks": models.iter().map(|m| json!({"name": m.name, "what": m.what})).collect::<Vec<_>>(),
        "points": rows.iter().map(|(m, _, r)| json!({
            "track": models[*m].name,
            "speed_kmh": r.speed_kmh,
            "max_gap_deviation_m": worst(r),
            "peak_current_a": r.peak_current_a.iter().copied().fold(0.0, f64::max),
            "max_deflection_m": r.max_deflection_m,
            "acc_rms_m_s2": r.acc_rms_m_s2,
            "sperling_wz": r.sperling_wz,
            "event": r.event,
        })).collect::<Vec<_>>(),
    });
    print(json_mode, &value, || {
        let mut t = format!(
            "the same vehicle ({} magnets, {} s per run) over each track model of {} m spans:\n",
            s.vehicle.magnets_m.len(),
            s.sim.duration_s,
            s.guideway.span_m
        );
        for m in &models {
            t += &format!("  {:<22} {}\n", m.name, m.what);
        }
        t += "  speed km/h  track                   max gap dev mm  peak A   max mid-span mm  acc rms m/s²   Wz    event\n";
        for i in 0..v.len() {
            for (m, _, r) in rows.iter().filter(|r| r.1 == i) {
                t += &format!(
                    "  {:>10.1}  {:<22} {:>14.4}  {:>6.2}  {:>15.4}  {:>12.4}  {:>5.3}  {}\n",
                    r.speed_kmh,
                    models[*m].name,
                    worst(r) * 1e3,
                    r.peak_current_a.iter().copied().fold(0.0, f64::max),
                    r.max_deflection_m * 1e3,
                    r.acc_rms_m_s2,
                    r.sperling_wz,
                    r.event
                        .as_ref()
                        .map_or("none".to_string(), |(e, at)| format!("{e} at {at:.4} s"))
                );
            }
        }
        t
    })
}

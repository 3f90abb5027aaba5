//! The critical delay: bisection over co-simulation runs on whole ticks of injected latency,
//! each judged by the growth of its gap oscillation.

use super::*;

/// Which link a delay study varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DelayLink {
    /// controller → plant.
    Actuator,
    /// plant → controller.
    Sensor,
    /// both, by the same number of ticks each.
    Both,
}

impl std::str::FromStr for DelayLink {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "actuator" => Ok(Self::Actuator),
            "sensor" => Ok(Self::Sensor),
            "both" => Ok(Self::Both),
            _ => Err(format!("`{s}`: expected actuator, sensor or both")),
        }
    }
}

/// Result of `study delay`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DelayStudy {
    /// Link varied.
    pub link: DelayLink,
    /// Smallest injected delay (per varied link) at which the loop is unstable  [ticks].
    pub critical_delay_ticks: Option<u64>,
    /// The same in seconds.
    pub critical_delay_s: Option<f64>,
    /// Total loop delay at the critical point: injected on the loop + half the hold (h/2, or
    /// T/2 for a digital controller)  [s].
    pub loop_delay_s: Option<f64>,
    /// Exact margin of the linearised loop (`analyze delay-margin`)  [s].
    pub analytic_delay_margin_s: Option<f64>,
    /// Chapter-9 Taylor figure  [s].
    pub taylor_delay_margin_s: Option<f64>,
    /// Controller period  [ticks].
    pub period_ticks: u64,
    /// The exact answer of the sampled loop (`analyze sampled`: the continuous plant under a
    /// controller sampling every `period_ticks` with a zero-order hold): the smallest injected
    /// delay per varied link at which it is unstable  [ticks]; `None` when no delay up to the
    /// search limit destabilises it, or when it is unstable without delay.
    pub sampled_critical_delay_ticks: Option<u64>,
    /// [injected ticks, envelope growth rate 1/s] of every run, ascending (∞ for a run that
    /// touched the rail or fell away).
    pub growth_rate_per_delay: Vec<(u64, f64)>,
    /// Tick  [s].
    pub tick_s: f64,
    /// Simulated time per run  [s].
    pub duration_s: f64,
}

/// Envelope growth rate of the gap oscillation in a run: slope of log(half range) per window
/// over the last two thirds; +∞ if the run ended in an event.
pub fn envelope_growth(samples: &[crate::sim::Sample], window_s: f64, event: bool) -> f64 {
    if event {
        return f64::INFINITY;
    }
    let Some(last) = samples.last() else {
        return f64::NAN;
    };
    let t_end = last.t_s;
    let mut pts = Vec::new();
    let mut a = t_end / 3.0;
    let mut i = 0;
    while a + window_s <= t_end + 1e-12 {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        while i < samples.len() && samples[i].t_s < a {
            i += 1;
        }
        let mut j = i;
        while j < samples.len() && samples[j].t_s < a + window_s {
            lo = lo.min(samples[j].gap_m);
            hi = hi.max(samples[j].gap_m);
            j += 1;
        }
        if hi > lo {
            pts.push((a + 0.5 * window_s, (0.5 * (hi - lo)).ln()));
        }
        a += window_s;
    }
    if pts.len() < 3 {
        return f64::NAN;
    }
    let n = pts.len() as f64;
    let (mt, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let var: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    cov / var
}

/// Finds the critical injected latency by bisection over co-simulation runs (the tick
/// engine: the co-simulation's exact semantics, bit-identical to the multi-process run), each
/// judged from its gap signal. Runs go in parallel over the available cores.
pub fn delay_study(
    s: &Scenario,
    link: DelayLink,
    duration_s: f64,
) -> Result<DelayStudy, StudyError> {
    use rayon::prelude::*;
    let model = Model::from_scenario(s);
    let lin = Linear::of(&model);
    let dm = crate::analysis::delay_margin(&lin, crate::analysis::Gains::of(&model))?;
    let h = s.sim.tick_s;
    let per_tick = if link == DelayLink::Both { 2.0 } else { 1.0 };
    let base = crate::latency::LatencyPlan::of(s);
    let n = s.controller.period_ticks.max(1);
    // The hold adds about half its period: h/2 for the tick, T/2 for a digital controller.
    let base_loop = base.loop_delay_ticks() as f64 * h + 0.5 * n as f64 * h;
    let search = dm.delay_margin_s.map_or(2_000, |t| {
        ((2.0 * t / h) as u64 + 50).clamp(50, crate::scenario::MAX_LATENCY_TICKS.min(5_000))
    });
    let sampled = crate::sampled::sampled_delay_margin(
        &lin,
        h,
        n,
        crate::analysis::Gains::of(&model),
        base.loop_delay_ticks() + search,
    )
    .ok()
    .and_then(|m| m.critical_delay_ticks)
    .map(|total| {
        let extra = total.saturating_sub(base.loop_delay_ticks());
        extra.div_ceil(per_tick as u64)
    });
    let window = dm
        .crossover_rad_s
        .map_or(0.25, |w| (4.0 * 2.0 * std::f64::consts::PI / w).max(0.02))
        .min(duration_s / 8.0);
    let run = |d: u64| -> Result<(u64, f64), StudyError> {
        let mut sc = s.clone();
        sc.sim.duration_s = duration_s;
        let add = |cur: Option<u64>| Some(cur.unwrap_or(0) + d);
        match link {
            DelayLink::Actuator => sc.latency.actuator_ticks = add(Some(base.actuator.delay_ticks)),
            DelayLink::Sensor => sc.latency.sensor_ticks = add(Some(base.sensor.delay_ticks)),
            DelayLink::Both => {
                sc.latency.actuator_ticks = add(Some(base.actuator.delay_ticks));
                sc.latency.sensor_ticks = add(Some(base.sensor.delay_ticks));
            }
        }
        sc.latency.actuator_s = None;
        sc.latency.sensor_s = None;
        let sample = (window / 50.0).max(h);
        let r = simulate(
            &sc,
            &SimOptions {
                engine: Engine::Tick,
                sample_s: Some(sample),
                actuator_delay_ticks: 0,
            },
            &mut |_| {},
        )?;
        Ok((
            d,
            envelope_growth(&r.samples, window, !r.summary.events.is_empty()),
        ))
    };
    // Start around the analytic prediction (the sampled loop's, exact in ticks), then bisect
    // on whole ticks.
    let guess = match sampled {
        Some(d) => d as f64,
        None => dm
            .delay_margin_s
            .map_or(10.0, |t| ((t - base_loop) / (per_tick * h)).max(0.0)),
    };
    let g = guess.round() as u64;
    let mut probes: Vec<u64> = (g.saturating_sub(3)..=g + 3).collect();
    probes.extend([0, g / 4, g / 2, (3 * g) / 4, g + g / 4 + 4]);
    probes.sort_unstable();
    probes.dedup();
    let mut results: Vec<(u64, f64)> = probes
        .par_iter()
        .map(|&d| run(d))
        .collect::<Result<_, _>>()?;
    let unstable = |r: &(u64, f64)| r.1 > 0.0 || r.1.is_infinite();
    // Bracket: largest stable below the smallest unstable.
    let mut guard = 0;
    loop {
        results.sort_by_key(|r| r.0);
        results.dedup_by_key(|r| r.0);
        let first_unstable = results.iter().find(|r| unstable(r)).map(|r| r.0);
        let Some(u) = first_unstable else {
            // Nothing unstable yet: double the range.
            let top = results.last().map_or(1, |r| r.0.max(1)) * 2;
            if top > crate::scenario::MAX_LATENCY_TICKS || guard > 20 {
                break;
            }
            results.push(run(top)?);
            guard += 1;
            continue;
        };
        let below = results.iter().filter(|r| r.0 < u).map(|r| r.0).max();
        match below {
            Some(b) if u - b <= 1 => break,
            Some(b) => {
                let mid = b + (u - b) / 2;
                results.push(run(mid)?);
            }
            None => break,
        }
        guard += 1;
        if guard > 60 {
            break;
        }
    }
    results.sort_by_key(|r| r.0);
    let crit = results.iter().find(|r| unstable(r)).map(|r| r.0);
    Ok(DelayStudy {
        link,
        critical_delay_ticks: crit,
        critical_delay_s: crit.map(|d| d as f64 * h),
        loop_delay_s: crit.map(|d| base_loop + per_tick * d as f64 * h),
        analytic_delay_margin_s: dm.delay_margin_s,
        taylor_delay_margin_s: dm.taylor_delay_margin_s,
        period_ticks: n,
        sampled_critical_delay_ticks: sampled,
        growth_rate_per_delay: results,
        tick_s: h,
        duration_s,
    })
}

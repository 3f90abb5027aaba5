//! Studies that combine the linear analysis with nonlinear simulation: the limit cycle past
//! the Hopf point.

use crate::analysis::{hopf_points, spectral_abscissa, AnalysisError, Gains, Linear};
use crate::model::Model;
use crate::sim::{simulate, Engine, Event, SimError, SimOptions};
use crate::Scenario;
use serde::Serialize;

/// Why a study failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The analysis refused.
    #[error(transparent)]
    Analysis(#[from] AnalysisError),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A study's scenario or graph cannot run.
    #[error("{0}")]
    Setup(String),
    /// No complex pair crosses on this K_d line.
    #[error("no Hopf point at K_d = {kd}: {reason}")]
    NoHopf {
        /// K_d.
        kd: f64,
        /// Why.
        reason: String,
    },
}

/// The oscillation a nonlinear run settles on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LimitCycle {
    /// Half the peak-to-peak gap swing over the last ten periods  [m].
    pub amplitude_m: f64,
    /// Mean period from up-crossings of the mean gap  [s].
    pub period_s: Option<f64>,
    /// Amplitude of the ten periods before those  [m].
    pub previous_amplitude_m: f64,
    /// Growth rate of the amplitude between the two windows, ln(last/previous)/window  [1/s].
    pub growth_rate_per_s: f64,
    /// The two amplitudes agree within 2 % and the amplitude grows at less than a tenth of the
    /// linear rate: the run has reached a limit cycle (a run capped while it still grows
    /// linearly, slowly, is not settled however little it grew over twenty periods).
    pub settled: bool,
}

/// The normal form at the Hopf point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NormalForm {
    /// First Lyapunov coefficient l₁ (the critical eigenvector normalised in the state scale:
    /// gap and position in δ₀, rates in 20 δ₀/s, current in i₀)  [dimensionless·s].
    pub l1: f64,
    /// Re c₁ of ż = (α + iω) z + c₁ z|z|²  [1/s].
    pub re_c1: f64,
    /// dα/dK_p of the critical pair  [1/(s·V/m)].
    pub dalpha_dkp: f64,
    /// `supercritical` or `subcritical`.
    pub kind: &'static str,
    /// Gap amplitude the normal form predicts at the simulated K_p, 2|q_δ|√(−α/Re c₁)  [m]
    /// (`None` on the side without a small cycle).
    pub predicted_amplitude_m: Option<f64>,
}

/// The periodic orbits found directly (shooting, continued from the Hopf point).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HopfCycles {
    /// Every orbit of the branch at the simulated K_p (smallest first).
    pub at_simulated: Vec<crate::cycles::Orbit>,
    /// Every orbit at K_p,H·(1 − past): on the stable side, where a subcritical point has its
    /// unstable cycle, the edge of the region of attraction.
    pub at_mirror: Vec<crate::cycles::Orbit>,
    /// K_p of the mirror point.
    pub kp_mirror: f64,
    /// Folds of cycles on the continued branch.
    pub folds: Vec<crate::cycles::Fold>,
    /// Orbits computed on the branch.
    pub branch_points: usize,
    /// Why the continuation ended.
    pub branch_stopped: String,
}

/// `hopf --kd X`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HopfStudy {
    /// K_d of the line.
    pub kd: f64,
    /// K_p at the Hopf point.
    pub kp_hopf: f64,
    /// Crossing frequency  [rad/s].
    pub omega_rad_s: f64,
    /// ω/2π  [Hz].
    pub frequency_hz: f64,
    /// K_p of the nonlinear run.
    pub kp_simulated: f64,
    /// Largest real part of the linear loop at `kp_simulated`  [1/s].
    pub linear_growth_rate_per_s: f64,
    /// Simulated time  [s].
    pub duration_s: f64,
    /// The oscillation reached (`None` when the run ended in an event first).
    pub limit_cycle: Option<LimitCycle>,
    /// The event that ended the run, if any (the cycle is then not a bounded one).
    pub event: Option<Event>,
    /// The Lyapunov coefficient and what it predicts.
    pub normal_form: Option<NormalForm>,
    /// The cycles found directly.
    pub cycles: Option<HopfCycles>,
}

/// Finds the Hopf point at K_d and simulates the nonlinear model at K_p = K_p,H·(1 + past).
/// The run starts from the scenario's initial state, or from a 0.1 % gap offset when that is
/// the equilibrium; it lasts long enough for the linear growth to act 25 times over, at least
/// 20 periods and at most `max_duration_s`.
pub fn hopf_study(
    s: &Scenario,
    kd: f64,
    past: f64,
    max_duration_s: f64,
) -> Result<HopfStudy, StudyError> {
    let model = Model::from_scenario(s);
    let lin = Linear::of(&model);
    let ki = s.controller.ki;
    let points = hopf_points(&lin, kd, ki)?;
    let hp = points
        .iter()
        .copied()
        .max_by(|a, b| a.kp.total_cmp(&b.kp))
        .ok_or_else(|| StudyError::NoHopf {
            kd,
            reason: "the stable K_p interval has no complex-pair end".into(),
        })?;
    let kp = hp.kp * (1.0 + past);
    let growth = spectral_abscissa(&lin.closed_matrix(Gains { kp, kd, ki }));
    let period = 2.0 * std::f64::consts::PI / hp.omega_rad_s;
    let duration = if growth > 0.0 {
        (25.0 / growth).max(20.0 * period)
    } else {
        200.0 * period
    }
    .min(max_duration_s);
    let mut sc = s.clone();
    sc.controller.kp = kp;
    sc.controller.kd = kd;
    sc.sim.duration_s = duration;
    if sc.initial.gap_m.is_none() && sc.initial.gap_rate_m_s.is_none() {
        sc.initial.gap_m = Some(s.magnet.target_gap_m * 1.001);
    }
    let sample = period / 200.0;
    let res = simulate(
        &sc,
        &SimOptions {
            engine: Engine::Reference,
            sample_s: Some(sample),
            actuator_delay_ticks: 0,
        },
        &mut |_| {},
    )?;
    let event = res.summary.events.first().copied();
    let limit_cycle = if event.is_none() {
        measure_cycle(&res.samples, period, growth)
    } else {
        None
    };
    let (normal_form, cycles) = hopf_orbits(&model, kd, hp.kp, kp, past);
    Ok(HopfStudy {
        kd,
        kp_hopf: hp.kp,
        omega_rad_s: hp.omega_rad_s,
        frequency_hz: hp.omega_rad_s / (2.0 * std::f64::consts::PI),
        kp_simulated: kp,
        linear_growth_rate_per_s: growth,
        duration_s: duration,
        limit_cycle,
        event,
        normal_form,
        cycles,
    })
}

/// The normal form at K_p,H on the K_d line and the branch of cycles continued from it over K_p,H·(1 ± 5 past)
/// (at least ± 5 %), with the orbits at `kp` and at the mirror point.
fn hopf_orbits(
    model: &Model,
    kd: f64,
    kp_h: f64,
    kp: f64,
    past: f64,
) -> (Option<NormalForm>, Option<HopfCycles>) {
    use crate::cycles::{continue_from_hopf, cycles_at, ContinueOptions, ModelFlow, ShootOptions};
    let Ok((f, nf)) = ModelFlow::kp_line(model, kd, kp_h) else {
        return (None, None);
    };
    let normal = NormalForm {
        l1: nf.l1,
        re_c1: nf.re_c1,
        dalpha_dkp: nf.dalpha_dp,
        kind: nf.kind,
        predicted_amplitude_m: f.alpha(kp).and_then(|a| nf.predicted_amplitude(a)),
    };
    let span = (5.0 * past).max(0.05);
    let d0 = model.params.target_gap_m;
    let branch = continue_from_hopf(
        &f,
        nf,
        &ContinueOptions {
            p_range: [kp_h * (1.0 - span), kp_h * (1.0 + span)],
            observe_range: [0.02 * d0, 3.0 * d0],
            max_points: 150,
            first_r: 1e-3,
            shoot: ShootOptions::default(),
        },
        &mut |_| {},
    );
    let opt = ShootOptions::default();
    let kp_mirror = kp_h * (1.0 - past);
    let mut at = cycles_at(&f, &branch, kp, &opt);
    let mut mirror = cycles_at(&f, &branch, kp_mirror, &opt);
    at.sort_by(|a, b| a.amplitude.total_cmp(&b.amplitude));
    mirror.sort_by(|a, b| a.amplitude.total_cmp(&b.amplitude));
    (
        Some(normal),
        Some(HopfCycles {
            at_simulated: at,
            at_mirror: mirror,
            kp_mirror,
            folds: branch.folds,
            branch_points: branch.orbits.len(),
            branch_stopped: branch.stopped,
        }),
    )
}

/// Amplitude and period over the last ten nominal periods, compared with the ten before.
pub fn measure_cycle(
    samples: &[crate::sim::Sample],
    nominal_period: f64,
    linear_growth_per_s: f64,
) -> Option<LimitCycle> {
    let t_end = samples.last()?.t_s;
    let window = 10.0 * nominal_period;
    if t_end < 2.0 * window {
        return None;
    }
    let amp = |a: f64, b: f64| {
        let it = samples
            .iter()
            .filter(|s| s.t_s >= a && s.t_s <= b)
            .map(|s| s.gap_m);
        let (lo, hi) = it.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), g| {
            (l.min(g), h.max(g))
        });
        0.5 * (hi - lo)
    };
    let last = amp(t_end - window, t_end);
    let prev = amp(t_end - 2.0 * window, t_end - window);
    let tail: Vec<_> = samples.iter().filter(|s| s.t_s >= t_end - window).collect();
    let mean = tail.iter().map(|s| s.gap_m).sum::<f64>() / tail.len() as f64;
    let ups: Vec<f64> = tail
        .windows(2)
        .filter(|w| w[0].gap_m < mean && w[1].gap_m >= mean)
        .map(|w| w[0].t_s + (mean - w[0].gap_m) / (w[1].gap_m - w[0].gap_m) * (w[1].t_s - w[0].t_s))
        .collect();
    let period_s = (ups.len() >= 2).then(|| (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64);
    let rate = if last > 0.0 && prev > 0.0 {
        (last / prev).ln() / window
    } else {
        f64::NAN
    };
    let slow = rate.abs() < 0.1 * linear_growth_per_s.abs() || linear_growth_per_s == 0.0;
    Some(LimitCycle {
        amplitude_m: last,
        period_s,
        previous_amplitude_m: prev,
        growth_rate_per_s: rate,
        settled: last > 0.0 && ((last - prev) / last).abs() < 0.02 && slow,
    })
}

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

/// One axis of a sweep: a scenario key and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepAxis {
    /// Dotted scenario key (`controller.kp`).
    pub key: String,
    /// Values.
    pub range: crate::analysis::GridRange,
}

impl std::str::FromStr for SweepAxis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (key, r) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: expected section.key=START:END:N"))?;
        if !key.contains('.') {
            return Err(format!("`{s}`: expected section.key=START:END:N"));
        }
        Ok(Self {
            key: key.trim().to_string(),
            range: r.parse()?,
        })
    }
}

/// Metrics of one sweep point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRow {
    /// Point index in the full grid (row-major over the axes as given).
    pub index: usize,
    /// Axis values.
    pub values: Vec<f64>,
    /// No event, and the oscillation decays over the second half of the run.
    pub stable: bool,
    /// Settling time (2 % band)  [s].
    pub settling_time_s: Option<f64>,
    /// Peak current  [A].
    pub peak_current_a: f64,
    /// Half range of the gap over the last fifth of the run  [m].
    pub limit_cycle_amplitude_m: f64,
    /// Event that ended the run, if any.
    pub event: Option<&'static str>,
    /// Loop stable by eigenvalues (linearised) at this point.
    pub linear_stable: bool,
}

/// The scenario of sweep point `index` (overrides validated like `--set`).
pub fn sweep_point(
    base_text: &str,
    origin: &str,
    extra: &[String],
    axes: &[SweepAxis],
    index: usize,
) -> Result<(Scenario, Vec<f64>), crate::ConfigError> {
    let mut rem = index;
    let mut vals = vec![0.0; axes.len()];
    for (i, a) in axes.iter().enumerate().rev() {
        vals[i] = a.range.at(rem % a.range.n);
        rem /= a.range.n;
    }
    let mut o = extra.to_vec();
    o.extend(
        axes.iter()
            .zip(&vals)
            .map(|(a, v)| format!("{}={v:?}", a.key)),
    );
    let s = Scenario::from_toml_str(base_text, origin, &o)?;
    crate::models::validate(&s)?;
    Ok((s, vals))
}

/// Simulates one sweep point.
pub fn sweep_run(
    s: &Scenario,
    engine: Engine,
    index: usize,
    values: Vec<f64>,
) -> Result<SweepRow, StudyError> {
    let model = Model::from_scenario(s);
    let linear_stable = model.has_input() && {
        let lin = Linear::of(&model);
        spectral_abscissa(&lin.closed_matrix(Gains::of(&model))) < 0.0
    };
    let sample = (s.sim.duration_s / 20_000.0).max(s.sim.tick_s);
    let r = simulate(
        s,
        &SimOptions {
            engine,
            sample_s: Some(sample),
            actuator_delay_ticks: 0,
        },
        &mut |_| {},
    )?;
    let t_end = r.samples.last().map_or(0.0, |x| x.t_s);
    let half_range = |a: f64, b: f64| {
        let (lo, hi) = r
            .samples
            .iter()
            .filter(|x| x.t_s >= a && x.t_s <= b)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                (l.min(x.gap_m), h.max(x.gap_m))
            });
        if hi >= lo {
            0.5 * (hi - lo)
        } else {
            0.0
        }
    };
    let amp = half_range(0.8 * t_end, t_end);
    let event = r.summary.events.first().map(|e| match e.kind {
        crate::sim::EventKind::RailContact => "rail-contact",
        crate::sim::EventKind::FellAway => "fell-away",
        crate::sim::EventKind::Diverged => "diverged",
    });
    let stable = event.is_none() && amp <= half_range(0.6 * t_end, 0.8 * t_end) * 1.0001 + 1e-12;
    Ok(SweepRow {
        index,
        values,
        stable,
        settling_time_s: r.summary.settling_time_s,
        peak_current_a: r.summary.peak_current_a,
        limit_cycle_amplitude_m: amp,
        event,
        linear_stable,
    })
}

/// Initial conditions from which the vehicle is caught and held (thesis Fig. 6.27/6.28, 7.3).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Basin {
    /// Initial gaps  [m].
    pub gaps_m: Vec<f64>,
    /// Initial gap rates  [m/s].
    pub gap_rates_m_s: Vec<f64>,
    /// caught[i_rate][i_gap].
    pub caught: Vec<Vec<bool>>,
    /// Number of caught points.
    pub caught_count: usize,
    /// Force switch on.
    pub force_switch: bool,
    /// Points where the solver gave up (counted as not caught).
    pub solver_failures: usize,
}

/// One start of a basin: caught and held (`None`: the solver gave up), and the run.
fn held_from(
    s: &Scenario,
    gap: f64,
    rate: f64,
    engine: Engine,
    sample_s: Option<f64>,
) -> (Option<bool>, Option<crate::sim::SimResult>) {
    let mut sc = s.clone();
    sc.initial.gap_m = Some(gap);
    sc.initial.gap_rate_m_s = Some(rate);
    sc.initial.current_a = None;
    if sc.validate().is_err() {
        return (Some(false), None);
    }
    // A solver failure (step underflow as the gap closes and the force ~ 1/δ² blows up)
    // counts as not caught; such points are reported.
    let sample = sample_s.unwrap_or((sc.sim.duration_s / 2000.0).max(sc.sim.tick_s));
    let r = match simulate(
        &sc,
        &SimOptions {
            engine,
            sample_s: Some(sample),
            actuator_delay_ticks: 0,
        },
        &mut |_| {},
    ) {
        Ok(r) => r,
        Err(_) => return (None, None),
    };
    let l = r.summary.last;
    let t_end = l.t_s;
    let half_range = |a: f64, b: f64| {
        let (lo, hi) = r
            .samples
            .iter()
            .filter(|x| x.t_s >= a && x.t_s <= b)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x.gap_m), hi.max(x.gap_m))
            });
        if hi >= lo {
            0.5 * (hi - lo)
        } else {
            0.0
        }
    };
    let decaying = half_range(0.75 * t_end, t_end) < half_range(0.5 * t_end, 0.75 * t_end)
        || half_range(0.75 * t_end, t_end) < 1e-9;
    let held = r.summary.events.is_empty()
        && (l.gap_m - s.magnet.target_gap_m).abs() < 0.05 * s.magnet.target_gap_m
        && decaying;
    (Some(held), Some(r))
}

/// An unstable periodic orbit at the scenario's gains, projected on (gap, gap rate).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CycleTrace {
    /// Gap amplitude  [m].
    pub amplitude_m: f64,
    /// Period  [s].
    pub period_s: f64,
    /// (gap  [m], gap rate  [m/s]) along one period.
    pub trace: Vec<[f64; 2]>,
}

/// The edge of the region of attraction over the grid's plane, and what lies on it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BasinEdge {
    /// Points of the edge (gap  [m], gap rate  [m/s]), bisected between every pair of
    /// neighbouring grid starts that differ, to 1/65 536 of the cell.
    pub points: Vec<[f64; 2]>,
    /// The negative-current saddle (gap  [m], current  [A]), when the force law has it.
    pub saddle: Option<[f64; 2]>,
    /// Unstable cycles around the equilibrium at the scenario's gains (subcritical Hopf).
    pub unstable_cycles: Vec<CycleTrace>,
    /// Edge points whose run, started on the caught side, passes within 5 % (scaled) of the
    /// saddle — the edge is the saddle's stable manifold there.
    pub via_saddle: usize,
    /// … within 5 % of an unstable cycle's trace for a period or longer — the edge is the
    /// cycle's stable manifold there.
    pub via_cycle: usize,
    /// … near neither.
    pub via_neither: usize,
}

/// Bisects the edge of a basin and names the invariant set each edge start runs to.
pub fn basin_edge(s: &Scenario, b: &Basin, engine: Engine) -> BasinEdge {
    use rayon::prelude::*;
    let model = Model::from_scenario(s);
    let d0 = s.magnet.target_gap_m;
    let i0 = s.params().eq_current_a();
    let saddle = crate::analysis::fixed_points(&model)
        .into_iter()
        .find(|f| f.branch == "negative current" && f.unstable_count > 0)
        .map(|f| [f.gap_m, f.current_a]);
    let unstable_cycles = scenario_unstable_cycles(s);
    // Pairs of neighbours that differ: (gap₀, rate₀, gap₁, rate₁, caught₀).
    let (g, r) = (&b.gaps_m, &b.gap_rates_m_s);
    let mut pairs = Vec::new();
    for j in 0..r.len() {
        for i in 0..g.len() {
            if i + 1 < g.len() && b.caught[j][i] != b.caught[j][i + 1] {
                pairs.push(([g[i], r[j]], [g[i + 1], r[j]], b.caught[j][i]));
            }
            if j + 1 < r.len() && b.caught[j][i] != b.caught[j + 1][i] {
                pairs.push(([g[i], r[j]], [g[i], r[j + 1]], b.caught[j][i]));
            }
        }
    }
    let sample = 1e-4f64.max(s.sim.tick_s);
    let res: Vec<([f64; 2], u8)> = pairs
        .par_iter()
        .map(|&(a, c, a_caught)| {
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..16 {
                let m = 0.5 * (lo + hi);
                let p = [a[0] + m * (c[0] - a[0]), a[1] + m * (c[1] - a[1])];
                let held = held_from(s, p[0], p[1], engine, None).0.unwrap_or(false);
                if held == a_caught {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            let inside = if a_caught { lo } else { hi };
            let p = [a[0] + inside * (c[0] - a[0]), a[1] + inside * (c[1] - a[1])];
            let edge = {
                let m = 0.5 * (lo + hi);
                [a[0] + m * (c[0] - a[0]), a[1] + m * (c[1] - a[1])]
            };
            let Some(run) = held_from(s, p[0], p[1], engine, Some(sample)).1 else {
                return (edge, 0);
            };
            let dist_saddle = saddle.map_or(f64::INFINITY, |sd| {
                run.samples
                    .iter()
                    .map(|x| {
                        let rate = x.zdot_m_s - x.wdot_m_s;
                        (((x.gap_m - sd[0]) / d0).powi(2)
                            + ((x.current_a - sd[1]) / i0).powi(2)
                            + (rate / (20.0 * d0)).powi(2))
                        .sqrt()
                    })
                    .fold(f64::INFINITY, f64::min)
            });
            // The run follows a cycle when it stays within 5 % of its trace for a whole
            // period or longer.
            let follows_cycle = unstable_cycles.iter().any(|c| {
                let mut since: Option<f64> = None;
                let mut longest = 0.0f64;
                for x in &run.samples {
                    let rate = x.zdot_m_s - x.wdot_m_s;
                    let d = c
                        .trace
                        .iter()
                        .map(|q| {
                            (((x.gap_m - q[0]) / d0).powi(2)
                                + ((rate - q[1]) / (20.0 * d0)).powi(2))
                            .sqrt()
                        })
                        .fold(f64::INFINITY, f64::min);
                    if d < 0.05 {
                        let t0 = *since.get_or_insert(x.t_s);
                        longest = longest.max(x.t_s - t0);
                    } else {
                        since = None;
                    }
                }
                longest >= c.period_s
            });
            let kind = if dist_saddle < 0.05 {
                1
            } else if follows_cycle {
                2
            } else {
                0
            };
            (edge, kind)
        })
        .collect();
    BasinEdge {
        via_saddle: res.iter().filter(|r| r.1 == 1).count(),
        via_cycle: res.iter().filter(|r| r.1 == 2).count(),
        via_neither: res.iter().filter(|r| r.1 == 0).count(),
        points: res.into_iter().map(|r| r.0).collect(),
        saddle,
        unstable_cycles,
    }
}

/// Unstable cycles around the equilibrium at the scenario's K_p: continued from every Hopf
/// point on the scenario's K_d line over K_p,H(1 ± 10 %), orbits at the scenario's K_p.
fn scenario_unstable_cycles(s: &Scenario) -> Vec<CycleTrace> {
    use crate::cycles::{
        continue_from_hopf, cycles_at, flow, ContinueOptions, ModelFlow, ShootOptions,
    };
    let model = Model::from_scenario(s);
    let lin = Linear::of(&model);
    let Ok(points) = hopf_points(&lin, s.controller.kd, s.controller.ki) else {
        return Vec::new();
    };
    let kp = s.controller.kp;
    let d0 = s.magnet.target_gap_m;
    let mut out = Vec::new();
    for hp in points {
        if (kp - hp.kp).abs() > 0.1 * hp.kp {
            continue;
        }
        let Ok((f, nf)) = ModelFlow::kp_line(&model, s.controller.kd, hp.kp) else {
            continue;
        };
        let branch = continue_from_hopf(
            &f,
            nf,
            &ContinueOptions {
                p_range: [0.9 * hp.kp, 1.1 * hp.kp],
                observe_range: [0.02 * d0, 3.0 * d0],
                max_points: 150,
                first_r: 1e-3,
                shoot: ShootOptions::default(),
            },
            &mut |_| {},
        );
        for o in cycles_at(&f, &branch, kp, &ShootOptions::default()) {
            if o.stable {
                continue;
            }
            let n = 200;
            let mut xk = o.x0.clone();
            let mut trace = Vec::with_capacity(n);
            for _ in 0..n {
                let full = f.full(&xk);
                let (gap, rate) = model.gap(&full);
                trace.push([gap, rate]);
                match flow(&f, kp, &xk, o.period_s / n as f64, 20) {
                    Ok(y) => xk = y,
                    Err(_) => break,
                }
            }
            out.push(CycleTrace {
                amplitude_m: o.amplitude,
                period_s: o.period_s,
                trace,
            });
        }
    }
    out
}

/// Caught and held: no event, the gap ends within 5 % of δ₀, and its oscillation decays (the
/// half range over the last quarter of the run is below that of the quarter before).
pub fn basin(
    s: &Scenario,
    gaps: crate::analysis::GridRange,
    rates: crate::analysis::GridRange,
    engine: Engine,
) -> Result<Basin, StudyError> {
    use rayon::prelude::*;
    let pts: Vec<(usize, usize)> = (0..rates.n)
        .flat_map(|j| (0..gaps.n).map(move |i| (j, i)))
        .collect();
    let res: Vec<((usize, usize), Option<bool>)> = pts
        .par_iter()
        .map(|&(j, i)| {
            (
                (j, i),
                held_from(s, gaps.at(i), rates.at(j), engine, None).0,
            )
        })
        .collect();
    let mut caught = vec![vec![false; gaps.n]; rates.n];
    let mut solver_failures = 0;
    for ((j, i), c) in res {
        caught[j][i] = c.unwrap_or(false);
        solver_failures += usize::from(c.is_none());
    }
    let caught_count = caught.iter().flatten().filter(|c| **c).count();
    Ok(Basin {
        gaps_m: gaps.values(),
        gap_rates_m_s: rates.values(),
        caught,
        caught_count,
        force_switch: s.model.force_switch,
        solver_failures,
    })
}

/// In-place iterative radix-2 FFT (length a power of two).
pub fn fft(x: &mut [nalgebra::Complex<f64>]) {
    let n = x.len();
    if n <= 1 {
        return;
    }
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            x.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let ang = -2.0 * std::f64::consts::PI / len as f64;
        let wl = nalgebra::Complex::new(ang.cos(), ang.sin());
        for start in (0..n).step_by(len) {
            let mut w = nalgebra::Complex::new(1.0, 0.0);
            for k in 0..len / 2 {
                let u = x[start + k];
                let v = x[start + k + len / 2] * w;
                x[start + k] = u + v;
                x[start + k + len / 2] = u - v;
                w *= wl;
            }
        }
        len <<= 1;
    }
}

/// Spectrum summary of one signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SignalStats {
    /// RMS of the deviation from equilibrium.
    pub rms: f64,
    /// Largest |deviation|.
    pub peak: f64,
    /// Frequencies of the three largest spectral peaks (Hann window, mean removed)  [Hz].
    pub dominant_hz: Vec<f64>,
}

/// Statistics of a uniformly sampled deviation signal.
pub fn signal_stats(x: &[f64], dt: f64) -> SignalStats {
    let n = x.len();
    let rms = (x.iter().map(|v| v * v).sum::<f64>() / n.max(1) as f64).sqrt();
    let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let m = n.next_power_of_two().max(2);
    let mean = x.iter().sum::<f64>() / n.max(1) as f64;
    let mut buf: Vec<nalgebra::Complex<f64>> = (0..m)
        .map(|i| {
            if i < n {
                let w = 0.5
                    - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n.max(2) - 1) as f64).cos();
                nalgebra::Complex::new((x[i] - mean) * w, 0.0)
            } else {
                nalgebra::Complex::new(0.0, 0.0)
            }
        })
        .collect();
    fft(&mut buf);
    let mag: Vec<f64> = buf[..m / 2].iter().map(|c| c.norm()).collect();
    let mut peaks: Vec<(f64, usize)> = (2..mag.len().saturating_sub(1))
        .filter(|&k| mag[k] > mag[k - 1] && mag[k] >= mag[k + 1])
        .map(|k| (mag[k], k))
        .collect();
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
    let df = 1.0 / (m as f64 * dt);
    let dominant_hz = peaks
        .iter()
        .take(3)
        .map(|&(_, k)| {
            // Parabolic interpolation between bins.
            let (a, b, c) = (mag[k - 1], mag[k], mag[k + 1]);
            let d = 0.5 * (a - c) / (a - 2.0 * b + c);
            (k as f64 + if d.is_finite() { d } else { 0.0 }) * df
        })
        .collect();
    SignalStats {
        rms,
        peak,
        dominant_hz,
    }
}

/// `study interaction`: the coupled vehicle–track interplay against the same gains on a rigid
/// track.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Interaction {
    /// Air gap δ − δ₀  [m].
    pub gap: SignalStats,
    /// Vehicle displacement z − z*  [m].
    pub vehicle: SignalStats,
    /// Beam deflection w − w*  [m].
    pub beam: SignalStats,
    /// Force on the beam F − m g  [N].
    pub force: SignalStats,
    /// The gap with the same gains and start on a rigid rail  [m].
    pub rigid_gap: SignalStats,
    /// Beam natural frequency ωₙ/2π  [Hz].
    pub beam_natural_frequency_hz: f64,
    /// RMS gap deviation, coupled over rigid.
    pub gap_rms_ratio: f64,
    /// Settling times (coupled, rigid)  [s].
    pub settling_time_s: (Option<f64>, Option<f64>),
    /// Max |δ − δ₀| (coupled, rigid)  [m].
    pub max_gap_deviation_m: (f64, f64),
    /// Sample interval of the spectra  [s].
    pub sample_s: f64,
    /// The coupled trajectory (for plots).
    #[serde(skip)]
    pub coupled: Vec<crate::sim::Sample>,
    /// The rigid trajectory (for plots).
    #[serde(skip)]
    pub rigid: Vec<crate::sim::Sample>,
}

/// Runs the scenario as `coupled` and as `rigid` (tick engine, latency included) and compares.
pub fn interaction(s: &Scenario, sample_s: f64) -> Result<Interaction, StudyError> {
    let mut c = s.clone();
    c.model.kind = crate::ModelKind::Coupled;
    let mut r = s.clone();
    r.model.kind = crate::ModelKind::Rigid;
    r.initial.deflection_m = None;
    r.initial.deflection_rate_m_s = None;
    let opts = SimOptions {
        engine: Engine::Tick,
        sample_s: Some(sample_s),
        actuator_delay_ticks: 0,
    };
    let rc = simulate(&c, &opts, &mut |_| {})?;
    let rr = simulate(&r, &opts, &mut |_| {})?;
    let p = c.params();
    let m = Model::from_scenario(&c);
    let eq = m.equilibrium();
    let dt =
        rc.samples.get(1).map_or(sample_s, |x| x.t_s) - rc.samples.first().map_or(0.0, |x| x.t_s);
    let dev = |f: &dyn Fn(&crate::sim::Sample) -> f64, v: &[crate::sim::Sample]| {
        v.iter().map(f).collect::<Vec<_>>()
    };
    let gap = signal_stats(&dev(&|x| x.gap_m - p.target_gap_m, &rc.samples), dt);
    let rigid_gap = signal_stats(&dev(&|x| x.gap_m - p.target_gap_m, &rr.samples), dt);
    Ok(Interaction {
        vehicle: signal_stats(&dev(&|x| x.z_m - eq[crate::model::Z], &rc.samples), dt),
        beam: signal_stats(&dev(&|x| x.w_m - eq[crate::model::W], &rc.samples), dt),
        force: signal_stats(
            &dev(&|x| x.force_n - p.mass_kg * p.gravity_m_s2, &rc.samples),
            dt,
        ),
        gap_rms_ratio: gap.rms / rigid_gap.rms,
        gap,
        rigid_gap,
        beam_natural_frequency_hz: p.beam_omega_n() / (2.0 * std::f64::consts::PI),
        settling_time_s: (rc.summary.settling_time_s, rr.summary.settling_time_s),
        max_gap_deviation_m: (
            rc.summary.max_gap_deviation_m,
            rr.summary.max_gap_deviation_m,
        ),
        sample_s: dt,
        coupled: rc.samples,
        rigid: rr.samples,
    })
}

#[cfg(test)]
mod fft_tests {
    use super::*;

    #[test]
    fn fft_finds_two_tones_against_a_direct_dft() {
        let dt = 1e-3;
        let x: Vec<f64> = (0..4096)
            .map(|i| {
                let t = i as f64 * dt;
                (2.0 * std::f64::consts::PI * 3.7 * t).sin()
                    + 0.3 * (2.0 * std::f64::consts::PI * 41.0 * t).sin()
            })
            .collect();
        let s = signal_stats(&x, dt);
        assert!(
            (s.dominant_hz[0] - 3.7).abs() < 0.05 && (s.dominant_hz[1] - 41.0).abs() < 0.05,
            "{s:?}"
        );
        // Against a direct DFT of a short random-ish vector.
        let v: Vec<nalgebra::Complex<f64>> = (0..16)
            .map(|i| nalgebra::Complex::new((i as f64 * 1.7).sin(), (i as f64 * 0.3).cos()))
            .collect();
        let mut f = v.clone();
        fft(&mut f);
        for (k, fk) in f.iter().enumerate() {
            let d: nalgebra::Complex<f64> = v
                .iter()
                .enumerate()
                .map(|(n, x)| {
                    x * nalgebra::Complex::from_polar(
                        1.0,
                        -2.0 * std::f64::consts::PI * (k * n) as f64 / 16.0,
                    )
                })
                .sum();
            assert!((d - fk).norm() < 1e-12);
        }
    }
}

/// One speed of `emslev study speed`: what the vehicle and the guideway do at that speed.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedRow {
    /// Speed  [km/h].
    pub speed_kmh: f64,
    /// Speed  [m/s].
    pub speed_m_s: f64,
    /// Largest mid-span deflection of the watched span during the run  [m].
    pub max_deflection_m: f64,
    /// Largest static mid-span deflection of that span under the vehicle's static loads at any
    /// place  [m].
    pub static_deflection_m: f64,
    /// Dynamic amplification factor: max dynamic / max static mid-span deflection.
    pub amplification: f64,
    /// Per magnet: largest |gap − target|  [m].
    pub max_gap_deviation_m: Vec<f64>,
    /// Per magnet: peak current  [A].
    pub peak_current_a: Vec<f64>,
    /// Car body vertical acceleration at its centre of mass, rms  [m/s²].
    pub acc_rms_m_s2: f64,
    /// …and its largest magnitude  [m/s²].
    pub acc_peak_m_s2: f64,
    /// Sperling's ride index W_z of the vertical acceleration.
    pub sperling_wz: f64,
    /// The run's physical event (rail contact, falling away, divergence) and its time  [s].
    pub event: Option<(String, f64)>,
    /// Simulated time  [s].
    pub duration_s: f64,
}

/// Sperling's ride index W_z = (Σ W_i^10)^(1/10), W_i = 0.896 (a_i³ F(f_i) / f_i)^(1/10) with
/// a_i the amplitude of the vertical acceleration at f_i in cm/s² and the vertical weighting
/// F(f) = 0.325 f² (0.5–5.9 Hz), 400/f² (5.9–20 Hz), 1 above 20 Hz (Sperling 1941, as in
/// Garg & Dukkipati, Dynamics of Railway Vehicle Systems, §11). Components below 0.5 Hz are
/// left out. `acc` is sampled every `dt` seconds.
pub fn sperling_wz(acc: &[f64], dt: f64) -> f64 {
    let n = acc.len().next_power_of_two();
    if acc.len() < 16 {
        return 0.0;
    }
    let mean = acc.iter().sum::<f64>() / acc.len() as f64;
    let mut x: Vec<nalgebra::Complex<f64>> = (0..n)
        .map(|i| nalgebra::Complex::new(acc.get(i).map_or(0.0, |a| a - mean), 0.0))
        .collect();
    fft(&mut x);
    let len = acc.len() as f64;
    let mut sum = 0.0;
    for (k, c) in x.iter().enumerate().take(n / 2).skip(1) {
        let f = k as f64 / (n as f64 * dt);
        if f < 0.5 {
            continue;
        }
        // One-sided amplitude of the component, in cm/s².
        let a = 2.0 * c.norm() / len * 100.0;
        let weight = if f < 5.9 {
            0.325 * f * f
        } else if f < 20.0 {
            400.0 / (f * f)
        } else {
            1.0
        };
        sum += 0.896f64.powi(10) * a * a * a * weight / f;
    }
    sum.powf(0.1)
}

/// Runs a guideway scenario at one speed in the tick engine and measures it.
pub fn speed_point(s: &Scenario, speed_m_s: f64) -> Result<SpeedRow, StudyError> {
    use crate::msg::{names, EventMsg, PlantStateMsg, Stamped, TrackWatchMsg, VehicleStateMsg};
    let mut s = s.clone();
    s.vehicle.speed_m_s = speed_m_s;
    s.validate()
        .map_err(|e| StudyError::Setup(format!("at {:.1} km/h: {e}", speed_m_s * 3.6)))?;
    let mut eng = crate::models::engine(&s, 0).map_err(|e| StudyError::Setup(e.to_string()))?;
    let g = eng.graph().clone();
    let n = s.vehicle.magnets_m.len();
    let states: Vec<usize> = (1..=n)
        .filter_map(|j| g.channel(&names::magnet(j, "state")))
        .collect();
    let watch = g.channel(names::TRACK_WATCH);
    let body = g.channel(names::VEHICLE_STATE);
    let ev = g.channel(names::EVENTS);
    let target = s.magnet.target_gap_m;
    let levitated = s.vehicle.kind == crate::scenario::VehicleKind::Levitated;
    let mut dev = vec![0.0f64; n];
    let mut peak_i = vec![0.0f64; n];
    let mut max_w = 0.0f64;
    let (mut acc2, mut acc_peak, mut acc_n) = (0.0f64, 0.0f64, 0u64);
    // Vertical acceleration averaged over 1 ms for the ride index.
    let per = ((1e-3 / s.sim.tick_s).round() as u64).max(1);
    let (mut bucket, mut filled) = (0.0f64, 0u64);
    let mut acc_ms: Vec<f64> = Vec::new();
    let mut event = None;
    let mut t_end = 0.0;
    while let Some(v) = eng.tick() {
        for (j, &c) in states.iter().enumerate() {
            if let Some(m) = v.first(c).and_then(|m| m.get::<PlantStateMsg>()) {
                if levitated {
                    dev[j] = dev[j].max((m.gap_m - target).abs());
                }
                peak_i[j] = peak_i[j].max(m.current_a);
            }
        }
        if let Some(m) = watch
            .and_then(|c| v.first(c))
            .and_then(|m| m.get::<TrackWatchMsg>())
        {
            max_w = max_w.max(m.deflection_m);
        }
        if let Some(m) = body
            .and_then(|c| v.first(c))
            .and_then(|m| m.get::<VehicleStateMsg>())
        {
            let a = m.heave_acc_m_s2;
            if a.is_finite() {
                acc2 += a * a;
                acc_peak = acc_peak.max(a.abs());
                acc_n += 1;
                bucket += a;
                filled += 1;
                if filled == per {
                    acc_ms.push(bucket / per as f64);
                    bucket = 0.0;
                    filled = 0;
                }
            }
            t_end = m.header.time_ns as f64 * 1e-9;
        }
        for e in ev.into_iter().flat_map(|c| v.channel(c)) {
            if let Some(k) = e
                .get::<EventMsg>()
                .and_then(|e| crate::sim::event_kind(e.kind))
            {
                event.get_or_insert((format!("{k:?}"), e.header().time_ns as f64 * 1e-9));
            }
        }
        if v.last {
            break;
        }
    }
    let stat = static_midspan_max(&s);
    Ok(SpeedRow {
        speed_kmh: speed_m_s * 3.6,
        speed_m_s,
        max_deflection_m: max_w,
        static_deflection_m: stat,
        // Not measured when the vehicle never loaded the watched span.
        amplification: if stat > 0.0 && max_w > 0.0 {
            max_w / stat
        } else {
            f64::NAN
        },
        max_gap_deviation_m: dev,
        peak_current_a: peak_i,
        acc_rms_m_s2: if acc_n > 0 {
            (acc2 / acc_n as f64).sqrt()
        } else {
            0.0
        },
        acc_peak_m_s2: acc_peak,
        sperling_wz: sperling_wz(&acc_ms, per as f64 * s.sim.tick_s),
        event,
        duration_s: t_end,
    })
}

/// The largest static mid-span deflection of the watched span under the vehicle's static
/// loads, over every place of the vehicle (its centre moved in steps of 1/400 span)  [m].
pub fn static_midspan_max(s: &Scenario) -> f64 {
    let modes = crate::vehicle::TrackModes::of(s);
    let v = crate::vehicle::Vehicle::of(s);
    let span = s.guideway.span_m;
    let w = s
        .guideway
        .watch_span
        .unwrap_or(s.guideway.spans.div_ceil(2).max(1));
    let mid = (w as f64 - 0.5) * span;
    let (lo, hi) = (
        v.offsets_m.iter().copied().fold(f64::INFINITY, f64::min),
        v.offsets_m
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
    );
    let beam = modes.beam_m;
    let b0 = ((mid / beam).floor()) * beam;
    let (from, to) = (b0 - hi, b0 + beam - lo);
    let steps = 400 * ((to - from) / span).ceil() as usize;
    let mut best = 0.0f64;
    let mut loads = Vec::with_capacity(v.magnets());
    for i in 0..=steps {
        let c = from + (to - from) * i as f64 / steps as f64;
        loads.clear();
        loads.extend(v.offsets_m.iter().zip(&v.loads_n).map(|(a, f)| (c + a, *f)));
        best = best.max(modes.static_deflection(&loads, mid));
    }
    best
}

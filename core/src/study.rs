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
    /// The two amplitudes agree within 2 %: the run has reached a limit cycle.
    pub settled: bool,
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
        measure_cycle(&res.samples, period)
    } else {
        None
    };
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
    })
}

/// Amplitude and period over the last ten nominal periods, compared with the ten before.
pub fn measure_cycle(samples: &[crate::sim::Sample], nominal_period: f64) -> Option<LimitCycle> {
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
    Some(LimitCycle {
        amplitude_m: last,
        period_s,
        previous_amplitude_m: prev,
        settled: last > 0.0 && ((last - prev) / last).abs() < 0.02,
    })
}

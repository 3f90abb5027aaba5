//! The Hopf study: the simulated cycle past the Hopf point, its normal form, and the branch
//! of periodic orbits through it.

use super::*;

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
pub(super) fn hopf_orbits(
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

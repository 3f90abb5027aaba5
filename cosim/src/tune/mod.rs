//! Gain tuning (thesis §10.2, its first recommendation): the K_p, K_d (and K_i) that minimise a
//! stated objective over a set of initial disturbances, simulated by the reference engine,
//! subject to constraints from the exact linear analysis (delay margin, distance to the
//! stability boundary) and from the runs (voltage limit, caught and held from every start).
//!
//! The optimiser is COBYLA (Powell's Constrained Optimization BY Linear Approximations, the
//! `cobyla` crate's translation of NLopt): derivative-free, which the objectives need (a
//! settling time is piecewise smooth in the gains), and it treats each inequality constraint on
//! its own instead of folding them into one penalty. It runs from several starts in the stable
//! region (the scenario's gains first) in the logarithms of the gains, and the best feasible
//! result wins.

pub mod speed;

use crate::analysis::{delay_margin, kp_stability, spectral_abscissa, Gains, Linear};
use crate::model::Model;
use crate::sim::{simulate, Engine, SimOptions};
use crate::Scenario;
use rayon::prelude::*;
use serde::Serialize;

/// What `tune` minimises.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// The longest 2 % settling time over the disturbances  [s].
    Settling,
    /// The largest overshoot past the target, as a fraction of the start's offset.
    Overshoot,
    /// The largest coil current  [A].
    PeakCurrent,
    /// w_s·settling/settling₀ + w_o·overshoot/overshoot₀ + w_i·peak/peak₀, each normalised by
    /// the scenario's gains' value.
    Weighted {
        /// Weight of the settling time.
        settling: f64,
        /// Weight of the overshoot.
        overshoot: f64,
        /// Weight of the peak current.
        peak_current: f64,
    },
}

impl Objective {
    /// Parses `settling`, `overshoot`, `peak-current` or `weighted:WS,WO,WI`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "settling" => Ok(Self::Settling),
            "overshoot" => Ok(Self::Overshoot),
            "peak-current" => Ok(Self::PeakCurrent),
            _ => {
                let w = s.strip_prefix("weighted:").ok_or_else(|| {
                    format!(
                        "`{s}`: expected settling, overshoot, peak-current or weighted:WS,WO,WI"
                    )
                })?;
                let v: Vec<f64> = w
                    .split(',')
                    .map(|x| x.trim().parse::<f64>().map_err(|e| format!("`{x}`: {e}")))
                    .collect::<Result<_, _>>()?;
                if v.len() != 3
                    || v.iter().any(|x| !x.is_finite() || *x < 0.0)
                    || v.iter().sum::<f64>() == 0.0
                {
                    return Err(format!("`{s}`: three weights ≥ 0, not all 0"));
                }
                Ok(Self::Weighted {
                    settling: v[0],
                    overshoot: v[1],
                    peak_current: v[2],
                })
            }
        }
    }
}

/// The problem.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TuneSpec {
    /// Objective.
    pub objective: Objective,
    /// Delay margin (dead time on the controller output) at least this  [s].
    pub min_delay_margin_s: Option<f64>,
    /// K_p at least this fraction of the stable K_p interval (at the K_d) from either end.
    pub min_boundary_distance: f64,
    /// Largest |voltage| allowed in every run  [V].
    pub voltage_limit_v: Option<f64>,
    /// Starts: (gap offset from the target  [m], gap rate  [m/s]).
    pub disturbances: Vec<(f64, f64)>,
    /// Objective evaluations per start.
    pub max_evals: usize,
    /// Starts of the optimiser (the scenario's gains and points across the stable region).
    pub starts: usize,
}

/// One set of gains, evaluated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Gains.
    pub gains: Gains,
    /// Largest 2 % settling time over the starts (`None`: one never settled or was lost)  [s].
    pub settling_s: Option<f64>,
    /// Largest overshoot past the target over the starts, fraction of the start's offset.
    pub overshoot: f64,
    /// Largest current  [A].
    pub peak_current_a: f64,
    /// Largest |voltage|  [V].
    pub peak_voltage_v: f64,
    /// Exact delay margin  [s] (`None`: unstable, or no delay destabilises).
    pub delay_margin_s: Option<f64>,
    /// Distance of K_p to the nearer end of its stable interval, fraction of the interval
    /// (negative outside).
    pub boundary_distance: f64,
    /// Caught and held from every start.
    pub held: bool,
    /// Spectral abscissa of the linear loop  [1/s].
    pub abscissa_per_s: f64,
    /// Objective value.
    pub objective: f64,
    /// Every constraint met.
    pub feasible: bool,
    /// The constraints it misses, named.
    pub violations: Vec<String>,
}

/// Per-run figures.
struct Run {
    settling: Option<f64>,
    overshoot: f64,
    peak_i: f64,
    peak_u: f64,
    held: bool,
}

fn run(s: &Scenario, g: Gains, d: (f64, f64), duration: f64, sample: f64) -> Run {
    let mut sc = s.clone();
    sc.controller.kp = g.kp;
    sc.controller.kd = g.kd;
    sc.controller.ki = g.ki;
    sc.initial.gap_m = Some(s.magnet.target_gap_m + d.0);
    sc.initial.gap_rate_m_s = Some(d.1);
    sc.initial.current_a = None;
    sc.sim.duration_s = duration;
    let failed = Run {
        settling: None,
        overshoot: f64::INFINITY,
        peak_i: f64::INFINITY,
        peak_u: f64::INFINITY,
        held: false,
    };
    if sc.validate().is_err() {
        return failed;
    }
    let Ok(r) = simulate(
        &sc,
        &SimOptions {
            engine: Engine::Reference,
            sample_s: Some(sample),
            actuator_delay_ticks: 0,
        },
        &mut |_| {},
    ) else {
        return failed;
    };
    if !r.summary.events.is_empty() {
        return failed;
    }
    let d0 = s.magnet.target_gap_m;
    let off = r.samples.first().map_or(d.0, |x| x.gap_m - d0);
    let scale = off.abs().max(1e-6);
    let band = 0.02 * scale;
    // Settling: after the last sample outside the band, interpolated to the band's edge.
    let mut settling = Some(0.0);
    for w in r.samples.windows(2).rev() {
        let (e0, e1) = ((w[0].gap_m - d0).abs(), (w[1].gap_m - d0).abs());
        if e1 > band {
            settling = None;
            break;
        }
        if e0 > band {
            let f = (e0 - band) / (e0 - e1).max(1e-300);
            settling = Some(w[0].t_s + f * (w[1].t_s - w[0].t_s));
            break;
        }
    }
    // Overshoot: the furthest excursion past the target on the other side from the start.
    let sign = off.signum();
    let over = r
        .samples
        .iter()
        .map(|x| -(x.gap_m - d0) * sign)
        .fold(0.0f64, f64::max)
        / scale;
    let peak_i = r
        .samples
        .iter()
        .map(|x| x.current_a)
        .fold(f64::NEG_INFINITY, f64::max);
    let peak_u = r
        .samples
        .iter()
        .map(|x| x.voltage_v.abs())
        .fold(0.0, f64::max);
    Run {
        held: settling.is_some(),
        settling,
        overshoot: over,
        peak_i,
        peak_u,
    }
}

/// Evaluates gains against the spec; `reference` normalises a weighted objective.
pub fn evaluate(
    s: &Scenario,
    g: Gains,
    spec: &TuneSpec,
    reference: Option<&Evaluation>,
) -> Evaluation {
    let mut m = Model::from_scenario(s);
    m.pid.kp = g.kp;
    m.pid.kd = g.kd;
    m.pid.ki = g.ki;
    let lin = Linear::of(&m);
    let abscissa = spectral_abscissa(&lin.closed_matrix(g));
    let dm = delay_margin(&lin, g).ok().and_then(|d| d.delay_margin_s);
    let distance = kp_stability(&lin, g.kd, g.ki)
        .ok()
        .map(|st| {
            let mut best = f64::NEG_INFINITY;
            for iv in &st.intervals {
                let lo = iv.lo.map(|c| c.value);
                let hi = iv.hi.map(|c| c.value);
                let width = match (lo, hi) {
                    (Some(a), Some(b)) => b - a,
                    (Some(a), None) => a.abs().max(g.kp.abs()),
                    (None, Some(b)) => b.abs().max(g.kp.abs()),
                    (None, None) => f64::INFINITY,
                };
                let dl = lo.map_or(f64::INFINITY, |a| g.kp - a);
                let dh = hi.map_or(f64::INFINITY, |b| b - g.kp);
                best = best.max(dl.min(dh) / width);
            }
            best
        })
        .unwrap_or(f64::NEG_INFINITY);
    let mut violations = Vec::new();
    let stable = abscissa < 0.0;
    let runs: Vec<Run> = if stable {
        let duration = (6.0 / -abscissa).clamp(2.0, 300.0);
        let omega = crate::analysis::eigenvalues(&lin.closed_matrix(g))
            .iter()
            .map(|c| c.im.abs())
            .fold(0.0, f64::max);
        let sample = if omega > 0.0 {
            (2.0 * std::f64::consts::PI / omega / 100.0).min(2e-3)
        } else {
            2e-3
        };
        spec.disturbances
            .par_iter()
            .map(|&d| run(s, g, d, duration, sample))
            .collect()
    } else {
        violations.push("unstable".to_string());
        Vec::new()
    };
    let held = stable && runs.iter().all(|r| r.held);
    if stable && !held {
        violations.push("not caught and held from every start".into());
    }
    let settling = held.then(|| runs.iter().filter_map(|r| r.settling).fold(0.0, f64::max));
    let overshoot = runs.iter().map(|r| r.overshoot).fold(0.0, f64::max);
    let peak_i = runs.iter().map(|r| r.peak_i).fold(0.0, f64::max);
    let peak_u = runs.iter().map(|r| r.peak_u).fold(0.0, f64::max);
    if let Some(min) = spec.min_delay_margin_s {
        if dm.is_some_and(|d| d < min) {
            violations.push(format!(
                "delay margin {:.1} µs < {:.1} µs",
                dm.unwrap_or(0.0) * 1e6,
                min * 1e6
            ));
        }
        if dm.is_none() && !stable {
            violations.push("no delay margin (unstable)".into());
        }
    }
    if distance < spec.min_boundary_distance {
        violations.push(format!(
            "K_p {:.1} % of the stable interval from its end < {:.1} %",
            distance * 100.0,
            spec.min_boundary_distance * 100.0
        ));
    }
    if let Some(v) = spec.voltage_limit_v {
        if peak_u > v {
            violations.push(format!("peak voltage {peak_u:.1} V > {v:.1} V"));
        }
    }
    let objective = if !held {
        f64::INFINITY
    } else {
        let st = settling.unwrap_or(f64::INFINITY);
        match spec.objective {
            Objective::Settling => st,
            Objective::Overshoot => overshoot,
            Objective::PeakCurrent => peak_i,
            Objective::Weighted {
                settling: ws,
                overshoot: wo,
                peak_current: wi,
            } => {
                let (s0, o0, i0) = reference.filter(|r| r.held).map_or((1.0, 1.0, 1.0), |r| {
                    (
                        r.settling_s.unwrap_or(1.0).max(1e-9),
                        r.overshoot.max(1e-9),
                        r.peak_current_a.max(1e-9),
                    )
                });
                ws * st / s0 + wo * overshoot / o0 + wi * peak_i / i0
            }
        }
    };
    Evaluation {
        gains: g,
        settling_s: settling,
        overshoot,
        peak_current_a: peak_i,
        peak_voltage_v: peak_u,
        delay_margin_s: dm,
        boundary_distance: distance,
        held,
        abscissa_per_s: abscissa,
        objective,
        feasible: violations.is_empty(),
        violations,
    }
}

/// The result of `tune`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TuneResult {
    /// The scenario's own gains, evaluated the same way.
    pub scenario: Evaluation,
    /// The best feasible gains found (`None`: no start reached a feasible point).
    pub best: Option<Evaluation>,
    /// Objective evaluations made.
    pub evaluations: usize,
    /// Optimiser starts and where each ended (objective; `inf` when infeasible).
    pub starts: Vec<(Gains, f64)>,
}

/// Runs COBYLA from the scenario's gains and `spec.starts − 1` more points across the stable
/// region, in x = ln(K/K_scenario); the bounds are ×¼ … ×4 of the scenario's gains.
pub fn tune(s: &Scenario, spec: &TuneSpec, progress: &(dyn Fn(usize) + Sync)) -> TuneResult {
    let g0 = Gains {
        kp: s.controller.kp,
        kd: s.controller.kd,
        ki: s.controller.ki,
    };
    // The scenario's figures normalise a weighted objective, its own included.
    let raw = evaluate(s, g0, spec, None);
    let scenario = if matches!(spec.objective, Objective::Weighted { .. }) {
        evaluate(s, g0, spec, Some(&raw))
    } else {
        raw
    };
    let with_ki = g0.ki != 0.0;
    let dim = if with_ki { 3 } else { 2 };
    let gains_of = |x: &[f64]| Gains {
        kp: g0.kp * x[0].exp(),
        kd: g0.kd * x[1].exp(),
        ki: if with_ki { g0.ki * x[2].exp() } else { 0.0 },
    };
    let count = std::sync::atomic::AtomicUsize::new(0);
    let eval = |x: &[f64]| {
        let n = count.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(n);
        evaluate(s, gains_of(x), spec, Some(&scenario))
    };
    // Starts: the scenario's gains, then K_p at 30 % and 70 % of the stable interval at K_d
    // ×1, ×0.7 and ×1.5 of the scenario's.
    let mut xs: Vec<Vec<f64>> = vec![vec![0.0; dim]];
    let lin = Linear::of(&Model::from_scenario(s));
    'outer: for kd_f in [1.0f64, 0.7, 1.5] {
        let kd = g0.kd * kd_f;
        if let Ok(st) = kp_stability(&lin, kd, g0.ki) {
            if let Some(iv) = st.intervals.first() {
                if let (Some(lo), Some(hi)) = (iv.lo, iv.hi) {
                    for f in [0.3, 0.7] {
                        let kp = lo.value + f * (hi.value - lo.value);
                        if kp > 0.0 && g0.kp > 0.0 {
                            let mut x = vec![(kp / g0.kp).ln(), kd_f.ln()];
                            if with_ki {
                                x.push(0.0);
                            }
                            xs.push(x);
                            if xs.len() >= spec.starts.max(1) {
                                break 'outer;
                            }
                        }
                    }
                }
            }
        }
    }
    xs.truncate(spec.starts.max(1));
    let bounds = vec![(-(4f64.ln()), 4f64.ln()); dim];
    let mut best: Option<Evaluation> = scenario.feasible.then(|| scenario.clone());
    let mut starts = Vec::new();
    for x0 in xs {
        // Constraints ≥ 0 when met; the objective is finite only where the runs held, so an
        // infeasible point is steered off by a large finite value.
        let cache = std::sync::Mutex::new(Vec::<(Vec<f64>, Evaluation)>::new());
        let cached = |x: &[f64]| -> Evaluation {
            if let Some((_, e)) = cache
                .lock()
                .expect("not poisoned")
                .iter()
                .find(|(y, _)| y.as_slice() == x)
            {
                return e.clone();
            }
            let e = eval(x);
            cache
                .lock()
                .expect("not poisoned")
                .push((x.to_vec(), e.clone()));
            e
        };
        let f = |x: &[f64], _: &mut ()| {
            let e = cached(x);
            if e.objective.is_finite() {
                e.objective
            } else {
                1e6
            }
        };
        let c_dm = |x: &[f64], _: &mut ()| match spec.min_delay_margin_s {
            Some(min) => cached(x).delay_margin_s.map_or(-1.0, |d| d / min - 1.0),
            None => 1.0,
        };
        let c_dist =
            |x: &[f64], _: &mut ()| cached(x).boundary_distance - spec.min_boundary_distance;
        let c_u = |x: &[f64], _: &mut ()| match spec.voltage_limit_v {
            Some(v) => 1.0 - cached(x).peak_voltage_v / v,
            None => 1.0,
        };
        let c_held = |x: &[f64], _: &mut ()| if cached(x).held { 1.0 } else { -1.0 };
        let cons: Vec<&dyn cobyla::Func<()>> = vec![&c_dm, &c_dist, &c_u, &c_held];
        let out = cobyla::minimize(
            f,
            &x0,
            &bounds,
            &cons,
            (),
            spec.max_evals,
            cobyla::RhoBeg::All(0.3),
            Some(cobyla::StopTols {
                xtol_rel: 1e-4,
                ..cobyla::StopTols::default()
            }),
        );
        let x = match out {
            Ok((_, x, _)) => x,
            Err((_, x, _)) => x,
        };
        // The best feasible point seen on this start (COBYLA returns its last iterate).
        let seen = cache.into_inner().expect("not poisoned");
        let mut local: Option<Evaluation> = None;
        for (_, e) in seen {
            if e.feasible && local.as_ref().is_none_or(|b| e.objective < b.objective) {
                local = Some(e);
            }
        }
        starts.push((
            gains_of(&x),
            local.as_ref().map_or(f64::INFINITY, |e| e.objective),
        ));
        if let Some(e) = local {
            if best.as_ref().is_none_or(|b| e.objective < b.objective) {
                best = Some(e);
            }
        }
    }
    TuneResult {
        scenario,
        best,
        evaluations: count.into_inner(),
        starts,
    }
}

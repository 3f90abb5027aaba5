//! The basin of attraction over (gap, gap rate), and its edge: the unstable cycles that bound
//! it.

use super::*;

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
pub(super) fn held_from(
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
pub(super) fn scenario_unstable_cycles(s: &Scenario) -> Vec<CycleTrace> {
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

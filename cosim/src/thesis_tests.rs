//! The thesis figures of MODEL.md, asserted against the analysis and the simulators, plus the
//! same relations for parameter sets the thesis never used (so nothing holds only for the
//! defaults). Reference values for other parameters come from closed forms derived by hand
//! for the rigid model (an independent computation), not from the code under test.

use crate::analysis::{
    delay_margin, eigenvalues, hopf_points, kp_stability, spectral_abscissa, Gains, Linear,
};
use crate::model::Model;
use crate::params::Params;
use crate::sim::{simulate, Engine, SimOptions};
use crate::Scenario;

fn scenario(o: &[&str]) -> Scenario {
    let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
    Scenario::from_toml_str("", "t", &o).unwrap()
}

fn lin(o: &[&str]) -> (Model, Linear) {
    let m = Model::from_scenario(&scenario(o));
    let l = Linear::of(&m);
    (m, l)
}

/// Hand-derived rigid PD loop: s³ + cR s² + (b c K_d − 2a) s + c(b K_p − a R), with
/// a = 2g/δ₀, b = 2g/i₀, c = δ₀/(2C).
fn rigid_closed_form(p: &Params, kp: f64, kd: f64) -> [f64; 4] {
    let a = 2.0 * p.gravity_m_s2 / p.target_gap_m;
    let b = 2.0 * p.gravity_m_s2 / p.eq_current_a();
    let c = p.target_gap_m / (2.0 * p.magnet_constant());
    let r = p.resistance_ohm;
    [c * (b * kp - a * r), b * c * kd - 2.0 * a, c * r, 1.0]
}

/// Right PD boundary from the closed form: a₂a₁ = a₀ ⇒ K_p = R c K_d − R i₀/δ₀.
fn rigid_right_boundary(p: &Params, kd: f64) -> f64 {
    let c = p.target_gap_m / (2.0 * p.magnet_constant());
    p.resistance_ohm * c * kd - p.kp_left_boundary()
}

fn sorted_re(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    eigenvalues(m).iter().map(|c| c.re).collect()
}

#[test]
fn open_loop_fixed_current_is_a_saddle_at_36_1663() {
    let (_, l) = lin(&["model.kind=rigid-fixed-current"]);
    let e = eigenvalues(&l.a0);
    assert_eq!(e.len(), 2);
    assert!(
        (e[0].re + 36.1663).abs() < 5e-5 && (e[1].re - 36.1663).abs() < 5e-5,
        "{e:?}"
    );
    assert!(e.iter().all(|c| c.im == 0.0));
}

#[test]
fn open_loop_rigid_eigenvalues_to_four_decimals() {
    let (_, l) = lin(&["model.kind=rigid", "controller.kp=0", "controller.kd=0"]);
    let e = sorted_re(&l.closed_matrix(Gains {
        kp: 0.0,
        kd: 0.0,
        ki: 0.0,
    }));
    for (got, want) in e.iter().zip([-51.5155, -0.7243, 50.7910]) {
        assert!((got - want).abs() < 5e-5, "{got} vs thesis {want}");
    }
}

#[test]
fn p_control_alone_is_unstable_for_every_kp() {
    let (_, l) = lin(&["model.kind=rigid"]);
    for k in 0..=400 {
        let kp = -1e6 + k as f64 * 1e4; // −10⁶ … 3·10⁶
        let g = Gains {
            kp,
            kd: 0.0,
            ki: 0.0,
        };
        assert!(!l.closed_poly(g).is_hurwitz(), "kp {kp}");
        assert!(spectral_abscissa(&l.closed_matrix(g)) > 0.0, "kp {kp}");
    }
    assert!(kp_stability(&l, 0.0, 0.0).unwrap().intervals.is_empty());
    let (_, l) = lin(&["model.kind=coupled"]);
    assert!(kp_stability(&l, 0.0, 0.0).unwrap().intervals.is_empty());
}

#[test]
fn pd_left_boundary_is_r_sqrt_mg_over_c_and_right_boundary_matches_the_thesis_fit() {
    let (m, l) = lin(&["model.kind=rigid"]);
    let left = m.params.kp_left_boundary();
    assert!(
        (left - 16783.35).abs() / 16783.35 < 1e-3,
        "R√(mg/C) = {left}"
    );
    for k in 0..=18 {
        let kd = 28_000.0 + k as f64 * 4_000.0;
        let st = kp_stability(&l, kd, 0.0).unwrap();
        assert!(st.confirmed_by_eigenvalues);
        assert_eq!(st.intervals.len(), 1, "{st:?}");
        let iv = st.intervals[0];
        let (lo, hi) = (iv.lo.unwrap(), iv.hi.unwrap());
        assert!(
            (lo.value - left).abs() < 1e-6 * left,
            "left {} vs {left}",
            lo.value
        );
        assert_eq!(
            lo.omega_rad_s, 0.0,
            "left boundary is a real root through 0"
        );
        let thesis = 1.4496236 * kd - 16785.332;
        assert!(
            (hi.value - thesis).abs() / thesis < 2e-3,
            "kd {kd}: right {} vs thesis {thesis}",
            hi.value
        );
        assert!(hi.is_hopf(), "right boundary is a complex pair");
        let closed_form = rigid_right_boundary(&m.params, kd);
        assert!(
            (hi.value - closed_form).abs() < 1e-7 * closed_form,
            "{} vs {closed_form}",
            hi.value
        );
    }
}

#[test]
fn case_studies_of_chapter_6_and_8() {
    let (_, l) = lin(&["model.kind=rigid"]);
    let st = |kp: f64| {
        spectral_abscissa(&l.closed_matrix(Gains {
            kp,
            kd: 28_000.0,
            ki: 0.0,
        }))
    };
    for kp in [17_000.0, 20_000.0, 23_700.0] {
        assert!(st(kp) < 0.0, "kp {kp} should be stable");
    }
    assert!(st(16_600.0) > 0.0);
    assert!(st(24_200.0) > 0.0, "beyond the Hopf point");
    let h = hopf_points(&l, 28_000.0, 0.0).unwrap();
    assert_eq!(h.len(), 1);
    assert!(h[0].kp > 23_700.0 && h[0].kp < 24_200.0, "{h:?}");
    let (_, l) = lin(&["model.kind=coupled"]);
    for kp in [20_000.0, 40_000.0] {
        let a = spectral_abscissa(&l.closed_matrix(Gains {
            kp,
            kd: 56_000.0,
            ki: 0.0,
        }));
        assert!(a < 0.0, "coupled kp {kp}: abscissa {a}");
    }
    // The thesis's case 3 (K_p = 67 600, "close to the right boundary, stable") sits within
    // 0.3 % of this model's Hopf boundary (67 443), just beyond it: the growth rate is so small
    // (|σ| < 0.01 1/s, e-folding over minutes) that a run of the thesis's length looks
    // stable. We assert "on the boundary", which is what the model gives.
    let h = hopf_points(&l, 56_000.0, 0.0).unwrap();
    assert!((h[0].kp - 67_600.0).abs() / 67_600.0 < 5e-3, "{h:?}");
    let a = spectral_abscissa(&l.closed_matrix(Gains {
        kp: 67_600.0,
        kd: 56_000.0,
        ki: 0.0,
    }));
    assert!(a.abs() < 0.01, "abscissa {a}");
}

#[test]
fn dominant_poles_at_the_reference_gains() {
    let (_, l) = lin(&["model.kind=rigid"]);
    let e = eigenvalues(&l.closed_matrix(Gains {
        kp: 20_000.0,
        kd: 28_000.0,
        ki: 0.0,
    }));
    let pair: Vec<_> = e.iter().filter(|c| c.im > 0.0).collect();
    assert_eq!(pair.len(), 1);
    assert!(
        (pair[0].re + 0.4).abs() < 0.1 && (pair[0].im - 23.4).abs() < 0.5,
        "{e:?}"
    );
}

#[test]
fn coupled_boundary_within_5_percent_of_eq_8_8() {
    let (m, l) = lin(&["model.kind=coupled"]);
    for k in 0..=12 {
        let kd = 40_000.0 + k as f64 * 5_000.0;
        let st = kp_stability(&l, kd, 0.0).unwrap();
        assert!(st.confirmed_by_eigenvalues, "kd {kd}");
        let iv = st
            .intervals
            .first()
            .copied()
            .unwrap_or_else(|| panic!("no interval at kd {kd}"));
        let (lo, hi) = (iv.lo.unwrap().value, iv.hi.unwrap().value);
        assert!(
            (lo - m.params.kp_left_boundary()).abs() / lo < 1e-6,
            "left {lo}"
        );
        let thesis = -8715.1169 + 1.0133 * kd + 6.257e-6 * kd * kd;
        assert!(
            (hi - thesis).abs() / thesis < 0.05,
            "kd {kd}: right {hi} vs eq. 8.8 {thesis}"
        );
    }
}

#[test]
fn routh_hurwitz_intervals_agree_with_an_eigenvalue_scan() {
    // Independent method: scan K_p with eigenvalues of the Jacobian, bisect sign changes.
    for o in [
        &["model.kind=coupled"][..],
        &["model.kind=coupled", "controller.ki=2000"],
        &[
            "model.kind=rigid",
            "vehicle.mass_kg=9000",
            "magnet.resistance_ohm=4",
        ],
    ] {
        let (_, l) = lin(o);
        let kd = 60_000.0;
        let ki = if l.ki_row.iter().any(|&v| v != 0.0) {
            2000.0
        } else {
            0.0
        };
        let a = |kp: f64| spectral_abscissa(&l.closed_matrix(Gains { kp, kd, ki }));
        let mut edges = Vec::new();
        let (mut prev_kp, mut prev) = (0.0, a(0.0));
        for k in 1..=2000 {
            let kp = k as f64 * 100.0;
            let v = a(kp);
            if (v < 0.0) != (prev < 0.0) {
                let (mut lo, mut hi) = (prev_kp, kp);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if (a(mid) < 0.0) == (prev < 0.0) {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                edges.push(0.5 * (lo + hi));
            }
            prev_kp = kp;
            prev = v;
        }
        let st = kp_stability(&l, kd, ki).unwrap();
        let ends: Vec<f64> = st
            .intervals
            .iter()
            .flat_map(|iv| [iv.lo, iv.hi])
            .flatten()
            .map(|c| c.value)
            .filter(|v| *v > 0.0 && *v < 200_000.0)
            .collect();
        assert_eq!(ends.len(), edges.len(), "{o:?}: {ends:?} vs scan {edges:?}");
        for (e, s) in ends.iter().zip(&edges) {
            assert!((e - s).abs() < 1e-6 * s, "{o:?}: {e} vs scan {s}");
        }
    }
}

#[test]
fn other_parameters_follow_the_closed_forms() {
    for o in [
        &[
            "vehicle.mass_kg=9000",
            "magnet.resistance_ohm=5.5",
            "magnet.target_gap_m=0.02",
        ][..],
        &[
            "vehicle.mass_kg=25000",
            "magnet.turns=650",
            "magnet.pole_area_m2=0.31",
            "sim.gravity_m_s2=9.80665",
        ],
    ] {
        let (m, l) = lin(o);
        let p = m.params;
        // Open loop polynomial equals the closed form at K_p = K_d = 0; eigenvalues of the
        // fixed-current model are ±√(2g/δ₀).
        for (kp, kd) in [(0.0, 0.0), (30_000.0, 40_000.0)] {
            let poly = l.closed_poly(Gains { kp, kd, ki: 0.0 });
            for (k, want) in rigid_closed_form(&p, kp, kd).iter().enumerate() {
                assert!(
                    (poly.coeff(k) - want).abs() <= 1e-9 * want.abs().max(1.0),
                    "{o:?} s^{k}: {} vs {want}",
                    poly.coeff(k)
                );
            }
        }
        let mut fixed = o.to_vec();
        fixed.push("model.kind=rigid-fixed-current");
        let (_, lf) = lin(&fixed);
        let e = eigenvalues(&lf.a0);
        let want = (2.0 * p.gravity_m_s2 / p.target_gap_m).sqrt();
        assert!((e[1].re - want).abs() < 1e-9 * want && (e[0].re + want).abs() < 1e-9 * want);
        let kd = 50_000.0;
        let iv = kp_stability(&l, kd, 0.0).unwrap().intervals[0];
        assert!((iv.lo.unwrap().value - p.kp_left_boundary()).abs() < 1e-7 * p.kp_left_boundary());
        let right = rigid_right_boundary(&p, kd);
        assert!(
            (iv.hi.unwrap().value - right).abs() < 1e-7 * right.abs(),
            "{o:?}"
        );
    }
}

#[test]
fn force_switch_example_of_chapter_7() {
    let base = [
        "controller.kp=20000",
        "controller.kd=28000",
        "initial.gap_m=0.0175",
        "initial.gap_rate_m_s=-0.43",
        "sim.duration_s=2",
    ];
    let run = |switch: bool| {
        let mut o = base.to_vec();
        let sw = format!("model.force_switch={switch}");
        o.push(&sw);
        simulate(
            &scenario(&o),
            &SimOptions {
                engine: Engine::Reference,
                sample_s: Some(1e-4),
                actuator_delay_ticks: 0,
            },
            &mut |_| {},
        )
        .unwrap()
    };
    let off = run(false);
    let neg: Vec<_> = off.samples.iter().filter(|s| s.current_a < 0.0).collect();
    assert!(
        !neg.is_empty(),
        "without the switch the current goes negative"
    );
    assert!(
        neg.iter().all(|s| s.force_n > 0.0),
        "and the force still attracts (∝ i²)"
    );
    let on = run(true);
    let neg: Vec<_> = on.samples.iter().filter(|s| s.current_a < 0.0).collect();
    assert!(!neg.is_empty(), "with the switch i_p may still go negative");
    assert!(
        neg.iter().all(|s| s.force_n == 0.0),
        "but the force is zero meanwhile"
    );
}

/// A supercritical Hopf point: past it the nonlinear model settles on a limit cycle whose
/// amplitude grows like √(K_p − K_p,H) (normal form), so quadrupling the distance doubles it.
#[test]
fn limit_cycle_beyond_the_hopf_point_grows_like_a_square_root() {
    for kind in ["rigid", "coupled"] {
        let s = scenario(&[&format!("model.kind={kind}")]);
        let near = crate::study::hopf_study(&s, 28_000.0, 0.01, 2000.0).unwrap();
        let far = crate::study::hopf_study(&s, 28_000.0, 0.04, 2000.0).unwrap();
        let (a1, a2) = (near.limit_cycle.unwrap(), far.limit_cycle.unwrap());
        assert!(a1.settled && a2.settled, "{near:?} {far:?}");
        assert!(near.event.is_none() && far.event.is_none());
        let ratio = a2.amplitude_m / a1.amplitude_m;
        assert!(
            (ratio - 2.0).abs() < 0.15,
            "{kind}: amplitude ratio {ratio}"
        );
        // The cycle's period is the crossing frequency's.
        let t = 2.0 * std::f64::consts::PI / near.omega_rad_s;
        assert!(
            (a1.period_s.unwrap() - t).abs() / t < 0.02,
            "{kind}: {a1:?} vs {t}"
        );
        // and the linear loop at the Hopf point has a pair on the axis.
        let (_, l) = lin(&[&format!("model.kind={kind}")]);
        let a = spectral_abscissa(&l.closed_matrix(Gains {
            kp: near.kp_hopf,
            kd: 28_000.0,
            ki: 0.0,
        }));
        assert!(a.abs() < 1e-7, "{a}");
    }
}

/// Growth rate of the gap oscillation: slope of log(half range per 1 s window) against time
/// from 10 s on (windowed ranges ignore a slowly drifting offset).
fn envelope_growth(samples: &[crate::sim::Sample]) -> f64 {
    let t_end = samples.last().unwrap().t_s;
    let mut peaks = Vec::new();
    let mut a = 10.0;
    while a + 1.0 <= t_end {
        let (lo, hi) = samples
            .iter()
            .filter(|s| s.t_s >= a && s.t_s < a + 1.0)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), s| {
                (l.min(s.gap_m), h.max(s.gap_m))
            });
        peaks.push((a + 0.5, (0.5 * (hi - lo)).ln()));
        a += 1.0;
    }
    let n = peaks.len() as f64;
    let (mt, my) = (
        peaks.iter().map(|p| p.0).sum::<f64>() / n,
        peaks.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = peaks.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let var: f64 = peaks.iter().map(|p| (p.0 - mt).powi(2)).sum();
    cov / var
}

/// The exact delay margin against a simulation with that delay: the tick engine at h = 5 µs
/// with an actuator delay of d ticks has a loop delay of d·h + h/2 (the zero-order hold);
/// 20 % below the margin the oscillation decays, 20 % above it grows. A 1 µm start keeps the
/// run linear for its 40 s.
#[test]
fn exact_delay_margin_against_a_delayed_simulation() {
    for (kp, kd) in [(20_000.0, 28_000.0), (17_500.0, 28_000.0)] {
        let kps = format!("controller.kp={kp}");
        let kds = format!("controller.kd={kd}");
        let s = scenario(&[
            &kps,
            &kds,
            "sim.tick_s=5e-6",
            "sim.duration_s=40",
            "initial.gap_m=0.015001",
        ]);
        let l = Linear::of(&Model::from_scenario(&s));
        let dm = delay_margin(&l, Gains { kp, kd, ki: 0.0 }).unwrap();
        let tau = dm.delay_margin_s.unwrap();
        let h = s.sim.tick_s;
        let mut rates = Vec::new();
        for f in [0.8, 1.2] {
            let d = ((f * tau - h / 2.0) / h).round() as u64;
            let r = simulate(
                &s,
                &SimOptions {
                    engine: Engine::Tick,
                    sample_s: Some(1e-3),
                    actuator_delay_ticks: d,
                },
                &mut |_| {},
            )
            .unwrap();
            assert!(r.summary.events.is_empty());
            rates.push(envelope_growth(&r.samples));
        }
        assert!(
            rates[0] < -0.01 && rates[1] > 0.01,
            "kp {kp}: τ* = {tau}: growth rates {rates:?}"
        );
    }
}

/// RK4 (the nodes' stepper) converges at 4th order to the adaptive reference on the nonlinear
/// model (a large perturbation, force switch on), and the reference is tolerance-consistent.
#[test]
fn rk4_order_four_against_the_adaptive_reference() {
    let s = scenario(&[
        "initial.gap_m=0.0175",
        "initial.gap_rate_m_s=-0.2",
        "model.force_switch=true",
        "sim.duration_s=0.2",
        "sim.tick_s=1e-3",
    ]);
    let m = Model::from_scenario(&s);
    let x0 = m.initial_state(&s.initial);
    let reference = |rtol: f64| {
        let mut d = crate::integrate::Dopri5::new(
            |t, x: &crate::model::State, dx: &mut crate::model::State| m.rhs(t, x, dx),
            0.0,
            x0,
            crate::sim::reference_tolerances(&m, rtol),
        );
        d.advance_to(0.2).unwrap()
    };
    let xr = reference(1e-12);
    let xr2 = reference(1e-9);
    let scale = |x: &crate::model::State| {
        ((x[0] - xr[0]) / 0.015)
            .abs()
            .max(((x[4] - xr[4]) / 25.9).abs())
    };
    assert!(
        scale(&xr2) < 1e-8,
        "reference tolerance consistency {}",
        scale(&xr2)
    );
    let rk = |n: usize| {
        let h = 0.2 / n as f64;
        let mut x = x0;
        for k in 0..n {
            x = crate::integrate::rk4_step(
                &|t, x: &crate::model::State, dx: &mut crate::model::State| m.rhs(t, x, dx),
                k as f64 * h,
                &x,
                h,
            );
        }
        scale(&x)
    };
    let (e1, e2, e3) = (rk(100), rk(200), rk(400));
    let (r1, r2) = (e1 / e2, e2 / e3);
    assert!(
        r1 > 12.0 && r1 < 20.0 && r2 > 12.0 && r2 < 20.0,
        "error ratios {r1} {r2} ({e1} {e2} {e3})"
    );
}

/// The tick engine converges at least at first order to the reference as h shrinks (the
/// zero-order holds are first-order), and both agree at h = 10 µs.
#[test]
fn tick_engine_converges_to_the_reference() {
    for kind in ["rigid", "coupled"] {
        let k = format!("model.kind={kind}");
        let base = [k.as_str(), "initial.gap_m=0.016", "sim.duration_s=1"];
        let run = |engine: Engine, tick: &str| {
            let mut o = base.to_vec();
            o.push(tick);
            simulate(
                &scenario(&o),
                &SimOptions {
                    engine,
                    sample_s: Some(1e-2),
                    actuator_delay_ticks: 0,
                },
                &mut |_| {},
            )
            .unwrap()
            .samples
        };
        let r = run(Engine::Reference, "sim.tick_s=1e-4");
        let err = |tick: &str| {
            let t = run(Engine::Tick, tick);
            assert_eq!(t.len(), r.len());
            t.iter()
                .zip(&r)
                .map(|(a, b)| (a.gap_m - b.gap_m).abs())
                .fold(0.0, f64::max)
        };
        let (e1, e2, e3) = (
            err("sim.tick_s=4e-4"),
            err("sim.tick_s=2e-4"),
            err("sim.tick_s=1e-4"),
        );
        assert!(
            e1 / e2 > 1.8 && e2 / e3 > 1.8,
            "{kind}: errors {e1} {e2} {e3}"
        );
        // At 10 µs the hold's h/2 delay is ~1 % of the delay margin: the gap trajectory agrees
        // with the reference to well under a micrometre for a 1 mm perturbation.
        let e = err("sim.tick_s=1e-5");
        assert!(
            e3 / e > 8.0,
            "{kind}: still first order down to 10 µs: {e3} → {e}"
        );
        // The hold's h/2 = 5 µs is 2 % of the ~250 µs delay margin; its effect on a 1 mm
        // response over 1 s stays below 1 % of the perturbation.
        assert!(e < 1e-5, "{kind}: error at 10 µs: {e}");
    }
}

/// `study delay` against `analyze delay-margin`: the critical actuator delay found from runs
/// (10 µs tick) agrees with the exact margin to within two ticks once the hold's h/2 is
/// counted — at the chapter-6 gains and at a pair near the left boundary; the sensor link
/// (the same loop) gives the same tick.
#[test]
fn issue_4_critical_delay_from_runs_matches_the_exact_margin() {
    use crate::study::{delay_study, DelayLink};
    for (kp, kd) in [(20_000.0, 28_000.0), (17_200.0, 28_000.0)] {
        let kps = format!("controller.kp={kp}");
        let kds = format!("controller.kd={kd}");
        let s = scenario(&[&kps, &kds, "initial.gap_m=0.0151"]);
        let d = delay_study(&s, DelayLink::Actuator, 30.0).unwrap();
        let (loop_s, exact) = (d.loop_delay_s.unwrap(), d.analytic_delay_margin_s.unwrap());
        assert!(
            (loop_s - exact).abs() <= 2.0 * s.sim.tick_s,
            "kp {kp}: critical loop delay {loop_s} vs exact {exact}: {:?}",
            d.growth_rate_per_delay
        );
        let c = d.critical_delay_ticks.unwrap();
        let rates: std::collections::HashMap<u64, f64> =
            d.growth_rate_per_delay.iter().copied().collect();
        assert!(rates[&c] > 0.0 && rates[&(c - 1)] < 0.0);
        if kp == 20_000.0 {
            let sensor = delay_study(&s, DelayLink::Sensor, 30.0).unwrap();
            assert_eq!(sensor.critical_delay_ticks, Some(c));
        }
    }
}

/// Thesis chapter 7: the force switch enlarges the region of initial conditions from which
/// the vehicle is caught, at K_p = 60000, K_d = 100000 (Fig. 7.3 against Fig. 6.27/6.28).
#[test]
fn issue_4_force_switch_enlarges_the_basin() {
    use crate::analysis::GridRange;
    let gaps = GridRange {
        start: 0.003,
        end: 0.035,
        n: 17,
    };
    let rates = GridRange {
        start: -1.2,
        end: 1.2,
        n: 13,
    };
    let count = |sw: bool| {
        let s = scenario(&[
            "controller.kp=60000",
            "controller.kd=100000",
            &format!("model.force_switch={sw}"),
            "sim.duration_s=8",
        ]);
        crate::study::basin(&s, gaps, rates, crate::sim::Engine::Reference).unwrap()
    };
    let (off, on) = (count(false), count(true));
    eprintln!(
        "caught without switch {} with switch {} (solver failures {} / {})",
        off.caught_count, on.caught_count, off.solver_failures, on.solver_failures
    );
    for b in [&off, &on] {
        for row in b.caught.iter().rev() {
            eprintln!(
                "{}",
                row.iter()
                    .map(|c| if *c { '#' } else { '.' })
                    .collect::<String>()
            );
        }
        eprintln!();
    }
    assert!(
        on.caught_count > off.caught_count,
        "switch {} vs none {}",
        on.caught_count,
        off.caught_count
    );
    // The equilibrium start (gap 0.015 = index 6, rate 0 = index 6) is caught.
    assert!(on.caught[6][6] && off.caught[6][6]);
}

//! The lane switch and the levitation magnets' coupling in the lateral loop (issue 29): a
//! one-sided stretch on a steady arc settles where the force balance written out here puts it
//! (one guidance magnet, the offset levitation magnet's pull, the curve's force), a coil
//! switched off without its rail decays with its own L/R, and the switch's geometry is
//! refused by key. A pair and a magnet none of the scenarios has.

use emslev_model::curve::Curve;
use emslev_model::guidance::{
    control_voltage, GuidanceGains, GuidancePair, LateralLoad, LateralState, Side, SwayStep,
    Switch, IL, IR, Y,
};
use emslev_model::offset_magnet::Levitation;
use std::f64::consts::PI;

fn pair() -> GuidancePair {
    GuidancePair {
        turns: 280.0,
        pole_area_m2: 0.07,
        resistance_ohm: 2.1,
        gap_m: 0.018,
        bias_current_a: 48.0,
        mass_kg: 3_600.0,
        supply_v: None,
    }
}

fn c_of(p: &GuidancePair) -> f64 {
    4.0e-7 * PI * p.turns * p.turns * p.pole_area_m2 / 4.0
}

/// Runs the body with PD from the design point for `t_end` at step h, Δu held over each step.
fn run(step: &mut SwayStep, g: GuidanceGains, h: f64, t_end: f64) {
    let n = (t_end / h).round() as u64;
    for k in 0..n {
        let du = control_voltage(&step.x, g);
        step.advance(du, k as f64 * h, h);
        assert!(!step.touched, "contact at {} s", k as f64 * h);
    }
}

#[test]
fn a_one_sided_arc_settles_at_the_force_balance_of_one_magnet_and_the_levitation_pull() {
    let p = pair();
    let g = GuidanceGains {
        kp: 9_000.0,
        kd: 2_500.0,
        ki: 0.0,
    };
    let radius = 2_000.0;
    // The levitation magnets: 37 % of a 35 kN lift on this body's share, 45 mm poles, 11 mm gap.
    let (lift, s_lev, w, share) = (3_600.0 * 9.80665, 0.011, 0.045, 0.37);
    // Following the inner (left) rail at speed, the outward force pulled against; following
    // the outer (right) one, slowly on an over-canted arc, the inward force pulled against.
    for (follow, v, cant) in [(Side::Left, 80.0, 0.0), (Side::Right, 20.0, 0.1f64)] {
        let a_unc = v * v / radius * cant.cos() - 9.80665 * cant.sin();
        let mut step = SwayStep::new(
            p,
            LateralLoad {
                curve: Some(Curve {
                    entry_m: 0.0,
                    length_m: 10_000.0,
                    transition_m: 0.0,
                    radius_m: radius,
                    cant_rad: cant,
                }),
                gust: None,
                switch: Some(Switch {
                    at_m: 0.0,
                    length_m: 10_000.0,
                    follow,
                    off_lead_m: 0.0,
                    on_lag_m: 0.0,
                }),
                speed_m_s: v,
                gravity: 9.80665,
            },
        );
        step.levitation = Some(Levitation {
            pole_width_m: w,
            share,
            magnets: vec![(lift, s_lev)],
        });
        run(&mut step, g, 1e-4, 30.0);
        // The balance, written out: the followed magnet at its PD current (u₀ ∓ K_p y)/R, the
        // levitation magnet's −F (π y/2w)/(1 + π|y|/2s), the outward m v²/R.
        let c = c_of(&p);
        let (s0, r, i0) = (p.gap_m, p.resistance_ohm, p.bias_current_a);
        let balance = |y: f64| -> f64 {
            let magnet = match follow {
                Side::Left => {
                    let i = (r * i0 + g.kp * y) / r;
                    -c * i * i / ((s0 + y) * (s0 + y))
                }
                Side::Right => {
                    let i = (r * i0 - g.kp * y) / r;
                    c * i * i / ((s0 - y) * (s0 - y))
                }
            };
            let lev = -share * lift * (PI * y / (2.0 * w)) / (1.0 + PI * y.abs() / (2.0 * s_lev));
            magnet + lev + p.mass_kg * a_unc
        };
        // Bisection over the gap for the root next to the simulated state.
        let y_sim = step.x[Y];
        let (mut lo, mut hi) = (y_sim - 2e-3, y_sim + 2e-3);
        assert!(balance(lo).signum() != balance(hi).signum(), "{follow:?}");
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if balance(mid).signum() == balance(lo).signum() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let y = 0.5 * (lo + hi);
        approx::assert_relative_eq!(y_sim, y, max_relative = 1e-6);
        // The followed coil at its PD current, the other decayed to nothing.
        let (on, off) = match follow {
            Side::Left => (step.x[IL], step.x[IR]),
            Side::Right => (step.x[IR], step.x[IL]),
        };
        let want = match follow {
            Side::Left => i0 + g.kp * y / r,
            Side::Right => i0 - g.kp * y / r,
        };
        approx::assert_relative_eq!(on, want, max_relative = 1e-6);
        assert!(off.abs() < 1e-6 * i0, "{follow:?}: {off}");
        // Inside the gap, and held: the followed magnet alone would pull the body onto its
        // rail at its bias current (the PD law lowered it), the levitation magnets hold
        // against it.
        assert!(y.abs() < p.gap_m && y.abs() > 1e-4, "{follow:?}: {y}");
    }
}

#[test]
fn a_coil_without_its_rail_decays_with_its_own_time_constant() {
    let p = pair();
    let mut step = SwayStep::new(
        p,
        LateralLoad {
            curve: None,
            gust: None,
            switch: Some(Switch {
                at_m: 0.0,
                length_m: 1_000.0,
                follow: Side::Left,
                off_lead_m: 0.0,
                on_lag_m: 0.0,
            }),
            speed_m_s: 50.0,
            gravity: 9.81,
        },
    );
    // Held at the centre by hand: the right coil, off and without its rail, sees no motion.
    let tau = 2.0 * c_of(&p) / (p.gap_m * p.resistance_ohm);
    let h = tau / 2000.0;
    for k in 0..2000 {
        step.x[Y] = 0.0;
        step.x[1] = 0.0;
        step.advance(0.0, k as f64 * h, h);
    }
    approx::assert_relative_eq!(
        step.x[IR],
        p.bias_current_a * (-1.0f64).exp(),
        max_relative = 1e-9
    );
    // The followed coil kept its bias (u₀ = R i₀) but for the back-EMF of the motion inside
    // each step (the body is put back at the centre only between steps).
    approx::assert_relative_eq!(step.x[IL], p.bias_current_a, max_relative = 1e-3);
}

#[test]
fn the_switch_geometry_says_where_each_rail_and_coil_is_and_refuses_bad_keys() {
    let w = Switch {
        at_m: 200.0,
        length_m: 50.0,
        follow: Side::Right,
        off_lead_m: 30.0,
        on_lag_m: 10.0,
    };
    let at = |s: f64| w.rails_at(s);
    assert!(at(169.9).left_on && at(169.9).left);
    assert!(!at(170.0).left_on && at(170.0).left);
    assert!(!at(200.0).left && at(200.0).right && at(200.0).right_on);
    assert!(!at(249.9).left);
    assert!(at(250.0).left && !at(250.0).left_on);
    assert!(at(260.0).left && at(260.0).left_on);
    assert!(w.check(250.0).is_ok());
    assert_eq!(w.check(249.0).unwrap_err().0, "switch.at_m");
    let bad = |f: &dyn Fn(&mut Switch)| {
        let mut x = w;
        f(&mut x);
        x.check(1e6).unwrap_err().0
    };
    assert_eq!(bad(&|x| x.length_m = 0.0), "switch.length_m");
    assert_eq!(bad(&|x| x.at_m = -1.0), "switch.at_m");
    assert_eq!(bad(&|x| x.off_lead_m = 201.0), "switch.off_lead_m");
    assert_eq!(bad(&|x| x.on_lag_m = -1.0), "switch.on_lag_m");
    assert_eq!(bad(&|x| x.at_m = f64::NAN), "switch.at_m");
}

/// A coil's chopper gives no more than its supply: the circuit sees u₀ ∓ Δu clamped to ±U, and
/// exactly u₀ ∓ Δu inside it; the current never goes below 0 (two quadrants).
#[test]
fn a_coil_gets_no_more_than_its_supply_and_its_current_stays_positive() {
    let mut p = pair();
    let (r, i0) = (p.resistance_ohm, p.bias_current_a);
    let u0 = r * i0;
    let big = 1.3 * u0;
    p.supply_v = Some(big);
    let c = c_of(&p);
    let mut x = LateralState::zeros();
    x[IR] = i0;
    x[IL] = i0;
    for du in [-1e4, -0.2 * u0, 0.0, 0.25 * u0, 1e4] {
        let d = p.rhs(&x, du, 0.0);
        let want_r = p.gap_m / (2.0 * c) * ((u0 - du).clamp(-big, big) - i0 * r);
        let want_l = p.gap_m / (2.0 * c) * ((u0 + du).clamp(-big, big) - i0 * r);
        approx::assert_relative_eq!(d[IR], want_r, max_relative = 1e-12, epsilon = 1e-12);
        approx::assert_relative_eq!(d[IL], want_l, max_relative = 1e-12, epsilon = 1e-12);
    }
    // At zero current, driven down: held at 0; driven up: rises.
    x[IR] = 0.0;
    assert_eq!(p.rhs(&x, 1e4, 0.0)[IR], 0.0);
    assert!(p.rhs(&x, -1e4, 0.0)[IR] > 0.0);
}

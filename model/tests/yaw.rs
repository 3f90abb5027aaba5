#![allow(clippy::unwrap_used)] // tests: panics are failures
//! Several guidance pairs holding one body in sway and yaw (issue 29, `guidance.pairs_at_m`):
//! the linearised loop against a matrix assembled here from the pair's closed-form stiffness
//! and current gain, and its split into one pair's sway and one pair's "yaw mass" when the
//! pairs sit symmetrically; steady states on an arc against the force and moment balance
//! written out here (the versine x²/2R at each pair); the yaw in a clothoid against the
//! quasi-static moment balance (the frame turning under the body at v²κ' and the rails'
//! cubic versine). A pair and bodies none of the scenarios has.

use emslev_model::analysis::eigenvalues;
use emslev_model::curve::Curve;
use emslev_model::guidance::{GuidanceGains, GuidancePair, LateralLoad};
use emslev_model::yaw::{PairsBody, YawStep};
use nalgebra::{Complex, DMatrix};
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

const PD: GuidanceGains = GuidanceGains {
    kp: 14_000.0,
    kd: 3_000.0,
    ki: 0.0,
};

fn body(places: &[f64], inertia: f64) -> PairsBody {
    let p = pair();
    PairsBody {
        pair: p,
        places_m: places.to_vec(),
        mass_kg: p.mass_kg * places.len() as f64,
        inertia_kg_m2: inertia,
        levitation: None,
    }
}

fn sorted(mut v: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
    v.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    v
}

fn assert_same_spectrum(a: &[Complex<f64>], b: &[Complex<f64>], tol: f64) {
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    // Match each eigenvalue to its nearest (the sort can interleave near-equal real parts).
    let mut left: Vec<Complex<f64>> = b.to_vec();
    for x in a {
        let (k, d) = left
            .iter()
            .enumerate()
            .map(|(k, y)| (k, (x - y).norm()))
            .min_by(|p, q| p.1.total_cmp(&q.1))
            .unwrap();
        assert!(d <= tol * x.norm().max(1.0), "{x} not in {b:?} ({d})");
        left.remove(k);
    }
}

/// The pairs' closed loop linearised by hand: F_p = k_s e_p + (k_i/2)(δi_R − δi_L),
/// e_p = y + x_p ψ, each coil (s₀/2C)(∓Δu_p − R δi) ± i₀ ė_p/s₀, Δu_p = K_p e_p + K_d ė_p
/// + K_i ∫e_p, M ÿ = Σ F_p, I ψ̈ = Σ x_p F_p.
fn by_hand(b: &PairsBody, g: GuidanceGains) -> DMatrix<f64> {
    let p = &b.pair;
    let c = c_of(p);
    let (s0, i0, r) = (p.gap_m, p.bias_current_a, p.resistance_ohm);
    let ks = 4.0 * c * i0 * i0 / s0.powi(3);
    let half_ki = 2.0 * c * i0 / (s0 * s0);
    let n = b.places_m.len();
    let with_int = g.ki != 0.0;
    let per = if with_int { 3 } else { 2 };
    let dim = 4 + per * n;
    let mut a = DMatrix::zeros(dim, dim);
    a[(0, 1)] = 1.0;
    a[(2, 3)] = 1.0;
    let w = s0 / (2.0 * c);
    for (q, &x) in b.places_m.iter().enumerate() {
        let (ir, il, int) = (4 + per * q, 5 + per * q, 6 + per * q);
        // e = y + x ψ (columns 0, 2), ė = ẏ + x ψ̇ (columns 1, 3).
        let e_cols = [(0, 1.0), (2, x)];
        let ed_cols = [(1, 1.0), (3, x)];
        for (row, lever) in [(1, 1.0 / b.mass_kg), (3, x / b.inertia_kg_m2)] {
            for &(col, k) in &e_cols {
                a[(row, col)] += lever * ks * k;
            }
            a[(row, ir)] += lever * half_ki;
            a[(row, il)] -= lever * half_ki;
        }
        // Coils: right −Δu, left +Δu.
        for (row, sign) in [(ir, -1.0), (il, 1.0)] {
            for &(col, k) in &e_cols {
                a[(row, col)] += sign * w * g.kp * k;
            }
            for &(col, k) in &ed_cols {
                a[(row, col)] += sign * w * g.kd * k;
                // Back-EMF: +i₀ ė/s₀ on the right coil (its gap closes), − on the left.
                a[(row, col)] += -sign * i0 / s0 * k;
            }
            if with_int {
                a[(row, int)] += sign * w * g.ki;
            }
            a[(row, row)] -= w * r;
        }
        if with_int {
            for &(col, k) in &e_cols {
                a[(int, col)] += k;
            }
        }
    }
    a
}

#[test]
fn the_linear_loop_is_the_one_assembled_from_the_pairs_closed_forms() {
    // Three pairs off the centre's symmetry, PD and PID: sway and yaw couple.
    for g in [PD, GuidanceGains { ki: 30_000.0, ..PD }] {
        let b = body(&[-7.5, -0.5, 5.0], 1.9e5);
        let (a, kept) = b.linear(g);
        assert_eq!(kept.len(), 4 + if g.ki != 0.0 { 9 } else { 6 });
        let fd = sorted(eigenvalues(&a));
        let hand = sorted(eigenvalues(&by_hand(&b, g)));
        assert!(fd.iter().all(|e| e.re < 0.0), "stable: {fd:?}");
        assert_same_spectrum(&fd, &hand, 1e-6);
    }
}

#[test]
fn symmetric_pairs_split_into_one_pairs_sway_and_one_pairs_yaw() {
    // Two pairs at ±6.4 m: the sway is one pair with its share, the yaw one pair guiding
    // I/Σx², exactly (the single pair's analysis is a separate code path).
    let b = body(&[-6.4, 6.4], 2.1e5);
    let (a, _) = b.linear(PD);
    let n_pair = |m: f64| {
        let mut p = pair();
        p.mass_kg = m;
        let l = p.linear(PD, 0.0).unwrap();
        eigenvalues(&l.closed_matrix(emslev_model::analysis::Gains {
            kp: PD.kp,
            kd: PD.kd,
            ki: 0.0,
        }))
    };
    let mut want = n_pair(3_600.0);
    want.extend(n_pair(2.1e5 / (2.0 * 6.4 * 6.4)));
    assert_same_spectrum(&sorted(eigenvalues(&a)), &sorted(want), 1e-6);
}

#[test]
fn with_the_levitation_pull_symmetric_pairs_still_split_each_loop_with_its_share_of_the_pull() {
    // Four levitation magnets at ±2 and ±7.5 m (not at the pairs' places), pole width 48 mm at
    // 13 mm, the body 0.9 of the vehicle their lifts carry. The sway: one pair with its share
    // M/n and the pull over n (the single pair's closed loop with its levitation, a separate
    // code path: alignment_response::closed_loop); the yaw: one pair guiding I/Σx_p² with each
    // magnet's pull weighted by x_j² over Σx_p² (the pull is linear in the lift).
    let places = [-6.4, 6.4];
    let mut b = body(&places, 2.1e5);
    let lev_x = [-7.5, -2.0, 2.0, 7.5];
    let lifts = [40_000.0, 35_000.0, 35_000.0, 40_000.0];
    let (w, gap, share) = (0.048, 0.013, 0.9);
    b.levitation = Some(emslev_model::yaw::LevPull {
        pole_width_m: w,
        share,
        places_m: lev_x.to_vec(),
        magnets: lifts.iter().map(|&f| (f, gap)).collect(),
        rails: vec![(0.0, 0.0); 4],
    });
    let (a, _) = b.linear(PD);
    let sxx: f64 = places.iter().map(|x| x * x).sum();
    let one = |m: f64, lev: emslev_model::offset_magnet::Levitation| {
        let mut p = pair();
        p.mass_kg = m;
        let full = emslev_model::alignment_response::closed_loop(&p, PD, Some(&lev));
        // Without K_i the integral is left out, as the pairs' analysis leaves theirs.
        let keep = [0, 1, 2, 3];
        eigenvalues(&full.select_rows(&keep).select_columns(&keep))
    };
    let mut want = one(
        3_600.0,
        emslev_model::offset_magnet::Levitation {
            pole_width_m: w,
            share: share / 2.0,
            magnets: lifts.iter().map(|&f| (f, gap)).collect(),
        },
    );
    want.extend(one(
        2.1e5 / sxx,
        emslev_model::offset_magnet::Levitation {
            pole_width_m: w,
            share: share / sxx,
            magnets: lifts
                .iter()
                .zip(&lev_x)
                .map(|(&f, x)| (f * x * x, gap))
                .collect(),
        },
    ));
    // (The pull has a y|y| term from its fringing paths: a central difference over ±h reads
    // its slope at 0 plus O(h/s); the two analyses step differently, 0.1 µm and 1 µm.)
    assert_same_spectrum(&sorted(eigenvalues(&a)), &sorted(want), 2e-4);
    // The pull stiffens both: without it the spectrum is another.
    b.levitation = None;
    let (bare, _) = b.linear(PD);
    let d = sorted(eigenvalues(&bare))
        .iter()
        .zip(sorted(eigenvalues(&a)).iter())
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    assert!(d > 1e-3, "{d}");
}

/// Steps the body with each pair's controller from its sample at each step (Δu held).
fn run(step: &mut YawStep, g: GuidanceGains, h: f64, t0: f64, t1: f64) {
    let n = ((t1 - t0) / h).round() as u64;
    for k in 0..n {
        let t = t0 + k as f64 * h;
        let du = step.control(t, g);
        step.advance(&du, t, h);
        assert!(!step.touched, "contact at {t} s");
    }
}

fn load(curve: Curve, v: f64) -> LateralLoad {
    LateralLoad {
        curve: Some(curve),
        gust: None,
        switch: None,
        speed_m_s: v,
        gravity: 9.81,
    }
}

/// An endless arc from s = 0 (no transition).
fn arc(radius: f64, cant: f64) -> Curve {
    Curve {
        entry_m: 0.0,
        length_m: 1e9,
        transition_m: 0.0,
        radius_m: radius,
        cant_rad: cant,
    }
}

#[test]
fn on_an_arc_pd_pairs_settle_at_the_force_and_moment_balance_with_the_versine() {
    let places = [-7.5, -0.5, 5.0];
    let b = body(&places, 1.9e5);
    let (r, cant, v) = (6_000.0, 0.05, 60.0);
    let c = arc(r, cant);
    let mut step = YawStep::new(b.clone(), load(c, v));
    run(&mut step, PD, 2e-4, 0.0, 12.0);
    let t = 12.0;
    let o = step.output(t);
    let ([y, psi], e) = b.steady_on_arc(PD, &c, v, 9.81).expect("a balance");
    assert!((o.offset_m - y).abs() < 1e-9, "{} vs {y}", o.offset_m);
    assert!((o.yaw_rad - psi).abs() < 1e-11, "{} vs {psi}", o.yaw_rad);
    for (q, e) in o.pairs.iter().zip(&e) {
        assert!((q.offset_m - e).abs() < 1e-9, "{} vs {e}", q.offset_m);
    }
    // The balance linearised by hand: F_p = −K e_p with K = k_i K_p/R − k_s (k_i = 4C i₀/s₀²
    // on the differential current), e_p = y + x_p ψ + x_p²/2R; Σ K e_p = M a_unc, Σ x_p e_p = 0.
    let p = pair();
    let cc = c_of(&p);
    let (s0, i0) = (p.gap_m, p.bias_current_a);
    let k = 4.0 * cc * i0 / (s0 * s0) * PD.kp / p.resistance_ohm - 4.0 * cc * i0 * i0 / s0.powi(3);
    let a_unc = v * v / r * cant.cos() - 9.81 * cant.sin();
    let (n, sx) = (3.0, places.iter().sum::<f64>());
    let sxx: f64 = places.iter().map(|x| x * x).sum();
    let sxxx: f64 = places.iter().map(|x| x * x * x).sum();
    let (b0, b1) = (b.mass_kg * a_unc / k - sxx / (2.0 * r), -sxxx / (2.0 * r));
    let det = n * sxx - sx * sx;
    let y_lin = (b0 * sxx - b1 * sx) / det;
    let psi_lin = (n * b1 - sx * b0) / det;
    assert!((y - y_lin).abs() < 0.02 * y_lin.abs(), "{y} vs {y_lin}");
    assert!(
        (psi - psi_lin).abs() < 0.02 * psi_lin.abs(),
        "{psi} vs {psi_lin}"
    );
    // The pairs disagree: the versine spreads them by millimetres, the body sits between.
    let spread = e.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - e.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(spread > 1e-3, "{e:?}");
}

#[test]
fn with_integral_action_two_pairs_sit_on_their_rails_and_the_body_between() {
    // Two pairs off-centre at −8 and +5 m: e_p = 0 at both, so y + x_p ψ = −x_p²/2R:
    // ψ = −(x₁ + x₂)/2R, y = x₁x₂/2R.
    let places = [-8.0, 5.0];
    let b = body(&places, 1.6e5);
    let g = GuidanceGains { ki: 30_000.0, ..PD };
    let (a, _) = b.linear(g);
    assert!(eigenvalues(&a).iter().all(|e| e.re < 0.0));
    let r = 9_000.0;
    let c = arc(r, 0.0);
    let mut step = YawStep::new(b.clone(), load(c, 70.0));
    run(&mut step, g, 5e-4, 0.0, 40.0);
    let o = step.output(40.0);
    let (y, psi) = (-8.0 * 5.0 / (2.0 * r), -(-8.0 + 5.0) / (2.0 * r));
    assert!((o.offset_m - y).abs() < 1e-8, "{} vs {y}", o.offset_m);
    assert!((o.yaw_rad - psi).abs() < 1e-9, "{} vs {psi}", o.yaw_rad);
    for q in &o.pairs {
        assert!(q.offset_m.abs() < 1e-8, "{}", q.offset_m);
    }
    let (got, _) = b.steady_on_arc(g, &c, 70.0, 9.81).unwrap();
    assert!((got[0] - y).abs() < 1e-12 && (got[1] - psi).abs() < 1e-12);
    // Three pairs cannot all sit on their rails: no steady state, the integrals wind up.
    let three = body(&[-8.0, 0.0, 5.0], 1.6e5);
    assert!(three.steady_on_arc(g, &c, 70.0, 9.81).is_none());
}

#[test]
fn in_a_clothoid_the_body_yaws_by_the_quasi_static_moment_balance() {
    // Two pairs at ±a in a long clothoid (κ' = 1/(R T) constant): ψ constant, the pairs'
    // forces differ by −I v² κ'/a (the frame turns under the body) and their offsets by
    // 2aψ + κ' a³/3 (the versine's cubic term): ψ = I v² κ'/(2a²K) − κ' a²/6. Two inertias,
    // one where each term leads.
    let a = 6.4;
    let (r, tl, v) = (20_000.0, 3_000.0, 100.0);
    let curve = Curve {
        entry_m: 0.0,
        length_m: 2.0 * tl + 1_000.0,
        transition_m: tl,
        radius_m: r,
        cant_rad: 0.0,
    };
    let p = pair();
    let cc = c_of(&p);
    let (s0, i0) = (p.gap_m, p.bias_current_a);
    let k = 4.0 * cc * i0 / (s0 * s0) * PD.kp / p.resistance_ohm - 4.0 * cc * i0 * i0 / s0.powi(3);
    let kappa_d = 1.0 / (r * tl);
    for inertia in [2.1e6, 5e4] {
        let b = body(&[-a, a], inertia);
        let (m, _) = b.linear(PD);
        let eig = eigenvalues(&m);
        assert!(eig.iter().all(|e| e.re < 0.0), "I = {inertia}: {eig:?}");
        let mut step = YawStep::new(b, load(curve, v));
        let t = 25.0;
        run(&mut step, PD, 2e-4, 0.0, t);
        let want = inertia * v * v * kappa_d / (2.0 * a * a * k) - kappa_d * a * a / 6.0;
        let got = step.output(t).yaw_rad;
        assert!(
            (got - want).abs() < 0.02 * want.abs(),
            "I = {inertia}: ψ {got} vs {want}"
        );
    }
}

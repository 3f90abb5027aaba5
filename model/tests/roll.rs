#![allow(clippy::unwrap_used)] // tests: panics are failures
//! The guideway body's roll (issue 29, `vehicle.magnets_lateral_m`): a body on eight magnets,
//! two per station left and right of its centre line, each magnet on its own PD controller,
//! standing on a rigid rail. Its closed loop's spectrum (the code's finite-difference Jacobian
//! of the whole nonlinear loop, 14 states) against one built here from the closed-form
//! linearisation of one magnet (MODEL.md's force law and coil equation at the operating
//! point): for identical, symmetrically placed magnets the loop splits into heave, pitch and
//! roll, each one magnet's three-state loop with the inertia it sees per magnet (M/n, J/Σa²,
//! I/Σb²), and five current patterns that move no body (each decays at −R/L₀). Inertias away
//! from their defaults and a magnet none of the scenarios has, so each mode is its own.

use emslev_model::control::Pid;
use emslev_model::irregularity::Profile;
use emslev_model::linalg::eigenvalues;
use emslev_model::params::{Params, MU0};
use emslev_model::scenario::{GuidewaySection, VehicleSection};
use emslev_model::vehicle::{StandingLoop, TrackModes, Vehicle};
use nalgebra::{Complex, DMatrix};

const G: f64 = 9.81;
const MASS: f64 = 40_000.0;
const A: [f64; 8] = [-6.0, -6.0, -2.0, -2.0, 2.0, 2.0, 6.0, 6.0];
const B: [f64; 8] = [-1.2, 1.2, -1.2, 1.2, -1.2, 1.2, -1.2, 1.2];

fn magnet() -> Params {
    Params {
        mass_kg: MASS,
        gravity_m_s2: G,
        resistance_ohm: 3.0,
        turns: 600.0,
        pole_area_m2: 0.1,
        target_gap_m: 0.012,
        beam_mass_kg: 1.0,
        beam_stiffness_n_per_m: 1.0,
        beam_damping_ratio: 0.0,
    }
}

const PID: Pid = Pid {
    kp: 10_000.0,
    kd: 16_000.0,
    ki: 0.0,
    u0: 0.0,
    limit: None,
};

/// One magnet's loop linearised at its operating point, written out from MODEL.md: state
/// (δ, δ̇, i), m δ̈ = −(∂F/∂δ δ + ∂F/∂i i) for F = C i²/δ², and the coil
/// di/dt = δ/(2C)(u − R i) − i δ̇/δ under u = u₀ + K_p (δ − δ₀) + K_d δ̇; `m` the inertia one
/// magnet sees, `load` the weight it carries.
fn one_magnet(m: f64, load: f64) -> DMatrix<f64> {
    let p = magnet();
    let c = MU0 * p.turns * p.turns * p.pole_area_m2 / 4.0;
    let d0 = p.target_gap_m;
    let i0 = d0 * (load / c).sqrt();
    let f_d = -2.0 * load / d0;
    let f_i = 2.0 * load / i0;
    let r = p.resistance_ohm;
    DMatrix::from_row_slice(
        3,
        3,
        &[
            0.0,
            1.0,
            0.0,
            -f_d / m,
            0.0,
            -f_i / m,
            d0 / (2.0 * c) * PID.kp,
            -i0 / d0 + d0 / (2.0 * c) * PID.kd,
            -d0 * r / (2.0 * c),
        ],
    )
}

fn assert_same_spectrum(got: &[Complex<f64>], want: &[Complex<f64>]) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    let mut left: Vec<Complex<f64>> = got.to_vec();
    for w in want {
        let (k, d) = left
            .iter()
            .enumerate()
            .map(|(k, x)| (k, (x - w).norm() / w.norm().max(1.0)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(d < 1e-5, "{w} not among {got:?} (nearest off by {d:e})");
        left.remove(k);
    }
}

#[test]
fn heave_pitch_and_roll_split_into_one_magnets_loops_with_the_inertia_each_sees() {
    let sa: f64 = A.iter().map(|a| a * a).sum();
    let sb: f64 = B.iter().map(|b| b * b).sum();
    let n = A.len() as f64;
    // Away from the defaults M Σa²/n, M Σb²/n: each mode with an inertia of its own.
    let pitch = 0.8 * MASS * sa / n;
    let roll = 0.55 * MASS * sb / n;
    let section = VehicleSection {
        mass_kg: MASS,
        magnets_m: A.to_vec(),
        magnets_lateral_m: Some(B.to_vec()),
        pitch_inertia_kg_m2: Some(pitch),
        roll_inertia_kg_m2: Some(roll),
        ..VehicleSection::default()
    };
    let vehicle = Vehicle::new(&section, G, 30.0);
    assert_eq!(vehicle.body_states(), 6);
    let lp = StandingLoop::new(
        vehicle,
        TrackModes::new(&GuidewaySection::default()),
        &magnet(),
        PID,
        true,
        &Profile::Flat,
    )
    .on_rigid_rail();
    assert_eq!(lp.dim(), 6 + 8);
    assert_eq!(&lp.state_names()[4..6], &["phi", "phidot"]);
    let got = lp.eigenvalues().unwrap();

    let load = MASS * G / n;
    let mut want = Vec::new();
    for m in [MASS / n, pitch / sa, roll / sb] {
        want.extend(eigenvalues(&one_magnet(m, load)));
    }
    let p = magnet();
    let c = MU0 * p.turns * p.turns * p.pole_area_m2 / 4.0;
    let l0 = 2.0 * c / p.target_gap_m;
    want.extend(std::iter::repeat_n(
        Complex::new(-p.resistance_ohm / l0, 0.0),
        5,
    ));
    assert_same_spectrum(&got, &want);
    // The three body loops differ (the test tells them apart), and all are stable here.
    assert!(want.iter().all(|z| z.re < 0.0), "{want:?}");
}

#[test]
fn a_body_standing_level_stays_level_and_its_fixed_point_has_no_roll() {
    let section = VehicleSection {
        mass_kg: MASS,
        magnets_m: A.to_vec(),
        magnets_lateral_m: Some(B.to_vec()),
        ..VehicleSection::default()
    };
    let lp = StandingLoop::new(
        Vehicle::new(&section, G, 30.0),
        TrackModes::new(&GuidewaySection::default()),
        &magnet(),
        PID,
        true,
        &Profile::Flat,
    )
    .on_rigid_rail();
    let x = lp.equilibrium().unwrap();
    assert_eq!(x[4], 0.0);
    assert_eq!(x[5], 0.0);
    let p = magnet();
    let c = MU0 * p.turns * p.turns * p.pole_area_m2 / 4.0;
    let i0 = p.target_gap_m * (MASS * G / 8.0 / c).sqrt();
    for j in 0..8 {
        assert!((x[6 + j] - i0).abs() < 1e-9 * i0, "{} vs {i0}", x[6 + j]);
    }
}

/// A pair none of the scenarios has, guiding an eighth of the body.
fn pair() -> emslev_model::guidance::GuidancePair {
    emslev_model::guidance::GuidancePair {
        turns: 300.0,
        pole_area_m2: 0.2,
        resistance_ohm: 6.0,
        gap_m: 0.014,
        bias_current_a: 25.0,
        mass_kg: MASS / 8.0,
        supply_v: None,
    }
}

fn roll_sway(height_m: f64, f_ext: f64) -> emslev_model::roll::RollSway {
    let section = VehicleSection {
        mass_kg: MASS,
        magnets_m: A.to_vec(),
        magnets_lateral_m: Some(B.to_vec()),
        ..VehicleSection::default()
    };
    let p = pair();
    // Gains inside the pair's stable range (k_s/k_i < K_p, K_d above 4C i0/s0²).
    let c = MU0 * p.turns * p.turns * p.pole_area_m2 / 4.0;
    let ki_gain = 4.0 * c * p.bias_current_a / (p.gap_m * p.gap_m);
    let gains = emslev_model::guidance::GuidanceGains {
        kp: 2.0 * p.resistance_ohm * p.bias_current_a / p.gap_m,
        kd: 2.0 * ki_gain,
        ki: 0.0,
    };
    emslev_model::roll::RollSway {
        standing: StandingLoop::new(
            Vehicle::new(&section, G, 30.0),
            TrackModes::new(&GuidewaySection::default()),
            &magnet(),
            PID,
            true,
            &Profile::Flat,
        )
        .on_rigid_rail(),
        pair: p,
        gains,
        height_m,
        pairs: 8.0,
        f_ext,
    }
}

#[test]
fn at_the_centre_of_mass_the_guidance_and_the_roll_are_apart() {
    let r = roll_sway(0.0, 0.0);
    let sp = r.spectrum().unwrap();
    assert_eq!(sp.coupling, 0.0);
    let mut want = r.standing.eigenvalues().unwrap();
    // The pair's closed loop (PD: y, ẏ, i_R, i_L) from its own linearisation.
    let line = r.pair.linear(r.gains, 0.0).unwrap();
    let g = emslev_model::analysis::Gains {
        kp: r.gains.kp,
        kd: r.gains.kd,
        ki: 0.0,
    };
    want.extend(eigenvalues(&line.closed_matrix(g)));
    assert_same_spectrum(&sp.coupled, &want);
}

#[test]
fn in_a_steady_curve_the_guidance_force_rolls_the_body_by_the_static_balance() {
    // 3 kN outward on the pair's share, the pair 0.6 m above the centre of mass.
    let (h, f) = (0.6, 3000.0);
    let r = roll_sway(h, f);
    let (v, l) = r.equilibrium().unwrap();
    // At rest the pair carries −f; 8 such pairs at h roll the body until the magnets'
    // static stiffness answers: k_s = 2F₀ (K_p/(R i₀) − 1/δ₀) per magnet (di/dt = 0 ⇒
    // i = u/R under u = u₀ + K_p (δ − δ₀)), Σ b_j² k_s φ = h · 8 · (−f).
    let p = magnet();
    let c = MU0 * p.turns * p.turns * p.pole_area_m2 / 4.0;
    let f0 = MASS * G / 8.0;
    let i0 = p.target_gap_m * (f0 / c).sqrt();
    let ks = 2.0 * f0 * (PID.kp / (p.resistance_ohm * i0) - 1.0 / p.target_gap_m);
    let sb: f64 = B.iter().map(|b| b * b).sum();
    let want = h * 8.0 * -f / (sb * ks);
    let phi = v[emslev_model::vehicle::ROLL];
    // (The balance is linear; the magnets' force law makes the rest a part in 10⁴.)
    assert!((phi - want).abs() < 2e-3 * want.abs(), "{phi} vs {want}");
    // The pair's own offset from its rails is its PD steady state under f alone.
    let alone = r.pair.steady_state(r.gains, f).unwrap();
    let seen = l[emslev_model::guidance::Y] + h * phi;
    assert!(
        (seen - alone[emslev_model::guidance::Y]).abs() < 1e-9,
        "{seen} vs {alone:?}"
    );
    // Now coupled: the spectrum is not the two loops' any more, and it is stable here.
    let sp = r.spectrum().unwrap();
    assert!(sp.coupling > 1e-3, "{}", sp.coupling);
    assert!(sp.coupled.iter().all(|z| z.re < 0.0), "{:?}", sp.coupled);
}

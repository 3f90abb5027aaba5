//! Heave and sway on one body (issue 29's coupled-spectrum check): the coupled loop's
//! eigenvalues reduce to the separate vertical and lateral loops when the coupling terms are
//! zero — on straight track (y = 0, where the offset magnet's lift and pull have no first-order
//! cross terms) and with the coupling switched off (poles so wide that the offset costs
//! nothing) — against the loops' own analyses: the levitation Model's exact Jacobian and the
//! guidance pair's linear loop. In a curve the coupling blocks are there and move the spectrum.
//! A magnet, a pair and gains none of the scenarios has.

use emslev_model::analysis::{eigenvalues, Complex, Gains};
use emslev_model::control::{ErrorSignal, Pid};
use emslev_model::coupled::CoupledLoop;
use emslev_model::guidance::{curve_force_n, GuidanceGains, GuidancePair};
use emslev_model::model::Model;
use emslev_model::params::Params;
use emslev_model::scenario::ModelKind;
use emslev_model::Feedback;
use nalgebra::DMatrix;

fn heave() -> Model {
    let p = Params {
        mass_kg: 3_900.0,
        gravity_m_s2: 9.80665,
        resistance_ohm: 5.8,
        turns: 640.0,
        pole_area_m2: 0.17,
        target_gap_m: 0.0125,
        beam_mass_kg: 950.0,
        beam_stiffness_n_per_m: 4.5e7,
        beam_damping_ratio: 0.025,
    };
    let i0 = p.eq_current_a();
    Model {
        params: p,
        kind: ModelKind::Rigid,
        force_switch: false,
        pid: Pid {
            // Stable: K_p > R i₀/δ₀ ≈ 7 670 V/m, K_d well above (2C/δ₀) K_p / R ≈ 0.6 K_p.
            kp: 20_000.0,
            kd: 25_000.0,
            ki: 0.0,
            u0: p.resistance_ohm * i0,
            limit: None,
        },
        signal: ErrorSignal {
            feedback: Feedback::Gap,
            target_gap_m: p.target_gap_m,
            target_position_m: 0.0,
        },
        fixed_current_a: i0,
    }
}

fn body(f_ext: f64, pole_width_m: f64) -> CoupledLoop {
    CoupledLoop {
        heave: heave(),
        pair: GuidancePair {
            turns: 250.0,
            pole_area_m2: 0.06,
            resistance_ohm: 1.7,
            gap_m: 0.02,
            bias_current_a: 55.0,
            mass_kg: 1_050.0,
            supply_v: None,
        },
        gains: GuidanceGains {
            kp: 9_000.0,
            kd: 1_500.0,
            ki: 40_000.0,
        },
        pole_width_m,
        share: 0.25,
        f_ext,
    }
}

/// Sorted, then matched one to one within `tol` (relative to the largest magnitude).
fn same_spectrum(a: &[Complex<f64>], b: &[Complex<f64>], tol: f64) -> bool {
    let key = |c: &Complex<f64>| (c.re, c.im);
    let mut a: Vec<_> = a.iter().map(key).collect();
    let mut b: Vec<_> = b.iter().map(key).collect();
    if a.len() != b.len() {
        return false;
    }
    a.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
    b.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
    let scale = a.iter().map(|c| c.0.hypot(c.1)).fold(1.0, f64::max);
    a.iter()
        .zip(&b)
        .all(|(x, y)| (x.0 - y.0).hypot(x.1 - y.1) <= tol * scale)
}

fn restricted(a: &nalgebra::SMatrix<f64, 6, 6>, idx: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(idx.len(), idx.len(), |i, j| a[(idx[i], idx[j])])
}

#[test]
fn without_coupling_terms_the_spectrum_is_the_two_loops() {
    let m = heave();
    let heave_alone = eigenvalues(&restricted(&m.jacobian(&m.equilibrium()), &m.active()));
    let f_curve = curve_force_n(1_050.0, 90.0, 2_500.0, 0.02, 9.80665);
    let g = GuidanceGains {
        kp: 9_000.0,
        kd: 1_500.0,
        ki: 40_000.0,
    };
    let gains = Gains {
        kp: g.kp,
        kd: g.kd,
        ki: g.ki,
    };
    // Coupling off (poles a kilometre wide): heave and the bare pair, even in the curve.
    for f in [0.0, f_curve] {
        let c = body(f, 1e3);
        let sp = c.spectrum().expect("an equilibrium");
        let lateral_alone = eigenvalues(&c.pair.linear(g, f).unwrap().closed_matrix(gains));
        let mut union = heave_alone.clone();
        union.extend(lateral_alone.iter().copied());
        assert!(sp.coupling < 1e-6, "{f}: {}", sp.coupling);
        assert!(
            same_spectrum(&sp.coupled, &union, 1e-5),
            "{f}: {:?} vs {union:?}",
            sp.coupled
        );
    }
    // Straight track, coupling on: y = 0, the coupling blocks vanish; the heave loop is the
    // Model's, the lateral loop the pair's with the levitation magnets' stiffness added.
    let c = body(0.0, 0.05);
    let sp = c.spectrum().unwrap();
    assert!(sp.x[3].abs() < 1e-12, "y = {}", sp.x[3]);
    assert!(sp.coupling < 1e-6, "{}", sp.coupling);
    let mut union = sp.heave.clone();
    union.extend(sp.lateral.iter().copied());
    assert!(same_spectrum(&sp.coupled, &union, 1e-6));
    assert!(same_spectrum(&sp.heave, &heave_alone, 1e-5));
    // The lateral block: the pair's loop with ẏ's row gaining −k_lev/m, k_lev = share · m g ·
    // π/(2w) (the offset magnet's small-offset stiffness, written out here).
    let mut lat = c.pair.linear(g, 0.0).unwrap().closed_matrix(gains);
    let k_lev = 0.25 * 3_900.0 * 9.80665 * std::f64::consts::PI / (2.0 * 0.05);
    lat[(1, 0)] -= k_lev / 1_050.0;
    assert!(same_spectrum(&sp.lateral, &eigenvalues(&lat), 1e-5));
}

#[test]
fn in_a_curve_the_offset_couples_heave_and_sway() {
    let f = curve_force_n(1_050.0, 90.0, 2_500.0, 0.02, 9.80665);
    let c = body(f, 0.05);
    let sp = c.spectrum().unwrap();
    // With K_i ≠ 0 the guidance integrator brings the offset back to 0 (the pair carries the
    // curve's force alone) and the loops decouple again; with PD the body sits off centre and
    // they couple.
    let mut pd = c.clone();
    pd.gains.ki = 0.0;
    let sp_pd = pd.spectrum().unwrap();
    let y = sp_pd.x[3];
    assert!(y.abs() > 1e-4, "y = {y}");
    assert!(sp_pd.coupling > 1e-4, "{}", sp_pd.coupling);
    let mut union = sp_pd.heave.clone();
    union.extend(sp_pd.lateral.iter().copied());
    assert!(!same_spectrum(&sp_pd.coupled, &union, 1e-6));
    // Both still stable at these gains; the PID loop sits at y = 0 and decouples.
    assert!(sp.x[3].abs() < 1e-12);
    assert!(sp_pd.coupled.iter().all(|e| e.re < 0.0));
}

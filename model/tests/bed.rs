#![allow(clippy::unwrap_used)] // tests: panics are failures
//! The beam on a Kelvin bed (issue 30, part 2) against references the code does not use: the
//! critical speed as the least phase velocity of free waves, the undamped steady state in
//! closed form (L. Frýba, Vibration of Solids and Structures under Moving Loads, ch. on the
//! infinite beam on an elastic foundation; Hetényi's static line at v = 0), and the damped one
//! as its Fourier integral evaluated by quadrature here.

use emslev_model::guideway::bed::{Bed, Steady};
use std::f64::consts::PI;

fn bed(c: f64) -> Bed {
    // Another section than the thesis's, on a soft bed.
    Bed {
        ei: 2.95e10,
        mass_per_m: 1137.0,
        stiffness_n_m2: 3.0e7,
        damping_n_s_m2: c,
    }
}

/// Free waves e^{i(κx − ωt)} travel at ω/κ = √((EIκ⁴ + k)/(m'κ²)); the slowest is v_cr.
#[test]
fn the_critical_speed_is_the_least_phase_velocity() {
    let b = bed(0.0);
    let phase = |kappa: f64| {
        ((b.ei * kappa.powi(4) + b.stiffness_n_m2) / (b.mass_per_m * kappa * kappa)).sqrt()
    };
    let least = (1..200_000)
        .map(|i| phase(i as f64 * 1e-5))
        .fold(f64::INFINITY, f64::min);
    assert!(
        (b.critical_speed_m_s() / least - 1.0).abs() < 1e-8,
        "{} vs {least}",
        b.critical_speed_m_s()
    );
    // Hetényi: w₀ = Pβ/(2k) with β = (k/4EI)^¼.
    let beta = (3.0e7 / (4.0 * 2.95e10f64)).powf(0.25);
    assert!((b.static_deflection_m(1e5) - 1e5 * beta / 6.0e7).abs() < 1e-18);
}

/// Undamped below v_cr: w/w₀ = e^{−a|ξ|}(cos bξ + (a/b) sin b|ξ|)/a, a = √(1−α²), b = √(1+α²);
/// the largest deflection is under the force, 1/√(1−α²).
#[test]
fn undamped_below_the_critical_speed_is_the_closed_form() {
    for alpha in [0.0, 0.3, 0.7, 0.95] {
        let s = Steady::new(alpha, 0.0, 1.0).unwrap();
        let (a, b) = (
            (1.0f64 - alpha * alpha).sqrt(),
            (1.0f64 + alpha * alpha).sqrt(),
        );
        for xi in [-4.0f64, -1.3, -0.2, 0.0, 0.4, 1.0, 2.2, 6.0] {
            let want = (-a * xi.abs()).exp() * ((b * xi).cos() + a / b * (b * xi.abs()).sin()) / a;
            assert!(
                (s.deflection(xi) - want).abs() < 1e-10,
                "α {alpha} ξ {xi}: {} vs {want}",
                s.deflection(xi)
            );
        }
        let (peak, at) = s.peak();
        assert!(
            (peak - 1.0 / a).abs() < 1e-9 && at.abs() < 1e-4,
            "α {alpha}: {peak} at {at}"
        );
    }
    assert!(Steady::new(1.0, 0.0, 1.0).is_none() && Steady::new(1.4, 0.0, 1.0).is_none());
}

/// w/w₀ = (4/π) ∫ e^{iηξ} / (η⁴ − 4α²η² − 8iζαη + 4) dη (the moving frame's Fourier transform
/// of EI w'''' + m'v²w'' − cvw' + kw = Pδ), by Simpson's rule on [−60, 60] every 2·10⁻⁴ (and its tail) — the
/// residues the code sums, taken by another road; below, at and above v_cr.
#[test]
fn damped_steady_states_match_their_fourier_integral() {
    let n = 600_000;
    let h = 120.0 / n as f64;
    for (alpha, zeta) in [
        (0.5, 0.05),
        (0.9, 0.1),
        (1.0, 0.05),
        (1.0, 0.3),
        (1.3, 0.1),
        (2.0, 0.2),
    ] {
        let s = Steady::new(alpha, zeta, 1.0).unwrap();
        for xi in [-3.0f64, -0.8, 0.0, 0.5, 2.0] {
            let mut acc = 0.0;
            for j in 0..=n {
                let eta = -60.0 + j as f64 * h;
                let (dr, di) = (
                    eta.powi(4) - 4.0 * alpha * alpha * eta * eta + 4.0,
                    -8.0 * zeta * alpha * eta,
                );
                let (c, sn) = ((eta * xi).cos(), (eta * xi).sin());
                // Re(e^{iηξ}/(dr + i di)).
                let re = (c * dr + sn * di) / (dr * dr + di * di);
                let w = if j == 0 || j == n {
                    1.0
                } else if j % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                acc += w * re;
            }
            // Beyond ±60 the integrand is cos(ηξ)/η⁴ to O(η⁻⁶): its tail is (8/π)/(3·60³) at
            // ξ = 0 (added), at most that elsewhere (allowed).
            let tail = 8.0 / PI / (3.0 * 60f64.powi(3));
            let quad = 4.0 / PI * acc * h / 3.0 + if xi == 0.0 { tail } else { 0.0 };
            assert!(
                (s.deflection(xi) - quad).abs() < 1e-7 + tail,
                "α {alpha} ζ {zeta} ξ {xi}: {} vs {quad}",
                s.deflection(xi)
            );
        }
    }
}

/// Damping lowers the peak at the critical speed and moves it behind the force; at v_cr the
/// amplification grows as ζ falls (about 1/√(2ζ)·… unbounded as ζ → 0).
#[test]
fn damping_bounds_the_critical_amplification() {
    let peaks: Vec<(f64, f64)> = [0.4, 0.2, 0.1, 0.05, 0.02]
        .iter()
        .map(|&z| Steady::new(1.0, z, 1.0).unwrap().peak())
        .collect();
    for w in peaks.windows(2) {
        assert!(w[1].0 > w[0].0, "{peaks:?}");
    }
    assert!(
        peaks.iter().all(|p| p.1 < 0.0),
        "behind the force: {peaks:?}"
    );
    assert!(peaks[4].0 > 3.0, "{peaks:?}");
}

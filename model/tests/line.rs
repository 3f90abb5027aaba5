#![allow(clippy::unwrap_used)] // tests: panics are failures
//! The moving window of an infinite line (issue 30, parts 2 and 3 in the time domain) against
//! references it does not use: a constant force crossing a beam on a Kelvin bed settles to the
//! steady state of the moving frame (model/tests/bed.rs checks that against its Fourier
//! integral by quadrature), and the window's truncation error falls as it grows.

use emslev_model::guideway::bed::Bed;
use emslev_model::guideway::line::{Line, LineTrack, Window};
use emslev_model::guideway::TubeGeometry;

fn thesis_bed(zeta: f64) -> (Line, Bed) {
    let s = TubeGeometry::thesis().section();
    let k = 1.0e7;
    let c = 2.0 * zeta * (k * s.mass_per_m_kg).sqrt();
    (
        Line {
            ei: s.bending_stiffness_n_m2,
            mass_per_m: s.mass_per_m_kg,
            supports: None,
            bed: Some((k, c)),
            beam_damping: (0.0, 0.0),
        },
        Bed {
            ei: s.bending_stiffness_n_m2,
            mass_per_m: s.mass_per_m_kg,
            stiffness_n_m2: k,
            damping_n_s_m2: c,
        },
    )
}

/// A force of 1e5 N from x = 0 at `alpha` × v_cr for `metres`; the deflection at the given
/// places relative to the force, over the static deflection w₀.
fn crossing(
    line: Line,
    bed: &Bed,
    window: Window,
    alpha: f64,
    metres: f64,
    at: &[f64],
) -> Vec<f64> {
    let v = alpha * bed.critical_speed_m_s();
    let h = 5e-5;
    let mut t = LineTrack::new(line, window, h, 0.0).unwrap();
    t.settle(&[(0.0, 1e5)]).unwrap();
    let steps = (metres / (v * h)).ceil() as u64;
    for k in 0..steps {
        let x = v * h * k as f64;
        t.follow(x);
        t.advance(&[(x, 1e5)]);
    }
    let x = v * h * steps as f64;
    let w0 = bed.static_deflection_m(1e5);
    at.iter().map(|s| t.deflection(x + s).0 / w0).collect()
}

fn window(reach: f64) -> Window {
    Window {
        element_m: 1.0,
        ahead_m: reach,
        behind_m: reach,
        absorbing_m: 0.4 * reach,
        absorbing_n_s_m2: 4.0e5,
    }
}

#[test]
fn a_force_crossing_a_bed_settles_to_the_moving_frame_steady_state() {
    let at = [-30.0, -15.0, -5.0, 0.0, 5.0, 15.0];
    for (zeta, alpha) in [(0.1, 0.5), (0.1, 0.9), (0.2, 1.3)] {
        let (line, bed) = thesis_bed(zeta);
        let st = bed.steady(alpha * bed.critical_speed_m_s()).unwrap();
        let got = crossing(line, &bed, window(200.0), alpha, 600.0, &at);
        for (s, g) in at.iter().zip(&got) {
            let want = st.deflection(*s);
            assert!(
                (g - want).abs() < 0.01,
                "ζ {zeta} α {alpha} s {s}: {g} vs {want}"
            );
        }
    }
}

#[test]
fn the_truncation_error_falls_as_the_window_grows() {
    // Near the critical speed the wake is long: a short window clamps it off (measured: 0.045
    // of w₀ at 60 m either side, 0.0082 at 240 m).
    let (line, bed) = thesis_bed(0.1);
    let alpha = 0.9;
    let st = bed.steady(alpha * bed.critical_speed_m_s()).unwrap();
    let at = [-40.0, -20.0, -10.0, 0.0, 10.0];
    let err = |reach: f64| {
        let got = crossing(line, &bed, window(reach), alpha, 600.0, &at);
        at.iter()
            .zip(&got)
            .map(|(s, g)| (g - st.deflection(*s)).abs())
            .fold(0.0, f64::max)
    };
    let (short, long) = (err(60.0), err(240.0));
    assert!(
        long < 0.01 && short > 2.0 * long,
        "60 m: {short}, 240 m: {long}"
    );
}

#[test]
fn a_shifting_window_keeps_the_line_at_rest_and_the_static_line_still() {
    // The window follows a standing force back and forth: it stays in Hetényi's static line.
    let (line, bed) = thesis_bed(0.05);
    let mut t = LineTrack::new(line, window(150.0), 1e-4, 0.0).unwrap();
    t.settle(&[(0.0, 1e5)]).unwrap();
    let w0 = bed.static_deflection_m(1e5);
    for k in 0..400u64 {
        t.follow(if (k / 10) % 2 == 0 { 0.0 } else { 1.5 });
        t.advance(&[(0.0, 1e5)]);
    }
    assert!(
        (t.deflection(0.0).0 / w0 - 1.0).abs() < 1e-6,
        "{}",
        t.deflection(0.0).0 / w0
    );
    assert!(t.shifts >= 39);
}

#![allow(clippy::unwrap_used)] // tests: panics are failures
//! The line on periodic supports (issue 30, part 3) against references the code does not use:
//! Mead's band edges on rigid supports (D. J. Mead, "Free wave propagation in periodically
//! supported, infinite beams", JSV 11 (1970) 181–197: the n-th pass band runs from the span's
//! n-th simply supported to its n-th clamped–clamped frequency; the clamped–clamped roots of
//! cos ε cosh ε = 1 as tabulated by Blevins, Formulas for Natural Frequency and Mode Shape,
//! table 8-1: 4.73004074, 7.85320462, 10.9956078), a finite line's modes clustering into those
//! bands, a finite-element ring of N spans (written here: Hermite elements, consistent mass)
//! whose modes are the Bloch waves at μ = 2πj/N, the uniform mode on pillars
//! ω² = k/(m'L), and the dense soft pillars' limit: a beam on a bed k/L, whose critical speed is
//! (4kEI/m'²)^¼.

use emslev_model::guideway::periodic::{PeriodicLine, Support};
use emslev_model::guideway::{continuous_modes, TubeGeometry};
use nalgebra::{DMatrix, SymmetricEigen};
use std::f64::consts::{PI, TAU};

fn thesis(span_m: f64, support: Support) -> PeriodicLine {
    let s = TubeGeometry::thesis().section();
    PeriodicLine {
        ei: s.bending_stiffness_n_m2,
        mass_per_m: s.mass_per_m_kg,
        span_m,
        support,
    }
}

fn pillars(k: f64) -> Support {
    Support::Pillar {
        stiffness_n_m: k,
        damping_n_s_m: 0.0,
    }
}

#[test]
fn rigid_supports_pass_bands_run_from_simply_supported_to_clamped() {
    // Another section than the thesis's: the edges in ε = βL do not depend on it.
    let line = PeriodicLine {
        ei: 4.1e9,
        mass_per_m: 850.0,
        span_m: 17.5,
        support: Support::Rigid,
    };
    let cc = [4.730_040_74, 7.853_204_62, 10.995_607_8];
    let bands = line.bands(line.omega(11.5));
    assert_eq!(bands.len(), 3, "{bands:?}");
    for (n, b) in bands.iter().enumerate() {
        let (lo, hi) = (line.eps(b.lo_rad_s), line.eps(b.hi_rad_s));
        assert!(
            (lo - (n + 1) as f64 * PI).abs() < 1e-8,
            "band {n}: lo ε {lo}"
        );
        assert!(
            (hi - cc[n]).abs() < 1e-7,
            "band {n}: hi ε {hi} vs {}",
            cc[n]
        );
    }
    // The simply supported edge in Hz is the span's f_n = (n²π/2L²)√(EI/m').
    let f1 = PI / (2.0 * 17.5f64.powi(2)) * (4.1e9f64 / 850.0).sqrt();
    assert!((bands[0].lo_hz() / f1 - 1.0).abs() < 1e-8);
}

#[test]
fn a_finite_continuous_line_clusters_its_modes_into_the_bands() {
    let line = thesis(30.0, Support::Rigid);
    let s = TubeGeometry::thesis().section();
    let spans = 10;
    let modes = continuous_modes(spans, 30.0, s.bending_stiffness_n_m2, s.mass_per_m_kg, 30);
    let bands = line.bands(line.omega(11.5));
    let mut per_band = [0usize; 3];
    for m in &modes {
        let w = m.omega_rad_s;
        let b = PeriodicLine::band_of(&bands, w * (1.0 - 1e-9))
            .or_else(|| PeriodicLine::band_of(&bands, w * (1.0 + 1e-9)))
            .unwrap_or_else(|| panic!("mode at {} Hz outside every band {bands:?}", w / TAU));
        per_band[b] += 1;
    }
    assert_eq!(
        per_band, [spans; 3],
        "a line of k spans has k modes per band"
    );
}

/// A ring of `spans` spans of `per_span` Hermite elements each, pillars of stiffness `k` at
/// the supports (`None`: rigid, w = 0 there); its natural frequencies below `max`  [rad/s].
fn fe_ring(
    line: &PeriodicLine,
    spans: usize,
    per_span: usize,
    k: Option<f64>,
    max: f64,
) -> Vec<f64> {
    let nodes = spans * per_span;
    let n = 2 * nodes;
    let h = line.span_m / per_span as f64;
    let (ei, m) = (line.ei, line.mass_per_m);
    let ke = [
        [12.0, 6.0 * h, -12.0, 6.0 * h],
        [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
        [-12.0, -6.0 * h, 12.0, -6.0 * h],
        [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
    ];
    let me = [
        [156.0, 22.0 * h, 54.0, -13.0 * h],
        [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
        [54.0, 13.0 * h, 156.0, -22.0 * h],
        [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
    ];
    let mut kk = DMatrix::<f64>::zeros(n, n);
    let mut mm = DMatrix::<f64>::zeros(n, n);
    for e in 0..nodes {
        let dofs = [2 * e, 2 * e + 1, (2 * e + 2) % n, (2 * e + 3) % n];
        for a in 0..4 {
            for b in 0..4 {
                kk[(dofs[a], dofs[b])] += ei / h.powi(3) * ke[a][b];
                mm[(dofs[a], dofs[b])] += m * h / 420.0 * me[a][b];
            }
        }
    }
    let keep: Vec<usize> = (0..n)
        .filter(|&d| k.is_some() || !(d % 2 == 0 && (d / 2) % per_span == 0))
        .collect();
    if let Some(k) = k {
        for s in 0..spans {
            kk[(2 * s * per_span, 2 * s * per_span)] += k;
        }
    }
    let kk = kk.select_rows(&keep).select_columns(&keep);
    let mm = mm.select_rows(&keep).select_columns(&keep);
    let l = mm.cholesky().unwrap().l();
    let li = l.clone().try_inverse().unwrap();
    let a = &li * kk * li.transpose();
    let a = 0.5 * (&a + a.transpose());
    let mut w: Vec<f64> = SymmetricEigen::new(a)
        .eigenvalues
        .iter()
        .map(|x| x.max(0.0).sqrt())
        .filter(|&w| w < max)
        .collect();
    w.sort_by(f64::total_cmp);
    w
}

fn bloch_ring(line: &PeriodicLine, spans: usize, max: f64) -> Vec<f64> {
    let mut w: Vec<f64> = (0..spans)
        .flat_map(|j| line.frequencies_at(TAU * j as f64 / spans as f64, max))
        .collect();
    w.sort_by(f64::total_cmp);
    w
}

/// Sorted lists agree to `tol` (relative), with the same count.
fn agree(fe: &[f64], bloch: &[f64], tol: f64) -> f64 {
    assert_eq!(fe.len(), bloch.len(), "FE {fe:?}\nBloch {bloch:?}");
    let worst = fe
        .iter()
        .zip(bloch)
        .map(|(a, b)| (a / b - 1.0).abs())
        .fold(0.0, f64::max);
    assert!(worst < tol, "worst relative difference {worst:e}");
    worst
}

#[test]
fn a_finite_element_ring_vibrates_at_the_bloch_waves() {
    let spans = 8;
    for support in [Support::Rigid, pillars(4.0e8), pillars(3.0e7)] {
        let line = thesis(25.0, support);
        let bands = line.bands(line.omega(12.0));
        // Stop below the gap after the second band.
        let max = 0.5 * (bands[1].hi_rad_s + bands[2].lo_rad_s);
        let k = match support {
            Support::Rigid => None,
            Support::Pillar { stiffness_n_m, .. } => Some(stiffness_n_m),
        };
        let bloch = bloch_ring(&line, spans, max);
        // The FE error falls as h⁴: 12 → 24 elements a span cut it 16-fold (1.3e-4 → 7.9e-6
        // measured on rigid supports).
        let coarse = agree(&fe_ring(&line, spans, 12, k, max), &bloch, 3e-4);
        let fine = agree(&fe_ring(&line, spans, 24, k, max), &bloch, 2e-5);
        assert!(fine < coarse / 8.0, "{support:?}: {coarse:e} → {fine:e}");
        assert!(
            bloch.len() >= 2 * spans,
            "{support:?}: {} modes",
            bloch.len()
        );
    }
}

#[test]
fn soft_pillars_start_the_first_band_with_the_line_moving_as_one() {
    // μ = 0: the line bounces on its pillars. For a stiff line (kL³/EI → 0) that is the rigid
    // bounce ω² = k/(m'L); bending between the pillars lowers it (first order in kL³/EI). The
    // first band opens there or a little below, where two complex waves turn into two
    // propagating ones (the FE ring test sees both).
    let mut last = f64::INFINITY;
    for k in [1.0e8, 1.0e6, 1.0e4, 1.0e3] {
        let line = thesis(30.0, pillars(k));
        let w0 = (k / (line.mass_per_m * 30.0)).sqrt();
        let at0 = line.frequencies_at(0.0, 1.5 * w0);
        let bands = line.bands(1.5 * w0);
        let b = bands[0];
        assert!(
            b.lo_rad_s <= at0[0] && at0[0] <= b.hi_rad_s && b.lo_rad_s > 0.99 * at0[0],
            "k {k}: {bands:?} vs {at0:?}"
        );
        let gap = 1.0 - at0[0] / w0;
        let kl3 = k * 30f64.powi(3) / line.ei;
        assert!(gap > 0.0 && gap < last, "k {k}: {gap}");
        // The first-order coefficient: 1 − ω/ω₀ ≈ kL³/(1440 EI) (a half-span clamped–guided
        // beam under its own inertia, worked out by hand in docs/GUIDEWAY-MODEL.md).
        if kl3 < 1e-2 {
            assert!(
                (gap / (kl3 / 1440.0) - 1.0).abs() < 0.02,
                "k {k}: gap {gap}, kL³/EI {kl3}"
            );
        }
        last = gap;
    }
}

#[test]
fn dense_soft_pillars_are_a_bed_with_its_critical_speed() {
    // Pillars 1 m apart of 1e7 N/m: a bed of 1e7 N/m², v_cr = (4kEI/m'²)^¼ = 936.6 m/s.
    let line = thesis(1.0, pillars(1.0e7));
    let bed = (4.0 * 1.0e7 * line.ei / line.mass_per_m.powi(2)).powf(0.25);
    let crit = line.critical_speeds(line.omega(2.0), 0);
    let slowest = crit
        .iter()
        .filter(|c| c.harmonic == 0)
        .map(|c| c.speed_m_s)
        .fold(f64::INFINITY, f64::min);
    assert!(
        (slowest / bed - 1.0).abs() < 2e-3,
        "{slowest} vs {bed}: {crit:?}"
    );
}

#[test]
fn critical_speeds_are_where_group_and_phase_velocity_meet() {
    for support in [Support::Rigid, pillars(3.0e8)] {
        let line = thesis(30.0, support);
        let crit = line.critical_speeds(line.omega(8.0), 2);
        assert!(!crit.is_empty(), "{support:?}");
        for c in &crit {
            // Group velocity L dω/dμ by a central difference on the dispersion, at the branch.
            let w = c.frequency_hz * TAU;
            let d = 1e-5 * w;
            let mu_of = |w: f64| {
                line.propagation(w)
                    .iter()
                    .map(|m| m.re)
                    .min_by(|a, b| (a - c.mu).abs().total_cmp(&(b - c.mu).abs()))
                    .unwrap()
            };
            let dmu = (mu_of(w + d) - mu_of(w - d)) * c.sign as f64;
            let group = line.span_m * 2.0 * d / dmu;
            assert!(
                (group / c.speed_m_s - 1.0).abs() < 1e-4,
                "{support:?} {c:?}: group {group}"
            );
        }
    }
}

#[test]
fn damped_pillars_attenuate_the_waves_of_the_pass_bands() {
    let undamped = thesis(30.0, pillars(3.0e8));
    let bands = undamped.bands(undamped.omega(8.0));
    let mid = 0.5 * (bands[0].lo_rad_s + bands[0].hi_rad_s);
    let least = |l: &PeriodicLine| {
        l.propagation(mid)
            .iter()
            .map(|m| m.im)
            .fold(f64::INFINITY, f64::min)
    };
    assert!(least(&undamped) < 1e-9);
    // Light damping attenuates in proportion to it.
    let mut prev = 0.0;
    for c in [1e3, 2e3, 4e3] {
        let l = thesis(
            30.0,
            Support::Pillar {
                stiffness_n_m: 3.0e8,
                damping_n_s_m: c,
            },
        );
        let a = least(&l);
        assert!(a > 0.0, "c {c}");
        if prev > 0.0 {
            assert!(
                (a / prev - 2.0).abs() < 0.02,
                "c {c}: attenuation {a} after {prev}"
            );
        }
        prev = a;
    }
}

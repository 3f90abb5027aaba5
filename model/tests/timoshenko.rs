#![allow(clippy::unwrap_used)] // tests: panics are failures
//! Timoshenko spans against references the code does not use: Cowper's shear coefficients,
//! the Euler–Bernoulli limit, the first-order shear and rotary-inertia correction, and a
//! finite-element model of the same continuous beam (Friedman & Kosmatka's exact two-node
//! element, lumped masses, two meshes extrapolated).

use emslev_model::guideway::timoshenko::{
    continuous_modes, simply_supported_modes, simply_supported_omegas,
    solid_circle_shear_coefficient, span_where_shear_matters, thin_tube_shear_coefficient, Shear,
};
use emslev_model::guideway::{continuous_modes as eb_modes, simply_supported_omega, TubeGeometry};
use nalgebra::{DMatrix, SymmetricEigen};
use std::f64::consts::PI;

/// A beam of another section than the thesis's: a solid steel bar 0.6 m across.
fn bar() -> (f64, f64, Shear) {
    let (e, rho, nu, d) = (200e9, 7850.0, 0.29, 0.6);
    let a = PI * d * d / 4.0;
    let i = PI * d.powi(4) / 64.0;
    let g = e / (2.0 * (1.0 + nu));
    (
        e * i,
        rho * a,
        Shear {
            shear_stiffness_n: solid_circle_shear_coefficient(nu) * g * a,
            rotary_inertia_kg_m: rho * i,
        },
    )
}

fn tube() -> (f64, f64, Shear) {
    let g = TubeGeometry::thesis();
    let s = g.section();
    (
        s.bending_stiffness_n_m2,
        s.mass_per_m_kg,
        Shear {
            shear_stiffness_n: thin_tube_shear_coefficient(0.3) * g.youngs_modulus_pa / 2.6
                * s.tube_area_m2,
            rotary_inertia_kg_m: g.density_kg_m3 * s.inertia_m4,
        },
    )
}

/// Cowper 1966, Table 1, evaluated at ν = 0.3: thin-walled round tube 0.530, solid circle 0.886.
#[test]
fn cowpers_coefficients() {
    assert!((thin_tube_shear_coefficient(0.3) - 0.5306).abs() < 1e-4);
    assert!((solid_circle_shear_coefficient(0.3) - 0.8864).abs() < 1e-4);
    // ν = 0: 1/2 and 6/7.
    assert!((thin_tube_shear_coefficient(0.0) - 0.5).abs() < 1e-15);
    assert!((solid_circle_shear_coefficient(0.0) - 6.0 / 7.0).abs() < 1e-15);
}

/// A slender beam (S and ρI scaled away) is the Euler–Bernoulli beam, simply supported and
/// continuous over three spans.
#[test]
fn the_slender_limit_is_euler_bernoulli() {
    let (ei, m, sh) = tube();
    let stiff = Shear {
        shear_stiffness_n: sh.shear_stiffness_n * 1e8,
        rotary_inertia_kg_m: sh.rotary_inertia_kg_m * 1e-8,
    };
    for n in 1..=6 {
        let w = simply_supported_omegas(n, 30.0, ei, m, &stiff)[0];
        let eb = simply_supported_omega(n, 30.0, ei, m);
        assert!((w / eb - 1.0).abs() < 1e-6, "n {n}: {w} vs {eb}");
    }
    let t = continuous_modes(3, 30.0, ei, m, &stiff, 6);
    let e = eb_modes(3, 30.0, ei, m, 6);
    for (a, b) in t.iter().zip(&e) {
        assert!((a.omega_rad_s / b.omega_rad_s - 1.0).abs() < 1e-6);
        for x in [7.0, 31.0, 77.0] {
            assert!((a.shape(x) - b.shape(x)).abs() < 1e-4, "{x}");
        }
    }
}

/// For a slender span ω_T/ω_EB ≈ 1 − ½ (nπr/L)² (1 + E/(κG)), r² = I/A (Timoshenko's
/// first-order correction, e.g. Timoshenko, Young & Weaver, Vibration Problems in
/// Engineering, §5.12).
#[test]
fn the_first_order_correction() {
    let (ei, m, sh) = bar();
    let r2 = sh.rotary_inertia_kg_m / m;
    let e_over_kg = ei / sh.rotary_inertia_kg_m * m / sh.shear_stiffness_n;
    for (n, l) in [(1, 40.0), (2, 60.0), (3, 120.0)] {
        let eps = (n as f64 * PI).powi(2) * r2 / (l * l);
        let want = 1.0 - 0.5 * eps * (1.0 + e_over_kg);
        let got =
            simply_supported_omegas(n, l, ei, m, &sh)[0] / simply_supported_omega(n, l, ei, m);
        // The neglected terms are O(eps²).
        assert!(
            (got - want).abs() < 3.0 * eps * eps * (1.0 + e_over_kg).powi(2),
            "n {n}: {got} vs {want}"
        );
        assert!(got < 1.0);
    }
}

/// The lengths below which shear matters: at that span the first mode is exactly 1 % (5 %) low.
#[test]
fn the_span_where_shear_matters() {
    let (ei, m, sh) = tube();
    for f in [0.01, 0.05] {
        let l = span_where_shear_matters(ei, m, &sh, f).unwrap();
        let r = simply_supported_omegas(1, l, ei, m, &sh)[0] / simply_supported_omega(1, l, ei, m);
        assert!((1.0 - r - f).abs() < 1e-9, "{f}: L {l}, ratio {r}");
        // Mode 2 at twice the length is the same ratio.
        let r2 = simply_supported_omegas(2, 2.0 * l, ei, m, &sh)[0]
            / simply_supported_omega(2, 2.0 * l, ei, m);
        assert!((r2 - r).abs() < 1e-12);
    }
}

/// Frequencies of a finite-element model: `elems` Friedman–Kosmatka elements per span
/// (exact for a statically loaded Timoshenko element), lumped translational and rotary mass,
/// pinned at every support.
fn fe_frequencies(
    spans: usize,
    l: f64,
    ei: f64,
    m: f64,
    sh: &Shear,
    elems: usize,
    count: usize,
) -> Vec<f64> {
    let k = fe_stiffness(spans, l, ei, sh, elems);
    let nn = spans * elems + 1;
    let he = l / elems as f64;
    let mut mass = vec![0.0; 2 * nn];
    for e in 0..spans * elems {
        mass[2 * e] += m * he / 2.0;
        mass[2 * e + 2] += m * he / 2.0;
        mass[2 * e + 1] += sh.rotary_inertia_kg_m * he / 2.0;
        mass[2 * e + 3] += sh.rotary_inertia_kg_m * he / 2.0;
    }
    let fixed: Vec<usize> = (0..=spans).map(|s| 2 * s * elems).collect();
    let free: Vec<usize> = (0..2 * nn).filter(|d| !fixed.contains(d)).collect();
    let nf = free.len();
    let mut a = DMatrix::<f64>::zeros(nf, nf);
    for (i, &di) in free.iter().enumerate() {
        for (j, &dj) in free.iter().enumerate() {
            a[(i, j)] = k[(di, dj)] / (mass[di] * mass[dj]).sqrt();
        }
    }
    let mut w: Vec<f64> = SymmetricEigen::new(a)
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    w.sort_by(f64::total_cmp);
    w.truncate(count);
    w
}

/// Continuous Timoshenko beams (two, three and six spans; the thesis tube at 12 m, 20 m and
/// 30 m spans, where shear lowers the first mode by 20 %, 9 %, 5 %, and a solid bar at 3 m)
/// against the finite elements, Richardson-extrapolated from 60 and 120 elements per span
/// (lumped masses converge as h²; the extrapolation agrees to 1e-9 on the low modes, 1e-6 on
/// the bar's 21st; the test asks 5e-6): every mode below the cutoff, none missed (the finite elements count them too; their
/// mode of pure rotation sits at the cutoff itself).
#[test]
fn continuous_beams_match_finite_elements() {
    for (spans, l, (ei, m, sh)) in [
        (2, 12.0, tube()),
        (2, 20.0, tube()),
        (3, 3.0, bar()),
        (6, 30.0, tube()),
    ] {
        let modes = continuous_modes(spans, l, ei, m, &sh, 200);
        let wc = sh.cutoff_rad_s();
        let coarse = fe_frequencies(spans, l, ei, m, &sh, 60, 400);
        let fine = fe_frequencies(spans, l, ei, m, &sh, 120, 400);
        let fe: Vec<f64> = coarse
            .iter()
            .zip(&fine)
            .map(|(c, f)| (4.0 * f - c) / 3.0)
            .take_while(|w| *w < wc * (1.0 - 1e-5))
            .collect();
        assert!(fe.len() >= 3, "{spans}×{l}: {} below the cutoff", fe.len());
        assert_eq!(
            modes.len(),
            fe.len(),
            "{spans}×{l} m: modes below the cutoff {wc}: {:?} vs FE {:?}",
            modes.iter().map(|m| m.omega_rad_s).collect::<Vec<_>>(),
            fe
        );
        for (i, (md, fe)) in modes.iter().zip(&fe).enumerate() {
            assert!(
                (md.omega_rad_s / fe - 1.0).abs() < 5e-6,
                "{spans}×{l} m mode {i}: {} vs FE {fe}",
                md.omega_rad_s,
            );
        }
        // The first mode of equal spans is one span's simply supported mode.
        let ss = simply_supported_modes(l, ei, m, &sh, 1)[0].omega_rad_s;
        assert!((modes[0].omega_rad_s / ss - 1.0).abs() < 1e-8);
    }
}

/// The shapes: zero deflection at every support, zero moment at the ends, continuous rotation
/// over the inner supports, and orthogonal in ∫(m' wᵢwⱼ + J' ψᵢψⱼ) with the stated modal mass.
#[test]
fn continuous_shapes_are_orthogonal_in_the_timoshenko_mass() {
    let (ei, m, sh) = tube();
    let (spans, l) = (3, 12.0);
    let modes = continuous_modes(spans, l, ei, m, &sh, 200);
    assert!(modes.len() >= 6, "{}", modes.len());
    let total = spans as f64 * l;
    let n = 60_000;
    let h = total / n as f64;
    for (i, a) in modes.iter().enumerate() {
        for s in 0..=spans {
            let x = s as f64 * l;
            let left = a.at(x - 1e-9 * (s as f64).signum());
            assert!(left[0].abs() < 1e-6, "mode {i} support {s}: w {}", left[0]);
            if s > 0 && s < spans {
                let right = a.at(x + 1e-9);
                assert!(
                    (left[2] - right[2]).abs() < 1e-5 * (1.0 + left[2].abs()),
                    "ψ jump"
                );
            }
        }
        assert!(a.at(0.0)[3].abs() < 1e-6 && a.at(total)[3].abs() < 1e-6);
        for (j, b) in modes.iter().enumerate().skip(i) {
            let mut acc = 0.0;
            for k in 0..n {
                let x = (k as f64 + 0.5) * h;
                let (p, q) = (a.at(x), b.at(x));
                acc += m * p[0] * q[0] + sh.rotary_inertia_kg_m * p[2] * q[2];
            }
            acc *= h;
            if i == j {
                assert!(
                    (acc / a.modal_mass_kg - 1.0).abs() < 1e-5,
                    "mode {i}: {acc} vs {}",
                    a.modal_mass_kg
                );
            } else {
                assert!(acc.abs() < 1e-5 * a.modal_mass_kg, "modes {i},{j}: {acc}");
            }
        }
    }
}

/// The modes a run uses (`TrackModes` of `[guideway]` with `theory = "timoshenko"`): a point
/// load at mid-span of a simply supported span deflects it by PL³/(48EI) + PL/(4κGA) (bending
/// and shear, the textbook static Timoshenko result). The modes below the cutoff (five here)
/// hold the bending part and most of the shear part: the kink of the shear deflection under a
/// point load lives in the modes above, so the sum is 1.4 % short of the closed form here.
#[test]
fn a_runs_modes_give_the_static_shear_deflection() {
    use emslev_model::scenario::{GuidewaySection, GuidewayTheory};
    let g = GuidewaySection {
        theory: GuidewayTheory::Timoshenko,
        span_m: 20.0,
        modes: 5,
        poisson_ratio: 0.25,
        ..Default::default()
    };
    let (ei, _) = g.beam();
    let sh = g.shear().unwrap();
    let kappa = 2.0 * 1.25 / (4.0 + 3.0 * 0.25);
    let area = g.geometry().section().tube_area_m2;
    let s = kappa * 210e9 / 2.5 * area;
    assert!((sh.shear_stiffness_n / s - 1.0).abs() < 1e-12);
    let modes = emslev_model::vehicle::TrackModes::new(&g);
    let p = 1.5e5;
    let w = modes.static_deflection(&[(10.0, p)], 10.0);
    let bending = p * 20f64.powi(3) / (48.0 * ei);
    let want = bending + p * 20.0 / (4.0 * s);
    assert_eq!(modes.modes(), 5);
    assert!(
        (w / want - 1.0).abs() < 0.02 && w < want,
        "{w} vs {want} (bending alone {bending})"
    );
    assert!(
        w - bending > 0.8 * (want - bending),
        "the shear part: {} of {}",
        w - bending,
        want - bending
    );
    // Euler–Bernoulli modes of the same span miss the shear part.
    let eb = emslev_model::vehicle::TrackModes::new(&GuidewaySection {
        theory: GuidewayTheory::EulerBernoulli,
        ..g.clone()
    });
    let w_eb = eb.static_deflection(&[(10.0, p)], 10.0);
    assert!((w_eb / bending - 1.0).abs() < 2e-3, "{w_eb} vs {bending}");
    // Continuous over two spans: the same load on one span of a two-span beam, against the
    // finite elements' static solution below.
    let c = GuidewaySection {
        layout: emslev_model::scenario::GuidewayLayout::Continuous,
        spans_per_beam: 2,
        spans: 2,
        modes: 10,
        ..g.clone()
    };
    let fe = fe_static(2, 20.0, ei, &sh, 400, 10.0, p);
    // The ten modes below the cutoff, within 2 % like the single span.
    let cm = emslev_model::vehicle::TrackModes::new(&GuidewaySection {
        modes: 10,
        ..c.clone()
    });
    assert_eq!(cm.modes(), 10);
    let wc = cm.static_deflection(&[(10.0, p)], 10.0);
    assert!((wc / fe - 1.0).abs() < 0.02 && wc < fe, "{wc} vs FE {fe}");
    assert!(wc < w, "continuity stiffens the span");
}

/// The finite elements' static deflection at the load, a force p at x on `spans` pinned spans.
fn fe_static(spans: usize, l: f64, ei: f64, sh: &Shear, elems: usize, x: f64, p: f64) -> f64 {
    let k = fe_stiffness(spans, l, ei, sh, elems);
    let nn = spans * elems + 1;
    let he = l / elems as f64;
    let node = (x / he).round() as usize;
    let fixed: Vec<usize> = (0..=spans).map(|s| 2 * s * elems).collect();
    let free: Vec<usize> = (0..2 * nn).filter(|d| !fixed.contains(d)).collect();
    let kf = DMatrix::from_fn(free.len(), free.len(), |i, j| k[(free[i], free[j])]);
    let f =
        nalgebra::DVector::from_fn(free.len(), |i, _| if free[i] == 2 * node { p } else { 0.0 });
    let u = kf.lu().solve(&f).unwrap();
    u[free.iter().position(|&d| d == 2 * node).unwrap()]
}

/// The stiffness of `elems` Friedman–Kosmatka elements per span over `spans` spans (dofs w, ψ
/// per node): K_e = EI/((1+Φ)h³)[12, 6h, −12, 6h; 6h, (4+Φ)h², −6h, (2−Φ)h²; …], Φ = 12EI/(S h²)
/// (Z. Friedman, J.B. Kosmatka, "An improved two-node Timoshenko beam finite element",
/// Computers & Structures 47 (1993) 473–481).
fn fe_stiffness(spans: usize, l: f64, ei: f64, sh: &Shear, elems: usize) -> DMatrix<f64> {
    let ne = spans * elems;
    let nn = ne + 1;
    let he = l / elems as f64;
    let phi = 12.0 * ei / (sh.shear_stiffness_n * he * he);
    let c = ei / ((1.0 + phi) * he.powi(3));
    let ke = [
        [12.0, 6.0 * he, -12.0, 6.0 * he],
        [
            6.0 * he,
            (4.0 + phi) * he * he,
            -6.0 * he,
            (2.0 - phi) * he * he,
        ],
        [-12.0, -6.0 * he, 12.0, -6.0 * he],
        [
            6.0 * he,
            (2.0 - phi) * he * he,
            -6.0 * he,
            (4.0 + phi) * he * he,
        ],
    ];
    let mut k = DMatrix::<f64>::zeros(2 * nn, 2 * nn);
    for e in 0..ne {
        for a in 0..4 {
            for b in 0..4 {
                k[(2 * e + a, 2 * e + b)] += c * ke[a][b];
            }
        }
    }
    k
}

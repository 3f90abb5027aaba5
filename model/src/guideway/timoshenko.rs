//! Timoshenko beams: the guideway's spans with shear deformation and rotary inertia
//! (docs/GUIDEWAY-MODEL.md, "Timoshenko spans").
//!
//! With w the deflection (down positive), ψ the section's rotation, S = κGA the shear
//! stiffness and J' = ρI the rotary inertia per metre:
//!
//!   m' ẅ = S (w'' − ψ') + f,        J' ψ̈ = EI ψ'' + S (w' − ψ).
//!
//! A mode e^{iωt}: w'' = r w for r a root of EI r² + (J' + m'EI/S) ω² r + m'ω² (J'ω²/S − 1) = 0.
//! Below the cutoff ω_c = √(S/J') one root is negative (sin, cos) and one positive (the
//! decaying exponentials); above it both are negative (the "second spectrum", a mode made
//! mostly of shear and rotation). For each basis function f of a root r the rotation is
//! ψ = g f' with g = (r + m'ω²/S)/r, the moment M = EI ψ' = EI g r f.
//!
//! Modes are normalised as the Euler–Bernoulli ones (∫w² = (beam length)/2); the modal mass
//! is then m'·(beam length)/2 + J'∫ψ², and a point force F at x loads mode n by F w_n(x).

use nalgebra::DMatrix;
use serde::Serialize;

/// What the Timoshenko beam adds to EI and m'.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Shear {
    /// Shear stiffness κGA  [N].
    pub shear_stiffness_n: f64,
    /// Rotary inertia per metre ρI  [kg·m].
    pub rotary_inertia_kg_m: f64,
}

impl Shear {
    /// Cutoff of the second spectrum ω_c = √(S/J')  [rad/s] (infinite without rotary inertia).
    pub fn cutoff_rad_s(&self) -> f64 {
        if self.rotary_inertia_kg_m > 0.0 {
            (self.shear_stiffness_n / self.rotary_inertia_kg_m).sqrt()
        } else {
            f64::INFINITY
        }
    }
}

/// Shear coefficient of a thin-walled circular tube, κ = 2(1+ν)/(4+3ν) (G.R. Cowper, "The
/// shear coefficient in Timoshenko's beam theory", J. Appl. Mech. 33 (1966) 335–340, Table 1).
pub fn thin_tube_shear_coefficient(poisson_ratio: f64) -> f64 {
    2.0 * (1.0 + poisson_ratio) / (4.0 + 3.0 * poisson_ratio)
}

/// Shear coefficient of a solid circular section, κ = 6(1+ν)/(7+6ν) (Cowper 1966, Table 1).
pub fn solid_circle_shear_coefficient(poisson_ratio: f64) -> f64 {
    6.0 * (1.0 + poisson_ratio) / (7.0 + 6.0 * poisson_ratio)
}

/// The two circular frequencies (bending branch, second spectrum) of the simply supported
/// span's mode n, whose shapes are w = sin(nπx/L), ψ = Ψ cos(nπx/L): the roots of
/// (m'J'/S) ω⁴ − (J'k² + m'EIk²/S + m') ω² + EIk⁴ = 0, k = nπ/L  [rad/s].
pub fn simply_supported_omegas(n: usize, span_m: f64, ei: f64, m: f64, shear: &Shear) -> [f64; 2] {
    let k = n as f64 * std::f64::consts::PI / span_m;
    let (s, j) = (shear.shear_stiffness_n, shear.rotary_inertia_kg_m);
    let a = m * j / s;
    let b = j * k * k + m * ei * k * k / s + m;
    let c = ei * k.powi(4);
    let root = (b * b - 4.0 * a * c).max(0.0).sqrt();
    // The small root without cancellation; the large one infinite without rotary inertia.
    let low = 2.0 * c / (b + root);
    let high = if a > 0.0 {
        (b + root) / (2.0 * a)
    } else {
        f64::INFINITY
    };
    [low.sqrt(), high.sqrt()]
}

/// Rotation amplitude per unit deflection amplitude Ψ/W of the simply supported mode n at ω:
/// (S k² − m'ω²)/(S k).
pub fn simply_supported_rotation(n: usize, span_m: f64, m: f64, shear: &Shear, omega: f64) -> f64 {
    let k = n as f64 * std::f64::consts::PI / span_m;
    let s = shear.shear_stiffness_n;
    (s * k * k - m * omega * omega) / (s * k)
}

/// One mode of a simply supported Timoshenko span.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SineMode {
    /// Half-waves n over the span.
    pub number: usize,
    /// Circular frequency  [rad/s].
    pub omega_rad_s: f64,
    /// Modal mass (L/2)(m' + J'Ψ²) for w = sin(nπx/L)  [kg].
    pub modal_mass_kg: f64,
}

/// The lowest `count` modes of a simply supported Timoshenko span below the cutoff ω_c (the
/// bending branch; see [`continuous_modes`] on the second spectrum): fewer if fewer lie below.
pub fn simply_supported_modes(
    span_m: f64,
    ei: f64,
    m: f64,
    shear: &Shear,
    count: usize,
) -> Vec<SineMode> {
    let cutoff = shear.cutoff_rad_s();
    (1..=count)
        .map(|n| {
            let w = simply_supported_omegas(n, span_m, ei, m, shear)[0];
            let psi = simply_supported_rotation(n, span_m, m, shear, w);
            SineMode {
                number: n,
                omega_rad_s: w,
                modal_mass_kg: span_m / 2.0 * (m + shear.rotary_inertia_kg_m * psi * psi),
            }
        })
        .take_while(|md| md.omega_rad_s < cutoff)
        .collect()
}

/// The span length below which the first simply supported mode of the Timoshenko beam lies
/// more than `fraction` (e.g. 0.01) under the Euler–Bernoulli one (the ratio depends on nπ/L
/// alone, so mode n's length is n times this)  [m]. `None` if even a 0.01 m span stays within.
pub fn span_where_shear_matters(ei: f64, m: f64, shear: &Shear, fraction: f64) -> Option<f64> {
    let gap = |l: f64| {
        let eb = super::simply_supported_omega(1, l, ei, m);
        1.0 - simply_supported_omegas(1, l, ei, m, shear)[0] / eb
    };
    let (mut lo, mut hi) = (0.01, 0.01);
    if gap(lo) < fraction {
        return None;
    }
    while gap(hi) > fraction {
        hi *= 2.0;
        if hi > 1e7 {
            return None;
        }
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if gap(mid) > fraction {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The basis of one root r of the characteristic equation over a span of length L.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
enum Family {
    /// r = −β²: sin βξ, cos βξ.
    Trig { beta: f64, g: f64 },
    /// r = α²: e^{−αξ}, e^{−α(L−ξ)}.
    Exp { alpha: f64, g: f64 },
}

impl Family {
    fn of(r: f64, m: f64, omega: f64, s: f64) -> Self {
        let g = (r + m * omega * omega / s) / r;
        if r < 0.0 {
            Family::Trig {
                beta: (-r).sqrt(),
                g,
            }
        } else {
            Family::Exp { alpha: r.sqrt(), g }
        }
    }

    /// (f, f', g, r) of basis function `odd` (0 or 1) at ξ.
    #[inline]
    fn eval(&self, odd: bool, xi: f64, l: f64) -> (f64, f64, f64, f64) {
        match *self {
            Family::Trig { beta, g } => {
                let (s, c) = (beta * xi).sin_cos();
                if odd {
                    (c, -beta * s, g, -beta * beta)
                } else {
                    (s, beta * c, g, -beta * beta)
                }
            }
            Family::Exp { alpha, g } => {
                if odd {
                    let e = (-alpha * (l - xi)).exp();
                    (e, alpha * e, g, alpha * alpha)
                } else {
                    let e = (-alpha * xi).exp();
                    (e, -alpha * e, g, alpha * alpha)
                }
            }
        }
    }
}

/// The two roots r of EI r² + (J' + m'EI/S) ω² r + m'ω²(J'ω²/S − 1) = 0 (the one of larger
/// |r|, negative, first).
fn roots(ei: f64, m: f64, shear: &Shear, omega: f64) -> (f64, f64) {
    let (s, j) = (shear.shear_stiffness_n, shear.rotary_inertia_kg_m);
    let w2 = omega * omega;
    let b = (j + m * ei / s) * w2;
    let c = m * w2 * (j * w2 / s - 1.0);
    let d = (b * b - 4.0 * ei * c).max(0.0).sqrt();
    let q = -0.5 * (b + d);
    (q / ei, c / q)
}

/// A bending mode of a continuous Timoshenko beam over equal spans pinned at every support.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimoshenkoMode {
    /// Circular frequency  [rad/s].
    pub omega_rad_s: f64,
    /// Span length L  [m].
    pub span_m: f64,
    /// m'·(beam length)/2 + J'∫ψ²  [kg].
    pub modal_mass_kg: f64,
    families: [Family; 2],
    /// Per span, the coefficients of [f₀, f₁ of the first root, f₀, f₁ of the second].
    coefficients: Vec<[f64; 4]>,
}

impl TimoshenkoMode {
    /// Frequency  [Hz].
    pub fn frequency_hz(&self) -> f64 {
        self.omega_rad_s / (2.0 * std::f64::consts::PI)
    }

    /// Number of spans.
    pub fn spans(&self) -> usize {
        self.coefficients.len()
    }

    /// (w, w', ψ, ψ') at x along the beam (0 outside it).
    #[inline]
    pub fn at(&self, x: f64) -> [f64; 4] {
        let l = self.span_m;
        let total = l * self.spans() as f64;
        if !(0.0..=total).contains(&x) {
            return [0.0; 4];
        }
        let i = ((x / l).floor() as usize).min(self.spans() - 1);
        combine(&self.families, &self.coefficients[i], x - i as f64 * l, l)
    }

    /// The deflection shape at x.
    pub fn shape(&self, x: f64) -> f64 {
        self.at(x)[0]
    }
}

/// (w, w', ψ, ψ') of coefficients `c` at ξ.
#[inline]
fn combine(fam: &[Family; 2], c: &[f64; 4], xi: f64, l: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (k, cf) in c.iter().enumerate() {
        let (f, df, g, r) = fam[k / 2].eval(k % 2 == 1, xi, l);
        out[0] += cf * f;
        out[1] += cf * df;
        out[2] += cf * g * df;
        out[3] += cf * g * r * f;
    }
    out
}

/// The 4k × 4k conditions at ω: w = 0 at both ends of every span, M = 0 at the beam's ends,
/// ψ and M continuous over the inner supports (rows of ψ divided by β, of M by β², β the
/// larger wavenumber, to keep them of one size).
fn conditions(spans: usize, l: f64, fam: &[Family; 2], scale: f64) -> DMatrix<f64> {
    let rows = |xi: f64| {
        let mut w = [0.0; 4];
        let mut psi = [0.0; 4];
        let mut mom = [0.0; 4];
        for k in 0..4 {
            let (f, df, g, r) = fam[k / 2].eval(k % 2 == 1, xi, l);
            w[k] = f;
            psi[k] = g * df / scale;
            mom[k] = g * r * f / (scale * scale);
        }
        (w, psi, mom)
    };
    let (w0, p0, m0) = rows(0.0);
    let (wl, pl, ml) = rows(l);
    super::pinned_spans(spans, [w0, p0, m0], [wl, pl, ml])
}

struct Beam<'a> {
    spans: usize,
    l: f64,
    ei: f64,
    m: f64,
    shear: &'a Shear,
}

impl Beam<'_> {
    /// ω of the Euler–Bernoulli frequency parameter x = βL.
    fn omega(&self, x: f64) -> f64 {
        (x / self.l).powi(2) * (self.ei / self.m).sqrt()
    }

    fn families(&self, omega: f64) -> ([Family; 2], f64) {
        let (r1, r2) = roots(self.ei, self.m, self.shear, omega);
        let s = self.shear.shear_stiffness_n;
        (
            [
                Family::of(r1, self.m, omega, s),
                Family::of(r2, self.m, omega, s),
            ],
            (-r1).sqrt(),
        )
    }

    fn matrix(&self, x: f64) -> DMatrix<f64> {
        let (fam, scale) = self.families(self.omega(x));
        conditions(self.spans, self.l, &fam, scale)
    }

    fn det(&self, x: f64) -> f64 {
        self.matrix(x).determinant()
    }
}

/// The lowest `count` modes below the cutoff ω_c = √(S/J') of a Timoshenko beam over `spans`
/// equal spans of `span_m`, pinned at every support (fewer if fewer lie below): roots of the
/// conditions' determinant scanned over the Euler–Bernoulli frequency parameter
/// x = L (m'ω²/EI)^¼ in steps of 0.002, bisected, each shape from the null vector (normalised
/// to ∫w² = (beam length)/2, the largest deflection positive).
///
/// Above the cutoff begins the second spectrum, whose physical meaning is disputed (N.G.
/// Stephen, S. Puchegger, "On the valid frequency range of Timoshenko beam theory", J. Sound
/// Vib. 297 (2006) 1082–1087); there its modes come in pairs closer than any scan step, and at
/// ω_c itself stands a mode of pure rotation (w ≡ 0) that no vertical force loads. A run keeps
/// below it.
pub fn continuous_modes(
    spans: usize,
    span_m: f64,
    ei: f64,
    mass_per_m: f64,
    shear: &Shear,
    count: usize,
) -> Vec<TimoshenkoMode> {
    let (beam, roots) = continuous_roots(spans, span_m, ei, mass_per_m, shear, count);
    roots.into_iter().map(|x| mode_at(&beam, x)).collect()
}

/// The beam and the frequency parameters x of its lowest `count` modes below the cutoff.
fn continuous_roots(
    spans: usize,
    span_m: f64,
    ei: f64,
    mass_per_m: f64,
    shear: &Shear,
    count: usize,
) -> (Beam<'_>, Vec<f64>) {
    let spans = spans.clamp(1, super::MAX_SPANS_PER_BEAM);
    let count = count.min(super::MAX_MODES);
    let beam = Beam {
        spans,
        l: span_m,
        ei,
        m: mass_per_m,
        shear,
    };
    // The cutoff as a frequency parameter: the scan ends just below it.
    let xc = span_m * (mass_per_m * shear.cutoff_rad_s().powi(2) / ei).powf(0.25);
    // Shear lowers every bending frequency: the count-th root lies below the Euler–Bernoulli
    // bound.
    let end = (std::f64::consts::PI * (count as f64 / spans as f64 + 2.0)).min(xc);
    let roots = super::scan_roots(|x| beam.det(x), 0.5, end, Some(end * (1.0 - 1e-12)), count);
    (beam, roots)
}

/// How many of the lowest `count` modes of [`continuous_modes`] lie below the cutoff (the
/// roots alone, no shapes: what a scenario's validation asks).
pub fn continuous_count(
    spans: usize,
    span_m: f64,
    ei: f64,
    mass_per_m: f64,
    shear: &Shear,
    count: usize,
) -> usize {
    continuous_roots(spans, span_m, ei, mass_per_m, shear, count)
        .1
        .len()
}

fn mode_at(beam: &Beam, x: f64) -> TimoshenkoMode {
    let omega = beam.omega(x);
    let (families, _) = beam.families(omega);
    let mat = beam.matrix(x);
    let n = 4 * beam.spans;
    let svd = mat.svd(false, true);
    let vt = svd.v_t.unwrap_or_else(|| DMatrix::identity(n, n));
    let imin = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    let coefficients: Vec<[f64; 4]> = (0..beam.spans)
        .map(|i| std::array::from_fn(|k| vt[(imin, 4 * i + k)]))
        .collect();
    let mut mode = TimoshenkoMode {
        omega_rad_s: omega,
        span_m: beam.l,
        modal_mass_kg: 0.0,
        families,
        coefficients,
    };
    // Simpson's rule over the beam, fine enough for the larger wavenumber.
    let total = beam.l * beam.spans as f64;
    let (r1, _) = roots(beam.ei, beam.m, beam.shear, omega);
    let waves = (-r1).sqrt() * beam.l / std::f64::consts::PI;
    let n = 2 * (200 * beam.spans * (2 + waves.ceil() as usize));
    let h = total / n as f64;
    let (w2, psi2, peak) = super::simpson_squares(n, h, |x| {
        let [w, _, psi, _] = mode.at(x);
        (w, psi)
    });
    let scale2 = total / 2.0 / w2;
    let scale = scale2.sqrt() * if peak < 0.0 { -1.0 } else { 1.0 };
    for c in &mut mode.coefficients {
        for v in c.iter_mut() {
            *v *= scale;
        }
    }
    mode.modal_mass_kg = beam.m * total / 2.0 + beam.shear.rotary_inertia_kg_m * psi2 * scale2;
    mode
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn thesis() -> (f64, f64, Shear) {
        // The thesis tube (EI, m') with S = κGA_tube, J' = ρI (docs/GUIDEWAY-MODEL.md).
        let g = super::super::TubeGeometry::thesis();
        let s = g.section();
        let kappa = thin_tube_shear_coefficient(0.3);
        let gmod = g.youngs_modulus_pa / 2.6;
        (
            s.bending_stiffness_n_m2,
            s.mass_per_m_kg,
            Shear {
                shear_stiffness_n: kappa * gmod * s.tube_area_m2,
                rotary_inertia_kg_m: g.density_kg_m3 * s.inertia_m4,
            },
        )
    }

    #[test]
    fn one_span_is_the_closed_form() {
        let (ei, m, sh) = thesis();
        for (l, below) in [(6.0, 1), (15.0, 4), (30.0, 8)] {
            let modes = continuous_modes(1, l, ei, m, &sh, 20);
            let want = simply_supported_modes(l, ei, m, &sh, 20);
            assert_eq!((modes.len(), want.len()), (below, below), "L {l}");
            for (a, b) in modes.iter().zip(&want) {
                assert!(
                    (a.omega_rad_s / b.omega_rad_s - 1.0).abs() < 1e-8,
                    "L {l}: {} vs {}",
                    a.omega_rad_s,
                    b.omega_rad_s
                );
                assert!(
                    (a.modal_mass_kg / b.modal_mass_kg - 1.0).abs() < 1e-6,
                    "L {l}: {} vs {}",
                    a.modal_mass_kg,
                    b.modal_mass_kg
                );
                let x = 0.3 * l;
                let s = (b.number as f64 * PI * x / l).sin();
                assert!((a.shape(x).abs() - s.abs()).abs() < 1e-6);
            }
        }
    }
}

//! An infinite Euler–Bernoulli beam on a viscoelastic (Kelvin) bed under a constant force moving
//! at a constant speed: the steady state in the moving frame (docs/GUIDEWAY-MODEL.md, "A beam
//! on a viscoelastic bed").
//!
//! EI w'''' + m' ẅ + c ẇ + k w = P δ(x − vt), w down positive. In the moving frame s = x − vt
//! and with ξ = βs, β = (k/4EI)^¼, α = v/v_cr, v_cr = (4kEI/m'²)^¼, ζ = c/(2√(km')):
//! w(ξ) = w₀ · 8 Σ e^{μξ}/q'(μ) over the roots μ of q(μ) = μ⁴ + 4α²μ² − 8ζαμ + 4 with Re μ < 0
//! for ξ > 0 (ahead of the force), minus the same sum over Re μ > 0 for ξ < 0; w₀ = Pβ/(2k)
//! is the static deflection under the force.

use nalgebra::Complex;
use serde::Serialize;

/// The beam and its bed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bed {
    /// Bending stiffness EI  [N·m²].
    pub ei: f64,
    /// Mass per metre m'  [kg/m].
    pub mass_per_m: f64,
    /// Bed stiffness per metre k  [N/m²].
    pub stiffness_n_m2: f64,
    /// Bed damping per metre c  [N·s/m²].
    pub damping_n_s_m2: f64,
}

impl Bed {
    /// β = (k/4EI)^¼  [1/m] (1/β is the bed's characteristic length).
    pub fn beta_per_m(&self) -> f64 {
        (self.stiffness_n_m2 / (4.0 * self.ei)).powf(0.25)
    }

    /// The critical speed v_cr = (4kEI/m'²)^¼  [m/s].
    pub fn critical_speed_m_s(&self) -> f64 {
        (4.0 * self.stiffness_n_m2 * self.ei / self.mass_per_m.powi(2)).powf(0.25)
    }

    /// The static deflection under a point force P: Pβ/(2k)  [m].
    pub fn static_deflection_m(&self, force_n: f64) -> f64 {
        force_n * self.beta_per_m() / (2.0 * self.stiffness_n_m2)
    }

    /// The bed's damping ratio ζ = c/(2√(km')).
    pub fn damping_ratio(&self) -> f64 {
        self.damping_n_s_m2 / (2.0 * (self.stiffness_n_m2 * self.mass_per_m).sqrt())
    }

    /// The steady state under a force moving at `speed_m_s`; `None` without damping at or
    /// above the critical speed (no bounded steady state there: the force radiates).
    pub fn steady(&self, speed_m_s: f64) -> Option<Steady> {
        Steady::new(
            speed_m_s.abs() / self.critical_speed_m_s(),
            self.damping_ratio(),
            self.beta_per_m(),
        )
    }
}

/// The steady deflection shape of a moving force, normalised by the static deflection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steady {
    /// Speed over the critical speed.
    pub alpha: f64,
    /// Bed damping ratio.
    pub zeta: f64,
    beta: f64,
    roots: [Complex<f64>; 4],
}

impl Steady {
    /// At α = v/v_cr and ζ; `beta` turns ξ into metres.
    pub fn new(alpha: f64, zeta: f64, beta: f64) -> Option<Self> {
        if !(alpha.is_finite() && zeta.is_finite() && alpha >= 0.0 && zeta >= 0.0) {
            return None;
        }
        if zeta == 0.0 && alpha >= 1.0 {
            return None;
        }
        let roots = quartic_roots(4.0 * alpha * alpha, -8.0 * zeta * alpha, 4.0);
        // Two on each side of the imaginary axis (q has no root on it when ζα > 0 or α < 1).
        let left = roots.iter().filter(|r| r.re < 0.0).count();
        (left == 2).then_some(Self {
            alpha,
            zeta,
            beta,
            roots,
        })
    }

    /// w/w₀ at s metres ahead of the force (negative: behind it).
    pub fn deflection(&self, s_m: f64) -> f64 {
        let xi = self.beta * s_m;
        let mut sum = Complex::new(0.0, 0.0);
        for &mu in &self.roots {
            let dq = 4.0 * mu * mu * mu + 8.0 * self.alpha * self.alpha * mu
                - Complex::new(8.0 * self.zeta * self.alpha, 0.0);
            if xi >= 0.0 && mu.re < 0.0 {
                sum += (mu * xi).exp() / dq;
            } else if xi < 0.0 && mu.re > 0.0 {
                sum -= (mu * xi).exp() / dq;
            }
        }
        8.0 * sum.re
    }

    /// The largest w/w₀ (the dynamic amplification) and where it is  [m from the force]: a
    /// scan over ±12/β every 0.005/β, then golden-section refinement.
    pub fn peak(&self) -> (f64, f64) {
        let (mut best, mut at) = (f64::NEG_INFINITY, 0.0);
        let n = 4800;
        for i in 0..=n {
            let xi = -12.0 + 24.0 * i as f64 / n as f64;
            let w = self.deflection(xi / self.beta);
            if w > best {
                best = w;
                at = xi;
            }
        }
        let (mut a, mut b) = (at - 0.005, at + 0.005);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let f = |xi: f64| self.deflection(xi / self.beta);
        for _ in 0..60 {
            let (c, d) = (b - g * (b - a), a + g * (b - a));
            if f(c) > f(d) {
                b = d;
            } else {
                a = c;
            }
        }
        let xi = 0.5 * (a + b);
        (f(xi).max(best), xi / self.beta)
    }
}

/// The four roots of μ⁴ + a μ² + b μ + c (Durand–Kerner's simultaneous iteration from
/// (0.4 + 0.9i)^k, then two Newton steps each): simple roots converge quadratically; the
/// iteration stops when no root moves by more than 1e-15 of its size.
fn quartic_roots(a: f64, b: f64, c: f64) -> [Complex<f64>; 4] {
    let q = |z: Complex<f64>| ((z * z + a) * z + b) * z + c;
    let dq = |z: Complex<f64>| (4.0 * z * z + 2.0 * a) * z + b;
    let scale = (a.abs().sqrt())
        .max(c.abs().powf(0.25))
        .max(b.abs().powf(1.0 / 3.0))
        .max(1.0);
    let seed = Complex::new(0.4, 0.9);
    let mut z = [Complex::new(0.0, 0.0); 4];
    let mut p = Complex::new(scale, 0.0);
    for zi in &mut z {
        p *= seed;
        *zi = p;
    }
    for _ in 0..2000 {
        let mut moved = 0.0f64;
        for i in 0..4 {
            let mut den = Complex::new(1.0, 0.0);
            for j in 0..4 {
                if j != i {
                    den *= z[i] - z[j];
                }
            }
            let step = q(z[i]) / den;
            z[i] -= step;
            moved = moved.max(step.norm() / z[i].norm().max(1e-300));
        }
        if moved < 1e-15 {
            break;
        }
    }
    for zi in &mut z {
        for _ in 0..2 {
            let d = dq(*zi);
            if d.norm() > 0.0 {
                *zi -= q(*zi) / d;
            }
        }
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standing_is_hetenyis_static_line() {
        let s = Steady::new(0.0, 0.0, 1.0).unwrap();
        for xi in [0.0f64, 0.3, 1.0, 2.5, -0.7, -3.0] {
            let want = (-xi.abs()).exp() * (xi.abs().cos() + xi.abs().sin());
            assert!((s.deflection(xi) - want).abs() < 1e-12, "{xi}");
        }
    }

    #[test]
    fn the_quartics_roots_are_roots() {
        for (a, b, c) in [
            (0.0, 0.0, 4.0),
            (3.6, -0.4, 4.0),
            (4.0, -1e-3, 4.0),
            (16.0, -8.0, 4.0),
        ] {
            let r = quartic_roots(a, b, c);
            for z in r {
                let v = ((z * z + a) * z + b) * z + c;
                assert!(
                    v.norm() < 1e-10 * (1.0 + z.norm().powi(4)),
                    "{a} {b} {c}: {z} → {v}"
                );
            }
            // Vieta: the roots sum to zero (no cubic term) and multiply to c.
            let sum: Complex<f64> = r.iter().sum();
            let prod: Complex<f64> = r.iter().product();
            assert!(
                sum.norm() < 1e-9 && (prod - c).norm() < 1e-9 * c,
                "{sum} {prod}"
            );
        }
    }
}

//! An infinite Euler–Bernoulli line on equal point supports every L: its free waves by
//! Bloch–Floquet, the pass and stop bands, and the critical speeds of a moving load
//! (docs/GUIDEWAY-MODEL.md, "A line on periodic supports").
//!
//! Between supports EI w'''' = m'ω² w; with β⁴ = m'ω²/EI and ε = βL, the scaled state
//! y = [w, w'/β, w''/β², w'''/β³] is carried over one span by the circulant matrix of Krylov's
//! functions S, T, U, V of ε, and over a pillar of dynamic stiffness k + iωc by
//! w''' ← w''' − (k + iωc) w / EI. A Bloch wave repeats in every span times e^{iμ}: e^{iμ} is an
//! eigenvalue λ of the period's matrix. That matrix preserves the beam's bilinear flux, so its
//! eigenvalues come in pairs λ, 1/λ and z = λ + 1/λ = 2 cos μ solves
//! z² − c₁ z + c₂ − 2 = 0 (c₁ = tr T, c₂ = (c₁² − tr T²)/2): two waves on pillars (Mead 1970).
//! On rigid supports w = 0 at every support and one wave is left, with
//! cos μ = (cos ε sinh ε − cosh ε sin ε)/(sinh ε − sin ε) (Miles 1956; Mead 1970, eq. 23).

use nalgebra::{Complex, Matrix4};
use serde::Serialize;

/// The supports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Support {
    /// Rigid point supports (w = 0, free to rotate).
    Rigid,
    /// Elastic, damped pillars.
    Pillar {
        /// Stiffness k  [N/m].
        stiffness_n_m: f64,
        /// Damping c  [N·s/m].
        damping_n_s_m: f64,
    },
}

/// The line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PeriodicLine {
    /// Bending stiffness EI  [N·m²].
    pub ei: f64,
    /// Mass per metre m'  [kg/m].
    pub mass_per_m: f64,
    /// Support spacing L  [m].
    pub span_m: f64,
    /// The supports.
    pub support: Support,
}

/// A pass band  [rad/s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Band {
    /// Lower edge  [rad/s].
    pub lo_rad_s: f64,
    /// Upper edge  [rad/s].
    pub hi_rad_s: f64,
}

impl Band {
    /// Lower edge  [Hz].
    pub fn lo_hz(&self) -> f64 {
        self.lo_rad_s / std::f64::consts::TAU
    }
    /// Upper edge  [Hz].
    pub fn hi_hz(&self) -> f64 {
        self.hi_rad_s / std::f64::consts::TAU
    }
}

/// A critical speed of a moving constant load: the load line ω = v (μ + 2πn)/L touches a
/// dispersion branch (phase velocity = group velocity), where the undamped steady state grows
/// without bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Critical {
    /// The speed  [m/s].
    pub speed_m_s: f64,
    /// The wave's frequency there  [Hz].
    pub frequency_hz: f64,
    /// Its propagation constant μ (0 ..= π) and the branch μ + 2πn (n, sign).
    pub mu: f64,
    /// n of the branch 2πn ± μ.
    pub harmonic: usize,
    /// +1 or −1: the branch's sign of μ.
    pub sign: i8,
    /// The pass band (0-based) the wave belongs to.
    pub band: usize,
}

/// Krylov's functions of ε: (S, T, U, V) = ((ch + c)/2, (sh + s)/2, (ch − c)/2, (sh − s)/2).
fn krylov(eps: f64) -> [f64; 4] {
    let (s, c, sh, ch) = (eps.sin(), eps.cos(), eps.sinh(), eps.cosh());
    [
        0.5 * (ch + c),
        0.5 * (sh + s),
        0.5 * (ch - c),
        0.5 * (sh - s),
    ]
}

/// cos μ on rigid supports at ε = βL, written with tanh for large ε.
pub fn rigid_cos_mu(eps: f64) -> f64 {
    if eps < 1e-3 {
        return -2.0;
    }
    let (s, c) = (eps.sin(), eps.cos());
    if eps < 20.0 {
        (c * eps.sinh() - eps.cosh() * s) / (eps.sinh() - s)
    } else {
        let th = eps.tanh();
        (c * th - s) / (th - s / eps.cosh())
    }
}

/// The first `count` clamped–clamped roots of cos ε cosh ε = 1 (ε > 0), by bisection.
pub fn clamped_clamped_beta_l(count: usize) -> Vec<f64> {
    let f = |e: f64| e.cos() - 1.0 / e.cosh();
    super::scan_roots(f, 1.0, f64::INFINITY, None, count)
}

impl PeriodicLine {
    /// ω at ε = βL  [rad/s].
    pub fn omega(&self, eps: f64) -> f64 {
        (eps / self.span_m).powi(2) * (self.ei / self.mass_per_m).sqrt()
    }

    /// ε = βL at ω.
    pub fn eps(&self, omega_rad_s: f64) -> f64 {
        self.span_m * (self.mass_per_m * omega_rad_s * omega_rad_s / self.ei).powf(0.25)
    }

    /// The pillars' dynamic stiffness at ω, divided by EI β³ (the scaled state's jump).
    fn gamma(&self, eps: f64, damped: bool) -> Complex<f64> {
        match self.support {
            Support::Rigid => Complex::new(0.0, 0.0),
            Support::Pillar {
                stiffness_n_m,
                damping_n_s_m,
            } => {
                let c = if damped { damping_n_s_m } else { 0.0 };
                let ks = Complex::new(stiffness_n_m, self.omega(eps) * c);
                ks * self.span_m.powi(3) / (self.ei * eps.powi(3))
            }
        }
    }

    /// The quadratic z² − c₁ z + c₀ of z = 2 cos μ on pillars: (c₁, c₀).
    fn pillar_quadratic(&self, eps: f64, damped: bool) -> (Complex<f64>, Complex<f64>) {
        let [s, t, u, v] = krylov(eps);
        let k = Matrix4::new(s, t, u, v, v, s, t, u, u, v, s, t, t, u, v, s)
            .map(|x| Complex::new(x, 0.0));
        let mut m = k;
        let g = self.gamma(eps, damped);
        for j in 0..4 {
            m[(3, j)] -= g * k[(0, j)];
        }
        let c1 = m.trace();
        let c2 = 0.5 * (c1 * c1 - (m * m).trace());
        (c1, c2 - 2.0)
    }

    /// 2 cos μ of every Bloch wave at ε (one on rigid supports, two on pillars), the pillars'
    /// damping included when `damped`.
    pub fn z_at(&self, eps: f64, damped: bool) -> Vec<Complex<f64>> {
        match self.support {
            Support::Rigid => vec![Complex::new(2.0 * rigid_cos_mu(eps), 0.0)],
            Support::Pillar { .. } => {
                let (c1, c0) = self.pillar_quadratic(eps, damped);
                let d = (c1 * c1 - 4.0 * c0).sqrt();
                let mut z = vec![0.5 * (c1 - d), 0.5 * (c1 + d)];
                z.sort_by(|a, b| a.re.total_cmp(&b.re));
                z
            }
        }
    }

    /// The propagation constants μ at ω: Re μ ∈ [0, π] the phase change per span, |Im μ|
    /// the attenuation per span  [neper] (damping included).
    pub fn propagation(&self, omega_rad_s: f64) -> Vec<Complex<f64>> {
        self.z_at(self.eps(omega_rad_s), true)
            .into_iter()
            .map(|z| {
                let mu = (z * 0.5).acos();
                Complex::new(mu.re.abs(), mu.im.abs())
            })
            .collect()
    }

    /// The undamped waves' real μ at ε (NaN for a wave that does not propagate there).
    fn real_mu(&self, eps: f64) -> Vec<f64> {
        self.z_at(eps, false)
            .into_iter()
            .map(|z| {
                if z.im.abs() <= 1e-9 * (1.0 + z.re.abs()) && z.re.abs() <= 2.0 {
                    (0.5 * z.re).acos()
                } else {
                    f64::NAN
                }
            })
            .collect()
    }

    fn passes(&self, eps: f64) -> bool {
        self.real_mu(eps).iter().any(|m| m.is_finite())
    }

    /// The pass bands of the undamped line below `max_rad_s` (a scan in ε = βL every 0.002,
    /// edges by bisection to 1e-13).
    pub fn bands(&self, max_rad_s: f64) -> Vec<Band> {
        let end = self.eps(max_rad_s);
        let step = 0.002;
        let mut bands = Vec::new();
        let mut x0 = 1e-3;
        let mut p0 = self.passes(x0);
        let mut lo = p0.then_some(x0);
        let edge = |mut a: f64, mut b: f64, pa: bool| {
            for _ in 0..60 {
                let m = 0.5 * (a + b);
                if self.passes(m) == pa {
                    a = m;
                } else {
                    b = m;
                }
            }
            0.5 * (a + b)
        };
        while x0 < end {
            let x1 = (x0 + step).min(end);
            let p1 = self.passes(x1);
            if p1 != p0 {
                let e = edge(x0, x1, p0);
                if p1 {
                    lo = Some(e);
                } else if let Some(l) = lo.take() {
                    bands.push(Band {
                        lo_rad_s: self.omega(l),
                        hi_rad_s: self.omega(e),
                    });
                }
            }
            x0 = x1;
            p0 = p1;
        }
        if let Some(l) = lo {
            bands.push(Band {
                lo_rad_s: self.omega(l),
                hi_rad_s: self.omega(end),
            });
        }
        bands
    }

    /// The frequencies below `max_rad_s` at which a Bloch wave has propagation constant `mu`
    /// (a ring of N spans vibrates at these for μ = 2πj/N)  [rad/s].
    pub fn frequencies_at(&self, mu: f64, max_rad_s: f64) -> Vec<f64> {
        let z = 2.0 * mu.cos();
        let g = |eps: f64| match self.support {
            Support::Rigid => 2.0 * rigid_cos_mu(eps) - z,
            Support::Pillar { .. } => {
                let (c1, c0) = self.pillar_quadratic(eps, false);
                (z * z - c1 * z + c0).re
            }
        };
        let end = self.eps(max_rad_s);
        let mut out: Vec<f64> = super::scan_roots(g, 1e-3, end, Some(end), usize::MAX)
            .into_iter()
            .map(|e| self.omega(e))
            .collect();
        out.sort_by(f64::total_cmp);
        out
    }

    /// The critical speeds of a moving constant load from the pass bands below `max_rad_s` and
    /// the branches 2πn ± μ with n ≤ `harmonics`: band by band, fastest first in each.
    pub fn critical_speeds(&self, max_rad_s: f64, harmonics: usize) -> Vec<Critical> {
        let bands = self.bands(max_rad_s);
        let mut out: Vec<Critical> = Vec::new();
        let waves = match self.support {
            Support::Rigid => 1,
            Support::Pillar { .. } => 2,
        };
        for (bi, b) in bands.iter().enumerate() {
            let (e0, e1) = (self.eps(b.lo_rad_s), self.eps(b.hi_rad_s));
            let n = 2000;
            let grid: Vec<f64> = (0..=n)
                .map(|i| e0 + (e1 - e0) * i as f64 / n as f64)
                .collect();
            let mus: Vec<Vec<f64>> = grid.iter().map(|&e| self.real_mu(e)).collect();
            for w in 0..waves {
                for h in 0..=harmonics {
                    for sign in [1i8, -1] {
                        if h == 0 && sign < 0 {
                            continue;
                        }
                        let speed = |eps: f64, mu: f64| {
                            let me = std::f64::consts::TAU * h as f64 + sign as f64 * mu;
                            self.omega(eps) * self.span_m / me
                        };
                        let v: Vec<f64> = grid
                            .iter()
                            .zip(&mus)
                            .map(|(&e, m)| {
                                let mu = m[w];
                                if mu.is_finite() && (h > 0 || mu > 1e-9) {
                                    speed(e, mu)
                                } else {
                                    f64::NAN
                                }
                            })
                            .collect();
                        for i in 1..n {
                            let (a, m, c) = (v[i - 1], v[i], v[i + 1]);
                            if !(a.is_finite() && m.is_finite() && c.is_finite()) {
                                continue;
                            }
                            let max = m > a && m >= c;
                            let min = m < a && m <= c;
                            if !(max || min) {
                                continue;
                            }
                            let f = |e: f64| {
                                let mu = self.real_mu(e)[w];
                                let s = speed(e, mu);
                                if max {
                                    -s
                                } else {
                                    s
                                }
                            };
                            let (mut lo, mut hi) = (grid[i - 1], grid[i + 1]);
                            let g = 0.5 * (5f64.sqrt() - 1.0);
                            for _ in 0..80 {
                                let (x, y) = (hi - g * (hi - lo), lo + g * (hi - lo));
                                let (fx, fy) = (f(x), f(y));
                                if !(fx.is_finite() && fy.is_finite()) {
                                    break;
                                }
                                if fx < fy {
                                    hi = y;
                                } else {
                                    lo = x;
                                }
                            }
                            let e = 0.5 * (lo + hi);
                            let mu = self.real_mu(e)[w];
                            let s = speed(e, mu);
                            if s.is_finite() {
                                out.push(Critical {
                                    speed_m_s: s,
                                    frequency_hz: self.omega(e) / std::f64::consts::TAU,
                                    mu,
                                    harmonic: h,
                                    sign,
                                    band: bi,
                                });
                            }
                        }
                    }
                }
            }
        }
        out.sort_by(|a, b| {
            a.band
                .cmp(&b.band)
                .then(b.speed_m_s.total_cmp(&a.speed_m_s))
        });
        out
    }

    /// The pass band (0-based) holding `omega_rad_s`, if any.
    pub fn band_of(bands: &[Band], omega_rad_s: f64) -> Option<usize> {
        bands
            .iter()
            .position(|b| omega_rad_s >= b.lo_rad_s && omega_rad_s <= b.hi_rad_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rigid() -> PeriodicLine {
        PeriodicLine {
            ei: 1.0e10,
            mass_per_m: 2000.0,
            span_m: 30.0,
            support: Support::Rigid,
        }
    }

    #[test]
    fn the_pillar_quadratic_tends_to_the_rigid_line() {
        // Very stiff pillars: one of the two waves is the rigid line's.
        let mut p = rigid();
        p.support = Support::Pillar {
            stiffness_n_m: 1e16,
            damping_n_s_m: 0.0,
        };
        for eps in [3.5, 4.0, 4.5, 7.0] {
            let r = rigid_cos_mu(eps);
            let z = p.z_at(eps, false);
            let best = z
                .iter()
                .map(|z| (z.re / 2.0 - r).abs())
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-4, "ε {eps}: rigid {r}, pillars {z:?}");
        }
    }

    #[test]
    fn krylov_at_zero_is_the_identity() {
        assert_eq!(krylov(0.0), [1.0, 0.0, 0.0, 0.0]);
    }
}

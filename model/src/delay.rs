//! The loop with a dead time τ: ẋ(t) = A₀ x(t) + A₁ x(t − τ), A₁ of rank one, as a
//! quasi-polynomial p(s) − e^{−sτ} n(s) = 0, in two placements of the delay:
//!
//! - [`Placement::Output`]: the controller's output is delayed, u(t) = Kᵀ x(t − τ) — the
//!   co-simulation's actuator link, what `study delay` injects. A₀ is the loop with the
//!   voltage held, A₁ = b Kᵀ.
//! - [`Placement::Thesis`]: the thesis's eqs. 9.5–9.7 — every term of the current equation
//!   that depends on the mechanical states (J₃₁, J₃₂ of the closed-loop Jacobian: the control
//!   law *and* the gap's effect on the coil, back-EMF included) is delayed, only the current's
//!   own term J₃₃ is not. A₀ is the closed-loop Jacobian with those entries removed, A₁ = e_i cᵀ
//!   holds them.
//!
//! The rightmost characteristic roots come from a Chebyshev collocation of the delay
//! equation's infinitesimal generator (Breda, Maset & Vermiglio, SIAM J. Sci. Comput. 27, 2005),
//! each refined by Newton on the scalar characteristic function; the delay at which the
//! rightmost root crosses the imaginary axis is the exact margin of
//! [`crate::analysis::margin_of_quasi_polynomial`].

use crate::analysis::{
    eigenvalues, faddeev_leverrier, margin_of_quasi_polynomial, AnalysisError, Complex,
    DelayMargin, Gains, Linear,
};
use crate::model::I;
use crate::poly::Poly;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// Where the dead time sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// On the controller output (the co-simulation's actuator link).
    Output,
    /// On the current equation's dependence on gap and rate (thesis eqs. 9.5–9.7).
    Thesis,
}

impl Placement {
    /// What the placement means, for output.
    pub fn meaning(self) -> &'static str {
        match self {
            Self::Output => "dead time on the controller output, u(t) = K·x(t − τ) (the co-simulation's actuator link)",
            Self::Thesis => "thesis eqs. 9.5–9.7: the current equation's gap and gap-rate terms delayed (control law and back-EMF alike), the current's own term not",
        }
    }
}

impl std::str::FromStr for Placement {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "output" => Ok(Self::Output),
            "thesis" => Ok(Self::Thesis),
            _ => Err(format!("`{s}`: expected output or thesis")),
        }
    }
}

/// ẋ = A₀x + A₁x(t − τ) with A₁ = r cᵀ, and its quasi-polynomial p(s) − e^{−sτ} n(s).
#[derive(Debug, Clone)]
pub struct DelayedLoop {
    /// Undelayed part.
    pub a0: DMatrix<f64>,
    /// Delayed part (rank one).
    pub a1: DMatrix<f64>,
    /// det(sI − A₀).
    pub p: Poly,
    /// cᵀ adj(sI − A₀) r.
    pub n: Poly,
    /// Gains (for messages).
    pub gains: Gains,
}

impl DelayedLoop {
    /// The loop of `lin` at gains `g` with the delay placed as asked.
    pub fn new(lin: &Linear, g: Gains, placement: Placement) -> Result<Self, AnalysisError> {
        if !lin.has_input {
            return Err(AnalysisError::NoInput {
                kind: "rigid-fixed-current",
            });
        }
        let n = lin.a0.nrows();
        let (a0, r, c) = match placement {
            Placement::Output => {
                let k = &lin.kp_row * g.kp + &lin.kd_row * g.kd + &lin.ki_row * g.ki;
                (lin.a0.clone(), lin.b.clone(), k)
            }
            Placement::Thesis => {
                let ri = lin
                    .states
                    .iter()
                    .position(|&s| s == I)
                    .expect("a loop with an input has a current");
                let mut a0 = lin.closed_matrix(g);
                let mut c = DVector::zeros(n);
                for col in 0..n {
                    if col != ri {
                        c[col] = a0[(ri, col)];
                        a0[(ri, col)] = 0.0;
                    }
                }
                let mut r = DVector::zeros(n);
                r[ri] = 1.0;
                (a0, r, c)
            }
        };
        let (p, adj) = faddeev_leverrier(&a0);
        let mut nc = vec![0.0; n];
        for (j, m) in adj.iter().enumerate() {
            nc[n - 1 - j] = c.dot(&(m * &r));
        }
        Ok(Self {
            a1: &r * c.transpose(),
            a0,
            p,
            n: Poly(nc),
            gains: g,
        })
    }

    /// The exact delay margin of this placement (and its Taylor figure).
    pub fn margin(&self) -> Result<DelayMargin, AnalysisError> {
        margin_of_quasi_polynomial(&self.p, &self.n, self.gains)
    }

    /// h(s) = p(s) − e^{−sτ} n(s) and h′(s).
    pub fn characteristic(&self, s: Complex<f64>, tau: f64) -> (Complex<f64>, Complex<f64>) {
        let e = (-s * tau).exp();
        let (n, dn) = (self.n.eval(s), self.n.derivative().eval(s));
        (
            self.p.eval(s) - e * n,
            self.p.derivative().eval(s) + e * (n * tau - dn),
        )
    }

    /// The rightmost characteristic roots at delay τ: eigenvalues of the generator collocated
    /// on `nodes` + 1 Chebyshev points of [−τ, 0], each refined by Newton on h(s); roots that
    /// do not converge are dropped, duplicates merged. Sorted by real part, largest first; at
    /// most `count`. τ = 0 gives the eigenvalues of A₀ + A₁.
    pub fn rightmost_roots(&self, tau: f64, nodes: usize, count: usize) -> Vec<Complex<f64>> {
        let n = self.a0.nrows();
        let mut cand = if tau <= 0.0 {
            eigenvalues(&(&self.a0 + &self.a1))
        } else {
            let m = nodes.max(4);
            eigenvalues(&generator(&self.a0, &self.a1, tau, m))
        };
        cand.sort_by(|a, b| b.re.total_cmp(&a.re));
        let mut out: Vec<Complex<f64>> = Vec::new();
        for c in cand.into_iter().take((4 * count).max(n + 2)) {
            let Some(r) = self.newton(c, tau) else {
                continue;
            };
            if out
                .iter()
                .any(|o| (o - r).norm() <= 1e-7 * r.norm().max(1.0))
            {
                continue;
            }
            out.push(r);
        }
        out.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
        out.truncate(count);
        out
    }

    fn newton(&self, mut s: Complex<f64>, tau: f64) -> Option<Complex<f64>> {
        for _ in 0..50 {
            let (h, dh) = self.characteristic(s, tau);
            if dh.norm() == 0.0 {
                return None;
            }
            let step = h / dh;
            s -= step;
            if !(s.re.is_finite() && s.im.is_finite()) {
                return None;
            }
            if step.norm() <= 1e-13 * s.norm().max(1.0) {
                return Some(s);
            }
        }
        let (h, _) = self.characteristic(s, tau);
        let scale = self.p.eval(s).norm().max(1.0);
        (h.norm() < 1e-9 * scale).then_some(s)
    }

    /// Real part of the rightmost root at τ.
    pub fn abscissa(&self, tau: f64, nodes: usize) -> Option<f64> {
        self.rightmost_roots(tau, nodes, 1).first().map(|c| c.re)
    }
}

/// The collocated generator on the Chebyshev points θ_j = (τ/2)(cos(jπ/M) − 1), j = 0…M:
/// rows j ≥ 1 differentiate the interpolant, row 0 is the equation A₀ x(0) + A₁ x(−τ).
fn generator(a0: &DMatrix<f64>, a1: &DMatrix<f64>, tau: f64, m: usize) -> DMatrix<f64> {
    let n = a0.nrows();
    let d = cheb_diff(m, tau);
    let size = n * (m + 1);
    let mut g = DMatrix::zeros(size, size);
    for r in 0..n {
        for c in 0..n {
            g[(r, c)] = a0[(r, c)];
            g[(r, m * n + c)] += a1[(r, c)];
        }
    }
    for j in 1..=m {
        for k in 0..=m {
            let v = d[(j, k)];
            if v != 0.0 {
                for r in 0..n {
                    g[(j * n + r, k * n + r)] = v;
                }
            }
        }
    }
    g
}

/// Chebyshev differentiation matrix (Trefethen, Spectral Methods in MATLAB, cheb.m) on
/// x_j = cos(jπ/M), scaled to θ = (τ/2)(x − 1) ∈ [−τ, 0].
fn cheb_diff(m: usize, tau: f64) -> DMatrix<f64> {
    let x: Vec<f64> = (0..=m)
        .map(|j| (std::f64::consts::PI * j as f64 / m as f64).cos())
        .collect();
    let c = |j: usize| {
        (if j == 0 || j == m { 2.0 } else { 1.0 }) * if j.is_multiple_of(2) { 1.0 } else { -1.0 }
    };
    let mut d = DMatrix::zeros(m + 1, m + 1);
    for i in 0..=m {
        for j in 0..=m {
            if i != j {
                d[(i, j)] = c(i) / c(j) / (x[i] - x[j]);
            }
        }
    }
    for i in 0..=m {
        let s: f64 = (0..=m).filter(|&j| j != i).map(|j| d[(i, j)]).sum();
        d[(i, i)] = -s;
    }
    d * (2.0 / tau)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẋ = −a x(t − τ): roots of s + a e^{−sτ} = 0; the rightmost pair crosses at
    /// τ = π/(2a) with ω = a (Hayes), and at aτ = 1/e there is a double real root s = −1/τ.
    #[test]
    fn scalar_delay_equation_has_its_known_roots() {
        let a = 3.0;
        let l = DelayedLoop {
            a0: DMatrix::from_element(1, 1, 0.0),
            a1: DMatrix::from_element(1, 1, -a),
            p: Poly(vec![0.0, 1.0]),
            n: Poly(vec![-a]),
            gains: Gains {
                kp: 0.0,
                kd: 0.0,
                ki: 0.0,
            },
        };
        let tc = std::f64::consts::PI / (2.0 * a);
        let r = l.rightmost_roots(tc, 30, 2);
        assert!(
            r[0].re.abs() < 1e-10 && (r[0].im.abs() - a).abs() < 1e-10,
            "{r:?}"
        );
        assert!(l.abscissa(0.9 * tc, 30).unwrap() < 0.0);
        assert!(l.abscissa(1.1 * tc, 30).unwrap() > 0.0);
        // Lambert W: every root satisfies s = W_k(−aτ)/τ; check the residual of the principal
        // branch's at aτ = 0.2 against W₀(−0.2) = −0.259171101819074 (tabulated).
        let tau = 0.2 / a;
        let r = l.rightmost_roots(tau, 30, 1);
        assert!((r[0].re - (-0.259171101819074 / tau)).abs() < 1e-9, "{r:?}");
        assert_eq!(r[0].im, 0.0);
    }

    /// Growth of ẋ = A₀x + A₁x(t − τ) by the method of steps (Heun, τ a whole number of
    /// steps, so the history is read at grid points): an integration that shares nothing
    /// with the quasi-polynomial.
    fn simulated_growth(l: &DelayedLoop, tau: f64, t_end: f64) -> f64 {
        const K: usize = 10;
        let n = l.a0.nrows();
        let h = tau / K as f64;
        let steps = (t_end / h) as usize;
        let (a0, a1) = (&l.a0, &l.a1);
        let f = |x: &[f64; 6], xd: &[f64; 6]| {
            let mut d = [0.0; 6];
            for r in 0..n {
                for c in 0..n {
                    d[r] += a0[(r, c)] * x[c] + a1[(r, c)] * xd[c];
                }
            }
            d
        };
        // ring[j] = x(t − τ + j h), j = 0…K; the last is x(t).
        let mut ring = vec![[0.0; 6]; K + 1];
        ring[K][0] = 1e-6;
        let mut head = 0usize; // index of x(t − τ)
        let (mut peak_a, mut peak_b) = (0.0f64, 0.0f64);
        for i in 0..steps {
            let x = ring[(head + K) % (K + 1)];
            let k1 = f(&x, &ring[head]);
            let mut xp = [0.0; 6];
            for r in 0..n {
                xp[r] = x[r] + h * k1[r];
            }
            let k2 = f(&xp, &ring[(head + 1) % (K + 1)]);
            let mut xn = x;
            for r in 0..n {
                xn[r] += 0.5 * h * (k1[r] + k2[r]);
            }
            // x(t − τ) is no longer needed: its slot takes x(t + h).
            ring[head] = xn;
            head = (head + 1) % (K + 1);
            let m = xn.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if i > steps / 2 && i <= 3 * steps / 4 {
                peak_a = peak_a.max(m);
            } else if i > 3 * steps / 4 {
                peak_b = peak_b.max(m);
            }
        }
        (peak_b / peak_a).ln() / (t_end / 4.0)
    }

    /// The thesis placement's margin (rigid thesis loop and a coupled one) against the method
    /// of steps: decaying 10 % below it, growing 10 % above, at the rate the rightmost root says.
    #[test]
    fn thesis_placement_margin_against_the_method_of_steps() {
        for over in [
            &[][..],
            &[
                "model.kind=coupled",
                "controller.kp=40000",
                "controller.kd=56000",
            ][..],
        ] {
            let ov: Vec<String> = over.iter().map(|s| s.to_string()).collect();
            let s = crate::Scenario::from_toml_str("", "t", &ov).unwrap();
            let m = crate::model::Model::from_scenario(&s);
            let lin = Linear::of(&m);
            let l = DelayedLoop::new(&lin, Gains::of(&m), Placement::Thesis).unwrap();
            let tau = l.margin().unwrap().delay_margin_s.unwrap();
            for f in [0.9, 1.1] {
                let want = l.abscissa(f * tau, 40).unwrap();
                let got = simulated_growth(&l, f * tau, 16.0 / want.abs());
                assert!(
                    want.signum() == got.signum(),
                    "{over:?} {f}: {got} vs {want}"
                );
                assert!(
                    (got - want).abs() < 0.1 * want.abs(),
                    "{over:?} {f}: {got} vs {want}"
                );
            }
        }
    }
}

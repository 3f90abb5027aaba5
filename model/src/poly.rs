//! Real polynomials with ascending coefficients, their values on the imaginary axis, roots,
//! and the Liénard–Chipart stability test.

use nalgebra::{Complex, DMatrix};

/// p(s) = Σ c[k] s^k, ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct Poly(pub Vec<f64>);

impl Poly {
    /// Degree after dropping exact zero leading coefficients (the zero polynomial has degree 0).
    pub fn degree(&self) -> usize {
        self.0.iter().rposition(|&c| c != 0.0).unwrap_or(0)
    }

    /// Coefficient of s^k (0 beyond the stored ones).
    pub fn coeff(&self, k: usize) -> f64 {
        self.0.get(k).copied().unwrap_or(0.0)
    }

    /// a + λ b.
    pub fn axpy(a: &Poly, lambda: f64, b: &Poly) -> Poly {
        let n = a.0.len().max(b.0.len());
        Poly((0..n).map(|k| a.coeff(k) + lambda * b.coeff(k)).collect())
    }

    /// s · p.
    pub fn shift(&self) -> Poly {
        let mut v = vec![0.0];
        v.extend_from_slice(&self.0);
        Poly(v)
    }

    /// Product.
    pub fn mul(&self, o: &Poly) -> Poly {
        let mut v = vec![0.0; self.0.len() + o.0.len() - 1];
        for (i, a) in self.0.iter().enumerate() {
            for (j, b) in o.0.iter().enumerate() {
                v[i + j] += a * b;
            }
        }
        Poly(v)
    }

    /// p(s) at a complex point (Horner).
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        self.0
            .iter()
            .rev()
            .fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
    }

    /// p(x) at a real point.
    pub fn eval_real(&self, x: f64) -> f64 {
        self.0.iter().rev().fold(0.0, |acc, &c| acc * x + c)
    }

    /// (Re p(jω), Im p(jω)) as polynomials in ω.
    pub fn on_imaginary_axis(&self) -> (Poly, Poly) {
        let n = self.0.len();
        let mut re = vec![0.0; n.max(1)];
        let mut im = vec![0.0; n.max(1)];
        for (k, &c) in self.0.iter().enumerate() {
            // j^k = 1, j, -1, -j
            match k % 4 {
                0 => re[k] = c,
                1 => im[k] = c,
                2 => re[k] = -c,
                _ => im[k] = -c,
            }
        }
        (Poly(re), Poly(im))
    }

    /// Keeps the coefficients of the even powers: q(ν) with p(ω) = q(ω²) for even p.
    pub fn even_part_in_square(&self) -> Poly {
        Poly(self.0.iter().step_by(2).copied().collect())
    }

    /// For odd p: q(ν) with p(ω) = ω q(ω²).
    pub fn odd_part_in_square(&self) -> Poly {
        Poly(self.0.iter().skip(1).step_by(2).copied().collect())
    }

    /// All complex roots: eigenvalues of the companion matrix of the polynomial with its
    /// variable scaled to balance the coefficients, each polished by Newton's method.
    pub fn roots(&self) -> Vec<Complex<f64>> {
        let mut c = self.0.clone();
        let n = self.degree();
        c.truncate(n + 1);
        // Roots at zero.
        let zeros = c.iter().position(|&v| v != 0.0).unwrap_or(0);
        let mut out = vec![Complex::new(0.0, 0.0); zeros];
        let c: Vec<f64> = c[zeros..].to_vec();
        let m = c.len() - 1;
        if m == 0 {
            return out;
        }
        // Scale s = σ x so that the end coefficients are of equal size.
        let sigma = (c[0].abs() / c[m].abs()).powf(1.0 / m as f64);
        let scaled: Vec<f64> = c
            .iter()
            .enumerate()
            .map(|(k, v)| v * sigma.powi(k as i32) / c[m] / sigma.powi(m as i32))
            .collect();
        let mut comp = DMatrix::<f64>::zeros(m, m);
        for k in 0..m {
            comp[(0, k)] = -scaled[m - 1 - k];
        }
        for k in 1..m {
            comp[(k, k - 1)] = 1.0;
        }
        let p = Poly(c);
        for r in crate::linalg::try_eigenvalues(&comp)
            .unwrap_or_default()
            .iter()
        {
            let mut s = r * sigma;
            let dp = p.derivative();
            for _ in 0..4 {
                let d = dp.eval(s);
                if d.norm() == 0.0 {
                    break;
                }
                let step = p.eval(s) / d;
                if !step.re.is_finite() || !step.im.is_finite() {
                    break;
                }
                s -= step;
            }
            out.push(s);
        }
        out
    }

    /// dp/ds.
    pub fn derivative(&self) -> Poly {
        if self.0.len() <= 1 {
            return Poly(vec![0.0]);
        }
        Poly(
            self.0
                .iter()
                .enumerate()
                .skip(1)
                .map(|(k, c)| k as f64 * c)
                .collect(),
        )
    }

    /// Positive real roots, accepted where the imaginary part is small and refined on the real
    /// line; a root of even multiplicity that only touches zero may come back twice.
    pub fn positive_real_roots(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self
            .roots()
            .into_iter()
            .filter(|r| r.re > 0.0 && r.im.abs() <= 1e-6 * r.norm())
            .map(|r| self.polish_real(r.re))
            .collect();
        v.sort_by(f64::total_cmp);
        v
    }

    fn polish_real(&self, mut x: f64) -> f64 {
        let dp = self.derivative();
        for _ in 0..8 {
            let d = dp.eval_real(x);
            if d == 0.0 {
                break;
            }
            let nx = x - self.eval_real(x) / d;
            if !nx.is_finite() || nx <= 0.0 {
                break;
            }
            if (nx - x).abs() <= 1e-15 * x.abs() {
                x = nx;
                break;
            }
            x = nx;
        }
        x
    }

    /// Liénard–Chipart: all roots in the open left half plane iff every coefficient has the sign
    /// of the leading one and the Hurwitz determinants Δ_{n−1}, Δ_{n−3}, … are positive. The
    /// variable is scaled first so that the determinants are well conditioned.
    pub fn is_hurwitz(&self) -> bool {
        let n = self.degree();
        if n == 0 {
            return false;
        }
        let lead = self.0[n];
        let c: Vec<f64> = self.0[..=n].iter().map(|v| v / lead).collect();
        if c.iter().any(|&v| v <= 0.0) {
            return false;
        }
        let sigma = c[0].powf(1.0 / n as f64);
        let c: Vec<f64> = c
            .iter()
            .enumerate()
            .map(|(k, v)| v * sigma.powi(k as i32) / c[0])
            .collect();
        // a_k = c_{n−k}; Hurwitz matrix H[i][j] = a_{2j−i+1} (0-based i, j).
        let a = |k: i64| -> f64 {
            if (0..=n as i64).contains(&k) {
                c[n - k as usize]
            } else {
                0.0
            }
        };
        let mut k = n as i64 - 1;
        while k >= 1 {
            let m = DMatrix::<f64>::from_fn(k as usize, k as usize, |i, j| {
                a(2 * j as i64 - i as i64 + 1)
            });
            if m.determinant() <= 0.0 {
                return false;
            }
            k -= 2;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from_roots(r: &[f64]) -> Poly {
        r.iter()
            .fold(Poly(vec![1.0]), |p, &x| p.mul(&Poly(vec![-x, 1.0])))
    }

    #[test]
    fn roots_of_a_badly_scaled_polynomial() {
        let p = from_roots(&[-0.7243, -51.5155, 50.791, -257.0, 4000.0]);
        let mut r: Vec<f64> = p.roots().iter().map(|c| c.re).collect();
        r.sort_by(f64::total_cmp);
        for (a, b) in r.iter().zip([-257.0, -51.5155, -0.7243, 50.791, 4000.0]) {
            assert!((a - b).abs() < 1e-9 * b.abs().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn lienard_chipart_agrees_with_the_roots() {
        // (s+1)(s²+0.1s+100)(s+3): stable; flip the damping of the pair: unstable.
        let stable = from_roots(&[-1.0, -3.0]).mul(&Poly(vec![100.0, 0.1, 1.0]));
        let unstable = from_roots(&[-1.0, -3.0]).mul(&Poly(vec![100.0, -0.1, 1.0]));
        assert!(stable.is_hurwitz());
        assert!(!unstable.is_hurwitz());
        // All coefficients positive yet unstable: s³ + s² + s + 2.
        assert!(!Poly(vec![2.0, 1.0, 1.0, 1.0]).is_hurwitz());
        assert!(Poly(vec![0.5, 1.0, 1.0, 1.0]).is_hurwitz());
    }

    #[test]
    fn imaginary_axis_split() {
        let p = Poly(vec![1.0, 2.0, 3.0, 4.0]);
        let (re, im) = p.on_imaginary_axis();
        let w = 1.7;
        let v = p.eval(Complex::new(0.0, w));
        assert!((re.eval_real(w) - v.re).abs() < 1e-12 && (im.eval_real(w) - v.im).abs() < 1e-12);
    }
}

//! The continuous algebraic Riccati equation and the linear-quadratic regulator built on it.
//!
//! AᵀX + XA − XBR⁻¹BᵀX + Q = 0 has, for (A, B) stabilisable and (A, Q^½) detectable, one
//! symmetric solution X ≥ 0 that makes A − BK stable with K = R⁻¹BᵀX (Kalman 1960; Anderson &
//! Moore, *Optimal Control: Linear Quadratic Methods*, 1989, §3.3). It is found here by the
//! matrix sign function of the Hamiltonian H = [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]] (Roberts 1971,
//! Int. J. Control 32(4), 1980; Gardiner & Laub, Int. J. Control 44(3), 1986): the Newton
//! iteration Z ← (Z/c + cZ⁻¹)/2 with determinant scaling c = |det Z|^{1/2n} converges to
//! W = sign(H), whose eigenvalue −1 subspace is H's stable one, spanned by [I; X]; so
//! [W₁₂; W₂₂ + I] X = −[W₁₁ + I; W₂₁], solved in the least-squares sense.

use nalgebra::DMatrix;

/// Why the Riccati equation has no stabilising solution here.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RiccatiError {
    /// The matrices do not fit together.
    #[error("shapes do not fit: {0}")]
    Shape(String),
    /// A non-finite entry.
    #[error("a matrix has a non-finite entry")]
    NotFinite,
    /// R is not positive definite.
    #[error("R is not positive definite")]
    WeightR,
    /// The Hamiltonian has eigenvalues on (or next to) the imaginary axis: (A, B) not
    /// stabilisable or (A, Q^½) not detectable.
    #[error("no stabilising solution: the Hamiltonian has eigenvalues on the imaginary axis (a mode neither the input can move nor the weights see)")]
    ImaginaryAxis,
}

/// The stabilising solution X of AᵀX + XA − XBR⁻¹BᵀX + Q = 0.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n || b.nrows() != n || q.shape() != (n, n) || r.shape() != (m, m) {
        return Err(RiccatiError::Shape(format!(
            "A {:?}, B {:?}, Q {:?}, R {:?}",
            a.shape(),
            b.shape(),
            q.shape(),
            r.shape()
        )));
    }
    if [a, b, q, r]
        .iter()
        .any(|x| x.iter().any(|v| !v.is_finite()))
    {
        return Err(RiccatiError::NotFinite);
    }
    let rs = (r + r.transpose()) * 0.5;
    let rinv = rs
        .clone()
        .cholesky()
        .ok_or(RiccatiError::WeightR)?
        .inverse();
    let g = b * &rinv * b.transpose();
    let qs = (q + q.transpose()) * 0.5;
    let mut z = DMatrix::<f64>::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-&qs));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let dim = (2 * n) as f64;
    let mut converged = false;
    for _ in 0..200 {
        let lu = z.clone().lu();
        // |det Z|^{1/2n} from the LU factors' logarithms (the determinant itself overflows).
        let logdet: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
        if !logdet.is_finite() {
            return Err(RiccatiError::ImaginaryAxis);
        }
        let zinv = lu.try_inverse().ok_or(RiccatiError::ImaginaryAxis)?;
        let c = (logdet / dim).exp();
        let next = (&z / c + zinv * c) * 0.5;
        let change = (&next - &z).abs().sum() / next.abs().sum().max(f64::MIN_POSITIVE);
        z = next;
        if z.iter().any(|v| !v.is_finite()) {
            return Err(RiccatiError::ImaginaryAxis);
        }
        if change < 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(RiccatiError::ImaginaryAxis);
    }
    let w11 = z.view((0, 0), (n, n)).into_owned();
    let w12 = z.view((0, n), (n, n)).into_owned();
    let w21 = z.view((n, 0), (n, n)).into_owned();
    let w22 = z.view((n, n), (n, n)).into_owned();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&w12);
    lhs.view_mut((n, 0), (n, n)).copy_from(&(w22 + &eye));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(w11 + &eye)));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-w21));
    let x = lhs
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .map_err(|_| RiccatiError::ImaginaryAxis)?;
    let x = (&x + x.transpose()) * 0.5;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(RiccatiError::ImaginaryAxis);
    }
    Ok(x)
}

/// The residual AᵀX + XA − XBR⁻¹BᵀX + Q.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> DMatrix<f64> {
    let rinv = r
        .clone()
        .try_inverse()
        .unwrap_or_else(|| r.clone() * f64::NAN);
    a.transpose() * x + x * a - x * b * rinv * b.transpose() * x + q
}

/// The LQR gain K = R⁻¹BᵀX of the state feedback u = −Kx that minimises ∫(xᵀQx + uᵀRu)dt
/// on ẋ = Ax + Bu.
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    let x = care(a, b, q, r)?;
    let rinv = r.clone().try_inverse().ok_or(RiccatiError::WeightR)?;
    Ok(rinv * b.transpose() * x)
}

/// The steady-state Kalman–Bucy gain L = PCᵀV⁻¹ of the observer x̂̇ = Ax̂ + Bu + L(y − Cx̂)
/// for process noise of intensity W (on ẋ) and measurement noise of intensity V; P solves
/// the dual equation AP + PAᵀ − PCᵀV⁻¹CP + W = 0 (Kalman & Bucy 1961).
pub fn kalman(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    v: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    let p = care(&a.transpose(), &c.transpose(), w, v)?;
    let vinv = v.clone().try_inverse().ok_or(RiccatiError::WeightR)?;
    Ok(p * c.transpose() * vinv)
}

/// The zero-order-hold discretisation over `t` of ẋ = Fx + Gw with w held: Φ = e^{Ft},
/// Γ = ∫₀ᵗ e^{Fs} ds G, from the exponential of [[F, G], [0, 0]] t (Van Loan 1978).
pub fn zoh(f: &DMatrix<f64>, g: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = f.nrows();
    let m = g.ncols();
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(f * t));
    aug.view_mut((0, n), (n, m)).copy_from(&(g * t));
    let e = aug.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Scalar: 2ax − b²x²/r + q = 0 → x = r(a + √(a² + b²q/r))/b², for a stable and an
    /// unstable a.
    #[test]
    fn scalar_riccati_closed_form() {
        for &(a, b, q, r) in &[
            (3.0, 2.0, 5.0, 0.5),
            (-1.5, 0.3, 2.0, 7.0),
            (40.0, -1e-3, 1e6, 1e-6),
        ] {
            let x = care(
                &DMatrix::from_element(1, 1, a),
                &DMatrix::from_element(1, 1, b),
                &DMatrix::from_element(1, 1, q),
                &DMatrix::from_element(1, 1, r),
            )
            .unwrap()[(0, 0)];
            let want = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
            assert_relative_eq!(x, want, max_relative = 1e-10);
        }
    }

    /// The double integrator with Q = I, R = 1: X = [[√3, 1], [1, √3]], K = [1, √3]
    /// (Anderson & Moore, example 3.3-style closed form: x₁₂² = 1, 2x₁₂ = x₂₂² − 1).
    #[test]
    fn double_integrator_closed_form() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        let x = care(&a, &b, &q, &r).unwrap();
        let s3 = 3f64.sqrt();
        assert_relative_eq!(
            x,
            DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]),
            epsilon = 1e-12
        );
        let k = lqr(&a, &b, &q, &r).unwrap();
        assert_relative_eq!(
            k,
            DMatrix::from_row_slice(1, 2, &[1.0, s3]),
            epsilon = 1e-12
        );
    }

    /// A levitated magnet's shape (one unstable pole, states of very different sizes): the
    /// residual vanishes and A − BK is stable.
    #[test]
    fn unstable_third_order_solution_stabilises() {
        let a =
            DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 1300.0, 0.0, -0.13, 0.0, 80.0, -9.0]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 0.8]);
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1e6, 1.0, 1e-4]));
        let r = DMatrix::from_element(1, 1, 1e-6);
        let x = care(&a, &b, &q, &r).unwrap();
        let res = care_residual(&a, &b, &q, &r, &x);
        assert!(res.abs().max() < 1e-8 * x.abs().max(), "{res}");
        let k = lqr(&a, &b, &q, &r).unwrap();
        let cl = &a - &b * &k;
        for l in crate::linalg::eigenvalues(&cl) {
            assert!(l.re < 0.0, "{l}");
        }
    }

    /// A mode the input cannot move and the weights do not see, on the imaginary axis, has no
    /// stabilising solution: refused.
    #[test]
    fn undetectable_oscillator_is_refused() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -4.0, 0.0]);
        let b = DMatrix::zeros(2, 1);
        let q = DMatrix::zeros(2, 2);
        let r = DMatrix::identity(1, 1);
        assert!(care(&a, &b, &q, &r).is_err());
    }

    /// Zero-order hold of a scalar: Φ = e^{ft}, Γ = (e^{ft} − 1) g / f.
    #[test]
    fn zoh_of_a_scalar() {
        let (p, g) = zoh(
            &DMatrix::from_element(1, 1, -3.0),
            &DMatrix::from_element(1, 1, 2.0),
            0.1,
        );
        assert_relative_eq!(p[(0, 0)], (-0.3f64).exp(), max_relative = 1e-14);
        assert_relative_eq!(
            g[(0, 0)],
            ((-0.3f64).exp() - 1.0) * 2.0 / -3.0,
            max_relative = 1e-13
        );
    }
}

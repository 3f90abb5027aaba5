//! Linear algebra the analyses share, with the bounds nalgebra leaves out.

use nalgebra::{Complex, DMatrix};

/// Eigenvalues by the real Schur decomposition with a bound on its QR iterations, `None` for a
/// matrix with a non-finite entry or one that does not converge. nalgebra's
/// `complex_eigenvalues` iterates without a bound: a sampled loop whose period lets the
/// unstable pole grow by e^{500} (`controller.period_ticks` = 10⁶) never returned.
pub fn try_eigenvalues(m: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    if m.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let n = m.nrows().max(1);
    // Clustered eigenvalues (a vehicle's alike modules give fourfold ones) can keep the QR
    // iteration from deflating at ε: then a looser deflation, still 10⁻¹² relative.
    [f64::EPSILON, 1e-13, 1e-12].iter().find_map(|&eps| {
        nalgebra::linalg::Schur::try_new(m.clone(), eps, 2000 * n)
            .map(|s| s.complex_eigenvalues().iter().copied().collect())
    })
}

/// Eigenvalues sorted by real part, then imaginary part (NaN for a matrix whose eigenvalues
/// cannot be computed: [`try_eigenvalues`]).
pub fn eigenvalues(m: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let mut v =
        try_eigenvalues(m).unwrap_or_else(|| vec![Complex::new(f64::NAN, f64::NAN); m.nrows()]);
    v.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    v
}

//! The spans' lateral bending under the guidance pair (`guideway.lateral_modes`,
//! docs/LATERAL-MODEL.md, "The spans' lateral bending"): how the pair's forces load the rails,
//! what of the rails' deflection the pair sees, and the linear loop of the sway and the
//! spans' lateral modes together.
//!
//! The pair stands for the guidance of its share m_g/m of the body at every magnet station:
//! at station j (share s_j of the weight, Σ s_j = 1) the rails carry −(F_g + F_lev)·(m/m_g)·s_j,
//! and the pair sees the rails displaced by w̄ = Σ s_j w(x_j). The same weights both ways:
//! the exchange does no work of its own.

use crate::guidance::YD;
use crate::vehicle::TrackModes;
use nalgebra::{Complex, DMatrix};

/// How the pair's lateral forces reach the rails and the rails' deflection reaches the pair.
#[derive(Debug, Clone, PartialEq)]
pub struct SpanLoad {
    /// Every magnet station's share of the weight s_j (Σ = 1; equal shares for a body that
    /// weighs nothing on its magnets).
    pub shares: Vec<f64>,
    /// The vehicle's mass over the pair's, m/m_g (m: the cabin and any magnet modules): how
    /// many pairs' forces the rails carry.
    pub scale: f64,
}

impl SpanLoad {
    /// The shares of the stations' static loads `loads_n` and the scale m/m_g of the
    /// vehicle's whole mass `vehicle_mass_kg` over the pair's.
    pub fn new(loads_n: &[f64], vehicle_mass_kg: f64, pair_mass_kg: f64) -> Self {
        let total: f64 = loads_n.iter().sum();
        let n = loads_n.len().max(1) as f64;
        Self {
            shares: if total > 0.0 {
                loads_n.iter().map(|l| l / total).collect()
            } else {
                vec![1.0 / n; loads_n.len()]
            },
            scale: vehicle_mass_kg / pair_mass_kg,
        }
    }

    /// The forces on the rails at the stations' places when the magnets push the pair's
    /// share of the body with `on_body_n` (their reaction, shared out), into `out`.
    pub fn on_rails(&self, places: &[f64], on_body_n: f64, out: &mut Vec<(f64, f64)>) {
        let f = -on_body_n * self.scale;
        out.clear();
        out.extend(places.iter().zip(&self.shares).map(|(&x, &s)| (x, f * s)));
    }
}

/// The sway and the spans' lateral modes linearised together for a vehicle standing with its
/// stations at `places`: the closed lateral loop `a_cl` (state [e, ė, i_R, i_L, ∫e], e the
/// offset from the rails, as [`crate::alignment_response::closed_loop`] gives it, whose ë row
/// is the magnets' force per pair mass) and, for every beam under a station, its modes' q and
/// q̇:
///
///   ẋ = A_cl x − ê_ë Σ ψ_bm q̈_bm,
///   q̈_bm = −ω_m² q_bm − 2ζω_m q̇_bm − (m/m_g) m_g (a_ë·x) ψ_bm / M_m,
///
/// with ψ_bm = Σ_{j on beam b} s_j φ_m(ξ_j) (what the pair sees of mode m of beam b, and what
/// its force does to it). The state is [x, q…, q̇…].
pub fn coupled_matrix(
    a_cl: &DMatrix<f64>,
    pair_mass_kg: f64,
    modes: &TrackModes,
    load: &SpanLoad,
    places: &[f64],
) -> DMatrix<f64> {
    let nm = modes.modes();
    let (mut phi, mut dphi) = (vec![0.0; nm], vec![0.0; nm]);
    // ψ per (beam, mode), beams in the order the stations reach them.
    let mut beams: Vec<usize> = Vec::new();
    let mut psi: Vec<f64> = Vec::new();
    for (&x, &s) in places.iter().zip(&load.shares) {
        let Some((b, xi)) = modes.locate(x) else {
            continue;
        };
        let slot = match beams.iter().position(|&c| c == b) {
            Some(i) => i,
            None => {
                beams.push(b);
                psi.extend(std::iter::repeat_n(0.0, nm));
                beams.len() - 1
            }
        };
        modes.eval(xi, &mut phi, &mut dphi);
        for m in 0..nm {
            psi[slot * nm + m] += s * phi[m];
        }
    }
    let nx = a_cl.nrows();
    let nq = psi.len();
    let n = nx + 2 * nq;
    // q̈ = Q q + D q̇ + c (a_ë·x): its parts, then ẋ's ë row gets −Σ ψ q̈.
    let mut a = DMatrix::zeros(n, n);
    let mut qdd = DMatrix::zeros(nq, n);
    for i in 0..nq {
        let m = i % nm;
        let (w, mm) = (modes.omega_rad_s[m], modes.modal_mass_kg[m]);
        qdd[(i, nx + i)] = -w * w;
        qdd[(i, nx + nq + i)] = -2.0 * modes.damping_ratio * w;
        let c = -load.scale * pair_mass_kg * psi[i] / mm;
        for k in 0..nx {
            qdd[(i, k)] = c * a_cl[(YD, k)];
        }
    }
    for r in 0..nx {
        for k in 0..nx {
            a[(r, k)] = a_cl[(r, k)];
        }
    }
    for i in 0..nq {
        for k in 0..n {
            a[(YD, k)] -= psi[i] * qdd[(i, k)];
        }
        a[(nx + i, nx + nq + i)] = 1.0;
        for k in 0..n {
            a[(nx + nq + i, k)] = qdd[(i, k)];
        }
    }
    a
}

/// The eigenvalues of [`coupled_matrix`], sorted by frequency then decay.
pub fn spectrum(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let mut e = crate::linalg::eigenvalues(a);
    e.sort_by(|x, y| x.im.total_cmp(&y.im).then(x.re.total_cmp(&y.re)));
    e
}

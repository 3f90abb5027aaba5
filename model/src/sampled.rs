//! The digital controller's loop (`controller.period_ticks = n`): the continuous plant under a
//! controller that samples every T = n·h and holds its output (zero-order hold), with a
//! total loop delay of d ticks — the discrete-time closed loop of the ZOH-discretised plant,
//! exactly (model card: docs/DIGITAL-CONTROL.md).
//!
//! With d = m·n + r (0 ≤ r < n), the input over sampling interval j is u_{j−m−1} for its first
//! r ticks and u_{j−m} for the other n − r, so
//!
//! x_{j+1} = Φ(T) x_j + Φ((n−r)h) Γ(rh) u_{j−m−1} + Γ((n−r)h) u_{j−m},
//! u_j = K_p e_j + K_d ė_j + K_i I_j,  I_{j+1} = I_j + T e_j,
//!
//! with Φ(t) = e^{At}, Γ(t) = ∫₀ᵗ e^{As} ds b (one matrix exponential of the augmented
//! [[A, b], [0, 0]]). Only the total delay matters (a sensor delay moves the sampling instants,
//! which does not change stability). The loop is stable iff every eigenvalue of the augmented
//! sample map [x, I, u_{j−1} … u_{j−m−1}] lies inside the unit circle.
//!
//! Stable K_p intervals come from a D-decomposition on the unit circle: the characteristic
//! equation is 1 − q(z) − K_p g(z) = 0 with g(z) = kₚᵀ H(z), q(z) = (K_d k_d + K_i T kₚ/(z−1))ᵀ H(z),
//! H(z) = (zI − Φ)⁻¹ (Γ₂ z^{−m} + Γ₁ z^{−m−1}); a root crosses |z| = 1 only where
//! K_p = (1 − q)/g is real — at z = 1, z = −1, or where Im((1 − q)·conj g) = 0 on the
//! circle — and every piece between crossings is tested with the eigenvalues of the sample map.

use crate::analysis::{AnalysisError, Complex, Crossing, Gains, Interval, Linear};
use crate::model::{INT, W, WD};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use std::f64::consts::PI;

/// The sampled loop of a linearised model for one controller period and total loop delay.
#[derive(Debug, Clone)]
pub struct SampledLoop {
    /// Tick h  [s].
    pub tick_s: f64,
    /// Controller period n  [ticks].
    pub period_ticks: u64,
    /// Total loop delay d  [ticks] (sensor + actuator links).
    pub delay_ticks: u64,
    /// Φ(T).
    pub phi: DMatrix<f64>,
    /// Γ((n − r)h): the input of the later part of an interval, u_{j−m}.
    pub gamma_late: DVector<f64>,
    /// Φ((n − r)h) Γ(rh): the input of the first r ticks, u_{j−m−1}.
    pub gamma_early: DVector<f64>,
    /// ∂e/∂x on the plant states.
    pub kp_row: DVector<f64>,
    /// ∂ė/∂x on the plant states.
    pub kd_row: DVector<f64>,
    /// The plant's map over one tick, F_h (voltage held).
    pub tick_phi: DMatrix<f64>,
    /// Its input column B_h.
    pub tick_gamma: DVector<f64>,
}

/// Largest eigenvalue modulus, after Parlett–Reinsch balancing (the states mix metres,
/// amperes and volts; unbalanced, the QR iteration's error near |z| = 1 reached 3e-9).
/// Largest eigenvalue modulus; infinite (unstable) when the map's entries overflow or its
/// eigenvalues cannot be computed (`analysis::try_eigenvalues`): a period over which the
/// unstable pole grows past f64's range.
fn radius(mut m: DMatrix<f64>) -> f64 {
    if m.iter().any(|x| !x.is_finite()) {
        return f64::INFINITY;
    }
    nalgebra::linalg::balancing::balance_parlett_reinsch(&mut m);
    crate::linalg::try_eigenvalues(&m).map_or(f64::INFINITY, |v| {
        v.iter().map(|c| c.norm()).fold(0.0, f64::max)
    })
}

/// Φ(t) = e^{At} and Γ(t) = ∫₀ᵗ e^{As} ds B from one exponential of [[A, B], [0, 0]]·t.
fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (p, q) = (a.nrows(), b.ncols());
    let mut m = DMatrix::<f64>::zeros(p + q, p + q);
    m.view_mut((0, 0), (p, p)).copy_from(&(a * t));
    m.view_mut((0, p), (p, q)).copy_from(&(b * t));
    let e = m.exp();
    (
        e.view((0, 0), (p, p)).into_owned(),
        e.view((0, p), (p, q)).into_owned(),
    )
}

/// Φ(qh), Γ(qh) of the tick map x' = F x + B u applied q times (by doubling).
fn tick_power(f: &DMatrix<f64>, b: &DVector<f64>, q: u64) -> (DMatrix<f64>, DVector<f64>) {
    let p = f.nrows();
    let (mut rp, mut rg) = (DMatrix::<f64>::identity(p, p), DVector::<f64>::zeros(p));
    let (mut bp, mut bg) = (f.clone(), b.clone());
    let mut q = q;
    while q > 0 {
        if q & 1 == 1 {
            // (result after, then the power block): x → bp(rp x + rg u) + bg u.
            rg = &bp * &rg + &bg;
            rp = &bp * &rp;
        }
        bg = &bp * &bg + &bg;
        bp = &bp * &bp;
        q >>= 1;
    }
    (rp, rg)
}

/// The plant's map over one tick with the voltage held, as the co-simulation steps it: for
/// the rigid model the exact ZOH discretisation of the linearised plant; for the coupled model
/// the plant (z, ż, i) stepped exactly with the beam's w_k, ẇ_k held and the beam (w, ẇ)
/// stepped exactly with the magnet force F_k held (MODEL.md's exchange). Returns (F_h, B_h)
/// on the plant states of `lin` (its states without the integral), in that order.
fn tick_map(lin: &Linear, plant: &[usize], h: f64) -> (DMatrix<f64>, DVector<f64>) {
    let p = plant.len();
    let a = DMatrix::from_fn(p, p, |i, j| lin.a0[(plant[i], plant[j])]);
    let b = DVector::from_fn(p, |i, _| lin.b[plant[i]]);
    let pos = |full: usize| plant.iter().position(|&q| lin.states[q] == full);
    let (Some(w), Some(wd)) = (pos(W), pos(WD)) else {
        let (f, g) = zoh(&a, &DMatrix::from_column_slice(p, 1, b.as_slice()), h);
        return (f, g.column(0).into_owned());
    };
    let mech: Vec<usize> = (0..p).filter(|&i| i != w && i != wd).collect();
    let m = mech.len();
    // Plant: ẋ_p = A_pp x_p + [A_pt | b] [w, ẇ, u] (held).
    let app = DMatrix::from_fn(m, m, |i, j| a[(mech[i], mech[j])]);
    let inp = DMatrix::from_fn(m, 3, |i, j| match j {
        0 => a[(mech[i], w)],
        1 => a[(mech[i], wd)],
        _ => b[mech[i]],
    });
    let (fp, gp) = zoh(&app, &inp, h);
    // Beam: its own row without the force's share (the force depends on δ = z − w, so its
    // w-column is minus its z-column); the force F_k/M held.
    let z = pos(crate::model::Z).expect("a coupled loop has z");
    let fz = a[(wd, z)];
    let at = DMatrix::from_row_slice(2, 2, &[a[(w, w)], a[(w, wd)], a[(wd, w)] + fz, a[(wd, wd)]]);
    let (ft, gt) = zoh(&at, &DMatrix::from_column_slice(2, 1, &[0.0, 1.0]), h);
    let mut force = DVector::<f64>::zeros(p);
    for c in 0..p {
        force[c] = if c == w {
            a[(wd, c)] - at[(1, 0)]
        } else if c == wd {
            0.0
        } else {
            a[(wd, c)]
        };
    }
    let mut f = DMatrix::<f64>::zeros(p, p);
    let mut g = DVector::<f64>::zeros(p);
    for (i, &ri) in mech.iter().enumerate() {
        for (j, &cj) in mech.iter().enumerate() {
            f[(ri, cj)] = fp[(i, j)];
        }
        f[(ri, w)] = gp[(i, 0)];
        f[(ri, wd)] = gp[(i, 1)];
        g[ri] = gp[(i, 2)];
    }
    let tr = [w, wd];
    for (i, &ri) in tr.iter().enumerate() {
        for (j, &cj) in tr.iter().enumerate() {
            f[(ri, cj)] = ft[(i, j)];
        }
        for c in 0..p {
            f[(ri, c)] += gt[(i, 0)] * force[c];
        }
    }
    (f, g)
}

/// The largest entry the plant's map over one period may reach (see [`SampledLoop::new`]).
const GROWTH_LIMIT: f64 = 1e100;

impl SampledLoop {
    /// The sampled loop of `lin` (its plant states; the controller's integrator becomes the
    /// discrete one) with tick `tick_s`, period `n` and total loop delay `d` ticks.
    pub fn new(lin: &Linear, tick_s: f64, n: u64, d: u64) -> Result<Self, AnalysisError> {
        if !lin.has_input {
            return Err(AnalysisError::NoInput {
                kind: "rigid-fixed-current",
            });
        }
        let n = n.max(1);
        let plant: Vec<usize> = (0..lin.states.len())
            .filter(|&i| lin.states[i] != INT)
            .collect();
        let p = plant.len();
        let (fh, bh) = tick_map(lin, &plant, tick_s);
        let r = d % n;
        let (phi, _) = tick_power(&fh, &bh, n);
        // The unstable pole grows e^{λ n h} over a period: past 10¹⁰⁰ (n ≈ 4.6·10⁵ ticks of
        // 10 µs for the thesis's rigid loop) the sample map is numbers without digits, and
        // balancing and the QR iteration do not end on them.
        let growth = phi.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if !(growth.is_finite() && growth < GROWTH_LIMIT) {
            let fits = |q: u64| {
                let g = tick_power(&fh, &bh, q)
                    .0
                    .iter()
                    .fold(0.0f64, |m, x| m.max(x.abs()));
                g.is_finite() && g < GROWTH_LIMIT
            };
            // The longest period that fits: halve until one does, then bisect.
            let (mut lo, mut hi) = (n / 2, n);
            while lo > 1 && !fits(lo) {
                (lo, hi) = (lo / 2, lo);
            }
            while hi - lo > 1 {
                let m = lo + (hi - lo) / 2;
                if fits(m) {
                    lo = m
                } else {
                    hi = m
                }
            }
            let max_ticks = lo;
            return Err(AnalysisError::PeriodTooLong {
                period_ticks: n,
                period_s: n as f64 * tick_s,
                growth,
                max_ticks,
            });
        }
        let (phi_late, gamma_late) = tick_power(&fh, &bh, n - r);
        let (_, gamma_r) = tick_power(&fh, &bh, r);
        Ok(Self {
            tick_s,
            period_ticks: n,
            delay_ticks: d,
            phi,
            gamma_late,
            gamma_early: phi_late * gamma_r,
            kp_row: DVector::from_fn(p, |i, _| lin.kp_row[plant[i]]),
            kd_row: DVector::from_fn(p, |i, _| lin.kd_row[plant[i]]),
            tick_phi: fh,
            tick_gamma: bh,
        })
    }

    /// Sampling period T = n·h  [s].
    pub fn period_s(&self) -> f64 {
        self.period_ticks as f64 * self.tick_s
    }

    fn split(&self) -> (usize, u64) {
        let n = self.period_ticks;
        ((self.delay_ticks / n) as usize, self.delay_ticks % n)
    }

    /// The closed-loop sample map on [x, I (if K_i ≠ 0), u_{j−1}, …]: x_{j+1} = M x_j.
    pub fn matrix(&self, g: Gains) -> DMatrix<f64> {
        let p = self.phi.nrows();
        let (m, r) = self.split();
        let with_i = g.ki != 0.0;
        let ii = p;
        let buf0 = p + usize::from(with_i);
        let len = if r == 0 { m } else { m + 1 };
        let dim = buf0 + len;
        let k = &self.kp_row * g.kp + &self.kd_row * g.kd;
        // u_j as a row over the augmented state.
        let mut u = DVector::<f64>::zeros(dim);
        u.rows_mut(0, p).copy_from(&k);
        if with_i {
            u[ii] = g.ki;
        }
        // The row vector that multiplies u_{j−q}: u itself for q = 0, else buffer entry q − 1.
        let delayed = |q: usize| -> DVector<f64> {
            if q == 0 {
                u.clone()
            } else {
                let mut e = DVector::zeros(dim);
                e[buf0 + q - 1] = 1.0;
                e
            }
        };
        let mut f = DMatrix::<f64>::zeros(dim, dim);
        f.view_mut((0, 0), (p, p)).copy_from(&self.phi);
        f.rows_mut(0, p)
            .ger(1.0, &self.gamma_late, &delayed(m), 1.0);
        if r > 0 {
            f.rows_mut(0, p)
                .ger(1.0, &self.gamma_early, &delayed(m + 1), 1.0);
        }
        if with_i {
            f[(ii, ii)] = 1.0;
            for c in 0..p {
                f[(ii, c)] = self.period_s() * self.kp_row[c];
            }
        }
        if len > 0 {
            for c in 0..dim {
                f[(buf0, c)] = u[c];
            }
            for q in 1..len {
                f[(buf0 + q, buf0 + q - 1)] = 1.0;
            }
        }
        f
    }

    /// Largest eigenvalue modulus of the sample map; < 1 is stable.
    pub fn spectral_radius(&self, g: Gains) -> f64 {
        radius(self.matrix(g))
    }

    /// (1 − q(z), g(z)) of the characteristic equation 1 − q(z) − K_p g(z) = 0.
    fn characteristic_parts(
        &self,
        z: Complex<f64>,
        kd: f64,
        ki: f64,
    ) -> (Complex<f64>, Complex<f64>) {
        let p = self.phi.nrows();
        let (m, r) = self.split();
        let c = |x: f64| Complex::new(x, 0.0);
        let zi = z.inv();
        let zm = zi.powi(m as i32);
        let lhs = DMatrix::<Complex<f64>>::from_fn(p, p, |i, j| {
            let d = if i == j { z } else { c(0.0) };
            d - c(self.phi[(i, j)])
        });
        let rhs = DVector::<Complex<f64>>::from_fn(p, |i, _| {
            c(self.gamma_late[i]) * zm
                + if r > 0 {
                    c(self.gamma_early[i]) * zm * zi
                } else {
                    c(0.0)
                }
        });
        let Some(h) = lhs.lu().solve(&rhs) else {
            return (Complex::new(f64::NAN, 0.0), Complex::new(f64::NAN, 0.0));
        };
        let dot = |row: &DVector<f64>| -> Complex<f64> {
            row.iter().zip(h.iter()).map(|(a, b)| b * *a).sum()
        };
        let (gp, gd) = (dot(&self.kp_row), dot(&self.kd_row));
        let mut q = gd * kd;
        if ki != 0.0 {
            q += gp * (ki * self.period_s()) / (z - 1.0);
        }
        (Complex::new(1.0, 0.0) - q, gp)
    }

    /// K_p at which a root sits at z (real only on a boundary).
    fn kp_at(&self, z: Complex<f64>, kd: f64, ki: f64) -> Complex<f64> {
        let (a, g) = self.characteristic_parts(z, kd, ki);
        a / g
    }

    /// Every K_p at which a root of the sampled loop can cross the unit circle at (K_d, K_i);
    /// `omega_rad_s` is the crossing's angle over T (0 at z = 1, π/T at z = −1).
    pub fn crossings(&self, kd: f64, ki: f64) -> Vec<Crossing> {
        let t = self.period_s();
        let mut out = Vec::new();
        let mut push = |kp: f64, theta: f64| {
            if kp.is_finite() {
                out.push(Crossing {
                    value: kp,
                    omega_rad_s: theta / t,
                });
            }
        };
        if ki == 0.0 {
            push(self.kp_at(Complex::new(1.0, 0.0), kd, ki).re, 0.0);
        }
        push(self.kp_at(Complex::new(-1.0, 0.0), kd, ki).re, PI);
        let phi = |th: f64| {
            let z = Complex::from_polar(1.0, th);
            let (a, g) = self.characteristic_parts(z, kd, ki);
            ((a * g.conj()).im, a, g)
        };
        // Log-spaced angles: the plant's frequencies sit at θ = ωT ≪ 1 for a fast controller.
        let (lo, hi, pts) = (1e-10f64, PI, 24_000usize);
        let grid: Vec<f64> = (0..=pts)
            .map(|k| (lo.ln() + (hi.ln() - lo.ln()) * k as f64 / pts as f64).exp())
            .collect();
        let mut prev = (grid[0], phi(grid[0]).0);
        for &th in &grid[1..] {
            let cur = (th, phi(th).0);
            if prev.1.is_finite() && cur.1.is_finite() && prev.1.signum() != cur.1.signum() {
                let (mut a, mut b, fa) = (prev.0, cur.0, prev.1);
                for _ in 0..80 {
                    let mid = 0.5 * (a + b);
                    let fm = phi(mid).0;
                    if fm.signum() == fa.signum() {
                        a = mid;
                    } else {
                        b = mid;
                    }
                }
                let th = 0.5 * (a + b);
                let (_, av, gv) = phi(th);
                let gg = gv.norm_sqr();
                // A sign change through a pole of the ratio (|g| → 0 or ∞) is no crossing.
                if gg > 0.0 && gg.is_finite() {
                    let kp = av / gv;
                    if kp.im.abs() <= 1e-6 * kp.re.abs().max(1.0) {
                        push(kp.re, th);
                    }
                }
            }
            prev = cur;
        }
        out.sort_by(|x, y| x.value.total_cmp(&y.value));
        out
    }
}

/// The stable K_p intervals of the sampled loop at fixed K_d and K_i.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampledStability {
    /// Controller period  [ticks].
    pub period_ticks: u64,
    /// Total loop delay  [ticks].
    pub delay_ticks: u64,
    /// Tick  [s].
    pub tick_s: f64,
    /// K_d of the line.
    pub kd: f64,
    /// K_i of the line.
    pub ki: f64,
    /// Stable K_p intervals, ascending; an end's `omega_rad_s` is its crossing angle / T.
    pub intervals: Vec<Interval>,
    /// The sample map's spectral radius is < 1 inside each interval and > 1 just outside each
    /// finite end.
    pub confirmed_by_eigenvalues: bool,
}

/// The exact stable K_p range of the sampled loop (period n, total loop delay d ticks).
pub fn sampled_kp_stability(
    lin: &Linear,
    tick_s: f64,
    n: u64,
    d: u64,
    kd: f64,
    ki: f64,
) -> Result<SampledStability, AnalysisError> {
    let sl = SampledLoop::new(lin, tick_s, n, d)?;
    let cand = sl.crossings(kd, ki);
    let stable = |kp: f64| sl.spectral_radius(Gains { kp, kd, ki }) < 1.0;
    let intervals = crate::analysis::intervals_between(&cand, stable);
    let mut ok = true;
    for iv in &intervals {
        ok &= stable(iv.interior());
        for (end, sign) in [(iv.lo, -1.0), (iv.hi, 1.0)] {
            if let Some(c) = end {
                let dv = 1e-4 * c.value.abs().max(1.0);
                ok &= !stable(c.value + sign * dv) && stable(c.value - sign * dv);
            }
        }
    }
    Ok(SampledStability {
        period_ticks: sl.period_ticks,
        delay_ticks: d,
        tick_s,
        kd,
        ki,
        intervals,
        confirmed_by_eigenvalues: ok,
    })
}

/// The sampled loop's delay margin at given gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SampledDelayMargin {
    /// Controller period  [ticks].
    pub period_ticks: u64,
    /// Smallest total loop delay at which the loop is unstable  [ticks]; `None` if none up to
    /// the search limit.
    pub critical_delay_ticks: Option<u64>,
    /// The largest stable total loop delay  [ticks].
    pub largest_stable_delay_ticks: Option<u64>,
    /// Spectral radius at the critical delay.
    pub radius_at_critical: Option<f64>,
    /// Searched up to  [ticks].
    pub searched_to_ticks: u64,
}

/// Scans the total loop delay d = 0, 1, 2, … ticks (each an exact eigenvalue test of the
/// sample map) up to `max_ticks` for the first unstable one.
pub fn sampled_delay_margin(
    lin: &Linear,
    tick_s: f64,
    n: u64,
    g: Gains,
    max_ticks: u64,
) -> Result<SampledDelayMargin, AnalysisError> {
    let radius = |d: u64| SampledLoop::new(lin, tick_s, n, d).map(|s| s.spectral_radius(g));
    if radius(0)? >= 1.0 {
        return Err(AnalysisError::UnstableWithoutDelay { kp: g.kp, kd: g.kd });
    }
    for d in 1..=max_ticks {
        let r = radius(d)?;
        if r >= 1.0 {
            return Ok(SampledDelayMargin {
                period_ticks: n.max(1),
                critical_delay_ticks: Some(d),
                largest_stable_delay_ticks: Some(d - 1),
                radius_at_critical: Some(r),
                searched_to_ticks: d,
            });
        }
    }
    Ok(SampledDelayMargin {
        period_ticks: n.max(1),
        critical_delay_ticks: None,
        largest_stable_delay_ticks: Some(max_ticks),
        radius_at_critical: None,
        searched_to_ticks: max_ticks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;
    use crate::Scenario;

    fn lin(set: &[&str]) -> (Scenario, Linear) {
        let s = Scenario::from_toml_str(
            "",
            "t",
            &set.iter().map(|x| x.to_string()).collect::<Vec<_>>(),
        )
        .unwrap();
        let l = Linear::of(&Model::from_scenario(&s));
        (s, l)
    }

    /// Tick-level construction, independent of the sample-level formulas: the plant stepped
    /// one tick at a time (Φ(h), Γ(h)), a sensor delay line of d_s ticks, a controller that
    /// samples at k ≡ 0 mod n and holds, an actuator delay line of d_a ticks; the monodromy
    /// over one period. Its spectral radius is the sample map's, whatever the split of d.
    fn tick_level_radius(sl: &SampledLoop, g: Gains, ds: usize, da: usize) -> f64 {
        let p = sl.tick_phi.nrows();
        let (ph, gh) = (&sl.tick_phi, &sl.tick_gamma);
        let n = sl.period_ticks as usize;
        // State: x (p), I, held u, sensor line (ds entries of e and ė: 2 each), actuator line (da).
        let (ii, hu, s0) = (p, p + 1, p + 2);
        let a0 = s0 + 2 * ds;
        let dim = a0 + da;
        let step = |sample: bool| -> DMatrix<f64> {
            let mut f = DMatrix::<f64>::zeros(dim, dim);
            // The measurement the controller sees: (e, ė) of d_s ticks ago.
            let mut e_row = DVector::<f64>::zeros(dim);
            let mut ed_row = DVector::<f64>::zeros(dim);
            if ds == 0 {
                e_row.rows_mut(0, p).copy_from(&sl.kp_row);
                ed_row.rows_mut(0, p).copy_from(&sl.kd_row);
            } else {
                e_row[s0 + 2 * (ds - 1)] = 1.0;
                ed_row[s0 + 2 * (ds - 1) + 1] = 1.0;
            }
            // Controller output of this tick: computed at a sample, else held.
            let mut u_row = DVector::<f64>::zeros(dim);
            if sample {
                u_row += &e_row * g.kp + &ed_row * g.kd;
                u_row[ii] += g.ki;
            } else {
                u_row[hu] = 1.0;
            }
            // Applied to the plant: u of d_a ticks ago.
            let applied = if da == 0 {
                u_row.clone()
            } else {
                let mut r = DVector::zeros(dim);
                r[a0 + da - 1] = 1.0;
                r
            };
            f.view_mut((0, 0), (p, p)).copy_from(ph);
            f.rows_mut(0, p).ger(1.0, gh, &applied, 1.0);
            // (with K_i = 0 the integrator feeds nothing back; keep its eigenvalue out)
            f[(ii, ii)] = if g.ki != 0.0 { 1.0 } else { 0.0 };
            if sample {
                for c in 0..dim {
                    f[(ii, c)] += n as f64 * sl.tick_s * e_row[c];
                }
            }
            for c in 0..dim {
                f[(hu, c)] = u_row[c];
            }
            if ds > 0 {
                for c in 0..p {
                    f[(s0, c)] = sl.kp_row[c];
                    f[(s0 + 1, c)] = sl.kd_row[c];
                }
                for q in 1..ds {
                    f[(s0 + 2 * q, s0 + 2 * (q - 1))] = 1.0;
                    f[(s0 + 2 * q + 1, s0 + 2 * (q - 1) + 1)] = 1.0;
                }
            }
            if da > 0 {
                for c in 0..dim {
                    f[(a0, c)] = u_row[c];
                }
                for q in 1..da {
                    f[(a0 + q, a0 + q - 1)] = 1.0;
                }
            }
            f
        };
        let mut mono = DMatrix::<f64>::identity(dim, dim);
        for i in 0..n {
            mono = step(i == 0) * mono;
        }
        radius(mono)
    }

    #[test]
    fn sample_map_matches_a_tick_level_monodromy_for_any_split_of_the_delay() {
        for set in [
            vec!["controller.ki=0"],
            vec![
                "vehicle.mass_kg=9000",
                "magnet.turns=700",
                "controller.kd=20000",
                "controller.kp=15000",
                "controller.ki=30000",
            ],
        ] {
            let (s, l) = lin(&set);
            let g = Gains {
                kp: s.controller.kp,
                kd: s.controller.kd,
                ki: s.controller.ki,
            };
            for (n, ds, da) in [
                (1, 0, 0),
                (5, 0, 0),
                (5, 2, 0),
                (5, 0, 7),
                (4, 3, 6),
                (3, 1, 1),
            ] {
                let sl = SampledLoop::new(&l, s.sim.tick_s, n, (ds + da) as u64).unwrap();
                let a = sl.spectral_radius(g);
                let b = tick_level_radius(&sl, g, ds, da);
                assert!(
                    (a - b).abs() < 1e-9,
                    "{set:?} n {n} ds {ds} da {da}: sample map {a} vs tick level {b}"
                );
            }
        }
    }

    #[test]
    fn fast_sampling_recovers_the_continuous_interval() {
        // T = h = 1 µs: the interval's ends within O(T) of the continuous D-decomposition.
        let (s, l) = lin(&["sim.tick_s=1e-6"]);
        let c = crate::analysis::kp_stability(&l, s.controller.kd, 0.0).unwrap();
        let d = sampled_kp_stability(&l, s.sim.tick_s, 1, 0, s.controller.kd, 0.0).unwrap();
        assert!(d.confirmed_by_eigenvalues);
        let (ci, di) = (c.main().unwrap(), d.intervals[0]);
        let lo = |i: &Interval| i.lo.unwrap().value;
        let hi = |i: &Interval| i.hi.unwrap().value;
        assert!((lo(&di) - lo(ci)).abs() / lo(ci) < 1e-4, "{di:?} vs {ci:?}");
        assert!((hi(&di) - hi(ci)).abs() / hi(ci) < 1e-3, "{di:?} vs {ci:?}");
        // The left end is the real root through z = 1 (s = 0), the right a complex pair.
        assert_eq!(di.lo.unwrap().omega_rad_s, 0.0);
        assert!(di.hi.unwrap().is_hopf());
    }

    #[test]
    fn slower_sampling_shrinks_the_range_and_the_delay_margin() {
        let (s, l) = lin(&[]);
        let g = Gains {
            kp: s.controller.kp,
            kd: s.controller.kd,
            ki: 0.0,
        };
        let m1 = sampled_delay_margin(&l, s.sim.tick_s, 1, g, 200).unwrap();
        let m10 = sampled_delay_margin(&l, s.sim.tick_s, 10, g, 200).unwrap();
        // Continuous margin 247.4 µs = 24.7 ticks; the tick's hold eats about h/2.
        let cont = crate::analysis::delay_margin(&l, g)
            .unwrap()
            .delay_margin_s
            .unwrap();
        let c1 = m1.critical_delay_ticks.unwrap() as f64 * s.sim.tick_s;
        assert!(
            (c1 - (cont - 0.5 * s.sim.tick_s)).abs() <= s.sim.tick_s,
            "{c1} vs {cont}"
        );
        // A hold of T adds about T/2 of delay: n = 10 loses about 4.5 ticks more.
        let c10 = m10.critical_delay_ticks.unwrap() as f64 * s.sim.tick_s;
        let lost = (c1 - c10) / s.sim.tick_s;
        assert!((3.0..=6.0).contains(&lost), "lost {lost} ticks");
        let w1 = sampled_kp_stability(&l, s.sim.tick_s, 1, 0, g.kd, 0.0).unwrap();
        let w10 = sampled_kp_stability(&l, s.sim.tick_s, 10, 0, g.kd, 0.0).unwrap();
        assert!(w1.confirmed_by_eigenvalues && w10.confirmed_by_eigenvalues);
        assert!(w10.intervals[0].hi.unwrap().value < w1.intervals[0].hi.unwrap().value);
    }
}

//! Periodic orbits of an autonomous system ẋ = f(x; p): found directly by single shooting with
//! Newton on (x₀, T), their Floquet multipliers from the monodromy matrix, continued in the
//! parameter by pseudo-arclength (so a fold of cycles is passed, not stopped at), and the first
//! Lyapunov coefficient at a Hopf point with the cycle amplitude it predicts.
//!
//! Methods (docs/CYCLES.md has the equations):
//! - the flow and its variational equation Φ̇ = J(x) Φ by classical RK4 on a fixed number of
//!   steps per period (the step scales with T, so the residual is smooth in T);
//! - the phase condition ⟨f(x̂₀), x₀ − x̂₀⟩_W = 0 against the previous solution, with W the
//!   system's state scale (gap, current and rates differ by 10⁴);
//! - the first Lyapunov coefficient by Kuznetsov's invariant formula (Elements of Applied
//!   Bifurcation Theory, 3rd ed., eq. 3.20) with the multilinear forms B and C from central
//!   differences of the Jacobian.
//!
//! Nothing here knows the EMS model; [`ModelFlow`] adapts it.

use crate::analysis::{eigenvalues, Complex};
use crate::model::{Model, State, I, W, WD, Z, ZD};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use std::cell::RefCell;

/// An autonomous system with one parameter.
pub trait Flow {
    /// State dimension.
    fn dim(&self) -> usize;
    /// f(x; p).
    fn rhs(&self, p: f64, x: &DVector<f64>) -> DVector<f64>;
    /// ∂f/∂x at (x; p); central differences of [`Flow::rhs`] unless the system has better.
    fn jacobian(&self, p: f64, x: &DVector<f64>) -> DMatrix<f64> {
        let n = self.dim();
        let s = self.scale();
        let mut j = DMatrix::zeros(n, n);
        for c in 0..n {
            let h = 1e-6 * s[c];
            let mut a = x.clone();
            let mut b = x.clone();
            a[c] += h;
            b[c] -= h;
            j.set_column(c, &((self.rhs(p, &a) - self.rhs(p, &b)) / (2.0 * h)));
        }
        j
    }
    /// Typical size of each state component (weights of the phase and arclength conditions,
    /// steps of the differences).
    fn scale(&self) -> DVector<f64> {
        DVector::from_element(self.dim(), 1.0)
    }
    /// The scalar whose swing is reported as the cycle's amplitude (the first component
    /// unless the system says otherwise).
    fn observe(&self, x: &DVector<f64>) -> f64 {
        x[0]
    }
}

/// Why an orbit computation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CycleError {
    /// Newton did not converge.
    #[error("shooting did not converge in {iterations} Newton steps (last correction {last:e})")]
    NoConvergence {
        /// Steps taken.
        iterations: usize,
        /// Size of the last correction (scaled).
        last: f64,
    },
    /// The trajectory left the finite numbers.
    #[error("the trajectory diverged during shooting")]
    Diverged,
    /// The linear system of a Newton step was singular.
    #[error("singular shooting Jacobian")]
    Singular,
    /// No pair of eigenvalues on the imaginary axis.
    #[error("no complex pair near the imaginary axis at the given point")]
    NoPair,
}

/// A periodic orbit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Orbit {
    /// Parameter value.
    pub p: f64,
    /// A point of the orbit.
    #[serde(skip)]
    pub x0: DVector<f64>,
    /// Period  [s].
    pub period_s: f64,
    /// Half the swing of [`Flow::observe`] over one period.
    pub amplitude: f64,
    /// Mean of [`Flow::observe`] over one period.
    pub mean: f64,
    /// Smallest and largest value of [`Flow::observe`].
    pub range: [f64; 2],
    /// Floquet multipliers without the trivial one (the one nearest 1), largest modulus first.
    #[serde(skip)]
    pub multipliers: Vec<Complex<f64>>,
    /// The same as [re, im] pairs.
    pub multipliers_re_im: Vec<[f64; 2]>,
    /// The trivial multiplier as computed (1 up to the integration error: a check).
    pub trivial_multiplier: f64,
    /// Every nontrivial multiplier inside the unit circle.
    pub stable: bool,
}

/// Steps per period and Newton limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShootOptions {
    /// RK4 steps per period.
    pub steps: usize,
    /// Newton iterations.
    pub max_iter: usize,
    /// Convergence: scaled correction below this.
    pub tol: f64,
}

impl Default for ShootOptions {
    fn default() -> Self {
        Self {
            steps: 2000,
            max_iter: 25,
            tol: 1e-10,
        }
    }
}

/// Steps per period for a system: at least 800, and h·ρ(J) ≤ 0.05 at the given point.
pub fn steps_for(sys: &dyn Flow, p: f64, x: &DVector<f64>, period: f64) -> usize {
    let rho = eigenvalues(&sys.jacobian(p, x))
        .iter()
        .map(|c| c.norm())
        .fold(0.0, f64::max);
    ((period * rho / 0.05).ceil() as usize).clamp(800, 200_000)
}

/// x(T), Φ(T) when asked, and (min, max, mean) of the observed scalar.
type Pass = (DVector<f64>, Option<DMatrix<f64>>, [f64; 3]);

/// One RK4 pass over [0, T] in `steps` steps: x(T), the monodromy Φ(T) when asked, and the
/// smallest/largest/mean of the observed scalar.
fn integrate(
    sys: &dyn Flow,
    p: f64,
    x0: &DVector<f64>,
    period: f64,
    steps: usize,
    with_phi: bool,
) -> Result<Pass, CycleError> {
    let n = sys.dim();
    let h = period / steps as f64;
    let mut x = x0.clone();
    let mut phi = with_phi.then(|| DMatrix::<f64>::identity(n, n));
    let mut obs = Vec::with_capacity(steps);
    for _ in 0..steps {
        obs.push(sys.observe(&x));
        let k1 = sys.rhs(p, &x);
        let x2 = &x + &k1 * (0.5 * h);
        let k2 = sys.rhs(p, &x2);
        let x3 = &x + &k2 * (0.5 * h);
        let k3 = sys.rhs(p, &x3);
        let x4 = &x + &k3 * h;
        let k4 = sys.rhs(p, &x4);
        if let Some(ph) = phi.as_mut() {
            let j1 = sys.jacobian(p, &x);
            let j2 = sys.jacobian(p, &x2);
            let j3 = sys.jacobian(p, &x3);
            let j4 = sys.jacobian(p, &x4);
            let l1 = &j1 * &*ph;
            let l2 = &j2 * (&*ph + &l1 * (0.5 * h));
            let l3 = &j3 * (&*ph + &l2 * (0.5 * h));
            let l4 = &j4 * (&*ph + &l3 * h);
            *ph += (l1 + l2 * 2.0 + l3 * 2.0 + l4) * (h / 6.0);
        }
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(CycleError::Diverged);
        }
    }
    let (lo, hi) = extremes(&obs);
    Ok((x, phi, [lo, hi, obs.iter().sum::<f64>() / steps as f64]))
}

/// Smallest and largest value of a periodic sequence, each refined by the parabola through it
/// and its two neighbours (the sampling error of a smooth extremum drops from O(h²) to O(h⁴)).
fn extremes(v: &[f64]) -> (f64, f64) {
    let n = v.len();
    if n < 3 {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        return (lo, hi);
    }
    let refine = |k: usize| {
        let (a, b, c) = (v[(k + n - 1) % n], v[k], v[(k + 1) % n]);
        let d = a - 2.0 * b + c;
        if d == 0.0 {
            b
        } else {
            b - (c - a) * (c - a) / (8.0 * d)
        }
    };
    let kmin = (0..n).min_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap_or(0);
    let kmax = (0..n).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap_or(0);
    (refine(kmin), refine(kmax))
}

/// x(T; x₀, p): the flow alone.
pub fn flow(
    sys: &dyn Flow,
    p: f64,
    x0: &DVector<f64>,
    t: f64,
    steps: usize,
) -> Result<DVector<f64>, CycleError> {
    Ok(integrate(sys, p, x0, t, steps, false)?.0)
}

fn winner(sys: &dyn Flow, v: &DVector<f64>, w: &DVector<f64>) -> f64 {
    let s = sys.scale();
    v.iter()
        .zip(w.iter())
        .zip(s.iter())
        .map(|((a, b), c)| a * b / (c * c))
        .sum()
}

/// The orbit through (x₀, T) at p with its multipliers (x₀ and T already periodic).
pub fn orbit_at(
    sys: &dyn Flow,
    p: f64,
    x0: &DVector<f64>,
    period: f64,
    steps: usize,
) -> Result<Orbit, CycleError> {
    let (_, phi, [lo, hi, mean]) = integrate(sys, p, x0, period, steps, true)?;
    let mut mu = eigenvalues(&phi.expect("asked"));
    let k = mu
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - 1.0).norm().total_cmp(&(b.1 - 1.0).norm()))
        .map(|(k, _)| k)
        .unwrap_or(0);
    let trivial = mu.remove(k);
    mu.sort_by(|a, b| b.norm().total_cmp(&a.norm()));
    Ok(Orbit {
        p,
        x0: x0.clone(),
        period_s: period,
        amplitude: 0.5 * (hi - lo),
        mean,
        range: [lo, hi],
        stable: mu.iter().all(|m| m.norm() < 1.0),
        multipliers_re_im: mu.iter().map(|c| [c.re, c.im]).collect(),
        multipliers: mu,
        trivial_multiplier: trivial.re,
    })
}

/// A Newton solve over y = (x₀, T[, p]) with `extra` scalar conditions beyond periodicity and
/// phase: each takes y and returns (residual, gradient over y).
/// Whether Newton solves for p (the last unknown) or holds it.
#[derive(Clone, Copy)]
enum Param {
    /// Solved for; the number is its typical size (for the convergence test).
    Free(f64),
    Fixed(f64),
}

type Condition<'a> = Box<dyn Fn(&DVector<f64>) -> (f64, DVector<f64>) + 'a>;

fn newton(
    sys: &dyn Flow,
    mut y: DVector<f64>,
    p: Param,
    anchor: &DVector<f64>,
    conditions: &[Condition<'_>],
    opt: &ShootOptions,
) -> Result<DVector<f64>, CycleError> {
    let n = sys.dim();
    let (free, fixed_p, p_size) = match p {
        Param::Free(size) => (true, 0.0, size),
        Param::Fixed(v) => (false, v, 1.0),
    };
    let m = n + 1 + usize::from(free);
    let p_of = |y: &DVector<f64>| if free { y[n + 1] } else { fixed_p };
    let s = sys.scale();
    let anchor_f = sys.rhs(p_of(&y), anchor);
    let fnorm = winner(sys, &anchor_f, &anchor_f).sqrt().max(1e-300);
    // Residual (and its Jacobian when asked): periodicity rows scaled by the state scale so
    // every row counts alike, the phase condition against the anchor scaled by |f|, then the
    // extra conditions.
    let eval = |y: &DVector<f64>,
                with_jac: bool|
     -> Result<(DVector<f64>, Option<DMatrix<f64>>), CycleError> {
        let x0 = y.rows(0, n).into_owned();
        let t = y[n];
        let p = p_of(y);
        if t <= 0.0 {
            return Err(CycleError::Diverged);
        }
        let (xt, phi, _) = integrate(sys, p, &x0, t, opt.steps, with_jac)?;
        let mut res = DVector::zeros(m);
        for r in 0..n {
            res[r] = (xt[r] - x0[r]) / s[r];
        }
        res[n] = winner(sys, &anchor_f, &(&x0 - anchor)) / fnorm;
        for (k, cond) in conditions.iter().enumerate() {
            res[n + 1 + k] = cond(y).0;
        }
        let Some(phi) = phi else {
            return Ok((res, None));
        };
        let mut jac = DMatrix::zeros(m, m);
        let ft = sys.rhs(p, &xt);
        for r in 0..n {
            for c in 0..n {
                jac[(r, c)] = (phi[(r, c)] - if r == c { 1.0 } else { 0.0 }) / s[r];
            }
            jac[(r, n)] = ft[r] / s[r];
        }
        if free {
            let dp = 1e-6 * p.abs().max(1e-6);
            let xa = flow(sys, p + dp, &x0, t, opt.steps)?;
            let xb = flow(sys, p - dp, &x0, t, opt.steps)?;
            for r in 0..n {
                jac[(r, n + 1)] = (xa[r] - xb[r]) / (2.0 * dp) / s[r];
            }
        }
        for c in 0..n {
            jac[(n, c)] = anchor_f[c] / (s[c] * s[c]) / fnorm;
        }
        for (k, cond) in conditions.iter().enumerate() {
            jac.set_row(n + 1 + k, &cond(y).1.transpose());
        }
        Ok((res, Some(jac)))
    };
    let mut last = f64::INFINITY;
    for _ in 0..opt.max_iter {
        let (res, jac) = eval(&y, true)?;
        let step = jac
            .expect("asked")
            .lu()
            .solve(&(-&res))
            .ok_or(CycleError::Singular)?;
        let t = y[n];
        let p = p_of(&y);
        // Scaled size of the correction.
        let mut size = 0.0f64;
        for r in 0..n {
            size = size.max((step[r] / s[r]).abs());
        }
        size = size.max((step[n] / t).abs());
        if free {
            size = size.max((step[n + 1] / p.abs().max(p_size)).abs());
        }
        // Backtracking: halve the step until the residual shrinks (a poor start otherwise
        // wanders, e.g. to the equilibrium, which is periodic with any period).
        let r0 = res.norm();
        let mut lambda = if size > 0.1 { 0.1 / size } else { 1.0 };
        let mut accepted = false;
        for _ in 0..8 {
            let trial = &y + &step * lambda;
            if let Ok((r1, _)) = eval(&trial, false) {
                if r1.norm() < r0 || size * lambda < opt.tol {
                    y = trial;
                    accepted = true;
                    break;
                }
            }
            lambda *= 0.5;
        }
        if !accepted {
            y += &step * lambda;
        }
        if !y.iter().all(|v| v.is_finite()) {
            return Err(CycleError::Diverged);
        }
        last = size;
        if size < opt.tol {
            return Ok(y);
        }
    }
    Err(CycleError::NoConvergence {
        iterations: opt.max_iter,
        last,
    })
}

/// The periodic orbit at fixed p nearest the guess (x̂₀, T̂).
pub fn shoot(
    sys: &dyn Flow,
    p: f64,
    x0: &DVector<f64>,
    period: f64,
    opt: &ShootOptions,
) -> Result<Orbit, CycleError> {
    let n = sys.dim();
    let mut y = DVector::zeros(n + 1);
    y.rows_mut(0, n).copy_from(x0);
    y[n] = period;
    let y = newton(sys, y, Param::Fixed(p), x0, &[], opt)?;
    orbit_at(sys, p, &y.rows(0, n).into_owned(), y[n], opt.steps)
}

/// The linear picture at a Hopf point and the first Lyapunov coefficient.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HopfNormalForm {
    /// Parameter value of the point.
    pub p: f64,
    /// ω of the critical pair  [rad/s].
    pub omega_rad_s: f64,
    /// Real part of the pair there (≈ 0: a check)  [1/s].
    pub re_lambda: f64,
    /// First Lyapunov coefficient l₁ = Re c₁ / ω, with ⟨q, q⟩_W = 1  (negative: supercritical).
    pub l1: f64,
    /// Re c₁ of the normal form ż = (α + iω) z + c₁ z|z|²  [1/s].
    pub re_c1: f64,
    /// dα/dp of the critical pair  [1/(s·unit of p)].
    pub dalpha_dp: f64,
    /// `supercritical` (a stable cycle is born where the point loses stability) or
    /// `subcritical` (an unstable cycle exists on the stable side).
    pub kind: &'static str,
    /// |observe(q)|: the swing of the observed scalar per unit |z|.
    #[serde(skip)]
    pub observe_gain: f64,
    /// Critical eigenvector q (A q = iω q).
    #[serde(skip)]
    pub q: DVector<Complex<f64>>,
    /// Equilibrium.
    #[serde(skip)]
    pub x_eq: DVector<f64>,
}

impl HopfNormalForm {
    /// Predicted amplitude of the observed scalar on the cycle at growth rate α (the real part
    /// of the critical pair at the parameter of interest): 2 |obs(q)| √(−α / Re c₁), or `None`
    /// on the side without a cycle.
    pub fn predicted_amplitude(&self, alpha: f64) -> Option<f64> {
        let r2 = -alpha / self.re_c1;
        (r2 > 0.0).then(|| 2.0 * self.observe_gain * r2.sqrt())
    }

    /// A point of the predicted small cycle with |z| = r (phase 0: x* + 2 r Re q).
    pub fn cycle_point(&self, r: f64) -> DVector<f64> {
        DVector::from_iterator(
            self.x_eq.len(),
            self.x_eq
                .iter()
                .zip(self.q.iter())
                .map(|(x, q)| x + 2.0 * r * q.re),
        )
    }
}

/// Null vector of (M − λI) by inverse iteration (M real, λ an eigenvalue).
pub fn eigenvector(m: &DMatrix<f64>, lambda: Complex<f64>) -> Option<DVector<Complex<f64>>> {
    let n = m.nrows();
    let shift = lambda + Complex::new(1e-10 * lambda.norm().max(1.0), 0.0);
    let a = DMatrix::from_fn(n, n, |r, c| {
        Complex::new(m[(r, c)], 0.0)
            - if r == c {
                shift
            } else {
                Complex::new(0.0, 0.0)
            }
    });
    let lu = a.lu();
    let mut v = DVector::from_fn(n, |k, _| Complex::new(1.0 + 0.1 * k as f64, 0.3));
    for _ in 0..4 {
        v = lu.solve(&v)?;
        let nv = v.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
        if !(nv.is_finite() && nv > 0.0) {
            return None;
        }
        v /= Complex::new(nv, 0.0);
    }
    Some(v)
}

fn cdot(a: &DVector<Complex<f64>>, b: &DVector<Complex<f64>>) -> Complex<f64> {
    a.iter().zip(b.iter()).map(|(x, y)| x.conj() * y).sum()
}

/// B(u, v) = D²f(x)[u, v] for complex u, v by bilinearity over the real forms.
fn bform(
    sys: &dyn Flow,
    p: f64,
    x: &DVector<f64>,
    u: &DVector<Complex<f64>>,
    v: &DVector<Complex<f64>>,
) -> DVector<Complex<f64>> {
    let s = sys.scale();
    let real = |w: &DVector<Complex<f64>>, im: bool| {
        DVector::from_iterator(w.len(), w.iter().map(|c| if im { c.im } else { c.re }))
    };
    let b = |a: &DVector<f64>, c: &DVector<f64>| -> DVector<f64> {
        let na = a
            .iter()
            .zip(s.iter())
            .map(|(v, s)| (v / s).abs())
            .fold(0.0, f64::max);
        if na == 0.0 {
            return DVector::zeros(a.len());
        }
        let h = 1e-4 / na;
        (sys.jacobian(p, &(x + a * h)) - sys.jacobian(p, &(x - a * h))) * c / (2.0 * h)
    };
    let (ur, ui, vr, vi) = (real(u, false), real(u, true), real(v, false), real(v, true));
    let re = b(&ur, &vr) - b(&ui, &vi);
    let im = b(&ur, &vi) + b(&ui, &vr);
    DVector::from_fn(x.len(), |k, _| Complex::new(re[k], im[k]))
}

/// C(u, u, ū) = D³f(x)[u, u, ū] for complex u.
fn cform_uuub(
    sys: &dyn Flow,
    p: f64,
    x: &DVector<f64>,
    u: &DVector<Complex<f64>>,
) -> DVector<Complex<f64>> {
    // C is real-trilinear and symmetric; with u = a + ib:
    // C(u,u,ū) = C(a,a,a) + C(a,b,b) + C(b,b,a)·… expanded:
    // (a+ib)(a+ib)(a−ib) → C(a,a,a) + C(b,b,a) + i[C(a,a,b) + C(b,b,b)].
    let s = sys.scale();
    let a = DVector::from_iterator(u.len(), u.iter().map(|c| c.re));
    let b = DVector::from_iterator(u.len(), u.iter().map(|c| c.im));
    let c3 = |u: &DVector<f64>, v: &DVector<f64>, w: &DVector<f64>| -> DVector<f64> {
        let n1 = u
            .iter()
            .zip(s.iter())
            .map(|(v, s)| (v / s).abs())
            .fold(0.0, f64::max);
        let n2 = v
            .iter()
            .zip(s.iter())
            .map(|(v, s)| (v / s).abs())
            .fold(0.0, f64::max);
        if n1 == 0.0 || n2 == 0.0 {
            return DVector::zeros(u.len());
        }
        let (h, k) = (1e-3 / n1, 1e-3 / n2);
        let j = |da: f64, db: f64| sys.jacobian(p, &(x + u * da + v * db));
        (j(h, k) - j(h, -k) - j(-h, k) + j(-h, -k)) * w / (4.0 * h * k)
    };
    let re = c3(&a, &a, &a) + c3(&b, &b, &a);
    let im = c3(&a, &a, &b) + c3(&b, &b, &b);
    DVector::from_fn(x.len(), |k, _| Complex::new(re[k], im[k]))
}

/// The critical pair of J(x_eq; p): the eigenvalue with the largest imaginary part among
/// those nearest the imaginary axis.
fn critical_pair(j: &DMatrix<f64>) -> Option<Complex<f64>> {
    eigenvalues(j)
        .into_iter()
        .filter(|c| c.im > 1e-9 * c.norm().max(1.0))
        .min_by(|a, b| a.re.abs().total_cmp(&b.re.abs()))
}

/// The first Lyapunov coefficient at (x_eq, p), a Hopf point: Kuznetsov's formula
/// l₁ = 1/(2ω) Re[⟨p, C(q,q,q̄)⟩ − 2⟨p, B(q, A⁻¹B(q,q̄))⟩ + ⟨p, B(q̄, (2iω − A)⁻¹ B(q,q))⟩],
/// with A q = iω q, Aᵀ p = −iω p, ⟨p, q⟩ = 1 and q normalised in the scaled norm. `alpha_of`
/// gives the real part of the critical pair at another parameter value (for dα/dp).
pub fn lyapunov(
    sys: &dyn Flow,
    p: f64,
    x_eq: &DVector<f64>,
    alpha_of: &dyn Fn(f64) -> Option<f64>,
) -> Result<HopfNormalForm, CycleError> {
    let n = sys.dim();
    let a = sys.jacobian(p, x_eq);
    let lam = critical_pair(&a).ok_or(CycleError::NoPair)?;
    let omega = lam.im;
    let s = sys.scale();
    // q scaled so that Σ|q_k/s_k|² = 1.
    let mut q = eigenvector(&a, lam).ok_or(CycleError::Singular)?;
    let nq = q
        .iter()
        .zip(s.iter())
        .map(|(c, s)| c.norm_sqr() / (s * s))
        .sum::<f64>()
        .sqrt();
    q /= Complex::new(nq, 0.0);
    let mut pv = eigenvector(&a.transpose(), lam.conj()).ok_or(CycleError::Singular)?;
    let d = cdot(&pv, &q);
    pv /= d.conj();
    let qb = q.map(|c| c.conj());
    let ac = a.map(|v| Complex::new(v, 0.0));
    let b_qqb = bform(sys, p, x_eq, &q, &qb);
    let b_qq = bform(sys, p, x_eq, &q, &q);
    let s1 = ac.clone().lu().solve(&b_qqb).ok_or(CycleError::Singular)?;
    let m2 = DMatrix::from_fn(n, n, |r, c| {
        (if r == c {
            Complex::new(0.0, 2.0 * omega)
        } else {
            Complex::new(0.0, 0.0)
        }) - ac[(r, c)]
    });
    let s2 = m2.lu().solve(&b_qq).ok_or(CycleError::Singular)?;
    let c_qqqb = cform_uuub(sys, p, x_eq, &q);
    let val = cdot(&pv, &c_qqqb) - cdot(&pv, &bform(sys, p, x_eq, &q, &s1)) * 2.0
        + cdot(&pv, &bform(sys, p, x_eq, &qb, &s2));
    let l1 = val.re / (2.0 * omega);
    let dp = 1e-5 * p.abs().max(1e-9);
    let dalpha = match (alpha_of(p + dp), alpha_of(p - dp)) {
        (Some(a1), Some(a0)) => (a1 - a0) / (2.0 * dp),
        _ => f64::NAN,
    };
    let obs0 = sys.observe(x_eq);
    // The observed scalar is linear in x for the systems here; its gain along q by differences.
    let h = 1e-6;
    let gain_re = (sys.observe(&(x_eq + q.map(|c| c.re) * h)) - obs0) / h;
    let gain_im = (sys.observe(&(x_eq + q.map(|c| c.im) * h)) - obs0) / h;
    Ok(HopfNormalForm {
        p,
        omega_rad_s: omega,
        re_lambda: lam.re,
        l1,
        re_c1: l1 * omega,
        dalpha_dp: dalpha,
        kind: if l1 < 0.0 {
            "supercritical"
        } else {
            "subcritical"
        },
        observe_gain: gain_re.hypot(gain_im),
        q,
        x_eq: x_eq.clone(),
    })
}

/// A point where a branch of cycles turns back in the parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fold {
    /// Parameter at the turn (the extremum of p between the orbits beside it, golden section).
    pub p: f64,
    /// Amplitude there.
    pub amplitude: f64,
}

/// A branch of cycles continued from a Hopf point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Branch {
    /// The Hopf point it starts from.
    pub hopf: HopfNormalForm,
    /// The orbits in continuation order (growing amplitude from the Hopf point).
    pub orbits: Vec<Orbit>,
    /// Folds of cycles passed.
    pub folds: Vec<Fold>,
    /// Why the continuation stopped.
    pub stopped: String,
    /// RK4 steps per period used.
    pub steps: usize,
    /// The parameter's weight in the arclength norm.
    pub p_scale: f64,
}

/// Limits of a continuation.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinueOptions {
    /// Parameter interval; the branch stops once it leaves it.
    pub p_range: [f64; 2],
    /// Stop when the observed scalar's range leaves this interval (e.g. the gap reaching 0).
    pub observe_range: [f64; 2],
    /// Most orbits.
    pub max_points: usize,
    /// First amplitude (|z| of the normal form, in the scaled norm).
    pub first_r: f64,
    /// Shooting.
    pub shoot: ShootOptions,
}

/// Continues the branch of cycles born at a Hopf point by pseudo-arclength in (x₀, T, p).
pub fn continue_from_hopf(
    sys: &dyn Flow,
    hopf: HopfNormalForm,
    opt: &ContinueOptions,
    progress: &mut dyn FnMut(&Orbit),
) -> Branch {
    let n = sys.dim();
    let sc = sys.scale();
    let t0 = 2.0 * std::f64::consts::PI / hopf.omega_rad_s;
    // The parameter's weight in the arclength: a tenth of its size or of the range.
    let width = opt.p_range[1] - opt.p_range[0];
    let p_scale = 0.1
        * hopf
            .p
            .abs()
            .max(if width.is_finite() { width } else { 0.0 })
            .max(1e-12);
    let mut shoot = opt.shoot;
    shoot.steps = steps_for(sys, hopf.p, &hopf.x_eq, t0).max(shoot.steps);
    // Weighted norm over y = (x₀, T, p).
    let w = {
        let mut w = DVector::zeros(n + 2);
        for k in 0..n {
            w[k] = 1.0 / sc[k];
        }
        w[n] = 1.0 / t0;
        w[n + 1] = 1.0 / p_scale;
        w
    };
    let mut orbits: Vec<Orbit> = Vec::new();
    let mut ys: Vec<DVector<f64>> = Vec::new();
    let mut stopped = String::from("reached the point limit");
    // Two starts at fixed amplitude along Re q: the direction of the re-projected start.
    let u = hopf.q.map(|c| c.re);
    for &r in &[opt.first_r, 2.0 * opt.first_r] {
        let x0 = hopf.cycle_point(r);
        // On the cycle α(p) + Re c₁ r² = 0: p ≈ p_H − Re c₁ r² / α'.
        let guess_p = if hopf.dalpha_dp.is_finite() && hopf.dalpha_dp != 0.0 {
            hopf.p - hopf.re_c1 * r * r / hopf.dalpha_dp
        } else {
            hopf.p
        };
        let mut y = DVector::zeros(n + 2);
        y.rows_mut(0, n).copy_from(&x0);
        y[n] = t0;
        y[n + 1] = guess_p;
        let target = winner(sys, &u, &(&x0 - &hopf.x_eq));
        let x_eq = hopf.x_eq.clone();
        let u2 = u.clone();
        let sc = sc.clone();
        let amp: Condition = Box::new(move |y: &DVector<f64>| {
            let x = y.rows(0, n).into_owned();
            let mut g = DVector::zeros(n + 2);
            let mut val = 0.0;
            for k in 0..n {
                val += u2[k] * (x[k] - x_eq[k]) / (sc[k] * sc[k]);
                g[k] = u2[k] / (sc[k] * sc[k]);
            }
            ((val - target) / target.abs(), g / target.abs())
        });
        match newton(sys, y, Param::Free(p_scale), &x0, &[amp], &shoot) {
            Ok(y) => {
                let o = match orbit_at(sys, y[n + 1], &y.rows(0, n).into_owned(), y[n], shoot.steps)
                {
                    Ok(o) => o,
                    Err(e) => {
                        return Branch {
                            hopf,
                            orbits,
                            folds: vec![],
                            stopped: format!("first orbits: {e}"),
                            steps: shoot.steps,
                            p_scale,
                        }
                    }
                };
                progress(&o);
                orbits.push(o);
                ys.push(y);
            }
            Err(e) => {
                return Branch {
                    hopf,
                    orbits,
                    folds: vec![],
                    stopped: format!("no cycle near the Hopf point: {e}"),
                    steps: shoot.steps,
                    p_scale,
                }
            }
        }
    }
    let wnorm = |v: &DVector<f64>| v.component_mul(&w).norm();
    let mut ds = wnorm(&(&ys[1] - &ys[0]));
    let ds_max = 50.0 * ds;
    let ds_min = ds * 1e-3;
    while orbits.len() < opt.max_points {
        let k = ys.len();
        let tangent = {
            let d = (&ys[k - 1] - &ys[k - 2]).component_mul(&w);
            let nd = d.norm();
            d / nd
        };
        let mut done = None;
        loop {
            let pred = &ys[k - 1] + tangent.component_div(&w) * ds;
            let base = pred.clone();
            let tg = tangent.clone();
            let w2 = w.clone();
            let arc: Condition = Box::new(move |y: &DVector<f64>| {
                let d = (y - &base).component_mul(&w2);
                (tg.dot(&d), tg.component_mul(&w2))
            });
            let anchor = ys[k - 1].rows(0, n).into_owned();
            match newton(
                sys,
                pred.clone(),
                Param::Free(p_scale),
                &anchor,
                &[arc],
                &shoot,
            ) {
                Ok(y) if wnorm(&(&y - &ys[k - 1])) < 3.0 * ds => {
                    done = Some(y);
                    break;
                }
                _ => {
                    ds *= 0.5;
                    if ds < ds_min {
                        break;
                    }
                }
            }
        }
        let Some(y) = done else {
            stopped = "continuation step fell below its minimum (Newton failed)".into();
            break;
        };
        let o = match orbit_at(sys, y[n + 1], &y.rows(0, n).into_owned(), y[n], shoot.steps) {
            Ok(o) => o,
            Err(e) => {
                stopped = format!("orbit diverged: {e}");
                break;
            }
        };
        progress(&o);
        let leave_p = o.p < opt.p_range[0] || o.p > opt.p_range[1];
        let leave_obs = o.range[0] < opt.observe_range[0] || o.range[1] > opt.observe_range[1];
        let long = o.period_s > 20.0 * t0;
        orbits.push(o);
        ys.push(y);
        if leave_p {
            stopped = "left the parameter range".into();
            break;
        }
        if leave_obs {
            stopped =
                "the cycle reached the limit of the observed value (e.g. the gap closing)".into();
            break;
        }
        if long {
            stopped =
                "the period grew past 20 times the Hopf period (a homoclinic orbit near)".into();
            break;
        }
        ds = (ds * 1.5).min(ds_max);
    }
    let mut folds = Vec::new();
    for i in 1..orbits.len().saturating_sub(1) {
        let (a, b, c) = (orbits[i - 1].p, orbits[i].p, orbits[i + 1].p);
        if (b - a) * (c - b) < 0.0 {
            let maximum = b > a;
            let o = refine_fold(
                sys,
                &orbits[i - 1],
                &orbits[i + 1],
                &w,
                p_scale,
                &shoot,
                maximum,
            );
            let (p, amplitude) = o.map_or((b, orbits[i].amplitude), |o| (o.p, o.amplitude));
            folds.push(Fold { p, amplitude });
        }
    }
    Branch {
        hopf,
        orbits,
        folds,
        stopped,
        steps: shoot.steps,
        p_scale,
    }
}

/// The solution on the hyperplane through ya + σ(yb − ya) normal to the chord (scaled by w).
fn chord_solve(
    sys: &dyn Flow,
    ya: &DVector<f64>,
    yb: &DVector<f64>,
    w: &DVector<f64>,
    sigma: f64,
    p_size: f64,
    shoot: &ShootOptions,
) -> Option<DVector<f64>> {
    let n = sys.dim();
    let chord = (yb - ya).component_mul(w);
    let chord = &chord / chord.norm();
    let base = ya + (yb - ya) * sigma;
    let w2 = w.clone();
    let b2 = base.clone();
    let cond: Condition = Box::new(move |y: &DVector<f64>| {
        let d = (y - &b2).component_mul(&w2);
        (chord.dot(&d), chord.component_mul(&w2))
    });
    let anchor = base.rows(0, n).into_owned();
    newton(sys, base, Param::Free(p_size), &anchor, &[cond], shoot).ok()
}

/// y = (x₀, T, p) of an orbit.
fn y_of(o: &Orbit) -> DVector<f64> {
    let n = o.x0.len();
    let mut y = DVector::zeros(n + 2);
    y.rows_mut(0, n).copy_from(&o.x0);
    y[n] = o.period_s;
    y[n + 1] = o.p;
    y
}

/// The turning point of p between three orbits around a fold: golden-section search for the
/// extremum of p along the chord from the first to the last.
fn refine_fold(
    sys: &dyn Flow,
    a: &Orbit,
    c: &Orbit,
    w: &DVector<f64>,
    p_size: f64,
    shoot: &ShootOptions,
    maximum: bool,
) -> Option<Orbit> {
    let n = sys.dim();
    let (ya, yc) = (y_of(a), y_of(c));
    let sign = if maximum { -1.0 } else { 1.0 };
    let eval =
        |s: f64| chord_solve(sys, &ya, &yc, w, s, p_size, shoot).map(|y| (sign * y[n + 1], y));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut x1 = hi - g * (hi - lo);
    let mut x2 = lo + g * (hi - lo);
    let mut f1 = eval(x1)?;
    let mut f2 = eval(x2)?;
    for _ in 0..24 {
        if f1.0 < f2.0 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = eval(x1)?;
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = eval(x2)?;
        }
    }
    let y = if f1.0 < f2.0 { f1.1 } else { f2.1 };
    orbit_at(sys, y[n + 1], &y.rows(0, n).into_owned(), y[n], shoot.steps).ok()
}

/// Every orbit of a branch at parameter `p`: for each pair of neighbours that brackets it,
/// the solution on the chord's normal plane whose parameter is `p`, by the Illinois method
/// over the place along the chord (each solve as well conditioned as a continuation step,
/// where shooting at fixed p is not near a Hopf point: a multiplier near 1).
pub fn cycles_at(sys: &dyn Flow, branch: &Branch, p: f64, opt: &ShootOptions) -> Vec<Orbit> {
    let n = sys.dim();
    let sc = sys.scale();
    let t0 = 2.0 * std::f64::consts::PI / branch.hopf.omega_rad_s;
    let mut w = DVector::zeros(n + 2);
    for k in 0..n {
        w[k] = 1.0 / sc[k];
    }
    w[n] = 1.0 / t0;
    let p_size = branch.p_scale;
    w[n + 1] = 1.0 / p_size;
    let mut shoot = *opt;
    shoot.steps = branch.steps;
    let mut out = Vec::new();
    for pair in branch.orbits.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if (a.p - p) * (b.p - p) > 0.0 {
            continue;
        }
        let (ya, yb) = (y_of(a), y_of(b));
        let solve = |sigma: f64| chord_solve(sys, &ya, &yb, &w, sigma, p_size, &shoot);
        let (mut s0, mut s1) = (0.0, 1.0);
        let (mut g0, mut g1) = (a.p - p, b.p - p);
        let mut best: Option<DVector<f64>> = None;
        if g0 == 0.0 {
            best = Some(ya.clone());
        } else if g1 == 0.0 {
            best = Some(yb.clone());
        }
        for _ in 0..60 {
            if best.is_some() || g0 == g1 {
                break;
            }
            let s = (s0 * g1 - s1 * g0) / (g1 - g0);
            let Some(y) = solve(s) else { break };
            let g = y[n + 1] - p;
            if g.abs() <= 1e-11 * p.abs().max(p_size) || (s1 - s0).abs() < 1e-13 {
                best = Some(y);
                break;
            }
            if (g < 0.0) != (g1 < 0.0) {
                s0 = s1;
                g0 = g1;
            } else {
                g0 *= 0.5;
            }
            s1 = s;
            g1 = g;
        }
        if let Some(y) = best {
            if let Ok(o) = orbit_at(sys, y[n + 1], &y.rows(0, n).into_owned(), y[n], shoot.steps) {
                out.push(o);
            }
        }
    }
    out
}

/// The EMS closed loop as a [`Flow`] over its active states, with a parameter that rebuilds
/// the model (any scenario value).
pub struct ModelFlow<'a> {
    make: Box<dyn Fn(f64) -> Model + 'a>,
    cache: RefCell<Option<(f64, Model)>>,
    active: Vec<usize>,
    base: State,
    scale: DVector<f64>,
    coupled: bool,
}

impl<'a> ModelFlow<'a> {
    /// The flow of `make(p)`; the state layout, scales and inactive slots come from `make(p0)`.
    pub fn new(make: impl Fn(f64) -> Model + 'a, p0: f64) -> Self {
        let m = make(p0);
        let active = m.active();
        let base = m.equilibrium();
        let d0 = m.params.target_gap_m;
        let scale = DVector::from_iterator(
            active.len(),
            active.iter().map(|&k| match k {
                Z | W => d0,
                ZD | WD => d0 * 20.0,
                I => m.params.eq_current_a().abs().max(1.0),
                _ => d0,
            }),
        );
        Self {
            coupled: m.kind == crate::ModelKind::Coupled,
            make: Box::new(make),
            cache: RefCell::new(Some((p0, m))),
            active,
            base,
            scale,
        }
    }

    fn with<R>(&self, p: f64, f: impl FnOnce(&Model) -> R) -> R {
        let mut c = self.cache.borrow_mut();
        if c.as_ref().is_none_or(|(q, _)| *q != p) {
            *c = Some((p, (self.make)(p)));
        }
        f(&c.as_ref().expect("filled").1)
    }

    /// The full state of a reduced vector.
    pub fn full(&self, x: &DVector<f64>) -> State {
        let mut s = self.base;
        for (k, &i) in self.active.iter().enumerate() {
            s[i] = x[k];
        }
        s
    }

    /// The reduced vector of a full state.
    pub fn reduced(&self, s: &State) -> DVector<f64> {
        DVector::from_iterator(self.active.len(), self.active.iter().map(|&i| s[i]))
    }

    /// The model's equilibrium at p, reduced.
    pub fn equilibrium(&self, p: f64) -> DVector<f64> {
        self.with(p, |m| self.reduced(&m.equilibrium()))
    }

    /// Real part of the rightmost complex pair of the linearisation at p (for dα/dp).
    pub fn alpha(&self, p: f64) -> Option<f64> {
        let x = self.equilibrium(p);
        let j = self.jacobian(p, &x);
        critical_pair(&j).map(|c| c.re)
    }
}

impl ModelFlow<'static> {
    /// The loop as a flow in K_p on the line K_d = `kd` (everything else of `model` kept), with
    /// its normal form at the Hopf point `kp_h`.
    pub fn kp_line(
        model: &Model,
        kd: f64,
        kp_h: f64,
    ) -> Result<(Self, HopfNormalForm), CycleError> {
        let base = model.clone();
        let f = ModelFlow::new(
            move |v: f64| {
                let mut m = base.clone();
                m.pid.kp = v;
                m.pid.kd = kd;
                m
            },
            kp_h,
        );
        let x = f.equilibrium(kp_h);
        let nf = lyapunov(&f, kp_h, &x, &|p| f.alpha(p))?;
        Ok((f, nf))
    }
}

impl Flow for ModelFlow<'_> {
    fn dim(&self) -> usize {
        self.active.len()
    }
    fn rhs(&self, p: f64, x: &DVector<f64>) -> DVector<f64> {
        let s = self.full(x);
        let mut d = State::zeros();
        self.with(p, |m| m.rhs(0.0, &s, &mut d));
        self.reduced(&d)
    }
    fn jacobian(&self, p: f64, x: &DVector<f64>) -> DMatrix<f64> {
        let s = self.full(x);
        let j = self.with(p, |m| m.jacobian(&s));
        let n = self.active.len();
        DMatrix::from_fn(n, n, |r, c| j[(self.active[r], self.active[c])])
    }
    fn scale(&self) -> DVector<f64> {
        self.scale.clone()
    }
    /// The air gap δ = z − w.
    fn observe(&self, x: &DVector<f64>) -> f64 {
        let s = self.full(x);
        if self.coupled {
            s[Z] - s[W]
        } else {
            s[Z]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẋ = μx − ωy + s x r², ẏ = ωx + μy + s y r²: a cycle of radius √(−μ/s) where μ/s < 0,
    /// period 2π/ω, nontrivial multiplier exp(−4πμ/ω).
    struct Normal {
        s: f64,
        omega: f64,
    }

    impl Flow for Normal {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&self, mu: f64, x: &DVector<f64>) -> DVector<f64> {
            let r2 = x[0] * x[0] + x[1] * x[1];
            DVector::from_vec(vec![
                mu * x[0] - self.omega * x[1] + self.s * x[0] * r2,
                self.omega * x[0] + mu * x[1] + self.s * x[1] * r2,
            ])
        }
    }

    #[test]
    fn subcritical_normal_form_unstable_cycle_has_its_exact_radius_period_and_multiplier() {
        let sys = Normal { s: 1.0, omega: 3.0 };
        let mu = -0.04;
        let r = (-mu / sys.s).sqrt();
        // Start 10 % off in radius and 5 % off in period.
        let x0 = DVector::from_vec(vec![1.1 * r, 0.0]);
        let o = shoot(
            &sys,
            mu,
            &x0,
            1.05 * 2.0 * std::f64::consts::PI / 3.0,
            &ShootOptions::default(),
        )
        .expect("converges");
        assert!((o.amplitude - r).abs() < 1e-6 * r, "{} vs {r}", o.amplitude);
        assert!((o.period_s - 2.0 * std::f64::consts::PI / 3.0).abs() < 1e-9);
        let m = (-4.0 * std::f64::consts::PI * mu / 3.0).exp();
        assert!(
            (o.multipliers[0].re - m).abs() < 1e-6,
            "{:?} vs {m}",
            o.multipliers
        );
        assert!(!o.stable);
        assert!((o.trivial_multiplier - 1.0).abs() < 1e-8);
    }

    #[test]
    fn lyapunov_coefficient_predicts_the_normal_form_radius_and_kind() {
        for s in [1.0, -2.0] {
            let sys = Normal { s, omega: 1.5 };
            let x = DVector::zeros(2);
            let h = lyapunov(&sys, 0.0, &x, &|mu| Some(mu)).expect("pair");
            assert_eq!(
                h.kind,
                if s > 0.0 {
                    "subcritical"
                } else {
                    "supercritical"
                }
            );
            assert!((h.omega_rad_s - 1.5).abs() < 1e-12);
            assert!((h.dalpha_dp - 1.0).abs() < 1e-8);
            let mu = -0.01 * s.signum();
            let a = h.predicted_amplitude(mu).expect("cycle side");
            let exact = (-mu / s).sqrt();
            assert!((a - exact).abs() < 1e-6 * exact, "s {s}: {a} vs {exact}");
            assert!(h.predicted_amplitude(-mu).is_none());
        }
    }

    #[test]
    fn continuation_follows_the_normal_form_branch_and_finds_the_fold_of_a_quintic() {
        // ż = (μ + iω) z + z|z|² − z|z|⁴: subcritical Hopf at μ = 0, unstable branch
        // μ = −r² + r⁴ for r < 1/√2, fold at r² = 1/2 (μ = −1/4), stable branch beyond.
        struct Quintic;
        impl Flow for Quintic {
            fn dim(&self) -> usize {
                2
            }
            fn rhs(&self, mu: f64, x: &DVector<f64>) -> DVector<f64> {
                let r2 = x[0] * x[0] + x[1] * x[1];
                let g = mu + r2 - r2 * r2;
                DVector::from_vec(vec![g * x[0] - 2.0 * x[1], 2.0 * x[0] + g * x[1]])
            }
        }
        let sys = Quintic;
        let h = lyapunov(&sys, 0.0, &DVector::zeros(2), &|mu| Some(mu)).unwrap();
        assert_eq!(h.kind, "subcritical");
        let b = continue_from_hopf(
            &sys,
            h,
            &ContinueOptions {
                p_range: [-1.0, 1.0],
                observe_range: [-1.1, 1.1],
                max_points: 200,
                first_r: 0.02,
                shoot: ShootOptions::default(),
            },
            &mut |_| {},
        );
        assert!(b.orbits.len() > 10, "{}", b.stopped);
        for o in &b.orbits {
            let r2 = o.amplitude * o.amplitude;
            assert!(
                (o.p - (-r2 + r2 * r2)).abs() < 1e-7,
                "μ {} r {}",
                o.p,
                o.amplitude
            );
            assert_eq!(o.stable, r2 > 0.5, "r² {r2}");
        }
        assert_eq!(b.folds.len(), 1, "{:?}", b.folds);
        assert!((b.folds[0].p + 0.25).abs() < 1e-3, "{:?}", b.folds);
        assert!(
            (b.folds[0].amplitude - 0.5f64.sqrt()).abs() < 2e-2,
            "{:?}",
            b.folds
        );
    }
}

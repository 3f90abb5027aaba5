//! Linear analysis of the closed loop at its fixed point (thesis chapters 4–9, done exactly):
//! eigenvalues, the characteristic polynomial, exact stability intervals in a gain by
//! D-decomposition checked with Liénard–Chipart and eigenvalues, the exact delay margin of the
//! loop with the delay on the controller output, and the Hopf point.
//!
//! Everything is computed from the model's Jacobian, for any parameter set; the thesis
//! numbers appear only in tests.

use crate::guidance::{self, GuidanceGains, GuidancePair};
use crate::model::{Model, State, INT};
use crate::poly::Poly;
pub use nalgebra::Complex;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;
use std::f64::consts::PI;

/// Why an analysis cannot be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    /// `rigid-fixed-current` has no voltage input, hence no gains.
    #[error(
        "model `{kind}` has no voltage input; use `rigid` or `coupled` for controller analysis"
    )]
    NoInput {
        /// Model kind name.
        kind: &'static str,
    },
    /// A digital controller's period over which the open-loop plant grows past what f64
    /// arithmetic resolves: the sample map's entries overflow, no stability test means anything.
    #[error("controller.period_ticks = {period_ticks}: over its period ({period_s:.6} s) the open-loop plant grows by a factor of {growth:.3e}, beyond what f64 arithmetic resolves; at most {max_ticks} ticks here (a sampled loop that slow holds nothing)")]
    PeriodTooLong {
        /// The period [ticks].
        period_ticks: u64,
        /// The period [s].
        period_s: f64,
        /// The largest entry of the plant's map over one period.
        growth: f64,
        /// The longest period whose map stays below 10¹⁰⁰ [ticks].
        max_ticks: u64,
    },
    /// The closed loop is unstable without delay, so a delay margin is meaningless.
    #[error("the closed loop is unstable without delay (K_p = {kp}, K_d = {kd}); no delay margin")]
    UnstableWithoutDelay {
        /// K_p.
        kp: f64,
        /// K_d.
        kd: f64,
    },
}

/// Controller gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gains {
    /// K_p  [V/m].
    pub kp: f64,
    /// K_d  [V·s/m].
    pub kd: f64,
    /// K_i  [V/(m·s)].
    pub ki: f64,
}

impl Gains {
    /// The gains of a model.
    pub fn of(m: &Model) -> Self {
        Self {
            kp: m.pid.kp,
            kd: m.pid.kd,
            ki: m.pid.ki,
        }
    }
}

/// The loop linearised at the fixed point, on the model's active states:
/// ẋ = A₀x + b·u, u = K_p kₚᵀx + K_d k_dᵀx + K_i k_iᵀx.
#[derive(Debug, Clone)]
pub struct Linear {
    /// Open-loop matrix (voltage held).
    pub a0: DMatrix<f64>,
    /// Input column ∂f/∂u.
    pub b: DVector<f64>,
    /// ∂e/∂x.
    pub kp_row: DVector<f64>,
    /// ∂ė/∂x.
    pub kd_row: DVector<f64>,
    /// ∂(∫e)/∂x.
    pub ki_row: DVector<f64>,
    /// Full-state indices of the rows.
    pub states: Vec<usize>,
    /// Whether there is a voltage input at all.
    pub has_input: bool,
    open: Poly,
    adj: Vec<DMatrix<f64>>,
}

impl Linear {
    /// Linearises a model at its equilibrium.
    pub fn of(model: &Model) -> Self {
        let x = model.equilibrium();
        let ol = model.open_loop_jacobian(&x);
        let st = model.active();
        let n = st.len();
        let a0 = DMatrix::from_fn(n, n, |i, j| ol.a[(st[i], st[j])]);
        let b = DVector::from_fn(n, |i, _| ol.b[st[i]]);
        let kp_row = DVector::from_fn(n, |i, _| ol.de[st[i]]);
        let kd_row = DVector::from_fn(n, |i, _| ol.dedot[st[i]]);
        let ki_row = DVector::from_fn(n, |i, _| if st[i] == INT { 1.0 } else { 0.0 });
        Self {
            has_input: model.has_input(),
            ..Self::from_parts(a0, b, kp_row, kd_row, ki_row, st)
        }
    }

    /// A loop given by its parts (a loop that is not a [`Model`], e.g. the lateral guidance
    /// loop of [`crate::guidance`]): open-loop matrix, input column, the error's, its rate's
    /// and its integral's rows, and the names of the states by index (`states`).
    pub fn from_parts(
        a0: DMatrix<f64>,
        b: DVector<f64>,
        kp_row: DVector<f64>,
        kd_row: DVector<f64>,
        ki_row: DVector<f64>,
        states: Vec<usize>,
    ) -> Self {
        let (open, adj) = faddeev_leverrier(&a0);
        Self {
            a0,
            b,
            kp_row,
            kd_row,
            ki_row,
            states,
            has_input: true,
            open,
            adj,
        }
    }

    fn gain_row(&self, g: Gains) -> DVector<f64> {
        &self.kp_row * g.kp + &self.kd_row * g.kd + &self.ki_row * g.ki
    }

    /// Closed-loop matrix A₀ + b Kᵀ.
    pub fn closed_matrix(&self, g: Gains) -> DMatrix<f64> {
        if !self.has_input {
            return self.a0.clone();
        }
        &self.a0 + &self.b * self.gain_row(g).transpose()
    }

    /// det(sI − A₀).
    pub fn open_poly(&self) -> Poly {
        self.open.clone()
    }

    /// n(s) = Kᵀ adj(sI − A₀) b, so that det(sI − A₀ − bKᵀ) = det(sI − A₀) − n(s).
    pub fn loop_poly(&self, g: Gains) -> Poly {
        let n = self.a0.nrows();
        let mut c = vec![0.0; n];
        if self.has_input {
            let k = self.gain_row(g);
            // adj(sI − A) = Σ_{j=1..n} M_j s^{n−j}
            for (j, m) in self.adj.iter().enumerate() {
                c[n - 1 - j] = k.dot(&(m * &self.b));
            }
        }
        Poly(c)
    }

    /// Closed-loop characteristic polynomial.
    pub fn closed_poly(&self, g: Gains) -> Poly {
        Poly::axpy(&self.open, -1.0, &self.loop_poly(g))
    }
}

/// Faddeev–LeVerrier: det(sI − A) and the matrices M_j of adj(sI − A) = Σ M_j s^{n−j}.
pub(crate) fn faddeev_leverrier(a: &DMatrix<f64>) -> (Poly, Vec<DMatrix<f64>>) {
    let n = a.nrows();
    let mut c = vec![0.0; n + 1];
    c[n] = 1.0;
    let mut ms = Vec::with_capacity(n);
    let mut m = DMatrix::<f64>::identity(n, n);
    for k in 1..=n {
        let am = a * &m;
        c[n - k] = -am.trace() / k as f64;
        ms.push(m.clone());
        m = am + DMatrix::<f64>::identity(n, n) * c[n - k];
    }
    (Poly(c), ms)
}

pub use crate::linalg::{eigenvalues, try_eigenvalues};

/// Largest real part (NaN, never stable, when the eigenvalues cannot be computed).
pub fn spectral_abscissa(m: &DMatrix<f64>) -> f64 {
    try_eigenvalues(m).map_or(f64::NAN, |v| {
        v.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max)
    })
}

/// Where a stability boundary is crossed along a parameter λ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Crossing {
    /// λ at the boundary.
    pub value: f64,
    /// Frequency of the crossing root pair  [rad/s]: 0 for a real root through s = 0 (the
    /// left boundary), > 0 for a complex pair (a Hopf point), ∞ for a root through infinity.
    pub omega_rad_s: f64,
}

impl Crossing {
    /// Whether a complex pair crosses here (a Hopf bifurcation of the nonlinear model).
    pub fn is_hopf(&self) -> bool {
        self.omega_rad_s > 0.0 && self.omega_rad_s.is_finite()
    }
}

/// A maximal interval of λ on which a + λb is Hurwitz; `None` ends are unbounded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// Lower end.
    pub lo: Option<Crossing>,
    /// Upper end.
    pub hi: Option<Crossing>,
}

impl Interval {
    /// Whether λ lies strictly inside.
    pub fn contains(&self, x: f64) -> bool {
        self.lo.is_none_or(|c| x > c.value) && self.hi.is_none_or(|c| x < c.value)
    }

    /// A point well inside.
    pub fn interior(&self) -> f64 {
        match (self.lo, self.hi) {
            (Some(l), Some(h)) => 0.5 * (l.value + h.value),
            (Some(l), None) => l.value + l.value.abs().max(1.0),
            (None, Some(h)) => h.value - h.value.abs().max(1.0),
            (None, None) => 0.0,
        }
    }
}

/// All λ where a root of a + λb can cross the imaginary axis (D-decomposition): s = 0,
/// s = ±jω with Im(a(jω)·conj b(jω)) = 0, and a vanishing leading coefficient.
pub fn crossings(a: &Poly, b: &Poly) -> Vec<Crossing> {
    let mut out = Vec::new();
    if b.coeff(0) != 0.0 {
        out.push(Crossing {
            value: -a.coeff(0) / b.coeff(0),
            omega_rad_s: 0.0,
        });
    }
    let n = a.degree().max(b.degree());
    if b.coeff(n) != 0.0 {
        let v = -a.coeff(n) / b.coeff(n);
        if v.is_finite() {
            out.push(Crossing {
                value: v,
                omega_rad_s: f64::INFINITY,
            });
        }
    }
    let (ar, ai) = a.on_imaginary_axis();
    let (br, bi) = b.on_imaginary_axis();
    // Im(A·conj B) = Ai·Br − Ar·Bi: odd in ω, so ω·q(ω²).
    let g = Poly::axpy(&ai.mul(&br), -1.0, &ar.mul(&bi));
    let q = g.odd_part_in_square();
    if q.0.iter().any(|&c| c != 0.0) {
        for nu in q.positive_real_roots() {
            let w = nu.sqrt();
            let s = Complex::new(0.0, w);
            let (av, bv) = (a.eval(s), b.eval(s));
            let bb = bv.norm_sqr();
            if bb == 0.0 || bb < 1e-24 * av.norm_sqr() {
                continue;
            }
            let lam = -(av * bv.conj()).re / bb;
            if lam.is_finite() {
                out.push(Crossing {
                    value: lam,
                    omega_rad_s: w,
                });
            }
        }
    }
    out.sort_by(|x, y| x.value.total_cmp(&y.value));
    out
}

/// The maximal λ-intervals on which a + λb is Hurwitz (Liénard–Chipart between crossings).
pub fn stable_intervals(a: &Poly, b: &Poly) -> Vec<Interval> {
    intervals_between(&crossings(a, b), |x| Poly::axpy(a, x, b).is_hurwitz())
}

/// The maximal intervals of λ on which `stable(λ)` holds, given every λ where stability can
/// change (ascending): one test per piece between neighbouring candidates (and beyond the
/// ends), neighbouring stable pieces merged (a candidate inside a stable stretch is no
/// boundary).
pub(crate) fn intervals_between(cand: &[Crossing], stable: impl Fn(f64) -> bool) -> Vec<Interval> {
    let mut pieces: Vec<(Option<Crossing>, Option<Crossing>, bool)> = Vec::new();
    let (Some(&first), Some(&last)) = (cand.first(), cand.last()) else {
        return if stable(0.0) {
            vec![Interval { lo: None, hi: None }]
        } else {
            vec![]
        };
    };
    pieces.push((
        None,
        Some(first),
        stable(first.value - first.value.abs().max(1.0)),
    ));
    for w in cand.windows(2) {
        let (l, h) = (w[0], w[1]);
        if h.value - l.value <= 1e-12 * l.value.abs().max(h.value.abs()) {
            continue;
        }
        pieces.push((Some(l), Some(h), stable(0.5 * (l.value + h.value))));
    }
    pieces.push((
        Some(last),
        None,
        stable(last.value + last.value.abs().max(1.0)),
    ));
    let mut out: Vec<Interval> = Vec::new();
    let mut open: Option<Interval> = None;
    for (lo, hi, st) in pieces {
        match (st, open.as_mut()) {
            (true, Some(iv)) => iv.hi = hi,
            (true, None) => open = Some(Interval { lo, hi }),
            (false, Some(_)) => out.extend(open.take()),
            (false, None) => {}
        }
    }
    out.extend(open);
    out
}

/// The stable K_p intervals at fixed K_d and K_i.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KpStability {
    /// K_d of the line.
    pub kd: f64,
    /// K_i of the line.
    pub ki: f64,
    /// Stable K_p intervals, ascending.
    pub intervals: Vec<Interval>,
    /// Eigenvalues of the closed-loop matrix agree: stable inside each interval, unstable just
    /// outside each finite end.
    pub confirmed_by_eigenvalues: bool,
}

impl KpStability {
    /// The interval with the largest finite lower end (the usual single PD region).
    pub fn main(&self) -> Option<&Interval> {
        self.intervals.first()
    }
}

/// Exact stability interval(s) in K_p at a given K_d, K_i.
pub fn kp_stability(lin: &Linear, kd: f64, ki: f64) -> Result<KpStability, AnalysisError> {
    if !lin.has_input {
        return Err(AnalysisError::NoInput {
            kind: "rigid-fixed-current",
        });
    }
    let base = Gains { kp: 0.0, kd, ki };
    let a = lin.closed_poly(base);
    let unit = lin.loop_poly(Gains {
        kp: 1.0,
        kd: 0.0,
        ki: 0.0,
    });
    let b = Poly(unit.0.iter().map(|c| -c).collect());
    let cand = crossings(&a, &b);
    let intervals = intervals_between(&cand, |x| Poly::axpy(&a, x, &b).is_hurwitz());
    let abscissa = |kp: f64| spectral_abscissa(&lin.closed_matrix(Gains { kp, kd, ki }));
    // What the eigenvalues can resolve: near the corner where the boundaries meet, the real
    // root and the complex pair nearly coincide at 0, and a nearly double root is computed only
    // to about √(ε‖A‖) (5·10⁻⁷ 1/s of noise was seen on an interval 5·10⁻⁵ V/m wide): an
    // abscissa that small at a probe is no evidence either way.
    let resolution =
        |kp: f64| (f64::EPSILON * lin.closed_matrix(Gains { kp, kd, ki }).norm()).sqrt();
    let mut ok = true;
    for iv in &intervals {
        let mid = iv.interior();
        ok &= abscissa(mid) < resolution(mid);
        let width = match (iv.lo, iv.hi) {
            (Some(l), Some(h)) => h.value - l.value,
            _ => f64::INFINITY,
        };
        for end in [iv.lo, iv.hi].into_iter().flatten() {
            if !end.omega_rad_s.is_finite() {
                continue;
            }
            // Probe a little inside and a little outside the end: 10⁻⁴ of its value, but never
            // past a quarter of the interval or of the gap to the next candidate crossing
            // (near the corner where the two boundaries meet the interval is a few units
            // wide, and a fixed step probed past its other end).
            let beyond = cand
                .iter()
                .map(|c| c.value)
                .filter(|&v| {
                    if Some(end) == iv.lo {
                        v < end.value
                    } else {
                        v > end.value
                    }
                })
                .map(|v| (v - end.value).abs())
                .filter(|&g| g > 1e-9 * end.value.abs().max(1.0))
                .fold(f64::INFINITY, f64::min);
            let scale = 1e-4 * end.value.abs().max(1.0);
            let d_in = scale.min(0.25 * width);
            let d_out = scale.min(0.25 * beyond);
            let sign = if Some(end) == iv.lo { 1.0 } else { -1.0 };
            let (out_kp, in_kp) = (end.value - sign * d_out, end.value + sign * d_in);
            ok &= abscissa(out_kp) > -resolution(out_kp) && abscissa(in_kp) < resolution(in_kp);
        }
    }
    Ok(KpStability {
        kd,
        ki,
        intervals,
        confirmed_by_eigenvalues: ok,
    })
}

/// Delay margins of the linearised loop with a dead time τ on the controller output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DelayMargin {
    /// Smallest τ at which a root reaches the imaginary axis of p(s) − e^{−sτ} n(s)  [s];
    /// `None` when no delay destabilises the loop.
    pub delay_margin_s: Option<f64>,
    /// Frequency of that crossing  [rad/s].
    pub crossover_rad_s: Option<f64>,
    /// The thesis's chapter-9 figure: the same with e^{−sτ} ≈ 1 − sτ  [s].
    pub taylor_delay_margin_s: Option<f64>,
}

/// Exact delay margin: the roots of |p(jω)|² = |n(jω)|² are the only frequencies where a
/// root can cross; at each, e^{−jωτ} = p(jω)/n(jω) fixes the smallest positive τ.
pub fn delay_margin(lin: &Linear, g: Gains) -> Result<DelayMargin, AnalysisError> {
    if !lin.has_input {
        return Err(AnalysisError::NoInput {
            kind: "rigid-fixed-current",
        });
    }
    margin_of_quasi_polynomial(&lin.open_poly(), &lin.loop_poly(g), g)
}

/// Delay margin of p(s) − e^{−sτ} n(s) = 0 (stable at τ = 0): the roots of |p(jω)|² =
/// |n(jω)|² are the only frequencies where a root can cross; at each, e^{−jωτ} = p(jω)/n(jω)
/// fixes the smallest positive τ. The Taylor figure solves p − (1 − sτ) n = 0 instead.
pub fn margin_of_quasi_polynomial(
    p: &Poly,
    n: &Poly,
    g: Gains,
) -> Result<DelayMargin, AnalysisError> {
    let (p, n) = (p.clone(), n.clone());
    let closed = Poly::axpy(&p, -1.0, &n);
    if !closed.is_hurwitz() {
        return Err(AnalysisError::UnstableWithoutDelay { kp: g.kp, kd: g.kd });
    }
    let (pr, pi) = p.on_imaginary_axis();
    let (nr, ni) = n.on_imaginary_axis();
    let mag = Poly::axpy(
        &Poly::axpy(&pr.mul(&pr), 1.0, &pi.mul(&pi)),
        -1.0,
        &Poly::axpy(&nr.mul(&nr), 1.0, &ni.mul(&ni)),
    );
    let f = mag.even_part_in_square();
    let mut best: Option<(f64, f64)> = None;
    for nu in f.positive_real_roots() {
        let w = nu.sqrt();
        let s = Complex::new(0.0, w);
        let ratio = p.eval(s) / n.eval(s);
        let mut phase = (-ratio.arg()).rem_euclid(2.0 * PI);
        if phase <= 0.0 {
            phase += 2.0 * PI;
        }
        let tau = phase / w;
        if best.is_none_or(|(t, _)| tau < t) {
            best = Some((tau, w));
        }
    }
    // Taylor: p − (1 − sτ) n = closed + τ·s·n.
    let taylor = stable_intervals(&closed, &n.shift())
        .into_iter()
        .find(|iv| iv.contains(0.0))
        .and_then(|iv| iv.hi.map(|c| c.value));
    Ok(DelayMargin {
        delay_margin_s: best.map(|b| b.0),
        crossover_rad_s: best.map(|b| b.1),
        taylor_delay_margin_s: taylor,
    })
}

/// The Hopf point on a K_d line: the end of the stable K_p interval where a complex pair
/// crosses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HopfPoint {
    /// K_d of the line.
    pub kd: f64,
    /// K_p at the crossing.
    pub kp: f64,
    /// Crossing frequency  [rad/s].
    pub omega_rad_s: f64,
}

/// The Hopf points on the upper ends of the stable intervals at K_d.
pub fn hopf_points(lin: &Linear, kd: f64, ki: f64) -> Result<Vec<HopfPoint>, AnalysisError> {
    let st = kp_stability(lin, kd, ki)?;
    Ok(st
        .intervals
        .iter()
        .flat_map(|iv| [iv.lo, iv.hi])
        .flatten()
        .filter(|c| c.is_hopf())
        .map(|c| HopfPoint {
            kd,
            kp: c.value,
            omega_rad_s: c.omega_rad_s,
        })
        .collect())
}

/// One grid point of a stability map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapCell {
    /// K_p.
    pub kp: f64,
    /// K_d.
    pub kd: f64,
    /// Liénard–Chipart verdict.
    pub stable: bool,
    /// Largest real part of the closed-loop eigenvalues  [1/s].
    pub spectral_abscissa: f64,
}

/// A K_p–K_d stability map with its exact boundaries.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StabilityMap {
    /// Grid points, K_d-major.
    pub cells: Vec<MapCell>,
    /// Exact K_p intervals along each boundary line of K_d.
    pub boundaries: Vec<KpStability>,
    /// Cells where Liénard–Chipart and the eigenvalues disagree (should be none).
    pub disagreements: usize,
}

/// An inclusive range `A:B:N` of N points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridRange {
    /// First value.
    pub start: f64,
    /// Last value.
    pub end: f64,
    /// Number of points (≥ 1).
    pub n: usize,
}

impl GridRange {
    /// The k-th value.
    pub fn at(&self, k: usize) -> f64 {
        if self.n <= 1 {
            self.start
        } else {
            self.start + (self.end - self.start) * k as f64 / (self.n - 1) as f64
        }
    }

    /// All values.
    pub fn values(&self) -> Vec<f64> {
        (0..self.n).map(|k| self.at(k)).collect()
    }
}

impl std::str::FromStr for GridRange {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let [a, b, n] = parts.as_slice() else {
            return Err(format!("`{s}`: expected START:END:N"));
        };
        let num = |t: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("`{s}`: `{t}` is not a number"))
        };
        let (start, end) = (num(a)?, num(b)?);
        let n: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: N = `{n}` is not a whole number"))?;
        if !start.is_finite() || !end.is_finite() {
            return Err(format!("`{s}`: ends must be finite"));
        }
        if n == 0 || n > 100_000 {
            return Err(format!("`{s}`: N must be between 1 and 100000"));
        }
        Ok(Self { start, end, n })
    }
}

/// Computes the stability map over a grid, in parallel, with exact boundaries on
/// `boundary_lines` values of K_d spread over the K_d range.
pub fn stability_map(
    lin: &Linear,
    kp: GridRange,
    kd: GridRange,
    ki: f64,
    boundary_lines: usize,
) -> Result<StabilityMap, AnalysisError> {
    if !lin.has_input {
        return Err(AnalysisError::NoInput {
            kind: "rigid-fixed-current",
        });
    }
    let rows: Vec<Vec<MapCell>> = (0..kd.n)
        .into_par_iter()
        .map(|j| {
            let d = kd.at(j);
            (0..kp.n)
                .map(|i| {
                    let p = kp.at(i);
                    let g = Gains { kp: p, kd: d, ki };
                    MapCell {
                        kp: p,
                        kd: d,
                        stable: lin.closed_poly(g).is_hurwitz(),
                        spectral_abscissa: spectral_abscissa(&lin.closed_matrix(g)),
                    }
                })
                .collect()
        })
        .collect();
    let cells: Vec<MapCell> = rows.into_iter().flatten().collect();
    // Cells within a hair of the boundary can disagree by rounding; count clear cases only.
    let disagreements = cells
        .iter()
        .filter(|c| c.spectral_abscissa.abs() > 1e-6 && c.stable != (c.spectral_abscissa < 0.0))
        .count();
    let lines = GridRange {
        start: kd.start,
        end: kd.end,
        n: boundary_lines.max(1),
    };
    let boundaries = (0..lines.n)
        .into_par_iter()
        .map(|j| kp_stability(lin, lines.at(j), ki))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(StabilityMap {
        cells,
        boundaries,
        disagreements,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    fn lin(o: &[&str]) -> (Model, Linear) {
        let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
        let s = Scenario::from_toml_str("", "t", &o).unwrap();
        let m = Model::from_scenario(&s);
        let l = Linear::of(&m);
        (m, l)
    }

    /// Near the corner where the two boundaries meet, the stable K_p interval is a few V/m or
    /// less wide: the eigenvalue check must probe inside it, not past its other end (it said
    /// "DISAGREES" for the right interval at K_d 23 162.43, coupled). The corner is found by
    /// bisection here, for the thesis's parameters and two other sets.
    #[test]
    fn the_eigenvalue_check_holds_at_the_corner() {
        for set in [
            vec!["model.kind=coupled"],
            vec!["model.kind=rigid"],
            vec![
                "model.kind=rigid",
                "vehicle.mass_kg=9000",
                "magnet.resistance_ohm=4.2",
            ],
            vec![
                "model.kind=coupled",
                "vehicle.mass_kg=22000",
                "magnet.turns=650",
            ],
        ] {
            let (_, l) = lin(&set);
            let stable_at = |kd: f64| !kp_stability(&l, kd, 0.0).unwrap().intervals.is_empty();
            let (mut lo, mut hi) = (1.0, 1e6);
            assert!(!stable_at(lo) && stable_at(hi), "{set:?}");
            for _ in 0..60 {
                let m = 0.5 * (lo + hi);
                if stable_at(m) {
                    hi = m
                } else {
                    lo = m
                }
            }
            // Just past the corner (intervals from ~10⁻⁶ V/m wide) up to well inside.
            for f in [1.0 + 1e-9, 1.0 + 1e-7, 1.0 + 1e-5, 1.0005, 1.01, 1.5] {
                let st = kp_stability(&l, hi * f, 0.0).unwrap();
                let iv = st.main().unwrap();
                assert!(
                    st.confirmed_by_eigenvalues,
                    "{set:?}: K_d {} (corner {hi}): {:?}",
                    hi * f,
                    iv
                );
            }
        }
    }

    #[test]
    fn characteristic_polynomial_roots_are_the_eigenvalues() {
        for kind in ["rigid", "coupled"] {
            let (m, l) = lin(&[&format!("model.kind={kind}"), "controller.ki=900"]);
            let g = Gains::of(&m);
            let mut r = l.closed_poly(g).roots();
            r.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
            let e = eigenvalues(&l.closed_matrix(g));
            assert_eq!(r.len(), e.len());
            for (a, b) in r.iter().zip(&e) {
                assert!(
                    (a - b).norm() < 1e-6 * b.norm().max(1.0),
                    "{kind}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn grid_range_parses_and_refuses() {
        let g: GridRange = "0:10:11".parse().unwrap();
        assert_eq!(g.at(3), 3.0);
        assert!("0:10".parse::<GridRange>().is_err());
        assert!("0:x:3".parse::<GridRange>().is_err());
        assert!("0:1:0".parse::<GridRange>().is_err());
    }
}

/// A fixed point of the closed loop with its linear stability.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FixedPoint {
    /// Which branch: `positive current` (the operating point) or `negative current` (the
    /// mirror branch of the force law C i²/δ², thesis eq. 5.3; gone with the force switch).
    pub branch: &'static str,
    /// Air gap  [m].
    pub gap_m: f64,
    /// Coil current  [A].
    pub current_a: f64,
    /// Voltage  [V].
    pub voltage_v: f64,
    /// Beam deflection  [m] (0 on a rigid rail).
    pub deflection_m: f64,
    /// Controller integral  [m·s].
    pub integral_m_s: f64,
    /// Eigenvalues of the linearisation there, sorted by real part.
    #[serde(skip)]
    pub eigenvalues: Vec<Complex<f64>>,
    /// The same as [re, im] pairs.
    pub eigenvalues_re_im: Vec<[f64; 2]>,
    /// Eigenvalues in the right half-plane.
    pub unstable_count: usize,
}

/// Newton on f(x) = 0 over the model's active states from `x0` (analytic Jacobian).
fn newton(m: &Model, x0: State) -> Option<State> {
    let act = m.active();
    let mut x = x0;
    let mut f = State::zeros();
    for _ in 0..100 {
        m.rhs(0.0, &x, &mut f);
        let j = m.jacobian(&x);
        let a = DMatrix::from_fn(act.len(), act.len(), |r, c| j[(act[r], act[c])]);
        let b = DVector::from_iterator(act.len(), act.iter().map(|&i| -f[i]));
        let step = a.lu().solve(&b)?;
        let mut size = 0.0f64;
        for (k, &i) in act.iter().enumerate() {
            x[i] += step[k];
            size = size.max(step[k].abs() / x[i].abs().max(1e-9));
        }
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        if size < 1e-14 {
            break;
        }
    }
    m.rhs(0.0, &x, &mut f);
    let scale = m.params.eq_current_a().max(1.0) * 1e3;
    (act.iter().all(|&i| f[i].abs() < 1e-8 * scale) && m.gap(&x).0 > 0.0).then_some(x)
}

/// Every fixed point of the closed loop on both branches of the force law, with its
/// eigenvalues. The operating point is the equilibrium; the negative-current branch starts
/// Newton from the closed form of the PD loop with gap feedback, δ = δ₀ (K_p − R s)/(K_p + R s),
/// i = −s δ with s = √(m g / C) (other loops converge from there or from δ₀/2).
pub fn fixed_points(m: &Model) -> Vec<FixedPoint> {
    use crate::model::{I, W, Z};
    let mut starts = vec![("positive current", m.equilibrium())];
    if m.has_input() {
        let p = &m.params;
        let sq = (p.mass_kg * p.gravity_m_s2 / p.magnet_constant()).sqrt();
        let rs = p.resistance_ohm * sq;
        let d0 = p.target_gap_m;
        for gap in [d0 * (m.pid.kp - rs) / (m.pid.kp + rs), 0.5 * d0, 0.9 * d0] {
            if gap > 0.0 {
                let mut x = m.equilibrium();
                x[Z] = gap + x[W];
                x[I] = -sq * gap;
                if m.pid.ki != 0.0 {
                    x[INT] = (-p.resistance_ohm * sq * gap - m.pid.u0) / m.pid.ki;
                }
                starts.push(("negative current", x));
            }
        }
    }
    let act = m.active();
    let mut out: Vec<FixedPoint> = Vec::new();
    for (branch, x0) in starts {
        let Some(x) = newton(m, x0) else { continue };
        let (gap, _) = m.gap(&x);
        if out
            .iter()
            .any(|f| (f.gap_m - gap).abs() < 1e-9 && (f.current_a - x[I]).abs() < 1e-6)
        {
            continue;
        }
        let branch = if x[I] < 0.0 {
            "negative current"
        } else {
            branch
        };
        let j = m.jacobian(&x);
        let a = DMatrix::from_fn(act.len(), act.len(), |r, c| j[(act[r], act[c])]);
        let e = eigenvalues(&a);
        out.push(FixedPoint {
            branch,
            gap_m: gap,
            current_a: x[I],
            voltage_v: m.voltage(&x),
            deflection_m: x[W],
            integral_m_s: x[INT],
            unstable_count: e.iter().filter(|c| c.re > 0.0).count(),
            eigenvalues_re_im: e.iter().map(|c| [c.re, c.im]).collect(),
            eigenvalues: e,
        });
    }
    out
}

/// The four behaviour classes of the open-loop vehicle with the current held (thesis §4.1,
/// Fig. 4.3), decided exactly by the energy E = ż²/2 + V(z), V(z) = −g z − K/z with
/// K = C i²/m, against the saddle's level E* = V(z*) = −2√(gK) at z* = √(K/g): the saddle's
/// stable and unstable manifolds E = E* separate them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OpenLoopClass {
    /// 1: below the saddle's level on the far side: the weight wins (whatever the direction)
    /// and the vehicle falls away without reaching the equilibrium gap.
    FallsAway,
    /// 2: above the level, moving down (away from the rail), on either side of the saddle gap:
    /// its downward speed with the weight beats the magnet and it falls away (passing the
    /// equilibrium gap when it starts nearer the rail).
    FallsThrough,
    /// 3: above the level, moving up: carried up until it strikes the rail.
    PulledToRail,
    /// 4: below the level on the near side (trapped by the force barrier whatever its
    /// velocity), or above the rail (z ≤ 0): strikes the rail.
    StuckAtRail,
    /// On the separatrix E = E* (the saddle's stable manifold when moving towards it).
    Separatrix,
}

impl OpenLoopClass {
    /// Thesis region number (0 for the separatrix).
    pub fn number(self) -> u8 {
        match self {
            Self::FallsAway => 1,
            Self::FallsThrough => 2,
            Self::PulledToRail => 3,
            Self::StuckAtRail => 4,
            Self::Separatrix => 0,
        }
    }

    /// Whether the vehicle ends at the rail (else it falls away; the separatrix does neither).
    pub fn ends_at_rail(self) -> Option<bool> {
        match self {
            Self::FallsAway | Self::FallsThrough => Some(false),
            Self::PulledToRail | Self::StuckAtRail => Some(true),
            Self::Separatrix => None,
        }
    }
}

/// The open-loop single-degree-of-freedom vehicle z̈ = g − K/z² (current held).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OpenLoopPortrait {
    /// g  [m/s²].
    pub g: f64,
    /// K = C i²/m  [m³/s²].
    pub k: f64,
    /// Saddle gap z* = √(K/g)  [m].
    pub saddle_m: f64,
    /// Energy of the saddle E* = −2√(gK)  [m²/s²].
    pub saddle_energy: f64,
    /// Eigenvalues ±√(2g/z*) of the saddle  [1/s].
    pub eigenvalue_per_s: f64,
}

impl OpenLoopPortrait {
    /// The portrait of parameters `p` with the current held at `current_a`.
    pub fn new(p: &crate::params::Params, current_a: f64) -> Self {
        let k = p.magnet_constant() * current_a * current_a / p.mass_kg;
        let g = p.gravity_m_s2;
        let zs = (k / g).sqrt();
        Self {
            g,
            k,
            saddle_m: zs,
            saddle_energy: -2.0 * (g * k).sqrt(),
            eigenvalue_per_s: (2.0 * g / zs).sqrt(),
        }
    }

    /// V(z)  [m²/s²].
    pub fn potential(&self, z: f64) -> f64 {
        -self.g * z - self.k / z
    }

    /// The class of a start (z, ż); `tol` is the relative energy band counted as separatrix.
    pub fn classify(&self, z: f64, zd: f64, tol: f64) -> OpenLoopClass {
        if z <= 0.0 {
            return OpenLoopClass::StuckAtRail;
        }
        let e = 0.5 * zd * zd + self.potential(z);
        let de = e - self.saddle_energy;
        if de.abs() <= tol * self.saddle_energy.abs() {
            return OpenLoopClass::Separatrix;
        }
        // The separatrices through the saddle split the plane in four (thesis Fig. 4.3): below
        // the saddle's energy the barrier decides (the rail side sticks, region 4; the far
        // side falls away, region 1); above it the direction does (towards the rail: pulled
        // to it, region 3; away from it: falls away driven by its downward speed, region 2,
        // wherever it starts — the thesis's case 2 starts just beyond the saddle gap).
        let near = z < self.saddle_m;
        match (de > 0.0, near) {
            (false, true) => OpenLoopClass::StuckAtRail,
            (false, false) => OpenLoopClass::FallsAway,
            (true, _) if zd < 0.0 => OpenLoopClass::PulledToRail,
            (true, _) => OpenLoopClass::FallsThrough,
        }
    }

    /// The separatrix's velocities at gap z: ±√(2(E* − V(z))) (real for every z > 0).
    pub fn separatrix_rate(&self, z: f64) -> f64 {
        (2.0 * (self.saddle_energy - self.potential(z)))
            .max(0.0)
            .sqrt()
    }
}

impl GuidancePair {
    /// The loop linearised at the steady state under `f_ext` (0: the design point), in the
    /// form the vertical loop's analysis takes (D-decomposition, delay margin, Hopf points):
    /// error e = y, ė = ẏ, and the integral state ∫y when K_i ≠ 0 (without it, like the
    /// vertical loop's, it is left out: it would only add a root at 0).
    pub fn linear(&self, g: GuidanceGains, f_ext: f64) -> Option<Linear> {
        let x = self.steady_state(g, f_ext)?;
        let (a, b) = self.jacobian(&x, guidance::control_voltage(&x, g));
        let st: Vec<usize> = if g.ki != 0.0 {
            (0..guidance::NY).collect()
        } else {
            vec![guidance::Y, guidance::YD, guidance::IR, guidance::IL]
        };
        let n = st.len();
        let a0 = DMatrix::from_fn(n, n, |i, j| a[(st[i], st[j])]);
        let b = DVector::from_fn(n, |i, _| b[st[i]]);
        let unit = |k: usize| DVector::from_fn(n, |i, _| if st[i] == k { 1.0 } else { 0.0 });
        let rows = (unit(guidance::Y), unit(guidance::YD), unit(guidance::INT_Y));
        Some(Linear::from_parts(a0, b, rows.0, rows.1, rows.2, st))
    }
}

//! A stretch of an infinite line that moves with its loads: Euler–Bernoulli elements over a
//! window of the line, on rigid supports or pillars every L and/or a Kelvin bed, stepped by
//! Newmark's average acceleration (docs/GUIDEWAY-MODEL.md, "The moving window").
//!
//! The window holds the nodes x₀ + i·h (h the element length) in the line's own frame; when
//! the loads' centre has moved one shift unit (a support period, or one element on a bed
//! alone) past the window's centre, the nodes shift by whole units: the rear ones leave, new
//! ones at rest enter ahead. Since a shift is by a period of the line, the matrices do not
//! change and are factored once. Damping layers at both ends (quadratic ramps of viscous
//! damping) absorb the waves that reach them, so the window behaves as a piece of an endless
//! line; what it misses is stated as its truncation error (tested by doubling the window).

use super::periodic::Support;
use serde::Serialize;

/// The line under the window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Line {
    /// Bending stiffness EI  [N·m²].
    pub ei: f64,
    /// Mass per metre m'  [kg/m].
    pub mass_per_m: f64,
    /// Supports every `span_m` (`None`: no point supports, a bed alone).
    pub supports: Option<(f64, Support)>,
    /// A Kelvin bed (k per metre [N/m²], c per metre [N·s/m²]).
    pub bed: Option<(f64, f64)>,
    /// The beam's own damping: ratio ζ at circular frequency ω [rad/s], as stiffness-
    /// proportional damping (2ζ/ω)·K_bending (ζ grows with frequency, as in steel).
    pub beam_damping: (f64, f64),
}

/// How the window is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Window {
    /// Element length h  [m].
    pub element_m: f64,
    /// Length ahead of the loads' centre  [m].
    pub ahead_m: f64,
    /// Length behind it  [m].
    pub behind_m: f64,
    /// Length of each absorbing end layer (inside the window)  [m].
    pub absorbing_m: f64,
    /// The layers' largest damping per metre  [N·s/m²].
    pub absorbing_n_s_m2: f64,
}

/// A symmetric band matrix (half bandwidth 3: two dofs per node, one node either side).
#[derive(Debug, Clone)]
struct Band {
    n: usize,
    /// a[i][d] = A[i][i + d], d = 0 ..= 3.
    a: Vec<[f64; 4]>,
}

impl Band {
    fn zeros(n: usize) -> Self {
        Self {
            n,
            a: vec![[0.0; 4]; n],
        }
    }

    fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        self.a[i][j - i] += v;
    }

    fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        if j - i > 3 {
            0.0
        } else {
            self.a[i][j - i]
        }
    }

    /// y += s·A x.
    fn mul_add(&self, x: &[f64], s: f64, y: &mut [f64]) {
        for i in 0..self.n {
            let r = &self.a[i];
            let mut acc = r[0] * x[i];
            for d in 1..4 {
                if i + d < self.n {
                    acc += r[d] * x[i + d];
                }
                if i >= d {
                    acc += self.a[i - d][d] * x[i - d];
                }
            }
            y[i] += s * acc;
        }
    }

    /// The Cholesky factor L (lower, same band) of this SPD matrix: l[i][d] = L[i][i − d].
    fn cholesky(&self) -> Option<Vec<[f64; 4]>> {
        let n = self.n;
        let mut l = vec![[0.0f64; 4]; n];
        for i in 0..n {
            for d in (0..4).rev() {
                if d > i {
                    continue;
                }
                let j = i - d;
                // L[i][j] = (A[i][j] − Σ_k L[i][k] L[j][k]) / L[j][j], k from max(i−3, 0) to j−1.
                let mut s = self.get(i, j);
                for k in i.saturating_sub(3)..j {
                    s -= l[i][i - k] * l[j][j - k];
                }
                if d == 0 {
                    if s.is_nan() || s <= 0.0 {
                        return None;
                    }
                    l[i][0] = s.sqrt();
                } else {
                    l[i][d] = s / l[j][0];
                }
            }
        }
        Some(l)
    }
}

/// Solves L Lᵀ x = b in place.
fn solve(l: &[[f64; 4]], b: &mut [f64]) {
    let n = b.len();
    for i in 0..n {
        let mut s = b[i];
        for d in 1..4 {
            if i >= d {
                s -= l[i][d] * b[i - d];
            }
        }
        b[i] = s / l[i][0];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for d in 1..4 {
            if i + d < n {
                s -= l[i + d][d] * b[i + d];
            }
        }
        b[i] = s / l[i][0];
    }
}

/// Newmark's γ and β (average acceleration).
const GAMMA: f64 = 0.5;
const BETA: f64 = (GAMMA + 0.5) * (GAMMA + 0.5) / 4.0;

/// Why a window cannot be built.
#[derive(Debug, Clone, PartialEq)]
pub enum WindowError {
    /// A length or parameter that must be positive is not.
    Bad(&'static str, f64),
    /// The element length does not divide the support spacing.
    Spacing {
        /// Element length  [m].
        element_m: f64,
        /// Support spacing  [m].
        span_m: f64,
    },
    /// The effective stiffness is not positive definite (a line with nothing holding it up).
    Singular,
}

impl std::fmt::Display for WindowError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Bad(what, v) => write!(f, "{what} = {v}: must be positive"),
            Self::Spacing { element_m, span_m } => write!(
                f,
                "element {element_m} m does not divide the support spacing {span_m} m"
            ),
            Self::Singular => write!(
                f,
                "the line has nothing holding it up (no supports, no bed)"
            ),
        }
    }
}

impl std::error::Error for WindowError {}

/// The moving window of an infinite line.
#[derive(Debug, Clone)]
pub struct LineTrack {
    line: Line,
    window: Window,
    h: f64,
    /// The first node's place in the line's frame  [m].
    x0: f64,
    /// Nodes per shift.
    shift_nodes: usize,
    nodes: usize,
    m: Band,
    c: Band,
    k: Band,
    /// Constrained dofs (rigid supports' w).
    fixed: Vec<bool>,
    factor: Vec<[f64; 4]>,
    /// The Cholesky factor of the constrained K (the static line, [`Self::settle`]).
    static_factor: Vec<[f64; 4]>,
    u: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    rhs: Vec<f64>,
    tmp: Vec<f64>,
    /// Shifts so far.
    pub shifts: u64,
}

/// Hermite shape functions of an element of length h at ξ ∈ [0, 1], and their x-derivatives.
fn hermite(xi: f64, h: f64) -> ([f64; 4], [f64; 4]) {
    let (x2, x3) = (xi * xi, xi * xi * xi);
    (
        [
            1.0 - 3.0 * x2 + 2.0 * x3,
            h * (xi - 2.0 * x2 + x3),
            3.0 * x2 - 2.0 * x3,
            h * (x3 - x2),
        ],
        [
            (-6.0 * xi + 6.0 * x2) / h,
            1.0 - 4.0 * xi + 3.0 * x2,
            (6.0 * xi - 6.0 * x2) / h,
            3.0 * x2 - 2.0 * xi,
        ],
    )
}

impl LineTrack {
    /// The window around `centre_m`, at rest and straight, stepped over ticks of `tick_s`.
    pub fn new(
        line: Line,
        window: Window,
        tick_s: f64,
        centre_m: f64,
    ) -> Result<Self, WindowError> {
        let he = window.element_m;
        for (what, v) in [
            ("element length", he),
            ("window ahead", window.ahead_m),
            ("window behind", window.behind_m),
            ("tick", tick_s),
            ("EI", line.ei),
            ("mass per metre", line.mass_per_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(WindowError::Bad(what, v));
            }
        }
        if !(window.absorbing_m >= 0.0 && window.absorbing_n_s_m2 >= 0.0) {
            return Err(WindowError::Bad("absorbing layer", window.absorbing_m));
        }
        let shift_nodes = match line.supports {
            Some((span, _)) => {
                let per = span / he;
                if (per - per.round()).abs() > 1e-9 || per.round() < 1.0 {
                    return Err(WindowError::Spacing {
                        element_m: he,
                        span_m: span,
                    });
                }
                per.round() as usize
            }
            None => 1,
        };
        let unit = shift_nodes as f64 * he;
        // Whole shift units either side, so supports sit on nodes.
        let back = (window.behind_m / unit).ceil() as usize;
        let fwd = (window.ahead_m / unit).ceil() as usize;
        let base = (centre_m / unit).floor() as i64 - back as i64;
        let x0 = base as f64 * unit;
        let nodes = (back + fwd) * shift_nodes + 1;
        let n = 2 * nodes;
        let (ei, mp) = (line.ei, line.mass_per_m);
        let (mut m, mut c, mut k) = (Band::zeros(n), Band::zeros(n), Band::zeros(n));
        let ke = [
            [12.0, 6.0 * he, -12.0, 6.0 * he],
            [6.0 * he, 4.0 * he * he, -6.0 * he, 2.0 * he * he],
            [-12.0, -6.0 * he, 12.0, -6.0 * he],
            [6.0 * he, 2.0 * he * he, -6.0 * he, 4.0 * he * he],
        ];
        let me = [
            [156.0, 22.0 * he, 54.0, -13.0 * he],
            [22.0 * he, 4.0 * he * he, 13.0 * he, -3.0 * he * he],
            [54.0, 13.0 * he, 156.0, -22.0 * he],
            [-13.0 * he, -3.0 * he * he, -22.0 * he, 4.0 * he * he],
        ];
        let len = (nodes - 1) as f64 * he;
        let (bk, bc) = line.bed.unwrap_or((0.0, 0.0));
        let (zeta, w_ref) = line.beam_damping;
        let beta_k = if zeta > 0.0 && w_ref > 0.0 {
            2.0 * zeta / w_ref
        } else {
            0.0
        };
        for e in 0..nodes - 1 {
            // The absorbing layers' damping at the element's middle.
            let mid = (e as f64 + 0.5) * he;
            let depth = if window.absorbing_m > 0.0 {
                let into = (window.absorbing_m - mid.min(len - mid)) / window.absorbing_m;
                into.clamp(0.0, 1.0)
            } else {
                0.0
            };
            let ce = bc + window.absorbing_n_s_m2 * depth * depth;
            for a in 0..4 {
                for b in a..4 {
                    let (i, j) = (2 * e + a, 2 * e + b);
                    let mass = he / 420.0 * me[a][b];
                    let bend = ei / he.powi(3) * ke[a][b];
                    k.add(i, j, bend + bk * mass);
                    m.add(i, j, mp * mass);
                    c.add(i, j, ce * mass + beta_k * bend);
                }
            }
        }
        // Both ends clamped: the line ahead is at rest, so the node a shift adds there is the
        // clamp moved on (no energy enters); the rear clamp takes what a shift hands it.
        // A free end moving through the line pumped energy in at every shift (found by
        // test: ×3 a shift at 500 m/s), a clamped one can only take it out.
        let mut fixed = vec![false; n];
        for d in [0, 1, n - 2, n - 1] {
            fixed[d] = true;
        }
        if let Some((_, sup)) = line.supports {
            for node in (0..nodes).step_by(shift_nodes) {
                match sup {
                    Support::Rigid => fixed[2 * node] = true,
                    Support::Pillar {
                        stiffness_n_m,
                        damping_n_s_m,
                    } => {
                        k.add(2 * node, 2 * node, stiffness_n_m);
                        c.add(2 * node, 2 * node, damping_n_s_m);
                    }
                }
            }
        }
        let mut t = Self {
            line,
            window,
            h: tick_s,
            x0,
            shift_nodes,
            nodes,
            m,
            c,
            k,
            fixed,
            factor: Vec::new(),
            static_factor: Vec::new(),
            u: vec![0.0; n],
            v: vec![0.0; n],
            a: vec![0.0; n],
            rhs: vec![0.0; n],
            tmp: vec![0.0; n],
            shifts: 0,
        };
        let h = tick_s;
        let eff = t.constrained(|i, j| {
            t.k.get(i, j) + GAMMA / (BETA * h) * t.c.get(i, j) + t.m.get(i, j) / (BETA * h * h)
        });
        t.static_factor = t
            .constrained(|i, j| t.k.get(i, j))
            .cholesky()
            .ok_or(WindowError::Singular)?;
        t.factor = eff.cholesky().ok_or(WindowError::Singular)?;
        Ok(t)
    }

    /// The window's span in the line's frame  [m].
    pub fn extent(&self) -> (f64, f64) {
        let he = self.window.element_m;
        (self.x0, self.x0 + (self.nodes - 1) as f64 * he)
    }

    /// The line.
    pub fn line(&self) -> &Line {
        &self.line
    }

    /// Sets the window to the static deflection under `loads` (x, F down) — a line standing
    /// under its vehicle at t = 0.
    pub fn settle(&mut self, loads: &[(f64, f64)]) -> Result<(), WindowError> {
        let n = 2 * self.nodes;
        let l = &self.static_factor;
        let mut f = vec![0.0; n];
        self.loads_into(loads, &mut f);
        solve(l, &mut f);
        self.u = f;
        self.v.fill(0.0);
        self.a.fill(0.0);
        Ok(())
    }

    /// The band matrix of `entry(i, j)` with the constrained dofs' rows and columns replaced
    /// by the identity's.
    fn constrained(&self, entry: impl Fn(usize, usize) -> f64) -> Band {
        let n = self.fixed.len();
        let mut b = Band::zeros(n);
        for i in 0..n {
            for j in i..(i + 4).min(n) {
                let v = if self.fixed[i] || self.fixed[j] {
                    0.0
                } else {
                    entry(i, j)
                };
                b.add(i, j, v);
            }
            if self.fixed[i] {
                b.a[i][0] = 1.0;
            }
        }
        b
    }

    /// Consistent nodal forces of point loads (x, F down).
    fn loads_into(&self, loads: &[(f64, f64)], f: &mut [f64]) {
        let he = self.window.element_m;
        for &(x, force) in loads {
            let Some((e, xi)) = self.element(x) else {
                continue;
            };
            let (nf, _) = hermite(xi, he);
            for (a, s) in nf.iter().enumerate() {
                let i = 2 * e + a;
                if !self.fixed[i] {
                    f[i] += force * s;
                }
            }
        }
    }

    /// The element holding x and the place along it; `None` outside the window.
    fn element(&self, x: f64) -> Option<(usize, f64)> {
        let he = self.window.element_m;
        let r = (x - self.x0) / he;
        if !(r >= 0.0 && r <= (self.nodes - 1) as f64) {
            return None;
        }
        let e = (r.floor() as usize).min(self.nodes - 2);
        Some((e, r - e as f64))
    }

    /// (w, ∂w/∂t, ∂w/∂x) at x (zeros outside the window: the line there is taken at rest).
    pub fn deflection(&self, x: f64) -> (f64, f64, f64) {
        let Some((e, xi)) = self.element(x) else {
            return (0.0, 0.0, 0.0);
        };
        let (nf, dn) = hermite(xi, self.window.element_m);
        let (mut w, mut wt, mut wx) = (0.0, 0.0, 0.0);
        for a in 0..4 {
            let i = 2 * e + a;
            w += nf[a] * self.u[i];
            wt += nf[a] * self.v[i];
            wx += dn[a] * self.u[i];
        }
        (w, wt, wx)
    }

    /// Moves the window by whole shift units until `centre_m` lies within half a unit of its
    /// middle (ahead/behind as laid out).
    pub fn follow(&mut self, centre_m: f64) {
        let he = self.window.element_m;
        let unit = self.shift_nodes as f64 * he;
        let back = (self.window.behind_m / unit).ceil();
        loop {
            let want = ((centre_m / unit).floor() - back) * unit;
            if want > self.x0 + 0.5 * unit {
                self.shift(1);
            } else if want < self.x0 - 0.5 * unit {
                self.shift(-1);
            } else {
                break;
            }
        }
    }

    fn shift(&mut self, dir: i64) {
        let d = 2 * self.shift_nodes;
        let n = self.u.len();
        for s in [&mut self.u, &mut self.v, &mut self.a] {
            if dir > 0 {
                s.copy_within(d.., 0);
                s[n - d..].fill(0.0);
            } else {
                s.copy_within(..n - d, d);
                s[..d].fill(0.0);
            }
        }
        for (i, f) in self.fixed.iter().enumerate() {
            if *f {
                self.u[i] = 0.0;
                self.v[i] = 0.0;
                self.a[i] = 0.0;
            }
        }
        self.x0 += dir as f64 * self.shift_nodes as f64 * self.window.element_m;
        self.shifts += 1;
    }

    /// Advances one tick holding the forces `(x, F)` (F > 0 down) at their places:
    /// Newmark's average acceleration (γ = ½, β = ¼: second order, no numerical damping).
    pub fn advance(&mut self, loads: &[(f64, f64)]) {
        let (h, g, b) = (self.h, GAMMA, BETA);
        let n = self.u.len();
        let mut rhs = std::mem::take(&mut self.rhs);
        rhs.fill(0.0);
        self.loads_into(loads, &mut rhs);
        for i in 0..n {
            self.tmp[i] =
                self.u[i] / (b * h * h) + self.v[i] / (b * h) + (0.5 / b - 1.0) * self.a[i];
        }
        self.m.mul_add(&self.tmp, 1.0, &mut rhs);
        for i in 0..n {
            self.tmp[i] = g / (b * h) * self.u[i]
                + (g / b - 1.0) * self.v[i]
                + h * (0.5 * g / b - 1.0) * self.a[i];
        }
        self.c.mul_add(&self.tmp, 1.0, &mut rhs);
        for (r, f) in rhs.iter_mut().zip(&self.fixed) {
            if *f {
                *r = 0.0;
            }
        }
        solve(&self.factor, &mut rhs);
        for (i, &un) in rhs.iter().enumerate() {
            let an =
                (un - self.u[i]) / (b * h * h) - self.v[i] / (b * h) - (0.5 / b - 1.0) * self.a[i];
            self.v[i] += h * ((1.0 - g) * self.a[i] + g * an);
            self.a[i] = an;
            self.u[i] = un;
        }
        self.rhs = rhs;
    }

    /// Degrees of freedom in the window.
    pub fn dofs(&self) -> usize {
        self.u.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_cholesky_solves_a_band_system() {
        let n = 9;
        let mut a = Band::zeros(n);
        for i in 0..n {
            a.add(i, i, 10.0 + i as f64);
            for d in 1..4 {
                if i + d < n {
                    a.add(i, i + d, 1.0 / (1.0 + d as f64 + i as f64));
                }
            }
        }
        let x: Vec<f64> = (0..n).map(|i| (i as f64).sin() + 0.3).collect();
        let mut b = vec![0.0; n];
        a.mul_add(&x, 1.0, &mut b);
        let l = a.cholesky().unwrap();
        solve(&l, &mut b);
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-13, "{i}: {} vs {}", b[i], x[i]);
        }
    }
}

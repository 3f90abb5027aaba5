//! State feedback with an observer for the vehicle's magnets (`controller.law = "lqr"`): the
//! linear-quadratic regulator on the linearised vehicle (Kalman 1960; Anderson & Moore,
//! *Optimal Control: Linear Quadratic Methods*, 1989) and a steady-state Kalman–Bucy observer
//! of it from the gap sensors and current probes (Kalman & Bucy 1961) — the separation
//! principle's LQG structure, as proposed for EMS vehicles by e.g. Sinha, *Electromagnetic
//! Suspension: Dynamics and Control*, IEE 1987, ch. 7. docs/CONTROL-MODEL.md has the equations.
//!
//! The design model is the standing loop of [`super::StandingLoop`] (body, modules, coils and,
//! with `track = "flexible"`, the modes of the beams under the vehicle), linearised at its fixed
//! point with the coil voltages held: ẋ = A x + B u, y = C x (deviations), y every magnet's gap,
//! gap rate and current. u = u₀ − K x̂, and x̂̇ = A x̂ + B (u − u₀) + L (y − y₀ − C x̂).

use super::{Linearisation, StandingLoop};
use crate::riccati;
use nalgebra::{Complex, DMatrix};

/// The observer's noise model: white noise on each sensor channel, a force disturbance on each
/// magnet and a voltage disturbance on each coil (the intensities' ratios set the observer's
/// gain).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverNoise {
    /// Gap noise  [m].
    pub gap_m: f64,
    /// Gap-rate noise  [m/s].
    pub gap_rate_m_s: f64,
    /// Current noise  [A].
    pub current_a: f64,
    /// Force disturbance per magnet, as a share of its static load.
    pub force_share: f64,
    /// Voltage disturbance per coil, as a share of its equilibrium voltage.
    pub voltage_share: f64,
}

/// The state feedback u = u₀ − K x̂ with its continuous observer, over a design model.
#[derive(Debug, Clone)]
pub struct StateFeedback {
    /// The design model's states (x̂'s components).
    pub names: Vec<String>,
    /// K  (magnets × states).
    pub k: DMatrix<f64>,
    /// The design model's A, B, C.
    pub a: DMatrix<f64>,
    /// B.
    pub b: DMatrix<f64>,
    /// C.
    pub c: DMatrix<f64>,
    /// The observer's gain L  (states × 3 per magnet).
    pub l: DMatrix<f64>,
    /// The sensors' readings at the design point.
    pub y0: Vec<f64>,
    /// The coil voltages there  [V].
    pub u0: Vec<f64>,
    /// Symmetric limit on each command  [V].
    pub limit: Option<f64>,
    /// Typical size of each state.
    pub scales: Vec<f64>,
    /// The observer's process-noise intensity W (on ẋ).
    pub w: DMatrix<f64>,
    /// Its measurement-noise intensity V.
    pub v: DMatrix<f64>,
}

/// Diagonal scaling of the design model (states by their typical sizes, voltages by u₀,
/// readings by their channels' sizes), so that the Riccati solver sees numbers near 1.
struct Scaling {
    x: Vec<f64>,
    u: f64,
    y: Vec<f64>,
}

impl Scaling {
    fn of(lin: &Linearisation) -> Self {
        let u = lin.u0.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let n = lin.u0.len();
        let g = lin.y0.iter().step_by(3).fold(0.0f64, |m, v| m.max(v.abs()));
        // The heave rate's typical size (the second body state's).
        let rate = lin.scales.get(1).copied().unwrap_or(g);
        let y = (0..n)
            .flat_map(|j| [g, rate, lin.y0[3 * j + 2].abs().max(1.0)])
            .collect();
        Self {
            x: lin.scales.clone(),
            u,
            y,
        }
    }

    fn tx(&self) -> DMatrix<f64> {
        DMatrix::from_diagonal(&nalgebra::DVector::from_vec(self.x.clone()))
    }

    fn tx_inv(&self) -> DMatrix<f64> {
        DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            self.x.len(),
            self.x.iter().map(|v| 1.0 / v),
        ))
    }

    fn ty_inv(&self) -> DMatrix<f64> {
        DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            self.y.len(),
            self.y.iter().map(|v| 1.0 / v),
        ))
    }
}

/// Weights of the LQR's cost ∫ (xᵀQx + uᵀRu) dt.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct LqrWeights {
    /// Diagonal terms: a state's name (or a prefix ending in `*`), or `gap` / `gap_rate` for
    /// every magnet's gap (rate) deviation (Q += w CᵀC over those rows)  [1/unit²].
    pub q: Vec<(String, f64)>,
    /// R = r I on the coil voltages  [1/V²].
    pub r: f64,
}

impl LqrWeights {
    /// Q over the design model's states.
    pub fn q_matrix(&self, lin: &Linearisation) -> Result<DMatrix<f64>, String> {
        let m = lin.names.len();
        let mut q = DMatrix::<f64>::zeros(m, m);
        for (name, w) in &self.q {
            if !w.is_finite() || *w < 0.0 {
                return Err(format!(
                    "--q {name}={w}: a weight must be finite and not negative"
                ));
            }
            let rows: Option<usize> = match name.as_str() {
                "gap" => Some(0),
                "gap_rate" => Some(1),
                _ => None,
            };
            if let Some(off) = rows {
                for r in (off..lin.c.nrows()).step_by(3) {
                    let row = lin.c.row(r);
                    q += row.transpose() * row * *w;
                }
                continue;
            }
            let hits: Vec<usize> = match name.strip_suffix('*') {
                Some(p) => (0..m).filter(|&i| lin.names[i].starts_with(p)).collect(),
                None => (0..m).filter(|&i| lin.names[i] == *name).collect(),
            };
            if hits.is_empty() {
                return Err(format!(
                    "--q {name}: no such state; the design model's states are gap, gap_rate, {}",
                    lin.names.join(", ")
                ));
            }
            for i in hits {
                q[(i, i)] += w;
            }
        }
        Ok(q)
    }
}

/// The LQR gain of the design model `lin` for `weights` (the states scaled to their typical
/// sizes before the Riccati equation is solved, the gain scaled back).
pub fn design_lqr(lin: &Linearisation, weights: &LqrWeights) -> Result<DMatrix<f64>, String> {
    if !weights.r.is_finite() || weights.r <= 0.0 {
        return Err(format!(
            "--r {}: must be greater than zero (free voltage makes the gain infinite)",
            weights.r
        ));
    }
    let q = weights.q_matrix(lin)?;
    let s = Scaling::of(lin);
    let (t, ti) = (s.tx(), s.tx_inv());
    let n = lin.u0.len();
    let at = &ti * &lin.a * &t;
    let bt = &ti * &lin.b * s.u;
    let qt = &t * q * &t;
    let rt = DMatrix::<f64>::identity(n, n) * (weights.r * s.u * s.u);
    let kt = riccati::lqr(&at, &bt, &qt, &rt).map_err(|e| format!("LQR: {e}"))?;
    Ok(kt * s.u * ti)
}

impl StateFeedback {
    /// The feedback u = u₀ − K x̂ (`k` over `lin`'s states) with the steady-state Kalman–Bucy
    /// observer of `lin` for `noise`, each command limited to ±`limit`.
    pub fn new(
        lin: &Linearisation,
        k: DMatrix<f64>,
        noise: &ObserverNoise,
        loads_n: &[f64],
        limit: Option<f64>,
    ) -> Result<Self, String> {
        let n = lin.u0.len();
        let m = lin.names.len();
        if k.shape() != (n, m) {
            return Err(format!(
                "the gains are {}×{}; the design model has {n} magnets and {m} states",
                k.nrows(),
                k.ncols()
            ));
        }
        let s = Scaling::of(lin);
        let (t, ti, tyi) = (s.tx(), s.tx_inv(), s.ty_inv());
        // A force disturbance on magnet j acts on the body and the rail as its coil current's
        // force does: A's current column without the coils' own rows, per newton.
        let currents = lin
            .names
            .iter()
            .position(|n| n == "i1")
            .ok_or("the design model has no coil current i1")?;
        let mut e = DMatrix::<f64>::zeros(m, n);
        for j in 0..n {
            let col = currents + j;
            // ∂F/∂i = 2F₀/i₀ at the fixed point.
            let i0 = lin.y0[3 * j + 2];
            let dfdi = 2.0 * loads_n[j] / i0;
            for r in 0..m {
                if !(currents..currents + n).contains(&r) {
                    e[(r, j)] = lin.a[(r, col)] / dfdi;
                }
            }
        }
        let sigma_f = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            n,
            loads_n.iter().map(|f| (noise.force_share * f).powi(2)),
        ));
        let sigma_u = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            n,
            lin.u0.iter().map(|u| (noise.voltage_share * u).powi(2)),
        ));
        let w = &e * sigma_f * e.transpose() + &lin.b * sigma_u * lin.b.transpose();
        let v = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            3 * n,
            (0..n).flat_map(|_| {
                [
                    noise.gap_m.powi(2),
                    noise.gap_rate_m_s.powi(2),
                    noise.current_a.powi(2),
                ]
            }),
        ));
        let at = &ti * &lin.a * &t;
        let ct = &tyi * &lin.c * &t;
        let wt = &ti * &w * &ti;
        let vt = &tyi * &v * &tyi;
        let lt = riccati::kalman(&at, &ct, &wt, &vt).map_err(|e| format!("observer: {e}"))?;
        let l = &t * lt * &tyi;
        Ok(Self {
            names: lin.names.clone(),
            k,
            a: lin.a.clone(),
            b: lin.b.clone(),
            c: lin.c.clone(),
            l,
            y0: lin.y0.clone(),
            u0: lin.u0.clone(),
            limit,
            scales: lin.scales.clone(),
            w,
            v,
        })
    }

    /// The design model of a standing loop (its PD/PID laws are not used: the voltages are
    /// held), on a rigid rail or over the beams under it.
    pub fn design_model(lp: &StandingLoop, rigid: bool) -> Result<Linearisation, String> {
        let lp = if rigid {
            lp.clone().on_rigid_rail()
        } else {
            lp.clone()
        };
        lp.linearise()
    }

    /// Number of observer states.
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// u = u₀ − K x̂, each limited.
    pub fn command(&self, xh: &[f64]) -> Vec<f64> {
        (0..self.u0.len())
            .map(|j| {
                let mut u = self.u0[j];
                for (c, x) in xh.iter().enumerate() {
                    u -= self.k[(j, c)] * x;
                }
                self.limit.map_or(u, |l| u.clamp(-l, l))
            })
            .collect()
    }

    /// x̂̇ = A x̂ + B (u − u₀) + L (y − y₀ − C x̂).
    pub fn observer_rhs(&self, xh: &[f64], u: &[f64], y: &[f64], dx: &mut [f64]) {
        let m = self.dim();
        let innov: Vec<f64> = (0..y.len())
            .map(|r| y[r] - self.y0[r] - (0..m).map(|c| self.c[(r, c)] * xh[c]).sum::<f64>())
            .collect();
        for (r, out) in dx.iter_mut().enumerate().take(m) {
            let mut d = 0.0;
            for (c, x) in xh.iter().enumerate() {
                d += self.a[(r, c)] * x;
            }
            for (j, uj) in u.iter().enumerate() {
                d += self.b[(r, j)] * (uj - self.u0[j]);
            }
            for (q, v) in innov.iter().enumerate() {
                d += self.l[(r, q)] * v;
            }
            *out = d;
        }
    }

    /// Eigenvalues of M, balanced first by the states' typical sizes (T⁻¹MT has M's
    /// eigenvalues; unbalanced, entries 10⁸ apart stall the QR iteration).
    fn balanced_eigenvalues(&self, m: &DMatrix<f64>) -> Vec<Complex<f64>> {
        let t = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(self.scales.clone()));
        let ti = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            self.scales.len(),
            self.scales.iter().map(|v| 1.0 / v),
        ));
        crate::linalg::eigenvalues(&(ti * m * t))
    }

    /// Eigenvalues of the regulator A − BK, sorted by real part.
    pub fn regulator_eigenvalues(&self) -> Vec<Complex<f64>> {
        self.balanced_eigenvalues(&(&self.a - &self.b * &self.k))
    }

    /// Eigenvalues of the observer's error A − LC, sorted by real part.
    pub fn observer_eigenvalues(&self) -> Vec<Complex<f64>> {
        self.balanced_eigenvalues(&(&self.a - &self.l * &self.c))
    }

    /// The digital controller that runs this feedback every `period_ticks` ticks of
    /// `tick_s`, its observer discretised over the sampling period with the readings and
    /// commands held (zero-order hold).
    pub fn digital(&self, tick_s: f64, period_ticks: u64) -> StateFeedbackStep {
        let period = period_ticks.max(1);
        let t = tick_s * period as f64;
        let m = self.dim();
        let n = self.u0.len();
        let ny = self.y0.len();
        let f = &self.a - &self.l * &self.c;
        let mut g = DMatrix::<f64>::zeros(m, n + ny);
        g.view_mut((0, 0), (m, n)).copy_from(&self.b);
        g.view_mut((0, n), (m, ny)).copy_from(&self.l);
        let (phi, gamma) = riccati::zoh(&f, &g, t);
        StateFeedbackStep {
            k: self.k.clone(),
            phi,
            gamma,
            u0: self.u0.clone(),
            y0: self.y0.clone(),
            limit: self.limit,
            period_ticks: period,
            x: vec![0.0; m],
            next: vec![0.0; m],
            w: vec![0.0; n + ny],
            u: self.u0.clone(),
            sampled: false,
            tick_s,
            feedforward: Vec::new(),
        }
    }
}

/// The digital state feedback: at each sampling tick k, u_k = u₀ − K x̂_k (limited), then
/// x̂_{k+1} = Φ x̂_k + Γ [u_k − u₀; y_k − y₀], Φ, Γ the observer's exact zero-order-hold
/// discretisation over the period; u held in between.
#[derive(Debug, Clone)]
pub struct StateFeedbackStep {
    k: DMatrix<f64>,
    phi: DMatrix<f64>,
    gamma: DMatrix<f64>,
    u0: Vec<f64>,
    y0: Vec<f64>,
    limit: Option<f64>,
    period_ticks: u64,
    x: Vec<f64>,
    next: Vec<f64>,
    w: Vec<f64>,
    u: Vec<f64>,
    sampled: bool,
    tick_s: f64,
    feedforward: Vec<crate::control::VoltageSchedule>,
}

impl StateFeedbackStep {
    /// The same controller with a feed-forward voltage per magnet added to each command
    /// before the limit (the observer is told the command with it).
    pub fn with_feedforward(mut self, per_magnet: Vec<crate::control::VoltageSchedule>) -> Self {
        self.feedforward = per_magnet;
        self
    }

    /// Every magnet's command for tick k from the readings `y` (gap, gap rate, current per
    /// magnet): computed at a sampling tick (or before any sample), else held.
    pub fn step(&mut self, k: u64, y: &[f64]) -> &[f64] {
        if self.sampled && !k.is_multiple_of(self.period_ticks) {
            return &self.u;
        }
        self.sampled = true;
        let n = self.u.len();
        let m = self.x.len();
        for j in 0..n {
            let mut u = self.u0[j];
            for c in 0..m {
                u -= self.k[(j, c)] * self.x[c];
            }
            if let Some(ff) = self.feedforward.get(j) {
                u += ff.voltage(k as f64 * self.tick_s);
            }
            self.u[j] = self.limit.map_or(u, |l| u.clamp(-l, l));
            self.w[j] = self.u[j] - self.u0[j];
        }
        for (r, v) in y.iter().enumerate() {
            self.w[n + r] = v - self.y0[r];
        }
        for r in 0..m {
            let mut s = 0.0;
            for c in 0..m {
                s += self.phi[(r, c)] * self.x[c];
            }
            for (c, w) in self.w.iter().enumerate() {
                s += self.gamma[(r, c)] * w;
            }
            self.next[r] = s;
        }
        std::mem::swap(&mut self.x, &mut self.next);
        &self.u
    }

    /// The observer's estimate (deviations from the design point).
    pub fn estimate(&self) -> &[f64] {
        &self.x
    }
}

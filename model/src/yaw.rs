//! The body's sway and yaw between several guidance pairs along it (`guidance.pairs_at_m`,
//! docs/LATERAL-MODEL.md, "Several pairs: the body's yaw"). Each pair is the differential pair
//! of [`crate::guidance`] (its magnets, coils and force law), at its own place x_p along the
//! body (forward positive), with its own controller on its own offset from its own rails.
//!
//! Coordinates: the track frame at the body's centre s = v t, its tangent along the line's
//! design alignment (the frame turns with the curve at v κ(s)). y is the body centre's
//! offset toward the right (outer) rail, ψ its yaw, nose to the right positive. Pair p sits
//! at y + x_p ψ; its rails lie at ρ_p = r(s + x_p) + w_p − d(s, x_p): the rails' alignment
//! irregularity at its place, their lateral deflection there, less the curve's versine
//! d(s, x) = ∫₀ˣ (x − u) κ(s + u) du (the line at s + x lies d toward the inside of its tangent
//! at s). The pair's offset from its rails is e_p = y + x_p ψ − ρ_p.
//!
//! The body (mass M, yaw inertia I about its centre):
//! M ÿ = Σ_p F_p + M a_unc(s) + F_gust,
//! I ψ̈ = Σ_p x_p F_p + I v² κ'(s) + F_gust ℓ_gust,
//! F_p the pair's lateral force; I v² κ' is
//! the frame's angular acceleration (entering a curve the frame turns under the body, which
//! lags it). The passenger at x along the body feels −(Σ F_p + F_gust)/M − x (Σ x_p F_p +
//! F_gust ℓ)/I outward (the forces other than gravity, per mass, at its place).
//!
//! Every pair's rails ρ_p and their rate are evaluated at t_k and held over the tick as
//! ρ_p + ρ̇_p τ (like the spans' deflection in [`crate::guidance::SwayStep`]), the external
//! force, the frame's turn and each pair's rails and coils (a lane switch reaches the front
//! pair first) at t_k.

use crate::guidance::{
    GuidanceGains, GuidancePair, LateralLoad, LateralState, Rails, SwayMetrics, SwaySample, IL, IR,
    Y, YD,
};
use nalgebra::{DMatrix, DVector};

/// Index of the body centre's offset y in a [`YawStep`]'s state.
pub const BY: usize = 0;
/// Index of ẏ.
pub const BYD: usize = 1;
/// Index of the yaw ψ [rad] (nose toward the right rail positive).
pub const PSI: usize = 2;
/// Index of ψ̇ [rad/s].
pub const PSID: usize = 3;
/// The body's states before the pairs' (each pair then has i_R, i_L and ∫e).
pub const BODY: usize = 4;

/// The levitation magnets' lateral pull on a body held by several pairs
/// (`guidance.lev_pole_width_m`; [`crate::offset_magnet`]'s law): each levitation magnet j at
/// x_j along the body is offset from its rail by e_j = y + x_j ψ − ρ_j and pulls the body back
/// with lift_j · lateral_factor(s_j, e_j, w), the lift and gap held over a tick as the plant
/// gives them, its rail ρ_j (the curve's versine and the alignment at s + x_j) held as
/// ρ_j + ρ̇_j τ like the pairs'.
#[derive(Debug, Clone, PartialEq)]
pub struct LevPull {
    /// The levitation magnets' pole width w [m].
    pub pole_width_m: f64,
    /// The body's share of the levitation magnets' pull: its mass over the vehicle's [-].
    pub share: f64,
    /// Each levitation magnet's place along the body from its centre x_j [m].
    pub places_m: Vec<f64>,
    /// Each magnet's aligned lift C i²/s² [N] and gap s [m] now.
    pub magnets: Vec<(f64, f64)>,
    /// Each magnet's rail ρ_j and its rate at the step's start [m, m/s].
    pub rails: Vec<(f64, f64)>,
}

impl LevPull {
    /// The pull on the body at state x, τ into a step: its force (toward the right rail) and
    /// yaw moment Σ x_j F_j [N, N·m].
    pub fn force_and_moment(&self, x: &DVector<f64>, tau: f64) -> (f64, f64) {
        let (mut f, mut m) = (0.0, 0.0);
        for ((&xj, &(lift, gap)), &(r, rd)) in
            self.places_m.iter().zip(&self.magnets).zip(&self.rails)
        {
            let e = x[BY] + xj * x[PSI] - (r + rd * tau);
            let fj =
                self.share * lift * crate::offset_magnet::lateral_factor(gap, e, self.pole_width_m);
            f += fj;
            m += xj * fj;
        }
        (f, m)
    }

    /// Magnet j's offset from its rail at state x (τ = 0) [m].
    pub fn offset_m(&self, x: &DVector<f64>, j: usize) -> f64 {
        x[BY] + self.places_m[j] * x[PSI] - self.rails[j].0
    }
}

/// Several guidance pairs holding one rigid body in sway and yaw.
#[derive(Debug, Clone, PartialEq)]
pub struct PairsBody {
    /// One pair's magnets and coils (all pairs alike); its `mass_kg` is its share M/n.
    pub pair: GuidancePair,
    /// The pairs' places along the body from its centre, forward positive [m].
    pub places_m: Vec<f64>,
    /// The body's mass M [kg].
    pub mass_kg: f64,
    /// The body's yaw moment of inertia about its centre I [kg·m²].
    pub inertia_kg_m2: f64,
    /// The levitation magnets' lateral pull (`None`: the body does not feel them).
    pub levitation: Option<LevPull>,
}

impl PairsBody {
    /// The number of states: the body's 4 and 3 a pair.
    pub fn states(&self) -> usize {
        BODY + 3 * self.places_m.len()
    }

    /// The state's index of pair p's right coil current (then left, then ∫e).
    pub fn coil(p: usize) -> usize {
        BODY + 3 * p
    }

    /// The design point: at rest on the rails, every coil at the bias current.
    pub fn rest(&self) -> DVector<f64> {
        let mut x = DVector::zeros(self.states());
        for p in 0..self.places_m.len() {
            x[Self::coil(p)] = self.pair.bias_current_a;
            x[Self::coil(p) + 1] = self.pair.bias_current_a;
        }
        x
    }

    /// Pair p's view of the state: [e_p, ė_p, i_R, i_L, ∫e_p] with its rails at ρ, moving at
    /// ρ̇.
    pub fn view(&self, x: &DVector<f64>, p: usize, rail: (f64, f64)) -> LateralState {
        let xp = self.places_m[p];
        let c = Self::coil(p);
        LateralState::from_column_slice(&[
            x[BY] + xp * x[PSI] - rail.0,
            x[BYD] + xp * x[PSID] - rail.1,
            x[c],
            x[c + 1],
            x[c + 2],
        ])
    }

    /// ẋ at τ into a step with each pair's Δu, its rails (ρ_p, ρ̇_p at the step's start, held
    /// as ρ_p + ρ̇_p τ) and coils, the external force and yaw moment on the body and the
    /// frame's angular acceleration.
    #[allow(clippy::too_many_arguments)]
    pub fn rhs(
        &self,
        x: &DVector<f64>,
        du: &[f64],
        rails: &[(f64, f64)],
        tau: f64,
        on: &[Rails],
        force_n: f64,
        moment_n_m: f64,
        frame_turn_rad_s2: f64,
    ) -> DVector<f64> {
        let mut d = DVector::zeros(self.states());
        let (mut f, mut m) = (force_n, moment_n_m);
        for (p, &xp) in self.places_m.iter().enumerate() {
            let (r, rd) = rails[p];
            let e = self.view(x, p, (r + rd * tau, rd));
            let fp = self.pair.force_on(e[Y], e[IR], e[IL], on[p]);
            f += fp;
            m += xp * fp;
            // The coils as the pair's own circuit sees them (its gap and gap rate).
            let de = self.pair.rhs_on(&e, du[p], 0.0, on[p]);
            let c = Self::coil(p);
            d[c] = de[IR];
            d[c + 1] = de[IL];
            d[c + 2] = e[Y];
        }
        if let Some(l) = &self.levitation {
            let (fl, ml) = l.force_and_moment(x, tau);
            f += fl;
            m += ml;
        }
        d[BY] = x[BYD];
        d[BYD] = f / self.mass_kg;
        d[PSI] = x[PSID];
        d[PSID] = m / self.inertia_kg_m2 + frame_turn_rad_s2;
        d
    }

    /// Each pair's Δu_p = K_p e_p + K_d ė_p + K_i ∫e_p from the state with the rails at rest.
    pub fn control(&self, x: &DVector<f64>, rails: &[(f64, f64)], g: GuidanceGains) -> Vec<f64> {
        (0..self.places_m.len())
            .map(|p| crate::guidance::control_voltage(&self.view(x, p, rails[p]), g))
            .collect()
    }

    /// The closed loop (continuous PD/PID on every pair) linearised at rest on straight track
    /// by central differences of [`Self::rhs`]: the matrix and the states kept (without K_i
    /// the pairs' integrals are left out, as the single pair's analysis leaves its out).
    pub fn linear(&self, g: GuidanceGains) -> (DMatrix<f64>, Vec<usize>) {
        let n = self.places_m.len();
        let x0 = self.rest();
        let rails = vec![(0.0, 0.0); n];
        let on = vec![Rails::BOTH; n];
        let f = |x: &DVector<f64>| {
            let du = self.control(x, &rails, g);
            self.rhs(x, &du, &rails, 0.0, &on, 0.0, 0.0, 0.0)
        };
        let kept: Vec<usize> = (0..self.states())
            .filter(|&i| g.ki != 0.0 || i < BODY || (i - BODY) % 3 != 2)
            .collect();
        let mut a = DMatrix::zeros(kept.len(), kept.len());
        for (j, &sj) in kept.iter().enumerate() {
            let h = if sj < BODY {
                1e-7
            } else {
                1e-5 * self.pair.bias_current_a
            };
            let (mut xp, mut xm) = (x0.clone(), x0.clone());
            xp[sj] += h;
            xm[sj] -= h;
            let (fp, fm) = (f(&xp), f(&xm));
            for (i, &si) in kept.iter().enumerate() {
                a[(i, j)] = (fp[si] - fm[si]) / (2.0 * h);
            }
        }
        (a, kept)
    }
}

impl PairsBody {
    /// The steady state on the arc of `curve` (constant curvature 1/R, cant θ) at speed v:
    /// the body's centre offset y and yaw ψ, and every pair's offset from its rails
    /// e_p = y + x_p ψ + x_p²/(2R) (the versine). With K_i every pair drives its e_p to 0:
    /// two pairs can (ψ = 0 only when they sit symmetrically), three or more in general cannot
    /// (their integrals wind up against each other: `None`); with PD each pair's static force
    /// at its PD currents balances M a_unc and the moment (Newton on y, ψ). `None` when no
    /// state within the gaps balances.
    pub fn steady_on_arc(
        &self,
        g: GuidanceGains,
        curve: &crate::curve::Curve,
        speed_m_s: f64,
        gravity: f64,
    ) -> Option<([f64; 2], Vec<f64>)> {
        let k = 1.0 / curve.radius_m;
        let a_unc =
            speed_m_s * speed_m_s * k * curve.cant_rad.cos() - gravity * curve.cant_rad.sin();
        let f_ext = self.mass_kg * a_unc;
        let xs = &self.places_m;
        let offsets = |y: f64, psi: f64| -> Vec<f64> {
            xs.iter().map(|x| y + x * psi + k * x * x / 2.0).collect()
        };
        // e_p = 0 at every pair: y + x_p ψ = −x_p²/(2R), least squares (exact for two pairs).
        let aligned = {
            let n = xs.len() as f64;
            let (sx, sxx) = (
                xs.iter().sum::<f64>(),
                xs.iter().map(|x| x * x).sum::<f64>(),
            );
            let rhs: Vec<f64> = xs.iter().map(|x| -k * x * x / 2.0).collect();
            let (b0, b1) = (
                rhs.iter().sum::<f64>(),
                xs.iter().zip(&rhs).map(|(x, r)| x * r).sum::<f64>(),
            );
            let det = n * sxx - sx * sx;
            let y = (b0 * sxx - b1 * sx) / det;
            let psi = (n * b1 - sx * b0) / det;
            [y, psi]
        };
        if g.ki != 0.0 {
            // With K_i every pair drives its own e_p to 0: exact, or the integrals wind up.
            let e = offsets(aligned[0], aligned[1]);
            let tol = 1e-12
                * self
                    .pair
                    .gap_m
                    .max(k * xs.iter().map(|x| x * x).sum::<f64>());
            return e.iter().all(|e| e.abs() <= tol).then_some((aligned, e));
        }
        let (r, i0) = (self.pair.resistance_ohm, self.pair.bias_current_a);
        let force = |e: f64| {
            let d = g.kp * e / r;
            self.pair.force_n(e, i0 - d, i0 + d)
        };
        let residual = |v: [f64; 2]| -> [f64; 2] {
            let e = offsets(v[0], v[1]);
            let mut f = [f_ext, 0.0];
            for (x, e) in xs.iter().zip(&e) {
                f[0] += force(*e);
                f[1] += x * force(*e);
            }
            // The levitation magnets at their places, on the same versine.
            if let Some(l) = &self.levitation {
                for (&xj, &(lift, gap)) in l.places_m.iter().zip(&l.magnets) {
                    let ej = v[0] + xj * v[1] + k * xj * xj / 2.0;
                    let fj = l.share
                        * lift
                        * crate::offset_magnet::lateral_factor(gap, ej, l.pole_width_m);
                    f[0] += fj;
                    f[1] += xj * fj;
                }
            }
            f
        };
        let mut v = aligned;
        for _ in 0..100 {
            let f = residual(v);
            let h = 1e-9;
            let mut j = [[0.0; 2]; 2];
            for c in 0..2 {
                let mut p = v;
                p[c] += h;
                let fp = residual(p);
                let mut m = v;
                m[c] -= h;
                let fm = residual(m);
                j[0][c] = (fp[0] - fm[0]) / (2.0 * h);
                j[1][c] = (fp[1] - fm[1]) / (2.0 * h);
            }
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det == 0.0 || !det.is_finite() {
                return None;
            }
            let dy = (f[0] * j[1][1] - f[1] * j[0][1]) / det;
            let dp = (j[0][0] * f[1] - j[1][0] * f[0]) / det;
            v = [v[0] - dy, v[1] - dp];
            if dy.abs() < 1e-15 && dp.abs() * xs.iter().fold(0.0_f64, |m, x| m.max(x.abs())) < 1e-15
            {
                break;
            }
        }
        let e = offsets(v[0], v[1]);
        let inside = e.iter().all(|e| e.abs() < self.pair.gap_m)
            && e.iter().all(|e| i0 - g.kp * e.abs() / r >= 0.0);
        let f = residual(v);
        (inside && f[0].abs() <= 1e-6 * f_ext.abs().max(1.0)).then_some((v, e))
    }
}

/// What a [`YawStep`]'s outputs carry at t_k: each pair's sample (its offset from its rails,
/// its currents, force and gaps) and the body's yaw.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct YawSample {
    /// Per pair, as [`SwaySample`] (offset_m is e_p; the external force and the track's
    /// acceleration are the body's).
    pub pairs: Vec<SwaySample>,
    /// The body centre's offset y [m].
    pub offset_m: f64,
    /// ψ [rad].
    pub yaw_rad: f64,
    /// ψ̇ [rad/s].
    pub yaw_rate_rad_s: f64,
}

/// The body with several pairs as a plant steps it, tick by tick ([`crate::guidance::SwayStep`]'s
/// semantics): outputs at t_k, then RK4 over [t_k, t_{k+1}] holding every pair's Δu_k.
#[derive(Debug, Clone, PartialEq)]
pub struct YawStep {
    /// The body and its pairs.
    pub body: PairsBody,
    /// What pushes the body (the curve's a_unc acts on M at the body's centre).
    pub load: LateralLoad,
    /// The gust's centre of pressure ahead of the body's centre ℓ [m]: its yaw moment F ℓ.
    pub gust_lever_m: f64,
    /// The rails' alignment r(s) (`[alignment]`; each pair sees it at s + x_p).
    pub alignment: Option<crate::irregularity::Profile>,
    /// The state [y, ẏ, ψ, ψ̇, then i_R, i_L, ∫e of each pair].
    pub x: DVector<f64>,
    /// A lateral gap reached 0 inside a step.
    pub touched: bool,
    /// Where the body's roll has moved every pair sideways at t_k, h_g φ, and its rate h_g φ̇,
    /// toward the right [m, m/s] (`guidance.roll_height_m`; (0, 0) without): every pair sees
    /// its rails shifted by the opposite, held over the tick as a rail is.
    pub roll_shift: (f64, f64),
}

impl YawStep {
    /// The body at the design point.
    pub fn new(body: PairsBody, load: LateralLoad) -> Self {
        let x = body.rest();
        Self {
            body,
            load,
            gust_lever_m: 0.0,
            alignment: None,
            x,
            touched: false,
            roll_shift: (0.0, 0.0),
        }
    }

    /// Pair p's rails at time t in the body's frame, toward the right: ρ_p and ρ̇_p.
    pub fn rail(&self, p: usize, t: f64) -> (f64, f64) {
        self.rail_at(self.body.places_m[p], t)
    }

    /// Every levitation magnet's rail at time t, held for the step that starts there
    /// ([`LevPull::rails`]; nothing without the pull).
    pub fn hold_lev_rails(&mut self, t: f64) {
        let Some(l) = &self.body.levitation else {
            return;
        };
        let rails: Vec<(f64, f64)> = l.places_m.iter().map(|&x| self.rail_at(x, t)).collect();
        if let Some(l) = &mut self.body.levitation {
            l.rails = rails;
        }
    }

    /// The rails at x along the body at time t in the body's frame, toward the right: the
    /// curve's versine, the alignment at s + x, the body's roll shift.
    fn rail_at(&self, xp: f64, t: f64) -> (f64, f64) {
        let v = self.load.speed_m_s;
        let s = v * t;
        let (mut r, mut rd) = (0.0, 0.0);
        if let Some(c) = &self.load.curve {
            let (d, dd) = c.versine(s, xp);
            r -= d;
            rd -= v * dd;
        }
        if let Some(a) = &self.alignment {
            r += a.at(s + xp);
            rd += v * a.slope(s + xp);
        }
        (r - self.roll_shift.0, rd - self.roll_shift.1)
    }

    /// Pair p's rails and coils at time t (a switch at s + x_p).
    pub fn rails_on(&self, p: usize, t: f64) -> Rails {
        let s = self.load.speed_m_s * t + self.body.places_m[p];
        self.load.switch.map_or(Rails::BOTH, |w| w.rails_at(s))
    }

    fn rails(&self, t: f64) -> (Vec<(f64, f64)>, Vec<Rails>) {
        let n = self.body.places_m.len();
        (
            (0..n).map(|p| self.rail(p, t)).collect(),
            (0..n).map(|p| self.rails_on(p, t)).collect(),
        )
    }

    /// The frame's angular acceleration v² κ'(s) at t [rad/s²].
    fn frame_turn(&self, t: f64) -> f64 {
        let v = self.load.speed_m_s;
        self.load
            .curve
            .as_ref()
            .map_or(0.0, |c| v * v * c.curvature_slope(v * t))
    }

    /// Every pair's Δu under continuous-form gains from the state now (the controllers of a
    /// study, as `control_voltage` is the single pair's).
    pub fn control(&self, t: f64, g: GuidanceGains) -> Vec<f64> {
        let (rails, _) = self.rails(t);
        self.body.control(&self.x, &rails, g)
    }

    /// The sample of the state at time t (the levitation magnets' rails held at t).
    pub fn output(&mut self, t: f64) -> YawSample {
        self.hold_lev_rails(t);
        let (a_unc, f) = self.load.at(self.body.mass_kg, t);
        let (rails, on) = self.rails(t);
        let s0 = self.body.pair.gap_m;
        // The levitation magnets' pull, shared out over the pairs as their samples report it.
        let lev = self
            .body
            .levitation
            .as_ref()
            .map_or(0.0, |l| l.force_and_moment(&self.x, 0.0).0)
            / self.body.places_m.len() as f64;
        let pairs = (0..self.body.places_m.len())
            .map(|p| {
                let e = self.body.view(&self.x, p, rails[p]);
                SwaySample {
                    offset_m: e[Y],
                    offset_rate_m_s: e[YD],
                    current_right_a: e[IR],
                    current_left_a: e[IL],
                    force_n: self.body.pair.force_on(e[Y], e[IR], e[IL], on[p]),
                    external_force_n: f,
                    track_acc_m_s2: a_unc,
                    levitation_force_n: lev,
                    gap_right_m: if on[p].right { s0 - e[Y] } else { f64::NAN },
                    gap_left_m: if on[p].left { s0 + e[Y] } else { f64::NAN },
                }
            })
            .collect();
        YawSample {
            pairs,
            offset_m: self.x[BY],
            yaw_rad: self.x[PSI],
            yaw_rate_rad_s: self.x[PSID],
        }
    }

    /// The passenger's lateral acceleration at each pair's place at t with the pairs' Δu
    /// applied: −(Σ F_p + F_gust)/M − x_p (Σ x_q F_q + F_gust ℓ)/I, outward [m/s²].
    pub fn passenger_acc(&self, t: f64) -> Vec<f64> {
        let (a_unc, f) = self.load.at(self.body.mass_kg, t);
        let gust = f - self.body.mass_kg * a_unc;
        let (rails, on) = self.rails(t);
        let (mut sum, mut mom) = (gust, gust * self.gust_lever_m);
        if let Some(l) = &self.body.levitation {
            let (fl, ml) = l.force_and_moment(&self.x, 0.0);
            sum += fl;
            mom += ml;
        }
        for (p, &xp) in self.body.places_m.iter().enumerate() {
            let e = self.body.view(&self.x, p, rails[p]);
            let fp = self.body.pair.force_on(e[Y], e[IR], e[IL], on[p]);
            sum += fp;
            mom += xp * fp;
        }
        self.body
            .places_m
            .iter()
            .map(|&xp| -sum / self.body.mass_kg - xp * mom / self.body.inertia_kg_m2)
            .collect()
    }

    /// Advances from t over one step h holding each pair's Δu (`du`), its rails (as
    /// ρ_p + ρ̇_p τ) and coils, the external force and moment and the frame's turn of t.
    pub fn advance(&mut self, du: &[f64], t: f64, h: f64) {
        self.hold_lev_rails(t);
        let (a_unc, f) = self.load.at(self.body.mass_kg, t);
        let moment = (f - self.body.mass_kg * a_unc) * self.gust_lever_m;
        let turn = self.frame_turn(t);
        let (rails, on) = self.rails(t);
        let s0 = self.body.pair.gap_m;
        let least = std::cell::Cell::new(f64::INFINITY);
        let body = &self.body;
        let stage = |tau: f64, x: &DVector<f64>| -> DVector<f64> {
            for (p, &(r, rd)) in rails.iter().enumerate() {
                let e = x[BY] + body.places_m[p] * x[PSI] - (r + rd * tau);
                let g = if on[p].right { s0 - e } else { f64::INFINITY };
                let g = g.min(if on[p].left { s0 + e } else { f64::INFINITY });
                least.set(least.get().min(g));
            }
            body.rhs(x, du, &rails, tau, &on, f, moment, turn)
        };
        let x0 = self.x.clone();
        let k1 = stage(0.0, &x0);
        let k2 = stage(0.5 * h, &(&x0 + &k1 * (0.5 * h)));
        let k3 = stage(0.5 * h, &(&x0 + &k2 * (0.5 * h)));
        let k4 = stage(h, &(&x0 + &k3 * h));
        self.x = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        let end = self.min_gap_m(t + h);
        self.touched |= least.get() <= 0.0 || end <= 0.0 || self.x[BY].is_nan();
    }

    /// The smallest lateral gap of any pair to a rail that is there at t [m].
    pub fn min_gap_m(&self, t: f64) -> f64 {
        let s0 = self.body.pair.gap_m;
        (0..self.body.places_m.len())
            .map(|p| {
                let e = self.body.view(&self.x, p, self.rail(p, t))[Y];
                let on = self.rails_on(p, t);
                let r = if on.right { s0 - e } else { f64::INFINITY };
                r.min(if on.left { s0 + e } else { f64::INFINITY })
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// What a run of several pairs through a curve shows beyond [`crate::guidance::CurveRun`]'s
/// (which takes the worst pair, the worst place).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct YawRun {
    /// The largest yaw |ψ| [rad].
    pub peak_yaw_rad: f64,
    /// The largest yaw rate |ψ̇| [rad/s].
    pub peak_yaw_rate_rad_s: f64,
    /// The yaw at the arc's midpoint [rad].
    pub arc_yaw_rad: f64,
    /// The body centre's offset y at the arc's midpoint [m].
    pub arc_centre_offset_m: f64,
}

impl PairsBody {
    /// Runs the pairs (continuous-form PD/PID on each, held over each step like a plant's
    /// tick) through `curve` at constant speed, as [`GuidancePair::through_curve`] runs one:
    /// the worst pair's offset, gaps and currents, the passenger at the worst of the pairs'
    /// places (peak, jerk, ride series), and the yaw.
    #[allow(clippy::too_many_arguments)]
    pub fn through_curve(
        &self,
        g: GuidanceGains,
        curve: &crate::curve::Curve,
        speed_m_s: f64,
        gravity: f64,
        h_s: f64,
        gust: Option<&crate::guidance::Gust>,
        gust_lever_m: f64,
        along: &crate::guidance::Along,
    ) -> (crate::guidance::CurveRun, YawRun) {
        let duration = if speed_m_s > 0.0 {
            curve.end_m() / speed_m_s
        } else {
            0.0
        };
        let n = (duration / h_s).round() as u64;
        let pair = self.pair;
        let np = self.places_m.len();
        let mut ride: Vec<SwayMetrics> = (0..np).map(|_| SwayMetrics::new(pair.gap_m)).collect();
        let mid = curve.entry_m + 0.5 * curve.length_m;
        let mut r = crate::guidance::CurveRun::at_start(&pair, curve, speed_m_s, gravity, duration);
        let mut yaw = YawRun {
            peak_yaw_rad: 0.0,
            peak_yaw_rate_rad_s: 0.0,
            arc_yaw_rad: 0.0,
            arc_centre_offset_m: 0.0,
        };
        let mut step = YawStep::new(
            self.clone(),
            LateralLoad {
                curve: Some(*curve),
                gust: gust.copied(),
                switch: None,
                speed_m_s,
                gravity,
            },
        );
        step.gust_lever_m = gust_lever_m;
        step.alignment = along.alignment.clone();
        let mut mid_done = false;
        // The pair with the largest offset so far (its values go to the arc's columns).
        let worst = |o: &YawSample| {
            (0..np)
                .max_by(|&a, &b| {
                    o.pairs[a]
                        .offset_m
                        .abs()
                        .total_cmp(&o.pairs[b].offset_m.abs())
                })
                .unwrap_or(0)
        };
        let mut o = step.output(0.0);
        for k in 0..n {
            let t = k as f64 * h_s;
            let s = speed_m_s * t;
            let du = step.control(t, g);
            let acc = step.passenger_acc(t);
            for p in 0..np {
                let q = &o.pairs[p];
                r.peak_passenger_acc_m_s2 = r.peak_passenger_acc_m_s2.max(acc[p].abs());
                ride[p].push(
                    (t * 1e9).round() as u64,
                    q.offset_m,
                    (q.current_right_a, q.current_left_a),
                    acc[p],
                    du[p],
                    (q.gap_right_m, q.gap_left_m),
                );
            }
            if !mid_done && s >= mid {
                mid_done = true;
                let w = worst(&o);
                r.arc_offset_m = o.pairs[w].offset_m;
                r.arc_current_right_a = o.pairs[w].current_right_a;
                r.arc_current_left_a = o.pairs[w].current_left_a;
                yaw.arc_yaw_rad = o.yaw_rad;
                yaw.arc_centre_offset_m = o.offset_m;
            }
            step.advance(&du, t, h_s);
            if step.touched || !step.x.iter().all(|v| v.is_finite()) {
                r.max_offset_m = pair.gap_m;
                r.min_gap_m = 0.0;
                r.end_offset_m = pair.gap_m.copysign(o.pairs[worst(&o)].offset_m);
                r.contact_s = Some(t + h_s);
                r.duration_s = t + h_s;
                break;
            }
            // The state at t + h: this step's end, the next step's start.
            o = step.output((k + 1) as f64 * h_s);
            for q in &o.pairs {
                r.max_offset_m = r.max_offset_m.max(q.offset_m.abs());
                r.min_gap_m = r.min_gap_m.min(pair.gap_m - q.offset_m.abs());
                r.max_current_a = r.max_current_a.max(q.current_right_a).max(q.current_left_a);
                r.min_current_a = r.min_current_a.min(q.current_right_a).min(q.current_left_a);
            }
            r.end_offset_m = o.pairs[worst(&o)].offset_m;
            yaw.peak_yaw_rad = yaw.peak_yaw_rad.max(o.yaw_rad.abs());
            yaw.peak_yaw_rate_rad_s = yaw.peak_yaw_rate_rad_s.max(o.yaw_rate_rad_s.abs());
        }
        // The passenger: the largest jerk at any pair's place, and the ride series of the place
        // that rides worst (the largest W_y), as a run's summary takes the worst pair's.
        let sums: Vec<_> = ride.iter().filter_map(|m| m.summary()).collect();
        r.peak_jerk_m_s3 = sums.iter().map(|s| s.peak_jerk_m_s3).fold(0.0, f64::max);
        if let Some((_, m)) = sums
            .iter()
            .zip(&ride)
            .max_by(|a, b| a.0.ride_index_wy.total_cmp(&b.0.ride_index_wy))
        {
            r.passenger_acc = m.ride_series().to_vec();
        }
        (r, yaw)
    }
}

/// The body's yaw over a run (`guidance.pairs_at_m`), from its `/guidance/yaw` samples.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct YawSummary {
    /// The largest |ψ| [rad].
    pub peak_yaw_rad: f64,
    /// The largest |ψ̇| [rad/s].
    pub peak_yaw_rate_rad_s: f64,
    /// ψ at the last sample [rad].
    pub end_yaw_rad: f64,
    /// The largest |Σ x_p F_p|, the pairs' yaw moment [N·m].
    pub peak_moment_n_m: f64,
}

impl YawSummary {
    /// One sample: ψ, ψ̇ and the pairs' moment.
    pub fn push(&mut self, yaw_rad: f64, yaw_rate_rad_s: f64, moment_n_m: f64) {
        self.peak_yaw_rad = self.peak_yaw_rad.max(yaw_rad.abs());
        self.peak_yaw_rate_rad_s = self.peak_yaw_rate_rad_s.max(yaw_rate_rad_s.abs());
        self.peak_moment_n_m = self.peak_moment_n_m.max(moment_n_m.abs());
        self.end_yaw_rad = yaw_rad;
    }
}

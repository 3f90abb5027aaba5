//! Lateral guidance (docs/LATERAL-MODEL.md): a differential pair of guidance magnets, left and
//! right of the vehicle, each pulling the vehicle toward its own guidance rail, and the sway of
//! the body they hold. The force law and the coil circuit are the levitation magnet's (MODEL.md
//! eqs. 3.9–3.12): F = C i²/s², L = 2C/s, with back-EMF.
//!
//! Coordinates: y is the body's lateral offset toward the right rail [m]; the right gap is
//! s₀ − y, the left s₀ + y. Both coils carry the bias current i₀ at u₀ = R i₀; the guidance
//! controller commands a differential voltage Δu = K_p y + K_d ẏ + K_i ∫y: u_R = u₀ − Δu,
//! u_L = u₀ + Δu. An external lateral force F_ext (the curve's unbalanced centrifugal force,
//! a gust) acts on the body, positive toward the right rail.
//!
//! State x = [y, ẏ, i_R, i_L, ∫y]. Linearised at y = 0 (docs/LATERAL-MODEL.md, "The pair
//! linearised"): the pair is a negative spring k_s = 4C i₀²/s₀³ with a current gain
//! k_i = 4C i₀/s₀² on the differential current; with PD the loop is stable for
//! R i₀/s₀ < K_p < (s₀ R/2C)·K_d − R i₀/s₀.

use crate::integrate::rk4_step;
use crate::params::MU0;
use nalgebra::{DMatrix, DVector, SVector};

// (The loop in the vertical loop's analysis form, `GuidancePair::linear`, is in
// crate::analysis, which builds on this module.)

/// Number of states of the lateral loop.
pub const NY: usize = 5;
/// The lateral state [y, ẏ, i_R, i_L, ∫y].
pub type LateralState = SVector<f64, NY>;
/// Index of y, the lateral offset toward the right rail [m].
pub const Y: usize = 0;
/// Index of ẏ [m/s].
pub const YD: usize = 1;
/// Index of the right coil's current [A].
pub const IR: usize = 2;
/// Index of the left coil's current [A].
pub const IL: usize = 3;
/// Index of ∫y dt [m·s].
pub const INT_Y: usize = 4;

/// One differential pair of guidance magnets and the body mass it guides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidancePair {
    /// Coil turns N [-].
    pub turns: f64,
    /// Pole area A [m²].
    pub pole_area_m2: f64,
    /// Coil resistance R [Ω].
    pub resistance_ohm: f64,
    /// Nominal lateral gap s₀ of each magnet [m].
    pub gap_m: f64,
    /// Bias current i₀ of both coils [A].
    pub bias_current_a: f64,
    /// The body mass the pair guides [kg].
    pub mass_kg: f64,
    /// Each coil's chopper supply U: its voltage is held within ±U (`None`: an ideal supply).
    pub supply_v: Option<f64>,
}

/// Guidance controller gains on the lateral offset: Δu = K_p y + K_d ẏ + K_i ∫y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceGains {
    /// K_p [V/m].
    pub kp: f64,
    /// K_d [V·s/m].
    pub kd: f64,
    /// K_i [V/(m·s)].
    pub ki: f64,
}

impl GuidancePair {
    /// Magnet constant C = μ₀ N² A / 4 [H·m] (the levitation magnet's).
    pub fn magnet_constant(&self) -> f64 {
        MU0 * self.turns * self.turns * self.pole_area_m2 / 4.0
    }

    /// Bias voltage u₀ = R i₀ [V].
    pub fn bias_voltage_v(&self) -> f64 {
        self.resistance_ohm * self.bias_current_a
    }

    /// Attraction of one magnet at gap `s` and current `i`: C i²/s² [N] (toward its rail).
    pub fn magnet_force_n(&self, gap_m: f64, current_a: f64) -> f64 {
        self.magnet_constant() * current_a * current_a / (gap_m * gap_m)
    }

    /// The pair's lateral force at offset y with currents i_R, i_L [N] (toward the right rail).
    pub fn force_n(&self, y: f64, i_r: f64, i_l: f64) -> f64 {
        self.magnet_force_n(self.gap_m - y, i_r) - self.magnet_force_n(self.gap_m + y, i_l)
    }

    /// Negative stiffness of the pair at y = 0, k_s = ∂F/∂y = 4C i₀²/s₀³ [N/m].
    pub fn stiffness_n_per_m(&self) -> f64 {
        4.0 * self.magnet_constant() * self.bias_current_a.powi(2) / self.gap_m.powi(3)
    }

    /// Current gain of the pair at y = 0 on the differential current Δi = (i_R − i_L)/2,
    /// k_i = ∂F/∂Δi = 4C i₀/s₀² [N/A].
    pub fn current_gain_n_per_a(&self) -> f64 {
        4.0 * self.magnet_constant() * self.bias_current_a / self.gap_m.powi(2)
    }

    /// PD: the lower K_p boundary R i₀/s₀ [V/m] (a real root through 0).
    pub fn kp_min(&self) -> f64 {
        self.resistance_ohm * self.bias_current_a / self.gap_m
    }

    /// PD: the upper K_p boundary at K_d, (s₀ R/2C) K_d − R i₀/s₀ [V/m] (a Hopf crossing).
    pub fn kp_max(&self, kd: f64) -> f64 {
        self.gap_m * self.resistance_ohm / (2.0 * self.magnet_constant()) * kd - self.kp_min()
    }

    /// PD: the smallest K_d with any stable K_p, 4C i₀/s₀² [V·s/m].
    pub fn kd_min(&self) -> f64 {
        4.0 * self.magnet_constant() * self.bias_current_a / self.gap_m.powi(2)
    }

    /// The coil voltages under the control voltage Δu: (u_R, u_L).
    pub fn voltages(&self, du: f64) -> (f64, f64) {
        let u0 = self.bias_voltage_v();
        (u0 - du, u0 + du)
    }

    /// ẋ of the lateral loop with the differential voltage `du` held and the external force
    /// `f_ext` on the body.
    pub fn rhs(&self, x: &LateralState, du: f64, f_ext: f64) -> LateralState {
        self.rhs_on(x, du, f_ext, Rails::BOTH)
    }

    /// The pair's lateral force with only the rails of `rails` there [N].
    pub fn force_on(&self, y: f64, i_r: f64, i_l: f64, rails: Rails) -> f64 {
        let mut f = 0.0;
        if rails.right {
            f += self.magnet_force_n(self.gap_m - y, i_r.max(0.0));
        }
        if rails.left {
            f -= self.magnet_force_n(self.gap_m + y, i_l.max(0.0));
        }
        f
    }

    /// [`Self::rhs`] with only the rails of `rails` there (a lane switch): a magnet without
    /// its rail pulls on nothing, and its coil is switched off (u = 0; its circuit keeps the
    /// inductance of the nominal gap's, 2C/s).
    pub fn rhs_on(&self, x: &LateralState, du: f64, f_ext: f64, rails: Rails) -> LateralState {
        let c = self.magnet_constant();
        let r = self.resistance_ohm;
        let (y, yd, i_r, i_l) = (x[Y], x[YD], x[IR], x[IL]);
        let (s_r, s_l) = (self.gap_m - y, self.gap_m + y);
        let (u_r, u_l) = self.voltages(du);
        // The chopper cannot give more than its supply.
        let supply = |u: f64| self.supply_v.map_or(u, |s| u.clamp(-s, s));
        let (u_r, u_l) = (
            if rails.right_on { supply(u_r) } else { 0.0 },
            if rails.left_on { supply(u_l) } else { 0.0 },
        );
        let mut d = LateralState::zeros();
        d[Y] = yd;
        d[YD] = (self.force_on(y, i_r, i_l, rails) + f_ext) / self.mass_kg;
        // di/dt = s/(2C)(u − iR) − i ṡ/s, ṡ_R = −ẏ, ṡ_L = +ẏ; a coil without its rail keeps
        // the nominal gap's inductance and sees no motion.
        let s0 = self.gap_m;
        let di_r = if rails.right {
            s_r / (2.0 * c) * (u_r - i_r * r) + i_r * yd / s_r
        } else {
            s0 / (2.0 * c) * (u_r - i_r * r)
        };
        let di_l = if rails.left {
            s_l / (2.0 * c) * (u_l - i_l * r) - i_l * yd / s_l
        } else {
            s0 / (2.0 * c) * (u_l - i_l * r)
        };
        // Two-quadrant choppers: the voltage reverses, the current does not go below 0.
        d[IR] = if i_r <= 0.0 && di_r < 0.0 { 0.0 } else { di_r };
        d[IL] = if i_l <= 0.0 && di_l < 0.0 { 0.0 } else { di_l };
        d[INT_Y] = y;
        d
    }

    /// The closed loop's ẋ under `g` (the control voltage from the state).
    pub fn closed_rhs(&self, x: &LateralState, g: GuidanceGains, f_ext: f64) -> LateralState {
        self.rhs(x, control_voltage(x, g), f_ext)
    }

    /// ∂ẋ/∂x with Δu held, and ∂ẋ/∂Δu, at state x (exact derivatives of [`Self::rhs`] with
    /// both coils inside their supply and at positive currents).
    pub fn jacobian(&self, x: &LateralState, du: f64) -> (DMatrix<f64>, DVector<f64>) {
        let c = self.magnet_constant();
        let r = self.resistance_ohm;
        let m = self.mass_kg;
        let (y, yd, i_r, i_l) = (x[Y], x[YD], x[IR], x[IL]);
        let (s_r, s_l) = (self.gap_m - y, self.gap_m + y);
        let (u_r, u_l) = self.voltages(du);
        let mut a = DMatrix::zeros(NY, NY);
        a[(Y, YD)] = 1.0;
        a[(YD, Y)] = (2.0 * c * i_r * i_r / s_r.powi(3) + 2.0 * c * i_l * i_l / s_l.powi(3)) / m;
        a[(YD, IR)] = 2.0 * c * i_r / (s_r * s_r) / m;
        a[(YD, IL)] = -2.0 * c * i_l / (s_l * s_l) / m;
        a[(IR, Y)] = -(u_r - r * i_r) / (2.0 * c) + i_r * yd / (s_r * s_r);
        a[(IR, YD)] = i_r / s_r;
        a[(IR, IR)] = -s_r * r / (2.0 * c) + yd / s_r;
        a[(IL, Y)] = (u_l - r * i_l) / (2.0 * c) + i_l * yd / (s_l * s_l);
        a[(IL, YD)] = -i_l / s_l;
        a[(IL, IL)] = -s_l * r / (2.0 * c) - yd / s_l;
        a[(INT_Y, Y)] = 1.0;
        let mut b = DVector::zeros(NY);
        b[IR] = -s_r / (2.0 * c);
        b[IL] = s_l / (2.0 * c);
        (a, b)
    }

    /// The steady state under a constant external force `f_ext` and gains `g`: with K_i ≠ 0
    /// the offset is 0 and the differential current carries the force exactly
    /// (C((i₀+d)² − (i₀−d)²)/s₀² = 4C i₀ d/s₀² = −F_ext); with PD the offset solves the
    /// force balance with the coils at their steady currents u/R. `None` when no offset
    /// within the gap balances the force.
    pub fn steady_state(&self, g: GuidanceGains, f_ext: f64) -> Option<LateralState> {
        let r = self.resistance_ohm;
        let i0 = self.bias_current_a;
        let mut x = LateralState::zeros();
        if g.ki != 0.0 {
            let d = -f_ext / self.current_gain_n_per_a();
            let du = -d * r;
            x[IR] = i0 + d;
            x[IL] = i0 - d;
            x[INT_Y] = du / g.ki;
            return (x[IR] >= 0.0 && x[IL] >= 0.0).then_some(x);
        }
        // PD: Δu = K_p y, i_R = i₀ − K_p y/R, i_L = i₀ + K_p y/R; balance F(y) + F_ext = 0.
        let balance = |y: f64| {
            let d = g.kp * y / r;
            self.force_n(y, i0 - d, i0 + d) + f_ext
        };
        // The root on the branch through y = 0: from 0 outward in the direction the force
        // pushes, to the first sign change (bisection; the balance is continuous in the gap).
        let dir = if f_ext >= 0.0 { 1.0 } else { -1.0 };
        let f0 = balance(0.0);
        if f0 == 0.0 {
            x[IR] = i0;
            x[IL] = i0;
            return Some(x);
        }
        let steps = 10_000;
        let mut lo = 0.0;
        let mut hi = None;
        for k in 1..steps {
            let y = dir * self.gap_m * k as f64 / steps as f64;
            if balance(y).signum() != f0.signum() {
                hi = Some(y);
                break;
            }
            lo = y;
        }
        let mut hi = hi?;
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if balance(mid).signum() == f0.signum() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let y = 0.5 * (lo + hi);
        let d = g.kp * y / r;
        x[Y] = y;
        x[IR] = i0 - d;
        x[IL] = i0 + d;
        (x[IR] >= 0.0 && x[IL] >= 0.0).then_some(x)
    }

    /// Simulates the closed loop from `x0` for `duration_s` with step `h_s` (RK4, the control
    /// voltage held over each step, like a plant node's), under a constant external force.
    pub fn simulate(
        &self,
        g: GuidanceGains,
        f_ext: f64,
        x0: LateralState,
        h_s: f64,
        duration_s: f64,
    ) -> LateralState {
        let n = (duration_s / h_s).round() as u64;
        let mut x = x0;
        for _ in 0..n {
            let du = control_voltage(&x, g);
            x = rk4_step(
                &|_, s: &LateralState, d: &mut LateralState| *d = self.rhs(s, du, f_ext),
                0.0,
                &x,
                h_s,
            );
        }
        x
    }
}

/// Δu = K_p y + K_d ẏ + K_i ∫y [V].
pub fn control_voltage(x: &LateralState, g: GuidanceGains) -> f64 {
    g.kp * x[Y] + g.kd * x[YD] + g.ki * x[INT_Y]
}

/// The lateral force on a body of mass m in a steady curve of radius R at speed v with cant θ,
/// in the canted track plane: m (v²/R cos θ − g sin θ) [N], positive outward.
pub fn curve_force_n(mass_kg: f64, speed_m_s: f64, radius_m: f64, cant_rad: f64, g: f64) -> f64 {
    mass_kg * (speed_m_s * speed_m_s / radius_m * cant_rad.cos() - g * cant_rad.sin())
}

/// What the line and the body add to a run through a curve besides the curve and a gust
/// ([`GuidancePair::through_curve`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Along {
    /// The levitation magnets' pull back toward their rails (`guidance.lev_pole_width_m`).
    pub levitation: Option<crate::offset_magnet::Levitation>,
    /// The rails' alignment r(s) (`[alignment]`).
    pub alignment: Option<crate::irregularity::Profile>,
}

/// What a run of the pair through a curve shows (`GuidancePair::through_curve`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CurveRun {
    /// Speed [m/s].
    pub speed_m_s: f64,
    /// The arc's radius [m].
    pub radius_m: f64,
    /// The track's unbalanced lateral acceleration on the arc, v²/R cos θ − g sin θ [m/s²].
    pub track_acc_m_s2: f64,
    /// The largest lateral offset |y| [m] (the largest change of either lateral gap).
    pub max_offset_m: f64,
    /// The smallest lateral gap of either magnet [m].
    pub min_gap_m: f64,
    /// The largest and smallest coil current of either magnet [A].
    pub max_current_a: f64,
    /// See [`Self::max_current_a`].
    pub min_current_a: f64,
    /// The passenger's lateral acceleration a_unc − ÿ: its largest magnitude [m/s²].
    pub peak_passenger_acc_m_s2: f64,
    /// Its rate of change: the largest change of its 1 ms means over 10 ms, per 10 ms [m/s³].
    pub peak_jerk_m_s3: f64,
    /// At the arc's midpoint: the offset [m] and the right and left currents [A].
    pub arc_offset_m: f64,
    /// See [`Self::arc_offset_m`].
    pub arc_current_right_a: f64,
    /// See [`Self::arc_offset_m`].
    pub arc_current_left_a: f64,
    /// The offset at the run's end [m].
    pub end_offset_m: f64,
    /// A magnet touched its rail (a lateral gap reached 0) at this time [s].
    pub contact_s: Option<f64>,
    /// The time run [s].
    pub duration_s: f64,
    /// The passenger's lateral acceleration, its means over each [`ACC_SAMPLE_S`] (for a ride
    /// index).
    #[serde(skip)]
    pub passenger_acc: Vec<f64>,
}

/// The interval of `CurveRun::passenger_acc`'s means (a run summary's, [`RIDE_WINDOW_NS`]) [s].
pub const ACC_SAMPLE_S: f64 = RIDE_WINDOW_NS as f64 * 1e-9;

impl CurveRun {
    /// A run of `pair`'s kind through `curve` before its first step: nothing moved yet, the
    /// coils at the bias current, the arc's unbalanced acceleration v²/R cos θ − g sin θ.
    pub fn at_start(
        pair: &GuidancePair,
        curve: &crate::curve::Curve,
        speed_m_s: f64,
        gravity: f64,
        duration_s: f64,
    ) -> Self {
        let i0 = pair.bias_current_a;
        CurveRun {
            speed_m_s,
            radius_m: curve.radius_m,
            track_acc_m_s2: speed_m_s * speed_m_s / curve.radius_m * curve.cant_rad.cos()
                - gravity * curve.cant_rad.sin(),
            max_offset_m: 0.0,
            min_gap_m: pair.gap_m,
            max_current_a: i0,
            min_current_a: i0,
            peak_passenger_acc_m_s2: 0.0,
            peak_jerk_m_s3: 0.0,
            arc_offset_m: 0.0,
            arc_current_right_a: i0,
            arc_current_left_a: i0,
            end_offset_m: 0.0,
            contact_s: None,
            duration_s,
            passenger_acc: Vec::new(),
        }
    }
}

impl GuidancePair {
    /// Runs the closed loop through `curve` at constant speed, from the design point on the
    /// straight before it to the straight after it: RK4 with step `h_s`, the control voltage
    /// held over each step (like a plant node's tick). The external force is the curve's
    /// unbalanced lateral force at the body's position, m (v² κ cos θ − g sin θ), and the
    /// gust's while it blows. With `along.levitation`, the levitation magnets pull the body
    /// back toward their rails (`guidance.lev_pole_width_m`; their lift and gaps as given,
    /// held: the lateral loop alone); with `along.alignment`, the rails wander laterally
    /// (`[alignment]`, stepped at `h_s` as a plant steps it).
    #[allow(clippy::too_many_arguments)]
    pub fn through_curve(
        &self,
        g: GuidanceGains,
        curve: &crate::curve::Curve,
        speed_m_s: f64,
        gravity: f64,
        h_s: f64,
        gust: Option<&Gust>,
        along: &Along,
    ) -> CurveRun {
        let duration = if speed_m_s > 0.0 {
            curve.end_m() / speed_m_s
        } else {
            0.0
        };
        let n = (duration / h_s).round() as u64;
        // The passenger's jerk and ride series as a run's summary takes them (1 ms means).
        let mut ride = SwayMetrics::new(self.gap_m);
        let mid = curve.entry_m + 0.5 * curve.length_m;
        let mut r = CurveRun::at_start(self, curve, speed_m_s, gravity, duration);
        let mut mid_done = false;
        let mut body = SwayStep::new(
            *self,
            LateralLoad {
                curve: Some(*curve),
                gust: gust.copied(),
                switch: None,
                speed_m_s,
                gravity,
            },
        );
        body.levitation = along.levitation.clone();
        body.alignment = along
            .alignment
            .as_ref()
            .and_then(|p| crate::alignment::Alignment::new(p, speed_m_s, h_s));
        for k in 0..n {
            let t = k as f64 * h_s;
            let s = speed_m_s * t;
            let x = body.x;
            let du = control_voltage(&x, g);
            // The passenger feels the forces on the body other than gravity, per mass, outward:
            // −(F_y + F_gust)/m = a_unc − ÿ (a gust pushes the shell, the seat passes it on).
            let acc = body.passenger_acc(du, t);
            r.peak_passenger_acc_m_s2 = r.peak_passenger_acc_m_s2.max(acc.abs());
            ride.push(
                (t * 1e9).round() as u64,
                x[Y],
                (x[IR], x[IL]),
                acc,
                du,
                (self.gap_m - x[Y], self.gap_m + x[Y]),
            );
            if !mid_done && s >= mid {
                mid_done = true;
                r.arc_offset_m = x[Y];
                r.arc_current_right_a = x[IR];
                r.arc_current_left_a = x[IL];
            }
            body.advance(du, t, h_s);
            let x = body.x;
            if body.touched || !x.iter().all(|v| v.is_finite()) {
                // The magnet is at its rail (y = ±s₀); what the struck step computed past it
                // (the force ~1/s² explodes) is not the body's.
                r.max_offset_m = self.gap_m;
                r.min_gap_m = 0.0;
                r.end_offset_m = self.gap_m.copysign(x[Y]);
                r.contact_s = Some(t + h_s);
                r.duration_s = t + h_s;
                break;
            }
            r.max_offset_m = r.max_offset_m.max(x[Y].abs());
            r.min_gap_m = r.min_gap_m.min(self.gap_m - x[Y].abs());
            r.max_current_a = r.max_current_a.max(x[IR]).max(x[IL]);
            r.min_current_a = r.min_current_a.min(x[IR]).min(x[IL]);
            r.end_offset_m = x[Y];
        }
        if let Some(m) = ride.summary() {
            r.peak_jerk_m_s3 = m.peak_jerk_m_s3;
        }
        r.passenger_acc = ride.ride_series().to_vec();
        r
    }
}

/// Which guidance rails are there and which coils are switched on, at one place of the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rails {
    /// The right guidance rail is there.
    pub right: bool,
    /// The left guidance rail is there.
    pub left: bool,
    /// The right coil is energised (u_R = u₀ − Δu; off: u_R = 0).
    pub right_on: bool,
    /// The left coil is energised (u_L = u₀ + Δu; off: u_L = 0).
    pub left_on: bool,
}

impl Rails {
    /// Both rails, both coils on (everywhere but a lane switch).
    pub const BOTH: Rails = Rails {
        right: true,
        left: true,
        right_on: true,
        left_on: true,
    };
}

/// A side of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Toward +y.
    Right,
    /// Toward −y.
    Left,
}

impl Side {
    /// "right" or "left".
    pub fn name(self) -> &'static str {
        match self {
            Side::Right => "right",
            Side::Left => "left",
        }
    }
}

/// A lane switch with no moving track parts (docs/LATERAL-MODEL.md, "A lane switch"): from
/// `at_m` on, over `length_m`, the route the vehicle takes has a guidance rail on one side only,
/// the side it follows (the outer rail of its route: the branch's side to take the branch, the
/// other to go through); the other side's rail diverges away and the crossing rails are
/// interrupted. The vehicle switches that side's coils off `off_lead_m` before the one-sided
/// stretch (their current decays while their rail still holds) and back on `on_lag_m` after
/// the other rail resumes at its nominal place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switch {
    /// Where the one-sided stretch starts [m].
    pub at_m: f64,
    /// Its length [m].
    pub length_m: f64,
    /// The side whose rail the vehicle follows through it.
    pub follow: Side,
    /// How far before the stretch the other side's coils are switched off [m].
    pub off_lead_m: f64,
    /// How far after the stretch they are switched back on [m].
    pub on_lag_m: f64,
}

impl Switch {
    /// What is wrong with the geometry, by key ("switch.KEY"), if anything; `line_m` is the
    /// length of line the run covers.
    pub fn check(&self, line_m: f64) -> Result<(), (&'static str, f64, String)> {
        for (k, v) in [
            ("switch.at_m", self.at_m),
            ("switch.length_m", self.length_m),
            ("switch.off_lead_m", self.off_lead_m),
            ("switch.on_lag_m", self.on_lag_m),
        ] {
            if !v.is_finite() {
                return Err((k, v, "must be a finite number".into()));
            }
        }
        if self.at_m < 0.0 {
            return Err((
                "switch.at_m",
                self.at_m,
                "the switch starts on the line (0 or more)".into(),
            ));
        }
        if self.length_m <= 0.0 {
            return Err((
                "switch.length_m",
                self.length_m,
                "must be greater than zero".into(),
            ));
        }
        if self.off_lead_m < 0.0 || self.off_lead_m > self.at_m {
            return Err((
                "switch.off_lead_m",
                self.off_lead_m,
                format!(
                    "the coils go off on the line before the switch: 0 to switch.at_m ({})",
                    self.at_m
                ),
            ));
        }
        if self.on_lag_m < 0.0 {
            return Err((
                "switch.on_lag_m",
                self.on_lag_m,
                "must not be negative".into(),
            ));
        }
        if self.at_m + self.length_m > line_m {
            return Err((
                "switch.at_m",
                self.at_m,
                format!(
                    "the switch ends at {} m, beyond the line the run covers ({line_m} m: \
                     vehicle.speed_m_s × sim.duration_s)",
                    self.at_m + self.length_m
                ),
            ));
        }
        Ok(())
    }

    /// Where the one-sided stretch ends [m].
    pub fn end_m(&self) -> f64 {
        self.at_m + self.length_m
    }

    /// The rails and coils at place s.
    pub fn rails_at(&self, s: f64) -> Rails {
        let end = self.end_m();
        let absent = s >= self.at_m && s < end;
        let off = s >= self.at_m - self.off_lead_m && s < end + self.on_lag_m;
        match self.follow {
            Side::Right => Rails {
                right: true,
                left: !absent,
                right_on: true,
                left_on: !off,
            },
            Side::Left => Rails {
                right: !absent,
                left: true,
                right_on: !off,
                left_on: true,
            },
        }
    }
}

/// A lateral gust: a constant force on the body over an interval (a pulse), positive toward
/// the right (outer) rail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gust {
    /// The force [N].
    pub force_n: f64,
    /// When it starts [s].
    pub start_s: f64,
    /// How long it blows [s].
    pub duration_s: f64,
}

impl Gust {
    /// The force at time t [N].
    pub fn force_at(&self, t: f64) -> f64 {
        if t >= self.start_s && t < self.start_s + self.duration_s {
            self.force_n
        } else {
            0.0
        }
    }
}

/// The lateral load on the body along the line: the curve's unbalanced force at the body's
/// place s = v t (straight track without a curve) and the gust's while it blows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LateralLoad {
    /// The line's curve (`None`: straight).
    pub curve: Option<crate::curve::Curve>,
    /// A gust on the body.
    pub gust: Option<Gust>,
    /// A lane switch (`None`: both rails everywhere).
    pub switch: Option<Switch>,
    /// The vehicle's speed v [m/s] (the body is at s = v t).
    pub speed_m_s: f64,
    /// g [m/s²].
    pub gravity: f64,
}

impl LateralLoad {
    /// At time t on a body of mass m: the track's unbalanced lateral acceleration a_unc
    /// [m/s²] and the external force m a_unc + F_gust [N], both positive toward the right
    /// (outer) rail.
    pub fn at(&self, mass_kg: f64, t: f64) -> (f64, f64) {
        let a_unc = self.curve.as_ref().map_or(0.0, |c| {
            c.track_acc(self.speed_m_s * t, self.speed_m_s, self.gravity)
        });
        let f = mass_kg * a_unc + self.gust.map_or(0.0, |w| w.force_at(t));
        (a_unc, f)
    }

    /// The rails and coils at time t (at s = v t).
    pub fn rails(&self, t: f64) -> Rails {
        self.switch
            .map_or(Rails::BOTH, |w| w.rails_at(self.speed_m_s * t))
    }
}

/// The sway of the body in the guidance pair as a plant steps it, tick by tick: the outputs
/// of the state at t_k, then RK4 over [t_k, t_{k+1}] holding the control voltage Δu_k, the
/// external force, the rails and coils of t_k and the levitation magnets' lift and gaps
/// ([`GuidancePair::through_curve`] steps the same way).
#[derive(Debug, Clone, PartialEq)]
pub struct SwayStep {
    /// The pair.
    pub pair: GuidancePair,
    /// What pushes the body.
    pub load: LateralLoad,
    /// The levitation magnets' pull back toward their rails (`None`: the sway does not feel
    /// them; `guidance.lev_pole_width_m` unset).
    pub levitation: Option<crate::offset_magnet::Levitation>,
    /// The rails' alignment r(s) (`None`: straight rails; `[alignment]`). The state's y is
    /// then the body's offset from the rails, and their lateral acceleration adds −r̈ to the
    /// frame's.
    pub alignment: Option<crate::alignment::Alignment>,
    /// The rails' lateral deflection w at t_k toward the right rail [m] and its rate along
    /// the body's path ∂w/∂t + v ∂w/∂x [m/s], held over the tick as w_k + ẇ_k τ (the spans'
    /// lateral bending, `guideway.lateral_modes`; (0, 0) where they do not bend). The state's
    /// y stays the body's offset from the undeflected rails; every magnet sees y − w.
    pub rail: (f64, f64),
    /// The state [y, ẏ, i_R, i_L, ∫y] at the current tick.
    pub x: LateralState,
    /// A lateral gap reached 0 inside a step (at an RK4 stage or its end): a magnet struck its
    /// rail there, whatever the blown-up step left (the force ~1/s² explodes).
    pub touched: bool,
}

/// What the sway's outputs carry at t_k.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SwaySample {
    /// y toward the right rail [m].
    pub offset_m: f64,
    /// ẏ [m/s].
    pub offset_rate_m_s: f64,
    /// The right coil's current [A].
    pub current_right_a: f64,
    /// The left coil's current [A].
    pub current_left_a: f64,
    /// The pair's lateral force F_y [N].
    pub force_n: f64,
    /// The external lateral force at t_k [N].
    pub external_force_n: f64,
    /// The track frame's lateral acceleration at t_k: the curve's unbalanced one, less the
    /// rails' own r̈ with an alignment [m/s²].
    pub track_acc_m_s2: f64,
    /// The levitation magnets' lateral force on the pair's share of the body [N].
    pub levitation_force_n: f64,
    /// The right magnet's lateral gap s₀ − y (NaN where its rail is not there) [m].
    pub gap_right_m: f64,
    /// The left magnet's lateral gap s₀ + y (NaN where its rail is not there) [m].
    pub gap_left_m: f64,
}

impl SwayStep {
    /// The body at the design point (y = 0, both coils at the bias current).
    pub fn new(pair: GuidancePair, load: LateralLoad) -> Self {
        let mut x = LateralState::zeros();
        x[IR] = pair.bias_current_a;
        x[IL] = pair.bias_current_a;
        Self {
            pair,
            load,
            levitation: None,
            alignment: None,
            rail: (0.0, 0.0),
            x,
            touched: false,
        }
    }

    /// The levitation magnets' lateral force at offset y [N] (0 without them).
    pub fn levitation_force_n(&self, y: f64) -> f64 {
        self.levitation
            .as_ref()
            .map_or(0.0, |l| l.lateral_force_n(y))
    }

    /// The lateral gaps (right, left) at offset y with `rails` (NaN where a rail is not there).
    pub fn gaps(&self, y: f64, rails: Rails) -> (f64, f64) {
        let s0 = self.pair.gap_m;
        (
            if rails.right { s0 - y } else { f64::NAN },
            if rails.left { s0 + y } else { f64::NAN },
        )
    }

    /// At time t: the frame's lateral acceleration (the curve's unbalanced one less the
    /// rails' r̈) [m/s²] and the external force on the body, m a_frame + F_gust [N].
    pub fn frame_at(&mut self, t: f64) -> (f64, f64) {
        let (a_unc, f) = self.load.at(self.pair.mass_kg, t);
        match self.alignment.as_mut() {
            Some(al) => {
                let r_acc = al.rail_acc_m_s2(t);
                (a_unc - r_acc, f - self.pair.mass_kg * r_acc)
            }
            None => (a_unc, f),
        }
    }

    /// The state as the magnets see it at τ into the tick: offset and rate relative to the
    /// rails where they have bent to ([`Self::rail`]).
    fn seen(&self, x: &LateralState, tau: f64) -> LateralState {
        let (w, wd) = self.rail;
        let mut e = *x;
        e[Y] -= w + wd * tau;
        e[YD] -= wd;
        e
    }

    /// The sample of the state at time t.
    pub fn output(&mut self, t: f64) -> SwaySample {
        let (a_unc, f) = self.frame_at(t);
        let x = &self.seen(&self.x, 0.0);
        let rails = self.load.rails(t);
        let (gap_right_m, gap_left_m) = self.gaps(x[Y], rails);
        SwaySample {
            offset_m: x[Y],
            offset_rate_m_s: x[YD],
            current_right_a: x[IR],
            current_left_a: x[IL],
            force_n: self.pair.force_on(x[Y], x[IR], x[IL], rails),
            external_force_n: f,
            track_acc_m_s2: a_unc,
            levitation_force_n: self.levitation_force_n(x[Y]),
            gap_right_m,
            gap_left_m,
        }
    }

    /// The passenger's lateral acceleration at t with Δu applied: a_frame − ÿ (the forces on
    /// the body other than gravity, per mass, outward; a_frame = a_unc − r̈) [m/s²].
    pub fn passenger_acc(&mut self, du: f64, t: f64) -> f64 {
        let (a_unc, f) = self.frame_at(t);
        let e = self.seen(&self.x, 0.0);
        let f = match &self.levitation {
            Some(l) => f + l.lateral_force_n(e[Y]),
            None => f,
        };
        a_unc - self.pair.rhs_on(&e, du, f, self.load.rails(t))[YD]
    }

    /// Advances from t over one step h holding Δu, the external force, the rails and coils
    /// of t and the levitation magnets as they are.
    pub fn advance(&mut self, du: f64, t: f64, h: f64) {
        let (_, f) = self.frame_at(t);
        let rails = self.load.rails(t);
        let pair = self.pair;
        let lev = self.levitation.as_ref();
        let least = std::cell::Cell::new(f64::INFINITY);
        let gap_of = |y: f64| -> f64 {
            let r = if rails.right {
                pair.gap_m - y
            } else {
                f64::INFINITY
            };
            let l = if rails.left {
                pair.gap_m + y
            } else {
                f64::INFINITY
            };
            r.min(l)
        };
        let this = &*self;
        let x = rk4_step(
            &|tau, st: &LateralState, out: &mut LateralState| {
                // What the magnets see: the offset from the rails where they have bent to.
                let e = this.seen(st, tau - t);
                least.set(least.get().min(gap_of(e[Y])));
                let f = match lev {
                    Some(l) => f + l.lateral_force_n(e[Y]),
                    None => f,
                };
                *out = pair.rhs_on(&e, du, f, rails);
                // The body moves at its own rate; the integral is of what the sensor sees.
                out[Y] = st[YD];
            },
            t,
            &self.x,
            h,
        );
        self.x = x;
        // The step's end is judged with the rails of its end (a rail that resumes there).
        let end_rails = self.load.rails(t + h);
        let (r, l) = self.gaps(self.seen(&self.x, h)[Y], end_rails);
        let end = r.min(l);
        self.touched |= least.get() <= 0.0 || end <= 0.0 || self.x[Y].is_nan();
    }

    /// The smaller of the two lateral gaps now, with both rails there [m] (≤ 0: a magnet
    /// touched its rail).
    pub fn min_gap_m(&self) -> f64 {
        self.pair.gap_m - self.seen(&self.x, 0.0)[Y].abs()
    }
}

/// The body's sway over a run (`[guidance]`), as a run's summary reports it: from its sway
/// state samples, one a tick ([`SwayMetrics`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SwaySummary {
    /// The largest lateral offset |y| [m].
    pub max_offset_m: f64,
    /// The smallest lateral gap of a magnet to its rail where the rail is there (a lane
    /// switch leaves one side without one), s₀ − max |y| without a switch [m].
    pub min_lateral_gap_m: f64,
    /// The offset at the last sample [m].
    pub end_offset_m: f64,
    /// The passenger's largest lateral acceleration |a_unc − ÿ| [m/s²].
    pub peak_passenger_acc_m_s2: f64,
    /// The largest differential voltage |Δu| [V].
    pub peak_voltage_v: f64,
    /// The largest and smallest guidance coil current of either magnet [A].
    pub max_current_a: f64,
    /// See [`Self::max_current_a`].
    pub min_current_a: f64,
    /// The passenger's lateral jerk: the largest change of the 1 ms means of the lateral
    /// acceleration over 10 ms, per 10 ms [m/s³].
    pub peak_jerk_m_s3: f64,
    /// Sperling's lateral ride index W_y of the 1 ms means ([`crate::ride::sperling_wy`]; 0
    /// for a run shorter than 16 ms).
    pub ride_index_wy: f64,
}

impl SwaySummary {
    /// Several pairs' summaries as one, the worst of each (`guidance.pairs_at_m`): the largest
    /// offset, the smallest gap, the widest current range, the largest Δu, passenger
    /// acceleration, jerk and ride index (each at its own pair's place), the end offset of
    /// largest magnitude (`None` for none).
    pub fn worst(list: &[SwaySummary]) -> Option<SwaySummary> {
        let mut it = list.iter();
        let mut w = *it.next()?;
        for s in it {
            w.max_offset_m = w.max_offset_m.max(s.max_offset_m);
            w.min_lateral_gap_m = w.min_lateral_gap_m.min(s.min_lateral_gap_m);
            if s.end_offset_m.abs() > w.end_offset_m.abs() || s.end_offset_m.is_nan() {
                w.end_offset_m = s.end_offset_m;
            }
            w.peak_passenger_acc_m_s2 = w.peak_passenger_acc_m_s2.max(s.peak_passenger_acc_m_s2);
            w.peak_voltage_v = w.peak_voltage_v.max(s.peak_voltage_v);
            w.max_current_a = w.max_current_a.max(s.max_current_a);
            w.min_current_a = w.min_current_a.min(s.min_current_a);
            w.peak_jerk_m_s3 = w.peak_jerk_m_s3.max(s.peak_jerk_m_s3);
            w.ride_index_wy = w.ride_index_wy.max(s.ride_index_wy);
        }
        Some(w)
    }
}

/// The window of the passenger acceleration's means that the jerk and the ride index use [ns].
pub const RIDE_WINDOW_NS: u64 = 1_000_000;

/// The span of the jerk, in ride windows (10 ms).
const JERK_WINDOWS: usize = 10;

/// Running sway metrics over the samples of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct SwayMetrics {
    gap_m: f64,
    s: SwaySummary,
    samples: u64,
    /// The passenger's lateral acceleration, 1 ms means, until a rail was struck.
    ride: Vec<f64>,
    /// The open window: its index, sum and count.
    window: (u64, f64, u64),
    struck: bool,
}

impl SwayMetrics {
    /// Before the first sample, for a pair of nominal lateral gap s₀ = `gap_m`.
    pub fn new(gap_m: f64) -> Self {
        Self {
            gap_m,
            s: SwaySummary {
                max_offset_m: 0.0,
                min_lateral_gap_m: gap_m,
                end_offset_m: 0.0,
                peak_passenger_acc_m_s2: 0.0,
                peak_voltage_v: 0.0,
                max_current_a: f64::NEG_INFINITY,
                min_current_a: f64::INFINITY,
                peak_jerk_m_s3: 0.0,
                ride_index_wy: 0.0,
            },
            samples: 0,
            ride: Vec::new(),
            window: (0, 0.0, 0),
            struck: false,
        }
    }

    /// One sample at `time_ns`: y, the two currents, the passenger's acceleration, Δu and the
    /// two lateral gaps (NaN where a rail is not there: a lane switch). A sample at or past a
    /// rail (a gap ≤ 0, or y not finite: the step that struck it) counts as the magnet at its
    /// rail, y = ±s₀; its other values (what the step computed past the rail, the force ~1/s²
    /// exploding) are not the body's and are left out, and the ride's series ends there.
    pub fn push(
        &mut self,
        time_ns: u64,
        offset_m: f64,
        currents_a: (f64, f64),
        acc_m_s2: f64,
        du_v: f64,
        gaps_m: (f64, f64),
    ) {
        let gap = gaps_m.0.min(gaps_m.1);
        if offset_m.is_nan() || gap <= 0.0 {
            let s = &mut self.s;
            s.max_offset_m = self.gap_m;
            s.min_lateral_gap_m = 0.0;
            s.end_offset_m = if offset_m.is_nan() {
                offset_m
            } else {
                self.gap_m.copysign(offset_m)
            };
            self.samples += 1;
            self.struck = true;
            return;
        }
        if !self.struck {
            let w = time_ns / RIDE_WINDOW_NS;
            let (idx, sum, n) = self.window;
            if n > 0 && w != idx {
                self.ride.push(sum / n as f64);
                self.window = (w, 0.0, 0);
            } else if n == 0 {
                self.window.0 = w;
            }
            self.window.1 += acc_m_s2;
            self.window.2 += 1;
        }
        let s = &mut self.s;
        s.max_offset_m = s.max_offset_m.max(offset_m.abs());
        s.min_lateral_gap_m = s.min_lateral_gap_m.min(gap);
        s.end_offset_m = offset_m;
        s.peak_passenger_acc_m_s2 = s.peak_passenger_acc_m_s2.max(acc_m_s2.abs());
        s.peak_voltage_v = s.peak_voltage_v.max(du_v.abs());
        s.max_current_a = s.max_current_a.max(currents_a.0).max(currents_a.1);
        s.min_current_a = s.min_current_a.min(currents_a.0).min(currents_a.1);
        self.samples += 1;
    }

    /// The passenger's lateral acceleration as 1 ms means, the windows closed so far (to the
    /// sample before a rail was struck).
    pub fn ride_series(&self) -> &[f64] {
        &self.ride
    }

    /// The summary (`None` before any sample).
    pub fn summary(&self) -> Option<SwaySummary> {
        if self.samples == 0 {
            return None;
        }
        let mut s = self.s;
        let dt = RIDE_WINDOW_NS as f64 * 1e-9;
        let r = &self.ride;
        s.peak_jerk_m_s3 = r
            .iter()
            .zip(r.iter().skip(JERK_WINDOWS))
            .map(|(a, b)| (b - a).abs() / (JERK_WINDOWS as f64 * dt))
            .fold(0.0, f64::max);
        s.ride_index_wy = crate::ride::sperling_wy(r, dt);
        Some(s)
    }
}

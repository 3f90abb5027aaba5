//! The EMS equations of MODEL.md: the continuous closed loop used by the reference engine and
//! the linear analysis, and the pure step logic of the plant and track nodes.
//!
//! One state layout serves all three model kinds: [`State`] holds z, ż, w, ẇ, i and the
//! controller integral; a kind uses the subset [`Model::active`] and keeps the rest constant.

use crate::control::{ErrorSignal, Pid};
use crate::integrate::rk4_step;
use crate::params::{effective_current, Params};
use crate::scenario::{InitialSection, ModelKind};
use nalgebra::{SMatrix, SVector};

/// Number of slots in the full state.
pub const NX: usize = 6;
/// Full state [z, ż, w, ẇ, i, ∫e].
pub type State = SVector<f64, NX>;
/// Full Jacobian.
pub type Jacobian = SMatrix<f64, NX, NX>;

/// Index of z, vehicle position below the undeflected rail  [m].
pub const Z: usize = 0;
/// Index of ż  [m/s].
pub const ZD: usize = 1;
/// Index of w, rail deflection at the magnet  [m].
pub const W: usize = 2;
/// Index of ẇ  [m/s].
pub const WD: usize = 3;
/// Index of i, coil current  [A].
pub const I: usize = 4;
/// Index of ∫e dt, the controller integral  [m·s].
pub const INT: usize = 5;

/// Names of the state slots, for output.
pub const STATE_NAMES: [&str; NX] = ["z", "zdot", "w", "wdot", "i", "int_e"];

/// di/dt = δ/(2C)·(u − iR) − i δ̇/δ  [A/s] (eq. 3.12 with L = 2C/δ and back-EMF).
pub fn coil_di_dt(p: &Params, gap: f64, gap_rate: f64, i: f64, u: f64) -> f64 {
    gap / (2.0 * p.magnet_constant()) * (u - i * p.resistance_ohm) - i * gap_rate / gap
}

/// ẅ = g + f/M − 2ξωₙẇ − ωₙ²w  [m/s²] (eq. 8.1).
pub fn beam_acc(p: &Params, w: f64, wd: f64, force: f64) -> f64 {
    let wn = p.beam_omega_n();
    p.gravity_m_s2 + force / p.beam_mass_kg - 2.0 * p.beam_damping_ratio * wn * wd - wn * wn * w
}

/// z̈ = g − f/m  [m/s²] (eq. 3.13).
pub fn vehicle_acc(p: &Params, force: f64) -> f64 {
    p.gravity_m_s2 - force / p.mass_kg
}

/// The closed-loop continuous model: plant, optional beam and the continuous controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Physical parameters.
    pub params: Params,
    /// Which equations.
    pub kind: ModelKind,
    /// Chapter-7 force switch.
    pub force_switch: bool,
    /// The voltage law.
    pub pid: Pid,
    /// The error definition.
    pub signal: ErrorSignal,
    /// Current held by `rigid-fixed-current`  [A].
    pub fixed_current_a: f64,
}

impl Model {
    /// State slots this kind evolves; the integral only when K_i ≠ 0.
    pub fn active(&self) -> Vec<usize> {
        let mut v = match self.kind {
            ModelKind::RigidFixedCurrent => return vec![Z, ZD],
            // A guideway scenario's thesis-style model is its one magnet on a rigid rail; the
            // front doors refuse the guideway kind where they would use it
            // (`crate::vehicle` has its equations).
            ModelKind::Rigid | ModelKind::Guideway | ModelKind::Other(_) => vec![Z, ZD, I],
            ModelKind::Coupled => vec![Z, ZD, W, WD, I],
        };
        if self.pid.ki != 0.0 {
            v.push(INT);
        }
        v
    }

    /// Whether the model has a voltage input (every kind but `rigid-fixed-current`).
    pub fn has_input(&self) -> bool {
        self.kind != ModelKind::RigidFixedCurrent
    }

    /// Static beam deflection for this kind  [m] (0 on a rigid rail).
    pub fn eq_deflection_m(&self) -> f64 {
        if self.kind == ModelKind::Coupled {
            self.params.eq_deflection_m()
        } else {
            0.0
        }
    }

    /// The fixed point: z* = δ₀ + w*, ż = ẇ = 0, i = i₀, ∫e = 0 (eq. 3.15–3.17, 8.2).
    pub fn equilibrium(&self) -> State {
        let w = self.eq_deflection_m();
        let mut x = State::zeros();
        x[Z] = self.params.target_gap_m + w;
        x[W] = w;
        x[I] = self.params.eq_current_a();
        x
    }

    /// The initial state given by `[initial]`'s keys over the equilibrium.
    pub fn initial_state(&self, init: &InitialSection) -> State {
        let mut x = self.equilibrium();
        let coupled = self.kind == ModelKind::Coupled;
        if coupled {
            x[W] = init.deflection_m.unwrap_or(x[W]);
            x[WD] = init.deflection_rate_m_s.unwrap_or(0.0);
        }
        let gap = init.gap_m.unwrap_or(self.params.target_gap_m);
        x[Z] = gap + x[W];
        x[ZD] = init.gap_rate_m_s.unwrap_or(0.0) + x[WD];
        x[I] = init.current_a.unwrap_or(x[I]);
        if self.kind == ModelKind::RigidFixedCurrent {
            x[I] = self.fixed_current_a;
        }
        x
    }

    /// (δ, δ̇) of a state.
    pub fn gap(&self, x: &State) -> (f64, f64) {
        if self.kind == ModelKind::Coupled {
            (x[Z] - x[W], x[ZD] - x[WD])
        } else {
            (x[Z], x[ZD])
        }
    }

    /// Controller output at a state.
    pub fn control(&self, x: &State) -> crate::control::PidOutput {
        let (gap, gap_rate) = self.gap(x);
        let (e, ed) = self.signal.error(gap, gap_rate, x[Z], x[ZD]);
        self.pid.output(e, ed, x[INT])
    }

    /// Magnet force at a state  [N].
    pub fn force(&self, x: &State) -> f64 {
        let (gap, _) = self.gap(x);
        self.params.force_n(gap, x[I], self.force_switch)
    }

    /// Voltage at a state: the law, or u₀ when the current is fixed  [V].
    pub fn voltage(&self, x: &State) -> f64 {
        if self.has_input() {
            self.control(x).voltage_v
        } else {
            self.params.eq_voltage_v()
        }
    }

    /// ẋ = f(x) of the closed loop.
    pub fn rhs(&self, _t: f64, x: &State, dx: &mut State) {
        let p = &self.params;
        let (gap, gap_rate) = self.gap(x);
        let f = p.force_n(gap, x[I], self.force_switch);
        dx.fill(0.0);
        dx[Z] = x[ZD];
        dx[ZD] = vehicle_acc(p, f);
        if self.kind == ModelKind::Coupled {
            dx[W] = x[WD];
            dx[WD] = beam_acc(p, x[W], x[WD], f);
        }
        if self.has_input() {
            let (e, ed) = self.signal.error(gap, gap_rate, x[Z], x[ZD]);
            let out = self.pid.output(e, ed, x[INT]);
            dx[I] = coil_di_dt(p, gap, gap_rate, x[I], out.voltage_v);
            if self.pid.ki != 0.0 {
                dx[INT] = self.pid.integrand(e, &out);
            }
        }
    }

    /// The open-loop pieces at a state: ∂f/∂x with u held, ∂f/∂u, and ∂e/∂x, ∂ė/∂x.
    pub fn open_loop_jacobian(&self, x: &State) -> OpenLoop {
        let p = &self.params;
        let c = p.magnet_constant();
        let coupled = self.kind == ModelKind::Coupled;
        let (gap, gap_rate) = self.gap(x);
        let i = x[I];
        let ie = effective_current(i, self.force_switch);
        let die = if self.force_switch && i <= 0.0 {
            0.0
        } else {
            1.0
        };
        let sg = gap.signum();
        // ∂f/∂δ and ∂f/∂i of f = sgn(δ) C i_e² / δ².
        let f_gap = -2.0 * sg * c * ie * ie / (gap * gap * gap);
        let f_i = 2.0 * sg * c * ie * die / (gap * gap);
        // ∂δ/∂x and ∂δ̇/∂x.
        let mut dgap = State::zeros();
        let mut dgap_rate = State::zeros();
        dgap[Z] = 1.0;
        dgap_rate[ZD] = 1.0;
        if coupled {
            dgap[W] = -1.0;
            dgap_rate[WD] = -1.0;
        }
        let mut df = dgap * f_gap;
        df[I] += f_i;

        let mut a = Jacobian::zeros();
        a[(Z, ZD)] = 1.0;
        a.set_row(ZD, &(-df.transpose() / p.mass_kg));
        if coupled {
            let wn = p.beam_omega_n();
            a[(W, WD)] = 1.0;
            let mut row = df.transpose() / p.beam_mass_kg;
            row[W] -= wn * wn;
            row[WD] -= 2.0 * p.beam_damping_ratio * wn;
            a.set_row(WD, &row);
        }
        let mut b = State::zeros();
        if self.has_input() {
            let u = self.control(x).voltage_v;
            // di/dt = δ/(2C)(u − iR) − i δ̇/δ
            let d_gap = (u - i * p.resistance_ohm) / (2.0 * c) + i * gap_rate / (gap * gap);
            let d_gap_rate = -i / gap;
            let mut row = (dgap * d_gap + dgap_rate * d_gap_rate).transpose();
            row[I] += -gap * p.resistance_ohm / (2.0 * c) - gap_rate / gap;
            a.set_row(I, &row);
            b[I] = gap / (2.0 * c);
        }
        let (de, dedot) = match self.signal.feedback {
            crate::scenario::Feedback::Gap => (dgap, dgap_rate),
            crate::scenario::Feedback::Vehicle => {
                let mut e = State::zeros();
                let mut ed = State::zeros();
                e[Z] = 1.0;
                ed[ZD] = 1.0;
                (e, ed)
            }
        };
        if self.has_input() && self.pid.ki != 0.0 {
            let out = self.control(x);
            if self.pid.integrand(1.0, &out) != 0.0 || !self.pid.saturated(&out) {
                a.set_row(INT, &de.transpose());
            }
        }
        OpenLoop { a, b, de, dedot }
    }

    /// Analytic Jacobian ∂f/∂x of the closed loop at a state.
    pub fn jacobian(&self, x: &State) -> Jacobian {
        let ol = self.open_loop_jacobian(x);
        if !self.has_input() {
            return ol.a;
        }
        let out = self.control(x);
        if self.pid.saturated(&out) {
            return ol.a;
        }
        let mut du = ol.de * self.pid.kp + ol.dedot * self.pid.kd;
        if self.pid.ki != 0.0 {
            du[INT] += self.pid.ki;
        }
        ol.a + ol.b * du.transpose()
    }
}

/// Linear pieces of the open loop at a state: ẋ ≈ A x + b u, with e = deᵀx, ė = deᵀ_dot x.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenLoop {
    /// ∂f/∂x with the voltage held.
    pub a: Jacobian,
    /// ∂f/∂u.
    pub b: State,
    /// ∂e/∂x.
    pub de: State,
    /// ∂ė/∂x.
    pub dedot: State,
}

/// What the plant measures at tick k: the controller's input and the track's force.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSample {
    /// Air gap δ = z − w  [m].
    pub gap_m: f64,
    /// Gap rate δ̇ = ż − ẇ  [m/s].
    pub gap_rate_m_s: f64,
    /// Coil current i  [A].
    pub current_a: f64,
    /// Vehicle position z  [m].
    pub position_m: f64,
    /// Vehicle velocity ż  [m/s].
    pub velocity_m_s: f64,
    /// Magnet force f_m  [N].
    pub force_n: f64,
}

/// The plant node's logic (vehicle + magnet), a Moore machine: its output at tick k depends on
/// its state at t_k and the track's w_k, ẇ_k; it advances over [t_k, t_{k+1}] holding u_k and
/// w_k, ẇ_k constant, with `substeps` RK4 steps.
#[derive(Debug, Clone)]
pub struct PlantStep {
    /// Parameters.
    pub params: Params,
    /// Force switch on.
    pub force_switch: bool,
    /// Current held constant (rigid-fixed-current).
    pub fixed_current: bool,
    /// RK4 steps per tick.
    pub substeps: u32,
    /// [z, ż, i].
    pub state: SVector<f64, 3>,
    /// The gap reached 0 inside a tick (at an RK4 stage or substep): the magnet struck the
    /// rail there, even if the step then blew up to a gap past the limit or a non-finite one
    /// (the force ~1/δ² explodes): the run reports rail contact, not what came after.
    pub touched_rail: bool,
}

impl PlantStep {
    /// The plant of model `m` at state `x` (its z, ż, i), integrated with `substeps` RK4
    /// steps a tick.
    pub fn new(m: &Model, x: &State, substeps: u32) -> Self {
        Self {
            params: m.params,
            force_switch: m.force_switch,
            fixed_current: m.kind == ModelKind::RigidFixedCurrent,
            substeps,
            state: SVector::<f64, 3>::new(x[Z], x[ZD], x[I]),
            touched_rail: false,
        }
    }

    /// y_k from the state and the deflection sample of the same tick.
    pub fn output(&self, w: f64, wd: f64) -> SensorSample {
        let [z, zd, i] = [self.state[0], self.state[1], self.state[2]];
        let gap = z - w;
        SensorSample {
            gap_m: gap,
            gap_rate_m_s: zd - wd,
            current_a: i,
            position_m: z,
            velocity_m_s: zd,
            force_n: self.params.force_n(gap, i, self.force_switch),
        }
    }

    /// Advances one tick of `h` seconds holding u, w and ẇ.
    pub fn advance(&mut self, u: f64, w: f64, wd: f64, h: f64) {
        let p = &self.params;
        let sw = self.force_switch;
        let fixed = self.fixed_current;
        let least = std::cell::Cell::new(f64::INFINITY);
        let f = |_t: f64, x: &SVector<f64, 3>, dx: &mut SVector<f64, 3>| {
            let gap = x[0] - w;
            let gap_rate = x[1] - wd;
            if gap < least.get() {
                least.set(gap);
            }
            let force = p.force_n(gap, x[2], sw);
            dx[0] = x[1];
            dx[1] = vehicle_acc(p, force);
            dx[2] = if fixed {
                0.0
            } else {
                coil_di_dt(p, gap, gap_rate, x[2], u)
            };
        };
        let n = self.substeps.max(1);
        let dt = h / f64::from(n);
        for _ in 0..n {
            self.state = rk4_step(&f, 0.0, &self.state, dt);
        }
        let end = self.state[0] - w;
        self.touched_rail |= least.get() <= 0.0 || end <= 0.0;
    }
}

/// The track node's logic: the first beam mode as an SDOF oscillator, a Moore machine that
/// publishes w_k, ẇ_k and advances holding the force F_k.
#[derive(Debug, Clone)]
pub struct TrackStep {
    /// Parameters.
    pub params: Params,
    /// RK4 steps per tick.
    pub substeps: u32,
    /// [w, ẇ].
    pub state: SVector<f64, 2>,
}

impl TrackStep {
    /// The beam of model `m` at state `x` (its w, ẇ), integrated with `substeps` RK4 steps a
    /// tick.
    pub fn new(m: &Model, x: &State, substeps: u32) -> Self {
        Self {
            params: m.params,
            substeps,
            state: SVector::<f64, 2>::new(x[W], x[WD]),
        }
    }

    /// (w_k, ẇ_k).
    pub fn output(&self) -> (f64, f64) {
        (self.state[0], self.state[1])
    }

    /// Advances one tick holding the magnet force.
    pub fn advance(&mut self, force: f64, h: f64) {
        // beam_acc with its constants evaluated once a tick, in the same order of operations
        // (the same bits): g + F/M − (2ξωₙ)ẇ − (ωₙωₙ)w.
        let p = &self.params;
        let wn = p.beam_omega_n();
        let (g, mb, c, k) = (
            p.gravity_m_s2,
            p.beam_mass_kg,
            2.0 * p.beam_damping_ratio * wn,
            wn * wn,
        );
        let f = move |_t: f64, x: &SVector<f64, 2>, dx: &mut SVector<f64, 2>| {
            dx[0] = x[1];
            dx[1] = g + force / mb - c * x[1] - k * x[0];
        };
        let n = self.substeps.max(1);
        let dt = h / f64::from(n);
        for _ in 0..n {
            self.state = rk4_step(&f, 0.0, &self.state, dt);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    fn scenario(extra: &[&str]) -> Scenario {
        let o: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        Scenario::from_toml_str("", "t", &o).unwrap()
    }

    #[test]
    fn equilibrium_is_a_fixed_point_of_every_kind() {
        for kind in ["rigid-fixed-current", "rigid", "coupled"] {
            for extra in [vec![], vec!["controller.ki=500", "model.force_switch=true"]] {
                let mut o = vec![format!("model.kind={kind}")];
                o.extend(extra.iter().map(|s| s.to_string()));
                let s = Scenario::from_toml_str("", "t", &o).unwrap();
                let m = Model::from_scenario(&s);
                let x = m.equilibrium();
                let mut dx = State::zeros();
                m.rhs(0.0, &x, &mut dx);
                assert!(dx.amax() < 1e-9, "{kind}: {dx}");
            }
        }
    }

    /// Central differences of the nonlinear right-hand side against the analytic Jacobian, at
    /// the equilibrium and away from it, for every kind and both feedback choices.
    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let cases: &[&[&str]] = &[
            &["model.kind=rigid-fixed-current"],
            &["model.kind=rigid"],
            &["model.kind=coupled"],
            &[
                "model.kind=coupled",
                "controller.feedback=vehicle",
                "controller.ki=700",
            ],
            &[
                "model.kind=rigid",
                "controller.ki=300",
                "model.force_switch=true",
            ],
        ];
        for case in cases {
            let s = scenario(case);
            let m = Model::from_scenario(&s);
            let mut points = vec![m.equilibrium()];
            let mut x = m.equilibrium();
            x[Z] += 0.002;
            x[ZD] -= 0.05;
            x[W] += 1e-4;
            x[WD] += 0.01;
            x[I] += 1.5;
            x[INT] += 1e-4;
            points.push(x);
            for x in points {
                let j = m.jacobian(&x);
                let active = m.active();
                for &col in &active {
                    let h = 1e-7 * x[col].abs().max(1e-3);
                    let (mut xp, mut xm) = (x, x);
                    xp[col] += h;
                    xm[col] -= h;
                    let (mut fp, mut fm) = (State::zeros(), State::zeros());
                    m.rhs(0.0, &xp, &mut fp);
                    m.rhs(0.0, &xm, &mut fm);
                    let fd = (fp - fm) / (2.0 * h);
                    for &row in &active {
                        let scale = fd[row].abs().max(j[(row, col)].abs()).max(1e-6);
                        let err = (fd[row] - j[(row, col)]).abs() / scale;
                        assert!(
                            err < 1e-5,
                            "{case:?} d{}/d{}: fd {} vs analytic {}",
                            STATE_NAMES[row],
                            STATE_NAMES[col],
                            fd[row],
                            j[(row, col)]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn plant_and_track_hold_the_coupled_equilibrium() {
        let s = scenario(&["model.kind=coupled"]);
        let mut plant = PlantStep::from_scenario(&s);
        let mut track = TrackStep::from_scenario(&s);
        let u0 = s.params().eq_voltage_v();
        for _ in 0..1000 {
            let (w, wd) = track.output();
            let y = plant.output(w, wd);
            plant.advance(u0, w, wd, 1e-5);
            track.advance(y.force_n, 1e-5);
        }
        let y = plant.output(track.state[0], track.state[1]);
        assert!(
            (y.gap_m - s.magnet.target_gap_m).abs() < 1e-12,
            "{}",
            y.gap_m
        );
    }
}

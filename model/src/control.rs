//! The voltage controller: u = u₀ + K_p e + K_d ė + K_i ∫e dt (thesis eq. 6.1, 9.2).
//!
//! [`Pid`] is the law itself, shared by the continuous reference model and the discrete
//! controller node. [`ControllerStep`] is the node's pure step logic: it knows nothing of the
//! runtime (copper-rs `cu_pid` style) and is driven one tick at a time.

use crate::scenario::Feedback;

/// Gains, set point and output limit of the voltage law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    /// Proportional gain K_p  [V/m].
    pub kp: f64,
    /// Derivative gain K_d  [V·s/m].
    pub kd: f64,
    /// Integral gain K_i  [V/(m·s)].
    pub ki: f64,
    /// Bias voltage u₀ = R i₀  [V].
    pub u0: f64,
    /// Symmetric output limit |u| ≤ limit  [V].
    pub limit: Option<f64>,
}

/// The output of one evaluation of the law, with its parts for the record.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidOutput {
    /// Applied voltage after the limit  [V].
    pub voltage_v: f64,
    /// Voltage before the limit  [V].
    pub unlimited_v: f64,
    /// Error e  [m].
    pub error_m: f64,
    /// K_p e  [V].
    pub p_v: f64,
    /// K_d ė  [V].
    pub d_v: f64,
    /// K_i ∫e  [V].
    pub i_v: f64,
}

impl Pid {
    /// u = clamp(u₀ + K_p e + K_d ė + K_i I, ±limit)  [V].
    pub fn output(&self, e: f64, edot: f64, integral: f64) -> PidOutput {
        self.output_plus(e, edot, integral, 0.0)
    }

    /// The law with a further term `extra_v` before the limit (the inertial feedback of
    /// [`Inertial`]; none when 0)  [V].
    pub fn output_plus(&self, e: f64, edot: f64, integral: f64, extra_v: f64) -> PidOutput {
        let p_v = self.kp * e;
        let d_v = self.kd * edot;
        let i_v = self.ki * integral;
        let mut unlimited_v = self.u0 + p_v + d_v + i_v;
        if extra_v != 0.0 {
            unlimited_v += extra_v;
        }
        let voltage_v = match self.limit {
            Some(l) => unlimited_v.clamp(-l, l),
            None => unlimited_v,
        };
        PidOutput {
            voltage_v,
            unlimited_v,
            error_m: e,
            p_v,
            d_v,
            i_v,
        }
    }

    /// Whether the limit holds the output at `out`.
    pub fn saturated(&self, out: &PidOutput) -> bool {
        out.voltage_v != out.unlimited_v
    }

    /// dI/dt: the error, except while the limit holds the output and integrating would push it
    /// further into the limit (conditional-integration anti-windup).
    pub fn integrand(&self, e: f64, out: &PidOutput) -> f64 {
        if self.saturated(out) && (out.unlimited_v - out.voltage_v) * self.ki * e > 0.0 {
            0.0
        } else {
            e
        }
    }
}

/// Maps measured signals to the error and its rate for a feedback choice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorSignal {
    /// Measured signal.
    pub feedback: Feedback,
    /// Target gap δ₀  [m].
    pub target_gap_m: f64,
    /// Equilibrium vehicle position z*  [m].
    pub target_position_m: f64,
}

impl ErrorSignal {
    /// (e, ė) from gap, gap rate, position and velocity.
    pub fn error(&self, gap: f64, gap_rate: f64, z: f64, zdot: f64) -> (f64, f64) {
        match self.feedback {
            Feedback::Gap => (gap - self.target_gap_m, gap_rate),
            Feedback::Vehicle => (z - self.target_position_m, zdot),
        }
    }
}

/// What the controller measures at tick k (its input; the plant's output is
/// [`crate::model::SensorSample`], a separate type, so that control does not depend on the
/// plant model).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Air gap δ  [m].
    pub gap_m: f64,
    /// Gap rate δ̇  [m/s].
    pub gap_rate_m_s: f64,
    /// Vehicle position z  [m].
    pub position_m: f64,
    /// Vehicle velocity ż  [m/s].
    pub velocity_m_s: f64,
}

/// Feedback of the magnet's own inertial motion beside the gap law: u += K_v ż + K_a z̈, with
/// ż and z̈ the magnet's absolute vertical velocity and acceleration (downward positive), as an
/// accelerometer on the magnet gives them. On a flexible or rough rail the gap rate carries
/// the rail's motion into the voltage; absolute velocity ("skyhook") damping does not
/// (Goodall, "The theory of electromagnetic levitation", Physics in Technology 16(5), 1985;
/// Sinha, *Electromagnetic Suspension: Dynamics and Control*, IEE 1987, ch. 6). On a rigid rail
/// ż = δ̇, so K_v adds to K_d.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inertial {
    /// K_v  [V·s/m].
    pub kv: f64,
    /// K_a  [V·s²/m].
    pub ka: f64,
}

impl Inertial {
    /// Whether there is any inertial feedback.
    pub fn is_none(&self) -> bool {
        self.kv == 0.0 && self.ka == 0.0
    }

    /// K_v ż + K_a z̈  [V].
    pub fn voltage(&self, velocity_m_s: f64, acceleration_m_s2: f64) -> f64 {
        self.kv * velocity_m_s + self.ka * acceleration_m_s2
    }
}

/// A voltage known ahead as a function of time, tabulated on an even grid (a feed-forward:
/// [`crate::vehicle::DeflectionFeedForward`]).
#[derive(Debug, Clone, PartialEq)]
pub struct VoltageSchedule {
    dt_s: f64,
    table: std::sync::Arc<[f64]>,
}

impl VoltageSchedule {
    /// The schedule with `table[i]` at t = i·`dt_s`.
    pub fn new(dt_s: f64, table: Vec<f64>) -> Self {
        Self {
            dt_s,
            table: table.into(),
        }
    }

    /// The voltage at time t (linear between the table's points; 0 outside it)  [V].
    pub fn voltage(&self, t_s: f64) -> f64 {
        let x = t_s / self.dt_s;
        let i = x.floor();
        if i < 0.0 || i as usize + 1 >= self.table.len() {
            return 0.0;
        }
        let (a, b) = (self.table[i as usize], self.table[i as usize + 1]);
        a + (b - a) * (x - i)
    }
}

/// The controller node's logic: a Mealy machine u_k = f(y_k) with a rectangle-rule integrator
/// I_{k+1} = I_k + h e_k (the integral used at tick k holds the errors of ticks before k).
///
/// A digital controller (`controller.period_ticks = n > 1`) samples only at the ticks
/// k ≡ 0 (mod n) and holds its whole output (voltage and parts) until the next sample — a
/// zero-order hold; its integrator steps by n·h per sample, I_{j+1} = I_j + n h e_{jn}.
#[derive(Debug, Clone)]
pub struct ControllerStep {
    /// The law.
    pub pid: Pid,
    /// The error definition.
    pub signal: ErrorSignal,
    /// Tick h  [s].
    pub tick_s: f64,
    /// Sampling period n  [ticks].
    pub period_ticks: u64,
    /// ∫e dt so far  [m·s].
    pub integral: f64,
    /// Inertial feedback (none by default).
    pub inertial: Inertial,
    /// A feed-forward voltage added to the law's output before the limit (none by default).
    pub feedforward: Option<VoltageSchedule>,
    held: Option<PidOutput>,
    /// ż at the previous sample, for the acceleration.
    last_velocity: Option<f64>,
}

impl ControllerStep {
    /// A controller at rest: law `pid` on the error `signal`, tick `tick_s`, sampling every
    /// `period_ticks` ticks (at least 1).
    pub fn new(pid: Pid, signal: ErrorSignal, tick_s: f64, period_ticks: u64) -> Self {
        Self {
            pid,
            signal,
            tick_s,
            period_ticks: period_ticks.max(1),
            integral: 0.0,
            inertial: Inertial::default(),
            feedforward: None,
            held: None,
            last_velocity: None,
        }
    }

    /// The same controller with inertial feedback.
    pub fn with_inertial(mut self, inertial: Inertial) -> Self {
        self.inertial = inertial;
        self
    }

    /// Whether tick k is a sampling instant.
    pub fn samples_at(&self, k: u64) -> bool {
        k.is_multiple_of(self.period_ticks)
    }

    /// u_k for tick k: at a sampling instant (or before any sample was taken) computed from
    /// y_k, the integrator advanced to the next sample; otherwise the held output.
    pub fn step(&mut self, k: u64, y: &Measurement) -> PidOutput {
        if let (false, Some(out)) = (self.samples_at(k), self.held) {
            return out;
        }
        let (e, edot) = self
            .signal
            .error(y.gap_m, y.gap_rate_m_s, y.position_m, y.velocity_m_s);
        let mut extra = if self.inertial.is_none() {
            0.0
        } else {
            // z̈ by the backward difference over the sampling period (0 at the first sample).
            let period = self.period_ticks as f64 * self.tick_s;
            let acc = self
                .last_velocity
                .map_or(0.0, |v| (y.velocity_m_s - v) / period);
            self.last_velocity = Some(y.velocity_m_s);
            self.inertial.voltage(y.velocity_m_s, acc)
        };
        if let Some(ff) = &self.feedforward {
            extra += ff.voltage(k as f64 * self.tick_s);
        }
        // (output_plus with no extra is output, bit for bit.)
        let out = self.pid.output_plus(e, edot, self.integral, extra);
        self.integral += self.period_ticks as f64 * self.tick_s * self.pid.integrand(e, &out);
        self.held = Some(out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    fn pid(limit: Option<f64>) -> Pid {
        Pid {
            kp: 1000.0,
            kd: 10.0,
            ki: 50.0,
            u0: 100.0,
            limit,
        }
    }

    #[test]
    fn law_adds_its_parts() {
        let o = pid(None).output(0.01, -0.5, 0.2);
        assert_eq!(o.p_v, 10.0);
        assert_eq!(o.d_v, -5.0);
        assert_eq!(o.i_v, 10.0);
        assert_eq!(o.voltage_v, 115.0);
    }

    #[test]
    fn limit_clamps_and_stops_windup_only_in_the_saturating_direction() {
        let p = pid(Some(105.0));
        let o = p.output(0.01, 0.0, 0.0);
        assert_eq!(o.voltage_v, 105.0);
        assert_eq!(
            p.integrand(0.01, &o),
            0.0,
            "positive error would wind up further"
        );
        let o = p.output(0.01, 0.0, 0.0);
        assert_eq!(p.integrand(-0.01, &o), -0.01, "negative error unwinds");
        let o = p.output(-0.5, 0.0, 0.0);
        assert_eq!(o.voltage_v, -105.0);
        assert_eq!(p.integrand(-0.5, &o), 0.0);
    }

    #[test]
    fn discrete_integrator_uses_errors_of_earlier_ticks() {
        let s = Scenario::from_toml_str(
            "",
            "t",
            &[
                "controller.ki=100".into(),
                "controller.kp=0".into(),
                "controller.kd=0".into(),
            ],
        )
        .unwrap();
        let mut c = ControllerStep::from_scenario(&s);
        let y = Measurement {
            gap_m: s.magnet.target_gap_m + 0.001,
            ..Default::default()
        };
        let u0 = c.pid.u0;
        assert_eq!(c.step(0, &y).voltage_v, u0);
        let second = c.step(1, &y).voltage_v;
        approx::assert_relative_eq!(
            second - u0,
            100.0 * 0.001 * s.sim.tick_s,
            max_relative = 1e-8
        );
    }

    #[test]
    fn digital_controller_samples_every_nth_tick_and_holds() {
        let s = Scenario::from_toml_str(
            "",
            "t",
            &[
                "controller.ki=100".into(),
                "controller.period_ticks=4".into(),
            ],
        )
        .unwrap();
        let mut c = ControllerStep::from_scenario(&s);
        let at = |gap: f64| Measurement {
            gap_m: s.magnet.target_gap_m + gap,
            ..Default::default()
        };
        let u: Vec<f64> = (0..9)
            .map(|k| c.step(k, &at(1e-3 * (k + 1) as f64)).voltage_v)
            .collect();
        let (kp, ki, h, u0) = (s.controller.kp, s.controller.ki, s.sim.tick_s, c.pid.u0);
        // Samples at k = 0, 4, 8 (errors 1, 5, 9 mm); held in between.
        assert_eq!(u[0], u0 + kp * 1e-3);
        assert!(u[1..4].iter().all(|&v| v == u[0]));
        approx::assert_relative_eq!(
            u[4],
            u0 + kp * 5e-3 + ki * 4.0 * h * 1e-3,
            max_relative = 1e-12
        );
        assert!(u[5..8].iter().all(|&v| v == u[4]));
        approx::assert_relative_eq!(
            u[8],
            u0 + kp * 9e-3 + ki * 4.0 * h * 6e-3,
            max_relative = 1e-12
        );
    }
}
